//! Rigid contacts of the overdamped scheme (`Overdamped::rigid`, the projection of
//! `mrfluid::integrate::rigid`): the paper's iron spheres (tanh law, Eq. 12, chi = 5.7,
//! mu0 Ms = 1.709 T), point dipoles with self-consistent moments (Eqs. 7-10), Stokes drag
//! (Eq. 5), open boundary (no images; `fluid_volume` given for the magnetization only).
//!
//! What is tested: overlaps stay below 1 % of R in a chain pressed together at 1.4 T with
//! a step far above iron's Hertz limit; the rigid result equals soft Hertz extrapolated to
//! zero overlap; the constraint step never raises the fixed-moment dipole energy and its
//! forces do no work; typed errors and rollback; bitwise parity across thread counts.
//! Rigid flat walls (`RigidContacts::with_box_walls`, laterally periodic slabs, ideal poles
//! and non-magnetic walls): chains pressed onto the planes keep every overlap below the
//! tolerance; a pushed sphere rests on a plane in static balance, with the analytic contact
//! stress, and leaves it when pulled; typed build errors; bitwise parity across threads.

mod dem_common;

use dem_common::{iron, volume, ETA, R};
use mrfluid::glam::DVec3;
use mrfluid::integrate::RigidContacts;
use mrfluid::{
    BuildError, DipoleForce, Hertz, HertzMindlin, Integrator, MomentPolicy, Overdamped,
    RunParameters, StepError, Stokes, System,
};

/// The paper's strongest field \[T\].
const B_STRONG: f64 = 1.4;
/// Rigid-contact tolerance: overlaps projected below 1e-3 R.
const TOL: f64 = 1e-3;

/// `n` spheres along the field (z) with gaps of `gap` R and a lateral zigzag of `zig` R.
fn chain_positions(n: usize, gap: f64, zig: f64) -> Vec<DVec3> {
    (0..n)
        .map(|k| {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            DVec3::new(s * zig * R, 0.0, k as f64 * (2.0 + gap) * R)
        })
        .collect()
}

fn system(
    pos: &[DVec3],
    b: f64,
    integrator: impl Integrator + 'static,
    hertz_young: Option<f64>,
    run: RunParameters,
) -> System {
    let mut builder = System::builder()
        .magnetic_particles(pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, b))
        .fluid_volume(pos.len() as f64 * volume(R) / 0.1)
        .dipoles(DipoleForce::new())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(integrator)
        .run_parameters(run);
    if let Some(y) = hertz_young {
        builder = builder.contacts(Hertz::new(y, 0.29).unwrap());
    }
    builder.build().unwrap()
}

fn rigid() -> Overdamped {
    Overdamped::rigid(TOL).unwrap()
}

/// Largest overlap between consecutive spheres of the chain and the largest gap, both
/// relative to R (computed here from the positions, not by `System::contacts`).
fn chain_contacts(pos: &[DVec3]) -> (f64, f64) {
    let mut overlap = 0.0f64;
    let mut gap = 0.0f64;
    for w in pos.windows(2) {
        let d = (w[1] - w[0]).length();
        overlap = overlap.max((2.0 * R - d) / R);
        gap = gap.max((d - 2.0 * R) / R);
    }
    (overlap, gap)
}

