//! Smooth particle-mesh Ewald (SPME) for the reciprocal-space part of the 3D-periodic
//! dipolar Ewald sum with tinfoil (metallic) boundaries.
//!
//! # What is computed
//!
//! For moments $\mathbf m_j$ \[A m²\] at positions $\mathbf r_j$ in a box of edges
//! $L_x, L_y, L_z$ (volume $V$), periodic in all three directions, and Ewald splitting
//! parameter $\alpha$ \[1/m\], the reciprocal part of the field \[A/m\] is
//!
//! $$ \mathbf H_{\mathrm{rec}}(\mathbf r) = \frac{-1}{V} \sum_{\mathbf k \ne 0}
//! \frac{e^{-k^2/(4\alpha^2)}}{k^2} \mathbf k \left(\mathbf k \cdot S(\mathbf k)\right)
//! e^{i \mathbf k \cdot \mathbf r},
//! \qquad S(\mathbf k) = \sum_j \mathbf m_j e^{-i \mathbf k \cdot \mathbf r_j}, $$
//!
//! real part, with $\mathbf k = 2\pi (n_1/L_x, n_2/L_y, n_3/L_z)$. It *includes* the term
//! $j = i$: the caller subtracts the self field $\alpha^3 \mathbf m_i / (3 \pi^{3/2})$.
//! There is no $\mathbf k = 0$ term (tinfoil boundary). Optionally the force quantity
//! $\mathbf G_i = \nabla_{\mathbf r_i} (\mathbf m_i \cdot \mathbf H_{\mathrm{rec}})(\mathbf r_i)$
//! \[N/μ0\] is returned (with the sources held fixed); the force is $\mu_0 \mathbf G_i$.
//!
//! # Method (Essmann et al., J. Chem. Phys. 103, 8577, 1995), multipoles by derivatives
//!
//! With scaled coordinates $u = K (r - r_{\mathrm{lo}}) / L$ per axis ($K$ mesh points),
//! the Euler exponential spline
//! $e^{2 \pi i m u / K} \approx b(m) \sum_{g} M_p(u - g) e^{2 \pi i m g / K}$
//! with cardinal B-splines $M_p$ of order $p$ approximates every structure factor by the
//! discrete Fourier transform of a mesh quantity. The field is the gradient of a scalar:
//! $\mathbf H_{\mathrm{rec}} = -\nabla\psi$ with
//! $\hat\psi \propto -i\\,\mathbf k\cdot S(\mathbf k)$, and
//! $-i\\,\mathbf k\cdot\mathbf m_j e^{-i\mathbf k\cdot\mathbf r_j} = \mathbf m_j\cdot\nabla_j e^{-i\mathbf k\cdot\mathbf r_j}$,
//! so a dipole spreads as the derivative of its weights (as multipoles do in the
//! particle-mesh Ewald of Sagui, Pedersen and Darden, J. Chem. Phys. 120, 73, 2004). One
//! scalar source density, one forward and one inverse transform, and the field by the
//! analytic gradient of the interpolation:
//!
//! $$ \rho(g) = \sum_j \mathbf m_j\cdot\nabla W_j(g), \qquad
//! P = \mathrm{DFT}^{-1} \left[ \frac{-1}{V} \frac{e^{-k^2/(4\alpha^2)}}{k^2}
//! \left| b_1 b_2 b_3 \right|^2 \hat\rho \right],
//! \qquad \mathbf H_i = \sum_g \nabla W_i(g)\\, P(g), $$
//!
//! where $W_i(g)$ is the product of the three B-spline weights of particle $i$ and
//! $\nabla$ acts on the particle position. The force quantity is
//! $\mathbf G_i = \sum_g \left(\nabla\nabla W_i(g)\cdot\mathbf m_i\right) P(g)$, with the
//! second derivatives of the B-splines. Two transforms per evaluation instead of the six
//! of a field computed by differentiation in Fourier space ($\mathbf k(\mathbf k\cdot\hat Q)$
//! on three moment meshes); at the same mesh and order the field error is about twice as
//! large (measured by the tests: random and chained scenes, orders 4 to 10), which the
//! calibration table absorbs.
//!
//! Modes at the Nyquist index of an even mesh are dropped (for odd $p$ the spline modulus
//! $b$ has a pole there); the mesh is chosen so that those modes carry a negligible weight
//! anyway.
//!
//! The source density is spread onto one real mesh, transformed with a real-to-complex FFT
//! along $x$ and complex FFTs along $y$ and $z$, multiplied by the influence function,
//! transformed back and interpolated. Only the planes $z$ that the support of some particle
//! covers are spread, transformed along $x$ and $y$, and transformed back (the others have a
//! zero source density and are never interpolated). When that run of planes is much shorter
//! than the period, the convolution along $z$ is restricted to it as well: between two of
//! its planes the periodic kernel is needed only at offsets shorter than the run, so FFTs
//! of about twice the run's length replace those of length $K_z$ (exactly, up to
//! rounding). In a slab the vacuum padding then costs almost nothing in the transforms.
//! The particles are sorted by blocks of rows of their first $y$ index, then by first plane,
//! then by first row; the interpolation visits them in that order, so that it sweeps the
//! planes once per block of rows with that block's rows in cache.
//!
//! # Determinism
//!
//! Spreading runs plane by plane in $z$: every plane sums the contributions of the particles
//! whose support covers it in a fixed order (particles bucketed by their first $z$ plane,
//! buckets visited in a fixed order, particles in a bucket by index). The FFT lines and the
//! per-particle interpolation are independent. So results are bitwise identical for every
//! thread count.

// The crate-internal API is used by the periodic field operator (merged separately).

use std::fmt;
use std::sync::Arc;

use glam::DVec3;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};

/// Largest supported B-spline order.
pub(crate) const MAX_ORDER: usize = 12;

/// Smallest supported B-spline order.
pub(crate) const MIN_ORDER: usize = 2;

/// Per-thread scratch space (one per part of the parallel split).
#[derive(Clone)]
struct Scratch {
    /// FFT scratch (large enough for every plan).
    fft: Vec<Complex64>,
    /// One transposed complex plane, $K_y (K_x/2+1)$ values.
    plane: Vec<Complex64>,
    /// Strain terms per $k_x$ line of the last solve that asked for them (`Pme::strain_terms`):
    /// the line index, its energy sum and its tensor's $xx, yy, zz, xy, xz, yz$.
    strain: Vec<(usize, f64, [f64; 6])>,
}

/// The mesh convolution along $z$ for sources and targets on a run of at most `width`
/// planes. Between two planes of the run the periodic kernel is needed only at offsets
/// below `width`, so the convolution is an aperiodic one of that reach, computed exactly
/// with FFTs of length `len` (at least twice `width` less one) instead of $K_z$ (same
/// values up to rounding).
struct ShortZ {
    /// Largest run of planes served.
    width: usize,
    /// Transform length.
    len: usize,
    /// Forward and inverse plans of length `len`.
    fft: [Arc<dyn Fft<f64>>; 2],
    /// The kernel's transform (real: the kernel is real and even in the offset), divided by
    /// `len`, layout `[kx][y][m]`.
    kernel: Vec<f64>,
}

/// Smooth particle-mesh Ewald solver for the reciprocal part of the dipolar Ewald sum.
///
/// Holds the meshes, FFT plans, the influence function and a per-particle cache of the
/// B-spline weights (reused while the positions are bitwise unchanged). After the first
/// call at a given particle count and thread setting, nothing is allocated per call.
pub(crate) struct Pme {
    /// Box corner \[m\].
    lo: DVec3,
    /// Box edge lengths \[m\].
    lengths: DVec3,
    /// Ewald splitting parameter \[1/m\].
    alpha: f64,
    /// Mesh points per axis $(K_x, K_y, K_z)$.
    mesh: [usize; 3],
    /// B-spline order $p$.
    order: usize,
    /// Thread setting: `1` serial, `0` one part per pool thread, otherwise parts.
    threads: usize,
    /// Complex length of the real-to-complex transform along $x$, $K_x/2+1$.
    kh: usize,
    /// Real-to-complex plan along $x$.
    r2c: Arc<dyn RealToComplex<f64>>,
    /// Complex-to-real plan along $x$.
    c2r: Arc<dyn ComplexToReal<f64>>,
    /// Forward and inverse plans along $y$.
    fft_y: [Arc<dyn Fft<f64>>; 2],
    /// Forward and inverse plans along $z$.
    fft_z: [Arc<dyn Fft<f64>>; 2],
    /// Scratch length needed by the plans.
    fft_scratch_len: usize,
    /// Wave-vector components \[1/m\] per mesh index: $x$ (length `kh`), $y$, $z$.
    kx: Vec<f64>,
    /// See `kx`.
    ky: Vec<f64>,
    /// See `kx`.
    kz: Vec<f64>,
    /// Scalar influence function in layout `[kx][y][z]`, zero for excluded modes.
    influence: Vec<f64>,
    /// The convolution along $z$ restricted to a run of planes, when that is much shorter
    /// than the mesh (a slab's particles and their padding; see [`ShortZ`]).
    short_z: Option<ShortZ>,
    /// Whether [`ShortZ`] may be used (tests compare with it off).
    allow_short_z: bool,
    /// The next solve accumulates the strain terms of the energy (full convolution along
    /// $z$, [`strain_terms`](Self::strain_terms)).
    want_strain: bool,
    /// Mirror sources (ideal poles): every source $(\mathbf r, \mathbf m)$ stands also for its
    /// image at $u_z \to K_z - u_z$ with moment $(-m_x, -m_y, m_z)$, which is not spread but
    /// filled in from the real planes (see [`set_mirror`](Self::set_mirror)).
    mirror: bool,
    /// Real mesh, layout `[z][y][x]`: source density $\rho$, then potential $P$.
    real: Vec<f64>,
    /// Complex half mesh, layout `[z][kx][y]`.
    half_a: Vec<Complex64>,
    /// Complex half mesh, layout `[kx][y][z]` ($z$ over the period, or over the lines of
    /// [`ShortZ`]); allocated on first use.
    half_b: Vec<Complex64>,
    /// Per-part scratch.
    scratch: Vec<Scratch>,
    /// Positions the particle cache was computed for.
    cached_positions: Vec<DVec3>,
    /// Whether the cache matches `cached_positions`.
    cache_valid: bool,
    /// Sort key (of the first $(y, z)$ cell, [`cell_key`]) per particle.
    keys: Vec<u32>,
    /// First mesh index of the support per axis, per sorted slot.
    base: Vec<[u32; 3]>,
    /// B-spline weights per sorted slot `k`, index `(k * 3 + axis) * p + t`.
    weights: Vec<f64>,
    /// Derivatives of the weights with respect to the scaled coordinate $u$, same layout.
    dweights: Vec<f64>,
    /// Second derivatives of the weights, same layout.
    ddweights: Vec<f64>,
    /// Particle indices sorted (stably) by the key of their first $(y, z)$ cell.
    z_order: Vec<u32>,
    /// Bucket starts into `z_order` per cell key ([`cell_key`]), one more than the keys.
    z_start: Vec<u32>,
    /// The planes `z0..z1` (no wrap) that hold the support of every cached particle: the
    /// source density vanishes outside, and the interpolation reads nothing else (a slab's
    /// vacuum padding is skipped by the plane transforms).
    planes: (usize, usize),
    /// Moments in `z_order` (spread and gathered in sorted order for locality).
    sorted_m: Vec<DVec3>,
    /// Interpolated fields in `z_order`.
    sorted_h: Vec<DVec3>,
    /// Interpolated force quantities in `z_order`.
    sorted_g: Vec<DVec3>,
}

impl fmt::Debug for Pme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Pme")
            .field("lo", &self.lo)
            .field("lengths", &self.lengths)
            .field("alpha", &self.alpha)
            .field("mesh", &self.mesh)
            .field("order", &self.order)
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

