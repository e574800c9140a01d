//! Speed, accuracy and memory of the fast multipole method ([`FastMultipole`]) against the
//! direct sum, on a random suspension of 1 um spheres at volume fraction 0.3.
//!
//! ```text
//! cargo run --release --example tree_accuracy            # N = 1e3 .. 1e6 (a few minutes)
//! cargo run --release --example tree_accuracy -- --quick # N <= 1e5
//! cargo run --release --example tree_accuracy -- --calibrate  # error vs order, all scenes
//! cargo run --release --features rayon --example tree_accuracy -- --threads 100000 1e-5 [LEAF]
//! cargo run --release --features rayon --example tree_accuracy -- --prepared 100000 1e-5 1 2
//! ```
//!
//! `--prepared N EPS [THREADS...]` times the operator prepared once per geometry against
//! the unprepared one (memory budget 0), at each thread count given (default 1).
//!
//! `--threads N EPS` times `fields` and `fields_and_forces` serially and on 2 threads
//! (`FastMultipole::with_threads`) and checks that the results agree bit for bit.
//!
//! For each $N$ and requested accuracy it prints the time of one field evaluation with the
//! tree reused (as in the self-consistent solve): the minimum wall time over repeated calls
//! and the mean CPU time of this thread (`/proc/thread-self/schedstat`, tick resolution),
//! in total and per particle; the time of the first call (tree build, fields and forces);
//! the field and force errors against the direct sum; the operator's own memory per
//! particle ([`FastMultipole::memory_bytes`]) and the peak resident memory of the whole
//! process (`VmHWM`, including this program's scenes and reference data). For
//! $N > 2\cdot10^4$ the direct sum is evaluated on 400 random target particles only.
//! Errors: $e_2$ is the RMS-relative error $\|\Delta\|_2/\|B\|_2$ over the targets,
//! $e_{\max}$ the largest per-particle error divided by the RMS field.

use std::time::Instant;

use mrfluid::dipole::{dipole_field, dipole_force};
use mrfluid::neighbour::CellGrid;
use mrfluid::rng::Rng;
use mrfluid::{glam::DVec3, DirectSum, FastMultipole, FieldOperator};

/// Points of a box from the crate's seeded generator (the same scenes on every platform).
trait InBox {
    fn in_box(&mut self, size: DVec3) -> DVec3;
}

impl InBox for Rng {
    fn in_box(&mut self, size: DVec3) -> DVec3 {
        DVec3::new(self.uniform(), self.uniform(), self.uniform()) * size
    }
}

const DIAMETER: f64 = 1e-6;

/// Random sequential addition of `n` non-overlapping spheres of diameter `d` in the box
/// `[0, size)`, with a [`CellGrid`] (walled, cells at least `d` wide) for the overlap test.
fn rsa(n: usize, size: DVec3, d: f64, rng: &mut Rng) -> Vec<DVec3> {
    let mut grid = CellGrid::new(DVec3::ZERO, size, [false; 3], d).expect("a positive box");
    let mut pts: Vec<DVec3> = Vec::with_capacity(n);
    while pts.len() < n {
        let p = rng.in_box(size);
        if !grid.near(p).any(|j| (pts[j] - p).length_squared() < d * d) {
            grid.insert(pts.len(), p);
            pts.push(p);
        }
    }
    pts
}

/// Suspension at volume fraction `phi` in a cube.
fn suspension(n: usize, phi: f64, rng: &mut Rng) -> Vec<DVec3> {
    let v = std::f64::consts::PI / 6.0 * DIAMETER.powi(3);
    let side = (n as f64 * v / phi).cbrt();
    rsa(n, DVec3::splat(side), DIAMETER, rng)
}

/// Touching chains of 25 spheres along z on a square lattice of spacing 3 d.
fn chains(n: usize) -> Vec<DVec3> {
    let per = 25;
    let nch = n.div_ceil(per);
    let side = (nch as f64).sqrt().ceil() as usize;
    (0..nch * per)
        .take(n)
        .map(|k| {
            let (c, s) = (k / per, k % per);
            DIAMETER * DVec3::new(3.0 * (c % side) as f64, 3.0 * (c / side) as f64, s as f64)
        })
        .collect()
}

