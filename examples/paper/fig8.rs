//! Stage `fig8`: the paper's Fig. 8, the low-field susceptibility of the MRF against the
//! material susceptibility $\chi_\mathrm{mat}$ for several volume fractions.
//!
//! One random cube sample per $\phi$ (the same positions for every $\chi_\mathrm{mat}$),
//! $\chi_\mathrm{mat}$ log-spaced from 1 to 1000, $\chi_\mathrm{MRF}$ from the zero-field
//! tangent problem (Eq. 29). With $\alpha = -1/3$, $\chi_\mathrm{part} = 3\beta \to 3$ as
//! $\chi_\mathrm{mat} \to \infty$, so $\chi_\mathrm{MRF}$ saturates: the point-dipole model
//! cannot produce an arbitrarily large fluid susceptibility (see the `inverse` stage). The
//! dashed lines are $3\phi\beta(\chi_\mathrm{mat})$ (Maxwell-Garnett in a sphere).
//!
//! With the near-contact correction on (`--near-contact`) the grid stops at
//! [`super::suspension::NEAR_CHI_MAX`]: above it the corrected coupling of dense touching
//! aggregates has no stable solution.
//!
//! Files: `fig8_chi_vs_chi_mat.csv`, `fig8_chi_vs_chi_mat.svg`.

use std::error::Error;
use std::time::Instant;

use super::disc::log_space;
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::suspension::{beta, chi_mat_max, chi_mrf, coupling_text, material, sample};
use super::{Config, Output, Structure};
use mrfluid::io::CsvWriter;

/// Volume fractions of Fig. 8.
pub const PHIS: [f64; 4] = [0.05, 0.15, 0.25, 0.35];

/// $\chi_\mathrm{MRF}$ for each of `chi_mats` on one sample of `n` spheres at `phi`.
///
/// # Errors
/// A sample or a solve failed.
pub fn chi_vs_chi_mat(
    structure: Structure,
    n: usize,
    phi: f64,
    chi_mats: &[f64],
    seed: u64,
) -> Result<Vec<f64>, Box<dyn Error>> {
    let s = sample(structure, n, phi, seed)?;
    chi_mats
        .iter()
        .map(|&c| chi_mrf(&s, material(c)?))
        .collect()
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let n = cfg.pick(800, 2_000, 20_000);
    let chi_mats: Vec<f64> = log_space(1.0, 1000.0, cfg.pick(7, 13, 19))
        .into_iter()
        .filter(|&c| c <= chi_mat_max() * (1.0 + 1e-12))
        .collect();
    let top = chi_mats.last().copied().unwrap_or(1.0);
    let t = Instant::now();
    let mut curves = Vec::with_capacity(PHIS.len());
    for &phi in &PHIS {
        curves.push(chi_vs_chi_mat(cfg.structure, n, phi, &chi_mats, 0)?);
    }
    println!(
        "      chi_MRF(chi_mat): {} volume fractions x {} chi_mat, N = {n}, {:.1} s",
        PHIS.len(),
        chi_mats.len(),
        t.elapsed().as_secs_f64()
    );

    let mut header = vec!["chi_mat".to_string()];
    for phi in PHIS {
        header.push(format!("chi_MRF phi = {phi:.2}"));
        header.push(format!("3 phi beta phi = {phi:.2}"));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig8_chi_vs_chi_mat.csv"), &header)?;
    for (i, &c) in chi_mats.iter().enumerate() {
        let mut row = vec![c];
        for (k, phi) in PHIS.iter().enumerate() {
            row.push(curves[k][i]);
            row.push(3.0 * phi * beta(c));
        }
        csv.write_row(&row)?;
    }
    csv.flush()?;

    let mut plot = Plot::new(
        format!(
            "Fig. 8: χ_MRF vs material susceptibility (N = {n}, {}, {})",
            cfg.structure,
            coupling_text()
        ),
        Axis::log("χ_mat"),
        Axis::linear("χ_MRF (Eq. 29)"),
    )
    .legend(Legend::UpperLeft)
    .size(900, 640);
    for (k, phi) in PHIS.iter().enumerate() {
        plot.push(
            Series::line(
                format!("φ = {phi:.2}"),
                chi_mats
                    .iter()
                    .copied()
                    .zip(curves[k].iter().copied())
                    .collect(),
            )
            .marker(Marker::Circle)
            .color(k),
        );
        // The reference at the simulated χ_mat, with triangles, so that it stays apart
        // from a simulated curve (circles) where the two meet.
        plot.push(
            Series::line(
                format!("3φβ(χ_mat) at φ = {phi:.2}"),
                chi_mats.iter().map(|&c| (c, 3.0 * phi * beta(c))).collect(),
            )
            .color(k)
            .style(LineStyle::Dashed)
            .marker(Marker::Triangle)
            .width(1),
        );
    }
    plot.save_svg(&out.path("fig8_chi_vs_chi_mat.svg"))?;

    for (k, phi) in PHIS.iter().enumerate() {
        let first = curves[k].first().copied().unwrap_or(f64::NAN);
        let last = curves[k].last().copied().unwrap_or(f64::NAN);
        out.row(
            format!(
                "phi = {phi:.2}: chi_MRF at chi_mat = 1 / {}",
                (top * 100.0).round() / 100.0
            ),
            format!("{first:.4} / {last:.4}"),
            format!(
                "3 phi beta = {:.4} / {:.4}; paper: chi_MRF grows with chi_mat",
                3.0 * phi * beta(1.0),
                3.0 * phi * beta(top)
            ),
        );
    }
    Ok(())
}