/// B-spline weights of order `p` at fractional offset `w` in $[0, 1)$.
///
/// Writes `wt[t]` $= M_p(w + p - 1 - t)$, `dwt[t]` $= M_p^{\prime}(w + p - 1 - t)$ and
/// `ddwt[t]` $= M_p^{\prime\prime}(w + p - 1 - t)$ (zero for $p = 2$) for `t` in `0..p`: the
/// weights of mesh points `floor(u) - p + 1 + t` for $u = $ `floor(u)` $+ w$.
fn bspline(w: f64, p: usize, wt: &mut [f64], dwt: &mut [f64], ddwt: &mut [f64]) {
    debug_assert!((MIN_ORDER..=MAX_ORDER).contains(&p));
    // c[j] = M_n(w + j), j = 0..n, built up from M_1 (the indicator of [0, 1)).
    let mut c = [0.0; MAX_ORDER];
    c[0] = 1.0;
    let mut d = [0.0; MAX_ORDER];
    let mut dd = [0.0; MAX_ORDER];
    for n in 2..=p {
        if n == p - 1 {
            // M_p''(x) = M_{p-2}(x) - 2 M_{p-2}(x - 1) + M_{p-2}(x - 2); c holds M_{p-2}.
            for j in 0..p {
                let at = |k: usize| if k < p { c[k] } else { 0.0 };
                let c0 = at(j);
                let c1 = if j >= 1 { at(j - 1) } else { 0.0 };
                let c2 = if j >= 2 { at(j - 2) } else { 0.0 };
                dd[j] = c0 - 2.0 * c1 + c2;
            }
        }
        if n == p {
            // M_p'(x) = M_{p-1}(x) - M_{p-1}(x - 1).
            d[0] = c[0];
            for j in 1..p {
                d[j] = c[j] - c[j - 1];
            }
        }
        let inv = 1.0 / (n - 1) as f64;
        // M_n(x) = (x M_{n-1}(x) + (n - x) M_{n-1}(x - 1)) / (n - 1), in place from the top.
        c[n - 1] = (1.0 - w) * c[n - 2] * inv;
        for j in (1..n - 1).rev() {
            let x = w + j as f64;
            c[j] = (x * c[j] + (n as f64 - x) * c[j - 1]) * inv;
        }
        c[0] *= w * inv;
    }
    for t in 0..p {
        wt[t] = c[p - 1 - t];
        dwt[t] = d[p - 1 - t];
        ddwt[t] = dd[p - 1 - t];
    }
}

/// Squared modulus $|b(m)|^2$ of the Euler exponential spline factor for mesh size `k`,
/// order `p`, for every index `m` in `0..k`; `None` where it is undefined (a zero of the
/// denominator, odd $p$ at the Nyquist index) or negligibly conditioned.
fn bspline_moduli(k: usize, p: usize) -> Vec<Option<f64>> {
    // Values M_p(j) at the integers j = 1..p-1.
    let mut wt = [0.0; MAX_ORDER];
    let mut dwt = [0.0; MAX_ORDER];
    let mut ddwt = [0.0; MAX_ORDER];
    bspline(0.0, p, &mut wt, &mut dwt, &mut ddwt);
    // wt[t] = M_p(p - 1 - t), so M_p(j) = wt[p - 1 - j].
    (0..k)
        .map(|m| {
            let mut re = 0.0;
            let mut im = 0.0;
            for j in 0..p - 1 {
                let mp = wt[p - 2 - j]; // M_p(j + 1)
                let arg = 2.0 * std::f64::consts::PI * (m * j % k) as f64 / k as f64;
                re += mp * arg.cos();
                im += mp * arg.sin();
            }
            let den = re * re + im * im;
            if den > 1e-10 {
                Some(1.0 / den)
            } else {
                None
            }
        })
        .collect()
}

/// Signed frequency of mesh index `m` for a mesh of `k` points; `None` at an even mesh's
/// Nyquist index.
fn frequency(m: usize, k: usize) -> Option<f64> {
    if 2 * m == k {
        None
    } else if 2 * m < k {
        Some(m as f64)
    } else {
        Some(m as f64 - k as f64)
    }
}