/// A dense bundle: touching chains on a square lattice of spacing d, alternate chains
/// shifted by d/2 along z (body-centred tetragonal).
fn bundle(n: usize) -> Vec<DVec3> {
    let per = 20;
    let nch = n.div_ceil(per);
    let side = (nch as f64).sqrt().ceil() as usize;
    (0..nch * per)
        .take(n)
        .map(|k| {
            let (c, s) = (k / per, k % per);
            let (i, j) = (c % side, c / side);
            let shift = if (i + j) % 2 == 0 { 0.0 } else { 0.5 };
            DIAMETER * DVec3::new(i as f64, j as f64, s as f64 + shift)
        })
        .collect()
}

/// A slab 75 um thick (z), `width` wide in x and y, filled at random.
fn slab(n: usize, width: f64, rng: &mut Rng) -> Vec<DVec3> {
    rsa(n, DVec3::new(width, width, 75e-6), DIAMETER, rng)
}

/// A suspension cluster plus three particles 1e3, 3e3 and 1e4 diameters away.
fn outliers(n: usize, rng: &mut Rng) -> Vec<DVec3> {
    let mut p = suspension(n - 3, 0.3, rng);
    p.push(DVec3::new(1e3, 0.0, 0.0) * DIAMETER);
    p.push(DVec3::new(0.0, -3e3, 1e3) * DIAMETER);
    p.push(DVec3::new(-6e3, 6e3, -5e3) * DIAMETER);
    p
}

/// Moments of saturated-ish spheres along z [A m^2], magnitude within +-20 % and a random
/// tilt up to ~0.1 rad; `random_axes` gives isotropic random directions instead.
fn moments(n: usize, random_axes: bool, rng: &mut Rng) -> Vec<DVec3> {
    let m0 = 7.1e-13; // Ms V of a 1 um iron sphere
    (0..n)
        .map(|_| {
            if random_axes {
                loop {
                    let v = rng.in_box(DVec3::splat(2.0)) - DVec3::ONE;
                    if v.length_squared() <= 1.0 && v.length_squared() > 1e-4 {
                        return m0 * v.normalize();
                    }
                }
            }
            let t = 0.1 * (rng.in_box(DVec3::splat(2.0)) - DVec3::ONE);
            m0 * (0.8 + 0.4 * rng.uniform()) * DVec3::new(t.x, t.y, 1.0).normalize()
        })
        .collect()
}

fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn peak_rss_kib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM"))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        })
        .unwrap_or(f64::NAN)
}

/// Direct field and force at the `targets` only.
fn direct_subset(pos: &[DVec3], mom: &[DVec3], targets: &[usize]) -> (Vec<DVec3>, Vec<DVec3>) {
    targets
        .iter()
        .map(|&i| {
            let (mut b, mut f) = (DVec3::ZERO, DVec3::ZERO);
            for j in 0..pos.len() {
                let r = pos[i] - pos[j];
                if r.length_squared() > 0.0 {
                    b += dipole_field(r, mom[j]);
                    f += dipole_force(r, mom[i], mom[j]);
                }
            }
            (b, f)
        })
        .unzip()
}

/// ($e_2$, $e_{\max}$) of `got` against `reference`.
fn errors(got: &[DVec3], reference: &[DVec3]) -> (f64, f64) {
    let e2: f64 = got
        .iter()
        .zip(reference)
        .map(|(a, b)| (*a - *b).length_squared())
        .sum();
    let n2: f64 = reference.iter().map(|b| b.length_squared()).sum();
    let emax = got
        .iter()
        .zip(reference)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    (
        (e2 / n2).sqrt(),
        emax / (n2 / reference.len() as f64).sqrt(),
    )
}

/// Reference fields and forces: all particles (direct sum) or a random subset.
struct Reference {
    targets: Vec<usize>,
    b: Vec<DVec3>,
    f: Vec<DVec3>,
}

fn reference(pos: &[DVec3], mom: &[DVec3], rng: &mut Rng) -> Reference {
    let n = pos.len();
    if n <= 20_000 {
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        DirectSum::new().fields_and_forces(pos, mom, &mut b, &mut f);
        Reference {
            targets: (0..n).collect(),
            b,
            f,
        }
    } else {
        let targets: Vec<usize> = (0..400)
            .map(|_| (rng.uniform() * n as f64) as usize)
            .collect();
        let (b, f) = direct_subset(pos, mom, &targets);
        Reference { targets, b, f }
    }
}

fn pick(v: &[DVec3], idx: &[usize]) -> Vec<DVec3> {
    idx.iter().map(|&i| v[i]).collect()
}

