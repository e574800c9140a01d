//! Vectorised direct dipole sums: the kernels behind [`DirectSum`](super::DirectSum).
//!
//! Every kernel here loops over *targets* $i$ and sums the contributions of all sources
//! $j \ne i$ in a vectorised inner loop (so each ordered pair $(i, j)$ is evaluated once,
//! $N(N-1)$ pair evaluations per call, twice the work of the symmetric scalar reference but
//! with no scattered writes). The sources are copied once per call into a structure of
//! arrays (`Sources`), padded with zeros to a multiple of `LANES` (8), owned by the operator
//! and reused, so a call with an unchanged particle count allocates nothing.
//!
//! Per pair, with $\mathbf r = \mathbf r_i - \mathbf r_j$ and $u = 1/r$, the kernels form
//!
//! $$ \mathbf b_{ij} = u^3\left(3(\mathbf m_j\cdot\mathbf r)\\,u^2\\,\mathbf r - \mathbf m_j\right),
//! \qquad
//! \mathbf f_{ij} = u^5\left[\big(\mathbf m_i\cdot\mathbf m_j - 5(\mathbf m_i\cdot\mathbf r)
//! (\mathbf m_j\cdot\mathbf r)u^2\big)\mathbf r + (\mathbf m_j\cdot\mathbf r)\mathbf m_i +
//! (\mathbf m_i\cdot\mathbf r)\mathbf m_j\right], $$
//!
//! and multiply the sums once per target by $\mu_0/4\pi$ (field, Eq. 8) and $3\mu_0/4\pi$
//! (force, Eqs. 3-4).
//!
//! # Kernels
//! - **portable**: plain Rust written as eight independent lanes (`[f64; 8]`), $u$ from
//!   `1 / sqrt`. The compiler vectorises it for whatever the build target offers (SSE2 on
//!   any x86-64, NEON on aarch64); it is the fallback on every CPU.
//! - **AVX2 + FMA** (x86-64): four lanes, $u$ from `vsqrtpd` and `vdivpd` (correctly
//!   rounded, no range restriction).
//! - **AVX-512F** (x86-64): eight lanes, $u$ from the 14-bit estimate `vrsqrt14pd` refined
//!   to full precision by one fifth-order correction step (below).
//!
//! ## Inverse square root to full precision (AVX-512)
//! With $y_0 \approx x^{-1/2}$ of relative error $|\delta| < 2^{-14}$ and
//! $\epsilon = 1 - x y_0^2$ ($|\epsilon| < 2^{-13}$), the exact value is
//! $x^{-1/2} = y_0 (1-\epsilon)^{-1/2}$; the kernel evaluates the binomial series through
//! $\epsilon^4$ (Horner form, fused multiply-adds),
//!
//! $$ x^{-1/2} \approx y_0 + y_0\\,\epsilon\left(\tfrac12 + \tfrac38\epsilon +
//!    \tfrac{5}{16}\epsilon^2 + \tfrac{35}{128}\epsilon^3\right), $$
//!
//! whose truncation error $\tfrac{63}{256}\epsilon^5 < 10^{-20}$ (relative) is far below one
//! unit in the last place ($1.1\cdot 10^{-16}$); the result is within about one ulp of
//! $1/\sqrt x$.
//!
//! # Self-pairs, tails and coincident particles
//! The vector chunk that contains the target itself, and the last, zero-padded chunk, are
//! evaluated with a lane mask that sets $u = 0$ in the excluded lanes (the self lane and the
//! padding), which makes their contributions exactly zero. The exclusion is by *index*, as
//! in the scalar reference: two distinct particles at the same position still give a
//! non-finite field, which is how the reference behaves too (the system builder rejects such
//! scenes).
//!
//! # Determinism
//! The sum for each target runs over the sources in a fixed order (chunk by chunk, lanes
//! reduced in a fixed order at the end), independent of which thread evaluates it and of
//! how the targets are split, so results are bitwise identical for any thread count.
//!
//! # Safety
//! This is the only module of the crate with `unsafe` code: calls into the
//! `#[target_feature]` kernels (sound because the feature is detected at run time right
//! before each call) and unaligned vector loads from slices of exactly one vector's length.
//! Every kernel is tested against the scalar reference in `tests/field_direct.rs`.

use glam::DVec3;

use crate::consts::MU0_OVER_4PI;

use super::Kernel;

