//! Hertz contacts (paper Eq. 6): closed form, energy consistency, unequal radii, the
//! neighbour-list path, fixed particles and damping.

use approx::assert_relative_eq;
use mrfluid::force::ContactStats;
use mrfluid::force::{hertz_energy, hertz_force};
use mrfluid::glam::DVec3;
use mrfluid::neighbour::NeighbourList;
use mrfluid::rng::Rng;
use mrfluid::{ContactLaw, ForceContext, Hertz, ParameterError, SimBox};

const Y: f64 = 200e9;
const NU: f64 = 0.29;

/// Forces from `hertz` on all particles (no neighbour list: the O(N^2) path) and the
/// statistics of the evaluation.
fn forces(hertz: &Hertz, pos: &[DVec3], radii: &[f64]) -> (Vec<DVec3>, ContactStats) {
    let vel = vec![DVec3::ZERO; pos.len()];
    let mut f = vec![DVec3::ZERO; pos.len()];
    let stats = hertz.add_forces(&ForceContext::new(pos, &vel, radii), &mut f);
    (f, stats)
}

fn energy(hertz: &Hertz, pos: &[DVec3], radii: &[f64]) -> f64 {
    let vel = vec![DVec3::ZERO; pos.len()];
    hertz.energy(&ForceContext::new(pos, &vel, radii))
}

/// Eq. 6 written out independently: (2/3) Y/(1-nu^2) sqrt(R1 R2/(R1+R2)) xi^(3/2).
fn eq6(r1: f64, r2: f64, xi: f64) -> f64 {
    (2.0 / 3.0) * (Y / (1.0 - NU * NU)) * (r1 * r2 / (r1 + r2)).sqrt() * xi.powf(1.5)
}

#[test]
fn force_matches_closed_form_at_given_overlaps() {
    let hertz = Hertz::new(Y, NU).unwrap();
    let r = 0.5e-6;
    for xi in [1e-10, 1e-9, 1e-8, 5e-8] {
        let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.0 * r - xi)];
        let (f, s) = forces(&hertz, &pos, &[r, r]);
        let expect = eq6(r, r, xi);
        // The overlap is recovered as 2r - (2r - xi), exact to a few ulp of 1e-6 m
        // (~1e-21 m); the force error is 1.5 times that relative to xi: < 2e-11 at 1e-10 m.
        let rel = (f[1].z - expect).abs() / expect;
        assert!(rel < 1e-10, "xi {xi}: {} vs {expect} (rel {rel})", f[1].z);
        // along the line of centres, pushing apart, equal and opposite
        assert_eq!(f[1].x, 0.0);
        assert_eq!(f[0], -f[1]);
        assert_eq!(s.contacts, 1);
        assert!((s.max_overlap - xi).abs() < 1e-20);
        assert!((s.max_relative_overlap - xi / r).abs() < 1e-14);
        // the pure function agrees to rounding
        let g = hertz_force(Y / (1.0 - NU * NU), r, r, s.max_overlap);
        assert!((g - f[1].z).abs() <= 1e-14 * g);
    }
    // a separated pair feels nothing and is not counted
    let (f, s) = forces(&hertz, &[DVec3::ZERO, DVec3::X * 1.0000001e-6], &[r, r]);
    assert_eq!(f, vec![DVec3::ZERO; 2]);
    assert_eq!(s.contacts, 0);
    assert_eq!(s.max_overlap, 0.0);
}

#[test]
fn force_is_minus_gradient_of_energy() {
    // three spheres of different radii, two contacts, displaced along a generic direction
    let hertz = Hertz::new(1e9, 0.3).unwrap();
    let radii = [0.5e-6, 0.3e-6, 0.8e-6];
    let pos = vec![
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(0.79e-6, 0.05e-6, 0.0),
        DVec3::new(-0.6e-6, -0.9e-6, 0.3e-6),
    ];
    let (f, s) = forces(&hertz, &pos, &radii);
    assert_eq!(s.contacts, 2);
    let h = 1e-13;
    for i in 0..3 {
        for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
            let (mut plus, mut minus) = (pos.clone(), pos.clone());
            plus[i] += h * axis;
            minus[i] -= h * axis;
            // the step actually taken (positions round to ulps of ~1e-6 m)
            let step = (plus[i] - minus[i]).dot(axis);
            let fd = -(energy(&hertz, &plus, &radii) - energy(&hertz, &minus, &radii)) / step;
            let fa = f[i].dot(axis);
            // central difference: truncation ~ F'' h^2 / 6 ~ 1e-17 N, energy rounding
            // ~1e-31 J / 2e-13 m ~ 1e-18 N; against forces of ~1e-7 N: 1e-8 relative is
            // a wide bound that still catches any error in the prefactor or exponent.
            let scale = f[i].length();
            assert!(
                (fd - fa).abs() <= 1e-8 * scale,
                "particle {i} axis {axis}: fd {fd} analytic {fa}"
            );
        }
    }
    // and U = (2/5) F xi for one contact
    let (e, r1, r2, xi) = (1e9 / 0.91, 0.5e-6, 0.3e-6, 1e-8);
    assert!((hertz_energy(e, r1, r2, xi) - 0.4 * hertz_force(e, r1, r2, xi) * xi).abs() < 1e-30);
}