/// Repeats `f` until at least 0.3 s (and 2 calls) have passed; returns (minimum wall
/// time, mean CPU time) per call \[s\].
fn timed(mut f: impl FnMut()) -> (f64, f64) {
    let (mut best, mut calls) = (f64::INFINITY, 0);
    let (start, cpu0) = (Instant::now(), cpu_seconds());
    while calls < 2 || start.elapsed().as_secs_f64() < 0.3 {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
        calls += 1;
    }
    (best, (cpu_seconds() - cpu0) / calls as f64)
}

fn table(sizes: &[usize], accuracies: &[f64]) {
    println!(
        "{:>8} {:>6} {:>3} | {:>10} {:>8} {:>8} | {:>10} {:>8} | {:>8} {:>8} {:>8} {:>8} | {:>7} {:>8}",
        "N",
        "eps",
        "p",
        "field [s]",
        "us/part",
        "cpu us/p",
        "build+fF",
        "us/part",
        "e2(B)",
        "emax(B)",
        "e2(F)",
        "emax(F)",
        "B/part",
        "RSS [MB]"
    );
    let mut rng = Rng::new(0x9e37_79b9_7f4a_7c15);
    for &n in sizes {
        let pos = suspension(n, 0.3, &mut rng);
        let mom = moments(n, false, &mut rng);
        let r = reference(&pos, &mom, &mut rng);
        let mut b = vec![DVec3::ZERO; n];
        let mut f = vec![DVec3::ZERO; n];
        for &eps in accuracies {
            let mut fmm = FastMultipole::new(eps).expect("accuracy in range");
            // first call: tree build + fields + forces
            let t = Instant::now();
            fmm.fields_and_forces(&pos, &mom, &mut b, &mut f);
            let t_ff = t.elapsed().as_secs_f64();
            let (eb2, ebm) = errors(&pick(&b, &r.targets), &r.b);
            let (ef2, efm) = errors(&pick(&f, &r.targets), &r.f);
            // fields only, tree reused (as in the self-consistent solve)
            let (wall, cpu) = timed(|| fmm.fields(&pos, &mom, &mut b));
            let us = |t: f64| t / n as f64 * 1e6;
            println!(
                "{:>8} {:>6.0e} {:>3} | {:>10.4} {:>8.2} {:>8.2} | {:>10.4} {:>8.2} | {:>8.1e} {:>8.1e} {:>8.1e} {:>8.1e} | {:>7.0} {:>8.0}",
                n,
                eps,
                fmm.order(),
                wall,
                us(wall),
                us(cpu),
                t_ff,
                us(t_ff),
                eb2,
                ebm,
                ef2,
                efm,
                fmm.memory_bytes() as f64 / n as f64,
                peak_rss_kib() / 1024.0
            );
        }
    }
}

fn calibrate(n: usize) {
    let mut rng = Rng::new(7);
    let theta: f64 = std::env::var("THETA").map_or(0.7, |v| v.parse().unwrap_or(0.7));
    let leaf: usize = std::env::var("LEAF").map_or(32, |v| v.parse().unwrap_or(32));
    let scenes: Vec<(&str, Vec<DVec3>, bool)> = vec![
        ("suspension", suspension(n, 0.3, &mut rng), false),
        ("suspension/random axes", suspension(n, 0.3, &mut rng), true),
        ("chains", chains(n), false),
        ("bundle", bundle(n), false),
        ("slab 75um x 400um", slab(n, 400e-6, &mut rng), false),
        ("outliers", outliers(n, &mut rng), false),
    ];
    println!("theta {theta}, leaf {leaf}, N {n}");
    for (name, pos, random_axes) in scenes {
        let mom = moments(pos.len(), random_axes, &mut rng);
        let r = reference(&pos, &mom, &mut rng);
        let orders: Vec<usize> = std::env::var("ORDERS")
            .map_or(vec![4, 6, 8, 10, 12, 14, 16, 18], |v| {
                v.split(",").filter_map(|x| x.parse().ok()).collect()
            });
        for &p in &orders {
            let mut fmm = FastMultipole::with_parameters(p, theta, leaf).expect("parameters");
            let (mut b, mut f) = (vec![DVec3::ZERO; pos.len()], vec![DVec3::ZERO; pos.len()]);
            fmm.fields_and_forces(&pos, &mom, &mut b, &mut f);
            let (eb2, ebm) = errors(&pick(&b, &r.targets), &r.b);
            let (ef2, efm) = errors(&pick(&f, &r.targets), &r.f);
            println!(
                "{name:>24} p {p:>2}: e2(B) {eb2:.2e} emax(B) {ebm:.2e} e2(F) {ef2:.2e} emax(F) {efm:.2e}"
            );
        }
    }
}

