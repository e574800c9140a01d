//! Single-particle magnetization laws (paper Sec. 3.2, Eqs. 9-17).
//!
//! A law is a scaled, saturating function of the particle's *inner* field,
//!
//! $$ M = M_S\\, f(b\\, H_\mathrm{in}), \qquad f^\prime(0)\\, b\\, M_S = \chi, \tag{10, 15} $$
//!
//! odd in $H_\mathrm{in}$, monotone, bounded by $M_S$ and with slope $\chi = \chi_\mathrm{mat}$ at
//! the origin. The crate ships three laws, [`Tanh`] (Eq. 12), [`Langevin`] (Eq. 13) and
//! [`FrohlichKennelly`] (Eq. 14); users may implement [`MagnetizationModel`] for their
//! own (see `examples/custom_law.rs`, a tabulated B-H curve).
//!
//! A [`Material`] couples a law to the self-field of the particle through Eq. 9,
//! $H_\mathrm{in} = B_\mathrm{ext}/\mu_0 + \alpha M$, and solves the resulting implicit
//! Eq. 10 for an isolated particle.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | $M_S$ | saturation magnetization of the particle material | A/m |
//! | $\chi$ | low-field susceptibility of the material, $\chi_\mathrm{mat}$ | 1 |
//! | $H_\mathrm{in}$ | inner field of the particle (Eq. 9) | A/m |
//! | $h_\mathrm{ext} = \lvert B_\mathrm{ext}\rvert/\mu_0$ | external (local) field | A/m |
//! | $\alpha$ | self-field coupling; $-1/3$ for a uniformly magnetized sphere | 1 |

use std::any::Any;
use std::fmt::Debug;
use std::sync::Arc;

use glam::DVec3;

use crate::consts::MU0;
use crate::error::ParameterError;
use crate::validate::{finite, non_negative, positive};

mod frohlich_kennelly;
mod langevin;
mod quadrature;
mod tanh;

pub use frohlich_kennelly::FrohlichKennelly;
pub use langevin::{langevin_derivative, langevin_function, Langevin};
pub use tanh::Tanh;

