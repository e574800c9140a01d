//! Laterally periodic layer sums in their Fourier form: the image layers that a slab
//! computed as a 3D-periodic system must lose (dipolar layer correction), and the field of
//! the layer at points above or below all its dipoles.
//!
//! The dipoles of one laterally periodic layer (cell area $A = L_xL_y$) give, at a point
//! that is not in the plane of a source ($\Delta z = z - z_j \ne 0$), by Poisson summation,
//! $$ \mathbf H(\mathbf r) = \frac{1}{2A}\sum_j\sum_{\mathbf G\ne0}\frac{1}{G}\\,
//!    \mathbf q\\,(\mathbf q\cdot\mathbf m_j)\\,e^{i\mathbf G\cdot(\boldsymbol\rho-\boldsymbol\rho_j)-G|\Delta z|},
//!    \qquad \mathbf q = (iG_x, iG_y, -G\operatorname{sgn}\Delta z), $$
//! with $\mathbf G = 2\pi(n_1/L_x, n_2/L_y)$; the $\mathbf G = 0$ term carries no field off
//! the layer (a uniformly magnetized sheet has none outside). A 3D-periodic system of
//! period $L_z$ in $z$ holds, besides the layer itself, its copies at $\pm L_z, \pm2L_z,
//! \dots$; for $|\Delta z| < L_z$ their sum has the weight
//! $w(G) = \sum_{l\ge1}e^{-lGL_z} = 1/(e^{GL_z}-1)$ and separates into sums over sources
//! (Yeh and Berkowitz 1999; Brodka 2004; Arnold, de Joannis and Holm 2002 for the
//! dipolar layer correction).

use glam::DVec3;

use std::f64::consts::PI;

/// Sources per block of the partial sums of [`LayerCorrection::load`].
const LOAD_BLOCK: usize = 4096;

/// Per-thread scratch of [`LayerCorrection::at`]: the phase tables and the exponentials.
type Scratch = (Vec<C>, Vec<C>, Vec<f64>);

thread_local! {
    /// Per-thread phase and exponential tables of [`LayerCorrection::at`].
    static PHASES: std::cell::RefCell<Scratch> = const {
        std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new()))
    };
}

/// A complex number as (re, im).
#[derive(Debug, Clone, Copy, Default)]
struct C(f64, f64);