/// Times field evaluations at explicit parameters (no direct sum): `--time N p theta leaf`.
fn time_parameters(n: usize, p: usize, theta: f64, leaf: usize) {
    let mut rng = Rng::new(11);
    let pos = suspension(n, 0.3, &mut rng);
    let mom = moments(n, false, &mut rng);
    let mut fmm = FastMultipole::with_parameters(p, theta, leaf).expect("parameters");
    let mut b = vec![DVec3::ZERO; n];
    let t = cpu_seconds();
    fmm.fields(&pos, &mom, &mut b);
    let t_build = cpu_seconds() - t;
    let reps = 5;
    let mut t_b = f64::INFINITY;
    for _ in 0..reps {
        let t = cpu_seconds();
        fmm.fields(&pos, &mom, &mut b);
        t_b = t_b.min(cpu_seconds() - t);
    }
    println!(
        "N {n} p {p} theta {theta} leaf {leaf}: first call {t_build:.3} s, field {t_b:.4} s = {:.2} us/particle; {:?}; {:.0} B/particle",
        t_b / n as f64 * 1e6,
        fmm.stats(),
        fmm.memory_bytes() as f64 / n as f64
    );
}

/// Wall time per call of `fields` and `fields_and_forces` (tree reused) at `n` particles
/// and accuracy `eps`, serial and split over 2 threads (feature `rayon`), and whether the
/// results agree bit for bit.
#[cfg(feature = "rayon")]
fn time_threads(n: usize, eps: f64, leaf: Option<usize>) {
    let mut rng = Rng::new(11);
    let pos = suspension(n, 0.3, &mut rng);
    let mom = moments(n, false, &mut rng);
    let mut out = Vec::new();
    for threads in [1, 2] {
        let mut fmm = FastMultipole::new(eps).expect("accuracy in range");
        if let Some(leaf) = leaf {
            fmm = FastMultipole::with_parameters(fmm.order(), fmm.theta(), leaf)
                .expect("leaf size >= 1");
        }
        let mut fmm = fmm.with_threads(threads);
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        let t = Instant::now();
        fmm.fields(&pos, &mom, &mut b);
        let first = t.elapsed().as_secs_f64();
        let (t_b, _) = timed(|| fmm.fields(&pos, &mom, &mut b));
        let (t_ff, _) = timed(|| fmm.fields_and_forces(&pos, &mom, &mut b, &mut f));
        println!(
            "N {n} eps {eps:.0e} leaf {} threads {threads}: first call (build + fields) {first:.3} s, fields {t_b:.3} s, fields_and_forces {t_ff:.3} s",
            fmm.leaf_size()
        );
        out.push((b, f));
    }
    println!("bitwise identical: {}", out[0] == out[1]);
}

