//! Cost of a step with rigid contacts (`Overdamped::rigid`) against today's soft Hertz
//! contacts at the same step, measured side by side in one run.
//!
//! Scene: the `dem` benchmark's, a random suspension of about N iron spheres at phi = 0.3
//! between two walls of spheres (1 um spheres, tanh law chi_mat = 5.7, 0.42 T along z,
//! dipole forces with self-consistent moments, Stokes drag in 0.1 Pa s oil, laterally
//! periodic; the magnetic boundary is the builder's default for this box, printed: `Slab`). Soft: Hertz with the softened Y = 30 MPa
//! of the paper's relaxations; rigid: the same scene with contacts projected to TOL R.
//! Three runs: soft and rigid at the soft scheme's recommended step, and rigid at its own
//! (larger) recommended step. After `WARM` warm-up steps each, blocks of
//! `STEPS` steps alternate (the three in turn) for `ROUNDS` rounds; reported: the
//! median CPU time per step of each (process user + system time from `/proc/self/stat`,
//! so other engineers' load does not count), the wall time, the ratio, the projection's
//! iterations and the largest overlaps.
//!
//! `cargo run --release --example rigid_cost -- [N] [STEPS] [ROUNDS] [WARM] [TOL]` (default
//! 10000 3 3 2 1e-3; TOL the rigid overlap tolerance; a sixth argument `off` turns the
//! moment predictor off in all three). Each block's CPU time per step and largest overlap are
//! printed to stderr as it ends.

use std::time::Instant;

use mrfluid::consts::sphere_volume;
use mrfluid::glam::DVec3;
use mrfluid::{DipoleForce, Hertz, Material, Overdamped, SimBox, Stokes, System, Tanh, MU0};

const R: f64 = 0.5e-6;
const PHI: f64 = 0.3;
const B: f64 = 0.42;
const ETA: f64 = 0.1;
const YOUNG: f64 = 3e7;
const R_WALL: f64 = 0.5e-6;

/// Process CPU time (user + system) \[s\], from `/proc/self/stat` (clock ticks of 10 ms).
fn cpu_time() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // fields after the command name in parentheses; utime and stime are fields 14 and 15
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    if f.len() < 13 {
        return f64::NAN;
    }
    (f[11] + f[12]) / 100.0
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, d: usize| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let (n, steps, rounds, warm) = (arg(0, 10_000), arg(1, 3), arg(2, 3), arg(3, 2));
    let tol: f64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(1e-3);
    // `off` as a sixth argument: moments re-solved from the last solution, without the
    // predictor's extrapolation and Anderson history
    let predictor = args.get(5).is_none_or(|s| s != "off");
    let volume = n as f64 * sphere_volume(R) / PHI;
    let gap = volume.cbrt();
    let l = (volume / gap).sqrt();
    let phi_gen = PHI * gap / (gap - 2.0 * R_WALL);
    let pos = mrfluid::scene::random_suspension(phi_gen, R, l, l, R_WALL, gap - R_WALL, 2024)
        .expect("valid scene");
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    let build = |integrator: Overdamped| -> System {
        System::builder()
            .magnetic_particles(&pos, R, iron.clone())
            .applied_field(DVec3::new(0.0, 0.0, B))
            .sim_box(SimBox::slab(l, l, 0.0, gap).unwrap())
            .walls(2.0 * R_WALL, R_WALL)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(YOUNG, 0.3).unwrap())
            .drag(Stokes::new(ETA).unwrap())
            .integrator(integrator)
            .run_parameters(mrfluid::RunParameters {
                moment_predictor: predictor,
                ..Default::default()
            })
            .build()
            .expect("valid system")
    };
    let soft = build(Overdamped::new());
    let dt = soft.time_step().unwrap().recommended();
    let rigid = build(Overdamped::rigid(tol).unwrap());
    let dt_rigid = rigid.time_step().unwrap().recommended();
    println!(
        "N = {} magnetic + {} wall spheres, phi = {PHI}, B = {B} T, magnetic boundary {:?}, \
         field method {}; dt = {dt:.3e} s (soft recommended), rigid recommended \
         {dt_rigid:.3e} s",
        soft.n_magnetic(),
        soft.len() - soft.n_mobile(),
        soft.magnetic_boundary(),
        soft.field_method_name(),
    );
    // (label, system, step)
    let mut runs = [
        (format!("soft Hertz, Y = {YOUNG:.0e} Pa, dt"), soft, dt),
        (format!("rigid, tolerance {tol:.0e} R, same dt"), rigid, dt),
        (
            format!(
                "rigid, tolerance {tol:.0e} R, its own dt ({:.1}x)",
                dt_rigid / dt
            ),
            build(Overdamped::rigid(tol).unwrap()),
            dt_rigid,
        ),
    ];
    for (_, sys, dt) in &mut runs {
        for _ in 0..warm {
            sys.step(*dt).expect("warm-up step");
        }
    }
    let mut cpu = vec![Vec::new(); runs.len()];
    let mut wall = vec![Vec::new(); runs.len()];
    let mut evals = vec![0usize; runs.len()];
    let mut overlap = vec![0.0f64; runs.len()];
    let mut iterations = Vec::new();
    for _ in 0..rounds {
        for (k, (label, sys, dt)) in runs.iter_mut().enumerate() {
            let (c0, w0) = (cpu_time(), Instant::now());
            for _ in 0..steps {
                let r = sys.step(*dt).expect("step");
                evals[k] += r.field_evaluations;
                if let Some(p) = r.projection {
                    iterations.push(p.iterations as f64);
                }
            }
            let c = (cpu_time() - c0) / steps as f64;
            cpu[k].push(c);
            wall[k].push(w0.elapsed().as_secs_f64() / steps as f64);
            let o = sys.contacts().max_relative_overlap;
            overlap[k] = overlap[k].max(o);
            eprintln!("  {label}: block of {steps}: {c:.3} s CPU per step, overlap {o:.2e} R");
        }
    }
    let total = (rounds * steps) as f64;
    println!(
        "| contacts | CPU per step (median of {rounds} blocks of {steps}) | wall per step | \
         field evaluations per step | largest overlap |"
    );
    println!("|---|---|---|---|---|");
    let medians: Vec<f64> = cpu.iter().map(|c| median(c.clone())).collect();
    for (k, (label, _, _)) in runs.iter().enumerate() {
        println!(
            "| {label} | {:.3} s | {:.3} s | {:.2} | {:.2e} R |",
            medians[k],
            median(wall[k].clone()),
            evals[k] as f64 / total,
            overlap[k]
        );
    }
    println!(
        "rigid / soft CPU per step at the same dt: {:.3}; per simulated time at the rigid \
         step: {:.3}; projection iterations per step: median {}, max {}",
        medians[1] / medians[0],
        medians[2] / medians[0] * dt / dt_rigid,
        median(iterations.clone()),
        iterations.iter().cloned().fold(0.0, f64::max)
    );
    println!(
        "load average at the end: {}",
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
}