/// A single-particle anhysteretic magnetization law $M(H_\mathrm{in})$ (paper Eq. 10).
///
/// # Contract
/// Implementations must be, for every finite `h_in` [A/m]:
/// - odd: `magnetization(-h) == -magnetization(h)`, and exactly `0.0` at `0.0`;
/// - monotone non-decreasing (up to their rounding error, a few ulps: exact monotonicity
///   from one double to the next would need correct rounding), with
///   `|magnetization(h)| <= saturation()`;
/// - of slope [`susceptibility`](Self::susceptibility) at zero (Eq. 15);
/// - finite (no NaN, no overflow) for huge and infinite arguments.
///
/// The shipped laws meet this to the letter; `tests/magnetization.rs` checks it with
/// property tests, and [`Material`] relies on it for the existence and uniqueness of the
/// root of Eq. 10 and for its bracket.
///
/// [`max_slope`](Self::max_slope) must bound the derivative everywhere; it defaults to the
/// initial slope, which is right for every concave law (all three of the paper's).
///
/// The trait is object safe; [`Material`] stores a law as `Arc<dyn MagnetizationModel>`.
///
/// # Example: a user-defined law
/// ```
/// use mrfluid::{MagnetizationModel, Material};
/// /// Linear up to saturation (a "hard clip").
/// #[derive(Debug)]
/// struct Clip { ms: f64, chi: f64 }
/// impl MagnetizationModel for Clip {
///     fn saturation(&self) -> f64 { self.ms }
///     fn susceptibility(&self) -> f64 { self.chi }
///     fn magnetization(&self, h: f64) -> f64 { (self.chi * h).clamp(-self.ms, self.ms) }
///     fn derivative(&self, h: f64) -> f64 {
///         if (self.chi * h).abs() < self.ms { self.chi } else { 0.0 }
///     }
/// }
/// let mat = Material::new(Clip { ms: 1e6, chi: 3.0 }, -1.0 / 3.0).unwrap();
/// // Linear regime: M = chi_part h with chi_part = chi / (1 - alpha chi) = 3 / 2 (Eq. 17).
/// assert!((mat.magnetization(1000.0) - 1500.0).abs() < 1e-9);
/// ```
pub trait MagnetizationModel: Debug + Send + Sync {
    /// Saturation magnetization $M_S$ [A/m].
    fn saturation(&self) -> f64;
    /// Low-field susceptibility $\chi$ (dimensionless), the slope at zero (Eq. 15).
    fn susceptibility(&self) -> f64;
    /// Magnetization $M$ [A/m] for the inner field `h_in` [A/m].
    fn magnetization(&self, h_in: f64) -> f64;
    /// Differential susceptibility $\mathrm{d}M/\mathrm{d}H_\mathrm{in}$ (dimensionless).
    fn derivative(&self, h_in: f64) -> f64;
    /// Both $M$ and $\mathrm{d}M/\mathrm{d}H_\mathrm{in}$; override when they share work.
    #[inline]
    fn magnetization_and_derivative(&self, h_in: f64) -> (f64, f64) {
        (self.magnetization(h_in), self.derivative(h_in))
    }
    /// An upper bound of $\mathrm{d}M/\mathrm{d}H_\mathrm{in}$ over all fields; the default,
    /// the initial slope, is right for concave laws.
    fn max_slope(&self) -> f64 {
        self.susceptibility()
    }
    /// Short name for reports and plot legends.
    fn name(&self) -> &'static str {
        "custom"
    }
    /// The magnetic coenergy density of the law, $\mu_0\\,\Phi(H_\mathrm{in})$ [J/m³], with
    ///
    /// $$ \Phi(H) = \int_0^{H} M(h)\\,\mathrm dh \quad [\mathrm{A^2/m^2}], \qquad
    ///    \frac{\mathrm d\Phi}{\mathrm dH} = M(H), $$
    ///
    /// for the inner field `h_in` [A/m]: the Legendre term of the particle free energy
    /// ([`Material::free_energy_density`], and
    /// [`System::magnetic_free_energy`](crate::System::magnetic_free_energy) for the whole
    /// sample). Even in `h_in` (the law is odd), zero at zero, convex, $\chi H^2/2$ in
    /// the linear regime and $M_S\lvert H\rvert$ minus a constant or a logarithm at
    /// saturation; `+inf` for an infinite field, NaN for NaN.
    ///
    /// The default integrates [`magnetization`](Self::magnetization) by adaptive 8-point
    /// Gauss-Legendre quadrature, split at $h_0 = M_S/\chi$ and then on doubling intervals
    /// (so that a field of $10^{300}$ A/m costs about $10^3$ pieces), to a relative
    /// $10^{-15}$ for a smooth law; a kink in a user law is resolved by bisection down to
    /// a width of $2^{-48}$ of its piece. The shipped laws override it by closed forms.
    ///
    /// ```
    /// use mrfluid::{MagnetizationModel, MU0};
    /// /// A linear material, M = chi H: Phi = chi H^2 / 2.
    /// #[derive(Debug)]
    /// struct Linear;
    /// impl MagnetizationModel for Linear {
    ///     fn saturation(&self) -> f64 { 1e300 }
    ///     fn susceptibility(&self) -> f64 { 2.0 }
    ///     fn magnetization(&self, h: f64) -> f64 { 2.0 * h }
    ///     fn derivative(&self, _h: f64) -> f64 { 2.0 }
    /// }
    /// let w = Linear.coenergy_density(-1000.0); // the default quadrature
    /// assert!((w - MU0 * 1.0e6).abs() < 1e-14 * w);
    /// ```
    fn coenergy_density(&self, h_in: f64) -> f64 {
        MU0 * quadrature::field_integral(self, h_in)
    }
}

/// The solution of Eq. 10 for one particle ([`Material::solve`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eq10Solution {
    /// The magnetization $M$ [A/m] (odd in the field).
    pub magnetization: f64,
    /// $\mathrm dM/\mathrm dh_\mathrm{ext}$ (dimensionless).
    pub derivative: f64,
    /// Law evaluations spent.
    pub iterations: usize,
}

impl Eq10Solution {
    fn new(magnetization: f64, derivative: f64, iterations: usize) -> Self {
        Self {
            magnetization,
            derivative,
            iterations,
        }
    }
}

/// A particle material: a magnetization law and the self-field coupling $\alpha$ of Eq. 9.
///
/// Cheap to clone (the law is shared behind an [`Arc`]). A material built by
/// [`Material::new`] from one of the shipped laws keeps a copy of it and solves Eq. 10
/// with the law's code inlined (no virtual call per iteration); other laws are called
/// through the trait object.
#[derive(Debug, Clone)]
pub struct Material {
    law: Arc<dyn MagnetizationModel>,
    builtin: Builtin,
    alpha: f64,
    ms: f64,
    chi: f64,
    chi_part: f64,
}

