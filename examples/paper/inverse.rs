//! Stage `inverse`: the paper's inverse problem (Secs. 5-6): find the material
//! susceptibility $\chi_\mathrm{mat}$ that reproduces a measured low-field susceptibility of
//! the fluid, with [`mrfluid::inverse::fit_chi_mat`] over several random samples (seeds),
//! whose spread is the uncertainty.
//!
//! # The published value
//! Carlson (2005) fits the B-H curves of Lord's carbonyl-iron MR fluids by
//! $B = 1.91\,\phi^{1.133}\,[1 - e^{-10.97\,\mu_0 H}] + \mu_0 H$ (B in T, $\mu_0 H$ in T)
//! \[J. D. Carlson, "MR fluids and devices in the real world", Int. J. Mod. Phys. B 19,
//! 1463-1470 (2005)\]. Its slope at $H = 0$ is the initial relative permeability
//! $1 + 20.95\,\phi^{1.133}$, i.e. an intrinsic (closed-circuit, internal-field)
//! $\chi_\mathrm{eff} = 20.95\,\phi^{1.133}$: 5.76 at $\phi = 0.32$ ([`PHI`]).
//! The simulated $\chi_\mathrm{MRF}$ of a cube sample is converted to the same intrinsic
//! quantity with the demagnetizing factor 1/3 ([`super::suspension::intrinsic`]).
//!
//! The point-dipole model cannot reach it: with $\alpha = -1/3$ each sphere's
//! susceptibility is at most 3 ($\beta \to 1$ as $\chi_\mathrm{mat} \to \infty$), and
//! $\chi_\mathrm{eff}$ saturates near the Maxwell-Garnett limit $3\phi/(1-\phi) = 1.41$. The
//! stage computes the model's maximum ($\chi_\mathrm{mat} = 10^5$) and reports that the
//! published target is not bracketed.
//!
//! # The demonstration
//! To show the fit working, the "measurement" is a simulation: $\chi_\mathrm{MRF}$ of an
//! independent sample (seed [`MEASURED_SEED`]) at the known $\chi_\mathrm{mat} = $ [`CHI_TRUE`].
//! The fit over the seeds `1..=k` must recover [`CHI_TRUE`] within its uncertainty (the
//! per-seed spread: the measured sample is one more draw of the same ensemble).
//!
//! Files: `inverse_fit.csv`, `inverse_fit.svg`.

use std::error::Error;
use std::time::Instant;

use mrfluid::inverse::{fit_chi_mat, InverseError, InverseFit};

use super::disc::log_space;
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::structure::Sample;
use super::suspension::{
    chi_mat_max, chi_mrf, coupling_text, demag, intrinsic, material, sample, seed_count,
};
use super::{Config, Output, Structure};
use mrfluid::io::CsvWriter;

/// Volume fraction of the inverse problem (Lord MRF-132DG is about 32 vol% iron).
pub const PHI: f64 = 0.32;
/// The $\chi_\mathrm{mat}$ the demonstration's "measurement" is simulated with.
pub const CHI_TRUE: f64 = 5.7;
/// Seed of the "measured" sample (not among the fit seeds).
pub const MEASURED_SEED: u64 = 1000;
/// Bracket of the fit in $\chi_\mathrm{mat}$.
pub const BRACKET: (f64, f64) = (0.5, 1.0e5);
/// The bracket the stage fits in: [`BRACKET`], its upper end lowered to
/// [`super::suspension::NEAR_CHI_MAX`] when the near-contact correction is on (above it the
/// corrected coupling of touching aggregates is unstable), which is then also the
/// $\chi_\mathrm{mat}$ of the reported "ceiling".
pub fn bracket() -> (f64, f64) {
    (BRACKET.0, BRACKET.1.min(chi_mat_max()))
}

/// A $\chi_\mathrm{mat}$ for a report line: `1e5`, or `20` below a thousand.
pub fn chi_text(chi: f64) -> String {
    if chi >= 1e3 {
        format!("{chi:.0e}")
    } else {
        format!("{chi}")
    }
}

