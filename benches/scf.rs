//! Criterion group `scf`: the self-consistent moment solve (default Anderson, scalar direct
//! field sum) for random suspensions at phi = 0.3, tanh law chi_mat = 5.7, mu0 H = 0.14 T.
//!
//! - `cold/N`: from zero moments (the paper's step 1), as after `reset_moments`.
//! - `warm/N`: from the solution at a field 1 % away (the applied field alternates between
//!   0.14 T and 0.1414 T), as in a magnetization-curve sweep or a DEM step.
//!
//! N = 1000 by default; set `MRFLUID_BENCH_LARGE=1` to add N = 10 000 (each field
//! evaluation is then about half a second). Field evaluations per solve are printed to
//! stderr once per case. Short runs:
//! `cargo bench --bench scf -- --warm-up-time 1 --measurement-time 3`.

// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mrfluid::glam::DVec3;
use mrfluid::System;

#[path = "../tests/common/mod.rs"]
mod common;

use common::{iron, jittered_lattice, Rng, A};

const B_LOW: f64 = 0.14;
const B_HIGH: f64 = 0.1414;

fn suspension(n: usize) -> System {
    let mut rng = Rng::new(2024);
    let pos = jittered_lattice(n, A, 0.3, &mut rng);
    System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, B_LOW))
        .build()
        .expect("valid benchmark scene")
}

fn sizes() -> Vec<usize> {
    let mut n = vec![1000];
    if std::env::var("MRFLUID_BENCH_LARGE").is_ok_and(|v| v == "1") {
        n.push(10_000);
    }
    n
}

fn bench_scf(c: &mut Criterion) {
    let mut group = c.benchmark_group("scf");
    group.sample_size(10);
    for n in sizes() {
        group.throughput(Throughput::Elements(n as u64));
        let mut sys = suspension(n);

        // Cold: zero moments, then solve.
        let cold = sys.solve_moments().expect("cold solve");
        eprintln!(
            "scf cold/{n}: {} field evaluations, {} iterations, residual {:.1e}",
            cold.field_evaluations, cold.iterations, cold.residual
        );
        group.bench_with_input(BenchmarkId::new("cold", n), &n, |b, _| {
            b.iter(|| {
                sys.reset_moments();
                black_box(sys.solve_moments().expect("cold solve"))
            })
        });

        // Warm: alternate between two nearby fields, each solve starting from the other.
        sys.set_applied_field(DVec3::new(0.0, 0.0, B_LOW)).unwrap();
        sys.solve_moments().expect("solve");
        sys.set_applied_field(DVec3::new(0.0, 0.0, B_HIGH)).unwrap();
        let warm = sys.solve_moments().expect("warm solve");
        eprintln!(
            "scf warm/{n}: {} field evaluations, {} iterations, residual {:.1e}",
            warm.field_evaluations, warm.iterations, warm.residual
        );
        let mut high = false;
        group.bench_with_input(BenchmarkId::new("warm", n), &n, |b, _| {
            b.iter(|| {
                let bz = if high { B_HIGH } else { B_LOW };
                high = !high;
                sys.set_applied_field(DVec3::new(0.0, 0.0, bz)).unwrap();
                black_box(sys.solve_moments().expect("warm solve"))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_scf);
criterion_main!(benches);
