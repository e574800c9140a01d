//! Runtime choice of the instruction set for the expansion and near-field passes.
//!
//! The passes are written as fixed-width loops over [`LANES`](super::harmonics::LANES)
//! columns or four particle pairs, which the compiler vectorizes for whatever vector width
//! it may use. The default x86-64 target only guarantees SSE2 (two `f64` per register);
//! most x86-64 CPUs in use have AVX2 (four), and most of those FMA. So the passes are
//! compiled three times: for the baseline, with AVX2, and with AVX2 and FMA; the best copy
//! the CPU reports runs. The first two execute the same IEEE operations in the same order
//! (no fused multiply-add, which the compiler only emits when asked), so they give bitwise
//! identical results. The FMA copy fuses the products and sums of the translations (M2L)
//! and nothing else (the near field keeps its unfused lanes), so its results differ from
//! the others' in the last bits; `FastMultipole::with_fused_translations(false)` selects the
//! AVX2 copy instead. The module's test checks both.
//!
//! This is the only `unsafe` of the fast multipole method: calling a function compiled for
//! a target feature is undefined behaviour on a CPU without it, so the call is guarded by
//! the runtime check.

use super::FastMultipole;
#[cfg(feature = "rayon")]
use super::{FarJob, M2lJob, NearJob};

/// The instruction set the passes run with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Simd {
    /// Baseline of the compilation target.
    Portable,
    /// AVX2 (x86-64 only; detected at run time).
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX2 and FMA (x86-64 only; detected at run time).
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
}

impl Simd {
    /// The best instruction set of this CPU.
    pub(super) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            if std::arch::is_x86_feature_detected!("fma") {
                return Simd::Avx2Fma;
            }
            return Simd::Avx2;
        }
        Simd::Portable
    }

    /// `self`, without FMA unless `fused`.
    fn with_fused(self, fused: bool) -> Self {
        match self {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2Fma if !fused => Simd::Avx2,
            s => s,
        }
    }
}

/// Runs the upward pass, the translations, the direct sums and the downward pass.
pub(super) fn passes(f: &mut FastMultipole, forces: bool) {
    #[cfg(feature = "rayon")]
    if f.threads != 1 {
        passes_parallel(f, forces);
        return;
    }
    match f.simd.with_fused(f.fused) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Simd::Avx2Fma` is only ever produced by `Simd::detect` after the CPU
        // reported AVX2 and FMA (tests may select a lesser set instead, never the reverse).
        Simd::Avx2Fma => unsafe { passes_avx2_fma(f, forces) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Simd::Avx2` is produced by `Simd::detect` (or from `Avx2Fma`) after the
        // CPU reported AVX2.
        Simd::Avx2 => unsafe { passes_avx2(f, forces) },
        Simd::Portable => passes_portable(f, forces),
    }
}

#[inline(always)]
fn passes_inline<const F: bool>(f: &mut FastMultipole, forces: bool) {
    let (far, near) = f.jobs();
    far.run::<F>();
    if forces {
        near.run::<true>();
    } else {
        near.run::<false>();
    }
    f.downward(forces);
}

