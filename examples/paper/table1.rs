//! Stage `table1`: the paper's Table 1, the two definitions of the MRF's moment.
//!
//! For the disc sample of [`super::disc`] at $\mu_0 H = 0.14, 0.42, 1.4$ T:
//! - $m = 2\pi c/\mu_0$ (Eq. 21), $c$ from the least-squares fit of
//!   $\lvert\mathbf B(z) - \mathbf B_\mathrm{applied}\rvert = c/z^3$ (Eq. 19) on the z axis at
//!   12 distances from 20 to 200 sample sizes ([`mrfluid::System::far_field_fit`]);
//! - $m = \lvert\sum_i\mathbf m_i\rvert$ (Eq. 24);
//! - their difference in percent of Eq. 24 (the paper: below 1 %).
//!
//! The sample is smaller than the paper's (see [`super::disc`]), so the moments are smaller;
//! the scaled moments $m/m_S$ (Eq. 27) and the ratios $m(H)/m(1.4\,\mathrm T)$ are the
//! comparable numbers.
//!
//! Files: `table1_moments.csv`, `table1_moments.svg`.

use std::error::Error;

use super::disc::{disc, DiscRun, PAPER_M_FIT, PAPER_M_SUM};
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::suspension::iron;
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// One column of Table 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table1Row {
    /// Applied field $\mu_0 H$ \[T\].
    pub b: f64,
    /// $m = 2\pi c/\mu_0$ [A m^2] (Eq. 21).
    pub m_fit: f64,
    /// $m = \lvert\sum_i \mathbf m_i\rvert$ [A m^2] (Eq. 24).
    pub m_sum: f64,
    /// $(m_\mathrm{fit} - m_\mathrm{sum})/m_\mathrm{sum}$ in percent.
    pub diff_percent: f64,
    /// RMS relative deviation of the field samples from $c/z^3$.
    pub fit_rms: f64,
    /// $m_\mathrm{sum}/m_S$ (Eq. 27).
    pub scaled: f64,
}

/// The rows of Table 1 from a disc run.
pub fn rows(run: &DiscRun) -> Vec<Table1Row> {
    run.fields
        .iter()
        .map(|f| {
            let m_sum = f.m_sum.length();
            Table1Row {
                b: f.b,
                m_fit: f.fit.moment,
                m_sum,
                diff_percent: 100.0 * (f.fit.moment - m_sum) / m_sum,
                fit_rms: f.fit.rms_relative_deviation,
                scaled: f.system.scaled_magnetization(),
            }
        })
        .collect()
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let run = disc(cfg)?;
    let rows = rows(&run);
    let mut csv = CsvWriter::create(
        out.path("table1_moments.csv"),
        &[
            "mu0*H_applied [T]",
            "m Eq.21 far-field fit [A m^2]",
            "m Eq.24 |sum m_i| [A m^2]",
            "difference [%]",
            "fit rms relative deviation",
            "m/m_S (Eq. 27)",
            "paper m Eq.21 [A m^2]",
            "paper m Eq.24 [A m^2]",
        ],
    )?;
    for (k, r) in rows.iter().enumerate() {
        csv.write_row(&[
            r.b,
            r.m_fit,
            r.m_sum,
            r.diff_percent,
            r.fit_rms,
            r.scaled,
            PAPER_M_FIT[k],
            PAPER_M_SUM[k],
        ])?;
    }
    csv.flush()?;

    let iron = iron()?;
    let sphere: Vec<(f64, f64)> = (0..=150)
        .map(|i| {
            let b = 1.5 * i as f64 / 150.0;
            (b, iron.magnetization(b / mrfluid::MU0) / iron.saturation())
        })
        .collect();
    let m_s = run.fields[0].system.saturation_moment();
    let paper_ratio = |k: usize| PAPER_M_SUM[k] / PAPER_M_SUM[2] * rows[2].scaled;
    Plot::new(
        format!(
            "Table 1: m_MRF, Eq. 21 vs Eq. 24 (disc R = {:.0} µm, N = {})",
            run.params.disc_radius * 1e6,
            run.sample.len()
        ),
        Axis::linear("μ₀H_applied [T]").range(0.0, 1.5),
        Axis::linear("m_MRF / m_S").range(0.0, 1.05),
    )
    .legend(Legend::LowerRight)
    .series(
        Series::scatter(
            "m = 2πc/μ₀, far-field fit (Eq. 21)",
            rows.iter().map(|r| (r.b, r.m_fit / m_s)).collect(),
        )
        .marker(Marker::Square)
        .color(0),
    )
    .series(
        Series::scatter(
            "m = |Σ mᵢ| (Eq. 24)",
            rows.iter().map(|r| (r.b, r.m_sum / m_s)).collect(),
        )
        .marker(Marker::Cross)
        .color(1),
    )
    .series(
        Series::scatter(
            "paper Eq. 24, scaled to this run at 1.4 T",
            (0..3).map(|k| (rows[k].b, paper_ratio(k))).collect(),
        )
        .marker(Marker::Triangle)
        .color(2),
    )
    .series(
        Series::line("isolated sphere M/M_S (Eq. 10)", sphere)
            .color(7)
            .style(LineStyle::Dashed),
    )
    .save_svg(&out.path("table1_moments.svg"))?;

    let p = &run.params;
    out.row(
        "disc sample: radius, thickness, phi, N",
        format!(
            "{:.1} µm, 75 µm, {:.4}, {}",
            p.disc_radius * 1e6,
            run.sample.phi(),
            run.sample.len()
        ),
        "paper: ~1e5 particles (implied by Table 1)",
    );
    for (k, r) in rows.iter().enumerate() {
        out.row(
            format!("m Eq.21 / Eq.24 at {} T [A m^2]", r.b),
            format!(
                "{:.4e} / {:.4e} ({:+.3} %)",
                r.m_fit, r.m_sum, r.diff_percent
            ),
            format!(
                "paper {:.2e} / {:.2e} ({:+.2} %)",
                PAPER_M_FIT[k],
                PAPER_M_SUM[k],
                100.0 * (PAPER_M_FIT[k] - PAPER_M_SUM[k]) / PAPER_M_SUM[k]
            ),
        );
    }
    out.row(
        "m(0.14 T)/m(1.4 T), m(0.42 T)/m(1.4 T)",
        format!(
            "{:.3}, {:.3}",
            rows[0].m_sum / rows[2].m_sum,
            rows[1].m_sum / rows[2].m_sum
        ),
        format!(
            "paper {:.3}, {:.3}; isolated sphere {:.3}, {:.3}",
            PAPER_M_SUM[0] / PAPER_M_SUM[2],
            PAPER_M_SUM[1] / PAPER_M_SUM[2],
            iron.magnetization(0.14 / mrfluid::MU0) / iron.magnetization(1.4 / mrfluid::MU0),
            iron.magnetization(0.42 / mrfluid::MU0) / iron.magnetization(1.4 / mrfluid::MU0)
        ),
    );
    Ok(())
}
