use glam::DVec3;

use super::{ForceContext, ForceField, Requirements};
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

/// What the last [`Hertz::add_forces`](ForceField::add_forces) saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactStats {
    /// Number of pairs in contact ($\xi > 0$).
    pub contacts: usize,
    /// Largest overlap $\xi$ \[m\] (0 without contacts).
    pub max_overlap: f64,
    /// Largest overlap relative to the smaller radius of its pair, $\xi/\min(R_i, R_j)$.
    pub max_relative_overlap: f64,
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
/// at zero so that a contact never pulls. Tangential forces are not modelled (as in the
/// paper).
///
/// The law is the same for every pair of radii, including contacts with wall particles.
/// As a [`ForceField`] it asks for a contact neighbour list ([`Requirements::CONTACTS`])
/// and tests the listed pairs with the box's minimum image; pairs of two fixed particles
/// (both indices `>= n_mobile`) are skipped. Forces on fixed particles are still added
/// (they are the wall loads). Without a neighbour list in the context it falls back to an
/// $O(N^2)$ loop over all pairs, meant for tests and small scenes.
///
/// ```
/// use mrfluid::{glam::DVec3, ForceContext, ForceField, Hertz};
/// let mut hertz = Hertz::new(200e9, 0.29)?;
/// // two touching 0.5 um spheres pressed 1 nm together
/// let pos = [DVec3::ZERO, DVec3::new(1e-6 - 1e-9, 0.0, 0.0)];
/// let (vel, radii) = ([DVec3::ZERO; 2], [0.5e-6; 2]);
/// let mut forces = [DVec3::ZERO; 2];
/// hertz.add_forces(&mut ForceContext::new(&pos, &vel, &radii), &mut forces);
/// let f = hertz.force_magnitude(0.5e-6, 0.5e-6, 1e-9);
/// assert!((forces[1].x - f).abs() < 1e-12 * f && (forces[0] + forces[1]).length() == 0.0);
/// assert_eq!(hertz.stats().contacts, 1);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hertz {
    young: f64,
    poisson: f64,
    modulus: f64,
    damping: f64,
    stats: ContactStats,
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
            stats: ContactStats::default(),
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

    /// Statistics of the last [`add_forces`](ForceField::add_forces) call.
    pub fn stats(&self) -> ContactStats {
        self.stats
    }

    /// Force on `i` from one pair, or `None` when not in contact; updates the statistics.
    #[inline]
    fn pair(
        &self,
        d: DVec3,
        r_i: f64,
        r_j: f64,
        dv: DVec3,
        stats: &mut ContactStats,
    ) -> Option<DVec3> {
        let contact = r_i + r_j;
        let r2 = d.length_squared();
        if !(r2 < contact * contact) {
            return None;
        }
        let r = r2.sqrt();
        let xi = contact - r;
        stats.contacts += 1;
        stats.max_overlap = stats.max_overlap.max(xi);
        stats.max_relative_overlap = stats.max_relative_overlap.max(xi / r_i.min(r_j));
        if !(r > 0.0) {
            // coincident centres: the direction is undefined
            return None;
        }
        let n = d / r;
        let k = 2.0 / 3.0 * self.modulus * effective_radius(r_i, r_j).sqrt();
        let sqrt_xi = xi.sqrt();
        let mut f = k * xi * sqrt_xi;
        if self.damping > 0.0 {
            let closing = -dv.dot(n);
            f = (f + k * 1.5 * self.damping * sqrt_xi * closing).max(0.0);
        }
        Some(f * n)
    }

    fn pair_energy(&self, d: DVec3, r_i: f64, r_j: f64) -> f64 {
        let xi = r_i + r_j - d.length();
        self.energy_of(r_i, r_j, xi)
    }
}

impl ForceField for Hertz {
    fn name(&self) -> &'static str {
        "hertz"
    }

    fn requirements(&self) -> Requirements {
        Requirements::CONTACTS
    }

    fn add_forces(&mut self, ctx: &mut ForceContext<'_>, forces: &mut [DVec3]) {
        let (p, v, radii) = (ctx.positions(), ctx.velocities(), ctx.radii());
        let sim_box = ctx.sim_box();
        let n_mobile = ctx.n_mobile();
        let damped = self.damping > 0.0;
        let mut stats = ContactStats::default();
        let mut one = |i: usize, j: usize, stats: &mut ContactStats| {
            let d = sim_box.minimum_image(p[i] - p[j]);
            let dv = if damped { v[i] - v[j] } else { DVec3::ZERO };
            if let Some(f) = self.pair(d, radii[i], radii[j], dv, stats) {
                forces[i] += f;
                forces[j] -= f;
            }
        };
        match ctx.neighbours() {
            Some(list) => {
                for &(i, j) in list.pairs() {
                    let (i, j) = (i as usize, j as usize);
                    if i < n_mobile || j < n_mobile {
                        one(i, j, &mut stats);
                    }
                }
            }
            None => {
                for i in 0..p.len().min(n_mobile) {
                    for j in (i + 1)..p.len() {
                        one(i, j, &mut stats);
                    }
                }
            }
        }
        self.stats = stats;
    }

    /// Total elastic energy $\sum_{\text{contacts}} U$ \[J\] (damping stores none).
    fn energy(&mut self, ctx: &mut ForceContext<'_>) -> Option<f64> {
        let (p, radii) = (ctx.positions(), ctx.radii());
        let sim_box = ctx.sim_box();
        let n_mobile = ctx.n_mobile();
        let mut e = 0.0;
        let mut one = |i: usize, j: usize| {
            e += self.pair_energy(sim_box.minimum_image(p[i] - p[j]), radii[i], radii[j]);
        };
        match ctx.neighbours() {
            Some(list) => {
                for &(i, j) in list.pairs() {
                    let (i, j) = (i as usize, j as usize);
                    if i < n_mobile || j < n_mobile {
                        one(i, j);
                    }
                }
            }
            None => {
                for i in 0..p.len().min(n_mobile) {
                    for j in (i + 1)..p.len() {
                        one(i, j);
                    }
                }
            }
        }
        Some(e)
    }
}
