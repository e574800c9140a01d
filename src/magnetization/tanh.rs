use super::{check_law_parameters, MagnetizationModel};
use crate::consts::MU0;
use crate::error::ParameterError;

/// The hyperbolic-tangent law (paper Eq. 12), for axially anisotropic material with the
/// field along the easy axis:
///
/// $$ \mu_0 M = \mu_0 M_S \tanh\\!\left(\frac{\chi}{M_S} H_\mathrm{in}\right), \qquad
///    \frac{\mathrm{d}M}{\mathrm{d}H_\mathrm{in}} = \chi\\,\mathrm{sech}^2 x, \qquad
///    x = \frac{\chi}{M_S} H_\mathrm{in}. \tag{12} $$
///
/// | symbol | meaning | unit |
/// |---|---|---|
/// | $M_S$ | saturation magnetization (`ms`) | A/m |
/// | $\chi$ | low-field susceptibility $\chi_\mathrm{mat}$ (`chi`), the slope at zero (Eq. 15) | 1 |
/// | $H_\mathrm{in}$ | inner field (Eq. 9) | A/m |
/// | $b = \chi/M_S$ | field scale of Eq. 10 | m/A |
///
/// # How it is computed
/// - $\lvert x\rvert < 10^{-8}$: $M = \chi H_\mathrm{in}$ and $M^\prime = \chi$; the dropped
///   $x^2/3$ is below half an ulp. This avoids the subnormal product $b H_\mathrm{in}$ for
///   tiny fields and makes zero map to exactly zero.
/// - [`magnetization`](MagnetizationModel::magnetization) alone: $M_S \tanh x$ with the
///   library `tanh` (about an ulp).
/// - [`magnetization_and_derivative`](MagnetizationModel::magnetization_and_derivative)
///   (what [`Material`](crate::Material) uses) shares one exponential: with
///   $e = e^{-2\lvert x\rvert}$, $\tanh\lvert x\rvert = (1-e)/(1+e)$ and
///   $\mathrm{sech}^2 x = 4e/(1+e)^2$; for $\lvert x\rvert < 0.55$ the same with
///   $e - 1 = \mathrm{expm1}(-2\lvert x\rvert)$, so that neither $1-e$ nor $1+e$ cancels.
///   Relative error a few ulps for both values.
///
/// # Coenergy
/// [`coenergy_density`](MagnetizationModel::coenergy_density) is the closed form
/// $\mu_0\Phi = \mu_0 (M_S^2/\chi)\ln\cosh x$, evaluated as $\mu_0\chi H^2/2$ for
/// $\lvert x\rvert < 10^{-8}$ (the dropped $x^2/6$ is below half an ulp), as
/// $\ln(1 + 2\sinh^2(x/2))$ up to $\lvert x\rvert = 1$ (no cancellation) and as
/// $\lvert x\rvert - \ln 2 + \ln(1 + e^{-2\lvert x\rvert})$ beyond (no overflow of
/// $\cosh$); a few ulps everywhere.
///
/// # Limits
/// $M/M_S = x - x^3/3 + O(x^5)$ for small $x$; $M \to \pm M_S$ and $M^\prime \to 0$ (underflowing
/// to exactly $0$, never NaN) for $\lvert x\rvert \to \infty$, including infinite fields.
///
/// ```
/// use mrfluid::{MagnetizationModel, Tanh};
/// let law = Tanh::new(1.36e6, 5.7)?;
/// assert_eq!(law.magnetization(0.0), 0.0);
/// assert!((law.derivative(0.0) - 5.7).abs() < 1e-15);
/// assert_eq!(law.magnetization(1e300), 1.36e6);
/// // x = 1: M = Ms tanh(1)
/// let h = 1.36e6 / 5.7;
/// assert!((law.magnetization(h) / 1.36e6 - 1f64.tanh()).abs() < 1e-15);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tanh {
    ms: f64,
    chi: f64,
    b: f64,
}

/// Below this $\lvert x\rvert$ the law is linear to within half an ulp.
const LINEAR_BELOW: f64 = 1e-8;

/// $(\tanh x, \mathrm{sech}^2 x)$ from one exponential.
#[inline]
fn tanh_sech2(x: f64) -> (f64, f64) {
    let a = x.abs();
    let (t, s2) = if a < 0.55 {
        // em = e - 1 in (-0.67, 0]: 2 + em and 1 + em stay above 1/3.
        let em = (-2.0 * a).exp_m1();
        let r = 1.0 / (2.0 + em);
        (-em * r, 4.0 * (1.0 + em) * r * r)
    } else {
        // e <= exp(-1.1) < 1/3: 1 - e does not cancel.
        let e = (-2.0 * a).exp();
        let r = 1.0 / (1.0 + e);
        ((1.0 - e) * r, 4.0 * e * r * r)
    };
    (t.copysign(x), s2)
}

impl Tanh {
    /// A tanh law with saturation magnetization `ms` [A/m] and initial susceptibility `chi`
    /// (dimensionless); $b = \chi/M_S$ so that the slope at zero is $\chi$ (Eq. 15).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `ms` or `chi`.
    ///
    /// ```
    /// use mrfluid::{ParameterError, Tanh};
    /// assert!(matches!(Tanh::new(f64::NAN, 5.7), Err(ParameterError::NotPositive { .. })));
    /// ```
    pub fn new(ms: f64, chi: f64) -> Result<Self, ParameterError> {
        check_law_parameters(ms, chi)?;
        Ok(Self {
            ms,
            chi,
            b: chi / ms,
        })
    }
}

impl MagnetizationModel for Tanh {
    fn saturation(&self) -> f64 {
        self.ms
    }
    fn susceptibility(&self) -> f64 {
        self.chi
    }
    #[inline]
    fn magnetization(&self, h_in: f64) -> f64 {
        let x = self.b * h_in;
        if x.abs() < LINEAR_BELOW {
            self.chi * h_in
        } else {
            self.ms * x.tanh()
        }
    }
    #[inline]
    fn derivative(&self, h_in: f64) -> f64 {
        self.magnetization_and_derivative(h_in).1
    }
    #[inline]
    fn magnetization_and_derivative(&self, h_in: f64) -> (f64, f64) {
        let x = self.b * h_in;
        if x.abs() < LINEAR_BELOW {
            return (self.chi * h_in, self.chi);
        }
        let (t, s2) = tanh_sech2(x);
        (self.ms * t, self.chi * s2)
    }
    fn name(&self) -> &'static str {
        "tanh"
    }
    fn coenergy_density(&self, h_in: f64) -> f64 {
        let x = self.b * h_in.abs();
        if x.is_nan() {
            return f64::NAN;
        }
        let phi = if x < LINEAR_BELOW {
            0.5 * self.chi * h_in * h_in
        } else {
            let ln_cosh = if x <= 1.0 {
                let s = (0.5 * x).sinh();
                (2.0 * s * s).ln_1p()
            } else {
                (x - std::f64::consts::LN_2) + (-2.0 * x).exp().ln_1p()
            };
            self.ms / self.b * ln_cosh
        };
        MU0 * phi
    }
}
