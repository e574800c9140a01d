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
//! The functions below are the schemes' building blocks, called by the system on the
//! slices of the mobile particles (indices `0..n_mobile`), allocation-free. One velocity
//! Verlet step is [`verlet_drift`], a force evaluation, then [`verlet_kick`]; one overdamped
//! step is a force evaluation without drag, then [`overdamped_drift`].
//!
//! [`TimeStep::estimate`] turns the scene's scales (radius, density, contact stiffness,
//! viscosity, force and velocity scales) into the relevant times, a recommended step and a
//! stability limit; [`TimeStep::check`] rejects a step above that limit.

use glam::DVec3;

use crate::error::{ParameterError, StepError};
use crate::force::Hertz;

/// Velocity Verlet (kick-drift-kick) for Newton's equation (Eq. 1); see the
/// [module docs](self) for its accuracy with drag. One step with forces
/// $\mathbf F^n$ from the previous evaluation:
///
/// $$ \mathbf r^{n+1} = \mathbf r^n + \mathbf v^n\Delta t + \frac{\mathbf F^n}{2m}\Delta t^2,
///    \quad \mathbf v^{n+1/2} = \mathbf v^n + \frac{\mathbf F^n}{2m}\Delta t, $$
///
/// then $\mathbf F^{n+1} = \mathbf F(\mathbf r^{n+1}, \mathbf v^{n+1/2})$ and
/// $\mathbf v^{n+1} = \mathbf v^{n+1/2} + \mathbf F^{n+1}\Delta t/(2m)$
/// ([`verlet_drift`], [`verlet_kick`]).
///
/// ```
/// use mrfluid::{Integrator, VelocityVerlet};
/// let integrator: Integrator = VelocityVerlet::new().into();
/// assert!(!integrator.is_overdamped());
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

/// Overdamped (inertia-free) dynamics, explicit Euler in the positions: with the forces
/// $\mathbf F_i$ *without* drag,
///
/// $$ \mathbf v_i = \mathbf v_\mathrm{fluid}(\mathbf r_i) + \frac{\mathbf F_i}{6\pi\eta R_i},
///    \qquad \mathbf r_i^{n+1} = \mathbf r_i^n + \mathbf v_i\Delta t $$
///
/// ([`overdamped_drift`]). The Stokes law (Eq. 5) is the mobility, so the scene needs a
/// [`crate::Stokes`]; valid for $\Delta t \gg \tau$ (see the [module docs](self)).
///
/// ```
/// use mrfluid::{Integrator, Overdamped};
/// assert!(Integrator::from(Overdamped::new()).is_overdamped());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct Overdamped;

impl Overdamped {
    /// The overdamped scheme (no parameters).
    pub fn new() -> Self {
        Self
    }
}

/// The integration scheme of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Integrator {
    /// Newtonian dynamics, [`VelocityVerlet`].
    VelocityVerlet(VelocityVerlet),
    /// Inertia-free dynamics, [`Overdamped`].
    Overdamped(Overdamped),
}

impl Default for Integrator {
    /// [`Overdamped`], the usual choice for micron-sized particles in oil.
    fn default() -> Self {
        Self::Overdamped(Overdamped)
    }
}

impl From<VelocityVerlet> for Integrator {
    fn from(v: VelocityVerlet) -> Self {
        Self::VelocityVerlet(v)
    }
}

impl From<Overdamped> for Integrator {
    fn from(o: Overdamped) -> Self {
        Self::Overdamped(o)
    }
}