/// A shipped law recognised at construction, for static dispatch in [`Material::solve`].
#[derive(Debug, Clone, Copy)]
enum Builtin {
    Tanh(Tanh),
    Langevin(Langevin),
    FrohlichKennelly(FrohlichKennelly),
    Other,
}

impl Builtin {
    fn detect<L: MagnetizationModel + 'static>(law: &L) -> Self {
        let any = law as &dyn Any;
        if let Some(l) = any.downcast_ref::<Tanh>() {
            Self::Tanh(*l)
        } else if let Some(l) = any.downcast_ref::<Langevin>() {
            Self::Langevin(*l)
        } else if let Some(l) = any.downcast_ref::<FrohlichKennelly>() {
            Self::FrohlichKennelly(*l)
        } else {
            Self::Other
        }
    }
}

/// Cap on the iterations of the safeguarded Newton-Raphson/bisection solve of Eq. 10, a
/// guard against laws that break the contract of [`MagnetizationModel`]. Never reached in
/// the tests: at most 5 iterations for the paper's materials, about 20 at
/// $\alpha\chi = 1 - 10^{-9}$.
const MAX_ROOT_ITERATIONS: usize = 200;

impl Material {
    /// Couples `law` to its own field with coefficient `alpha` (dimensionless, Eq. 9).
    ///
    /// # Why $\alpha\chi < 1$
    /// For an isolated particle in the external field $h$, Eq. 10 reads $g(M) = M -
    /// F(h + \alpha M) = 0$ with $F$ the law. Its slope is $g^\prime(M) = 1 - \alpha F^\prime$. With
    /// $\alpha \le 0$ it is at least 1; with $\alpha > 0$ it stays positive exactly when
    /// $\alpha \max F^\prime < 1$, which for the paper's concave laws is $\alpha\chi < 1$. Then
    /// $g$ is strictly increasing on the bracket $[0, M_S]$, where it changes sign, so the
    /// root exists and is unique. Otherwise the self-field feedback can create several
    /// roots (a spontaneously magnetized state), and the model no longer describes a soft,
    /// anhysteretic particle. Close to the limit the root is ill-conditioned: in the linear
    /// regime its relative sensitivity to rounding is about $\epsilon/(1-\alpha\chi)$.
    ///
    /// # Errors
    /// [`ParameterError::NotFinite`] for a non-finite `alpha`,
    /// [`ParameterError::NotPositive`] when the law reports a non-positive or non-finite
    /// $M_S$ or $\chi$, and [`ParameterError::SelfFeedback`] when
    /// $\alpha\\,\max(\chi, \max F^\prime) \ge 1$.
    ///
    /// ```
    /// use mrfluid::{Material, ParameterError, Tanh, MU0};
    /// let m = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// assert!((m.alpha() + 1.0 / 3.0).abs() < 1e-15);
    /// let err = Material::new(Tanh::new(1.0e6, 5.0)?, 0.25).unwrap_err(); // 0.25 * 5 >= 1
    /// assert!(matches!(err, ParameterError::SelfFeedback { .. }));
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn new<L: MagnetizationModel + 'static>(
        law: L,
        alpha: f64,
    ) -> Result<Self, ParameterError> {
        let builtin = Builtin::detect(&law);
        Self::build(Arc::new(law), builtin, alpha)
    }

    /// As [`Material::new`], for a law already behind an [`Arc`] (always called through
    /// the trait object).
    ///
    /// # Errors
    /// As [`Material::new`].
    ///
    /// ```
    /// use std::sync::Arc;
    /// use mrfluid::{Langevin, MagnetizationModel, Material};
    /// let law: Arc<dyn MagnetizationModel> = Arc::new(Langevin::new(1.0e6, 3.0)?);
    /// let m = Material::from_arc(law, 0.0)?;
    /// assert_eq!(m.chi_part(), 3.0); // alpha = 0: chi_part = chi_mat (Eq. 17)
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn from_arc(law: Arc<dyn MagnetizationModel>, alpha: f64) -> Result<Self, ParameterError> {
        Self::build(law, Builtin::Other, alpha)
    }

    fn build(
        law: Arc<dyn MagnetizationModel>,
        builtin: Builtin,
        alpha: f64,
    ) -> Result<Self, ParameterError> {
        finite("alpha", alpha)?;
        let ms = law.saturation();
        let chi = law.susceptibility();
        positive("saturation magnetization Ms [A/m]", ms)?;
        positive("susceptibility chi", chi)?;
        let slope = law.max_slope().max(chi);
        if alpha * slope >= 1.0 {
            return Err(ParameterError::SelfFeedback {
                alpha,
                chi: slope,
                product: alpha * slope,
            });
        }
        let chi_part = chi_particle(chi, alpha);
        Ok(Self {
            law,
            builtin,
            alpha,
            ms,
            chi,
            chi_part,
        })
    }

    /// The magnetization law.
    pub fn law(&self) -> &dyn MagnetizationModel {
        &*self.law
    }

    /// The self-field coupling $\alpha$ of Eq. 9 (dimensionless).
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Saturation magnetization $M_S$ [A/m].
    pub fn saturation(&self) -> f64 {
        self.ms
    }

    /// Material susceptibility $\chi_\mathrm{mat}$ (dimensionless, Eq. 15).
    pub fn chi_mat(&self) -> f64 {
        self.chi
    }

    /// Particle susceptibility $\chi_\mathrm{part} = \chi_\mathrm{mat}/(1-\alpha\chi_\mathrm{mat})$
    /// (dimensionless, Eqs. 16-17): the low-field slope of
    /// [`magnetization`](Self::magnetization).
    ///
    /// ```
    /// use mrfluid::{Material, Tanh};
    /// let m = Material::new(Tanh::new(1.0e6, 5.7)?, -1.0 / 3.0)?;
    /// assert!((m.chi_part() - 3.0 * 5.7 / (3.0 + 5.7)).abs() < 1e-15); // chi_sphere
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn chi_part(&self) -> f64 {
        self.chi_part
    }

    /// $\lvert M\rvert$ [A/m] of an isolated particle in an external field of magnitude
    /// `h_ext` $= \lvert B_\mathrm{ext}\rvert/\mu_0$ [A/m]: the root of Eq. 10,
    /// $M = F(h_\mathrm{ext} + \alpha M)$. See [`solve`](Self::solve) for the method.
    ///
    /// Relative accuracy about $10^{-15}$ (tested to $10^{-13}$ against a full-precision
    /// bisection for $\alpha\chi \le 0.9$). Odd in `h_ext`; exactly zero at zero; $M_S$ for
    /// an infinite field; NaN input gives NaN.
    ///
    /// ```
    /// use mrfluid::{Material, Tanh, MU0};
    /// let m = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// // REFERENCE.md section 1: tanh, 0.42 T -> M/Ms = 0.469293
    /// let ratio = m.magnetization(0.42 / MU0) / m.saturation();
    /// assert!((ratio - 0.469293).abs() < 1e-6);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn magnetization(&self, h_ext: f64) -> f64 {
        self.solve(h_ext, f64::NAN).magnetization
    }

    /// $\mathrm{d}\lvert M\rvert/\mathrm{d}h_\mathrm{ext}$ (dimensionless) of an isolated
    /// particle at `h_ext` [A/m], by implicit differentiation of Eq. 10:
    /// $\frac{\mathrm{d}M}{\mathrm{d}h} = \frac{F^\prime}{1-\alpha F^\prime}$, $F^\prime$ at the solved inner
    /// field, evaluated afresh at the solved point (full precision; the derivative returned
    /// by [`solve`](Self::solve) may be extrapolated). Equals $\chi_\mathrm{part}$ at zero;
    /// even in `h_ext`.
    ///
    /// ```
    /// use mrfluid::{Material, FrohlichKennelly};
    /// let m = Material::new(FrohlichKennelly::new(1.0e6, 5.7)?, -1.0 / 3.0)?;
    /// assert!((m.magnetization_derivative(0.0) - m.chi_part()).abs() < 1e-15);
    /// assert!(m.magnetization_derivative(1e7) < 0.1 * m.chi_part()); // saturating
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn magnetization_derivative(&self, h_ext: f64) -> f64 {
        let Eq10Solution {
            magnetization: m,
            derivative: d,
            ..
        } = self.solve(h_ext, f64::NAN);
        if h_ext == 0.0 || self.alpha == 0.0 || !d.is_finite() {
            return d;
        }
        let fp = self.law.derivative(h_ext.abs() + self.alpha * m.abs());
        fp / (1.0 - self.alpha * fp)
    }

    /// Solves Eq. 10 for an isolated particle in the external field `h_ext` [A/m]:
    /// returns the magnetization `M` [A/m], its derivative `dM/dh_ext` (dimensionless) and
    /// the iterations spent, as a [`Eq10Solution`].
    ///
    /// `guess` [A/m] (any value; NaN for none) seeds the iteration, e.g. with the previous
    /// self-consistency iterate; it is used if it lies inside the bracket below (a good
    /// one converges in 1 to 2 iterations).
    ///
    /// # Method
    /// Newton-Raphson on $g(M) = M - F(h + \alpha M)$, safeguarded by bisection (the
    /// paper's ref. \[10\]), for $h = \lvert h_\mathrm{ext}\rvert$ (the result is odd):
    /// - Bracket: $[0,\ \min(M_S, h/\lvert\alpha\rvert)]$ for $\alpha < 0$ (the inner field
    ///   lies in $[0, h]$), $[0, M_S]$ for $\alpha > 0$; $\alpha = 0$ is explicit,
    ///   $M = F(h)$. Every iterate updates the bracket from the sign of $g$.
    /// - Start: `guess` if it lies inside the bracket, else the linear response
    ///   $\chi_\mathrm{part} h$ capped by the bracket. For a concave law (all three of the
    ///   paper's) that is an upper bound of the root (the tangent of $F$ at 0) and $g$ is
    ///   convex, so the Newton iterates decrease monotonically to the root. (Starting
    ///   instead from one Newton step from $M = 0$ costs an evaluation at $h$ and saves
    ///   fewer: it was measured at one evaluation more on average.)
    /// - Step: Newton if it lands strictly inside the bracket, bisection otherwise.
    /// - Stop when the Newton correction is below the rounding level
    ///   $8\epsilon\lvert M\rvert/\min(1, g^\prime)$ (the law's rounding noise; the Newton point,
    ///   accurate to that noise, is then returned) or the bracket
    ///   has shrunk to $2\epsilon$ relative. For the shipped laws, which are analytic on the
    ///   bracket, the confirming evaluation is skipped when the quadratic-convergence
    ///   estimate of the next correction, $\delta_k^3/\delta_{k-1}^2$, is below a quarter of
    ///   that level; $F^\prime$ at the returned point is then extrapolated with the $F^{\prime\prime}$ of the
    ///   cubic Hermite interpolant through the last two iterates (relative error below
    ///   $10^{-10}$ in `dM/dh_ext`, typically $10^{-12}$;
    ///   [`magnetization_derivative`](Self::magnetization_derivative) evaluates it afresh).
    ///
    /// `iterations` counts the law evaluations: 1 to 4 for the paper's materials (mean
    /// 2.3 to 3 over $10^3$-$10^7$ A/m), 0 for `h_ext = 0` or $\alpha = 0$ (one
    /// evaluation, $F(h)$). Near the limit
    /// $\alpha\chi \to 1$ it grows (up to about 20 at $1-\alpha\chi = 10^{-9}$).
    ///
    /// ```
    /// use mrfluid::{Langevin, Material, MU0};
    /// let m = Material::new(Langevin::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let s = m.solve(-0.42 / MU0, f64::NAN);
    /// assert!((s.magnetization / m.saturation() + 0.458111).abs() < 1e-6); // REFERENCE.md section 1
    /// assert!(s.derivative > 0.0 && s.derivative < m.chi_part());
    /// assert!(s.iterations <= 8);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    #[must_use]
    pub fn solve(&self, h_ext: f64, guess: f64) -> Eq10Solution {
        if h_ext == 0.0 {
            return Eq10Solution::new(0.0, self.chi_part, 0);
        }
        if h_ext.is_nan() {
            return Eq10Solution::new(f64::NAN, f64::NAN, 0);
        }
        let (h, guess, sign) = if h_ext < 0.0 {
            (-h_ext, -guess, -1.0)
        } else {
            (h_ext, guess, 1.0)
        };
        let (a, ms, cp) = (self.alpha, self.ms, self.chi_part);
        // The shipped laws are analytic on the bracket, so Newton's quadratic convergence
        // can be trusted to skip the confirming evaluation; user laws get no such shortcut.
        let (m, d, it) = match &self.builtin {
            Builtin::Tanh(l) => solve_eq10(l, a, ms, cp, h, guess, true),
            Builtin::Langevin(l) => solve_eq10(l, a, ms, cp, h, guess, true),
            Builtin::FrohlichKennelly(l) => solve_eq10(l, a, ms, cp, h, guess, true),
            Builtin::Other => solve_eq10(&*self.law, a, ms, cp, h, guess, false),
        };
        Eq10Solution::new(sign * m, d, it)
    }

    /// The vector form of Eq. 10: $\mathbf M$ [A/m] along $\mathbf B_\mathrm{ext}$ \[T\],
    /// exactly zero for a zero field, NaN if a component is NaN or infinite. Huge and tiny
    /// fields are rescaled before taking the length, so neither overflows nor underflows.
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, Material, Tanh, MU0};
    /// let m = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// assert_eq!(m.magnetization_vector(DVec3::ZERO), DVec3::ZERO);
    /// let v = m.magnetization_vector(DVec3::new(0.0, 0.3, 0.4)); // |B| = 0.5 T
    /// assert!((v.normalize() - DVec3::new(0.0, 0.6, 0.8)).length() < 1e-15);
    /// assert!((v.length() - m.magnetization(0.5 / MU0)).abs() < 1e-9);
    /// let huge = m.magnetization_vector(DVec3::new(1e300, -1e300, 0.0));
    /// assert!((huge.length() / m.saturation() - 1.0).abs() < 1e-15);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn magnetization_vector(&self, b_ext: DVec3) -> DVec3 {
        let b2 = b_ext.length_squared();
        if (f64::MIN_POSITIVE..f64::INFINITY).contains(&b2) {
            let b = b2.sqrt();
            return b_ext * (self.magnetization(b / MU0) / b);
        }
        if b_ext == DVec3::ZERO {
            return DVec3::ZERO;
        }
        // Rescale by the largest component (an exact power of two would also do).
        let s = b_ext.abs().max_element();
        if !s.is_finite() || b_ext.is_nan() {
            return DVec3::splat(f64::NAN);
        }
        let unit = (b_ext / s).normalize();
        let b = s * (b_ext / s).length();
        unit * self.magnetization(b / MU0)
    }

    /// The free energy density $g(M)$ [J/m³] of a particle of this material magnetized to
    /// `magnetization` $M$ [A/m], given the inner field `h_in` $H_\mathrm{in}$ [A/m] at
    /// which the law gives $M$:
    ///
    /// $$ g(M) = \mu_0\left[M H_\mathrm{in} - \Phi(H_\mathrm{in}) - \tfrac12\alpha M^2\right],
    ///    \qquad \Phi(H) = \int_0^H M(h)\\,\mathrm dh, $$
    ///
    /// with $\mu_0\Phi$ the law's [`coenergy_density`](MagnetizationModel::coenergy_density).
    ///
    /// # Where it comes from
    /// It is the function whose derivative is the external field of Eq. 10: with
    /// $H_\mathrm{in}(M)$ the inverse of the law and $H_\mathrm{in} = h_\mathrm{ext} + \alpha M$
    /// (Eq. 9),
    /// $g^\prime(M) = \mu_0 h_\mathrm{ext}(M) = \mu_0\left[H_\mathrm{in}(M) - \alpha M\right]$, and
    /// integrating $\int_0^M H_\mathrm{in}(m)\\,\mathrm dm = M H_\mathrm{in} - \Phi(H_\mathrm{in})$
    /// by parts gives the form above. A particle of volume $V$ in the external field
    /// $\mathbf B$ minimises $V g(\lvert\mathbf M\rvert) - V\mathbf M\cdot\mathbf B$ exactly at the
    /// solution of Eq. 10 ($g^\prime = \mu_0 h_\mathrm{ext} = \lvert\mathbf B\rvert$, $\mathbf M$
    /// along $\mathbf B$). $g$ is convex ($g^{\prime\prime} = \mu_0(1/M^\prime - \alpha) > 0$
    /// as $\alpha\chi < 1$); for a linear law $g = \mu_0 M^2/(2\chi_\mathrm{part})$.
    ///
    /// # A field that does not match
    /// $M H - \Phi(H)$ is concave in $H$ with its maximum where the law gives $M$, so an
    /// `h_in` off by $\delta$ gives $g$ low by $\tfrac12\mu_0 M^\prime(H)\delta^2$: second order.
    /// This is how the system uses it, with the inner field from the local field of the
    /// current moments (exact at self-consistency) instead of inverting the law.
    ///
    /// Cancellation: at saturation $M H$ and $\Phi$ both grow like $M_S H$ while $g$ stays
    /// of order $\mu_0 M_S^2/\chi$, so the relative rounding error grows like
    /// $\chi H/M_S$ ulps (about 10 ulps at 1 T for iron).
    ///
    /// ```
    /// use mrfluid::{FrohlichKennelly, Material, MU0};
    /// let mat = Material::new(FrohlichKennelly::new(1.0e6, 4.0)?, -1.0 / 3.0)?;
    /// // Low field, linear law: g = mu0 M^2 / (2 chi_part).
    /// let h = 0.1;
    /// let m = mat.law().magnetization(h);
    /// let g = mat.free_energy_density(m, h);
    /// assert!((g - MU0 * m * m / (2.0 * mat.chi_part())).abs() < 1e-5 * g);
    /// // g'(M) = mu0 h_ext: a central difference along the law (h_ext = H_in - alpha M).
    /// let (h, dh) = (3.0e5, 1.0);
    /// let (m1, m2) = (mat.law().magnetization(h - dh), mat.law().magnetization(h + dh));
    /// let slope = (mat.free_energy_density(m2, h + dh) - mat.free_energy_density(m1, h - dh))
    ///     / (m2 - m1);
    /// let m = mat.law().magnetization(h);
    /// assert!((slope - MU0 * (h - mat.alpha() * m)).abs() < 1e-8 * slope);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn free_energy_density(&self, magnetization: f64, h_in: f64) -> f64 {
        let m = magnetization;
        MU0 * (m * h_in - 0.5 * self.alpha * m * m) - self.law.coenergy_density(h_in)
    }

    /// Converts $\chi_\mathrm{mat}$ to $\chi_\mathrm{part}$ for this material's $\alpha$
    /// (Eq. 17 inverted): $\chi_\mathrm{part} = \chi_\mathrm{mat}/(1-\alpha\chi_\mathrm{mat})$.
    ///
    /// ```
    /// use mrfluid::{Material, Tanh};
    /// let m = Material::new(Tanh::new(1.0e6, 5.7)?, -1.0 / 3.0)?;
    /// assert!((m.to_chi_part(3.0) - 1.5).abs() < 1e-15);
    /// assert!((m.to_chi_mat(m.to_chi_part(3.0)) - 3.0).abs() < 1e-15);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn to_chi_part(&self, chi_mat: f64) -> f64 {
        chi_particle(chi_mat, self.alpha)
    }

    /// Converts $\chi_\mathrm{part}$ to $\chi_\mathrm{mat}$ for this material's $\alpha$
    /// (Eq. 17): $\chi_\mathrm{mat} = \chi_\mathrm{part}/(1+\alpha\chi_\mathrm{part})$.
    pub fn to_chi_mat(&self, chi_part: f64) -> f64 {
        chi_material(chi_part, self.alpha)
    }
}

