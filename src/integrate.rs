//! Time integration of the particles (paper Eq. 1) and time-step estimates.
//!
//! Two schemes, chosen per scene:
//!
//! - [`VelocityVerlet`]: Newton's equation $m_i\ddot{\mathbf r}_i = \mathbf F_i$ (Eq. 1)
//!   with all forces, Stokes drag (Eq. 5) included as a force. Second order and
//!   time-reversible for conservative forces (energy error $O(\Delta t^2)$, no drift). The
//!   drag is evaluated with the half-step velocity, which makes its contribution first
//!   order: the velocity relaxes by $(1 - \Delta t/\tau)$ per step instead of
//!   $e^{-\Delta t/\tau}$, stable for $\Delta t < 2\tau$, accurate for $\Delta t \ll \tau$.
//! - [`Overdamped`]: inertia neglected, the drag balances all other forces,
//!   $\mathbf v_i = \mathbf v_\mathrm{fluid} + \mathbf F_i/(6\pi\eta R_i)$, and
//!   $\mathbf r_i \mathrel{+}= \mathbf v_i\Delta t$ (explicit Euler). Right when the step is
//!   much longer than the Stokes relaxation time
//!
//! $$ \tau = \frac{m}{6\pi\eta R} = \frac{2\rho R^2}{9\eta}. $$
//!
//! For the paper's particles (iron, $\rho = 7874$ kg/m³, diameter 1 µm, $R = 0.5$ µm) in
//! an oil of $\eta = 0.1$ Pa s, $\tau = 4.4$ ns ([`stokes_relaxation_time`]): inertia is
//! forgotten after a few nanoseconds, while chains form over micro- to milliseconds, so
//! the overdamped scheme with $\Delta t \gg \tau$ is the natural choice for MR fluids;
//! velocity Verlet is needed to resolve collisions, or to check the overdamped results.
//!
//! Both are implementations of the [`Integrator`] trait, which holds a scheme as two halves
//! around the force evaluation of a step: [`Integrator::drift`] (before it) and
//! [`Integrator::kick`] (after it), both on the slices of the mobile particles
//! ([`MobileParticles`], indices `0..n_mobile`), allocation-free, and says which steps it
//! tolerates ([`Integrator::step_bounds`]). The system calls, per step: drift, moving walls,
//! moment solve, force evaluation, kick.
//!
//! [`TimeStep::estimate`] turns the scene's scales (radius, density, contact law, drag,
//! force and velocity scales) into the relevant times ([`CharacteristicTimes`]), asks the
//! integrator for its bounds, and keeps the recommended step and the stability limit;
//! [`TimeStep::check`] rejects a step above that limit. The contact mechanics behind the
//! times are methods of the [`ContactLaw`] (for Hertz: [`crate::Hertz::collision_time`],
//! [`crate::Hertz::stiffness`]).

use std::fmt::Debug;
use std::sync::Arc;

use glam::DVec3;

use crate::error::ParameterError;
use crate::force::ContactLaw;
use crate::solver::SolveError;
use crate::validate::positive;

pub mod rigid;
pub(crate) use rigid::ProjectionInput;
pub use rigid::{ProjectionReport, RigidContacts, DEFAULT_MAX_ITERATIONS};

/// The mobile particles as an integrator sees them (indices `0..n_mobile` of the system),
/// all slices of one length. Built by the system for each half step.
#[derive(Debug)]
#[non_exhaustive]
pub struct MobileParticles<'a> {
    /// Positions \[m\], updated in place.
    pub positions: &'a mut [DVec3],
    /// Velocities [m/s], updated in place.
    pub velocities: &'a mut [DVec3],
    /// Forces \[N\] of the last evaluation (without the drag when the integrator
    /// [is overdamped](Integrator::is_overdamped)).
    pub forces: &'a [DVec3],
    /// Inverse masses $1/m_i$ [1/kg].
    pub inv_mass: &'a [f64],
    /// Drag coefficients $\gamma_i$ [kg/s] (empty without a drag).
    pub drag_coefficients: &'a [f64],
    /// Fluid velocities [m/s] at the particles at the start of the step (empty unless the
    /// integrator is overdamped).
    pub fluid_velocities: &'a [DVec3],
    /// Angular velocities [rad/s], updated in place (empty when rotation is not
    /// integrated).
    pub angular_velocities: &'a mut [DVec3],
    /// Torques \[N m\] of the last evaluation about each centre (without the drag torque
    /// when the integrator [is overdamped](Integrator::is_overdamped); empty with
    /// `angular_velocities`).
    pub torques: &'a [DVec3],
    /// Inverse moments of inertia $1/I_i$ [1/(kg m²)], $I = \tfrac25 mR^2$ for a solid
    /// sphere.
    pub inv_inertia: &'a [f64],
    /// Rotational drag coefficients $\gamma_{r,i}$ [N m s] (empty without rotational drag).
    pub rotational_drag_coefficients: &'a [f64],
    /// Fluid angular velocities [rad/s] at the particles at the start of the step (empty
    /// unless the integrator is overdamped and the drag resists rotation).
    pub fluid_angular_velocities: &'a [DVec3],
}

