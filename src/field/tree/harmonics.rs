//! Solid harmonics and the expansion operators (P2M, M2M, M2L, L2L, L2P) of the fast
//! multipole method, for the magnetic scalar potential of point dipoles.
//!
//! # Conventions (internal)
//! With $P_n^m$ the associated Legendre functions including the Condon-Shortley phase and
//! $P_n^{-m} = (-1)^m \frac{(n-m)!}{(n+m)!}P_n^m$, the regular and irregular solid harmonics
//! are scaled as
//! $$ R_n^m(\mathbf r) = \frac{r^n}{(n+m)!}P_n^m(\cos\theta)e^{im\phi},\qquad
//!    I_n^m(\mathbf r) = \frac{(n-m)!}{r^{n+1}}P_n^m(\cos\theta)e^{im\phi}, $$
//! so that $R_n^{-m} = (-1)^m\overline{R_n^m}$ (likewise $I$) and
//! $1/|\mathbf r-\mathbf a| = \sum_{n,m}\overline{R_n^m(\mathbf a)}\\,I_n^m(\mathbf r)$ for
//! $a<r$. With $D_z=\partial_z$, $D_\pm=\pm\partial_x+i\partial_y$ they obey the ladder rules
//! $D_z R_n^m = R_{n-1}^m$, $D_\pm R_n^m = R_{n-1}^{m\pm1}$, $D_z I_n^m = -I_{n+1}^m$,
//! $D_\pm I_n^m = I_{n+1}^{m\pm1}$, from which every operator below follows.
//!
//! The potential of dipoles $\mathbf m_j$ at $\mathbf r_j$ is
//! $\Phi(\mathbf r) = \sum_j \mathbf m_j\cdot(\mathbf r-\mathbf r_j)/|\mathbf r-\mathbf r_j|^3$;
//! the field is $\mathbf B = -\frac{\mu_0}{4\pi}\nabla\Phi$ and the force on a dipole
//! $\mathbf m_i$ is $\mathbf F_i = -\frac{\mu_0}{4\pi}(\nabla\nabla\Phi)\\,\mathbf m_i$.
//! A multipole expansion about a centre $\mathbf c$ is
//! $\Phi = \sum M_n^m I_n^m(\mathbf r-\mathbf c)$ with
//! $M_n^m = \sum_j \overline{(\mathbf m_j\cdot\nabla)R_n^m}(\mathbf r_j-\mathbf c)$; a local
//! expansion is $\Phi = \sum L_n^m R_n^m(\mathbf r-\mathbf c)$. Both are real functions, so
//! only $m\ge0$ is stored: an expansion of order $p$ is a slice of $2\\,n_c$ numbers,
//! $n_c=(p+1)(p+2)/2$, the real parts of $(n,m)$ at [`idx`]`(n, m)` followed by the
//! imaginary parts.
//!
//! M2L, M2M and L2L translate along an arbitrary direction by rotating the expansion so that
//! the direction becomes the $z$ axis (a rotation about $z$, a fixed axis swap
//! $(x,y,z)\to(z,-y,x)$, a rotation about $z$, the swap again), translating along $z$
//! ($O(p^3)$, since only $m$-diagonal terms survive there) and rotating back. The swap
//! matrices are computed once, by projecting the rotated harmonics onto the unrotated ones
//! with a quadrature that is exact for these polynomials.

// Index loops over fixed-width lanes and coefficient tables are deliberate: they are
// what the compiler vectorizes.
#![allow(clippy::needless_range_loop)]

use glam::DVec3;

/// Largest expansion order supported.
pub(super) const MAX_ORDER: usize = 24;

/// Columns of a batched M2L: two expansions (one per cell) for each of `LANES / 2` pairs.
pub(super) const LANES: usize = 8;

/// One coefficient across the columns of a batch.
pub(super) type Row = [f64; LANES];

/// Scratch of the batched translations ([`Operators::m2l_batch`],
/// [`Operators::m2m_batch`], [`Operators::l2l_batch`]): one expansion per column, each
/// column with its own rotation and translation.
#[derive(Debug, Clone, Default)]
pub(super) struct Batch {
    /// Expansions, one per column: $2n_c$ rows (real parts, then imaginary parts).
    pub(super) x: Vec<Row>,
    y: Vec<Row>,
    /// Phases per column: $\cos m\alpha$, $\sin m\alpha$, $\cos m\beta$, $\sin m\beta$
    /// ($m = 0..p$ each, signs as in [`Rotation`]).
    e: Vec<Row>,
    /// Translation factors per column: $j!/d^{j+1}$ (M2L, $j\le 2p$) or $s^j/j!$ (M2M, L2L,
    /// $j\le p$).
    g: Vec<Row>,
}

impl Batch {
    /// Scratch for order `p`.
    pub(super) fn new(p: usize) -> Self {
        let nc = ncoef(p);
        Batch {
            x: vec![[0.0; LANES]; 2 * nc],
            y: vec![[0.0; LANES]; 2 * nc],
            e: vec![[0.0; LANES]; 4 * (p + 1)],
            g: vec![[0.0; LANES]; 2 * p + 1],
        }
    }

    /// Sets the rotation of column `col` taking `d` onto $+z$ (degrees $\le q$), or zero
    /// phases (`None`); returns $|d|$.
    fn set_rotation(&mut self, ops: &Operators, col: usize, d: Option<DVec3>, q: usize) -> f64 {
        let p = ops.p;
        match d {
            Some(d) => {
                let rot = Rotation::new(d, q);
                for m in 0..=q {
                    self.e[m][col] = rot.c1[m];
                    self.e[p + 1 + m][col] = rot.s1[m];
                    self.e[2 * (p + 1) + m][col] = rot.c2[m];
                    self.e[3 * (p + 1) + m][col] = rot.s2[m];
                }
                rot.dist
            }
            None => {
                for row in self.e.iter_mut() {
                    row[col] = 0.0;
                }
                0.0
            }
        }
    }

    /// Sets M2L pair `i` (columns `2i`: cell A, `2i + 1`: cell B) for `d` = centre(B) -
    /// centre(A) (scaled units) and translation order `q` ($\le p$), or clears it (`None`:
    /// the columns produce zeros).
    pub(super) fn set_pair(&mut self, ops: &Operators, i: usize, d: Option<DVec3>, q: usize) {
        let (c0, c1) = (2 * i, 2 * i + 1);
        let dist = self.set_rotation(ops, c0, d, q);
        for row in self.e.iter_mut() {
            row[c1] = row[c0];
        }
        if d.is_none() {
            for row in self.g.iter_mut() {
                row[c0] = 0.0;
                row[c1] = 0.0;
            }
            return;
        }
        // column c0: A -> B, along +z: (-1)^j j!/d^(j+1); column c1: B -> A: j!/d^(j+1)
        let inv_d = 1.0 / dist;
        let mut pw = inv_d;
        for j in 0..=2 * q {
            let v = ops.fact[j] * pw;
            self.g[j][c0] = if j.is_multiple_of(2) { v } else { -v };
            self.g[j][c1] = v;
            pw *= inv_d;
        }
    }

    /// Sets column `col` of an M2M or L2L batch: the shift `d` = centre(child) -
    /// centre(parent) (scaled units), or clears it (`None`: the column produces zeros).
    pub(super) fn set_shift(&mut self, ops: &Operators, col: usize, d: Option<DVec3>) {
        let p = ops.p;
        let s = self.set_rotation(ops, col, d, p);
        let mut pw = if d.is_some() { 1.0 } else { 0.0 };
        for j in 0..=p {
            self.g[j][col] = pw * ops.inv_fact[j];
            pw *= s;
        }
    }
}

/// $a b + c$: fused (one rounding, [`f64::mul_add`]) if `F`, else a product and a sum.
/// Only instantiated with `F = true` in functions compiled for a CPU with FMA, where it is
/// one instruction.
#[inline(always)]
fn madd<const F: bool>(a: f64, b: f64, c: f64) -> f64 {
    if F {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Index of the coefficient $(n, m)$, $0\le m\le n$, in a packed triangular array.
#[inline(always)]
pub(super) fn idx(n: usize, m: usize) -> usize {
    n * (n + 1) / 2 + m
}

/// Number of coefficients $(n, m)$ with $0\le m\le n\le p$.
pub(super) fn ncoef(p: usize) -> usize {
    (p + 1) * (p + 2) / 2
}

/// Which kind of expansion a rotation acts on (the swap matrices differ by a diagonal
/// scaling $(n-m)!(n+m)!$ between the two).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    /// Local expansion, in regular harmonics $R_n^m$.
    Local = 0,
    /// Multipole expansion, in irregular harmonics $I_n^m$.
    Multipole = 1,
}

/// The swap matrices of one kind, per degree: a cosine block (the real parts, $m = 0..n$)
/// and a sine block (the imaginary parts, $m = 1..n$). The swap keeps the parity in $y$,
/// so the two never mix.
#[derive(Debug, Clone, Default)]
struct Swap {
    re: Vec<f64>,
    im: Vec<f64>,
    off_re: Vec<usize>,
    off_im: Vec<usize>,
    /// The same matrices without their zeros: a row $m^\prime$ of degree $n$ only couples to
    /// inputs $m \equiv m^\prime + n$ (cosine block) or $m \equiv m^\prime + n + 1$ (sine block)
    /// modulo 2, so each block splits into two dense parity classes.
    classes: Vec<Class>,
    packed: Vec<f64>,
    /// Largest dropped entry relative to the largest entry of its row (checked in tests).
    max_dropped: f64,
}

/// A dense parity class of a swap block: outputs $m^\prime = $ `out0 + 2r`, inputs
/// $m = $ `in0 + 2c`, of degree `n`, in the sine block if `im`.
#[derive(Debug, Clone, Copy)]
struct Class {
    n: usize,
    im: bool,
    in0: usize,
    n_in: usize,
    out0: usize,
    n_out: usize,
    off: usize,
}

/// The frame rotation that takes a direction onto $+z$: phases of the two rotations about
/// $z$, $e^{-im\alpha}$ and $e^{-im\beta}$ for $m = 0..p$.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rotation {
    /// Length of the direction vector.
    pub(super) dist: f64,
    c1: [f64; MAX_ORDER + 1],
    s1: [f64; MAX_ORDER + 1],
    c2: [f64; MAX_ORDER + 1],
    s2: [f64; MAX_ORDER + 1],
}

