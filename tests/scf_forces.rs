//! Dipole forces (Eqs. 3-4) of the self-consistent moments: minus the gradient of the
//! total dipole energy (Eq. 2) at fixed moments, Newton's third law, and the saturated
//! touching pair of docs/reference.md section 4.

mod common;

use common::*;
use mrfluid::dipole::{dipole_energy, dipole_force};
use mrfluid::glam::DVec3;
use mrfluid::{Anderson, DipoleForce, System};

/// Total dipole energy sum_{i<j} E_ij (Eq. 2) [J], summed here independently of the crate.
fn total_energy(pos: &[DVec3], m: &[DVec3]) -> f64 {
    let mut e = 0.0;
    for i in 0..pos.len() {
        for j in (i + 1)..pos.len() {
            e += dipole_energy(pos[i] - pos[j], m[i], m[j]);
        }
    }
    e
}

/// A solved nonlinear random cluster with dipole forces.
fn cluster(n: usize, phi: f64, b: DVec3, seed: u64) -> System {
    let mut rng = Rng::new(seed);
    let pos = random_spheres(n, A, cube_side(n, A, phi), &mut rng);
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .applied_field(b)
        .dipoles(DipoleForce::new())
        .solver(Anderson::new(1e-12, 20, 200).unwrap())
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    sys
}

#[test]
fn forces_are_minus_the_energy_gradient_at_fixed_moments() {
    // mu0 H = 0.2 T: a nonlinear state (M/Ms ~ 0.2-0.4) with moments not along the field.
    let sys = cluster(40, 0.25, DVec3::new(0.05, 0.0, 0.2), 11);
    let pos = sys.positions().to_vec();
    let m = sys.moments().to_vec();
    let forces = sys.forces().to_vec();
    // Step h = 1e-5 a: truncation error (h / r)^2 ~ 1e-11 relative; rounding
    // eps |E_total| / (h |F|) ~ 1e-16 * 40 * 2a / h ~ 1e-9. Tolerance 1e-6 of |F_i|.
    let h = 1e-5 * A;
    for i in [0, 7, 19, 39] {
        let mut fd = DVec3::ZERO;
        for k in 0..3 {
            let mut p = pos.clone();
            p[i][k] += h;
            let e_plus = total_energy(&p, &m);
            p[i][k] -= 2.0 * h;
            let e_minus = total_energy(&p, &m);
            fd[k] = -(e_plus - e_minus) / (2.0 * h);
        }
        let f = forces[i];
        assert!(f.length() > 0.0);
        assert!(
            (f - fd).length() < 1e-6 * f.length(),
            "particle {i}: force {f} vs -grad E {fd}"
        );
    }
    // The system's potential energy is the same sum (Eq. 2), to rounding (1e-12).
    let e = sys.potential_energy();
    let want = total_energy(&pos, &m);
    assert!(rel(e, want) < 1e-12, "{e} vs {want}");
    // And the forces are the pair sums of Eq. 3-4, computed here pair by pair (1e-12).
    for i in 0..pos.len() {
        let f: DVec3 = (0..pos.len())
            .filter(|&j| j != i)
            .map(|j| dipole_force(pos[i] - pos[j], m[i], m[j]))
            .sum();
        assert!((forces[i] - f).length() < 1e-12 * f.length().max(1e-30));
    }
}

#[test]
fn internal_forces_sum_to_zero() {
    for (seed, b) in [
        (1, DVec3::new(0.0, 0.0, 0.14)),
        (2, DVec3::new(0.3, -0.2, 1.0)),
    ] {
        let sys = cluster(80, 0.3, b, seed);
        let f = sys.forces();
        let total: DVec3 = f.iter().copied().sum();
        let scale: f64 = f.iter().map(|v| v.length()).sum();
        // Pair forces are antisymmetric term by term: only rounding remains, 1e-12 of the
        // summed magnitudes.
        assert!(scale > 0.0);
        assert!(total.length() < 1e-12 * scale, "{total} vs {scale}");
    }
}