/// Ten iron spheres along a 1.4 T field, started with gaps of 0.02 R and a zigzag of
/// 0.05 R, pressed together by their dipole attraction over 300 steps at the rigid
/// scheme's recommended step. Every overlap, at every step, stays below 1 % of R (the
/// issue's target; the projection's own tolerance is 0.1 %), the chain closes (every gap
/// below 1 % of R at the end) and straightens. The step is at least 10 times iron's
/// Hertz limit (the crate's estimate for the soft overdamped scheme at Y = 2.1e11 Pa, the
/// same scene and load scale), which the soft scheme refuses.
#[test]
fn chain_pressed_at_1_4_tesla_stays_below_one_percent_overlap() {
    let pos = chain_positions(10, 0.02, 0.05);
    let mut sys = system(&pos, B_STRONG, rigid(), None, RunParameters::default());
    let ts = sys.time_step().expect("a drift time bounds the rigid step");
    let dt = ts.recommended();
    let soft_iron = system(
        &pos,
        B_STRONG,
        Overdamped::new(),
        Some(2.1e11),
        RunParameters::default(),
    );
    let hertz_limit = soft_iron.time_step().unwrap().limit();
    eprintln!(
        "rigid dt = {dt:.3e} s (limit {:.3e} s), iron Hertz limit {hertz_limit:.3e} s: x{:.0}",
        ts.limit(),
        dt / hertz_limit
    );
    assert!(dt >= 10.0 * hertz_limit, "{dt} vs {hertz_limit}");
    let mut soft = soft_iron;
    assert!(matches!(
        soft.step(dt),
        Err(StepError::TimeStepTooLarge { .. })
    ));

    let mut worst = 0.0f64;
    let mut iterations = 0u32;
    for _ in 0..300 {
        let report = sys.step(dt).unwrap();
        let p = report
            .projection
            .expect("rigid steps report their projection");
        assert!(p.converged && p.residual <= TOL);
        iterations = iterations.max(p.iterations);
        let summary = sys.contacts().max_relative_overlap;
        let (own, _) = chain_contacts(sys.positions());
        // the system's summary is the largest overlap of any pair; in a straight chain it
        // is a consecutive one, so the two agree to rounding (1e-12 R)
        assert!((summary - own.max(0.0)).abs() < 1e-12, "{summary} vs {own}");
        worst = worst.max(summary);
        assert!(
            summary < 0.01,
            "overlap {summary} R at step {}",
            report.step
        );
    }
    let (_, gap) = chain_contacts(sys.positions());
    let lateral = sys
        .positions()
        .iter()
        .map(|p| p.x.hypot(p.y))
        .fold(0.0, f64::max);
    eprintln!(
        "largest overlap {worst:.2e} R, largest gap {gap:.2e} R, lateral {:.2e} R, \
         up to {iterations} iterations per projection",
        lateral / R
    );
    assert!(gap < 0.01, "the chain did not close: gap {gap} R");
    // a started zigzag of 0.05 R straightens under the field (the straight chain is the
    // energy minimum); the final offset is well below the initial one
    let spread = sys.positions().iter().map(|p| p.x).fold(f64::MIN, f64::max)
        - sys.positions().iter().map(|p| p.x).fold(f64::MAX, f64::min);
    assert!(spread < 0.05 * R, "lateral spread {} R", spread / R);

    // The constraint forces balance the dipole forces in the closed chain: the net force
    // on the lower half is the contact force across the middle minus the dipole pull of
    // the upper half, zero at rest. Per particle the velocity is (F + F_c)/gamma; the
    // projection leaves up to TOL R of overlap, which may change by TOL R per step, so the
    // net force on the half chain is bounded by 5 gamma TOL R / dt (five particles).
    let gamma = dem_common::gamma(ETA, R);
    let net_lower: f64 = sys.forces()[..5].iter().map(|f| f.z).sum();
    let pull: f64 = (sys.forces()[..5].iter())
        .zip(&sys.constraint_forces()[..5])
        .map(|(f, c)| f.z - c.z)
        .sum();
    let bound = 5.0 * gamma * TOL * R / dt;
    eprintln!(
        "dipole pull on the lower half {pull:.4e} N, net {net_lower:.3e} N, bound {bound:.3e} N"
    );
    assert!(pull > 0.0, "the upper half attracts the lower one");
    assert!(net_lower.abs() <= bound, "{net_lower} vs {bound}");
}

