//! Observables of the solved system: mu_r,dif (Eq. 28) against finite differences of
//! M_MRF (Eq. 25), chi_MRF (Eq. 29), the magnetization curve, Eqs. 24-27, and the
//! far-field fit of Eqs. 19-21 against |sum m_i| (the paper's Table 1 claim).

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::{Anderson, Material, System};

/// A random suspension of `n` spheres at volume fraction `phi`; V_MRF is the cube.
fn suspension(n: usize, phi: f64, mat: Material, b: DVec3, seed: u64) -> System {
    let mut rng = Rng::new(seed);
    let side = cube_side(n, A, phi);
    let pos = random_spheres(n, A, side, &mut rng);
    System::builder()
        .magnetic_particles(&pos, A, mat)
        .applied_field(b)
        .fluid_volume(side * side * side)
        .solver(Anderson::new(1e-13, 20, 300).unwrap())
        .build()
        .unwrap()
}

/// M_MRF along the unit `e` [A/m] at the applied field `b e` \[T\] (warm started).
fn m_along(sys: &mut System, e: DVec3, b: f64) -> f64 {
    sys.set_applied_field(b * e).unwrap();
    let report = sys.solve_moments().unwrap();
    assert!(report.residual <= 1e-13);
    sys.magnetization().dot(e)
}

#[test]
fn differential_permeability_matches_central_differences() {
    // Fields from the linear regime through the knee to near saturation.
    let fields = [0.01, 0.14, 0.42, 1.4];
    let e = DVec3::new(0.3, 0.0, 1.0).normalize();
    for law in [Law::Tanh, Law::Langevin] {
        let mut sys = suspension(60, 0.3, material(law, CHI), 0.01 * e, 5);
        for b in fields {
            sys.set_applied_field(b * e).unwrap();
            let mu = sys.differential_permeability().unwrap();
            // Central difference with step h = 1e-5 b: truncation (h / 0.1 T)^2 < 2e-8;
            // solve noise 1e-13 M / (h dM/dB) < 1e-7 even at 1.4 T, where the tanh
            // response is flattest (dM/dB ~ 0.07 M/B). Tolerance 1e-6 relative on
            // mu_r,dif - 1 (stricter than on mu_r,dif itself).
            let h = 1e-5 * b;
            let mp = m_along(&mut sys, e, b + h);
            let mm = m_along(&mut sys, e, b - h);
            let fd = mrfluid::MU0 * (mp - mm) / (2.0 * h);
            assert!(
                rel(mu - 1.0, fd) < 1e-6,
                "{law:?} at {b} T: mu_r,dif - 1 = {} vs central difference {fd}",
                mu - 1.0
            );
        }
    }
}

#[test]
fn low_field_susceptibility_is_mu_r_dif_at_zero_field() {
    for law in Law::ALL {
        let mut sys = suspension(50, 0.25, material(law, CHI), DVec3::new(0.0, 0.0, 1e-10), 6);
        let chi = sys.low_field_susceptibility().unwrap();
        let mu = sys.differential_permeability().unwrap();
        // At 1e-10 T, M/Ms ~ x ~ 1e-10: Frohlich-Kennelly's slope chi (1 - 2|x|) is linear
        // only to O(x) (tanh and Langevin to O(x^2)); both tangent solves stop at a
        // relative residual of 1e-11: agreement to 1e-9 (Eq. 29).
        assert!(rel(mu - 1.0, chi) < 1e-9, "{law:?}: {} vs {chi}", mu - 1.0);
        // chi_MRF does not depend on the current state: the same after solving at 1 T.
        sys.set_applied_field(DVec3::new(0.0, 0.0, 1.0)).unwrap();
        sys.solve_moments().unwrap();
        let chi_again = sys.low_field_susceptibility().unwrap();
        assert!(rel(chi_again, chi) < 1e-9);
        // Mutual induction raises chi_MRF above the dilute value 3 beta phi (docs/reference.md
        // section 3, "linear 3 beta phi" column) at phi = 0.25.
        assert!(chi > 3.0 * beta_of(CHI) * 0.25, "{chi}");
    }
}

