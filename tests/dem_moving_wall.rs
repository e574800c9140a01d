//! A wall with a prescribed velocity (the sheared clutch gap): its particles move rigidly
//! with that velocity, wrapped through the periodic faces, the other wall stays at rest, and
//! the reported stresses are the wall forces over the wall area.

use mrfluid::glam::DVec3;
use mrfluid::{Hertz, Overdamped, SimBox, Stokes, System};

#[test]
fn upper_wall_moves_rigidly_and_stresses_are_forces_over_area() {
    let (lx, ly, gap, rw) = (6e-6, 4e-6, 5e-6, 0.5e-6);
    let v = DVec3::new(0.02, 0.0, 0.0); // [m/s]
                                        // one mobile sphere resting on the lower wall's layer, pushed down by a flow
    let sphere = [DVec3::new(3.0e-6, 2.0e-6, 1.3e-6)];
    let mut sys = System::builder()
        .non_magnetic_particles(&sphere, 0.5e-6)
        .sim_box(SimBox::slab(lx, ly, 0.0, gap).unwrap())
        .walls(2.0 * rw, rw)
        .wall_velocities(DVec3::ZERO, v)
        .contacts(Hertz::new(1e8, 0.3).unwrap())
        .drag(
            Stokes::new(0.1)
                .unwrap()
                .with_flow(mrfluid::FluidVelocity::Uniform(DVec3::new(0.0, 0.0, -0.02)))
                .unwrap(),
        )
        .integrator(Overdamped::new())
        .run_parameters(mrfluid::RunParameters {
            check_time_step: false,
            ..Default::default()
        })
        .build()
        .unwrap();
    let walls = sys.walls().particles;
    let (lower, upper) = (walls.lower, walls.upper);
    assert!(!lower.is_empty() && upper.len() == lower.len());
    let start: Vec<DVec3> = sys.positions().to_vec();
    let dt = 1e-7;
    let steps = 500u64; // the upper wall travels 1 um, a sixth of the period
    sys.run(steps, dt, |_| {}).unwrap();
    let t = steps as f64 * dt;
    assert!((sys.time() - t).abs() < 1e-18);
    for i in upper.clone() {
        let expected = sys.sim_box().wrap(start[i] + v * t);
        // position advanced by v t (accumulated in 500 additions: rounding ~1e-20 m)
        assert!(
            (sys.positions()[i] - expected).length() < 1e-15,
            "upper wall particle {i}"
        );
        assert_eq!(sys.velocities()[i], v);
    }
    for i in lower.clone() {
        assert_eq!(
            sys.positions()[i],
            start[i],
            "lower wall particle {i} moved"
        );
        assert_eq!(sys.velocities()[i], DVec3::ZERO);
    }
    // the sphere rests on the lower wall: the flow's drag 6 pi eta R u is carried by it
    let walls = sys.walls().force;
    let (f_lo, f_hi) = (walls.lower, walls.upper);
    let drag = 6.0 * std::f64::consts::PI * 0.1 * 0.5e-6 * 0.02;
    assert!(
        (f_lo.z + drag).abs() < 1e-6 * drag,
        "lower wall force {f_lo}, drag {drag}"
    );
    assert_eq!(f_hi, DVec3::ZERO);
    let walls = sys.walls().stress;
    let (s_lo, s_hi) = (walls.lower, walls.upper);
    assert!((s_lo - f_lo / (lx * ly)).length() <= 1e-15 * s_lo.length());
    assert_eq!(s_hi, DVec3::ZERO);
}
