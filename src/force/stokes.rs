use std::fmt;
use std::sync::Arc;

use glam::DVec3;

use super::Drag;
use crate::error::ParameterError;

/// The velocity field of the carrier oil, $\mathbf v_\mathrm{fluid}(\mathbf r, t)$ of Eq. 5.
#[derive(Clone, Default)]
#[non_exhaustive]
pub enum FluidVelocity {
    /// Fluid at rest, $\mathbf v_\mathrm{fluid} = 0$.
    #[default]
    Rest,
    /// Uniform flow with this velocity [m/s].
    Uniform(DVec3),
    /// Plane Couette flow between the walls (the clutch's shear flow): velocity `v_lo`
    /// [m/s] at `z_lo` \[m\], `v_hi` [m/s] at `z_hi` \[m\], linear in between,
    ///
    /// $$ \mathbf v_\mathrm{fluid}(z) = \mathbf v_\mathrm{lo} + \frac{z - z_\mathrm{lo}}
    ///    {z_\mathrm{hi} - z_\mathrm{lo}}\\,(\mathbf v_\mathrm{hi} - \mathbf v_\mathrm{lo}), $$
    ///
    /// and equal to the wall velocity beyond each wall (z is clamped to
    /// $[z_\mathrm{lo}, z_\mathrm{hi}]$). Shear rate
    /// $\dot\gamma = |\mathbf v_\mathrm{hi} - \mathbf v_\mathrm{lo}|/(z_\mathrm{hi} - z_\mathrm{lo})$.
    Couette {
        /// Lower plane \[m\].
        z_lo: f64,
        /// Fluid velocity at the lower plane [m/s].
        v_lo: DVec3,
        /// Upper plane \[m\] (`> z_lo`).
        z_hi: f64,
        /// Fluid velocity at the upper plane [m/s].
        v_hi: DVec3,
    },
    /// Any field: position \[m\], time \[s\] $\mapsto$ velocity [m/s].
    Custom(Arc<dyn Fn(DVec3, f64) -> DVec3 + Send + Sync>),
}

impl fmt::Debug for FluidVelocity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Rest => f.write_str("Rest"),
            Self::Uniform(v) => f.debug_tuple("Uniform").field(v).finish(),
            Self::Couette {
                z_lo,
                v_lo,
                z_hi,
                v_hi,
            } => f
                .debug_struct("Couette")
                .field("z_lo", z_lo)
                .field("v_lo", v_lo)
                .field("z_hi", z_hi)
                .field("v_hi", v_hi)
                .finish(),
            Self::Custom(_) => f.write_str("Custom(..)"),
        }
    }
}