fn passes_portable(f: &mut FastMultipole, forces: bool) {
    passes_inline::<false>(f, forces);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn passes_avx2(f: &mut FastMultipole, forces: bool) {
    passes_inline::<false>(f, forces);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn passes_avx2_fma(f: &mut FastMultipole, forces: bool) {
    passes_inline::<true>(f, forces);
}

/// The far field (upward pass, then the two translation segments) and the near field
/// (direct sums) as tasks side by side, then the downward pass. Each task runs the same
/// operations in the same order as [`passes_inline`] on buffers no other task touches (the
/// two translation segments accumulate into separate local expansions, added in a fixed
/// order by the downward pass), so the results are bitwise identical to the serial ones.
/// Each task dispatches on the instruction set itself, through functions compiled for it (a
/// closure is not reliably compiled with the target features of the function it is
/// written in).
#[cfg(feature = "rayon")]
fn passes_parallel(f: &mut FastMultipole, forces: bool) {
    let simd = f.simd.with_fused(f.fused);
    let (far, near) = f.jobs();
    rayon::join(
        || far_parallel(simd, far),
        || part(simd, Part::Near(near, forces)),
    );
    part(simd, Part::Down(f, forces));
}

/// The upward pass, then the two translation segments as two tasks.
#[cfg(feature = "rayon")]
fn far_parallel(simd: Simd, mut far: FarJob<'_>) {
    part(simd, Part::Up(&mut far));
    let [a, b] = far.segments();
    rayon::join(|| part(simd, Part::M2l(a)), || part(simd, Part::M2l(b)));
}

/// A part of the passes, run by [`part`].
#[cfg(feature = "rayon")]
enum Part<'a, 'b> {
    Up(&'b mut FarJob<'a>),
    M2l(M2lJob<'a>),
    Near(NearJob<'a>, bool),
    Down(&'b mut FastMultipole, bool),
}

#[cfg(feature = "rayon")]
fn part(simd: Simd, p: Part<'_, '_>) {
    match simd {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as in `passes`.
        Simd::Avx2Fma => unsafe { part_avx2_fma(p) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as in `passes`.
        Simd::Avx2 => unsafe { part_avx2(p) },
        Simd::Portable => part_inline::<false>(p),
    }
}

#[cfg(feature = "rayon")]
#[inline(always)]
fn part_inline<const F: bool>(p: Part<'_, '_>) {
    match p {
        Part::Up(job) => job.upward(),
        Part::M2l(job) => job.run::<F>(),
        Part::Near(job, true) => job.run::<true>(),
        Part::Near(job, false) => job.run::<false>(),
        Part::Down(f, forces) => f.downward(forces),
    }
}

#[cfg(all(feature = "rayon", target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
fn part_avx2(p: Part<'_, '_>) {
    part_inline::<false>(p);
}

#[cfg(all(feature = "rayon", target_arch = "x86_64"))]
#[target_feature(enable = "avx2,fma")]
fn part_avx2_fma(p: Part<'_, '_>) {
    part_inline::<true>(p);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldOperator;
    use glam::DVec3;

    #[test]
    fn instruction_sets_agree() {
        let n = 3000;
        let mut s = 12345u64;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let pos: Vec<DVec3> = (0..n).map(|_| DVec3::new(u(), u(), u()) * 20e-6).collect();
        let mom: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(u() - 0.5, u() - 0.5, 1.0) * 1e-13)
            .collect();
        let run = |simd: Simd, fused: bool| {
            let mut fmm = FastMultipole::new(1e-6)
                .unwrap()
                .with_fused_translations(fused);
            fmm.simd = simd;
            let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            fmm.fields_and_forces(&pos, &mom, &mut b, &mut f);
            (b, f)
        };
        let best = run(Simd::detect(), true);
        let unfused = run(Simd::detect(), false);
        let portable = run(Simd::Portable, true);
        assert!(best.0.iter().all(|b| b.is_finite()));
        // without FMA every instruction set executes the same operations: bitwise equal
        assert_eq!(unfused, portable);
        // with FMA only the rounding of the translations differs: relative 1e-12 in the
        // RMS norm, far below the truncation error (1e-6) and far above rounding (1e-16)
        let rel = |a: &[DVec3], b: &[DVec3]| {
            let d: f64 = a
                .iter()
                .zip(b)
                .map(|(x, y)| (*x - *y).length_squared())
                .sum();
            let n: f64 = b.iter().map(|y| y.length_squared()).sum();
            (d / n).sqrt()
        };
        assert!(rel(&best.0, &portable.0) < 1e-12);
        assert!(rel(&best.1, &portable.1) < 1e-12);
    }
}
