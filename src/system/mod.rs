//! The [`System`]: particles, the applied field, the force fields, the solver and the
//! field method, and every query a user measures (paper Secs. 3-5).
//!
//! ```
//! use mrfluid::glam::DVec3;
//! use mrfluid::{DipoleForce, Material, System, Tanh, MU0};
//! let material = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
//! let positions = vec![DVec3::new(0.0, 0.0, -0.5e-6), DVec3::new(0.0, 0.0, 0.5e-6)];
//! let mut system = System::builder()
//!     .magnetic_particles(&positions, 0.5e-6, material)
//!     .applied_field(DVec3::new(0.0, 0.0, 0.42))
//!     .fluid_volume(1e-15)
//!     .dipoles(DipoleForce::new())
//!     .build()?;
//! let report = system.solve_moments()?;
//! assert!(report.residual <= 1e-8);
//! let m: DVec3 = system.total_moment();
//! let b: DVec3 = system.field_at(DVec3::new(0.0, 0.0, 1e-3));
//! let f: &[DVec3] = system.forces();
//! let f_top = f[0]; // `forces()` borrows the system; copy what you need
//! let mu_r_dif: f64 = system.differential_permeability()?;
//! // A touching pair along the field: M/Ms = 0.54954 each (REFERENCE.md section 2).
//! let ms = 1.709 / MU0;
//! assert!((system.moments()[0].z / mrfluid::consts::sphere_volume(0.5e-6) / ms - 0.54954).abs() < 1e-5);
//! assert!(m.z > 0.0 && b.z > 0.42 && f_top.z > 0.0 && mu_r_dif > 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::convert::Infallible;
use std::ops::ControlFlow;
use std::sync::PoisonError;

use glam::DVec3;

use crate::consts::MU0;
use crate::dipole::dipole_field;
use crate::error::ParameterError;
use crate::field::periodic::{MagneticBoundary, PeriodicSum};
use crate::field::FieldOperator;
use crate::force::ForceContext;
use crate::geometry::SimBox;
use crate::progress::{self, Outcome, Progress};
use crate::solver::{
    self, Iterate, MagneticProblem, SelfConsistentSolver, SolveError, SolveReport,
};

mod builder;
pub mod checkpoint;
mod control;
mod dynamics;
mod energy;
mod params;
mod parts;
mod stress;

pub use builder::{BuildError, FieldMethod, SystemBuilder};
#[cfg(feature = "serde")]
pub use checkpoint::CheckpointError;
pub use checkpoint::{
    AndersonHistory, Checkpoint, PairHistory, PredictorState, RestoreError, SceneFingerprint,
    CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
};
pub use dynamics::{ContactSummary, StepReport, WallReport, Walls};
pub use params::{MomentPolicy, RunParameters};

/// A simulated magnetorheological fluid sample.
///
/// | concern | methods |
/// |---|---|
/// | the scene | [`len`](Self::len), [`n_magnetic`](Self::n_magnetic), [`n_mobile`](Self::n_mobile), [`positions`](Self::positions), [`velocities`](Self::velocities), [`radii`](Self::radii), [`sim_box`](Self::sim_box), [`applied_field`](Self::applied_field), [`fluid_volume`](Self::fluid_volume), [`volume_source`](Self::volume_source) |
/// | changing the scene between steps | [`set_applied_field`](Self::set_applied_field), [`set_wall_velocities`](Self::set_wall_velocities), [`set_drag`](Self::set_drag) (viscosity, fluid flow), [`set_positions`](Self::set_positions), [`set_solver`](Self::set_solver) |
/// | the models | [`magnetic_boundary`](Self::magnetic_boundary), [`field_method_name`](Self::field_method_name), [`solver`](Self::solver), [`integrator`](Self::integrator), [`time_step`](Self::time_step) |
/// | moments | [`solve_moments`](Self::solve_moments), [`moments`](Self::moments), [`particle_magnetization`](Self::particle_magnetization), [`local_field`](Self::local_field), [`reset_moments`](Self::reset_moments), [`last_report`](Self::last_report) |
/// | observables (Eqs. 19-29) | [`total_moment`](Self::total_moment), [`magnetization`](Self::magnetization), [`scaled_magnetization`](Self::scaled_magnetization), [`field_at`](Self::field_at), [`fields_at`](Self::fields_at), [`far_field_fit`](Self::far_field_fit), [`differential_permeability`](Self::differential_permeability), [`low_field_susceptibility`](Self::low_field_susceptibility), [`magnetization_curve`](Self::magnetization_curve), [`magnetization_sweep`](Self::magnetization_sweep), and with progress and stopping [`magnetization_curve_until`](Self::magnetization_curve_until), [`magnetization_sweep_until`](Self::magnetization_sweep_until), [`differential_permeability_until`](Self::differential_permeability_until), [`low_field_susceptibility_until`](Self::low_field_susceptibility_until) |
/// | forces and energies | [`forces`](Self::forces), [`update_forces`](Self::update_forces), [`potential_energy`](Self::potential_energy), [`kinetic_energy`](Self::kinetic_energy), [`magnetic_free_energy`](Self::magnetic_free_energy) (conserved with re-solved moments), [`total_energy`](Self::total_energy), [`torques`](Self::torques), [`rotational_kinetic_energy`](Self::rotational_kinetic_energy) |
/// | dynamics (Eq. 1) | [`angular_velocities`](Self::angular_velocities), [`step`](Self::step), [`run`](Self::run), [`run_until`](Self::run_until), [`time`](Self::time), [`step_count`](Self::step_count), [`contacts`](Self::contacts), [`walls`](Self::walls), [`stress`](Self::stress), [`frame`](Self::frame) |
/// | save and restart | [`checkpoint`](Self::checkpoint), [`restore`](Self::restore) |
///
/// Inside, one struct per concern: the dynamic state (positions, velocities, moments,
/// forces, time), the models (the scene's fixed properties, materials, applied field, box
/// and boundary, the force slots, field operator, solver and integrator), the
/// [`RunParameters`], and scratch (workspaces, neighbour list, predictor history, rollback
/// snapshot). Not `Clone`: the field operator and the user's force fields are trait
/// objects.
#[derive(Debug)]
pub struct System {
    pub(crate) state: parts::State,
    pub(crate) models: parts::Models,
    pub(crate) params: RunParameters,
    pub(crate) scratch: parts::Scratch,
}