impl Integrator {
    /// Short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::VelocityVerlet(_) => "velocity-verlet",
            Self::Overdamped(_) => "overdamped",
        }
    }

    /// Whether inertia is neglected (the drag is the mobility, not a force).
    pub fn is_overdamped(&self) -> bool {
        matches!(self, Self::Overdamped(_))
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
///
/// ```
/// use mrfluid::{glam::DVec3, integrate::verlet_drift};
/// let (mut x, mut v) = ([DVec3::ZERO], [DVec3::X]);
/// // a 2 kg particle under 4 N along x, 0.5 s: x = 0.5 + 0.25, v = 1 + 0.5
/// verlet_drift(&mut x, &mut v, &[DVec3::new(4.0, 0.0, 0.0)], &[0.5], 0.5);
/// assert_eq!((x[0].x, v[0].x), (0.75, 1.5));
/// ```
pub fn verlet_drift(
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
///
/// ```
/// use mrfluid::{glam::DVec3, integrate::verlet_kick};
/// let mut v = [DVec3::ZERO];
/// verlet_kick(&mut v, &[DVec3::new(0.0, 2.0, 0.0)], &[0.5], 2.0);
/// assert_eq!(v[0].y, 1.0);
/// ```
pub fn verlet_kick(vel: &mut [DVec3], force: &[DVec3], inv_mass: &[f64], dt: f64) {
    debug_assert!(vel.len() == force.len() && force.len() == inv_mass.len());
    let half = 0.5 * dt;
    for (v, (&f, &w)) in vel.iter_mut().zip(force.iter().zip(inv_mass)) {
        *v += (half * w) * f;
    }
}

/// One overdamped step: with the forces `force_without_drag` \[N\] (everything but Stokes),
/// the fluid velocities `fluid_vel` [m/s] at the particles, the drag coefficients
/// `drag_coeff` $= 6\pi\eta R_i$ [kg/s] and the step `dt` \[s\],
///
/// $$ \mathbf v = \mathbf v_\mathrm{fluid} + \frac{\mathbf F}{6\pi\eta R},\qquad
///    \mathbf r \mathrel{+}= \mathbf v\\,\Delta t. $$
///
/// The velocities are written to `vel_out` (for output and for the rebuild test of the
/// neighbour list); positions \[m\] are updated in place. All slices have the same length.
///
/// ```
/// use mrfluid::{glam::DVec3, integrate::overdamped_drift};
/// let (mut x, mut v) = ([DVec3::ZERO], [DVec3::ZERO]);
/// // 1 N against 2 kg/s in a fluid moving at 1 m/s along y, for 0.5 s
/// overdamped_drift(&mut x, &mut v, &[DVec3::X], &[DVec3::Y], &[2.0], 0.5);
/// assert_eq!(v[0], DVec3::new(0.5, 1.0, 0.0));
/// assert_eq!(x[0], DVec3::new(0.25, 0.5, 0.0));
/// ```
pub fn overdamped_drift(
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

/// $\int_0^1 (1 - u^{5/2})^{-1/2}\\,\mathrm du = \Gamma(7/5)\sqrt\pi/\Gamma(9/10)$, the
/// dimensionless half-duration of a Hertz collision.
const HERTZ_DURATION_INTEGRAL: f64 = 1.471_637_592_162_353;

/// Effective value $1/(1/a + 1/b)$ (reduced mass, effective radius); an infinite `b` (a
/// fixed or flat partner) gives `a`.
#[inline]
fn reduced(a: f64, b: f64) -> f64 {
    1.0 / (1.0 / a + 1.0 / b)
}

/// Largest overlap \[m\] of an elastic Hertz collision of spheres with radii `r_i`, `r_j`
/// \[m\] and masses `m_i`, `m_j` \[kg\] (infinite for a fixed partner) at normal impact speed
/// `speed` [m/s]. Energy balance $\tfrac12 m_\mathrm{eff}v^2 = \tfrac25 K\xi_\mathrm{max}^{5/2}$
/// with $F = K\xi^{3/2}$, $K = \tfrac23 E^\prime\sqrt{R_\mathrm{eff}}$:
///
/// $$ \xi_\mathrm{max} = \left(\frac{5 m_\mathrm{eff} v^2}{4K}\right)^{2/5}. $$
pub fn hertz_max_overlap(hertz: &Hertz, r_i: f64, r_j: f64, m_i: f64, m_j: f64, speed: f64) -> f64 {
    let k = 2.0 / 3.0 * hertz.modulus() * reduced(r_i, r_j).sqrt();
    (1.25 * reduced(m_i, m_j) * speed * speed / k).powf(0.4)
}

/// Duration \[s\] of an elastic Hertz collision (same arguments as
/// [`hertz_max_overlap`]), from integrating $m_\mathrm{eff}\ddot\xi = -K\xi^{3/2}$:
///
/// $$ t_c = 2\\,\frac{\xi_\mathrm{max}}{v}\int_0^1\frac{\mathrm du}{\sqrt{1-u^{5/2}}}
///    = 2.9433\\,\frac{\xi_\mathrm{max}}{v}
///    = 3.2181\left(\frac{m_\mathrm{eff}^2}{K^2 v}\right)^{1/5}. $$
///
/// ```
/// use mrfluid::{integrate::hertz_collision_time, Hertz};
/// let h = Hertz::new(200e9, 0.29)?;
/// let m = 4.12e-15; // 1 um iron sphere [kg]
/// let t = hertz_collision_time(&h, 0.5e-6, 0.5e-6, m, m, 1e-3);
/// assert!(t > 1.2e-8 && t < 1.3e-8); // 12 ns, 4 pm largest overlap
/// // slower impacts last longer: t ~ v^(-1/5)
/// let t2 = hertz_collision_time(&h, 0.5e-6, 0.5e-6, m, m, 1e-3 / 32.0);
/// assert!((t2 / t - 2.0).abs() < 1e-12);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
pub fn hertz_collision_time(
    hertz: &Hertz,
    r_i: f64,
    r_j: f64,
    m_i: f64,
    m_j: f64,
    speed: f64,
) -> f64 {
    2.0 * HERTZ_DURATION_INTEGRAL * hertz_max_overlap(hertz, r_i, r_j, m_i, m_j, speed) / speed
}

/// Linearised stiffness $k = \mathrm dF/\mathrm d\xi = \tfrac32 K\xi^{1/2}$ [N/m] of a
/// Hertz contact loaded by the force `force` \[N\].
fn hertz_stiffness_at_force(hertz: &Hertz, r_i: f64, r_j: f64, force: f64) -> f64 {
    let k = 2.0 / 3.0 * hertz.modulus() * reduced(r_i, r_j).sqrt();
    1.5 * k * hertz.overlap_at_force(r_i, r_j, force).sqrt()
}

/// The scales of a scene that bound its time step; build with [`TimeStepScales::new`] and
/// the `with_*` methods, then pass to [`TimeStep::estimate`]. The estimates assume the
/// closest case of two equal mobile spheres (reduced mass $m/2$, $R_\mathrm{eff} = R/2$).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeStepScales {
    radius: f64,
    density: f64,
    hertz: Option<Hertz>,
    viscosity: Option<f64>,
    impact_speed: Option<f64>,
    force: Option<f64>,
    displacement: Option<(f64, f64)>,
}

fn positive(name: &'static str, value: f64) -> Result<f64, ParameterError> {
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(ParameterError::NotPositive { name, value })
    }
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
            hertz: None,
            viscosity: None,
            impact_speed: None,
            force: None,
            displacement: None,
        })
    }

    /// The contact law.
    pub fn with_contacts(mut self, hertz: &Hertz) -> Self {
        self.hertz = Some(*hertz);
        self
    }

    /// The viscosity \[Pa s\] of the fluid (Stokes drag).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_viscosity(mut self, viscosity: f64) -> Result<Self, ParameterError> {
        self.viscosity = Some(positive("viscosity [Pa s]", viscosity)?);
        Ok(self)
    }

    /// The normal impact speed [m/s] of colliding particles (Hertz collision duration).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite value.
    pub fn with_impact_speed(mut self, speed: f64) -> Result<Self, ParameterError> {
        self.impact_speed = Some(positive("impact speed [m/s]", speed)?);
        Ok(self)
    }

    /// The force \[N\] that loads the contacts (for MR fluids the dipole attraction of
    /// touching particles, e.g. 3e-7 N for saturated 1 µm iron spheres): the contacts are
    /// linearised at the overlap where the Hertz force equals it.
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
}

