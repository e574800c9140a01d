//! Stage `carlson`: simulated magnetization curves against Carlson (2005)'s empirical B-H
//! fit of commercial MR fluids, at $\phi = 0.22, 0.32, 0.40$.
//!
//! Carlson's curves are intrinsic, $\mu_0 M = 1.91\,\phi^{1.133}[1 - e^{-10.97\,\mu_0 H}]$
//! against the field $H$ inside the fluid ([`super::inverse::carlson_mu0_m`]). The simulated
//! cube samples are put on the same footing by $H_\mathrm{in} = H_\mathrm{applied} - M/3$
//! (demagnetizing factor 1/3, see [`super::suspension`]). Compared: the saturation
//! ($\phi\mu_0 M_S$ with $\mu_0 M_S = 1.709$ T against $1.91\,\phi^{1.133}$), the initial
//! slope, and the shape through the field at half saturation.
//!
//! Under the ideal-pole boundary (`--boundary poles`) the stage also compares the
//! closed-circuit B-H curve itself ([`bh_poles`]): the applied quantity is then
//! $\mu_0 H_\mathrm{gap}$, the mean field in the gap, and the flux density through the gap
//! is $B = \mu_0(H_\mathrm{gap} + M_z)$ with no demagnetizing correction, which is what
//! Carlson's fit describes, $B = 1.91\,\phi^{1.133}[1 - e^{-10.97\,\mu_0 H}] + \mu_0 H$.
//!
//! Files: `carlson_comparison.csv`, `carlson_comparison.svg`; under `poles` also
//! `carlson_bh_poles.csv`, `carlson_bh_poles.svg`.

use std::error::Error;

use mrfluid::{MagneticBoundary, MU0};

use super::fig1::MU0_MS;
use super::inverse::{carlson_chi, carlson_mu0_m};
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::suspension::{boundary, demag, intrinsic, sweeps, Sweep, SweepParams};
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// Volume fractions compared.
pub const PHIS: [f64; 3] = [0.22, 0.32, 0.40];

/// Internal field $\mu_0 H$ \[T\] at which `curve` ($\mu_0 H$, $\mu_0 M$ pairs, increasing)
/// reaches `fraction` of `saturation` \[T\], by linear interpolation (NaN if never).
pub fn field_at_fraction(curve: &[(f64, f64)], saturation: f64, fraction: f64) -> f64 {
    let target = fraction * saturation;
    for w in curve.windows(2) {
        let ((h0, m0), (h1, m1)) = (w[0], w[1]);
        if m0 <= target && m1 >= target && m1 > m0 {
            return h0 + (h1 - h0) * (target - m0) / (m1 - m0);
        }
    }
    f64::NAN
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let all = sweeps(&SweepParams::for_config(cfg, &PHIS))?;
    // Simulated (mu0 H_in, mu0 M) per volume fraction.
    let sim: Vec<Vec<(f64, f64)>> = all
        .iter()
        .map(|s| {
            s.rows
                .iter()
                .map(|r| {
                    let mu0_m = MU0 * r.magnetization;
                    (r.b_applied - demag() * mu0_m, mu0_m)
                })
                .collect()
        })
        .collect();

    let h_in_header = format!(
        "mu0*H_in = mu0*H_applied - {:.4} mu0*M [T] ({} boundary)",
        demag(),
        boundary()
    );
    let mut csv = CsvWriter::create(
        out.path("carlson_comparison.csv"),
        &[
            "phi",
            "mu0*H_applied [T]",
            &h_in_header,
            "mu0*M simulated [T]",
            "mu0*M Carlson (2005) at H_in [T]",
        ],
    )?;
    for (s, c) in all.iter().zip(&sim) {
        for (r, (h, m)) in s.rows.iter().zip(c) {
            csv.write_row(&[s.phi, r.b_applied, *h, *m, carlson_mu0_m(s.phi, *h)])?;
        }
    }
    csv.flush()?;

    let h_max = sim.iter().flatten().map(|p| p.0).fold(0.0f64, f64::max);
    let dense: Vec<f64> = (0..=200).map(|i| h_max * i as f64 / 200.0).collect();
    let plot = against_carlson(
        format!(
            "Simulated MRF (N = {}, χ_mat = 5.7, {}) vs Carlson (2005) empirical fit",
            all[0].n, cfg.structure
        ),
        Axis::linear("internal field μ₀H_in [T]").range(0.0, h_max),
        Axis::linear("μ₀M [T]"),
        all.iter().map(|s| s.phi).zip(&sim),
        &dense,
        carlson_mu0_m,
    );
    plot.save_svg(&out.path("carlson_comparison.svg"))?;

    for (s, c) in all.iter().zip(&sim) {
        let sat_sim = s.phi * MU0_MS;
        let sat_c = 1.91 * s.phi.powf(1.133);
        let chi_sim = intrinsic(s.rows[0].mu_r_dif - 1.0, demag());
        let carlson: Vec<(f64, f64)> = dense
            .iter()
            .map(|&h| (h, carlson_mu0_m(s.phi, h)))
            .collect();
        out.row(
            format!("phi = {:.2}: saturation mu0*M_S [T], sim / Carlson", s.phi),
            format!("{sat_sim:.3} / {sat_c:.3}"),
            "Carlson (2005)",
        );
        out.row(
            format!("phi = {:.2}: initial chi_eff, sim / Carlson", s.phi),
            format!("{chi_sim:.3} / {:.3}", carlson_chi(s.phi)),
            "Carlson (2005)",
        );
        out.row(
            format!(
                "phi = {:.2}: mu0*H_in at half saturation [T], sim / Carlson",
                s.phi
            ),
            format!(
                "{:.3} / {:.3}",
                field_at_fraction(c, sat_sim, 0.5),
                field_at_fraction(&carlson, sat_c, 0.5)
            ),
            "Carlson (2005): ln 2 / 10.97 = 0.063 T",
        );
    }
    if boundary() == MagneticBoundary::Poles {
        bh_poles(cfg, out, &all)?;
    }
    Ok(())
}

