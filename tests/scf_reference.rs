//! docs/reference.md sections 1 and 2: the self-consistent moments of isolated spheres, pairs,
//! finite and infinite touching chains, in the linear and the nonlinear regime.
//!
//! m0 is the isolated-sphere moment V |M| of `Material::magnetization` (Eq. 10); the
//! closed forms follow from the linear response m = 3 beta V H_loc (chi_sphere = 3 beta,
//! Eq. 17 with alpha = -1/3) and the dipole field of Eq. 8.

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::{Anderson, Material, System, MU0};

/// Riemann zeta(3) (Apery's constant).
const ZETA3: f64 = 1.202_056_903_159_594_3;

/// Linear-regime applied field mu0 H = 1e-6 T: the isolated tanh sphere is at
/// M/Ms ~ 1e-6, so the law's cubic correction (x^3/3) is ~1e-13 relative, far below
/// every tolerance below.
const B_LINEAR: f64 = 1e-6;

/// A tight solver: relative residual 1e-13 of Eq. 10. The moment error is at most about
/// residual / (1 - rho(beta K)) <~ 1e-12 for these scenes.
fn tight() -> Anderson {
    Anderson::new(1e-13, 20, 200).unwrap()
}

/// Solves the moments of spheres of radius `A` at `pos` in the applied field `b` \[T\].
fn solve(pos: &[DVec3], mat: &Material, b: DVec3) -> Vec<DVec3> {
    let mut sys = System::builder()
        .magnetic_particles(pos, A, mat.clone())
        .fluid_volume(1e-15)
        .applied_field(b)
        .solver(tight())
        .build()
        .unwrap();
    let report = sys.solve_moments().unwrap();
    assert!(report.residual <= 1e-13, "{report:?}");
    assert!(sys.moments().iter().all(|m| m.is_finite()));
    sys.moments().to_vec()
}

/// m / m0 for every particle, the moments projected on the field direction.
fn enhancement(pos: &[DVec3], mat: &Material, b: DVec3) -> Vec<f64> {
    let m0 = volume(A) * mat.magnetization(b.length() / MU0);
    let e = b.normalize();
    solve(pos, mat, b).iter().map(|m| m.dot(e) / m0).collect()
}