impl C {
    #[inline]
    fn mul(self, o: C) -> C {
        C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
    #[inline]
    fn scale(self, s: f64) -> C {
        C(self.0 * s, self.1 * s)
    }
    #[inline]
    fn add(self, o: C) -> C {
        C(self.0 + o.0, self.1 + o.1)
    }
}

/// $\mathbf q\cdot\mathbf v$ for $\mathbf q = (iG_x, iG_y, \sigma G)$ and a real vector.
#[inline]
fn q_dot(g: DVec3, sigma: f64, v: DVec3) -> C {
    C(sigma * g.z * v.z, g.x * v.x + g.y * v.y)
}

/// Real part of $\mathbf q\\,c$ for $\mathbf q = (iG_x, iG_y, \sigma G)$ and a complex $c$.
#[inline]
fn re_q_times(g: DVec3, sigma: f64, c: C) -> DVec3 {
    DVec3::new(-g.x * c.1, -g.y * c.1, sigma * g.z * c.0)
}

/// Cut-off $G_c$ of a layer sum whose terms decay as $e^{-Gd}$: the largest $G$ with
/// $e^{-Gd}G/G_{\min} > $ `tolerance` (a few fixed-point steps).
fn wave_cutoff(lx: f64, ly: f64, d: f64, tolerance: f64) -> f64 {
    let g_min = 2.0 * PI / lx.max(ly);
    let mut gc = g_min;
    for _ in 0..50 {
        gc = ((gc / g_min).max(1.0) / tolerance).ln() / d;
    }
    gc.max(g_min)
}

/// The wave vectors $(G_x, G_y, |G|)$ of one half plane ($n_1 > 0$, or $n_1 = 0 < n_2$) with
/// $|G| \le G_c$, and their indices $(n_1, n_2)$.
fn half_plane(lx: f64, ly: f64, gc: f64) -> Vec<(DVec3, (usize, i64))> {
    let n1max = (gc * lx / (2.0 * PI)).ceil() as i64;
    let n2max = (gc * ly / (2.0 * PI)).ceil() as i64;
    let mut out = Vec::new();
    for n1 in 0..=n1max {
        for n2 in -n2max..=n2max {
            if n1 == 0 && n2 <= 0 {
                continue;
            }
            let gx = 2.0 * PI * n1 as f64 / lx;
            let gy = 2.0 * PI * n2 as f64 / ly;
            let g = (gx * gx + gy * gy).sqrt();
            if g <= gc {
                out.push((DVec3::new(gx, gy, g), (n1 as usize, n2)));
            }
        }
    }
    out
}

/// The dipolar layer correction: the field of the image layers $l\ne0$ of a slab in a box
/// of period $L_z$.
#[derive(Debug, Clone, Default)]
pub(crate) struct LayerCorrection {
    /// $(G_x, G_y, |G|)$ of one half plane, with the weight $w(G)/(A G)$.
    gs: Vec<(DVec3, f64)>,
    /// The integer indices $(n_1, n_2)$ of each wave vector.
    index: Vec<(usize, i64)>,
    /// The distinct moduli $|\mathbf G|$ (many wave vectors share one), and which one each
    /// wave vector has: one exponential $e^{G z}$ per distinct modulus and point.
    moduli: Vec<f64>,
    modulus_of: Vec<u32>,
    n1max: usize,
    n2max: i64,
    lx: f64,
    ly: f64,
    /// Period $L_z$ of the 3D-periodic box \[m\].
    lz: f64,
    /// $S_\pm(\mathbf G)$ per wave vector.
    s_plus: Vec<C>,
    s_minus: Vec<C>,
    z_centre: f64,
}

impl LayerCorrection {
    /// Wave vectors for lateral periods `lx`, `ly` \[m\], period `lz` \[m\] in $z$, sources and
    /// targets spread over at most `extent` \[m\] in $z$ around `z_centre`, kept while the
    /// largest term $e^{-G(L_z - \mathrm{extent})}G$ in units of the smallest $G$ exceeds
    /// `tolerance`.
    pub(crate) fn new(
        lx: f64,
        ly: f64,
        lz: f64,
        extent: f64,
        z_centre: f64,
        tolerance: f64,
    ) -> Self {
        let d = (lz - extent).max(1e-300);
        let gc = wave_cutoff(lx, ly, d, tolerance);
        let a = lx * ly;
        let n1max = (gc * lx / (2.0 * PI)).ceil() as i64;
        let n2max = (gc * ly / (2.0 * PI)).ceil() as i64;
        let mut gs = Vec::new();
        let mut index = Vec::new();
        for (g, idx) in half_plane(lx, ly, gc) {
            let w = 1.0 / (g.z * lz).exp_m1();
            // Factor 2 for the -G partner, 1/(2A) of the layer sum.
            gs.push((g, w / (a * g.z)));
            index.push(idx);
        }
        // Distinct moduli, merged within a relative 1e-14 (equal up to rounding).
        let mut sorted: Vec<f64> = gs.iter().map(|(g, _)| g.z).collect();
        sorted.sort_by(f64::total_cmp);
        let mut moduli: Vec<f64> = Vec::new();
        for g in sorted {
            if moduli.last().is_none_or(|&l| g > l * (1.0 + 1e-14)) {
                moduli.push(g);
            }
        }
        let modulus_of = gs
            .iter()
            .map(|(g, _)| {
                let k = moduli.partition_point(|&l| l < g.z * (1.0 - 1e-14));
                k.min(moduli.len() - 1) as u32
            })
            .collect();
        Self {
            gs,
            index,
            moduli,
            modulus_of,
            n1max: n1max as usize,
            n2max,
            lx,
            ly,
            lz,
            z_centre,
            ..Self::default()
        }
    }