/// Smallest integer $\ge n$ of the form $2^a 3^b 5^c$.
pub(crate) fn smooth_size(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for f in [2, 3, 5] {
            while r.is_multiple_of(f) {
                r /= f;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

/// B-spline orders of the calibration table rows (even orders only: odd orders need the
/// Nyquist exclusion of their spline modulus and were erratic on coarse meshes).
const CAL_ORDERS: [usize; 4] = [4, 6, 8, 10];

/// Target relative RMS errors of $\mathbf H_{\mathrm{rec}}$ of the calibration columns.
const CAL_TARGETS: [f64; 9] = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10];

/// Largest mesh spacing $\alpha h$ per order (rows) and target (columns); `0.0` means not
/// calibrated (not reached in the sweep down to $\alpha h = 0.091$).
///
/// Measured by the ignored test `calibration` (spacings $\alpha h = 0.93^n$, mesh
/// $K = \lceil \alpha L / (\alpha h) \rceil$ per axis) on both test configurations (400
/// random spheres and 12 chains along $z$ in a $10 \times 8 \times 14$ μm box, $\alpha$ =
/// 3.5/(3 μm)): each entry is the largest sampled spacing at which, and at every finer
/// sampled spacing, the larger of the two relative RMS errors is at most *half* the
/// target (margin 2). The error behaves like $(c \alpha h)^p$ with $c \approx 0.6$, as the
/// aliasing of the B-spline interpolation predicts; the chains are the harder case.
/// Re-measured for the spreading by derivatives (two transforms; errors about twice those
/// of the earlier six-transform scheme at the same mesh, so the spacings are about 7 %
/// finer at order 10).
const CAL_ALPHA_H: [[f64; 9]; 4] = [
    [0.252, 0.141, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.419, 0.291, 0.188, 0.141, 0.105, 0.0, 0.0, 0.0, 0.0],
    [0.450, 0.362, 0.291, 0.234, 0.188, 0.141, 0.113, 0.0, 0.0],
    [
        0.484, 0.419, 0.362, 0.291, 0.252, 0.188, 0.163, 0.122, 0.113,
    ],
];

impl Pme {
    /// A solver for the box with corner `lo` \[m\] and edges `lengths` \[m\], splitting
    /// parameter `alpha` \[1/m\], `mesh` points per axis and B-spline order `order`.
    ///
    /// Any mesh size works (rustfft); sizes $2^a 3^b 5^c$ are fastest.
    ///
    /// # Panics
    ///
    /// If `order` is outside `2..=12`, a mesh size is below `order`, or `lengths` or
    /// `alpha` are not positive and finite.
    pub(crate) fn new(
        lo: DVec3,
        lengths: DVec3,
        alpha: f64,
        mesh: [usize; 3],
        order: usize,
    ) -> Self {
        assert!(
            (MIN_ORDER..=MAX_ORDER).contains(&order),
            "Pme: order {order} outside {MIN_ORDER}..={MAX_ORDER}"
        );
        assert!(
            mesh.iter().all(|&k| k >= order),
            "Pme: mesh {mesh:?} smaller than the order {order}"
        );
        assert!(
            lengths.is_finite() && lengths.min_element() > 0.0 && alpha.is_finite() && alpha > 0.0,
            "Pme: box lengths and alpha must be positive and finite"
        );
        let [k1, k2, k3] = mesh;
        let kh = k1 / 2 + 1;
        let mut rplanner = RealFftPlanner::<f64>::new();
        let r2c = rplanner.plan_fft_forward(k1);
        let c2r = rplanner.plan_fft_inverse(k1);
        let mut planner = FftPlanner::<f64>::new();
        let fft_y = [planner.plan_fft_forward(k2), planner.plan_fft_inverse(k2)];
        let fft_z = [planner.plan_fft_forward(k3), planner.plan_fft_inverse(k3)];
        let fft_scratch_len = [
            r2c.get_scratch_len(),
            c2r.get_scratch_len(),
            fft_y[0].get_inplace_scratch_len(),
            fft_y[1].get_inplace_scratch_len(),
            fft_z[0].get_inplace_scratch_len(),
            fft_z[1].get_inplace_scratch_len(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0);

        let two_pi = 2.0 * std::f64::consts::PI;
        let freqs = |k: usize, l: f64| -> Vec<Option<f64>> {
            (0..k)
                .map(|m| frequency(m, k).map(|f| two_pi * f / l))
                .collect()
        };
        let fx = freqs(k1, lengths.x);
        let fy = freqs(k2, lengths.y);
        let fz = freqs(k3, lengths.z);
        let bx = bspline_moduli(k1, order);
        let by = bspline_moduli(k2, order);
        let bz = bspline_moduli(k3, order);
        let volume = lengths.x * lengths.y * lengths.z;
        let four_a2 = 4.0 * alpha * alpha;
        let mut influence = vec![0.0; kh * k2 * k3];
        for ix in 0..kh {
            for iy in 0..k2 {
                for iz in 0..k3 {
                    let (Some(kx), Some(ky), Some(kz)) = (fx[ix], fy[iy], fz[iz]) else {
                        continue;
                    };
                    let (Some(b1), Some(b2), Some(b3)) = (bx[ix], by[iy], bz[iz]) else {
                        continue;
                    };
                    let k2n = kx * kx + ky * ky + kz * kz;
                    if k2n == 0.0 {
                        continue;
                    }
                    influence[(ix * k2 + iy) * k3 + iz] =
                        -(-k2n / four_a2).exp() / (k2n * volume) * b1 * b2 * b3;
                }
            }
        }
        let unwrap = |v: Vec<Option<f64>>| v.into_iter().map(|f| f.unwrap_or(0.0)).collect();
        let mut kxv: Vec<f64> = unwrap(fx);
        kxv.truncate(kh);
        let mut pme = Pme {
            lo,
            lengths,
            alpha,
            mesh,
            order,
            threads: 1,
            kh,
            r2c,
            c2r,
            fft_y,
            fft_z,
            fft_scratch_len,
            kx: kxv,
            ky: unwrap(fy),
            kz: unwrap(fz),
            influence,
            short_z: None,
            allow_short_z: true,
            want_strain: false,
            mirror: false,
            real: vec![0.0; k1 * k2 * k3],
            half_a: vec![Complex64::default(); kh * k2 * k3],
            half_b: Vec::new(),
            scratch: Vec::new(),
            cached_positions: Vec::new(),
            cache_valid: false,
            base: Vec::new(),
            weights: Vec::new(),
            dweights: Vec::new(),
            ddweights: Vec::new(),
            z_order: Vec::new(),
            z_start: vec![0; k2.div_ceil(ROW_BLOCK) * ROW_BLOCK * k3 + 1],
            planes: (0, k3),
            keys: Vec::new(),
            sorted_m: Vec::new(),
            sorted_h: Vec::new(),
            sorted_g: Vec::new(),
        };
        pme.ensure_scratch(1);
        pme
    }

    /// The mesh points per axis.
    pub(crate) fn mesh(&self) -> [usize; 3] {
        self.mesh
    }

    /// The B-spline order.
    pub(crate) fn order(&self) -> usize {
        self.order
    }

    #[cfg(test)]
    /// Calibrated `(mesh, order)` for a relative RMS error of $\mathbf H_{\mathrm{rec}}$ of at
    /// most `target`, assuming a particle density of $\alpha^3 / 4$ (one particle per four
    /// volumes $\alpha^{-3}$, the order of the intended use); see
    /// [`parameters_for_particles`](Self::parameters_for_particles).
    pub(crate) fn parameters_for(lengths: DVec3, alpha: f64, target: f64) -> ([usize; 3], usize) {
        let volume = lengths.x * lengths.y * lengths.z;
        let n = (0.25 * volume * alpha.powi(3)).ceil().max(1.0) as usize;
        Self::parameters_for_particles(lengths, alpha, target, n)
    }

    /// Calibrated `(mesh, order)` for a relative RMS error of $\mathbf H_{\mathrm{rec}}$ of at
    /// most `target` with `n` particles: for each order the coarsest mesh whose spacing
    /// $\alpha h$ the calibration table allows, then the cheapest by the cost model
    /// $c_1 N p^3 + c_2 M \log_2 M$ ($M$ mesh points; see `CAL_ALPHA_H` and the tests for
    /// the measurements). Targets below the calibrated range get the finest setting.
    pub(crate) fn parameters_for_particles(
        lengths: DVec3,
        alpha: f64,
        target: f64,
        n: usize,
    ) -> ([usize; 3], usize) {
        let mut best: Option<(f64, [usize; 3], usize)> = None;
        for (row, &p) in CAL_ORDERS.iter().enumerate() {
            let ah = allowed_alpha_h(row, target);
            if !(ah > 0.0) {
                continue;
            }
            let mesh = [lengths.x, lengths.y, lengths.z].map(|l| {
                let k = (alpha * l / ah).ceil();
                let k = if k.is_finite() {
                    k.min(1e7) as usize
                } else {
                    1
                };
                smooth_size(k.max(2 * p))
            });
            let m = (mesh[0] * mesh[1] * mesh[2]) as f64;
            let cost = COST_PARTICLE * n as f64 * (p * p * p) as f64 + COST_MESH * m * m.log2();
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, mesh, p));
            }
        }
        match best {
            Some((_, mesh, p)) => (mesh, p),
            None => {
                // Below the calibrated range: the finest calibrated setting.
                let p = CAL_ORDERS[CAL_ORDERS.len() - 1];
                let ah = CAL_ALPHA_H[CAL_ORDERS.len() - 1][CAL_TARGETS.len() - 1];
                let mesh = [lengths.x, lengths.y, lengths.z]
                    .map(|l| smooth_size(((alpha * l / ah).ceil().min(1e7) as usize).max(2 * p)));
                (mesh, p)
            }
        }
    }

    /// Splits the work into `threads` parts on the current rayon pool (feature `rayon`);
    /// `1` is serial, `0` one part per pool thread. Results are bitwise identical for
    /// every value. Without the feature the setting is stored and ignored.
    pub(crate) fn set_threads(&mut self, threads: usize) {
        self.threads = threads;
    }

    /// With `mirror`, every source given to [`apply`](Self::apply) and
    /// [`field_at_points`](Self::field_at_points) stands also for its mirror image in the
    /// planes $u_z = 0$ and $u_z = K_z/2$ (scaled coordinates, $u_z = K_z (z - z_\mathrm{lo})/L_z$):
    /// the image at $u_z^{\prime} = K_z - u_z$ with moment $(-m_x, -m_y, m_z)$, as the ideal
    /// poles place them (docs/boundaries.md). The images are not spread. Their source density
    /// is the real one mirrored and negated, exactly: with the weight of mesh plane $g$ for a
    /// source at $u$ being $M_p(u - g)$ (periodic in $K_z$) and $M_p(x) = M_p(p - x)$, the
    /// image has $M_p(K_z - u - g) = M_p(u - g^{\prime})$ with $g^{\prime} = K_z - p - g$ (mod
    /// $K_z$), and $M_p^{\prime}(K_z - u - g) = -M_p^{\prime}(u - g^{\prime})$, so that
    /// $\rho_\mathrm{img}(g) = -\rho(g^{\prime})$ for each of the three moment components. That
    /// holds plane by plane, so after the transforms along $x$ and $y$ as well: the real
    /// planes alone are spread and transformed, and the $z$ lines of the middle pass take
    /// $A(g) - A(g^{\prime})$. Halves the spreading, the plane transforms and the memory of the
    /// spline cache of the ideal poles; any $K_z \ge p$ works.
    pub(crate) fn set_mirror(&mut self, mirror: bool) {
        if self.mirror != mirror {
            self.mirror = mirror;
            self.cache_valid = false;
        }
    }

    /// Number of parts for the parallel split.
    fn parts(&self) -> usize {
        #[cfg(feature = "rayon")]
        let t = if self.threads == 0 {
            rayon::current_num_threads()
        } else {
            self.threads
        };
        #[cfg(not(feature = "rayon"))]
        let t = 1;
        t.max(1)
    }

    /// Makes sure there are at least `parts` scratch sets.
    fn ensure_scratch(&mut self, parts: usize) {
        let plane = self.kh * self.mesh[1];
        while self.scratch.len() < parts {
            self.scratch.push(Scratch {
                fft: vec![Complex64::default(); self.fft_scratch_len],
                plane: vec![Complex64::default(); plane],
                strain: Vec::new(),
            });
        }
    }

    /// Heap bytes held (meshes, tables, caches, scratch).
    pub(crate) fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        let c = size_of::<Complex64>();
        let f = size_of::<f64>();
        self.real.capacity() * f
            + (self.half_a.capacity() + self.half_b.capacity()) * c
            + (self.influence.capacity() + self.kx.capacity() + self.ky.capacity()) * f
            + self.short_z.as_ref().map_or(0, |z| z.kernel.capacity() * f)
            + self.kz.capacity() * f
            + self
                .scratch
                .iter()
                .map(|s| (s.fft.capacity() + s.plane.capacity()) * c)
                .sum::<usize>()
            + self.scratch.capacity() * size_of::<Scratch>()
            + self.cached_positions.capacity() * size_of::<DVec3>()
            + self.base.capacity() * size_of::<[u32; 3]>()
            + (self.weights.capacity() + self.dweights.capacity() + self.ddweights.capacity()) * f
            + (self.z_order.capacity() + self.z_start.capacity()) * size_of::<u32>()
            + (self.sorted_h.capacity() + self.sorted_g.capacity()) * size_of::<DVec3>()
            + (self.sorted_m.capacity() * size_of::<DVec3>())
            + self.keys.capacity() * size_of::<u32>()
    }

    /// $\mathbf H_{\mathrm{rec}}$ \[A/m\] at the first `h.len()` particles into `h`
    /// (overwritten), including the self term; if `g` is given, $\mathbf G_i$ \[N/μ0\] into it.
    /// All particles are sources.
    ///
    /// # Panics
    ///
    /// If the slice lengths differ.
    pub(crate) fn apply(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        h: &mut [DVec3],
        g: Option<&mut [DVec3]>,
    ) {
        let n = positions.len();
        assert_eq!(moments.len(), n, "Pme::apply: moments length");
        assert!(h.len() <= n, "Pme::apply: h length");
        if let Some(g) = g.as_deref() {
            assert_eq!(g.len(), h.len(), "Pme::apply: g length");
        }
        self.solve_mesh(positions, moments, false);
        self.gather_particles(h, g);
    }

    /// [`apply`](Self::apply) without the force quantity, and the strain terms of the mesh
    /// energy: $\sum_{\mathbf k}E(\mathbf k)$, which is $\sum_j\mathbf m_j\cdot\mathbf H_{\mathrm{rec}}(\mathbf r_j)$
    /// over all sources ($2U_\mathrm{rec}/\mu_0$ up to the sign convention: $E > 0$), and
    /// $\sum_{\mathbf k}E(\mathbf k)\\,2\mathbf k\otimes\mathbf k\\,(1/k^2 + 1/4\alpha^2)$ \[A² m\]
    /// (mirror images included for poles). Runs the convolution along $z$ over the whole
    /// period; the per-line sums are added in line order, so the result does not depend
    /// on the thread setting.
    pub(crate) fn strain_terms(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        h: &mut [DVec3],
    ) -> (f64, glam::DMat3) {
        self.want_strain = true;
        self.apply(positions, moments, h, None);
        self.want_strain = false;
        let mut lines: Vec<(usize, f64, [f64; 6])> = self
            .scratch
            .iter_mut()
            .flat_map(|s| s.strain.drain(..))
            .collect();
        lines.sort_by_key(|l| l.0);
        let (mut e, mut t) = (0.0, [0.0; 6]);
        for (_, le, lt) in lines {
            e += le;
            for (a, b) in t.iter_mut().zip(lt) {
                *a += b;
            }
        }
        let m = glam::DMat3::from_cols(
            DVec3::new(t[0], t[3], t[4]),
            DVec3::new(t[3], t[1], t[5]),
            DVec3::new(t[4], t[5], t[2]),
        );
        (e, m)
    }

    /// $\mathbf H_{\mathrm{rec}}$ \[A/m\] of the sources (`positions`, `moments`) at arbitrary
    /// `points` into `out` (overwritten).
    ///
    /// # Panics
    ///
    /// If the slice lengths differ.
    pub(crate) fn field_at_points(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: &[DVec3],
        out: &mut [DVec3],
    ) {
        assert_eq!(
            moments.len(),
            positions.len(),
            "Pme::field_at_points: moments length"
        );
        assert_eq!(out.len(), points.len(), "Pme::field_at_points: out length");
        self.solve_mesh(positions, moments, true);
        let parts = self.parts().min(points.len().max(1));
        let chunk = points.len().div_ceil(parts).max(1);
        let ctx = self.gather_context();
        #[cfg(feature = "rayon")]
        if parts > 1 {
            use rayon::prelude::*;
            out.par_chunks_mut(chunk)
                .zip(points.par_chunks(chunk))
                .for_each(|(o, p)| ctx.gather_points(p, o));
            return;
        }
        for (o, p) in out.chunks_mut(chunk).zip(points.chunks(chunk)) {
            ctx.gather_points(p, o);
        }
    }

    /// Spreads the moments, transforms, applies the influence function and transforms back:
    /// afterwards `real` holds the mesh field $\Phi$ on the planes of the particles' support
    /// (`planes`), or on every plane with `all_planes` (for arbitrary points).
    fn solve_mesh(&mut self, positions: &[DVec3], moments: &[DVec3], all_planes: bool) {
        let parts = self.parts();
        self.ensure_scratch(parts);
        self.update_cache(positions);
        self.sorted_m.clear();
        // Moments in mesh units: the spreading uses derivatives with respect to u.
        let scale = self.gather_context().geometry.scale();
        self.sorted_m
            .extend(self.z_order.iter().map(|&j| moments[j as usize] * scale));
        let [k1, k2, k3] = self.mesh;
        let kh = self.kh;
        let real_plane = k1 * k2;
        let half_plane = kh * k2;

        // Pass 1: spread per z plane, real-to-complex along x, FFT along y, on the planes
        // that hold sources (the others have a zero spectrum).
        let (z0, z1) = self.planes;
        let nz = (z1 - z0).max(1);
        let zchunk = nz.div_ceil(parts.min(nz));
        let forward = Forward {
            pme_mesh: self.mesh,
            kh,
            order: self.order,
            base: &self.base,
            weights: &self.weights,
            dweights: &self.dweights,
            moments: &self.sorted_m,
            z_start: &self.z_start,
            r2c: &*self.r2c,
            fft_y: &*self.fft_y[0],
        };
        run_chunks(
            &mut self.real[z0 * real_plane..z1 * real_plane],
            zchunk * real_plane,
            &mut self.half_a[z0 * half_plane..z1 * half_plane],
            zchunk * half_plane,
            &mut self.scratch,
            parts,
            |ci, r, a, s| forward.run(z0 + ci * zchunk, r, a, s),
        );

        // Pass 2: per kx, transpose to [kx][y][z], FFT along z, multiply, inverse FFT: over
        // the whole period, or over the run of planes when that is much shorter.
        // The mirrored planes fill (nearly) the whole period: no short convolution.
        let short =
            !all_planes && !self.mirror && !self.want_strain && self.prepare_short_z(z1 - z0);
        let xchunk = kh.div_ceil(parts.min(kh));
        let (zlen, zbase) = match (&self.short_z, short) {
            (Some(sz), true) => (sz.len, z0),
            _ => (k3, 0),
        };
        let middle = Middle {
            mesh: self.mesh,
            planes: (z0, z1),
            kh,
            half_a: &self.half_a,
            influence: &self.influence,
            fft_z: [&*self.fft_z[0], &*self.fft_z[1]],
            short: self.short_z.as_ref().filter(|_| short),
            mirror: self.mirror.then_some(self.order),
            strain: self
                .want_strain
                .then_some((&self.kx, &self.ky, &self.kz, self.alpha)),
        };
        for s in &mut self.scratch {
            s.strain.clear();
        }
        // Sized on first use: the short convolution needs only its own length.
        if self.half_b.len() < kh * k2 * zlen {
            self.half_b.resize(kh * k2 * zlen, Complex64::default());
        }
        run_chunks1(
            &mut self.half_b[..kh * k2 * zlen],
            xchunk * k2 * zlen,
            &mut self.scratch,
            parts,
            |ci, b, s| middle.run(ci * xchunk, b, s),
        );

        // Pass 3: per z plane, transpose back, inverse FFT along y, complex-to-real along x.
        let backward = Backward {
            mesh: self.mesh,
            kh,
            zlen,
            zbase,
            half_b: &self.half_b,
            c2r: &*self.c2r,
            ifft_y: &*self.fft_y[1],
        };
        // Pass 3 on the planes that are read afterwards.
        let (b0, b1) = if all_planes { (0, k3) } else { (z0, z1) };
        let nb = (b1 - b0).max(1);
        let bchunk = nb.div_ceil(parts.min(nb));
        run_chunks(
            &mut self.real[b0 * real_plane..b1 * real_plane],
            bchunk * real_plane,
            &mut self.half_a[b0 * half_plane..b1 * half_plane],
            bchunk * half_plane,
            &mut self.scratch,
            parts,
            |ci, r, a, s| backward.run(b0 + ci * bchunk, r, a, s),
        );
    }

    /// Recomputes the per-particle spline cache unless `positions` are bitwise unchanged.
    fn update_cache(&mut self, positions: &[DVec3]) {
        let same = self.cache_valid
            && self.cached_positions.len() == positions.len()
            && self
                .cached_positions
                .iter()
                .zip(positions)
                .all(|(a, b)| a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits));
        if same {
            return;
        }
        let n = positions.len();
        let p = self.order;
        self.cached_positions.clear();
        self.cached_positions.extend_from_slice(positions);
        let geometry = Geometry {
            lo: self.lo,
            lengths: self.lengths,
            mesh: self.mesh,
            order: p,
        };
        // Stable counting sort by first (y, z) cell in the order of `cell_key`.
        let (k2, k3) = (self.mesh[1], self.mesh[2]);
        let cells = k2.div_ceil(ROW_BLOCK) * ROW_BLOCK * k3;
        self.keys.clear();
        self.keys.extend(positions.iter().map(|&r| {
            let b = geometry.base_of(r);
            cell_key(b[1] as usize, b[2] as usize, k3) as u32
        }));
        self.z_start.clear();
        self.z_start.resize(cells + 1, 0);
        for &c in &self.keys {
            self.z_start[c as usize + 1] += 1;
        }
        for c in 0..cells {
            self.z_start[c + 1] += self.z_start[c];
        }
        self.z_order.resize(n, 0);
        // Use z_start[c] as a running cursor, then shift back.
        for (j, &c) in self.keys.iter().enumerate() {
            let c = c as usize;
            self.z_order[self.z_start[c] as usize] = j as u32;
            self.z_start[c] += 1;
        }
        for c in (1..=cells).rev() {
            self.z_start[c] = self.z_start[c - 1];
        }
        self.z_start[0] = 0;
        self.planes = self.support_planes();
        // Spline data per sorted slot.
        self.base.resize(n, [0; 3]);
        self.weights.resize(n * 3 * p, 0.0);
        self.dweights.resize(n * 3 * p, 0.0);
        self.ddweights.resize(n * 3 * p, 0.0);
        let parts = self.parts().min(n.max(1));
        let chunk = n.div_ceil(parts).max(1);
        let order = &self.z_order;
        #[cfg(feature = "rayon")]
        if parts > 1 {
            use rayon::prelude::*;
            order
                .par_chunks(chunk)
                .zip(self.base.par_chunks_mut(chunk))
                .zip(self.weights.par_chunks_mut(chunk * 3 * p))
                .zip(self.dweights.par_chunks_mut(chunk * 3 * p))
                .zip(self.ddweights.par_chunks_mut(chunk * 3 * p))
                .for_each(|((((o, b), w), d), dd)| geometry.fill(positions, o, b, w, d, dd));
        } else {
            geometry.fill(
                positions,
                order,
                &mut self.base,
                &mut self.weights,
                &mut self.dweights,
                &mut self.ddweights,
            );
        }
        #[cfg(not(feature = "rayon"))]
        {
            let _ = chunk;
            geometry.fill(
                positions,
                order,
                &mut self.base,
                &mut self.weights,
                &mut self.dweights,
                &mut self.ddweights,
            );
        }
        self.cache_valid = true;
    }

    /// Makes [`ShortZ`] ready for a run of `width` planes if that pays (transforms of at
    /// most 3/4 of $K_z$); `false` if the full period is to be used. The kernel is built
    /// with some room (one spline order more) and kept while the runs fit.
    fn prepare_short_z(&mut self, width: usize) -> bool {
        let k3 = self.mesh[2];
        if !self.allow_short_z {
            return false;
        }
        if self.short_z.as_ref().is_some_and(|s| s.width >= width) {
            return true;
        }
        let pays = |w: usize| 4 * smooth_size(2 * w - 1) <= 3 * k3;
        if width == 0 || !pays(width) {
            return false;
        }
        let mut w = width + self.order;
        while !pays(w) {
            w -= 1;
        }
        let len = smooth_size(2 * w - 1);
        let mut planner = FftPlanner::<f64>::new();
        let fft = [planner.plan_fft_forward(len), planner.plan_fft_inverse(len)];
        let [_, k2, _] = self.mesh;
        let kh = self.kh;
        let need = fft
            .iter()
            .map(|f| f.get_inplace_scratch_len())
            .max()
            .unwrap_or(0);
        if need > self.fft_scratch_len {
            self.fft_scratch_len = need;
            for sc in &mut self.scratch {
                sc.fft.resize(need, Complex64::default());
            }
        }
        // Kernel per (kx, y): the influence function transformed back along z (the
        // periodic kernel at every plane offset), kept at offsets |d| < w, transformed
        // with the short length.
        let mut kernel = vec![0.0; kh * k2 * len];
        let mut line = vec![Complex64::default(); k3];
        let mut short = vec![Complex64::default(); len];
        let mut scratch = vec![Complex64::default(); self.fft_scratch_len.max(need)];
        let inv_len = 1.0 / len as f64;
        for (l, kl) in kernel.chunks_mut(len).enumerate() {
            let g = &self.influence[l * k3..(l + 1) * k3];
            for (c, &v) in line.iter_mut().zip(g) {
                *c = Complex64::new(v, 0.0);
            }
            self.fft_z[1].process_with_scratch(&mut line, &mut scratch);
            short.fill(Complex64::default());
            for d in 0..w {
                short[d] = Complex64::new(line[d].re, 0.0);
                if d > 0 {
                    short[len - d] = Complex64::new(line[k3 - d].re, 0.0);
                }
            }
            fft[0].process_with_scratch(&mut short, &mut scratch);
            for (k, c) in kl.iter_mut().zip(&short) {
                *k = c.re * inv_len;
            }
        }
        self.short_z = Some(ShortZ {
            width: w,
            len,
            fft,
            kernel,
        });
        true
    }

    /// The planes `z0..z1` from the first to the last one that the support of a bucketed
    /// particle covers (every plane for a support that wraps around the mesh, or no
    /// particles).
    fn support_planes(&self) -> (usize, usize) {
        let [_, k2, k3] = self.mesh;
        let p = self.order;
        // Planes that start a support (first plane of some particle).
        let first: Vec<bool> = (0..k3)
            .map(|z| {
                (0..k2).any(|y| {
                    let c = cell_key(y, z, k3);
                    self.z_start[c] != self.z_start[c + 1]
                })
            })
            .collect();
        let covered: Vec<bool> = (0..k3)
            .map(|z| (0..p.min(k3)).any(|t| first[(z + k3 - t) % k3]))
            .collect();
        match (
            covered.iter().position(|&c| c),
            covered.iter().rposition(|&c| c),
        ) {
            (Some(a), Some(b)) => (a, b + 1),
            _ => (0, k3),
        }
    }

    /// Read-only view for the interpolation.
    fn gather_context(&self) -> Gather<'_> {
        Gather {
            geometry: Geometry {
                lo: self.lo,
                lengths: self.lengths,
                mesh: self.mesh,
                order: self.order,
            },
            real: &self.real,
        }
    }

    /// Interpolates $\Phi$ (and its gradient contracted with the moments) at the cached
    /// particles, in the sorted order (for locality in the mesh), then scatters.
    fn gather_particles(&mut self, h: &mut [DVec3], g: Option<&mut [DVec3]>) {
        let n = self.z_order.len();
        let targets = h.len();
        let want_g = g.is_some();
        self.sorted_h.resize(n, DVec3::ZERO);
        self.sorted_g
            .resize(if want_g { n } else { 0 }, DVec3::ZERO);
        let parts = self.parts().min(n.max(1));
        let chunk = n.div_ceil(parts).max(1);
        let ctx = Gather {
            geometry: Geometry {
                lo: self.lo,
                lengths: self.lengths,
                mesh: self.mesh,
                order: self.order,
            },
            real: &self.real,
        };
        let cache = Cached {
            base: &self.base,
            weights: &self.weights,
            dweights: &self.dweights,
            ddweights: &self.ddweights,
            moments: &self.sorted_m,
            index: &self.z_order,
            targets,
        };
        let (sh, sg) = (&mut self.sorted_h, &mut self.sorted_g);
        #[cfg(feature = "rayon")]
        let done = parts > 1;
        #[cfg(not(feature = "rayon"))]
        let done = false;
        #[cfg(feature = "rayon")]
        if done {
            use rayon::prelude::*;
            if want_g {
                sh.par_chunks_mut(chunk)
                    .zip(sg.par_chunks_mut(chunk))
                    .enumerate()
                    .for_each(|(ci, (h, g))| ctx.gather_cached(&cache, ci * chunk, h, Some(g)));
            } else {
                sh.par_chunks_mut(chunk)
                    .enumerate()
                    .for_each(|(ci, h)| ctx.gather_cached(&cache, ci * chunk, h, None));
            }
        }
        if !done {
            let _ = chunk;
            ctx.gather_cached(&cache, 0, sh, want_g.then_some(&mut sg[..]));
        }
        // Back from mesh units: one derivative with respect to u per factor K/L.
        let scale = ctx.geometry.scale();
        for (k, &j) in self.z_order.iter().enumerate() {
            if (j as usize) < targets {
                h[j as usize] = sh[k] * scale;
            }
        }
        if let Some(g) = g {
            for (k, &j) in self.z_order.iter().enumerate() {
                if (j as usize) < targets {
                    g[j as usize] = sg[k] * scale;
                }
            }
        }
    }
}

