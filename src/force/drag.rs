//! The drag seam: [`Drag`].

use std::fmt::Debug;

use glam::DVec3;

use super::ForceContext;

/// A linear drag law: a drag coefficient per radius and a fluid velocity field.
/// Implementable outside the crate.
///
/// The drag is the resistance of the carrier fluid to a particle's motion relative to the
/// fluid, $\mathbf F_i = \gamma_i\\,(\mathbf v_\mathrm{fluid}(\mathbf r_i, t) -
/// \mathbf v_i)$.
///
/// The system uses one drag in two roles: as a force under [`crate::VelocityVerlet`], and as
/// the mobility $1/\gamma_i$ of [`crate::Overdamped`], where
/// $\mathbf v_i = \mathbf v_\mathrm{fluid} + \mathbf F_i/\gamma_i$. The time-step estimate
/// reads $\gamma$ at the smallest radius. All three come from the two methods of the trait,
/// so a drag written outside the crate takes part in both integrators and in the time-step
/// check exactly as [`crate::Stokes`] does.
///
/// Rotation is resisted in the same way, $\mathbf T_i = \gamma_{r,i}\\,
/// (\boldsymbol\omega_\mathrm{fluid} - \boldsymbol\omega_i)$, with the provided
/// [`rotational_drag_coefficient`](Drag::rotational_drag_coefficient) (Stokes:
/// $8\pi\eta R^3$) and [`fluid_angular_velocity`](Drag::fluid_angular_velocity) (half the
/// vorticity): a torque under velocity Verlet, the rotational mobility of
/// [`crate::Overdamped`].
pub trait Drag: Debug + Send + Sync {
    /// Short name for reports.
    fn name(&self) -> &'static str;

    /// Drag coefficient $\gamma$ [kg/s] of a sphere of radius `radius` \[m\]: the inverse of
    /// its mobility (Stokes: $6\pi\eta R$). Must be positive and finite for every radius of
    /// the scene (checked when the system is built).
    fn drag_coefficient(&self, radius: f64) -> f64;

    /// Velocity [m/s] of the fluid at position `position` \[m\] and time `time` \[s\]
    /// (default: at rest).
    fn fluid_velocity(&self, _position: DVec3, _time: f64) -> DVec3 {
        DVec3::ZERO
    }

    /// The carrier fluid's Newtonian viscosity $\eta$ \[Pa s\], where the law has one
    /// (Stokes: its $\eta$); default `None`. The stress queries use it for the solvent's
    /// own stress $\eta\dot\gamma$ between moving walls (`System::stress`,
    /// `System::walls`); a drag that returns `None` contributes no solvent stress there.
    fn newtonian_viscosity(&self) -> Option<f64> {
        None
    }

    /// Rotational drag coefficient $\gamma_r$ [N m s] of a sphere of radius `radius` \[m\]:
    /// the torque is $\gamma_r(\boldsymbol\omega_\mathrm{fluid} - \boldsymbol\omega)$.
    /// Default: the Stokes ratio of the rotational to the translational coefficient,
    /// $\gamma_r = \tfrac43\gamma R^2$ ($8\pi\eta R^3$ for $\gamma = 6\pi\eta R$).
    /// Return `None` for a drag without rotational resistance: the particles then feel no
    /// drag torque, and [`crate::Overdamped`] does not rotate them (their angular
    /// velocities stay zero). Must be positive and finite where it is `Some` (checked when
    /// the system is built).
    fn rotational_drag_coefficient(&self, radius: f64) -> Option<f64> {
        Some(4.0 / 3.0 * self.drag_coefficient(radius) * radius * radius)
    }

    /// Angular velocity [rad/s] of the fluid at position `position` \[m\] and time `time`
    /// \[s\], half its vorticity, $\boldsymbol\omega_\mathrm{fluid} = \tfrac12\nabla\times
    /// \mathbf v_\mathrm{fluid}$, the spin of a free torque-free sphere (default: zero).
    fn fluid_angular_velocity(&self, _position: DVec3, _time: f64) -> DVec3 {
        DVec3::ZERO
    }

    /// Adds the drag torque $\gamma_{r,i}(\boldsymbol\omega_\mathrm{fluid} -
    /// \boldsymbol\omega_i)$ \[N m\] on every mobile particle of `ctx` to `torques` (angular
    /// velocities from the context, zero when it has none). The loop the system runs under
    /// velocity Verlet; not meant to be overridden.
    fn add_torques(&self, ctx: &ForceContext<'_>, torques: &mut [DVec3]) {
        let n = ctx.n_mobile();
        let t = ctx.time();
        let (p, w, r) = (ctx.positions(), ctx.angular_velocities(), ctx.radii());
        for i in 0..n {
            if let Some(g) = self.rotational_drag_coefficient(r[i]) {
                let omega = w.get(i).copied().unwrap_or(DVec3::ZERO);
                torques[i] += g * (self.fluid_angular_velocity(p[i], t) - omega);
            }
        }
    }

    /// Adds the drag force $\gamma_i(\mathbf v_\mathrm{fluid} - \mathbf v_i)$ \[N\] on every
    /// mobile particle of `ctx` to `forces` (fixed particles feel none). The loop the system
    /// runs under velocity Verlet; not meant to be overridden.
    fn add_forces(&self, ctx: &ForceContext<'_>, forces: &mut [DVec3]) {
        let n = ctx.n_mobile();
        let t = ctx.time();
        let (p, v, r) = (ctx.positions(), ctx.velocities(), ctx.radii());
        for i in 0..n {
            forces[i] += self.drag_coefficient(r[i]) * (self.fluid_velocity(p[i], t) - v[i]);
        }
    }
}
