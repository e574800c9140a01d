//! The disc-shaped sample of Sec. 4 (Table 1, Figs. 2-3): an MRF between two discs at
//! $z = \pm 37.5$ um, solved at the applied fields $\mu_0 H = 0.14, 0.42, 1.4$ T along z.
//! Computed once per run and shared by the three stages.
//!
//! The paper's sample holds about $10^5$ particles (Table 1: $m \approx 6.9\cdot 10^{-8}$ A m^2
//! near saturation is $N V_\mathrm{part} M_S$ with $N \approx 9.7\cdot 10^4$), too many for the
//! direct $O(N^2)$ field sum in the quick and default modes. The thickness stays the paper's
//! 75 um; the disc radius and the volume fraction are chosen per mode
//! ([`DiscParams::for_config`]) so that $N$ is about $10^3$ (quick), $3\cdot 10^3$ (default)
//! or $10^5$ (full).

use std::error::Error;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use mrfluid::glam::DVec3;
use mrfluid::{FarFieldFit, MagneticBoundary, SolveReport, System};

use super::structure::{random_disc, relaxed_sample, Sample, RELAX_FIELD};
use super::suspension::{iron, RADIUS};
use super::{Config, Structure};

/// Half the distance between the two discs \[m\] (Sec. 4: discs at $z = \pm 37.5$ um).
pub const HALF_THICKNESS: f64 = 37.5e-6;
/// Applied fields $\mu_0 H$ \[T\] of Table 1.
pub const FIELDS: [f64; 3] = [0.14, 0.42, 1.4];
/// Table 1, $m = 2\pi c/\mu_0$ (Eq. 21) [A m^2].
pub const PAPER_M_FIT: [f64; 3] = [2.40e-8, 5.94e-8, 6.92e-8];
/// Table 1, $m = \sum_i m_i$ (Eq. 24) [A m^2].
pub const PAPER_M_SUM: [f64; 3] = [2.38e-8, 5.90e-8, 6.86e-8];
/// Far-field fit distances: from this many sample sizes...
pub const FIT_NEAR: f64 = 20.0;
/// ...to this many sample sizes ($L = \max(R, T/2)$), log-spaced.
pub const FIT_FAR: f64 = 200.0;
/// Number of fit distances.
pub const FIT_POINTS: usize = 12;

/// Size of the disc sample.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscParams {
    /// Disc radius \[m\].
    pub disc_radius: f64,
    /// Volume fraction.
    pub phi: f64,
    /// Starting structure.
    pub structure: Structure,
    /// Sample seed.
    pub seed: u64,
}

impl DiscParams {
    /// Quick: $R = 7$ um, $\phi = 0.05$ ($N \approx 1.1\cdot 10^3$); default: $R = 12$ um,
    /// $\phi = 0.05$ ($N \approx 3.2\cdot 10^3$); full: $R = 50$ um, $\phi = 0.1$
    /// ($N \approx 1.1\cdot 10^5$, the paper's size; hours with the direct sum).
    pub fn for_config(cfg: &Config) -> Self {
        Self {
            disc_radius: cfg.pick(7e-6, 12e-6, 50e-6),
            phi: cfg.pick(0.05, 0.05, 0.10),
            structure: cfg.structure,
            seed: 0,
        }
    }

    /// The sample's size $L = \max(R, T/2)$ \[m\] that sets the fit distances.
    pub fn extent(&self) -> f64 {
        self.disc_radius.max(HALF_THICKNESS)
    }
}

/// The sample solved at one applied field.
#[derive(Debug)]
pub struct DiscField {
    /// Applied field $\mu_0 H$ \[T\] along z.
    pub b: f64,
    /// The solved system (moments consistent with `b`).
    pub system: System,
    /// $\sum_i\mathbf m_i$ [A m^2] (Eq. 24).
    pub m_sum: DVec3,
    /// The far-field fit along +z (Eqs. 19-21).
    pub fit: FarFieldFit,
    /// The moment solve's report.
    pub report: SolveReport,
}

