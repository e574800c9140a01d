//! Run control of a [`System`](super::System): how dynamics is advanced and checked, apart
//! from the scene and its models.

use crate::error::ParameterError;

/// When the self-consistent moments are re-solved during dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum MomentPolicy {
    /// Every step, warm-started (default).
    #[default]
    EveryStep,
    /// Every `k` steps; in between the moments are held fixed.
    EveryKSteps(u32),
    /// When the largest displacement of a magnetic particle since the last solve exceeds
    /// this distance \[m\].
    Displacement(f64),
}

/// The run parameters of a system's dynamics, in one place (like the integration
/// parameters of a physics engine); give them with `SystemBuilder::run_parameters`.
///
/// ```
/// use mrfluid::{MomentPolicy, RunParameters};
/// let run = RunParameters {
///     moment_policy: MomentPolicy::EveryKSteps(5),
///     observe_every: 100,
///     ..RunParameters::default()
/// };
/// assert!(run.check_time_step && run.moment_predictor);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunParameters {
    /// When the moments are re-solved during dynamics (default: every step).
    pub moment_policy: MomentPolicy,
    /// Whether each re-solve during dynamics starts from the quadratic extrapolation of the
    /// last three solutions, with the Anderson secant history of the previous step (default
    /// `true`; `false` starts cold-history from the last solution).
    pub moment_predictor: bool,
    /// Largest overlap, as a fraction of the smaller radius, before a step is declared
    /// unstable (default 0.3).
    pub max_overlap: f64,
    /// `System::run` calls its observer every this many steps (default 1).
    pub observe_every: u64,
    /// Skin \[m\] of the contact neighbour list (default `None`: 0.3 times the largest
    /// radius).
    pub neighbour_skin: Option<f64>,
    /// Whether `System::step` refuses a `dt` above the stability limit estimated from the
    /// contact law, the drag and the dipole force scale at the applied field (re-estimated
    /// when `System::set_applied_field` changes it; default `true`).
    pub check_time_step: bool,
}

impl Default for RunParameters {
    fn default() -> Self {
        Self {
            moment_policy: MomentPolicy::EveryStep,
            moment_predictor: true,
            max_overlap: 0.3,
            observe_every: 1,
            neighbour_skin: None,
            check_time_step: true,
        }
    }
}

impl RunParameters {
    /// Checks every value.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `max_overlap` or
    /// policy displacement, or a zero `observe_every` or policy period (a negative skin is
    /// rejected when the neighbour list is made).
    pub fn validate(&self) -> Result<(), ParameterError> {
        if !(self.max_overlap > 0.0 && self.max_overlap.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "max_overlap (fraction of the radius)",
                value: self.max_overlap,
            });
        }
        if self.observe_every == 0 {
            return Err(ParameterError::NotPositive {
                name: "observe_every (steps)",
                value: 0.0,
            });
        }
        match self.moment_policy {
            MomentPolicy::EveryKSteps(0) => Err(ParameterError::NotPositive {
                name: "moment policy: every k steps",
                value: 0.0,
            }),
            MomentPolicy::Displacement(d) if !(d > 0.0 && d.is_finite()) => {
                Err(ParameterError::NotPositive {
                    name: "moment policy: displacement [m]",
                    value: d,
                })
            }
            _ => Ok(()),
        }
    }
}
