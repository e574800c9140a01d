//! Chain formation in a magnetorheological fluid (paper Secs. 2 and 5).
//!
//! A random suspension of 1 um iron spheres (tanh law, mu0 Ms = 1.709 T, chi_mat = 5.7)
//! at phi = 0.15 fills the gap between two walls of fixed spheres, periodic in x and y. A
//! field of mu0 H = 0.42 T along z is switched on at t = 0 and the particles move
//! overdamped under the dipole forces of their self-consistent moments (Eqs. 3-4, 7-10),
//! Hertz contacts with a softened Young's modulus (Eq. 6) and Stokes drag (Eq. 5). They
//! form chains along the field, which raises the magnetization M_MRF (Eq. 25).
//!
//! Magnetic boundary: the gap as in a clutch, laterally periodic between ideal iron poles
//! (`MagneticBoundary::Poles`, mu -> infinity walls): the applied field is mu0 H_gap and
//! chains anchor on the poles. `--boundary slab` uses non-magnetic walls instead, `--boundary
//! open` the finite-block sums of earlier versions.
//!
//! ```text
//! cargo run --release --example chain_formation            # ~600 particles, < 1 min
//! cargo run --release --example chain_formation -- --quick # ~250 particles, seconds
//! cargo run --release --example chain_formation -- --out DIR
//! ```
//!
//! Writes to `out/chain_formation/` (or `DIR`): `frame_K.xyz` (extended XYZ, a handful of
//! frames for OVITO or ASE; wall spheres are labelled `W`), `chain_formation.csv` (time
//! series) and `chain_formation.svg` (M_MRF/M_S_MRF and the aligned fraction over time).
//! The structure measure is the fraction of magnetic particles with at least one partner
//! closer than 2.04 R whose bond lies within 30 degrees of the field. A progress bar (the
//! placement, then the steps) is drawn on stderr when it is a terminal and `CI` is unset.
//! Exits with a nonzero status on any error.

use std::error::Error;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use mrfluid::glam::DVec3;
use mrfluid::integrate::{TimeStep, TimeStepScales};
use mrfluid::{
    DipoleForce, Hertz, MagneticBoundary, Material, Overdamped, SimBox, Stokes, System, Tanh, MU0,
};

#[path = "support/plot.rs"]
mod plot;
#[path = "support/progress.rs"]
mod progress;

use mrfluid::analysis::{contacts, ContactRule, Snapshot};
use mrfluid::io::CsvWriter;
use plot::{Axis, Legend, LineStyle, Plot, Series};
use progress::Bar;

/// Particle radius \[m\] (1 um diameter, paper Sec. 5).
const R: f64 = 0.5e-6;
/// Applied field mu0 H \[T\], along z.
const B: f64 = 0.42;
/// Volume fraction between the walls.
const PHI: f64 = 0.15;
/// Viscosity of the carrier oil \[Pa s\].
const ETA: f64 = 0.1;
/// Softened Young's modulus \[Pa\] (iron: 200 GPa), Poisson's ratio.
const YOUNG: f64 = 3e7;
const POISSON: f64 = 0.3;
/// Wall spheres: radius \[m\] and centre spacing \[m\] (touching: a dense layer).
const R_WALL: f64 = 0.5e-6;
/// A bond is aligned within this angle of the field \[deg\], for centres closer than
/// 2 R (1 + TOUCH).
const ANGLE: f64 = 30.0;
const TOUCH: f64 = 0.02;

/// Run size.
struct Setup {
    /// Target number of magnetic particles.
    n: f64,
    /// Wall gap \[m\].
    gap: f64,
    /// Steps.
    steps: u64,
    /// A CSV row every this many steps.
    sample_every: u64,
    /// An XYZ frame every this many steps.
    frame_every: u64,
}

struct Options {
    quick: bool,
    out: PathBuf,
    boundary: MagneticBoundary,
}

fn parse_args() -> Result<Option<Options>, String> {
    let mut opts = Options {
        quick: false,
        out: PathBuf::from("out/chain_formation"),
        boundary: MagneticBoundary::Poles,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => opts.quick = true,
            "--out" => {
                opts.out = PathBuf::from(args.next().ok_or("--out needs a directory")?);
            }
            "--boundary" => {
                opts.boundary = match args.next().as_deref() {
                    Some("poles") => MagneticBoundary::Poles,
                    Some("slab") => MagneticBoundary::Slab,
                    Some("open") => MagneticBoundary::Open,
                    _ => return Err("--boundary takes poles, slab or open".into()),
                };
            }
            "-h" | "--help" => {
                println!(
                    "usage: chain_formation [--quick] [--boundary poles|slab|open] [--out DIR]\n\
                     \x20 --quick    ~250 particles, a few seconds (default ~600, under a minute)\n\
                     \x20 --boundary magnetic boundary of the gap (default poles: iron walls)\n\
                     \x20 --out DIR  output directory (default out/chain_formation)"
                );
                return Ok(None);
            }
            other => return Err(format!("unknown argument {other:?} (try --help)")),
        }
    }
    Ok(Some(opts))
}