/// Tolerance of the tangent (linear) solve behind $\mu_{r,\mathrm{dif}}$: relative residual.
const TANGENT_TOLERANCE: f64 = 1e-11;

/// [`Progress::what`] of the tangent solve.
const TANGENT_WHAT: &str = "tangent solve (GMRES)";

/// One row of [`System::magnetization_sweep`]: a magnetization curve without
/// $\mu_{r,\mathrm{dif}}$. Signs as in [`CurveRow`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnetizationRow {
    /// Applied field magnitude $\mu_0 H_\mathrm{applied}$ \[T\] (signed).
    pub b_applied: f64,
    /// $M_\mathrm{MRF}$ along the sweep direction [A/m] (Eq. 25).
    pub magnetization: f64,
    /// $\lvert\mathbf m_\mathrm{MRF}\rvert/\sum_i V_i M_{S,i}$ (Eq. 27) with the sign of
    /// $\mathbf m_\mathrm{MRF}\cdot\hat{\mathbf e}$.
    pub scaled_magnetization: f64,
    /// Field evaluations of the moment solve.
    pub field_evaluations: usize,
    /// Final relative residual of the moment solve.
    pub residual: f64,
}

/// A least-squares fit of the far field $\lvert\mathbf B(z)-\mathbf B_\mathrm{applied}\rvert =
/// c/z^3$ along a line (Eq. 19) and the moment $m = 2\pi c/\mu_0$ it implies (Eq. 21).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FarFieldFit {
    /// Fitted $c$ [T m³].
    pub c: f64,
    /// $m_\mathrm{MRF} = 2\pi c/\mu_0$ [A m²] (Eq. 21).
    pub moment: f64,
    /// RMS relative deviation of the samples from $c/z^3$.
    pub rms_relative_deviation: f64,
}

/// One row of a magnetization-curve sweep ([`System::magnetization_curve`]). Signs: the
/// magnetization and the scaled magnetization are the components along the sweep's
/// direction, so both change sign with the field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveRow {
    /// Applied field magnitude $\mu_0 H_\mathrm{applied}$ \[T\].
    pub b_applied: f64,
    /// $M_\mathrm{MRF}$ along the applied field [A/m] (Eq. 25).
    pub magnetization: f64,
    /// $\lvert\mathbf m_\mathrm{MRF}\rvert/\sum_i V_i M_{S,i}$ (Eq. 27) with the sign of
    /// $\mathbf m_\mathrm{MRF}\cdot\hat{\mathbf e}$ ($\hat{\mathbf e}$ the sweep direction).
    pub scaled_magnetization: f64,
    /// $\mu_{r,\mathrm{dif}}$ (Eq. 28).
    pub mu_r_dif: f64,
    /// Field evaluations of the moment solve and the tangent solve together.
    pub field_evaluations: usize,
    /// Final relative residual of the moment solve.
    pub residual: f64,
}

impl System {
    /// Starts a [`SystemBuilder`].
    pub fn builder() -> SystemBuilder {
        SystemBuilder::new()
    }

    /// Number of particles, magnetic and not.
    pub fn len(&self) -> usize {
        self.state.positions.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.state.positions.is_empty()
    }

    /// Number of magnetic particles (indices `0..n_magnetic()`).
    pub fn n_magnetic(&self) -> usize {
        self.models.n_magnetic
    }

    /// Particle centres \[m\], magnetic first.
    pub fn positions(&self) -> &[DVec3] {
        &self.state.positions
    }

    /// Particle velocities \[m/s\].
    pub fn velocities(&self) -> &[DVec3] {
        &self.state.velocities
    }

    /// Particle radii \[m\].
    pub fn radii(&self) -> &[f64] {
        &self.models.radii
    }

    /// The simulation box.
    pub fn sim_box(&self) -> &SimBox {
        &self.models.sim_box
    }

    /// The applied field \[T\].
    pub fn applied_field(&self) -> DVec3 {
        self.models.b_applied
    }

    /// Changes the applied field \[T\]; the current moments stay as the warm start of the
    /// next solve.
    ///
    /// # Errors
    /// [`ParameterError::NotFinite`] for a non-finite component (the field is unchanged).
    pub fn set_applied_field(&mut self, b_applied: DVec3) -> Result<(), ParameterError> {
        if !b_applied.is_finite() {
            return Err(ParameterError::NotFinite {
                name: "applied field B_applied [T]",
                value: b_applied.x + b_applied.y + b_applied.z,
            });
        }
        if b_applied != self.models.b_applied {
            self.models.b_applied = b_applied;
            self.state.solved = false;
            self.state.forces_current = false;
        }
        Ok(())
    }

