//! Direct (near-field) sums with the exact pair kernels of Eqs. 3 and 8, in a
//! structure-of-arrays layout whose inner loops the compiler vectorizes.
//!
//! The pair algebra is the crate's one kernel ([`crate::field::pair`], also behind
//! [`crate::dipole::dipole_field`] and [`crate::dipole::dipole_force`]), evaluated for four
//! pairs at a time (unfused lanes, `Wide<4, false>`, then one `f64` lane for the remainder)
//! and for both particles of a pair from one $1/r$; the prefactor $\mu_0/4\pi$ is applied
//! by the caller, once. Unfused lanes execute the same IEEE operations on every
//! instruction set, so the multi-versioned passes ([`super::dispatch`]) agree bitwise.
//! Results agree with the pair functions to rounding (`tests`). Exactly coincident
//! particles are skipped ($u = 0$ where $r = 0$, the kernel's rule for a dropped pair), so
//! they cannot spoil the other particles.

// Index loops over fixed-width lanes and coefficient tables are deliberate: they are
// what the compiler vectorizes.
#![allow(clippy::needless_range_loop)]

use std::ops::Range;

use glam::DVec3;

use crate::field::lane::{Lane, Wide};
use crate::field::pair::{accumulate, dot, Pair};

/// Positions, moments and accumulated fields and forces of the sorted particles.
#[derive(Debug, Clone, Default)]
pub(super) struct Soa {
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) mx: Vec<f64>,
    pub(super) my: Vec<f64>,
    pub(super) mz: Vec<f64>,
    pub(super) bx: Vec<f64>,
    pub(super) by: Vec<f64>,
    pub(super) bz: Vec<f64>,
    pub(super) fx: Vec<f64>,
    pub(super) fy: Vec<f64>,
    pub(super) fz: Vec<f64>,
}

const W: usize = 4;

impl Soa {
    /// Sets the positions (sorted order).
    pub(super) fn set_positions(&mut self, pos: &[DVec3]) {
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v.clear();
        }
        self.x.extend(pos.iter().map(|p| p.x));
        self.y.extend(pos.iter().map(|p| p.y));
        self.z.extend(pos.iter().map(|p| p.z));
    }

    /// Sets the moments in sorted order (`perm[k]` is the caller's index of particle `k`)
    /// and zeroes the accumulators (forces only if `forces`).
    pub(super) fn set_moments(&mut self, moments: &[DVec3], perm: &[u32], forces: bool) {
        for v in [&mut self.mx, &mut self.my, &mut self.mz] {
            v.clear();
        }
        self.mx.extend(perm.iter().map(|&k| moments[k as usize].x));
        self.my.extend(perm.iter().map(|&k| moments[k as usize].y));
        self.mz.extend(perm.iter().map(|&k| moments[k as usize].z));
        let n = perm.len();
        for v in [&mut self.bx, &mut self.by, &mut self.bz] {
            v.clear();
            v.resize(n, 0.0);
        }
        for v in [&mut self.fx, &mut self.fy, &mut self.fz] {
            v.clear();
            if forces {
                v.resize(n, 0.0);
            }
        }
    }

    #[inline(always)]
    pub(super) fn moment(&self, k: usize) -> DVec3 {
        DVec3::new(self.mx[k], self.my[k], self.mz[k])
    }

    /// Bytes held.
    pub(super) fn bytes(&self) -> usize {
        [
            &self.x, &self.y, &self.z, &self.mx, &self.my, &self.mz, &self.bx, &self.by, &self.bz,
            &self.fx, &self.fy, &self.fz,
        ]
        .iter()
        .map(|v| v.capacity() * 8)
        .sum()
    }

    /// The positions and moments (shared) with the accumulators (exclusive), for the
    /// direct sums, and the moments again for the far-field passes, which can then run at
    /// the same time.
    pub(super) fn views(&mut self) -> (Near<'_>, [&[f64]; 3]) {
        let Soa {
            x,
            y,
            z,
            mx,
            my,
            mz,
            bx,
            by,
            bz,
            fx,
            fy,
            fz,
        } = self;
        let (mx, my, mz): (&[f64], &[f64], &[f64]) = (mx, my, mz);
        (
            Near {
                x,
                y,
                z,
                mx,
                my,
                mz,
                bx,
                by,
                bz,
                fx,
                fy,
                fz,
            },
            [mx, my, mz],
        )
    }
}

/// What the direct sums do with the prepared inverse distances $u = 1/r$ of their pairs
/// (one `f64` per pair, in the order the sums visit them).
pub(super) const COMPUTE: u8 = 0;
/// Compute $u$ and store it.
pub(super) const FILL: u8 = 1;
/// Read $u$ instead of computing it (the same bits as computed).
pub(super) const LOAD: u8 = 2;

