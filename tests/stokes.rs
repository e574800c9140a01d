//! Stokes drag (paper Eq. 5): the force, the flow fields, terminal velocities and the
//! velocity relaxation under velocity Verlet.

use std::f64::consts::PI;
use std::sync::Arc;

use mrfluid::consts::{sphere_volume, IRON_DENSITY};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{stokes_relaxation_time, MobileParticles};
use mrfluid::{
    Drag, FluidVelocity, ForceContext, Integrator, Overdamped, ParameterError, Stokes,
    VelocityVerlet,
};

/// The velocity Verlet drift of [`VelocityVerlet`] on plain slices.
fn verlet_drift(x: &mut [DVec3], v: &mut [DVec3], f: &[DVec3], inv_mass: &[f64], dt: f64) {
    VelocityVerlet::new().drift(&mut MobileParticles::new(x, v, f, inv_mass), dt);
}

/// The velocity Verlet kick of [`VelocityVerlet`] on plain slices (it moves no position).
fn verlet_kick(v: &mut [DVec3], f: &[DVec3], inv_mass: &[f64], dt: f64) {
    let mut x = vec![DVec3::ZERO; v.len()];
    VelocityVerlet::new().kick(&mut MobileParticles::new(&mut x, v, f, inv_mass), dt);
}

/// The overdamped drift of [`Overdamped`] on plain slices.
fn overdamped_drift(
    x: &mut [DVec3],
    v: &mut [DVec3],
    f: &[DVec3],
    fluid: &[DVec3],
    gamma: &[f64],
    dt: f64,
) {
    let inv_mass = vec![1.0; x.len()];
    let mut p = MobileParticles::new(x, v, f, &inv_mass).with_drag(gamma, fluid);
    Overdamped::new().drift(&mut p, dt);
}

const R: f64 = 0.5e-6;
const ETA: f64 = 0.1;

fn couette() -> FluidVelocity {
    FluidVelocity::Couette {
        z_lo: -5e-6,
        v_lo: DVec3::new(-1e-3, 0.0, 0.0),
        z_hi: 5e-6,
        v_hi: DVec3::new(1e-3, 2e-4, 0.0),
    }
}

#[test]
fn drag_force_in_couette_flow_on_mobile_particles_only() {
    let stokes = Stokes::new(ETA).unwrap().with_flow(couette()).unwrap();
    let pos = [
        DVec3::new(1e-6, 0.0, 2.5e-6),
        DVec3::new(0.0, 3e-6, -5e-6),
        DVec3::new(0.0, 0.0, 7e-6),
    ];
    let vel = [
        DVec3::new(1e-4, 0.0, -1e-4),
        DVec3::ZERO,
        DVec3::new(5.0, 5.0, 5.0),
    ];
    let radii = [R, 2.0 * R, R];
    let mut f = [DVec3::ZERO; 3];
    stokes.add_forces(
        &ForceContext::new(&pos, &vel, &radii).with_mobile(2),
        &mut f,
    );
    // at z = 2.5 um, three quarters up: v_f = (0.5e-3, 1.5e-4, 0)
    let vf0 = DVec3::new(0.5e-3, 1.5e-4, 0.0);
    let expect0 = 6.0 * PI * ETA * R * (vf0 - vel[0]);
    // one product of rounded numbers: 1e-14 relative
    assert!((f[0] - expect0).length() < 1e-14 * expect0.length());
    // at the lower plane: the lower wall's velocity, twice the radius: twice the drag
    let expect1 = 6.0 * PI * ETA * 2.0 * R * DVec3::new(-1e-3, 0.0, 0.0);
    assert!((f[1] - expect1).length() < 1e-14 * expect1.length());
    // fixed particle: no drag however fast it moves
    assert_eq!(f[2], DVec3::ZERO);
}