/// Relative tolerance of the fit in $\chi_\mathrm{mat}$.
pub const REL_TOL: f64 = 1e-4;

/// Carlson (2005): intrinsic initial susceptibility $20.95\,\phi^{1.133}$.
pub fn carlson_chi(phi: f64) -> f64 {
    1.91 * 10.97 * phi.powf(1.133)
}

/// Carlson (2005): $\mu_0 M = B - \mu_0 H = 1.91\,\phi^{1.133}[1 - e^{-10.97\,\mu_0 H}]$
/// \[T\] at the internal field `mu0_h` \[T\].
pub fn carlson_mu0_m(phi: f64, mu0_h: f64) -> f64 {
    1.91 * phi.powf(1.133) * (1.0 - (-10.97 * mu0_h).exp())
}

/// The result of the demonstration.
#[derive(Debug, Clone)]
pub struct Demo {
    /// The simulated "measurement" $\chi_\mathrm{MRF}$ (apparent, Eq. 29).
    pub target: f64,
    /// The fit.
    pub fit: InverseFit,
    /// $\chi_\mathrm{MRF}$ of each fit seed at [`CHI_TRUE`].
    pub chi_at_true: Vec<f64>,
}

/// The samples of the fit: `seeds` cube samples of `n` spheres at `phi`.
///
/// # Errors
/// A sample could not be made.
pub fn samples(
    structure: Structure,
    n: usize,
    phi: f64,
    seeds: &[u64],
) -> Result<Vec<Sample>, Box<dyn Error>> {
    Ok(seeds
        .iter()
        .map(|&s| sample(structure, n, phi, s))
        .collect::<Result<_, _>>()?)
}

/// Fits $\chi_\mathrm{mat}$ to the apparent `target` $\chi_\mathrm{MRF}$ over `samples`
/// (seed `k` of the fit is `samples[k]`).
///
/// # Errors
/// [`InverseError`] (not bracketed, or a simulation failed).
pub fn fit(target: f64, samples: &[Sample]) -> Result<InverseFit, InverseError<Box<dyn Error>>> {
    let seeds: Vec<u64> = (0..samples.len() as u64).collect();
    fit_chi_mat(target, &seeds, bracket(), REL_TOL, |chi, seed| {
        chi_mrf(&samples[seed as usize], material(chi)?)
    })
}

