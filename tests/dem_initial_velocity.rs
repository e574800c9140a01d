//! Initial velocities: a head-on elastic collision of two equal spheres exchanges their
//! velocities (momentum and energy conservation for equal masses), through `System::step`.

use mrfluid::glam::DVec3;
use mrfluid::{BuildError, Hertz, System, VelocityVerlet};

#[test]
fn equal_spheres_exchange_velocities_in_a_head_on_collision() {
    let r = 0.5e-6;
    let v = 1e-3; // [m/s]
    let pos = [
        DVec3::new(-1.00001 * r, 0.0, 0.0),
        DVec3::new(1.00001 * r, 0.0, 0.0),
    ];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, r)
        .initial_velocities(&[DVec3::new(v, 0.0, 0.0), DVec3::new(-v, 0.0, 0.0)])
        .contacts(Hertz::new(1e8, 0.3).unwrap())
        .integrator(VelocityVerlet::new())
        .run_parameters(mrfluid::RunParameters {
            check_time_step: false,
            ..Default::default()
        })
        .build()
        .unwrap();
    // Contact after 5e-9 s; the Hertz collision lasts t_c (Hertz::collision_time);
    // dt resolves it with ~1000 steps, and the run lasts until the spheres separate again.
    let m = 7874.0 * mrfluid::consts::sphere_volume(r);
    let hertz = Hertz::new(1e8, 0.3).unwrap();
    let t_c = hertz.collision_time(r, r, m, m, 2.0 * v);
    let dt = t_c / 1000.0;
    let steps = ((5e-9 + 1.5 * t_c) / dt) as u64;
    sys.run(steps, dt, |_| {}).unwrap();
    assert_eq!(sys.contacts().count, 0, "the spheres must have separated");
    let vel = sys.velocities();
    // Velocity Verlet with a contact resolved in ~1000 steps: velocities exchanged to 1e-4
    // relative (energy error O((dt/t_c)^2) ~ 1e-6, asserted loosely).
    assert!((vel[0].x + v).abs() < 1e-4 * v, "{:?}", vel[0]);
    assert!((vel[1].x - v).abs() < 1e-4 * v, "{:?}", vel[1]);
    assert!(vel[0].y == 0.0 && vel[0].z == 0.0);
    // momentum: exactly zero up to rounding
    assert!((vel[0].x + vel[1].x).abs() < 1e-12 * v);
}

#[test]
fn initial_velocities_are_validated() {
    let pos = [DVec3::ZERO, DVec3::new(2e-6, 0.0, 0.0)];
    let short = System::builder()
        .non_magnetic_particles(&pos, 0.5e-6)
        .initial_velocities(&[DVec3::ZERO])
        .build();
    assert!(matches!(short, Err(BuildError::Inconsistent { .. })));
    let nan = System::builder()
        .non_magnetic_particles(&pos, 0.5e-6)
        .initial_velocities(&[DVec3::ZERO, DVec3::new(f64::NAN, 0.0, 0.0)])
        .build();
    assert!(matches!(nan, Err(BuildError::Parameter(_))));
}