#[test]
fn flow_fields() {
    let c = couette();
    // exact at the planes, linear between, clamped beyond
    assert_eq!(
        c.at(DVec3::new(0.0, 0.0, -5e-6), 0.0),
        DVec3::new(-1e-3, 0.0, 0.0)
    );
    assert_eq!(
        c.at(DVec3::new(0.0, 0.0, 5e-6), 0.0),
        DVec3::new(1e-3, 2e-4, 0.0)
    );
    assert_eq!(
        c.at(DVec3::new(0.0, 0.0, 9e-6), 0.0),
        DVec3::new(1e-3, 2e-4, 0.0)
    );
    assert_eq!(
        c.at(DVec3::new(0.0, 0.0, -9e-6), 3.0),
        DVec3::new(-1e-3, 0.0, 0.0)
    );
    let mid = c.at(DVec3::new(7.0, -3.0, 0.0), 0.0);
    assert!((mid - DVec3::new(0.0, 1e-4, 0.0)).length() < 1e-19);
    assert_eq!(FluidVelocity::Rest.at(DVec3::ONE, 1.0), DVec3::ZERO);
    assert_eq!(
        FluidVelocity::Uniform(DVec3::Y).at(DVec3::ONE, 1.0),
        DVec3::Y
    );
    // a custom, time-dependent field (oscillating shear)
    let osc = FluidVelocity::Custom(Arc::new(|p: DVec3, t: f64| {
        DVec3::new(p.z * (2.0 * PI * t).cos(), 0.0, 0.0)
    }));
    let stokes = Stokes::new(ETA).unwrap().with_flow(osc).unwrap();
    assert_eq!(
        stokes.fluid_velocity(DVec3::new(0.0, 0.0, 2.0), 0.5).x,
        -2.0
    );
    assert!(format!("{:?}", stokes).contains("Custom"));
    // the batch helpers agree with the pointwise ones
    let s = Stokes::new(ETA).unwrap().with_flow(couette()).unwrap();
    let pos = [DVec3::new(0.0, 0.0, 1e-6), DVec3::new(0.0, 0.0, -2e-6)];
    let mut vf = [DVec3::ZERO; 2];
    s.fluid_velocities(&pos, 0.0, &mut vf);
    assert_eq!(vf[1], s.fluid_velocity(pos[1], 0.0));
    let mut g = [0.0; 2];
    s.drag_coefficients(&[R, 3.0 * R], &mut g);
    assert_eq!(g, [s.drag_coefficient(R), s.drag_coefficient(3.0 * R)]);
}

#[test]
fn invalid_parameters_are_rejected() {
    for eta in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Stokes::new(eta),
            Err(ParameterError::NotPositive { .. })
        ));
    }
    let s = Stokes::new(ETA).unwrap();
    let bad_gap = FluidVelocity::Couette {
        z_lo: 1.0,
        v_lo: DVec3::ZERO,
        z_hi: 1.0,
        v_hi: DVec3::X,
    };
    assert!(matches!(
        s.clone().with_flow(bad_gap),
        Err(ParameterError::NotPositive { .. })
    ));
    assert!(matches!(
        s.clone()
            .with_flow(FluidVelocity::Uniform(DVec3::new(0.0, f64::NAN, 0.0))),
        Err(ParameterError::NotFinite { .. })
    ));
}

#[test]
fn overdamped_terminal_velocity() {
    // a constant force F balances the drag at v = v_f + F / (6 pi eta R), reached at once
    let stokes = Stokes::new(ETA)
        .unwrap()
        .with_flow(FluidVelocity::Uniform(DVec3::new(0.0, 1e-5, 0.0)))
        .unwrap();
    let force = [DVec3::new(3e-7, 0.0, -1e-7)];
    let gamma = [stokes.drag_coefficient(R)];
    let vf = [stokes.fluid_velocity(DVec3::ZERO, 0.0)];
    let (mut x, mut v) = ([DVec3::ZERO], [DVec3::ZERO]);
    let dt = 1e-7;
    for _ in 0..10 {
        overdamped_drift(&mut x, &mut v, &force, &vf, &gamma, dt);
    }
    let terminal = vf[0] + force[0] / (6.0 * PI * ETA * R);
    // one division and addition: 1e-15 relative; x after 10 steps: 10 additions
    assert!((v[0] - terminal).length() < 1e-15 * terminal.length());
    assert!((x[0] - 10.0 * dt * terminal).length() < 1e-14 * (10.0 * dt * terminal).length());
}

