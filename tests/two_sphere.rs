//! The exact linear two-sphere problem (`mrfluid::two_sphere`), against limits that are
//! known in closed form, an independent Galerkin solution written here, finite differences
//! of its own energy, and the touching reference value of docs/reference.md section 8.

use std::f64::consts::PI;

use mrfluid::glam::DVec3;
use mrfluid::two_sphere::{TwoSphereError, TwoSpheres};

const A: f64 = 0.5e-6; // [m]
const CHI: f64 = 5.7; // the paper's carbonyl iron, chi_mat

/// Particle susceptibility 3 chi / (chi + 3) of a sphere (Eq. 9 with alpha = -1/3).
fn chi_p(chi: f64) -> f64 {
    3.0 * chi / (chi + 3.0)
}

/// Point-dipole enhancement of each moment of an equal pair at centre distance `d` [m],
/// field along (`true`) or across the line of centres: 1 / (1 - (2/3) chi_p (a/d)^3) and
/// 1 / (1 + (1/3) chi_p (a/d)^3).
fn dipole_enhancement(chi: f64, d: f64, along: bool) -> f64 {
    let x = chi_p(chi) * (A / d).powi(3) / 3.0;
    if along {
        1.0 / (1.0 - 2.0 * x)
    } else {
        1.0 / (1.0 + x)
    }
}

#[test]
fn touching_pair_along_the_field_matches_the_reference_enhancement() {
    // docs/reference.md section 8: 1.26836 for chi = 5.7 (against 1.19588 for point
    // dipoles, 1 / (1 - chi_p / 12)); the series is converged at order 256 to 1e-12
    let pair = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    let h = DVec3::new(0.0, 0.0, 1e4);
    let s = pair.touching(DVec3::Z, h, 128).unwrap();
    let iso = pair.isolated_moment(0, h).z;
    let ratio = s.moments[0].z / iso;
    assert!((ratio - 1.26836).abs() < 5e-6, "{ratio}");
    assert!(s.error < 1e-10, "{}", s.error);
    // the point-dipole value, for the record of the gap the correction must close
    let dip = dipole_enhancement(CHI, 2.0 * A, true);
    assert!((dip - 1.19588).abs() < 5e-6, "{dip}");
    // equal spheres: equal moments (to rounding of the LU solve)
    assert!((s.moments[0] - s.moments[1]).length() <= 1e-12 * s.moments[0].length());
}

#[test]
fn far_apart_the_exact_pair_tends_to_the_point_dipole_pair_as_d_to_the_minus_8() {
    let pair = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    for along in [true, false] {
        let h = if along { DVec3::Z } else { DVec3::X };
        let iso = pair.isolated_moment(0, h).length();
        let deviation = |d: f64| {
            let s = pair.solve_converged(DVec3::Z * d, h, 1e-13).unwrap();
            s.moments[0].length() / iso / dipole_enhancement(CHI, d, along) - 1.0
        };
        let (e10, e20) = (deviation(10.0 * A), deviation(20.0 * A));
        // the first correction beyond the dipoles: sphere 2's field gradient induces a
        // quadrupole a^5 / d^4 whose field at sphere 1 falls as 1/d^4 more: (a/d)^8, so
        // doubling d divides the deviation by 2^8 = 256 (up to the next order, 2^-2 smaller)
        let ratio = e10 / e20;
        assert!(
            ratio > 180.0 && ratio < 330.0,
            "along {along}: {e10:e} {e20:e}"
        );
        assert!(e10.abs() < 10.0 * (0.1f64).powi(8), "{e10:e}");
    }
}

#[test]
fn force_is_minus_the_energy_gradient_by_central_differences() {
    let pair = TwoSpheres::new(A, 0.7 * A, CHI, 2.0).unwrap();
    // an oblique field: both the radial and the sideways force
    let h = DVec3::new(3e4, 1e4, 5e4);
    let sep = DVec3::new(0.3, -0.2, 2.0).normalize() * 1.95 * A;
    let s = pair.solve_converged(sep, h, 1e-13).unwrap();
    let energy = |r: DVec3| pair.solve_converged(r, h, 1e-13).unwrap().energy;
    // step 1e-4 of the gap (0.25 a): O(step^2) truncation about 1e-8 relative, rounding
    // of the energy (1e-13 relative) over the step about 1e-9
    let step = 1e-4 * A;
    for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
        let fd = -(energy(sep + axis * step) - energy(sep - axis * step)) / (2.0 * step);
        let f = s.force.dot(axis);
        assert!(
            (fd - f).abs() <= 1e-6 * s.force.length(),
            "axis {axis}: fd {fd:e} analytic {f:e}"
        );
    }
}

