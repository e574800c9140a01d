//! Time stepping of the [`System`] (paper Sec. 2, Eq. 1): the integrators, the moment
//! update policy with a predictor, contact neighbour lists, moving walls, and rollback on
//! instability.

use std::ops::{ControlFlow, Range};

use glam::DVec3;

use super::params::MomentPolicy;
use super::System;
use crate::integrate::rigid::{LOWER_PLANE, UPPER_PLANE};
use crate::integrate::{
    check_finite, Integrator, MobileParticles, ProjectionInput, ProjectionReport, RigidContacts,
    StepError, TimeStep,
};
use crate::io::Frame;

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Steps taken so far, this one included.
    pub step: u64,
    /// Simulation time after the step \[s\].
    pub time: f64,
    /// Field evaluations spent in this step (moment solve plus dipole forces).
    pub field_evaluations: usize,
    /// Whether the moments were re-solved.
    pub moments_solved: bool,
    /// Whether the contact neighbour list was rebuilt.
    pub neighbours_rebuilt: bool,
    /// What the rigid-contact projection did ([`crate::Overdamped::rigid`]; `None` with
    /// soft contacts).
    pub projection: Option<ProjectionReport>,
}

/// The contacts of the current state ([`System::contacts`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactSummary {
    /// Number of touching or overlapping pairs.
    pub count: usize,
    /// Largest overlap relative to the smaller radius of its pair, $\xi/\min(R_i, R_j)$
    /// (0 without contacts).
    pub max_relative_overlap: f64,
}

/// One value for each wall (the fields of [`WallReport`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Walls<T> {
    /// The lower wall's (at `z_lo`).
    pub lower: T,
    /// The upper wall's (at `z_hi`).
    pub upper: T,
}

/// The walls of the current state ([`System::walls`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WallReport {
    /// Index ranges of each wall's particles (walls come last, after the mobile ones).
    pub particles: Walls<Range<usize>>,
    /// Total force \[N\] that the other particles exert on each wall.
    pub force: Walls<DVec3>,
    /// [`force`](Self::force) divided by the wall area $L_x L_y$ \[Pa\]: `z` is the normal
    /// stress, `x` and `y` the shear stresses; zero without walls. The particles' part
    /// only: the solvent's is [`solvent`](Self::solvent).
    pub stress: Walls<DVec3>,
    /// The solvent's viscous traction on each wall \[Pa\], in the sign of
    /// [`stress`](Self::stress) (force on the wall per area): plane Couette flow between
    /// the walls, $\pm\eta\dot{\boldsymbol\gamma}$ with $\dot{\boldsymbol\gamma} =
    /// (\mathbf v_\mathrm{upper} - \mathbf v_\mathrm{lower})/(z_\mathrm{hi} -
    /// z_\mathrm{lo})$ ($z$ component 0), $-\eta\dot{\boldsymbol\gamma}$ on the upper wall
    /// (the fluid holds it back) and $+\eta\dot{\boldsymbol\gamma}$ on the lower one. $\eta$
    /// is the drag law's [`newtonian_viscosity`](crate::Drag::newtonian_viscosity)
    /// ([`Stokes`](crate::Stokes): its viscosity); zero without a drag or with a drag that
    /// has no viscosity.
    pub solvent: Walls<DVec3>,
    /// [`stress`](Self::stress) plus [`solvent`](Self::solvent) \[Pa\]: all that the wall
    /// feels per area.
    pub total: Walls<DVec3>,
}

impl WallReport {
    /// The sample's stress column $(\sigma_{xz}, \sigma_{yz}, \sigma_{zz})$ \[Pa\] read at the
    /// walls, in the convention of [`crate::stress`] ($\sigma_{xz} > 0$ when the fluid
    /// resists an upper wall moving in $+x$), the mean of the two walls' readings
    /// $\tfrac12(\mathbf t_\mathrm{lower} - \mathbf t_\mathrm{upper})$ with $\mathbf t$ =
    /// [`total`](Self::total): $-\mathbf t_\mathrm{upper}$ is the traction the upper wall
    /// exerts on the sample, $\mathbf t_\mathrm{lower}$ minus that of the lower wall (whose
    /// outward normal is $-z$). The two readings differ by the drag's total force per area.
    /// In a steady state its average equals that of `StressReport::z_column`
    /// ([`crate::stress`] derives it).
    ///
    /// ```
    /// use mrfluid::prelude::*;
    /// // pure solvent between walls 10 um apart, the upper one at 1 mm/s: 0.1 Pa s x 100 1/s
    /// let sys = System::builder()
    ///     .sim_box(SimBox::slab(4e-6, 4e-6, 0.0, 10e-6)?)
    ///     .walls(1e-6, 0.5e-6)
    ///     .wall_velocities(DVec3::ZERO, DVec3::new(1e-3, 0.0, 0.0))
    ///     .drag(Stokes::new(0.1)?)
    ///     .build()?;
    /// let tau = sys.walls().fluid_stress().x;
    /// assert!((tau - 10.0).abs() < 1e-12 * 10.0);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn fluid_stress(&self) -> DVec3 {
        0.5 * (self.total.lower - self.total.upper)
    }
}

