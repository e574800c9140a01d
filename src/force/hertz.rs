use super::contact::{Collision, ContactHistory, ContactLaw, ContactPair, PairForce};
use crate::error::ParameterError;

/// Effective radius $R_\mathrm{eff} = R_iR_j/(R_i+R_j)$ \[m\], computed as
/// $1/(1/R_i + 1/R_j)$ so that an infinite radius (a flat wall) gives $R_\mathrm{eff} = R_i$.
#[inline]
fn effective_radius(r_i: f64, r_j: f64) -> f64 {
    1.0 / (1.0 / r_i + 1.0 / r_j)
}

/// Magnitude \[N\] of the Hertz normal force (paper Eq. 6) between spheres of radii `r_i`,
/// `r_j` \[m\] at overlap `overlap` $= \xi = R_i + R_j - r_{ij}$ \[m\], for the contact
/// modulus `modulus` $= Y/(1-\nu^2)$ \[Pa\]:
///
/// $$ F = \frac{2}{3}\\,\frac{Y}{1-\nu^2}\\,\sqrt{R_\mathrm{eff}}\\;\xi^{3/2},\qquad
///    R_\mathrm{eff} = \frac{R_iR_j}{R_i+R_j}. \tag{6} $$
///
/// Zero for $\xi \le 0$ (no contact). A radius may be `f64::INFINITY` (a flat wall:
/// $R_\mathrm{eff} = R_i$).
///
/// ```
/// use mrfluid::force::hertz_force;
/// // Y/(1-nu^2) = 1.5 GPa, equal spheres R = 1 um (R_eff = 0.5 um), overlap 10 nm:
/// let f = hertz_force(1.5e9, 1e-6, 1e-6, 1e-8);
/// let expect = 2.0 / 3.0 * 1.5e9 * (0.5e-6f64).sqrt() * (1e-8f64).powf(1.5);
/// assert!((f - expect).abs() < 1e-15 * expect);
/// assert_eq!(hertz_force(1.5e9, 1e-6, 1e-6, -1e-9), 0.0);
/// ```
#[inline]
pub fn hertz_force(modulus: f64, r_i: f64, r_j: f64, overlap: f64) -> f64 {
    if overlap > 0.0 {
        2.0 / 3.0 * modulus * effective_radius(r_i, r_j).sqrt() * overlap * overlap.sqrt()
    } else {
        0.0
    }
}

/// Elastic energy \[J\] stored in a Hertz contact (the potential of Eq. 6, with
/// $F = \mathrm dU/\mathrm d\xi$), same arguments as [`hertz_force`]:
///
/// $$ U = \frac{4}{15}\\,\frac{Y}{1-\nu^2}\\,\sqrt{R_\mathrm{eff}}\\;\xi^{5/2} = \frac25 F\xi. $$
///
/// ```
/// use mrfluid::force::{hertz_energy, hertz_force};
/// let (e, r, xi) = (1.5e9, 0.5e-6, 2e-9);
/// assert!((hertz_energy(e, r, r, xi) - 0.4 * hertz_force(e, r, r, xi) * xi).abs() < 1e-30);
/// ```
#[inline]
pub fn hertz_energy(modulus: f64, r_i: f64, r_j: f64, overlap: f64) -> f64 {
    0.4 * hertz_force(modulus, r_i, r_j, overlap) * overlap.max(0.0)
}

/// Hertzian normal repulsion between spheres (paper Eq. 6), with optional viscoelastic
/// normal damping:
///
/// $$ \mathbf F_i^n = \frac{2}{3}\\,\frac{Y}{1-\nu^2}\\,\sqrt{R_\mathrm{eff}}
///    \left(\xi^{3/2} + \tfrac32 A\\,\xi^{1/2}\dot\xi\right)
///    \frac{\mathbf r_{ij}}{r_{ij}},\qquad \xi = \max(R_i+R_j-r_{ij}, 0), $$
///
/// | symbol | meaning | unit |
/// |---|---|---|
/// | $Y$ | Young's modulus | \[Pa\] |
/// | $\nu$ | Poisson's ratio | 1 |
/// | $R_\mathrm{eff}$ | $R_iR_j/(R_i+R_j)$ | \[m\] |
/// | $\xi$ | overlap | \[m\] |
/// | $A$ | dissipative time of the damping (0 by default: the paper's purely elastic law) | \[s\] |
///
/// The damping term (Brilliantov et al., viscoelastic spheres) uses the closing speed
/// $\dot\xi = -(\mathbf v_i - \mathbf v_j)\cdot\mathbf r_{ij}/r_{ij}$; the total is clipped
/// at zero so that a contact never pulls. Tangential forces are not modelled here (as in the
/// paper); [`crate::HertzMindlin`] adds friction, rotation and restitution damping.
///
/// The law is the same for every pair of radii, including contacts with wall particles.
/// A scene takes it as its [`ContactLaw`] (`SystemBuilder::contacts`); on its own,
/// [`ContactLaw::add_forces`] evaluates it on a [`ForceContext`](crate::ForceContext).
/// The collision mechanics the time-step estimate needs are methods:
/// [`collision_time`](Self::collision_time), [`max_overlap`](Self::max_overlap),
/// [`stiffness`](Self::stiffness).
///
/// ```
/// use mrfluid::{glam::DVec3, ContactLaw, ForceContext, Hertz};
/// let hertz = Hertz::new(200e9, 0.29)?;
/// // two touching 0.5 um spheres pressed 1 nm together
/// let pos = [DVec3::ZERO, DVec3::new(1e-6 - 1e-9, 0.0, 0.0)];
/// let (vel, radii) = ([DVec3::ZERO; 2], [0.5e-6; 2]);
/// let mut forces = [DVec3::ZERO; 2];
/// let stats = hertz.add_forces(&ForceContext::new(&pos, &vel, &radii), &mut forces);
/// let f = hertz.force_magnitude(0.5e-6, 0.5e-6, 1e-9);
/// assert!((forces[1].x - f).abs() < 1e-12 * f && (forces[0] + forces[1]).length() == 0.0);
/// assert_eq!(stats.contacts, 1);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hertz {
    young: f64,
    poisson: f64,
    modulus: f64,
    damping: f64,
}

