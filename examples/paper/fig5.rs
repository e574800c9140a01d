//! Stage `fig5`: the paper's Fig. 5, magnetization curves of the MRF at
//! $\phi = 0.05, 0.10, \dots, 0.35$.
//!
//! $\mu_0 M_\mathrm{MRF}$ with $M_\mathrm{MRF} = \sum_i m_{i,z}/V_\mathrm{MRF}$ (Eq. 25) against
//! the applied field, from the sweeps of [`super::suspension::sweeps`] (cube samples). At
//! saturation $M_\mathrm{MRF} \to \phi M_S$ (Sec. 3.2.2).
//!
//! Files: `fig5_magnetization_curves.csv`, `fig5_magnetization_curves.svg`.

use std::error::Error;

use mrfluid::MU0;

use super::fig1::MU0_MS;
use super::plot::{Axis, Legend, Marker, Plot, Series};
use super::suspension::{sweeps, SweepParams, B_MAX, PHIS};
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let all = sweeps(&SweepParams::for_config(cfg, &PHIS))?;
    let mut header = vec!["mu0*H_applied [T]".to_string()];
    for s in all.iter() {
        header.push(format!("mu0*M_MRF phi = {:.2} [T]", s.phi));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig5_magnetization_curves.csv"), &header)?;
    for i in 0..all[0].rows.len() {
        let mut row = vec![all[0].rows[i].b_applied];
        row.extend(all.iter().map(|s| MU0 * s.rows[i].magnetization));
        csv.write_row(&row)?;
    }
    csv.flush()?;

    let mut plot = Plot::new(
        format!(
            "Fig. 5: magnetization curves of the MRF (N = {} per sample, {})",
            all[0].n, cfg.structure
        ),
        Axis::linear("μ₀H_applied [T]").range(0.0, B_MAX),
        Axis::linear("μ₀M_MRF [T]"),
    )
    .legend(Legend::UpperLeft)
    .size(900, 620);
    for (k, s) in all.iter().enumerate() {
        plot.push(
            Series::line(
                format!("φ = {:.2}", s.phi),
                s.rows
                    .iter()
                    .map(|r| (r.b_applied, MU0 * r.magnetization))
                    .collect(),
            )
            .marker(Marker::Circle)
            .color(k),
        );
    }
    plot.save_svg(&out.path("fig5_magnetization_curves.svg"))?;

    let last = |s: &super::suspension::Sweep| s.rows.last().map_or(f64::NAN, |r| r.magnetization);
    out.row(
        format!("mu0*M_MRF at {B_MAX} T for phi = 0.05 / 0.20 / 0.35 [T]"),
        format!(
            "{:.4} / {:.4} / {:.4}",
            MU0 * last(&all[0]),
            MU0 * last(&all[3]),
            MU0 * last(&all[6])
        ),
        format!(
            "saturation phi*mu0*Ms = {:.4} / {:.4} / {:.4}",
            0.05 * MU0_MS,
            0.20 * MU0_MS,
            0.35 * MU0_MS
        ),
    );
    let evals: usize = all.iter().map(|s| s.field_evaluations).sum();
    let secs: f64 = all.iter().map(|s| s.seconds).sum();
    out.row(
        "sweeps: samples x fields, field evaluations, time",
        format!(
            "{} x {}, {evals}, {secs:.1} s",
            all.len(),
            all[0].rows.len()
        ),
        "",
    );
    Ok(())
}