/// Characteristic times of a scene and the time step they allow.
///
/// Candidates, each used where the inputs allow and the integrator needs it:
///
/// | time | formula | velocity Verlet | overdamped |
/// |---|---|---|---|
/// | Hertz collision duration $t_c$ | [`hertz_collision_time`] | $\Delta t \le t_c/50$; limit $2/\omega_\mathrm{max}$ | - |
/// | linearised contact period $T$ | $2\pi\sqrt{m_\mathrm{eff}/k}$, $k = \mathrm dF/\mathrm d\xi$ at the force scale | $\Delta t \le T/50$; limit $T/\pi$ | - |
/// | overdamped contact relaxation $\tau_c$ | $\gamma/(2k)$, $\gamma = 6\pi\eta R$ | - | $\Delta t \le \tau_c/5$; limit $\tau_c$ (contacts in series relax faster) |
/// | Stokes relaxation $\tau$ | [`stokes_relaxation_time`] | $\Delta t \le \tau/10$; limit $2\tau$ | validity needs $\Delta t \gg \tau$ |
/// | displacement time | $\delta_\mathrm{max}/v$ | $\Delta t \le \delta_\mathrm{max}/v$; limit $10\times$ | same |
///
/// The limits are the stability bounds of the schemes on the linearised problem (explicit
/// Euler and Verlet are stable for $\lambda\Delta t < 2$, $\omega\Delta t < 2$).
///
/// ```
/// use mrfluid::{integrate::{TimeStep, TimeStepScales}, Hertz, Overdamped, VelocityVerlet};
/// // 1 um iron spheres, a softened contact (Y = 10 MPa), 0.1 Pa s oil, 0.3 uN contact loads
/// let scales = TimeStepScales::new(0.5e-6, 7874.0)?
///     .with_contacts(&Hertz::new(1e7, 0.3)?)
///     .with_viscosity(0.1)?
///     .with_force(3e-7)?;
/// let od = TimeStep::estimate(&scales, Overdamped::new().into())?;
/// let dt = od.recommended();
/// assert!(od.check(dt).is_ok() && od.check(3.0 * od.limit()).is_err());
/// assert!(dt > od.stokes_relaxation.unwrap()); // overdamped is valid here
/// let vv = TimeStep::estimate(&scales, VelocityVerlet::new().into())?;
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
///     .with_contacts(&Hertz::new(200e9, 0.29)?)
///     .with_viscosity(0.1)?
///     .with_force(3e-7)?;
/// let ts = TimeStep::estimate(&iron, Overdamped::new().into())?;
/// let (tc, tau) = (ts.contact_relaxation.unwrap(), ts.stokes_relaxation.unwrap());
/// assert!(tc > 2e-10 && tc < 4e-10 && tc < tau);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct TimeStep {
    /// The scheme the step is meant for.
    pub integrator: Integrator,
    /// Hertz collision duration $t_c$ \[s\] at the impact speed.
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
        integrator: Integrator,
    ) -> Result<Self, ParameterError> {
        let r = scales.radius;
        let m = scales.mass();
        let gamma = scales
            .viscosity
            .map(|eta| 6.0 * std::f64::consts::PI * eta * r);
        let collision = match (scales.hertz, scales.impact_speed) {
            (Some(h), Some(v)) => {
                let t = hertz_collision_time(&h, r, r, m, m, v);
                let xi = hertz_max_overlap(&h, r, r, m, m, v);
                let k = 2.0 / 3.0 * h.modulus() * (0.5 * r).sqrt() * 1.5 * xi.sqrt();
                Some((t, 2.0 / (k / (0.5 * m)).sqrt()))
            }
            _ => None,
        };
        let stiffness = match (scales.hertz, scales.force) {
            (Some(h), Some(f)) => Some(hertz_stiffness_at_force(&h, r, r, f)),
            _ => None,
        };
        let contact_period = stiffness.map(|k| 2.0 * std::f64::consts::PI * (0.5 * m / k).sqrt());
        let contact_relaxation = match (stiffness, gamma) {
            (Some(k), Some(g)) => Some(g / (2.0 * k)),
            _ => None,
        };
        let stokes_relaxation = scales
            .viscosity
            .map(|eta| stokes_relaxation_time(r, scales.density, eta));
        let displacement_time = scales.displacement.map(|(d, v)| d / v);

        // (recommended, limit, reason) candidates
        let mut candidates: [Option<(f64, f64, &'static str)>; 4] = [None; 4];
        match integrator {
            Integrator::VelocityVerlet(_) => {
                candidates[0] = collision.map(|(t, lim)| {
                    (
                        t / 50.0,
                        lim,
                        "velocity Verlet is unstable for the Hertz collision",
                    )
                });
                candidates[1] = contact_period.map(|t| {
                    (
                        t / 50.0,
                        t / std::f64::consts::PI,
                        "velocity Verlet is unstable for the loaded Hertz contact",
                    )
                });
                candidates[2] = stokes_relaxation.map(|tau| {
                    (
                        tau / 10.0,
                        2.0 * tau,
                        "explicit Stokes drag in velocity Verlet is unstable above 2 tau; \
                         use the overdamped integrator",
                    )
                });
            }
            Integrator::Overdamped(_) => {
                candidates[0] = contact_relaxation.map(|t| {
                    // Explicit Euler on one linearised contact is stable below 2 tau_c, but a
                    // particle with z contacts relaxes z times faster: chains (z = 2) fail
                    // near 1.6 tau_c. The limit is tau_c; dense clusters may need less, which
                    // the step's overlap check catches (with rollback).
                    (
                        t / 5.0,
                        t,
                        "the overdamped contact relaxation is unstable (limit: the contact \
                         relaxation time gamma / 2k)",
                    )
                });
            }
        }
        candidates[3] = displacement_time.map(|t| {
            (
                t,
                10.0 * t,
                "particles move more than 10 times the largest displacement per step",
            )
        });
        let mut best: Option<(f64, f64, &'static str)> = None;
        for (rec, lim, why) in candidates.into_iter().flatten() {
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
            integrator,
            collision_time: collision.map(|c| c.0),
            contact_period,
            contact_relaxation,
            stokes_relaxation,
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
