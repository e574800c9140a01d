//! Velocity Verlet on an elastic Hertz collision (energy error O(dt^2), momentum,
//! collision duration and outgoing velocities against closed forms), the time-step
//! estimates and their checks.

use mrfluid::consts::{sphere_volume, IRON_DENSITY};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{
    check_finite, check_time_step, stokes_relaxation_time, MobileParticles, TimeStep,
    TimeStepScales,
};
use mrfluid::{ContactLaw, ForceContext, Hertz, Integrator, Overdamped, StepError, VelocityVerlet};

/// The velocity Verlet drift of [`VelocityVerlet`] on plain slices.
fn verlet_drift(x: &mut [DVec3], v: &mut [DVec3], f: &[DVec3], inv_mass: &[f64], dt: f64) {
    VelocityVerlet::new().drift(&mut MobileParticles::new(x, v, f, inv_mass), dt);
}

/// The velocity Verlet kick of [`VelocityVerlet`] on plain slices (it moves no position).
fn verlet_kick(v: &mut [DVec3], f: &[DVec3], inv_mass: &[f64], dt: f64) {
    let mut x = vec![DVec3::ZERO; v.len()];
    VelocityVerlet::new().kick(&mut MobileParticles::new(&mut x, v, f, inv_mass), dt);
}

const R1: f64 = 0.5e-6;
const R2: f64 = 0.4e-6;

struct Collision {
    /// max over the run of |E(t) - E0| / E0
    energy_error: f64,
    /// |P(end) - P0| / |P0|
    momentum_error: f64,
    /// time with a positive overlap [s]
    duration: f64,
    /// largest overlap [m]
    max_overlap: f64,
    v_out: [f64; 2],
}

/// Head-on collision along x of two iron spheres with velocities `v` [m/s], starting
/// 1 nm apart, integrated with velocity Verlet at `steps_per_contact` steps per
/// predicted collision duration, until they are 1 nm apart again.
fn collide(hertz: &Hertz, v: [f64; 2], steps_per_contact: f64) -> Collision {
    let m = [
        IRON_DENSITY * sphere_volume(R1),
        IRON_DENSITY * sphere_volume(R2),
    ];
    let inv_mass = [1.0 / m[0], 1.0 / m[1]];
    let radii = [R1, R2];
    let gap = 1e-9;
    let speed = v[0] - v[1];
    let t_c = hertz.collision_time(R1, R2, m[0], m[1], speed);
    let dt = t_c / steps_per_contact;
    let hertz = *hertz;
    let mut x = [DVec3::ZERO, DVec3::new(R1 + R2 + gap, 0.0, 0.0)];
    let mut vel = [DVec3::new(v[0], 0.0, 0.0), DVec3::new(v[1], 0.0, 0.0)];
    let forces = |x: &[DVec3], vel: &[DVec3], hertz: &Hertz| {
        let mut f = [DVec3::ZERO; 2];
        let ctx = ForceContext::new(x, vel, &radii);
        hertz.add_forces(&ctx, &mut f);
        (f, hertz.energy(&ctx))
    };
    let total = |vel: &[DVec3], u: f64| {
        0.5 * m[0] * vel[0].length_squared() + 0.5 * m[1] * vel[1].length_squared() + u
    };
    let momentum = |vel: &[DVec3]| m[0] * vel[0] + m[1] * vel[1];
    let (mut f, u) = forces(&x, &vel, &hertz);
    let (e0, p0) = (total(&vel, u), momentum(&vel));
    let (mut energy_error, mut duration, mut max_overlap) = (0.0f64, 0.0, 0.0f64);
    let mut touched = false;
    for _ in 0..100_000 {
        verlet_drift(&mut x, &mut vel, &f, &inv_mass, dt);
        let (g, u) = forces(&x, &vel, &hertz);
        f = g;
        verlet_kick(&mut vel, &f, &inv_mass, dt);
        energy_error = energy_error.max((total(&vel, u) - e0).abs() / e0);
        let overlap = R1 + R2 - (x[1] - x[0]).length();
        if overlap > 0.0 {
            duration += dt;
            touched = true;
            max_overlap = max_overlap.max(overlap);
        }
        if touched && overlap < -gap {
            break;
        }
    }
    assert!(touched, "the spheres never met");
    Collision {
        energy_error,
        momentum_error: (momentum(&vel) - p0).length() / p0.length(),
        duration,
        max_overlap,
        v_out: [vel[0].x, vel[1].x],
    }
}