/// A pair of touching spheres at 45 degrees to a 1.4 T field swings into line with it
/// (the dipole torque) while staying in contact. The angle after a fixed time T, with
/// soft Hertz contacts at Y = 3e7, 3e8, 3e9 Pa (each at the crate's recommended step), is
/// extrapolated to zero overlap by the quadratic through the three (overlap, angle) points
/// (Hertz at fixed load: overlap ~ Y^(-2/3), and the angle is smooth in the overlap); the
/// rigid scheme gives that angle within the stated tolerance.
#[test]
fn rigid_equals_soft_hertz_extrapolated_to_zero_overlap() {
    let c = std::f64::consts::FRAC_1_SQRT_2 * 2.0 * R;
    let pos = [DVec3::ZERO, DVec3::new(c, 0.0, c)];
    let t_end = 1.5e-6;
    let angle = |sys: &System| {
        let d = sys.positions()[1] - sys.positions()[0];
        d.x.hypot(d.y).atan2(d.z).to_degrees()
    };
    let run = |mut sys: System, dt: f64| -> (f64, f64, f64) {
        let steps = (t_end / dt).ceil() as u64;
        let dt = t_end / steps as f64;
        let mut overlap = 0.0f64;
        for _ in 0..steps {
            sys.step(dt).unwrap();
            overlap = overlap.max(sys.contacts().max_relative_overlap);
        }
        // the mean overlap over the run's end: the structure's overlap (relative to R)
        let d = (sys.positions()[1] - sys.positions()[0]).length();
        (angle(&sys), (2.0 * R - d) / R, dt)
    };
    let mut soft = Vec::new();
    for y in [3e7, 3e8, 3e9] {
        let sys = system(
            &pos,
            B_STRONG,
            Overdamped::new(),
            Some(y),
            RunParameters::default(),
        );
        let dt = sys.time_step().unwrap().recommended();
        let (a, xi, dt) = run(sys, dt);
        eprintln!("soft Y = {y:.0e} Pa: dt = {dt:.3e} s, overlap {xi:.4} R, angle {a:.4} deg");
        soft.push((xi, a, dt));
    }
    // the quadratic through the three points, at overlap 0 (Lagrange)
    let [(x0, y0, _), (x1, y1, _), (x2, y2, dt_stiff)] = [soft[0], soft[1], soft[2]];
    let extrapolated = y0 * x1 * x2 / ((x0 - x1) * (x0 - x2))
        + y1 * x0 * x2 / ((x1 - x0) * (x1 - x2))
        + y2 * x0 * x1 / ((x2 - x0) * (x2 - x1));
    // the linear extrapolation from the two stiffest: an estimate of the error of the
    // extrapolation itself
    let linear = y2 - x2 * (y1 - y2) / (x1 - x2);
    let sys = system(&pos, B_STRONG, rigid(), None, RunParameters::default());
    let (a_rigid, xi_rigid, _) = run(sys, dt_stiff);
    let sys = system(&pos, B_STRONG, rigid(), None, RunParameters::default());
    let dt_big = sys.time_step().unwrap().recommended();
    let (a_big, _, dt_big) = run(sys, dt_big);
    let a0 = 45.0;
    eprintln!(
        "extrapolated {extrapolated:.4} deg (linear {linear:.4}), rigid {a_rigid:.4} deg at \
         dt = {dt_stiff:.3e} s (overlap {xi_rigid:.2e} R), {a_big:.4} deg at dt = {dt_big:.3e} s"
    );
    // the pair turned: a test of something
    assert!(a_rigid < a0 - 10.0, "angle {a_rigid}");
    // the rigid pair is touching to the projection's tolerance
    assert!(xi_rigid.abs() <= TOL, "{xi_rigid}");
    // Tolerance: 1 % of the angle swept (45 deg - angle). The extrapolation's own error is
    // estimated by the difference between the quadratic and the linear extrapolation
    // (printed), which must be smaller, so the tolerance is not hiding a bad fit.
    let swept = a0 - extrapolated;
    assert!(
        (extrapolated - linear).abs() < 0.01 * swept,
        "the extrapolation is not converged: {extrapolated} vs {linear}"
    );
    assert!(
        (a_rigid - extrapolated).abs() < 0.01 * swept,
        "rigid {a_rigid} vs extrapolated {extrapolated}"
    );
    // at the rigid scheme's own (much larger) recommended step the explicit-Euler error in
    // time shows: within 5 % of the angle swept (first order in dt; printed)
    assert!(
        (a_big - extrapolated).abs() < 0.05 * swept,
        "rigid at dt {dt_big}: {a_big} vs {extrapolated}"
    );
}

/// Ten spheres in a 0.42 T field, started on a loose helix so that they collide in all
/// directions, with the moments held fixed (solved once; `MomentPolicy::EveryKSteps` with
/// an unreachable period), so that the forces are exactly minus the gradient of the
/// fixed-moment dipole energy U (Eq. 2; `System::potential_energy`, where rigid contacts
/// add zero: the start and every step's end satisfy the constraints). Projected to 1e-9 R,
/// so that the tolerance's own overlap (released in the next step) does not enter.
///
/// What is tested: (1) over every step, the drift with the constraint step after it never
/// raises U (rounding allowance 1e-12 |U|), while U falls overall; (2) the work of the
/// constraint forces over the run, W = sum over steps of sum_i F_c,i . dr_i, is a
/// discretisation effect that vanishes with dt: in a lasting contact the pair normal is the
/// end-of-step one, so a pair turning by phi per step gets W = lambda 2R (1 - cos phi) > 0,
/// of order dt per unit time, while impacts (the approach stopped) give W < 0. The run is
/// repeated at dt / 2 over the same time; |W| / |Delta U| must be below 2 % and drop by at
/// least a factor 1.5 (first order: 2).
#[test]
fn constraint_step_adds_no_energy() {
    let pos: Vec<DVec3> = (0..10)
        .map(|k| {
            let t = k as f64 * 1.9;
            DVec3::new(1.6 * R * t.cos(), 1.6 * R * t.sin(), 1.3 * R * k as f64)
        })
        .collect();
    let run = RunParameters {
        moment_policy: MomentPolicy::EveryKSteps(u32::MAX),
        ..RunParameters::default()
    };
    let tight = RigidContacts::new(1e-9)
        .unwrap()
        .with_max_iterations(20_000)
        .unwrap();
    let relax = |refine: u32| {
        let mut sys = system(
            &pos,
            0.42,
            Overdamped::with_rigid_contacts(tight),
            None,
            run,
        );
        let dt = sys.time_step().unwrap().recommended() / refine as f64;
        sys.update_forces().unwrap();
        let mut u = sys.potential_energy();
        let u0 = u;
        let (mut projected, mut work) = (0, 0.0);
        for _ in 0..400 * refine {
            let before = sys.positions().to_vec();
            let report = sys.step(dt).unwrap();
            let u_new = sys.potential_energy();
            assert!(
                u_new <= u + 1e-12 * u.abs(),
                "energy rose at step {}: {u} -> {u_new}",
                report.step
            );
            u = u_new;
            for ((p, q), f) in sys
                .positions()
                .iter()
                .zip(&before)
                .zip(sys.constraint_forces())
            {
                work += f.dot(*p - *q);
            }
            if report.projection.is_some_and(|p| p.moved) {
                projected += 1;
            }
        }
        eprintln!(
            "dt = {dt:.3e} s: U {u0:.5e} -> {u:.5e} J, {projected} projecting steps, {} \
             contacts, overlap {:.2e} R, constraint work {work:.3e} J",
            sys.contacts().count,
            sys.contacts().max_relative_overlap
        );
        // contacts formed, and the constraint worked in most steps
        assert!(sys.contacts().count >= 5 && projected > 100 * refine);
        assert!(u < u0);
        work.abs() / (u0 - u)
    };
    let (coarse, fine) = (relax(1), relax(2));
    eprintln!("|W| / |Delta U|: {coarse:.3e} at dt, {fine:.3e} at dt / 2");
    assert!(coarse < 0.02, "{coarse}");
    assert!(fine < coarse / 1.5, "{fine} vs {coarse}");
}

