//! Stage `fig3`: the paper's Fig. 3, the far field of the MRF.
//!
//! $\lvert\mathbf B(0, 0, z) - \mathbf B_\mathrm{applied}\rvert$ on the disc's axis from just
//! outside the fluid ($z = 37.5$ um + one particle diameter) to [`super::disc::FIT_FAR`]
//! sample sizes, on log-log axes, with the fitted $c/z^3$ of Eq. 19 (Table 1's fit) for the
//! three fields. A free power-law fit $\lvert\Delta B\rvert = c' z^{p}$ over the fit range checks
//! the exponent $p = -3$.
//!
//! Files: `fig3_far_field.csv`, `fig3_far_field.svg`.

use std::error::Error;

use mrfluid::glam::DVec3;

use super::disc::{disc, log_space, DiscRun, FIT_FAR, FIT_NEAR, HALF_THICKNESS};
use super::plot::{pow10_label, Axis, Legend, LineStyle, Plot, Series};
use super::suspension::line_fit;
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// $\lvert\mathbf B - \mathbf B_\mathrm{applied}\rvert$ \[T\] on the axis at each `z` \[m\],
/// one vector per field of the run.
pub fn tails(run: &DiscRun, z: &[f64]) -> Vec<Vec<f64>> {
    run.fields
        .iter()
        .map(|f| {
            let b0 = f.system.applied_field();
            z.iter()
                .map(|&zz| (f.system.field_at(DVec3::new(0.0, 0.0, zz)) - b0).length())
                .collect()
        })
        .collect()
}

/// The exponent $p$ of a least-squares power law through `(z, b)` in log-log.
pub fn power_law_exponent(z: &[f64], b: &[f64]) -> f64 {
    let lx: Vec<f64> = z.iter().map(|v| v.ln()).collect();
    let ly: Vec<f64> = b.iter().map(|v| v.ln()).collect();
    line_fit(&lx, &ly).slope
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let run = disc(cfg)?;
    let l = run.params.extent();
    let z_near = HALF_THICKNESS + 2.0 * run.sample.radius;
    let z = log_space(z_near, FIT_FAR * l, cfg.pick(60, 120, 200));
    let tail = tails(&run, &z);

    let mut header = vec!["z [um]".to_string()];
    for f in &run.fields {
        header.push(format!("|B - B_applied| at {} T [T]", f.b));
        header.push(format!("fit c/z^3 at {} T [T]", f.b));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig3_far_field.csv"), &header)?;
    for (i, zz) in z.iter().enumerate() {
        let mut row = vec![zz * 1e6];
        for (k, f) in run.fields.iter().enumerate() {
            row.push(tail[k][i]);
            row.push(f.fit.c / zz.powi(3));
        }
        csv.write_row(&row)?;
    }
    csv.flush()?;

    let (lo, hi) = tail
        .iter()
        .flatten()
        .filter(|v| **v > 0.0 && v.is_finite())
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
    let (lo, hi) = (
        10f64.powf(lo.log10().floor()),
        10f64.powf(hi.log10().ceil()),
    );
    let mut plot = Plot::new(
        format!(
            "Fig. 3: far field of the MRF on its axis (N = {})",
            run.sample.len()
        ),
        Axis::log("z [µm]"),
        Axis::log("|B − B_applied| [T]").range(lo, hi),
    )
    .legend(Legend::UpperRight)
    .size(900, 620);
    for (k, f) in run.fields.iter().enumerate() {
        plot.push(
            Series::line(
                format!("μ₀H = {} T", f.b),
                z.iter().zip(&tail[k]).map(|(a, b)| (a * 1e6, *b)).collect(),
            )
            .color(k),
        );
        plot.push(
            Series::line(
                format!(
                    "c/z³, c = {} T m³",
                    // Four significant digits, as a power of ten.
                    pow10_label(format!("{:.3e}", f.fit.c).parse().unwrap_or(f.fit.c))
                ),
                z.iter().map(|a| (a * 1e6, f.fit.c / a.powi(3))).collect(),
            )
            .color(k)
            .style(LineStyle::Dashed)
            .width(1),
        );
    }
    for (zz, name) in [(FIT_NEAR * l, "fit range"), (FIT_FAR * l, "")] {
        plot.push(
            Series::line(name, vec![(zz * 1e6, lo), (zz * 1e6, hi)])
                .color(7)
                .style(LineStyle::Dotted)
                .width(1),
        );
    }
    plot.save_svg(&out.path("fig3_far_field.svg"))?;

    let far: Vec<usize> = (0..z.len()).filter(|&i| z[i] >= FIT_NEAR * l).collect();
    let zf: Vec<f64> = far.iter().map(|&i| z[i]).collect();
    for (k, f) in run.fields.iter().enumerate() {
        let bf: Vec<f64> = far.iter().map(|&i| tail[k][i]).collect();
        let p = power_law_exponent(&zf, &bf);
        // How far the near field departs from c/z^3 at the fluid's surface.
        let near_ratio = tail[k][0] / (f.fit.c / z[0].powi(3));
        out.row(
            format!(
                "far-field exponent at {} T; |dB| / (c/z^3) at z = {:.1} um",
                f.b,
                z[0] * 1e6
            ),
            format!("{p:.4}; {near_ratio:.3}"),
            "paper: c/z^3 at large z (Eq. 19)",
        );
    }
    Ok(())
}