/// Carlson (2005)'s B-H fit, $B = 1.91\,\phi^{1.133}[1 - e^{-10.97\,\mu_0 H}] + \mu_0 H$
/// \[T\] at `mu0_h` \[T\].
pub fn carlson_b(phi: f64, mu0_h: f64) -> f64 {
    carlson_mu0_m(phi, mu0_h) + mu0_h
}

/// The applied fields \[T\] at which the B-H curves are compared point by point (grid points
/// of every sweep, [`super::suspension::TABLE1_FIELDS`]).
pub const BH_FIELDS: [f64; 3] = [0.14, 0.42, 1.4];

/// The closed-circuit B-H curves under ideal poles: $B = \mu_0(H_\mathrm{gap} + M_z)$
/// against $\mu_0 H_\mathrm{gap}$ (the applied field of the `poles` boundary) for the
/// stage's sweeps, against Carlson's fit, with no demagnetizing correction. Rows: the
/// saturation ($\phi\mu_0 M_S$, and $B - \mu_0 H$ at the top field), the initial slope
/// $\mathrm dB/\mathrm d(\mu_0 H)$ at 0 ($\mu_{r,\mathrm{dif}}(0)$ from the tangent problem,
/// against $1 + 20.95\,\phi^{1.133}$), the field at half saturation and $B$ at
/// [`BH_FIELDS`]. Files `carlson_bh_poles.csv`, `carlson_bh_poles.svg`.
///
/// # Errors
/// Writing the files failed.
pub fn bh_poles(cfg: &Config, out: &mut Output, all: &[Sweep]) -> Result<(), Box<dyn Error>> {
    // (mu0 H_gap, B) per volume fraction.
    let sim: Vec<Vec<(f64, f64)>> = all
        .iter()
        .map(|s| {
            s.rows
                .iter()
                .map(|r| (r.b_applied, r.b_applied + MU0 * r.magnetization))
                .collect()
        })
        .collect();
    let mut csv = CsvWriter::create(
        out.path("carlson_bh_poles.csv"),
        &[
            "phi",
            "mu0*H_gap [T]",
            "B = mu0*(H_gap + M_z) simulated, ideal poles [T]",
            "B Carlson (2005) [T]",
        ],
    )?;
    for (s, c) in all.iter().zip(&sim) {
        for &(h, b) in c {
            csv.write_row(&[s.phi, h, b, carlson_b(s.phi, h)])?;
        }
    }
    csv.flush()?;

    let h_max = sim.iter().flatten().map(|p| p.0).fold(0.0f64, f64::max);
    let dense: Vec<f64> = (0..=200).map(|i| h_max * i as f64 / 200.0).collect();
    let mut plot = against_carlson(
        format!(
            "Closed-circuit B-H between ideal poles: simulated MRF (N = {}, χ_mat = 5.7, {}) vs \
             Carlson (2005)",
            all[0].n, cfg.structure
        ),
        Axis::linear("field in the gap μ₀H_gap [T]").range(0.0, h_max),
        Axis::linear("flux density B = μ₀(H_gap + M_z) [T]"),
        all.iter().map(|s| s.phi).zip(&sim),
        &dense,
        carlson_b,
    );
    plot.push(
        Series::line("vacuum B = μ₀H", vec![(0.0, 0.0), (h_max, h_max)])
            .rgb(120, 120, 120)
            .style(LineStyle::Dotted),
    );
    plot.save_svg(&out.path("carlson_bh_poles.svg"))?;

    for (s, c) in all.iter().zip(&sim) {
        let sat_sim = s.phi * MU0_MS;
        let sat_c = 1.91 * s.phi.powf(1.133);
        let (h_top, b_top) = c.last().copied().unwrap_or((f64::NAN, f64::NAN));
        let polarization: Vec<(f64, f64)> = c.iter().map(|&(h, b)| (h, b - h)).collect();
        let carlson: Vec<(f64, f64)> = dense
            .iter()
            .map(|&h| (h, carlson_mu0_m(s.phi, h)))
            .collect();
        out.row(
            format!(
                "poles B-H, phi = {:.2}: saturation phi*mu0*M_S (B - mu0*H at {h_top:.1} T) [T], \
                 sim / Carlson",
                s.phi
            ),
            format!(
                "{sat_sim:.3} ({:.3}) / {sat_c:.3} ({:.3})",
                b_top - h_top,
                carlson_mu0_m(s.phi, h_top)
            ),
            "Carlson (2005) B-H fit",
        );
        out.row(
            format!(
                "poles B-H, phi = {:.2}: initial slope dB/d(mu0*H_gap), sim / Carlson",
                s.phi
            ),
            format!(
                "{:.3} / {:.3}",
                s.rows[0].mu_r_dif,
                1.0 + carlson_chi(s.phi)
            ),
            "Carlson (2005): 1 + 20.95 phi^1.133",
        );
        out.row(
            format!(
                "poles B-H, phi = {:.2}: mu0*H_gap at half saturation [T], sim / Carlson",
                s.phi
            ),
            format!(
                "{:.3} / {:.3}",
                field_at_fraction(&polarization, sat_sim, 0.5),
                field_at_fraction(&carlson, sat_c, 0.5)
            ),
            "Carlson (2005): ln 2 / 10.97 = 0.063 T",
        );
        let at = |h: f64| {
            c.iter()
                .min_by(|p, q| (p.0 - h).abs().total_cmp(&(q.0 - h).abs()))
                .map_or(f64::NAN, |p| p.1)
        };
        out.row(
            format!(
                "poles B-H, phi = {:.2}: B at mu0*H_gap = {} T [T], sim / Carlson",
                s.phi,
                BH_FIELDS.map(|h| format!("{h}")).join(" / ")
            ),
            format!(
                "{} / {}",
                BH_FIELDS.map(|h| format!("{:.3}", at(h))).join(", "),
                BH_FIELDS
                    .map(|h| format!("{:.3}", carlson_b(s.phi, h)))
                    .join(", ")
            ),
            "Carlson (2005) B-H fit",
        );
    }
    Ok(())
}

/// A plot of simulated curves (markers) against Carlson's fit `fit(phi, h)` on `dense`
/// (dashed), one colour per volume fraction.
fn against_carlson<'a>(
    title: String,
    x: Axis,
    y: Axis,
    curves: impl Iterator<Item = (f64, &'a Vec<(f64, f64)>)>,
    dense: &[f64],
    fit: fn(f64, f64) -> f64,
) -> Plot {
    let mut plot = Plot::new(title, x, y)
        .legend(Legend::LowerRight)
        .size(900, 640);
    for (k, (phi, c)) in curves.enumerate() {
        plot.push(
            Series::line(format!("simulated φ = {phi:.2}"), c.clone())
                .marker(Marker::Circle)
                .color(k),
        );
        plot.push(
            Series::line(
                format!("Carlson φ = {phi:.2}"),
                dense.iter().map(|&h| (h, fit(phi, h))).collect(),
            )
            .color(k)
            .style(LineStyle::Dashed),
        );
    }
    plot
}