impl Rotation {
    /// The rotation taking `d` onto $|d|\\,\hat z$, for expansions up to order `p`.
    pub(super) fn new(d: DVec3, p: usize) -> Self {
        let rho = (d.x * d.x + d.y * d.y).sqrt();
        let dist = (rho * rho + d.z * d.z).sqrt();
        let (cphi, sphi) = if rho > 0.0 {
            (d.x / rho, d.y / rho)
        } else {
            (1.0, 0.0)
        };
        let (cth, sth) = if dist > 0.0 {
            (d.z / dist, rho / dist)
        } else {
            (1.0, 0.0)
        };
        // alpha = pi/2 - phi brings d into the yz plane; beta = theta (see module docs).
        let (a_re, a_im) = (sphi, -cphi);
        let (b_re, b_im) = (cth, -sth);
        let mut r = Rotation {
            dist,
            c1: [0.0; MAX_ORDER + 1],
            s1: [0.0; MAX_ORDER + 1],
            c2: [0.0; MAX_ORDER + 1],
            s2: [0.0; MAX_ORDER + 1],
        };
        r.c1[0] = 1.0;
        r.c2[0] = 1.0;
        for m in 1..=p {
            r.c1[m] = r.c1[m - 1] * a_re - r.s1[m - 1] * a_im;
            r.s1[m] = r.c1[m - 1] * a_im + r.s1[m - 1] * a_re;
            r.c2[m] = r.c2[m - 1] * b_re - r.s2[m - 1] * b_im;
            r.s2[m] = r.c2[m - 1] * b_im + r.s2[m - 1] * b_re;
        }
        r
    }
}

/// Precomputed tables for expansions of a fixed order $p$.
#[derive(Clone)]
pub(super) struct Operators {
    /// Expansion order $p$.
    pub(super) p: usize,
    /// Number of stored coefficients, $(p+1)(p+2)/2$.
    pub(super) nc: usize,
    fact: Vec<f64>,
    inv_fact: Vec<f64>,
    rec_a: Vec<f64>,
    rec_b: Vec<f64>,
    swap: [Swap; 2],
}

impl std::fmt::Debug for Operators {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Operators")
            .field("p", &self.p)
            .finish_non_exhaustive()
    }
}

impl Operators {
    /// Tables for order `p` ($2\le p\le$ [`MAX_ORDER`], checked by the caller).
    pub(super) fn new(p: usize) -> Self {
        let nc = ncoef(p);
        let mut fact = vec![1.0; 2 * p + 3];
        for j in 1..fact.len() {
            fact[j] = fact[j - 1] * j as f64;
        }
        let inv_fact = fact.iter().map(|f| 1.0 / f).collect();
        let mut rec_a = vec![0.0; nc];
        let mut rec_b = vec![0.0; nc];
        for n in 0..=p {
            for m in 0..=n {
                if n >= m + 2 {
                    let q = ((n - m) * (n + m)) as f64;
                    rec_a[idx(n, m)] = (2 * n - 1) as f64 / q;
                    rec_b[idx(n, m)] = 1.0 / q;
                }
            }
        }
        let mut ops = Operators {
            p,
            nc,
            fact,
            inv_fact,
            rec_a,
            rec_b,
            swap: [Swap::default(), Swap::default()],
        };
        ops.swap = ops.swap_matrices();
        ops
    }

    /// Regular harmonics $R_n^m(\mathbf v)$, $0\le m\le n\le q$ ($q\le p$), into `re`, `im`.
    #[inline]
    pub(super) fn regular(&self, q: usize, v: DVec3, re: &mut [f64], im: &mut [f64]) {
        let (x, y, z) = (v.x, v.y, v.z);
        let r2 = v.length_squared();
        re[0] = 1.0;
        im[0] = 0.0;
        for m in 1..=q {
            let k0 = idx(m - 1, m - 1);
            let (a, b) = (re[k0], im[k0]);
            let s = -0.5 / m as f64;
            let k = idx(m, m);
            re[k] = s * (a * x - b * y);
            im[k] = s * (a * y + b * x);
        }
        for m in 0..q {
            let k0 = idx(m, m);
            let k1 = idx(m + 1, m);
            re[k1] = z * re[k0];
            im[k1] = z * im[k0];
            for n in (m + 2)..=q {
                let k = idx(n, m);
                let k1 = idx(n - 1, m);
                let k2 = idx(n - 2, m);
                let a = self.rec_a[k] * z;
                let b = self.rec_b[k] * r2;
                re[k] = a * re[k1] - b * re[k2];
                im[k] = a * im[k1] - b * im[k2];
            }
        }
    }

    #[cfg(test)]
    /// Adds the multipole expansion of a dipole `moment` [A m²] at offset `a` from the
    /// expansion centre (P2M). `scratch` holds at least $2n_c$ numbers.
    #[inline(always)]
    pub(super) fn p2m(&self, a: DVec3, moment: DVec3, out: &mut [f64], scratch: &mut [f64]) {
        let p = self.p;
        let nc = self.nc;
        let (rre, rim) = scratch[..2 * nc].split_at_mut(nc);
        self.regular(p - 1, a, rre, rim);
        let (mre, mim) = out[..2 * nc].split_at_mut(nc);
        let (mx, my, mz) = (0.5 * moment.x, 0.5 * moment.y, moment.z);
        for n in 1..=p {
            let q = n - 1;
            for m in 0..=n {
                // G = mz R_q^m + (mx - i my)/2 R_q^{m+1} - (mx + i my)/2 R_q^{m-1}
                let (mut gr, mut gi) = (0.0, 0.0);
                if m <= q {
                    let k = idx(q, m);
                    gr += mz * rre[k];
                    gi += mz * rim[k];
                }
                if m < q {
                    let k = idx(q, m + 1);
                    let (a, b) = (rre[k], rim[k]);
                    gr += mx * a + my * b;
                    gi += mx * b - my * a;
                }
                let (a, b) = if m >= 1 {
                    if m - 1 <= q {
                        let k = idx(q, m - 1);
                        (rre[k], rim[k])
                    } else {
                        (0.0, 0.0)
                    }
                } else if q >= 1 {
                    // R_q^{-1} = -conj(R_q^1)
                    let k = idx(q, 1);
                    (-rre[k], rim[k])
                } else {
                    (0.0, 0.0)
                };
                gr -= mx * a - my * b;
                gi -= mx * b + my * a;
                let k = idx(n, m);
                mre[k] += gr;
                mim[k] -= gi;
            }
        }
    }

    #[cfg(test)]
    /// Gradient and (optionally) Hessian of the local expansion `l` at offset `rho` from its
    /// centre (L2P). Returns $(\nabla\Phi, [\Phi_{xx},\Phi_{yy},\Phi_{zz},\Phi_{xy},\Phi_{xz},
    /// \Phi_{yz}])$.
    #[inline(always)]
    pub(super) fn l2p(
        &self,
        l: &[f64],
        rho: DVec3,
        hessian: bool,
        scratch: &mut [f64],
    ) -> (DVec3, [f64; 6]) {
        let p = self.p;
        let nc = self.nc;
        let (lre, lim) = l[..2 * nc].split_at(nc);
        let (rre, rim) = scratch[..2 * nc].split_at_mut(nc);
        self.regular(p - 1, rho, rre, rim);
        // S(j, s) = sum_{n <= p-j} sum_{m=-n..n} L_{n+j}^{m-s} R_n^m
        let s10 = sum_shift0(lre, lim, rre, rim, p, 1);
        let s11 = sum_shift1(lre, lim, rre, rim, p, 1);
        let grad = DVec3::new(s11.0, s11.1, s10);
        if !hessian {
            return (grad, [0.0; 6]);
        }
        let s20 = sum_shift0(lre, lim, rre, rim, p, 2);
        let s21 = sum_shift1(lre, lim, rre, rim, p, 2);
        let s22 = sum_shift2(lre, lim, rre, rim, p);
        let zz = s20;
        let xx = 0.5 * (s22.0 - zz);
        let yy = 0.5 * (-s22.0 - zz);
        let xy = 0.5 * s22.1;
        (grad, [xx, yy, zz, xy, s21.0, s21.1])
    }

    #[cfg(test)]
    /// Applies the $z$-rotation phases `c + i s` (or their conjugates) to every coefficient.
    #[inline(always)]
    fn phase(&self, x: &mut [f64], c: &[f64], s: &[f64], conj: bool) {
        let nc = self.nc;
        let (re, im) = x[..2 * nc].split_at_mut(nc);
        let sign = if conj { -1.0 } else { 1.0 };
        for n in 1..=self.p {
            let base = idx(n, 0);
            for m in 1..=n {
                let k = base + m;
                let (cm, sm) = (c[m], sign * s[m]);
                let (a, b) = (re[k], im[k]);
                re[k] = a * cm - b * sm;
                im[k] = a * sm + b * cm;
            }
        }
    }

