//! The crate's one set of parameter validators.
//!
//! Each takes the parameter's name (with its unit, as it appears in the error message) and
//! its value, and returns the value or the matching [`ParameterError`]. NaN fails every
//! check. Modules with their own error type convert with `?` through
//! `From<ParameterError>` (e.g. [`crate::analysis::AnalysisError`]).

use glam::DVec3;

use crate::error::ParameterError;

/// `value` if it is finite and strictly positive, else [`ParameterError::NotPositive`].
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64, ParameterError> {
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(ParameterError::NotPositive { name, value })
    }
}

/// `value` if it is finite and not negative, else [`ParameterError::Negative`].
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64, ParameterError> {
    if value >= 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(ParameterError::Negative { name, value })
    }
}

/// `value` if it is finite (not NaN or infinite), else [`ParameterError::NotFinite`].
pub(crate) fn finite(name: &'static str, value: f64) -> Result<f64, ParameterError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParameterError::NotFinite { name, value })
    }
}

/// `v` if all three components are finite, else [`ParameterError::NotFinite`] with the
/// first non-finite component.
pub(crate) fn finite_vec(name: &'static str, v: DVec3) -> Result<DVec3, ParameterError> {
    match v.to_array().into_iter().find(|c| !c.is_finite()) {
        None => Ok(v),
        Some(value) => Err(ParameterError::NotFinite { name, value }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_rejects_nan_and_names_the_parameter() {
        assert_eq!(positive("a [m]", 2.0), Ok(2.0));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = positive("a [m]", bad).unwrap_err();
            assert!(matches!(
                e,
                ParameterError::NotPositive { name: "a [m]", .. }
            ));
        }
        assert_eq!(non_negative("s", 0.0), Ok(0.0));
        for bad in [-1e-300, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                non_negative("s", bad),
                Err(ParameterError::Negative { .. })
            ));
        }
        assert_eq!(finite("x", -3.0), Ok(-3.0));
        assert!(matches!(
            finite("x", f64::NAN),
            Err(ParameterError::NotFinite { .. })
        ));
        let e = finite_vec("b", DVec3::new(1.0, f64::INFINITY, f64::NAN)).unwrap_err();
        assert_eq!(e.to_string(), "b must be finite, got inf");
        assert_eq!(finite_vec("b", DVec3::ONE), Ok(DVec3::ONE));
    }
}
