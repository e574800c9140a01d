//! The lattice-sum virial of the periodic dipole sums (`FieldOperator::lattice_virial`, the
//! in-plane magnetic stress of `System::stress` under the slab and pole boundaries) against
//! one field + force evaluation of the same operator on the same particles, side by side:
//! their ratio is the cost of the stress query's magnetic in-plane block in evaluations.
//!
//! Scene: a simple cubic lattice of spacing 2.4 R (phi = 0.30, R = 0.5 um) with a jitter
//! of 0.1 R, moments 1e-13 A m^2 near z; N = 1000 and 8000; the mesh sums at accuracy
//! 1e-5, one thread.
//!
//! Run: `cargo bench --bench stress --all-features -- --warm-up-time 1 --measurement-time 5`

// `criterion_group!` generates an undocumented `pub fn`.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use mrfluid::field::periodic::{PeriodicSum, Periodicity};
use mrfluid::glam::DVec3;
use mrfluid::rng::Rng;
use mrfluid::FieldOperator;

const R: f64 = 0.5e-6;

/// k x k x k lattice sites in a slab cell of side 2.4 R k, jittered.
fn lattice(k: usize) -> (Vec<DVec3>, Vec<DVec3>, f64) {
    let a = 2.4 * R;
    let mut rng = Rng::new(7);
    let mut pos = Vec::new();
    let mut mom = Vec::new();
    for i in 0..k {
        for j in 0..k {
            for l in 0..k {
                let jitter = DVec3::new(
                    rng.uniform() - 0.5,
                    rng.uniform() - 0.5,
                    rng.uniform() - 0.5,
                );
                pos.push(
                    a * DVec3::new(i as f64 + 0.5, j as f64 + 0.5, l as f64 + 0.5)
                        + 0.2 * R * jitter,
                );
                mom.push(
                    1e-13
                        * DVec3::new(
                            0.2 * (rng.uniform() - 0.5),
                            0.2 * (rng.uniform() - 0.5),
                            1.0,
                        ),
                );
            }
        }
    }
    (pos, mom, a * k as f64)
}

fn stress(c: &mut Criterion) {
    let mut g = c.benchmark_group("stress");
    g.sample_size(10);
    for k in [10usize, 20] {
        let (pos, mom, l) = lattice(k);
        let n = pos.len();
        let mut b = vec![DVec3::ZERO; n];
        let mut f = vec![DVec3::ZERO; n];
        for (name, geometry) in [
            (
                "slab-pme",
                Periodicity::Slab {
                    lx: l,
                    ly: l,
                    z_lo: 0.0,
                    z_hi: l,
                },
            ),
            (
                "poles-pme",
                Periodicity::Poles {
                    lx: l,
                    ly: l,
                    z_lo: 0.0,
                    z_hi: l,
                },
            ),
        ] {
            let mut op = PeriodicSum::new(geometry, 1e-5).expect("valid accuracy");
            g.bench_function(
                BenchmarkId::new(format!("{name}/fields+forces"), n),
                |bench| {
                    bench.iter(|| {
                        op.fields_and_forces(black_box(&pos), black_box(&mom), &mut b, &mut f)
                    })
                },
            );
            g.bench_function(
                BenchmarkId::new(format!("{name}/lattice_virial"), n),
                |bench| bench.iter(|| op.lattice_virial(black_box(&pos), black_box(&mom))),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, stress);
criterion_main!(benches);
