//! Stage `fig1`: the paper's Fig. 1, the three single-particle magnetization laws.
//!
//! For $\mu_0 M_S = 1.709$ T, $\chi_\mathrm{mat} = 5.7$ and $\alpha = -1/3$ (Sec. 3.2.3):
//! - each law itself, $\mu_0 M = \mu_0 M_S f(\chi H_\mathrm{in}/M_S)$ against the inner field
//!   (tanh Eq. 12, modified Langevin Eq. 13, Fröhlich-Kennelly Eq. 14), and
//! - an isolated sphere against the applied field, the root of Eq. 10,
//!   $M = M_S f(\chi (H_\mathrm{ext} + \alpha M)/M_S)$, whose initial slope is
//!   $\chi_\mathrm{part} = \chi_\mathrm{mat}/(1-\alpha\chi_\mathrm{mat})$ (Eq. 17).
//!
//! Files: `fig1_magnetization_laws.csv` (first column $\mu_0 H$ \[T\], read as
//! $\mu_0 H_\mathrm{in}$ for the three law columns and as $\mu_0 H_\mathrm{ext}$ for the
//! three sphere columns) and `fig1_magnetization_laws.svg`.

use std::error::Error;

use mrfluid::{FrohlichKennelly, Langevin, Material, ParameterError, Tanh, MU0};

use super::plot::{Axis, Legend, LineStyle, Plot, Series};
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// Saturation induction $\mu_0 M_S$ \[T\] of carbonyl iron (the paper's ref. \[4\]).
pub const MU0_MS: f64 = 1.709;
/// Material susceptibility $\chi_\mathrm{mat}$.
pub const CHI_MAT: f64 = 5.7;
/// Self-field coupling of a uniformly magnetized sphere (Eq. 9).
pub const ALPHA: f64 = -1.0 / 3.0;
/// Upper end of the $\mu_0 H$ axis \[T\].
pub const MU0_H_MAX: f64 = 2.0;
/// Grid points from 0 to [`MU0_H_MAX`] (a step of 5 mT, which hits 0.14, 0.42 and 1.4 T).
pub const POINTS: usize = 401;
/// Applied fields \[T\] of the paper's Table 1, reported in the summary.
pub const MU0_H_REPORTED: [f64; 3] = [0.14, 0.42, 1.4];
/// REFERENCE.md section 1: $M/M_S$ of an isolated sphere at [`MU0_H_REPORTED`].
pub const REFERENCE_M_OVER_MS: [[f64; 3]; 3] = [
    [0.160531, 0.469293, 0.992391],
    [0.160143, 0.458111, 0.888211],
    [0.151664, 0.394444, 0.763015],
];

/// Short column keys and legend names of the three laws, in the paper's order.
pub const LAWS: [(&str, &str); 3] = [
    ("tanh", "tanh (Eq. 12)"),
    ("langevin", "modified Langevin (Eq. 13)"),
    ("fk", "Fröhlich-Kennelly (Eq. 14)"),
];

/// The three materials of Fig. 1, in the order of [`LAWS`].
///
/// # Errors
/// Only if the constants above were made invalid.
pub fn materials() -> Result<[Material; 3], ParameterError> {
    let ms = MU0_MS / MU0;
    Ok([
        Material::new(Tanh::new(ms, CHI_MAT)?, ALPHA)?,
        Material::new(Langevin::new(ms, CHI_MAT)?, ALPHA)?,
        Material::new(FrohlichKennelly::new(ms, CHI_MAT)?, ALPHA)?,
    ])
}

/// The curves of Fig. 1 on a grid of $\mu_0 H$ \[T\]; all values $\mu_0 M$ \[T\].
#[derive(Debug, Clone)]
pub struct Curves {
    /// The grid $\mu_0 H$ \[T\], from 0 to [`MU0_H_MAX`].
    pub mu0_h: Vec<f64>,
    /// Per law: $\mu_0 M$ against the inner field, $H_\mathrm{in} = H$.
    pub law: [Vec<f64>; 3],
    /// Per law: $\mu_0 M$ of an isolated sphere against the applied field, $H_\mathrm{ext} = H$.
    pub sphere: [Vec<f64>; 3],
}