impl Hertz {
    /// The Hertz law for Young's modulus `young` \[Pa\] and Poisson's ratio `poisson`, without
    /// damping. Iron: $Y \approx 200$ GPa, $\nu \approx 0.29$; simulations often use a
    /// softer $Y$ to allow larger time steps ([`crate::integrate::TimeStep`]).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `young`;
    /// [`ParameterError::OutOfRange`] unless $-1 < \nu < 0.5$.
    pub fn new(young: f64, poisson: f64) -> Result<Self, ParameterError> {
        if !(young > 0.0 && young.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "Young's modulus [Pa]",
                value: young,
            });
        }
        if !(poisson > -1.0 && poisson < 0.5) {
            return Err(ParameterError::OutOfRange {
                name: "Poisson's ratio",
                value: poisson,
                range: "(-1, 0.5)",
            });
        }
        Ok(Self {
            young,
            poisson,
            modulus: young / (1.0 - poisson * poisson),
            damping: 0.0,
        })
    }

    /// Adds viscoelastic normal damping with dissipative time `time` \[s\] (the $A$ of the
    /// type docs; 0 switches it off). The restitution coefficient then depends on the impact
    /// speed; $A$ of order $10^{-3}$ of the contact time gives weak damping.
    ///
    /// # Errors
    /// [`ParameterError::Negative`] for a negative or non-finite `time`.
    pub fn with_damping(mut self, time: f64) -> Result<Self, ParameterError> {
        if !(time >= 0.0 && time.is_finite()) {
            return Err(ParameterError::Negative {
                name: "Hertz damping time [s]",
                value: time,
            });
        }
        self.damping = time;
        Ok(self)
    }

    /// Young's modulus $Y$ \[Pa\].
    pub fn young(&self) -> f64 {
        self.young
    }

    /// Poisson's ratio $\nu$.
    pub fn poisson(&self) -> f64 {
        self.poisson
    }

    /// The contact modulus $Y/(1-\nu^2)$ \[Pa\].
    pub fn modulus(&self) -> f64 {
        self.modulus
    }

    /// The damping time $A$ \[s\] (0: purely elastic).
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// Elastic force magnitude \[N\] for radii `r_i`, `r_j` \[m\] at overlap `overlap` \[m\]
    /// ([`hertz_force`]).
    #[inline]
    pub fn force_magnitude(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        hertz_force(self.modulus, r_i, r_j, overlap)
    }

    /// Elastic energy \[J\] for radii `r_i`, `r_j` \[m\] at overlap `overlap` \[m\]
    /// ([`hertz_energy`]).
    #[inline]
    pub fn energy_of(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        hertz_energy(self.modulus, r_i, r_j, overlap)
    }

    /// Overlap \[m\] at which the elastic force equals `force` \[N\], the inverse of
    /// [`force_magnitude`](Self::force_magnitude): $\xi = \left(3F/(2E^\prime\sqrt{R_\mathrm{eff}})
    /// \right)^{2/3}$ with $E^\prime = Y/(1-\nu^2)$.
    ///
    /// ```
    /// let h = mrfluid::Hertz::new(200e9, 0.29)?;
    /// let xi = h.overlap_at_force(0.5e-6, 0.5e-6, 3e-7);
    /// assert!((h.force_magnitude(0.5e-6, 0.5e-6, xi) - 3e-7).abs() < 1e-20);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn overlap_at_force(&self, r_i: f64, r_j: f64, force: f64) -> f64 {
        let k = 2.0 / 3.0 * self.modulus * effective_radius(r_i, r_j).sqrt();
        (force.max(0.0) / k).powf(2.0 / 3.0)
    }

    /// The prefactor $K = \tfrac23 E^\prime\sqrt{R_\mathrm{eff}}$ [N/m^(3/2)] of $F = K\xi^{3/2}$.
    #[inline]
    fn prefactor(&self, r_i: f64, r_j: f64) -> f64 {
        2.0 / 3.0 * self.modulus * effective_radius(r_i, r_j).sqrt()
    }

    /// Linearised stiffness $k = \mathrm dF/\mathrm d\xi = \tfrac32 K\xi^{1/2}$ [N/m] of the
    /// contact of radii `r_i`, `r_j` \[m\] at overlap `overlap` \[m\] (0 without contact).
    pub fn stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        1.5 * self.prefactor(r_i, r_j) * overlap.max(0.0).sqrt()
    }

    /// Largest overlap \[m\] of an elastic collision of spheres with radii `r_i`, `r_j`
    /// \[m\] and masses `m_i`, `m_j` \[kg\] (infinite for a fixed partner) at normal impact
    /// speed `speed` [m/s]. Energy balance $\tfrac12 m_\mathrm{eff}v^2 = \tfrac25 K\xi_\mathrm{max}^{5/2}$
    /// with $F = K\xi^{3/2}$, $K = \tfrac23 E^\prime\sqrt{R_\mathrm{eff}}$:
    ///
    /// $$ \xi_\mathrm{max} = \left(\frac{5 m_\mathrm{eff} v^2}{4K}\right)^{2/5}. $$
    pub fn max_overlap(&self, r_i: f64, r_j: f64, m_i: f64, m_j: f64, speed: f64) -> f64 {
        let k = self.prefactor(r_i, r_j);
        (1.25 * reduced(m_i, m_j) * speed * speed / k).powf(0.4)
    }

    /// Duration \[s\] of an elastic collision (same arguments as
    /// [`max_overlap`](Self::max_overlap)), from integrating $m_\mathrm{eff}\ddot\xi = -K\xi^{3/2}$:
    ///
    /// $$ t_c = 2\\,\frac{\xi_\mathrm{max}}{v}\int_0^1\frac{\mathrm du}{\sqrt{1-u^{5/2}}}
    ///    = 2.9433\\,\frac{\xi_\mathrm{max}}{v}
    ///    = 3.2181\left(\frac{m_\mathrm{eff}^2}{K^2 v}\right)^{1/5}. $$
    ///
    /// ```
    /// use mrfluid::Hertz;
    /// let h = Hertz::new(200e9, 0.29)?;
    /// let m = 4.12e-15; // 1 um iron sphere [kg]
    /// let t = h.collision_time(0.5e-6, 0.5e-6, m, m, 1e-3);
    /// assert!(t > 1.2e-8 && t < 1.3e-8); // 12 ns, 4 pm largest overlap
    /// // slower impacts last longer: t ~ v^(-1/5)
    /// let t2 = h.collision_time(0.5e-6, 0.5e-6, m, m, 1e-3 / 32.0);
    /// assert!((t2 / t - 2.0).abs() < 1e-12);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn collision_time(&self, r_i: f64, r_j: f64, m_i: f64, m_j: f64, speed: f64) -> f64 {
        2.0 * HERTZ_DURATION_INTEGRAL * self.max_overlap(r_i, r_j, m_i, m_j, speed) / speed
    }
}

