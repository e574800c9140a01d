//! Shear protocols for the clutch gap: steady Couette shear, a strain ramp for the static
//! yield stress, and flow curves with a Bingham fit for the dynamic yield stress; with the
//! statistics they need (start-up transient, block averaging, least squares).
//!
//! # The geometry and the stress
//! The [`System`] must be a laterally periodic slab with walls
//! ([`SystemBuilder::walls`](crate::SystemBuilder::walls)). The driver [`ShearProtocol`]
//! keeps the lower wall at rest and moves the upper one along $+x$ with
//! $V = \dot\gamma\\,h$, $h = z_\mathrm{hi} - z_\mathrm{lo}$ the distance of the wall
//! planes (the centres of the wall spheres, [`SimBox::gap`](crate::SimBox::gap)), and
//! replaces the system's drag by Stokes drag (Eq. 5) of viscosity $\eta$ in the matching
//! plane Couette flow ([`FluidVelocity::Couette`]), so the solvent and the walls shear at
//! the same rate $\dot\gamma$.
//!
//! The shear stress is the one a rheometer reads on the moving plate, positive when the
//! sample resists the motion:
//!
//! $$ \tau = -\frac{F_{\mathrm{up},x}}{A} + \eta\\,\dot\gamma,\qquad
//!    N = \frac{F_{\mathrm{up},z}}{A}, $$
//!
//! with $\mathbf F_\mathrm{up}$ the force the particles exert on the upper wall's spheres
//! ([`System::walls`]), $A = L_xL_y$, and $\eta\dot\gamma$ the Newtonian solvent's traction;
//! $N > 0$ when the particles push the walls apart. Under ideal poles
//! ([`MagneticBoundary::Poles`]) the poles also act on the magnetic particles through their
//! images, but with no total lateral force (the tangential field vanishes on an ideal pole,
//! so its Maxwell shear stress is zero): $\tau$ is the whole shear stress the gap
//! transmits. $N$ leaves out the poles' normal magnetic pull; the volume-averaged stress
//! of [`System::stress`] has it.
//!
//! # The protocols
//! | protocol | method | result |
//! |---|---|---|
//! | steady shear at $\dot\gamma$ | [`ShearProtocol::steady`] | [`SteadyShear`]: time series, transient cut, block-averaged mean and error |
//! | strain ramp at a small $\dot\gamma$ | [`ShearProtocol::strain_ramp`] | [`StrainRamp`]: $\tau(\gamma)$ and its peak, the static yield stress |
//! | flow curve over rates | [`ShearProtocol::flow_curve`] | [`FlowCurve`]: points with Mason numbers, Bingham fit |
//! | flow curves over fields | [`ShearProtocol::field_sweep`] | one [`FlowCurve`] per field |
//!
//! Each has an `_until` variant with an observer `FnMut(&Progress) -> ControlFlow<B>`
//! ([`crate::progress`]): the unit of `done` is a DEM step, `total` the steps of the whole
//! protocol; a stop returns [`Outcome::Stopped`] with the points finished so far (flow
//! curves) or `()` (a single run). The system is left where the protocol stopped, still
//! sheared. A failed step leaves the system at the state before that step
//! ([`System::step`]), and the error is returned; a rejected input changes nothing.
//!
//! # Transient and statistics
//! * **Start-up transient**: MSER-5 (White 1997; White, Cobb and Spratt 2000). The samples
//!   are grouped in batches of 5; for a cut after $d$ batches of the $b$,
//!   $\mathrm{MSER}(d) = \sum_{k>d}(\bar y_k - \bar y_{(d)})^2/(b-d)^2$, the squared
//!   standard error of the mean that remains, bias included; the cut minimizes it over
//!   $d < b - 10$. When the minimum falls in the second half of the run the series has not
//!   settled: [`Transient::settled`] is false and the first half is discarded.
//! * **Mean and error**: block averaging (Flyvbjerg and Petersen, J. Chem. Phys. 91 (1989)
//!   461), see [`block_average`]: the error of the mean of blocks of $2^k$ samples, each
//!   with its own uncertainty, rises with $k$ while the blocks are shorter than the
//!   correlation time and levels off beyond; the first level on the plateau is reported.
//! * **Bingham fit** $\tau = \tau_y + \eta_\mathrm{pl}\dot\gamma$ by (weighted) least
//!   squares, [`bingham_fit`]; $\tau_y$ is the dynamic yield stress.
//! * **Static yield stress**: the largest stress of a strain ramp, [`StrainRamp`].
//!
//! # Mason number
//! The ratio of viscous to magnetic forces, in the form of Klingenberg and coworkers
//! (e.g. Klingenberg, Ulicny and Golden, J. Rheol. 51 (2007) 883),
//!
//! $$ \mathrm{Mn} = \frac{\eta\\,\dot\gamma}{2\mu_0\mu_f\beta^2H^2}, $$
//!
//! with $\mu_f = 1$ the relative permeability of the oil, $H$ the applied field (the gap's
//! $H_\mathrm{gap}$ between poles) and $\beta$ the contrast factor of a sphere, defined by its
//! moment $m = 4\pi R^3\beta H$ ($\beta = (\mu_p - 1)/(\mu_p + 2)$ for a linear sphere of
//! relative permeability $\mu_p$). For a saturating law the crate takes the isolated
//! sphere's magnetization at $H$, $\beta = M_\mathrm{iso}(H)/(3H)$ ([`sphere_contrast`]), so
//! $\beta$ falls as the particle saturates. See [`mason_number`].

use std::ops::ControlFlow;

use glam::DVec3;
use thiserror::Error;

use crate::consts::MU0;
use crate::field::periodic::MagneticBoundary;
use crate::force::{FluidVelocity, Stokes};
use crate::integrate::StepError;
use crate::magnetization::Material;
use crate::progress::{Outcome, Progress};
use crate::system::{BuildError, System};
use crate::ParameterError;

/// Fewest blocks a block-averaging level may have (its error estimate has a relative
/// uncertainty of $1/\sqrt{2(8-1)} = 27\\,\\%$).
pub const MIN_BLOCKS: usize = 8;

/// Batch size of the MSER transient rule (MSER-5).
pub const MSER_BATCH: usize = 5;