/// Evaluates the curves on `points` evenly spaced fields from 0 to `mu0_h_max` \[T\].
///
/// # Errors
/// As [`materials`].
pub fn curves(points: usize, mu0_h_max: f64) -> Result<Curves, ParameterError> {
    let mats = materials()?;
    let n = points.max(2);
    // i * max / (n - 1) rather than i * step: the grid then holds 0.42 exactly as written.
    let mu0_h: Vec<f64> = (0..n)
        .map(|i| i as f64 * mu0_h_max / (n - 1) as f64)
        .collect();
    let law = mats.each_ref().map(|m| {
        mu0_h
            .iter()
            .map(|&b| MU0 * m.law().magnetization(b / MU0))
            .collect()
    });
    let sphere = mats.each_ref().map(|m| {
        mu0_h
            .iter()
            .map(|&b| MU0 * m.magnetization(b / MU0))
            .collect()
    });
    Ok(Curves { mu0_h, law, sphere })
}

/// The stage: CSV, SVG and the summary rows ($M/M_S$ of each sphere at 0.14, 0.42, 1.4 T).
pub fn run(_cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let c = curves(POINTS, MU0_H_MAX)?;

    let mut header = vec!["mu0*H [T]".to_string()];
    for (key, _) in LAWS {
        header.push(format!("mu0*M {key} law vs H_in [T]"));
    }
    for (key, _) in LAWS {
        header.push(format!("mu0*M {key} sphere vs H_ext [T]"));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig1_magnetization_laws.csv"), &header)?;
    for (i, &h) in c.mu0_h.iter().enumerate() {
        let mut row = vec![h];
        row.extend(c.law.iter().map(|v| v[i]));
        row.extend(c.sphere.iter().map(|v| v[i]));
        csv.write_row(&row)?;
    }
    csv.flush()?;

    let mut plot = Plot::new(
        "Fig. 1: magnetization laws (μ₀M_S = 1.709 T, χ_mat = 5.7, α = −1/3)",
        Axis::linear("μ₀H [T]   (H = H_in for the laws, H = H_ext for isolated spheres)")
            .range(0.0, MU0_H_MAX),
        Axis::linear("μ₀M [T]").range(0.0, 1.85),
    )
    .legend(Legend::LowerRight)
    .size(900, 620);
    for (k, (_, name)) in LAWS.iter().enumerate() {
        plot.push(Series::from_xy(format!("{name}, law M(H_in)"), &c.mu0_h, &c.law[k]).color(k));
    }
    for (k, (_, name)) in LAWS.iter().enumerate() {
        plot.push(
            Series::from_xy(format!("{name}, sphere M(H_ext)"), &c.mu0_h, &c.sphere[k])
                .color(k)
                .style(LineStyle::Dashed),
        );
    }
    plot.push(
        Series::line("μ₀M_S", vec![(0.0, MU0_MS), (MU0_H_MAX, MU0_MS)])
            .color(6)
            .style(LineStyle::Dotted)
            .width(1),
    );
    plot.save_svg(&out.path("fig1_magnetization_laws.svg"))?;

    let fmt = |v: [f64; 3]| format!("{:.6} / {:.6} / {:.6}", v[0], v[1], v[2]);
    for (k, (key, _)) in LAWS.iter().enumerate() {
        let at = MU0_H_REPORTED.map(|b| c.sphere[k][grid_index(&c.mu0_h, b)] / MU0_MS);
        out.row(
            format!("{key} sphere M/Ms at 0.14 / 0.42 / 1.4 T applied"),
            fmt(at),
            format!("{} (REFERENCE.md 1)", fmt(REFERENCE_M_OVER_MS[k])),
        );
    }
    Ok(())
}

/// The grid index nearest to `value`.
fn grid_index(grid: &[f64], value: f64) -> usize {
    let mut best = 0;
    for (i, g) in grid.iter().enumerate() {
        if (g - value).abs() < (grid[best] - value).abs() {
            best = i;
        }
    }
    best
}