    #[cfg(test)]
    /// `dst` = swap(`src`) for expansions of `kind`.
    #[inline(always)]
    fn swap(&self, kind: Kind, src: &[f64], dst: &mut [f64]) {
        let nc = self.nc;
        let sw = &self.swap[kind as usize];
        let (sre, sim) = src[..2 * nc].split_at(nc);
        let (dre, dim) = dst[..2 * nc].split_at_mut(nc);
        dre[0] = sre[0];
        dim[0] = 0.0;
        for n in 1..=self.p {
            let base = idx(n, 0);
            let w = n + 1;
            let mat = &sw.re[sw.off_re[n]..sw.off_re[n] + w * w];
            let v = &sre[base..base + w];
            for (row, out) in mat.chunks_exact(w).zip(dre[base..base + w].iter_mut()) {
                *out = dot(row, v);
            }
            let mat = &sw.im[sw.off_im[n]..sw.off_im[n] + n * n];
            let v = &sim[base + 1..base + w];
            dim[base] = 0.0;
            for (row, out) in mat.chunks_exact(n).zip(dim[base + 1..base + w].iter_mut()) {
                *out = dot(row, v);
            }
        }
    }

    #[cfg(test)]
    /// Rotates `x` (of `kind`) into the frame of `rot` (its direction becomes $+z$).
    #[inline(always)]
    pub(super) fn rotate_forward(
        &self,
        rot: &Rotation,
        kind: Kind,
        x: &mut [f64],
        tmp: &mut [f64],
    ) {
        self.phase(x, &rot.c1, &rot.s1, false);
        self.swap(kind, x, tmp);
        self.phase(tmp, &rot.c2, &rot.s2, false);
        self.swap(kind, tmp, x);
    }

    #[cfg(test)]
    /// Rotates `x` (of `kind`) back from the frame of `rot`.
    #[inline(always)]
    pub(super) fn rotate_backward(
        &self,
        rot: &Rotation,
        kind: Kind,
        x: &mut [f64],
        tmp: &mut [f64],
    ) {
        self.swap(kind, x, tmp);
        self.phase(tmp, &rot.c2, &rot.s2, true);
        self.swap(kind, tmp, x);
        self.phase(x, &rot.c1, &rot.s1, true);
    }

    #[cfg(test)]
    /// M2L along $+z$ in the rotated frame: the local expansion `dst` (overwritten) about a
    /// centre at distance `d` along $+z$ from the source centre (or along $-z$ when
    /// `reverse`), of the multipole `src`.
    #[inline(always)]
    pub(super) fn m2l_z(&self, src: &[f64], dst: &mut [f64], d: f64, reverse: bool) {
        let p = self.p;
        let nc = self.nc;
        let (sre, sim) = src[..2 * nc].split_at(nc);
        let (dre, dim) = dst[..2 * nc].split_at_mut(nc);
        // g_j = j! / d^{j+1}, with the sign (-1)^j folded in for the reverse direction
        // (then the outer sign is (-1)^l instead of (-1)^(k+l)).
        let mut g = [0.0; 2 * MAX_ORDER + 1];
        let inv_d = 1.0 / d;
        let mut pw = inv_d;
        for (j, gj) in g.iter_mut().enumerate().take(2 * p + 1) {
            *gj = self.fact[j] * pw;
            pw *= inv_d;
        }
        let mut col_re = [0.0; MAX_ORDER + 1];
        let mut col_im = [0.0; MAX_ORDER + 1];
        for l in 0..=p {
            let n0 = l.max(1); // no monopole: dipole sources only
            let len = p + 1 - n0;
            for (t, n) in (n0..=p).enumerate() {
                let s = if reverse && n % 2 == 1 { -1.0 } else { 1.0 };
                col_re[t] = s * sre[idx(n, l)];
                col_im[t] = s * sim[idx(n, l)];
            }
            for k in l..=p {
                let gs = &g[n0 + k..n0 + k + len];
                let sr = dot(&col_re[..len], gs);
                let si = dot(&col_im[..len], gs);
                let sign = if reverse {
                    if l.is_multiple_of(2) {
                        1.0
                    } else {
                        -1.0
                    }
                } else if (k + l).is_multiple_of(2) {
                    1.0
                } else {
                    -1.0
                };
                let kk = idx(k, l);
                dre[kk] = sign * sr;
                dim[kk] = sign * si;
            }
        }
        dim[0] = 0.0;
        for k in 0..=p {
            dim[idx(k, 0)] = 0.0;
        }
    }

    #[cfg(test)]
    /// M2M along $+z$ in the rotated frame: `dst` (overwritten) is the multipole `src`
    /// re-expanded about a centre at distance `s` along $-z$ (the child centre lies at
    /// $+s\hat z$ from the new centre).
    #[inline]
    pub(super) fn m2m_z(&self, src: &[f64], dst: &mut [f64], s: f64) {
        let p = self.p;
        let nc = self.nc;
        let (sre, sim) = src[..2 * nc].split_at(nc);
        let (dre, dim) = dst[..2 * nc].split_at_mut(nc);
        let mut h = [0.0; MAX_ORDER + 1];
        let mut pw = 1.0;
        for (j, hj) in h.iter_mut().enumerate().take(p + 1) {
            *hj = pw * self.inv_fact[j];
            pw *= s;
        }
        for n in 0..=p {
            for m in 0..=n {
                let (mut ar, mut ai) = (0.0, 0.0);
                for k in m.max(1)..=n {
                    let kk = idx(k, m);
                    ar += sre[kk] * h[n - k];
                    ai += sim[kk] * h[n - k];
                }
                dre[idx(n, m)] = ar;
                dim[idx(n, m)] = ai;
            }
        }
    }

    #[cfg(test)]
    /// L2L along $+z$ in the rotated frame: `dst` (overwritten) is the local `src`
    /// re-expanded about a centre at `s` along $+z$ from the old one.
    #[inline]
    pub(super) fn l2l_z(&self, src: &[f64], dst: &mut [f64], s: f64) {
        let p = self.p;
        let nc = self.nc;
        let (sre, sim) = src[..2 * nc].split_at(nc);
        let (dre, dim) = dst[..2 * nc].split_at_mut(nc);
        let mut h = [0.0; MAX_ORDER + 1];
        let mut pw = 1.0;
        for (j, hj) in h.iter_mut().enumerate().take(p + 1) {
            *hj = pw * self.inv_fact[j];
            pw *= s;
        }
        for k in 0..=p {
            for l in 0..=k {
                let (mut ar, mut ai) = (0.0, 0.0);
                for n in k..=p {
                    let kk = idx(n, l);
                    ar += sre[kk] * h[n - k];
                    ai += sim[kk] * h[n - k];
                }
                dre[idx(k, l)] = ar;
                dim[idx(k, l)] = ai;
            }
        }
    }

    /// `x` \*= phases row-wise (per column), or by their conjugates.
    #[inline(always)]
    fn batch_phase<const F: bool>(
        &self,
        x: &mut [Row],
        c: &[Row],
        s: &[Row],
        conj: bool,
        q: usize,
    ) {
        let nc = self.nc;
        let (re, im) = x[..2 * nc].split_at_mut(nc);
        let sign = if conj { -1.0 } else { 1.0 };
        for n in 1..=q {
            let base = idx(n, 0);
            for m in 1..=n {
                let k = base + m;
                let (cm, sm) = (&c[m], &s[m]);
                let (a, b) = (&mut re[k], &mut im[k]);
                for t in 0..LANES {
                    let (u, v) = (a[t], b[t]);
                    let st = sign * sm[t];
                    a[t] = madd::<F>(u, cm[t], -(v * st));
                    b[t] = madd::<F>(u, st, v * cm[t]);
                }
            }
        }
    }

    /// `dst` = swap(`src`), column-wise, using the parity classes.
    #[inline(always)]
    fn batch_swap<const F: bool>(&self, kind: Kind, src: &[Row], dst: &mut [Row], q: usize) {
        let nc = self.nc;
        let sw = &self.swap[kind as usize];
        dst[0] = src[0];
        for n in 0..=q {
            dst[nc + idx(n, 0)] = [0.0; LANES];
        }
        for cl in sw.classes.iter().take_while(|cl| cl.n <= q) {
            let base = if cl.im { nc } else { 0 } + idx(cl.n, 0);
            let (ni, no) = (cl.n_in, cl.n_out);
            let mat = &sw.packed[cl.off..cl.off + ni * no];
            let src = &src[base + cl.in0..];
            let mut r = 0;
            // four rows at a time: eight independent accumulator chains hide the latency
            // of the additions (each row still sums its inputs in order)
            while r + 4 <= no {
                let k = |i: usize| &mat[(r + i) * ni..(r + i + 1) * ni];
                let (k1, k2, k3, k4) = (k(0), k(1), k(2), k(3));
                let mut a = [[0.0; LANES]; 4];
                for c in 0..ni {
                    let v = &src[2 * c];
                    let u = [k1[c], k2[c], k3[c], k4[c]];
                    for (a, u) in a.iter_mut().zip(u) {
                        for t in 0..LANES {
                            a[t] = madd::<F>(u, v[t], a[t]);
                        }
                    }
                }
                for (i, a) in a.into_iter().enumerate() {
                    dst[base + cl.out0 + 2 * (r + i)] = a;
                }
                r += 4;
            }
            while r + 2 <= no {
                let (k1, k2) = (&mat[r * ni..(r + 1) * ni], &mat[(r + 1) * ni..(r + 2) * ni]);
                let (mut a1, mut a2) = ([0.0; LANES], [0.0; LANES]);
                for c in 0..ni {
                    let v = &src[2 * c];
                    let (u1, u2) = (k1[c], k2[c]);
                    for t in 0..LANES {
                        a1[t] = madd::<F>(u1, v[t], a1[t]);
                        a2[t] = madd::<F>(u2, v[t], a2[t]);
                    }
                }
                dst[base + cl.out0 + 2 * r] = a1;
                dst[base + cl.out0 + 2 * r + 2] = a2;
                r += 2;
            }
            if r < no {
                let k1 = &mat[r * ni..(r + 1) * ni];
                let mut a1 = [0.0; LANES];
                for c in 0..ni {
                    let v = &src[2 * c];
                    for t in 0..LANES {
                        a1[t] = madd::<F>(k1[c], v[t], a1[t]);
                    }
                }
                dst[base + cl.out0 + 2 * r] = a1;
            }
        }
    }