/// What a shear protocol rejected or what failed in it.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ShearError {
    /// A shear rate that is negative or not finite.
    #[error(
        "shear rate {value} 1/s is not a finite non-negative number: give gamma_dot >= 0 \
         (the upper wall moves along +x at gamma_dot times the gap)"
    )]
    InvalidRate {
        /// The rate \[1/s\].
        value: f64,
    },
    /// The solvent viscosity is missing (not positive) or not finite.
    #[error(
        "no drag viscosity: the shear driver needs the solvent viscosity eta > 0 [Pa s] \
         (got {value}) for its Couette drag and the solvent stress eta * gamma_dot"
    )]
    NoViscosity {
        /// The viscosity given \[Pa s\].
        value: f64,
    },
    /// A time step that is not positive and finite.
    #[error("time step {value} s is not a positive finite number")]
    InvalidTimeStep {
        /// The step \[s\].
        value: f64,
    },
    /// A parameter of the protocol out of range.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// The system has no walls to shear.
    #[error(
        "the system has no walls to shear: build it in SimBox::slab(..) with \
         .walls(spacing, radius)"
    )]
    NoWalls,
    /// The upper wall would move too far in one step to resolve the contacts.
    #[error(
        "shear rate {shear_rate} 1/s moves the upper wall {wall_step:.3e} m per step of \
         {dt:.3e} s, above {limit:.3e} m ({fraction} of the smallest radius): lower the time \
         step to at most {dt_max:.3e} s or the rate to at most {rate_max:.3e} 1/s \
         (or raise ShearProtocol::with_max_wall_step)"
    )]
    RateTooHigh {
        /// The rate asked for \[1/s\].
        shear_rate: f64,
        /// The protocol's time step \[s\].
        dt: f64,
        /// Wall displacement per step \[m\].
        wall_step: f64,
        /// Largest allowed displacement per step \[m\].
        limit: f64,
        /// The allowed fraction of the smallest radius.
        fraction: f64,
        /// Largest time step for this rate \[s\].
        dt_max: f64,
        /// Largest rate for this time step \[1/s\].
        rate_max: f64,
    },
    /// Too few samples for the statistics.
    #[error(
        "{samples} samples are too few for {what}: at least {needed} are needed \
         (run more steps or sample more often)"
    )]
    TooFewSamples {
        /// What needed them.
        what: &'static str,
        /// Samples given.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// The fit's data cannot determine a line.
    #[error("Bingham fit: {reason}")]
    BadFitData {
        /// What is wrong.
        reason: &'static str,
    },
    /// Changing the walls or the drag of the system failed.
    #[error(transparent)]
    System(#[from] BuildError),
    /// A DEM step failed (the system is at the state before that step).
    #[error(transparent)]
    Step(#[from] StepError),
}

/// One level of block averaging: the series cut into blocks of `block_size` samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockLevel {
    /// Samples per block.
    pub block_size: usize,
    /// Number of blocks.
    pub blocks: usize,
    /// Standard error of the mean estimated from the block means,
    /// $\sqrt{s_b^2/n_b}$ with $s_b^2$ the unbiased variance of the $n_b$ block means.
    pub error: f64,
    /// Uncertainty of that estimate, $\mathrm{error}/\sqrt{2(n_b-1)}$.
    pub error_of_error: f64,
}

/// The mean of a correlated series with its statistical error ([`block_average`]).
#[derive(Debug, Clone, PartialEq)]
pub struct BlockAverage {
    /// Mean of all samples (in the series' unit).
    pub mean: f64,
    /// Standard error of the mean at the chosen level (same unit).
    pub error: f64,
    /// Block size of the chosen level \[samples\].
    pub block_size: usize,
    /// Whether the error reached a plateau (false: the series is too short for its
    /// correlation time, and `error` is the last level's, a lower bound).
    pub plateau: bool,
    /// Every level, from single samples up to [`MIN_BLOCKS`] blocks.
    pub levels: Vec<BlockLevel>,
}

/// Block averaging of a correlated series (Flyvbjerg and Petersen 1989).
///
/// Level $k$ pairs the block means of level $k-1$ (a trailing odd block is dropped), so its
/// blocks hold $2^k$ samples; level 0 is the series. With $n_k$ block means $\bar y_j$ of
/// mean $\bar y$,
///
/// $$ \sigma_k = \sqrt{\frac{1}{n_k(n_k-1)}\sum_j(\bar y_j - \bar y)^2},\qquad
///    \delta_k = \frac{\sigma_k}{\sqrt{2(n_k-1)}}. $$
///
/// $\sigma_k$ grows with $k$ until the blocks are longer than the correlation time, then
/// stays constant within $\delta_k$. **Rule**: the reported level is the first $k$ for
/// which the next two levels (those with at least [`MIN_BLOCKS`] blocks) satisfy
/// $\sigma_{k+1} \le \sigma_k + \delta_k$ and $\sigma_{k+2} \le \sigma_k + \delta_k$
/// (no further rise beyond the uncertainty of level $k$); without such a level the last
/// one is reported with [`BlockAverage::plateau`] false. A constant series has zero error at
/// level 0.
///
/// ```
/// use mrfluid::shear::block_average;
/// // uncorrelated +-1: the error of the mean is 1/sqrt(n) at block size 1
/// let y: Vec<f64> = (0..1024).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
/// let b = block_average(&y)?;
/// assert_eq!(b.mean, 0.0);
/// assert!(b.plateau);
/// # Ok::<(), mrfluid::shear::ShearError>(())
/// ```
///
/// # Errors
/// [`ShearError::TooFewSamples`] below `2 * MIN_BLOCKS` samples;
/// [`ShearError::Parameter`] for a non-finite sample.
pub fn block_average(series: &[f64]) -> Result<BlockAverage, ShearError> {
    let needed = 2 * MIN_BLOCKS;
    if series.len() < needed {
        return Err(ShearError::TooFewSamples {
            what: "block averaging",
            samples: series.len(),
            needed,
        });
    }
    if let Some(&bad) = series.iter().find(|y| !y.is_finite()) {
        return Err(ParameterError::NotFinite {
            name: "sample of the series",
            value: bad,
        }
        .into());
    }
    let mean = series.iter().sum::<f64>() / series.len() as f64;
    let mut blocks: Vec<f64> = series.to_vec();
    let mut levels = Vec::new();
    let mut size = 1;
    while blocks.len() >= MIN_BLOCKS {
        let n = blocks.len();
        let m = blocks.iter().sum::<f64>() / n as f64;
        let ss: f64 = blocks.iter().map(|y| (y - m) * (y - m)).sum();
        let error = (ss / (n as f64 * (n as f64 - 1.0))).sqrt();
        levels.push(BlockLevel {
            block_size: size,
            blocks: n,
            error,
            error_of_error: error / (2.0 * (n as f64 - 1.0)).sqrt(),
        });
        let half = n / 2;
        for j in 0..half {
            blocks[j] = 0.5 * (blocks[2 * j] + blocks[2 * j + 1]);
        }
        blocks.truncate(half);
        size *= 2;
    }
    let chosen = (0..levels.len()).find(|&k| {
        let top = levels[k].error + levels[k].error_of_error;
        levels[k + 1..].iter().take(2).all(|next| next.error <= top)
    });
    // the last level always passes (nothing above it): a plateau needs a level below it
    // to be confirmed by at least one higher level
    let (k, plateau) = match chosen {
        Some(k) if k + 1 < levels.len() => (k, true),
        _ => (
            levels.len() - 1,
            levels.len() == 1 || levels[0].error == 0.0,
        ),
    };
    Ok(BlockAverage {
        mean,
        error: levels[k].error,
        block_size: levels[k].block_size,
        plateau,
        levels,
    })
}

/// The start-up transient of a series, found by MSER-5 ([`detect_transient`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transient {
    /// Samples to discard from the start.
    pub discarded: usize,
    /// Whether the rule's cut lies in the first half of the series (false: the series has
    /// not settled within the run; the first half is discarded).
    pub settled: bool,
}