impl<'a> MobileParticles<'a> {
    /// Particles with positions \[m\], velocities [m/s], forces \[N\] and inverse masses
    /// [1/kg] (equal lengths), no drag.
    pub fn new(
        positions: &'a mut [DVec3],
        velocities: &'a mut [DVec3],
        forces: &'a [DVec3],
        inv_mass: &'a [f64],
    ) -> Self {
        debug_assert!(positions.len() == velocities.len() && velocities.len() == forces.len());
        debug_assert_eq!(forces.len(), inv_mass.len());
        Self {
            positions,
            velocities,
            forces,
            inv_mass,
            drag_coefficients: &[],
            fluid_velocities: &[],
            angular_velocities: Default::default(),
            torques: &[],
            inv_inertia: &[],
            rotational_drag_coefficients: &[],
            fluid_angular_velocities: &[],
        }
    }

    /// Sets the angular velocities [rad/s] (updated in place), the torques \[N m\] and the
    /// inverse moments of inertia [1/(kg m²)], all of the particles' length: the scheme
    /// then integrates rotation.
    pub fn with_rotation(
        mut self,
        angular_velocities: &'a mut [DVec3],
        torques: &'a [DVec3],
        inv_inertia: &'a [f64],
    ) -> Self {
        debug_assert!(angular_velocities.len() == torques.len());
        debug_assert!(torques.len() == inv_inertia.len());
        self.angular_velocities = angular_velocities;
        self.torques = torques;
        self.inv_inertia = inv_inertia;
        self
    }

    /// Sets the rotational drag coefficients [N m s] and the fluid angular velocities
    /// [rad/s] at the particles (the overdamped rotational mobility).
    pub fn with_rotational_drag(
        mut self,
        rotational_drag_coefficients: &'a [f64],
        fluid_angular_velocities: &'a [DVec3],
    ) -> Self {
        self.rotational_drag_coefficients = rotational_drag_coefficients;
        self.fluid_angular_velocities = fluid_angular_velocities;
        self
    }

    /// Sets the drag coefficients [kg/s] and the fluid velocities [m/s] at the particles
    /// (the overdamped mobility).
    pub fn with_drag(
        mut self,
        drag_coefficients: &'a [f64],
        fluid_velocities: &'a [DVec3],
    ) -> Self {
        self.drag_coefficients = drag_coefficients;
        self.fluid_velocities = fluid_velocities;
        self
    }
}

/// The characteristic times of a scene ([`TimeStep::estimate`] computes them from the
/// [`TimeStepScales`]); each is `None` where the scales do not define it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct CharacteristicTimes {
    /// Duration $t_c$ \[s\] of a collision at the impact speed.
    pub collision_time: Option<f64>,
    /// Angular frequency $\omega_\mathrm{max} = \sqrt{k(\xi_\mathrm{max})/m_\mathrm{eff}}$
    /// [1/s] of the contact at the largest overlap of that collision.
    pub collision_frequency: Option<f64>,
    /// Period $2\pi\sqrt{m_\mathrm{eff}/k}$ \[s\] of the contact linearised at the force scale.
    pub contact_period: Option<f64>,
    /// Overdamped relaxation time $\gamma/(2k)$ \[s\] of a contact at the force scale.
    pub contact_relaxation: Option<f64>,
    /// Relaxation time $\tau = m/\gamma$ \[s\] of a particle's velocity in the fluid.
    pub stokes_relaxation: Option<f64>,
    /// Drift time $t_d = \gamma R/F$ \[s\]: the time the force scale $F$ takes to drag a
    /// particle of radius $R$ one radius through the fluid (overdamped); bounds the rigid
    /// scheme's step ([`RigidContacts`]).
    pub drift_time: Option<f64>,
}

/// One bound on the time step: a recommended step, a stability limit, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepBound {
    /// Recommended step \[s\].
    pub recommended: f64,
    /// Largest stable step \[s\].
    pub limit: f64,
    /// What goes wrong above the limit (the message of [`StepError::TimeStepTooLarge`]).
    pub reason: &'static str,
}

/// A time integration scheme for the mobile particles. Implementable outside the crate.
///
/// A step of the system is [`drift`](Self::drift), then the walls move, the moments are
/// re-solved and the forces evaluated at the new positions, then [`kick`](Self::kick).
///
/// The [`MobileParticles`] carry the rotation too (angular velocities, torques, inverse
/// moments of inertia and, when overdamped, the rotational drag): a scheme written outside
/// the crate that ignores them leaves the spins unchanged.
pub trait Integrator: Debug + Send + Sync {
    /// Short name for reports.
    fn name(&self) -> &'static str;

    /// Whether inertia is neglected: the scene's drag is then the mobility (its coefficients
    /// and fluid velocities are in [`MobileParticles`]) and not a force; the system refuses
    /// to build such a scene without a drag (default `false`).
    fn is_overdamped(&self) -> bool {
        false
    }

