//! Stage `fig7`: the paper's Fig. 7, the low-field susceptibility $\chi_\mathrm{MRF}$
//! (Eq. 29) against the volume fraction, with a linear fit and effective-medium theories.
//!
//! For each $\phi$ of [`super::suspension::PHIS`], $\chi_\mathrm{MRF}$ of several independent
//! samples (seeds) of the run's structure from the zero-field tangent problem
//! ([`mrfluid::System::low_field_susceptibility`]); mean and standard deviation. Then:
//! - a least-squares line $\chi_\mathrm{MRF} = a\phi + b$ through the means, with $R^2$;
//! - the shape-corrected intrinsic $\chi_\mathrm{eff} = \chi_\mathrm{MRF}/(1 - \chi_\mathrm{MRF}/3)$
//!   (cube sample, see [`super::suspension`]) against Maxwell-Garnett
//!   $3\phi\beta/(1-\phi\beta)$ and Bruggeman (REFERENCE.md section 3), $\beta = 0.655$;
//! - $3\phi\beta$, which is Maxwell-Garnett seen through a sphere's demagnetizing field, the
//!   prediction for $\chi_\mathrm{MRF}$ itself.
//!
//! Files: `fig7_chi_vs_phi.csv`, `fig7_chi_vs_phi.svg`.

use std::error::Error;
use std::time::Instant;

use super::fig1::CHI_MAT;
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::suspension::{
    beta, bruggeman, chi_mrf, demag, intrinsic, iron, line_fit, maxwell_garnett, mean_std, sample,
    seed_count, LineFit, PHIS,
};
use super::{Config, Output, Structure};
use mrfluid::io::CsvWriter;

/// REFERENCE.md section 3 at $\beta = 0.655172$: ($\phi$, Maxwell-Garnett, Bruggeman).
pub const REFERENCE_MIXING: [(f64, f64, f64); 5] = [
    (0.05, 0.1016, 0.1061),
    (0.10, 0.2103, 0.2296),
    (0.20, 0.4524, 0.5381),
    (0.30, 0.7339, 0.9410),
    (0.40, 1.0654, 1.4419),
];

/// Largest deviation of [`maxwell_garnett`] and [`bruggeman`] from [`REFERENCE_MIXING`].
pub fn mixing_deviation() -> (f64, f64) {
    let b = beta(CHI_MAT);
    REFERENCE_MIXING
        .iter()
        .fold((0.0f64, 0.0f64), |(m, g), &(phi, mg, br)| {
            (
                m.max((maxwell_garnett(phi, b) - mg).abs()),
                g.max((bruggeman(phi, CHI_MAT) - br).abs()),
            )
        })
}

/// $\chi_\mathrm{MRF}$ at one volume fraction over seeds.
#[derive(Debug, Clone)]
pub struct ChiPoint {
    /// Volume fraction.
    pub phi: f64,
    /// One value per seed.
    pub chi: Vec<f64>,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation.
    pub std: f64,
}

/// $\chi_\mathrm{MRF}$ of `seeds` samples of `n` spheres at each of `phis`.
///
/// # Errors
/// A sample or a solve failed.
pub fn chi_vs_phi(
    structure: Structure,
    n: usize,
    phis: &[f64],
    seeds: &[u64],
) -> Result<Vec<ChiPoint>, Box<dyn Error>> {
    let iron = iron()?;
    let mut out = Vec::with_capacity(phis.len());
    for &phi in phis {
        let mut chi = Vec::with_capacity(seeds.len());
        for &seed in seeds {
            chi.push(chi_mrf(&sample(structure, n, phi, seed)?, iron.clone())?);
        }
        let (mean, std) = mean_std(&chi);
        out.push(ChiPoint {
            phi,
            chi,
            mean,
            std,
        });
    }
    Ok(out)
}