/// The start-up transient by the MSER-5 rule (see the [module docs](self)): the samples
/// are grouped in batches of [`MSER_BATCH`] (a trailing partial batch counts for the
/// means only through the full batches), and the cut after $d$ batches minimizes
/// $\sum_{k>d}(\bar y_k - \bar y_{(d)})^2/(b-d)^2$ over $0 \le d < b - 10$.
///
/// ```
/// use mrfluid::shear::detect_transient;
/// // a step from 10 to 0 after 50 samples, then a small alternation
/// let y: Vec<f64> = (0..1000)
///     .map(|i| if i < 50 { 10.0 } else if i % 2 == 0 { 0.1 } else { -0.1 })
///     .collect();
/// let t = detect_transient(&y)?;
/// assert_eq!(t.discarded, 50);
/// assert!(t.settled);
/// # Ok::<(), mrfluid::shear::ShearError>(())
/// ```
///
/// # Errors
/// [`ShearError::TooFewSamples`] below 20 batches (100 samples);
/// [`ShearError::Parameter`] for a non-finite sample.
pub fn detect_transient(series: &[f64]) -> Result<Transient, ShearError> {
    let b = series.len() / MSER_BATCH;
    if b < 20 {
        return Err(ShearError::TooFewSamples {
            what: "the MSER-5 transient rule",
            samples: series.len(),
            needed: 20 * MSER_BATCH,
        });
    }
    if let Some(&bad) = series.iter().find(|y| !y.is_finite()) {
        return Err(ParameterError::NotFinite {
            name: "sample of the series",
            value: bad,
        }
        .into());
    }
    // suffix sums of the batch means and their squares, shifted by the overall batch mean
    // to keep the variance free of cancellation
    let batch = |k: usize| {
        series[k * MSER_BATCH..(k + 1) * MSER_BATCH]
            .iter()
            .sum::<f64>()
            / MSER_BATCH as f64
    };
    let shift = (0..b).map(batch).sum::<f64>() / b as f64;
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    let mut best = (f64::INFINITY, 0usize);
    for d in (0..b).rev() {
        let y = batch(d) - shift;
        s1 += y;
        s2 += y * y;
        let kept = (b - d) as f64;
        if b - d <= 10 {
            continue;
        }
        let sse = (s2 - s1 * s1 / kept).max(0.0);
        let mser = sse / (kept * kept);
        // ties go to the smaller cut (the loop runs downwards)
        if mser <= best.0 {
            best = (mser, d);
        }
    }
    let d = best.1;
    if d <= b / 2 {
        Ok(Transient {
            discarded: d * MSER_BATCH,
            settled: true,
        })
    } else {
        Ok(Transient {
            discarded: (b / 2) * MSER_BATCH,
            settled: false,
        })
    }
}

/// A Bingham fit $\tau = \tau_y + \eta_\mathrm{pl}\\,\dot\gamma$ ([`bingham_fit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinghamFit {
    /// Dynamic yield stress $\tau_y$ \[Pa\] (the intercept).
    pub yield_stress: f64,
    /// Its standard error \[Pa\].
    pub yield_stress_error: f64,
    /// Plastic viscosity $\eta_\mathrm{pl}$ \[Pa s\] (the slope).
    pub plastic_viscosity: f64,
    /// Its standard error \[Pa s\].
    pub plastic_viscosity_error: f64,
    /// Covariance of $\tau_y$ and $\eta_\mathrm{pl}$ \[Pa² s\].
    pub covariance: f64,
    /// $\chi^2/(n-2)$ of the fit with the given errors (weighted), or the residual variance
    /// over the fit's own estimate (1 by construction, unweighted).
    pub chi2_per_dof: f64,
    /// Whether the points were weighted by their errors.
    pub weighted: bool,
    /// Number of points.
    pub points: usize,
}

/// Least-squares Bingham fit of `stresses` \[Pa\] against `rates` \[1/s\].
///
/// With weights $w_i = 1/\sigma_i^2$ (when `errors` \[Pa\] is given) or $w_i = 1$, the
/// weighted means $\bar x$, $\bar y$ and $S_{xx} = \sum_i w_i(x_i - \bar x)^2$:
///
/// $$ \eta_\mathrm{pl} = \frac{\sum_i w_i(x_i - \bar x)\\,y_i}{S_{xx}},\qquad
///    \tau_y = \bar y - \eta_\mathrm{pl}\bar x, $$
///
/// $$ \mathrm{var}\\,\eta_\mathrm{pl} = \frac{s^2}{S_{xx}},\qquad
///    \mathrm{var}\\,\tau_y = s^2\left(\frac{1}{\sum_i w_i} + \frac{\bar x^2}{S_{xx}}\right),
///    \qquad \mathrm{cov} = -\frac{s^2\bar x}{S_{xx}}, $$
///
/// with $s^2 = 1$ when weighted (the errors are taken as absolute) and
/// $s^2 = \sum_i(y_i - \tau_y - \eta_\mathrm{pl}x_i)^2/(n-2)$ unweighted.
///
/// ```
/// use mrfluid::shear::bingham_fit;
/// let rates = [0.0, 100.0, 200.0];
/// let tau = [50.0, 60.0, 70.0]; // tau_y = 50 Pa, eta_pl = 0.1 Pa s
/// let fit = bingham_fit(&rates, &tau, None)?;
/// assert!((fit.yield_stress - 50.0).abs() < 1e-12);
/// assert!((fit.plastic_viscosity - 0.1).abs() < 1e-15);
/// # Ok::<(), mrfluid::shear::ShearError>(())
/// ```
///
/// # Errors
/// [`ShearError::BadFitData`] for fewer than 3 points, lengths that differ, non-finite
/// values, non-positive errors, or rates that are all equal.
pub fn bingham_fit(
    rates: &[f64],
    stresses: &[f64],
    errors: Option<&[f64]>,
) -> Result<BinghamFit, ShearError> {
    let n = rates.len();
    if n != stresses.len() || errors.is_some_and(|e| e.len() != n) {
        return Err(ShearError::BadFitData {
            reason: "rates, stresses and errors need one entry per point",
        });
    }
    if n < 3 {
        return Err(ShearError::BadFitData {
            reason: "fewer than 3 points: measure more shear rates",
        });
    }
    if rates.iter().chain(stresses).any(|v| !v.is_finite()) {
        return Err(ShearError::BadFitData {
            reason: "a rate or stress is not finite",
        });
    }
    if let Some(e) = errors {
        if e.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return Err(ShearError::BadFitData {
                reason: "an error is not positive and finite: fit unweighted (errors None)",
            });
        }
    }
    let w = |i: usize| errors.map_or(1.0, |e| 1.0 / (e[i] * e[i]));
    let sw: f64 = (0..n).map(w).sum();
    let xm = (0..n).map(|i| w(i) * rates[i]).sum::<f64>() / sw;
    let ym = (0..n).map(|i| w(i) * stresses[i]).sum::<f64>() / sw;
    let sxx: f64 = (0..n).map(|i| w(i) * (rates[i] - xm).powi(2)).sum();
    if !(sxx > 0.0) {
        return Err(ShearError::BadFitData {
            reason: "all shear rates are equal: the slope is undetermined",
        });
    }
    let slope = (0..n)
        .map(|i| w(i) * (rates[i] - xm) * stresses[i])
        .sum::<f64>()
        / sxx;
    let intercept = ym - slope * xm;
    let chi2: f64 = (0..n)
        .map(|i| w(i) * (stresses[i] - intercept - slope * rates[i]).powi(2))
        .sum();
    let dof = (n - 2) as f64;
    let s2 = if errors.is_some() { 1.0 } else { chi2 / dof };
    Ok(BinghamFit {
        yield_stress: intercept,
        yield_stress_error: (s2 * (1.0 / sw + xm * xm / sxx)).sqrt(),
        plastic_viscosity: slope,
        plastic_viscosity_error: (s2 / sxx).sqrt(),
        covariance: -s2 * xm / sxx,
        chi2_per_dof: if errors.is_some() { chi2 / dof } else { 1.0 },
        weighted: errors.is_some(),
        points: n,
    })
}

