//! The energies of a [`System`]: the magnetic free energy of the induced moments, which
//! the dynamics conserves when the moments are re-solved every step, and the total energy
//! built on it.
//!
//! The derivation is in the rustdoc of [`System::magnetic_free_energy`].

use std::sync::PoisonError;

use glam::DVec3;

use super::System;
use crate::consts::MU0;
use crate::force::ForceContext;

impl System {
    /// The magnetic free energy $F(\mathbf m; \mathbf r)$ \[J\] of the current moments and
    /// positions (derived below):
    ///
    /// $$ F = \sum_i V_i\\, g_i(M_i) - \sum_i \mathbf m_i\cdot\mathbf B_\mathrm{applied} -
    ///   \frac12\sum_i \mathbf m_i\cdot\mathbf B_{i,\mathrm{dip}}, \qquad
    ///   M_i = \lvert\mathbf m_i\rvert/V_i, $$
    ///
    /// with $g_i$ of [`Material::free_energy_density`](crate::Material::free_energy_density)
    /// at the inner field $H_{i,\mathrm{in}} = \lvert\mathbf B_{i,\mathrm{ext}}\rvert/\mu_0 +
    /// \alpha M_i$ (Eq. 9) of the local field $\mathbf B_{i,\mathrm{ext}} =
    /// \mathbf B_\mathrm{applied} + \mathbf B_{i,\mathrm{dip}}$ (Eq. 7) of the current moments,
    /// summed afresh by the system's field operator (one field evaluation; the call
    /// allocates a buffer of the magnetic particles' length).
    ///
    /// At self-consistent moments (after [`solve_moments`](Self::solve_moments) or a step
    /// that re-solved them) that inner field is exactly the one at which the law gives
    /// $M_i$, and this is the free energy whose negative gradient the dipole forces are:
    /// the energy conserved, with [`kinetic_energy`](Self::kinetic_energy) and the contact
    /// and user energies ([`total_energy`](Self::total_energy)), by dynamics that re-solves
    /// the moments every step. Away from self-consistency (moments held by a
    /// [`MomentPolicy`](crate::MomentPolicy), or not yet solved) the local field does not
    /// match the moments; the value is then $F$ with each $g_i$ low by a term of second
    /// order in the mismatch of the inner field (the Legendre form is maximal at the
    /// matching field), and it is not a conserved quantity of the fixed-moment dynamics.
    ///
    /// Zero without magnetic particles. Does not re-solve anything.
    ///
    /// # Derivation
    /// The self-consistent moments of Eqs. 7, 8 and 10 are the stationary point, at fixed
    /// positions $\mathbf r$, of $F(\mathbf m; \mathbf r)$ above, with the dipolar fields
    /// $\mathbf B_{i,\mathrm{dip}}(\mathbf m; \mathbf r) = \sum_{j\ne i}\mathbf B_{ij}$, the dipolar part of the
    /// local field (Eqs. 7-8) as the system's field operator defines it (periodic and pole
    /// images included), so that the last term is the dipole energy of Eq. 2 at fixed
    /// moments, and $g_i$ the particle's free energy density
    /// ([`Material::free_energy_density`](crate::Material::free_energy_density)),
    ///
    /// $$ g(M) = \mu_0\left[M H_\mathrm{in} - \Phi(H_\mathrm{in}) - \tfrac12\alpha M^2\right],
    ///    \qquad \Phi(H) = \int_0^H M(h)\\,\mathrm dh, $$
    ///
    /// whose derivative is $g^\prime(M) = \mu_0 (H_\mathrm{in} - \alpha M) = \mu_0 h_\mathrm{ext}$ by
    /// Eq. 9. The dipolar field is linear in the moments with a symmetric operator
    /// ($\mathbf B_{i,\mathrm{dip}} = \sum_j T_{ij}\mathbf m_j$, $T_{ij} = T_{ji}^\top$), so
    /// $\partial F/\partial\mathbf m_i = g_i^\prime\\,\hat{\mathbf m}\_i - \mathbf B_{i,\mathrm{ext}}$:
    /// it vanishes exactly when $\mathbf m_i$ is along $\mathbf B_{i,\mathrm{ext}}$ with
    /// $g_i^\prime = \lvert\mathbf B_{i,\mathrm{ext}}\rvert$, i.e. Eq. 10 with Eq. 9.
    ///
    /// # Which energy is conserved
    /// With $\mathbf m^\star(\mathbf r)$ the self-consistent moments,
    /// $\frac{\mathrm d}{\mathrm d\mathbf r_i} F(\mathbf m^\star(\mathbf r), \mathbf r)
    /// = \partial_{\mathbf r_i} F + \sum_j \partial_{\mathbf m_j} F\\, \partial_{\mathbf r_i}\mathbf m_j^\star
    /// = \partial_{\mathbf r_i} F$, because $\partial_{\mathbf m} F = 0$ there. Only the
    /// dipole term depends on the positions at fixed moments, so the dipole forces of Eqs. 3-4
    /// are $-\nabla_i F$, and
    /// $E = E_\mathrm{kin} + F(\mathbf m^\star) + U_\mathrm{contact} + U_\mathrm{user}$ is the
    /// energy that exact dynamics conserves. The fixed-moment dipole energy (what
    /// [`potential_energy`](Self::potential_energy) contains) is *not* conserved when the
    /// moments follow the particles: its gradient misses the work of the moment changes. With
    /// moments held fixed between solves the reverse holds: the dynamics at fixed moments
    /// conserves the fixed-moment energy, and $F$ jumps at every re-solve.
    ///
    /// ```
    /// use mrfluid::glam::DVec3;
    /// use mrfluid::{Anderson, Material, System, Tanh, MU0};
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// // One sphere of radius 0.5 um in 0.3 T: F = V [g(M) - M B] (no dipolar term).
    /// let mut sys = System::builder()
    ///    .magnetic_particles(&[DVec3::ZERO], 0.5e-6, iron.clone())
    ///    .fluid_volume(1e-15)
    ///    .applied_field(DVec3::new(0.0, 0.0, 0.3))
    ///    .solver(Anderson::new(1e-12, 10, 100)?)
    ///    .build()?;
    /// sys.solve_moments()?;
    /// let v = mrfluid::consts::sphere_volume(0.5e-6);
    /// let m = iron.magnetization(0.3 / MU0);
    /// let h_in = 0.3 / MU0 + iron.alpha() * m;
    /// let want = v * (iron.free_energy_density(m, h_in) - m * 0.3);
    /// assert!((sys.magnetic_free_energy() - want).abs() < 1e-12 * want.abs());
    /// // It is lower than that of the unmagnetized sphere (zero): a minimum in m.
    /// assert!(want < 0.0);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[must_use]
    pub fn magnetic_free_energy(&self) -> f64 {
        let (st, md) = (&self.state, &self.models);
        let n = md.n_magnetic;
        if n == 0 {
            return 0.0;
        }
        let positions = &st.positions[..n];
        let mut fields = vec![DVec3::ZERO; n];
        md.field_op
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .fields(positions, &st.moments, &mut fields);
        let b0 = md.b_applied;
        let mut f = 0.0;
        for i in 0..n {
            let (m, b_dip, v) = (st.moments[i], fields[i], md.volumes[i]);
            let material = &md.materials[md.species[i] as usize];
            let mag = m.length() / v;
            let h_in = (b0 + b_dip).length() / MU0 + material.alpha() * mag;
            f += v * material.free_energy_density(mag, h_in) - m.dot(b0) - 0.5 * m.dot(b_dip);
        }
        f
    }

