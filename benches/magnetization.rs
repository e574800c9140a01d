//! Criterion benchmarks of the single-particle magnetization laws (paper Eqs. 12-14) and
//! of the isolated-particle solve of Eq. 10, for the paper's carbonyl iron
//! ($\mu_0 M_S = 1.709$ T, $\chi = 5.7$, $\alpha = -1/3$).
//!
//! Group `magnetization`, ids `<law>/<what> <field>`:
//! - `eval`: one `magnetization_and_derivative` call at the inner field $H = B/\mu_0$;
//! - `solve`: one `Material::solve` (Eq. 10) at the applied field $B/\mu_0$, cold start;
//! - `solve warm`: the same with a guess 1 % below the answer (as the previous
//!   self-consistency iterate would be);
//! - `solve sweep`: 256 solves at fields log-spaced over $10^3$-$10^7$ A/m (reported per
//!   element, i.e. per particle).
//!
//! Run briefly with
//! `cargo bench --bench magnetization -- --warm-up-time 1 --measurement-time 3`.

// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mrfluid::{FrohlichKennelly, Langevin, MagnetizationModel, Material, Tanh, MU0};

const MS: f64 = 1.709 / MU0;
const CHI: f64 = 5.7;
const ALPHA: f64 = -1.0 / 3.0;
const FIELDS_T: [f64; 3] = [0.14, 0.42, 1.4];

fn laws() -> Vec<(&'static str, Arc<dyn MagnetizationModel>, Material)> {
    let tanh = Tanh::new(MS, CHI).unwrap();
    let langevin = Langevin::new(MS, CHI).unwrap();
    let fk = FrohlichKennelly::new(MS, CHI).unwrap();
    vec![
        ("tanh", Arc::new(tanh), Material::new(tanh, ALPHA).unwrap()),
        (
            "langevin",
            Arc::new(langevin),
            Material::new(langevin, ALPHA).unwrap(),
        ),
        (
            "frohlich-kennelly",
            Arc::new(fk),
            Material::new(fk, ALPHA).unwrap(),
        ),
        // The same tanh law behind `from_arc`: the solver calls it through the vtable.
        (
            "tanh (dyn)",
            Arc::new(tanh),
            Material::from_arc(Arc::new(tanh), ALPHA).unwrap(),
        ),
    ]
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("magnetization");
    let sweep: Vec<f64> = (0..256)
        .map(|i| 10f64.powf(3.0 + 4.0 * i as f64 / 255.0))
        .collect();
    for (name, law, material) in laws() {
        group.throughput(Throughput::Elements(1));
        for b in FIELDS_T {
            let h = b / MU0;
            if name != "tanh (dyn)" {
                let law = &*law;
                group.bench_with_input(
                    BenchmarkId::new(name, format!("eval {b} T")),
                    &h,
                    |bch, &h| bch.iter(|| law.magnetization_and_derivative(black_box(h))),
                );
            }
            group.bench_with_input(
                BenchmarkId::new(name, format!("solve {b} T")),
                &h,
                |bch, &h| bch.iter(|| material.solve(black_box(h), f64::NAN)),
            );
            // warm start: the guess 1 % off, as from a self-consistency iteration
            let guess = 0.99 * material.magnetization(h);
            group.bench_with_input(
                BenchmarkId::new(name, format!("solve warm {b} T")),
                &(h, guess),
                |bch, &(h, guess)| bch.iter(|| material.solve(black_box(h), black_box(guess))),
            );
        }
        group.throughput(Throughput::Elements(sweep.len() as u64));
        group.bench_with_input(
            BenchmarkId::new(name, "solve sweep 1e3-1e7 A/m"),
            &sweep,
            |bch, sweep| {
                bch.iter(|| {
                    let mut acc = 0.0;
                    for &h in black_box(sweep) {
                        acc += material.solve(h, f64::NAN).magnetization;
                    }
                    acc
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