/// The Mason number $\mathrm{Mn} = \eta\dot\gamma/(2\mu_0\beta^2H^2)$ (module docs; $\mu_f =
/// 1$) of `viscosity` \[Pa s\], `shear_rate` \[1/s\], applied field `h` [A/m] and contrast
/// factor `beta` (dimensionless). Infinite at zero field.
///
/// ```
/// use mrfluid::shear::mason_number;
/// // eta gamma_dot = 10 Pa, 2 mu0 beta^2 H^2 = 2 (4 pi 1e-7) 0.25 1e10 = 2000 pi Pa
/// let mn = mason_number(0.1, 100.0, 1e5, 0.5);
/// assert!((mn - 1.0 / (200.0 * std::f64::consts::PI)).abs() < 1e-15);
/// ```
pub fn mason_number(viscosity: f64, shear_rate: f64, h: f64, beta: f64) -> f64 {
    viscosity * shear_rate / (2.0 * MU0 * beta * beta * h * h)
}

/// The contrast factor $\beta = M_\mathrm{iso}(H)/(3H)$ of an isolated sphere of `material`
/// in the applied field `h` [A/m] (its Eq. 10 solution); $\chi_\mathrm{part}/3$ at zero
/// field. For a linear sphere, $\chi_\mathrm{part} = 3(\mu_p - 1)/(\mu_p + 2)$ and this is
/// $(\mu_p - 1)/(\mu_p + 2)$.
///
/// ```
/// use mrfluid::{shear::sphere_contrast, FrohlichKennelly, Material};
/// let iron = Material::new(FrohlichKennelly::new(1.36e6, 1000.0)?, -1.0 / 3.0)?;
/// // a highly permeable sphere far from saturation: beta close to 1
/// assert!(sphere_contrast(&iron, 1.0) > 0.99);
/// // and a saturated one: beta = Ms / (3 H) (within 1 % at H = 100 Ms)
/// let h = 100.0 * 1.36e6;
/// assert!((sphere_contrast(&iron, h) / (1.36e6 / (3.0 * h)) - 1.0).abs() < 0.01);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
pub fn sphere_contrast(material: &Material, h: f64) -> f64 {
    if h == 0.0 {
        material.chi_part() / 3.0
    } else {
        material.magnetization(h.abs()) / (3.0 * h.abs())
    }
}

/// The sampled time series of a shear run (one entry per sample).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShearSeries {
    /// Simulation time \[s\].
    pub time: Vec<f64>,
    /// Strain $\gamma$ since the start of the run (dimensionless).
    pub strain: Vec<f64>,
    /// Shear stress $\tau$ \[Pa\] (module docs).
    pub shear_stress: Vec<f64>,
    /// Normal stress $N$ \[Pa\] (module docs).
    pub normal_stress: Vec<f64>,
    /// Largest contact overlap relative to the smaller radius (dimensionless).
    pub max_overlap: Vec<f64>,
    /// Index into this series of each stress-tensor sample
    /// ([`ShearProtocol::with_stress_tensor`]; empty otherwise).
    pub tensor_samples: Vec<usize>,
    /// First normal stress difference $N_1 = \sigma_{xx} - \sigma_{zz}$ \[Pa\] of the
    /// volume-averaged stress of all parts ([`StressReport::normal_stress_differences`](crate::stress::StressReport::normal_stress_differences)),
    /// one per stress-tensor sample.
    pub first_normal_difference: Vec<f64>,
    /// Second normal stress difference $N_2 = \sigma_{zz} - \sigma_{yy}$ \[Pa\], likewise.
    pub second_normal_difference: Vec<f64>,
}

impl ShearSeries {
    fn with_capacity(n: usize) -> Self {
        Self {
            time: Vec::with_capacity(n),
            strain: Vec::with_capacity(n),
            shear_stress: Vec::with_capacity(n),
            normal_stress: Vec::with_capacity(n),
            max_overlap: Vec::with_capacity(n),
            tensor_samples: Vec::new(),
            first_normal_difference: Vec::new(),
            second_normal_difference: Vec::new(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }
}

/// The result of steady shear ([`ShearProtocol::steady`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SteadyShear {
    /// Shear rate $\dot\gamma$ \[1/s\].
    pub shear_rate: f64,
    /// Velocity of the upper wall along $x$ [m/s].
    pub wall_velocity: f64,
    /// Solvent stress $\eta\dot\gamma$ \[Pa\] (included in the shear stress).
    pub solvent_stress: f64,
    /// Steps taken.
    pub steps: u64,
    /// Strain reached, $\dot\gamma t$ over the run.
    pub strain: f64,
    /// The time series.
    pub series: ShearSeries,
    /// The discarded start-up transient.
    pub transient: Transient,
    /// Strain at the end of the transient.
    pub transient_strain: f64,
    /// Mean shear stress \[Pa\] after the transient with its error.
    pub shear_stress: BlockAverage,
    /// Mean normal stress \[Pa\] after the transient with its error.
    pub normal_stress: BlockAverage,
    /// Mean normal stress differences $(N_1, N_2)$ \[Pa\] of the volume-averaged stress
    /// over the stress-tensor samples after the transient, with their errors
    /// ([`ShearProtocol::with_stress_tensor`]); `None` without them or with fewer than
    /// block averaging needs.
    pub normal_stress_differences: Option<(BlockAverage, BlockAverage)>,
    /// Largest relative contact overlap over all samples.
    pub max_overlap: f64,
    /// The magnetic boundary of the system.
    pub boundary: MagneticBoundary,
}

/// The result of a strain ramp ([`ShearProtocol::strain_ramp`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StrainRamp {
    /// The (small) shear rate of the ramp \[1/s\].
    pub shear_rate: f64,
    /// The time series.
    pub series: ShearSeries,
    /// The shear stress smoothed by a centred moving average over `window` samples \[Pa\].
    pub smoothed: Vec<f64>,
    /// Samples in the moving average.
    pub window: usize,
    /// Static yield stress \[Pa\]: the largest smoothed stress.
    pub static_yield_stress: f64,
    /// Strain at that peak.
    pub peak_strain: f64,
    /// Whether the stress fell after the peak by more than the noise, i.e. the peak lies
    /// before the last 10 % of the ramp and the final smoothed stress is lower by more than
    /// twice the standard deviation of the raw samples about the smoothed curve (false:
    /// the ramp ended before the material yielded; the value is then a lower bound).
    pub yielded: bool,
    /// Largest relative contact overlap over all samples.
    pub max_overlap: f64,
    /// The magnetic boundary of the system.
    pub boundary: MagneticBoundary,
}

