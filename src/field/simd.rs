//! Vectorised direct dipole sums: the kernels behind [`DirectSum`](super::DirectSum).
//!
//! Every kernel here loops over *targets* $i$ and sums the contributions of all sources
//! $j \ne i$ in a vectorised inner loop (so each ordered pair $(i, j)$ is evaluated once,
//! $N(N-1)$ pair evaluations per call, twice the work of the symmetric scalar reference but
//! with no scattered writes). The sources are copied once per call into a structure of
//! arrays (`Sources`), padded with zeros to a multiple of `LANES` (8), owned by the operator
//! and reused, so a call with an unchanged particle count allocates nothing.
//!
//! The pair algebra is that of [`super::pair`], the one kernel of the crate; the loops
//! below (tiles, target blocks, masks) are written once, generic over the lane type
//! ([`super::lane`]), and instantiated per instruction set:
//! - **portable**: eight lanes as a plain array (`Wide<8, false>`), $u$ from `1 / sqrt`,
//!   no fused multiply-add; the compiler vectorises it for the build target (SSE2 on any
//!   x86-64, NEON on aarch64). The fallback on every CPU.
//! - **AVX2 + FMA** (x86-64): four portable lanes with fused multiply-adds
//!   (`Wide<4, true>`), compiled with AVX2 + FMA; $u$ from `vsqrtpd` and `vdivpd`.
//! - **AVX-512F** (x86-64): eight lanes of intrinsics, $u$ from `vrsqrt14pd` refined to
//!   about one ulp (the one place where intrinsics were measurably faster than portable
//!   lanes compiled for the same instruction set: about 2x, `docs/performance.md`).
//!
//! The x86 instantiations are compiled inside `#[target_feature]` functions and chosen at
//! run time (`resolve`).
//!
//! # Self-pairs, tails and coincident particles
//! The vector chunk that contains the target itself, and the last, zero-padded chunk, are
//! evaluated with a lane mask that sets $u = 0$ in the excluded lanes (the self lane and the
//! padding), which makes their contributions exactly zero (the rule of [`super::pair`]).
//! The exclusion here is by *index*: two distinct particles at the same position give a
//! non-finite sum, which the caller (`DirectSum`) then redoes without the coincident pairs,
//! so that the crate's one rule (coincident pairs contribute nothing) holds.

//! # Determinism
//! The sum for each target runs over the sources in a fixed order (chunk by chunk, lanes
//! reduced in a fixed order at the end), independent of which thread evaluates it and of
//! how the targets are split, so results are bitwise identical for any thread count.
//!
//! # Safety
//! The `unsafe` here are the calls into the `#[target_feature]` instantiations, sound
//! because the feature is detected at run time right before each call, and the intrinsic
//! lane types of [`super::lane`] are only created inside them. Every kernel is tested
//! against the scalar reference in `tests/field_direct.rs`.

use glam::DVec3;

use crate::consts::MU0_OVER_4PI;

use std::ops::Range;

use super::lane::{Lane, Wide};
use super::pair::{accumulate, dot, Pair};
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
const TILE_SOURCES: usize = 2048;

/// Targets whose lane sums are carried across the tiles.
const TARGET_BLOCK: usize = 32;

/// Sentinel "exclude no source" for [`field_at_points`].
const NO_SKIP: usize = usize::MAX;

/// The portable lane type: eight unfused lanes.
type Portable = Wide<LANES, false>;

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
        _ => fields_tiled::<Portable>(src, first, out, TILE_SOURCES),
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
        _ => fields_and_forces_tiled::<Portable>(src, first, fields, forces, TILE_SOURCES),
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
        _ => points_generic::<Portable>(src, points, out),
    }
}

/// The target position and moment as lanes.
#[inline(always)]
fn splat3<L: Lane>(v: DVec3) -> [L; 3] {
    [L::splat(v.x), L::splat(v.y), L::splat(v.z)]
}

/// The source arrays of the chunks `chunks` (of `L::WIDTH` lanes).
#[inline(always)]
fn chunk_arrays<'a, L: Lane>(src: &'a Sources, chunks: &Range<usize>) -> [&'a [f64]; 6] {
    let r = chunks.start * L::WIDTH..chunks.end * L::WIDTH;
    src.arrays().map(|a| &a[r.clone()])
}