/// Cost weight per particle and $p^3$ spline node (spreading plus interpolation with the
/// gradient), relative to `COST_MESH`. Measured (ignored test `timing`, one core): about
/// 4 ns per node, and 2 to 3.5 ns per mesh point and $\log_2 M$ (the larger value for
/// meshes of $10^7$ points, which no longer fit in cache), so the two weights are taken
/// equal. Those were measured with the earlier six-transform scheme; with the scalar mesh
/// both parts became cheaper by similar factors, and at N = 1e5, eps = 1e-5 the choice it
/// makes (order 10) measured 20 % faster than order 8 (docs/performance.md).
const COST_PARTICLE: f64 = 1.0;

/// Cost weight per mesh point and $\log_2$ of the mesh size (two real FFTs, transposes).
const COST_MESH: f64 = 1.0;

/// Largest $\alpha h$ in calibration row `row` that meets `target` (log-linear
/// interpolation in the target between columns; `0.0` if not reachable).
fn allowed_alpha_h(row: usize, target: f64) -> f64 {
    if !(target > 0.0) {
        return 0.0;
    }
    let lt = target.log10();
    let cols = CAL_TARGETS.map(f64::log10);
    let vals = &CAL_ALPHA_H[row];
    if lt >= cols[0] {
        return vals[0];
    }
    for c in 1..cols.len() {
        if lt >= cols[c] {
            let (a, b) = (vals[c - 1], vals[c]);
            if !(a > 0.0 && b > 0.0) {
                return 0.0;
            }
            // Interpolate log(alpha h) linearly in log(target).
            let s = (lt - cols[c]) / (cols[c - 1] - cols[c]);
            return (b.ln() + s * (a.ln() - b.ln())).exp();
        }
    }
    0.0
}

/// Runs `f(chunk_index, a_chunk, b_chunk, scratch)` over matching chunks of two buffers,
/// in parallel when `parts > 1` (feature `rayon`).
fn run_chunks<F>(
    a: &mut [f64],
    ca: usize,
    b: &mut [Complex64],
    cb: usize,
    scratch: &mut [Scratch],
    parts: usize,
    f: F,
) where
    F: Fn(usize, &mut [f64], &mut [Complex64], &mut Scratch) + Sync,
{
    #[cfg(feature = "rayon")]
    if parts > 1 {
        use rayon::prelude::*;
        a.par_chunks_mut(ca)
            .zip(b.par_chunks_mut(cb))
            .zip(scratch.par_iter_mut())
            .enumerate()
            .for_each(|(ci, ((a, b), s))| f(ci, a, b, s));
        return;
    }
    let _ = parts;
    for (ci, (a, b)) in a.chunks_mut(ca).zip(b.chunks_mut(cb)).enumerate() {
        f(ci, a, b, &mut scratch[0]);
    }
}

/// Runs `f(chunk_index, chunk, scratch)` over chunks of one buffer, in parallel when
/// `parts > 1` (feature `rayon`).
fn run_chunks1<F>(b: &mut [Complex64], cb: usize, scratch: &mut [Scratch], parts: usize, f: F)
where
    F: Fn(usize, &mut [Complex64], &mut Scratch) + Sync,
{
    #[cfg(feature = "rayon")]
    if parts > 1 {
        use rayon::prelude::*;
        b.par_chunks_mut(cb)
            .zip(scratch.par_iter_mut())
            .enumerate()
            .for_each(|(ci, (b, s))| f(ci, b, s));
        return;
    }
    let _ = parts;
    for (ci, b) in b.chunks_mut(cb).enumerate() {
        f(ci, b, &mut scratch[0]);
    }
}

/// Box and mesh geometry for the spline weights.
#[derive(Clone, Copy)]
struct Geometry {
    /// Box corner.
    lo: DVec3,
    /// Box edges.
    lengths: DVec3,
    /// Mesh points per axis.
    mesh: [usize; 3],
    /// B-spline order.
    order: usize,
}

impl Geometry {
    /// Mesh points per unit length per axis, $K_a / L_a$ \[1/m\]: the factor of each
    /// derivative with respect to $u$.
    #[inline]
    fn scale(&self) -> DVec3 {
        DVec3::new(
            self.mesh[0] as f64 / self.lengths.x,
            self.mesh[1] as f64 / self.lengths.y,
            self.mesh[2] as f64 / self.lengths.z,
        )
    }

    /// First mesh index of the support and fractional offset along `axis` for scaled
    /// coordinate `s` (box units).
    #[inline]
    fn axis(&self, s: f64, axis: usize) -> (u32, f64) {
        let p = self.order;
        let k = self.mesh[axis];
        let frac = s - s.floor();
        let u = frac * k as f64;
        let fu = u.floor();
        let w = u - fu;
        // `fu` is in 0..=k (k only by rounding); a non-finite input gives 0.
        let i = (fu.max(0.0) as usize) % k;
        (((i + k * p - (p - 1)) % k) as u32, w)
    }

    /// First mesh index of the support per axis of a point `r`.
    #[inline]
    fn base_of(&self, r: DVec3) -> [u32; 3] {
        let s = (r - self.lo) / self.lengths;
        [0, 1, 2].map(|a| self.axis(s[a], a).0)
    }

    /// First mesh index and weights (and derivatives with respect to $u$) per axis for a
    /// point `r`, wrapped into the box.
    #[inline]
    fn splines(
        &self,
        r: DVec3,
        base: &mut [u32; 3],
        wt: &mut [f64],
        dwt: &mut [f64],
        ddwt: &mut [f64],
    ) {
        let p = self.order;
        let s = (r - self.lo) / self.lengths;
        for axis in 0..3 {
            let (b, w) = self.axis(s[axis], axis);
            base[axis] = b;
            bspline(
                w,
                p,
                &mut wt[axis * p..(axis + 1) * p],
                &mut dwt[axis * p..(axis + 1) * p],
                &mut ddwt[axis * p..(axis + 1) * p],
            );
        }
    }