/// One point of a flow curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowPoint {
    /// Shear rate \[1/s\].
    pub shear_rate: f64,
    /// Mason number (module docs).
    pub mason_number: f64,
    /// Mean shear stress \[Pa\].
    pub shear_stress: f64,
    /// Its statistical error \[Pa\].
    pub shear_stress_error: f64,
    /// Block size of that error \[samples\].
    pub block_size: usize,
    /// Whether the error plateau was reached.
    pub plateau: bool,
    /// Mean normal stress \[Pa\].
    pub normal_stress: f64,
    /// Its statistical error \[Pa\].
    pub normal_stress_error: f64,
    /// Mean first and second normal stress differences $N_1$, $N_2$ of the volume-averaged
    /// stress with their errors, `((N1, error), (N2, error))` \[Pa\], when sampled
    /// ([`ShearProtocol::with_stress_tensor`]).
    pub normal_stress_differences: Option<((f64, f64), (f64, f64))>,
    /// Strain of the point's run.
    pub strain: f64,
    /// Strain discarded as transient.
    pub transient_strain: f64,
    /// Whether the transient rule found a cut in the first half of the run.
    pub settled: bool,
    /// Largest relative contact overlap over the run.
    pub max_overlap: f64,
}

/// A flow curve at one field ([`ShearProtocol::flow_curve`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FlowCurve {
    /// The applied field $\mu_0H$ \[T\] (its magnitude).
    pub field: f64,
    /// The contrast factor used for the Mason numbers.
    pub beta: f64,
    /// The points, in the order run.
    pub points: Vec<FlowPoint>,
    /// The Bingham fit over all points, weighted by their errors when every error exceeds
    /// $10^{-6}$ of its stress (unweighted otherwise: a point exact up to rounding would
    /// take all the weight), `None` with fewer than 3 points or all at one rate.
    pub bingham: Option<BinghamFit>,
    /// The magnetic boundary of the system.
    pub boundary: MagneticBoundary,
}

impl FlowCurve {
    /// The flow curve of `points` measured on `sys` (its applied field and magnetic
    /// boundary) with contrast factor `beta`, with the Bingham fit of [`bingham`](Self::bingham):
    /// what [`ShearProtocol::flow_curve`] returns, for points run one by one (e.g. each
    /// at its own time step).
    pub fn fit(sys: &System, beta: f64, points: Vec<FlowPoint>) -> Self {
        let x: Vec<f64> = points.iter().map(|p| p.shear_rate).collect();
        let y: Vec<f64> = points.iter().map(|p| p.shear_stress).collect();
        let e: Vec<f64> = points.iter().map(|p| p.shear_stress_error).collect();
        // weighted only when every point has a real statistical error: a point whose
        // stress is exact up to rounding (e.g. pure solvent, every chain detached) would
        // otherwise take all the weight
        let weights = e
            .iter()
            .zip(&y)
            .all(|(s, t)| *s > 1e-6 * t.abs())
            .then_some(e.as_slice());
        let bingham = bingham_fit(&x, &y, weights).ok();
        Self {
            field: sys.applied_field().length(),
            beta,
            points,
            bingham,
            boundary: sys.magnetic_boundary(),
        }
    }
}

/// The shear driver: solvent viscosity, time step, sampling, and the resolution limit on
/// the wall's motion per step (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShearProtocol {
    viscosity: f64,
    dt: f64,
    sample_every: u64,
    max_wall_step: f64,
    window: usize,
    stress_every: u64,
}

/// The stresses of the current state (module docs): the upper wall's reading of
/// [`WallReport::total`](crate::WallReport::total), particles and solvent.
fn wall_stresses(sys: &System) -> (f64, f64) {
    // the upper wall's total traction: particles plus the solvent's Couette stress (the
    // protocol sets the drag, so its viscosity is the protocol's)
    let walls = sys.walls();
    (-walls.total.upper.x, walls.total.upper.z)
}

impl ShearProtocol {
    /// A driver with solvent viscosity `viscosity` \[Pa s\] and time step `dt` \[s\],
    /// sampling every step, the upper wall moving at most 0.05 of the smallest radius per
    /// step, a ramp smoothed over 9 samples.
    ///
    /// # Errors
    /// [`ShearError::NoViscosity`] for a viscosity that is not positive and finite;
    /// [`ShearError::InvalidTimeStep`] for such a `dt`.
    pub fn new(viscosity: f64, dt: f64) -> Result<Self, ShearError> {
        if !(viscosity > 0.0 && viscosity.is_finite()) {
            return Err(ShearError::NoViscosity { value: viscosity });
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(ShearError::InvalidTimeStep { value: dt });
        }
        Ok(Self {
            viscosity,
            dt,
            sample_every: 1,
            max_wall_step: 0.05,
            window: 9,
            stress_every: 0,
        })
    }

    /// Also samples the volume-averaged stress tensor ([`System::stress`]) every `samples`
    /// samples, for the normal stress differences $N_1$, $N_2$ of steady shear
    /// ([`SteadyShear::normal_stress_differences`], [`FlowPoint::normal_stress_differences`]).
    /// Off by default: each such sample costs a stress query (with a periodic magnetic
    /// boundary about three field evaluations with its lattice-sum virial).
    ///
    /// # Errors
    /// [`ShearError::Parameter`] for 0.
    pub fn with_stress_tensor(mut self, samples: u64) -> Result<Self, ShearError> {
        if samples == 0 {
            return Err(ParameterError::NotPositive {
                name: "stress-tensor sampling interval [samples]",
                value: 0.0,
            }
            .into());
        }
        self.stress_every = samples;
        Ok(self)
    }

