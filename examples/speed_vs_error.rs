//! Speed against error: every field method and solver setting, timed side by side in one
//! run, with its measured error.
//!
//! ```text
//! cargo run --release --all-features --example speed_vs_error            # N up to 1e5
//! cargo run --release --all-features --example speed_vs_error -- --quick  # N up to 1e4
//! cargo run --release --all-features --example speed_vs_error -- --large  # adds N = 1e6
//! cargo run --release --all-features --example speed_vs_error -- --dem [ACC TOL STEPS ROUNDS [open|slab|poles]]  # DEM at 1e5
//! cargo run --release --all-features --example speed_vs_error -- --periodic [N ...]  # slab and poles
//! ```
//! `--periodic` times the laterally periodic sums (`PeriodicSum`: slab and ideal poles) on a
//! random suspension at phi = 0.3 in a slab 20 um thick (default N = 1e4 and 1e5), at
//! requested accuracies 1e-3, 1e-5 and 1e-7, against a reference: the exact Ewald sum
//! (`PeriodicSum::reference`) up to N = 2000, above it the particle-mesh sum at 1e-10
//! (itself checked against the exact sum in `tests/field_periodic.rs`). The open fast
//! multipole method at 1e-5 on the same particles is timed beside them. Cold call (with the
//! preparation) and warm call (positions unchanged, as inside a solve) are both reported.
//! `--dem` prints the moment-solve cost of 100 DEM steps at $N = 1000$ (as the default
//! mode does) and times DEM steps at $N = 10^5$ (defaults: fast multipole method at
//! $10^{-5}$, Anderson at $10^{-6}$, 4 steps after a cold one, 3 rounds), serial and with
//! the far and near fields on two threads (`SystemBuilder::threads`), alternating the two
//! settings so that both see the same machine load.
//! Writes `out/speed_vs_error.csv` (field methods), `out/speed_vs_error_solvers.csv` and
//! SVG plots of time against error, and prints both tables.
//!
//! Field error: for each target particle $i$, $\lvert\mathbf B_i - \mathbf B_i^\mathrm{ref}\rvert$
//! over the RMS reference field, reported as the RMS and the maximum over the targets; the
//! reference is the scalar direct sum (over a random subset of 400 targets when $N > 2\cdot
//! 10^4$). Solver error: $\max_i\lvert\mathbf m_i - \mathbf m_i^\mathrm{ref}\rvert/\max_i\lvert
//! \mathbf m_i^\mathrm{ref}\rvert$ against Anderson at a relative residual of $10^{-13}$.

use std::error::Error;
use std::path::Path;
use std::time::Instant;

use mrfluid::dipole::dipole_field;
use mrfluid::field::{DirectSum, FieldOperator, Kernel};
use mrfluid::glam::DVec3;
use mrfluid::io::CsvWriter;
use mrfluid::rng::Rng;
use mrfluid::{Anderson, FastMultipole, Material, Picard, SelfConsistentSolver, System, Tanh, MU0};

#[path = "support/cputime.rs"]
mod cputime;
use cputime::cpu_seconds;
#[path = "support/plot.rs"]
mod plot;

const RADIUS: f64 = 0.5e-6;

/// Creates (or truncates) `path` and writes the header of `columns` (name, unit).
fn csv_file(
    path: &Path,
    columns: &[(&str, &str)],
) -> std::io::Result<CsvWriter<std::io::BufWriter<std::fs::File>>> {
    let file = std::fs::File::create(path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
    CsvWriter::new(std::io::BufWriter::new(file), columns)
}

/// Random non-overlapping spheres at volume fraction ~0.3 in a cube (jittered simple cubic
/// lattice: spacing 2R/0.9 phi-scaled, each centre moved by up to 5 % of the gap).
fn suspension(n: usize, seed: u64) -> Vec<DVec3> {
    let phi: f64 = 0.3;
    let v = 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3);
    let spacing = (v / phi).cbrt();
    let side = (n as f64).cbrt().ceil() as usize;
    let jitter = 0.45 * (spacing - 2.0 * RADIUS);
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(n);
    'outer: for i in 0..side {
        for j in 0..side {
            for k in 0..side {
                if out.len() == n {
                    break 'outer;
                }
                let c = DVec3::new(i as f64, j as f64, k as f64) * spacing;
                out.push(
                    c + DVec3::new(
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                    ) * jitter,
                );
            }
        }
    }
    out
}

fn moments(positions: &[DVec3], seed: u64) -> Vec<DVec3> {
    let mut rng = Rng::new(seed);
    let m0 = 3e-13;
    positions
        .iter()
        .map(|_| (DVec3::Z + 0.3 * DVec3::new(rng.normal(), rng.normal(), rng.normal())) * m0)
        .collect()
}

/// Reference fields at `targets` by the plain pair kernel.
fn reference(positions: &[DVec3], m: &[DVec3], targets: &[usize]) -> Vec<DVec3> {
    targets
        .iter()
        .map(|&i| {
            let mut b = DVec3::ZERO;
            for j in 0..positions.len() {
                if j != i {
                    b += dipole_field(positions[i] - positions[j], m[j]);
                }
            }
            b
        })
        .collect()
}

fn errors(fields: &[DVec3], targets: &[usize], refs: &[DVec3]) -> (f64, f64) {
    let rms_ref = (refs.iter().map(|b| b.length_squared()).sum::<f64>() / refs.len() as f64).sqrt();
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    for (k, &i) in targets.iter().enumerate() {
        let e = (fields[i] - refs[k]).length() / rms_ref;
        sum += e * e;
        max = max.max(e);
    }
    ((sum / targets.len() as f64).sqrt(), max)
}

