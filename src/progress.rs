//! Progress of long work, and stopping it: one convention for the sweeps, the tangent
//! solve behind $\mu_{r,\mathrm{dif}}$ (Eq. 28) and the placement of a random suspension.
//!
//! A function that can take long has an `_until` variant that takes an observer
//! `FnMut(&Progress) -> ControlFlow<B>` (a sweep's observer also gets the row it has just
//! finished). The observer is called after every unit of work; returning
//! [`ControlFlow::Break`]`(value)` stops the work cleanly, and the call returns
//! `Ok(`[`Outcome::Stopped`]` { partial, value })`: `value` is handed back unchanged (so an
//! observer that fails, e.g. writing a file, breaks with its error and the caller gets that
//! very error back), `partial` is what was finished before the stop (the rows of a sweep;
//! `()` where a part of the work is of no use). Running to the end returns
//! `Ok(`[`Outcome::Finished`]`(result))`; errors of the work itself stay in the `Err` arm.
//! The functions without an observer are these variants with an observer that never stops,
//! and give bit-identical results.
//!
//! | work | variant | unit of `done` | `total` | stopped: the state left behind |
//! |---|---|---|---|---|
//! | `System::magnetization_curve` | `magnetization_curve_until` | fields finished | number of fields | the system at the last finished field, `partial` its rows |
//! | `System::magnetization_sweep` | `magnetization_sweep_until` | fields finished | number of fields | as the curve |
//! | `System::differential_permeability` | `differential_permeability_until` | GMRES matrix-vector products | `None` (the solve stops at its tolerance) | unchanged (moments, fields, last report) |
//! | `System::low_field_susceptibility` | `low_field_susceptibility_until` | GMRES matrix-vector products | `None` | unchanged (a query) |
//! | [`random_suspension`](crate::scene::random_suspension), `Suspension::in_gap` | `random_suspension_until`, `in_gap_until` | spheres placed, then relaxation sweeps | spheres to place; `None` while relaxing | nothing is returned |
//!
//! DEM runs use the same `ControlFlow` convention through `System::run_until` (its observer
//! gets the system; a stop returns `Ok(Some(value))`). `SystemBuilder::build` takes no
//! observer: it is not the slow part. Measured at $N = 10^5$ (spheres at $\phi = 0.3$ in a
//! 60 um slab with wall layers, the slab's particle-mesh sum, 2 shared cores) the build took
//! 0.75 s, against 5 s for placing the spheres with `Suspension::in_gap` before it; the
//! moment solve after it is observed by `System::solve_moments_with`.
//!
//! ```
//! use std::ops::ControlFlow;
//! use mrfluid::progress::Progress;
//! use mrfluid::scene::random_suspension_until;
//! let mut seen = Vec::new();
//! let out = random_suspension_until(0.2, 0.5e-6, 8e-6, 8e-6, 0.0, 8e-6, 1, |p: &Progress| {
//!     if p.what == "placing spheres" {
//!         seen.push((p.done, p.total));
//!     }
//!     ControlFlow::<()>::Continue(())
//! })?;
//! let positions = out.finished().expect("never stopped");
//! let n = positions.len() as u64;
//! assert_eq!(seen.last(), Some(&(n, Some(n))));
//! # Ok::<(), mrfluid::SceneError>(())
//! ```

use std::ops::ControlFlow;

/// How far a piece of long work has come, handed to an observer after every unit of work.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Progress {
    /// What is being done, e.g. `"magnetization curve"`, `"tangent solve (GMRES)"`,
    /// `"placing spheres"`; a label for a progress bar.
    pub what: &'static str,
    /// Units of work finished so far (rises by one between calls within one `what`).
    pub done: u64,
    /// Units of work in all, when known in advance; `None` for iterative work that stops
    /// at a tolerance.
    pub total: Option<u64>,
    /// For iterative work, the quantity that must fall to its target: the relative
    /// residual of a linear solve (dimensionless), the number of overlapping pairs of a
    /// relaxation; `None` otherwise.
    pub residual: Option<f64>,
}

impl Progress {
    pub(crate) fn counted(what: &'static str, done: u64, total: u64) -> Self {
        Self {
            what,
            done,
            total: Some(total),
            residual: None,
        }
    }

    pub(crate) fn iterative(what: &'static str, done: u64, residual: f64) -> Self {
        Self {
            what,
            done,
            total: None,
            residual: Some(residual),
        }
    }

    /// `done / total` in $[0, 1]$, when the total is known (1 for an empty total).
    ///
    /// ```
    /// # use std::ops::ControlFlow;
    /// # let mut fractions = Vec::new();
    /// # let _ = mrfluid::scene::random_suspension_until(0.1, 0.5e-6, 6e-6, 6e-6, 0.0, 6e-6, 2,
    /// #     |p: &mrfluid::progress::Progress| {
    /// #         if let Some(f) = p.fraction() { fractions.push(f) }
    /// #         ControlFlow::<()>::Continue(())
    /// #     })?;
    /// // the placement of a suspension ends at 100 %
    /// assert_eq!(fractions.last(), Some(&1.0));
    /// # Ok::<(), mrfluid::SceneError>(())
    /// ```
    pub fn fraction(&self) -> Option<f64> {
        self.total.map(|t| {
            if t == 0 {
                1.0
            } else {
                (self.done as f64 / t as f64).min(1.0)
            }
        })
    }
}

/// The result of an `_until` call: the work either finished, or its observer stopped it.
///
/// `T` is the finished result, `B` the observer's break value, `P` what is handed back of
/// stopped work (`()` when nothing of it is of use; the rows so far for a sweep).
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub enum Outcome<T, B, P = ()> {
    /// The work ran to the end.
    Finished(T),
    /// The observer returned `ControlFlow::Break(value)`.
    Stopped {
        /// What was finished before the stop.
        partial: P,
        /// The observer's break value, unchanged.
        value: B,
    },
}

impl<T, B, P> Outcome<T, B, P> {
    /// Whether the work ran to the end.
    pub fn is_finished(&self) -> bool {
        matches!(self, Outcome::Finished(_))
    }

    /// The finished result, `None` if the work was stopped.
    pub fn finished(self) -> Option<T> {
        match self {
            Outcome::Finished(t) => Some(t),
            Outcome::Stopped { .. } => None,
        }
    }

    /// The finished result, or the observer's break value as an error: for observers that
    /// stop only on failure (`ControlFlow<E>` with `E` an error), so that `?` passes it on.
    ///
    /// # Errors
    /// The observer's break value when the work was stopped.
    pub fn into_result(self) -> Result<T, B> {
        match self {
            Outcome::Finished(t) => Ok(t),
            Outcome::Stopped { value, .. } => Err(value),
        }
    }
}

impl<T, P> Outcome<T, std::convert::Infallible, P> {
    /// The result of work whose observer cannot stop it (break type `Infallible`).
    pub(crate) fn into_finished(self) -> T {
        match self {
            Outcome::Finished(t) => t,
            Outcome::Stopped { value, .. } => match value {},
        }
    }
}

/// An observer that never stops: the functions without an observer call their `_until`
/// variant with it.
pub(crate) fn never<B>(_: &Progress) -> ControlFlow<B> {
    ControlFlow::Continue(())
}