    /// Samples the stresses every `steps` steps (at least 1).
    ///
    /// # Errors
    /// [`ShearError::Parameter`] for 0.
    pub fn with_sample_every(mut self, steps: u64) -> Result<Self, ShearError> {
        if steps == 0 {
            return Err(ParameterError::NotPositive {
                name: "sample_every [steps]",
                value: 0.0,
            }
            .into());
        }
        self.sample_every = steps;
        Ok(self)
    }

    /// The largest wall displacement per step, as a fraction of the smallest particle
    /// radius (default 0.05).
    ///
    /// # Errors
    /// [`ShearError::Parameter`] unless $0 <$ `fraction` $\le 1$.
    pub fn with_max_wall_step(mut self, fraction: f64) -> Result<Self, ShearError> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "max wall step [fraction of the smallest radius]",
                value: fraction,
                range: "(0, 1]",
            }
            .into());
        }
        self.max_wall_step = fraction;
        Ok(self)
    }

    /// The moving-average window of the strain ramp \[samples\] (odd, default 9).
    ///
    /// # Errors
    /// [`ShearError::Parameter`] for an even window or 0.
    pub fn with_ramp_window(mut self, samples: usize) -> Result<Self, ShearError> {
        if samples.is_multiple_of(2) {
            return Err(ParameterError::OutOfRange {
                name: "ramp window [samples]",
                value: samples as f64,
                range: "an odd number >= 1",
            }
            .into());
        }
        self.window = samples;
        Ok(self)
    }

    /// The solvent viscosity \[Pa s\].
    pub fn viscosity(&self) -> f64 {
        self.viscosity
    }

    /// The time step \[s\].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Steps between samples.
    pub fn sample_every(&self) -> u64 {
        self.sample_every
    }

    /// Steps to reach `strain` at `shear_rate` \[1/s\] (rounded up; 0 at zero rate).
    pub fn steps_for_strain(&self, shear_rate: f64, strain: f64) -> u64 {
        if shear_rate > 0.0 && strain > 0.0 {
            (strain / (shear_rate * self.dt)).ceil() as u64
        } else {
            0
        }
    }

    /// Checks `shear_rate` against the system without changing anything; returns the
    /// upper wall's velocity [m/s].
    ///
    /// # Errors
    /// [`ShearError::InvalidRate`], [`ShearError::NoWalls`], [`ShearError::RateTooHigh`].
    pub fn check(&self, sys: &System, shear_rate: f64) -> Result<f64, ShearError> {
        if !(shear_rate >= 0.0 && shear_rate.is_finite()) {
            return Err(ShearError::InvalidRate { value: shear_rate });
        }
        let b = sys.sim_box();
        if !b.has_walls() || sys.walls().particles.upper.is_empty() {
            return Err(ShearError::NoWalls);
        }
        let gap = b.gap();
        let v = shear_rate * gap;
        let r_min = sys.radii().iter().copied().fold(f64::INFINITY, f64::min);
        let limit = self.max_wall_step * r_min;
        let wall_step = v * self.dt;
        if wall_step > limit {
            return Err(ShearError::RateTooHigh {
                shear_rate,
                dt: self.dt,
                wall_step,
                limit,
                fraction: self.max_wall_step,
                dt_max: limit / v,
                rate_max: limit / (self.dt * gap),
            });
        }
        Ok(v)
    }

    /// Sets the walls and the solvent to shear at `shear_rate` \[1/s\]: lower wall at rest,
    /// upper wall at $\dot\gamma h$ along $+x$, Stokes drag of the driver's viscosity in the
    /// matching Couette flow (replacing the system's drag).
    ///
    /// # Errors
    /// As [`check`](Self::check); nothing changes on error.
    pub fn apply(&self, sys: &mut System, shear_rate: f64) -> Result<(), ShearError> {
        let v = self.check(sys, shear_rate)?;
        let b = *sys.sim_box();
        let v_hi = DVec3::new(v, 0.0, 0.0);
        let drag = Stokes::new(self.viscosity)?.with_flow(FluidVelocity::Couette {
            z_lo: b.z_lo(),
            v_lo: DVec3::ZERO,
            z_hi: b.z_hi(),
            v_hi,
        })?;
        sys.set_drag(drag)?;
        sys.set_wall_velocities(DVec3::ZERO, v_hi)?;
        Ok(())
    }

    /// Runs `steps` steps at `shear_rate` and samples into `series`, observing.
    fn run_sampled<B>(
        &self,
        sys: &mut System,
        shear_rate: f64,
        steps: u64,
        series: &mut ShearSeries,
        progress: &mut (u64, u64, &'static str),
        observer: &mut impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Option<B>, ShearError> {
        let t0 = sys.time();
        let stress_every = self.stress_every;
        let sample = |sys: &System, series: &mut ShearSeries| {
            let (tau, normal) = wall_stresses(sys);
            let t = sys.time();
            series.time.push(t);
            series.strain.push(shear_rate * (t - t0));
            series.shear_stress.push(tau);
            series.normal_stress.push(normal);
            series.max_overlap.push(sys.contacts().max_relative_overlap);
            if stress_every > 0 && (series.time.len() as u64).is_multiple_of(stress_every) {
                if let Some((n1, n2)) = sys.stress().normal_stress_differences() {
                    series.tensor_samples.push(series.time.len() - 1);
                    series.first_normal_difference.push(n1);
                    series.second_normal_difference.push(n2);
                }
            }
        };
        for k in 1..=steps {
            sys.step(self.dt)?;
            if k.is_multiple_of(self.sample_every) {
                sample(sys, series);
            }
            progress.0 += 1;
            if let ControlFlow::Break(b) =
                observer(&Progress::counted(progress.2, progress.0, progress.1))
            {
                return Ok(Some(b));
            }
        }
        Ok(None)
    }

    /// Steady Couette shear at `shear_rate` \[1/s\] for `steps` steps from the current
    /// state: the time series of the stresses, the start-up transient (MSER-5) discarded,
    /// the mean and its error by block averaging (module docs). The walls and the drag are
    /// set by [`apply`](Self::apply) first and stay so afterwards.
    ///
    /// # Errors
    /// As [`apply`](Self::apply); [`ShearError::TooFewSamples`] if `steps /
    /// sample_every` is below 100 (checked before stepping); [`ShearError::Step`] when a
    /// step fails (the system is at its state before that step).
    pub fn steady(
        &self,
        sys: &mut System,
        shear_rate: f64,
        steps: u64,
    ) -> Result<SteadyShear, ShearError> {
        self.steady_until(
            sys,
            shear_rate,
            steps,
            crate::progress::never::<std::convert::Infallible>,
        )
        .map(Outcome::into_finished)
    }

    /// As [`steady`](Self::steady) with an observer (module docs).
    ///
    /// # Errors
    /// As [`steady`](Self::steady).
    pub fn steady_until<B>(
        &self,
        sys: &mut System,
        shear_rate: f64,
        steps: u64,
        mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<SteadyShear, B>, ShearError> {
        let mut progress = (0, steps, "steady shear");
        match self.steady_inner(sys, shear_rate, steps, &mut progress, &mut observer)? {
            ControlFlow::Continue(r) => Ok(Outcome::Finished(r)),
            ControlFlow::Break(value) => Ok(Outcome::Stopped { partial: (), value }),
        }
    }

    fn steady_inner<B>(
        &self,
        sys: &mut System,
        shear_rate: f64,
        steps: u64,
        progress: &mut (u64, u64, &'static str),
        observer: &mut impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<ControlFlow<B, SteadyShear>, ShearError> {
        let samples = (steps / self.sample_every) as usize;
        if samples < 20 * MSER_BATCH {
            return Err(ShearError::TooFewSamples {
                what: "steady shear (transient rule and block averaging)",
                samples,
                needed: 20 * MSER_BATCH,
            });
        }
        self.check(sys, shear_rate)?;
        self.apply(sys, shear_rate)?;
        let mut series = ShearSeries::with_capacity(samples);
        if let Some(b) =
            self.run_sampled(sys, shear_rate, steps, &mut series, progress, observer)?
        {
            return Ok(ControlFlow::Break(b));
        }
        let transient = detect_transient(&series.shear_stress)?;
        let cut = transient.discarded;
        let shear_stress = block_average(&series.shear_stress[cut..])?;
        let normal_stress = block_average(&series.normal_stress[cut..])?;
        let max_overlap = series.max_overlap.iter().copied().fold(0.0, f64::max);
        let transient_strain = if cut > 0 { series.strain[cut - 1] } else { 0.0 };
        // the stress-tensor samples after the same transient
        let first = series.tensor_samples.partition_point(|&k| k < cut);
        let normal_stress_differences = block_average(&series.first_normal_difference[first..])
            .ok()
            .zip(block_average(&series.second_normal_difference[first..]).ok());
        Ok(ControlFlow::Continue(SteadyShear {
            shear_rate,
            wall_velocity: shear_rate * sys.sim_box().gap(),
            solvent_stress: self.viscosity * shear_rate,
            steps,
            strain: series.strain.last().copied().unwrap_or(0.0),
            transient,
            transient_strain,
            shear_stress,
            normal_stress,
            normal_stress_differences,
            max_overlap,
            boundary: sys.magnetic_boundary(),
            series,
        }))
    }

    /// A strain ramp: shear at the small rate `shear_rate` \[1/s\] from the current state
    /// up to the strain `max_strain`, and the static yield stress as the peak of the
    /// smoothed $\tau(\gamma)$ ([`StrainRamp`]). Start from a structure formed at rest
    /// (chains grown in the field) for the static yield stress of that structure; the rate
    /// should be low enough that the solvent's $\eta\dot\gamma$ and the drag are small
    /// against the peak (quasi-static).
    ///
    /// # Errors
    /// As [`apply`](Self::apply) ([`ShearError::InvalidRate`] also for zero);
    /// [`ShearError::Parameter`] for a strain that is not positive and finite;
    /// [`ShearError::TooFewSamples`] for fewer than 3 windows of samples;
    /// [`ShearError::Step`] as for [`steady`](Self::steady).
    pub fn strain_ramp(
        &self,
        sys: &mut System,
        shear_rate: f64,
        max_strain: f64,
    ) -> Result<StrainRamp, ShearError> {
        self.strain_ramp_until(
            sys,
            shear_rate,
            max_strain,
            crate::progress::never::<std::convert::Infallible>,
        )
        .map(Outcome::into_finished)
    }

    /// As [`strain_ramp`](Self::strain_ramp) with an observer (module docs).
    ///
    /// # Errors
    /// As [`strain_ramp`](Self::strain_ramp).
    pub fn strain_ramp_until<B>(
        &self,
        sys: &mut System,
        shear_rate: f64,
        max_strain: f64,
        mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<StrainRamp, B>, ShearError> {
        if !(shear_rate > 0.0) {
            return Err(ShearError::InvalidRate { value: shear_rate });
        }
        if !(max_strain > 0.0 && max_strain.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "ramp strain",
                value: max_strain,
            }
            .into());
        }
        let steps = self.steps_for_strain(shear_rate, max_strain);
        let samples = (steps / self.sample_every) as usize;
        if samples < 3 * self.window {
            return Err(ShearError::TooFewSamples {
                what: "a strain ramp (three smoothing windows)",
                samples,
                needed: 3 * self.window,
            });
        }
        self.check(sys, shear_rate)?;
        self.apply(sys, shear_rate)?;
        let mut series = ShearSeries::with_capacity(samples);
        let mut progress = (0, steps, "strain ramp");
        if let Some(value) = self.run_sampled(
            sys,
            shear_rate,
            steps,
            &mut series,
            &mut progress,
            &mut observer,
        )? {
            return Ok(Outcome::Stopped { partial: (), value });
        }
        let smoothed = moving_average(&series.shear_stress, self.window);
        let (peak, tau_s) =
            smoothed
                .iter()
                .copied()
                .enumerate()
                .fold((0, f64::NEG_INFINITY), |best, (i, y)| {
                    if y > best.1 {
                        (i, y)
                    } else {
                        best
                    }
                });
        let n = smoothed.len();
        let noise = (series
            .shear_stress
            .iter()
            .zip(&smoothed)
            .map(|(y, s)| (y - s).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        let yielded = peak * 10 < n * 9 && smoothed[n - 1] < tau_s - 2.0 * noise;
        let max_overlap = series.max_overlap.iter().copied().fold(0.0, f64::max);
        Ok(Outcome::Finished(StrainRamp {
            shear_rate,
            peak_strain: series.strain[peak],
            static_yield_stress: tau_s,
            smoothed,
            window: self.window,
            yielded,
            max_overlap,
            boundary: sys.magnetic_boundary(),
            series,
        }))
    }

    /// A flow curve at the system's current field: steady shear at each of `rates` \[1/s\]
    /// in the given order, each to the strain `strain_per_point` (at least 100 samples: a
    /// point at zero rate runs `100 * sample_every` steps), each point continuing from the
    /// state the previous one left (as a rheometer's rate sweep), the Mason numbers with
    /// contrast factor `beta` and the applied field's magnitude, and a Bingham fit.
    ///
    /// # Errors
    /// As [`steady`](Self::steady) for each point; every rate is checked before the
    /// first step.
    pub fn flow_curve(
        &self,
        sys: &mut System,
        beta: f64,
        rates: &[f64],
        strain_per_point: f64,
    ) -> Result<FlowCurve, ShearError> {
        self.flow_curve_until(
            sys,
            beta,
            rates,
            strain_per_point,
            crate::progress::never::<std::convert::Infallible>,
        )
        .map(Outcome::into_finished)
    }

    /// As [`flow_curve`](Self::flow_curve) with an observer; a stop hands back the points
    /// finished.
    ///
    /// # Errors
    /// As [`flow_curve`](Self::flow_curve).
    pub fn flow_curve_until<B>(
        &self,
        sys: &mut System,
        beta: f64,
        rates: &[f64],
        strain_per_point: f64,
        mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<FlowCurve, B, Vec<FlowPoint>>, ShearError> {
        let total = self.curve_steps(rates, strain_per_point);
        let mut progress = (0, total, "flow curve");
        match self.curve_inner(
            sys,
            beta,
            rates,
            strain_per_point,
            &mut progress,
            &mut observer,
        )? {
            ControlFlow::Continue(c) => Ok(Outcome::Finished(c)),
            ControlFlow::Break((partial, value)) => Ok(Outcome::Stopped { partial, value }),
        }
    }

    /// Steps of one flow-curve point at `rate` to `strain` (at least 100 samples).
    pub fn point_steps(&self, rate: f64, strain: f64) -> u64 {
        self.steps_for_strain(rate, strain)
            .max(20 * MSER_BATCH as u64 * self.sample_every)
    }

    fn curve_steps(&self, rates: &[f64], strain: f64) -> u64 {
        rates.iter().map(|r| self.point_steps(*r, strain)).sum()
    }

    fn curve_inner<B>(
        &self,
        sys: &mut System,
        beta: f64,
        rates: &[f64],
        strain_per_point: f64,
        progress: &mut (u64, u64, &'static str),
        observer: &mut impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<ControlFlow<(Vec<FlowPoint>, B), FlowCurve>, ShearError> {
        if !(beta > 0.0 && beta.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "contrast factor beta",
                value: beta,
            }
            .into());
        }
        if !(strain_per_point >= 0.0 && strain_per_point.is_finite()) {
            return Err(ParameterError::Negative {
                name: "strain per flow-curve point",
                value: strain_per_point,
            }
            .into());
        }
        for &r in rates {
            self.check(sys, r)?;
        }
        let field = sys.applied_field().length();
        let h = field / MU0;
        let mut points = Vec::with_capacity(rates.len());
        for &rate in rates {
            let steps = self.point_steps(rate, strain_per_point);
            let run = match self.steady_inner(sys, rate, steps, progress, observer)? {
                ControlFlow::Continue(r) => r,
                ControlFlow::Break(b) => return Ok(ControlFlow::Break((points, b))),
            };
            points.push(FlowPoint {
                shear_rate: rate,
                mason_number: mason_number(self.viscosity, rate, h, beta),
                shear_stress: run.shear_stress.mean,
                shear_stress_error: run.shear_stress.error,
                block_size: run.shear_stress.block_size,
                plateau: run.shear_stress.plateau,
                normal_stress: run.normal_stress.mean,
                normal_stress_error: run.normal_stress.error,
                normal_stress_differences: run
                    .normal_stress_differences
                    .as_ref()
                    .map(|(a, b)| ((a.mean, a.error), (b.mean, b.error))),
                strain: run.strain,
                transient_strain: run.transient_strain,
                settled: run.transient.settled,
                max_overlap: run.max_overlap,
            });
        }
        Ok(ControlFlow::Continue(FlowCurve::fit(sys, beta, points)))
    }

    /// Flow curves at several applied fields `fields` ($\mu_0H$ \[T\], along the current
    /// field's direction, or $z$ when it is zero), each after `rest_steps` steps at rest in
    /// the new field (the structure forms), each point to the strain `strain_per_point`,
    /// the contrast factor from `material` at each field ([`sphere_contrast`]).
    ///
    /// # Errors
    /// As [`flow_curve`](Self::flow_curve); [`ShearError::Parameter`] for a non-finite
    /// field.
    pub fn field_sweep(
        &self,
        sys: &mut System,
        material: &Material,
        fields: &[f64],
        rates: &[f64],
        rest_steps: u64,
        strain_per_point: f64,
    ) -> Result<Vec<FlowCurve>, ShearError> {
        self.field_sweep_until(
            sys,
            material,
            fields,
            rates,
            rest_steps,
            strain_per_point,
            crate::progress::never::<std::convert::Infallible>,
        )
        .map(Outcome::into_finished)
    }

    /// As [`field_sweep`](Self::field_sweep) with an observer; a stop hands back the
    /// finished curves.
    ///
    /// # Errors
    /// As [`field_sweep`](Self::field_sweep).
    #[allow(clippy::too_many_arguments)]
    pub fn field_sweep_until<B>(
        &self,
        sys: &mut System,
        material: &Material,
        fields: &[f64],
        rates: &[f64],
        rest_steps: u64,
        strain_per_point: f64,
        mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<Vec<FlowCurve>, B, Vec<FlowCurve>>, ShearError> {
        if let Some(&b) = fields.iter().find(|b| !b.is_finite()) {
            return Err(ParameterError::NotFinite {
                name: "applied field mu0 H [T]",
                value: b,
            }
            .into());
        }
        for &r in rates {
            self.check(sys, r)?;
        }
        let dir = sys.applied_field().try_normalize().unwrap_or(DVec3::Z);
        let total = (rest_steps + self.curve_steps(rates, strain_per_point)) * fields.len() as u64;
        let mut progress = (0, total, "field sweep");
        let mut curves = Vec::with_capacity(fields.len());
        for &b in fields {
            sys.set_applied_field(dir * b)?;
            self.apply(sys, 0.0)?;
            let mut rest = ShearSeries::with_capacity((rest_steps / self.sample_every) as usize);
            if let Some(value) = self.run_sampled(
                sys,
                0.0,
                rest_steps,
                &mut rest,
                &mut progress,
                &mut observer,
            )? {
                return Ok(Outcome::Stopped {
                    partial: curves,
                    value,
                });
            }
            let beta = sphere_contrast(material, b / MU0);
            match self.curve_inner(
                sys,
                beta,
                rates,
                strain_per_point,
                &mut progress,
                &mut observer,
            )? {
                ControlFlow::Continue(c) => curves.push(c),
                ControlFlow::Break((_, value)) => {
                    return Ok(Outcome::Stopped {
                        partial: curves,
                        value,
                    })
                }
            }
        }
        Ok(Outcome::Finished(curves))
    }
}

/// Centred moving average over `window` (odd) samples, shrinking symmetrically at the ends.
fn moving_average(y: &[f64], window: usize) -> Vec<f64> {
    let half = window / 2;
    let n = y.len();
    (0..n)
        .map(|i| {
            let w = half.min(i).min(n - 1 - i);
            let s = &y[i - w..=i + w];
            s.iter().sum::<f64>() / s.len() as f64
        })
        .collect()
}
