//! The crate's AVX2 direct sums against hand-written AVX2 + FMA kernels of the same `f64`
//! accuracy, side by side in one run (issue 13: "on AVX2-only CPUs at least 90 % of the
//! rate of a hand-written AVX2 kernel").
//!
//! The hand-written kernels live in this file only: they are a yardstick, not library
//! code. Both sum the same pairs as `DirectSum` (Eqs. 3-4 and 7-8 of the paper): every
//! ordered pair once per target, the self pair dropped by a lane mask. They differ from the
//! crate's kernel in being written directly in `core::arch` intrinsics, with two
//! independent sets of accumulators (eight sources per loop trip) and padded source arrays
//! (no tail mask), and in how $u = 1/r$ is formed:
//!
//! - `hand-sqrt-div`: `vsqrtpd` then `vdivpd`, correctly rounded twice (like the crate);
//! - `hand-rsqrt`: the 12-bit single-precision estimate `vrsqrtps` of $r^2$ (converted to
//!   `f32`; valid while $r^2$ is a normal `f32`, which the benchmark's micron-scale scene
//!   satisfies), refined by the binomial series of $(1-\epsilon)^{-1/2}$ through
//!   $\epsilon^5$ with $\epsilon = 1 - r^2 y_0^2$, which leaves a relative error of about
//!   one ulp.
//!
//! Before timing, each kernel's fields and forces are compared with the scalar reference
//! sum (`DirectSum::scalar`); the largest relative deviation is printed, and the run stops
//! if it exceeds 1e-13 (a kernel that is fast because it is inaccurate is no yardstick).
//!
//! Run: `cargo bench --bench direct_avx2 -- --warm-up-time 1 --measurement-time 3`
//! (on a CPU without AVX2 + FMA the hand-written kernels are skipped).

// `criterion_group!` generates an undocumented `pub fn`.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mrfluid::field::Kernel;
use mrfluid::glam::DVec3;
use mrfluid::{DirectSum, FieldOperator};

#[path = "support/scene.rs"]
mod scene;
use scene::scene;

#[cfg(target_arch = "x86_64")]
mod hand {
    //! Hand-written AVX2 + FMA direct sums (see the file's docs).

    use std::arch::x86_64::*;

    use mrfluid::glam::DVec3;

    /// mu0 / 4 pi \[T m / A\].
    const MU0_OVER_4PI: f64 = 1e-7;