#[test]
fn isolated_sphere_matches_section_1_for_all_laws() {
    // docs/reference.md section 1, six digits shown: tolerance 1e-6 absolute on M/Ms (half a
    // unit of the last digit, plus the 1e-15 accuracy of the Eq. 10 solve).
    let table = [
        (Law::Tanh, [0.160531, 0.469293, 0.992391]),
        (Law::Langevin, [0.160143, 0.458111, 0.888211]),
        (Law::FrohlichKennelly, [0.151664, 0.394444, 0.763015]),
    ];
    for (law, row) in table {
        let mat = material(law, CHI);
        for (b, want) in [0.14, 0.42, 1.4].into_iter().zip(row) {
            // Through the System (one particle: the local field is the applied field)...
            let m = solve(&[DVec3::ZERO], &mat, DVec3::new(0.0, 0.0, b));
            let got = m[0].z / volume(A) / MS;
            assert!((got - want).abs() < 1e-6, "{law:?} {b} T: {got} vs {want}");
            // ...and exactly the isolated response of Material (no dipolar field at all).
            let direct = mat.magnetization(b / MU0) / MS;
            assert!((got - direct).abs() <= 1e-15, "{got} vs {direct}");
            assert_eq!(m[0].x, 0.0);
            assert_eq!(m[0].y, 0.0);
        }
    }
    // Frohlich-Kennelly closed form (docs/reference.md section 1): smaller root of
    // (chi N) m^2 - (1 + chi h + chi N) m + chi h = 0, N = 1/3, h = H/Ms.
    let mat = material(Law::FrohlichKennelly, CHI);
    for b in [0.01, 0.14, 0.42, 1.4, 5.0] {
        let h = b / MU0 / MS;
        let (qa, qb, qc) = (CHI / 3.0, -(1.0 + CHI * h + CHI / 3.0), CHI * h);
        let root = (-qb - (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        let got = solve(&[DVec3::ZERO], &mat, DVec3::new(b, 0.0, 0.0))[0].x / volume(A) / MS;
        // Quadratic formula loses ~1e-15 relative to cancellation: 1e-12 is ample.
        assert!(rel(got, root) < 1e-12, "{b} T: {got} vs {root}");
    }
}

#[test]
fn pairs_along_and_across_the_field_match_closed_forms() {
    let mat = iron();
    let beta = beta_of(CHI);
    // The closed forms reproduce the touching values of docs/reference.md section 2 (six
    // digits: 1e-6).
    let along = |r: f64| 1.0 / (1.0 - 2.0 * beta * (A / r).powi(3));
    let across = |r: f64| 1.0 / (1.0 + beta * (A / r).powi(3));
    assert!((along(2.0 * A) - 1.195876).abs() < 1e-6);
    assert!((across(2.0 * A) - 0.924303).abs() < 1e-6);
    let bz = DVec3::new(0.0, 0.0, B_LINEAR);
    for r_over_a in [2.0, 2.2, 2.5, 3.0, 4.0, 8.0] {
        let r = r_over_a * A;
        // Along: the pair on the z axis, field along z.
        let pos = [
            DVec3::new(0.0, 0.0, -0.5 * r),
            DVec3::new(0.0, 0.0, 0.5 * r),
        ];
        let m = enhancement(&pos, &mat, bz);
        // Tolerance 1e-10 relative: the solve is good to ~1e-12 and the law is linear to
        // ~1e-13 at 1e-6 T.
        for mi in &m {
            assert!(rel(*mi, along(r)) < 1e-10, "along r={r_over_a}a: {mi}");
        }
        // Across: the pair on the x axis, field along z.
        let pos = [
            DVec3::new(-0.5 * r, 0.0, 0.0),
            DVec3::new(0.5 * r, 0.0, 0.0),
        ];
        let moments = solve(&pos, &mat, bz);
        let m0 = volume(A) * mat.magnetization(B_LINEAR / MU0);
        for mi in &moments {
            assert!(rel(mi.z / m0, across(r)) < 1e-10, "across r={r_over_a}a");
            // By symmetry the moments stay exactly parallel to the field (up to rounding).
            assert!(mi.x.abs() < 1e-12 * mi.z, "{mi}");
        }
    }
    // A pair along an oblique field: the response is the superposition of the two cases
    // (the linear problem is linear): m = m0 (along(r) cos t e_par + across(r) sin t e_perp).
    let r = 2.0 * A;
    let pos = [
        DVec3::new(0.0, 0.0, -0.5 * r),
        DVec3::new(0.0, 0.0, 0.5 * r),
    ];
    let t: f64 = 0.7;
    let b = B_LINEAR * DVec3::new(t.sin(), 0.0, t.cos());
    let m0 = volume(A) * mat.magnetization(B_LINEAR / MU0);
    let m = solve(&pos, &mat, b);
    let want = m0 * DVec3::new(across(r) * t.sin(), 0.0, along(r) * t.cos());
    for mi in &m {
        assert!(
            (*mi - want).length() < 1e-10 * want.length(),
            "{mi} vs {want}"
        );
    }
}

#[test]
fn linear_regime_enhancement_does_not_depend_on_the_field() {
    // m/m0 of a touching pair at 1e-6 T and 1e-4 T: equal to the law's nonlinearity,
    // (M/Ms)^2 ~ 1e-8 at 1e-4 T, so a 1e-7 relative tolerance.
    let mat = iron();
    let pos = [DVec3::new(0.0, 0.0, -A), DVec3::new(0.0, 0.0, A)];
    let lo = enhancement(&pos, &mat, DVec3::new(0.0, 0.0, 1e-6));
    let hi = enhancement(&pos, &mat, DVec3::new(0.0, 0.0, 1e-4));
    assert!(rel(lo[0], hi[0]) < 1e-7, "{} vs {}", lo[0], hi[0]);
    // ... and at 0.14 T the nonlinearity is visible (the pair is no longer linear).
    let nl = enhancement(&pos, &mat, DVec3::new(0.0, 0.0, 0.14));
    assert!(rel(nl[0], lo[0]) > 1e-3);
}

/// End, centre (particle n/2; for even n the left one of the two central particles) and
/// mean of m/m0 for a touching chain of `n` along the field.
fn chain_enhancement(n: usize, mat: &Material) -> (f64, f64, f64) {
    let pos = chain(n, 2.0 * A, DVec3::Z);
    let m = enhancement(&pos, mat, DVec3::new(0.0, 0.0, B_LINEAR));
    // Mirror symmetry of the chain: the moments are symmetric (exact up to rounding).
    for k in 0..n {
        assert!(rel(m[k], m[n - 1 - k]) < 1e-12);
    }
    let mean = m.iter().sum::<f64>() / n as f64;
    (m[0], m[(n - 1) / 2], mean)
}

#[test]
fn finite_touching_chains_match_reference_at_beta_0_655() {
    // chi_mat = 5.7 gives beta = 5.7 / 8.7 = 0.6551724..., the table's beta = 0.655172.
    let mat = iron();
    assert!((beta_of(CHI) - 0.655172).abs() < 1e-6);
    // Six significant digits in docs/reference.md section 2: tolerance 1e-5 absolute.
    let table = [
        (3, [1.25697, 1.41177, 1.30857]),
        (5, [1.29024, 1.54520, 1.42635]),
        (10, [1.30133, 1.62430, 1.53192]),
    ];
    for (n, [end, centre, mean]) in table {
        let (e, c, m) = chain_enhancement(n, &mat);
        assert!((e - end).abs() < 1e-5, "n={n} end {e} vs {end}");
        assert!((c - centre).abs() < 1e-5, "n={n} centre {c} vs {centre}");
        assert!((m - mean).abs() < 1e-5, "n={n} mean {m} vs {mean}");
    }
}

#[test]
fn finite_touching_chains_match_reference_at_beta_1() {
    // beta = 1 needs chi -> infinity. With chi = 1e9, beta = 1 - 3e-9 (to rounding), and
    // m/m0 moves by d(m/m0)/dbeta * 3e-9 < 1e-7 (the slope is below 30 for these chains),
    // far below the 1e-5 tolerance of the six-digit table. At 1e-6 T the sphere is at
    // M/Ms ~ 2e-6, still linear.
    let chi = 1e9;
    assert!((1.0 - beta_of(chi) - 3e-9).abs() < 1e-15);
    let mat = material(Law::Tanh, chi);
    let table = [
        (3, [1.48148, 1.74074, 1.56790]),
        (5, [1.59021, 2.09917, 1.85574]),
        (10, [1.63658, 2.39087, 2.15188]),
    ];
    for (n, [end, centre, mean]) in table {
        let (e, c, m) = chain_enhancement(n, &mat);
        assert!((e - end).abs() < 1e-5, "n={n} end {e} vs {end}");
        assert!((c - centre).abs() < 1e-5, "n={n} centre {c} vs {centre}");
        assert!((m - mean).abs() < 1e-5, "n={n} mean {m} vs {mean}");
    }
    // The touching pair along the field at beta = 1: 4/3 (docs/reference.md section 2).
    let pos = [DVec3::new(0.0, 0.0, -A), DVec3::new(0.0, 0.0, A)];
    let m = enhancement(&pos, &mat, DVec3::new(0.0, 0.0, B_LINEAR));
    assert!((m[0] - 4.0 / 3.0).abs() < 1e-7, "{}", m[0]);
}

/// The centre moment m/m0 of an odd touching chain of `n`, field along (`along`) or
/// across the chain.
fn chain_centre(n: usize, mat: &Material, along: bool) -> f64 {
    let pos = chain(n, 2.0 * A, DVec3::Z);
    let b = if along {
        DVec3::new(0.0, 0.0, B_LINEAR)
    } else {
        DVec3::new(B_LINEAR, 0.0, 0.0)
    };
    enhancement(&pos, mat, b)[n / 2]
}

/// Extrapolation of the centre moment of chains of `ns` particles to n -> infinity by an
/// exact fit of m(n) = m_inf + c / n^2 + d / n^3 through the three points. The leading
/// error is c / n^2 because the missing neighbours beyond n/2 contribute
/// sum_{k > n/2} k^-3 ~ 2 / n^2; the 1/n^3 term absorbs the next order (the raw error
/// times n^2 still drifts by ~10 % between n = 41 and 161).
fn extrapolated_centre(ns: [usize; 3], mat: &Material, along: bool) -> (f64, f64) {
    let m: Vec<f64> = ns.iter().map(|&n| chain_centre(n, mat, along)).collect();
    // Rows [1, n^-2, n^-3]; Cramer's rule for the first unknown.
    let row = |n: usize| {
        let x = 1.0 / n as f64;
        [1.0, x * x, x * x * x]
    };
    let rows: Vec<[f64; 3]> = ns.iter().map(|&n| row(n)).collect();
    let det3 = |c: [[f64; 3]; 3]| {
        c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1])
            - c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0])
            + c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0])
    };
    let full = [rows[0], rows[1], rows[2]];
    let mut first = full;
    for k in 0..3 {
        first[k][0] = m[k];
    }
    (det3(first) / det3(full), m[2])
}