/// One overlapping pair and nothing else (no forces, so the drift is zero): a single step
/// projects it exactly to touching in the mobility metric, each sphere moving in proportion
/// to its mobility 1/gamma = 1/(6 pi eta a), i.e. the small sphere (a = R/2) twice as far as
/// the large one (a = R), along the line of centres; the constraint forces are equal and
/// opposite, C / (w_i + w_j) / dt. The pair straddles the periodic x boundary of a slab, so
/// the minimum image is what is projected. Closed forms; tolerance 1e-9 relative (rounding
/// of positions of order L = 10 um against displacements of order 0.1 R).
#[test]
fn one_pair_is_projected_exactly_in_the_mobility_metric() {
    let l = 10e-6;
    let (a, b) = (R, 0.5 * R);
    let c = 0.1 * R; // initial overlap
    let d = a + b - c;
    // i near x = 0, j across the boundary at x = l - (d - 0.2 R); separation along x and z
    let dir = DVec3::new(0.6, 0.0, 0.8);
    let pi = DVec3::new(0.2 * R, 0.5 * l, 0.5 * l);
    let pj = pi - d * dir + DVec3::new(l, 0.0, 0.0);
    let mut sys = System::builder()
        .non_magnetic_particles(&[pi], a)
        .non_magnetic_particles(&[pj], b)
        .sim_box(mrfluid::SimBox::slab(l, l, 0.0, l).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(rigid())
        .allow_overlap(0.25)
        .build()
        .unwrap();
    let dt = 1e-6;
    let report = sys.step(dt).unwrap();
    let p = report.projection.unwrap();
    assert!(p.converged && p.moved && p.iterations == 1, "{p:?}");
    let (wi, wj) = (
        1.0 / dem_common::gamma(ETA, a),
        1.0 / dem_common::gamma(ETA, b),
    );
    let lambda = c / (wi + wj);
    let expect_i = pi + wi * lambda * dir;
    let expect_j = pj - wj * lambda * dir;
    let close = |x: DVec3, y: DVec3| (x - y).length() <= 1e-9 * c;
    let got = sys.positions();
    // j may have been wrapped back into the box: compare by minimum image
    let wrap = |v: DVec3| DVec3::new(v.x - l * (v.x / l).round(), v.y, v.z);
    assert!(close(got[0], expect_i), "{} vs {}", got[0], expect_i);
    assert!(
        wrap(got[1] - expect_j).length() <= 1e-9 * c,
        "{} vs {}",
        got[1],
        expect_j
    );
    // the small sphere moved twice as far
    let (di, dj) = (wrap(got[0] - pi).length(), wrap(got[1] - pj).length());
    assert!((dj / di - 2.0).abs() < 1e-9, "{dj} / {di}");
    // touching afterwards
    let sep = wrap(got[0] - got[1]).length();
    assert!((sep - (a + b)).abs() <= 1e-9 * c, "{sep}");
    let f = sys.constraint_forces();
    let f_expect = lambda / dt * dir;
    assert!((f[0] - f_expect).length() <= 1e-9 * f_expect.length());
    assert!((f[1] + f_expect).length() <= 1e-9 * f_expect.length());
    // and the velocities are the constraint's displacement over the step
    assert!((sys.velocities()[0] - wi * f_expect).length() <= 1e-9 * (wi * f_expect).length());
}

/// Bad input is a typed error; a projection that does not converge is a typed error and
/// leaves the system exactly as before the step.
#[test]
fn bad_input_is_typed_and_a_failed_projection_rolls_back() {
    for bad in [0.0, -1e-3, f64::NAN, f64::INFINITY, 0.5] {
        assert!(Overdamped::rigid(bad).is_err(), "tolerance {bad}");
    }
    assert!(RigidContacts::new(1e-3)
        .unwrap()
        .with_max_iterations(0)
        .is_err());
    // rigid contacts have no friction: a tangential law is refused
    let pos = chain_positions(2, 0.0, 0.0);
    let err = System::builder()
        .magnetic_particles(&pos, R, iron())
        .fluid_volume(1e-15)
        .dipoles(DipoleForce::new())
        .contacts(HertzMindlin::new(3e7, 0.29, 0.5).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(rigid())
        .build()
        .unwrap_err();
    assert!(matches!(err, BuildError::Inconsistent { .. }), "{err}");

    // one iteration to a tolerance of 1e-9 R cannot resolve a chain pressed at 1.4 T
    let strict = Overdamped::with_rigid_contacts(
        RigidContacts::new(1e-9)
            .unwrap()
            .with_max_iterations(1)
            .unwrap(),
    );
    let pos = chain_positions(10, 0.0, 0.05);
    let mut sys = system(&pos, B_STRONG, strict, None, RunParameters::default());
    let dt = sys.time_step().unwrap().recommended();
    sys.update_forces().unwrap();
    let (x, v, f) = (
        sys.positions().to_vec(),
        sys.velocities().to_vec(),
        sys.forces().to_vec(),
    );
    let c = sys.constraint_forces().to_vec();
    let err = sys.step(dt).unwrap_err();
    assert!(
        matches!(err, StepError::ContactsNotConverged { iterations: 1, .. }),
        "{err}"
    );
    eprintln!("{err}");
    assert_eq!(sys.positions(), &x[..]);
    assert_eq!(sys.velocities(), &v[..]);
    assert_eq!(sys.forces(), &f[..]);
    assert_eq!(sys.constraint_forces(), &c[..]);
    assert_eq!(sys.step_count(), 0);
}

/// A cluster of 27 spheres (a loose 3 x 3 x 3 lattice) collapsing in a 1.4 T field: with
/// the dipole sums on 1 and on 2 threads the trajectories, velocities and constraint forces
/// are the same bit for bit (the projection sweeps the pairs in list order on one thread).
#[cfg(feature = "rayon")]
#[test]
fn one_and_two_threads_give_identical_bits() {
    let pos: Vec<DVec3> = (0..27)
        .map(|k| {
            let (i, j, l) = (k % 3, (k / 3) % 3, k / 9);
            DVec3::new(i as f64, j as f64, l as f64) * 2.1 * R
                + DVec3::new(0.01 * R * (k % 5) as f64, 0.0, 0.0)
        })
        .collect();
    let go = |threads: usize| {
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, iron())
            .applied_field(DVec3::new(0.0, 0.0, B_STRONG))
            .fluid_volume(27.0 * volume(R) / 0.1)
            .dipoles(DipoleForce::new())
            .drag(Stokes::new(ETA).unwrap())
            .integrator(rigid())
            .field_operator(mrfluid::DirectSum::new().with_threads(threads))
            .build()
            .unwrap();
        let dt = sys.time_step().unwrap().recommended();
        let mut moved = 0;
        for _ in 0..60 {
            if sys.step(dt).unwrap().projection.unwrap().moved {
                moved += 1;
            }
        }
        (
            sys.positions().to_vec(),
            sys.velocities().to_vec(),
            sys.constraint_forces().to_vec(),
            moved,
        )
    };
    let (a, b) = (go(1), go(2));
    assert!(a.3 > 10, "the projection worked in {} steps", a.3);
    let bits = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    };
    assert_eq!(bits(&a.0), bits(&b.0));
    assert_eq!(bits(&a.1), bits(&b.1));
    assert_eq!(bits(&a.2), bits(&b.2));
}

