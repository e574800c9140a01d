//! Changing a built system between steps (`System::set_wall_velocities`, `set_drag`,
//! `set_positions`): the change takes effect in the next step, the moments stay warm,
//! and a rejected change leaves the system exactly as it was.

mod common;

use std::ops::ControlFlow;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::{BuildError, DipoleForce, FluidVelocity, Hertz, Overdamped, SimBox, Stokes, System};

const ETA: f64 = 0.1; // [Pa s]

/// A magnetic suspension between two walls at rest, overdamped, in 0.2 T along z;
/// overlaps up to 0.1 R accepted (DEM states carry small Hertz overlaps).
fn gap_system() -> System {
    let (lx, ly, z_lo, z_hi) = (8e-6, 8e-6, 0.0, 6e-6);
    let pos = mrfluid::scene::random_suspension(0.15, A, lx, ly, z_lo + A, z_hi - A, 11).unwrap();
    System::builder()
        .magnetic_particles(&pos, A, iron())
        .sim_box(SimBox::slab(lx, ly, z_lo, z_hi).unwrap())
        .walls(2.0 * A, A)
        .allow_overlap(0.1)
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap()
}

#[test]
fn a_wall_velocity_set_between_steps_moves_the_wall_and_keeps_the_solve_warm() {
    let mut sys = gap_system();
    let dt = 0.5 * sys.time_step().unwrap().recommended();
    let mut warm = 0;
    for _ in 0..6 {
        warm = sys.step(dt).unwrap().field_evaluations;
    }
    let upper = sys.walls().particles.upper;
    let before: Vec<DVec3> = sys.positions()[upper.clone()].to_vec();
    let v = DVec3::new(0.01, 0.0, 0.0); // [m/s]
    sys.set_wall_velocities(DVec3::ZERO, v).unwrap();
    let r = sys.step(dt).unwrap();
    // the upper wall moved rigidly by v dt (lateral wrap: compare by minimum image; to
    // rounding of positions of order L = 8e-6 m: 1e-9 of v dt is far above 1e-16 L)
    for (p, q) in sys.positions()[upper.clone()].iter().zip(&before) {
        let d = sys.sim_box().minimum_image(*p - *q);
        assert!(
            (d - v * dt).length() <= 1e-9 * (v * dt).length(),
            "{d} vs {}",
            v * dt
        );
    }
    assert!(sys.walls().particles.upper == upper);
    assert_eq!(sys.velocities()[upper.start], v);
    // no cold solve: a fresh build of the same state (moments started from the isolated
    // spheres' values) needs more evaluations than the warm step, and the step after the
    // change needs at most one more than the steps before it (its positions moved as
    // little as in any step)
    assert!(
        r.field_evaluations <= warm + 1,
        "{} vs {warm}",
        r.field_evaluations
    );
    let mut cold = gap_system();
    cold.set_positions(&sys.positions()[..sys.n_mobile()])
        .unwrap();
    let cold_report = cold.solve_moments().unwrap();
    assert!(
        cold_report.field_evaluations > r.field_evaluations,
        "cold {} vs warm {}",
        cold_report.field_evaluations,
        r.field_evaluations
    );
}

#[test]
fn wall_velocities_are_validated_and_need_walls() {
    let mut sys = gap_system();
    let err = sys
        .set_wall_velocities(DVec3::ZERO, DVec3::new(f64::NAN, 0.0, 0.0))
        .unwrap_err();
    assert!(matches!(err, BuildError::Parameter(_)), "{err:?}");
    assert_eq!(
        sys.velocities()[sys.walls().particles.upper.start],
        DVec3::ZERO
    );
    let mut open = System::builder()
        .magnetic_particles(&[DVec3::ZERO], A, iron())
        .fluid_volume(1e-15)
        .build()
        .unwrap();
    assert!(matches!(
        open.set_wall_velocities(DVec3::ZERO, DVec3::X),
        Err(BuildError::Inconsistent { .. })
    ));
}

#[test]
fn a_new_drag_law_sets_the_overdamped_velocity_from_the_next_step() {
    // One free sphere, drag only: overdamped, its velocity is the fluid's (F = gamma (u -
    // v) = 0). Exact up to rounding: 1e-12 relative.
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::ZERO], A)
        .drag(
            Stokes::new(ETA)
                .unwrap()
                .with_flow(FluidVelocity::Uniform(DVec3::new(1e-3, 0.0, 0.0)))
                .unwrap(),
        )
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    sys.step(1e-6).unwrap();
    assert!((sys.velocities()[0].x - 1e-3).abs() <= 1e-15);
    let faster = Stokes::new(2.0 * ETA)
        .unwrap()
        .with_flow(FluidVelocity::Uniform(DVec3::new(0.0, -2e-3, 0.0)))
        .unwrap();
    sys.set_drag(faster).unwrap();
    let x0 = sys.positions()[0];
    sys.step(1e-6).unwrap();
    let v = sys.velocities()[0];
    assert!(
        (v - DVec3::new(0.0, -2e-3, 0.0)).length() <= 1e-12 * 2e-3,
        "{v}"
    );
    assert!((sys.positions()[0] - x0 - v * 1e-6).length() <= 1e-12 * 2e-9);
}