impl System {
    /// Advances the system by one time step `dt` \[s\]: the integrator's
    /// [`drift`](Integrator::drift), the walls, the moments, the forces at the new
    /// positions, the integrator's [`kick`](Integrator::kick).
    ///
    /// **Velocity Verlet** (Newton's Eq. 1 with all forces, drag included):
    /// $\mathbf v \mathrel{+}= \tfrac{\Delta t}{2m}\mathbf F$, $\mathbf r \mathrel{+}= \Delta t\\,\mathbf v$,
    /// new moments and forces, $\mathbf v \mathrel{+}= \tfrac{\Delta t}{2m}\mathbf F$.
    /// **Overdamped**: $\mathbf v = \mathbf v_\mathrm{fluid} + \mathbf F/\gamma$ with
    /// $\mathbf F$ all forces but the drag and $\gamma$ the drag coefficient (Stokes:
    /// $6\pi\eta R$), $\mathbf r \mathrel{+}= \Delta t\\,\mathbf v$.
    /// Wall particles move with their prescribed velocity; mobile particles are wrapped in
    /// the periodic directions. The moments are re-solved as the [`MomentPolicy`] says,
    /// warm-started from a quadratic extrapolation of the last three solutions and with the
    /// previous step's Anderson history (when the predictor is on), only if some force
    /// field needs them.
    ///
    /// # Errors
    /// [`StepError::InvalidTimeStep`] for a non-positive or non-finite `dt`;
    /// [`StepError::TimeStepTooLarge`] above the stability limit estimated from the scene
    /// (at build time, and again after the applied field changed);
    /// [`StepError::Unstable`] when a value becomes non-finite, an overlap exceeds the
    /// allowed fraction of the smaller radius, or a particle leaves through a wall;
    /// [`StepError::Moments`] when the moments do not converge. After any error the
    /// system is exactly at its state before the call: lower `dt` and continue.
    pub fn step(&mut self, dt: f64) -> Result<StepReport, StepError> {
        crate::integrate::check_time_step(dt)?;
        if self.params.check_time_step && self.models.b_applied != self.scratch.time_step_field {
            self.refresh_time_step();
        }
        if let Some(ts) = &self.scratch.time_step {
            ts.check(dt)?;
        }
        self.save_snapshot();
        match self.advance(dt) {
            Ok(r) => Ok(r),
            Err(e) => {
                self.restore_snapshot();
                Err(e)
            }
        }
    }

    /// Takes `steps` steps of `dt` \[s\], calling `observer` after every
    /// [`RunParameters::observe_every`](super::RunParameters::observe_every) steps (default 1).
    ///
    /// # Errors
    /// As [`step`](Self::step); the steps before the failing one are kept.
    pub fn run(
        &mut self,
        steps: u64,
        dt: f64,
        mut observer: impl FnMut(&System),
    ) -> Result<(), StepError> {
        for _ in 0..steps {
            self.step(dt)?;
            if self.state.step.is_multiple_of(self.params.observe_every) {
                observer(self);
            }
        }
        Ok(())
    }

    /// As [`run`](Self::run), with an observer that can stop the run: it returns
    /// [`ControlFlow::Continue`] to go on or [`ControlFlow::Break`] with a value of its
    /// own (a reason, an I/O error of a writer, a measured result) to stop cleanly after
    /// the step it has just seen. Returns `Ok(Some(value))` if the observer stopped the
    /// run, `Ok(None)` after all `steps`.
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// use mrfluid::prelude::*;
    /// let mut sys = System::builder()
    ///     .non_magnetic_particles(&[DVec3::ZERO], 0.5e-6)
    ///     .drag(Stokes::new(0.1)?.with_flow(FluidVelocity::Uniform(DVec3::X * 1e-3))?)
    ///     .build()?;
    /// // stop once the particle has drifted 1 nm (less a rounding margin), and say when
    /// let stopped = sys.run_until(1000, 1e-7, |s| {
    ///     if s.positions()[0].x >= 0.999e-9 {
    ///         ControlFlow::Break(s.step_count())
    ///     } else {
    ///         ControlFlow::Continue(())
    ///     }
    /// })?;
    /// assert_eq!(stopped, Some(10)); // 1e-3 m/s for 10 steps of 1e-7 s
    /// assert_eq!(sys.step_count(), 10);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// As [`step`](Self::step); the steps before the failing one are kept.
    pub fn run_until<B>(
        &mut self,
        steps: u64,
        dt: f64,
        mut observer: impl FnMut(&System) -> ControlFlow<B>,
    ) -> Result<Option<B>, StepError> {
        for _ in 0..steps {
            self.step(dt)?;
            if self.state.step.is_multiple_of(self.params.observe_every) {
                if let ControlFlow::Break(b) = observer(self) {
                    return Ok(Some(b));
                }
            }
        }
        Ok(None)
    }