/// Padding granule of the source arrays (the widest vector: eight `f64` in AVX-512).
pub(crate) const LANES: usize = 8;

/// Sources (positions \[m\], moments [A m²]) as six zero-padded coordinate arrays.
#[derive(Debug, Clone, Default)]
pub(crate) struct Sources {
    /// `x, y, z, mx, my, mz`, each `stride` long, back to back.
    buf: Vec<f64>,
    /// Number of real sources.
    n: usize,
    /// Padded length of each array, a multiple of [`LANES`].
    stride: usize,
}

impl Sources {
    /// Copies `positions` and `moments` (the first `positions.len()` of them) into the
    /// arrays, reusing the allocation.
    pub(crate) fn load(&mut self, positions: &[DVec3], moments: &[DVec3]) {
        let n = positions.len();
        let moments = &moments[..n];
        let stride = n.div_ceil(LANES) * LANES;
        self.n = n;
        self.stride = stride;
        self.buf.clear();
        self.buf.resize(6 * stride, 0.0);
        let (x, rest) = self.buf.split_at_mut(stride);
        let (y, rest) = rest.split_at_mut(stride);
        let (z, rest) = rest.split_at_mut(stride);
        let (mx, rest) = rest.split_at_mut(stride);
        let (my, mz) = rest.split_at_mut(stride);
        for (k, (p, m)) in positions.iter().zip(moments).enumerate() {
            x[k] = p.x;
            y[k] = p.y;
            z[k] = p.z;
            mx[k] = m.x;
            my[k] = m.y;
            mz[k] = m.z;
        }
    }

    /// Number of real sources.
    pub(crate) fn len(&self) -> usize {
        self.n
    }

    /// Number of `width`-lane chunks of the padded arrays (`width` divides [`LANES`]).
    #[cfg(target_arch = "x86_64")]
    fn chunks(&self, width: usize) -> usize {
        self.stride / width
    }

    /// The six arrays `[x, y, z, mx, my, mz]`, each of padded length.
    fn arrays(&self) -> [&[f64]; 6] {
        let s = self.stride;
        let b = &self.buf;
        [
            &b[..s],
            &b[s..2 * s],
            &b[2 * s..3 * s],
            &b[3 * s..4 * s],
            &b[4 * s..5 * s],
            &b[5 * s..6 * s],
        ]
    }

    fn position(&self, i: usize) -> DVec3 {
        let [x, y, z, ..] = self.arrays();
        DVec3::new(x[i], y[i], z[i])
    }

    fn moment(&self, i: usize) -> DVec3 {
        let [.., mx, my, mz] = self.arrays();
        DVec3::new(mx[i], my[i], mz[i])
    }
}

/// Sources per cache tile of the vectorised kernels: 2048 sources are 96 KiB of
/// coordinates and moments, which stay in a core's L2 cache while a block of targets sweeps
/// them (beyond about 1e4 sources one sweep per target streams from L3 or memory).
#[cfg(target_arch = "x86_64")]
const TILE_SOURCES: usize = 2048;

/// Targets whose lane sums are carried across the tiles.
#[cfg(target_arch = "x86_64")]
const TARGET_BLOCK: usize = 32;

/// Sentinel "exclude no source" for [`field_at_points`].
const NO_SKIP: usize = usize::MAX;

/// Whether the `width`-lane chunk starting at source `j0` needs a mask: it holds the
/// excluded source `skip`, or runs past the `n` real sources.
#[inline(always)]
fn needs_mask(j0: usize, width: usize, n: usize, skip: usize) -> bool {
    j0 + width > n || skip.wrapping_sub(j0) < width
}

/// Which kernel actually runs for `kernel` on this CPU (re-checked at every call, so the
/// `unsafe` dispatch below never relies on how a [`Kernel`] value was obtained).
fn resolve(kernel: Kernel) -> Kernel {
    match kernel {
        Kernel::Avx512 if Kernel::Avx512.is_available() => Kernel::Avx512,
        Kernel::Avx2 if Kernel::Avx2.is_available() => Kernel::Avx2,
        _ => Kernel::Portable,
    }
}

