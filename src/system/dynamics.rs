//! Time stepping of the [`System`] (paper Sec. 2, Eq. 1): the integrators, the moment
//! update policy with a predictor, contact neighbour lists, moving walls, and rollback on
//! instability.

use glam::DVec3;

use super::System;
use crate::error::StepError;
use crate::integrate::{check_finite, overdamped_drift, verlet_drift, verlet_kick, Integrator};
use crate::io::Frame;

/// When the self-consistent moments are re-solved during dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum MomentPolicy {
    /// Every step, warm-started (default).
    #[default]
    EveryStep,
    /// Every `k` steps; in between the moments are held fixed.
    EveryKSteps(u32),
    /// When the largest displacement of a magnetic particle since the last solve exceeds
    /// this distance \[m\].
    Displacement(f64),
}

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
}

/// Saved state for rollback.
#[derive(Debug, Clone, Default)]
pub(crate) struct Snapshot {
    positions: Vec<DVec3>,
    velocities: Vec<DVec3>,
    forces: Vec<DVec3>,
    moments: Vec<DVec3>,
    dipolar_fields: Vec<DVec3>,
    m_last: Vec<DVec3>,
    m_prev: Vec<DVec3>,
    m_prev2: Vec<DVec3>,
    at_solve: Vec<DVec3>,
    time: f64,
    step: u64,
    solved: bool,
    forces_current: bool,
    since_solve: u32,
    history: u8,
}

