//! Stage `fig6`: the paper's Fig. 6, the relative differential permeability
//! $\mu_{r,\mathrm{dif}} = 1 + \mu_0\,\mathrm dM_\mathrm{MRF}/\mathrm dB$ (Eq. 28) against the
//! applied field for $\phi = 0.05, \dots, 0.35$.
//!
//! From the same sweeps as Fig. 5; each value is the exact tangent of the self-consistent
//! problem at fixed positions ([`mrfluid::System::magnetization_curve`]), not a finite
//! difference of the curve. $\mu_{r,\mathrm{dif}}(0) - 1 = \chi_\mathrm{MRF}$ (Eq. 29).
//!
//! Files: `fig6_differential_permeability.csv`, `fig6_differential_permeability.svg`.

use std::error::Error;

use super::plot::{Axis, Legend, Marker, Plot, Series};
use super::suspension::{sweeps, SweepParams, B_MAX, PHIS};
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let all = sweeps(&SweepParams::for_config(cfg, &PHIS))?;
    let mut header = vec!["mu0*H_applied [T]".to_string()];
    for s in all.iter() {
        header.push(format!("mu_r,dif phi = {:.2}", s.phi));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig6_differential_permeability.csv"), &header)?;
    for i in 0..all[0].rows.len() {
        let mut row = vec![all[0].rows[i].b_applied];
        row.extend(all.iter().map(|s| s.rows[i].mu_r_dif));
        csv.write_row(&row)?;
    }
    csv.flush()?;

    let mut plot = Plot::new(
        format!(
            "Fig. 6: relative differential permeability (Eq. 28), N = {} per sample, {}",
            all[0].n, cfg.structure
        ),
        Axis::linear("μ₀H_applied [T]").range(0.0, B_MAX),
        Axis::linear("μ_{r,dif}"),
    )
    .legend(Legend::UpperRight)
    .size(900, 620);
    for (k, s) in all.iter().enumerate() {
        plot.push(
            Series::line(
                format!("φ = {:.2}", s.phi),
                s.rows.iter().map(|r| (r.b_applied, r.mu_r_dif)).collect(),
            )
            .marker(Marker::Circle)
            .color(k),
        );
    }
    plot.save_svg(&out.path("fig6_differential_permeability.svg"))?;

    for s in [&all[0], &all[3], &all[6]] {
        let first = s.rows.first().map_or(f64::NAN, |r| r.mu_r_dif);
        let last = s.rows.last().map_or(f64::NAN, |r| r.mu_r_dif);
        let monotone = s
            .rows
            .windows(2)
            .all(|w| w[1].mu_r_dif <= w[0].mu_r_dif + 1e-9);
        out.row(
            format!("mu_r,dif at 0 / {B_MAX} T, phi = {:.2}", s.phi),
            format!(
                "{first:.4} / {last:.5}{}",
                if monotone {
                    " (decreasing)"
                } else {
                    " (NOT monotone)"
                }
            ),
            "paper: decreases towards 1 at saturation (Fig. 6)",
        );
    }
    Ok(())
}
