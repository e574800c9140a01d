//! Moment update policies during dynamics: `EveryKSteps(k)` re-solves the self-consistent
//! moments (Eqs. 7-10) exactly on every k-th step and holds them in between,
//! `Displacement(d)` re-solves once a particle has moved by more than d since the last
//! solve, and the linear-extrapolation predictor saves field evaluations on a smooth
//! trajectory.

mod dem_common;

use dem_common::{iron, ETA, NU, R, Y_SOFT};
use mrfluid::glam::DVec3;
use mrfluid::{
    DipoleForce, FluidVelocity, Hertz, MomentPolicy, Overdamped, Stokes, System, SystemBuilder,
};

/// A 3 x 3 x 3 cube of magnetic spheres at centre spacing `spacing` \[m\], centred at the
/// origin.
fn cube(spacing: f64) -> Vec<DVec3> {
    let mut p = Vec::new();
    for i in -1..=1 {
        for j in -1..=1 {
            for k in -1..=1 {
                p.push(spacing * DVec3::new(i as f64, j as f64, k as f64));
            }
        }
    }
    p
}

fn scene(spacing: f64, b: f64, flow: FluidVelocity) -> SystemBuilder {
    System::builder()
        .magnetic_particles(&cube(spacing), R, iron())
        .applied_field(DVec3::new(0.0, 0.0, b))
        .fluid_volume(1e-15)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap().with_flow(flow).unwrap())
        .integrator(Overdamped::new())
}

#[test]
fn every_k_steps_solves_on_every_fifth_step_only() {
    let mut sys = scene(3.0 * R, 0.42, FluidVelocity::Rest)
        .run_parameters(mrfluid::RunParameters {
            moment_policy: MomentPolicy::EveryKSteps(5),
            ..Default::default()
        })
        .build()
        .unwrap();
    let mut held = sys.moments().to_vec();
    for step in 1..=20u64 {
        let report = sys.step(1e-8).unwrap();
        assert_eq!(report.step, step);
        assert_eq!(report.moments_solved, step % 5 == 0, "step {step}");
        if step == 1 {
            // the first call also solves the initial configuration (from zero moments)
            assert!(report.field_evaluations > 1);
            held = sys.moments().to_vec();
        } else if report.moments_solved {
            // re-solved at the moved positions: the moments changed, and the step paid for
            // the solve plus one dipole-force evaluation
            assert_ne!(sys.moments(), &held[..]);
            assert!(report.field_evaluations >= 2);
            held = sys.moments().to_vec();
        } else {
            // held: bitwise the last solution, and only the dipole force was evaluated
            assert_eq!(sys.moments(), &held[..], "step {step}");
            assert_eq!(report.field_evaluations, 1, "step {step}");
        }
    }
}

#[test]
fn displacement_policy_solves_after_the_threshold_displacement() {
    // a uniform flow carries the cube along x at v; the dipole drift at 5 R spacing is
    // ~2e-3 m/s, 2 % of v, so after k steps every particle has moved k v dt (1 +- 0.02):
    // a threshold of 3.5 v dt is crossed on the 4th step after each solve
    let v = 0.1;
    let dt = 1e-7;
    let mut sys = scene(
        5.0 * R,
        0.42,
        FluidVelocity::Uniform(DVec3::new(v, 0.0, 0.0)),
    )
    // the spheres never touch here (5 R apart, carried by the flow), so the contact-based
    // stability limit of dt does not apply
    .run_parameters(mrfluid::RunParameters {
        moment_policy: MomentPolicy::Displacement(3.5 * v * dt),
        check_time_step: false,
        ..Default::default()
    })
    .build()
    .unwrap();
    let mut solved = Vec::new();
    for _ in 0..16 {
        let report = sys.step(dt).unwrap();
        if report.moments_solved {
            solved.push(report.step);
        }
    }
    assert_eq!(solved, vec![4, 8, 12, 16]);
}

/// Mean field evaluations per step over steps 3..=`steps` of a sheared cube (the first two
/// steps build the predictor's history).
fn mean_evaluations(predictor: bool, steps: u64) -> f64 {
    // plane Couette flow, 0.1 m/s across 3 R: neighbouring layers slide past each other by
    // 0.02 R per step, a smooth change of the geometry and so of the moments
    let flow = FluidVelocity::Couette {
        z_lo: -1.5 * R,
        v_lo: DVec3::new(-0.05, 0.0, 0.0),
        z_hi: 1.5 * R,
        v_hi: DVec3::new(0.05, 0.0, 0.0),
    };
    let mut sys = scene(3.0 * R, 0.14, flow)
        .run_parameters(mrfluid::RunParameters {
            moment_predictor: predictor,
            ..Default::default()
        })
        .build()
        .unwrap();
    let dt = 0.01 * R / 0.05;
    let mut total = 0usize;
    for step in 1..=steps {
        let report = sys.step(dt).unwrap();
        assert!(report.moments_solved);
        if step >= 3 {
            total += report.field_evaluations;
        }
    }
    assert_eq!(
        sys.contacts().count,
        0,
        "the trajectory must stay smooth (no contacts)"
    );
    total as f64 / (steps - 2) as f64
}

#[test]
fn predictor_saves_field_evaluations_on_a_smooth_trajectory() {
    let with = mean_evaluations(true, 40);
    let without = mean_evaluations(false, 40);
    eprintln!("mean field evaluations per step: {with:.2} with predictor, {without:.2} without");
    // each step costs the solve plus one dipole-force evaluation; the predictor starts the
    // solve from an O(dt^2) instead of an O(dt) guess, so it needs fewer iterations
    assert!(with < without, "{with} vs {without}");
}
