//! Boundaries at the System level: minimum image across the periodic x face (Hertz, Eq. 6,
//! through the face, with positions wrapped into the box) and walls of fixed particles that
//! hold a particle driven into them by the fluid (Stokes, Eq. 5), with the wall force and
//! the normal stress that it implies.

mod dem_common;

use dem_common::{bisect, gamma, hertz, ETA, NU, R};
use mrfluid::glam::DVec3;
use mrfluid::{FluidVelocity, Hertz, Overdamped, SimBox, Stokes, System};

/// Overdamped Hertz pair of equal spheres: each moves at F/gamma, so the overlap obeys
/// d xi/dt = -2 K xi^(3/2)/gamma, K = 2/3 E' sqrt(R/2), solved by
/// xi(t) = (xi0^(-1/2) + K t/gamma)^(-2).
fn pair_overlap(young: f64, xi0: f64, t: f64) -> f64 {
    let k = hertz(young, NU, R, R, 1.0); // K xi^(3/2) at xi = 1 m is K
    (xi0.powf(-0.5) + k * t / gamma(ETA, R)).powi(-2)
}

/// Initial x of particle A \[m\], just inside the lower x face.
fn x_a() -> f64 {
    0.05 * R
}

/// Runs the pair straddling the x face for `steps` steps of `dt`; returns the system.
fn straddling_pair(young: f64, xi0: f64, flow: f64, dt: f64, steps: u64) -> (System, f64) {
    let (lx, ly) = (10e-6, 8e-6);
    let sim_box = SimBox::slab(lx, ly, 0.0, 5e-6).unwrap();
    // A just inside the lower x face, B near the upper one: 2R - xi0 apart through the
    // face only; the direct distance is lx - (2R - xi0) = 18 R
    let x_a = x_a();
    let pos = [
        DVec3::new(x_a, 3e-6, 2.5e-6),
        DVec3::new(lx + x_a - (2.0 * R - xi0), 3e-6, 2.5e-6),
    ];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .sim_box(sim_box)
        .contacts(Hertz::new(young, NU).unwrap())
        .drag(
            Stokes::new(ETA)
                .unwrap()
                .with_flow(FluidVelocity::Uniform(DVec3::new(-flow, 0.0, 0.0)))
                .unwrap(),
        )
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    sys.run(steps, dt, |_| {}).unwrap();
    (sys, lx)
}

#[test]
fn pair_across_the_periodic_face_pushes_apart_and_wraps() {
    let young = 1e8;
    let xi0 = 0.1 * R;
    // linearised relaxation time gamma/(2 * 3/2 K sqrt(xi0)) of the overlap
    let k = hertz(young, NU, R, R, 1.0);
    let tau0 = gamma(ETA, R) / (3.0 * k * xi0.sqrt());
    let t_end = tau0; // the overlap falls to (3/4)^2 of xi0 by then
    let flow = 0.5 * R / t_end; // both drift half a radius along -x meanwhile
    let mut errors = Vec::new();
    for steps in [400u64, 800] {
        let dt = t_end / steps as f64;
        let (sys, lx) = straddling_pair(young, xi0, flow, dt, steps);
        let p = sys.positions();
        // wrapped into [0, lx): A crossed x = 0 and reappears near lx
        for q in p {
            assert!(q.x >= 0.0 && q.x < lx, "x = {:e}", q.x);
        }
        assert!(p[0].x > lx - 0.5 * R, "A was not wrapped: x = {:e}", p[0].x);
        let d = sys.sim_box().minimum_image(p[0] - p[1]);
        let xi = 2.0 * R - d.length();
        let xi_ref = pair_overlap(young, xi0, sys.time());
        errors.push((xi - xi_ref).abs() / xi_ref);
        // pushed apart along x only, and B stays on the A side through the face
        assert!(d.x > 0.0 && d.y == 0.0 && d.z == 0.0);
        // centre of mass: the Hertz pair forces cancel exactly, the flow moves it by
        // -flow t; rounding of the wrap and of 800 position updates is < 1e-18 m
        let cm = sys.sim_box().wrap(p[1] + 0.5 * d);
        let cm_x_ref = (x_a() - 0.5 * (2.0 * R - xi0) - flow * sys.time()).rem_euclid(lx);
        let dx = sys
            .sim_box()
            .minimum_image(DVec3::new(cm.x - cm_x_ref, 0.0, 0.0));
        assert!(dx.x.abs() < 1e-15, "centre of mass off by {:e} m", dx.x);
    }
    eprintln!(
        "explicit Euler overlap error: {:.3e} (400 steps), {:.3e} (800)",
        errors[0], errors[1]
    );
    // explicit Euler is first order: the error halves with dt (global error ~ dt/(2 tau0)
    // times an O(1) factor; measured 5.4e-4 at 400 steps)
    assert!(errors[0] < 1e-3, "error {:e}", errors[0]);
    let ratio = errors[0] / errors[1];
    assert!(ratio > 1.8 && ratio < 2.2, "error ratio {ratio}");
}

