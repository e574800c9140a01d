//! Velocity Verlet through `System::step` (Eq. 1): the energy of an elastic Hertz collision
//! (Eq. 6) is conserved with an error that shrinks like dt^2, the collision is elastic, and
//! the total momentum of a free cloud of magnetic spheres (dipole + Hertz, Eqs. 3-4 and 6,
//! no drag, no walls) stays zero to rounding.

mod dem_common;

use dem_common::{iron, R};
use mrfluid::consts::{sphere_volume, IRON_DENSITY};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{TimeStep, TimeStepScales};
use mrfluid::{DipoleForce, Hertz, System, VelocityVerlet};

const Y: f64 = 1e8;
const NU: f64 = 0.3;
/// Initial overlap of the pressed pair \[m\] (0.002 R; releases at ~1 cm/s).
const XI0: f64 = 1e-9;

/// A Newton's cradle: spheres A and B start at rest, pressed together by `XI0`; released,
/// they fly apart, and B hits the resting sphere C head on. Equal masses: C leaves with B's
/// speed and B stops. With `per_collision` steps per contact duration, returns the largest
/// |E - E0|/E0 over the run (E = kinetic + Hertz energy) and the final velocities of A, B
/// and C divided by the reference speed v = sqrt(U0/m) (energy balance of the release).
fn cradle(per_collision: u32) -> (f64, [f64; 3]) {
    let hertz = Hertz::new(Y, NU).unwrap();
    let m = IRON_DENSITY * sphere_volume(R);
    // elastic energy of the pressed pair, U = 2/5 F xi (the potential of Eq. 6)
    let u0 = 0.4 * dem_common::hertz(Y, NU, R, R, XI0) * XI0;
    let v = (u0 / m).sqrt();
    let tc = hertz.collision_time(R, R, m, m, 2.0 * v);
    let dt = tc / f64::from(per_collision);
    // B moves less than v tc/2 while it is pushed off A (its speed grows from 0 to v in
    // about tc/2), so with this gap it leaves A at least tc/4 before it touches C: the two
    // contacts never overlap in time and each is a two-body collision
    let gap = 0.75 * tc * v;
    let pos = [
        DVec3::new(-(2.0 * R - XI0), 0.0, 0.0),
        DVec3::ZERO,
        DVec3::new(2.0 * R + gap, 0.0, 0.0),
    ];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .contacts(hertz)
        .integrator(VelocityVerlet::new())
        .build()
        .unwrap();
    let e0 = sys.kinetic_energy() + sys.potential_energy();
    assert!((e0 - u0).abs() < 1e-12 * u0, "E0 = {e0:e} J, U0 = {u0:e} J");
    let mut worst = 0.0f64;
    let mut hit_c = false;
    // release ~tc/2, flight at most tc/2, collision at half the closing speed 1.15 tc
    // (t_c ~ v^(-1/5)): over by 2.15 tc
    let steps = (2.5 * f64::from(per_collision)).round() as u64;
    for _ in 0..steps {
        sys.step(dt).unwrap();
        hit_c |= sys.velocities()[2].x > 0.0;
        let e = sys.kinetic_energy() + sys.potential_energy();
        worst = worst.max((e - e0).abs() / e0);
    }
    assert!(hit_c, "B never reached C");
    assert_eq!(sys.contacts().count, 0, "still in contact at the end");
    let vel = sys.velocities();
    (worst, [vel[0].x / v, vel[1].x / v, vel[2].x / v])
}

#[test]
fn elastic_collision_conserves_energy_to_second_order() {
    let runs = [cradle(100), cradle(200), cradle(400)];
    for (k, (e, v)) in runs.iter().enumerate() {
        eprintln!(
            "tc/{}: max |dE|/E = {e:.3e}, final v/v_ref = {:.9} {:.9} {:.9}",
            100 << k,
            v[0],
            v[1],
            v[2]
        );
    }
    // Second order: halving dt divides the error by 4. The contact onset (F ~ xi^1.5 has
    // an unbounded second derivative at xi = 0) may spoil this slightly: accept 3..5.
    for w in runs.windows(2) {
        let ratio = w[0].0 / w[1].0;
        assert!(ratio > 3.0 && ratio < 5.0, "error ratio {ratio}");
    }
    // small in absolute terms already at 100 steps per contact
    assert!(runs[0].0 < 1e-3, "energy error {:e}", runs[0].0);
    // A recoils at -v, B stops, C leaves at +v (equal masses, elastic), to within the
    // integration error, bounded by a few times the relative energy error
    for (e, v) in &runs {
        let tol = 5.0 * e;
        assert!((v[0] + 1.0).abs() < tol && v[1].abs() < tol && (v[2] - 1.0).abs() < tol);
    }
}

#[test]
fn free_cloud_keeps_zero_total_momentum() {
    // 60 spheres at phi = 0.1 in a 6.5 um slab region, simulated in an open box
    let pos = mrfluid::scene::random_suspension(0.1, R, 6.5e-6, 6.5e-6, 0.0, 6.5e-6, 11).unwrap();
    let n = pos.len();
    assert!((50..=80).contains(&n), "{n} particles");
    let hertz = Hertz::new(Y, NU).unwrap();
    let b = 0.42;
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, b))
        .dipoles(DipoleForce::new())
        .contacts(hertz)
        .integrator(VelocityVerlet::new())
        .build()
        .unwrap();
    // Verlet limit from the loaded contact (touching pair force at 0.42 T ~ 1e-7 N)
    let scales = TimeStepScales::new(R, IRON_DENSITY)
        .unwrap()
        .with_contacts(hertz)
        .with_force(3e-7)
        .unwrap();
    let dt = TimeStep::estimate(&scales, &VelocityVerlet::new())
        .unwrap()
        .recommended();
    let m = IRON_DENSITY * sphere_volume(R);
    let mut max_p_rel = 0.0f64;
    let mut moved = 0.0f64;
    for _ in 0..300 {
        sys.step(dt).unwrap();
        let p: DVec3 = sys.velocities().iter().map(|v| m * *v).sum();
        let scale: f64 = sys.velocities().iter().map(|v| m * v.length()).sum();
        max_p_rel = max_p_rel.max(p.length() / scale);
        moved = moved.max(
            sys.positions()
                .iter()
                .zip(&pos)
                .map(|(a, b)| (*a - *b).length())
                .fold(0.0, f64::max),
        );
    }
    eprintln!(
        "{n} particles, dt = {dt:.3e} s, largest displacement {:.3} R, contacts {}, \
         max |P| / sum m|v| = {max_p_rel:.2e}",
        moved / R,
        sys.contacts().count
    );
    // the dipoles did something: particles moved a visible distance
    assert!(moved > 0.01 * R);
    // Pair forces are applied as +f and -f, so the momentum changes only by the rounding
    // of the force sums: ~eps relative per step, accumulated over 300 steps as a random
    // walk: measured 2e-16; 1e-13 leaves a margin of 500.
    assert!(max_p_rel < 1e-13, "momentum drift {max_p_rel:e}");
}
