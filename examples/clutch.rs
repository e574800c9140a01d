//! The clutch: the shear stress an MR fluid transmits between two iron poles, its flow
//! curves tau(gamma_dot) at several fields and its yield stress, against measured fluids.
//!
//! Scene: 1 um iron spheres (the paper's tanh law, mu0 Ms = 1.709 T, chi_mat = 5.7,
//! alpha = -1/3) at phi = 0.32 in straight chains spanning the gap between two walls of
//! fixed spheres, each chain standing in hollows of both wall layers (the structure a field
//! builds, prepared by hand: growing it from a random suspension takes ~1e5 steps),
//! laterally periodic. Magnetic boundary: ideal poles (`MagneticBoundary::Poles`,
//! mu -> infinity walls; the applied field is mu0 H_gap along z, and chains anchor on the
//! poles). Contacts: Hertz (Eq. 6) with a softened Young's modulus, and Hertz-Mindlin
//! friction; Stokes drag (Eq. 5) in the Couette flow of the walls; overdamped motion with
//! rotation. Per field, from the prepared chains: a short rest in the field, a slow strain
//! ramp gives the static yield stress (peak of tau vs strain), then steady shear at a few rates
//! gives the flow curve and a Bingham fit tau = tau_y + eta_pl gamma_dot (dynamic yield
//! stress). Three contact models are run from the same start: frictionless Hertz, friction
//! mu = 0.3, and friction with damping (restitution 0.5), so the reader sees what each adds.
//!
//! Compared with: Carlson's fit for LORD fluids (hydrocarbon oil, C = 1),
//! tau_y = 271700 phi^1.5239 tanh(6.33e-6 H) Pa (H in A/m), and the saturation scale of
//! Ginder and Davis, tau_sat ~ phi mu0 Ms^2 (see docs/rheology.md for the sources and how
//! far they were checked).
//!
//! ```text
//! cargo run --release --example clutch              # default run (docs/rheology.md)
//! cargo run --release --example clutch -- --quick   # a smaller, shorter run (CI)
//! cargo run --release --example clutch -- --out DIR # default target/clutch
//! ```
//!
//! Writes `flow_curves.csv`, `yield_stress.csv`, `ramps.csv`, `flow_curves.svg`,
//! `yield_stress.svg` to the output directory. The wall shear stress is the contact stress
//! on the moving wall's spheres plus the solvent's eta gamma_dot (`mrfluid::shear`); under
//! ideal poles the poles' magnetic traction on the particles is not in it (module docs).
//! Exits with a nonzero status on any error.

use std::error::Error;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use mrfluid::glam::DVec3;
use mrfluid::io::CsvWriter;
use mrfluid::near_contact::NearContact;
use mrfluid::shear::{sphere_contrast, FlowCurve, ShearProtocol, StrainRamp};
use mrfluid::{
    DipoleForce, Hertz, HertzMindlin, MagneticBoundary, Material, Overdamped, SimBox, Stokes,
    System, Tanh, MU0,
};

#[path = "support/cputime.rs"]
mod cputime;
#[path = "support/plot.rs"]
mod plot;
#[path = "support/progress.rs"]
mod progress;

use plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use progress::Bar;

/// Particle radius \[m\] (1 um diameter, paper Sec. 5).
const R: f64 = 0.5e-6;
/// Volume fraction (of the box between the wall planes).
const PHI: f64 = 0.32;
/// Carrier oil viscosity \[Pa s\].
const ETA: f64 = 0.1;
/// Softened Young's modulus \[Pa\] (iron: 200 GPa) and Poisson's ratio.
const YOUNG: f64 = 3e7;
const POISSON: f64 = 0.3;
/// The paper's iron: mu0 Ms \[T\], chi_mat, alpha.
const MU0_MS: f64 = 1.709;
const CHI: f64 = 5.7;

/// One contact model.
#[derive(Clone, Copy)]
struct Variant {
    name: &'static str,
    friction: f64,
    restitution: Option<f64>,
    /// Rigid contacts (`Overdamped::rigid`, frictionless): the step is set by the drift,
    /// not by the contact stiffness, so each point can run to a larger strain.
    rigid: bool,
}

const VARIANTS: [Variant; 4] = [
    Variant {
        name: "Hertz, no friction",
        friction: 0.0,
        restitution: None,
        rigid: false,
    },
    Variant {
        name: "friction mu = 0.3",
        friction: 0.3,
        restitution: None,
        rigid: false,
    },
    Variant {
        name: "friction + damping e = 0.5",
        friction: 0.3,
        restitution: Some(0.5),
        rigid: false,
    },
    Variant {
        name: "rigid, no friction",
        friction: 0.0,
        restitution: None,
        rigid: true,
    },
];

/// Overlap tolerance of the rigid variant's projection (relative to R).
const RIGID_TOLERANCE: f64 = 1e-3;
/// The wall's largest motion per step of the rigid variant's flow-curve points, as a
/// fraction of R (the protocol refuses more than 0.05; `--wall-step` changes it).
const WALL_STEP: f64 = 0.04;
/// The rigid variant's strain per step at rest and in the ramp (the ramp must resolve its
/// peak: the soft models take 1e-5 to 1e-4 per step there).
const RIGID_RAMP_STRAIN_STEP: f64 = 1e-4;
/// Stress-tensor samples (normal stress differences, `ShearProtocol::with_stress_tensor`)
/// per flow-curve point, about: one stress query (about three field evaluations under the
/// poles, for the lattice virial) per `steps / TENSOR_SAMPLES` steps.
const TENSOR_SAMPLES: u64 = 200;