/// A view of a [`Soa`] for the direct sums: positions and moments read, fields and forces
/// accumulated.
pub(super) struct Near<'a> {
    x: &'a [f64],
    y: &'a [f64],
    z: &'a [f64],
    mx: &'a [f64],
    my: &'a [f64],
    mz: &'a [f64],
    bx: &'a mut [f64],
    by: &'a mut [f64],
    bz: &'a mut [f64],
    fx: &'a mut [f64],
    fy: &'a mut [f64],
    fz: &'a mut [f64],
}

impl Near<'_> {
    /// All pairs `i < j` within `r`; with `MODE` [`FILL`] or [`LOAD`], their inverse
    /// distances are `u[*at..]`, and `*at` advances by the number of pairs.
    #[inline(always)]
    pub(super) fn self_block<const FORCES: bool, const MODE: u8>(
        &mut self,
        r: Range<usize>,
        u: &mut [f64],
        at: &mut usize,
    ) {
        for i in r.clone() {
            self.row::<FORCES, MODE>(i, i + 1..r.end, u, at);
        }
    }

    /// All pairs between the disjoint ranges `a` and `b` (`u`, `at` as in
    /// [`self_block`](Self::self_block)).
    #[inline(always)]
    pub(super) fn pair_block<const FORCES: bool, const MODE: u8>(
        &mut self,
        a: Range<usize>,
        b: Range<usize>,
        u: &mut [f64],
        at: &mut usize,
    ) {
        // the longer range in the vectorized inner loop
        let (a, b) = if a.len() <= b.len() { (a, b) } else { (b, a) };
        for i in a {
            self.row::<FORCES, MODE>(i, b.clone(), u, at);
        }
    }

    /// Particle `i` with every particle of `js` (not containing `i`), both ways.
    #[inline(always)]
    fn row<const FORCES: bool, const MODE: u8>(
        &mut self,
        i: usize,
        js: Range<usize>,
        ucache: &mut [f64],
        at: &mut usize,
    ) {
        let Near {
            x,
            y,
            z,
            mx,
            my,
            mz,
            bx,
            by,
            bz,
            fx,
            fy,
            fz,
        } = self;
        let (xi, yi, zi) = (x[i], y[i], z[i]);
        let (mxi, myi, mzi) = (mx[i], my[i], mz[i]);
        let n = js.len();
        let x = &x[js.clone()];
        let y = &y[js.clone()];
        let z = &z[js.clone()];
        let mx = &mx[js.clone()];
        let my = &my[js.clone()];
        let mz = &mz[js.clone()];
        let (bx, by, bz) = (
            &mut bx[js.clone()],
            &mut by[js.clone()],
            &mut bz[js.clone()],
        );
        let (fx, fy, fz) = if FORCES {
            (
                &mut fx[js.clone()],
                &mut fy[js.clone()],
                &mut fz[js.clone()],
            )
        } else {
            (&mut fx[..0], &mut fy[..0], &mut fz[..0])
        };
        let uc: &mut [f64] = if MODE == COMPUTE {
            &mut []
        } else {
            let s = &mut ucache[*at..*at + n];
            *at += n;
            s
        };
        let mut acc = [[N4::splat(0.0); 3]; 2];
        let nb = n / W * W;
        let pi = [N4::splat(xi), N4::splat(yi), N4::splat(zi)];
        let mi = [N4::splat(mxi), N4::splat(myi), N4::splat(mzi)];
        let mut k = 0;
        while k < nb {
            let pj = [N4::load(&x[k..]), N4::load(&y[k..]), N4::load(&z[k..])];
            let mj = [N4::load(&mx[k..]), N4::load(&my[k..]), N4::load(&mz[k..])];
            let mut u = if MODE == LOAD {
                N4::load(&uc[k..])
            } else {
                N4::splat(0.0)
            };
            let t = both_ways::<N4, FORCES, MODE>(&pi, &mi, &pj, &mj, &mut acc, &mut u);
            if MODE == FILL {
                u.store(&mut uc[k..]);
            }
            for (c, b) in [&mut *bx, &mut *by, &mut *bz].into_iter().enumerate() {
                (N4::load(&b[k..]) + t.field_j[c]).store(&mut b[k..]);
            }
            if FORCES {
                for (c, f) in [&mut *fx, &mut *fy, &mut *fz].into_iter().enumerate() {
                    (N4::load(&f[k..]) - t.force_i[c]).store(&mut f[k..]);
                }
            }
            k += W;
        }
        let pi1 = [xi, yi, zi];
        let mi1 = [mxi, myi, mzi];
        for j in nb..n {
            let l = j - nb;
            let mut tail = [[0.0f64; 3]; 2];
            let mut u = if MODE == LOAD { uc[j] } else { 0.0 };
            let t = both_ways::<f64, FORCES, MODE>(
                &pi1,
                &mi1,
                &[x[j], y[j], z[j]],
                &[mx[j], my[j], mz[j]],
                &mut tail,
                &mut u,
            );
            if MODE == FILL {
                uc[j] = u;
            }
            for c in 0..3 {
                acc[0][c].0[l] += tail[0][c];
            }
            bx[j] += t.field_j[0];
            by[j] += t.field_j[1];
            bz[j] += t.field_j[2];
            if FORCES {
                for c in 0..3 {
                    acc[1][c].0[l] += tail[1][c];
                }
                fx[j] -= t.force_i[0];
                fy[j] -= t.force_i[1];
                fz[j] -= t.force_i[2];
            }
        }
        self.bx[i] += acc[0][0].sum();
        self.by[i] += acc[0][1].sum();
        self.bz[i] += acc[0][2].sum();
        if FORCES {
            self.fx[i] += acc[1][0].sum();
            self.fy[i] += acc[1][1].sum();
            self.fz[i] += acc[1][2].sum();
        }
    }
}

