//! Faults of `System::step`: invalid and too large time steps, overlaps beyond
//! `max_overlap` and particles through a wall are typed errors, the system is bitwise
//! unchanged afterwards, and the run continues with a smaller step exactly as if the failed
//! call had never happened.

mod dem_common;

use dem_common::{gamma, iron, ETA, NU, R, Y_SOFT};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{TimeStep, TimeStepScales};
use mrfluid::{DipoleForce, FluidVelocity, Hertz, Overdamped, SimBox, StepError, Stokes, System};

const B: f64 = 0.42;

/// A magnetic pair along the field, 0.2 R apart (surface to surface), overdamped.
fn pair(check_time_step: bool) -> System {
    let pos = [
        DVec3::new(0.0, 0.0, -1.1 * R),
        DVec3::new(0.0, 0.0, 1.1 * R),
    ];
    System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, B))
        .fluid_volume(1e-15)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .run_parameters(mrfluid::RunParameters {
            check_time_step,
            ..Default::default()
        })
        .build()
        .unwrap()
}

/// A good step for the pair: the recommended overdamped step at a 1e-7 N contact load.
fn good_dt() -> f64 {
    let scales = TimeStepScales::new(R, 7874.0)
        .unwrap()
        .with_contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .with_viscosity(ETA)
        .unwrap()
        .with_force(1e-7)
        .unwrap();
    TimeStep::estimate(&scales, &Overdamped::new())
        .unwrap()
        .recommended()
}

/// Everything `step` may change, as raw bits.
#[derive(Debug, PartialEq, Eq)]
struct State {
    positions: Vec<[u64; 3]>,
    velocities: Vec<[u64; 3]>,
    moments: Vec<[u64; 3]>,
    forces: Vec<[u64; 3]>,
    time: u64,
    steps: u64,
}

fn bits(v: &[DVec3]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect()
}

fn state(sys: &System) -> State {
    State {
        positions: bits(sys.positions()),
        velocities: bits(sys.velocities()),
        moments: bits(sys.moments()),
        forces: bits(sys.forces()),
        time: sys.time().to_bits(),
        steps: sys.step_count(),
    }
}

#[test]
fn invalid_time_steps_are_rejected_and_change_nothing() {
    let mut sys = pair(true);
    let dt = good_dt();
    sys.run(5, dt, |_| {}).unwrap();
    let before = state(&sys);
    for bad in [0.0, -0.0, -dt, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        match sys.step(bad) {
            Err(StepError::InvalidTimeStep { dt: got, .. }) => {
                assert!(got.to_bits() == bad.to_bits() || (got.is_nan() && bad.is_nan()))
            }
            other => panic!("dt = {bad}: expected InvalidTimeStep, got {other:?}"),
        }
        assert_eq!(state(&sys), before);
    }
    // the builder's stability check: 1 s is far above the contact relaxation limit
    match sys.step(1.0) {
        Err(StepError::TimeStepTooLarge { dt: got, limit, .. }) => {
            assert_eq!(got, 1.0);
            assert!(
                limit > dt && limit < 1e-5,
                "limit {limit:e} s vs good dt {dt:e} s"
            );
        }
        other => panic!("expected TimeStepTooLarge, got {other:?}"),
    }
    assert_eq!(state(&sys), before);
    sys.step(dt).unwrap();
    assert_eq!(sys.step_count(), 6);
}

#[test]
fn overlap_beyond_max_overlap_is_unstable_and_rolled_back() {
    let dt = good_dt();
    let mut sys = pair(false);
    let mut twin = pair(false);
    sys.run(3, dt, |_| {}).unwrap();
    twin.run(3, dt, |_| {}).unwrap();
    // closing speed 2 F/gamma: pick the step that turns the 0.2 R gap (minus the 3 steps
    // already taken) into an overlap of 0.5 R, beyond the default max_overlap of 0.3 R
    let f = sys.forces()[0].z; // attraction towards +z on the lower particle
    assert!(f > 0.0);
    let gap = (sys.positions()[1] - sys.positions()[0]).length() - 2.0 * R;
    let closing = 2.0 * f / gamma(ETA, R);
    let big = (gap + 0.5 * R) / closing;
    let before = state(&sys);
    match sys.step(big) {
        Err(StepError::Unstable { reason, step, .. }) => {
            assert!(reason.contains("overlap"), "reason: {reason}");
            // the overlap grew in this step: the diagnosis names the step, not the start
            assert!(reason.contains("in this step"), "reason: {reason}");
            assert_eq!(step, 4);
        }
        other => panic!("expected Unstable (overlap), got {other:?}"),
    }
    assert_eq!(state(&sys), before);
    // continue with the good step: the same trajectory as the twin that never failed, to
    // within the solver tolerance (the rollback drops the Anderson history that the next
    // solve of an uninterrupted run reuses, so the two runs' moments may differ by about the
    // relative residual 1e-8; over 20 steps that moves the spheres by far less than 1e-6 R).
    sys.run(20, dt, |_| {}).unwrap();
    twin.run(20, dt, |_| {}).unwrap();
    assert_eq!(sys.step_count(), twin.step_count());
    for (a, b) in sys.positions().iter().zip(twin.positions()) {
        assert!((*a - *b).length() < 1e-6 * R, "{a} vs {b}");
    }
    for (a, b) in sys.moments().iter().zip(twin.moments()) {
        assert!((*a - *b).length() < 1e-6 * b.length(), "{a} vs {b}");
    }
}