/// Simulates the "measurement" at `chi_true` on `measured` and fits it back over `samples`.
///
/// # Errors
/// As [`fit`].
pub fn demo(chi_true: f64, measured: &Sample, samples: &[Sample]) -> Result<Demo, Box<dyn Error>> {
    let target = chi_mrf(measured, material(chi_true)?)?;
    let chi_at_true = samples
        .iter()
        .map(|s| chi_mrf(s, material(chi_true)?))
        .collect::<Result<Vec<_>, _>>()?;
    let fit = fit(target, samples).map_err(|e| e.to_string())?;
    Ok(Demo {
        target,
        fit,
        chi_at_true,
    })
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let n = cfg.pick(800, 2_000, 20_000);
    let seeds: Vec<u64> = (1..=seed_count(cfg)).collect();
    let t = Instant::now();
    let samples = samples(cfg.structure, n, PHI, &seeds)?;
    let measured = sample(cfg.structure, n, PHI, MEASURED_SEED)?;

    // The published value and the model's ceiling.
    let upper = bracket().1;
    let published = carlson_chi(PHI);
    let ceiling: Vec<f64> = samples
        .iter()
        .map(|s| chi_mrf(s, material(upper)?).map(|c| intrinsic(c, demag())))
        .collect::<Result<_, _>>()?;
    let ceiling_max = ceiling.iter().copied().fold(0.0, f64::max);
    // The fit works in the apparent chi_MRF of the cube sample.
    let published_apparent = published / (1.0 + demag() * published);
    let published_fit = fit(published_apparent, &samples);
    let unreachable = match &published_fit {
        Err(InverseError::NotBracketed { .. }) => true,
        Err(e) => return Err(e.to_string().into()),
        Ok(_) => false,
    };
    println!(
        "      published chi_eff = {published:.3} at phi = {PHI} (Carlson 2005); model maximum \
         chi_eff = {ceiling_max:.3} at chi_mat = {} ({}): {}",
        chi_text(upper),
        coupling_text(),
        if unreachable {
            "NOT reachable by the point-dipole model"
        } else {
            "reachable"
        }
    );

    let d = demo(CHI_TRUE, &measured, &samples)?;
    println!(
        "      demonstration: chi_MRF = {:.5} simulated at chi_mat = {CHI_TRUE} (seed {MEASURED_SEED}); \
         fit over {} seeds: chi_mat = {:.3} +- {:.3} (std), {} evaluations, {:.1} s",
        d.target,
        seeds.len(),
        d.fit.mean,
        d.fit.std_dev,
        d.fit.evaluations,
        t.elapsed().as_secs_f64()
    );

    let mut csv = CsvWriter::create(
        out.path("inverse_fit.csv"),
        &[
            "seed",
            "chi_MRF at chi_mat = 5.7",
            "fitted chi_mat",
            &format!("chi_eff at chi_mat = {} (model ceiling)", chi_text(upper)),
        ],
    )?;
    for (k, s) in seeds.iter().enumerate() {
        csv.write_row(&[*s as f64, d.chi_at_true[k], d.fit.per_seed[k], ceiling[k]])?;
    }
    csv.flush()?;

    // chi_eff(chi_mat) of the first fit sample, the targets and the fitted value.
    let grid = log_space(1.0, upper, cfg.pick(7, 11, 16));
    let curve: Vec<(f64, f64)> = grid
        .iter()
        .map(|&c| chi_mrf(&samples[0], material(c)?).map(|v| (c, intrinsic(v, demag()))))
        .collect::<Result<_, _>>()?;
    let target_eff = intrinsic(d.target, demag());
    let hline = |y: f64| vec![(1.0, y), (upper, y)];
    Plot::new(
        format!(
            "Inverse problem at φ = {PHI}: χ_eff(χ_mat), N = {n}, {}",
            cfg.structure
        ),
        Axis::log("χ_mat"),
        Axis::linear("intrinsic χ_eff = χ_MRF/(1 − χ_MRF/3)").range(0.0, 1.1 * published),
    )
    .legend(Legend::UpperLeft)
    .size(900, 620)
    .series(
        Series::line(format!("simulated, seed {}", seeds[0]), curve)
            .marker(Marker::Circle)
            .color(0),
    )
    .series(
        Series::line(
            format!("Carlson (2005): 20.95 φ^{{1.133}} = {published:.2} (unreachable)"),
            hline(published),
        )
        .color(1)
        .style(LineStyle::Dashed),
    )
    .series(
        Series::line(
            format!("demo target: χ_mat = {CHI_TRUE}, seed {MEASURED_SEED}"),
            hline(target_eff),
        )
        .color(2)
        .style(LineStyle::Dotted),
    )
    .series(
        Series::scatter(
            format!("fit: χ_mat = {:.2} ± {:.2}", d.fit.mean, d.fit.std_dev),
            vec![(d.fit.mean, target_eff)],
        )
        .marker(Marker::Square)
        .color(3),
    )
    .save_svg(&out.path("inverse_fit.svg"))?;

    out.row(
        format!(
            "published chi_eff at phi = {PHI} vs model maximum (chi_mat = {}; {})",
            chi_text(upper),
            coupling_text()
        ),
        format!(
            "{published:.3} vs {ceiling_max:.3}: {}",
            if unreachable {
                "not reachable"
            } else {
                "reachable"
            }
        ),
        "Carlson (2005) 20.95 phi^1.133; paper: experiments show much higher chi",
    );
    out.row(
        format!("fit of chi_MRF simulated at chi_mat = {CHI_TRUE}"),
        format!(
            "{:.3} +- {:.3} (std over {} seeds; sem {:.3})",
            d.fit.mean,
            d.fit.std_dev,
            seeds.len(),
            d.fit.std_error
        ),
        format!("chi_mat = {CHI_TRUE}"),
    );
    Ok(())
}
