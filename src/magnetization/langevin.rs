use super::{check_law_parameters, MagnetizationModel};
use crate::consts::MU0;
use crate::error::ParameterError;

/// The modified Langevin law (paper Eq. 13), a phenomenological model for isotropic
/// material:
///
/// $$ \mu_0 M = \mu_0 M_S\\, \mathcal L(y), \qquad \mathcal L(y) = \coth y - \frac{1}{y},
///    \qquad y = \frac{3\chi}{M_S} H_\mathrm{in}, \qquad
///    \frac{\mathrm{d}M}{\mathrm{d}H_\mathrm{in}} = 3\chi\\, \mathcal L^\prime(y). \tag{13} $$
///
/// | symbol | meaning | unit |
/// |---|---|---|
/// | $M_S$ | saturation magnetization (`ms`) | A/m |
/// | $\chi$ | low-field susceptibility $\chi_\mathrm{mat}$ (`chi`), the slope at zero (Eq. 15) | 1 |
/// | $H_\mathrm{in}$ | inner field (Eq. 9) | A/m |
/// | $b = 3\chi/M_S$ | field scale of Eq. 10 | m/A |
///
/// Since $\mathcal L^\prime(0) = 1/3$ the factor 3 makes the slope at zero equal to $\chi$.
///
/// # How it is computed
/// $\coth y - 1/y$ cancels catastrophically for small $y$. For $\lvert y\rvert \le 1$ the
/// crate evaluates instead the even series
/// $g(y) = 3\mathcal L(y)/y = \sum_{k\ge0} a_k y^{2k}$, $a_k = 3\cdot 2^{2k+2}B_{2k+2}/(2k+2)!$
/// ($B_n$ Bernoulli numbers; $g = 1 - y^2/15 + 2y^4/315 - \dots$), truncated after 18
/// terms (the terms shrink like $(y/\pi)^{2k}$, so the remainder is below $10^{-18}$) and
/// summed by Estrin's scheme, and returns $M = \chi H_\mathrm{in}\\, g(y)$: exact zero at
/// zero, full relative accuracy down to the smallest normal field. The derivative follows
/// from the Riccati identity $\mathcal L^\prime = 1 - \mathcal L^2 - 2\mathcal L/y$, i.e.
/// $3\mathcal L^\prime = 3 - 2g - y^2 g^2/3$, which cancels by at most a factor 4 there.
///
/// For $a = \lvert y\rvert > 1$, with $e = e^{-2a} < 0.14$ (one exponential for both):
/// $\mathcal L(a) = (1 - 1/a) + 2e/(1-e)$, a sum of two non-negative terms (with
/// $1 - 1/a = (a-1)/a$ for $a < 2$, $a - 1$ being exact), accurate to a few ulps; and
/// $\mathcal L^\prime(a) = 1/a^2 - 4e/(1-e)^2$, which cancels by at most a factor 4 (at $a = 1$).
/// Both saturate to $1$ and $0$ without overflow ($1/a^2$ is formed as $(1/a)^2$).
///
/// Measured against a double-double continued fraction in `tests/magnetization.rs`: below
/// $10^{-14}$ relative error for $\lvert y\rvert$ from $10^{-300}$ to $10^{300}$.
///
/// # Coenergy
/// [`coenergy_density`](MagnetizationModel::coenergy_density) is the closed form
/// $\mu_0\Phi = \mu_0 \frac{M_S^2}{3\chi}\ln\frac{\sinh y}{y}$ (the integral of
/// $\coth t - 1/t$), evaluated as $\mu_0\chi H^2/2$ for $\lvert y\rvert < 10^{-8}$ (the
/// dropped $y^2/30$ is below half an ulp), as $\ln(1 + s)$ with the series
/// $s = \sinh y/y - 1 = \sum_{k\ge1} y^{2k}/(2k+1)!$ (16 terms) up to $a = \lvert y\rvert = 2$,
/// and as $a - \ln(2a) + \ln(1 - e^{-2a})$ beyond (no overflow; cancels by at most a
/// factor 3.5, at $a = 2$). A few ulps everywhere.
///
/// # Limits
/// $M/M_S = x - \tfrac35 x^3 + O(x^5)$ with $x = \chi H_\mathrm{in}/M_S$;
/// $M/M_S = 1 - 1/y + O(e^{-2y})$ for large $y$: it saturates much more slowly than
/// [`Tanh`](crate::Tanh).
///
/// ```
/// use mrfluid::{Langevin, MagnetizationModel};
/// let law = Langevin::new(1.0e6, 2.0)?;
/// assert!((law.magnetization(1e-300) / 2e-300 - 1.0).abs() < 1e-15);
/// assert!((law.derivative(0.0) - 2.0).abs() < 1e-15);
/// // y = 6e-6 * 5e6 = 30: M / Ms = coth(30) - 1/30 = 1 - 1/30 to 1e-25
/// assert!((law.magnetization(5.0e6) / 1.0e6 - (1.0 - 1.0 / 30.0)).abs() < 1e-15);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Langevin {
    ms: f64,
    chi: f64,
    b: f64,
}