    /// Fills the cache entries of the sorted slots whose particles are `order`.
    fn fill(
        &self,
        positions: &[DVec3],
        order: &[u32],
        base: &mut [[u32; 3]],
        wts: &mut [f64],
        dwts: &mut [f64],
        ddwts: &mut [f64],
    ) {
        let q = 3 * self.order;
        for (k, &j) in order.iter().enumerate() {
            self.splines(
                positions[j as usize],
                &mut base[k],
                &mut wts[k * q..(k + 1) * q],
                &mut dwts[k * q..(k + 1) * q],
                &mut ddwts[k * q..(k + 1) * q],
            );
        }
    }
}

/// Whether the AVX2 copies of the spreading and interpolation kernels run: where the CPU
/// has AVX2 (tests can keep their own thread on the baseline copies, `BASELINE_ONLY`).
#[cfg(target_arch = "x86_64")]
#[inline]
fn use_avx2() -> bool {
    #[cfg(test)]
    if BASELINE_ONLY.with(std::cell::Cell::get) {
        return false;
    }
    super::real::detect_avx2()
}

#[cfg(test)]
thread_local! {
    /// Keeps the calling thread on the baseline copies of the mesh kernels (tests only).
    static BASELINE_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Forward pass: spreading of the source density, real-to-complex FFT along $x$, FFT along
/// $y$ per $z$ plane.
struct Forward<'a> {
    /// Mesh size.
    pme_mesh: [usize; 3],
    /// Half length along $x$.
    kh: usize,
    /// B-spline order.
    order: usize,
    /// Cached first indices.
    base: &'a [[u32; 3]],
    /// Cached weights.
    weights: &'a [f64],
    /// Cached derivatives of the weights.
    dweights: &'a [f64],
    /// Moments of the sources per sorted slot, in mesh units ($m_a K_a / L_a$).
    moments: &'a [DVec3],
    /// Bucket starts.
    z_start: &'a [u32],
    /// Plan along $x$.
    r2c: &'a dyn RealToComplex<f64>,
    /// Plan along $y$.
    fft_y: &'a dyn Fft<f64>,
}

impl Forward<'_> {
    /// Processes the planes from `z0` held in `real` and `half`.
    fn run(&self, z0: usize, real: &mut [f64], half: &mut [Complex64], s: &mut Scratch) {
        let [k1, k2, _] = self.pme_mesh;
        let kh = self.kh;
        let comp = k1 * k2;
        let hcomp = kh * k2;
        let nz = real.len() / comp;
        for b0 in (0..nz).step_by(SPREAD_BLOCK) {
            let b1 = (b0 + SPREAD_BLOCK).min(nz);
            real[b0 * comp..b1 * comp].fill(0.0);
            self.spread_block(z0, b0..b1, real);
            for dz in b0..b1 {
                let rp = &mut real[dz * comp..(dz + 1) * comp];
                let hp = &mut half[dz * hcomp..(dz + 1) * hcomp];
                for (rrow, hrow) in rp.chunks_mut(k1).zip(hp.chunks_mut(kh)) {
                    let res = self.r2c.process_with_scratch(rrow, hrow, &mut s.fft);
                    assert!(res.is_ok(), "Pme: r2c lengths");
                }
                // (y, kx) -> (kx, y), FFT along y.
                for y in 0..k2 {
                    for x in 0..kh {
                        s.plane[x * k2 + y] = hp[y * kh + x];
                    }
                }
                self.fft_y.process_with_scratch(&mut s.plane, &mut s.fft);
                hp.copy_from_slice(&s.plane);
            }
        }
    }

    /// Spreads the sources onto the planes `block` (of those from `z0` held in `real`), in
    /// the best copy for this CPU: compiled with AVX2 where the CPU has it (the same IEEE
    /// operations in the same order, no fused multiply-adds, so the same bits as the
    /// baseline copy).
    fn spread_block(&self, z0: usize, block: std::ops::Range<usize>, real: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: `use_avx2` is true only where the CPU reported AVX2.
            unsafe { self.spread_block_avx2(z0, block, real) };
            return;
        }
        self.spread_block_inline(z0, block, real);
    }

    /// [`spread_block_inline`](Self::spread_block_inline) compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn spread_block_avx2(&self, z0: usize, block: std::ops::Range<usize>, real: &mut [f64]) {
        self.spread_block_inline(z0, block, real);
    }

    /// Spread rho = sum_j m_j . grad W_j: on every plane z the particles whose support
    /// covers it, in a fixed order: by first row, then by first plane, then by index, so
    /// that the rows being written stay in cache however large the plane. A block of
    /// planes is spread row by row, so that a row's particles (contiguous in the sorted
    /// order) are read once for all planes of the block while in cache.
    #[inline(always)]
    fn spread_block_inline(&self, z0: usize, block: std::ops::Range<usize>, real: &mut [f64]) {
        let [k1, k2, k3] = self.pme_mesh;
        let p = self.order;
        let comp = k1 * k2;
        for c in 0..k2 {
            for dz in block.clone() {
                let z = z0 + dz;
                let rp = &mut real[dz * comp..(dz + 1) * comp];
                for t in 0..p {
                    let bucket = (z + k3 * p - t) % k3;
                    let key = cell_key(c, bucket, k3);
                    let range = self.z_start[key] as usize..self.z_start[key + 1] as usize;
                    self.spread_bucket(range, t, rp);
                }
            }
        }
    }

    /// Adds the source density of the sorted slots `range` on the plane `t` of their support
    /// to the plane `rp`.
    #[inline(always)]
    fn spread_bucket(&self, range: std::ops::Range<usize>, t: usize, rp: &mut [f64]) {
        macro_rules! by_order {
            ($($p:literal)*) => {
                match self.order {
                    $($p => {
                        for j in range {
                            self.spread_one::<$p>(j, t, rp);
                        }
                    })*
                    p => unreachable!("order {p}"),
                }
            };
        }
        by_order!(2 3 4 5 6 7 8 9 10 11 12)
    }

    /// Adds the source density of sorted slot `j` on the plane `t` of its support to the
    /// plane `rp` (order `P`: fixed trip counts along the contiguous $x$ axis).
    #[inline(always)]
    fn spread_one<const P: usize>(&self, j: usize, t: usize, rp: &mut [f64]) {
        let [k1, k2, _] = self.pme_mesh;
        let w = &self.weights[j * 3 * P..(j + 1) * 3 * P];
        let d = &self.dweights[j * 3 * P..(j + 1) * 3 * P];
        let b = self.base[j];
        let m = self.moments[j];
        let (wz, dzt) = (w[2 * P + t], d[2 * P + t]);
        let (bx, by) = (b[0] as usize, b[1] as usize);
        let wx: &[f64; P] = w[..P].try_into().expect("order P");
        let dx: &[f64; P] = d[..P].try_into().expect("order P");
        for ty in 0..P {
            let mut y = by + ty;
            if y >= k2 {
                y -= k2;
            }
            let (wy, dy) = (w[P + ty], d[P + ty]);
            // rho(x) = a dW_x(x) + c W_x(x) on this row.
            let a = m.x * wy * wz;
            let c = m.y * dy * wz + m.z * wy * dzt;
            let row = &mut rp[y * k1..(y + 1) * k1];
            if bx + P <= k1 {
                let seg: &mut [f64; P] = (&mut row[bx..bx + P]).try_into().expect("order P");
                for tx in 0..P {
                    seg[tx] += a * dx[tx] + c * wx[tx];
                }
            } else {
                for tx in 0..P {
                    let mut x = bx + tx;
                    if x >= k1 {
                        x -= k1;
                    }
                    row[x] += a * dx[tx] + c * wx[tx];
                }
            }
        }
    }
}

/// Rows per block of the particle order (see [`cell_key`]).
const ROW_BLOCK: usize = 8;

/// Sort key of the cell of first row `y` and first plane `z` ($K_z$ = `k3` planes): blocks
/// of [`ROW_BLOCK`] rows, in a block by plane, then by row. The interpolation visits the
/// particles in this order, so that it sweeps the planes once per block of rows with the
/// rows of the block's supports (a few hundred kB) in cache; each row is loaded about
/// (`ROW_BLOCK` + order - 1) / `ROW_BLOCK` times per evaluation.
#[inline]
fn cell_key(y: usize, z: usize, k3: usize) -> usize {
    (y / ROW_BLOCK * k3 + z) * ROW_BLOCK + y % ROW_BLOCK
}

/// Planes spread together in the forward pass (see `Forward::run`).
const SPREAD_BLOCK: usize = 8;

/// Middle pass: per $k_x$, transpose, FFT along $z$, influence function, inverse FFT.
struct Middle<'a> {
    /// Mesh size.
    mesh: [usize; 3],
    /// The planes `z0..z1` that hold sources (zero spectrum elsewhere).
    planes: (usize, usize),
    /// Half length along $x$.
    kh: usize,
    /// Spectrum after pass 1, layout `[z][kx][y]`.
    half_a: &'a [Complex64],
    /// Scalar influence function, layout `[kx][y][z]`.
    influence: &'a [f64],
    /// Forward and inverse plans along $z$.
    fft_z: [&'a dyn Fft<f64>; 2],
    /// The convolution over the run of planes only.
    short: Option<&'a ShortZ>,
    /// Add the mirrored, negated planes: line index $g$ takes $A(g) - A(K_z - p - g)$ (see
    /// [`Pme::set_mirror`]); $p$ = the B-spline order.
    mirror: Option<usize>,
    /// Accumulate the strain terms per line (wave-vector components per index, $\alpha$).
    strain: Option<StrainInput<'a>>,
}

/// What [`Middle::line_strain`] reads: the wave-vector components per mesh index along
/// $x$, $y$, $z$ \[1/m\] and the splitting parameter $\alpha$ \[1/m\].
type StrainInput<'a> = (&'a [f64], &'a [f64], &'a [f64], f64);

impl Middle<'_> {
    /// The strain terms of the $k_x$ line `ix` whose spectrum $\hat\rho$ is `bc`: with
    /// $E(\mathbf k) = -I(\mathbf k)|\hat\rho(\mathbf k)|^2$ ($I$ the influence function, the
    /// line counted twice unless it is its own partner), $\sum E$ and
    /// $\sum E\\,2\mathbf k\otimes\mathbf k\\,(1/k^2 + 1/4\alpha^2)$.
    fn line_strain(
        &self,
        ix: usize,
        bc: &[Complex64],
        (kx, ky, kz, alpha): StrainInput<'_>,
    ) -> (usize, f64, [f64; 6]) {
        let [k1, k2, k3] = self.mesh;
        let comp = k2 * k3;
        let wx = if ix == 0 || (k1 % 2 == 0 && ix == k1 / 2) {
            1.0
        } else {
            2.0
        };
        let c = 1.0 / (4.0 * alpha * alpha);
        let x = kx[ix];
        let mut e = 0.0;
        let mut t = [0.0; 6];
        let infl = &self.influence[ix * comp..(ix + 1) * comp];
        for y in 0..k2 {
            let yk = ky[y];
            for z in 0..k3 {
                let g = infl[y * k3 + z];
                if g == 0.0 {
                    continue;
                }
                let zk = kz[z];
                let q = -g * wx * bc[y * k3 + z].norm_sqr();
                let s = 2.0 * q * (1.0 / (x * x + yk * yk + zk * zk) + c);
                e += q;
                t[0] += s * x * x;
                t[1] += s * yk * yk;
                t[2] += s * zk * zk;
                t[3] += s * x * yk;
                t[4] += s * x * zk;
                t[5] += s * yk * zk;
            }
        }
        (ix, e, t)
    }

    /// Processes the $k_x$ indices from `x0` held in `half_b`.
    fn run(&self, x0: usize, half_b: &mut [Complex64], s: &mut Scratch) {
        if let Some(sz) = self.short {
            self.run_short(sz, x0, half_b, s);
            return;
        }
        let [_, k2, k3] = self.mesh;
        let kh = self.kh;
        let comp = k2 * k3;
        for (dx, bc) in half_b.chunks_mut(comp).enumerate() {
            let ix = x0 + dx;
            let (z0, z1) = self.planes;
            if let Some(p) = self.mirror {
                // Real planes, then the mirrored ones subtracted: a plane g gets A(g) (if it
                // holds sources) first and -A(g') after, in this fixed order.
                bc.fill(Complex64::default());
                for z in z0..z1 {
                    let src = &self.half_a[(z * kh + ix) * k2..][..k2];
                    for (y, &v) in src.iter().enumerate() {
                        bc[y * k3 + z] = v;
                    }
                }
                for z in z0..z1 {
                    let zm = (2 * k3 - p - z) % k3;
                    let src = &self.half_a[(z * kh + ix) * k2..][..k2];
                    for (y, &v) in src.iter().enumerate() {
                        bc[y * k3 + zm] -= v;
                    }
                }
            } else {
                for z in (0..z0).chain(z1..k3) {
                    for y in 0..k2 {
                        bc[y * k3 + z] = Complex64::default();
                    }
                }
                for z in z0..z1 {
                    let src = &self.half_a[(z * kh + ix) * k2..][..k2];
                    for (y, &v) in src.iter().enumerate() {
                        bc[y * k3 + z] = v;
                    }
                }
            }
            self.fft_z[0].process_with_scratch(bc, &mut s.fft);
            if let Some((kx, ky, kz, alpha)) = self.strain {
                s.strain.push(self.line_strain(ix, bc, (kx, ky, kz, alpha)));
            }
            for (b, &g) in bc
                .iter_mut()
                .zip(&self.influence[ix * comp..(ix + 1) * comp])
            {
                *b *= g;
            }
            self.fft_z[1].process_with_scratch(bc, &mut s.fft);
        }
    }

    /// [`run`](Self::run) by the convolution over the run of planes `z0..z1` only: line
    /// index `j` is plane `z0 + j`, zero-padded to the length of `sz`.
    fn run_short(&self, sz: &ShortZ, x0: usize, half_b: &mut [Complex64], s: &mut Scratch) {
        let [_, k2, _] = self.mesh;
        let kh = self.kh;
        let (z0, z1) = self.planes;
        let zl = sz.len;
        let comp = k2 * zl;
        for (dx, bc) in half_b.chunks_mut(comp).enumerate() {
            let ix = x0 + dx;
            for j in z1 - z0..zl {
                for y in 0..k2 {
                    bc[y * zl + j] = Complex64::default();
                }
            }
            for z in z0..z1 {
                let src = &self.half_a[(z * kh + ix) * k2..][..k2];
                for (y, &v) in src.iter().enumerate() {
                    bc[y * zl + z - z0] = v;
                }
            }
            sz.fft[0].process_with_scratch(bc, &mut s.fft);
            for (b, &g) in bc.iter_mut().zip(&sz.kernel[ix * comp..(ix + 1) * comp]) {
                *b *= g;
            }
            sz.fft[1].process_with_scratch(bc, &mut s.fft);
        }
    }
}

