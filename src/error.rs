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
    #[error("{name} must be finite, got {value}")]
    NotFinite {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
    },
    /// The parameter must be strictly positive and finite.
    #[error("{name} must be positive and finite, got {value}")]
    NotPositive {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
    },
    /// The parameter must be non-negative and finite.
    #[error("{name} must be non-negative and finite, got {value}")]
    Negative {
        /// Parameter name, with its unit.
        name: &'static str,
        /// Rejected value.
        value: f64,
    },
    /// The parameter lies outside its admissible interval.
    #[error("{name} = {value} is outside the admissible range {range}")]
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
        "alpha * chi = {product} (alpha = {alpha}, chi = {chi}) must be below 1: otherwise the \
         self-field feedback of Eq. 9 makes Eq. 10 non-unique; use a smaller chi or alpha <= 0 \
         (alpha = -1/3 for uniformly magnetized spheres)"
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
    #[error("{name} = {value} m is too small: it must be at least {minimum} m")]
    BoxTooSmall {
        /// Which length, with its unit.
        name: &'static str,
        /// Its value \[m\].
        value: f64,
        /// The smallest admissible value \[m\].
        minimum: f64,
    },
    /// The request would create more particles than the builder's limit.
    #[error("the request would create about {count} particles, more than the limit {limit}")]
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