#[test]
fn verlet_hertz_collision_conserves_energy_to_second_order() {
    let hertz = Hertz::new(1e9, 0.3).unwrap();
    let v = [0.01, -0.004];
    let runs: Vec<Collision> = [25.0, 50.0, 100.0, 200.0]
        .iter()
        .map(|&n| collide(&hertz, v, n))
        .collect();
    let errors: Vec<f64> = runs.iter().map(|c| c.energy_error).collect();
    // second order: halving dt divides the largest energy error by 4 (3.2 to 4.8
    // allows for the non-analytic xi^(5/2) potential at the moment of first contact)
    for w in errors.windows(2) {
        let ratio = w[0] / w[1];
        assert!((3.2..4.8).contains(&ratio), "energy errors {errors:?}");
    }
    // and the error is small in absolute terms at 50 steps per contact (measured 3.2e-4)
    assert!(errors[1] < 1e-3, "energy errors {errors:?}");

    let m1 = IRON_DENSITY * sphere_volume(R1);
    let m2 = IRON_DENSITY * sphere_volume(R2);
    let t_c = hertz.collision_time(R1, R2, m1, m2, v[0] - v[1]);
    let xi_max = hertz.max_overlap(R1, R2, m1, m2, v[0] - v[1]);
    // elastic outgoing velocities of a 1D collision
    let out1 = ((m1 - m2) * v[0] + 2.0 * m2 * v[1]) / (m1 + m2);
    let out2 = ((m2 - m1) * v[1] + 2.0 * m1 * v[0]) / (m1 + m2);
    for (c, n) in runs.iter().zip([25.0, 50.0, 100.0, 200.0]) {
        // equal and opposite pair forces: momentum is conserved to rounding
        assert!(
            c.momentum_error < 1e-13,
            "momentum error {}",
            c.momentum_error
        );
        // the duration is counted in whole steps: within two steps of the closed form
        assert!(
            (c.duration - t_c).abs() <= 2.0 * t_c / n,
            "duration {} vs {t_c} at {n} steps",
            c.duration
        );
        // the largest overlap is sampled at the steps: within (omega dt)^2 of the peak
        assert!((c.max_overlap - xi_max).abs() < 20.0 / (n * n) * xi_max);
    }
    // outgoing velocities converge to the elastic values (0.1 % at 200 steps)
    let last = &runs[3];
    let scale = v[0] - v[1];
    assert!(
        (last.v_out[0] - out1).abs() < 1e-3 * scale,
        "{:?} vs {out1}",
        last.v_out
    );
    assert!(
        (last.v_out[1] - out2).abs() < 1e-3 * scale,
        "{:?} vs {out2}",
        last.v_out
    );
}

#[test]
fn free_flight_is_exact() {
    // no force: x advances by v dt exactly (to rounding), v unchanged
    let (mut x, mut v) = ([DVec3::new(1.0, 2.0, 3.0)], [DVec3::new(-0.5, 0.25, 2.0)]);
    for _ in 0..8 {
        verlet_drift(&mut x, &mut v, &[DVec3::ZERO], &[1.0], 0.125);
        verlet_kick(&mut v, &[DVec3::ZERO], &[1.0], 0.125);
    }
    // dyadic numbers: every operation is exact
    assert_eq!(x[0], DVec3::new(0.5, 2.25, 5.0));
    assert_eq!(v[0], DVec3::new(-0.5, 0.25, 2.0));
    // constant force: x = x0 + v0 t + F t^2 / 2m exactly for velocity Verlet
    let (mut x, mut v) = ([DVec3::ZERO], [DVec3::ZERO]);
    let f = [DVec3::new(0.0, 0.0, -4.0)];
    for _ in 0..8 {
        verlet_drift(&mut x, &mut v, &f, &[0.5], 0.25);
        verlet_kick(&mut v, &f, &[0.5], 0.25);
    }
    assert_eq!(x[0].z, -0.5 * 2.0 * 4.0);
    assert_eq!(v[0].z, -2.0 * 2.0);
}