#[test]
fn mu_r_dif_is_at_least_one_and_decreases_to_one_at_saturation() {
    let mags = [0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.4, 2.5, 5.0, 10.0];
    for law in Law::ALL {
        let mut sys = suspension(50, 0.3, material(law, CHI), DVec3::ZERO, 7);
        let rows = sys.magnetization_curve(DVec3::Z, &mags).unwrap();
        assert_eq!(rows.len(), mags.len());
        for w in rows.windows(2) {
            // The laws are concave, and so is the collective response here: mu_r,dif falls
            // strictly with the field (no tolerance needed: the drops are > 1e-4).
            assert!(
                w[1].mu_r_dif < w[0].mu_r_dif,
                "{law:?}: mu_r,dif rises from {} T to {} T",
                w[0].b_applied,
                w[1].b_applied
            );
            // M_MRF grows with the field.
            assert!(w[1].magnetization > w[0].magnetization);
        }
        for r in &rows {
            assert!(r.mu_r_dif >= 1.0 && r.mu_r_dif.is_finite(), "{r:?}");
            assert!(r.scaled_magnetization <= 1.0 + 1e-15);
        }
        let last = rows.last().unwrap();
        // At 10 T: tanh is saturated (mu_r,dif - 1 underflows to ~0), Langevin and
        // Frohlich-Kennelly approach as 1/H^2: phi Ms^2 / (3 chi H^2) ~ 2e-3 at most.
        assert!(last.mu_r_dif - 1.0 < 5e-3, "{law:?}: {last:?}");
        // How it approaches 1 between 5 T and 10 T: the Langevin and FK laws as 1/H^2
        // (observed ratios 4.5 and 4.2); tanh's own slope is ~e^-60 there, and what is
        // left is the rotation of the saturated moments by the transverse dipolar fields,
        // ~ (B_dip / B)^2 / B, i.e. 1/B^3 (observed ratio 8, mu_r,dif - 1 = 3.7e-6).
        let ratio = (rows[8].mu_r_dif - 1.0) / (last.mu_r_dif - 1.0);
        if law == Law::Tanh {
            assert!(last.mu_r_dif - 1.0 < 1e-5 && ratio > 6.0, "{ratio}");
        } else {
            assert!(ratio > 3.0 && ratio < 6.0, "{law:?}: {ratio}");
        }
        // The zero-field row is chi_MRF (Eq. 29), and at 0 T nothing is magnetized.
        let chi = sys.low_field_susceptibility().unwrap();
        assert!(rel(rows[0].mu_r_dif - 1.0, chi) < 1e-9);
        assert_eq!(rows[0].magnetization, 0.0);
        // The sweep's rows are those of independent solves (to the solve tolerance).
        let mut fresh = suspension(50, 0.3, material(law, CHI), DVec3::new(0.0, 0.0, 0.4), 7);
        fresh.solve_moments().unwrap();
        let m = fresh.magnetization().z;
        assert!(rel(rows[4].magnetization, m) < 1e-10);
        let mu = fresh.differential_permeability().unwrap();
        assert!(rel(rows[4].mu_r_dif, mu) < 1e-9);
    }
}

#[test]
fn magnetization_definitions_are_consistent() {
    // Eqs. 24, 25, 27 with independent sums; rounding only (1e-13).
    let mut sys = suspension(70, 0.2, iron(), DVec3::new(0.0, 0.1, 0.3), 8);
    sys.solve_moments().unwrap();
    let m = sys.moments().to_vec();
    let total: DVec3 = m.iter().copied().sum();
    assert!((sys.total_moment() - total).length() < 1e-13 * total.length());
    let vf = sys.fluid_volume();
    assert!((sys.magnetization() - total / vf).length() < 1e-13 * total.length() / vf);
    // Eq. 25: M_MRF = phi <M_part>, phi = N V / V_MRF.
    let phi = m.len() as f64 * volume(A) / vf;
    let mean_mpart: DVec3 = (0..m.len())
        .map(|i| sys.particle_magnetization(i))
        .sum::<DVec3>()
        / m.len() as f64;
    assert!((sys.magnetization() - phi * mean_mpart).length() < 1e-12 * mean_mpart.length());
    // Eq. 27: |m_MRF| / (N V Ms).
    let scaled = total.length() / (m.len() as f64 * volume(A) * MS);
    assert!(rel(sys.scaled_magnetization(), scaled) < 1e-13);
    // Self-consistency of every particle: m_i = V M(B_loc,i) along B_loc,i (Eq. 10), to
    // the solve tolerance.
    let mat = iron();
    for i in 0..m.len() {
        let b = sys.local_field(i);
        let want = b.normalize() * volume(A) * mat.magnetization(b.length() / mrfluid::MU0);
        assert!(
            (m[i] - want).length() < 1e-11 * want.length(),
            "particle {i}"
        );
    }
    // field_at (Eq. 7 at a point) and the batched fields_at agree to rounding.
    let pts = [DVec3::new(0.0, 0.0, 1e-4), DVec3::new(2e-5, -3e-5, 0.0)];
    let mut out = [DVec3::ZERO; 2];
    sys.fields_at(&pts, &mut out).unwrap();
    for (p, o) in pts.iter().zip(&out) {
        let f = sys.field_at(*p);
        assert!((f - *o).length() < 1e-14 * f.length());
    }
}