/// The operator prepared once per geometry (`--prepared N EPS [THREADS...]`). Settings,
/// at each thread count: unfused translations without prepared data (the arithmetic of the
/// previous version), fused translations, and fused translations with the prepared
/// near-field data (budget 1 GiB). For each: the first call (tree, lists, prepared data,
/// fields) and a cold sequence of 8 field evaluations at fixed positions (a typical solve
/// from cold); then `ROUNDS` rounds in which every setting evaluates the fields once in turn
/// (the calls of a solve after the first), keeping the fastest wall time and the fastest CPU
/// time of this thread per setting, so that all settings see the same machine load; then
/// `fields_and_forces` (fastest of 2). Also the operator's bytes per particle (prepared part
/// in brackets) and whether the settings give bit-for-bit the same results (fused and
/// unfused separately).
fn time_prepared(n: usize, eps: f64, threads: &[usize]) {
    const ROUNDS: usize = 5;
    let mut rng = Rng::new(11);
    let pos = suspension(n, 0.3, &mut rng);
    let mom = moments(n, false, &mut rng);
    let mut ops = Vec::new();
    for &t in threads {
        for (budget, fused) in [(0, false), (0, true), (1 << 30, true)] {
            let fmm = FastMultipole::new(eps)
                .expect("accuracy in range")
                .with_memory_budget(budget)
                .with_fused_translations(fused);
            #[cfg(feature = "rayon")]
            let fmm = fmm.with_threads(t);
            ops.push((t, budget, fused, fmm));
        }
    }
    let mut b = vec![DVec3::ZERO; n];
    let mut cold = Vec::new();
    for (.., fmm) in ops.iter_mut() {
        let (start, cpu0) = (Instant::now(), cpu_seconds());
        fmm.fields(&pos, &mom, &mut b);
        let first = (start.elapsed().as_secs_f64(), cpu_seconds() - cpu0);
        for _ in 1..8 {
            fmm.fields(&pos, &mom, &mut b);
        }
        cold.push((first, start.elapsed().as_secs_f64()));
    }
    let mut best = vec![(f64::INFINITY, f64::INFINITY); ops.len()];
    for _ in 0..ROUNDS {
        for ((.., fmm), best) in ops.iter_mut().zip(best.iter_mut()) {
            let (start, cpu0) = (Instant::now(), cpu_seconds());
            fmm.fields(&pos, &mom, &mut b);
            best.0 = best.0.min(start.elapsed().as_secs_f64());
            best.1 = best.1.min(cpu_seconds() - cpu0);
        }
    }
    let mut out: [Vec<(Vec<DVec3>, Vec<DVec3>)>; 2] = [Vec::new(), Vec::new()];
    for (k, (t, budget, fused, fmm)) in ops.iter_mut().enumerate() {
        let (mut bb, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        let mut t_ff = f64::INFINITY;
        for _ in 0..2 {
            let start = Instant::now();
            fmm.fields_and_forces(&pos, &mom, &mut bb, &mut f);
            t_ff = t_ff.min(start.elapsed().as_secs_f64());
        }
        let st = fmm.stats();
        let ((first, first_cpu), cold8) = cold[k];
        let (wall, cpu) = best[k];
        println!(
            "N {n} eps {eps:.0e} threads {t} budget {budget} fused {fused}: first call {first:.3} s \
             (CPU {first_cpu:.3} s), cold solve of 8 evaluations {cold8:.3} s; fields {wall:.3} s = \
             {:.2} us/particle wall, CPU of this thread {:.2} us/particle; fields_and_forces \
             {t_ff:.3} s; {:.0} B/particle ({:.0} prepared); rebuilt {}",
            wall / n as f64 * 1e6,
            cpu / n as f64 * 1e6,
            fmm.memory_bytes() as f64 / n as f64,
            st.prepared_bytes as f64 / n as f64,
            st.rebuilt,
        );
        out[usize::from(*fused)].push((bb, f));
    }
    let same = |v: &[(Vec<DVec3>, Vec<DVec3>)]| v.windows(2).all(|w| w[0] == w[1]);
    println!(
        "bitwise identical over threads and budgets: unfused {}, fused {}; peak RSS {:.0} MB",
        same(&out[0]),
        same(&out[1]),
        peak_rss_kib() / 1024.0
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(k) = args.iter().position(|a| a == "--prepared") {
        let v = |i: usize| args.get(k + i).cloned().unwrap_or_default();
        let mut threads: Vec<usize> = args[k + 3.min(args.len() - k)..]
            .iter()
            .filter_map(|a| a.parse().ok())
            .collect();
        if threads.is_empty() || cfg!(not(feature = "rayon")) {
            threads = vec![1];
        }
        time_prepared(
            v(1).parse().unwrap_or(100_000),
            v(2).parse().unwrap_or(1e-5),
            &threads,
        );
        return;
    }
    if let Some(k) = args.iter().position(|a| a == "--time") {
        let v = |i: usize| args.get(k + i).cloned().unwrap_or_default();
        time_parameters(
            v(1).parse().unwrap_or(100_000),
            v(2).parse().unwrap_or(10),
            v(3).parse().unwrap_or(0.5),
            v(4).parse().unwrap_or(32),
        );
        return;
    }
    #[cfg(feature = "rayon")]
    if let Some(k) = args.iter().position(|a| a == "--threads") {
        let v = |i: usize| args.get(k + i).cloned().unwrap_or_default();
        time_threads(
            v(1).parse().unwrap_or(100_000),
            v(2).parse().unwrap_or(1e-5),
            v(3).parse().ok(),
        );
        return;
    }
    if args.iter().any(|a| a == "--calibrate") {
        let n = args
            .iter()
            .find_map(|a| a.strip_prefix("--n=")?.parse().ok())
            .unwrap_or(10_000);
        calibrate(n);
        return;
    }
    let quick = args.iter().any(|a| a == "--quick");
    let sizes: &[usize] = if quick {
        &[1_000, 10_000, 100_000]
    } else {
        &[1_000, 10_000, 100_000, 1_000_000]
    };
    println!("FastMultipole vs direct sum: random suspension, phi = 0.3, 1 um spheres, moments ~z");
    table(sizes, &[1e-3, 1e-5, 1e-7]);
}