    /// Number of wave vectors (one per $\pm\mathbf G$ pair).
    pub(crate) fn len(&self) -> usize {
        self.gs.len()
    }

    /// Phase tables $e^{i2\pi n_1x/L_x}$ ($n_1 = 0..n_1^{\max}$) and $e^{i2\pi n_2y/L_y}$
    /// ($n_2 = -n_2^{\max}..n_2^{\max}$) at `p`, by direct evaluation every 8 steps and
    /// products in between (relative error about $10^{-15}$).
    fn phases(&self, p: DVec3, ex: &mut Vec<C>, ey: &mut Vec<C>) {
        let table = |t: f64, n: usize, out: &mut Vec<C>| {
            out.clear();
            let (s1, c1) = t.sin_cos();
            let base = C(c1, s1);
            let mut cur = C(1.0, 0.0);
            for k in 0..=n {
                if k % 8 == 0 {
                    let (s, c) = (k as f64 * t).sin_cos();
                    cur = C(c, s);
                }
                out.push(cur);
                cur = cur.mul(base);
            }
        };
        let tx = 2.0 * PI * p.x / self.lx;
        let ty = 2.0 * PI * p.y / self.ly;
        table(tx, self.n1max, ex);
        let m = self.n2max.max(0) as usize;
        let mut pos = Vec::with_capacity(m + 1);
        table(ty, m, &mut pos);
        ey.clear();
        for k in (1..=m).rev() {
            ey.push(C(pos[k].0, -pos[k].1));
        }
        ey.extend_from_slice(&pos);
    }

    /// The source sums $S_\pm(\mathbf G) = \sum_j(\mathbf q_\pm\cdot\mathbf m_j)
    /// e^{-i\mathbf G\cdot\boldsymbol\rho_j\pm Gz_j}$: partial sums over fixed blocks of
    /// [`LOAD_BLOCK`] sources (on `threads` parts of the current rayon pool when more than
    /// one), added in block order, so the result is the same for every thread count.
    pub(crate) fn load(&mut self, positions: &[DVec3], moments: &[DVec3], threads: usize) {
        let nk = self.gs.len();
        self.s_plus.clear();
        self.s_minus.clear();
        self.s_plus.resize(nk, C::default());
        self.s_minus.resize(nk, C::default());
        let blocks = positions.len().div_ceil(LOAD_BLOCK);
        let this = &*self;
        let block = |b: usize| -> Vec<(C, C)> {
            let r = b * LOAD_BLOCK..((b + 1) * LOAD_BLOCK).min(positions.len());
            this.block_sums(&positions[r.clone()], &moments[r])
        };
        #[cfg(feature = "rayon")]
        let partial: Vec<Vec<(C, C)>> = if threads > 1 && blocks > 1 {
            use rayon::prelude::*;
            (0..blocks).into_par_iter().map(block).collect()
        } else {
            (0..blocks).map(block).collect()
        };
        #[cfg(not(feature = "rayon"))]
        let partial: Vec<Vec<(C, C)>> = {
            let _ = threads;
            (0..blocks).map(block).collect()
        };
        for part in &partial {
            for (k, &(sp, sm)) in part.iter().enumerate() {
                self.s_plus[k] = self.s_plus[k].add(sp);
                self.s_minus[k] = self.s_minus[k].add(sm);
            }
        }
    }