    /// Name of the dipole-sum method in use: `"direct"`, `"fmm"`, or for a periodic
    /// boundary `"slab-pme"`, `"poles-pme"` (fast) and `"slab-ewald"`, `"poles-ewald"` (the
    /// exact reference), or the name of a user's operator.
    pub fn field_method_name(&self) -> &'static str {
        self.models
            .field_op
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .name()
    }

    /// The magnetic boundary of the dipole sums (see [`crate::field::periodic`]).
    pub fn magnetic_boundary(&self) -> MagneticBoundary {
        self.models.magnetic_boundary
    }

    /// The solver settings.
    pub fn solver(&self) -> &SelfConsistentSolver {
        &self.models.solver
    }

    /// Replaces the solver settings.
    pub fn set_solver(&mut self, solver: impl Into<SelfConsistentSolver>) {
        self.models.solver = solver.into();
    }

    /// The fluid volume $V_\mathrm{MRF}$ \[m³\] used by [`magnetization`](Self::magnetization)
    /// and [`differential_permeability`](Self::differential_permeability): the box's, or
    /// the one given to [`SystemBuilder::fluid_volume`]; infinite for an open box without
    /// magnetic particles. [`volume_source`](Self::volume_source) says which; state it
    /// beside every $M_\mathrm{MRF}$ you report.
    pub fn fluid_volume(&self) -> f64 {
        self.models.fluid_volume
    }

    /// Where [`fluid_volume`](Self::fluid_volume) comes from.
    pub fn volume_source(&self) -> VolumeSource {
        self.models.volume_source
    }

    /// The report of the last successful moment solve.
    pub fn last_report(&self) -> Option<&SolveReport> {
        self.state.last_report.as_ref()
    }

    /// Whether the moments are self-consistent for the current positions and field.
    pub fn is_solved(&self) -> bool {
        self.state.solved
    }

    fn problem(&self) -> MagneticProblem<'_> {
        MagneticProblem {
            positions: &self.state.positions[..self.models.n_magnetic],
            volumes: &self.models.volumes,
            species: &self.models.species,
            materials: &self.models.materials,
            b_applied: self.models.b_applied,
        }
    }

    /// Solves the self-consistent moments (Eqs. 7, 8, 10) at the current positions, warm
    /// started from the current moments, then re-evaluates the forces if the system has
    /// force fields.
    ///
    /// # Errors
    /// [`SolveError::NotConverged`] with the report; the moments stay as they were.
    pub fn solve_moments(&mut self) -> Result<SolveReport, SolveError> {
        self.solve_moments_with(|_| {})
    }

    /// As [`solve_moments`](Self::solve_moments), calling `observer` after every iteration.
    ///
    /// # Errors
    /// As [`solve_moments`](Self::solve_moments).
    pub fn solve_moments_with(
        &mut self,
        mut observer: impl FnMut(&Iterate),
    ) -> Result<SolveReport, SolveError> {
        let report = self.solve_magnetic(&mut observer)?;
        if self.models.has_forces() {
            self.compute_forces();
        }
        Ok(report)
    }

    /// Sets all moments to zero, so that the next solve starts cold (the paper's step 1).
    pub fn reset_moments(&mut self) {
        self.state.moments.fill(DVec3::ZERO);
        self.state.dipolar_fields.fill(DVec3::ZERO);
        self.state.solved = false;
        self.state.forces_current = false;
    }

    pub(crate) fn solve_magnetic(
        &mut self,
        observer: &mut dyn FnMut(&Iterate),
    ) -> Result<SolveReport, SolveError> {
        let problem = MagneticProblem {
            positions: &self.state.positions[..self.models.n_magnetic],
            volumes: &self.models.volumes,
            species: &self.models.species,
            materials: &self.models.materials,
            b_applied: self.models.b_applied,
        };
        let report = solver::solve(
            &self.models.solver,
            &problem,
            parts::Models::field_op_mut(&mut self.models.field_op),
            &mut self.state.moments,
            &mut self.state.dipolar_fields,
            &mut self.scratch.ws,
            observer,
        )?;
        self.state.solved = true;
        self.state.forces_current = false;
        self.state.last_report = Some(report.clone());
        Ok(report)
    }

    fn ensure_solved(&mut self) -> Result<(), SolveError> {
        if !self.state.solved {
            self.solve_magnetic(&mut |_| {})?;
        }
        Ok(())
    }

    /// Moments $\mathbf m_i$ [A m²] of the magnetic particles (indices `0..n_magnetic()`).
    pub fn moments(&self) -> &[DVec3] {
        &self.state.moments
    }

    /// Magnetization $\mathbf M_i = \mathbf m_i/V_i$ [A/m] of magnetic particle `i`.
    ///
    /// # Panics
    /// If `i >= n_magnetic()` (an index error, like slice indexing).
    pub fn particle_magnetization(&self, i: usize) -> DVec3 {
        self.state.moments[i] / self.models.volumes[i]
    }

    /// Local field $\mathbf B_{i,\mathrm{ext}}$ \[T\] at magnetic particle `i` (Eq. 7), for the
    /// current moments.
    ///
    /// # Panics
    /// If `i >= n_magnetic()`.
    pub fn local_field(&self, i: usize) -> DVec3 {
        self.models.b_applied + self.state.dipolar_fields[i]
    }

    /// $\mathbf m_\mathrm{MRF} = \sum_i \mathbf m_i$ [A m²] (Eq. 24).
    pub fn total_moment(&self) -> DVec3 {
        self.state.moments.iter().copied().sum()
    }

    /// $\mathbf M_\mathrm{MRF} = \mathbf m_\mathrm{MRF}/V_\mathrm{MRF}$ [A/m] (Eq. 25).
    pub fn magnetization(&self) -> DVec3 {
        self.total_moment() / self.models.fluid_volume
    }

    /// The saturation moment $\sum_i V_i M_{S,i}$ [A m²].
    pub fn saturation_moment(&self) -> f64 {
        self.models
            .volumes
            .iter()
            .zip(&self.models.species)
            .map(|(v, s)| v * self.models.materials[*s as usize].saturation())
            .sum()
    }

    /// $M_\mathrm{MRF}/M_{S,\mathrm{MRF}} = \lvert\mathbf m_\mathrm{MRF}\rvert/\sum_i V_i M_{S,i}$
    /// (Eq. 27); zero for a system without magnetic particles.
    pub fn scaled_magnetization(&self) -> f64 {
        let s = self.saturation_moment();
        if s > 0.0 {
            self.total_moment().length() / s
        } else {
            0.0
        }
    }

    /// Induction $\mathbf B$ \[T\] at `point` \[m\]: the applied field plus the fields of all
    /// magnetic dipoles (Eqs. 7-8), the "measured" field of Sec. 4. Non-finite on a dipole.
    ///
    /// Under a periodic boundary the field includes every image (an operator of the
    /// system's accuracy is prepared for the call; use [`fields_at`](Self::fields_at) for
    /// many points).
    pub fn field_at(&self, point: DVec3) -> DVec3 {
        if let Some(geometry) = self.models.periodicity {
            let op = match self.models.field_accuracy {
                Some(acc) => PeriodicSum::new(geometry, acc),
                None => PeriodicSum::reference(geometry),
            };
            if let Ok(mut op) = op {
                let mut out = [DVec3::ZERO];
                op.field_at_points(
                    &self.state.positions[..self.models.n_magnetic],
                    &self.state.moments,
                    &[point],
                    &mut out,
                );
                return self.models.b_applied + out[0];
            }
        }
        self.state.positions[..self.models.n_magnetic]
            .iter()
            .zip(&self.state.moments)
            .fold(self.models.b_applied, |acc, (r, m)| {
                acc + dipole_field(point - *r, *m)
            })
    }

    /// Fields \[T\] at many `points` \[m\] through the system's field method, into `out`.
    ///
    /// # Errors
    /// [`ParameterError::Malformed`] when `out` and `points` differ in length.
    pub fn fields_at(&self, points: &[DVec3], out: &mut [DVec3]) -> Result<(), ParameterError> {
        if points.len() != out.len() {
            return Err(ParameterError::Malformed {
                name: "fields_at",
                reason: "`out` must have the length of `points`",
            });
        }
        self.models
            .field_op
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .field_at_points(
                &self.state.positions[..self.models.n_magnetic],
                &self.state.moments,
                points,
                out,
            );
        for o in out.iter_mut() {
            *o += self.models.b_applied;
        }
        Ok(())
    }

    /// Fits $\lvert\mathbf B(\mathbf o + z\hat{\mathbf e}) - \mathbf B_\mathrm{applied}\rvert = c/z^3$
    /// (Eq. 19) at the distances `z` \[m\] along the unit direction `direction` from
    /// `origin` \[m\], by least squares in $1/z^3$, and returns $m = 2\pi c/\mu_0$ (Eq. 21).
    /// Along the moment's axis this recovers $\lvert\sum_i\mathbf m_i\rvert$ (Eq. 24) when the
    /// distances are large against the sample.
    ///
    /// # Errors
    /// [`ParameterError::Malformed`] for fewer than two distances or a zero direction;
    /// [`ParameterError::NotPositive`] for a non-positive distance.
    pub fn far_field_fit(
        &self,
        origin: DVec3,
        direction: DVec3,
        distances: &[f64],
    ) -> Result<FarFieldFit, ParameterError> {
        if distances.len() < 2 {
            return Err(ParameterError::Malformed {
                name: "far_field_fit distances",
                reason: "give at least two distances",
            });
        }
        let e = direction.try_normalize().ok_or(ParameterError::Malformed {
            name: "far_field_fit direction",
            reason: "the direction must be a non-zero finite vector",
        })?;
        let mut sxy = 0.0;
        let mut sxx = 0.0;
        let mut samples = Vec::with_capacity(distances.len());
        for &z in distances {
            if !(z > 0.0 && z.is_finite()) {
                return Err(ParameterError::NotPositive {
                    name: "far_field_fit distance [m]",
                    value: z,
                });
            }
            let y = (self.field_at(origin + z * e) - self.models.b_applied).length();
            let x = 1.0 / (z * z * z);
            sxy += x * y;
            sxx += x * x;
            samples.push((x, y));
        }
        let c = sxy / sxx;
        let dev = (samples
            .iter()
            .map(|(x, y)| ((y - c * x) / (c * x)).powi(2))
            .sum::<f64>()
            / samples.len() as f64)
            .sqrt();
        Ok(FarFieldFit {
            c,
            moment: 2.0 * std::f64::consts::PI * c / MU0,
            rms_relative_deviation: dev,
        })
    }

    /// Forces \[N\] on all particles from the system's force fields, for the current state.
    /// Updated by [`solve_moments`](Self::solve_moments), [`update_forces`](Self::update_forces)
    /// and every step. With the overdamped integrator the Stokes drag is not included (it
    /// is the mobility: the drag equals minus these forces). With rigid contacts
    /// ([`crate::Overdamped::rigid`]) the contact part is the constraint force of the last
    /// step's projection ([`constraint_forces`](Self::constraint_forces)).
    pub fn forces(&self) -> &[DVec3] {
        &self.state.forces
    }

    /// Re-solves the moments if needed and re-evaluates all forces.
    ///
    /// # Errors
    /// [`SolveError`] if a force needs moments and the solve fails.
    pub fn update_forces(&mut self) -> Result<&[DVec3], SolveError> {
        if self.models.needs_moments {
            self.ensure_solved()?;
        }
        self.compute_forces();
        Ok(&self.state.forces)
    }

    /// Sum of the potential energies \[J\] of the forces that have one, not re-solving
    /// anything: the *fixed-moment* dipole energy $\sum_{i<j} E_{ij}$ (Eq. 2) of the current
    /// moments, $-\frac12\sum_i\mathbf m_i\cdot\mathbf B_{i,\mathrm{dip}}$ through the field
    /// operator (images included; only with a dipole slot), plus the elastic energy of the
    /// contact law, plus the energies of the user's force fields that report one.
    ///
    /// Which energy is conserved: `kinetic_energy() + potential_energy()` is conserved by
    /// dynamics with the moments held fixed (a [`MomentPolicy`] between re-solves). When
    /// the moments are re-solved every step, the conserved energy is
    /// [`total_energy`](Self::total_energy), built on the
    /// [`magnetic_free_energy`](Self::magnetic_free_energy) of the induced moments, which
    /// adds their internal energy and their energy in the applied field; this sum drifts
    /// instead (`magnetic_free_energy` derives both).
    #[must_use]
    pub fn potential_energy(&self) -> f64 {
        self.energy_terms(true)
    }

    /// Evaluates every force of the current state into `state.forces`: the dipole slot, the
    /// contact law, the drag (not under an overdamped integrator, where it is the
    /// mobility), then the user's force fields, in that order.
    pub(crate) fn compute_forces(&mut self) {
        self.compute_forces_after_solve(false);
    }

    /// [`compute_forces`](Self::compute_forces); with `solved_forces` the dipole forces are
    /// those the moment solve just computed with its last field evaluation (the solver's
    /// `forces_ready`: bitwise the forces a new evaluation would give, since every field
    /// method returns the same fields with and without forces, `tests/field_consistency.rs`).
    pub(crate) fn compute_forces_after_solve(&mut self, solved_forces: bool) {
        let (st, m) = (&mut self.state, &mut self.models);
        st.forces.fill(DVec3::ZERO);
        let mut ctx = ForceContext::new(&st.positions, &st.velocities, &m.radii)
            .with_angular_velocities(&st.angular_velocities)
            .with_inverse_masses(&m.inv_mass_all)
            .with_moments(&st.moments, parts::Models::field_op_mut(&mut m.field_op))
            .with_box(&m.sim_box)
            .with_mobile(m.n_mobile)
            .with_time(st.time);
        if let Some(list) = &self.scratch.neighbours {
            ctx = ctx.with_neighbours(list);
        }
        if let Some(d) = &mut m.dipoles {
            let solved = &self.scratch.ws.forces;
            if solved_forces && solved.len() == m.n_magnetic {
                for (f, df) in st.forces.iter_mut().zip(solved) {
                    *f += *df;
                }
            } else {
                d.add_forces(&mut ctx, &mut st.forces);
            }
        }
        st.torques.fill(DVec3::ZERO);
        let rigid = m.integrator.rigid_contacts().is_some();
        if rigid {
            // the contacts are constraints: their force is the last projection's
            for (f, c) in st.forces.iter_mut().zip(&self.scratch.constraint_forces) {
                *f += *c;
            }
        } else if let Some(law) = &m.contacts {
            law.evaluate(&ctx, &mut st.forces, &mut st.contacts);
            if law.tangential() {
                for (t, c) in st.torques.iter_mut().zip(st.contacts.torques()) {
                    *t += *c;
                }
            }
        }
        if let Some(drag) = &m.drag {
            if !m.integrator.is_overdamped() {
                drag.add_forces(&ctx, &mut st.forces);
                if !m.rotational_drag_coefficient.is_empty() {
                    drag.add_torques(&ctx, &mut st.torques);
                }
            }
        }
        for f in &mut m.user_forces {
            f.add_forces(&mut ctx, &mut st.forces);
        }
        st.forces_current = true;
    }

    /// Solves the tangent problem $(I - J T)\\,\delta\mathbf m = J\\,\hat{\mathbf e}$ for the
    /// moment response to a unit change of the applied field along `e`; `at_zero` uses the
    /// zero-field Jacobian $J_i = V_i\chi_{\mathrm{part},i}/\mu_0\\, I$. `observer` sees every
    /// GMRES product; a stop changes nothing (the Krylov workspace is scratch).
    fn tangent_response<B>(
        &mut self,
        e: DVec3,
        at_zero: bool,
        observer: &mut dyn FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<(f64, usize), B>, SolveError> {
        let mut ws = std::mem::take(&mut self.scratch.gmres_ws);
        let result = self.tangent_solve(e, at_zero, &mut ws, observer);
        self.scratch.gmres_ws = ws;
        result
    }

    /// [`tangent_response`](Self::tangent_response) with the Krylov workspace `ws`; a query
    /// (the field operator through its lock).
    fn tangent_solve<B>(
        &self,
        e: DVec3,
        at_zero: bool,
        ws: &mut solver::GmresWorkspace,
        observer: &mut dyn FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<(f64, usize), B>, SolveError> {
        let n = self.models.n_magnetic;
        if n == 0 {
            return Ok(Outcome::Finished((0.0, 0)));
        }
        let mut jac = Vec::with_capacity(n);
        if at_zero {
            let zero = MagneticProblem {
                b_applied: DVec3::ZERO,
                ..self.problem()
            };
            zero.jacobians(&vec![DVec3::ZERO; n], &mut jac);
        } else {
            self.problem()
                .jacobians(&self.state.dipolar_fields, &mut jac);
        }
        let rhs: Vec<DVec3> = jac.iter().map(|j| j.apply(e)).collect();
        let mut x = rhs.clone();
        let positions = &self.state.positions[..n];
        let mut op = self
            .models
            .field_op
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let mut fields = vec![DVec3::ZERO; n];
        let mut evals = 0usize;
        let mut matvec = |v: &[DVec3], out: &mut [DVec3]| {
            op.fields(positions, v, &mut fields);
            evals += 1;
            for i in 0..v.len() {
                out[i] = v[i] - jac[i].apply(fields[i]);
            }
        };
        let mut stop = None;
        let mut observe = |matvecs: usize, residual: f64| {
            let progress = Progress::iterative(TANGENT_WHAT, matvecs as u64, residual);
            match observer(&progress) {
                ControlFlow::Continue(()) => ControlFlow::Continue(()),
                ControlFlow::Break(b) => {
                    stop = Some(b);
                    ControlFlow::Break(())
                }
            }
        };
        let out = solver::gmres(
            &mut matvec,
            &rhs,
            &mut x,
            TANGENT_TOLERANCE,
            40,
            400,
            ws,
            &mut observe,
        );
        if let Some(value) = stop {
            return Ok(Outcome::Stopped { partial: (), value });
        }
        if !out.converged {
            return Err(SolveError::NotConverged {
                report: Box::new(SolveReport {
                    method: "gmres",
                    iterations: out.matvecs,
                    field_evaluations: evals,
                    residual: out.residual,
                    max_step: f64::NAN,
                    stop: if out.residual.is_finite() {
                        solver::StopReason::MaxIterations
                    } else {
                        solver::StopReason::NonFinite
                    },
                }),
            });
        }
        let dm: DVec3 = x.iter().copied().sum();
        Ok(Outcome::Finished((
            MU0 * e.dot(dm) / self.models.fluid_volume,
            evals,
        )))
    }

    fn applied_direction(&self) -> DVec3 {
        self.models.b_applied.try_normalize().unwrap_or(DVec3::Z)
    }

    /// $\mu_{r,\mathrm{dif}} = 1 + \mu_0\\,\mathrm dM_\mathrm{MRF}/\mathrm dB_\mathrm{applied}$ (Eq. 28)
    /// at fixed positions, for the component of $\mathbf M_\mathrm{MRF}$ along the applied
    /// field ($\hat z$ at zero field). Computed exactly by solving the tangent
    /// self-consistent problem $(I - J T)\\,\delta\mathbf m = J\hat{\mathbf e}$ with GMRES, $J$
    /// the per-particle Jacobian of Eq. 10 and $T$ the dipole field operator - not by finite
    /// differences. Solves the moments first if needed.
    ///
    /// # Errors
    /// [`SolveError::NotConverged`] if the moment solve or the tangent solve fails.
    pub fn differential_permeability(&mut self) -> Result<f64, SolveError> {
        Ok(self
            .differential_permeability_until(progress::never::<Infallible>)?
            .into_finished())
    }

    /// As [`differential_permeability`](Self::differential_permeability), calling
    /// `observer` after every matrix-vector product of the GMRES tangent solve with
    /// [`Progress`] `{ what: "tangent solve (GMRES)", done: products so far, total: None,
    /// residual: Some(relative residual) }` (the solve ends at a relative residual of
    /// $10^{-11}$, at most 400 products). `ControlFlow::Break(value)` stops the solve and
    /// returns [`Outcome::Stopped`] with `value`; nothing of the system changes (moments,
    /// dipolar fields, forces and [`last_report`](Self::last_report) are those before the
    /// call, as the tangent solve only reads them). The moment solve that runs first if the
    /// moments are not solved is not observed (observe it with
    /// [`solve_moments_with`](Self::solve_moments_with)).
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// use mrfluid::prelude::*;
    /// use mrfluid::progress::Outcome;
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1e-6), DVec3::new(0.0, 1e-6, 0.0)];
    /// let mut sys = System::builder()
    ///     .magnetic_particles(&pos, 0.5e-6, iron)
    ///     .applied_field(DVec3::new(0.0, 0.0, 0.1))
    ///     .fluid_volume(1e-17)
    ///     .build()?;
    /// sys.solve_moments()?;
    /// let mut products = 0;
    /// let out = sys.differential_permeability_until(|p| {
    ///     products = p.done;
    ///     ControlFlow::<()>::Continue(())
    /// })?;
    /// assert_eq!(out, Outcome::Finished(sys.differential_permeability()?));
    /// assert!(products > 1);
    /// // stopping after the first product gives no value and changes nothing
    /// let out = sys.differential_permeability_until(|_| ControlFlow::Break("enough"));
    /// assert_eq!(out?, Outcome::Stopped { partial: (), value: "enough" });
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// As [`differential_permeability`](Self::differential_permeability).
    pub fn differential_permeability_until<B>(
        &mut self,
        mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<f64, B>, SolveError> {
        self.ensure_solved()?;
        let e = self.applied_direction();
        Ok(match self.tangent_response(e, false, &mut observer)? {
            Outcome::Finished((d, _)) => Outcome::Finished(1.0 + d),
            Outcome::Stopped { value, .. } => Outcome::Stopped { partial: (), value },
        })
    }

    /// The low-field susceptibility $\chi_\mathrm{MRF} = \mu_{r,\mathrm{dif}}(0) - 1$ (Eq. 29),
    /// from the zero-field tangent problem along the applied-field direction ($\hat z$ if
    /// zero); independent of the current field and moments.
    ///
    /// # Errors
    /// [`SolveError::NotConverged`] if the tangent solve fails.
    pub fn low_field_susceptibility(&self) -> Result<f64, SolveError> {
        Ok(self
            .low_field_susceptibility_until(progress::never::<Infallible>)?
            .into_finished())
    }

    /// As [`low_field_susceptibility`](Self::low_field_susceptibility), calling `observer`
    /// after every GMRES product of the zero-field tangent solve, as
    /// [`differential_permeability_until`](Self::differential_permeability_until) does; a
    /// stop returns [`Outcome::Stopped`]. A query: nothing in the system changes either way.
    ///
    /// # Errors
    /// As [`low_field_susceptibility`](Self::low_field_susceptibility).
    pub fn low_field_susceptibility_until<B>(
        &self,
        mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<f64, B>, SolveError> {
        let e = self.applied_direction();
        let mut ws = solver::GmresWorkspace::default();
        Ok(match self.tangent_solve(e, true, &mut ws, &mut observer)? {
            Outcome::Finished((chi, _)) => Outcome::Finished(chi),
            Outcome::Stopped { value, .. } => Outcome::Stopped { partial: (), value },
        })
    }

    /// Sweeps the applied field along the unit `direction` over `magnitudes` \[T\],
    /// warm-starting each solve from the previous one, and returns one row per field. The
    /// system is left at the last field.
    ///
    /// # Errors
    /// [`ParameterError`] (as [`SolveError`] cannot carry it, a zero or non-finite
    /// `direction` or magnitude is reported through [`SweepError`]); [`SolveError`] if a solve
    /// fails.
    pub fn magnetization_curve(
        &mut self,
        direction: DVec3,
        magnitudes: &[f64],
    ) -> Result<Vec<CurveRow>, SweepError> {
        Ok(self
            .magnetization_curve_until(direction, magnitudes, |_, _| {
                ControlFlow::<Infallible>::Continue(())
            })?
            .into_finished())
    }

    /// As [`magnetization_curve`](Self::magnetization_curve), calling `observer` after
    /// every finished field with [`Progress`] `{ what: "magnetization curve", done: rows
    /// finished, total: Some(magnitudes.len()) }` and the row just finished.
    /// `ControlFlow::Break(value)` after row $k$ stops the sweep and returns
    /// [`Outcome::Stopped`] with the $k$ rows as `partial` and `value` unchanged; the system
    /// is then left at the $k$-th field with the moments of that field's solve, exactly as a
    /// sweep of the first $k$ fields leaves it. Without a stop the rows equal
    /// [`magnetization_curve`](Self::magnetization_curve)'s bit for bit.
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// use mrfluid::prelude::*;
    /// use mrfluid::progress::Outcome;
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1e-6)];
    /// let mut sys = System::builder()
    ///     .magnetic_particles(&pos, 0.5e-6, iron)
    ///     .fluid_volume(1e-17)
    ///     .build()?;
    /// let fields = [0.1, 0.2, 0.3, 0.4];
    /// // stop once mu_r,dif falls below that of the first row
    /// let mut first = None;
    /// let out = sys.magnetization_curve_until(DVec3::Z, &fields, |p, row| {
    ///     let mu0 = *first.get_or_insert(row.mu_r_dif);
    ///     if row.mu_r_dif < mu0 { ControlFlow::Break(p.done) } else { ControlFlow::Continue(()) }
    /// })?;
    /// let Outcome::Stopped { partial, value } = out else { panic!("mu_r,dif falls") };
    /// assert_eq!((partial.len(), value), (2, 2));
    /// assert_eq!(sys.applied_field(), DVec3::new(0.0, 0.0, 0.2)); // at the last finished field
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// As [`magnetization_curve`](Self::magnetization_curve).
    pub fn magnetization_curve_until<B>(
        &mut self,
        direction: DVec3,
        magnitudes: &[f64],
        mut observer: impl FnMut(&Progress, &CurveRow) -> ControlFlow<B>,
    ) -> Result<Outcome<Vec<CurveRow>, B, Vec<CurveRow>>, SweepError> {
        let total = magnitudes.len() as u64;
        let mut rows = Vec::with_capacity(magnitudes.len());
        let stop = self.sweep(direction, magnitudes, |sys, e, row| {
            let dir = if row.b_applied == 0.0 {
                e
            } else {
                sys.applied_direction()
            };
            let (d, evals) = sys
                .tangent_response(dir, false, &mut progress::never::<Infallible>)?
                .into_finished();
            let row = CurveRow {
                b_applied: row.b_applied,
                magnetization: row.magnetization,
                scaled_magnetization: row.scaled_magnetization,
                mu_r_dif: 1.0 + d,
                field_evaluations: row.field_evaluations + evals,
                residual: row.residual,
            };
            rows.push(row);
            let progress = Progress::counted("magnetization curve", rows.len() as u64, total);
            Ok(observer(&progress, &row))
        })?;
        Ok(match stop {
            None => Outcome::Finished(rows),
            Some(value) => Outcome::Stopped {
                partial: rows,
                value,
            },
        })
    }

    /// As [`magnetization_curve`](Self::magnetization_curve) without the differential
    /// permeability: only the moment solves, which is what a sweep of $M(H)$ costs (the
    /// tangent solve behind $\mu_{r,\mathrm{dif}}$ is most of a curve's cost). The rows'
    /// values equal the curve's bit for bit (the same solves, warm-started the same way).
    ///
    /// # Errors
    /// As [`magnetization_curve`](Self::magnetization_curve).
    pub fn magnetization_sweep(
        &mut self,
        direction: DVec3,
        magnitudes: &[f64],
    ) -> Result<Vec<MagnetizationRow>, SweepError> {
        Ok(self
            .magnetization_sweep_until(direction, magnitudes, |_, _| {
                ControlFlow::<Infallible>::Continue(())
            })?
            .into_finished())
    }

    /// As [`magnetization_sweep`](Self::magnetization_sweep) with an observer, as
    /// [`magnetization_curve_until`](Self::magnetization_curve_until) (`what:
    /// "magnetization sweep"`): a stop after row $k$ returns the $k$ rows and leaves the
    /// system at the $k$-th field.
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// use mrfluid::prelude::*;
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let mut sys = System::builder()
    ///     .magnetic_particles(&[DVec3::ZERO], 0.5e-6, iron)
    ///     .fluid_volume(1e-17)
    ///     .build()?;
    /// let mut seen = Vec::new();
    /// let out = sys.magnetization_sweep_until(DVec3::Z, &[0.1, 0.2, 0.3], |p, row| {
    ///     seen.push((p.done, p.total, row.b_applied));
    ///     ControlFlow::<()>::Continue(())
    /// })?;
    /// assert_eq!(seen, [(1, Some(3), 0.1), (2, Some(3), 0.2), (3, Some(3), 0.3)]);
    /// assert_eq!(out.finished().map(|rows| rows.len()), Some(3));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// As [`magnetization_curve`](Self::magnetization_curve).
    pub fn magnetization_sweep_until<B>(
        &mut self,
        direction: DVec3,
        magnitudes: &[f64],
        mut observer: impl FnMut(&Progress, &MagnetizationRow) -> ControlFlow<B>,
    ) -> Result<Outcome<Vec<MagnetizationRow>, B, Vec<MagnetizationRow>>, SweepError> {
        let total = magnitudes.len() as u64;
        let mut rows = Vec::with_capacity(magnitudes.len());
        let stop = self.sweep(direction, magnitudes, |_, _, row| {
            rows.push(row);
            let progress = Progress::counted("magnetization sweep", rows.len() as u64, total);
            Ok(observer(&progress, &row))
        })?;
        Ok(match stop {
            None => Outcome::Finished(rows),
            Some(value) => Outcome::Stopped {
                partial: rows,
                value,
            },
        })
    }

    /// The loop of the sweeps: set the field, solve warm, hand the row to `each`; stops
    /// (returning the break value) when `each` breaks.
    fn sweep<B>(
        &mut self,
        direction: DVec3,
        magnitudes: &[f64],
        mut each: impl FnMut(&mut Self, DVec3, MagnetizationRow) -> Result<ControlFlow<B>, SolveError>,
    ) -> Result<Option<B>, SweepError> {
        let e =
            direction
                .try_normalize()
                .ok_or(SweepError::Parameter(ParameterError::Malformed {
                    name: "magnetization_curve direction",
                    reason: "the direction must be a non-zero finite vector",
                }))?;
        if let Some(&b) = magnitudes.iter().find(|b| !b.is_finite()) {
            return Err(SweepError::Parameter(ParameterError::NotFinite {
                name: "applied field magnitude [T]",
                value: b,
            }));
        }
        for &b in magnitudes {
            self.set_applied_field(e * b)
                .map_err(SweepError::Parameter)?;
            let report = self.solve_magnetic(&mut |_| {})?;
            let saturation = self.saturation_moment();
            let row = MagnetizationRow {
                b_applied: b,
                magnetization: self.magnetization().dot(e),
                // |m| / m_S (Eq. 27) with the sign of m . e
                scaled_magnetization: if saturation > 0.0 {
                    let m = self.total_moment();
                    (m.length() / saturation).copysign(m.dot(e))
                } else {
                    0.0
                },
                field_evaluations: report.field_evaluations,
                residual: report.residual,
            };
            if let ControlFlow::Break(value) = each(self, e, row)? {
                return Ok(Some(value));
            }
        }
        Ok(None)
    }
}

/// Where a system's fluid volume $V_\mathrm{MRF}$ (Eq. 25) comes from
/// ([`System::volume_source`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum VolumeSource {
    /// The box: $L_x L_y (z_\mathrm{hi} - z_\mathrm{lo})$ of a periodic gap or a fully
    /// periodic box.
    Box,
    /// Given by the user ([`SystemBuilder::fluid_volume`]).
    Given,
    /// An open box without magnetic particles: the volume is unbounded and
    /// $\mathbf M_\mathrm{MRF} = 0$.
    Unbounded,
}

impl std::fmt::Display for VolumeSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Box => "the box",
            Self::Given => "given",
            Self::Unbounded => "unbounded (open box, no magnetic particles)",
        })
    }
}

/// Why a magnetization-curve sweep failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A sweep parameter was rejected.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// A solve failed.
    #[error(transparent)]
    Solve(#[from] SolveError),
}