    /// The total energy \[J\] that velocity Verlet with moments re-solved every step
    /// conserves (to $O(\Delta t^2)$ and the solver tolerance):
    /// [`kinetic_energy`](Self::kinetic_energy) $+$
    /// [`rotational_kinetic_energy`](Self::rotational_kinetic_energy) $+$
    /// [`magnetic_free_energy`](Self::magnetic_free_energy) (when the scene has a dipole
    /// slot; without one the moments exert no force and do not enter) $+$ the elastic
    /// energy of the contact law $+$ the energies of the user's force fields that have one.
    /// The energy stored in the tangential springs of a frictional law is not included
    /// ([`tangential_spring_energy`](Self::tangential_spring_energy) gives it), nor is
    /// what friction and damping dissipate
    /// ([`contact_dissipation`](Self::contact_dissipation)). Conserved only without drag, friction or damping, moving walls or
    /// time-dependent user forces, and with
    /// self-consistent moments; with moments held fixed between solves use
    /// `kinetic_energy() + potential_energy()` instead ([`magnetic_free_energy`](Self::magnetic_free_energy) explains why).
    ///
    /// ```
    /// use mrfluid::glam::DVec3;
    /// use mrfluid::{DipoleForce, Material, System, Tanh, MU0};
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1.5e-6)];
    /// let mut sys = System::builder()
    ///    .magnetic_particles(&pos, 0.5e-6, iron)
    ///    .fluid_volume(1e-15)
    ///    .applied_field(DVec3::new(0.0, 0.0, 0.2))
    ///    .dipoles(DipoleForce::new())
    ///    .build()?;
    /// sys.solve_moments()?;
    /// // at rest and without contacts: the free energy alone
    /// assert_eq!(sys.total_energy(), sys.magnetic_free_energy());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[must_use]
    pub fn total_energy(&self) -> f64 {
        let magnetic = if self.models.dipoles.is_some() {
            self.magnetic_free_energy()
        } else {
            0.0
        };
        self.kinetic_energy()
            + self.rotational_kinetic_energy()
            + magnetic
            + self.non_magnetic_energy()
    }

    /// Energy \[J\] the contacts have dissipated since the system was built (or its
    /// particles were replaced, or it was restored from a checkpoint): the sliding and
    /// damping losses of a tangential law such as [`crate::HertzMindlin`], summed over every
    /// force evaluation ([`crate::force::ContactState::dissipated`]; 0 for a law without
    /// them, e.g. [`crate::Hertz`]). Per pair and evaluation of
    /// [`crate::HertzMindlin`], over the time $\Delta t$ since the previous evaluation,
    ///
    /// $$ \Delta W = (F_n - F_n^\mathrm{el})\\,\dot\xi\\,\Delta t +
    ///    c_t|\mathbf v_t|^2\Delta t + \tfrac12 k_t\left(|\mathbf s_\mathrm{trial}|^2 -
    ///    |\mathbf s|^2\right), $$
    ///
    /// the normal damping force against the closing speed (with the clip at $F_n = 0$), the
    /// tangential viscous work and what a slip takes out of the tangential spring (the last
    /// term is zero while the contact sticks). With the stored energy
    /// [`tangential_spring_energy`](Self::tangential_spring_energy) it closes the energy
    /// balance of a frictional, damped run: the power the walls put in equals the drag's
    /// dissipation plus this plus the change of
    /// [`total_energy`](Self::total_energy) $+$ the spring energy (`tests/stress.rs`, to
    /// 1 %). What the balance leaves over is the Mindlin spring's own non-conservative part:
    /// $k_t$ changes with the overlap at fixed elongation.
    #[must_use]
    pub fn contact_dissipation(&self) -> f64 {
        self.state.contacts.dissipated()
    }

    /// Energy \[J\] held by the tangential springs of a frictional contact law after the
    /// last force evaluation, $\sum_{ij}\tfrac12 k_t|\mathbf s_{ij}|^2$ (0 for a normal
    /// law; not part of [`total_energy`](Self::total_energy)).
    #[must_use]
    pub fn tangential_spring_energy(&self) -> f64 {
        self.state.contacts.tangential_energy()
    }

    /// The elastic energy of the contact law plus the energies of the user's force fields
    /// \[J\] (the terms of [`potential_energy`](Self::potential_energy) other than the dipole
    /// slot's).
    fn non_magnetic_energy(&self) -> f64 {
        self.energy_terms(false)
    }

    /// The energies of the force slots in slot order (dipolar at the current moments if
    /// `with_dipoles`, elastic contacts, then the user's fields), each only where it
    /// exists, summed left to right; one force context for all.
    pub(super) fn energy_terms(&self, with_dipoles: bool) -> f64 {
        let (st, m) = (&self.state, &self.models);
        let mut op = m.field_op.lock().unwrap_or_else(PoisonError::into_inner);
        let mut ctx = ForceContext::new(&st.positions, &st.velocities, &m.radii)
            .with_moments(&st.moments, &mut **op)
            .with_box(&m.sim_box)
            .with_mobile(m.n_mobile)
            .with_time(st.time);
        if let Some(list) = &self.scratch.neighbours {
            ctx = ctx.with_neighbours(list);
        }
        let dipolar = if with_dipoles {
            m.dipoles.as_ref().and_then(|d| d.energy(&mut ctx))
        } else {
            None
        };
        // rigid contacts: the constraint has no elastic energy (zero on the non-overlap set)
        let elastic = if m.integrator.rigid_contacts().is_some() {
            None
        } else {
            m.contacts.as_ref().map(|law| law.energy(&ctx))
        };
        let user: Vec<Option<f64>> = m.user_forces.iter().map(|f| f.energy(&mut ctx)).collect();
        [dipolar, elastic].into_iter().chain(user).flatten().sum()
    }
}