/// Validates the common constructor arguments of the shipped laws.
pub(crate) fn check_law_parameters(ms: f64, chi: f64) -> Result<(), ParameterError> {
    positive("saturation magnetization Ms [A/m]", ms)?;
    positive("susceptibility chi", chi)?;
    Ok(())
}

/// Eq. 17: $\chi_\mathrm{mat} = \chi_\mathrm{part}/(1+\alpha\chi_\mathrm{part})$.
///
/// ```
/// // a uniformly magnetized sphere (alpha = -1/3): chi_sphere = 3 chi / (3 + chi)
/// let chi_part = mrfluid::magnetization::chi_particle(5.7, -1.0 / 3.0);
/// assert!((chi_part - 3.0 * 5.7 / 8.7).abs() < 1e-14);
/// assert!((mrfluid::magnetization::chi_material(chi_part, -1.0 / 3.0) - 5.7).abs() < 1e-13);
/// ```
pub fn chi_material(chi_part: f64, alpha: f64) -> f64 {
    chi_part / (1.0 + alpha * chi_part)
}

/// Eq. 17 inverted: $\chi_\mathrm{part} = \chi_\mathrm{mat}/(1-\alpha\chi_\mathrm{mat})$.
pub fn chi_particle(chi_mat: f64, alpha: f64) -> f64 {
    chi_mat / (1.0 - alpha * chi_mat)
}