/// The linear fit through the means.
pub fn fit(points: &[ChiPoint]) -> LineFit {
    let x: Vec<f64> = points.iter().map(|p| p.phi).collect();
    let y: Vec<f64> = points.iter().map(|p| p.mean).collect();
    line_fit(&x, &y)
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let n = cfg.pick(800, 2_000, 20_000);
    let seeds: Vec<u64> = (0..seed_count(cfg)).collect();
    let t = Instant::now();
    let points = chi_vs_phi(cfg.structure, n, &PHIS, &seeds)?;
    println!(
        "      chi_MRF: {} volume fractions x {} seeds, N = {n}, {:.1} s",
        PHIS.len(),
        seeds.len(),
        t.elapsed().as_secs_f64()
    );
    let lf = fit(&points);
    let b = beta(CHI_MAT);

    // the conversion uses the boundary's demagnetizing factor (1/3 open cube, 1 slab, 0 poles)
    let eff_label = format!("chi_eff = chi_MRF/(1 - N chi_MRF), N = {}", demag());
    let mut csv = CsvWriter::create(
        out.path("fig7_chi_vs_phi.csv"),
        &[
            "phi",
            "chi_MRF mean (Eq. 29)",
            "chi_MRF std over seeds",
            eff_label.as_str(),
            "Maxwell-Garnett chi_eff",
            "Bruggeman chi_eff",
            "3 phi beta",
            "linear fit",
        ],
    )?;
    for p in &points {
        csv.write_row(&[
            p.phi,
            p.mean,
            p.std,
            intrinsic(p.mean, demag()),
            maxwell_garnett(p.phi, b),
            bruggeman(p.phi, CHI_MAT),
            3.0 * p.phi * b,
            lf.slope * p.phi + lf.intercept,
        ])?;
    }
    csv.flush()?;

    let grid: Vec<f64> = (0..=80).map(|i| 0.4 * i as f64 / 80.0).collect();
    let curve = |f: &dyn Fn(f64) -> f64| grid.iter().map(|&p| (p, f(p))).collect::<Vec<_>>();
    let plot = Plot::new(
        format!(
            "Fig. 7: low-field susceptibility vs φ (χ_mat = 5.7, N = {n}, {} seeds, {})",
            seeds.len(),
            cfg.structure
        ),
        Axis::linear("volume fraction φ").range(0.0, 0.4),
        Axis::linear("susceptibility χ"),
    )
    .legend(Legend::UpperLeft)
    .size(900, 640)
    .series(
        Series::scatter(
            "χ_MRF simulated (Eq. 29), mean ± std over seeds",
            points.iter().map(|p| (p.phi, p.mean)).collect(),
        )
        .y_errors(points.iter().map(|p| p.std).collect())
        .color(0),
    )
    .series(
        Series::line(
            format!(
                "linear fit {:.4} φ {} {:.4} (R² = {:.5})",
                lf.slope,
                if lf.intercept < 0.0 { '−' } else { '+' },
                lf.intercept.abs(),
                lf.r2
            ),
            curve(&|p| lf.slope * p + lf.intercept),
        )
        .color(0)
        .width(1),
    )
    .series(
        Series::line("3φβ (Maxwell-Garnett in a sphere)", curve(&|p| 3.0 * p * b))
            .color(7)
            .style(LineStyle::Dotted),
    )
    .series(
        Series::scatter(
            "χ_eff = χ_MRF/(1 − χ_MRF/3), shape-corrected, mean ± std over seeds",
            points
                .iter()
                .map(|p| (p.phi, intrinsic(p.mean, demag())))
                .collect(),
        )
        // The spread of the seeds' own shape-corrected values.
        .y_errors(
            points
                .iter()
                .map(|p| {
                    let eff: Vec<f64> = p.chi.iter().map(|&c| intrinsic(c, demag())).collect();
                    mean_std(&eff).1
                })
                .collect(),
        )
        .marker(Marker::Square)
        .color(1),
    )
    .series(
        Series::line("Maxwell-Garnett χ_eff", curve(&|p| maxwell_garnett(p, b)))
            .color(1)
            .style(LineStyle::Dashed),
    )
    .series(
        Series::line("Bruggeman χ_eff", curve(&|p| bruggeman(p, CHI_MAT)))
            .color(2)
            .style(LineStyle::Dashed),
    );
    plot.save_svg(&out.path("fig7_chi_vs_phi.svg"))?;

    let (dev_mg, dev_br) = mixing_deviation();
    out.row(
        "Maxwell-Garnett / Bruggeman vs REFERENCE.md table: max |difference|",
        format!("{dev_mg:.1e} / {dev_br:.1e}"),
        "table rounded to 1e-4",
    );
    out.row(
        "chi_MRF linear fit: slope, intercept, R^2",
        format!("{:.4}, {:+.4}, {:.5}", lf.slope, lf.intercept, lf.r2),
        format!("paper: linear in phi; 3 beta = {:.4}", 3.0 * b),
    );
    for p in [&points[0], &points[3], &points[6]] {
        out.row(
            format!("phi = {:.2}: chi_MRF (std) / chi_eff", p.phi),
            format!(
                "{:.4} ({:.4}) / {:.4}",
                p.mean,
                p.std,
                intrinsic(p.mean, demag())
            ),
            format!(
                "3 phi beta {:.4}; MG {:.4}; Bruggeman {:.4}",
                3.0 * p.phi * b,
                maxwell_garnett(p.phi, b),
                bruggeman(p.phi, CHI_MAT)
            ),
        );
    }
    Ok(())
}
