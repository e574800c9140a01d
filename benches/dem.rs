//! Criterion group `dem`: DEM dynamics of a random suspension at phi = 0.3 between two walls
//! (1 um iron spheres, tanh law chi_mat = 5.7, mu0 H = 0.42 T along z; dipole forces,
//! Hertz contacts with Y = 30 MPa, Stokes drag in 0.1 Pa s oil; overdamped, the
//! recommended step of `TimeStep` for the loaded contacts).
//!
//! - `step/N`: one `System::step` (moment solve with the predictor, all forces, drift,
//!   neighbour-list update, checks and the rollback snapshot). The system keeps evolving
//!   from one iteration to the next (chains form), as in a production run.
//! - The parts of a step, on the state reached by the `step` runs:
//!   - `moment_solve/N`: the self-consistent solve alone, warm-started from the solution at
//!     a field 1 % away (a system without force fields, so no forces are evaluated);
//!   - `field_evaluation/N`: one `fields` of the direct sum (Eq. 8), the unit of the solve;
//!   - `dipole_force/N`: one `fields_and_forces` of the direct sum (Eqs. 3-4 and 8);
//!   - `hertz/N`: Hertz forces over the contact neighbour list (walls included);
//!   - `neighbour_rebuild/N`: a full rebuild of that list;
//!   - `stokes_integrate/N`: fluid velocities and the overdamped drift (Eq. 5 as mobility).
//!
//! N = 1000 by default; `MRFLUID_BENCH_LARGE=1` adds N = 10 000 (a step then takes
//! seconds). Field evaluations per step are printed to stderr once per size. Short runs:
//! `cargo bench --bench dem -- --warm-up-time 1 --measurement-time 3`.

// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mrfluid::consts::{sphere_volume, IRON_DENSITY};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{MobileParticles, TimeStep, TimeStepScales};
use mrfluid::neighbour::NeighbourList;
use mrfluid::{
    ContactLaw, DipoleForce, DirectSum, FieldOperator, ForceContext, Hertz, Integrator, Material,
    Overdamped, SimBox, Stokes, System, Tanh, MU0,
};

const R: f64 = 0.5e-6;
const PHI: f64 = 0.3;
const B: f64 = 0.42;
const ETA: f64 = 0.1;
const YOUNG: f64 = 3e7;
const POISSON: f64 = 0.3;
const R_WALL: f64 = 0.5e-6;

fn iron() -> Material {
    Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap()
}

/// A suspension of about `n` spheres at PHI in a slab whose gap is about the lateral size.
fn scene(n: usize) -> (Vec<DVec3>, SimBox) {
    let volume = n as f64 * sphere_volume(R) / PHI;
    let gap = volume.cbrt();
    let l = (volume / gap).sqrt();
    let phi_gen = PHI * gap / (gap - 2.0 * R_WALL);
    let pos = mrfluid::scene::random_suspension(phi_gen, R, l, l, R_WALL, gap - R_WALL, 2024)
        .expect("valid benchmark scene");
    (pos, SimBox::slab(l, l, 0.0, gap).unwrap())
}

fn time_step() -> f64 {
    let m_iso = iron().magnetization(B / MU0) * sphere_volume(R);
    let load = 3.0 * MU0 * (1.5 * m_iso).powi(2) / (2.0 * std::f64::consts::PI * (2.0 * R).powi(4));
    let scales = TimeStepScales::new(R, IRON_DENSITY)
        .unwrap()
        .with_contacts(Hertz::new(YOUNG, POISSON).unwrap())
        .with_viscosity(ETA)
        .unwrap()
        .with_force(load)
        .unwrap();
    TimeStep::estimate(&scales, &Overdamped::new())
        .unwrap()
        .recommended()
}

fn sizes() -> Vec<usize> {
    let mut n = vec![1000];
    if std::env::var("MRFLUID_BENCH_LARGE").is_ok_and(|v| v == "1") {
        n.push(10_000);
    }
    n
}

/// The benchmark scene as a system: all three forces, walls, overdamped.
fn dem_system(pos: &[DVec3], sim_box: mrfluid::SimBox) -> System {
    System::builder()
        .magnetic_particles(pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, B))
        .sim_box(sim_box)
        .walls(2.0 * R_WALL, R_WALL)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(YOUNG, POISSON).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .expect("valid benchmark system")
}