    /// The part of a step before the force evaluation, with the forces of the current
    /// positions, over the step `dt` \[s\].
    fn drift(&self, particles: &mut MobileParticles<'_>, dt: f64);

    /// The part of a step after the force evaluation at the new positions, over the step
    /// `dt` \[s\] (default: nothing).
    fn kick(&self, _particles: &mut MobileParticles<'_>, _dt: f64) {}

    /// The scheme's bounds on the step for the scene's times, pushed to `bounds`.
    /// [`TimeStep::estimate`] adds the displacement bound, which holds for every scheme.
    fn step_bounds(&self, times: &CharacteristicTimes, bounds: &mut Vec<StepBound>);

    /// The rigid-contact projection the system applies after [`drift`](Self::drift) (only
    /// for an [overdamped](Self::is_overdamped) scheme; default `None`: contacts are the
    /// soft contact law's forces). See [`RigidContacts`].
    fn rigid_contacts(&self) -> Option<RigidContacts> {
        None
    }
}

/// Velocity Verlet (kick-drift-kick) for Newton's equation (Eq. 1); see the
/// [module docs](self) for its accuracy with drag. One step with forces
/// $\mathbf F^n$ from the previous evaluation:
///
/// $$ \mathbf r^{n+1} = \mathbf r^n + \mathbf v^n\Delta t + \frac{\mathbf F^n}{2m}\Delta t^2,
///    \quad \mathbf v^{n+1/2} = \mathbf v^n + \frac{\mathbf F^n}{2m}\Delta t, $$
///
/// then $\mathbf F^{n+1} = \mathbf F(\mathbf r^{n+1}, \mathbf v^{n+1/2})$ and
/// $\mathbf v^{n+1} = \mathbf v^{n+1/2} + \mathbf F^{n+1}\Delta t/(2m)$
/// ([`drift`](Integrator::drift), [`kick`](Integrator::kick)). The angular velocities
/// follow $I\dot{\boldsymbol\omega} = \mathbf T$ in the same two halves,
/// $\boldsymbol\omega \mathrel{+}= \mathbf T\Delta t/(2I)$ before and after the
/// evaluation, with $I = \tfrac25 mR^2$ and the torques $\mathbf T$ of the contacts and the
/// drag. Spheres carry no orientation: their induced moments follow the local field, not
/// the body (see `System::angular_velocities`).
///
/// ```
/// use mrfluid::{glam::DVec3, integrate::MobileParticles, Integrator, VelocityVerlet};
/// let (mut x, mut v) = ([DVec3::ZERO], [DVec3::X]);
/// // a 2 kg particle under 4 N along x, 0.5 s: x = 0.5 + 0.25, v = 1 + 0.5
/// let f = [DVec3::new(4.0, 0.0, 0.0)];
/// VelocityVerlet::new().drift(&mut MobileParticles::new(&mut x, &mut v, &f, &[0.5]), 0.5);
/// assert_eq!((x[0].x, v[0].x), (0.75, 1.5));
/// // the second half with the new forces: v += F dt / 2m
/// let f = [DVec3::new(0.0, 2.0, 0.0)];
/// VelocityVerlet::new().kick(&mut MobileParticles::new(&mut x, &mut v, &f, &[0.5]), 2.0);
/// assert_eq!(v[0].y, 1.0);
/// assert!(!VelocityVerlet::new().is_overdamped());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct VelocityVerlet;

impl VelocityVerlet {
    /// The velocity Verlet scheme (no parameters).
    pub fn new() -> Self {
        Self
    }
}

impl Integrator for VelocityVerlet {
    fn name(&self) -> &'static str {
        "velocity-verlet"
    }

    fn drift(&self, p: &mut MobileParticles<'_>, dt: f64) {
        verlet_drift(p.positions, p.velocities, p.forces, p.inv_mass, dt);
        verlet_kick(p.angular_velocities, p.torques, p.inv_inertia, dt);
    }

    fn kick(&self, p: &mut MobileParticles<'_>, dt: f64) {
        verlet_kick(p.velocities, p.forces, p.inv_mass, dt);
        verlet_kick(p.angular_velocities, p.torques, p.inv_inertia, dt);
    }

    fn step_bounds(&self, times: &CharacteristicTimes, bounds: &mut Vec<StepBound>) {
        if let (Some(t), Some(omega)) = (times.collision_time, times.collision_frequency) {
            bounds.push(StepBound {
                recommended: t / 50.0,
                limit: 2.0 / omega,
                reason: "velocity Verlet is unstable for the Hertz collision",
            });
        }
        if let Some(t) = times.contact_period {
            bounds.push(StepBound {
                recommended: t / 50.0,
                limit: t / std::f64::consts::PI,
                reason: "velocity Verlet is unstable for the loaded Hertz contact",
            });
        }
        if let Some(tau) = times.stokes_relaxation {
            bounds.push(StepBound {
                recommended: tau / 10.0,
                limit: 2.0 * tau,
                reason: "explicit Stokes drag in velocity Verlet is unstable above 2 tau; \
                         use the overdamped integrator",
            });
        }
    }
}

/// Overdamped (inertia-free) dynamics, explicit Euler in the positions: with the forces
/// $\mathbf F_i$ *without* drag,
///
/// $$ \mathbf v_i = \mathbf v_\mathrm{fluid}(\mathbf r_i) + \frac{\mathbf F_i}{\gamma_i},
///    \qquad \mathbf r_i^{n+1} = \mathbf r_i^n + \mathbf v_i\Delta t, $$
///
/// with $\gamma_i$ the drag coefficient of the scene's [`crate::Drag`] (Stokes, Eq. 5:
/// $6\pi\eta R_i$), so the scene needs a drag; valid for $\Delta t \gg \tau$ (see the
/// [module docs](self)). Rotation is overdamped in the same way: with the torques
/// $\mathbf T_i$ without the drag torque and the drag's rotational coefficient
/// $\gamma_{r,i}$ (Stokes: $8\pi\eta R_i^3$),
/// $\boldsymbol\omega_i = \boldsymbol\omega_\mathrm{fluid}(\mathbf r_i) + \mathbf T_i/\gamma_{r,i}$,
/// where $\boldsymbol\omega_\mathrm{fluid}$ is half the vorticity of the drag's flow; a
/// drag without rotational resistance leaves the angular velocities at zero. The velocities are written for output and for the rebuild test of
/// the neighbour list.
///
/// ```
/// use mrfluid::{glam::DVec3, integrate::MobileParticles, Integrator, Overdamped};
/// let (mut x, mut v) = ([DVec3::ZERO], [DVec3::ZERO]);
/// // 1 N against 2 kg/s in a fluid moving at 1 m/s along y, for 0.5 s
/// let (f, gamma, fluid) = ([DVec3::X], [2.0], [DVec3::Y]);
/// let mut p = MobileParticles::new(&mut x, &mut v, &f, &[1.0]).with_drag(&gamma, &fluid);
/// Overdamped::new().drift(&mut p, 0.5);
/// assert_eq!(v[0], DVec3::new(0.5, 1.0, 0.0));
/// assert_eq!(x[0], DVec3::new(0.25, 0.5, 0.0));
/// assert!(Overdamped::new().is_overdamped());
/// ```
///
/// With [`Overdamped::rigid`] the contacts are constraints instead of the contact law's
/// forces: after the drift, overlapping pairs are projected apart in the mobility metric
/// ([`RigidContacts`]); the step is then bounded by the drift time, not by a contact
/// stiffness.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct Overdamped {
    rigid: Option<RigidContacts>,
}