    /// Rotates every column of `b.x` (of `kind`, degrees $\le q$) into its frame.
    #[inline(always)]
    fn batch_forward<const F: bool>(&self, kind: Kind, b: &mut Batch, q: usize) {
        let p = self.p;
        let (c1, rest) = b.e.split_at(p + 1);
        let (s1, rest) = rest.split_at(p + 1);
        let (c2, s2) = rest.split_at(p + 1);
        self.batch_phase::<F>(&mut b.x, c1, s1, false, q);
        self.batch_swap::<F>(kind, &b.x, &mut b.y, q);
        self.batch_phase::<F>(&mut b.y, c2, s2, false, q);
        self.batch_swap::<F>(kind, &b.y, &mut b.x, q);
    }

    /// Rotates every column of `b.x` (of `kind`, degrees $\le q$) back from its frame.
    #[inline(always)]
    fn batch_backward<const F: bool>(&self, kind: Kind, b: &mut Batch, q: usize) {
        let p = self.p;
        let (c1, rest) = b.e.split_at(p + 1);
        let (s1, rest) = rest.split_at(p + 1);
        let (c2, s2) = rest.split_at(p + 1);
        self.batch_swap::<F>(kind, &b.x, &mut b.y, q);
        self.batch_phase::<F>(&mut b.y, c2, s2, true, q);
        self.batch_swap::<F>(kind, &b.y, &mut b.x, q);
        self.batch_phase::<F>(&mut b.x, c1, s1, true, q);
    }

    /// Batched mutual M2L. On entry `b.x` holds, per pair `i`, the multipoles of the two
    /// cells in columns `2i` (cell A) and `2i + 1` (cell B), set up by
    /// [`Batch::set_pair`]. On exit `b.x` holds the local expansions: column `2i` the one
    /// about B (from A), `2i + 1` the one about A (from B). Only degrees $n\le q$ are read
    /// and written. With `F`, the products and sums are fused (see [`madd`]).
    #[inline(always)]
    pub(super) fn m2l_batch<const F: bool>(&self, b: &mut Batch, q: usize) {
        let nc = self.nc;
        self.batch_forward::<F>(Kind::Multipole, b, q);
        // z translation: out(k,l) = (-1)^l sum_n (-1)^n x(n,l) G(n+k), G per column
        {
            let (xre, xim) = b.x[..2 * nc].split_at(nc);
            let (yre, yim) = b.y[..2 * nc].split_at_mut(nc);
            for l in 0..=q {
                let n0 = l.max(1);
                let mut k = l;
                // two outputs at a time (four accumulator chains per lane group), each
                // summed over n in order
                while k < q {
                    let (mut ar, mut ai) = ([[0.0; LANES]; 2], [[0.0; LANES]; 2]);
                    for n in n0..=q {
                        let kk = idx(n, l);
                        let sg = if (n + l).is_multiple_of(2) { 1.0 } else { -1.0 };
                        let (xr, xi) = (&xre[kk], &xim[kk]);
                        for j in 0..2 {
                            let g = &b.g[n + k + j];
                            for t in 0..LANES {
                                let gt = sg * g[t];
                                ar[j][t] = madd::<F>(xr[t], gt, ar[j][t]);
                                ai[j][t] = madd::<F>(xi[t], gt, ai[j][t]);
                            }
                        }
                    }
                    for j in 0..2 {
                        yre[idx(k + j, l)] = ar[j];
                        yim[idx(k + j, l)] = ai[j];
                    }
                    k += 2;
                }
                if k == q {
                    let (mut ar, mut ai) = ([0.0; LANES], [0.0; LANES]);
                    for n in n0..=q {
                        let kk = idx(n, l);
                        let sg = if (n + l).is_multiple_of(2) { 1.0 } else { -1.0 };
                        let g = &b.g[n + k];
                        let (xr, xi) = (&xre[kk], &xim[kk]);
                        for t in 0..LANES {
                            let gt = sg * g[t];
                            ar[t] = madd::<F>(xr[t], gt, ar[t]);
                            ai[t] = madd::<F>(xi[t], gt, ai[t]);
                        }
                    }
                    yre[idx(k, l)] = ar;
                    yim[idx(k, l)] = ai;
                }
            }
            for k in 0..=q {
                yim[idx(k, 0)] = [0.0; LANES];
            }
        }
        std::mem::swap(&mut b.x, &mut b.y);
        self.batch_backward::<F>(Kind::Local, b, q);
    }

    /// Batched M2M: column `c` of `b.x`, a child multipole, becomes its contribution to the
    /// parent multipole ([`Batch::set_shift`] with the child-minus-parent shift).
    #[inline(always)]
    pub(super) fn m2m_batch(&self, b: &mut Batch) {
        let p = self.p;
        let nc = self.nc;
        self.batch_forward::<false>(Kind::Multipole, b, p);
        {
            let (xre, xim) = b.x[..2 * nc].split_at(nc);
            let (yre, yim) = b.y[..2 * nc].split_at_mut(nc);
            for n in 0..=p {
                for m in 0..=n {
                    let (mut ar, mut ai) = ([0.0; LANES], [0.0; LANES]);
                    for k in m.max(1)..=n {
                        let kk = idx(k, m);
                        let h = &b.g[n - k];
                        for t in 0..LANES {
                            ar[t] += xre[kk][t] * h[t];
                            ai[t] += xim[kk][t] * h[t];
                        }
                    }
                    yre[idx(n, m)] = ar;
                    yim[idx(n, m)] = ai;
                }
            }
        }
        std::mem::swap(&mut b.x, &mut b.y);
        self.batch_backward::<false>(Kind::Multipole, b, p);
    }

    /// Batched L2L: column `c` of `b.x`, a parent local expansion, becomes the one about
    /// the child ([`Batch::set_shift`] with the child-minus-parent shift).
    #[inline(always)]
    pub(super) fn l2l_batch(&self, b: &mut Batch) {
        let p = self.p;
        let nc = self.nc;
        self.batch_forward::<false>(Kind::Local, b, p);
        {
            let (xre, xim) = b.x[..2 * nc].split_at(nc);
            let (yre, yim) = b.y[..2 * nc].split_at_mut(nc);
            for k in 0..=p {
                for l in 0..=k {
                    let (mut ar, mut ai) = ([0.0; LANES], [0.0; LANES]);
                    for n in k..=p {
                        let kk = idx(n, l);
                        let h = &b.g[n - k];
                        for t in 0..LANES {
                            ar[t] += xre[kk][t] * h[t];
                            ai[t] += xim[kk][t] * h[t];
                        }
                    }
                    yre[idx(k, l)] = ar;
                    yim[idx(k, l)] = ai;
                }
            }
        }
        std::mem::swap(&mut b.x, &mut b.y);
        self.batch_backward::<false>(Kind::Local, b, p);
    }

    /// Regular harmonics $R_n^m$, $n\le q$, of `LANES` points at once.
    #[inline(always)]
    fn regular_lanes(&self, q: usize, v: &[Row; 3], re: &mut [Row], im: &mut [Row]) {
        let (x, y, z) = (&v[0], &v[1], &v[2]);
        let mut r2 = [0.0; LANES];
        for t in 0..LANES {
            r2[t] = x[t] * x[t] + y[t] * y[t] + z[t] * z[t];
        }
        re[0] = [1.0; LANES];
        im[0] = [0.0; LANES];
        for m in 1..=q {
            let k0 = idx(m - 1, m - 1);
            let k = idx(m, m);
            let s = -0.5 / m as f64;
            for t in 0..LANES {
                let (a, b) = (re[k0][t], im[k0][t]);
                re[k][t] = s * (a * x[t] - b * y[t]);
                im[k][t] = s * (a * y[t] + b * x[t]);
            }
        }
        for m in 0..q {
            let k0 = idx(m, m);
            let k1 = idx(m + 1, m);
            for t in 0..LANES {
                re[k1][t] = z[t] * re[k0][t];
                im[k1][t] = z[t] * im[k0][t];
            }
            for n in (m + 2)..=q {
                let k = idx(n, m);
                let k1 = idx(n - 1, m);
                let k2 = idx(n - 2, m);
                let (ra, rb) = (self.rec_a[k], self.rec_b[k]);
                for t in 0..LANES {
                    let a = ra * z[t];
                    let b = rb * r2[t];
                    re[k][t] = a * re[k1][t] - b * re[k2][t];
                    im[k][t] = a * im[k1][t] - b * im[k2][t];
                }
            }
        }
    }