/// The source chunks of `chunks`, `L::WIDTH` lanes each, with the index of their first
/// source: `(j0, [x, y, z, mx, my, mz])`.
#[inline(always)]
fn source_chunks<'a, L: Lane>(
    src: &'a Sources,
    chunks: &Range<usize>,
) -> impl Iterator<Item = (usize, [&'a [f64]; 6])> + 'a {
    let w = L::WIDTH;
    let first = chunks.start;
    let [x, y, z, mx, my, mz] = chunk_arrays::<L>(src, chunks);
    x.chunks_exact(w)
        .zip(y.chunks_exact(w))
        .zip(z.chunks_exact(w))
        .zip(mx.chunks_exact(w))
        .zip(my.chunks_exact(w))
        .zip(mz.chunks_exact(w))
        .enumerate()
        .map(move |(c, (((((x, y), z), mx), my), mz))| ((first + c) * w, [x, y, z, mx, my, mz]))
}

/// Adds $u^3\mathbf b_{tj}$ (without $\mu_0/4\pi$) at `t` over the sources of the chunks
/// `chunks`, excluding source `skip`, to the lane sums `acc`.
#[inline(always)]
fn field_acc<L: Lane>(
    src: &Sources,
    t: DVec3,
    skip: usize,
    chunks: Range<usize>,
    acc: &mut [L; 3],
) {
    let (w, n) = (L::WIDTH, src.len());
    let ti = splat3::<L>(t);
    // the sums in locals (registers) over the loop
    let mut b = *acc;
    for (j0, [x, y, z, mx, my, mz]) in source_chunks::<L>(src, &chunks) {
        let rj = [L::load(x), L::load(y), L::load(z)];
        let (d, r2) = Pair::separation(&ti, &rj);
        let mut u = r2.inv_sqrt();
        if needs_mask(j0, w, n, skip) {
            u = u.keep_lanes(j0, n, skip);
        }
        let p = Pair::new(d, u);
        let mj = [L::load(mx), L::load(my), L::load(mz)];
        accumulate(&mut b, p.u3, &p.field_terms(&mj, dot(&mj, &d)));
    }
    *acc = b;
}

/// Adds the field and force terms (without $\mu_0/4\pi$, $3\mu_0/4\pi$) on target `i`
/// over the sources of the chunks `chunks` to the lane sums `acc` (field, then force).
#[inline(always)]
fn field_force_acc<L: Lane>(src: &Sources, i: usize, chunks: Range<usize>, acc: &mut [[L; 3]; 2]) {
    let (w, n) = (L::WIDTH, src.len());
    let ti = splat3::<L>(src.position(i));
    let mi = splat3::<L>(src.moment(i));
    let [mut b, mut f] = *acc;
    for (j0, [x, y, z, mx, my, mz]) in source_chunks::<L>(src, &chunks) {
        let rj = [L::load(x), L::load(y), L::load(z)];
        let (d, r2) = Pair::separation(&ti, &rj);
        let mut u = r2.inv_sqrt();
        if needs_mask(j0, w, n, i) {
            u = u.keep_lanes(j0, n, i);
        }
        let p = Pair::new(d, u);
        let mj = [L::load(mx), L::load(my), L::load(mz)];
        let (mjd, mid) = (dot(&mj, &d), dot(&mi, &d));
        accumulate(&mut b, p.u3, &p.field_terms(&mj, mjd));
        accumulate(&mut f, p.u5(), &p.force_terms(&mi, &mj, mid, mjd));
    }
    *acc = [b, f];
}

/// The three lane sums as a vector.
#[inline(always)]
fn sum3<L: Lane>(a: &[L; 3]) -> DVec3 {
    DVec3::new(a[0].sum(), a[1].sum(), a[2].sum())
}

/// Targets `first..first + out.len()`, in blocks of [`TARGET_BLOCK`] whose lane sums are
/// carried over tiles of `tile_sources` sources (rounded up to a chunk), so that a tile is
/// read from cache by a whole block of targets. Each lane still adds the chunks in source
/// order, so the result is the same, bit for bit, as one sweep per target.
#[inline(always)]
fn fields_tiled<L: Lane>(src: &Sources, first: usize, out: &mut [DVec3], tile_sources: usize) {
    let nch = src.chunks(L::WIDTH);
    let tile = tile_sources.div_ceil(L::WIDTH);
    for (b, block) in out.chunks_mut(TARGET_BLOCK).enumerate() {
        let i0 = first + b * TARGET_BLOCK;
        let mut acc = [[L::splat(0.0); 3]; TARGET_BLOCK];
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
            *o = MU0_OVER_4PI * sum3(a);
        }
    }
}

/// [`fields_tiled`] with the forces.
#[inline(always)]
fn fields_and_forces_tiled<L: Lane>(
    src: &Sources,
    first: usize,
    fields: &mut [DVec3],
    forces: &mut [DVec3],
    tile_sources: usize,
) {
    let nch = src.chunks(L::WIDTH);
    let tile = tile_sources.div_ceil(L::WIDTH);
    let blocks = fields
        .chunks_mut(TARGET_BLOCK)
        .zip(forces.chunks_mut(TARGET_BLOCK));
    for (b, (bblock, fblock)) in blocks.enumerate() {
        let i0 = first + b * TARGET_BLOCK;
        let mut acc = [[[L::splat(0.0); 3]; 2]; TARGET_BLOCK];
        let mut c0 = 0;
        while c0 < nch {
            let c1 = (c0 + tile).min(nch);
            for (k, a) in acc.iter_mut().enumerate().take(bblock.len()) {
                field_force_acc(src, i0 + k, c0..c1, a);
            }
            c0 = c1;
        }
        for ((bo, fo), a) in bblock.iter_mut().zip(fblock.iter_mut()).zip(&acc) {
            *bo = MU0_OVER_4PI * sum3(&a[0]);
            *fo = 3.0 * MU0_OVER_4PI * sum3(&a[1]);
        }
    }
}

/// Field of all sources at each point, one sweep per point.
#[inline(always)]
fn points_generic<L: Lane>(src: &Sources, points: &[DVec3], out: &mut [DVec3]) {
    let nch = src.chunks(L::WIDTH);
    for (p, o) in points.iter().zip(out.iter_mut()) {
        let mut acc = [L::splat(0.0); 3];
        field_acc(src, *p, NO_SKIP, 0..nch, &mut acc);
        *o = MU0_OVER_4PI * sum3(&acc);
    }
}

/// The entry points of one instantiation, compiled with the target features `$feat`.
#[cfg(target_arch = "x86_64")]
macro_rules! instantiate {
    ($(#[$doc:meta])* mod $m:ident, $feat:literal, $lane:ty) => {
        $(#[$doc])*
        pub(crate) mod $m {
            use glam::DVec3;

            use crate::field::simd::{self as k, Sources, TILE_SOURCES};

            #[target_feature(enable = $feat)]
            pub(crate) fn fields(src: &Sources, first: usize, out: &mut [DVec3]) {
                k::fields_tiled::<$lane>(src, first, out, TILE_SOURCES);
            }

            /// [`fields`] with tiles of `tile_sources` sources.
            #[allow(dead_code)]
            #[target_feature(enable = $feat)]
            pub(crate) fn fields_tiled(
                src: &Sources,
                first: usize,
                out: &mut [DVec3],
                tile_sources: usize,
            ) {
                k::fields_tiled::<$lane>(src, first, out, tile_sources);
            }

            #[target_feature(enable = $feat)]
            pub(crate) fn fields_and_forces(
                src: &Sources,
                first: usize,
                fields: &mut [DVec3],
                forces: &mut [DVec3],
            ) {
                k::fields_and_forces_tiled::<$lane>(src, first, fields, forces, TILE_SOURCES);
            }

            /// [`fields_and_forces`] with tiles of `tile_sources` sources.
            #[allow(dead_code)]
            #[target_feature(enable = $feat)]
            pub(crate) fn fields_and_forces_tiled(
                src: &Sources,
                first: usize,
                fields: &mut [DVec3],
                forces: &mut [DVec3],
                tile_sources: usize,
            ) {
                k::fields_and_forces_tiled::<$lane>(src, first, fields, forces, tile_sources);
            }

            #[allow(dead_code)]
            #[target_feature(enable = $feat)]
            pub(crate) fn field_at_points(src: &Sources, points: &[DVec3], out: &mut [DVec3]) {
                k::points_generic::<$lane>(src, points, out);
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
instantiate! {
    /// AVX-512F: eight lanes of intrinsics, `vrsqrt14pd` plus a correction step.
    mod avx512, "avx512f", crate::field::lane::x86::Avx512
}

#[cfg(target_arch = "x86_64")]
instantiate! {
    /// AVX2 + FMA: four portable fused lanes compiled with AVX2 + FMA, $u$ from `vsqrtpd`
    /// and `vdivpd`. (Intrinsics for the same operations were no faster, and gave the same
    /// bits; a single-precision `vrsqrtps` estimate refined by a Householder step, as
    /// AVX-512 does, was slower on an AMD EPYC: 0.55e9 against 0.73e9 pairs/s.)
    mod avx2, "avx2,fma", crate::field::lane::Wide<4, true>
}

/// Alternatives to the kernels in use, for measurements: portable fused lanes compiled for
/// AVX-512 (against the intrinsic lanes) and eight portable lanes for AVX2 (against four).
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) mod candidates {
    instantiate! {
        /// Eight portable fused lanes compiled with AVX-512F.
        mod wide8_avx512, "avx512f,fma", crate::field::lane::Wide<8, true>
    }
    instantiate! {
        /// Eight portable fused lanes compiled with AVX2 + FMA.
        mod wide8_avx2, "avx2,fma", crate::field::lane::Wide<8, true>
    }

    use super::Sources;
    use crate::field::Kernel;
    use glam::DVec3;
    use std::time::Instant;

    type Run = unsafe fn(&Sources, usize, &mut [DVec3], &mut [DVec3], bool);

    /// The kernels in use against the same generic loops on other lanes compiled for the
    /// same instruction set, field-only and field + force, serial, N = 1e3 and 1e4:
    /// ordered pairs per second, median of 11 repetitions per round, the rounds
    /// interleaved. A measurement (`docs/performance.md`), run with
    /// `cargo test --release --lib candidate_rates -- --ignored --nocapture`.
    #[test]
    #[ignore = "a measurement, not a test"]
    fn candidate_rates() {
        let mut runs: Vec<(&str, Run)> = Vec::new();
        if Kernel::Avx512.is_available() {
            runs.push(("avx512 (in use) intrinsics", |s, i, b, f, force| unsafe {
                if force {
                    super::avx512::fields_and_forces(s, i, b, f)
                } else {
                    super::avx512::fields(s, i, b)
                }
            }));
            runs.push((
                "avx512 portable Wide<8> fused",
                |s, i, b, f, force| unsafe {
                    if force {
                        wide8_avx512::fields_and_forces(s, i, b, f)
                    } else {
                        wide8_avx512::fields(s, i, b)
                    }
                },
            ));
        }
        if Kernel::Avx2.is_available() {
            runs.push((
                "avx2 (in use) portable Wide<4> fused",
                |s, i, b, f, force| unsafe {
                    if force {
                        super::avx2::fields_and_forces(s, i, b, f)
                    } else {
                        super::avx2::fields(s, i, b)
                    }
                },
            ));
            runs.push(("avx2 portable Wide<8> fused", |s, i, b, f, force| unsafe {
                if force {
                    wide8_avx2::fields_and_forces(s, i, b, f)
                } else {
                    wide8_avx2::fields(s, i, b)
                }
            }));
        }
        let mut rows: Vec<(String, Vec<f64>)> = Vec::new();
        for _round in 0..5 {
            for n in [1000usize, 10_000] {
                let mut st = 0x1234_5678_9ABC_DEF0u64 ^ n as u64;
                let mut u = move || {
                    st ^= st << 13;
                    st ^= st >> 7;
                    st ^= st << 17;
                    (st >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
                };
                let half = 1e-6 * (n as f64).cbrt();
                let pos: Vec<DVec3> = (0..n).map(|_| half * DVec3::new(u(), u(), u())).collect();
                let mom: Vec<DVec3> = (0..n)
                    .map(|_| 7e-13 * DVec3::new(u(), u(), u()).normalize_or(DVec3::Z))
                    .collect();
                let mut src = Sources::default();
                src.load(&pos, &mom);
                let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
                for &(name, run) in &runs {
                    for force in [false, true] {
                        let mut t: Vec<f64> = (0..11)
                            .map(|_| {
                                let t0 = Instant::now();
                                // SAFETY: each run's features were detected above.
                                unsafe { run(&src, 0, &mut b, &mut f, force) };
                                t0.elapsed().as_secs_f64()
                            })
                            .collect();
                        t.sort_by(f64::total_cmp);
                        let rate = (n * (n - 1)) as f64 / t[5];
                        let key = format!(
                            "{name} {} N={n}",
                            if force { "field+force" } else { "field" }
                        );
                        match rows.iter_mut().find(|r| r.0 == key) {
                            Some(r) => r.1.push(rate),
                            None => rows.push((key, vec![rate])),
                        }
                    }
                }
            }
        }
        for (k, mut r) in rows {
            let list: Vec<String> = r.iter().map(|x| format!("{x:.3e}")).collect();
            r.sort_by(f64::total_cmp);
            println!(
                "CAND | {k} | {} | median {:.3e}",
                list.join(" "),
                r[r.len() / 2]
            );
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