// ---------------------------------------------------------------------------------------
// Rigid flat walls (`RigidContacts::with_box_walls`): the z faces of a slab as planes.

/// The rigid scheme with the box's z faces as rigid planes, tolerance `TOL`.
fn rigid_walls() -> Overdamped {
    Overdamped::with_rigid_contacts(RigidContacts::new(TOL).unwrap().with_box_walls(true))
}

/// Largest sphere-pair overlap (minimum image laterally, period `l`) and largest
/// sphere-plane overlap, both relative to R, computed here from the positions.
fn pair_and_plane_overlaps(pos: &[DVec3], l: f64, z_lo: f64, z_hi: f64) -> (f64, f64) {
    let mut pair = f64::NEG_INFINITY;
    for i in 0..pos.len() {
        for j in 0..i {
            let mut d = pos[i] - pos[j];
            d.x -= l * (d.x / l).round();
            d.y -= l * (d.y / l).round();
            pair = pair.max((2.0 * R - d.length()) / R);
        }
    }
    let plane = pos
        .iter()
        .map(|p| (R - (p.z - z_lo)).max(R - (z_hi - p.z)) / R)
        .fold(f64::NEG_INFINITY, f64::max);
    (pair, plane)
}

/// A chain of five iron spheres in a laterally periodic slab at 1.4 T with rigid planes.
/// `Poles`: gap 10.2 R, the chain along z with gaps of 0.04 R and 0.02 R to each plane; the
/// spheres attract their pole images, so the end spheres are pressed onto the planes.
/// `Slab`: gap 9 R, the chain tilted (its centres span 8.16 R > 7 R along it); the field
/// turns it towards z and presses both ends into the non-magnetic planes.
fn chain_in_slab(boundary: mrfluid::MagneticBoundary, threads: usize) -> (System, f64, f64) {
    use mrfluid::MagneticBoundary;
    let (gap, l, dir) = match boundary {
        MagneticBoundary::Poles => (10.2 * R, 8.0 * R, DVec3::Z),
        _ => {
            let c: f64 = 6.9 / 8.16;
            (9.0 * R, 12.0 * R, DVec3::new((1.0 - c * c).sqrt(), 0.0, c))
        }
    };
    let (z_lo, z_hi) = (-0.5 * gap, 0.5 * gap);
    let first = DVec3::new(0.0, 0.0, z_lo + 1.02 * R);
    let pos: Vec<DVec3> = (0..5)
        .map(|k| {
            let zig = if k % 2 == 0 { 0.05 * R } else { -0.05 * R };
            first + (2.04 * R * k as f64) * dir + DVec3::new(0.0, zig, 0.0)
        })
        .collect();
    let mut builder = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, B_STRONG))
        .sim_box(mrfluid::SimBox::slab(l, l, z_lo, z_hi).unwrap())
        .magnetic_boundary(boundary)
        .dipoles(DipoleForce::new())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(rigid_walls());
    if threads > 0 {
        builder = builder.threads(threads);
    }
    (builder.build().unwrap(), z_lo, z_hi)
}