fn bench_dem(c: &mut Criterion) {
    let mut group = c.benchmark_group("dem");
    group.sample_size(10);
    let dt = time_step();
    for n_target in sizes() {
        let (pos, sim_box) = scene(n_target);
        let n = pos.len();
        group.throughput(Throughput::Elements(n as u64));
        let mut sys = dem_system(&pos, sim_box);
        // the first step also solves the random configuration from zero moments
        sys.step(dt).expect("first step");
        let mut evals = 0;
        let probe = 5;
        for _ in 0..probe {
            evals += sys.step(dt).expect("stable step").field_evaluations;
        }
        eprintln!(
            "dem step/{n}: {} wall spheres, dt = {dt:.3e} s, {:.1} field evaluations per step",
            sys.len() - n,
            evals as f64 / probe as f64
        );

        group.bench_with_input(BenchmarkId::new("step", n), &n, |b, _| {
            b.iter(|| black_box(sys.step(dt).expect("stable step")))
        });
        let summary = sys.contacts();
        let (contacts, overlap) = (summary.count, summary.max_relative_overlap);
        eprintln!(
            "dem/{n}: after the step runs t = {:.3e} s, {contacts} contacts, largest overlap {overlap:.3} R",
            sys.time()
        );

        // The parts, on the evolved state.
        let positions = sys.positions().to_vec();
        let radii = sys.radii().to_vec();
        let n_mobile = sys.n_mobile();
        let moments = sys.moments().to_vec();
        let magnetic = &positions[..n];

        let mut solve_sys = System::builder()
            .magnetic_particles(magnetic, R, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::new(0.0, 0.0, B))
            .allow_overlap(0.5)
            .build()
            .expect("valid solve system");
        solve_sys.solve_moments().expect("solve");
        solve_sys
            .set_applied_field(DVec3::new(0.0, 0.0, 1.01 * B))
            .unwrap();
        let warm = solve_sys.solve_moments().expect("warm solve");
        eprintln!(
            "dem moment_solve/{n}: {} field evaluations per warm solve",
            warm.field_evaluations
        );
        let mut high = true;
        group.bench_with_input(BenchmarkId::new("moment_solve", n), &n, |b, _| {
            b.iter(|| {
                high = !high;
                let bz = if high { 1.01 * B } else { B };
                solve_sys
                    .set_applied_field(DVec3::new(0.0, 0.0, bz))
                    .unwrap();
                black_box(solve_sys.solve_moments().expect("warm solve"))
            })
        });

        let mut op = DirectSum::new();
        let mut fields = vec![DVec3::ZERO; n];
        let mut forces = vec![DVec3::ZERO; n];
        group.bench_with_input(BenchmarkId::new("field_evaluation", n), &n, |b, _| {
            b.iter(|| {
                op.fields(magnetic, &moments, &mut fields);
                black_box(fields[0])
            })
        });
        group.bench_with_input(BenchmarkId::new("dipole_force", n), &n, |b, _| {
            b.iter(|| {
                op.fields_and_forces(magnetic, &moments, &mut fields, &mut forces);
                black_box(forces[0])
            })
        });

        let skin = 0.3 * R;
        let mut list = NeighbourList::new(skin).unwrap();
        list.rebuild(&positions, &radii, n_mobile, &sim_box);
        let velocities = vec![DVec3::ZERO; positions.len()];
        let hertz = Hertz::new(YOUNG, POISSON).unwrap();
        let mut all_forces = vec![DVec3::ZERO; positions.len()];
        group.bench_with_input(BenchmarkId::new("hertz", n), &n, |b, _| {
            b.iter(|| {
                all_forces.fill(DVec3::ZERO);
                let ctx = ForceContext::new(&positions, &velocities, &radii)
                    .with_box(&sim_box)
                    .with_mobile(n_mobile)
                    .with_neighbours(&list);
                hertz.add_forces(&ctx, &mut all_forces);
                black_box(all_forces[0])
            })
        });
        group.bench_with_input(BenchmarkId::new("neighbour_rebuild", n), &n, |b, _| {
            b.iter(|| {
                list.rebuild(&positions, &radii, n_mobile, &sim_box);
                black_box(list.len())
            })
        });

        let stokes = Stokes::new(ETA).unwrap();
        let mut drag = vec![0.0; n_mobile];
        stokes.drag_coefficients(&radii[..n_mobile], &mut drag);
        let mut fluid = vec![DVec3::ZERO; n_mobile];
        let mut x = positions[..n_mobile].to_vec();
        let mut v = vec![DVec3::ZERO; n_mobile];
        let f = sys.forces()[..n_mobile].to_vec();
        let inv_mass = vec![1.0; n_mobile];
        group.bench_with_input(BenchmarkId::new("stokes_integrate", n), &n, |b, _| {
            b.iter(|| {
                stokes.fluid_velocities(&x, 0.0, &mut fluid);
                let mut p =
                    MobileParticles::new(&mut x, &mut v, &f, &inv_mass).with_drag(&drag, &fluid);
                Overdamped::new().drift(&mut p, dt);
                black_box(x[0])
            })
        });
    }
    group.finish();
}

/// Group `dem_step` (the performance issue's): one whole step per N, all three forces,
/// overdamped, with the system's automatic field method, `Throughput::Elements(N)`.
fn bench_dem_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("dem_step");
    group.sample_size(10);
    let dt = time_step();
    for n_target in sizes() {
        let (pos, sim_box) = scene(n_target);
        let n = pos.len();
        group.throughput(Throughput::Elements(n as u64));
        let mut sys = dem_system(&pos, sim_box);
        sys.step(dt).expect("first step");
        group.bench_with_input(BenchmarkId::new(sys.field_method_name(), n), &n, |b, _| {
            b.iter(|| black_box(sys.step(dt).expect("stable step")))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_dem, bench_dem_step);
criterion_main!(benches);