#[test]
fn time_step_estimates() {
    let r = 0.5e-6;
    let m = IRON_DENSITY * sphere_volume(r);
    // a soft contact (Y = 10 MPa): overdamped steps can then exceed tau
    let hertz = Hertz::new(1e7, 0.3).unwrap();
    let eta = 0.1;
    let scales = TimeStepScales::new(r, IRON_DENSITY)
        .unwrap()
        .with_contacts(hertz)
        .with_viscosity(eta)
        .unwrap()
        .with_force(3e-7)
        .unwrap()
        .with_impact_speed(1e-3)
        .unwrap();
    assert!((scales.mass() - m).abs() < 1e-15 * m);

    let vv = TimeStep::estimate(&scales, &VelocityVerlet::new()).unwrap();
    let od = TimeStep::estimate(&scales, &Overdamped::new()).unwrap();
    let tau = stokes_relaxation_time(r, IRON_DENSITY, eta);
    assert_eq!(vv.stokes_relaxation, Some(tau));
    // 2 rho R^2 / (9 eta) = 4.3744 ns for the paper's particles
    assert!((tau - 4.374_444e-9).abs() < 1e-15);
    // collision time for two equal spheres at the impact speed
    let tc = hertz.collision_time(r, r, m, m, 1e-3);
    assert_eq!(vv.collision_time, Some(tc));
    // the contact linearised at F: k = dF/dxi = 1.5 F / xi(F), period 2 pi sqrt(m/2 / k)
    let xi = hertz.overlap_at_force(r, r, 3e-7);
    let k = 1.5 * 3e-7 / xi;
    let period = 2.0 * std::f64::consts::PI * (0.5 * m / k).sqrt();
    assert!((vv.contact_period.unwrap() - period).abs() < 1e-12 * period);
    let gamma = 6.0 * std::f64::consts::PI * eta * r;
    assert!((od.contact_relaxation.unwrap() - gamma / (2.0 * k)).abs() < 1e-12 * gamma / k);
    // the recommendations are the smallest fractions of the table
    let rec_vv = (tc / 50.0).min(period / 50.0).min(tau / 10.0);
    assert!((vv.recommended() - rec_vv).abs() < 1e-12 * rec_vv);
    assert!((od.recommended() - gamma / (10.0 * k)).abs() < 1e-12 * od.recommended());
    for ts in [vv, od] {
        assert!(ts.recommended() < ts.limit());
        assert!(ts.check(ts.recommended()).is_ok());
        assert!(matches!(
            ts.check(1.01 * ts.limit()),
            Err(StepError::TimeStepTooLarge { .. })
        ));
        for bad in [0.0, -1e-9, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                ts.check(bad),
                Err(StepError::InvalidTimeStep { .. })
            ));
        }
    }
    // the explicit drag bounds velocity Verlet at 2 tau here
    assert!((vv.limit() - (2.0 * tau).min(period / std::f64::consts::PI)).abs() < 1e-20);
    // overdamped with this soft contact: the recommended step is well above tau
    assert!(od.recommended() > 2.0 * tau);

    // a displacement bound alone
    let disp = TimeStepScales::new(r, IRON_DENSITY)
        .unwrap()
        .with_displacement(1e-8, 1e-3)
        .unwrap();
    let ts = TimeStep::estimate(&disp, &Overdamped::new()).unwrap();
    assert!((ts.recommended() - 1e-5).abs() < 1e-20);
    assert!((ts.limit() - 1e-4).abs() < 1e-19);
    // nothing that bounds an overdamped step: contacts without a viscosity
    let none = TimeStepScales::new(r, IRON_DENSITY)
        .unwrap()
        .with_contacts(hertz)
        .with_force(3e-7)
        .unwrap();
    assert!(TimeStep::estimate(&none, &Overdamped::new()).is_err());
    assert!(TimeStep::estimate(&none, &VelocityVerlet::new()).is_ok());
    // invalid scales
    assert!(TimeStepScales::new(0.0, 1.0).is_err());
    assert!(TimeStepScales::new(1e-6, f64::NAN).is_err());
    assert!(TimeStepScales::new(1e-6, 1.0)
        .unwrap()
        .with_viscosity(-1.0)
        .is_err());
}

#[test]
fn step_checks() {
    assert!(check_time_step(1e-12).is_ok());
    assert!(check_time_step(-0.0).is_err());
    let pos = [DVec3::ZERO, DVec3::new(0.0, f64::NAN, 0.0)];
    let vel = [DVec3::ZERO; 2];
    assert_eq!(
        check_finite(&pos, &vel, 17),
        Err(StepError::Unstable {
            step: 17,
            particle: 1,
            reason: "non-finite position: the time step is too large for the forces",
        })
    );
    let vel = [DVec3::splat(f64::INFINITY), DVec3::ZERO];
    assert!(matches!(
        check_finite(&[DVec3::ZERO; 2], &vel, 3),
        Err(StepError::Unstable { particle: 0, .. })
    ));
    assert!(check_finite(&[DVec3::ZERO; 2], &[DVec3::ONE; 2], 3).is_ok());
    let i: &dyn Integrator = &VelocityVerlet::new();
    assert_eq!(i.name(), "velocity-verlet");
    assert_eq!(Overdamped::default(), Overdamped::new());
    assert!(Overdamped::new().is_overdamped() && !i.is_overdamped());
}