/// $\int_0^1 (1 - u^{5/2})^{-1/2}\\,\mathrm du = \Gamma(7/5)\sqrt\pi/\Gamma(9/10)$, the
/// dimensionless half-duration of a Hertz collision.
const HERTZ_DURATION_INTEGRAL: f64 = 1.471_637_592_162_353;

/// Reduced value $1/(1/a + 1/b)$ (reduced mass); an infinite `b` (a fixed partner) gives `a`.
#[inline]
fn reduced(a: f64, b: f64) -> f64 {
    1.0 / (1.0 / a + 1.0 / b)
}

impl ContactLaw for Hertz {
    fn name(&self) -> &'static str {
        "hertz"
    }

    #[inline]
    fn force(&self, pair: &ContactPair, _history: &mut ContactHistory) -> PairForce {
        let xi = pair.overlap;
        let n = pair.normal;
        let k = self.prefactor(pair.r_i, pair.r_j);
        let sqrt_xi = xi.sqrt();
        let mut f = k * xi * sqrt_xi;
        if self.damping > 0.0 {
            let closing = -pair.relative_velocity.dot(n);
            f = (f + k * 1.5 * self.damping * sqrt_xi * closing).max(0.0);
        }
        PairForce::central(f * n)
    }

    /// The elastic energy [`energy_of`](Hertz::energy_of) (damping stores none).
    #[inline]
    fn pair_energy(&self, pair: &ContactPair) -> f64 {
        self.energy_of(pair.r_i, pair.r_j, pair.overlap)
    }

    fn stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        Hertz::stiffness(self, r_i, r_j, overlap)
    }

    fn overlap_at_force(&self, r_i: f64, r_j: f64, force: f64) -> f64 {
        Hertz::overlap_at_force(self, r_i, r_j, force)
    }

    fn collision(&self, r_i: f64, r_j: f64, m_i: f64, m_j: f64, speed: f64) -> Option<Collision> {
        Some(Collision {
            duration: self.collision_time(r_i, r_j, m_i, m_j, speed),
            max_overlap: self.max_overlap(r_i, r_j, m_i, m_j, speed),
        })
    }
}
