//! Restarted GMRES on vectors of `DVec3`, for the tangent (linearized) self-consistent
//! problem.

use std::ops::ControlFlow;

use glam::DVec3;

use super::{dot, norm};

/// How [`gmres`] ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GmresOutcome {
    /// Matrix-vector products.
    pub matvecs: usize,
    /// Final relative residual (the recurrence's estimate when stopped inside a cycle).
    pub residual: f64,
    /// Whether the residual reached the tolerance.
    pub converged: bool,
    /// Whether the observer stopped the iteration (then `x` is not a solution).
    pub stopped: bool,
}

/// Scratch for [`gmres`]: the Krylov basis and the small Hessenberg problem.
#[derive(Debug, Clone, Default)]
pub(crate) struct GmresWorkspace {
    basis: Vec<Vec<DVec3>>,
    w: Vec<DVec3>,
    r: Vec<DVec3>,
}

/// Solves $A x = b$ by GMRES(`restart`) from the initial `x`, stopping at
/// $\lVert b - Ax\rVert \le$ `tol` $\lVert b\rVert$ or after `max_matvecs` products.
/// `matvec(v, out)` writes $A v$. `observe(matvecs, relative residual)` is called after
/// every product (with the residual known at that point: the true one after a restart's
/// product, the recurrence's estimate inside a cycle); `Break` stops at once, leaving `x`
/// part-way.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gmres(
    matvec: &mut dyn FnMut(&[DVec3], &mut [DVec3]),
    b: &[DVec3],
    x: &mut [DVec3],
    tol: f64,
    restart: usize,
    max_matvecs: usize,
    ws: &mut GmresWorkspace,
    observe: &mut dyn FnMut(usize, f64) -> ControlFlow<()>,
) -> GmresOutcome {
    let n = b.len();
    let bnorm = norm(b);
    let end = |matvecs: usize, residual: f64, stopped: bool| GmresOutcome {
        matvecs,
        residual,
        converged: !stopped && residual <= tol,
        stopped,
    };
    if bnorm == 0.0 {
        x.fill(DVec3::ZERO);
        return end(0, 0.0, false);
    }
    ws.w.resize(n, DVec3::ZERO);
    ws.r.resize(n, DVec3::ZERO);
    while ws.basis.len() < restart + 1 {
        ws.basis.push(Vec::new());
    }
    for v in ws.basis.iter_mut() {
        v.resize(n, DVec3::ZERO);
    }
    let mut matvecs = 0;
    let mut rel;
    let m = restart;
    let mut h = vec![0.0; (m + 1) * m];
    let mut cs = vec![0.0; m];
    let mut sn = vec![0.0; m];
    let mut g = vec![0.0; m + 1];
    loop {
        // r = b - A x
        matvec(x, &mut ws.r);
        matvecs += 1;
        for i in 0..n {
            ws.r[i] = b[i] - ws.r[i];
        }
        let beta = norm(&ws.r);
        rel = beta / bnorm;
        if rel <= tol || matvecs >= max_matvecs || !rel.is_finite() {
            // the last product is reported too, so that `done` reaches the count returned
            let stopped = observe(matvecs, rel).is_break();
            return end(matvecs, rel, stopped);
        }
        if observe(matvecs, rel).is_break() {
            return end(matvecs, rel, true);
        }
        for i in 0..n {
            ws.basis[0][i] = ws.r[i] / beta;
        }
        g.fill(0.0);
        g[0] = beta;
        h.fill(0.0);
        let mut k_used = 0;
        for k in 0..m {
            let (head, tail) = ws.basis.split_at_mut(k + 1);
            matvec(&head[k], &mut ws.w);
            matvecs += 1;
            // Modified Gram-Schmidt.
            for (j, vj) in head.iter().enumerate() {
                let hj = dot(&ws.w, vj);
                h[j * m + k] = hj;
                for i in 0..n {
                    ws.w[i] -= hj * vj[i];
                }
            }
            let hn = norm(&ws.w);
            h[(k + 1) * m + k] = hn;
            if hn > 0.0 {
                for i in 0..n {
                    tail[0][i] = ws.w[i] / hn;
                }
            }
            // Apply previous rotations, then a new one.
            for j in 0..k {
                let (a, bb) = (h[j * m + k], h[(j + 1) * m + k]);
                h[j * m + k] = cs[j] * a + sn[j] * bb;
                h[(j + 1) * m + k] = -sn[j] * a + cs[j] * bb;
            }
            let (a, bb) = (h[k * m + k], h[(k + 1) * m + k]);
            let d = a.hypot(bb);
            cs[k] = if d > 0.0 { a / d } else { 1.0 };
            sn[k] = if d > 0.0 { bb / d } else { 0.0 };
            h[k * m + k] = d;
            h[(k + 1) * m + k] = 0.0;
            g[k + 1] = -sn[k] * g[k];
            g[k] *= cs[k];
            k_used = k + 1;
            rel = g[k + 1].abs() / bnorm;
            if observe(matvecs, rel).is_break() {
                return end(matvecs, rel, true);
            }
            if rel <= tol || matvecs >= max_matvecs || hn == 0.0 {
                break;
            }
        }
        // Back substitution for y, then x += V y.
        let mut y = vec![0.0; k_used];
        for i in (0..k_used).rev() {
            let mut s = g[i];
            for j in (i + 1)..k_used {
                s -= h[i * m + j] * y[j];
            }
            y[i] = if h[i * m + i] != 0.0 {
                s / h[i * m + i]
            } else {
                0.0
            };
        }
        for (j, yj) in y.iter().enumerate() {
            for i in 0..n {
                x[i] += *yj * ws.basis[j][i];
            }
        }
    }
}
