//! A pair of magnetic spheres along the field relaxes, through `System::step` (overdamped,
//! dipole + Hertz + Stokes, open box), to the separation where the Hertz repulsion (Eq. 6)
//! balances the self-consistent dipole attraction (Eqs. 3, 7-10). The equilibrium is
//! computed here independently: the pair's moment by a scalar fixed point on the field
//! axis, the coaxial force 3 mu0 m^2/(2 pi r^4), and a bisection of F_Hertz = F_dipole.

mod dem_common;

use dem_common::{
    bisect, coaxial_dipole_force, gamma, hertz, iron, pair_moment_along, ETA, NU, R, Y_SOFT,
};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{TimeStep, TimeStepScales};
use mrfluid::{DipoleForce, Hertz, Overdamped, Stokes, System};

const B: f64 = 0.42;

/// Centre distance \[m\] at which the Hertz repulsion equals the dipole attraction.
fn equilibrium_distance() -> f64 {
    // At r = 2R there is no contact and the dipoles attract (negative); at r = 1.5R the
    // Hertz force (~1e-4 N for Y = 1e8 Pa) dwarfs the dipole force (~1e-7 N).
    bisect(1.5 * R, 2.0 * R, |r| {
        hertz(Y_SOFT, NU, R, R, 2.0 * R - r) - coaxial_dipole_force(pair_moment_along(R, r, B), r)
    })
}

#[test]
fn pair_comes_to_rest_where_hertz_balances_the_dipole_attraction() {
    let r_eq = equilibrium_distance();
    let xi_eq = 2.0 * R - r_eq;
    let f_eq = hertz(Y_SOFT, NU, R, R, xi_eq);
    // sanity of the reference: a few percent of the radius, a force of order 1e-7 N
    assert!(xi_eq > 0.01 * R && xi_eq < 0.1 * R, "xi_eq = {xi_eq:e}");

    let hertz_law = Hertz::new(Y_SOFT, NU).unwrap();
    let scales = TimeStepScales::new(R, 7874.0)
        .unwrap()
        .with_contacts(hertz_law)
        .with_viscosity(ETA)
        .unwrap()
        .with_force(f_eq)
        .unwrap();
    let dt = TimeStep::estimate(&scales, &Overdamped::new())
        .unwrap()
        .recommended();

    // start 0.4 R apart (gap), symmetric about the origin
    let pos = [
        DVec3::new(0.0, 0.0, -1.2 * R),
        DVec3::new(0.0, 0.0, 1.2 * R),
    ];
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, B))
        .fluid_volume(1e-15)
        .dipoles(DipoleForce::new())
        .contacts(hertz_law)
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();

    // Approach: the gap of 0.2 um closes at ~0.1 m/s in ~2 us; then the contact relaxes
    // with tau_c = gamma/(2k) = 5 dt (k the linearised pair stiffness), so 1500 steps of
    // dt (~2e-8 s) leave (1 - 1/5)^1000 ~ 1e-97 of any offset.
    let mut touched_at = None;
    for step in 0..1500u64 {
        sys.step(dt).unwrap();
        if touched_at.is_none() && sys.contacts().count == 1 {
            touched_at = Some(step);
        }
    }
    let touched_at = touched_at.expect("the pair never touched");
    assert!(
        touched_at > 10 && touched_at < 500,
        "touched at {touched_at}"
    );

    let p = sys.positions();
    let r_sim = (p[1] - p[0]).length();
    let xi_sim = 2.0 * R - r_sim;
    // Moments are solved to a relative residual of 1e-8 (Anderson default), so the forces
    // are within ~3e-8 and the overlap (xi ~ F^(2/3)) within ~2e-8 relative; 2e-7 is a
    // margin of 10 (measured: 6e-9) that still resolves 4e-15 m on an overlap of 2e-8 m.
    let rel = (xi_sim - xi_eq).abs() / xi_eq;
    eprintln!(
        "dt = {dt:.3e} s, touched at step {touched_at}, overlap {xi_sim:.6e} m vs {xi_eq:.6e} m \
         (rel {rel:.1e}), F_eq = {f_eq:.4e} N"
    );
    assert!(
        rel < 2e-7,
        "overlap {xi_sim:e} m vs {xi_eq:e} m (rel {rel:e})"
    );
    // stayed on the axis and symmetric: the pair forces are exactly opposite
    assert!(p[0].x == 0.0 && p[0].y == 0.0 && p[1].x == 0.0 && p[1].y == 0.0);
    assert!((p[0].z + p[1].z).abs() < 1e-12 * R);
    // at rest: |v| = |F|/gamma with F the residual force, ~1e-8 of the contact force
    let v_scale = f_eq / gamma(ETA, R);
    for v in sys.velocities() {
        assert!(v.length() < 1e-7 * v_scale, "v = {v:?}");
    }
    // the system's moment is the independent pair moment at its own separation
    let m_ref = pair_moment_along(R, r_sim, B);
    for m in sys.moments() {
        assert!((m.z - m_ref).abs() < 1e-7 * m_ref && m.x == 0.0 && m.y == 0.0);
    }
    // mutual induction: the touching pair is magnetised above the isolated sphere
    // (docs/reference.md section 2: 0.54954 vs 0.469293 of Ms at 0.42 T, touching)
    let m_iso = iron().magnetization(B / mrfluid::MU0) * dem_common::volume(R);
    assert!(m_ref > 1.15 * m_iso && m_ref < 1.20 * m_iso);
    let summary = sys.contacts();
    let (count, max_rel) = (summary.count, summary.max_relative_overlap);
    assert_eq!(count, 1);
    assert!((max_rel - xi_sim / R).abs() < 1e-12);
}