    /// $(S_+, S_-)$ per wave vector of the sources `positions`, `moments`.
    fn block_sums(&self, positions: &[DVec3], moments: &[DVec3]) -> Vec<(C, C)> {
        let mut acc = vec![(C::default(), C::default()); self.gs.len()];
        let (mut ex, mut ey, mut ez_of) = (Vec::new(), Vec::new(), Vec::new());
        let off = self.n2max.max(0);
        for (&r, &m) in positions.iter().zip(moments) {
            self.phases(r, &mut ex, &mut ey);
            self.exponentials(r.z, &mut ez_of);
            for (k, (&(g, _), &(n1, n2))) in self.gs.iter().zip(&self.index).enumerate() {
                let e = ex[n1].mul(ey[(n2 + off) as usize]);
                let phase = C(e.0, -e.1);
                let ez = ez_of[self.modulus_of[k] as usize];
                let (sp, sm) = &mut acc[k];
                *sp = sp.add(q_dot(g, -1.0, m).mul(phase).scale(ez));
                *sm = sm.add(q_dot(g, 1.0, m).mul(phase).scale(1.0 / ez));
            }
        }
        acc
    }

    /// $\sum_i\mathbf m_i\cdot\mathbf H(\mathbf r_i)$ \[A² m\] of the image layers at the sources
    /// themselves, for the lattice strained in its plane by each of `strains`: the strain
    /// $\varepsilon$ (`e[a][b]`, $a$ the displaced component, $b$ the lever, $x = 0$,
    /// $y = 1$) moves every in-plane position by $\varepsilon\boldsymbol\rho$, so each wave
    /// vector becomes $(1 - \varepsilon^\mathsf T)\mathbf G$ with its phases at the
    /// sources unchanged (to first order, exactly as used here), the cell area
    /// $A\det(1 + \varepsilon)$, and $z$ stays. The energy of the correction is
    /// $\mu_0/2$ times this (it is subtracted from the field). $O(N N_G)$ per strain: for
    /// the finite-difference strain derivative of a stress query.
    pub(crate) fn strained_self_sums(
        &self,
        positions: &[DVec3],
        moments: &[DVec3],
        strains: &[[[f64; 2]; 2]],
    ) -> Vec<f64> {
        let nk = self.gs.len();
        let a0 = self.lx * self.ly;
        // per strain: the strained (Gx, Gy, |G|) and weight of every wave vector
        let strained: Vec<Vec<(DVec3, f64)>> = strains
            .iter()
            .map(|e| {
                let det = (1.0 + e[0][0]) * (1.0 + e[1][1]) - e[0][1] * e[1][0];
                self.gs
                    .iter()
                    .map(|&(g, _)| {
                        let gx = g.x - e[0][0] * g.x - e[1][0] * g.y;
                        let gy = g.y - e[0][1] * g.x - e[1][1] * g.y;
                        let gm = (gx * gx + gy * gy).sqrt();
                        let w = 1.0 / ((gm * self.lz).exp_m1() * a0 * det * gm);
                        (DVec3::new(gx, gy, gm), w)
                    })
                    .collect()
            })
            .collect();
        // per strain and wave vector: S+, S-, A-, A+ (see the field's sums)
        let mut sums = vec![[C::default(); 4]; strains.len() * nk];
        let (mut ex, mut ey) = (Vec::new(), Vec::new());
        let off = self.n2max.max(0);
        for (&r, &m) in positions.iter().zip(moments) {
            self.phases(r, &mut ex, &mut ey);
            let dz = r.z - self.z_centre;
            for (si, gs) in strained.iter().enumerate() {
                for (k, (&(g, _), &(n1, n2))) in gs.iter().zip(&self.index).enumerate() {
                    let phase = ex[n1].mul(ey[(n2 + off) as usize]);
                    let conj = C(phase.0, -phase.1);
                    let ez = (g.z * dz).exp();
                    let (qm, qp) = (q_dot(g, -1.0, m), q_dot(g, 1.0, m));
                    let acc = &mut sums[si * nk + k];
                    acc[0] = acc[0].add(qm.mul(conj).scale(ez));
                    acc[1] = acc[1].add(qp.mul(conj).scale(1.0 / ez));
                    acc[2] = acc[2].add(qm.mul(phase).scale(1.0 / ez));
                    acc[3] = acc[3].add(qp.mul(phase).scale(ez));
                }
            }
        }
        strained
            .iter()
            .enumerate()
            .map(|(si, gs)| {
                gs.iter()
                    .enumerate()
                    .map(|(k, &(_, w))| {
                        let [sp, sm, am, ap] = sums[si * nk + k];
                        w * (am.mul(sp).0 + ap.mul(sm).0)
                    })
                    .sum()
            })
            .collect()
    }