impl System {
    /// Advances the system by one time step `dt` \[s\].
    ///
    /// **Velocity Verlet** (Newton's Eq. 1 with all forces, drag included):
    /// $\mathbf v \mathrel{+}= \tfrac{\Delta t}{2m}\mathbf F$, $\mathbf r \mathrel{+}= \Delta t\\,\mathbf v$,
    /// new moments and forces, $\mathbf v \mathrel{+}= \tfrac{\Delta t}{2m}\mathbf F$.
    /// **Overdamped**: $\mathbf v = \mathbf v_\mathrm{fluid} + \mathbf F/(6\pi\eta R)$ with
    /// $\mathbf F$ all forces but the Stokes drag, $\mathbf r \mathrel{+}= \Delta t\\,\mathbf v$.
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
        if self.dyn_.check_time_step && self.b_applied != self.dyn_.time_step_field {
            self.refresh_time_step();
        }
        if let Some(ts) = &self.dyn_.time_step {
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
    /// `observe_every` steps (builder setting, default 1).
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
            if self.dyn_.step.is_multiple_of(self.dyn_.observe_every) {
                observer(self);
            }
        }
        Ok(())
    }

    /// Simulation time \[s\].
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.dyn_.step
    }

    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.dyn_.integrator
    }

    /// Kinetic energy $\sum_i \tfrac12 m_i v_i^2$ \[J\] of the mobile particles.
    pub fn kinetic_energy(&self) -> f64 {
        self.velocities[..self.n_mobile]
            .iter()
            .zip(&self.dyn_.inv_mass)
            .map(|(v, w)| 0.5 * v.length_squared() / w)
            .sum()
    }

    /// Number of touching or overlapping pairs and the largest overlap relative to the
    /// smaller radius of its pair, from the contact neighbour list (zeros when the scene has
    /// no contact force).
    pub fn contacts(&self) -> (usize, f64) {
        let Some(list) = &self.dyn_.neighbours else {
            return (0, 0.0);
        };
        let mut count = 0;
        let mut worst = 0.0f64;
        for (_, rel) in self.relative_overlaps(list).filter(|(_, rel)| *rel > 0.0) {
            count += 1;
            worst = worst.max(rel);
        }
        (count, worst)
    }

    /// Total force \[N\] that the other particles exert on the lower and the upper wall.
    pub fn wall_forces(&self) -> (DVec3, DVec3) {
        let sum =
            |r: &std::ops::Range<usize>| self.forces[r.clone()].iter().copied().sum::<DVec3>();
        (sum(&self.dyn_.lower_wall), sum(&self.dyn_.upper_wall))
    }

    /// Stress \[Pa\] on the lower and the upper wall: wall force divided by the wall area
    /// $L_x L_y$; `z` is the normal stress, `x` and `y` the shear stresses. Zero without walls.
    pub fn wall_stresses(&self) -> (DVec3, DVec3) {
        match self.sim_box.wall_area() {
            Some(a) if !self.dyn_.lower_wall.is_empty() => {
                let (lo, hi) = self.wall_forces();
                (lo / a, hi / a)
            }
            _ => (DVec3::ZERO, DVec3::ZERO),
        }
    }

    /// Index ranges of the lower and the upper wall particles.
    pub fn wall_ranges(&self) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        (self.dyn_.lower_wall.clone(), self.dyn_.upper_wall.clone())
    }

    /// Number of mobile (integrated) particles; they come first, walls last.
    pub fn n_mobile(&self) -> usize {
        self.n_mobile
    }

    /// A view of the current state for the writers in [`crate::io`]; wall particles are
    /// marked fixed (label `W`).
    pub fn frame(&self) -> Frame<'_> {
        Frame::new(&self.positions, &self.radii)
            .with_mobile(self.n_mobile)
            .with_moments(&self.moments)
            .with_velocities(&self.velocities)
            .with_forces(&self.forces)
            .with_time(self.time)
            .with_box(&self.sim_box)
    }

    /// Re-estimates the stability limit for the current applied field (the dipole force
    /// scale depends on it), after [`System::set_applied_field`].
    fn refresh_time_step(&mut self) {
        let nm = self.n_mobile;
        let d = &self.dyn_;
        let time_step = if nm > 0 {
            super::builder::estimate_time_step(
                &self.radii[..nm],
                &self.materials,
                &self.species,
                self.b_applied,
                d.density,
                d.hertz.as_ref(),
                d.drag.as_ref(),
                d.has_dipole_force,
                d.integrator,
            )
        } else {
            None
        };
        self.dyn_.time_step = time_step;
        self.dyn_.time_step_field = self.b_applied;
    }

    fn save_snapshot(&mut self) {
        let s = &mut self.dyn_.snapshot;
        copy_into(&mut s.positions, &self.positions);
        copy_into(&mut s.velocities, &self.velocities);
        copy_into(&mut s.forces, &self.forces);
        copy_into(&mut s.moments, &self.moments);
        copy_into(&mut s.dipolar_fields, &self.dipolar_fields);
        copy_into(&mut s.m_last, &self.dyn_.m_last);
        copy_into(&mut s.m_prev, &self.dyn_.m_prev);
        copy_into(&mut s.m_prev2, &self.dyn_.m_prev2);
        copy_into(&mut s.at_solve, &self.dyn_.at_solve);
        s.time = self.time;
        s.step = self.dyn_.step;
        s.solved = self.solved;
        s.forces_current = self.forces_current;
        s.since_solve = self.dyn_.since_solve;
        s.history = self.dyn_.history;
    }

    fn restore_snapshot(&mut self) {
        let s = &self.dyn_.snapshot;
        self.positions.copy_from_slice(&s.positions);
        self.velocities.copy_from_slice(&s.velocities);
        self.forces.copy_from_slice(&s.forces);
        self.moments.copy_from_slice(&s.moments);
        self.dipolar_fields.copy_from_slice(&s.dipolar_fields);
        copy_into(&mut self.dyn_.m_last, &s.m_last);
        copy_into(&mut self.dyn_.m_prev, &s.m_prev);
        copy_into(&mut self.dyn_.m_prev2, &s.m_prev2);
        copy_into(&mut self.dyn_.at_solve, &s.at_solve);
        self.time = s.time;
        self.dyn_.step = s.step;
        self.solved = s.solved;
        self.forces_current = s.forces_current;
        self.dyn_.since_solve = s.since_solve;
        self.dyn_.history = s.history;
        if let Some(list) = &mut self.dyn_.neighbours {
            list.rebuild(&self.positions, &self.radii, self.n_mobile, &self.sim_box);
        }
        // The failed step's solve overwrote part of the Anderson history that the next
        // dynamics solve would reuse; start the next one without it. (The restored state is
        // bitwise the last good one; the continuation differs from an uninterrupted run only
        // within the solver tolerance.)
        self.ws.reset_history();
    }

    /// Solves the moments (if the scene needs them and they are stale) and evaluates the
    /// forces of the current configuration. Returns the field evaluations spent.
    pub(crate) fn prepare_forces(&mut self) -> Result<usize, StepError> {
        let mut evals = 0;
        if self.dyn_.needs_moments && !self.solved {
            evals += self.solve_magnetic(&mut |_| {})?.field_evaluations;
            self.after_solve();
        }
        if let Some(list) = &mut self.dyn_.neighbours {
            list.update(&self.positions, &self.radii, self.n_mobile, &self.sim_box);
        }
        self.compute_forces();
        Ok(evals + self.dipole_force_evals())
    }

    fn dipole_force_evals(&self) -> usize {
        usize::from(self.dyn_.has_dipole_force && self.n_magnetic > 1)
    }

    /// Bookkeeping after a successful moment solve during dynamics: the history of the
    /// predictor and the positions of the last solve.
    pub(crate) fn after_solve(&mut self) {
        let d = &mut self.dyn_;
        if d.predictor {
            // Rotate m_{n-2} <- m_{n-1} <- m_n <- the new solution.
            std::mem::swap(&mut d.m_prev2, &mut d.m_prev);
            std::mem::swap(&mut d.m_prev, &mut d.m_last);
            copy_into(&mut d.m_last, &self.moments);
            d.history = (d.history + 1).min(3);
        }
        copy_into(&mut d.at_solve, &self.positions[..self.n_magnetic]);
        d.since_solve = 0;
    }

    fn moments_due(&self) -> bool {
        let d = &self.dyn_;
        match d.policy {
            MomentPolicy::EveryStep => true,
            MomentPolicy::EveryKSteps(k) => d.since_solve + 1 >= k.max(1),
            MomentPolicy::Displacement(limit) => {
                d.at_solve.len() != self.n_magnetic
                    || self.positions[..self.n_magnetic]
                        .iter()
                        .zip(&d.at_solve)
                        .any(|(p, q)| self.sim_box.minimum_image(*p - *q).length() > limit)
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
        let d = &self.dyn_;
        let n = self.moments.len();
        if !d.predictor || d.history < 2 || d.m_prev.len() != n || d.m_last.len() != n {
            return;
        }
        if d.history >= 3 && d.m_prev2.len() == n {
            for i in 0..n {
                let d1 = d.m_last[i] - d.m_prev[i];
                let d2 = d1 - (d.m_prev[i] - d.m_prev2[i]);
                let d2_sq = d2.length_squared();
                let smooth = d2_sq <= 0.25 * d1.length_squared()
                    || d2_sq <= JUMP_FLOOR * JUMP_FLOOR * d.m_last[i].length_squared();
                self.moments[i] = if smooth {
                    3.0 * d1 + d.m_prev2[i]
                } else {
                    d.m_last[i]
                };
            }
        } else {
            for i in 0..n {
                self.moments[i] = 2.0 * d.m_last[i] - d.m_prev[i];
            }
        }
    }

    fn advance(&mut self, dt: f64) -> Result<StepReport, StepError> {
        let mut evals = 0usize;
        if !self.forces_current {
            evals += self.prepare_forces()?;
        }
        let nm = self.n_mobile;
        match self.dyn_.integrator {
            Integrator::VelocityVerlet(_) => {
                verlet_drift(
                    &mut self.positions[..nm],
                    &mut self.velocities[..nm],
                    &self.forces[..nm],
                    &self.dyn_.inv_mass,
                    dt,
                );
            }
            Integrator::Overdamped(_) => {
                let drag = self
                    .dyn_
                    .drag
                    .as_ref()
                    .expect("overdamped systems have a drag (checked at build)");
                drag.fluid_velocities(
                    &self.positions[..nm],
                    self.time,
                    &mut self.dyn_.fluid_velocity,
                );
                overdamped_drift(
                    &mut self.positions[..nm],
                    &mut self.velocities[..nm],
                    &self.forces[..nm],
                    &self.dyn_.fluid_velocity,
                    &self.dyn_.drag_coefficient,
                    dt,
                );
            }
        }
        for i in nm..self.positions.len() {
            let v = self.dyn_.prescribed[i - nm];
            self.velocities[i] = v;
            self.positions[i] += dt * v;
        }
        self.sim_box.wrap_all(&mut self.positions);
        self.time += dt;
        self.dyn_.step += 1;
        self.solved = false;
        self.forces_current = false;
        // Moments by policy.
        let mut moments_solved = false;
        if self.dyn_.needs_moments && self.n_magnetic > 0 {
            if self.moments_due() {
                self.predict_moments();
                self.ws.keep_history = self.dyn_.predictor;
                let result = self.solve_magnetic(&mut |_| {});
                self.ws.keep_history = false;
                let report = result?;
                evals += report.field_evaluations;
                self.after_solve();
                moments_solved = true;
            } else {
                self.dyn_.since_solve += 1;
                // Held moments: the dipolar fields are stale but forces use the moments.
                self.solved = true;
            }
        }
        let rebuilt = match &mut self.dyn_.neighbours {
            Some(list) => list.update(&self.positions, &self.radii, self.n_mobile, &self.sim_box),
            None => false,
        };
        self.compute_forces();
        evals += self.dipole_force_evals();
        if let Integrator::VelocityVerlet(_) = self.dyn_.integrator {
            verlet_kick(
                &mut self.velocities[..nm],
                &self.forces[..nm],
                &self.dyn_.inv_mass,
                dt,
            );
        }
        self.check_state()?;
        Ok(StepReport {
            step: self.dyn_.step,
            time: self.time,
            field_evaluations: evals,
            moments_solved,
            neighbours_rebuilt: rebuilt,
        })
    }

    /// Overlap $\xi_{ij}/\min(R_i, R_j)$ (negative for a gap) of every candidate pair of the
    /// neighbour list, as (first particle of the pair, relative overlap).
    fn relative_overlaps<'a>(
        &'a self,
        list: &'a crate::neighbour::NeighbourList,
    ) -> impl Iterator<Item = (usize, f64)> + 'a {
        list.pairs().iter().map(move |&(i, j)| {
            let (i, j) = (i as usize, j as usize);
            let d = self
                .sim_box
                .minimum_image(self.positions[i] - self.positions[j])
                .length();
            (
                i,
                (self.radii[i] + self.radii[j] - d) / self.radii[i].min(self.radii[j]),
            )
        })
    }

    fn check_state(&self) -> Result<(), StepError> {
        let step = self.dyn_.step;
        let nm = self.n_mobile;
        check_finite(&self.positions[..nm], &self.velocities[..nm], step)?;
        if let Some(particle) = self.forces[..nm].iter().position(|f| !f.is_finite()) {
            return Err(StepError::Unstable {
                step,
                particle,
                reason: "non-finite force: lower dt",
            });
        }
        if self.sim_box.has_walls() {
            let (lo, hi) = (self.sim_box.z_lo(), self.sim_box.z_hi());
            if let Some(particle) = self.positions[..nm]
                .iter()
                .position(|p| p.z < lo || p.z > hi)
            {
                return Err(StepError::Unstable {
                    step,
                    particle,
                    reason: "a particle passed through a wall: lower dt or stiffen the contacts",
                });
            }
        }
        if let Some(list) = &self.dyn_.neighbours {
            let limit = self.dyn_.max_overlap;
            if let Some((particle, _)) = self.relative_overlaps(list).find(|(_, rel)| *rel > limit)
            {
                return Err(StepError::Unstable {
                    step,
                    particle,
                    reason: "an overlap exceeds the allowed fraction of the radius: lower dt \
                             or stiffen the contacts",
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

/// Dynamics settings and scratch of a system.
#[derive(Debug, Clone, Default)]
pub(crate) struct DynState {
    pub integrator: Integrator,
    /// $1/m_i$ of the mobile particles \[1/kg\].
    pub inv_mass: Vec<f64>,
    /// The Stokes drag, which the overdamped integrator uses as the mobility.
    pub drag: Option<crate::force::Stokes>,
    /// Index of the drag in the force-field list (skipped by the overdamped integrator).
    pub drag_index: Option<usize>,
    pub drag_coefficient: Vec<f64>,
    pub fluid_velocity: Vec<DVec3>,
    /// Prescribed velocities of the fixed particles (indices `n_mobile..`).
    pub prescribed: Vec<DVec3>,
    pub lower_wall: std::ops::Range<usize>,
    pub upper_wall: std::ops::Range<usize>,
    pub neighbours: Option<crate::neighbour::NeighbourList>,
    pub needs_moments: bool,
    pub has_dipole_force: bool,
    pub policy: MomentPolicy,
    pub predictor: bool,
    pub m_last: Vec<DVec3>,
    pub m_prev: Vec<DVec3>,
    pub m_prev2: Vec<DVec3>,
    pub history: u8,
    pub at_solve: Vec<DVec3>,
    pub since_solve: u32,
    pub max_overlap: f64,
    pub observe_every: u64,
    pub step: u64,
    pub time_step: Option<crate::integrate::TimeStep>,
    /// Whether `step` checks `dt` against `time_step`.
    pub check_time_step: bool,
    /// The applied field \[T\] that `time_step` was estimated for.
    pub time_step_field: DVec3,
    /// Particle density [kg/m³] and contact law, to re-estimate `time_step`.
    pub density: f64,
    pub hertz: Option<crate::force::Hertz>,
    pub snapshot: Snapshot,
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
            .build()
            .unwrap();
        let m = |t: f64| DVec3::new(0.01 * t + 0.002 * t * t, 0.0, 1.0 + 0.05 * t) * 1e-12;
        let jump = DVec3::new(0.0, 0.3e-12, 0.0);
        // particle 0 smooth at t = 0, 1, 2; particle 1 jumps between t = 1 and 2;
        // particle 2 jumps between t = 0 and 1; particle 3 is at rest up to noise
        // (second difference 3e-5 of the moment, three times the first)
        let rest = DVec3::new(0.0, 0.0, 1e-12);
        let noise = DVec3::new(1e-17, 0.0, 0.0);
        let d = &mut sys.dyn_;
        d.predictor = true;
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
}