#[test]
fn unequal_radii_and_wall_limit() {
    let hertz = Hertz::new(Y, NU).unwrap();
    let (r1, r2, xi) = (0.3e-6, 1.2e-6, 2e-9);
    let dir = DVec3::new(1.0, 2.0, -2.0) / 3.0;
    let pos = [DVec3::ZERO, dir * (r1 + r2 - xi)];
    let (f, _) = forces(&hertz, &pos, &[r1, r2]);
    // R_eff = 0.36e-6 / 1.5e-6 = 0.24 um
    let expect = (2.0 / 3.0) * (Y / (1.0 - NU * NU)) * 0.24e-6f64.sqrt() * xi.powf(1.5);
    // overlap recovered to ~1e-21 m out of 2e-9 m: 1e-12 relative is ample
    assert_relative_eq!(f[1].length(), expect, epsilon = 0.0, max_relative = 1e-10);
    assert!((f[1].normalize() - dir).length() < 1e-12);
    assert!((f[0] + f[1]).length() < 1e-12 * expect);
    // order does not matter
    let (g, s) = forces(&hertz, &[pos[1], pos[0]], &[r2, r1]);
    assert!((g[0] - f[1]).length() < 1e-12 * expect);
    // relative overlap uses the smaller radius
    assert!((s.max_relative_overlap - xi / r1).abs() < 1e-12);
    // a flat wall is the limit R_j -> infinity: R_eff = R_i
    let e = Y / (1.0 - NU * NU);
    let flat = hertz_force(e, r1, f64::INFINITY, xi);
    let closed = (2.0 / 3.0) * e * r1.sqrt() * xi.powf(1.5);
    assert_relative_eq!(flat, closed, epsilon = 0.0, max_relative = 1e-14);
    let huge = hertz_force(e, r1, 1e3, xi);
    assert_relative_eq!(huge, flat, epsilon = 0.0, max_relative = 1e-9);
}

#[test]
fn neighbour_list_path_equals_all_pairs_path() {
    // a dense random packing of mixed radii in a periodic slab, with contacts through the
    // periodic faces; the two code paths must agree to rounding
    let sim_box = SimBox::slab(5e-6, 4e-6, 0.0, 3e-6).unwrap();
    let mut rng = Rng::new(11);
    let n = 120;
    let pos: Vec<DVec3> = (0..n)
        .map(|_| {
            DVec3::new(
                rng.range(0.0, 5e-6),
                rng.range(0.0, 4e-6),
                rng.range(0.0, 3e-6),
            )
        })
        .collect();
    let radii: Vec<f64> = (0..n).map(|_| rng.range(0.2e-6, 0.45e-6)).collect();
    let vel = vec![DVec3::ZERO; n];
    let n_mobile = 100;
    let mut list = NeighbourList::new(0.05e-6).unwrap();
    list.rebuild(&pos, &radii, n_mobile, &sim_box);

    let hertz = Hertz::new(1e9, 0.3).unwrap();
    let mut with_list = vec![DVec3::ZERO; n];
    let ctx = ForceContext::new(&pos, &vel, &radii)
        .with_box(&sim_box)
        .with_mobile(n_mobile)
        .with_neighbours(&list);
    let stats_list = hertz.add_forces(&ctx, &mut with_list);
    let e_list = hertz.energy(&ctx);

    let mut brute = vec![DVec3::ZERO; n];
    let ctx = ForceContext::new(&pos, &vel, &radii)
        .with_box(&sim_box)
        .with_mobile(n_mobile);
    let stats_brute = hertz.add_forces(&ctx, &mut brute);
    let e_brute = hertz.energy(&ctx);

    assert!(stats_list.contacts > 50, "test needs many contacts");
    assert_eq!(stats_list, stats_brute);
    let scale = with_list.iter().map(|f| f.length()).fold(0.0, f64::max);
    for (a, b) in with_list.iter().zip(&brute) {
        // same pair terms summed in a different order: rounding only
        assert!((*a - *b).length() <= 1e-12 * scale);
    }
    assert_relative_eq!(e_list, e_brute, epsilon = 0.0, max_relative = 1e-12);
    // Newton's third law: the forces sum to zero
    let total: DVec3 = with_list.iter().sum();
    assert!(total.length() <= 1e-12 * scale * n as f64);
}