    /// How `u = 1/r` is formed.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Root {
        /// `vsqrtpd` + `vdivpd`.
        SqrtDiv,
        /// `vrsqrtps` estimate + series refinement.
        Rsqrt,
    }

    /// Source arrays padded to a multiple of 8 with far, moment-free dummies.
    pub struct Padded {
        n: usize,
        a: [Vec<f64>; 6],
    }

    impl Padded {
        pub fn new(pos: &[DVec3], mom: &[DVec3]) -> Self {
            let n = pos.len();
            let len = n.div_ceil(8) * 8;
            let mut a: [Vec<f64>; 6] = Default::default();
            for v in a.iter_mut() {
                v.resize(len, 0.0);
            }
            for (k, (p, m)) in pos.iter().zip(mom).enumerate() {
                for (c, x) in [p.x, p.y, p.z, m.x, m.y, m.z].into_iter().enumerate() {
                    a[c][k] = x;
                }
            }
            // dummies 1 km away along x: r^2 stays a normal f32, the moment is zero
            for k in n..len {
                a[0][k] = 1e3 + k as f64;
            }
            Padded { n, a }
        }
    }

    /// 1/sqrt(r2), four lanes.
    #[inline(always)]
    unsafe fn inv_sqrt(r2: __m256d, root: Root) -> __m256d {
        // SAFETY: the caller guarantees AVX2 + FMA (the fn's contract).
        unsafe {
            match root {
                Root::SqrtDiv => _mm256_div_pd(_mm256_set1_pd(1.0), _mm256_sqrt_pd(r2)),
                Root::Rsqrt => {
                    let y = _mm256_cvtps_pd(_mm_rsqrt_ps(_mm256_cvtpd_ps(r2)));
                    let e = _mm256_fnmadd_pd(_mm256_mul_pd(r2, y), y, _mm256_set1_pd(1.0));
                    let mut p = _mm256_fmadd_pd(
                        e,
                        _mm256_set1_pd(63.0 / 256.0),
                        _mm256_set1_pd(35.0 / 128.0),
                    );
                    p = _mm256_fmadd_pd(e, p, _mm256_set1_pd(5.0 / 16.0));
                    p = _mm256_fmadd_pd(e, p, _mm256_set1_pd(3.0 / 8.0));
                    p = _mm256_fmadd_pd(e, p, _mm256_set1_pd(0.5));
                    p = _mm256_mul_pd(e, p);
                    _mm256_fmadd_pd(y, p, y)
                }
            }
        }
    }

    /// Lane mask that zeroes the lane of source `i` in the chunk starting at `j0`.
    #[inline(always)]
    unsafe fn self_mask(i: usize, j0: usize) -> __m256d {
        // SAFETY: the caller guarantees AVX2 + FMA (the fn's contract).
        unsafe {
            let lane = |k: usize| if j0 + k == i { 0 } else { -1i64 };
            _mm256_castsi256_pd(_mm256_setr_epi64x(lane(0), lane(1), lane(2), lane(3)))
        }
    }

    #[inline(always)]
    unsafe fn hsum(v: __m256d) -> f64 {
        // SAFETY: the caller guarantees AVX2 + FMA (the fn's contract).
        unsafe {
            let s = _mm_add_pd(_mm256_castpd256_pd128(v), _mm256_extractf128_pd(v, 1));
            _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)))
        }
    }

    /// Fields \[T\] at every source.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fields(src: &Padded, root: Root, out: &mut [DVec3]) {
        // SAFETY: the caller guarantees AVX2 + FMA (the fn's contract).
        unsafe {
            let [x, y, z, mx, my, mz] = &src.a;
            let len = x.len();
            for (i, o) in out.iter_mut().enumerate().take(src.n) {
                let (tx, ty, tz) = (
                    _mm256_set1_pd(x[i]),
                    _mm256_set1_pd(y[i]),
                    _mm256_set1_pd(z[i]),
                );
                let three = _mm256_set1_pd(3.0);
                let mut acc = [_mm256_setzero_pd(); 6];
                let own = i / 8 * 8;
                let mut j0 = 0;
                while j0 < len {
                    for h in 0..2 {
                        let j = j0 + 4 * h;
                        let dx = _mm256_sub_pd(tx, _mm256_loadu_pd(x.as_ptr().add(j)));
                        let dy = _mm256_sub_pd(ty, _mm256_loadu_pd(y.as_ptr().add(j)));
                        let dz = _mm256_sub_pd(tz, _mm256_loadu_pd(z.as_ptr().add(j)));
                        let r2 =
                            _mm256_fmadd_pd(dz, dz, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx)));
                        let mut u = inv_sqrt(r2, root);
                        if j0 == own {
                            u = _mm256_and_pd(u, self_mask(i, j));
                        }
                        let (ax, ay, az) = (
                            _mm256_loadu_pd(mx.as_ptr().add(j)),
                            _mm256_loadu_pd(my.as_ptr().add(j)),
                            _mm256_loadu_pd(mz.as_ptr().add(j)),
                        );
                        let md =
                            _mm256_fmadd_pd(az, dz, _mm256_fmadd_pd(ay, dy, _mm256_mul_pd(ax, dx)));
                        let u2 = _mm256_mul_pd(u, u);
                        let u3 = _mm256_mul_pd(u2, u);
                        // u^3 (3 u^2 (m.d) d - m)
                        let s = _mm256_mul_pd(_mm256_mul_pd(three, u2), _mm256_mul_pd(md, u3));
                        let k = 3 * h;
                        acc[k] = _mm256_fmadd_pd(s, dx, _mm256_fnmadd_pd(u3, ax, acc[k]));
                        acc[k + 1] = _mm256_fmadd_pd(s, dy, _mm256_fnmadd_pd(u3, ay, acc[k + 1]));
                        acc[k + 2] = _mm256_fmadd_pd(s, dz, _mm256_fnmadd_pd(u3, az, acc[k + 2]));
                    }
                    j0 += 8;
                }
                *o = MU0_OVER_4PI
                    * DVec3::new(
                        hsum(_mm256_add_pd(acc[0], acc[3])),
                        hsum(_mm256_add_pd(acc[1], acc[4])),
                        hsum(_mm256_add_pd(acc[2], acc[5])),
                    );
            }
        }
    }

    /// Fields \[T\] and forces \[N\] at every source.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fields_and_forces(
        src: &Padded,
        root: Root,
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        // SAFETY: the caller guarantees AVX2 + FMA (the fn's contract).
        unsafe {
            let [x, y, z, mx, my, mz] = &src.a;
            let len = x.len();
            for i in 0..src.n {
                let (tx, ty, tz) = (
                    _mm256_set1_pd(x[i]),
                    _mm256_set1_pd(y[i]),
                    _mm256_set1_pd(z[i]),
                );
                let (bx, by, bz) = (
                    _mm256_set1_pd(mx[i]),
                    _mm256_set1_pd(my[i]),
                    _mm256_set1_pd(mz[i]),
                );
                let (three, five) = (_mm256_set1_pd(3.0), _mm256_set1_pd(5.0));
                let mut acc = [_mm256_setzero_pd(); 12];
                let own = i / 8 * 8;
                let mut j0 = 0;
                while j0 < len {
                    for h in 0..2 {
                        let j = j0 + 4 * h;
                        let dx = _mm256_sub_pd(tx, _mm256_loadu_pd(x.as_ptr().add(j)));
                        let dy = _mm256_sub_pd(ty, _mm256_loadu_pd(y.as_ptr().add(j)));
                        let dz = _mm256_sub_pd(tz, _mm256_loadu_pd(z.as_ptr().add(j)));
                        let r2 =
                            _mm256_fmadd_pd(dz, dz, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx)));
                        let mut u = inv_sqrt(r2, root);
                        if j0 == own {
                            u = _mm256_and_pd(u, self_mask(i, j));
                        }
                        let (ax, ay, az) = (
                            _mm256_loadu_pd(mx.as_ptr().add(j)),
                            _mm256_loadu_pd(my.as_ptr().add(j)),
                            _mm256_loadu_pd(mz.as_ptr().add(j)),
                        );
                        let mjd =
                            _mm256_fmadd_pd(az, dz, _mm256_fmadd_pd(ay, dy, _mm256_mul_pd(ax, dx)));
                        let mid =
                            _mm256_fmadd_pd(bz, dz, _mm256_fmadd_pd(by, dy, _mm256_mul_pd(bx, dx)));
                        let mm =
                            _mm256_fmadd_pd(bz, az, _mm256_fmadd_pd(by, ay, _mm256_mul_pd(bx, ax)));
                        let u2 = _mm256_mul_pd(u, u);
                        let u3 = _mm256_mul_pd(u2, u);
                        let u5 = _mm256_mul_pd(u3, u2);
                        let s = _mm256_mul_pd(_mm256_mul_pd(three, u2), _mm256_mul_pd(mjd, u3));
                        let k = 6 * h;
                        acc[k] = _mm256_fmadd_pd(s, dx, _mm256_fnmadd_pd(u3, ax, acc[k]));
                        acc[k + 1] = _mm256_fmadd_pd(s, dy, _mm256_fnmadd_pd(u3, ay, acc[k + 1]));
                        acc[k + 2] = _mm256_fmadd_pd(s, dz, _mm256_fnmadd_pd(u3, az, acc[k + 2]));
                        // u^5 [ (mi.mj - 5 u^2 (mi.d)(mj.d)) d + (mj.d) mi + (mi.d) mj ]
                        let c = _mm256_mul_pd(
                            u5,
                            _mm256_fnmadd_pd(_mm256_mul_pd(five, u2), _mm256_mul_pd(mid, mjd), mm),
                        );
                        let (p, q) = (_mm256_mul_pd(u5, mjd), _mm256_mul_pd(u5, mid));
                        acc[k + 3] = _mm256_fmadd_pd(
                            c,
                            dx,
                            _mm256_fmadd_pd(p, bx, _mm256_fmadd_pd(q, ax, acc[k + 3])),
                        );
                        acc[k + 4] = _mm256_fmadd_pd(
                            c,
                            dy,
                            _mm256_fmadd_pd(p, by, _mm256_fmadd_pd(q, ay, acc[k + 4])),
                        );
                        acc[k + 5] = _mm256_fmadd_pd(
                            c,
                            dz,
                            _mm256_fmadd_pd(p, bz, _mm256_fmadd_pd(q, az, acc[k + 5])),
                        );
                    }
                    j0 += 8;
                }
                let s = |k: usize| hsum(_mm256_add_pd(acc[k], acc[k + 6]));
                fields[i] = MU0_OVER_4PI * DVec3::new(s(0), s(1), s(2));
                forces[i] = 3.0 * MU0_OVER_4PI * DVec3::new(s(3), s(4), s(5));
            }
        }
    }
}