/// The stress-tensor sampling interval \[samples\] for a point of `steps` steps (every
/// step is a sample).
fn tensor_every(steps: u64) -> u64 {
    (steps / TENSOR_SAMPLES).max(1)
}

struct Setup {
    /// Chains per side of the square lattice of chains, spheres per chain.
    lattice: usize,
    per_chain: usize,
    /// Applied fields mu0 H_gap \[T\].
    fields: Vec<f64>,
    /// Mason numbers of the flow-curve points (the rates follow from them per field).
    masons: Vec<f64>,
    /// Strain of each flow-curve point (soft contacts).
    strain: f64,
    /// Strain of each flow-curve point of the rigid variant.
    rigid_strain: f64,
    /// Steps at rest in each field before shearing.
    rest_steps: u64,
    /// Mason number and strain of the ramp.
    ramp_mason: f64,
    ramp_strain: f64,
}

struct Options {
    quick: bool,
    out: PathBuf,
    /// Indices into [`VARIANTS`] to run (all by default).
    variants: Vec<usize>,
    /// Young's modulus of the soft contacts \[Pa\].
    young: f64,
    /// Override of the strain per point (soft and rigid).
    strain: Option<f64>,
    /// Override of the number of chains per side.
    lattice: Option<usize>,
    /// The rigid variant's wall motion per step of a flow-curve point, in R.
    wall_step: f64,
    /// Volume fraction of the chains.
    phi: f64,
    /// Measure the cost split instead (lattices to measure).
    cost: Option<Vec<usize>>,
    /// Override of the fields mu0 H_gap \[T\].
    fields: Option<Vec<f64>>,
    /// Override of the Mason numbers of the flow curve (empty: ramps only).
    masons: Option<Vec<f64>>,
    /// Override of the ramp's strain.
    ramp_strain: Option<f64>,
    /// Gap cut-off in radii of the near-contact correction (`None`: point dipoles).
    near: Option<f64>,
}