/// Chains pressed onto rigid planes at 1.4 T, between ideal poles and between non-magnetic
/// walls: over 200 steps at the rigid scheme's recommended step every sphere-pair and
/// sphere-plane overlap (computed here from the positions) stays within the tolerance TOL
/// = 0.1 % of R (plus 1e-12 R for the rounding of distances of order R), well inside the
/// issue's 1 %: the projection stops only when a measuring pass confirms every constraint
/// within TOL at the positions it returns (without that pass, a plane correction at the
/// end of a sweep left pairs at up to 1.6 TOL in the paper's pole cells). The planes
/// carry load at the end (the ends touch them, within 1 % of R, and the spheres push the
/// lower plane down and the upper one up), the sum of all constraint forces on the
/// spheres equals minus the planes' reactions (pair constraints cancel in pairs; rounding,
/// 1e-9 of the largest force), and `System::stress` reports the same largest overlap.
#[test]
fn chains_pressed_onto_rigid_planes_keep_overlaps_below_tolerance() {
    use mrfluid::MagneticBoundary;
    for boundary in [MagneticBoundary::Poles, MagneticBoundary::Slab] {
        let (mut sys, z_lo, z_hi) = chain_in_slab(boundary, 0);
        let l = sys.sim_box().lengths().x;
        let dt = sys
            .time_step()
            .expect("a drift time bounds the step")
            .recommended();
        let (mut worst_pair, mut worst_plane) = (0.0f64, 0.0f64);
        let mut plane_steps = 0;
        for _ in 0..200 {
            let report = sys.step(dt).unwrap();
            let p = report.projection.unwrap();
            assert!(p.converged && p.residual <= TOL, "{p:?}");
            let (pair, plane) = pair_and_plane_overlaps(sys.positions(), l, z_lo, z_hi);
            worst_pair = worst_pair.max(pair);
            worst_plane = worst_plane.max(plane);
            assert!(
                pair <= TOL + 1e-12 && plane <= TOL + 1e-12,
                "{boundary:?} step {}: pair {pair} R, plane {plane} R",
                report.step
            );
            let s = sys.stress();
            assert_eq!(s.magnetic_boundary, boundary);
            assert!(
                (s.max_relative_overlap - pair.max(plane).max(0.0)).abs() < 1e-12,
                "{} vs {pair}, {plane}",
                s.max_relative_overlap
            );
            if sys.rigid_wall_forces().lower != DVec3::ZERO {
                plane_steps += 1;
            }
        }
        let w = sys.rigid_wall_forces();
        let (_, plane) = pair_and_plane_overlaps(sys.positions(), l, z_lo, z_hi);
        eprintln!(
            "{boundary:?}: largest pair overlap {worst_pair:.2e} R, plane {worst_plane:.2e} R; \
             final plane overlap {plane:.2e} R; plane forces {:.3e} / {:.3e} N; \
             lower plane loaded in {plane_steps} of 200 steps",
            w.lower.z, w.upper.z
        );
        assert!(plane > -0.01, "the chain left the planes: {plane} R");
        assert!(w.lower.z < 0.0 && w.upper.z > 0.0, "{w:?}");
        assert!(w.lower.x == 0.0 && w.lower.y == 0.0 && w.upper.truncate() == glam_zero());
        let total: DVec3 = sys.constraint_forces().iter().copied().sum();
        let scale = sys
            .constraint_forces()
            .iter()
            .map(|f| f.length())
            .fold(0.0, f64::max);
        assert!(
            (total + w.lower + w.upper).length() <= 1e-9 * scale,
            "{total} vs {w:?}"
        );
    }
}