#[test]
fn the_time_step_follows_a_new_drag_law() {
    // Overdamped, contacts and drag: the limit is set by gamma / k, so a 10x more viscous
    // fluid allows a 10x longer step (the contact stiffness is unchanged). Equal to 1e-12.
    let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.0 * A)];
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    let before = sys.time_step().unwrap().limit();
    sys.set_drag(Stokes::new(10.0 * ETA).unwrap()).unwrap();
    let after = sys.time_step().unwrap().limit();
    assert!((after / before - 10.0).abs() <= 1e-12, "{after} / {before}");
}

#[test]
fn set_positions_validates_like_build_and_a_rejected_move_changes_nothing() {
    let mut sys = gap_system();
    sys.solve_moments().unwrap();
    let n = sys.n_mobile();
    let start = sys.positions().to_vec();
    let moments = sys.moments().to_vec();
    let mut bad = start[..n].to_vec();
    // particle 1 onto particle 0: a magnetic overlap
    bad[1] = bad[0] + DVec3::new(0.5 * A, 0.0, 0.0);
    assert!(matches!(
        sys.set_positions(&bad),
        Err(BuildError::Overlap { .. })
    ));
    // particle 0 into the lower wall
    let mut bad = start[..n].to_vec();
    bad[0].z = 0.2 * A;
    assert!(matches!(
        sys.set_positions(&bad),
        Err(BuildError::WallOverlap { particle: 0, .. })
    ));
    // outside the walls, non-finite, wrong length
    let mut bad = start[..n].to_vec();
    bad[0].z = -1e-6;
    assert!(matches!(
        sys.set_positions(&bad),
        Err(BuildError::OutsideBox { index: 0, .. })
    ));
    bad[0].z = f64::NAN;
    assert!(matches!(
        sys.set_positions(&bad),
        Err(BuildError::NonFinitePosition { index: 0, .. })
    ));
    assert!(matches!(
        sys.set_positions(&start[..n - 1]),
        Err(BuildError::Inconsistent { .. })
    ));
    // nothing changed
    assert_eq!(sys.positions(), &start[..]);
    assert_eq!(sys.moments(), &moments[..]);
    assert!(sys.is_solved());
}

#[test]
fn moved_positions_give_the_moments_of_a_fresh_build_there() {
    // Move every particle by 0.3 R along x (a rigid shift in a laterally periodic box:
    // the same configuration, so the moments must come out as before, and a fresh build at
    // the shifted positions must agree). Tolerance: the solver's 1e-8 relative residual
    // (default tolerance) on moments of order V Ms, with a safety factor of 100 for the
    // fast method's requested field accuracy (1e-7).
    let mut sys = gap_system();
    sys.solve_moments().unwrap();
    let n = sys.n_mobile();
    let shifted: Vec<DVec3> = sys.positions()[..n]
        .iter()
        .map(|p| *p + DVec3::new(0.3 * A, 0.0, 0.0))
        .collect();
    let before = sys.moments().to_vec();
    sys.set_positions(&shifted).unwrap();
    assert!(!sys.is_solved());
    // warm start: the old moments are a solution of the shifted configuration already
    let report = sys.solve_moments().unwrap();
    let scale = volume(A) * MS;
    let worst = sys
        .moments()
        .iter()
        .zip(&before)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-5 * scale, "worst {worst:e} of {scale:e}");
    let mut fresh = System::builder()
        .magnetic_particles(&shifted, A, iron())
        .sim_box(*sys.sim_box())
        .walls(2.0 * A, A)
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .build()
        .unwrap();
    fresh.solve_moments().unwrap();
    let worst = sys
        .moments()
        .iter()
        .zip(fresh.moments())
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-5 * scale, "worst {worst:e} of {scale:e}");
    assert!(report.field_evaluations < fresh.last_report().unwrap().field_evaluations);
}

#[test]
fn an_observer_can_stop_a_run_and_pass_its_error_through() {
    // run_until stops right after the step the observer broke on: the state equals that
    // of a plain run of exactly that many steps, bit for bit, and the Break value (here an
    // I/O error of a failing writer) comes back to the caller.
    let mut a = gap_system();
    let mut b = gap_system();
    let dt = 0.5 * a.time_step().unwrap().recommended();
    let stopped = a
        .run_until(50, dt, |s| {
            if s.step_count() == 7 {
                ControlFlow::Break(std::io::Error::other("disk full"))
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap();
    assert_eq!(
        stopped.map(|e| e.to_string()),
        Some("disk full".to_string())
    );
    b.run(7, dt, |_| {}).unwrap();
    assert_eq!(a.step_count(), 7);
    assert_eq!(a.positions(), b.positions());
    assert_eq!(a.moments(), b.moments());
    // never breaking: all steps, None
    let none: Option<()> = b.run_until(3, dt, |_| ControlFlow::Continue(())).unwrap();
    assert!(none.is_none() && b.step_count() == 10);
}