fn parse_args() -> Result<Option<Options>, String> {
    let mut opts = Options {
        quick: false,
        out: PathBuf::from("target/clutch"),
        variants: (0..VARIANTS.len()).collect(),
        young: YOUNG,
        strain: None,
        lattice: None,
        wall_step: WALL_STEP,
        phi: PHI,
        cost: None,
        fields: None,
        masons: None,
        ramp_strain: None,
        near: None,
    };
    let list = |v: Option<String>, what: &str| -> Result<Vec<f64>, String> {
        let v = v.ok_or(format!("{what} needs a comma-separated list (or none)"))?;
        if v == "none" {
            return Ok(Vec::new());
        }
        v.split(',')
            .map(|t| match t.trim().parse::<f64>() {
                Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
                _ => Err(format!("{what}: {t:?} is not a positive number")),
            })
            .collect()
    };
    let number = |v: Option<String>, what: &str| -> Result<f64, String> {
        let v = v.ok_or(format!("{what} needs a value"))?;
        v.parse::<f64>()
            .map_err(|e| format!("{what} {v:?}: {e}"))
            .and_then(|x| {
                if x > 0.0 && x.is_finite() {
                    Ok(x)
                } else {
                    Err(format!("{what} must be positive and finite, not {x}"))
                }
            })
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => opts.quick = true,
            "--out" => opts.out = PathBuf::from(args.next().ok_or("--out needs a directory")?),
            "--variants" => {
                let list = args.next().ok_or("--variants needs a list such as 0,3")?;
                opts.variants = list
                    .split(',')
                    .map(|t| match t.trim().parse::<usize>() {
                        Ok(k) if k < VARIANTS.len() => Ok(k),
                        _ => Err(format!(
                            "--variants: {t:?} is not an index 0..{}",
                            VARIANTS.len() - 1
                        )),
                    })
                    .collect::<Result<_, _>>()?;
            }
            "--young" => opts.young = number(args.next(), "--young")?,
            "--fields" => {
                let f = list(args.next(), "--fields")?;
                if f.is_empty() {
                    return Err("--fields needs at least one field".into());
                }
                opts.fields = Some(f);
            }
            "--masons" => opts.masons = Some(list(args.next(), "--masons")?),
            "--ramp-strain" => opts.ramp_strain = Some(number(args.next(), "--ramp-strain")?),
            "--phi" => {
                opts.phi = number(args.next(), "--phi")?;
                if opts.phi >= 0.5 {
                    return Err("--phi must be below 0.5 (chains on a square lattice)".into());
                }
            }
            "--cost" => {
                let list = args
                    .next()
                    .ok_or("--cost needs lattice sizes such as 2,3,4,6")?;
                opts.cost = Some(
                    list.split(',')
                        .map(|t| match t.trim().parse::<usize>() {
                            Ok(k) if k > 0 => Ok(k),
                            _ => Err(format!("--cost: {t:?} is not a positive lattice size")),
                        })
                        .collect::<Result<_, _>>()?,
                );
            }
            "--wall-step" => {
                opts.wall_step = number(args.next(), "--wall-step")?;
                if opts.wall_step > 0.05 {
                    return Err("--wall-step must be at most 0.05 (R per step)".into());
                }
            }
            "--strain" => opts.strain = Some(number(args.next(), "--strain")?),
            "--near-contact" => {
                let gc = number(args.next(), "--near-contact")?;
                NearContact::new(gc).map_err(|e| format!("--near-contact {gc}: {e}"))?;
                opts.near = Some(gc);
            }
            "--lattice" => {
                let k = number(args.next(), "--lattice")?;
                if k.fract() != 0.0 {
                    return Err(format!("--lattice must be a whole number, not {k}"));
                }
                opts.lattice = Some(k as usize);
            }
            "-h" | "--help" => {
                println!(
                    "usage: clutch [--quick] [--out DIR] [--variants LIST] [--young Y] \
                     [--strain S] [--lattice K] [--wall-step F] [--phi PHI] [--cost LIST]\n\
                     \x20            [--fields LIST] [--masons LIST] [--ramp-strain S]\n\
                     \x20 --quick          smaller box, two fields, shorter runs (under a minute)\n\
                     \x20 --out DIR        output directory (default target/clutch)\n\
                     \x20 --variants LIST  contact models to run, e.g. 0,3 (0 Hertz, 1 friction,\n\
                     \x20                  2 friction + damping, 3 rigid; default all)\n\
                     \x20 --young Y        Young's modulus of the soft contacts [Pa] (default 3e7)\n\
                     \x20 --strain S       strain per flow-curve point, every model\n\
                     \x20 --lattice K      K x K chains (default 3, quick 2)\n\
                     \x20 --wall-step F    rigid model: wall motion per step of a point, in R\n\
                     \x20                  (default 0.04, at most 0.05)\n\
                     \x20 --phi PHI        volume fraction of the chains (default 0.32)\n\
                     \x20 --cost LIST      measure the cost of a step split into moments,\n\
                     \x20                  contacts and the rest for K x K chains, K in LIST\n\
                     \x20 --fields LIST    applied fields mu0 H_gap [T], e.g. 0.1005\n\
                     \x20 --masons LIST    Mason numbers of the flow curve, or none (ramps only)\n\
                     \x20 --ramp-strain S  strain of the yield-stress ramp (default 0.2)\n\
                     \x20 --near-contact GC  solve the moments with the near-contact correction\n\
                     \x20                  (mrfluid::near_contact, gap cut-off GC radii, e.g. 1;\n\
                     \x20                  pole images corrected too); default point dipoles"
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
    let result = match &opts.cost {
        Some(lattices) => measure_cost(&opts, lattices),
        None => run(&opts),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("\nerror: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Carlson's fit for LORD fluids \[Pa\], H in A/m, C = 1 (hydrocarbon oil).
fn carlson(phi: f64, h: f64) -> f64 {
    271_700.0 * phi.powf(1.5239) * (6.33e-6 * h).tanh()
}

/// The cost of a step of the clutch scene split into its parts, by subtraction of runs
/// side by side: the full step (moments solved, dipole forces, contacts, drag); the same
/// without the dipole slot (no moments are solved: contacts, their neighbour list, drag and
/// the integrator); the same without contacts either (drag and the integrator: "the
/// rest"). Moments = full - no dipoles, contacts = no dipoles - neither. At 0.1005 T under
/// steady shear at Mn = 0.2, one thread, every configuration at the full one's step; the
/// median over 5 rounds of process CPU time per step. Soft friction (mu = 0.3) and rigid
/// contacts (its projection is "contacts").
fn measure_cost(opts: &Options, lattices: &[usize]) -> Result<(), Box<dyn Error>> {
    let iron = Material::new(Tanh::new(MU0_MS / MU0, CHI)?, -1.0 / 3.0)?;
    let b = 0.1005;
    let beta = sphere_contrast(&iron, b / MU0);
    let rate = 0.2 * 2.0 * MU0 * (beta * b / MU0).powi(2) / ETA;
    println!(
        "cost split: mu0 H = {b} T, steady shear at Mn = 0.2 ({rate:.3e} 1/s), magnetic \
         boundary {}, one thread, Young {:.1e} Pa; CPU per step, median of 5 rounds",
        MagneticBoundary::Poles,
        opts.young
    );
    println!(
        "| N | contacts | dt [s] | steps per round | full [ms] | no dipoles [ms] | neither [ms] \
         | moments [ms] | contacts [ms] | rest [ms] | largest overlap / R |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for &k in lattices {
        let (pos, sim_box, spacing, gap) = scene(k, 5, opts.phi)?;
        for v in [VARIANTS[1], VARIANTS[3]] {
            let make = |dipoles: bool, contacts: bool| -> Result<System, Box<dyn Error>> {
                let mut builder = System::builder()
                    .magnetic_particles(&pos, R, iron.clone())
                    .applied_field(DVec3::new(0.0, 0.0, b))
                    .sim_box(sim_box)
                    .magnetic_boundary(MagneticBoundary::Poles)
                    .walls(spacing, 0.5 * spacing)
                    .drag(Stokes::new(ETA)?)
                    .threads(1)
                    .integrator(if v.rigid {
                        Overdamped::rigid(RIGID_TOLERANCE)?
                    } else {
                        Overdamped::new()
                    });
                if dipoles {
                    builder = builder.dipoles(DipoleForce::new());
                }
                if v.rigid {
                    builder = builder.contacts(Hertz::new(opts.young, POISSON)?);
                } else if contacts {
                    builder = builder.contacts(HertzMindlin::new(opts.young, POISSON, v.friction)?);
                }
                Ok(builder.build()?)
            };
            let full = make(true, true)?;
            let dt_rec = full
                .time_step()
                .ok_or("the scene gives no time-step estimate")?
                .recommended();
            let dt = if v.rigid {
                dt_rec.min(opts.wall_step * R / (rate * gap))
            } else {
                dt_rec
            };
            let mut medians = Vec::new();
            let mut counts = Vec::new();
            let mut overlap = 0.0f64;
            let configs: &[(bool, bool)] = if v.rigid {
                &[(true, true), (false, true)]
            } else {
                &[(true, true), (false, true), (false, false)]
            };
            for &(dipoles, contacts) in configs {
                let mut sys = make(dipoles, contacts)?;
                let shear = ShearProtocol::new(ETA, dt)?;
                shear.apply(&mut sys, rate)?;
                let t0 = Instant::now();
                sys.run(20, dt, |_| {})?;
                // rounds of about 0.5 s (the CPU clock ticks at 10 ms)
                let per = t0.elapsed().as_secs_f64() / 20.0;
                let steps = ((0.5 / per) as u64).clamp(200, 1_000_000);
                counts.push(steps);
                let mut rounds = Vec::new();
                for _ in 0..5 {
                    let c0 = cputime::cpu_seconds();
                    sys.run(steps, dt, |_| {})?;
                    rounds.push((cputime::cpu_seconds() - c0) / steps as f64);
                    overlap = overlap.max(sys.contacts().max_relative_overlap);
                }
                rounds.sort_by(f64::total_cmp);
                medians.push(rounds[2]);
            }
            let ms = |x: f64| format!("{:.4}", x * 1e3);
            let (full_c, no_dip) = (medians[0], medians[1]);
            let (neither, contacts, rest) = if v.rigid {
                ("-".to_string(), "(with the rest)".to_string(), ms(no_dip))
            } else {
                (ms(medians[2]), ms(no_dip - medians[2]), ms(medians[2]))
            };
            println!(
                "| {} | {} | {dt:.3e} | {} | {} | {} | {neither} | {} | {contacts} | {rest} \
                 | {overlap:.2e} |",
                pos.len(),
                if v.rigid { "rigid" } else { "soft, friction" },
                counts
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(" / "),
                ms(full_c),
                ms(no_dip),
                ms(full_c - no_dip),
            );
        }
    }
    Ok(())
}

/// Positions \[m\], box, lattice spacing \[m\] and gap \[m\] of a prepared scene.
type Scene = (Vec<DVec3>, SimBox, f64, f64);

/// The prepared scene: `lattice` x `lattice` straight chains of `k` touching spheres
/// spanning the gap at volume fraction `phi`; returns the positions, the box, the lattice
/// spacing (also the wall spheres' spacing) \[m\] and the gap \[m\].
fn scene(lattice: usize, k: usize, phi: f64) -> Result<Scene, Box<dyn Error>> {
    // Scene: straight chains of touching spheres spanning the gap (the structure a field
    // builds; forming it from a random suspension takes ~1e5 steps at these time steps),
    // on a square lattice whose spacing a gives phi in the box between the wall planes.
    // The wall layers are square lattices of touching spheres of the same spacing a (radius
    // a / 2), and each chain stands in a hollow of four wall spheres at both ends, touching
    // them: a = sqrt(k V / (phi h)) and
    // h = 2 h_touch + (k - 1) 2R, solved by a few fixed-point passes.
    let bond = 2.0 * R * (1.0 + 1e-3);
    let v_part = mrfluid::consts::sphere_volume(R);
    let (mut spacing, mut h_touch, mut gap) = (1.2e-6, 0.5e-6, 6e-6);
    for _ in 0..50 {
        let l = spacing / 2f64.sqrt();
        // touching wall spheres: radius a / 2
        h_touch = ((R + 0.5 * spacing).powi(2) - l * l).max(0.0).sqrt();
        gap = 2.0 * (h_touch + 1e-9) + (k - 1) as f64 * bond;
        spacing = (k as f64 * v_part / (phi * gap)).sqrt();
    }
    let side = spacing * lattice as f64;
    let sim_box = SimBox::slab(side, side, 0.0, gap)?;
    let probe_walls = System::builder()
        .non_magnetic_particles(&[DVec3::new(0.5 * side, 0.5 * side, 0.5 * gap)], R)
        .sim_box(sim_box)
        .walls(spacing, 0.5 * spacing)
        .build()?;
    let origin = probe_walls.positions()[probe_walls.walls().particles.lower.start];
    let mut pos = Vec::new();
    for i in 0..lattice {
        for j in 0..lattice {
            for c in 0..k {
                pos.push(DVec3::new(
                    origin.x + (i as f64 + 0.5) * spacing,
                    origin.y + (j as f64 + 0.5) * spacing,
                    h_touch + 1e-9 + c as f64 * bond,
                ));
            }
        }
    }
    Ok((pos, sim_box, spacing, gap))
}

/// What one variant gave at one field.
struct FieldResult {
    field: f64,
    ramp: StrainRamp,
    curve: FlowCurve,
}

#[allow(clippy::too_many_arguments)]
fn build(
    pos: &[DVec3],
    sim_box: SimBox,
    wall_spacing: f64,
    iron: &Material,
    v: Variant,
    b: f64,
    young: f64,
    near: Option<f64>,
) -> Result<System, Box<dyn Error>> {
    let builder = System::builder()
        .magnetic_particles(pos, R, iron.clone())
        .applied_field(DVec3::new(0.0, 0.0, b))
        .sim_box(sim_box)
        .magnetic_boundary(MagneticBoundary::Poles)
        .walls(wall_spacing, 0.5 * wall_spacing)
        .dipoles(DipoleForce::new())
        .drag(Stokes::new(ETA)?)
        .integrator(if v.rigid {
            Overdamped::rigid(RIGID_TOLERANCE)?
        } else {
            Overdamped::new()
        });
    let builder = if v.friction == 0.0 {
        builder.contacts(Hertz::new(young, POISSON)?)
    } else {
        let law = HertzMindlin::new(young, POISSON, v.friction)?;
        match v.restitution {
            Some(e) => builder.contacts(law.with_restitution(e)?),
            None => builder.contacts(law),
        }
    };
    let builder = match near {
        Some(gc) => builder.near_contact(NearContact::new(gc)?),
        None => builder,
    };
    Ok(builder.build()?)
}

fn run(opts: &Options) -> Result<(), Box<dyn Error>> {
    let setup = if opts.quick {
        Setup {
            lattice: 2,
            per_chain: 5,
            fields: vec![0.1005, 0.2],
            masons: vec![0.1, 0.2, 0.4],
            strain: 0.15,
            rigid_strain: 1.0,
            rest_steps: 100,
            ramp_mason: 0.05,
            ramp_strain: 0.1,
        }
    } else {
        Setup {
            lattice: 3,
            per_chain: 5,
            fields: vec![0.0578, 0.1005, 0.2],
            masons: vec![0.05, 0.1, 0.2, 0.4],
            strain: 0.5,
            rigid_strain: 10.0,
            rest_steps: 200,
            ramp_mason: 0.02,
            ramp_strain: 0.2,
        }
    };
    let mut setup = setup;
    if let Some(k) = opts.lattice {
        setup.lattice = k;
    }
    if let Some(f) = &opts.fields {
        setup.fields = f.clone();
    }
    if let Some(m) = &opts.masons {
        setup.masons = m.clone();
    }
    if let Some(e) = opts.ramp_strain {
        setup.ramp_strain = e;
    }
    if let Some(e) = opts.strain {
        setup.strain = e;
        setup.rigid_strain = e;
    }
    let young = opts.young;
    std::fs::create_dir_all(&opts.out)
        .map_err(|e| format!("cannot create {}: {e}", opts.out.display()))?;
    let t_start = Instant::now();
    let (pos, sim_box, spacing, gap) = scene(setup.lattice, setup.per_chain, opts.phi)?;
    let side = sim_box.lengths().x;
    let wall_spacing = spacing;
    let n = pos.len();
    let phi = n as f64 * mrfluid::consts::sphere_volume(R) / (side * side * gap);
    let iron = Material::new(Tanh::new(MU0_MS / MU0, CHI)?, -1.0 / 3.0)?;
    let b_max = setup.fields.iter().copied().fold(0.0, f64::max);
    let probe = build(
        &pos,
        sim_box,
        wall_spacing,
        &iron,
        VARIANTS[1],
        b_max,
        young,
        opts.near,
    )?;
    let walls = probe.walls().particles;
    println!(
        "clutch: {n} iron spheres (R = {} um, tanh law mu0 Ms = {MU0_MS} T, chi = {CHI}) at phi \
         = {phi:.3}, box {:.1} x {:.1} um, gap {:.1} um, {} wall spheres; magnetic boundary {} \
         ({}); eta = {ETA} Pa s; Young {young:.1e} Pa, nu = {POISSON}; rigid tolerance \
         {RIGID_TOLERANCE:e} R; dt = the recommended step of each variant and field \
         (System::time_step), for the rigid variant at most what moves the wall {} R per step \
         at each point's rate (at rest and in the ramp: strain {RIGID_RAMP_STRAIN_STEP:e} per \
         ramp step)",
        R * 1e6,
        side * 1e6,
        side * 1e6,
        gap * 1e6,
        walls.lower.len() + walls.upper.len(),
        probe.magnetic_boundary(),
        probe.field_method_name(),
        opts.wall_step,
    );
    drop(probe);
    println!(
        "protocol per field: {} steps at rest, ramp at Mn = {} to strain {}, flow curve at Mn = \
         {:?}, strain {} per point ({} rigid)",
        setup.rest_steps,
        setup.ramp_mason,
        setup.ramp_strain,
        setup.masons,
        setup.strain,
        setup.rigid_strain
    );
    let csv = |name: &str, cols: &[(&str, &str)]| -> Result<_, Box<dyn Error>> {
        let path = opts.out.join(name);
        let file = std::fs::File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(CsvWriter::new(std::io::BufWriter::new(file), cols)?)
    };
    let mut flow_csv = csv(
        "flow_curves.csv",
        &[
            ("variant", ""),
            ("mu0 H_gap", "T"),
            ("H", "A/m"),
            ("shear rate", "1/s"),
            ("Mason number", ""),
            ("tau", "Pa"),
            ("tau error", "Pa"),
            ("block size", "samples"),
            ("plateau", ""),
            ("N", "Pa"),
            ("N error", "Pa"),
            ("strain", ""),
            ("transient strain", ""),
            ("settled", ""),
            ("largest overlap / R", ""),
            ("N1", "Pa"),
            ("N1 error", "Pa"),
            ("N2", "Pa"),
            ("N2 error", "Pa"),
        ],
    )?;
    let mut yield_csv = csv(
        "yield_stress.csv",
        &[
            ("variant", ""),
            ("mu0 H_gap", "T"),
            ("H", "A/m"),
            ("tau_y Bingham", "Pa"),
            ("tau_y error", "Pa"),
            ("eta_pl", "Pa s"),
            ("eta_pl error", "Pa s"),
            ("chi2/dof", ""),
            ("tau static (ramp peak)", "Pa"),
            ("ramp yielded", ""),
            ("Carlson fit", "Pa"),
            ("largest overlap / R", ""),
        ],
    )?;
    let mut ramp_csv = csv(
        "ramps.csv",
        &[
            ("variant", ""),
            ("mu0 H_gap", "T"),
            ("strain", ""),
            ("tau", "Pa"),
            ("tau smoothed", "Pa"),
            ("N", "Pa"),
        ],
    )?;

    let mut all: Vec<(usize, Vec<FieldResult>)> = Vec::new();
    let mut steps_total = 0u64;
    let mut cpu_steps = Vec::new();
    for &vi in &opts.variants {
        let v = VARIANTS[vi];
        let mut results = Vec::new();
        for &b in &setup.fields {
            // every field starts from the prepared chains (a field applied to the fluid at
            // rest), not from the state the previous field's flow curve left
            let mut sys = build(&pos, sim_box, wall_spacing, &iron, v, b, young, opts.near)?;
            let dt_rec = sys
                .time_step()
                .ok_or("the scene gives no time-step estimate")?
                .recommended();
            let beta = sphere_contrast(&iron, b / MU0);
            // Mn = eta gamma_dot / (2 mu0 beta^2 H^2): the rate of a Mason number
            let rate_of = |mn: f64| mn * 2.0 * MU0 * (beta * b / MU0).powi(2) / ETA;
            // the step that moves the wall wall_step R at `rate`
            let wall_dt = |rate: f64| opts.wall_step * R / (rate * gap);
            let ramp_rate = rate_of(setup.ramp_mason);
            // soft contacts: one step for the whole run, the recommended one (it is far
            // below the wall limit); rigid: at rest and in the ramp the recommended one capped
            // at a strain of RIGID_RAMP_STRAIN_STEP per step of the ramp, each flow-curve
            // point its own (below)
            let dt = if v.rigid {
                dt_rec.min(RIGID_RAMP_STRAIN_STEP / ramp_rate)
            } else {
                dt_rec
            };
            let strain_per_point = if v.rigid {
                setup.rigid_strain
            } else {
                setup.strain
            };
            let shear = ShearProtocol::new(ETA, dt)?;
            let label = format!("{} {b} T", v.name);
            let mut bar = Bar::new(label);
            let t_rest = Instant::now();
            let rest = shear
                .steady_until(&mut sys, 0.0, setup.rest_steps, |p| bar.observe(p))?
                .into_result()?;
            let per_step = t_rest.elapsed().as_secs_f64() / setup.rest_steps as f64;
            let ramp = shear
                .strain_ramp_until(&mut sys, ramp_rate, setup.ramp_strain, |p| bar.observe(p))?
                .into_result()?;
            let rates: Vec<f64> = setup.masons.iter().map(|m| rate_of(*m)).collect();
            let (curve, curve_steps) = if v.rigid {
                // one protocol per point, each at the largest step its rate allows
                let mut points = Vec::new();
                let mut steps = 0;
                for &rate in &rates {
                    let point = ShearProtocol::new(ETA, dt_rec.min(wall_dt(rate)))?;
                    let point_steps = point.point_steps(rate, strain_per_point);
                    let point = point.with_stress_tensor(tensor_every(point_steps))?;
                    steps += point_steps;
                    let c = point
                        .flow_curve_until(&mut sys, beta, &[rate], strain_per_point, |p| {
                            bar.observe(p)
                        })?
                        .into_result()?;
                    points.extend(c.points);
                }
                (FlowCurve::fit(&sys, beta, points), steps)
            } else {
                let fewest = rates
                    .iter()
                    .map(|g| shear.point_steps(*g, strain_per_point))
                    .min()
                    .unwrap_or(0);
                let c = shear
                    .with_stress_tensor(tensor_every(fewest))?
                    .flow_curve_until(&mut sys, beta, &rates, strain_per_point, |p| bar.observe(p))?
                    .into_result()?;
                let steps = rates
                    .iter()
                    .map(|g| shear.point_steps(*g, strain_per_point))
                    .sum::<u64>();
                (c, steps)
            };
            bar.finish();
            let steps =
                setup.rest_steps + ramp.series.len() as u64 * shear.sample_every() + curve_steps;
            steps_total += steps;
            cpu_steps.push((v.name, b, dt, steps, per_step));
            let h = b / MU0;
            for p in &curve.points {
                let nan = (f64::NAN, f64::NAN);
                let (n1, n2) = p.normal_stress_differences.unwrap_or((nan, nan));
                flow_csv.write_row(&[
                    vi as f64,
                    b,
                    h,
                    p.shear_rate,
                    p.mason_number,
                    p.shear_stress,
                    p.shear_stress_error,
                    p.block_size as f64,
                    f64::from(u8::from(p.plateau)),
                    p.normal_stress,
                    p.normal_stress_error,
                    p.strain,
                    p.transient_strain,
                    f64::from(u8::from(p.settled)),
                    p.max_overlap,
                    n1.0,
                    n1.1,
                    n2.0,
                    n2.1,
                ])?;
            }
            // at most about 500 rows per ramp (every sample of the ramp is in its statistics)
            let every = ramp.series.len().div_ceil(500).max(1);
            for k in (0..ramp.series.len()).step_by(every) {
                ramp_csv.write_row(&[
                    vi as f64,
                    b,
                    ramp.series.strain[k],
                    ramp.series.shear_stress[k],
                    ramp.smoothed[k],
                    ramp.series.normal_stress[k],
                ])?;
            }
            let overlap = curve
                .points
                .iter()
                .map(|p| p.max_overlap)
                .fold(ramp.max_overlap, f64::max);
            let (ty, tye, epl, eple, chi2) =
                curve
                    .bingham
                    .map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN), |f| {
                        (
                            f.yield_stress,
                            f.yield_stress_error,
                            f.plastic_viscosity,
                            f.plastic_viscosity_error,
                            f.chi2_per_dof,
                        )
                    });
            yield_csv.write_row(&[
                vi as f64,
                b,
                h,
                ty,
                tye,
                epl,
                eple,
                chi2,
                ramp.static_yield_stress,
                f64::from(u8::from(ramp.yielded)),
                carlson(phi, h),
                overlap,
            ])?;
            println!(
                "[{}] mu0 H = {b} T (H = {:.0} kA/m): rest tau {:.3e} Pa; static {:.4e} Pa at \
                 strain {:.3}{}; Bingham tau_y = {ty:.4e} +- {tye:.2e} Pa, eta_pl = {epl:.3e} \
                 Pa s (chi2/dof {chi2:.2}); Carlson {:.4e} Pa; largest overlap {overlap:.3e} R; \
                 {:.0} s; dt {dt:.3e} s (recommended {dt_rec:.3e} s{}), {steps} steps ({:.2} ms \
                 per step at rest)",
                v.name,
                h / 1e3,
                rest.shear_stress.mean,
                ramp.static_yield_stress,
                ramp.peak_strain,
                if ramp.yielded {
                    ""
                } else {
                    " (not yielded: lower bound)"
                },
                carlson(phi, h),
                t_start.elapsed().as_secs_f64(),
                if v.rigid {
                    format!(
                        "; points at {:?} s",
                        rates
                            .iter()
                            .map(|r| format!("{:.3e}", dt_rec.min(wall_dt(*r))))
                            .collect::<Vec<_>>()
                    )
                } else {
                    String::new()
                },
                per_step * 1e3
            );
            for p in &curve.points {
                println!(
                    "    gamma_dot {:.2e} 1/s  Mn {:.3e}  tau {:.4e} +- {:.2e} Pa (block {}{})  \
                     N {:.3e} Pa  strain {:.2} (transient {:.2}{}){}",
                    p.shear_rate,
                    p.mason_number,
                    p.shear_stress,
                    p.shear_stress_error,
                    p.block_size,
                    if p.plateau { "" } else { ", no plateau" },
                    p.normal_stress,
                    p.strain,
                    p.transient_strain,
                    if p.settled { "" } else { ", not settled" },
                    match p.normal_stress_differences {
                        Some(((n1, e1), (n2, e2))) => {
                            format!("  N1 {n1:.3e} +- {e1:.1e} Pa  N2 {n2:.3e} +- {e2:.1e} Pa")
                        }
                        None => String::new(),
                    },
                );
            }
            results.push(FieldResult {
                field: b,
                ramp,
                curve,
            });
        }
        all.push((vi, results));
    }
    flow_csv.flush()?;
    yield_csv.flush()?;
    ramp_csv.flush()?;

    // flow curves of the rigid variant if it ran (its points run longest), else the
    // friction variant, else the first that ran; one series per field
    let (main_vi, main) = all
        .iter()
        .find(|(vi, _)| VARIANTS[*vi].rigid)
        .or_else(|| all.iter().find(|(vi, _)| *vi == 1))
        .or(all.first())
        .ok_or("no contact model ran")?;
    let mut flow_plot = Plot::new(
        format!(
            "Flow curves, φ = {phi:.2}, N = {n}, ideal poles ({})",
            VARIANTS[*main_vi].name
        ),
        Axis::linear("shear rate γ̇ [1/s]"),
        Axis::linear("wall shear stress τ [Pa]"),
    )
    .legend(Legend::UpperLeft);
    for (k, r) in main.iter().enumerate() {
        let pts: Vec<(f64, f64)> = r
            .curve
            .points
            .iter()
            .map(|p| (p.shear_rate, p.shear_stress))
            .collect();
        let err: Vec<f64> = r
            .curve
            .points
            .iter()
            .map(|p| p.shear_stress_error)
            .collect();
        flow_plot.push(
            Series::scatter(format!("μ₀H = {} T", r.field), pts)
                .color(k)
                .y_errors(err),
        );
        if let Some(f) = r.curve.bingham {
            let g0 = 0.0;
            let g1 = r
                .curve
                .points
                .iter()
                .map(|p| p.shear_rate)
                .fold(0.0, f64::max);
            flow_plot.push(
                Series::line(
                    "",
                    vec![
                        (g0, f.yield_stress + f.plastic_viscosity * g0),
                        (g1, f.yield_stress + f.plastic_viscosity * g1),
                    ],
                )
                .color(k)
                .style(LineStyle::Dashed),
            );
        }
    }
    let flow_svg = opts.out.join("flow_curves.svg");
    flow_plot.save_svg(&flow_svg)?;

    // yield stress against H
    let h_max = b_max / MU0;
    let carlson_line: Vec<(f64, f64)> = (0..=50)
        .map(|k| {
            let h = h_max * 1.1 * k as f64 / 50.0;
            (h / 1e3, carlson(phi, h) / 1e3)
        })
        .collect();
    // Ginder-Davis saturation scale phi mu0 Ms^2 with the prefactor 0.086 (docs/rheology.md)
    let tau_sat = 0.086 * phi * (MU0_MS * MU0_MS / MU0);
    let mut yplot = Plot::new(
        format!("Yield stress, φ = {phi:.2}, N = {n}, ideal poles"),
        Axis::linear("H_gap [kA/m]"),
        Axis::linear("yield stress [kPa]"),
    )
    .legend(Legend::UpperLeft)
    .series(Series::line("Carlson fit (LORD, C = 1)", carlson_line).color(7))
    .series(
        Series::line(
            "Ginder–Davis saturation 0.086 φ μ₀M_s²",
            vec![(0.0, tau_sat / 1e3), (h_max * 1.1 / 1e3, tau_sat / 1e3)],
        )
        .color(7)
        .style(LineStyle::Dotted),
    )
    .series(
        Series::scatter(
            "MRF-132DG data sheet (second-hand)",
            vec![(46.0, 13.8), (80.0, 23.5)],
        )
        .color(6)
        .marker(Marker::Square),
    );
    for (vi, res) in all.iter().map(|(vi, r)| (*vi, r)) {
        let pts: Vec<(f64, f64)> = res
            .iter()
            .filter_map(|r| {
                r.curve
                    .bingham
                    .map(|f| (r.field / MU0 / 1e3, f.yield_stress / 1e3))
            })
            .collect();
        let err: Vec<f64> = res
            .iter()
            .filter_map(|r| r.curve.bingham.map(|f| f.yield_stress_error / 1e3))
            .collect();
        yplot.push(
            Series::line(format!("Bingham τ_y, {}", VARIANTS[vi].name), pts)
                .color(vi)
                .marker(Marker::Circle)
                .y_errors(err),
        );
        let stat: Vec<(f64, f64)> = res
            .iter()
            .map(|r| (r.field / MU0 / 1e3, r.ramp.static_yield_stress / 1e3))
            .collect();
        yplot.push(
            Series::line(format!("static (ramp peak), {}", VARIANTS[vi].name), stat)
                .color(vi)
                .style(LineStyle::Dashed)
                .marker(Marker::Triangle),
        );
    }
    let ysvg = opts.out.join("yield_stress.svg");
    yplot.save_svg(&ysvg)?;
    println!("cost (wall time per step measured over the steps at rest):");
    for (name, b, dt, steps, per_step) in &cpu_steps {
        println!(
            "    [{name}] mu0 H = {b} T: dt {dt:.3e} s, {steps} steps, {:.2} ms per step",
            per_step * 1e3
        );
    }
    println!(
        "magnetic boundary {}; {n} particles; {steps_total} steps in all; {:.1} s wall time; \
         wrote {}",
        MagneticBoundary::Poles,
        t_start.elapsed().as_secs_f64(),
        opts.out.display()
    );
    Ok(())
}