/// Fields \[T\] at targets `first..first + out.len()` (self excluded).
pub(crate) fn fields(kernel: Kernel, src: &Sources, first: usize, out: &mut [DVec3]) {
    match resolve(kernel) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `resolve` returned Avx512 only after `is_x86_feature_detected!("avx512f")`.
        Kernel::Avx512 => unsafe { avx512::fields(src, first, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `resolve` returned Avx2 only after detecting both "avx2" and "fma".
        Kernel::Avx2 => unsafe { avx2::fields(src, first, out) },
        _ => portable::fields(src, first, out),
    }
}

/// Fields \[T\] and forces \[N\] at targets `first..first + fields.len()`.
pub(crate) fn fields_and_forces(
    kernel: Kernel,
    src: &Sources,
    first: usize,
    fields: &mut [DVec3],
    forces: &mut [DVec3],
) {
    match resolve(kernel) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `resolve` returned Avx512 only after `is_x86_feature_detected!("avx512f")`.
        Kernel::Avx512 => unsafe { avx512::fields_and_forces(src, first, fields, forces) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `resolve` returned Avx2 only after detecting both "avx2" and "fma".
        Kernel::Avx2 => unsafe { avx2::fields_and_forces(src, first, fields, forces) },
        _ => portable::fields_and_forces(src, first, fields, forces),
    }
}

/// Field \[T\] of all sources at `points` \[m\] (no exclusion).
pub(crate) fn field_at_points(kernel: Kernel, src: &Sources, points: &[DVec3], out: &mut [DVec3]) {
    match resolve(kernel) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `resolve` returned Avx512 only after `is_x86_feature_detected!("avx512f")`.
        Kernel::Avx512 => unsafe { avx512::field_at_points(src, points, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `resolve` returned Avx2 only after detecting both "avx2" and "fma".
        Kernel::Avx2 => unsafe { avx2::field_at_points(src, points, out) },
        _ => portable::field_at_points(src, points, out),
    }
}

/// The portable kernel: eight emulated lanes that the compiler vectorises.
mod portable {
    use super::*;

    /// $\sum_j \mathbf b_{tj}$ (without $\mu_0/4\pi$) at `t`, skipping source `skip`.
    fn field_one(src: &Sources, t: DVec3, skip: usize) -> DVec3 {
        let n = src.len();
        let [x, y, z, mx, my, mz] = src.arrays();
        let mut acc = [[0.0f64; LANES]; 3];
        let chunks = x
            .chunks_exact(LANES)
            .zip(y.chunks_exact(LANES))
            .zip(z.chunks_exact(LANES))
            .zip(mx.chunks_exact(LANES))
            .zip(my.chunks_exact(LANES))
            .zip(mz.chunks_exact(LANES));
        for (c, (((((xc, yc), zc), mxc), myc), mzc)) in chunks.enumerate() {
            let j0 = c * LANES;
            let masked = needs_mask(j0, LANES, n, skip);
            for l in 0..LANES {
                let dx = t.x - xc[l];
                let dy = t.y - yc[l];
                let dz = t.z - zc[l];
                let r2 = dx * dx + dy * dy + dz * dz;
                let keep = !masked || (j0 + l < n && j0 + l != skip);
                let u = if keep { 1.0 / r2.sqrt() } else { 0.0 };
                let u2 = u * u;
                let u3 = u2 * u;
                let mr = mxc[l] * dx + myc[l] * dy + mzc[l] * dz;
                let s = 3.0 * mr * u2;
                acc[0][l] += u3 * (s * dx - mxc[l]);
                acc[1][l] += u3 * (s * dy - myc[l]);
                acc[2][l] += u3 * (s * dz - mzc[l]);
            }
        }
        DVec3::new(lane_sum(&acc[0]), lane_sum(&acc[1]), lane_sum(&acc[2]))
    }

    /// Sum of eight lanes in a fixed tree order.
    fn lane_sum(a: &[f64; LANES]) -> f64 {
        ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
    }

    pub(super) fn fields(src: &Sources, first: usize, out: &mut [DVec3]) {
        for (k, o) in out.iter_mut().enumerate() {
            let i = first + k;
            *o = MU0_OVER_4PI * field_one(src, src.position(i), i);
        }
    }

    pub(super) fn field_at_points(src: &Sources, points: &[DVec3], out: &mut [DVec3]) {
        for (p, o) in points.iter().zip(out.iter_mut()) {
            *o = MU0_OVER_4PI * field_one(src, *p, NO_SKIP);
        }
    }

    pub(super) fn fields_and_forces(
        src: &Sources,
        first: usize,
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        let n = src.len();
        let [x, y, z, mx, my, mz] = src.arrays();
        for (k, (fo, bo)) in forces.iter_mut().zip(fields.iter_mut()).enumerate() {
            let i = first + k;
            let t = src.position(i);
            let mi = src.moment(i);
            let mut b = [[0.0f64; LANES]; 3];
            let mut f = [[0.0f64; LANES]; 3];
            let chunks = x
                .chunks_exact(LANES)
                .zip(y.chunks_exact(LANES))
                .zip(z.chunks_exact(LANES))
                .zip(mx.chunks_exact(LANES))
                .zip(my.chunks_exact(LANES))
                .zip(mz.chunks_exact(LANES));
            for (c, (((((xc, yc), zc), mxc), myc), mzc)) in chunks.enumerate() {
                let j0 = c * LANES;
                let masked = needs_mask(j0, LANES, n, i);
                for l in 0..LANES {
                    let dx = t.x - xc[l];
                    let dy = t.y - yc[l];
                    let dz = t.z - zc[l];
                    let r2 = dx * dx + dy * dy + dz * dz;
                    let keep = !masked || (j0 + l < n && j0 + l != i);
                    let u = if keep { 1.0 / r2.sqrt() } else { 0.0 };
                    let u2 = u * u;
                    let u3 = u2 * u;
                    let u5 = u3 * u2;
                    let mjr = mxc[l] * dx + myc[l] * dy + mzc[l] * dz;
                    let mir = mi.x * dx + mi.y * dy + mi.z * dz;
                    let mimj = mi.x * mxc[l] + mi.y * myc[l] + mi.z * mzc[l];
                    let w = mjr * u2;
                    let s = 3.0 * w;
                    let cr = mimj - 5.0 * w * mir;
                    b[0][l] += u3 * (s * dx - mxc[l]);
                    b[1][l] += u3 * (s * dy - myc[l]);
                    b[2][l] += u3 * (s * dz - mzc[l]);
                    f[0][l] += u5 * (cr * dx + mjr * mi.x + mir * mxc[l]);
                    f[1][l] += u5 * (cr * dy + mjr * mi.y + mir * myc[l]);
                    f[2][l] += u5 * (cr * dz + mjr * mi.z + mir * mzc[l]);
                }
            }
            *bo = MU0_OVER_4PI * DVec3::new(lane_sum(&b[0]), lane_sum(&b[1]), lane_sum(&b[2]));
            *fo =
                3.0 * MU0_OVER_4PI * DVec3::new(lane_sum(&f[0]), lane_sum(&f[1]), lane_sum(&f[2]));
        }
    }
}

/// Generates the x86 kernel module `$m` for one vector type: `$w` lanes of `$v`, the
/// target features `$feat`, the intrinsics `$load`, `$set1`, `$zero`, `$sub`, ... and the
/// per-ISA helpers `inv_sqrt`, `keep_lanes` and `hsum` defined inside the invocation. Both
/// x86 kernels share every line of the pair algebra this way.
#[cfg(target_arch = "x86_64")]
macro_rules! x86_kernel {
    (
        $(#[$doc:meta])* mod $m:ident, $feat:literal, $v:ty, $w:expr,
        load = $load:ident, set1 = $set1:ident, zero = $zero:ident, sub = $sub:ident,
        mul = $mul:ident, fmadd = $fmadd:ident, fmsub = $fmsub:ident, fnmadd = $fnmadd:ident,
        helpers = { $($helpers:item)* }
    ) => {
        $(#[$doc])*
        mod $m {
            use std::arch::x86_64::*;
            use std::ops::Range;

            use super::*;

            /// Lanes per vector.
            const W: usize = $w;

            $($helpers)*

            /// Unaligned load of one vector.
            #[inline]
            #[target_feature(enable = $feat)]
            fn load(chunk: &[f64]) -> $v {
                assert_eq!(chunk.len(), W);
                // SAFETY: `chunk` holds exactly `W` contiguous f64 (asserted above), the
                // width of one unaligned vector load; the load's feature is enabled here.
                unsafe { $load(chunk.as_ptr()) }
            }

            /// Adds $\mathbf b_{tj}$ (without $\mu_0/4\pi$) at `t` over the sources of the
            /// `W`-lane chunks `chunks`, excluding source `skip`, to the lane sums `acc`.
            #[inline]
            #[target_feature(enable = $feat)]
            fn field_acc(
                src: &Sources,
                t: DVec3,
                skip: usize,
                chunks: Range<usize>,
                acc: &mut [$v; 3],
            ) {
                let n = src.len();
                let r = chunks.start * W..chunks.end * W;
                let [x, y, z, mx, my, mz] = src.arrays().map(|a| &a[r.clone()]);
                let (tx, ty, tz) = ($set1(t.x), $set1(t.y), $set1(t.z));
                let three = $set1(3.0);
                let [mut bx, mut by, mut bz] = *acc;
                let lanes = x
                    .chunks_exact(W)
                    .zip(y.chunks_exact(W))
                    .zip(z.chunks_exact(W))
                    .zip(mx.chunks_exact(W))
                    .zip(my.chunks_exact(W))
                    .zip(mz.chunks_exact(W));
                for (c, (((((xc, yc), zc), mxc), myc), mzc)) in lanes.enumerate() {
                    let j0 = (chunks.start + c) * W;
                    let dx = $sub(tx, load(xc));
                    let dy = $sub(ty, load(yc));
                    let dz = $sub(tz, load(zc));
                    let r2 = $fmadd(dz, dz, $fmadd(dy, dy, $mul(dx, dx)));
                    let mut u = inv_sqrt(r2);
                    if needs_mask(j0, W, n, skip) {
                        u = keep_lanes(u, j0, n, skip);
                    }
                    let (mjx, mjy, mjz) = (load(mxc), load(myc), load(mzc));
                    let u2 = $mul(u, u);
                    let u3 = $mul(u2, u);
                    let mr = $fmadd(mjz, dz, $fmadd(mjy, dy, $mul(mjx, dx)));
                    let s = $mul(three, $mul(mr, u2));
                    bx = $fmadd(u3, $fmsub(s, dx, mjx), bx);
                    by = $fmadd(u3, $fmsub(s, dy, mjy), by);
                    bz = $fmadd(u3, $fmsub(s, dz, mjz), bz);
                }
                *acc = [bx, by, bz];
            }

            /// $\sum_j \mathbf b_{tj}$ (without $\mu_0/4\pi$) at `t`, excluding source `skip`.
            #[inline]
            #[target_feature(enable = $feat)]
            fn field_sum(src: &Sources, t: DVec3, skip: usize) -> DVec3 {
                let mut acc = [$zero(); 3];
                field_acc(src, t, skip, 0..src.chunks(W), &mut acc);
                DVec3::new(hsum(acc[0]), hsum(acc[1]), hsum(acc[2]))
            }

            /// Adds the field and force terms (without $\mu_0/4\pi$, $3\mu_0/4\pi$) on
            /// target `i` over the sources of the chunks `chunks` to the lane sums `acc`
            /// (field, then force).
            #[inline]
            #[target_feature(enable = $feat)]
            fn field_force_acc(src: &Sources, i: usize, chunks: Range<usize>, acc: &mut [$v; 6]) {
                let n = src.len();
                let r = chunks.start * W..chunks.end * W;
                let (t, mi) = (src.position(i), src.moment(i));
                let [x, y, z, mx, my, mz] = src.arrays().map(|a| &a[r.clone()]);
                let (tx, ty, tz) = ($set1(t.x), $set1(t.y), $set1(t.z));
                let (mix, miy, miz) = ($set1(mi.x), $set1(mi.y), $set1(mi.z));
                let three = $set1(3.0);
                let five = $set1(5.0);
                let [mut bx, mut by, mut bz, mut fx, mut fy, mut fz] = *acc;
                let lanes = x
                    .chunks_exact(W)
                    .zip(y.chunks_exact(W))
                    .zip(z.chunks_exact(W))
                    .zip(mx.chunks_exact(W))
                    .zip(my.chunks_exact(W))
                    .zip(mz.chunks_exact(W));
                for (c, (((((xc, yc), zc), mxc), myc), mzc)) in lanes.enumerate() {
                    let j0 = (chunks.start + c) * W;
                    let dx = $sub(tx, load(xc));
                    let dy = $sub(ty, load(yc));
                    let dz = $sub(tz, load(zc));
                    let r2 = $fmadd(dz, dz, $fmadd(dy, dy, $mul(dx, dx)));
                    let mut u = inv_sqrt(r2);
                    if needs_mask(j0, W, n, i) {
                        u = keep_lanes(u, j0, n, i);
                    }
                    let (mjx, mjy, mjz) = (load(mxc), load(myc), load(mzc));
                    let u2 = $mul(u, u);
                    let u3 = $mul(u2, u);
                    let u5 = $mul(u3, u2);
                    let mjr = $fmadd(mjz, dz, $fmadd(mjy, dy, $mul(mjx, dx)));
                    let mir = $fmadd(miz, dz, $fmadd(miy, dy, $mul(mix, dx)));
                    let mimj = $fmadd(miz, mjz, $fmadd(miy, mjy, $mul(mix, mjx)));
                    let w = $mul(mjr, u2);
                    let s = $mul(three, w);
                    let cr = $fnmadd($mul(five, w), mir, mimj);
                    bx = $fmadd(u3, $fmsub(s, dx, mjx), bx);
                    by = $fmadd(u3, $fmsub(s, dy, mjy), by);
                    bz = $fmadd(u3, $fmsub(s, dz, mjz), bz);
                    let gx = $fmadd(cr, dx, $fmadd(mjr, mix, $mul(mir, mjx)));
                    let gy = $fmadd(cr, dy, $fmadd(mjr, miy, $mul(mir, mjy)));
                    let gz = $fmadd(cr, dz, $fmadd(mjr, miz, $mul(mir, mjz)));
                    fx = $fmadd(u5, gx, fx);
                    fy = $fmadd(u5, gy, fy);
                    fz = $fmadd(u5, gz, fz);
                }
                *acc = [bx, by, bz, fx, fy, fz];
            }

            /// Targets `first..first + out.len()`, in blocks of [`TARGET_BLOCK`] whose lane
            /// sums are carried over tiles of [`TILE_SOURCES`] sources, so that a tile is
            /// read from cache by a whole block of targets. Each lane still adds the chunks
            /// in source order, so the result is the same, bit for bit, as one sweep per
            /// target.
            #[target_feature(enable = $feat)]
            pub(super) fn fields(src: &Sources, first: usize, out: &mut [DVec3]) {
                fields_tiled(src, first, out, TILE_SOURCES);
            }

            /// [`fields`] with tiles of `tile_sources` sources (rounded up to a chunk).
            #[target_feature(enable = $feat)]
            pub(super) fn fields_tiled(
                src: &Sources,
                first: usize,
                out: &mut [DVec3],
                tile_sources: usize,
            ) {
                let nch = src.chunks(W);
                let tile = tile_sources.div_ceil(W);
                for (b, block) in out.chunks_mut(TARGET_BLOCK).enumerate() {
                    let i0 = first + b * TARGET_BLOCK;
                    let mut acc = [[$zero(); 3]; TARGET_BLOCK];
                    let mut c0 = 0;
                    while c0 < nch {
                        let c1 = (c0 + tile).min(nch);
                        for (k, a) in acc.iter_mut().enumerate().take(block.len()) {
                            let i = i0 + k;
                            field_acc(src, src.position(i), i, c0..c1, a);
                        }
                        c0 = c1;
                    }
                    for (o, a) in block.iter_mut().zip(&acc) {
                        *o = MU0_OVER_4PI * DVec3::new(hsum(a[0]), hsum(a[1]), hsum(a[2]));
                    }
                }
            }

            #[target_feature(enable = $feat)]
            pub(super) fn field_at_points(src: &Sources, points: &[DVec3], out: &mut [DVec3]) {
                for (p, o) in points.iter().zip(out.iter_mut()) {
                    *o = MU0_OVER_4PI * field_sum(src, *p, NO_SKIP);
                }
            }

            #[target_feature(enable = $feat)]
            pub(super) fn fields_and_forces(
                src: &Sources,
                first: usize,
                fields: &mut [DVec3],
                forces: &mut [DVec3],
            ) {
                fields_and_forces_tiled(src, first, fields, forces, TILE_SOURCES);
            }

            /// [`fields_and_forces`], tiled as [`fields_tiled`].
            #[target_feature(enable = $feat)]
            pub(super) fn fields_and_forces_tiled(
                src: &Sources,
                first: usize,
                fields: &mut [DVec3],
                forces: &mut [DVec3],
                tile_sources: usize,
            ) {
                let nch = src.chunks(W);
                let tile = tile_sources.div_ceil(W);
                let blocks = fields
                    .chunks_mut(TARGET_BLOCK)
                    .zip(forces.chunks_mut(TARGET_BLOCK));
                for (b, (bblock, fblock)) in blocks.enumerate() {
                    let i0 = first + b * TARGET_BLOCK;
                    let mut acc = [[$zero(); 6]; TARGET_BLOCK];
                    let mut c0 = 0;
                    while c0 < nch {
                        let c1 = (c0 + tile).min(nch);
                        for (k, a) in acc.iter_mut().enumerate().take(bblock.len()) {
                            field_force_acc(src, i0 + k, c0..c1, a);
                        }
                        c0 = c1;
                    }
                    for ((bo, fo), a) in bblock.iter_mut().zip(fblock.iter_mut()).zip(&acc) {
                        *bo = MU0_OVER_4PI * DVec3::new(hsum(a[0]), hsum(a[1]), hsum(a[2]));
                        *fo = 3.0 * MU0_OVER_4PI * DVec3::new(hsum(a[3]), hsum(a[4]), hsum(a[5]));
                    }
                }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
x86_kernel! {
    /// AVX-512F kernel: eight `f64` lanes, `vrsqrt14pd` plus a Householder step.
    mod avx512, "avx512f", __m512d, 8,
    load = _mm512_loadu_pd, set1 = _mm512_set1_pd, zero = _mm512_setzero_pd,
    sub = _mm512_sub_pd, mul = _mm512_mul_pd, fmadd = _mm512_fmadd_pd,
    fmsub = _mm512_fmsub_pd, fnmadd = _mm512_fnmadd_pd,
    helpers = {
        /// $1/\sqrt{x}$ to about one ulp for positive normal `x` (module docs).
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn inv_sqrt(x: __m512d) -> __m512d {
            let y = _mm512_rsqrt14_pd(x);
            let e = _mm512_fnmadd_pd(_mm512_mul_pd(x, y), y, _mm512_set1_pd(1.0));
            let mut p = _mm512_fmadd_pd(
                e,
                _mm512_set1_pd(35.0 / 128.0),
                _mm512_set1_pd(5.0 / 16.0),
            );
            p = _mm512_fmadd_pd(e, p, _mm512_set1_pd(3.0 / 8.0));
            p = _mm512_fmadd_pd(e, p, _mm512_set1_pd(0.5));
            p = _mm512_mul_pd(e, p);
            _mm512_fmadd_pd(y, p, y)
        }

        /// `u` with the lanes of the chunk at `j0` that are padding or `skip` zeroed.
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn keep_lanes(u: __m512d, j0: usize, n: usize, skip: usize) -> __m512d {
            let real = n.saturating_sub(j0);
            let mut k: u8 = if real >= W { 0xFF } else { (1u8 << real) - 1 };
            let s = skip.wrapping_sub(j0);
            if s < W {
                k &= !(1u8 << s);
            }
            _mm512_maskz_mov_pd(k, u)
        }

        /// Sum of the eight lanes (fixed order).
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn hsum(v: __m512d) -> f64 {
            _mm512_reduce_add_pd(v)
        }

        #[cfg(test)]
        mod tests {
            use super::*;

            /// `inv_sqrt` against `1 / sqrt` (two correct roundings, so itself within one
            /// ulp of the truth) over the whole range a pair distance can take: within
            /// 2 ulp (4.4e-16 relative), the documented "about one ulp" plus the
            /// reference's own rounding.
            #[target_feature(enable = "avx512f")]
            fn check_inv_sqrt() {
                let mut worst = 0.0f64;
                for e in -300..=300 {
                    for mantissa in [1.0, 1.1, 1.5, 2.0, 3.7, 7.9] {
                        let x = mantissa * 10f64.powi(e);
                        let y = _mm512_cvtsd_f64(inv_sqrt(_mm512_set1_pd(x)));
                        let r = 1.0 / x.sqrt();
                        worst = worst.max(((y - r) / r).abs());
                    }
                }
                assert!(worst <= 2.0 * f64::EPSILON, "worst relative error {worst}");
            }

            #[test]
            fn inv_sqrt_within_two_ulp() {
                if Kernel::Avx512.is_available() {
                    // SAFETY: AVX-512F was detected on this CPU just above.
                    unsafe { check_inv_sqrt() }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
x86_kernel! {
    /// AVX2 + FMA kernel: four `f64` lanes, $u$ from `vsqrtpd` and `vdivpd`.
    mod avx2, "avx2,fma", __m256d, 4,
    load = _mm256_loadu_pd, set1 = _mm256_set1_pd, zero = _mm256_setzero_pd,
    sub = _mm256_sub_pd, mul = _mm256_mul_pd, fmadd = _mm256_fmadd_pd,
    fmsub = _mm256_fmsub_pd, fnmadd = _mm256_fnmadd_pd,
    helpers = {
        /// Correctly rounded $1/\sqrt{x}$ up to the two roundings of sqrt and division.
        /// (A single-precision `vrsqrtps` estimate refined by a Householder step, as in
        /// the AVX-512 kernel, was slower on an AMD EPYC: 0.55e9 against 0.73e9 pairs/s.)
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        fn inv_sqrt(x: __m256d) -> __m256d {
            _mm256_div_pd(_mm256_set1_pd(1.0), _mm256_sqrt_pd(x))
        }

        /// `u` with the lanes of the chunk at `j0` that are padding or `skip` zeroed.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        fn keep_lanes(u: __m256d, j0: usize, n: usize, skip: usize) -> __m256d {
            let keep = |l: usize| -> i64 {
                let j = j0 + l;
                if j < n && j != skip {
                    -1
                } else {
                    0
                }
            };
            let mask = _mm256_setr_epi64x(keep(0), keep(1), keep(2), keep(3));
            _mm256_and_pd(u, _mm256_castsi256_pd(mask))
        }

        /// Sum of the four lanes (fixed order).
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        fn hsum(v: __m256d) -> f64 {
            let lo = _mm256_castpd256_pd128(v);
            let hi = _mm256_extractf128_pd::<1>(v);
            let s = _mm_add_pd(lo, hi);
            _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)))
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tiling_tests {
    use super::*;

    /// The cache tiling only regroups the loops: every lane still adds its chunks in source
    /// order, so any tile size gives bitwise the same fields and forces as one sweep per
    /// target (a tile larger than the sample). 3001 sources (padding in the last chunk),
    /// targets in parts that start inside a block, tiles that split the chunk holding the
    /// target itself, for both x86 kernels where the CPU has them. Tolerance: none.
    #[test]
    fn any_tile_size_gives_the_same_bits() {
        let n = 3001;
        let mut s = 0x9e3779b97f4a7c15u64;
        let mut u = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let pos: Vec<DVec3> = (0..n).map(|_| DVec3::new(u(), u(), u()) * 30e-6).collect();
        let mom: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(u() - 0.5, u() - 0.5, 1.0) * 1e-13)
            .collect();
        let mut src = Sources::default();
        src.load(&pos, &mom);
        let (first, len) = (37, 2900);
        type Run = fn(&Sources, usize, &mut [DVec3], &mut [DVec3], usize);
        let mut kernels: Vec<(&str, Run)> = Vec::new();
        if Kernel::Avx512.is_available() {
            kernels.push(("avx512", |s, f, b, fo, t| {
                // SAFETY: AVX-512F was detected just above.
                unsafe {
                    avx512::fields_tiled(s, f, b, t);
                    let mut b2 = vec![DVec3::ZERO; b.len()];
                    avx512::fields_and_forces_tiled(s, f, &mut b2, fo, t);
                    assert!(b2.as_slice() == &*b, "fields alone vs with forces");
                }
            }));
        }
        if Kernel::Avx2.is_available() {
            kernels.push(("avx2", |s, f, b, fo, t| {
                // SAFETY: AVX2 and FMA were detected just above.
                unsafe {
                    avx2::fields_tiled(s, f, b, t);
                    let mut b2 = vec![DVec3::ZERO; b.len()];
                    avx2::fields_and_forces_tiled(s, f, &mut b2, fo, t);
                    assert!(b2.as_slice() == &*b, "fields alone vs with forces");
                }
            }));
        }
        for (name, run) in kernels {
            let (mut b_ref, mut f_ref) = (vec![DVec3::ZERO; len], vec![DVec3::ZERO; len]);
            run(&src, first, &mut b_ref, &mut f_ref, usize::MAX / 2);
            assert!(b_ref
                .iter()
                .chain(&f_ref)
                .all(|v| v.is_finite() && v.length() > 0.0));
            for tile in [1, 8, 24, 100, 2048] {
                let (mut b, mut f) = (vec![DVec3::ZERO; len], vec![DVec3::ZERO; len]);
                run(&src, first, &mut b, &mut f, tile);
                assert!(b == b_ref, "{name}, tile {tile}: fields");
                assert!(f == f_ref, "{name}, tile {tile}: forces");
            }
        }
    }
}