/// $a_k$ of $g(y) = 3\mathcal L(y)/y = \sum_k a_k y^{2k}$.
const G_SERIES: [f64; 18] = [
    1.0,
    -0.06666666666666667,
    0.006349206349206349,
    -0.0006349206349206349,
    6.41333974667308e-05,
    -6.493212842419191e-06,
    6.577784355562133e-07,
    -6.664382636993903e-08,
    6.7523539550426975e-09,
    -6.841545361377655e-10,
    6.931929779700787e-11,
    -7.0235120459474655e-12,
    7.116305220070096e-13,
    -7.210324599992312e-14,
    7.30558620875501e-15,
    -7.402106413551622e-16,
    7.499901831366242e-17,
    -7.598989307221904e-18,
];

/// Up to this $\lvert y\rvert$ the series is used.
pub(crate) const LANGEVIN_SERIES_SWITCH: f64 = 1.0;

/// $g = 3\mathcal L(y)/y$ at $t = y^2 \le 1$, by Estrin's scheme (short dependency chains).
#[inline]
fn g_series(t: f64) -> f64 {
    let a = &G_SERIES;
    let t2 = t * t;
    let t4 = t2 * t2;
    let t8 = t4 * t4;
    let t16 = t8 * t8;
    let p = |i: usize| a[i] + a[i + 1] * t;
    let q0 = p(0) + p(2) * t2;
    let q1 = p(4) + p(6) * t2;
    let q2 = p(8) + p(10) * t2;
    let q3 = p(12) + p(14) * t2;
    let r0 = q0 + q1 * t4;
    let r1 = q2 + q3 * t4;
    (r0 + r1 * t8) + p(16) * t16
}

/// $(g, 3\mathcal L^\prime)$ for $\lvert y\rvert \le 1$.
#[inline]
fn series(y: f64) -> (f64, f64) {
    let t = y * y;
    let g = g_series(t);
    (g, (3.0 - 2.0 * g) - t * g * g * (1.0 / 3.0))
}

/// $(\mathcal L(a), \mathcal L^\prime(a))$ for $a > 1$ (or $+\infty$).
#[inline]
fn closed_form(a: f64) -> (f64, f64) {
    let e = (-2.0 * a).exp();
    let r = 1.0 / (1.0 - e);
    let inv = 1.0 / a;
    // coth a - 1/a = (1 - 1/a) + 2e/(1-e): two non-negative terms, no cancellation. For
    // a < 2 the first is formed as (a - 1)/a with a - 1 exact; beyond, 1 - 1/a >= 1/2.
    let first = if a < 2.0 { (a - 1.0) * inv } else { 1.0 - inv };
    (first + 2.0 * e * r, inv * inv - 4.0 * e * r * r)
}