#[test]
fn wall_holds_a_particle_pushed_by_the_flow_and_carries_the_drag() {
    let (lx, ly, gap) = (5e-6, 5e-6, 4e-6);
    let (z_lo, z_hi) = (0.0, gap);
    let (spacing, r_wall) = (0.5e-6, 0.25e-6);
    let young = 1e7;
    let v_flow = 0.01; // towards the lower wall
    let sim_box = SimBox::slab(lx, ly, z_lo, z_hi).unwrap();
    // Build once to read the wall layout, then place the particle over a hollow between
    // four wall particles (a stable spot: contacts only with these four).
    let probe = System::builder()
        .non_magnetic_particles(&[DVec3::new(1e-6, 1e-6, 2e-6)], R)
        .sim_box(sim_box)
        .walls(spacing, r_wall)
        .contacts(Hertz::new(young, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    let walls = probe.walls().particles;
    let (lower, upper) = (walls.lower, walls.upper);
    assert!(!lower.is_empty() && upper.len() == lower.len());
    let w = probe.positions();
    let s = w[lower.start + 1].x - w[lower.start].x; // actual lattice spacing
    assert!(
        s <= spacing * (1.0 + 1e-12) && s > 0.9 * spacing,
        "s = {s:e}"
    );
    let hollow = w[lower.start + 1] + DVec3::new(0.5 * s, 0.5 * s, 0.0);
    // lateral distance to the four wall particles around the hollow
    let l = s / 2f64.sqrt();
    let h_touch = ((R + r_wall).powi(2) - l * l).sqrt();
    let start = DVec3::new(hollow.x, hollow.y, z_lo + h_touch + 0.1e-6);

    let mut sys = System::builder()
        .non_magnetic_particles(&[start], R)
        .sim_box(sim_box)
        .walls(spacing, r_wall)
        .contacts(Hertz::new(young, NU).unwrap())
        .drag(
            Stokes::new(ETA)
                .unwrap()
                .with_flow(FluidVelocity::Uniform(DVec3::new(0.0, 0.0, -v_flow)))
                .unwrap(),
        )
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    let drag = gamma(ETA, R) * v_flow; // Stokes force on the particle at rest [N]

    // Reference: four equal contacts; each overlap xi gives K xi^1.5 along the bond, of
    // which the z part h/d balances a quarter of the drag, d = R + r_w - xi.
    let xi_eq = bisect(0.0, 0.5 * r_wall, |xi| {
        let d = R + r_wall - xi;
        let h = (d * d - l * l).sqrt();
        4.0 * hertz(young, NU, R, r_wall, xi) * h / d - drag
    });
    let d_eq = R + r_wall - xi_eq;
    let h_eq = (d_eq * d_eq - l * l).sqrt();

    // approach 0.1 um at 1 cm/s (10 us), then relax with the contact time gamma/k ~ 0.7 us
    let dt = 1e-7;
    sys.run(600, dt, |_| {}).unwrap();
    let p = sys.positions()[0];
    assert!(p.z > z_lo && p.z < z_hi);
    assert_eq!(sys.contacts().count, 4);
    let walls = sys.walls().force;
    let (f_lo, f_hi) = (walls.lower, walls.upper);
    eprintln!(
        "height {:.6e} m (ref {:.6e}), overlap {:.3e} m, lower wall force {:?} N, drag {drag:.4e} N",
        p.z - z_lo,
        h_eq,
        xi_eq,
        f_lo
    );
    // equilibrium height to 1e-9 relative: the remaining relaxation is e^(-60) and the
    // bisection is exact to rounding
    assert!((p.z - z_lo - h_eq).abs() < 1e-9 * h_eq);
    // the wall carries the drag: total force on the wall particles equals the Stokes force
    // on the particle (Newton's third law at equilibrium); lateral parts cancel by the
    // symmetry of the hollow up to rounding of the layer positions
    assert!((f_lo.z + drag).abs() < 1e-9 * drag, "f_lo = {f_lo:?}");
    assert!(f_lo.x.abs() < 1e-9 * drag && f_lo.y.abs() < 1e-9 * drag);
    assert_eq!(f_hi, DVec3::ZERO);
    // normal stress = wall force / area
    let walls = sys.walls().stress;
    let (s_lo, s_hi) = (walls.lower, walls.upper);
    let area = lx * ly;
    assert!((s_lo.z - f_lo.z / area).abs() < 1e-15 * (drag / area));
    assert_eq!(s_hi, DVec3::ZERO);
    // the particle is at rest: its overdamped velocity is the residual force / gamma
    assert!(sys.velocities()[0].length() < 1e-9 * v_flow);
    // written frames mark the wall spheres as fixed (`W`), the mobile sphere as `N`
    let mut xyz = Vec::new();
    mrfluid::io::write_xyz(&mut xyz, &sys.frame()).unwrap();
    let text = String::from_utf8(xyz).unwrap();
    let label = |c: &str| text.lines().skip(2).filter(|l| l.starts_with(c)).count();
    assert_eq!(label("N "), 1);
    assert_eq!(label("W "), lower.len() + upper.len());
}