#[test]
fn a_non_magnetic_partner_changes_nothing() {
    let pair = TwoSpheres::new(A, A, CHI, 0.0).unwrap();
    let h = DVec3::new(1e4, 0.0, 2e4);
    let s = pair.solve(DVec3::Z * 2.0 * A, h, 64).unwrap();
    // no multipoles on sphere 2, so no field on sphere 1 beyond the applied: exact zeros
    assert_eq!(s.moments[1], DVec3::ZERO);
    assert_eq!(s.force, DVec3::ZERO);
    let iso = pair.isolated_moment(0, h);
    assert!((s.moments[0] - iso).length() <= 1e-15 * iso.length());
}

#[test]
fn swapping_the_spheres_mirrors_the_solution() {
    let ab = TwoSpheres::new(A, 0.6 * A, CHI, 3.0).unwrap();
    let ba = TwoSpheres::new(0.6 * A, A, 3.0, CHI).unwrap();
    let h = DVec3::new(2e4, 0.0, 1e4);
    let sep = DVec3::new(0.4, 0.0, 1.0).normalize() * 1.7 * A;
    let s1 = ab.solve(sep, h, 96).unwrap();
    let s2 = ba.solve(-sep, h, 96).unwrap();
    // the same physical pair: moments exchanged, force on the "second" sphere reversed;
    // two LU solves of permuted systems agree to rounding
    let tol = 1e-12;
    assert!((s1.moments[0] - s2.moments[1]).length() <= tol * s1.moments[0].length());
    assert!((s1.moments[1] - s2.moments[0]).length() <= tol * s1.moments[0].length());
    assert!((s1.force + s2.force).length() <= 1e-10 * s1.force.length());
    assert!((s1.energy - s2.energy).abs() <= 1e-12 * s1.energy.abs());
}

#[test]
fn near_contact_the_exact_attraction_exceeds_the_dipole_one_along_the_field() {
    let pair = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    let h = DVec3::new(0.0, 0.0, 1e4);
    let s = pair.touching(DVec3::Z, h, 128).unwrap();
    let m0 = pair.isolated_moment(0, h).z;
    // point dipoles at 2a with their own self-consistent moments: F = -3 mu0 m^2/(2 pi d^4)
    let m = m0 * dipole_enhancement(CHI, 2.0 * A, true);
    let f_dip = -3.0 * mrfluid::MU0 * m * m / (2.0 * PI * (2.0 * A).powi(4));
    // docs/reference.md section 8 records the converged ratio (3.21): assert the bound
    // that matters, that point dipoles miss more than half the attraction at contact
    assert!(
        s.force.z < 2.0 * f_dip,
        "exact {:e} dipole {f_dip:e}",
        s.force.z
    );
}