#[test]
fn non_magnetic_particles_feel_no_dipole_force() {
    let pos = [DVec3::new(0.0, 0.0, -A), DVec3::new(0.0, 0.0, A)];
    let walls = [
        DVec3::new(3.0 * A, 0.0, 0.0),
        DVec3::new(-3.0 * A, 0.0, 0.0),
    ];
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .non_magnetic_particles(&walls, A)
        .applied_field(DVec3::new(0.0, 0.0, 0.42))
        .dipoles(DipoleForce::new())
        .build()
        .unwrap();
    let f = sys.update_forces().unwrap().to_vec();
    assert_eq!(f.len(), 4);
    assert_eq!(f[2], DVec3::ZERO);
    assert_eq!(f[3], DVec3::ZERO);
    assert!(f[0].z > 0.0 && f[1].z < 0.0, "{f:?}");
}

/// Solves a pair of 1 um spheres at 100 T along z (tanh saturates exactly: the moments
/// are V Ms to the last bit) and returns (moments, forces).
fn saturated_pair(offset: DVec3) -> (Vec<DVec3>, Vec<DVec3>) {
    let pos = [-0.5 * offset, 0.5 * offset];
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 100.0))
        .dipoles(DipoleForce::new())
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    (sys.moments().to_vec(), sys.forces().to_vec())
}

#[test]
fn saturated_touching_pair_forces_match_reference_section_4() {
    let ms_v = MS * volume(A);
    // Head to tail: 3.042e-7 N attraction (four digits: tolerance 5e-11 N).
    let (m, f) = saturated_pair(DVec3::new(0.0, 0.0, 2.0 * A));
    for mi in &m {
        assert!(rel(mi.z, ms_v) < 1e-15, "not saturated: {mi}");
    }
    // Particle 1 is on top: pulled down towards particle 0.
    assert!((f[1].z + 3.042e-7).abs() < 5e-11, "{}", f[1].z);
    assert!((f[0].z - 3.042e-7).abs() < 5e-11, "{}", f[0].z);
    // The closed form 6 (mu0 / 4 pi) (Ms V)^2 / (2a)^4 to rounding.
    let closed = 6.0e-7 * ms_v * ms_v / (2.0 * A).powi(4);
    assert!(rel(-f[1].z, closed) < 1e-13);
    assert!(f[1].x == 0.0 && f[1].y == 0.0);

    // Side by side (pair along x, field along z): 1.521e-7 N repulsion.
    let (m, f) = saturated_pair(DVec3::new(2.0 * A, 0.0, 0.0));
    for mi in &m {
        assert!(rel(mi.z, ms_v) < 1e-15, "not saturated: {mi}");
    }
    // Particle 1 is at +x: pushed further to +x.
    assert!((f[1].x - 1.521e-7).abs() < 5e-11, "{}", f[1].x);
    assert!((f[0].x + 1.521e-7).abs() < 5e-11, "{}", f[0].x);
    assert!(rel(f[1].x, 0.5 * closed) < 1e-13);
}

#[test]
fn forces_follow_a_change_of_the_applied_field() {
    // update_forces re-solves after set_applied_field: a touching pair along z attracts
    // more strongly at a higher field, and the force is that of the new moments.
    let pos = [DVec3::new(0.0, 0.0, -A), DVec3::new(0.0, 0.0, A)];
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .dipoles(DipoleForce::new())
        .build()
        .unwrap();
    let f_low = sys.update_forces().unwrap()[1].z;
    sys.set_applied_field(DVec3::new(0.0, 0.0, 0.42)).unwrap();
    let f_high = sys.update_forces().unwrap()[1].z;
    assert!(sys.is_solved());
    let m = sys.moments().to_vec();
    let want = dipole_force(pos[1] - pos[0], m[1], m[0]).z;
    assert!(f_low < 0.0 && f_high < 2.0 * f_low, "{f_low} {f_high}");
    assert!(rel(f_high, want) < 1e-12);
}