    /// P2M of `LANES` dipoles at offsets `a` with moments `mom` [A m²] (lanes with zero
    /// moment contribute nothing), accumulated lane-wise into `acc` ($2n_c$ rows; the caller
    /// sums the lanes). `scratch` holds $2n_c$ rows.
    #[inline(always)]
    pub(super) fn p2m_lanes(
        &self,
        a: &[Row; 3],
        mom: &[Row; 3],
        acc: &mut [Row],
        scratch: &mut [Row],
    ) {
        let p = self.p;
        let nc = self.nc;
        let (rre, rim) = scratch[..2 * nc].split_at_mut(nc);
        self.regular_lanes(p - 1, a, rre, rim);
        let (mre, mim) = acc[..2 * nc].split_at_mut(nc);
        let mut hx = [0.0; LANES];
        let mut hy = [0.0; LANES];
        for t in 0..LANES {
            hx[t] = 0.5 * mom[0][t];
            hy[t] = 0.5 * mom[1][t];
        }
        let mz = &mom[2];
        for n in 1..=p {
            let q = n - 1;
            for m in 0..=n {
                // G = mz R_q^m + (mx - i my)/2 R_q^{m+1} - (mx + i my)/2 R_q^{m-1}
                let mut gr = [0.0; LANES];
                let mut gi = [0.0; LANES];
                if m <= q {
                    let k = idx(q, m);
                    for t in 0..LANES {
                        gr[t] += mz[t] * rre[k][t];
                        gi[t] += mz[t] * rim[k][t];
                    }
                }
                if m < q {
                    let k = idx(q, m + 1);
                    for t in 0..LANES {
                        let (a, b) = (rre[k][t], rim[k][t]);
                        gr[t] += hx[t] * a + hy[t] * b;
                        gi[t] += hx[t] * b - hy[t] * a;
                    }
                }
                if m >= 1 && m - 1 <= q {
                    let k = idx(q, m - 1);
                    for t in 0..LANES {
                        let (a, b) = (rre[k][t], rim[k][t]);
                        gr[t] -= hx[t] * a - hy[t] * b;
                        gi[t] -= hx[t] * b + hy[t] * a;
                    }
                } else if m == 0 && q >= 1 {
                    // R_q^{-1} = -conj(R_q^1)
                    let k = idx(q, 1);
                    for t in 0..LANES {
                        let (a, b) = (-rre[k][t], rim[k][t]);
                        gr[t] -= hx[t] * a - hy[t] * b;
                        gi[t] -= hx[t] * b + hy[t] * a;
                    }
                }
                let k = idx(n, m);
                for t in 0..LANES {
                    mre[k][t] += gr[t];
                    mim[k][t] -= gi[t];
                }
            }
        }
    }

    /// Gradient and (if `hessian`) Hessian of the local expansion `l` at `LANES` offsets
    /// `rho` (L2P): $(\partial_x, \partial_y, \partial_z)\Phi$ and
    /// $[\Phi_{xx},\Phi_{yy},\Phi_{zz},\Phi_{xy},\Phi_{xz},\Phi_{yz}]$ per lane.
    #[inline(always)]
    pub(super) fn l2p_lanes(
        &self,
        l: &[f64],
        rho: &[Row; 3],
        hessian: bool,
        scratch: &mut [Row],
    ) -> ([Row; 3], [Row; 6]) {
        let p = self.p;
        let nc = self.nc;
        let (lre, lim) = l[..2 * nc].split_at(nc);
        let (rre, rim) = scratch[..2 * nc].split_at_mut(nc);
        self.regular_lanes(p - 1, rho, rre, rim);
        let s10 = lanes_shift0(lre, lim, rre, rim, p, 1);
        let s11 = lanes_shift1(lre, lim, rre, rim, p, 1);
        let grad = [s11.0, s11.1, s10];
        let mut h = [[0.0; LANES]; 6];
        if hessian {
            let zz = lanes_shift0(lre, lim, rre, rim, p, 2);
            let s21 = lanes_shift1(lre, lim, rre, rim, p, 2);
            let s22 = lanes_shift2(lre, lim, rre, rim, p);
            for t in 0..LANES {
                h[0][t] = 0.5 * (s22.0[t] - zz[t]);
                h[1][t] = 0.5 * (-s22.0[t] - zz[t]);
                h[2][t] = zz[t];
                h[3][t] = 0.5 * s22.1[t];
                h[4][t] = s21.0[t];
                h[5][t] = s21.1[t];
            }
        }
        (grad, h)
    }

    /// Swap matrices of both kinds by exact quadrature on the unit sphere.
    fn swap_matrices(&self) -> [Swap; 2] {
        let p = self.p;
        let nc = self.nc;
        let (mu, w) = gauss_legendre(p + 2);
        let nphi = 2 * p + 3;
        // Harmonics at the nodes u and at the swapped nodes S u, S(x, y, z) = (z, -y, x).
        let nodes = mu.len() * nphi;
        let mut at_u = vec![0.0; 2 * nc * nodes];
        let mut at_su = vec![0.0; 2 * nc * nodes];
        let mut weights = vec![0.0; nodes];
        for (i, (&ct, &wi)) in mu.iter().zip(&w).enumerate() {
            let st = (1.0 - ct * ct).max(0.0).sqrt();
            for j in 0..nphi {
                let phi = 2.0 * std::f64::consts::PI * j as f64 / nphi as f64;
                let u = DVec3::new(st * phi.cos(), st * phi.sin(), ct);
                let su = DVec3::new(u.z, -u.y, u.x);
                let q = i * nphi + j;
                weights[q] = wi;
                let (a, b) = at_u[2 * nc * q..2 * nc * (q + 1)].split_at_mut(nc);
                self.regular(p, u, a, b);
                let (a, b) = at_su[2 * nc * q..2 * nc * (q + 1)].split_at_mut(nc);
                self.regular(p, su, a, b);
            }
        }
        // Full-range value of a harmonic at node q: (re, im) of R_n^m, m in -n..=n.
        let get = |tab: &[f64], q: usize, n: usize, m: isize| -> (f64, f64) {
            let base = 2 * nc * q;
            let mu = m.unsigned_abs();
            let (re, im) = (tab[base + idx(n, mu)], tab[base + nc + idx(n, mu)]);
            if m >= 0 {
                (re, im)
            } else if mu.is_multiple_of(2) {
                (re, -im)
            } else {
                (-re, im)
            }
        };
        let mut local = Swap {
            re: Vec::new(),
            im: Vec::new(),
            off_re: vec![0; p + 1],
            off_im: vec![0; p + 1],
            classes: Vec::new(),
            packed: Vec::new(),
            max_dropped: 0.0,
        };
        let mut mult = local.clone();
        for n in 0..=p {
            let ni = n as isize;
            // T[m][m'] with R_n^m(S u) = sum_m' T[m][m'] R_n^m'(u); real (see `Swap`).
            let dimn = 2 * n + 1;
            let mut t = vec![0.0; dimn * dimn];
            for m in -ni..=ni {
                for mp in -ni..=ni {
                    let (mut num, mut den) = (0.0, 0.0);
                    for q in 0..nodes {
                        let (ar, ai) = get(&at_su, q, n, m);
                        let (br, bi) = get(&at_u, q, n, mp);
                        // Re(a conj(b))
                        num += weights[q] * (ar * br + ai * bi);
                        den += weights[q] * (br * br + bi * bi);
                    }
                    t[(m + ni) as usize * dimn + (mp + ni) as usize] = num / den;
                }
            }
            let tt = |m: isize, mp: isize| t[(m + ni) as usize * dimn + (mp + ni) as usize];
            let norm = |m: usize| self.fact[n - m] * self.fact[n + m];
            local.off_re[n] = local.re.len();
            mult.off_re[n] = mult.re.len();
            for mp in 0..=n {
                for m in 0..=n {
                    let v = if m == 0 {
                        tt(0, mp as isize)
                    } else {
                        let sgn = if m.is_multiple_of(2) { 1.0 } else { -1.0 };
                        tt(m as isize, mp as isize) + sgn * tt(-(m as isize), mp as isize)
                    };
                    local.re.push(v);
                    mult.re.push(v * norm(m) / norm(mp));
                }
            }
            local.off_im[n] = local.im.len();
            mult.off_im[n] = mult.im.len();
            for mp in 1..=n {
                for m in 1..=n {
                    let sgn = if m.is_multiple_of(2) { 1.0 } else { -1.0 };
                    let v = tt(m as isize, mp as isize) - sgn * tt(-(m as isize), mp as isize);
                    local.im.push(v);
                    mult.im.push(v * norm(m) / norm(mp));
                }
            }
        }
        for sw in [&mut local, &mut mult] {
            sw.pack(p);
        }
        [local, mult]
    }
}

impl Swap {
    /// Builds the parity classes from the dense blocks.
    fn pack(&mut self, p: usize) {
        for n in 1..=p {
            for im in [false, true] {
                // rows/cols m in lo..=n; dense block of width w
                let lo = usize::from(im);
                let w = n + 1 - lo;
                let (mat, off) = if im {
                    (&self.im, self.off_im[n])
                } else {
                    (&self.re, self.off_re[n])
                };
                let entry = |mp: usize, m: usize| mat[off + (mp - lo) * w + (m - lo)];
                for q in 0..2 {
                    // inputs of parity q; outputs whose coupling parity is q
                    let ins: Vec<usize> = (lo..=n).filter(|m| m % 2 == q).collect();
                    let outs: Vec<usize> = (lo..=n)
                        .filter(|mp| (mp + n + usize::from(im)) % 2 == q)
                        .collect();
                    if ins.is_empty() || outs.is_empty() {
                        continue;
                    }
                    let class = Class {
                        n,
                        im,
                        in0: ins[0],
                        n_in: ins.len(),
                        out0: outs[0],
                        n_out: outs.len(),
                        off: self.packed.len(),
                    };
                    for &mp in &outs {
                        let rowmax = (lo..=n).map(|m| entry(mp, m).abs()).fold(0.0, f64::max);
                        for m in lo..=n {
                            if m % 2 == q {
                                self.packed.push(entry(mp, m));
                            } else {
                                self.max_dropped =
                                    self.max_dropped.max(entry(mp, m).abs() / rowmax);
                            }
                        }
                    }
                    self.classes.push(class);
                }
            }
        }
    }
}