/// A slab-like block of `nx` x `ny` x `nz` spheres: a cubic lattice of constant 2.6 a,
/// jittered by up to 0.25 a per site (so no pair overlaps), centred at the origin.
fn slab_block(nx: usize, ny: usize, nz: usize, rng: &mut Rng) -> Vec<DVec3> {
    let d = 2.6 * A;
    let c = |n: usize| 0.5 * (n as f64 - 1.0);
    let mut pos = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let base = d * DVec3::new(i as f64 - c(nx), j as f64 - c(ny), k as f64 - c(nz));
                let jitter = loop {
                    let v = rng.in_cube(1.0);
                    if v.length_squared() <= 1.0 {
                        break 0.25 * A * v;
                    }
                };
                pos.push(base + jitter);
            }
        }
    }
    pos
}

#[test]
fn far_field_fit_reproduces_the_total_moment() {
    let mut rng = Rng::new(9);
    let pos = slab_block(10, 10, 3, &mut rng); // 300 spheres, 26 a x 26 a x 8 a
    let size = 10.0 * 2.6 * A;
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .build()
        .unwrap();
    // Distances 20 to 100 sample sizes along the field, from the block's centre.
    let distances: Vec<f64> = (0..9).map(|k| size * (20.0 + 10.0 * k as f64)).collect();
    for b in [0.14, 0.42, 1.4] {
        sys.set_applied_field(DVec3::new(0.0, 0.0, b)).unwrap();
        sys.solve_moments().unwrap();
        let m = sys.total_moment();
        let fit = sys
            .far_field_fit(DVec3::ZERO, DVec3::Z, &distances)
            .unwrap();
        // Table 1: the two definitions agree within 1 %. At >= 20 sample sizes the
        // multipole corrections are small (observed 1.2e-3 at all three fields).
        assert!(
            rel(fit.moment, m.length()) < 0.01,
            "{b} T: fit {} vs |sum m| {}",
            fit.moment,
            m.length()
        );
        // The samples follow c / z^3 closely (Eq. 19).
        assert!(fit.rms_relative_deviation < 5e-3, "{fit:?}"); // observed 9e-4
                                                               // Across the field (along x) the dipole's field is half as strong, so Eq. 21
                                                               // applied there returns |m| / 2: the fit is only meaningful along the field axis.
        let side = sys
            .far_field_fit(DVec3::ZERO, DVec3::X, &distances)
            .unwrap();
        assert!(rel(side.moment, 0.5 * m.length()) < 0.01, "{side:?}");
    }
}

#[test]
fn magnetization_sweep_is_the_curve_without_mu_r_dif_and_signs_agree() {
    // Symmetric field values: the laws are odd, so M(-B) = -M(B); both M and the scaled
    // magnetization change sign with the field (CurveRow signs). The M-only sweep repeats
    // the curve's moment solves exactly: the same values bit for bit, fewer evaluations.
    let mags = [0.3, 0.1, -0.1, -0.3];
    let mut a = suspension(40, 0.25, iron(), DVec3::ZERO, 9);
    let mut b = suspension(40, 0.25, iron(), DVec3::ZERO, 9);
    let curve = a.magnetization_curve(DVec3::Z, &mags).unwrap();
    let sweep = b.magnetization_sweep(DVec3::Z, &mags).unwrap();
    for (c, s) in curve.iter().zip(&sweep) {
        assert_eq!(c.b_applied, s.b_applied);
        assert_eq!(c.magnetization, s.magnetization);
        assert_eq!(c.scaled_magnetization, s.scaled_magnetization);
        assert_eq!(c.residual, s.residual);
        assert!(s.field_evaluations < c.field_evaluations, "{s:?} vs {c:?}");
        assert_eq!(
            c.magnetization.signum(),
            c.scaled_magnetization.signum(),
            "{c:?}"
        );
        assert_eq!(c.magnetization.signum(), c.b_applied.signum());
    }
    // odd symmetry to the solver tolerance (1e-8 relative residual; 1e-7 with margin)
    for k in 0..2 {
        let (p, n) = (&curve[k], &curve[3 - k]);
        assert!(rel(-n.magnetization, p.magnetization) < 1e-7, "{p:?} {n:?}");
        assert!(rel(-n.scaled_magnetization, p.scaled_magnetization) < 1e-7);
        assert!(rel(n.mu_r_dif, p.mu_r_dif) < 1e-6, "{p:?} {n:?}");
    }
    // bad input: a non-finite magnitude anywhere is rejected before any solve
    let before = b.moments().to_vec();
    assert!(b.magnetization_sweep(DVec3::Z, &[0.2, f64::NAN]).is_err());
    assert_eq!(b.moments(), &before[..]);
}