/// Backward pass: transpose back, inverse FFT along $y$, complex-to-real along $x$.
struct Backward<'a> {
    /// Mesh size.
    mesh: [usize; 3],
    /// Half length along $x$.
    kh: usize,
    /// Length of the $z$ lines of `half_b` ($K_z$, or that of [`ShortZ`]).
    zlen: usize,
    /// The plane of index 0 of those lines.
    zbase: usize,
    /// Spectrum after pass 2, layout `[kx][y][z]`.
    half_b: &'a [Complex64],
    /// Plan along $x$.
    c2r: &'a dyn ComplexToReal<f64>,
    /// Inverse plan along $y$.
    ifft_y: &'a dyn Fft<f64>,
}

impl Backward<'_> {
    /// Processes the planes from `z0`, writing the potential $P$ into `real`.
    fn run(&self, z0: usize, real: &mut [f64], half: &mut [Complex64], s: &mut Scratch) {
        let [k1, k2, k3] = self.mesh;
        let kh = self.kh;
        let comp = k1 * k2;
        let hcomp = kh * k2;
        let zl = self.zlen;
        let bcomp = k2 * zl;
        // Transpose back for all planes of the chunk at once: contiguous runs in z.
        let nz = real.len() / comp;
        debug_assert!(z0 + nz <= k3);
        let zs = z0 - self.zbase;
        debug_assert!(zs + nz <= zl);
        for ix in 0..kh {
            let src = &self.half_b[ix * bcomp..][..bcomp];
            for y in 0..k2 {
                let run = &src[y * zl + zs..y * zl + zs + nz];
                for (dz, &v) in run.iter().enumerate() {
                    half[dz * hcomp + ix * k2 + y] = v;
                }
            }
        }
        for (rp, hp) in real.chunks_mut(comp).zip(half.chunks_mut(hcomp)) {
            self.ifft_y.process_with_scratch(hp, &mut s.fft);
            for y in 0..k2 {
                for x in 0..kh {
                    s.plane[y * kh + x] = hp[x * k2 + y];
                }
                // Exactly real by symmetry (up to rounding): the DC (and Nyquist) bins.
                s.plane[y * kh].im = 0.0;
                if k1.is_multiple_of(2) {
                    s.plane[y * kh + kh - 1].im = 0.0;
                }
            }
            for (hrow, rrow) in s.plane.chunks_mut(kh).zip(rp.chunks_mut(k1)) {
                let res = self.c2r.process_with_scratch(hrow, rrow, &mut s.fft);
                assert!(res.is_ok(), "Pme: c2r lengths");
            }
        }
    }
}

/// Cached per-particle spline data.
struct Cached<'a> {
    /// First indices.
    base: &'a [[u32; 3]],
    /// Weights.
    weights: &'a [f64],
    /// Derivatives of the weights.
    dweights: &'a [f64],
    /// Second derivatives of the weights.
    ddweights: &'a [f64],
    /// Moments per sorted slot, in mesh units.
    moments: &'a [DVec3],
    /// Particle index per sorted slot.
    index: &'a [u32],
    /// Particles below this index are interpolated (the others, e.g. the mirror images of
    /// ideal poles, only spread).
    targets: usize,
}

/// Interpolation of the mesh potential.
struct Gather<'a> {
    /// Geometry.
    geometry: Geometry,
    /// Mesh potential $P$, layout `[z][y][x]`.
    real: &'a [f64],
}