#[cfg(test)]
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Four independent accumulators so the compiler can pipeline and vectorize.
    let mut acc = [0.0; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[cfg(test)]
/// $\sum_{n\le p-j}\sum_{m=-n}^{n} L_{n+j}^m R_n^m$ (real).
#[inline(always)]
fn sum_shift0(lre: &[f64], lim: &[f64], rre: &[f64], rim: &[f64], p: usize, j: usize) -> f64 {
    let mut s = 0.0;
    for n in 0..=(p - j) {
        let kr = idx(n, 0);
        let kl = idx(n + j, 0);
        let mut t = 0.0;
        for m in 1..=n {
            t += lre[kl + m] * rre[kr + m] - lim[kl + m] * rim[kr + m];
        }
        s += lre[kl] * rre[kr] + 2.0 * t;
    }
    s
}

#[cfg(test)]
/// $\sum_{n\le p-j}\sum_{m=-n}^{n} L_{n+j}^{m-1} R_n^m$ (complex).
#[inline(always)]
fn sum_shift1(
    lre: &[f64],
    lim: &[f64],
    rre: &[f64],
    rim: &[f64],
    p: usize,
    j: usize,
) -> (f64, f64) {
    let (mut sr, mut si) = (0.0, 0.0);
    for n in 0..=(p - j) {
        let kr = idx(n, 0);
        let kl = idx(n + j, 0);
        // m >= 1: L^{m-1} R^m ; m = -mu <= 0 (mu = 0..n): -conj(L^{mu+1} R^mu)
        for m in 1..=n {
            let (a, b) = (lre[kl + m - 1], lim[kl + m - 1]);
            let (c, d) = (rre[kr + m], rim[kr + m]);
            sr += a * c - b * d;
            si += a * d + b * c;
        }
        for mu in 0..=n {
            let (a, b) = (lre[kl + mu + 1], lim[kl + mu + 1]);
            let (c, d) = (rre[kr + mu], rim[kr + mu]);
            sr -= a * c - b * d;
            si += a * d + b * c;
        }
    }
    (sr, si)
}

#[cfg(test)]
/// $\sum_{n\le p-2}\sum_{m=-n}^{n} L_{n+2}^{m-2} R_n^m$ (complex).
#[inline(always)]
fn sum_shift2(lre: &[f64], lim: &[f64], rre: &[f64], rim: &[f64], p: usize) -> (f64, f64) {
    let (mut sr, mut si) = (0.0, 0.0);
    for n in 0..=(p - 2) {
        let kr = idx(n, 0);
        let kl = idx(n + 2, 0);
        // m >= 2: L^{m-2} R^m
        for m in 2..=n {
            let (a, b) = (lre[kl + m - 2], lim[kl + m - 2]);
            let (c, d) = (rre[kr + m], rim[kr + m]);
            sr += a * c - b * d;
            si += a * d + b * c;
        }
        // m = 1: L^{-1} R^1 = -conj(L^1) R^1
        if n >= 1 {
            let (a, b) = (-lre[kl + 1], lim[kl + 1]);
            let (c, d) = (rre[kr + 1], rim[kr + 1]);
            sr += a * c - b * d;
            si += a * d + b * c;
        }
        // m = -mu <= 0: L^{-mu-2} R^{-mu} = conj(L^{mu+2} R^mu)
        for mu in 0..=n {
            let (a, b) = (lre[kl + mu + 2], lim[kl + mu + 2]);
            let (c, d) = (rre[kr + mu], rim[kr + mu]);
            sr += a * c - b * d;
            si -= a * d + b * c;
        }
    }
    (sr, si)
}

/// Lane-wise [`sum_shift0`].
#[inline(always)]
fn lanes_shift0(lre: &[f64], lim: &[f64], rre: &[Row], rim: &[Row], p: usize, j: usize) -> Row {
    let mut s = [0.0; LANES];
    for n in 0..=(p - j) {
        let kr = idx(n, 0);
        let kl = idx(n + j, 0);
        let mut t2 = [0.0; LANES];
        for m in 1..=n {
            let (a, b) = (lre[kl + m], lim[kl + m]);
            let (c, d) = (&rre[kr + m], &rim[kr + m]);
            for t in 0..LANES {
                t2[t] += a * c[t] - b * d[t];
            }
        }
        let a = lre[kl];
        for t in 0..LANES {
            s[t] += a * rre[kr][t] + 2.0 * t2[t];
        }
    }
    s
}

/// Lane-wise [`sum_shift1`].
#[inline(always)]
fn lanes_shift1(
    lre: &[f64],
    lim: &[f64],
    rre: &[Row],
    rim: &[Row],
    p: usize,
    j: usize,
) -> (Row, Row) {
    let (mut sr, mut si) = ([0.0; LANES], [0.0; LANES]);
    for n in 0..=(p - j) {
        let kr = idx(n, 0);
        let kl = idx(n + j, 0);
        for m in 1..=n {
            let (a, b) = (lre[kl + m - 1], lim[kl + m - 1]);
            let (c, d) = (&rre[kr + m], &rim[kr + m]);
            for t in 0..LANES {
                sr[t] += a * c[t] - b * d[t];
                si[t] += a * d[t] + b * c[t];
            }
        }
        for mu in 0..=n {
            let (a, b) = (lre[kl + mu + 1], lim[kl + mu + 1]);
            let (c, d) = (&rre[kr + mu], &rim[kr + mu]);
            for t in 0..LANES {
                sr[t] -= a * c[t] - b * d[t];
                si[t] += a * d[t] + b * c[t];
            }
        }
    }
    (sr, si)
}

/// Lane-wise [`sum_shift2`].
#[inline(always)]
fn lanes_shift2(lre: &[f64], lim: &[f64], rre: &[Row], rim: &[Row], p: usize) -> (Row, Row) {
    let (mut sr, mut si) = ([0.0; LANES], [0.0; LANES]);
    for n in 0..=(p - 2) {
        let kr = idx(n, 0);
        let kl = idx(n + 2, 0);
        for m in 2..=n {
            let (a, b) = (lre[kl + m - 2], lim[kl + m - 2]);
            let (c, d) = (&rre[kr + m], &rim[kr + m]);
            for t in 0..LANES {
                sr[t] += a * c[t] - b * d[t];
                si[t] += a * d[t] + b * c[t];
            }
        }
        if n >= 1 {
            let (a, b) = (-lre[kl + 1], lim[kl + 1]);
            let (c, d) = (&rre[kr + 1], &rim[kr + 1]);
            for t in 0..LANES {
                sr[t] += a * c[t] - b * d[t];
                si[t] += a * d[t] + b * c[t];
            }
        }
        for mu in 0..=n {
            let (a, b) = (lre[kl + mu + 2], lim[kl + mu + 2]);
            let (c, d) = (&rre[kr + mu], &rim[kr + mu]);
            for t in 0..LANES {
                sr[t] += a * c[t] - b * d[t];
                si[t] -= a * d[t] + b * c[t];
            }
        }
    }
    (sr, si)
}

/// Gauss-Legendre nodes and weights on $[-1, 1]$ with `n` points.
fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n {
        let mut t = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, t);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * t * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (t * p1 - p0) / (t * t - 1.0);
            let dt = p1 / dp;
            t -= dt;
            if dt.abs() < 1e-16 {
                break;
            }
        }
        x[i] = t;
        w[i] = 2.0 / ((1.0 - t * t) * dp * dp);
    }
    (x, w)
}

#[cfg(test)]
mod tests {
    //! Each operator against a direct evaluation; tolerances are set by the truncation error
    //! of the geometry chosen (ratio of radii to distance ~0.2-0.3 at order 16, so
    //! truncation ~1e-9 and below) or by rounding (1e-12) where the operator is exact.
    use super::*;
    use crate::dipole::{dipole_field, dipole_force};

    /// Irregular harmonics, independent recurrence (reference only).
    fn irregular(p: usize, v: DVec3) -> (Vec<f64>, Vec<f64>) {
        let nc = ncoef(p);
        let (mut re, mut im) = (vec![0.0; nc], vec![0.0; nc]);
        let r2 = v.length_squared();
        let ir2 = 1.0 / r2;
        re[0] = ir2.sqrt();
        for m in 1..=p {
            let k0 = idx(m - 1, m - 1);
            let (a, b) = (re[k0], im[k0]);
            let s = -((2 * m - 1) as f64) * ir2;
            re[idx(m, m)] = s * (a * v.x - b * v.y);
            im[idx(m, m)] = s * (a * v.y + b * v.x);
        }
        for m in 0..p {
            let (k0, k1) = (idx(m, m), idx(m + 1, m));
            let s = (2 * m + 1) as f64 * v.z * ir2;
            re[k1] = s * re[k0];
            im[k1] = s * im[k0];
            for n in (m + 2)..=p {
                let a = (2 * n - 1) as f64 * v.z * ir2;
                let b = (((n - 1) * (n - 1) - m * m) as f64) * ir2;
                re[idx(n, m)] = a * re[idx(n - 1, m)] - b * re[idx(n - 2, m)];
                im[idx(n, m)] = a * im[idx(n - 1, m)] - b * im[idx(n - 2, m)];
            }
        }
        (re, im)
    }

    /// Full-range coefficient with the symmetry $C^{-m} = (-1)^m\overline{C^m}$.
    fn full(re: &[f64], im: &[f64], n: usize, m: isize) -> (f64, f64) {
        if m.unsigned_abs() > n {
            return (0.0, 0.0);
        }
        let mu = m.unsigned_abs();
        let (a, b) = (re[idx(n, mu)], im[idx(n, mu)]);
        if m >= 0 {
            (a, b)
        } else if mu.is_multiple_of(2) {
            (a, -b)
        } else {
            (-a, b)
        }
    }

