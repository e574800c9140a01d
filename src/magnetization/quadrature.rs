//! Adaptive Gauss-Legendre quadrature of a magnetization law, behind the default
//! [`MagnetizationModel::coenergy_density`](super::MagnetizationModel::coenergy_density).
//!
//! $\Phi(H) = \int_0^H M(h)\\,\mathrm dh$ is split at $h_0 = M_S/\chi$ (the field at which
//! the initial tangent reaches saturation) and then on the doubling intervals
//! $[2^k h_0, 2^{k+1} h_0]$, so that a huge $H$ costs about $\log_2(H/h_0)$ pieces instead
//! of a deep bisection towards the origin. Each piece is integrated by 8-point
//! Gauss-Legendre and bisected until the two halves agree with the whole to a relative
//! $10^{-15}$ of the running total (or a depth of 48 is reached, which only a law with a
//! jump or a kink needs).

use std::sync::OnceLock;

use super::MagnetizationModel;

/// Number of Gauss-Legendre points per panel.
const POINTS: usize = 8;
/// Deepest bisection of one piece.
const MAX_DEPTH: u32 = 48;
/// Relative acceptance of a panel against the magnitude of the integral so far.
const RELATIVE: f64 = 1e-15;

/// Nodes and weights of the `POINTS`-point Gauss-Legendre rule on $[-1, 1]$, found by
/// Newton's method on the Legendre polynomial (three-term recurrence) from Tricomi's
/// estimate of each root; exact to a few ulps.
fn rule() -> &'static [(f64, f64); POINTS] {
    static RULE: OnceLock<[(f64, f64); POINTS]> = OnceLock::new();
    RULE.get_or_init(|| {
        let n = POINTS as f64;
        // P_n(x) and P_n^\prime(x) by the recurrence (j+1) P_{j+1} = (2j+1) x P_j - j P_{j-1}.
        let legendre = |x: f64| {
            let (mut p0, mut p1) = (1.0, x);
            for j in 1..POINTS {
                let j = j as f64;
                let p2 = ((2.0 * j + 1.0) * x * p1 - j * p0) / (j + 1.0);
                p0 = p1;
                p1 = p2;
            }
            (p1, n * (x * p1 - p0) / (x * x - 1.0))
        };
        let mut out = [(0.0, 0.0); POINTS];
        for (k, slot) in out.iter_mut().enumerate() {
            let mut x = (std::f64::consts::PI * (k as f64 + 0.75) / (n + 0.5)).cos();
            for _ in 0..100 {
                let (p, dp) = legendre(x);
                let dx = p / dp;
                x -= dx;
                if dx.abs() <= 1e-16 {
                    break;
                }
            }
            let dp = legendre(x).1;
            *slot = (x, 2.0 / ((1.0 - x * x) * dp * dp));
        }
        out
    })
}

/// Gauss-Legendre estimate of $\int_a^b M$.
fn panel<L: MagnetizationModel + ?Sized>(law: &L, a: f64, b: f64) -> f64 {
    let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
    half * rule()
        .iter()
        .map(|&(x, w)| w * law.magnetization(mid + half * x))
        .sum::<f64>()
}

/// $\int_a^b M$ by adaptive bisection, accepting a panel when its halves agree with it to
/// `RELATIVE` of `scale + |estimate|` (`scale`: the integral accumulated so far).
fn adaptive<L: MagnetizationModel + ?Sized>(law: &L, a: f64, b: f64, scale: f64) -> f64 {
    let mut total = 0.0f64;
    // (a, b, estimate, depth); depth-first from the left
    let mut stack = vec![(a, b, panel(law, a, b), 0u32)];
    while let Some((a, b, whole, depth)) = stack.pop() {
        let m = 0.5 * (a + b);
        let (left, right) = (panel(law, a, m), panel(law, m, b));
        let halves = left + right;
        let tol = RELATIVE * (scale.abs() + total.abs() + halves.abs());
        if (halves - whole).abs() <= tol || depth >= MAX_DEPTH || !(m > a && m < b) {
            total += halves;
        } else {
            stack.push((m, b, right, depth + 1));
            stack.push((a, m, left, depth + 1));
        }
    }
    total
}

/// $\int_0^{\lvert H\rvert} M(h)\\,\mathrm dh$ [A²/m²] of `law` (even in `h`), by adaptive
/// Gauss-Legendre quadrature on doubling pieces; `+inf` for an infinite field, NaN for NaN.
pub(crate) fn field_integral<L: MagnetizationModel + ?Sized>(law: &L, h: f64) -> f64 {
    let h = h.abs();
    if h.is_nan() {
        return f64::NAN;
    }
    if h == 0.0 {
        return 0.0;
    }
    if h.is_infinite() {
        return f64::INFINITY;
    }
    let knee = law.saturation() / law.susceptibility();
    let knee = if knee > 0.0 && knee.is_finite() {
        knee
    } else {
        h
    };
    let mut a = 0.0;
    let mut b = knee.min(h);
    let mut total = 0.0;
    loop {
        total += adaptive(law, a, b, total);
        if b >= h {
            return total;
        }
        a = b;
        b = (2.0 * b).min(h);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_integrates_polynomials_of_degree_15_exactly() {
        // An 8-point Gauss rule is exact up to degree 2n - 1 = 15: int_{-1}^{1} x^k is
        // 2/(k+1) for even k and 0 for odd k; rounding of 8 terms of size 1: 1e-15.
        for k in 0..16 {
            let q: f64 = rule().iter().map(|&(x, w)| w * x.powi(k)).sum();
            let exact = if k % 2 == 0 {
                2.0 / (f64::from(k) + 1.0)
            } else {
                0.0
            };
            assert!((q - exact).abs() < 1e-15, "x^{k}: {q} vs {exact}");
        }
    }
}