#[test]
fn fixed_pairs_are_skipped_but_wall_loads_are_added() {
    let hertz = Hertz::new(Y, NU).unwrap();
    let r = 0.5e-6;
    // particle 0 mobile, 1 and 2 fixed; all three overlap pairwise
    let pos = [
        DVec3::new(0.0, 0.0, 0.8e-6),
        DVec3::new(-0.45e-6, 0.0, 0.0),
        DVec3::new(0.45e-6, 0.0, 0.0),
    ];
    let vel = [DVec3::ZERO; 3];
    let radii = [r; 3];
    let mut f = [DVec3::ZERO; 3];
    let stats = hertz.add_forces(
        &ForceContext::new(&pos, &vel, &radii).with_mobile(1),
        &mut f,
    );
    assert_eq!(stats.contacts, 2, "the fixed-fixed pair is not a contact");
    // symmetric: the mobile particle is pushed straight up, the walls get equal loads
    assert!(f[0].x.abs() < 1e-12 * f[0].z && f[0].z > 0.0);
    assert!((f[1].x + f[2].x).abs() < 1e-12 * f[0].z);
    assert!((f[0] + f[1] + f[2]).length() < 1e-12 * f[0].z);
    // the wall-wall overlap (0.1 um) would give a force larger than both loads together
    assert!(f[1].x > -hertz.force_magnitude(r, r, 0.1e-6));
}

#[test]
fn damping_adds_resistance_to_approach_only() {
    let r = 0.5e-6;
    let xi = 5e-9;
    let a = 1e-10;
    let hertz = Hertz::new(1e9, 0.3).unwrap().with_damping(a).unwrap();
    let pos = [DVec3::ZERO, DVec3::new(2.0 * r - xi, 0.0, 0.0)];
    let radii = [r, r];
    let elastic = hertz.force_magnitude(r, r, xi);
    let run = |hertz: &Hertz, v1: f64| {
        let vel = [DVec3::ZERO, DVec3::new(v1, 0.0, 0.0)];
        let mut f = [DVec3::ZERO; 2];
        hertz.add_forces(&ForceContext::new(&pos, &vel, &radii), &mut f);
        f[1].x
    };
    // at rest: purely elastic (to rounding of the overlap, 1e-21 m of 5e-9 m)
    assert!((run(&hertz, 0.0) - elastic).abs() < 1e-10 * elastic);
    // approaching at 1 mm/s: F = K (xi^1.5 + 1.5 A xi^0.5 v)
    let k = elastic / xi.powf(1.5);
    let v = 1e-3;
    let expect = k * (xi.powf(1.5) + 1.5 * a * xi.sqrt() * v);
    assert!((run(&hertz, -v) - expect).abs() < 1e-9 * expect);
    // separating fast: the total is clipped at zero, never attractive
    assert_eq!(run(&hertz, 100.0), 0.0);
    // damping is off by default
    assert_eq!(Hertz::new(1e9, 0.3).unwrap().damping(), 0.0);
}

#[test]
fn invalid_parameters_are_rejected() {
    for (y, nu) in [
        (0.0, 0.3),
        (-1.0, 0.3),
        (f64::NAN, 0.3),
        (f64::INFINITY, 0.3),
    ] {
        assert!(matches!(
            Hertz::new(y, nu),
            Err(ParameterError::NotPositive { .. })
        ));
    }
    for nu in [0.5, -1.0, f64::NAN, 0.7] {
        assert!(matches!(
            Hertz::new(1e9, nu),
            Err(ParameterError::OutOfRange { .. })
        ));
    }
    assert!(Hertz::new(1e9, -0.99).is_ok() && Hertz::new(1e9, 0.4999).is_ok());
    let h = Hertz::new(1e9, 0.3).unwrap();
    assert!(h.with_damping(-1.0).is_err() && h.with_damping(f64::NAN).is_err());
}
