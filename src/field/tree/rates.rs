//! Pair-kernel rates, for `docs/performance.md`: the direct sum (`DirectSum::new()`, the
//! best kernel, serial) and the multipole near field alone (the direct sums over the near
//! lists of a built tree, in the instruction set the passes run with), each field-only and
//! field + force. Not a test of correctness: ignored by default, run with
//!
//! `cargo test --release --lib rates -- --ignored --nocapture`
//!
//! (`RATES_ROUNDS`, default 5; `RATES_ONLY=direct` or `near` or `fmm` runs one part, and
//! `direct` adds the AVX2 kernel where it is not the best one). The
//! `fmm` lines time whole evaluations (`fields`, `fields_and_forces` at accuracy 1e-5, tree
//! kept) and count particles, not pairs. Rates are ordered pairs $(i, j)$ per second: $N(N-1)$ per
//! direct evaluation, twice the unordered near pairs per near-field pass (each unordered
//! pair gives both particles their terms from one inverse distance). Per round each case
//! is timed `REPS` times and the median kept (and, in the `best` lines, the fastest); the
//! line printed per case holds every round's value, then their median.

use std::time::Instant;

use glam::DVec3;

use super::dispatch::Simd;
use super::FastMultipole;
use crate::field::{DirectSum, FieldOperator, Kernel};

const REPS: usize = 11;

/// Seeded scene: `n` points uniform in a cube at about 2 um spacing, moments of random
/// direction near saturation of a 1 um iron sphere (the scene of `benches/field.rs`, drawn
/// with the crate's generator).
fn scene(n: usize) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut rng = crate::rng::Rng::new(0x1234_5678_9ABC_DEF0u64 ^ n as u64);
    let half = 1e-6 * (n as f64).cbrt();
    let pos: Vec<DVec3> = (0..n)
        .map(|_| {
            half * DVec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            )
        })
        .collect();
    let mom: Vec<DVec3> = (0..n).map(|_| 7e-13 * rng.unit_vector()).collect();
    (pos, mom)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median and fastest seconds of `REPS` runs of `f`.
fn time(mut f: impl FnMut()) -> (f64, f64) {
    f();
    let t: Vec<f64> = (0..REPS)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    (
        median(t.clone()),
        t.iter().copied().fold(f64::INFINITY, f64::min),
    )
}

/// One near-field pass over the lists of `fmm`'s tree, accumulators zeroed first.
fn near_pass(fmm: &mut FastMultipole, mom: &[DVec3], forces: bool) {
    fmm.soa.set_moments(mom, &fmm.tree.perm, forces);
    #[inline(always)]
    fn run(fmm: &mut FastMultipole, forces: bool) {
        let (_, near) = fmm.jobs();
        if forces {
            near.run::<true>();
        } else {
            near.run::<false>();
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2(fmm: &mut FastMultipole, forces: bool) {
        run(fmm, forces);
    }
    match fmm.simd {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Simd::Avx2` comes from `Simd::detect`, which checked for AVX2.
        Simd::Avx2 | Simd::Avx2Fma => unsafe { run_avx2(fmm, forces) },
        _ => run(fmm, forces),
    }
}

/// Ordered pairs of one near-field pass.
fn near_pairs(fmm: &FastMultipole) -> f64 {
    let cells = &fmm.tree.cells;
    let len = |c: u32| (cells[c as usize].hi - cells[c as usize].lo) as f64;
    let own: f64 = fmm.p2p_self.iter().map(|&a| len(a) * (len(a) - 1.0)).sum();
    let pairs: f64 = fmm.p2p.iter().map(|&[a, b]| 2.0 * len(a) * len(b)).sum();
    own + pairs
}

#[test]
#[ignore = "a measurement, not a test: run with --ignored --nocapture"]
fn rates() {
    let rounds: usize = std::env::var("RATES_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let only = std::env::var("RATES_ONLY").unwrap_or_default();
    let part = |p: &str| only.is_empty() || only == p;
    let mut rows: Vec<(String, f64, Vec<f64>)> = Vec::new();
    let mut record = |name: String, pairs: f64, (med, best): (f64, f64)| {
        for (name, secs) in [(name.clone(), med), (format!("{name} best"), best)] {
            match rows.iter_mut().find(|r| r.0 == name) {
                Some(r) => r.2.push(pairs / secs),
                None => rows.push((name, pairs, vec![pairs / secs])),
            }
        }
    };
    for _ in 0..rounds {
        for n in [1_000usize, 10_000] {
            if !part("direct") {
                break;
            }
            let (pos, mom) = scene(n);
            let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            let pairs = (n * (n - 1)) as f64;
            let mut ops = vec![DirectSum::new()];
            // the AVX2 kernel too where it is not the best one (`RATES_ONLY=direct`)
            match DirectSum::with_kernel(Kernel::Avx2) {
                Ok(op) if op.kernel() != ops[0].kernel() && !only.is_empty() => ops.push(op),
                _ => {}
            }
            for op in &mut ops {
                let t = time(|| op.fields(&pos, &mom, &mut b));
                record(format!("direct {} field N={n}", op.kernel()), pairs, t);
                let t = time(|| op.fields_and_forces(&pos, &mom, &mut b, &mut f));
                record(
                    format!("direct {} field+force N={n}", op.kernel()),
                    pairs,
                    t,
                );
            }
        }
        for n in [20_000usize, 100_000] {
            if !part("near") && !part("fmm") {
                break;
            }
            let (pos, mom) = scene(n);
            let mut b = vec![DVec3::ZERO; n];
            let mut f = vec![DVec3::ZERO; n];
            let mut fmm = FastMultipole::new(1e-5).expect("valid accuracy");
            fmm.fields(&pos, &mom, &mut b);
            if part("fmm") {
                let t = time(|| fmm.fields(&pos, &mom, &mut b));
                record(format!("fmm 1e-5 fields N={n}"), n as f64, t);
                let t = time(|| fmm.fields_and_forces(&pos, &mom, &mut b, &mut f));
                record(format!("fmm 1e-5 fields+forces N={n}"), n as f64, t);
            }
            if !part("near") {
                continue;
            }
            let pairs = near_pairs(&fmm);
            let t = time(|| near_pass(&mut fmm, &mom, false));
            record(format!("near {:?} field N={n}", fmm.simd), pairs, t);
            let t = time(|| near_pass(&mut fmm, &mom, true));
            record(format!("near {:?} field+force N={n}", fmm.simd), pairs, t);
        }
    }
    for (name, pairs, r) in rows {
        let list: Vec<String> = r.iter().map(|x| format!("{x:.3e}")).collect();
        println!(
            "RATE | {name} | pairs {pairs:.3e} | rounds {} | median {:.3e}",
            list.join(" "),
            median(r.clone())
        );
    }
}