impl Overdamped {
    /// The overdamped scheme with the soft contacts of the scene's contact law.
    pub fn new() -> Self {
        Self { rigid: None }
    }

    /// The overdamped scheme with rigid contacts: after every drift, overlaps are projected
    /// away until none exceeds `tolerance` times the smaller radius of its pair
    /// (dimensionless, e.g. `1e-3`); see [`RigidContacts`] for the scheme, the constraint
    /// force and the time step. Name `"overdamped-rigid"`.
    ///
    /// ```
    /// use mrfluid::{integrate::{TimeStep, TimeStepScales}, Hertz, Integrator, Overdamped};
    /// let rigid = Overdamped::rigid(1e-3)?;
    /// assert_eq!(rigid.rigid_contacts().unwrap().tolerance(), 1e-3);
    /// // iron's real modulus: the soft scheme's step is set by the contact, the rigid one's
    /// // by the drift time gamma R / F, here over a thousand times longer
    /// let iron = TimeStepScales::new(0.5e-6, 7874.0)?
    ///     .with_contacts(Hertz::new(2.1e11, 0.29)?)
    ///     .with_viscosity(0.1)?
    ///     .with_force(3e-7)?;
    /// let soft = TimeStep::estimate(&iron, &Overdamped::new())?;
    /// let hard = TimeStep::estimate(&iron, &rigid)?;
    /// assert!(hard.limit() > 1000.0 * soft.limit());
    /// assert!(Overdamped::rigid(-1.0).is_err() && Overdamped::rigid(f64::INFINITY).is_err());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    ///
    /// # Errors
    /// As [`RigidContacts::new`]: a non-positive, non-finite or too large tolerance.
    pub fn rigid(tolerance: f64) -> Result<Self, ParameterError> {
        Ok(Self::with_rigid_contacts(RigidContacts::new(tolerance)?))
    }

    /// The overdamped scheme with the given rigid-contact projection (tolerance and
    /// iteration cap).
    pub fn with_rigid_contacts(rigid: RigidContacts) -> Self {
        Self { rigid: Some(rigid) }
    }
}

impl Integrator for Overdamped {
    fn name(&self) -> &'static str {
        if self.rigid.is_some() {
            "overdamped-rigid"
        } else {
            "overdamped"
        }
    }

    fn rigid_contacts(&self) -> Option<RigidContacts> {
        self.rigid
    }

    fn is_overdamped(&self) -> bool {
        true
    }

    fn drift(&self, p: &mut MobileParticles<'_>, dt: f64) {
        debug_assert_eq!(p.drag_coefficients.len(), p.positions.len());
        debug_assert_eq!(p.fluid_velocities.len(), p.positions.len());
        overdamped_drift(
            p.positions,
            p.velocities,
            p.forces,
            p.fluid_velocities,
            p.drag_coefficients,
            dt,
        );
        let (w, torque, wf, g) = (
            &mut *p.angular_velocities,
            p.torques,
            p.fluid_angular_velocities,
            p.rotational_drag_coefficients,
        );
        if !g.is_empty() && g.len() == w.len() && wf.len() == w.len() && torque.len() == w.len() {
            for (((w, &t), &wf), &g) in w.iter_mut().zip(torque).zip(wf).zip(g) {
                *w = wf + t / g;
            }
        }
    }

    fn step_bounds(&self, times: &CharacteristicTimes, bounds: &mut Vec<StepBound>) {
        if self.rigid.is_some() {
            // Rigid contacts: no stiffness; a particle must not move more than a fraction
            // of a radius per step (RigidContacts, "Time step").
            if let Some(t) = times.drift_time {
                bounds.push(StepBound {
                    recommended: t / 20.0,
                    limit: t / 2.0,
                    reason: "with rigid contacts a particle must move less than half a \
                             radius per step (limit: half the drift time gamma R / F)",
                });
            }
            return;
        }
        if let Some(t) = times.contact_relaxation {
            // Explicit Euler on one linearised contact is stable below 2 tau_c, but a
            // particle with z contacts relaxes z times faster: chains (z = 2) fail near
            // 1.6 tau_c. The limit is tau_c; dense clusters may need less, which the step's
            // overlap check catches (with rollback).
            bounds.push(StepBound {
                recommended: t / 5.0,
                limit: t,
                reason: "the overdamped contact relaxation is unstable (limit: the contact \
                         relaxation time gamma / 2k)",
            });
        }
    }
}

