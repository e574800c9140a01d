//! Stage `contact`: what the point-dipole model misses near contact. Two identical
//! magnetizable spheres in a uniform field along their line of centres: the mutual moment
//! enhancement $m/m_0$ of the point-dipole model (REFERENCE.md section 2,
//! $1/(1 - 2\beta (a/r)^3)$) against the exact linear magnetostatic solution with all
//! multipoles.
//!
//! # The exact solution (linear material, relative permeability $\mu = 1 + \chi_\mathrm{mat}$)
//! With sphere 1 at the origin, sphere 2 at $d\hat z$ and $\phi_\mathrm{out} = -H_0 z +
//! \sum_l A_l r_1^{-(l+1)} P_l(\cos\theta_1) + \sum_l B_l r_2^{-(l+1)} P_l(\cos\theta_2)$, the
//! antisymmetry of the potential about the mid-plane gives $B_l = (-1)^{l+1}A_l$. Re-expanding
//! sphere 2's multipoles about sphere 1,
//! $r_2^{-(n+1)}P_n(\cos\theta_2) = (-1)^n\sum_l \binom{l+n}{n} r_1^l P_l(\cos\theta_1)/d^{l+n+1}$,
//! and matching potential and normal induction on sphere 1 for each $l$ gives the linear
//! system (lengths in units of the radius $a$)
//! $$A_l - \gamma_l\sum_{n\ge1}\binom{l+n}{n}d^{-(l+n+1)}A_n = \gamma_l H_0\,\delta_{l1},\qquad
//! \gamma_l = \frac{l(\mu-1)}{l(\mu+1)+1},$$
//! truncated at $l \le L$ and solved densely (the classical two-sphere multipole problem;
//! the library's `mrfluid::two_sphere` solves it, for unequal spheres and any field
//! direction too). The dipole moment is $4\pi A_1$, so $m/m_0 =
//! A_1/(\beta H_0)$ with $\beta = \gamma_1 = (\mu-1)/(\mu+2)$. Keeping only $l = n = 1$ gives
//! back the point-dipole result exactly. At contact ($d = 2$) the series converges slowly,
//! the more slowly the larger $\mu$: for $\chi_\mathrm{mat} = 5.7$ 50 multipoles give 7
//! digits, for $\chi_\mathrm{mat} = 1000$ the value still grows by $2\cdot10^{-3}$ from
//! $L = 800$ to $L = 1600$. The stage prints the change from $L/2$ to $L$.
//!
//! Files: `contact_pair_enhancement.csv`, `contact_pair_enhancement.svg`.

use std::error::Error;

use super::fig1::CHI_MAT;
use super::plot::{Axis, Legend, LineStyle, Plot, Series};
use super::suspension::beta;
use super::{Config, Output};
use mrfluid::glam::DVec3;
use mrfluid::io::CsvWriter;
use mrfluid::two_sphere::{TwoSphereError, TwoSpheres};

/// Multipole order of the exact solution on the gap curve (default mode).
pub const L_CURVE: usize = 400;
/// Multipole order of the exact solution at contact (default mode).
pub const L_CONTACT: usize = 1600;
/// $\chi_\mathrm{mat}$ values compared: the paper's 5.7 and a nearly ideal soft iron.
pub const CHI_MATS: [f64; 2] = [CHI_MAT, 1000.0];

/// Point-dipole enhancement of each sphere of a pair along the field at centre distance
/// `d` (in radii).
pub fn dipole_pair(beta: f64, d: f64) -> f64 {
    1.0 / (1.0 - 2.0 * beta / (d * d * d))
}

/// Exact (multipole) enhancement $m/m_0$ of each sphere of a pair along the field, for a
/// material susceptibility `chi_mat`, centre distance `d` (in radii, `>= 2`), multipoles up
/// to `l_max`: the library's [`mrfluid::two_sphere`] (equal spheres: the mirror-reduced
/// system written out above).
pub fn exact_pair(chi_mat: f64, d: f64, l_max: usize) -> f64 {
    let solve = || -> Result<f64, TwoSphereError> {
        let pair = TwoSpheres::new(1.0, 1.0, chi_mat, chi_mat)?;
        let s = pair.solve(DVec3::Z * d, DVec3::Z, l_max.clamp(1, 4096))?;
        Ok(s.moments[0].z / pair.isolated_moment(0, DVec3::Z).z)
    };
    // radii 1, chi_mat >= 0 and d >= 2 are valid by the callers' construction
    solve().unwrap_or(f64::NAN)
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let l_max = cfg.pick(200, L_CURVE, 2 * L_CURVE);
    let l_contact = cfg.pick(400, L_CONTACT, 2 * L_CONTACT);
    // Log-spaced gaps from 1e-3 to 2 radii (the contact values are in the summary).
    let gaps = super::disc::log_space(1e-3, 2.0, 41);
    let mut header = vec!["gap (r - 2a)/a".to_string()];
    for c in CHI_MATS {
        header.push(format!("m/m0 exact chi_mat = {c}"));
        header.push(format!("m/m0 point dipole chi_mat = {c}"));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("contact_pair_enhancement.csv"), &header)?;
    let mut exact = vec![Vec::new(); CHI_MATS.len()];
    for &g in &gaps {
        let mut row = vec![g];
        for (k, &c) in CHI_MATS.iter().enumerate() {
            let e = exact_pair(c, 2.0 + g, l_max);
            exact[k].push(e);
            row.push(e);
            row.push(dipole_pair(beta(c), 2.0 + g));
        }
        csv.write_row(&row)?;
    }
    csv.flush()?;

    let mut plot = Plot::new(
        "Touching pair along the field: moment enhancement, exact vs point dipoles",
        Axis::log("gap (r − 2a)/a").range(1e-3, 2.0),
        Axis::linear("m/m₀ of each sphere").range(1.0, 2.0),
    )
    .legend(Legend::UpperRight)
    .size(900, 620);
    for (k, &c) in CHI_MATS.iter().enumerate() {
        plot.push(
            Series::line(
                format!("exact (multipoles ≤ {l_max}), χ_mat = {c}"),
                gaps.iter().copied().zip(exact[k].iter().copied()).collect(),
            )
            .color(k),
        );
        plot.push(
            Series::line(
                format!("point dipoles, χ_mat = {c}"),
                gaps.iter()
                    .map(|&g| (g, dipole_pair(beta(c), 2.0 + g)))
                    .collect(),
            )
            .color(k)
            .style(LineStyle::Dashed),
        );
    }
    plot.save_svg(&out.path("contact_pair_enhancement.svg"))?;

    for &c in &CHI_MATS {
        let e = exact_pair(c, 2.0, l_contact);
        let e_half = exact_pair(c, 2.0, l_contact / 2);
        let dip = dipole_pair(beta(c), 2.0);
        out.row(
            format!("touching pair along the field, chi_mat = {c}: m/m0 exact / point dipole"),
            format!(
                "{e:.4} / {dip:.4} (excess over 1: x{:.2}; L = {l_contact}, change from L/2 {:.1e})",
                (e - 1.0) / (dip - 1.0),
                (e - e_half).abs()
            ),
            if c > 100.0 {
                "point dipoles, beta -> 1: 4/3"
            } else {
                "REFERENCE.md dipole value 1.195876"
            },
        );
    }
    Ok(())
}