    fn potential_multipole(p: usize, mult: &[f64], rho: DVec3) -> f64 {
        let nc = ncoef(p);
        let (ire, iim) = irregular(p, rho);
        let mut s = 0.0;
        for n in 0..=p {
            s += mult[idx(n, 0)] * ire[idx(n, 0)];
            for m in 1..=n {
                let k = idx(n, m);
                s += 2.0 * (mult[k] * ire[k] - mult[nc + k] * iim[k]);
            }
        }
        s
    }

    fn potential_local(ops: &Operators, loc: &[f64], rho: DVec3) -> f64 {
        let p = ops.p;
        let nc = ops.nc;
        let (mut rre, mut rim) = (vec![0.0; nc], vec![0.0; nc]);
        ops.regular(p, rho, &mut rre, &mut rim);
        let mut s = 0.0;
        for n in 0..=p {
            s += loc[idx(n, 0)] * rre[idx(n, 0)];
            for m in 1..=n {
                let k = idx(n, m);
                s += 2.0 * (loc[k] * rre[k] - loc[nc + k] * rim[k]);
            }
        }
        s
    }

    /// General $O(p^4)$ M2L: $L_k^l = \sum (-1)^{k+l} M_n^m I_{n+k}^{m-l}(D)$.
    fn m2l_general(p: usize, mult: &[f64], d: DVec3) -> Vec<f64> {
        let nc = ncoef(p);
        let (ire, iim) = irregular(2 * p, d);
        let mut out = vec![0.0; 2 * nc];
        for k in 0..=p {
            for l in 0..=k {
                let (mut sr, mut si) = (0.0, 0.0);
                for n in 0..=p {
                    for m in -(n as isize)..=(n as isize) {
                        let (a, b) = full(&mult[..nc], &mult[nc..], n, m);
                        let (c, e) = full(&ire, &iim, n + k, m - l as isize);
                        sr += a * c - b * e;
                        si += a * e + b * c;
                    }
                }
                let sign = if (k + l).is_multiple_of(2) { 1.0 } else { -1.0 };
                out[idx(k, l)] = sign * sr;
                out[nc + idx(k, l)] = sign * si;
            }
        }
        out
    }

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
        fn vec(&mut self) -> DVec3 {
            DVec3::new(self.next(), self.next(), self.next())
        }
    }

    fn exact_potential(src: &[(DVec3, DVec3)], r: DVec3) -> f64 {
        src.iter()
            .map(|&(x, m)| {
                let d = r - x;
                m.dot(d) / d.length().powi(3)
            })
            .sum()
    }

    #[test]
    fn addition_theorem() {
        let p = 20;
        let ops = Operators::new(p);
        let nc = ops.nc;
        let a = DVec3::new(0.1, -0.2, 0.15);
        let r = DVec3::new(0.7, 0.5, -0.9);
        let (mut rre, mut rim) = (vec![0.0; nc], vec![0.0; nc]);
        ops.regular(p, a, &mut rre, &mut rim);
        let (ire, iim) = irregular(p, r);
        let mut s = 0.0;
        for n in 0..=p {
            for m in -(n as isize)..=(n as isize) {
                let (ar, ai) = full(&rre, &rim, n, m);
                let (br, bi) = full(&ire, &iim, n, m);
                s += ar * br + ai * bi; // Re(conj(a) b)
            }
        }
        let exact = 1.0 / (r - a).length();
        // |a|/|r| ~ 0.22: truncation after n = 20 is ~1e-14.
        assert!((s - exact).abs() < 1e-12 * exact, "{s} vs {exact}");
    }

    #[test]
    fn p2m_then_multipole_potential() {
        let p = 16;
        let ops = Operators::new(p);
        let mut rng = Lcg(1);
        let src: Vec<(DVec3, DVec3)> = (0..10).map(|_| (0.2 * rng.vec(), rng.vec())).collect();
        let mut mult = vec![0.0; 2 * ops.nc];
        let mut scratch = vec![0.0; 2 * ops.nc];
        for &(x, m) in &src {
            ops.p2m(x, m, &mut mult, &mut scratch);
        }
        for _ in 0..5 {
            let r = 1.5 * rng.vec().normalize();
            let exact = exact_potential(&src, r);
            let got = potential_multipole(p, &mult, r);
            // ratio <= 0.35/1.5 at order 16: truncation < 1e-10 of the dipole scale
            assert!((got - exact).abs() < 1e-9, "{got} vs {exact}");
        }
    }

    #[test]
    fn swap_parity_classes_drop_only_zeros() {
        for p in [8, 16, MAX_ORDER] {
            let ops = Operators::new(p);
            for sw in &ops.swap {
                // The dropped entries vanish analytically; the quadrature leaves rounding,
                // which grows with the spread of magnitudes within a row at high degree.
                println!(
                    "p {p}: largest dropped entry / row max {:.1e}",
                    sw.max_dropped
                );
                assert!(sw.max_dropped < 1e-10, "{}", sw.max_dropped);
            }
        }
    }

    #[test]
    fn batched_m2l_equals_single_pair_m2l() {
        let p = 10;
        let ops = Operators::new(p);
        let nc = ops.nc;
        let mut rng = Lcg(21);
        let mut batch = Batch::new(p);
        let mut mults = Vec::new();
        let mut ds = Vec::new();
        let mut scratch = vec![0.0; 2 * nc];
        for i in 0..LANES / 2 {
            let mut pair = Vec::new();
            for _ in 0..2 {
                let mut m = vec![0.0; 2 * nc];
                for _ in 0..3 {
                    ops.p2m(0.2 * rng.vec(), rng.vec(), &mut m, &mut scratch);
                }
                pair.push(m);
            }
            let d = 2.0 * rng.vec().normalize() + 0.3 * rng.vec();
            for (k, row) in batch.x.iter_mut().enumerate() {
                row[2 * i] = pair[0][k];
                row[2 * i + 1] = pair[1][k];
            }
            batch.set_pair(&ops, i, Some(d), p);
            mults.push(pair);
            ds.push(d);
        }
        ops.m2l_batch::<false>(&mut batch, p);
        let mut tmp = vec![0.0; 2 * nc];
        for i in 0..LANES / 2 {
            let rot = Rotation::new(ds[i], p);
            for (col, src, rev) in [
                (2 * i, &mults[i][0], false),
                (2 * i + 1, &mults[i][1], true),
            ] {
                let mut x = src.clone();
                let mut l = vec![0.0; 2 * nc];
                ops.rotate_forward(&rot, Kind::Multipole, &mut x, &mut tmp);
                ops.m2l_z(&x, &mut l, rot.dist, rev);
                ops.rotate_backward(&rot, Kind::Local, &mut l, &mut tmp);
                for _ in 0..3 {
                    let t = 0.25 * rng.vec();
                    let got: Vec<f64> = batch.x.iter().map(|r| r[col]).collect();
                    let (ga, _) = ops.l2p(&got, t, false, &mut scratch);
                    let (gb, _) = ops.l2p(&l, t, false, &mut scratch);
                    // same operations up to the dropped zeros: rounding only
                    assert!((ga - gb).length() < 1e-12 * gb.length(), "{ga} vs {gb}");
                }
            }
        }
    }

    #[test]
    fn lane_kernels_equal_single_kernels() {
        // P2M/L2P of LANES particles at once and batched M2M/L2L against the single-vector
        // versions: same operations, so agreement to rounding.
        let p = 12;
        let ops = Operators::new(p);
        let nc = ops.nc;
        let mut rng = Lcg(31);
        let mut a = [[0.0; LANES]; 3];
        let mut mom = [[0.0; LANES]; 3];
        let mut single = vec![0.0; 2 * nc];
        let mut scratch = vec![0.0; 2 * nc];
        for t in 0..LANES {
            let (x, m) = (0.3 * rng.vec(), rng.vec());
            for c in 0..3 {
                a[c][t] = x[c];
                mom[c][t] = m[c];
            }
            ops.p2m(x, m, &mut single, &mut scratch);
        }
        let mut acc = vec![[0.0; LANES]; 2 * nc];
        let mut rows = vec![[0.0; LANES]; 2 * nc];
        ops.p2m_lanes(&a, &mom, &mut acc, &mut rows);
        let scale = single.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for (k, row) in acc.iter().enumerate() {
            let sum: f64 = row.iter().sum();
            assert!(
                (sum - single[k]).abs() <= 1e-13 * scale,
                "{k}: {sum} vs {}",
                single[k]
            );
        }
        // use that multipole's far field as a local expansion test case: L2P lanes
        let l = m2l_general(p, &single, DVec3::new(2.0, -1.5, 1.0));
        let (g, h) = ops.l2p_lanes(&l, &a, true, &mut rows);
        for t in 0..LANES {
            let x = DVec3::new(a[0][t], a[1][t], a[2][t]);
            let (gs, hs) = ops.l2p(&l, x, true, &mut scratch);
            let gl = DVec3::new(g[0][t], g[1][t], g[2][t]);
            assert!((gl - gs).length() <= 1e-13 * gs.length());
            let hn = hs.iter().fold(0.0f64, |s, v| s.max(v.abs()));
            for c in 0..6 {
                assert!((h[c][t] - hs[c]).abs() <= 1e-13 * hn);
            }
        }
        // batched M2M and L2L, one shift per column
        let mut batch = Batch::new(p);
        let shifts: Vec<DVec3> = (0..LANES).map(|_| 0.2 * rng.vec()).collect();
        let mut tmp = vec![0.0; 2 * nc];
        for kind in [Kind::Multipole, Kind::Local] {
            for (c, &d) in shifts.iter().enumerate() {
                for (row, &v) in batch.x.iter_mut().zip(&single) {
                    row[c] = v;
                }
                batch.set_shift(&ops, c, Some(d));
            }
            if kind == Kind::Multipole {
                ops.m2m_batch(&mut batch);
            } else {
                ops.l2l_batch(&mut batch);
            }
            for (c, &d) in shifts.iter().enumerate() {
                let rot = Rotation::new(d, p);
                let mut x = single.clone();
                let mut out = vec![0.0; 2 * nc];
                ops.rotate_forward(&rot, kind, &mut x, &mut tmp);
                if kind == Kind::Multipole {
                    ops.m2m_z(&x, &mut out, rot.dist);
                } else {
                    ops.l2l_z(&x, &mut out, rot.dist);
                }
                ops.rotate_backward(&rot, kind, &mut out, &mut tmp);
                let scale = out.iter().fold(0.0f64, |s, v| s.max(v.abs()));
                for (row, v) in batch.x.iter().zip(&out) {
                    assert!((row[c] - v).abs() <= 1e-12 * scale, "{kind:?} {c}");
                }
            }
        }
    }

    #[test]
    fn swap_is_an_involution_and_real() {
        let p = 12;
        let ops = Operators::new(p);
        for kind in [Kind::Local, Kind::Multipole] {
            let mut rng = Lcg(7);
            let x: Vec<f64> = (0..2 * ops.nc).map(|_| rng.next()).collect();
            let mut x = x;
            for n in 0..=p {
                x[ops.nc + idx(n, 0)] = 0.0;
            }
            let mut y = vec![0.0; 2 * ops.nc];
            let mut z = vec![0.0; 2 * ops.nc];
            ops.swap(kind, &x, &mut y);
            ops.swap(kind, &y, &mut z);
            for (a, b) in x.iter().zip(&z) {
                assert!((a - b).abs() < 1e-11, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn rotated_m2l_matches_general_and_direct() {
        let p = 14;
        let ops = Operators::new(p);
        let nc = ops.nc;
        let mut rng = Lcg(3);
        let src: Vec<(DVec3, DVec3)> = (0..8).map(|_| (0.25 * rng.vec(), rng.vec())).collect();
        let mut mult = vec![0.0; 2 * nc];
        let mut scratch = vec![0.0; 2 * nc];
        for &(x, m) in &src {
            ops.p2m(x, m, &mut mult, &mut scratch);
        }
        for trial in 0..6 {
            let mut d = 2.5 * rng.vec().normalize();
            if trial == 0 {
                d = DVec3::new(0.0, 0.0, 2.5); // along +z: degenerate azimuth
            }
            if trial == 1 {
                d = DVec3::new(0.0, 0.0, -2.5);
            }
            let general = m2l_general(p, &mult, d);
            let general_rev = m2l_general(p, &mult, -d);
            let rot = Rotation::new(d, p);
            let mut x = mult.clone();
            let mut tmp = vec![0.0; 2 * nc];
            ops.rotate_forward(&rot, Kind::Multipole, &mut x, &mut tmp);
            let mut loc = vec![0.0; 2 * nc];
            let mut loc_rev = vec![0.0; 2 * nc];
            ops.m2l_z(&x, &mut loc, rot.dist, false);
            ops.m2l_z(&x, &mut loc_rev, rot.dist, true);
            ops.rotate_backward(&rot, Kind::Local, &mut loc, &mut tmp);
            ops.rotate_backward(&rot, Kind::Local, &mut loc_rev, &mut tmp);
            // Same truncation, so the two agree to rounding: compare the evaluated gradients
            // and Hessians (the coefficients span many decades, their natural scale differs).
            for _ in 0..4 {
                let t = 0.3 * rng.vec();
                for (a, b) in [(&general, &loc), (&general_rev, &loc_rev)] {
                    let (ga, ha) = ops.l2p(a, t, true, &mut scratch);
                    let (gb, hb) = ops.l2p(b, t, true, &mut scratch);
                    assert!((ga - gb).length() < 1e-12 * ga.length(), "{ga} vs {gb}");
                    let hn = ha.iter().fold(0.0f64, |s, h| s.max(h.abs()));
                    for (x, y) in ha.iter().zip(&hb) {
                        assert!((x - y).abs() < 1e-12 * hn, "{x} vs {y}");
                    }
                }
            }
            // the local expansion reproduces the potential near the target centre
            let t = d + 0.2 * rng.vec();
            let exact = exact_potential(&src, t);
            let got = potential_local(&ops, &general, t - d);
            // (0.43 + 0.35)/2.5 ~ 0.3 at order 14: ~1e-7 of the dipole scale 1/2.5^2
            assert!(
                (got - exact).abs() < 1e-6 * exact.abs().max(0.1),
                "{got} vs {exact}"
            );
        }
    }

    #[test]
    fn rotated_m2m_and_l2l_shift_the_expansion() {
        let p = 16;
        let ops = Operators::new(p);
        let nc = ops.nc;
        let mut rng = Lcg(11);
        let src: Vec<(DVec3, DVec3)> = (0..8).map(|_| (0.1 * rng.vec(), rng.vec())).collect();
        let shift = DVec3::new(0.13, -0.07, 0.11); // child centre minus parent centre
        let mut child = vec![0.0; 2 * nc];
        let mut direct = vec![0.0; 2 * nc];
        let mut scratch = vec![0.0; 2 * nc];
        for &(x, m) in &src {
            ops.p2m(x, m, &mut child, &mut scratch);
            ops.p2m(x + shift, m, &mut direct, &mut scratch);
        }
        // M2M: rotate d = shift onto +z, shift, rotate back; exact up to order p.
        let rot = Rotation::new(shift, p);
        let mut x = child.clone();
        let mut tmp = vec![0.0; 2 * nc];
        let mut out = vec![0.0; 2 * nc];
        ops.rotate_forward(&rot, Kind::Multipole, &mut x, &mut tmp);
        ops.m2m_z(&x, &mut out, rot.dist);
        ops.rotate_backward(&rot, Kind::Multipole, &mut out, &mut tmp);
        let scale = direct.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for (a, b) in direct.iter().zip(&out) {
            assert!((a - b).abs() < 1e-12 * scale, "{a} vs {b}");
        }
        // L2L: local of far sources about 0, shifted to `shift`; exact up to order p.
        let far: Vec<(DVec3, DVec3)> = (0..6)
            .map(|_| (3.0 * rng.vec().normalize(), rng.vec()))
            .collect();
        // local expansion about 0 by the general M2L of each source as its own multipole
        let mut loc = vec![0.0; 2 * nc];
        let mut shifted_direct = vec![0.0; 2 * nc];
        for &(x, m) in &far {
            let mut mm = vec![0.0; 2 * nc];
            ops.p2m(DVec3::ZERO, m, &mut mm, &mut scratch);
            let l0 = m2l_general(p, &mm, -x);
            let l1 = m2l_general(p, &mm, shift - x);
            for k in 0..2 * nc {
                loc[k] += l0[k];
                shifted_direct[k] += l1[k];
            }
        }
        let rot = Rotation::new(shift, p);
        let mut x = loc.clone();
        ops.rotate_forward(&rot, Kind::Local, &mut x, &mut tmp);
        ops.l2l_z(&x, &mut out, rot.dist);
        ops.rotate_backward(&rot, Kind::Local, &mut out, &mut tmp);
        // L2L of a truncated local is itself truncated: compare the evaluated potentials.
        for _ in 0..4 {
            let t = shift + 0.1 * rng.vec();
            let a = potential_local(&ops, &out, t - shift);
            let b = potential_local(&ops, &shifted_direct, t - shift);
            let e = exact_potential(&far, t);
            assert!((a - e).abs() < 1e-9 * e.abs().max(0.1), "{a} vs {e}");
            assert!((b - e).abs() < 1e-9 * e.abs().max(0.1), "{b} vs {e}");
        }
    }

    #[test]
    fn l2p_gives_field_and_force() {
        let p = 16;
        let ops = Operators::new(p);
        let nc = ops.nc;
        let mut rng = Lcg(5);
        let far: Vec<(DVec3, DVec3)> = (0..6)
            .map(|_| (3.0 * rng.vec().normalize(), rng.vec()))
            .collect();
        let mut loc = vec![0.0; 2 * nc];
        let mut scratch = vec![0.0; 2 * nc];
        for &(x, m) in &far {
            let mut mm = vec![0.0; 2 * nc];
            ops.p2m(DVec3::ZERO, m, &mut mm, &mut scratch);
            let l = m2l_general(p, &mm, -x);
            for k in 0..2 * nc {
                loc[k] += l[k];
            }
        }
        for _ in 0..5 {
            let t = 0.3 * rng.vec();
            let mi = rng.vec();
            let (g, h) = ops.l2p(&loc, t, true, &mut scratch);
            // B = -mu0/4pi grad Phi; F = -mu0/4pi H m_i
            let b = -1e-7 * g;
            let hm = DVec3::new(
                h[0] * mi.x + h[3] * mi.y + h[4] * mi.z,
                h[3] * mi.x + h[1] * mi.y + h[5] * mi.z,
                h[4] * mi.x + h[5] * mi.y + h[2] * mi.z,
            );
            let f = -1e-7 * hm;
            let be: DVec3 = far.iter().map(|&(x, m)| dipole_field(t - x, m)).sum();
            let fe: DVec3 = far.iter().map(|&(x, m)| dipole_force(t - x, mi, m)).sum();
            // |t|/|x| <= 0.52/3 at order 16: field truncation ~1e-10 relative
            assert!((b - be).length() < 1e-9 * be.length(), "{b} vs {be}");
            assert!((f - fe).length() < 1e-8 * fe.length(), "{f} vs {fe}");
        }
    }
}