/// First half of a velocity Verlet step, on the mobile particles: with the forces `force`
/// \[N\] of the current positions, inverse masses `inv_mass` [1/kg] and step `dt` \[s\],
///
/// $$ \mathbf r \mathrel{+}= \mathbf v\\,\Delta t + \frac{\mathbf F}{2m}\Delta t^2,\qquad
///    \mathbf v \mathrel{+}= \frac{\mathbf F}{2m}\Delta t. $$
///
/// Positions \[m\] and velocities [m/s] are updated in place; afterwards the velocities
/// are the half-step ones. All slices have the same length.
pub(crate) fn verlet_drift(
    pos: &mut [DVec3],
    vel: &mut [DVec3],
    force: &[DVec3],
    inv_mass: &[f64],
    dt: f64,
) {
    debug_assert!(pos.len() == vel.len() && vel.len() == force.len());
    debug_assert_eq!(force.len(), inv_mass.len());
    let half = 0.5 * dt;
    for ((x, v), (&f, &w)) in pos
        .iter_mut()
        .zip(vel.iter_mut())
        .zip(force.iter().zip(inv_mass))
    {
        *v += (half * w) * f;
        *x += dt * *v;
    }
}

/// Second half of a velocity Verlet step: $\mathbf v \mathrel{+}= \mathbf F\Delta t/(2m)$
/// with the forces `force` \[N\] at the new positions, inverse masses `inv_mass` [1/kg]
/// and step `dt` \[s\]; velocities [m/s] in place.
pub(crate) fn verlet_kick(vel: &mut [DVec3], force: &[DVec3], inv_mass: &[f64], dt: f64) {
    debug_assert!(vel.len() == force.len() && force.len() == inv_mass.len());
    let half = 0.5 * dt;
    for (v, (&f, &w)) in vel.iter_mut().zip(force.iter().zip(inv_mass)) {
        *v += (half * w) * f;
    }
}

/// One overdamped step: with the forces `force_without_drag` \[N\] (everything but the
/// drag), the fluid velocities `fluid_vel` [m/s] at the particles, the drag coefficients
/// `drag_coeff` $\gamma_i$ [kg/s] and the step `dt` \[s\],
///
/// $$ \mathbf v = \mathbf v_\mathrm{fluid} + \frac{\mathbf F}{\gamma},\qquad
///    \mathbf r \mathrel{+}= \mathbf v\\,\Delta t. $$
///
/// The velocities are written to `vel_out`; positions \[m\] are updated in place. All
/// slices have the same length.
pub(crate) fn overdamped_drift(
    pos: &mut [DVec3],
    vel_out: &mut [DVec3],
    force_without_drag: &[DVec3],
    fluid_vel: &[DVec3],
    drag_coeff: &[f64],
    dt: f64,
) {
    debug_assert!(pos.len() == vel_out.len() && vel_out.len() == force_without_drag.len());
    debug_assert!(fluid_vel.len() == pos.len() && drag_coeff.len() == pos.len());
    for (((x, v), &f), (&vf, &g)) in pos
        .iter_mut()
        .zip(vel_out.iter_mut())
        .zip(force_without_drag)
        .zip(fluid_vel.iter().zip(drag_coeff))
    {
        *v = vf + f / g;
        *x += dt * *v;
    }
}

/// Checks that every position \[m\] and velocity [m/s] is finite after step `step`.
///
/// # Errors
/// [`StepError::Unstable`] naming the first non-finite particle.
pub fn check_finite(positions: &[DVec3], velocities: &[DVec3], step: u64) -> Result<(), StepError> {
    if let Some(particle) = positions.iter().position(|p| !p.is_finite()) {
        return Err(StepError::Unstable {
            step,
            particle,
            reason: "non-finite position: the time step is too large for the forces",
        });
    }
    if let Some(particle) = velocities.iter().position(|v| !v.is_finite()) {
        return Err(StepError::Unstable {
            step,
            particle,
            reason: "non-finite velocity: the time step is too large for the forces",
        });
    }
    Ok(())
}

/// Stokes relaxation time $\tau = m/(6\pi\eta R) = 2\rho R^2/(9\eta)$ \[s\] of a sphere of
/// radius `radius` \[m\] and density `density` [kg/m³] in a fluid of viscosity
/// `viscosity` \[Pa s\]: the time over which its velocity relaxes to the fluid's.
///
/// ```
/// use mrfluid::{consts::IRON_DENSITY, integrate::stokes_relaxation_time};
/// // 1 um diameter iron sphere in 0.1 Pa s oil: 4.37 ns
/// let tau = stokes_relaxation_time(0.5e-6, IRON_DENSITY, 0.1);
/// assert!((tau - 4.37444e-9).abs() < 1e-14);
/// ```
pub fn stokes_relaxation_time(radius: f64, density: f64, viscosity: f64) -> f64 {
    2.0 * density * radius * radius / (9.0 * viscosity)
}