impl Gather<'_> {
    /// Field $\sum_g \nabla W(g) P(g)$ and, with the moment `m` (in mesh units), the
    /// moment-contracted Hessian $\sum_g (\nabla\nabla W(g)\cdot\mathbf m) P(g)$ at one point from
    /// its spline data, both in mesh units (derivatives with respect to $u$).
    #[inline(always)]
    fn interpolate(
        &self,
        b: [u32; 3],
        w: &[f64],
        dw: &[f64],
        ddw: &[f64],
        m: Option<DVec3>,
    ) -> (DVec3, DVec3) {
        macro_rules! by_order {
            ($($p:literal)*) => {
                match self.geometry.order {
                    $($p => self.interpolate_fixed::<$p>(b, w, dw, ddw, m),)*
                    p => unreachable!("order {p}"),
                }
            };
        }
        by_order!(2 3 4 5 6 7 8 9 10 11 12)
    }

    /// [`interpolate`](Self::interpolate) for order `P`. The sums over the support run as
    /// vector operations along the contiguous $x$ axis: per plane the rows are combined with
    /// the $y$ weights, per point the planes with the $z$ weights, and only the last step
    /// contracts along $x$ (no long dependency chains, fixed trip counts).
    #[inline(always)]
    fn interpolate_fixed<const P: usize>(
        &self,
        b: [u32; 3],
        w: &[f64],
        dw: &[f64],
        ddw: &[f64],
        m: Option<DVec3>,
    ) -> (DVec3, DVec3) {
        let [k1, k2, k3] = self.geometry.mesh;
        let comp = k1 * k2;
        let arr = |s: &[f64]| -> [f64; P] { s[..P].try_into().expect("order P") };
        let (wx, wy, wz) = (arr(&w[..P]), arr(&w[P..]), arr(&w[2 * P..]));
        let (dx, dy, dz) = (arr(&dw[..P]), arr(&dw[P..]), arr(&dw[2 * P..]));
        let bx = b[0] as usize;
        let wrap = bx + P > k1;
        let mut ys = [0usize; P];
        for t in 0..P {
            ys[t] = (b[1] as usize + t) % k2;
        }
        let grad = m.is_some();
        // Plane sums combined over z: W* with wz, Z* with dz, ZZ* with ddz; *A rows
        // weighted by wy, *D by dy, *DD by ddy.
        let [mut wa, mut za, mut wd] = [[0.0f64; P]; 3];
        let [mut zza, mut zd, mut wdd] = [[0.0f64; P]; 3];
        let (ddx, ddy, ddz) = if grad {
            (arr(&ddw[..P]), arr(&ddw[P..]), arr(&ddw[2 * P..]))
        } else {
            ([0.0; P], [0.0; P], [0.0; P])
        };
        let mut line = [0.0f64; P];
        for tz in 0..P {
            let z = (b[2] as usize + tz) % k3;
            let plane = &self.real[z * comp..(z + 1) * comp];
            let [mut a, mut d, mut dd] = [[0.0f64; P]; 3];
            for ty in 0..P {
                let row = &plane[ys[ty] * k1..(ys[ty] + 1) * k1];
                if wrap {
                    for tx in 0..P {
                        line[tx] = row[(bx + tx) % k1];
                    }
                } else {
                    line.copy_from_slice(&row[bx..bx + P]);
                }
                let (cy, cd) = (wy[ty], dy[ty]);
                for tx in 0..P {
                    a[tx] += cy * line[tx];
                    d[tx] += cd * line[tx];
                }
                if grad {
                    let cdd = ddy[ty];
                    for tx in 0..P {
                        dd[tx] += cdd * line[tx];
                    }
                }
            }
            let (cw, cz) = (wz[tz], dz[tz]);
            for tx in 0..P {
                wa[tx] += cw * a[tx];
                za[tx] += cz * a[tx];
                wd[tx] += cw * d[tx];
            }
            if grad {
                let czz = ddz[tz];
                for tx in 0..P {
                    zza[tx] += czz * a[tx];
                    zd[tx] += cz * d[tx];
                    wdd[tx] += cw * dd[tx];
                }
            }
        }
        let dot = |u: &[f64; P], v: &[f64; P]| -> f64 {
            let mut s = 0.0;
            for t in 0..P {
                s += u[t] * v[t];
            }
            s
        };
        let h = DVec3::new(dot(&dx, &wa), dot(&wx, &wd), dot(&wx, &za));
        let g = match m {
            Some(m) => {
                // The Hessian of the interpolated potential (symmetric) times m.
                let (hxx, hxy, hxz) = (dot(&ddx, &wa), dot(&dx, &wd), dot(&dx, &za));
                let (hyy, hyz, hzz) = (dot(&wx, &wdd), dot(&wx, &zd), dot(&wx, &zza));
                DVec3::new(
                    hxx * m.x + hxy * m.y + hxz * m.z,
                    hxy * m.x + hyy * m.y + hyz * m.z,
                    hxz * m.x + hyz * m.y + hzz * m.z,
                )
            }
            None => DVec3::ZERO,
        };
        (h, g)
    }

    /// Field at the cached particles of sorted slots `start..start + h.len()` (mesh units),
    /// in the best copy for this CPU (AVX2 where the CPU has it: the same operations, so the
    /// same bits as the baseline copy).
    fn gather_cached(
        &self,
        cache: &Cached<'_>,
        start: usize,
        h: &mut [DVec3],
        g: Option<&mut [DVec3]>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: `use_avx2` is true only where the CPU reported AVX2.
            unsafe { self.gather_cached_avx2(cache, start, h, g) };
            return;
        }
        self.gather_cached_inline(cache, start, h, g);
    }

    /// [`gather_cached_inline`](Self::gather_cached_inline) compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn gather_cached_avx2(
        &self,
        cache: &Cached<'_>,
        start: usize,
        h: &mut [DVec3],
        g: Option<&mut [DVec3]>,
    ) {
        self.gather_cached_inline(cache, start, h, g);
    }

    /// The body of [`gather_cached`](Self::gather_cached) (no closures: a closure is not
    /// reliably compiled with the target features of the function it is written in).
    #[inline(always)]
    fn gather_cached_inline(
        &self,
        cache: &Cached<'_>,
        start: usize,
        h: &mut [DVec3],
        g: Option<&mut [DVec3]>,
    ) {
        let q = 3 * self.geometry.order;
        match g {
            Some(g) => {
                for (k, (hi, gi)) in h.iter_mut().zip(g.iter_mut()).enumerate() {
                    let j = start + k;
                    if (cache.index[j] as usize) < cache.targets {
                        (*hi, *gi) = self.interpolate(
                            cache.base[j],
                            &cache.weights[j * q..(j + 1) * q],
                            &cache.dweights[j * q..(j + 1) * q],
                            &cache.ddweights[j * q..(j + 1) * q],
                            Some(cache.moments[j]),
                        );
                    }
                }
            }
            None => {
                for (k, hi) in h.iter_mut().enumerate() {
                    let j = start + k;
                    if (cache.index[j] as usize) < cache.targets {
                        *hi = self
                            .interpolate(
                                cache.base[j],
                                &cache.weights[j * q..(j + 1) * q],
                                &cache.dweights[j * q..(j + 1) * q],
                                &cache.ddweights[j * q..(j + 1) * q],
                                None,
                            )
                            .0;
                    }
                }
            }
        }
    }

    /// Field at arbitrary points (weights computed on the fly), in A/m.
    fn gather_points(&self, points: &[DVec3], out: &mut [DVec3]) {
        let mut w = [0.0; 3 * MAX_ORDER];
        let mut dw = [0.0; 3 * MAX_ORDER];
        let mut ddw = [0.0; 3 * MAX_ORDER];
        let mut b = [0u32; 3];
        let q = 3 * self.geometry.order;
        let scale = self.geometry.scale();
        for (o, &r) in out.iter_mut().zip(points) {
            self.geometry
                .splines(r, &mut b, &mut w[..q], &mut dw[..q], &mut ddw[..q]);
            *o = self.interpolate(b, &w[..q], &dw[..q], &ddw[..q], None).0 * scale;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use std::sync::OnceLock;

    const UM: f64 = 1e-6;

    /// A test configuration with its exact reciprocal sums.
    struct Case {
        lo: DVec3,
        lengths: DVec3,
        alpha: f64,
        positions: Vec<DVec3>,
        moments: Vec<DVec3>,
        h: Vec<DVec3>,
        g: Vec<DVec3>,
    }

    /// Independent direct k-space sum (plain loops over all $n$ with
    /// $e^{-k^2/(4\alpha^2)} \ge 10^{-17}$).
    fn direct(
        lengths: DVec3,
        alpha: f64,
        pos: &[DVec3],
        mom: &[DVec3],
    ) -> (Vec<DVec3>, Vec<DVec3>) {
        let two_pi = 2.0 * std::f64::consts::PI;
        let kmax2 = 4.0 * alpha * alpha * 17.0 * std::f64::consts::LN_10;
        let kmax = kmax2.sqrt();
        let nmax = [lengths.x, lengths.y, lengths.z].map(|l| (kmax * l / two_pi).ceil() as i64);
        let v = lengths.x * lengths.y * lengths.z;
        let n = pos.len();
        // Phase tables e^{-i k_a r_a} per axis, particle, n.
        let table = |axis: usize| -> Vec<Vec<Complex64>> {
            let l = lengths[axis];
            (0..n)
                .map(|j| {
                    (-nmax[axis]..=nmax[axis])
                        .map(|m| {
                            let arg = -two_pi * m as f64 / l * pos[j][axis];
                            Complex64::new(arg.cos(), arg.sin())
                        })
                        .collect()
                })
                .collect()
        };
        let (ex, ey, ez) = (table(0), table(1), table(2));
        let mut h = vec![DVec3::ZERO; n];
        let mut g = vec![DVec3::ZERO; n];
        let mut ph = vec![Complex64::default(); n];
        for n1 in -nmax[0]..=nmax[0] {
            for n2 in -nmax[1]..=nmax[1] {
                for n3 in -nmax[2]..=nmax[2] {
                    if n1 == 0 && n2 == 0 && n3 == 0 {
                        continue;
                    }
                    let k = DVec3::new(
                        two_pi * n1 as f64 / lengths.x,
                        two_pi * n2 as f64 / lengths.y,
                        two_pi * n3 as f64 / lengths.z,
                    );
                    let k2 = k.length_squared();
                    if k2 > kmax2 {
                        continue;
                    }
                    let f = (-k2 / (4.0 * alpha * alpha)).exp() / k2 / v;
                    let (i1, i2, i3) = (
                        (n1 + nmax[0]) as usize,
                        (n2 + nmax[1]) as usize,
                        (n3 + nmax[2]) as usize,
                    );
                    // k . S(k)
                    let mut ks = Complex64::default();
                    for j in 0..n {
                        ph[j] = ex[j][i1] * ey[j][i2] * ez[j][i3];
                        ks += ph[j] * k.dot(mom[j]);
                    }
                    for i in 0..n {
                        let z = ks * ph[i].conj();
                        h[i] -= k * (f * z.re);
                        g[i] += k * (f * mom[i].dot(k) * z.im);
                    }
                }
            }
        }
        (h, g)
    }

    /// Relative RMS difference.
    fn rel(a: &[DVec3], b: &[DVec3]) -> f64 {
        let num: f64 = a
            .iter()
            .zip(b)
            .map(|(x, y)| (*x - *y).length_squared())
            .sum();
        let den: f64 = b.iter().map(|y| y.length_squared()).sum();
        (num / den).sqrt()
    }

    /// Minimum-image distance.
    fn min_image(d: DVec3, l: DVec3) -> DVec3 {
        d - l * (d / l).round()
    }

    /// Non-cubic box $10 \times 8 \times 14$ μm with a corner off the origin.
    fn geometry() -> (DVec3, DVec3, f64) {
        let lo = DVec3::new(-3.0, 1.5, 2.0) * UM;
        let lengths = DVec3::new(10.0, 8.0, 14.0) * UM;
        // alpha = 3.5 / r_c with r_c = 3 um.
        (lo, lengths, 3.5 / (3.0 * UM))
    }

    /// 400 non-overlapping spheres of radius 0.5 μm (volume fraction 0.187) at random,
    /// moments along z plus a random part, some particles displaced by whole periods.
    fn random_case() -> &'static Case {
        static CASE: OnceLock<Case> = OnceLock::new();
        CASE.get_or_init(|| {
            let (lo, lengths, alpha) = geometry();
            let mut rng = Rng::new(7);
            let mut pos: Vec<DVec3> = Vec::new();
            while pos.len() < 400 {
                let r = lo + DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * lengths;
                if pos
                    .iter()
                    .all(|q| min_image(r - *q, lengths).length() >= 1.0 * UM)
                {
                    pos.push(r);
                }
            }
            for (j, r) in pos.iter_mut().enumerate() {
                if j % 7 == 0 {
                    *r += DVec3::new(1.0, -2.0, 3.0) * lengths;
                }
            }
            let mom: Vec<DVec3> = (0..pos.len())
                .map(|_| (DVec3::Z + rng.unit_vector() * 0.7) * 1e-13)
                .collect();
            let (h, g) = direct(lengths, alpha, &pos, &mom);
            Case {
                lo,
                lengths,
                alpha,
                positions: pos,
                moments: mom,
                h,
                g,
            }
        })
    }

    /// 12 chains of touching spheres (radius 0.5 μm) along z through the box (14 each),
    /// moments along z with a 10 % random part.
    fn chain_case() -> &'static Case {
        static CASE: OnceLock<Case> = OnceLock::new();
        CASE.get_or_init(|| {
            let (lo, lengths, alpha) = geometry();
            let mut rng = Rng::new(11);
            let mut xy: Vec<DVec3> = Vec::new();
            while xy.len() < 12 {
                let r = DVec3::new(rng.uniform() * lengths.x, rng.uniform() * lengths.y, 0.0);
                if xy
                    .iter()
                    .all(|q| min_image(r - *q, lengths).length() >= 1.5 * UM)
                {
                    xy.push(r);
                }
            }
            let mut pos = Vec::new();
            for c in &xy {
                let z0 = rng.uniform();
                for s in 0..14 {
                    pos.push(lo + *c + DVec3::new(0.0, 0.0, (z0 + s as f64) * UM));
                }
            }
            let mom: Vec<DVec3> = (0..pos.len())
                .map(|_| (DVec3::Z + rng.unit_vector() * 0.1) * 1e-13)
                .collect();
            let (h, g) = direct(lengths, alpha, &pos, &mom);
            Case {
                lo,
                lengths,
                alpha,
                positions: pos,
                moments: mom,
                h,
                g,
            }
        })
    }

    /// SPME errors (H, G) for a case at a mesh and order.
    fn errors(case: &Case, mesh: [usize; 3], order: usize) -> (f64, f64) {
        let mut pme = Pme::new(case.lo, case.lengths, case.alpha, mesh, order);
        let n = case.positions.len();
        let mut h = vec![DVec3::ZERO; n];
        let mut g = vec![DVec3::ZERO; n];
        pme.apply(&case.positions, &case.moments, &mut h, Some(&mut g));
        (rel(&h, &case.h), rel(&g, &case.g))
    }

    /// Mesh with spacing at most `ah / alpha` per axis.
    fn mesh_for(case: &Case, ah: f64) -> [usize; 3] {
        [0, 1, 2].map(|a| ((case.alpha * case.lengths[a] / ah).ceil() as usize).max(12))
    }

    #[test]
    fn bspline_partition_of_unity_and_derivative() {
        for p in MIN_ORDER..=MAX_ORDER {
            for &w in &[0.0, 0.1, 0.5, 0.93] {
                let mut wt = [0.0; MAX_ORDER];
                let mut dw = [0.0; MAX_ORDER];
                let mut ddw = [0.0; MAX_ORDER];
                bspline(w, p, &mut wt, &mut dw, &mut ddw);
                let s: f64 = wt[..p].iter().sum();
                let ds: f64 = dw[..p].iter().sum();
                // Partition of unity and zero total derivative, to rounding.
                assert!((s - 1.0).abs() < 1e-14, "p {p} w {w} sum {s}");
                assert!(ds.abs() < 1e-13, "p {p} w {w} dsum {ds}");
                // Derivative by central differences (step 1e-6: error ~1e-11).
                let e = 1e-6;
                let (mut a, mut b, mut tmp) =
                    ([0.0; MAX_ORDER], [0.0; MAX_ORDER], [0.0; MAX_ORDER]);
                let (mut da, mut db, mut tmp2) =
                    ([0.0; MAX_ORDER], [0.0; MAX_ORDER], [0.0; MAX_ORDER]);
                bspline(w + e, p, &mut a, &mut da, &mut tmp);
                if w >= e {
                    bspline(w - e, p, &mut b, &mut db, &mut tmp2);
                    for t in 0..p {
                        let fd = (a[t] - b[t]) / (2.0 * e);
                        assert!((fd - dw[t]).abs() < 1e-8, "p {p} t {t}: {fd} vs {}", dw[t]);
                        // Second derivative: the difference of the first (p >= 3; M_2 has
                        // a kink, its second derivative is a sum of deltas, reported as 0).
                        if p >= 3 {
                            let fdd = (da[t] - db[t]) / (2.0 * e);
                            assert!(
                                (fdd - ddw[t]).abs() < 1e-7,
                                "p {p} t {t}: {fdd} vs {}",
                                ddw[t]
                            );
                        }
                    }
                    // The second derivatives sum to zero (partition of unity).
                    let dds: f64 = ddw[..p].iter().sum();
                    assert!(dds.abs() < 1e-12, "p {p} w {w} ddsum {dds}");
                }
            }
        }
    }

    #[test]
    fn periodic_pme_converges_to_direct_sum() {
        for (name, case) in [("random", random_case()), ("chains", chain_case())] {
            // The error must shrink with the mesh at fixed order: each step of the spacing
            // by a factor ~1.4 must at least halve it (p = 8 converges like h^8).
            let mut last = f64::INFINITY;
            for ah in [0.8, 0.56, 0.4, 0.28] {
                let (eh, eg) = errors(case, mesh_for(case, ah), 8);
                eprintln!("{name}: p 8 alpha h {ah}: H {eh:.2e} G {eg:.2e}");
                assert!(eh < 0.5 * last, "{name}: no convergence with the mesh");
                last = eh;
            }
            // And with the order at a mesh fine enough that the Nyquist truncation
            // ($e^{-\pi^2/(4 (\alpha h)^2)}$ = 1e-12 at alpha h = 0.3) does not mask it.
            let mut last = f64::INFINITY;
            for p in [4, 6, 8, 10] {
                let (eh, eg) = errors(case, mesh_for(case, 0.3), p);
                eprintln!("{name}: p {p} alpha h 0.3: H {eh:.2e} G {eg:.2e}");
                assert!(eh < 0.5 * last, "{name}: no convergence with the order");
                last = eh;
            }
            // Fine mesh, order 8: below 1e-9 relative for H and 1e-8 for G (the direct sum
            // is converged to ~1e-16 by its cut-off; rounding in both is ~1e-14; G takes
            // second derivatives of the B-splines and is about an order less accurate:
            // measured 9e-12 / 6e-10 random, 4e-11 / 3e-9 chains).
            let (eh, eg) = errors(case, mesh_for(case, FINE_ALPHA_H), 8);
            eprintln!("{name}: p 8 alpha h {FINE_ALPHA_H}: H {eh:.2e} G {eg:.2e}");
            assert!(
                eh < 1e-9 && eg < 1e-8,
                "{name}: fine mesh H {eh:e} G {eg:e}"
            );
        }
    }

    /// Spacing of the fine-mesh convergence check at order 8.
    const FINE_ALPHA_H: f64 = 0.06;

    #[test]
    fn periodic_pme_parameters_meet_their_targets() {
        for target in [1e-3, 1e-5, 1e-7] {
            for (name, case) in [("random", random_case()), ("chains", chain_case())] {
                let (mesh, p) = Pme::parameters_for(case.lengths, case.alpha, target);
                let (eh, eg) = errors(case, mesh, p);
                eprintln!(
                    "{name}: target {target:e}: mesh {mesh:?} (alpha h {:.3}) p {p}: H {eh:.2e} (ratio {:.2}) G {eg:.2e}",
                    case.alpha * case.lengths.x / mesh[0] as f64,
                    eh / target
                );
                // The calibration promises the target itself (it keeps a margin of 2).
                assert!(eh <= target, "{name}: target {target:e} missed: {eh:e}");
            }
        }
    }

    #[test]
    fn periodic_pme_period_shift_invariance_and_net_force() {
        let case = random_case();
        let n = case.positions.len();
        let mut pme = Pme::new(case.lo, case.lengths, case.alpha, mesh_for(case, 0.35), 6);
        let (mut h0, mut g0) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        pme.apply(&case.positions, &case.moments, &mut h0, Some(&mut g0));
        let shifted: Vec<DVec3> = case
            .positions
            .iter()
            .map(|r| *r + DVec3::new(case.lengths.x, 0.0, 0.0))
            .collect();
        let (mut h1, mut g1) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        pme.apply(&shifted, &case.moments, &mut h1, Some(&mut g1));
        // Only the wrapping of the coordinates rounds differently (~1e-16 relative in u).
        assert!(rel(&h1, &h0) < 1e-12 && rel(&g1, &g0) < 1e-12);
        // Exact Ewald: the reciprocal forces sum to zero. SPME breaks this at the level of
        // its error; report it relative to the RMS force and to the direct sum's value.
        let sum: DVec3 = g0.iter().copied().sum();
        let exact: DVec3 = case.g.iter().copied().sum();
        let rms = (case.g.iter().map(|v| v.length_squared()).sum::<f64>() / n as f64).sqrt();
        eprintln!(
            "sum G: SPME {:.2e}, direct {:.2e} (relative to the RMS G per particle)",
            sum.length() / rms,
            exact.length() / rms
        );
        assert!(exact.length() < 1e-10 * rms * n as f64);
    }

    #[test]
    fn periodic_pme_field_at_points_and_cache() {
        let case = chain_case();
        let n = case.positions.len();
        let mut pme = Pme::new(case.lo, case.lengths, case.alpha, [24, 20, 30], 6);
        let mut h = vec![DVec3::ZERO; n];
        pme.apply(&case.positions, &case.moments, &mut h, None);
        // Same sources, evaluated at the particle positions: the same interpolation.
        let mut at = vec![DVec3::ZERO; n];
        pme.field_at_points(&case.positions, &case.moments, &case.positions, &mut at);
        assert!(rel(&at, &h) < 1e-15);
        // Cached weights reused with new moments give what a fresh solver gives.
        let m2: Vec<DVec3> = case
            .moments
            .iter()
            .map(|m| DVec3::new(m.y, m.z, m.x))
            .collect();
        let mut h2 = vec![DVec3::ZERO; n];
        pme.apply(&case.positions, &m2, &mut h2, None);
        let mut fresh = Pme::new(case.lo, case.lengths, case.alpha, [24, 20, 30], 6);
        let mut h3 = vec![DVec3::ZERO; n];
        fresh.apply(&case.positions, &m2, &mut h3, None);
        assert_eq!(h2, h3);
        // Moved positions are noticed.
        let moved: Vec<DVec3> = case
            .positions
            .iter()
            .map(|r| *r + DVec3::X * 1e-7)
            .collect();
        pme.apply(&moved, &m2, &mut h2, None);
        fresh.apply(&moved, &m2, &mut h3, None);
        let mut fresh2 = Pme::new(case.lo, case.lengths, case.alpha, [24, 20, 30], 6);
        let mut h4 = vec![DVec3::ZERO; n];
        fresh2.apply(&moved, &m2, &mut h4, None);
        assert_eq!(h2, h4);
        assert!(pme.memory_bytes() > 3 * 24 * 20 * 30 * 8);
    }

    #[test]
    fn periodic_pme_edge_cases() {
        let (lo, lengths, alpha) = geometry();
        // No particles, no points: no panic, nothing written.
        let mut pme = Pme::new(lo, lengths, alpha, [8, 8, 8], 8);
        pme.set_threads(2);
        pme.apply(&[], &[], &mut [], Some(&mut []));
        pme.field_at_points(&[], &[], &[], &mut []);
        // A particle on the box faces (and one rounding to the upper face): finite, and the
        // same as the image on the lower face to rounding.
        let pos = [lo, lo + lengths, lo - DVec3::splat(1e-30)];
        let mom = [DVec3::Z * 1e-13; 3];
        let mut h = [DVec3::ZERO; 3];
        pme.apply(&pos, &mom, &mut h, None);
        assert!(h.iter().all(|v| v.is_finite()));
        assert!((h[0] - h[1]).length() <= 1e-12 * h[0].length());
        assert!((h[0] - h[2]).length() <= 1e-12 * h[0].length());
    }

    #[cfg(feature = "rayon")]
    #[test]
    fn periodic_pme_bitwise_identical_for_thread_counts() {
        let case = random_case();
        let n = case.positions.len();
        let mut reference: Option<(Vec<DVec3>, Vec<DVec3>, Vec<DVec3>)> = None;
        for threads in [1, 2, 3, 0] {
            let mut pme = Pme::new(case.lo, case.lengths, case.alpha, [25, 18, 32], 7);
            pme.set_threads(threads);
            let (mut h, mut g, mut at) = (
                vec![DVec3::ZERO; n],
                vec![DVec3::ZERO; n],
                vec![DVec3::ZERO; 50],
            );
            pme.apply(&case.positions, &case.moments, &mut h, Some(&mut g));
            pme.field_at_points(
                &case.positions,
                &case.moments,
                &case.positions[..50],
                &mut at,
            );
            match &reference {
                None => reference = Some((h, g, at)),
                Some((h0, g0, a0)) => {
                    assert_eq!(&h, h0, "threads {threads}");
                    assert_eq!(&g, g0, "threads {threads}");
                    assert_eq!(&at, a0, "threads {threads}");
                }
            }
        }
    }

    /// The AVX2 copies of the spreading and interpolation kernels give the same bits as the
    /// baseline copies (the same IEEE operations in the same order, no fused multiply-adds):
    /// fields and force quantities, one thread (the switch is per thread). Where the CPU has
    /// no AVX2 both runs take the baseline copies and the test holds trivially.
    #[test]
    fn avx2_and_baseline_mesh_kernels_agree_bitwise() {
        let case = random_case();
        let n = case.positions.len();
        let run = |baseline: bool| {
            BASELINE_ONLY.with(|b| b.set(baseline));
            let mut pme = Pme::new(case.lo, case.lengths, case.alpha, [25, 18, 32], 7);
            pme.set_threads(1);
            let (mut h, mut g) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            pme.apply(&case.positions, &case.moments, &mut h, Some(&mut g));
            let mut h2 = vec![DVec3::ZERO; n];
            pme.apply(&case.positions, &case.moments, &mut h2, None);
            BASELINE_ONLY.with(|b| b.set(false));
            (h, g, h2)
        };
        let (fast, base) = (run(false), run(true));
        let bits = |v: &[DVec3]| {
            v.iter()
                .flat_map(|x| x.to_array().map(f64::to_bits))
                .collect::<Vec<_>>()
        };
        assert!(bits(&fast.0) == bits(&base.0), "fields differ");
        assert!(bits(&fast.1) == bits(&base.1), "force quantities differ");
        assert!(bits(&fast.2) == bits(&base.2), "field-only call differs");
        assert!(
            fast.0.iter().any(|h| h.length() > 0.0),
            "the case has a field"
        );
    }

    /// Particles in a thin layer of a tall box: the transforms skip the empty planes and the
    /// convolution along z runs over the layer's planes only (`ShortZ`). The field at the
    /// particles must equal the field at the same points by the full-period path
    /// (`field_at_points` transforms every plane), up to rounding, and the force quantity
    /// must equal the one with the short path switched off.
    #[test]
    fn thin_layer_matches_the_full_period() {
        let lo = DVec3::new(0.0, 0.0, -20.0) * UM;
        let lengths = DVec3::new(10.0, 9.0, 40.0) * UM;
        let alpha = 3.5 / (3.0 * UM);
        let mut rng = Rng::new(11);
        let pos: Vec<DVec3> = (0..300)
            .map(|_| {
                DVec3::new(
                    rng.uniform() * lengths.x,
                    rng.uniform() * lengths.y,
                    (rng.uniform() * 4.0 - 2.0) * UM,
                )
            })
            .collect();
        let mom: Vec<DVec3> = (0..300)
            .map(|_| DVec3::new(rng.normal(), rng.normal(), rng.normal() + 2.0) * 1e-13)
            .collect();
        let (mesh, order) = Pme::parameters_for(lengths, alpha, 1e-7);
        let mut pme = Pme::new(lo, lengths, alpha, mesh, order);
        let n = pos.len();
        let (mut h, mut g, mut at) = (
            vec![DVec3::ZERO; n],
            vec![DVec3::ZERO; n],
            vec![DVec3::ZERO; n],
        );
        pme.apply(&pos, &mom, &mut h, Some(&mut g));
        let (z0, z1) = pme.planes;
        assert!(z1 - z0 < mesh[2] / 2, "planes {z0}..{z1} of {}", mesh[2]);
        assert!(pme.short_z.is_some(), "short convolution along z not used");
        pme.field_at_points(&pos, &mom, &pos, &mut at);
        assert!(rel(&h, &at) < 1e-13, "field {:e}", rel(&h, &at));
        // Field and force quantity with the short path switched off.
        let mut full = Pme::new(lo, lengths, alpha, mesh, order);
        let (mut h2, mut g2) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        full.allow_short_z = false;
        full.apply(&pos, &mom, &mut h2, Some(&mut g2));
        assert!(rel(&h, &h2) < 1e-13, "field {:e}", rel(&h, &h2));
        assert!(rel(&g, &g2) < 1e-13, "force {:e}", rel(&g, &g2));
    }

    /// Timing at 1e5 particles in 100 x 100 x 40 um: run with
    /// `cargo test --release --all-features --lib periodic::pme::tests::timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn timing() {
        let lengths = DVec3::new(100.0, 100.0, 40.0) * UM;
        let alpha = 3.5 / (3.0 * UM);
        let mut rng = Rng::new(3);
        let pos: Vec<DVec3> = (0..100_000)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * lengths)
            .collect();
        let mom: Vec<DVec3> = (0..pos.len()).map(|_| rng.unit_vector() * 1e-13).collect();
        let mut h = vec![DVec3::ZERO; pos.len()];
        let mut g = vec![DVec3::ZERO; pos.len()];
        let mut settings = vec![([100, 100, 40], 6)];
        for target in [1e-3, 1e-5] {
            settings.push(Pme::parameters_for_particles(
                lengths,
                alpha,
                target,
                pos.len(),
            ));
        }
        // CPU time of this thread [s] (robust on a loaded machine), else wall time.
        let cpu = || -> Option<f64> {
            let t = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
            Some(t.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
        };
        let only_first = std::env::var("PME_TIMING_FIRST").is_ok();
        for (mesh, p) in settings.into_iter().take(if only_first { 1 } else { 3 }) {
            let mut pme = Pme::new(DVec3::ZERO, lengths, alpha, mesh, p);
            let (c0, t0) = (cpu(), std::time::Instant::now());
            pme.apply(&pos, &mom, &mut h, Some(&mut g));
            let first = (
                t0.elapsed().as_secs_f64(),
                cpu().zip(c0).map(|(a, b)| a - b),
            );
            let reps = 3;
            let (c0, t0) = (cpu(), std::time::Instant::now());
            for _ in 0..reps {
                pme.apply(&pos, &mom, &mut h, None);
            }
            let th = (
                t0.elapsed().as_secs_f64(),
                cpu().zip(c0).map(|(a, b)| a - b),
            );
            let (c0, t0) = (cpu(), std::time::Instant::now());
            for _ in 0..reps {
                pme.apply(&pos, &mom, &mut h, Some(&mut g));
            }
            let tg = (
                t0.elapsed().as_secs_f64(),
                cpu().zip(c0).map(|(a, b)| a - b),
            );
            let r = reps as f64;
            eprintln!(
                "mesh {mesh:?} p {p}: first call (new positions, H+G) wall {:.3} s cpu {:.3} s; \
                 apply H wall {:.3} s cpu {:.3} s; H+G wall {:.3} s cpu {:.3} s; memory {:.0} MB",
                first.0,
                first.1.unwrap_or(f64::NAN),
                th.0 / r,
                th.1.unwrap_or(f64::NAN) / r,
                tg.0 / r,
                tg.1.unwrap_or(f64::NAN) / r,
                pme.memory_bytes() as f64 / 1e6
            );
        }
    }

    /// Calibration sweep behind `CAL_ALPHA_H`: run with
    /// `cargo test --release --all-features --lib periodic::pme::tests::calibration -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn calibration() {
        for p in 4..=10 {
            let mut ah = 1.0;
            while ah > 0.09 {
                let (r, _) = errors(random_case(), mesh_for(random_case(), ah), p);
                let (c, _) = errors(chain_case(), mesh_for(chain_case(), ah), p);
                eprintln!("p {p} ah {ah:.3} random {r:.3e} chains {c:.3e}");
                if r.max(c) < 1e-12 {
                    break;
                }
                ah *= 0.93;
            }
        }
    }
}