    /// Simulation time \[s\].
    pub fn time(&self) -> f64 {
        self.state.time
    }

    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.state.step
    }

    /// The integrator.
    pub fn integrator(&self) -> &dyn Integrator {
        &*self.models.integrator
    }

    /// The stability limit and recommended step the system checks `dt` against (`None`
    /// when the check is off or nothing bounds the step), for the current applied field.
    #[must_use]
    pub fn time_step(&self) -> Option<TimeStep> {
        if !self.params.check_time_step {
            return None;
        }
        if self.models.b_applied == self.scratch.time_step_field {
            self.scratch.time_step
        } else {
            self.models.time_step()
        }
    }

    /// Kinetic energy $\sum_i \tfrac12 m_i v_i^2$ \[J\] of the mobile particles.
    pub fn kinetic_energy(&self) -> f64 {
        self.state.velocities[..self.models.n_mobile]
            .iter()
            .zip(&self.models.inv_mass)
            .map(|(v, w)| 0.5 * v.length_squared() / w)
            .sum()
    }

    /// Rotational kinetic energy $\sum_i \tfrac12 I_i\omega_i^2$ \[J\] of the mobile
    /// particles, $I_i = \tfrac25 m_iR_i^2$ (solid spheres).
    pub fn rotational_kinetic_energy(&self) -> f64 {
        self.state.angular_velocities[..self.models.n_mobile]
            .iter()
            .zip(&self.models.inv_inertia)
            .map(|(w, k)| 0.5 * w.length_squared() / k)
            .sum()
    }

    /// Angular velocities $\boldsymbol\omega_i$ [rad/s] of all particles (magnetic first,
    /// walls last). Integrated by [`step`](Self::step) from the [`torques`](Self::torques):
    /// $I\dot{\boldsymbol\omega} = \mathbf T$ with $I = \tfrac25 mR^2$ under velocity Verlet,
    /// $\boldsymbol\omega = \boldsymbol\omega_\mathrm{fluid} + \mathbf T/\gamma_r$ (Stokes:
    /// $\gamma_r = 8\pi\eta R^3$) when overdamped. Wall particles do not rotate (zero), even
    /// on a moving wall: the wall slides, its spheres do not roll.
    ///
    /// The spheres carry no orientation: their moments are induced, parallel to the local
    /// field $\mathbf B_\mathrm{loc} = \mathbf B_0 + \sum_j\mathbf B_{ij}$ (Eq. 9, an
    /// isotropic law $\mathbf M(\mathbf H)$ parallel to $\mathbf H$), so the magnetic torque
    /// $\mathbf m_i\times\mathbf B_\mathrm{loc}$ vanishes and rotation comes from the
    /// contacts and the drag alone; turning a sphere changes nothing magnetic.
    pub fn angular_velocities(&self) -> &[DVec3] {
        &self.state.angular_velocities
    }

    /// Torques \[N m\] about each centre of the last force evaluation, all particles: the
    /// contact law's (tangential laws only) plus, under velocity Verlet, the drag torque
    /// $\gamma_r(\boldsymbol\omega_\mathrm{fluid} - \boldsymbol\omega)$. There is no
    /// magnetic torque ([`angular_velocities`](Self::angular_velocities) says why).
    pub fn torques(&self) -> &[DVec3] {
        &self.state.torques
    }

    /// The touching or overlapping pairs of the contact neighbour list: their number and
    /// the largest relative overlap (zeros when the scene has no contacts).
    pub fn contacts(&self) -> ContactSummary {
        let Some(list) = &self.scratch.neighbours else {
            return ContactSummary::default();
        };
        let mut count = 0;
        let mut worst = 0.0f64;
        for (_, rel) in self.relative_overlaps(list).filter(|(_, rel)| *rel > 0.0) {
            count += 1;
            worst = worst.max(rel);
        }
        ContactSummary {
            count,
            max_relative_overlap: worst,
        }
    }

    /// The walls: which particles they are, the total force \[N\] that the other particles
    /// exert on each, and that force per wall area $L_x L_y$ \[Pa\] (`z` the normal stress,
    /// `x` and `y` the shear stresses), the solvent's viscous traction and the sum of both
    /// ([`WallReport::fluid_stress`]: the sample's stress read at the walls). Empty ranges
    /// and zeros without walls. Only wall *particles* are counted: the reactions on the
    /// rigid planes of [`RigidContacts::with_box_walls`] are not included (they are
    /// [`rigid_wall_forces`](Self::rigid_wall_forces)).
    pub fn walls(&self) -> WallReport {
        let particles = Walls {
            lower: self.models.lower_wall.clone(),
            upper: self.models.upper_wall.clone(),
        };
        let sum = |r: &Range<usize>| self.state.forces[r.clone()].iter().copied().sum::<DVec3>();
        let force = Walls {
            lower: sum(&particles.lower),
            upper: sum(&particles.upper),
        };
        let stress = match self.models.sim_box.wall_area() {
            Some(a) if !particles.lower.is_empty() => Walls {
                lower: force.lower / a,
                upper: force.upper / a,
            },
            _ => Walls::default(),
        };
        let eta = self
            .models
            .drag
            .as_ref()
            .and_then(|d| d.newtonian_viscosity())
            .unwrap_or(0.0);
        let g = eta * self.wall_shear_rate();
        let solvent = Walls {
            lower: g,
            upper: -g,
        };
        let total = Walls {
            lower: stress.lower + solvent.lower,
            upper: stress.upper + solvent.upper,
        };
        WallReport {
            particles,
            force,
            stress,
            solvent,
            total,
        }
    }

    /// Number of mobile (integrated) particles; they come first, walls last.
    pub fn n_mobile(&self) -> usize {
        self.models.n_mobile
    }

    /// A view of the current state for the writers in [`crate::io`]; wall particles are
    /// marked fixed (label `W`).
    pub fn frame(&self) -> Frame<'_> {
        Frame::new(&self.state.positions, &self.models.radii)
            .with_mobile(self.models.n_mobile)
            .with_moments(&self.state.moments)
            .with_velocities(&self.state.velocities)
            .with_forces(&self.state.forces)
            .with_time(self.state.time)
            .with_box(&self.models.sim_box)
    }

    /// Re-estimates the stability limit for the current applied field (the dipole force
    /// scale depends on it), after [`System::set_applied_field`].
    pub(super) fn refresh_time_step(&mut self) {
        self.scratch.time_step = self.models.time_step();
        self.scratch.time_step_field = self.models.b_applied;
    }

    fn save_snapshot(&mut self) {
        let (st, sc) = (&self.state, &mut self.scratch);
        let s = &mut sc.snapshot;
        copy_into(&mut s.state.positions, &st.positions);
        copy_into(&mut s.state.velocities, &st.velocities);
        copy_into(&mut s.state.angular_velocities, &st.angular_velocities);
        copy_into(&mut s.state.forces, &st.forces);
        copy_into(&mut s.state.torques, &st.torques);
        copy_into(&mut s.state.moments, &st.moments);
        copy_into(&mut s.state.dipolar_fields, &st.dipolar_fields);
        if !(st.contacts.is_empty() && s.state.contacts.is_empty()) {
            s.state.contacts.clone_from(&st.contacts);
        }
        s.state.contacts.set_last_time(st.contacts.last_time());
        copy_into(&mut s.m_last, &sc.m_last);
        copy_into(&mut s.m_prev, &sc.m_prev);
        copy_into(&mut s.m_prev2, &sc.m_prev2);
        copy_into(&mut s.at_solve, &sc.at_solve);
        copy_into(&mut s.constraint_forces, &sc.constraint_forces);
        s.constraint_pairs.clone_from(&sc.constraint_pairs);
        s.state.time = st.time;
        s.state.step = st.step;
        s.state.solved = st.solved;
        s.state.forces_current = st.forces_current;
        s.since_solve = sc.since_solve;
        s.history = sc.history;
    }

    fn restore_snapshot(&mut self) {
        let (st, sc) = (&mut self.state, &mut self.scratch);
        let s = &sc.snapshot;
        st.positions.copy_from_slice(&s.state.positions);
        st.velocities.copy_from_slice(&s.state.velocities);
        st.angular_velocities
            .copy_from_slice(&s.state.angular_velocities);
        st.forces.copy_from_slice(&s.state.forces);
        st.torques.copy_from_slice(&s.state.torques);
        st.moments.copy_from_slice(&s.state.moments);
        st.dipolar_fields.copy_from_slice(&s.state.dipolar_fields);
        if !(st.contacts.is_empty() && s.state.contacts.is_empty()) {
            st.contacts.clone_from(&s.state.contacts);
        }
        st.contacts.set_last_time(s.state.contacts.last_time());
        copy_into(&mut sc.m_last, &s.m_last);
        copy_into(&mut sc.m_prev, &s.m_prev);
        copy_into(&mut sc.m_prev2, &s.m_prev2);
        copy_into(&mut sc.at_solve, &s.at_solve);
        copy_into(&mut sc.constraint_forces, &s.constraint_forces);
        sc.constraint_pairs.clone_from(&s.constraint_pairs);
        st.time = s.state.time;
        st.step = s.state.step;
        st.solved = s.state.solved;
        st.forces_current = s.state.forces_current;
        sc.since_solve = s.since_solve;
        sc.history = s.history;
        let m = &self.models;
        if let Some(list) = &mut sc.neighbours {
            list.rebuild(&st.positions, &m.radii, m.n_mobile, &m.sim_box);
        }
        // The failed step's solve overwrote part of the Anderson history that the next
        // dynamics solve would reuse; start the next one without it. (The restored state is
        // bitwise the last good one; the continuation differs from an uninterrupted run only
        // within the solver tolerance.)
        sc.ws.reset_history();
    }

    /// Solves the moments (if the scene needs them and they are stale) and evaluates the
    /// forces of the current configuration. Returns the field evaluations spent.
    pub(crate) fn prepare_forces(&mut self) -> Result<usize, StepError> {
        let mut evals = 0;
        if self.models.needs_moments && !self.state.solved {
            evals += self.solve_magnetic(&mut |_| {})?.field_evaluations;
            self.after_solve();
        }
        if let Some(list) = &mut self.scratch.neighbours {
            list.update(
                &self.state.positions,
                &self.models.radii,
                self.models.n_mobile,
                &self.models.sim_box,
            );
        }
        self.compute_forces();
        Ok(evals + self.dipole_force_evals())
    }

    fn dipole_force_evals(&self) -> usize {
        usize::from(self.models.dipoles.is_some() && self.models.n_magnetic > 1)
    }

    /// Bookkeeping after a successful moment solve during dynamics: the history of the
    /// predictor and the positions of the last solve.
    pub(crate) fn after_solve(&mut self) {
        let p = self.params.moment_predictor;
        let d = &mut self.scratch;
        if p {
            // Rotate m_{n-2} <- m_{n-1} <- m_n <- the new solution.
            std::mem::swap(&mut d.m_prev2, &mut d.m_prev);
            std::mem::swap(&mut d.m_prev, &mut d.m_last);
            copy_into(&mut d.m_last, &self.state.moments);
            d.history = (d.history + 1).min(3);
        }
        copy_into(
            &mut d.at_solve,
            &self.state.positions[..self.models.n_magnetic],
        );
        d.since_solve = 0;
    }

    fn moments_due(&self) -> bool {
        let d = &self.scratch;
        match self.params.moment_policy {
            MomentPolicy::EveryStep => true,
            MomentPolicy::EveryKSteps(k) => d.since_solve + 1 >= k.max(1),
            MomentPolicy::Displacement(limit) => {
                d.at_solve.len() != self.models.n_magnetic
                    || self.state.positions[..self.models.n_magnetic]
                        .iter()
                        .zip(&d.at_solve)
                        .any(|(p, q)| self.models.sim_box.minimum_image(*p - *q).length() > limit)
            }
        }
    }

    /// Polynomial extrapolation of the last solutions as the warm start of the next solve:
    /// quadratic, $3\mathbf m_n - 3\mathbf m_{n-1} + \mathbf m_{n-2}$, once three exist, linear
    /// $2\mathbf m_n - \mathbf m_{n-1}$ with two.
    ///
    /// The quadratic is limited per particle: with $\Delta_1 = \mathbf m_n - \mathbf m_{n-1}$
    /// and $\Delta_2 = \mathbf m_n - 2\mathbf m_{n-1} + \mathbf m_{n-2}$, a particle whose
    /// history jumped, $|\Delta_2| > |\Delta_1|/2$ and $|\Delta_2| > 10^{-4}|\mathbf m_n|$
    /// (far above the solvers' noise), keeps $\mathbf m_n$. Moments jump when the
    /// configuration does: a chain snaps together, or a particle wraps across the periodic
    /// boundary and leaves its magnetic neighbours (the magnetic sums are open-boundary). An
    /// extrapolation through a jump would repeat it with weight 3, then 1, in the next two
    /// warm starts; the limiter cut the moment-solve evaluations per step at $N = 10^5$
    /// from 7.9 to 5.4 (`docs/performance.md`).
    fn predict_moments(&mut self) {
        let d = &self.scratch;
        let n = self.state.moments.len();
        if !self.params.moment_predictor
            || d.history < 2
            || d.m_prev.len() != n
            || d.m_last.len() != n
        {
            return;
        }
        if d.history >= 3 && d.m_prev2.len() == n {
            for i in 0..n {
                let d1 = d.m_last[i] - d.m_prev[i];
                let d2 = d1 - (d.m_prev[i] - d.m_prev2[i]);
                let d2_sq = d2.length_squared();
                let smooth = d2_sq <= 0.25 * d1.length_squared()
                    || d2_sq <= JUMP_FLOOR * JUMP_FLOOR * d.m_last[i].length_squared();
                self.state.moments[i] = if smooth {
                    3.0 * d1 + d.m_prev2[i]
                } else {
                    d.m_last[i]
                };
            }
        } else {
            for i in 0..n {
                self.state.moments[i] = 2.0 * d.m_last[i] - d.m_prev[i];
            }
        }
    }

    fn advance(&mut self, dt: f64) -> Result<StepReport, StepError> {
        let mut evals = 0usize;
        if !self.state.forces_current {
            evals += self.prepare_forces()?;
        }
        let nm = self.models.n_mobile;
        let rigid = self.models.integrator.rigid_contacts();
        let (st, m, sc) = (&mut self.state, &self.models, &mut self.scratch);
        let drift_forces: &[DVec3] = if rigid.is_some() {
            // the drift sees every force but the constraint (RigidContacts)
            for ((d, f), c) in sc
                .drift_forces
                .iter_mut()
                .zip(&st.forces)
                .zip(&sc.constraint_forces)
            {
                *d = *f - *c;
            }
            &sc.drift_forces
        } else {
            &st.forces[..nm]
        };
        let mut particles = MobileParticles::new(
            &mut st.positions[..nm],
            &mut st.velocities[..nm],
            drift_forces,
            &m.inv_mass,
        )
        .with_rotation(
            &mut st.angular_velocities[..nm],
            &st.torques[..nm],
            &m.inv_inertia,
        );
        if m.integrator.is_overdamped() {
            if let Some(drag) = &m.drag {
                let t = st.time;
                for (v, p) in sc.fluid_velocity.iter_mut().zip(particles.positions.iter()) {
                    *v = drag.fluid_velocity(*p, t);
                }
                particles = particles.with_drag(&m.drag_coefficient, &sc.fluid_velocity);
                if !m.rotational_drag_coefficient.is_empty() {
                    for (w, p) in sc
                        .fluid_angular_velocity
                        .iter_mut()
                        .zip(particles.positions.iter())
                    {
                        *w = drag.fluid_angular_velocity(*p, t);
                    }
                    particles = particles.with_rotational_drag(
                        &m.rotational_drag_coefficient,
                        &sc.fluid_angular_velocity,
                    );
                }
            }
        }
        m.integrator.drift(&mut particles, dt);
        for i in nm..self.state.positions.len() {
            let v = self.models.prescribed[i - nm];
            self.state.velocities[i] = v;
            self.state.positions[i] += dt * v;
        }
        self.models.sim_box.wrap_all(&mut self.state.positions);
        self.state.time += dt;
        self.state.step += 1;
        self.state.solved = false;
        self.state.forces_current = false;
        let (projection, projection_rebuilt) = match rigid {
            Some(rigid) => {
                let (report, rebuilt) = self.project_contacts(rigid, dt)?;
                (Some(report), rebuilt)
            }
            None => (None, false),
        };
        // Moments by policy.
        let mut moments_solved = false;
        let mut solved_forces = false;
        if self.models.needs_moments && self.models.n_magnetic > 0 {
            if self.moments_due() {
                self.predict_moments();
                self.scratch.ws.keep_history = self.params.moment_predictor;
                self.scratch.ws.speculate_forces = self.dipole_force_evals() > 0;
                let result = self.solve_magnetic(&mut |_| {});
                self.scratch.ws.keep_history = false;
                self.scratch.ws.speculate_forces = false;
                let report = result?;
                solved_forces = std::mem::take(&mut self.scratch.ws.forces_ready);
                evals += report.field_evaluations;
                self.after_solve();
                moments_solved = true;
            } else {
                self.scratch.since_solve += 1;
                // Held moments: the dipolar fields are stale but forces use the moments.
                self.state.solved = true;
            }
        }
        let rebuilt = match &mut self.scratch.neighbours {
            Some(list) => list.update(
                &self.state.positions,
                &self.models.radii,
                self.models.n_mobile,
                &self.models.sim_box,
            ),
            None => false,
        };
        self.compute_forces_after_solve(solved_forces);
        if !solved_forces {
            evals += self.dipole_force_evals();
        }
        let (st, m) = (&mut self.state, &self.models);
        let mut particles = MobileParticles::new(
            &mut st.positions[..nm],
            &mut st.velocities[..nm],
            &st.forces[..nm],
            &m.inv_mass,
        )
        .with_rotation(
            &mut st.angular_velocities[..nm],
            &st.torques[..nm],
            &m.inv_inertia,
        );
        if m.integrator.is_overdamped() && m.drag.is_some() {
            particles = particles.with_drag(&m.drag_coefficient, &self.scratch.fluid_velocity);
            if !m.rotational_drag_coefficient.is_empty() {
                particles = particles.with_rotational_drag(
                    &m.rotational_drag_coefficient,
                    &self.scratch.fluid_angular_velocity,
                );
            }
        }
        m.integrator.kick(&mut particles, dt);
        self.check_state()?;
        Ok(StepReport {
            step: self.state.step,
            time: self.state.time,
            field_evaluations: evals,
            moments_solved,
            neighbours_rebuilt: rebuilt || projection_rebuilt,
            projection,
        })
    }

    /// The rigid-contact step after the drift ([`RigidContacts`]): brings the contact
    /// neighbour list up to date, projects the overlaps away, stores the constraint forces
    /// $\gamma_i\delta\mathbf r_i/\Delta t$ and adds $\delta\mathbf r_i/\Delta t$ to the
    /// velocities. Returns the projection's report and whether the list was rebuilt.
    fn project_contacts(
        &mut self,
        rigid: RigidContacts,
        dt: f64,
    ) -> Result<(ProjectionReport, bool), StepError> {
        let (st, m, sc) = (&mut self.state, &self.models, &mut self.scratch);
        sc.constraint_forces.fill(DVec3::ZERO);
        sc.constraint_pairs.clear();
        let Some(list) = &mut sc.neighbours else {
            return Ok((ProjectionReport::default(), false));
        };
        let rebuilt = list.update(&st.positions, &m.radii, m.n_mobile, &m.sim_box);
        let input = ProjectionInput {
            radii: &m.radii,
            mobility: &sc.mobility,
            pairs: list.pairs(),
            sim_box: &m.sim_box,
        };
        let report = rigid.project(
            input,
            &mut st.positions,
            &mut sc.constraint_forces,
            &mut sc.impulses,
            &mut sc.pair_forces,
            dt,
        );
        let np = list.pairs().len();
        sc.constraint_pairs.extend(
            list.pairs()
                .iter()
                .zip(&sc.pair_forces)
                .filter(|(_, f)| **f != DVec3::ZERO)
                .map(|(&(i, j), &f)| (i, j, f)),
        );
        // the rigid planes' constraints follow the pairs, two per mobile sphere
        sc.constraint_pairs.extend(
            sc.pair_forces[np..]
                .iter()
                .enumerate()
                .filter(|(_, f)| **f != DVec3::ZERO)
                .map(|(k, &f)| {
                    let plane = if k % 2 == 0 { LOWER_PLANE } else { UPPER_PLANE };
                    ((k / 2) as u32, plane, f)
                }),
        );
        if !report.converged {
            return Err(StepError::ContactsNotConverged {
                step: st.step,
                iterations: report.iterations,
                residual: report.residual,
                tolerance: rigid.tolerance(),
            });
        }
        m.sim_box.wrap_all(&mut st.positions);
        for ((v, f), w) in st
            .velocities
            .iter_mut()
            .zip(&sc.constraint_forces)
            .zip(&sc.mobility)
        {
            *v += *w * *f;
        }
        Ok((report, rebuilt))
    }

    /// The constraint forces \[N\] of the last rigid-contact projection, all particles
    /// (empty with soft contacts): $\mathbf F^\mathrm c_i = \gamma_i\delta\mathbf r_i/\Delta t$
    /// with $\delta\mathbf r_i$ the displacement of particle $i$ in the constraint step (wall
    /// particles receive the reactions). They are part of [`forces`](Self::forces), hence of
    /// the wall forces, and not of the next drift ([`RigidContacts`]).
    pub fn constraint_forces(&self) -> &[DVec3] {
        &self.scratch.constraint_forces
    }

    /// The total force \[N\] that the mobile spheres exert on each rigid plane of the last
    /// rigid-contact projection ([`RigidContacts::with_box_walls`]; zeros without rigid
    /// planes): minus the sum of the planes' constraint forces on the spheres,
    /// $-\sum_i \mathbf F_i^\mathrm{c,lo}$ on the lower plane $z = z_\mathrm{lo}$ and
    /// likewise on the upper one, along $z$ only (normal, no friction). A lower plane
    /// holding spheres pressed down has a negative $z$ component. Divide by
    /// [`SimBox::wall_area`](crate::SimBox::wall_area) for the normal stress. Not part of
    /// [`walls`](Self::walls), which reports the forces on wall particles.
    pub fn rigid_wall_forces(&self) -> Walls<DVec3> {
        let mut out = Walls::<DVec3>::default();
        for &(_, j, f) in &self.scratch.constraint_pairs {
            match j {
                LOWER_PLANE => out.lower -= f,
                UPPER_PLANE => out.upper -= f,
                _ => {}
            }
        }
        out
    }

    /// Overlap $\xi_{ij}/\min(R_i, R_j)$ (negative for a gap) of every candidate pair of the
    /// neighbour list, as (first particle of the pair, relative overlap).
    fn relative_overlaps<'a>(
        &'a self,
        list: &'a crate::neighbour::NeighbourList,
    ) -> impl Iterator<Item = (usize, f64)> + 'a {
        list.pairs().iter().map(move |&(i, j)| {
            let (i, j) = (i as usize, j as usize);
            (i, self.relative_overlap(&self.state.positions, i, j))
        })
    }

    /// $\xi_{ij}/\min(R_i, R_j)$ of the pair `(i, j)` at `positions` (minimum image).
    fn relative_overlap(&self, positions: &[DVec3], i: usize, j: usize) -> f64 {
        let d = self
            .models
            .sim_box
            .minimum_image(positions[i] - positions[j])
            .length();
        (self.models.radii[i] + self.models.radii[j] - d)
            / self.models.radii[i].min(self.models.radii[j])
    }

    fn check_state(&self) -> Result<(), StepError> {
        let step = self.state.step;
        let nm = self.models.n_mobile;
        check_finite(
            &self.state.positions[..nm],
            &self.state.velocities[..nm],
            step,
        )?;
        if let Some(particle) = self.state.forces[..nm].iter().position(|f| !f.is_finite()) {
            return Err(StepError::Unstable {
                step,
                particle,
                reason: "non-finite force at finite positions: a user force returned NaN or \
                         infinity, or a contact law was evaluated far outside its range; \
                         check the force fields, then lower dt",
            });
        }
        if self.models.sim_box.has_walls() {
            let (lo, hi) = (self.models.sim_box.z_lo(), self.models.sim_box.z_hi());
            if let Some(particle) = self.state.positions[..nm]
                .iter()
                .position(|p| p.z < lo || p.z > hi)
            {
                return Err(StepError::Unstable {
                    step,
                    particle,
                    reason: "a particle left the gap through a wall in this step: lower dt, or \
                             stiffen the wall contacts (a wall of spheres needs a contact law; \
                             a flat wall force must be strong enough for the load)",
                });
            }
        }
        if let Some(list) = &self.scratch.neighbours {
            let limit = self.params.max_overlap;
            let before = &self.scratch.snapshot.state.positions;
            if let Some(&(i, j)) = list.pairs().iter().find(|&&(i, j)| {
                self.relative_overlap(&self.state.positions, i as usize, j as usize) > limit
            }) {
                let (i, j) = (i as usize, j as usize);
                // present before the step: the start state, not the step, is at fault
                let was = before.len() == self.state.positions.len()
                    && self.relative_overlap(before, i, j) > limit;
                return Err(StepError::Unstable {
                    step,
                    particle: i,
                    reason: if was {
                        "an overlap above RunParameters::max_overlap was already present before \
                         this step (a scene built or moved with allow_overlap above it): \
                         separate the particles, or raise max_overlap to at least allow_overlap"
                    } else {
                        "an overlap grew past RunParameters::max_overlap in this step: lower dt \
                         or stiffen the contacts"
                    },
                });
            }
        }
        Ok(())
    }
}