#[test]
fn particle_through_a_wall_is_unstable_and_rolled_back() {
    let (lx, ly, gap) = (5e-6, 5e-6, 4e-6);
    let v = 0.01; // flow towards the lower wall [m/s]
    let start = DVec3::new(2.2e-6, 2.6e-6, 1.5e-6);
    let build = || {
        System::builder()
            .non_magnetic_particles(&[start], R)
            .sim_box(SimBox::slab(lx, ly, 0.0, gap).unwrap())
            .walls(0.5e-6, 0.25e-6)
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(
                Stokes::new(ETA)
                    .unwrap()
                    .with_flow(FluidVelocity::Uniform(DVec3::new(0.0, 0.0, -v)))
                    .unwrap(),
            )
            .integrator(Overdamped::new())
            .build()
            .unwrap()
    };
    let mut sys = build();
    let mut twin = build();
    let dt = 1e-6; // 10 nm per step, far from any contact
    sys.run(2, dt, |_| {}).unwrap();
    twin.run(2, dt, |_| {}).unwrap();
    let before = state(&sys);
    // one step of 2.5 um puts the centre 0.98 um below the lower wall plane
    match sys.step(2.5e-6 / v) {
        Err(StepError::Unstable {
            reason, particle, ..
        }) => {
            assert!(reason.contains("wall"), "reason: {reason}");
            assert_eq!(particle, 0);
        }
        other => panic!("expected Unstable (wall), got {other:?}"),
    }
    assert_eq!(state(&sys), before);
    sys.run(10, dt, |_| {}).unwrap();
    twin.run(10, dt, |_| {}).unwrap();
    assert_eq!(state(&sys), state(&twin));
    // the exact free drift: 12 steps of v dt
    let z = sys.positions()[0].z;
    assert!((z - (start.z - 12.0 * v * dt)).abs() < 1e-18);
}

#[test]
fn absurd_time_step_without_the_check_does_not_panic() {
    // 1e300 s with the stability check off: whatever happens must be a value or a typed
    // error, and after an error the state must be the one before the call
    let mut sys = pair(false);
    sys.run(2, good_dt(), |_| {}).unwrap();
    let before = state(&sys);
    let result = sys.step(1e300);
    eprintln!("dt = 1e300 s: {result:?}");
    match result {
        Ok(_) => {
            for p in sys.positions() {
                assert!(p.is_finite());
            }
        }
        Err(e) => {
            assert!(
                matches!(e, StepError::Unstable { .. } | StepError::Moments(_)),
                "{e:?}"
            );
            assert_eq!(state(&sys), before);
        }
    }
}

#[test]
fn time_step_check_follows_a_field_switched_on_after_build() {
    // Built at zero field, then switched on: the stability limit must be the one of the
    // loaded contacts at 0.42 T, not the (much looser) one of the field-free build.
    let pos = [
        DVec3::new(0.0, 0.0, -1.1 * R),
        DVec3::new(0.0, 0.0, 1.1 * R),
    ];
    let build = |b: f64| {
        System::builder()
            .magnetic_particles(&pos, R, iron())
            .applied_field(DVec3::new(0.0, 0.0, b))
            .fluid_volume(1e-15)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(Stokes::new(ETA).unwrap())
            .integrator(Overdamped::new())
            .build()
            .unwrap()
    };
    // the limit at 0.42 T, read from the rejection of a huge step
    let limit = match build(B).step(1.0) {
        Err(StepError::TimeStepTooLarge { limit, .. }) => limit,
        other => panic!("expected TimeStepTooLarge, got {other:?}"),
    };
    let mut sys = build(0.0);
    sys.set_applied_field(DVec3::new(0.0, 0.0, B)).unwrap();
    match sys.step(3.0 * limit) {
        Err(StepError::TimeStepTooLarge { limit: got, .. }) => {
            assert!((got - limit).abs() <= 1e-12 * limit, "{got:e} vs {limit:e}")
        }
        other => panic!("expected TimeStepTooLarge at 3x the 0.42 T limit, got {other:?}"),
    }
    sys.step(0.2 * limit).unwrap();
}

#[test]
fn an_overlap_present_from_the_start_is_diagnosed_as_such() {
    // Built with allow_overlap(0.35) at a 0.32 R overlap, above the default
    // RunParameters::max_overlap of 0.3 R: the first step must not blame dt (any dt fails),
    // but name the start state and the two settings.
    let pos = [
        DVec3::new(0.0, 0.0, -0.84 * R),
        DVec3::new(0.0, 0.0, 0.84 * R),
    ];
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, B))
        .fluid_volume(1e-15)
        .allow_overlap(0.35)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    let before = state(&sys);
    let dt = 1e-3 * good_dt(); // tiny: the overlap cannot change within it
    match sys.step(dt) {
        Err(StepError::Unstable { reason, .. }) => {
            assert!(reason.contains("already present"), "reason: {reason}");
            assert!(
                reason.contains("max_overlap") && reason.contains("allow_overlap"),
                "{reason}"
            );
        }
        other => panic!("expected Unstable (start overlap), got {other:?}"),
    }
    assert_eq!(state(&sys), before);
}