fn glam_zero() -> mrfluid::glam::DVec2 {
    mrfluid::glam::DVec2::ZERO
}

/// A constant push along z on each of two spheres, switched at `t_flip` \[s\]: sphere 0 is
/// pushed down with `push` \[N\] (towards the lower plane), sphere 1 up (towards the upper
/// one); after `t_flip` both pushes reverse (away from the planes).
#[derive(Debug)]
struct Push {
    push: f64,
    t_flip: f64,
}

impl mrfluid::ForceField for Push {
    fn name(&self) -> &'static str {
        "push"
    }
    fn add_forces(&mut self, ctx: &mut mrfluid::ForceContext<'_>, forces: &mut [DVec3]) {
        let s = if ctx.time() < self.t_flip { 1.0 } else { -1.0 };
        forces[0].z -= s * self.push;
        forces[1].z += s * self.push;
    }
}

/// One sphere pushed onto each rigid plane by a constant force P = 1e-9 N (no magnetism),
/// started 0.33 R from it: the drift moves a sphere P dt / gamma = R/20 per step (dt =
/// t_d/20, t_d = gamma R / P). Once on the plane, at every later step: the constraint force is exactly minus the push (static
/// balance; tolerance 1e-9 relative, the rounding of a correction of R/20 computed from
/// positions of order R), the sphere sits R from the plane (1e-9 R; the projection of one
/// constraint is exact, far inside the tolerance TOL), its velocity is zero (1e-9 of
/// P/gamma), the planes feel -P and +P, and the contact stress is the analytic virial of
/// the two plane contacts, sigma_zz = -2 P R / V with V = L^2 h (force times lever R; 1e-9
/// relative), every other component zero. When the pushes reverse the spheres leave the
/// planes at once, moving R/20 per step with no constraint force (no sticking).
#[test]
fn a_pushed_sphere_rests_on_the_rigid_plane_and_leaves_it_when_pulled() {
    let (l, h) = (10.0 * R, 6.0 * R);
    let (z_lo, z_hi) = (0.0, h);
    let p = 1e-9;
    let gamma = dem_common::gamma(ETA, R);
    let dt = gamma * R / p / 20.0;
    let n_on = 20;
    let pos = [
        DVec3::new(0.0, 0.0, z_lo + 1.33 * R),
        DVec3::new(5.0 * R, 0.0, z_hi - 1.33 * R),
    ];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .sim_box(mrfluid::SimBox::slab(l, l, z_lo, z_hi).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(rigid_walls())
        .force(Push {
            push: p,
            t_flip: (n_on as f64 - 0.5) * dt,
        })
        .build()
        .unwrap();
    let v = l * l * h;
    let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-9 * scale;
    let mut resting = 0;
    let on_planes = |x: &[DVec3]| x[0].z - z_lo <= 1.000001 * R && z_hi - x[1].z <= 1.000001 * R;
    for _ in 0..n_on {
        // resting: on the planes already before this step (not the step that lands)
        let was_on = on_planes(sys.positions());
        sys.step(dt).unwrap();
        let x = sys.positions();
        if !on_planes(x) {
            assert_eq!(sys.constraint_forces(), &[DVec3::ZERO; 2][..]);
            continue;
        }
        if !was_on {
            continue;
        }
        resting += 1;
        let f = sys.constraint_forces();
        assert!(close(f[0].z, p, p) && close(f[1].z, -p, p), "{f:?}");
        assert!(f[0].truncate() == glam_zero() && f[1].truncate() == glam_zero());
        assert!(
            close(x[0].z - z_lo, R, R) && close(z_hi - x[1].z, R, R),
            "{x:?}"
        );
        let vel = sys.velocities();
        assert!(vel[0].length() <= 1e-9 * p / gamma && vel[1].length() <= 1e-9 * p / gamma);
        let w = sys.rigid_wall_forces();
        assert!(close(w.lower.z, -p, p) && close(w.upper.z, p, p), "{w:?}");
        // the wall-particle report has no wall particles here: the planes are not in it
        assert_eq!(sys.walls().force.lower, DVec3::ZERO);
        let s = sys.stress();
        let szz = -2.0 * p * R / v;
        assert!(
            close(s.contact.z_axis.z, szz, szz.abs()),
            "{} vs {szz}",
            s.contact
        );
        for (r, c) in [
            (0, 0),
            (1, 1),
            (0, 1),
            (1, 0),
            (0, 2),
            (2, 0),
            (1, 2),
            (2, 1),
        ] {
            assert_eq!(s.contact.col(c)[r], 0.0, "sigma_{r}{c}");
        }
        assert!(s.max_relative_overlap <= 1e-9, "{}", s.max_relative_overlap);
    }
    // 0.33 R at R/20 per step: landing in step 7, resting in steps 8 to 20
    assert_eq!(resting, n_on - 7, "rested in {resting} steps");
    // reversed: both leave their planes, R/20 per step, with no constraint force
    for k in 1..=5 {
        sys.step(dt).unwrap();
        let x = sys.positions();
        assert_eq!(sys.constraint_forces(), &[DVec3::ZERO; 2][..]);
        assert_eq!(sys.rigid_wall_forces().lower, DVec3::ZERO);
        let lift = k as f64 * R / 20.0;
        assert!(close(x[0].z - z_lo, R + lift, R), "{}", x[0].z);
        assert!(close(z_hi - x[1].z, R + lift, R), "{}", x[1].z);
        assert_eq!(sys.stress().contact, mrfluid::glam::DMat3::ZERO);
    }
}

/// Rigid planes need a box with walls, and a gap that holds the largest mobile sphere:
/// both are typed build errors; without the option the planes do nothing.
#[test]
fn rigid_planes_without_a_walled_box_are_a_typed_error() {
    let pos = chain_positions(2, 0.5, 0.0);
    let err = System::builder()
        .non_magnetic_particles(&pos, R)
        .drag(Stokes::new(ETA).unwrap())
        .integrator(rigid_walls())
        .build()
        .unwrap_err();
    assert!(matches!(err, BuildError::Inconsistent { .. }), "{err}");
    eprintln!("{err}");
    // a sphere of radius R in a gap of 1.5 R: no position satisfies both planes
    let err = System::builder()
        .non_magnetic_particles(&[DVec3::new(0.0, 0.0, 0.75 * R)], 0.5 * R)
        .non_magnetic_particles(&[DVec3::new(4.0 * R, 0.0, 0.75 * R)], R)
        .sim_box(mrfluid::SimBox::slab(10.0 * R, 10.0 * R, 0.0, 1.5 * R).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(rigid_walls())
        .allow_overlap(0.4)
        .build();
    assert!(
        matches!(err, Err(BuildError::Parameter(_))),
        "{:?}",
        err.map(|_| ())
    );
}

/// The Poles chain of the wall test with the periodic dipole sums on 1 and on 2 threads:
/// positions, velocities, constraint forces and plane reactions bitwise equal over 60
/// steps (the projection sweeps pairs and planes in a fixed order on one thread).
#[cfg(feature = "rayon")]
#[test]
fn rigid_planes_give_identical_bits_on_one_and_two_threads() {
    let go = |threads: usize| {
        let (mut sys, _, _) = chain_in_slab(mrfluid::MagneticBoundary::Poles, threads);
        let dt = sys.time_step().unwrap().recommended();
        let mut loaded = 0;
        for _ in 0..60 {
            sys.step(dt).unwrap();
            if sys.rigid_wall_forces().lower != DVec3::ZERO {
                loaded += 1;
            }
        }
        let w = sys.rigid_wall_forces();
        (
            sys.positions().to_vec(),
            sys.velocities().to_vec(),
            sys.constraint_forces().to_vec(),
            vec![w.lower, w.upper],
            loaded,
        )
    };
    let (a, b) = (go(1), go(2));
    assert!(a.4 > 10, "the lower plane was loaded in {} steps", a.4);
    let bits = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    };
    assert_eq!(bits(&a.0), bits(&b.0));
    assert_eq!(bits(&a.1), bits(&b.1));
    assert_eq!(bits(&a.2), bits(&b.2));
    assert_eq!(bits(&a.3), bits(&b.3));
}