impl FluidVelocity {
    /// The fluid velocity [m/s] at position `p` \[m\] and time `t` \[s\].
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, FluidVelocity};
    /// let flow = FluidVelocity::Couette {
    ///     z_lo: 0.0, v_lo: DVec3::ZERO, z_hi: 10e-6, v_hi: DVec3::new(1e-3, 0.0, 0.0),
    /// };
    /// let v = flow.at(DVec3::new(0.0, 0.0, 2.5e-6), 0.0);
    /// assert!((v.x - 0.25e-3).abs() < 1e-18);
    /// ```
    #[inline]
    pub fn at(&self, p: DVec3, t: f64) -> DVec3 {
        match self {
            Self::Rest => DVec3::ZERO,
            Self::Uniform(v) => *v,
            Self::Couette {
                z_lo,
                v_lo,
                z_hi,
                v_hi,
            } => {
                let s = ((p.z - z_lo) / (z_hi - z_lo)).clamp(0.0, 1.0);
                *v_lo + s * (*v_hi - *v_lo)
            }
            Self::Custom(f) => f(p, t),
        }
    }

    /// The fluid's angular velocity [rad/s] at `p` \[m\], half its vorticity,
    /// $\tfrac12\nabla\times\mathbf v_\mathrm{fluid}$: zero for rest and uniform flow; for
    /// Couette flow, with $\Delta\mathbf v = \mathbf v_\mathrm{hi} - \mathbf v_\mathrm{lo}$
    /// and gap $h = z_\mathrm{hi} - z_\mathrm{lo}$,
    ///
    /// $$ \boldsymbol\omega_\mathrm{fluid} = \frac{1}{2h}\\,(-\Delta v_y,\\, \Delta v_x,\\, 0) $$
    ///
    /// between the planes (shear $\dot\gamma$ along x with the gradient along z:
    /// $(0, \dot\gamma/2, 0)$) and zero beyond them, where the flow is uniform. A
    /// [`Custom`](Self::Custom) field carries no vorticity here (zero): give it with a
    /// [`Drag`] of your own.
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, FluidVelocity};
    /// let flow = FluidVelocity::Couette {
    ///     z_lo: 0.0, v_lo: DVec3::ZERO, z_hi: 10e-6, v_hi: DVec3::new(1e-3, 0.0, 0.0),
    /// };
    /// // shear rate 100 1/s: the fluid turns at 50 rad/s about y
    /// assert_eq!(flow.angular_velocity_at(DVec3::new(0.0, 0.0, 5e-6), 0.0), DVec3::new(0.0, 50.0, 0.0));
    /// ```
    #[inline]
    pub fn angular_velocity_at(&self, p: DVec3, _t: f64) -> DVec3 {
        match self {
            Self::Couette {
                z_lo,
                v_lo,
                z_hi,
                v_hi,
            } if p.z >= *z_lo && p.z <= *z_hi => {
                let g = (*v_hi - *v_lo) / (z_hi - z_lo);
                DVec3::new(-0.5 * g.y, 0.5 * g.x, 0.0)
            }
            _ => DVec3::ZERO,
        }
    }

    fn validate(&self) -> Result<(), ParameterError> {
        let finite = |name, v: DVec3| match v.to_array().into_iter().find(|c| !c.is_finite()) {
            None => Ok(()),
            Some(value) => Err(ParameterError::NotFinite { name, value }),
        };
        match self {
            Self::Rest | Self::Custom(_) => Ok(()),
            Self::Uniform(v) => finite("uniform fluid velocity [m/s]", *v),
            Self::Couette {
                z_lo,
                v_lo,
                z_hi,
                v_hi,
            } => {
                finite("Couette v_lo [m/s]", *v_lo)?;
                finite("Couette v_hi [m/s]", *v_hi)?;
                if !z_lo.is_finite() {
                    return Err(ParameterError::NotFinite {
                        name: "Couette z_lo [m]",
                        value: *z_lo,
                    });
                }
                let gap = z_hi - z_lo;
                if !(gap > 0.0 && gap.is_finite()) {
                    return Err(ParameterError::NotPositive {
                        name: "Couette gap z_hi - z_lo [m]",
                        value: gap,
                    });
                }
                Ok(())
            }
        }
    }
}

/// Stokes drag of the carrier oil on each mobile particle (paper Eq. 5):
///
/// $$ \mathbf F_i^\mathrm{Stokes} = 6\pi\eta R_i\\,(\mathbf v_\mathrm{fluid}(\mathbf r_i, t) -
///    \mathbf v_i), \tag{5} $$
///
/// with $\eta$ the viscosity \[Pa s\], $R_i$ the radius \[m\] and $\mathbf v_\mathrm{fluid}$ a
/// [`FluidVelocity`]. Fixed particles (indices `>= n_mobile`) feel no drag. Rotation
/// meets the Stokes torque $8\pi\eta R_i^3(\boldsymbol\omega_\mathrm{fluid} -
/// \boldsymbol\omega_i)$ with $\boldsymbol\omega_\mathrm{fluid}$ half the vorticity
/// ([`FluidVelocity::angular_velocity_at`]). A scene takes it
/// as its [`Drag`] (`SystemBuilder::drag`).
///
/// With [`crate::integrate::Overdamped`] the drag is not added as a force but used as the
/// mobility: $\mathbf v_i = \mathbf v_\mathrm{fluid} + \mathbf F_i/(6\pi\eta R_i)$
/// ([`drag_coefficients`](Self::drag_coefficients),
/// [`fluid_velocities`](Self::fluid_velocities)).
///
/// ```
/// use mrfluid::{glam::DVec3, Drag, ForceContext, Stokes};
/// let oil = Stokes::new(0.1)?;
/// let (pos, vel, radii) = ([DVec3::ZERO], [DVec3::new(1e-3, 0.0, 0.0)], [0.5e-6]);
/// let mut f = [DVec3::ZERO];
/// oil.add_forces(&ForceContext::new(&pos, &vel, &radii), &mut f);
/// // F = -6 pi eta R v
/// let expect = -6.0 * std::f64::consts::PI * 0.1 * 0.5e-6 * 1e-3;
/// assert!((f[0].x - expect).abs() < 1e-15 * expect.abs());
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Stokes {
    viscosity: f64,
    flow: FluidVelocity,
}

