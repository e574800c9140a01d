//! Progress bars for the examples' long work (built on `indicatif`, a dev-dependency only),
//! fed by the crate's observers (`mrfluid::progress`).
//!
//! Include it from an example with
//! ```ignore
//! #[path = "../support/progress.rs"]
//! mod progress;
//! ```
//! (from `examples/NAME/main.rs`; from `examples/NAME.rs` the path is `"support/progress.rs"`).
//!
//! A [`Bar`] draws on stderr only when stderr is a terminal and `CI` is not set, so logs
//! (CI, `> file`, `2> file`) get no control characters; it is cleared when dropped or
//! finished, leaving the example's own summary lines alone:
//! ```ignore
//! let mut bar = Bar::new("fig5 phi = 0.35");
//! let rows = sys.magnetization_curve_until(DVec3::Z, &fields, |p, _| bar.observe(p))?;
//! let positions = random_suspension_until(/* ... */, |p| bar.observe(p))?;
//! bar.steps("DEM", step, total); // for loops the crate does not observe
//! ```
#![allow(dead_code)]

use std::convert::Infallible;
use std::ops::ControlFlow;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mrfluid::progress::Progress;

/// One progress bar (or a spinner while the total is unknown), relabelled when the work's
/// stage (`Progress::what`) changes.
pub struct Bar {
    bar: ProgressBar,
    stage: Option<(&'static str, Option<u64>)>,
    prefix: String,
}

impl Bar {
    /// A bar whose lines start with `prefix` (e.g. the stage of a larger run).
    pub fn new(prefix: impl Into<String>) -> Self {
        let target = if std::env::var_os("CI").is_some() {
            ProgressDrawTarget::hidden()
        } else {
            // indicatif hides this target by itself when stderr is not a terminal
            ProgressDrawTarget::stderr()
        };
        let bar = ProgressBar::with_draw_target(None, target);
        let prefix = prefix.into();
        bar.set_prefix(prefix.clone());
        Self {
            bar,
            stage: None,
            prefix,
        }
    }

    /// The observer of the crate's `_until` functions: shows `p` and never stops.
    pub fn observe(&mut self, p: &Progress) -> ControlFlow<Infallible> {
        self.show(p.what, p.done, p.total, p.residual);
        ControlFlow::Continue(())
    }

    /// Shows `done` of `total` units of the work `what` (e.g. DEM steps of a loop).
    pub fn steps(&mut self, what: &'static str, done: u64, total: u64) {
        self.show(what, done, Some(total), None);
    }

    /// Sets the text after the counts (e.g. the current value of an observable).
    pub fn message(&self, text: impl Into<String>) {
        self.bar.set_message(text.into());
    }

    fn show(&mut self, what: &'static str, done: u64, total: Option<u64>, residual: Option<f64>) {
        if self.stage != Some((what, total)) {
            self.stage = Some((what, total));
            let template = match total {
                Some(_) => "{prefix} [{bar:25}] {pos}/{len} {elapsed} (eta {eta}) {wide_msg}",
                None => "{prefix} {spinner} {pos} {elapsed} {wide_msg}",
            };
            let style = ProgressStyle::with_template(template)
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
            self.bar.set_style(style);
            self.bar.reset();
            match total {
                Some(t) => self.bar.set_length(t),
                None => self.bar.unset_length(),
            }
            self.bar.set_prefix(format!("{}: {what}", self.prefix));
        }
        if let Some(r) = residual {
            self.bar.set_message(format!("residual {r:.2e}"));
        }
        self.bar.set_position(done);
    }

    /// Removes the bar from the terminal.
    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if !self.bar.is_finished() {
            self.bar.finish_and_clear();
        }
    }
}