    /// Field $\mathbf H$ [A/m] of the image layers at `p` and, with `grad`,
    /// $\nabla(\mathbf m\cdot\mathbf H)$ for the moment `m` at `p`.
    pub(crate) fn at(&self, p: DVec3, m: DVec3, grad: bool) -> (DVec3, DVec3) {
        // Phase tables in per-thread scratch: this runs once per target and evaluation, so
        // it must not allocate.
        PHASES.with(|cell| {
            let mut tables = cell.borrow_mut();
            let (ex, ey, ez_of) = &mut *tables;
            self.phases(p, ex, ey);
            self.exponentials(p.z, ez_of);
            self.at_with(m, grad, ex, ey, ez_of)
        })
    }

    /// $e^{G(z - z_c)}$ for every distinct modulus $G$.
    fn exponentials(&self, z: f64, out: &mut Vec<f64>) {
        out.clear();
        let dz = z - self.z_centre;
        out.extend(self.moduli.iter().map(|&g| (g * dz).exp()));
    }

    fn at_with(&self, m: DVec3, grad: bool, ex: &[C], ey: &[C], ez_of: &[f64]) -> (DVec3, DVec3) {
        let mut h = DVec3::ZERO;
        let mut gr = DVec3::ZERO;
        let off = self.n2max.max(0);
        for ((((&(g, w), &sp), &sm), &(n1, n2)), &which) in self
            .gs
            .iter()
            .zip(&self.s_plus)
            .zip(&self.s_minus)
            .zip(&self.index)
            .zip(&self.modulus_of)
        {
            let ez = ez_of[which as usize];
            let phase = ex[n1].mul(ey[(n2 + off) as usize]);
            // Images below (q+, e^{-G z}) and above (q-, e^{+G z}).
            let tp = phase.mul(sp).scale(w / ez);
            let tm = phase.mul(sm).scale(w * ez);
            h += re_q_times(g, -1.0, tp) + re_q_times(g, 1.0, tm);
            if grad {
                gr += re_q_times(g, -1.0, q_dot(g, -1.0, m).mul(tp))
                    + re_q_times(g, 1.0, q_dot(g, 1.0, m).mul(tm));
            }
        }
        (h, gr)
    }
}

/// Field $\mathbf H$ [A/m] of a laterally periodic layer of dipoles at a point `p` above
/// (`above = true`) or below all of them, by the Fourier form with every term down to a
/// relative `tolerance`.
pub(crate) fn layer_field_outside(
    lx: f64,
    ly: f64,
    positions: &[DVec3],
    moments: &[DVec3],
    p: DVec3,
    tolerance: f64,
) -> DVec3 {
    let above = positions.iter().all(|r| p.z > r.z);
    let dmin = positions
        .iter()
        .map(|r| (p.z - r.z).abs())
        .fold(f64::INFINITY, f64::min);
    let sigma = if above { -1.0 } else { 1.0 };
    let gc = wave_cutoff(lx, ly, dmin, tolerance);
    let a = lx * ly;
    let mut h = DVec3::ZERO;
    for (gv, _) in half_plane(lx, ly, gc) {
        let mut acc = C::default();
        for (&r, &m) in positions.iter().zip(moments) {
            let (s, c) = (gv.x * (p.x - r.x) + gv.y * (p.y - r.y)).sin_cos();
            let e = (-gv.z * (p.z - r.z).abs()).exp();
            acc = acc.add(q_dot(gv, sigma, m).mul(C(c, s)).scale(e));
        }
        h += re_q_times(gv, sigma, acc) / (a * gv.z);
    }
    h
}
