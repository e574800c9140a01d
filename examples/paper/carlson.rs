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
//! Files: `carlson_comparison.csv`, `carlson_comparison.svg`.

use std::error::Error;

use mrfluid::MU0;

use super::csv::Csv;
use super::fig1::MU0_MS;
use super::inverse::{carlson_chi, carlson_mu0_m};
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::suspension::{demag, intrinsic, sweeps, SweepParams};
use super::{Config, Output};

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

    let mut csv = Csv::create(
        &out.path("carlson_comparison.csv"),
        &[
            "phi",
            "mu0*H_applied [T]",
            "mu0*H_in = mu0*H_applied - mu0*M/3 [T]",
            "mu0*M simulated [T]",
            "mu0*M Carlson (2005) at H_in [T]",
        ],
    )?;
    for (s, c) in all.iter().zip(&sim) {
        for (r, (h, m)) in s.rows.iter().zip(c) {
            csv.row(&[s.phi, r.b_applied, *h, *m, carlson_mu0_m(s.phi, *h)])?;
        }
    }
    csv.finish()?;

    let h_max = sim.iter().flatten().map(|p| p.0).fold(0.0f64, f64::max);
    let dense: Vec<f64> = (0..=200).map(|i| h_max * i as f64 / 200.0).collect();
    let mut plot = Plot::new(
        format!(
            "Simulated MRF (N = {}, χ_mat = 5.7, {}) vs Carlson (2005) empirical fit",
            all[0].n, cfg.structure
        ),
        Axis::linear("internal field μ₀H_in [T]").range(0.0, h_max),
        Axis::linear("μ₀M [T]"),
    )
    .legend(Legend::LowerRight)
    .size(900, 640);
    for (k, (s, c)) in all.iter().zip(&sim).enumerate() {
        plot.push(
            Series::line(format!("simulated φ = {:.2}", s.phi), c.clone())
                .marker(Marker::Circle)
                .color(k),
        );
        plot.push(
            Series::line(
                format!("Carlson φ = {:.2}", s.phi),
                dense
                    .iter()
                    .map(|&h| (h, carlson_mu0_m(s.phi, h)))
                    .collect(),
            )
            .color(k)
            .style(LineStyle::Dashed),
        );
    }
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
    Ok(())
}
