//! The errors shared across modules: [`ParameterError`] (a rejected parameter, used by
//! every constructor) and [`SceneError`]. The others live beside their concerns:
//! [`crate::solver::SolveError`], [`crate::integrate::StepError`],
//! [`crate::system::BuildError`]; all are re-exported at the crate root.
//!
//! Every variant carries what a user needs to fix the input: the parameter's name, the
//! offending value, and (in the message) the admissible range.

/// A physical or numerical parameter was rejected by a constructor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ParameterError {
    /// The parameter must be a finite number (not NaN or infinite).
    #[error("{name} must be finite, got {}", sci(.value))]
    NotFinite {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
    },
    /// The parameter must be strictly positive and finite.
    #[error("{name} must be positive and finite, got {}", sci(.value))]
    NotPositive {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
    },
    /// The parameter must be non-negative and finite.
    #[error("{name} must be non-negative and finite, got {}", sci(.value))]
    Negative {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
    },
    /// The parameter lies outside its admissible interval.
    #[error("{name} = {} is outside the admissible range {range}", sci(.value))]
    OutOfRange {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
        /// Human-readable admissible range, e.g. `"[0, 0.5)"`.
        range: &'static str,
    },
    /// Eq. 10 has a unique root only when $\alpha\chi < 1$ (see [`crate::Material::new`]).
    #[error(
        "alpha * chi = {} (alpha = {}, chi = {}) must be below 1: otherwise the \
         self-field feedback of Eq. 9 makes Eq. 10 non-unique; use a smaller chi or alpha <= 0 \
         (alpha = -1/3 for uniformly magnetized spheres)",
        sci(.product),
        sci(.alpha),
        sci(.chi)
    )]
    SelfFeedback {
        /// The coupling $\alpha$ of Eq. 9.
        alpha: f64,
        /// The law's low-field susceptibility $\chi$.
        chi: f64,
        /// $\alpha\chi$.
        product: f64,
    },
    /// A tabulated curve or list was malformed (too short, unsorted, not monotone...).
    #[error("{name}: {reason}")]
    Malformed {
        /// What was malformed.
        name: &'static str,
        /// What is wrong and how to fix it.
        reason: &'static str,
    },
}

/// A scene builder (see [`crate::scene`]) was asked for something impossible.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// A parameter was rejected.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// The box is too small for the particles.
    #[error("{name} = {} m is too small: it must be at least {} m", sci(.value), sci(.minimum))]
    BoxTooSmall {
        /// Which length, with its unit.
        name: &'static str,
        /// Its value \[m\].
        value: f64,
        /// The smallest admissible value \[m\].
        minimum: f64,
    },
    /// The request would create more particles than the builder's limit.
    #[error("the request would create about {} particles, more than the limit {limit}", sci(.count))]
    TooManyParticles {
        /// Estimated particle count.
        count: f64,
        /// The builder's limit.
        limit: usize,
    },
    /// The overlap relaxation of a random packing did not finish.
    #[error(
        "overlaps remain after {iterations} relaxation sweeps ({overlaps} pairs): \
         lower the volume fraction or widen the gap"
    )]
    NotRelaxed {
        /// Overlapping pairs left.
        overlaps: usize,
        /// Sweeps performed.
        iterations: usize,
    },
}

/// A number as error messages print it: four significant digits, plain between 1e-3 and
/// 1e5 (`0.3`, `1709`), scientific outside (`1.929e-7`), trailing zeros dropped; NaN and
/// infinities as Rust prints them.
///
/// ```
/// use mrfluid::error::Sci;
/// assert_eq!(Sci(0.00000019289725287743005).to_string(), "1.929e-7");
/// assert_eq!(Sci(0.3).to_string(), "0.3");
/// assert_eq!(Sci(-1709.0).to_string(), "-1709");
/// assert_eq!(Sci(123456.0).to_string(), "1.235e5");
/// assert_eq!(Sci(0.0).to_string(), "0");
/// assert_eq!(Sci(f64::NAN).to_string(), "NaN");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sci(pub f64);

impl std::fmt::Display for Sci {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let x = self.0;
        if !x.is_finite() || x == 0.0 {
            return write!(f, "{x}");
        }
        let a = x.abs();
        if (1e-3..1e5).contains(&a) {
            // four significant digits in fixed notation
            let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
            let t = format!("{x:.decimals$}");
            let t = if t.contains('.') {
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            } else {
                t
            };
            f.write_str(&t)
        } else {
            let t = format!("{x:.3e}");
            let (mantissa, exponent) = t.split_once('e').unwrap_or((&t, "0"));
            let mantissa = if mantissa.contains('.') {
                mantissa.trim_end_matches('0').trim_end_matches('.')
            } else {
                mantissa
            };
            write!(f, "{mantissa}e{exponent}")
        }
    }
}

/// [`Sci`] of a field, for the `#[error]` attributes.
pub(crate) fn sci(x: &f64) -> Sci {
    Sci(*x)
}