/// The scales of a scene that bound its time step; build with [`TimeStepScales::new`] and
/// the `with_*` methods, then pass to [`TimeStep::estimate`]. The estimates assume the
/// closest case of two equal mobile spheres (reduced mass $m/2$, $R_\mathrm{eff} = R/2$).
#[derive(Debug, Clone)]
#[must_use = "scales do nothing until passed to `TimeStep::estimate`"]
pub struct TimeStepScales {
    radius: f64,
    density: f64,
    contacts: Option<Arc<dyn ContactLaw>>,
    viscosity: Option<f64>,
    drag_coefficient: Option<f64>,
    impact_speed: Option<f64>,
    force: Option<f64>,
    displacement: Option<(f64, f64)>,
}

impl TimeStepScales {
    /// Scales for particles of radius `radius` \[m\] (the smallest mobile one) and density
    /// `density` [kg/m³].
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn new(radius: f64, density: f64) -> Result<Self, ParameterError> {
        Ok(Self {
            radius: positive("radius [m]", radius)?,
            density: positive("density [kg/m^3]", density)?,
            contacts: None,
            viscosity: None,
            drag_coefficient: None,
            impact_speed: None,
            force: None,
            displacement: None,
        })
    }

    /// The contact law (any [`ContactLaw`]: its stiffness and collision enter the estimate).
    pub fn with_contacts(self, law: impl ContactLaw + 'static) -> Self {
        self.with_shared_contacts(Arc::new(law))
    }

    /// The contact law, shared (as the system holds it).
    pub(crate) fn with_shared_contacts(mut self, law: Arc<dyn ContactLaw>) -> Self {
        self.contacts = Some(law);
        self
    }

    /// The viscosity \[Pa s\] of the fluid (Stokes drag, $\gamma = 6\pi\eta R$).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_viscosity(mut self, viscosity: f64) -> Result<Self, ParameterError> {
        self.viscosity = Some(positive("viscosity [Pa s]", viscosity)?);
        self.drag_coefficient = None;
        Ok(self)
    }

    /// The drag coefficient $\gamma$ [kg/s] of a particle of the scales' radius (any
    /// [`crate::Drag`]; replaces a viscosity). The Stokes relaxation time is then $m/\gamma$.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_drag_coefficient(mut self, gamma: f64) -> Result<Self, ParameterError> {
        self.drag_coefficient = Some(positive("drag coefficient [kg/s]", gamma)?);
        self.viscosity = None;
        Ok(self)
    }

    /// The normal impact speed [m/s] of colliding particles (collision duration).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_impact_speed(mut self, speed: f64) -> Result<Self, ParameterError> {
        self.impact_speed = Some(positive("impact speed [m/s]", speed)?);
        Ok(self)
    }

    /// The force \[N\] that loads the contacts (for MR fluids the dipole attraction of
    /// touching particles, e.g. 3e-7 N for saturated 1 µm iron spheres): the contacts are
    /// linearised at the overlap where the contact force equals it.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_force(mut self, force: f64) -> Result<Self, ParameterError> {
        self.force = Some(positive("contact force scale [N]", force)?);
        Ok(self)
    }

    /// The largest displacement per step `max_displacement` \[m\] (e.g. a tenth of the
    /// neighbour skin) for particles moving at `speed` [m/s].
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_displacement(
        mut self,
        max_displacement: f64,
        speed: f64,
    ) -> Result<Self, ParameterError> {
        self.displacement = Some((
            positive("largest displacement per step [m]", max_displacement)?,
            positive("velocity scale [m/s]", speed)?,
        ));
        Ok(self)
    }

    /// Particle mass $\rho\\,\tfrac43\pi R^3$ \[kg\].
    pub fn mass(&self) -> f64 {
        self.density * crate::consts::sphere_volume(self.radius)
    }

    /// The characteristic times these scales define (the table of [`TimeStep`]).
    pub fn times(&self) -> CharacteristicTimes {
        let r = self.radius;
        let m = self.mass();
        let gamma = match (self.drag_coefficient, self.viscosity) {
            (Some(g), _) => Some(g),
            (None, Some(eta)) => Some(6.0 * std::f64::consts::PI * eta * r),
            (None, None) => None,
        };
        let law = self.contacts.as_deref();
        // the tangential mode of a frictional law may be faster than the normal one
        let factor = law.map_or(1.0, |l| (3.5 * l.tangential_stiffness_ratio()).max(1.0));
        let collision = match (law, self.impact_speed) {
            (Some(law), Some(v)) => law.collision(r, r, m, m, v).map(|c| {
                let k = factor * law.stiffness(r, r, c.max_overlap);
                (c.duration, (k / (0.5 * m)).sqrt())
            }),
            _ => None,
        };
        let stiffness = match (law, self.force) {
            (Some(law), Some(f)) => {
                Some(factor * law.stiffness(r, r, law.overlap_at_force(r, r, f)))
            }
            _ => None,
        };
        let contact_period = stiffness.map(|k| 2.0 * std::f64::consts::PI * (0.5 * m / k).sqrt());
        let contact_relaxation = match (stiffness, gamma) {
            (Some(k), Some(g)) => Some(g / (2.0 * k)),
            _ => None,
        };
        let stokes_relaxation = match (self.viscosity, gamma) {
            (Some(eta), _) => Some(stokes_relaxation_time(r, self.density, eta)),
            (None, Some(g)) => Some(m / g),
            (None, None) => None,
        };
        let drift_time = match (self.force, gamma) {
            (Some(f), Some(g)) => Some(g * r / f),
            _ => None,
        };
        CharacteristicTimes {
            collision_time: collision.map(|c| c.0),
            collision_frequency: collision.map(|c| c.1),
            contact_period,
            contact_relaxation,
            stokes_relaxation,
            drift_time,
        }
    }
}

