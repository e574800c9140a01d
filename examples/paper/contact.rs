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
//! truncated at $l \le L$ and solved densely (this is the classical two-sphere multipole
//! problem, solved here from scratch). The dipole moment is $4\pi A_1$, so $m/m_0 =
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
use mrfluid::io::CsvWriter;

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
/// to `l_max`.
pub fn exact_pair(chi_mat: f64, d: f64, l_max: usize) -> f64 {
    let mu = 1.0 + chi_mat;
    let l_max = l_max.max(1);
    let mut ln_fact = vec![0.0f64; 2 * l_max + 2];
    for k in 1..ln_fact.len() {
        ln_fact[k] = ln_fact[k - 1] + (k as f64).ln();
    }
    let ln_d = d.ln();
    let gamma = |l: usize| l as f64 * (mu - 1.0) / (l as f64 * (mu + 1.0) + 1.0);
    // Row l-1: A_l - gamma_l sum_n K_ln A_n = gamma_l delta_l1 (H0 = 1).
    let n = l_max;
    let mut a = vec![0.0f64; n * n];
    let mut rhs = vec![0.0f64; n];
    for l in 1..=n {
        let g = gamma(l);
        for m in 1..=n {
            let ln_k = ln_fact[l + m] - ln_fact[l] - ln_fact[m] - (l + m + 1) as f64 * ln_d;
            a[(l - 1) * n + (m - 1)] = -g * ln_k.exp();
        }
        a[(l - 1) * n + (l - 1)] += 1.0;
    }
    rhs[0] = gamma(1);
    let x = solve_dense(&mut a, &mut rhs, n);
    x[0] / gamma(1)
}

/// Gaussian elimination with partial pivoting of the `n x n` row-major `a` x = `b`.
fn solve_dense(a: &mut [f64], b: &mut [f64], n: usize) -> Vec<f64> {
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))
            .unwrap_or(col);
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        let d = a[col * n + col];
        for row in (col + 1)..n {
            let f = a[row * n + col] / d;
            if f != 0.0 {
                for k in col..n {
                    a[row * n + k] -= f * a[col * n + k];
                }
                b[row] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = ((row + 1)..n).map(|k| a[row * n + k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row * n + row];
    }
    x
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