impl Stokes {
    /// Stokes drag in a fluid of viscosity `viscosity` \[Pa s\] at rest (MR carrier oils:
    /// about 0.01 to 0.3 Pa s).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite viscosity.
    pub fn new(viscosity: f64) -> Result<Self, ParameterError> {
        if !(viscosity > 0.0 && viscosity.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "viscosity [Pa s]",
                value: viscosity,
            });
        }
        Ok(Self {
            viscosity,
            flow: FluidVelocity::Rest,
        })
    }

    /// Sets the fluid's velocity field.
    ///
    /// # Errors
    /// [`ParameterError::NotFinite`] for non-finite velocities or planes,
    /// [`ParameterError::NotPositive`] for a Couette flow with `z_hi <= z_lo`.
    pub fn with_flow(mut self, flow: FluidVelocity) -> Result<Self, ParameterError> {
        flow.validate()?;
        self.flow = flow;
        Ok(self)
    }

    /// The viscosity $\eta$ \[Pa s\].
    pub fn viscosity(&self) -> f64 {
        self.viscosity
    }

    /// The fluid's velocity field.
    pub fn flow(&self) -> &FluidVelocity {
        &self.flow
    }

    /// Fluid velocity [m/s] at position `p` \[m\] and time `t` \[s\].
    #[inline]
    pub fn fluid_velocity(&self, p: DVec3, t: f64) -> DVec3 {
        self.flow.at(p, t)
    }

    /// Drag coefficient $\gamma = 6\pi\eta R$ [kg/s] of a sphere of radius `radius` \[m\].
    ///
    /// ```
    /// let oil = mrfluid::Stokes::new(0.1)?;
    /// assert!((oil.drag_coefficient(0.5e-6) - 9.42477796076938e-7).abs() < 1e-20);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    #[inline]
    pub fn drag_coefficient(&self, radius: f64) -> f64 {
        6.0 * std::f64::consts::PI * self.viscosity * radius
    }

    /// Rotational drag coefficient $\gamma_r = 8\pi\eta R^3$ [N m s] of a sphere of radius
    /// `radius` \[m\] (the Stokes torque on a sphere turning at $\boldsymbol\omega$
    /// relative to the fluid is $-8\pi\eta R^3\boldsymbol\omega$).
    ///
    /// ```
    /// let oil = mrfluid::Stokes::new(0.1)?;
    /// let r = 0.5e-6;
    /// let g = oil.rotational_drag_coefficient(r);
    /// assert!((g - 8.0 * std::f64::consts::PI * 0.1 * r * r * r).abs() < 1e-15 * g);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    #[inline]
    pub fn rotational_drag_coefficient(&self, radius: f64) -> f64 {
        8.0 * std::f64::consts::PI * self.viscosity * radius * radius * radius
    }

    /// Writes $6\pi\eta R_i$ [kg/s] for every radius \[m\] into `out` (same length; the
    /// overdamped integrator's inverse mobilities).
    pub fn drag_coefficients(&self, radii: &[f64], out: &mut [f64]) {
        debug_assert_eq!(radii.len(), out.len());
        for (o, &r) in out.iter_mut().zip(radii) {
            *o = self.drag_coefficient(r);
        }
    }

    /// Writes the fluid velocity [m/s] at every position \[m\] at time `t` \[s\] into `out`
    /// (same length).
    pub fn fluid_velocities(&self, positions: &[DVec3], t: f64, out: &mut [DVec3]) {
        debug_assert_eq!(positions.len(), out.len());
        for (o, &p) in out.iter_mut().zip(positions) {
            *o = self.flow.at(p, t);
        }
    }
}

impl Drag for Stokes {
    fn name(&self) -> &'static str {
        "stokes"
    }

    #[inline]
    fn drag_coefficient(&self, radius: f64) -> f64 {
        Stokes::drag_coefficient(self, radius)
    }

    #[inline]
    fn fluid_velocity(&self, position: DVec3, time: f64) -> DVec3 {
        self.flow.at(position, time)
    }

    #[inline]
    fn rotational_drag_coefficient(&self, radius: f64) -> Option<f64> {
        Some(Stokes::rotational_drag_coefficient(self, radius))
    }

    #[inline]
    fn fluid_angular_velocity(&self, position: DVec3, time: f64) -> DVec3 {
        self.flow.angular_velocity_at(position, time)
    }

    fn newtonian_viscosity(&self) -> Option<f64> {
        Some(self.viscosity)
    }
}