/// Characteristic times of a scene and the time step they allow.
///
/// Candidates, each used where the inputs allow and the integrator needs it (the
/// integrator's [`step_bounds`](Integrator::step_bounds)):
///
/// | time | formula | velocity Verlet | overdamped |
/// |---|---|---|---|
/// | collision duration $t_c$ | [`ContactLaw::collision`], e.g. [`crate::Hertz::collision_time`] | $\Delta t \le t_c/50$; limit $2/\omega_\mathrm{max}$ | - |
/// | linearised contact period $T$ | $2\pi\sqrt{m_\mathrm{eff}/k}$, $k = \mathrm dF/\mathrm d\xi$ at the force scale ([`ContactLaw::stiffness`]) | $\Delta t \le T/50$; limit $T/\pi$ | - |
/// | overdamped contact relaxation $\tau_c$ | $\gamma/(2k)$, $\gamma = 6\pi\eta R$ or the drag coefficient | - | $\Delta t \le \tau_c/5$; limit $\tau_c$ (contacts in series relax faster); not with [rigid contacts](Overdamped::rigid) |
/// | drift time $t_d$ | $\gamma R/F$ at the force scale $F$ | - | only with [rigid contacts](Overdamped::rigid): $\Delta t \le t_d/20$; limit $t_d/2$ |
/// | Stokes relaxation $\tau$ | [`stokes_relaxation_time`], or $m/\gamma$ | $\Delta t \le \tau/10$; limit $2\tau$ | validity needs $\Delta t \gg \tau$ |
/// | displacement time | $\delta_\mathrm{max}/v$ | $\Delta t \le \delta_\mathrm{max}/v$; limit $10\times$ | same |
///
/// The limits are the stability bounds of the schemes on the linearised problem (explicit
/// Euler and Verlet are stable for $\lambda\Delta t < 2$, $\omega\Delta t < 2$). For a
/// law with a tangential spring ([`ContactLaw::tangential_stiffness_ratio`]) the stiffness
/// $k$ is multiplied by $\max(1, \tfrac72 k_t/k_n)$, the tangential mode of two free solid
/// spheres (for the overdamped mode the factor is $\tfrac74 k_t/k_n$; the larger one is used
/// for both).
///
/// ```
/// use mrfluid::{integrate::{TimeStep, TimeStepScales}, Hertz, Overdamped, VelocityVerlet};
/// // 1 um iron spheres, a softened contact (Y = 10 MPa), 0.1 Pa s oil, 0.3 uN contact loads
/// let scales = TimeStepScales::new(0.5e-6, 7874.0)?
///     .with_contacts(Hertz::new(1e7, 0.3)?)
///     .with_viscosity(0.1)?
///     .with_force(3e-7)?;
/// let od = TimeStep::estimate(&scales, &Overdamped::new())?;
/// let dt = od.recommended();
/// assert!(od.check(dt).is_ok() && od.check(3.0 * od.limit()).is_err());
/// assert!(dt > od.stokes_relaxation.unwrap()); // overdamped is valid here
/// let vv = TimeStep::estimate(&scales, &VelocityVerlet::new())?;
/// assert!(vv.recommended() < od.recommended());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// With the real stiffness of iron ($Y = 200$ GPa) the contacts, not inertia, set the
/// step: a contact loaded by the dipole force relaxes in a fraction of a nanosecond, faster
/// than $\tau$, so an overdamped step would have to be shorter than $\tau$ (where the
/// overdamped model is no longer valid). DEM studies of MR fluids therefore soften $Y$:
///
/// ```
/// use mrfluid::{integrate::{TimeStep, TimeStepScales}, Hertz, Overdamped};
/// let iron = TimeStepScales::new(0.5e-6, 7874.0)?
///     .with_contacts(Hertz::new(200e9, 0.29)?)
///     .with_viscosity(0.1)?
///     .with_force(3e-7)?;
/// let ts = TimeStep::estimate(&iron, &Overdamped::new())?;
/// let (tc, tau) = (ts.contact_relaxation.unwrap(), ts.stokes_relaxation.unwrap());
/// assert!(tc > 2e-10 && tc < 4e-10 && tc < tau);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct TimeStep {
    /// Name of the scheme the step is meant for ([`Integrator::name`]).
    pub integrator: &'static str,
    /// Collision duration $t_c$ \[s\] at the impact speed.
    pub collision_time: Option<f64>,
    /// Period $2\pi\sqrt{m_\mathrm{eff}/k}$ \[s\] of the contact linearised at the force scale.
    pub contact_period: Option<f64>,
    /// Overdamped relaxation time $\gamma/(2k)$ \[s\] of a contact at the force scale.
    pub contact_relaxation: Option<f64>,
    /// Stokes relaxation time $\tau$ \[s\].
    pub stokes_relaxation: Option<f64>,
    /// Time \[s\] to move the largest displacement at the velocity scale.
    pub displacement_time: Option<f64>,
    recommended: f64,
    limit: f64,
    limit_reason: &'static str,
}

