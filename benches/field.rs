//! Direct dipole field sums (`DirectSum`, paper Eqs. 7-8) and field + force sums
//! (Eqs. 3-4), per kernel, for N = 1e3 and 1e4 magnetic particles.
//!
//! Throughput is in particles (targets); one evaluation is N(N-1) ordered pair
//! interactions. Method names: the kernel (`scalar`, `portable`, `avx2`, `avx512`,
//! `auto`), `parallel` (auto kernel, one part per thread of the rayon pool, feature
//! `rayon`), and a `+force` suffix for `fields_and_forces`.
//!
//! Quick run: `cargo bench --bench field --all-features -- --warm-up-time 1 --measurement-time 3`

// `criterion_group!` generates an undocumented `pub fn`.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mrfluid::field::Kernel;
use mrfluid::glam::DVec3;
use mrfluid::{DirectSum, FastMultipole, FieldOperator};

#[path = "support/scene.rs"]
mod scene;
use scene::scene;

fn operators() -> Vec<(&'static str, DirectSum)> {
    let mut ops = vec![("scalar", DirectSum::scalar())];
    for k in [Kernel::Portable, Kernel::Avx2, Kernel::Avx512] {
        if let Ok(op) = DirectSum::with_kernel(k) {
            ops.push((k.name(), op));
        }
    }
    ops.push(("auto", DirectSum::new()));
    #[cfg(feature = "rayon")]
    ops.push(("parallel", DirectSum::new().with_threads(0)));
    ops
}

fn field(c: &mut Criterion) {
    let mut g = c.benchmark_group("field");
    for n in [1_000usize, 10_000] {
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(if n >= 10_000 { 10 } else { 20 });
        let (pos, mom) = scene(n);
        let mut b = vec![DVec3::ZERO; n];
        let mut f = vec![DVec3::ZERO; n];
        let mut ops: Vec<(String, Box<dyn FieldOperator>)> = operators()
            .into_iter()
            .map(|(name, op)| (name.to_string(), Box::new(op) as Box<dyn FieldOperator>))
            .collect();
        for acc in [1e-3, 1e-5, 1e-7] {
            let op = FastMultipole::new(acc).expect("valid accuracy");
            ops.push((format!("fmm-{acc:.0e}"), Box::new(op)));
        }
        for (name, mut op) in ops {
            let name = name.as_str();
            g.bench_function(BenchmarkId::new(name, n), |bench| {
                bench.iter(|| op.fields(black_box(&pos), black_box(&mom), black_box(&mut b)))
            });
            g.bench_function(BenchmarkId::new(format!("{name}+force"), n), |bench| {
                bench.iter(|| {
                    op.fields_and_forces(
                        black_box(&pos),
                        black_box(&mom),
                        black_box(&mut b),
                        black_box(&mut f),
                    )
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, field);
criterion_main!(benches);