/// The Langevin function $\mathcal L(y) = \coth y - 1/y$ (dimensionless), accurate to
/// $10^{-14}$ relative at every finite $y$; $\mathcal L(0) = 0$, $\mathcal L(\pm\infty) = \pm1$.
///
/// ```
/// use mrfluid::magnetization::langevin_function;
/// assert_eq!(langevin_function(0.0), 0.0);
/// assert!((langevin_function(1e-8) - 1e-8 / 3.0).abs() < 1e-24);
/// assert_eq!(langevin_function(1e300), 1.0);
/// assert_eq!(langevin_function(-2.0), -langevin_function(2.0));
/// ```
pub fn langevin_function(y: f64) -> f64 {
    let a = y.abs();
    if a <= LANGEVIN_SERIES_SWITCH {
        y * series(y).0 * (1.0 / 3.0)
    } else {
        closed_form(a).0.copysign(y)
    }
}

/// The derivative $\mathcal L^\prime(y) = 1/y^2 - 1/\sinh^2 y$ (dimensionless), accurate to
/// $10^{-14}$ relative at every finite $y$; $\mathcal L^\prime(0) = 1/3$.
///
/// ```
/// use mrfluid::magnetization::langevin_derivative;
/// assert!((langevin_derivative(0.0) - 1.0 / 3.0).abs() < 1e-16);
/// assert!((langevin_derivative(1e100) - 1e-200).abs() < 1e-214);
/// assert_eq!(langevin_derivative(1e300), 0.0);
/// ```
pub fn langevin_derivative(y: f64) -> f64 {
    let a = y.abs();
    if a <= LANGEVIN_SERIES_SWITCH {
        series(y).1 * (1.0 / 3.0)
    } else {
        closed_form(a).1
    }
}

impl Langevin {
    /// A modified-Langevin law with saturation `ms` [A/m] and initial susceptibility `chi`
    /// (dimensionless); $b = 3\chi/M_S$ (Eq. 13).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `ms` or `chi`.
    ///
    /// ```
    /// use mrfluid::{Langevin, ParameterError};
    /// assert!(matches!(Langevin::new(1e6, -1.0), Err(ParameterError::NotPositive { .. })));
    /// ```
    pub fn new(ms: f64, chi: f64) -> Result<Self, ParameterError> {
        check_law_parameters(ms, chi)?;
        Ok(Self {
            ms,
            chi,
            b: 3.0 * chi / ms,
        })
    }
}

impl MagnetizationModel for Langevin {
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
        let y = self.b * h_in;
        let a = y.abs();
        if a <= LANGEVIN_SERIES_SWITCH {
            let (g, dg) = series(y);
            (self.chi * h_in * g, self.chi * dg)
        } else {
            let (l, dl) = closed_form(a);
            ((self.ms * l).copysign(y), 3.0 * self.chi * dl)
        }
    }
    fn name(&self) -> &'static str {
        "modified Langevin"
    }
    fn coenergy_density(&self, h_in: f64) -> f64 {
        let h = h_in.abs();
        let a = self.b * h;
        if !a.is_finite() {
            // NaN stays NaN; an infinite field has an infinite integral
            return a;
        }
        let phi = if a < 1e-8 {
            0.5 * self.chi * h * h
        } else {
            let ln_sinhc = if a <= 2.0 {
                // s = sum_{k=1}^{16} t^k / (2k+1)!, by Horner from the top term.
                let t = a * a;
                let mut coef = 1.0;
                let mut coefs = [0.0; 16];
                for (k, c) in coefs.iter_mut().enumerate() {
                    let n = 2.0 * (k as f64 + 1.0);
                    coef /= n * (n + 1.0);
                    *c = coef;
                }
                let s = coefs.iter().rev().fold(0.0, |acc, c| (acc + c) * t);
                s.ln_1p()
            } else {
                let ln_2a = if a < 1e300 {
                    (2.0 * a).ln()
                } else {
                    a.ln() + std::f64::consts::LN_2
                };
                (a - ln_2a) + (-(-2.0 * a).exp()).ln_1p()
            };
            self.ms / self.b * ln_sinhc
        };
        MU0 * phi
    }
}