/// Fastest of `reps` timed calls [s] (the machine is shared; the minimum is the stable figure).
fn time_min(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

struct FieldRow {
    method: String,
    n: usize,
    seconds: f64,
    rms_error: f64,
    max_error: f64,
}

fn field_methods(n: usize) -> Vec<(String, Box<dyn FieldOperator>)> {
    let mut v: Vec<(String, Box<dyn FieldOperator>)> = Vec::new();
    if n <= 20_000 {
        v.push(("direct scalar".into(), Box::new(DirectSum::scalar())));
    }
    for k in [Kernel::Avx2, Kernel::Avx512] {
        if let Ok(op) = DirectSum::with_kernel(k) {
            if n <= 200_000 {
                v.push((format!("direct {}", k.name()), Box::new(op)));
            }
        }
    }
    #[cfg(feature = "rayon")]
    if n <= 200_000 {
        v.push((
            "direct auto, 2 threads".into(),
            Box::new(DirectSum::new().with_threads(2)),
        ));
    }
    for acc in [1e-3, 1e-5, 1e-7] {
        if let Ok(op) = FastMultipole::new(acc) {
            v.push((format!("fmm accuracy {acc:.0e}"), Box::new(op)));
        }
    }
    #[cfg(feature = "rayon")]
    if let Ok(op) = FastMultipole::new(1e-5) {
        v.push((
            "fmm accuracy 1e-5, 2 threads".into(),
            Box::new(op.with_threads(2)),
        ));
    }
    v
}

fn run_fields(sizes: &[usize], rows: &mut Vec<FieldRow>) {
    for &n in sizes {
        let pos = suspension(n, 1);
        let m = moments(&pos, 2);
        let targets: Vec<usize> = if n <= 20_000 {
            (0..n).collect()
        } else {
            let mut rng = Rng::new(3);
            (0..400).map(|_| rng.below(n as u64) as usize).collect()
        };
        let refs = reference(&pos, &m, &targets);
        let mut out = vec![DVec3::ZERO; n];
        for (name, mut op) in field_methods(n) {
            let reps = if n <= 10_000 { 3 } else { 1 };
            op.fields(&pos, &m, &mut out); // warm up (scratch, trees)
            let seconds = time_min(reps, || op.fields(&pos, &m, &mut out));
            let (rms_error, max_error) = errors(&out, &targets, &refs);
            println!(
                "  {name:<28} N = {n:>8}: {:>10.4} s  {:>8.3} us/particle  error rms {rms_error:.2e} max {max_error:.2e}",
                seconds,
                1e6 * seconds / n as f64
            );
            rows.push(FieldRow {
                method: name,
                n,
                seconds,
                rms_error,
                max_error,
            });
        }
    }
}

struct SolverRow {
    scene: &'static str,
    method: String,
    evaluations: usize,
    seconds: f64,
    error: f64,
    converged: bool,
}

fn run_solvers(n: usize, rows: &mut Vec<SolverRow>) -> Result<(), Box<dyn Error>> {
    let scenes: [(&'static str, f64, f64); 3] = [
        ("random phi=0.3, chi=5.7, 0.14 T", 5.7, 0.14),
        ("random phi=0.3, chi=100, 1e-4 T", 100.0, 1e-4),
        ("random phi=0.3, chi=5.7, 1.4 T", 5.7, 1.4),
    ];
    let pos = suspension(n, 4);
    for (scene, chi, b) in scenes {
        let material = Material::new(Tanh::new(1.709 / MU0, chi)?, -1.0 / 3.0)?;
        let build = |solver: SelfConsistentSolver| {
            System::builder()
                .magnetic_particles(&pos, RADIUS, material.clone())
                .fluid_volume(1e-15)
                .applied_field(DVec3::new(0.0, 0.0, b))
                .solver(solver)
                .build()
        };
        let mut reference = build(Anderson::new(1e-13, 30, 400)?.into())?;
        reference.solve_moments()?;
        let m_ref = reference.moments().to_vec();
        let scale = m_ref.iter().map(|m| m.length()).fold(0.0, f64::max);
        let mut settings: Vec<(String, SelfConsistentSolver)> = Vec::new();
        for eps in [1e2, 1.0, 1e-2] {
            settings.push((
                format!("picard eps={eps:.0e} A/m"),
                Picard::new(eps, 2000)?.into(),
            ));
        }
        for tol in [1e-4, 1e-6, 1e-8, 1e-10] {
            settings.push((
                format!("anderson tol={tol:.0e}"),
                Anderson::new(tol, 20, 200)?.into(),
            ));
        }
        for (name, solver) in settings {
            let mut sys = build(solver)?;
            let t = Instant::now();
            let result = sys.solve_moments();
            let seconds = t.elapsed().as_secs_f64();
            let (evaluations, converged) = match &result {
                Ok(r) => (r.field_evaluations, true),
                Err(mrfluid::SolveError::NotConverged { report }) => {
                    (report.field_evaluations, false)
                }
                Err(e) => return Err(e.clone().into()),
            };
            let error = if converged {
                sys.moments()
                    .iter()
                    .zip(&m_ref)
                    .map(|(a, b)| (*a - *b).length())
                    .fold(0.0, f64::max)
                    / scale
            } else {
                f64::NAN
            };
            println!(
                "  {scene:<34} {name:<24} {evaluations:>4} evaluations {seconds:>8.3} s  true error {error:.2e}{}",
                if converged { "" } else { "  (did not converge)" }
            );
            rows.push(SolverRow {
                scene,
                method: name,
                evaluations,
                seconds,
                error,
                converged,
            });
        }
    }
    Ok(())
}

/// Mean field evaluations per DEM step (every call of the field operator: the moment solve,
/// and the dipole forces unless the solve's last evaluation delivered them) in the
/// chain-formation scene at phi = 0.3 (overdamped, dipole + Hertz + Stokes,
/// walls, 0.42 T), Anderson at relative residual `tol`, with and without the predictor.
fn dem_moment_cost(
    n: usize,
    steps: u64,
    tol: f64,
    predictor: bool,
) -> Result<(f64, f64), Box<dyn Error>> {
    let (evals, wall, _) = dem_cost(
        n,
        steps,
        tol,
        predictor,
        mrfluid::FieldMethod::Direct,
        1,
        mrfluid::MagneticBoundary::Open,
    )?;
    Ok((evals, wall))
}

/// As [`dem_moment_cost`] with a chosen field method; returns (mean field evaluations per
/// step, wall seconds per step, CPU seconds of the process per step).
fn dem_cost(
    n: usize,
    steps: u64,
    tol: f64,
    predictor: bool,
    method: mrfluid::FieldMethod,
    threads: usize,
    boundary: mrfluid::MagneticBoundary,
) -> Result<(f64, f64, f64), Box<dyn Error>> {
    use mrfluid::{DipoleForce, Hertz, Overdamped, SimBox, Stokes};
    let (r_wall, gap) = (0.5e-6, 10e-6);
    let v = mrfluid::consts::sphere_volume(RADIUS);
    let l = (n as f64 * v / (0.3 * (gap - 2.0 * r_wall))).sqrt();
    let pos = mrfluid::scene::random_suspension(0.3, RADIUS, l, l, r_wall, gap - r_wall, 5)?;
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    let sys = System::builder()
        .magnetic_particles(&pos, RADIUS, iron)
        .applied_field(DVec3::new(0.0, 0.0, 0.42))
        .sim_box(SimBox::slab(l, l, 0.0, gap)?)
        .walls(2.0 * r_wall, r_wall)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(3e7, 0.3)?)
        .drag(Stokes::new(0.1)?)
        .integrator(Overdamped::new())
        .solver(Anderson::new(tol, 20, 200)?)
        .run_parameters(mrfluid::RunParameters {
            moment_predictor: predictor,
            ..Default::default()
        })
        .magnetic_boundary(boundary)
        .field_method(method);
    #[cfg(feature = "rayon")]
    let sys = sys.threads(threads);
    #[cfg(not(feature = "rayon"))]
    assert_eq!(threads, 1, "threads need the rayon feature");
    let mut sys = sys.build()?;
    // First step: cold solve, not counted.
    let dt = 2e-8;
    sys.step(dt)?;
    let mut evals = 0;
    let (t, cpu) = (Instant::now(), cpu_seconds());
    for _ in 0..steps {
        evals += sys.step(dt)?.field_evaluations;
    }
    println!(
        "    (N = {}, magnetic boundary {boundary}: largest contact overlap after the run {:.2e} of the radius)",
        sys.len(),
        sys.contacts().max_relative_overlap
    );
    Ok((
        evals as f64 / steps as f64,
        t.elapsed().as_secs_f64() / steps as f64,
        (cpu_seconds() - cpu) / steps as f64,
    ))
}

/// Moment-solve evaluations per step over `steps` steps of the chain-formation scene at
/// N = 1000, with and without the predictor, at two tolerances.
fn dem_small(steps: u64) -> Result<(), Box<dyn Error>> {
    println!("moments in dynamics (chain-formation scene, phi = 0.3, N = 1000, {steps} steps)");
    for tol in [1e-6, 1e-8] {
        for predictor in [false, true] {
            let (mean, sec) = dem_moment_cost(1000, steps, tol, predictor)?;
            println!(
                "  anderson tol={tol:.0e} predictor {:<3}: {mean:.2} field evaluations per step (moment solve and forces), {:.1} ms per step",
                if predictor { "on" } else { "off" },
                1e3 * sec
            );
        }
    }
    Ok(())
}

/// DEM steps at N = 1e5, phi = 0.3 (fast multipole method at `accuracy`, Anderson at
/// `tol`, predictor on), `steps` steps after a cold first one, serial and on two threads,
/// `rounds` rounds alternating the two.
fn dem_large(
    accuracy: f64,
    tol: f64,
    steps: u64,
    rounds: usize,
    boundary: mrfluid::MagneticBoundary,
) -> Result<(), Box<dyn Error>> {
    let settings: &[usize] = if cfg!(feature = "rayon") {
        &[1, 2]
    } else {
        &[1]
    };
    dem_small(100)?;
    println!("DEM step N = 1e5, phi = 0.3, magnetic boundary {boundary} (open: fmm, periodic: pme) accuracy {accuracy:.0e}, anderson {tol:.0e}, predictor on");
    for round in 0..rounds {
        for &threads in settings {
            let t = Instant::now();
            let (mean, sec, cpu) = dem_cost(
                100_000,
                steps,
                tol,
                true,
                mrfluid::FieldMethod::Fast { accuracy },
                threads,
                boundary,
            )?;
            println!(
                "  round {round}, threads {threads}: {mean:.2} field evaluations per step (moment solve and forces), {sec:.2} s wall, {cpu:.2} s CPU per step over {steps} steps ({:.0} s with set-up and the cold first step)",
                t.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    let large = args.iter().any(|a| a == "--large");
    if let Some(bad) = args
        .iter()
        .take_while(|a| {
            !matches!(
                a.as_str(),
                "--dem"
                    | "--periodic"
                    | "--periodic-cutoff"
                    | "--periodic-scaling"
                    | "--peer-config"
                    | "--peer-balance"
            )
        })
        .find(|a| !matches!(a.as_str(), "--quick" | "--large"))
    {
        eprintln!(
            "unknown argument {bad}; use --quick, --large, --dem, --periodic, --periodic-cutoff \
             or --periodic-scaling"
        );
        std::process::exit(2);
    }
    if let Some(k) = args.iter().position(|a| a == "--peer-balance") {
        let usage = "--peer-balance FILE EPS NEIGHBOURS... (e.g. n1e5.cfg 3e-4 60 90 120)";
        let file = args.get(k + 1).ok_or(usage)?;
        let nums: Vec<f64> = args[k + 2..]
            .iter()
            .map(|a| a.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{usage}: {e}"))?;
        if nums.len() < 2 {
            return Err(usage.into());
        }
        return peer_balance(file, nums[0], &nums[1..]);
    }
    if let Some(k) = args.iter().position(|a| a == "--peer-config") {
        let file = args
            .get(k + 1)
            .ok_or("--peer-config FILE [LAMMPS_FORCES...]")?;
        return peer_config(file, &args[k + 2..]);
    }
    if let Some(k) = args.iter().position(|a| a == "--periodic-scaling") {
        let nums: Vec<f64> = args[k + 1..]
            .iter()
            .map(|a| a.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("--periodic-scaling EPS N...: {e}"))?;
        if nums.len() < 2 {
            return Err("--periodic-scaling EPS N... (e.g. 1e-5 100000 1000000)".into());
        }
        let sizes: Vec<usize> = nums[1..].iter().map(|&n| n as usize).collect();
        return periodic_scaling(nums[0], &sizes);
    }
    if let Some(k) = args.iter().position(|a| a == "--periodic-cutoff") {
        let nums: Vec<f64> = args[k + 1..]
            .iter()
            .map(|a| a.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("--periodic-cutoff N EPS NEIGHBOURS...: {e}"))?;
        if nums.len() < 3 {
            return Err(
                "--periodic-cutoff N EPS NEIGHBOURS... (e.g. 100000 1e-5 120 250 500)".into(),
            );
        }
        return periodic_cutoff(nums[0] as usize, nums[1], &nums[2..]);
    }
    if let Some(k) = args.iter().position(|a| a == "--periodic") {
        let sizes: Vec<usize> = args[k + 1..]
            .iter()
            .map(|a| a.parse::<usize>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("--periodic N ...: {e}"))?;
        return periodic(if sizes.is_empty() {
            vec![10_000, 100_000]
        } else {
            sizes
        });
    }
    if let Some(k) = args.iter().position(|a| a == "--dem") {
        let arg = |i: usize, default: f64| {
            args.get(k + i)
                .map_or(Ok(default), |v| v.parse::<f64>())
                .map_err(|e| format!("--dem ACCURACY TOLERANCE STEPS ROUNDS: {e}"))
        };
        let boundary = match args.get(k + 5).map(String::as_str) {
            None | Some("open") => mrfluid::MagneticBoundary::Open,
            Some("slab") => mrfluid::MagneticBoundary::Slab,
            Some("poles") => mrfluid::MagneticBoundary::Poles,
            Some(other) => {
                return Err(format!("--dem ... BOUNDARY: open, slab or poles, got {other}").into())
            }
        };
        return dem_large(
            arg(1, 1e-5)?,
            arg(2, 1e-6)?,
            arg(3, 4.0)? as u64,
            arg(4, 3.0)? as usize,
            boundary,
        );
    }
    let sizes: Vec<usize> = if quick {
        vec![1_000, 10_000]
    } else if large {
        vec![1_000, 10_000, 100_000, 1_000_000]
    } else {
        vec![1_000, 10_000, 100_000]
    };
    std::fs::create_dir_all("out")?;
    println!("field methods (time per field evaluation, fastest of up to 3 calls; one thread unless stated)");
    let mut field_rows = Vec::new();
    run_fields(&sizes, &mut field_rows);
    println!(
        "solvers (cold start, N = {})",
        if quick { 500 } else { 2000 }
    );
    let mut solver_rows = Vec::new();
    run_solvers(if quick { 500 } else { 2000 }, &mut solver_rows)?;

    dem_small(if quick { 30 } else { 100 })?;
    if large {
        for acc in [1e-5, 1e-7] {
            let t = Instant::now();
            let (mean, sec, _) = dem_cost(
                100_000,
                3,
                1e-6,
                true,
                mrfluid::FieldMethod::Fast { accuracy: acc },
                1,
                mrfluid::MagneticBoundary::Open,
            )?;
            println!(
                "  DEM step N = 1e5, phi = 0.3, fmm accuracy {acc:.0e}, anderson 1e-6, predictor: {mean:.2} field evaluations per step (moment solve and forces), {sec:.2} s per step ({:.0} s in all)",
                t.elapsed().as_secs_f64()
            );
        }
    }
    let mut c = csv_file(
        Path::new("out/speed_vs_error.csv"),
        &[
            ("method", ""),
            ("n", ""),
            ("seconds_per_eval", ""),
            ("us_per_particle", ""),
            ("rms_error", ""),
            ("max_error", ""),
        ],
    )?;
    for r in &field_rows {
        c.write_record(&[
            r.method.clone(),
            r.n.to_string(),
            format!("{:e}", r.seconds),
            format!("{:e}", 1e6 * r.seconds / r.n as f64),
            format!("{:e}", r.rms_error),
            format!("{:e}", r.max_error),
        ])?;
    }
    c.flush()?;
    let mut c = csv_file(
        Path::new("out/speed_vs_error_solvers.csv"),
        &[
            ("scene", ""),
            ("method", ""),
            ("field_evaluations", ""),
            ("seconds", ""),
            ("true_error", ""),
            ("converged", ""),
        ],
    )?;
    for r in &solver_rows {
        c.write_record(&[
            r.scene.to_string(),
            r.method.clone(),
            r.evaluations.to_string(),
            format!("{:e}", r.seconds),
            format!("{:e}", r.error),
            r.converged.to_string(),
        ])?;
    }
    c.flush()?;

    let mut p = plot::Plot::new(
        "Field evaluation: time against error",
        plot::Axis::log("N (particles)"),
        plot::Axis::log("time per evaluation [s]"),
    );
    let mut methods: Vec<&str> = field_rows.iter().map(|r| r.method.as_str()).collect();
    methods.dedup();
    methods.sort();
    methods.dedup();
    for (k, m) in methods.iter().enumerate() {
        let pts: Vec<(f64, f64)> = field_rows
            .iter()
            .filter(|r| r.method == *m)
            .map(|r| (r.n as f64, r.seconds))
            .collect();
        p.push(
            plot::Series::line(m.to_string(), pts)
                .color(k)
                .marker(plot::Marker::Circle),
        );
    }
    p.save_svg(Path::new("out/speed_vs_error_fields.svg"))?;
    let mut p = plot::Plot::new(
        "Self-consistent solvers: cost against true error",
        plot::Axis::log("true error of the moments"),
        plot::Axis::linear("field evaluations"),
    );
    let mut k = 0;
    for scene in [
        "random phi=0.3, chi=5.7, 0.14 T",
        "random phi=0.3, chi=100, 1e-4 T",
        "random phi=0.3, chi=5.7, 1.4 T",
    ] {
        for family in ["picard", "anderson"] {
            let pts: Vec<(f64, f64)> = solver_rows
                .iter()
                .filter(|r| r.scene == scene && r.method.starts_with(family) && r.converged)
                .map(|r| (r.error.max(1e-16), r.evaluations as f64))
                .collect();
            if !pts.is_empty() {
                p.push(
                    plot::Series::line(format!("{family}: {scene}"), pts)
                        .color(k)
                        .marker(plot::Marker::Circle),
                );
            }
            k += 1;
        }
    }
    p.save_svg(Path::new("out/speed_vs_error_solvers.svg"))?;
    println!("wrote out/speed_vs_error.csv, out/speed_vs_error_solvers.csv, out/speed_vs_error_fields.svg, out/speed_vs_error_solvers.svg");
    Ok(())
}

/// A random suspension at phi = 0.3 in a slab of thickness `h` [m] with a square cell sized
/// for `n` spheres; returns the positions and the box.
/// The real-space cut-off against the mesh: one field evaluation of the periodic sums at
/// `n` particles and accuracy `eps` for cut-offs holding `neighbours` particles on average,
/// with errors measured on a 1e4-particle sample of the same scene (same density, so the
/// same parameters per unit length) against `PeriodicSum::new(_, 1e-9)`.
fn periodic_cutoff(n: usize, eps: f64, neighbours: &[f64]) -> Result<(), Box<dyn Error>> {
    use mrfluid::{MagneticBoundary, PeriodicSum, Periodicity};
    let h = 20e-6;
    let n_err = 10_000.min(n);
    let (pos_e, bx_e) = slab_suspension(n_err, h, 1);
    let m_e = moments(&pos_e, 2);
    let (pos, bx) = slab_suspension(n, h, 1);
    let m = moments(&pos, 2);
    println!("periodic sums, one thread, eps {eps:.0e}, slab 20 um, phi 0.3: timings at N = {}, errors at N = {}", pos.len(), pos_e.len());
    println!("  boundary  neighbours  rc [um]   warm [s]  mesh [s] layer [s] target [s]  rms err   max err   mesh, order, layer k");
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let geo_e = Periodicity::for_box(&bx_e, boundary)?.expect("periodic");
        let geo = Periodicity::for_box(&bx, boundary)?.expect("periodic");
        let mut refs = vec![DVec3::ZERO; pos_e.len()];
        PeriodicSum::new(geo_e, 1e-9)?.fields(&pos_e, &m_e, &mut refs);
        let all: Vec<usize> = (0..pos_e.len()).collect();
        let density = pos.len() as f64 / (bx.lengths().x * bx.lengths().y * h);
        for &k in neighbours {
            let rc = (3.0 * k / (4.0 * std::f64::consts::PI * density)).cbrt();
            let mut op_e = PeriodicSum::new(geo_e, eps)?.with_cutoff(rc)?;
            let mut out_e = vec![DVec3::ZERO; pos_e.len()];
            op_e.fields(&pos_e, &m_e, &mut out_e);
            let (rms, max) = errors(&out_e, &all, &refs);
            let mut op = PeriodicSum::new(geo, eps)?.with_cutoff(rc)?;
            let mut out = vec![DVec3::ZERO; pos.len()];
            op.fields(&pos, &m, &mut out);
            let warm = time_min(if pos.len() <= 20_000 { 3 } else { 1 }, || {
                op.fields(&pos, &m, &mut out)
            });
            let split = op.last_times();
            let p = op.parameters().expect("evaluated");
            println!(
                "  {:<8} {k:>10.0} {:>8.2} {warm:>10.3} {:>9.3} {:>9.3} {:>10.3}  {rms:>9.2e} {max:>9.2e}   {:?} p {}, {}",
                format!("{boundary}"),
                rc * 1e6,
                split.reciprocal,
                split.layer_sums,
                split.per_target,
                p.mesh,
                p.order,
                p.layer_wave_vectors
            );
        }
    }
    Ok(())
}

/// The mrfluid side of the LAMMPS comparison (`benches/peers/lammps_dipole.py`): reads a
/// configuration written by its `--generate` (first line `lx ly z_lo z_hi` in m, then
/// `x y z mx my mz` per particle in m and A m²), and times one evaluation of fields and
/// forces after a move (what a DEM step pays; the set-up, the first call, is timed apart)
/// of the fully periodic sum (box height = gap, as LAMMPS's `p p p`) and the slab at several
/// accuracies, one thread. Force errors: RMS over particles of |F - F_ref| over the RMS
/// force, against the same sum at 1e-9. Each LAMMPS force file given (columns fx fy fz in N)
/// is compared with that reference the same way (files with `_slab_` in the name with the slab).
fn peer_config(file: &str, lammps: &[String]) -> Result<(), Box<dyn Error>> {
    use mrfluid::{PeriodicSum, Periodicity};
    let (head, pos, mom) = read_peer_config(file)?;
    let n = pos.len();
    let (lx, ly, z_lo, z_hi) = (head[0], head[1], head[2], head[3]);
    println!(
        "{file}: N = {n}, cell {:.2} x {:.2} x {:.2} um, one thread",
        lx * 1e6,
        ly * 1e6,
        (z_hi - z_lo) * 1e6
    );
    let rms =
        |f: &[DVec3]| (f.iter().map(|v| v.length_squared()).sum::<f64>() / f.len() as f64).sqrt();
    let err = |f: &[DVec3], r: &[DVec3]| {
        let d: Vec<DVec3> = f.iter().zip(r).map(|(a, b)| *a - *b).collect();
        rms(&d) / rms(r)
    };
    let geos = [
        (
            "fully periodic",
            Periodicity::Full {
                lo: DVec3::new(0.0, 0.0, z_lo),
                lengths: DVec3::new(lx, ly, z_hi - z_lo),
            },
        ),
        ("slab", Periodicity::Slab { lx, ly, z_lo, z_hi }),
    ];
    for (name, geo) in geos {
        let mut b = vec![DVec3::ZERO; n];
        let mut f_ref = vec![DVec3::ZERO; n];
        PeriodicSum::new(geo, 1e-9)?.fields_and_forces(&pos, &mom, &mut b, &mut f_ref);
        println!("  {name}: RMS force of the reference {:.3e} N", rms(&f_ref));
        {
            // LAMMPS force files of its slab geometry (`_slab_` in the name) against the
            // slab reference, the others against the fully periodic one.
            let slab_file = |p: &String| p.contains("_slab_");
            for path in lammps.iter().filter(|p| slab_file(p) == (name == "slab")) {
                let forces: Vec<DVec3> = std::fs::read_to_string(path)?
                    .lines()
                    .filter(|l| !l.starts_with('#'))
                    .filter_map(|l| {
                        let v: Vec<f64> = l
                            .split_whitespace()
                            .filter_map(|x| x.parse().ok())
                            .collect();
                        (v.len() >= 3).then(|| DVec3::new(v[0], v[1], v[2]))
                    })
                    .collect();
                if forces.len() == n {
                    println!(
                        "    LAMMPS {path}: force error {:.2e} against this reference",
                        err(&forces, &f_ref)
                    );
                } else {
                    println!("    LAMMPS {path}: {} rows, expected {n}", forces.len());
                }
            }
        }
        for eps in [1e-3, 3e-4, 1e-4, 1e-5] {
            let mut op = PeriodicSum::new(geo, eps)?;
            let mut f = vec![DVec3::ZERO; n];
            let t = Instant::now();
            op.fields_and_forces(&pos, &mom, &mut b, &mut f);
            let setup = t.elapsed().as_secs_f64();
            let e = err(&f, &f_ref);
            // Per step: positions moved (by 1e-15 m, below every physical scale), then a
            // field solve's worth of work is not included: one evaluation with forces.
            let mut moved = pos.clone();
            let mut times = Vec::new();
            for rep in 0..3 {
                for p in moved.iter_mut() {
                    p.x += 1e-15 * (rep as f64 + 1.0);
                }
                let (t, c) = (Instant::now(), cpu_seconds());
                op.fields_and_forces(&moved, &mom, &mut b, &mut f);
                times.push((t.elapsed().as_secs_f64(), cpu_seconds() - c));
            }
            times.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (w, c) = times[1];
            // And at unchanged positions (what LAMMPS's `run 1` of atoms that do not move
            // pays: its neighbour list is not rebuilt).
            let mut still = Vec::new();
            for _ in 0..3 {
                let (t, c) = (Instant::now(), cpu_seconds());
                op.fields_and_forces(&moved, &mom, &mut b, &mut f);
                still.push((t.elapsed().as_secs_f64(), cpu_seconds() - c));
            }
            still.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (ws, cs) = still[1];
            // The same after a move without the pair cache (pair terms computed per call):
            // what a single evaluation after a move costs if the cache is not built.
            let mut plain = PeriodicSum::new(geo, eps)?.with_pair_cache(0);
            plain.fields_and_forces(&pos, &mom, &mut b, &mut f);
            let mut nc = Vec::new();
            for rep in 0..3 {
                for p in moved.iter_mut() {
                    p.x += 1e-15 * (rep as f64 + 1.0);
                }
                let (t, c) = (Instant::now(), cpu_seconds());
                plain.fields_and_forces(&moved, &mom, &mut b, &mut f);
                nc.push((t.elapsed().as_secs_f64(), cpu_seconds() - c));
            }
            nc.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (wn, cn) = nc[1];
            println!(
                "    eps {eps:.0e}: force error {e:.2e}, first call (set-up) {setup:.3} s, per evaluation after a move {w:.3} s wall, {c:.2} s cpu; positions unchanged {ws:.3} s wall, {cs:.2} s cpu; after a move without the pair cache {wn:.3} s wall, {cn:.2} s cpu (medians of 3)"
            );
        }
    }
    Ok(())
}

/// A configuration of `benches/peers/lammps_dipole.py --generate`: the header numbers
/// (`lx ly z_lo z_hi` in m), positions [m] and moments [A m²].
type PeerConfig = (Vec<f64>, Vec<DVec3>, Vec<DVec3>);

/// Reads a [`PeerConfig`] from `file`.
fn read_peer_config(file: &str) -> Result<PeerConfig, Box<dyn Error>> {
    let text = std::fs::read_to_string(file)?;
    let mut lines = text.lines();
    let head: Vec<f64> = lines
        .next()
        .ok_or("empty configuration")?
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    if head.len() < 4 {
        return Err("configuration header: expected lx ly z_lo z_hi".into());
    }
    let (mut pos, mut mom) = (Vec::new(), Vec::new());
    for l in lines {
        let v: Vec<f64> = l
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        if v.len() == 6 {
            pos.push(DVec3::new(v[0], v[1], v[2]));
            mom.push(DVec3::new(v[3], v[4], v[5]));
        }
    }
    Ok((head, pos, mom))
}

/// The real-space/mesh balance after a move: the fully periodic sum of a peer configuration
/// at accuracy `eps` with cut-offs holding `neighbours` particles on average (the default
/// is 120), one thread: force error against `PeriodicSum` at 1e-9, CPU time of one
/// evaluation of fields and forces after a move and at unchanged positions (medians of 3).
fn peer_balance(file: &str, eps: f64, neighbours: &[f64]) -> Result<(), Box<dyn Error>> {
    use mrfluid::{PeriodicSum, Periodicity};
    let (head, pos, mom) = read_peer_config(file)?;
    let n = pos.len();
    let (lx, ly, z_lo, z_hi) = (head[0], head[1], head[2], head[3]);
    let geo = Periodicity::Full {
        lo: DVec3::new(0.0, 0.0, z_lo),
        lengths: DVec3::new(lx, ly, z_hi - z_lo),
    };
    let rms =
        |f: &[DVec3]| (f.iter().map(|v| v.length_squared()).sum::<f64>() / f.len() as f64).sqrt();
    let (mut b, mut f_ref) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    PeriodicSum::new(geo, 1e-9)?.fields_and_forces(&pos, &mom, &mut b, &mut f_ref);
    let density = n as f64 / (lx * ly * (z_hi - z_lo));
    println!("{file}: N = {n}, fully periodic, eps {eps:.0e}, one thread");
    for &k in neighbours {
        let rc = (3.0 * k / (4.0 * std::f64::consts::PI * density)).cbrt();
        let mut op = PeriodicSum::new(geo, eps)?.with_cutoff(rc)?;
        let mut f = vec![DVec3::ZERO; n];
        op.fields_and_forces(&pos, &mom, &mut b, &mut f);
        let d: Vec<DVec3> = f.iter().zip(&f_ref).map(|(a, r)| *a - *r).collect();
        let e = rms(&d) / rms(&f_ref);
        let mut moved = pos.clone();
        let mut cpu = |shift: bool, moved: &mut Vec<DVec3>| {
            let mut t: Vec<f64> = (0..3)
                .map(|rep| {
                    if shift {
                        for p in moved.iter_mut() {
                            p.x += 1e-15 * (rep as f64 + 1.0);
                        }
                    }
                    let c = cpu_seconds();
                    op.fields_and_forces(moved, &mom, &mut b, &mut f);
                    cpu_seconds() - c
                })
                .collect();
            t.sort_by(f64::total_cmp);
            t[1]
        };
        let after_move = cpu(true, &mut moved);
        let unchanged = cpu(false, &mut moved);
        let p = op.parameters().expect("evaluated");
        println!(
            "  neighbours {k:>5.0}: rc {:.2} um, mesh {:?} p {}, force error {e:.2e}, cpu after a move {after_move:.2} s, unchanged {unchanged:.2} s",
            rc * 1e6,
            p.mesh,
            p.order
        );
    }
    Ok(())
}

/// The periodic sums against the open multipole method as N grows, one thread, at accuracy
/// `eps`: one warm field evaluation (median of three, wall and CPU time) with the default
/// settings and with the pair cache off, in the 20 um slab at phi = 0.3.
fn periodic_scaling(eps: f64, sizes: &[usize]) -> Result<(), Box<dyn Error>> {
    use mrfluid::{MagneticBoundary, PeriodicSum, Periodicity};
    println!("periodic sums against N, one thread, eps {eps:.0e}, slab 20 um, phi 0.3; warm evaluation, median of 3");
    println!("  method                     N     wall [s]   cpu [s]   mesh, order, layer k, MB");
    let median = |mut v: Vec<(f64, f64)>| {
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v[v.len() / 2]
    };
    for &n in sizes {
        let (pos, bx) = slab_suspension(n, 20e-6, 1);
        let m = moments(&pos, 2);
        let mut out = vec![DVec3::ZERO; pos.len()];
        let timed = |f: &mut dyn FnMut()| {
            f();
            median(
                (0..3)
                    .map(|_| {
                        let (t, c) = (Instant::now(), cpu_seconds());
                        f();
                        (t.elapsed().as_secs_f64(), cpu_seconds() - c)
                    })
                    .collect(),
            )
        };
        for boundary in [MagneticBoundary::Poles, MagneticBoundary::Slab] {
            let geo = Periodicity::for_box(&bx, boundary)?.expect("periodic");
            for cache in [true, false] {
                let mut op = PeriodicSum::new(geo, eps)?;
                if !cache {
                    op = op.with_pair_cache(0);
                }
                let (w, c) = timed(&mut || op.fields(&pos, &m, &mut out));
                let p = op.parameters().expect("evaluated");
                println!(
                    "  {:<22} {:>8} {w:>10.3} {c:>9.2}   {:?} p {}, {}, {:.0} MB",
                    format!("{boundary} pme{}", if cache { "" } else { " no cache" }),
                    pos.len(),
                    p.mesh,
                    p.order,
                    p.layer_wave_vectors,
                    op.memory_bytes() as f64 / 1e6
                );
            }
        }
        let mut fmm = FastMultipole::new(eps)?;
        let (w, c) = timed(&mut || fmm.fields(&pos, &m, &mut out));
        println!(
            "  {:<22} {:>8} {w:>10.3} {c:>9.2}   (open boundary)",
            "open fmm",
            pos.len()
        );
    }
    Ok(())
}

fn slab_suspension(n: usize, h: f64, seed: u64) -> (Vec<DVec3>, mrfluid::SimBox) {
    let v = 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3);
    let l = (n as f64 * v / (0.3 * h)).sqrt();
    let pos = mrfluid::scene::random_suspension(0.3, RADIUS, l, l, 0.0, h, seed)
        .expect("a valid suspension");
    (
        pos,
        mrfluid::SimBox::slab(l, l, 0.0, h).expect("a valid box"),
    )
}

fn periodic(sizes: Vec<usize>) -> Result<(), Box<dyn Error>> {
    use mrfluid::{MagneticBoundary, PeriodicSum, Periodicity};
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    println!("periodic sums, one thread, CPU {cpu}; slab 20 um thick, phi = 0.3");
    println!("  method                         N      cold [s]   warm [s]   us/particle  rms err   max err   parameters");
    for n in sizes {
        let (pos, bx) = slab_suspension(n, 20e-6, 1);
        let n = pos.len();
        let m = moments(&pos, 2);
        for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
            let geo = Periodicity::for_box(&bx, boundary)?.expect("periodic");
            let mut refs = vec![DVec3::ZERO; n];
            // Above 2e4 particles no reference is affordable here: timings only.
            let have_ref = n <= 20_000;
            if have_ref {
                let mut reference = if n <= 2000 {
                    PeriodicSum::reference(geo)?
                } else {
                    PeriodicSum::new(geo, 1e-9)?
                };
                reference.fields(&pos, &m, &mut refs);
            }
            let all: Vec<usize> = (0..n).collect();
            let mut out = vec![DVec3::ZERO; n];
            let accuracies: &[f64] = if n <= 20_000 {
                &[1e-3, 1e-5, 1e-7]
            } else {
                &[1e-3, 1e-5]
            };
            for &acc in accuracies {
                let mut op = PeriodicSum::new(geo, acc)?;
                let t = Instant::now();
                op.fields(&pos, &m, &mut out);
                let cold = t.elapsed().as_secs_f64();
                let warm = time_min(if n <= 10_000 { 3 } else { 1 }, || {
                    op.fields(&pos, &m, &mut out)
                });
                let (rms, max) = if have_ref {
                    errors(&out, &all, &refs)
                } else {
                    (f64::NAN, f64::NAN)
                };
                let mut forces = vec![DVec3::ZERO; n];
                let with_forces =
                    time_min(1, || op.fields_and_forces(&pos, &m, &mut out, &mut forces));
                op.fields(&pos, &m, &mut out);
                let p = op.parameters().expect("evaluated");
                let split = op.last_times();
                println!(
                    "      fields and forces (one call, positions unchanged): {with_forces:.3} s"
                );
                println!(
                    "      split of the warm call: mesh {:.3} s, layer sums {:.3} s, per-target {:.3} s",
                    split.reciprocal, split.layer_sums, split.per_target
                );
                println!(
                    "  {:<26} {n:>8} {cold:>10.3} {warm:>10.3} {:>10.3}  {rms:>9.2e} {max:>9.2e}   rc {:.2} um, alpha rc {:.2}, mesh {:?} p {}, layer k {}, {:.0} B/particle",
                    format!("{boundary} pme {acc:.0e}"),
                    1e6 * warm / n as f64,
                    p.cutoff * 1e6,
                    p.alpha * p.cutoff,
                    p.mesh,
                    p.order,
                    p.layer_wave_vectors,
                    op.memory_bytes() as f64 / n as f64,
                );
            }
        }
        let mut fmm = FastMultipole::new(1e-5)?;
        let t = Instant::now();
        let mut out = vec![DVec3::ZERO; n];
        fmm.fields(&pos, &m, &mut out);
        let cold = t.elapsed().as_secs_f64();
        let warm = time_min(if n <= 10_000 { 3 } else { 1 }, || {
            fmm.fields(&pos, &m, &mut out)
        });
        println!(
            "  {:<26} {n:>8} {cold:>10.3} {warm:>10.3} {:>10.3}  (open boundary: other physics, timing only)",
            "open fmm 1e-5",
            1e6 * warm / n as f64
        );
    }
    Ok(())
}
