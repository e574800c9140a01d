use super::{check_law_parameters, MagnetizationModel};
use crate::consts::MU0;
use crate::error::ParameterError;

/// The Frohlich-Kennelly law (paper Eq. 14), for a particle inside an infinite chain:
///
/// $$ \mu_0 M = \mu_0 M_S \frac{x}{1 + \lvert x\rvert}, \qquad
///    \frac{\mathrm{d}M}{\mathrm{d}H_\mathrm{in}} = \frac{\chi}{(1+\lvert x\rvert)^2}, \qquad
///    x = \frac{\chi}{M_S} H_\mathrm{in}, \tag{14} $$
///
/// extended oddly to negative fields (the paper writes it for $x \ge 0$).
///
/// | symbol | meaning | unit |
/// |---|---|---|
/// | $M_S$ | saturation magnetization (`ms`) | A/m |
/// | $\chi$ | low-field susceptibility $\chi_\mathrm{mat}$ (`chi`), the slope at zero (Eq. 15) | 1 |
/// | $H_\mathrm{in}$ | inner field (Eq. 9) | A/m |
/// | $b = \chi/M_S$ | field scale of Eq. 10 | m/A |
///
/// # How it is computed
/// With $r = 1/(1+\lvert x\rvert)$: $M = \chi H_\mathrm{in}\\, r$ for $\lvert x\rvert < 1$
/// (exact for tiny fields, exact zero at zero) and $M = \pm M_S (1 - r)$ otherwise (no
/// cancellation since $r \le 1/2$; finite for huge and infinite $x$); $M^\prime = (\chi r)\\,r$.
/// A few ulps everywhere.
///
/// # Coenergy
/// [`coenergy_density`](MagnetizationModel::coenergy_density) is the closed form
/// $\mu_0\Phi = \mu_0 (M_S^2/\chi)\left[a - \ln(1 + a)\right]$, $a = \lvert x\rvert$. For
/// $a \le 1$, where $a - \ln(1+a)$ cancels, it is evaluated through $u = a/(2+a)$
/// ($\ln(1+a) = 2\\,\mathrm{artanh}\\,u$) as
/// $\mu_0\chi H^2\left[1/(2+a) - 2a\sum_{k\ge0} u^{2k}/(2k+3)\\,/(2+a)^3\right]$, a series in
/// $u^2 \le 1/9$ summed to 17 terms (remainder below $10^{-17}$ relative), with no
/// subnormal intermediate for tiny fields; beyond, directly (cancels by at most a factor
/// 3.3). A few ulps everywhere; finite for every finite field whose $M_S H$ is.
///
/// # Limits
/// $M/M_S = x - x\lvert x\rvert + O(x^3)$ for small $x$; $M/M_S = 1 - 1/x + O(x^{-2})$ for
/// large $x$: the slowest approach to saturation of the three laws. For an isolated
/// particle Eq. 10 is a quadratic in $M$ (see `tests/magnetization.rs`).
///
/// ```
/// use mrfluid::{FrohlichKennelly, MagnetizationModel};
/// let law = FrohlichKennelly::new(1.0e6, 4.0)?;
/// // x = 4e-6 * 250000 = 1 -> M = Ms / 2, M' = chi / 4
/// assert!((law.magnetization(250000.0) - 5.0e5).abs() < 1e-9);
/// assert!((law.derivative(250000.0) - 1.0).abs() < 1e-15);
/// assert_eq!(law.magnetization(-250000.0), -law.magnetization(250000.0));
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrohlichKennelly {
    ms: f64,
    chi: f64,
    b: f64,
}

impl FrohlichKennelly {
    /// A Frohlich-Kennelly law with saturation `ms` [A/m] and initial susceptibility `chi`
    /// (dimensionless); $b = \chi/M_S$.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `ms` or `chi`.
    ///
    /// ```
    /// use mrfluid::{FrohlichKennelly, ParameterError};
    /// let err = FrohlichKennelly::new(0.0, 5.7).unwrap_err();
    /// assert!(matches!(err, ParameterError::NotPositive { .. }));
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

impl MagnetizationModel for FrohlichKennelly {
    fn saturation(&self) -> f64 {
        self.ms
    }
    fn susceptibility(&self) -> f64 {
        self.chi
    }
    #[inline]
    fn magnetization(&self, h_in: f64) -> f64 {
        self.magnetization_and_derivative(h_in).0
    }
    #[inline]
    fn derivative(&self, h_in: f64) -> f64 {
        self.magnetization_and_derivative(h_in).1
    }
    #[inline]
    fn magnetization_and_derivative(&self, h_in: f64) -> (f64, f64) {
        let x = self.b * h_in;
        let ax = x.abs();
        let r = 1.0 / (1.0 + ax);
        let m = if ax < 1.0 {
            self.chi * h_in * r
        } else {
            (self.ms * (1.0 - r)).copysign(x)
        };
        (m, self.chi * r * r)
    }
    fn name(&self) -> &'static str {
        "Frohlich-Kennelly"
    }
    fn coenergy_density(&self, h_in: f64) -> f64 {
        let h = h_in.abs();
        let a = self.b * h;
        if !a.is_finite() {
            // NaN stays NaN; an infinite field has an infinite integral
            return a;
        }
        let phi = if a <= 1.0 {
            // a - ln(1 + a) = a u - 2 u^3 sum_k u^{2k} / (2k + 3), u = a / (2 + a), and
            // u^3 / a^2 = a / (2 + a)^3, so with chi H^2 = (Ms^2 / chi) a^2:
            let r = 1.0 / (2.0 + a);
            let u = a * r;
            let t = u * u;
            let mut sum = 0.0;
            for k in (0..17).rev() {
                sum = sum * t + 1.0 / (2.0 * f64::from(k) + 3.0);
            }
            self.chi * h * h * (r - 2.0 * a * r * r * r * sum)
        } else {
            self.ms / self.b * (a - a.ln_1p())
        };
        MU0 * phi
    }
}