#[test]
fn high_susceptibility_at_a_small_gap_converges_or_says_it_did_not() {
    // chi = 1000, gap 0.01 a: a hard case (the series ratio approaches 1)
    let pair = TwoSpheres::new(A, A, 1000.0, 1000.0).unwrap();
    let h = DVec3::Z * 1e3;
    match pair.solve_converged(DVec3::Z * 2.01 * A, h, 1e-8) {
        Ok(s) => {
            assert!(s.error <= 1e-8);
            // far above the dipole value and finite
            let iso = pair.isolated_moment(0, h).z;
            assert!(s.moments[0].z.is_finite() && s.moments[0].z / iso > 1.5);
        }
        Err(TwoSphereError::NotConverged { change, .. }) => assert!(change > 1e-8),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    assert!(TwoSpheres::new(-A, A, 1.0, 1.0).is_err());
    assert!(TwoSpheres::new(A, A, f64::NAN, 1.0).is_err());
    assert!(TwoSpheres::new(A, A, -0.5, 1.0).is_err());
    let pair = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    let err = pair.solve(DVec3::Z * 1.5 * A, DVec3::Z, 16).unwrap_err();
    assert!(matches!(err, TwoSphereError::Overlap { .. }), "{err}");
    assert!(err.to_string().contains("overlap"));
    assert!(pair.solve(DVec3::Z * f64::NAN, DVec3::Z, 16).is_err());
    assert!(pair
        .solve(DVec3::Z * 3.0 * A, DVec3::Z * f64::INFINITY, 16)
        .is_err());
    assert!(pair.solve(DVec3::Z * 3.0 * A, DVec3::Z, 0).is_err());
    assert!(pair.touching(DVec3::ZERO, DVec3::Z, 16).is_err());
    assert!(pair
        .solve_converged(DVec3::Z * 3.0 * A, DVec3::Z, 0.0)
        .is_err());
}

// ---- an independent solution: Galerkin projection of the boundary conditions --------

/// Gauss-Legendre nodes and weights on [-1, 1] by Newton's method on P_q.
fn gauss_legendre(q: usize) -> Vec<(f64, f64)> {
    (0..q)
        .map(|i| {
            let mut x = (PI * (i as f64 + 0.75) / (q as f64 + 0.5)).cos();
            let mut dp = 1.0;
            for _ in 0..100 {
                let (p, d) = legendre_and_derivative(q, x);
                dp = d;
                let dx = p / d;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            let (_, d) = legendre_and_derivative(q, x);
            dp = if d != 0.0 { d } else { dp };
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 1..n {
        let p2 = ((2 * k + 1) as f64 * x * p1 - k as f64 * p0) / (k + 1) as f64;
        p0 = p1;
        p1 = p2;
    }
    (p1, n as f64 * (p0 - x * p1) / (1.0 - x * x))
}

/// Moment ratios m_i / m_iso of an axial pair (radius 1, distance `d`, field 1 along the
/// axis), from N multipoles per sphere whose boundary conditions are projected onto P_l by
/// Gauss-Legendre quadrature of the other sphere's harmonics evaluated point by point (no
/// addition theorem), solved by Gaussian elimination.
fn galerkin_axial(mu: [f64; 2], d: f64, n: usize, q: usize) -> [f64; 2] {
    let nodes = gauss_legendre(q);
    let m = 2 * n;
    let mut mat = vec![vec![0.0; m + 1]; m];
    let centres = [0.0, d];
    for sphere in 0..2 {
        let other = 1 - sphere;
        for l in 1..=n {
            let row = sphere * n + l - 1;
            let lf = l as f64;
            // own multipole A_l: mu l Phi_l - a Psi_l = (mu l + l + 1) A_l (a = 1)
            mat[row][sphere * n + l - 1] += mu[sphere] * lf + lf + 1.0;
            // applied potential -z: l = 1 only: -(mu - 1)
            if l == 1 {
                mat[row][m] += mu[sphere] - 1.0;
            }
            // the other sphere's multipoles, projected
            for s in 1..=n {
                let mut phi = 0.0;
                let mut psi = 0.0;
                for &(x, w) in &nodes {
                    // surface point of `sphere` at polar cosine x (meridian plane y = 0)
                    let sin = (1.0 - x * x).sqrt();
                    let p = DVec3::new(sin, 0.0, centres[sphere] + x);
                    let normal = DVec3::new(sin, 0.0, x);
                    let r = p - DVec3::new(0.0, 0.0, centres[other]);
                    let rho = r.length();
                    let c = r.z / rho;
                    let (pn, dpn) = legendre_and_derivative(s, c);
                    let f = pn / rho.powi(s as i32 + 1);
                    // gradient of P_s(cos t)/rho^(s+1) in spherical parts about `other`
                    let st = (1.0 - c * c).sqrt();
                    let d_r = -(s as f64 + 1.0) * pn / rho.powi(s as i32 + 2);
                    let d_t = -st * dpn / rho.powi(s as i32 + 2);
                    let r_hat = r / rho;
                    // the surface points have x >= 0, so the meridian angle is 0
                    let t_hat = DVec3::new(c, 0.0, -st);
                    let grad = d_r * r_hat + d_t * t_hat;
                    let (pl, _) = legendre_and_derivative(l, x);
                    let norm = (2.0 * lf + 1.0) / 2.0;
                    phi += norm * w * f * pl;
                    psi += norm * w * grad.dot(normal) * pl;
                }
                mat[row][other * n + s - 1] += mu[sphere] * lf * phi - psi;
            }
        }
    }
    // Gaussian elimination with partial pivoting on the augmented matrix
    for c in 0..m {
        let p = (c..m)
            .max_by(|&i, &j| mat[i][c].abs().total_cmp(&mat[j][c].abs()))
            .unwrap();
        mat.swap(c, p);
        for r in c + 1..m {
            let f = mat[r][c] / mat[c][c];
            for k in c..=m {
                mat[r][k] -= f * mat[c][k];
            }
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|k| mat[r][k] * x[k]).sum();
        x[r] = (mat[r][m] - s) / mat[r][r];
    }
    // isolated A_1 = (mu - 1)/(mu + 2)
    [
        x[0] / ((mu[0] - 1.0) / (mu[0] + 2.0)),
        x[n] / ((mu[1] - 1.0) / (mu[1] + 2.0)),
    ]
}

#[test]
fn the_multipole_solution_equals_an_independent_galerkin_solution() {
    // unequal materials at gaps 0.2 a and 0.5 a; 40 multipoles and 120 nodes converge the
    // Galerkin solution to about 1e-11 here (checked by 30/90 against 40/120 below)
    for (chi2, d) in [(2.0, 2.2), (CHI, 2.5)] {
        let g = galerkin_axial([1.0 + CHI, 1.0 + chi2], d, 40, 120);
        let g_coarse = galerkin_axial([1.0 + CHI, 1.0 + chi2], d, 30, 90);
        let pair = TwoSpheres::new(A, A, CHI, chi2).unwrap();
        let s = pair
            .solve_converged(DVec3::Z * d * A, DVec3::Z, 1e-13)
            .unwrap();
        for i in 0..2 {
            let ratio = s.moments[i].z / pair.isolated_moment(i, DVec3::Z).z;
            assert!(
                (g[i] - g_coarse[i]).abs() < 1e-10,
                "galerkin unconverged {g:?} {g_coarse:?}"
            );
            assert!(
                (ratio - g[i]).abs() < 1e-9,
                "sphere {i} d {d}: {ratio} vs {}",
                g[i]
            );
        }
    }
}

#[test]
fn very_permeable_touching_spheres_report_their_slow_convergence() {
    // chi = 1e4 at contact: the series converge slowly, and the result must say so rather
    // than look converged: the extrapolated value and the last order differ, and the
    // reported error is that difference (above 1e-3 here), not a rounding-level number
    let pair = TwoSpheres::new(A, A, 1e4, 1e4).unwrap();
    let s = pair.touching(DVec3::Z, DVec3::Z, 64).unwrap();
    let last = pair.solve(DVec3::Z * 2.0 * A, DVec3::Z, 256).unwrap();
    assert!(s.error > 1e-3, "{}", s.error);
    let diff = (s.moments[0] - last.moments[0]).length() / s.moments[0].length();
    assert!(diff <= s.error * (1.0 + 1e-12), "{diff} vs {}", s.error);
    // and the moment is above the iron value's, as a more permeable pair must be
    let iron = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    let r = |p: &TwoSpheres, m: f64| m / p.isolated_moment(0, DVec3::Z).z;
    let iron_t = iron.touching(DVec3::Z, DVec3::Z, 64).unwrap();
    assert!(r(&pair, s.moments[0].z) > r(&iron, iron_t.moments[0].z));
}

#[test]
fn equal_spheres_use_their_mirror_symmetry_and_agree_with_the_general_system() {
    // equal spheres take the halved system; a radius one part in 1e12 larger forces the
    // general one on (practically) the same pair: results agree to 1e-10 (the perturbation
    // itself moves them by about 1e-12)
    let equal = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    let general = TwoSpheres::new(A, A * (1.0 + 1e-12), CHI, CHI).unwrap();
    let h = DVec3::new(2e4, 0.0, 1e4);
    let sep = DVec3::new(0.3, 0.1, 1.0).normalize() * 2.1 * A;
    let s1 = equal.solve(sep, h, 64).unwrap();
    let s2 = general.solve(sep, h, 64).unwrap();
    for i in 0..2 {
        let m = s1.moments[i];
        assert!(
            (m - s2.moments[i]).length() <= 1e-10 * m.length(),
            "{m} {}",
            s2.moments[i]
        );
    }
    assert!((s1.force - s2.force).length() <= 1e-10 * s1.force.length());
    assert!((s1.energy - s2.energy).abs() <= 1e-10 * s1.energy.abs());
}