impl TimeStep {
    /// The characteristic times of `scales` and the step they allow for `integrator`.
    ///
    /// # Errors
    /// [`ParameterError::Malformed`] when no given scale bounds the step of this
    /// integrator (e.g. overdamped contacts without a viscosity or a force scale).
    pub fn estimate(
        scales: &TimeStepScales,
        integrator: &dyn Integrator,
    ) -> Result<Self, ParameterError> {
        let times = scales.times();
        let displacement_time = scales.displacement.map(|(d, v)| d / v);
        let mut bounds = Vec::with_capacity(4);
        integrator.step_bounds(&times, &mut bounds);
        if let Some(t) = displacement_time {
            bounds.push(StepBound {
                recommended: t,
                limit: 10.0 * t,
                reason: "particles move more than 10 times the largest displacement per step",
            });
        }
        let mut best: Option<(f64, f64, &'static str)> = None;
        for b in bounds {
            let (rec, lim, why) = (b.recommended, b.limit, b.reason);
            best = Some(match best {
                None => (rec, lim, why),
                Some((r0, l0, _)) if lim < l0 => (r0.min(rec), lim, why),
                Some((r0, l0, w0)) => (r0.min(rec), l0, w0),
            });
        }
        let Some((recommended, limit, limit_reason)) = best else {
            return Err(ParameterError::Malformed {
                name: "time-step scales",
                reason: "no scale bounds the step of this integrator: give the contacts with a \
                         force scale (and, for overdamped dynamics, a viscosity) or an impact \
                         speed, a viscosity, or a largest displacement",
            });
        };
        Ok(Self {
            integrator: integrator.name(),
            collision_time: times.collision_time,
            contact_period: times.contact_period,
            contact_relaxation: times.contact_relaxation,
            stokes_relaxation: times.stokes_relaxation,
            displacement_time,
            recommended,
            limit,
            limit_reason,
        })
    }

    /// The recommended step \[s\]: the smallest of the applicable fractions in the table.
    pub fn recommended(&self) -> f64 {
        self.recommended
    }

    /// The stability limit \[s\]: no step above it is accepted by [`check`](Self::check).
    pub fn limit(&self) -> f64 {
        self.limit
    }

    /// Checks a time step `dt` \[s\].
    ///
    /// # Errors
    /// [`StepError::InvalidTimeStep`] for a non-positive or non-finite `dt`;
    /// [`StepError::TimeStepTooLarge`] above [`limit`](Self::limit).
    pub fn check(&self, dt: f64) -> Result<(), StepError> {
        check_time_step(dt)?;
        if dt > self.limit {
            return Err(StepError::TimeStepTooLarge {
                dt,
                limit: self.limit,
                reason: self.limit_reason,
            });
        }
        Ok(())
    }
}

/// Checks that a time step `dt` \[s\] is positive and finite.
///
/// # Errors
/// [`StepError::InvalidTimeStep`] otherwise.
///
/// ```
/// use mrfluid::integrate::check_time_step;
/// assert!(check_time_step(1e-9).is_ok());
/// assert!(check_time_step(f64::NAN).is_err() && check_time_step(0.0).is_err());
/// ```
pub fn check_time_step(dt: f64) -> Result<(), StepError> {
    if !(dt > 0.0) {
        return Err(StepError::InvalidTimeStep {
            dt,
            reason: "the time step must be positive",
        });
    }
    if !dt.is_finite() {
        return Err(StepError::InvalidTimeStep {
            dt,
            reason: "the time step must be finite",
        });
    }
    Ok(())
}

/// A time step or an integration step was rejected (see [`crate::integrate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    /// The time step is not a positive finite number.
    #[error("time step dt = {} s is invalid: {reason}", crate::error::sci(.dt))]
    InvalidTimeStep {
        /// Rejected time step \[s\].
        dt: f64,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// The time step exceeds a stability limit of the scheme (see
    /// [`crate::integrate::TimeStep::check`]).
    #[error(
        "time step dt = {} s is above the limit {} s: {reason}",
        crate::error::sci(.dt),
        crate::error::sci(.limit)
    )]
    TimeStepTooLarge {
        /// Rejected time step \[s\].
        dt: f64,
        /// The limit it exceeds \[s\]; choose a step well below it.
        limit: f64,
        /// Which limit (contact, drag, displacement).
        reason: &'static str,
    },
    /// The integration blew up: a particle state became non-finite or moved too far.
    #[error("integration unstable at step {step}, particle {particle}: {reason}")]
    Unstable {
        /// Step number at which the problem was detected.
        step: u64,
        /// Index of the first offending particle.
        particle: usize,
        /// What went wrong and how to fix it (usually: reduce dt).
        reason: &'static str,
    },
    /// The rigid-contact projection ([`RigidContacts`]) did not bring every overlap below
    /// its tolerance within the iteration cap.
    #[error(
        "rigid contacts not resolved at step {step}: largest overlap {} of the radius after \
         {iterations} iterations, tolerance {}; lower dt (less overlap per drift), raise the \
         iteration cap (RigidContacts::with_max_iterations) or the tolerance",
        crate::error::sci(.residual),
        crate::error::sci(.tolerance)
    )]
    ContactsNotConverged {
        /// Step number at which the projection failed.
        step: u64,
        /// Iterations taken (the cap).
        iterations: u32,
        /// Largest overlap left, relative to the smaller radius of its pair.
        residual: f64,
        /// The tolerance it had to reach.
        tolerance: f64,
    },
    /// The self-consistent moments did not converge during the step.
    #[error(transparent)]
    Moments(#[from] SolveError),
}