#[test]
fn infinite_chain_limit_by_extrapolation() {
    // Closed forms (docs/reference.md section 2) against the table's six digits.
    let inf_along = |beta: f64| 1.0 / (1.0 - 4.0 * ZETA3 * beta / 8.0);
    let inf_across = |beta: f64| 1.0 / (1.0 + 2.0 * ZETA3 * beta / 8.0);
    let b = beta_of(CHI);
    assert!((inf_along(b) - 1.649559).abs() < 1e-6);
    assert!((inf_across(b) - 0.835500).abs() < 1e-6);
    assert!((inf_along(1.0) - 2.50644).abs() < 1e-5);

    let cases = [
        (CHI, true, inf_along(b)),
        (CHI, false, inf_across(b)),
        (1e9, true, inf_along(beta_of(1e9))),
    ];
    for (chi, along, want) in cases {
        let mat = material(Law::Tanh, chi);
        let (ext, longest) = extrapolated_centre([41, 81, 161], &mat, along);
        // The extrapolation lands within 1e-5 of the closed form (observed: 3e-7, 1.4e-8
        // and 4e-6 for beta = 1, where the chain converges slowest) and at least 10 times
        // closer than the longest chain itself (raw errors 7e-5, 8e-6, 2.5e-4).
        let (e, raw) = ((ext - want).abs(), (longest - want).abs());
        assert!(
            e < 1e-5,
            "chi={chi} along={along}: extrapolated {ext} vs {want}"
        );
        assert!(e < 0.1 * raw, "chi={chi} along={along}: {e} vs raw {raw}");
    }
}