/// Largest |a - b| / max|b| over the components of two vector sets.
fn deviation(a: &[DVec3], b: &[DVec3]) -> f64 {
    let scale = b.iter().map(|v| v.abs().max_element()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).abs().max_element())
        .fold(0.0, f64::max)
        / scale
}

fn direct_avx2(c: &mut Criterion) {
    let avx2 = Kernel::Avx2.is_available();
    if !avx2 {
        eprintln!("direct_avx2: this CPU lacks AVX2 + FMA; nothing to compare");
        return;
    }
    let mut g = c.benchmark_group("direct_avx2");
    for n in [1_000usize, 10_000] {
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(if n >= 10_000 { 10 } else { 20 });
        let (pos, mom) = scene(n);
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        let (mut b_ref, mut f_ref) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        DirectSum::scalar().fields_and_forces(&pos, &mom, &mut b_ref, &mut f_ref);

        let mut crate_op = DirectSum::with_kernel(Kernel::Avx2).expect("AVX2 detected above");
        crate_op.fields_and_forces(&pos, &mom, &mut b, &mut f);
        let dev = deviation(&b, &b_ref).max(deviation(&f, &f_ref));
        eprintln!("n = {n}: crate avx2 deviation from the scalar sum {dev:.2e}");
        g.bench_function(BenchmarkId::new("crate-avx2", n), |bench| {
            bench.iter(|| crate_op.fields(black_box(&pos), black_box(&mom), black_box(&mut b)))
        });
        g.bench_function(BenchmarkId::new("crate-avx2+force", n), |bench| {
            bench.iter(|| {
                crate_op.fields_and_forces(
                    black_box(&pos),
                    black_box(&mom),
                    black_box(&mut b),
                    black_box(&mut f),
                )
            })
        });

        #[cfg(target_arch = "x86_64")]
        {
            let src = hand::Padded::new(&pos, &mom);
            for (name, root) in [
                ("hand-sqrt-div", hand::Root::SqrtDiv),
                ("hand-rsqrt", hand::Root::Rsqrt),
            ] {
                // SAFETY: AVX2 and FMA were detected above (`Kernel::Avx2.is_available`).
                unsafe { hand::fields_and_forces(&src, root, &mut b, &mut f) };
                let dev_f = deviation(&b, &b_ref).max(deviation(&f, &f_ref));
                // SAFETY: as above.
                unsafe { hand::fields(&src, root, &mut b) };
                let dev = dev_f.max(deviation(&b, &b_ref));
                eprintln!("n = {n}: {name} deviation from the scalar sum {dev:.2e}");
                assert!(dev < 1e-13, "{name} is not f64-accurate: {dev:.2e}");
                g.bench_function(BenchmarkId::new(name, n), |bench| {
                    // SAFETY: as above.
                    bench.iter(|| unsafe { hand::fields(black_box(&src), root, black_box(&mut b)) })
                });
                g.bench_function(BenchmarkId::new(format!("{name}+force"), n), |bench| {
                    bench.iter(|| {
                        // SAFETY: as above.
                        unsafe {
                            hand::fields_and_forces(
                                black_box(&src),
                                root,
                                black_box(&mut b),
                                black_box(&mut f),
                            )
                        }
                    })
                });
            }
        }
    }
    g.finish();
}

criterion_group!(benches, direct_avx2);
criterion_main!(benches);