/// Four unfused lanes: the same IEEE operations on every instruction set.
type N4 = Wide<W, false>;

/// What a pair gives the other particle: the field at $j$ and the force on $i$ (to be
/// subtracted from $j$), without $\mu_0/4\pi$.
struct Reverse<L> {
    field_j: [L; 3],
    force_i: [L; 3],
}

/// Particle $i$ (position `pi`, moment `mi`) with the lanes of particles `pj`, `mj`: adds
/// the field at $i$ (and, with `FORCES`, the force on $i$) to `acc` and returns the field
/// at each $j$ and the force on $i$ from each $j$. A pair at $r = 0$ is dropped. With
/// `MODE` [`LOAD`] the pair's $u = 1/r$ is read from `u`, otherwise computed (and written to
/// `u`).
#[inline(always)]
fn both_ways<L: Lane, const FORCES: bool, const MODE: u8>(
    pi: &[L; 3],
    mi: &[L; 3],
    pj: &[L; 3],
    mj: &[L; 3],
    acc: &mut [[L; 3]; 2],
    u: &mut L,
) -> Reverse<L> {
    let p = if MODE == LOAD {
        // the same subtractions as `Pair::separation`
        let d = [pi[0] - pj[0], pi[1] - pj[1], pi[2] - pj[2]];
        Pair::new(d, *u)
    } else {
        let (d, r2) = Pair::separation(pi, pj);
        *u = r2.inv_sqrt().keep_positive(r2);
        Pair::new(d, *u)
    };
    let d = p.d;
    let (mjd, mid) = (dot(mj, &d), dot(mi, &d));
    accumulate(&mut acc[0], p.u3, &p.field_terms(mj, mjd));
    let bj = p.field_terms(mi, mid);
    let field_j = [p.u3 * bj[0], p.u3 * bj[1], p.u3 * bj[2]];
    let mut force_i = [L::splat(0.0); 3];
    if FORCES {
        let s = L::splat(3.0) * p.u5();
        let g = p.force_terms(mi, mj, mid, mjd);
        force_i = [s * g[0], s * g[1], s * g[2]];
        for c in 0..3 {
            acc[1][c] = acc[1][c] + force_i[c];
        }
    }
    Reverse { field_j, force_i }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::consts::MU0_OVER_4PI;
    use crate::dipole::{dipole_field, dipole_force};

    #[test]
    fn blocks_match_the_dipole_kernels() {
        // 11 particles: blocks of 4 plus remainders; one coincident pair (3 and 7).
        let mut pos: Vec<DVec3> = (0..11)
            .map(|k| {
                let t = k as f64;
                DVec3::new((1.3 * t).sin(), (0.7 * t).cos(), 0.3 * t) * 1e-6
            })
            .collect();
        pos[7] = pos[3];
        let mom: Vec<DVec3> = (0..11)
            .map(|k| DVec3::new(0.1 * k as f64, -0.2, 1.0) * 1e-13)
            .collect();
        let perm: Vec<u32> = (0..11).collect();
        let mut s = Soa::default();
        s.set_positions(&pos);
        s.set_moments(&mom, &perm, true);
        let (mut near, _) = s.views();
        let (u, at) = (&mut [][..], &mut 0);
        near.self_block::<true, COMPUTE>(0..5, u, at);
        near.pair_block::<true, COMPUTE>(0..5, 5..11, u, at);
        near.self_block::<true, COMPUTE>(5..11, u, at);
        for i in 0..11 {
            let (mut b, mut f) = (DVec3::ZERO, DVec3::ZERO);
            for j in 0..11 {
                if (pos[i] - pos[j]).length_squared() > 0.0 {
                    b += dipole_field(pos[i] - pos[j], mom[j]);
                    f += dipole_force(pos[i] - pos[j], mom[i], mom[j]);
                }
            }
            let got_b = MU0_OVER_4PI * DVec3::new(s.bx[i], s.by[i], s.bz[i]);
            let got_f = MU0_OVER_4PI * DVec3::new(s.fx[i], s.fy[i], s.fz[i]);
            // same formulas, different summation order: rounding only
            assert!(
                (got_b - b).length() <= 1e-13 * b.length(),
                "{i}: {got_b} vs {b}"
            );
            assert!(
                (got_f - f).length() <= 1e-13 * f.length(),
                "{i}: {got_f} vs {f}"
            );
        }
    }
}