/// Velocity Verlet with Stokes drag on one free iron sphere: returns v(t_end).
fn verlet_with_drag(v0: DVec3, force: DVec3, dt: f64, steps: usize) -> DVec3 {
    let stokes = Stokes::new(ETA).unwrap();
    let inv_mass = [1.0 / (IRON_DENSITY * sphere_volume(R))];
    let radii = [R];
    let (mut x, mut v) = ([DVec3::ZERO], [v0]);
    let total = |x: &[DVec3], v: &[DVec3], stokes: &Stokes| {
        let mut f = [force];
        stokes.add_forces(&ForceContext::new(x, v, &radii), &mut f);
        f
    };
    let mut f = total(&x, &v, &stokes);
    for _ in 0..steps {
        verlet_drift(&mut x, &mut v, &f, &inv_mass, dt);
        f = total(&x, &v, &stokes);
        verlet_kick(&mut v, &f, &inv_mass, dt);
    }
    v[0]
}

#[test]
fn verlet_converges_to_terminal_velocity() {
    let tau = stokes_relaxation_time(R, IRON_DENSITY, ETA);
    let force = DVec3::new(0.0, 0.0, -2e-9);
    let terminal = force / (6.0 * PI * ETA * R);
    // dt = tau/20 for 40 tau: the transient decays as (1 - dt/tau)^n = 0.95^800 ~ 1e-18;
    // the fixed point of the scheme is exactly F/gamma, so only rounding remains
    let v = verlet_with_drag(DVec3::new(1e-3, 0.0, 0.0), force, tau / 20.0, 800);
    assert!(
        (v - terminal).length() < 1e-10 * terminal.length(),
        "{v} vs {terminal}"
    );
}

#[test]
fn verlet_velocity_relaxes_exponentially_with_first_order_error() {
    let tau = stokes_relaxation_time(R, IRON_DENSITY, ETA);
    // the paper's particles in 0.1 Pa s oil: 4.37 ns (docs/reference.md section 4: 2 rho R^2/9 eta)
    assert!((tau - 2.0 * 7874.0 * 0.25e-12 / 0.9).abs() < 1e-22);
    let v0 = DVec3::new(1e-3, -2e-3, 5e-4);
    let t_end = 2.0 * tau;
    let exact = v0 * (-2.0f64).exp();
    let mut errors = Vec::new();
    for k in [10usize, 20, 40, 80] {
        let v = verlet_with_drag(v0, DVec3::ZERO, t_end / k as f64, k);
        // the direction never changes (the drag is antiparallel to v)
        assert!(v.normalize().dot(v0.normalize()) > 1.0 - 1e-14);
        errors.push((v - exact).length() / exact.length());
    }
    // the drag enters at the half-step velocity: v_{1/2} decays by (1 - dt/tau) per step,
    // a first-order scheme; the error halves with dt (ratios within 10 % of 2)
    for w in errors.windows(2) {
        let ratio = w[0] / w[1];
        assert!((ratio - 2.0).abs() < 0.2, "errors {errors:?}");
    }
    // and matches the leading error term: ln(1 - h/tau) = -h/tau - h^2/(2 tau^2) + ...,
    // so after time t the relative error is t h / (2 tau^2) = h / tau at t = 2 tau
    // (within 5 %: the next order is h/(2 tau) smaller still)
    for (k, e) in [10usize, 20, 40, 80].iter().zip(&errors) {
        let predicted = 2.0 / *k as f64;
        assert!((e / predicted - 1.0).abs() < 0.05, "errors {errors:?}");
    }
}