/// Saturation magnetization of a suspension, $M_S = \phi\\, M_{S,\mathrm{bulk}}$ (Sec. 3.2.2,
/// following the paper's ref. \[11\]), with `phi` the volume fraction and `ms_bulk` [A/m].
///
/// # Errors
/// [`ParameterError::OutOfRange`] unless $0 \le \phi \le 1$;
/// [`ParameterError::Negative`] for a negative or non-finite `ms_bulk`.
///
/// ```
/// let ms = mrfluid::magnetization::suspension_saturation(0.3, 1.36e6)?;
/// assert!((ms - 4.08e5).abs() < 1e-6);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
pub fn suspension_saturation(phi: f64, ms_bulk: f64) -> Result<f64, ParameterError> {
    if !(0.0..=1.0).contains(&phi) {
        return Err(ParameterError::OutOfRange {
            name: "volume fraction phi",
            value: phi,
            range: "[0, 1]",
        });
    }
    non_negative("bulk saturation magnetization [A/m]", ms_bulk)?;
    Ok(phi * ms_bulk)
}

/// Safeguarded Newton-Raphson/bisection for $g(M) = M - F(h + \alpha M) = 0$, $h > 0$
/// (see [`Material::solve`] for the method).
///
/// Returns `(M, dM/dh, iterations)`. Generic so that the law's calls inline when the
/// concrete type is known.
#[inline]
pub(crate) fn solve_eq10<L: MagnetizationModel + ?Sized>(
    law: &L,
    alpha: f64,
    ms: f64,
    chi_part: f64,
    h: f64,
    guess: f64,
    predict: bool,
) -> (f64, f64, usize) {
    if alpha == 0.0 {
        let (f, fp) = law.magnetization_and_derivative(h);
        return (f, fp, 0);
    }
    // Bracket [lo, hi] with g(lo) <= 0 <= g(hi); g is increasing (Material::new guarantees
    // alpha F' < 1): g(0) = -F(h) <= 0, g(Ms) >= 0 as F <= Ms, and for alpha < 0
    // g(h / |alpha|) = h / |alpha| > 0 (zero inner field).
    let cap = if alpha < 0.0 {
        (h / -alpha).min(ms)
    } else {
        ms
    };
    // Start: the guess, or the linear response (an upper bound for concave laws).
    let start = if guess > 0.0 && guess < cap {
        guess
    } else {
        (chi_part * h).min(cap)
    };
    if !(start > 0.0) {
        // chi_part h underflowed: M is below the smallest subnormal.
        return (0.0, chi_part, 0);
    }
    let (mut lo, mut hi, mut m) = (0.0, cap, start);
    // Absolute floor of the stopping tolerance: a few subnormal ulps.
    const TINY: f64 = 4.0 * f64::MIN_POSITIVE * f64::EPSILON;
    // (F, F') at the previous iterate and the Newton step taken from it (None after a
    // bisection).
    let mut previous: Option<(f64, f64, f64)> = None;
    let mut iterations = 0;
    loop {
        iterations += 1;
        let (f, fp) = law.magnetization_and_derivative(h + alpha * m);
        let gp = 1.0 - alpha * fp;
        let g = m - f;
        if g == 0.0 {
            return (m, fp / gp, iterations);
        }
        if g < 0.0 {
            lo = m;
        } else {
            hi = m;
        }
        let step = g / gp;
        let next = m - step;
        // Rounding noise of g is a few ulps of M (the law's own error); it moves the Newton
        // point by that over g' (g' >= 1 for alpha <= 0, down to 1 - alpha chi for
        // alpha > 0). Below it, Newton only chases the noise.
        let tol = 8.0 * f64::EPSILON * m.abs() + TINY;
        if step.abs() * gp.min(1.0) <= tol {
            // The correction is at the rounding level: the Newton point is the root.
            return (next.clamp(lo, hi), fp / gp, iterations);
        }
        let stepped = next > lo && next < hi;
        if let (true, true, Some((f_prev, fp_prev, step_prev))) = (predict, stepped, previous) {
            // Quadratic convergence: the next correction is about step^3 / step_prev^2. If
            // that is below a quarter of the tolerance, `next` is already the root and the
            // confirming evaluation is skipped. F' there is extrapolated from the current
            // inner field u by F'' of the cubic Hermite interpolant through (F, F') at the
            // last two inner fields, spaced by du = -alpha step_prev:
            // F'' = [6 (F_prev - F) / du + 2 (F'_prev + 2 F')] / du, and u moves by
            // -alpha step = ratio du. Error about F'''' du^2 step: 1e-12 relative typically,
            // below 1e-10 (tests/magnetization.rs, solve_derivative_close_to_exact).
            let ratio = step / step_prev;
            if (step * ratio * ratio).abs() * gp.min(1.0) <= 0.25 * tol {
                let du = -alpha * step_prev;
                let fp_next = fp + ratio * (6.0 * (f_prev - f) / du + 2.0 * (fp_prev + 2.0 * fp));
                return (next, fp_next / (1.0 - alpha * fp_next), iterations);
            }
        }
        previous = if stepped { Some((f, fp, step)) } else { None };
        m = if stepped { next } else { 0.5 * (lo + hi) };
        if hi - lo <= 2.0 * f64::EPSILON * hi + TINY || iterations >= MAX_ROOT_ITERATIONS {
            return (m, fp / gp, iterations);
        }
    }
}