/// Relative size of a second difference of a moment history below which the history is
/// taken as smooth whatever its ratio to the first difference.
const JUMP_FLOOR: f64 = 1e-4;

fn copy_into(dst: &mut Vec<DVec3>, src: &[DVec3]) {
    dst.clear();
    dst.extend_from_slice(src);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Material, System, Tanh, MU0};

    /// The predictor extrapolates a smooth moment history quadratically and keeps the last
    /// solution of a particle whose history jumped (in the last step or the one before),
    /// where the quadratic would repeat the jump (weight 3, then 1); a history whose second
    /// difference is below 1e-4 of the moment counts as smooth. Exact values: the
    /// arithmetic is that of the documented formulas, so the tolerance is rounding.
    #[test]
    fn predictor_extrapolates_smooth_histories_and_stops_at_jumps() {
        let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
        let pos: Vec<DVec3> = (0..4)
            .map(|k| DVec3::new(3e-6 * k as f64, 0.0, 0.0))
            .collect();
        let mut sys = System::builder()
            .magnetic_particles(&pos, 1e-6, iron)
            .fluid_volume(1e-15)
            .build()
            .unwrap();
        let m = |t: f64| DVec3::new(0.01 * t + 0.002 * t * t, 0.0, 1.0 + 0.05 * t) * 1e-12;
        let jump = DVec3::new(0.0, 0.3e-12, 0.0);
        // particle 0 smooth at t = 0, 1, 2; particle 1 jumps between t = 1 and 2;
        // particle 2 jumps between t = 0 and 1; particle 3 is at rest up to noise
        // (second difference 3e-5 of the moment, three times the first)
        let rest = DVec3::new(0.0, 0.0, 1e-12);
        let noise = DVec3::new(1e-17, 0.0, 0.0);
        sys.params.moment_predictor = true;
        let d = &mut sys.scratch;
        d.history = 3;
        d.m_prev2 = vec![m(0.0), m(0.0), m(0.0), rest + noise];
        d.m_prev = vec![m(1.0), m(1.0), m(1.0) + jump, rest - noise];
        d.m_last = vec![m(2.0), m(2.0) + jump, m(2.0) + jump, rest];
        sys.predict_moments();
        let got = sys.moments().to_vec();
        // a quadratic in t is extrapolated exactly to t = 3
        assert!(
            (got[0] - m(3.0)).length() <= 1e-15 * m(3.0).length(),
            "{}",
            got[0]
        );
        assert_eq!(got[1], m(2.0) + jump);
        assert_eq!(got[2], m(2.0) + jump);
        let quadratic = 3.0 * (rest - (rest - noise)) + rest + noise;
        assert!(
            (got[3] - quadratic).length() <= 1e-15 * rest.length(),
            "{}",
            got[3]
        );
    }

    /// A law with a tangential part counts its evaluations in the pair's history; a step
    /// that fails and is rolled back restores the history with the rest of the state.
    #[test]
    fn rollback_restores_contact_histories() {
        use crate::force::{ContactHistory, ContactLaw, ContactPair, PairForce};
        #[derive(Debug)]
        struct Counting;
        impl ContactLaw for Counting {
            fn name(&self) -> &'static str {
                "counting"
            }
            fn force(&self, _pair: &ContactPair, history: &mut ContactHistory) -> PairForce {
                history.scalar += 1.0;
                PairForce::default()
            }
            fn stiffness(&self, _r_i: f64, _r_j: f64, _overlap: f64) -> f64 {
                1.0
            }
            fn overlap_at_force(&self, _r_i: f64, _r_j: f64, force: f64) -> f64 {
                force
            }
            fn tangential(&self) -> bool {
                true
            }
        }
        let r = 1e-6;
        let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1.9 * r)];
        let mut sys = System::builder()
            .non_magnetic_particles(&pos, r)
            .contacts(Counting)
            .integrator(crate::VelocityVerlet::new())
            .initial_velocities(&[DVec3::ZERO, DVec3::new(0.0, 0.0, -1.0)])
            .build()
            .unwrap();
        let count = |sys: &System| sys.state.contacts.history(0, 1).map(|h| h.scalar);
        sys.step(1e-9).unwrap();
        // one evaluation before the first step, one after its drift
        assert_eq!(count(&sys), Some(2.0));
        // half a radius in one step: the overlap check fails after the force evaluation
        assert!(matches!(sys.step(0.5 * r), Err(StepError::Unstable { .. })));
        assert_eq!(count(&sys), Some(2.0));
        sys.step(1e-9).unwrap();
        assert_eq!(count(&sys), Some(3.0));
    }
}