#[test]
fn nonlinear_touching_pair_matches_reference_for_all_laws() {
    // docs/reference.md section 2, five significant digits: tolerance 1e-5 absolute on M/Ms.
    let table = [
        (Law::Tanh, [0.19156, 0.54954, 0.99699]),
        (Law::Langevin, [0.19077, 0.52780, 0.90152]),
        (Law::FrohlichKennelly, [0.17688, 0.43741, 0.78056]),
    ];
    let pos = [DVec3::new(0.0, 0.0, -A), DVec3::new(0.0, 0.0, A)];
    for (law, row) in table {
        let mat = material(law, CHI);
        for (b, want) in [0.14, 0.42, 1.4].into_iter().zip(row) {
            let m = solve(&pos, &mat, DVec3::new(0.0, 0.0, b));
            for mi in &m {
                let got = mi.z / volume(A) / MS;
                assert!((got - want).abs() < 1e-5, "{law:?} {b} T: {got} vs {want}");
            }
            // Independent check of self-consistency: each moment is the isolated response
            // to its own local field B_applied + B_dip (Eqs. 7, 8, 10), to 1e-12.
            let bloc = b / MU0 + m[1].z / (2.0 * std::f64::consts::PI * (2.0 * A).powi(3));
            let iso = mat.magnetization(bloc) * volume(A);
            assert!(rel(m[0].z, iso) < 1e-12, "{} vs {iso}", m[0].z);
        }
    }
}