/// The disc sample and its solutions at [`FIELDS`].
#[derive(Debug)]
pub struct DiscRun {
    /// What was asked for.
    pub params: DiscParams,
    /// The sample.
    pub sample: Sample,
    /// One entry per field of [`FIELDS`].
    pub fields: Vec<DiscField>,
    /// Distances of the far-field fit \[m\].
    pub fit_distances: Vec<f64>,
    /// Wall time \[s\].
    pub seconds: f64,
}

/// `count` log-spaced distances from `near` to `far` \[m\].
pub fn log_space(near: f64, far: f64, count: usize) -> Vec<f64> {
    let n = count.max(2);
    (0..n)
        .map(|k| near * (far / near).powf(k as f64 / (n - 1) as f64))
        .collect()
}

/// Builds the sample and solves it at every field of `fields` \[T\], fitting the far field
/// at `FIT_POINTS` distances from `FIT_NEAR` to `FIT_FAR` sample sizes along +z.
///
/// # Errors
/// The sample, a build or a solve failed.
pub fn compute(params: &DiscParams, fields: &[f64]) -> Result<DiscRun, Box<dyn Error>> {
    let t = Instant::now();
    let random = random_disc(
        params.disc_radius,
        2.0 * HALF_THICKNESS,
        params.phi,
        RADIUS,
        params.seed,
    )?;
    let sample = match params.structure {
        Structure::Random => random,
        Structure::Relaxed { steps } => {
            let scheme = super::suspension::contacts();
            relaxed_sample(&random, RELAX_FIELD, steps, MagneticBoundary::Open, scheme)?
        }
    };
    let l = params.extent();
    let fit_distances = log_space(FIT_NEAR * l, FIT_FAR * l, FIT_POINTS);
    let iron = iron()?;
    let mut out = Vec::with_capacity(fields.len());
    for &b in fields {
        let mut system = System::builder()
            .magnetic_particles(&sample.positions, sample.radius, iron.clone())
            .applied_field(DVec3::new(0.0, 0.0, b))
            .fluid_volume(sample.volume)
            .allow_overlap(0.25) // relaxed samples keep Hertz overlaps of ~0.1 R
            .build()?;
        let report = system.solve_moments()?;
        let m_sum = system.total_moment();
        let fit = system.far_field_fit(DVec3::ZERO, DVec3::Z, &fit_distances)?;
        out.push(DiscField {
            b,
            system,
            m_sum,
            fit,
            report,
        });
    }
    Ok(DiscRun {
        params: params.clone(),
        sample,
        fields: out,
        fit_distances,
        seconds: t.elapsed().as_secs_f64(),
    })
}

type DiscCache = Mutex<Vec<Arc<DiscRun>>>;
static CACHE: DiscCache = Mutex::new(Vec::new());

/// The disc run for `cfg`, computed on first use; prints what was chosen.
///
/// # Errors
/// As [`compute`].
pub fn disc(cfg: &Config) -> Result<Arc<DiscRun>, Box<dyn Error>> {
    let params = DiscParams::for_config(cfg);
    if let Some(r) = CACHE
        .lock()
        .map_err(|_| "disc cache poisoned")?
        .iter()
        .find(|r| r.params == params)
    {
        return Ok(Arc::clone(r));
    }
    let run = Arc::new(compute(&params, &FIELDS)?);
    println!(
        "      disc sample: radius {:.1} um, thickness {:.0} um, phi = {:.4}, N = {} ({} structure, \
         aligned-contact fraction {:.3}), solved at 0.14 / 0.42 / 1.4 T in {:.1} s",
        params.disc_radius * 1e6,
        2.0 * HALF_THICKNESS * 1e6,
        run.sample.phi(),
        run.sample.len(),
        params.structure,
        run.sample.aligned_fraction(),
        run.seconds
    );
    CACHE
        .lock()
        .map_err(|_| "disc cache poisoned")?
        .push(Arc::clone(&run));
    Ok(run)
}