fn main() -> ExitCode {
    let opts = match parse_args() {
        Ok(Some(o)) => o,
        Ok(None) => return ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("\nerror: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Fraction of the `n` suspended particles with a bond within `ANGLE` of z (minimum image).
fn aligned_fraction(sys: &System, n: usize) -> f64 {
    // the library's measure (`mrfluid::analysis`): members are the mobile particles, wall
    // spheres apart; contact within 2 R (1 + TOUCH), minimum image across the periodic faces
    debug_assert_eq!(n, sys.n_mobile());
    let aligned = ContactRule::new(TOUCH)
        .and_then(|rule| contacts(&Snapshot::from_system(sys), rule).aligned(DVec3::Z, ANGLE));
    // TOUCH and ANGLE are valid constants, so the measure cannot fail
    aligned.map_or(f64::NAN, |a| a.particle_fraction)
}

fn write_frame(sys: &System, dir: &Path, k: usize) -> Result<PathBuf, Box<dyn Error>> {
    let path = dir.join(format!("frame_{k:03}.xyz"));
    let file = File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut w = BufWriter::new(file);
    mrfluid::io::write_xyz(&mut w, &sys.frame())?;
    w.flush()?;
    Ok(path)
}

fn run(opts: &Options) -> Result<(), Box<dyn Error>> {
    let setup = if opts.quick {
        Setup {
            n: 250.0,
            gap: 6e-6,
            steps: 500,
            sample_every: 10,
            frame_every: 100,
        }
    } else {
        Setup {
            n: 600.0,
            gap: 9e-6,
            steps: 800,
            sample_every: 10,
            frame_every: 160,
        }
    };
    std::fs::create_dir_all(&opts.out)
        .map_err(|e| format!("cannot create {}: {e}", opts.out.display()))?;
    let t_start = Instant::now();

    // Scene: the particles clear the wall spheres centred on z = 0 and z = gap.
    let gap = setup.gap;
    let v_part = mrfluid::consts::sphere_volume(R);
    let l = (setup.n * v_part / (PHI * gap)).sqrt();
    let phi_gen = PHI * gap / (gap - 2.0 * R_WALL);
    let mut bar = Bar::new("chains");
    let pos =
        mrfluid::scene::random_suspension_until(phi_gen, R, l, l, R_WALL, gap - R_WALL, 42, |p| {
            bar.observe(p)
        })?
        .into_result()?;
    let n = pos.len();
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    let hertz = Hertz::new(YOUNG, POISSON)?;
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron.clone())
        .applied_field(DVec3::new(0.0, 0.0, B))
        .sim_box(SimBox::slab(l, l, 0.0, gap)?)
        .magnetic_boundary(opts.boundary)
        .walls(2.0 * R_WALL, R_WALL)
        .dipoles(DipoleForce::new())
        .contacts(hertz)
        .drag(Stokes::new(ETA)?)
        .integrator(Overdamped::new())
        .build()?;

    // Time step: overdamped relaxation of a contact loaded by a touching pair with 1.5
    // times the isolated-sphere moment; the recommended step is a fifth of it.
    let m_iso = iron.magnetization(B / MU0) * v_part;
    let load = 3.0 * MU0 * (1.5 * m_iso).powi(2) / (2.0 * std::f64::consts::PI * (2.0 * R).powi(4));
    let scales = TimeStepScales::new(R, mrfluid::consts::IRON_DENSITY)?
        .with_contacts(hertz)
        .with_viscosity(ETA)?
        .with_force(load)?;
    let dt = TimeStep::estimate(&scales, &Overdamped::new())?.recommended();

    let walls = sys.walls().particles;
    let (lower, upper) = (walls.lower, walls.upper);
    println!(
        "chain formation: {n} magnetic spheres (R = {:.2} um) at phi = {:.3}, box {:.1} x {:.1} x \
         {:.1} um, {} wall spheres; mu0 H = {B} T along z; magnetic boundary {} ({}); dt = \
         {dt:.3e} s, {} steps",
        R * 1e6,
        n as f64 * v_part / (l * l * gap),
        l * 1e6,
        l * 1e6,
        gap * 1e6,
        lower.len() + upper.len(),
        opts.boundary,
        sys.field_method_name(),
        setup.steps
    );

    let csv_path = opts.out.join("chain_formation.csv");
    let file =
        std::fs::File::create(&csv_path).map_err(|e| format!("{}: {e}", csv_path.display()))?;
    let mut table = CsvWriter::new(
        std::io::BufWriter::new(file),
        &[
            ("t", "s"),
            ("M_MRF", "A/m"),
            ("M_MRF/M_S_MRF", ""),
            ("aligned fraction", ""),
            ("contacts", ""),
            ("largest overlap / R", ""),
            ("field evaluations per step", ""),
        ],
    )?;
    let mut files = vec![csv_path.clone()];

    // t = 0: the random configuration in the field.
    let report = sys.solve_moments()?;
    let mut evals_since = report.field_evaluations;
    let mut steps_since = 1u64;
    let mut series: Vec<[f64; 3]> = Vec::new();
    let mut frame_k = 0;
    files.push(write_frame(&sys, &opts.out, frame_k)?);
    frame_k += 1;
    let first = (sys.scaled_magnetization(), aligned_fraction(&sys, n));
    let mut sample = |sys: &System, evals: usize, steps: u64| -> Result<[f64; 3], Box<dyn Error>> {
        let summary = sys.contacts();
        let (contacts, overlap) = (summary.count, summary.max_relative_overlap);
        let scaled = sys.scaled_magnetization();
        let aligned = aligned_fraction(sys, n);
        table.write_row(&[
            sys.time(),
            sys.magnetization().z,
            scaled,
            aligned,
            contacts as f64,
            overlap,
            evals as f64 / steps.max(1) as f64,
        ])?;
        Ok([sys.time(), scaled, aligned])
    };
    series.push(sample(&sys, evals_since, steps_since)?);
    evals_since = 0;
    steps_since = 0;
    let m_start = sys.magnetization().z;

    for step in 1..=setup.steps {
        let report = sys.step(dt)?;
        bar.steps("DEM steps", step, setup.steps);
        evals_since += report.field_evaluations;
        steps_since += 1;
        if step % setup.sample_every == 0 {
            let row = sample(&sys, evals_since, steps_since)?;
            bar.message(format!("M/Ms {:.4} aligned {:.3}", row[1], row[2]));
            series.push(row);
            evals_since = 0;
            steps_since = 0;
        }
        if step % setup.frame_every == 0 {
            files.push(write_frame(&sys, &opts.out, frame_k)?);
            frame_k += 1;
        }
    }
    bar.finish();
    table.flush()?;

    let svg_path = opts.out.join("chain_formation.svg");
    let t_us: Vec<f64> = series.iter().map(|r| r[0] * 1e6).collect();
    let scaled: Vec<f64> = series.iter().map(|r| r[1]).collect();
    let aligned: Vec<f64> = series.iter().map(|r| r[2]).collect();
    Plot::new(
        format!("Chain formation: {n} spheres, φ = {PHI}, μ₀H = {B} T"),
        Axis::linear("t [µs]"),
        Axis::linear("fraction").range(0.0, 1.0),
    )
    .series(Series::from_xy("M_MRF / M_{S,MRF} (Eq. 27)", &t_us, &scaled).color(0))
    .series(
        Series::from_xy("aligned fraction (bond within 30° of B)", &t_us, &aligned)
            .color(1)
            .style(LineStyle::Dashed),
    )
    .legend(Legend::LowerRight)
    .save_svg(&svg_path)?;
    files.push(svg_path);

    let m_end = sys.magnetization().z;
    let last = series.last().copied().unwrap_or_default();
    println!(
        "t = {:.3} us: M_MRF {m_start:.4e} -> {m_end:.4e} A/m (x{:.3}), M/Ms {:.4} -> {:.4}, \
         aligned fraction {:.3} -> {:.3}; {:.1} s",
        sys.time() * 1e6,
        m_end / m_start,
        first.0,
        last[1],
        first.1,
        last[2],
        t_start.elapsed().as_secs_f64()
    );
    println!(
        "M_MRF divides by the fluid volume {:.4e} m^3 ({}), magnetic boundary {:?}",
        sys.fluid_volume(),
        sys.volume_source(),
        sys.magnetic_boundary()
    );
    println!("wrote {} files to {}", files.len(), opts.out.display());
    Ok(())
}
