//! docs/reference.md section 3: point dipoles on a simple cubic lattice cut to a sphere.
//!
//! The dipole sum over a cubic-symmetric set of uniform moments vanishes (Lorentz), so in a
//! spherical sample the local field (Eq. 7) at an interior site equals the applied field:
//! the interior moments are the isolated linear response m = 3 beta V H0, and the sample's
//! susceptibility against the macroscopic field H = H0 - M/3 (sphere demagnetization
//! factor 1/3) is Clausius-Mossotti, chi_eff = 3 phi beta / (1 - phi beta). A finite
//! lattice deviates through its stepped surface: the deviation at the centre decays about
//! as 1/R (a surface layer of area R^2 at distance R), which the tests check.

mod common;

use common::*;
use mrfluid::dipole::dipole_field;
use mrfluid::glam::DVec3;
use mrfluid::{Anderson, System, MU0};

/// Linear regime (M/Ms ~ 1e-6, nonlinearity ~1e-12 relative).
const B0: f64 = 1e-6;

/// Lattice constant for phi = 0.2 (one sphere per cell d^3): d = (V / 0.2)^(1/3) = 2.76 a.
fn spacing() -> f64 {
    (volume(A) / 0.2).cbrt()
}

struct LatticeResult {
    n: usize,
    /// |B_loc(centre) - B0| / |B0|.
    centre_field_dev: f64,
    /// Centre moment over the isolated-sphere moment.
    centre_moment_ratio: f64,
    /// Mean moment of the sites within R/2, over the isolated moment.
    interior_moment_ratio: f64,
    /// M / (H0 - M/3) with M = sum m / (N d^3).
    chi_eff: f64,
    magnetization: DVec3,
}

fn solve_lattice(r_over_d: f64, b: DVec3) -> LatticeResult {
    let d = spacing();
    let pos = cubic_sphere(d, r_over_d * d);
    let n = pos.len();
    let mat = iron();
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, mat.clone())
        .applied_field(b)
        .fluid_volume(n as f64 * d * d * d)
        .solver(Anderson::new(1e-13, 20, 200).unwrap())
        .build()
        .unwrap();
    let report = sys.solve_moments().unwrap();
    assert!(report.residual <= 1e-13);
    let e = b.normalize();
    let m_iso = volume(A) * mat.magnetization(b.length() / MU0);
    let interior: Vec<f64> = pos
        .iter()
        .zip(sys.moments())
        .filter(|(p, _)| p.length() <= 0.5 * r_over_d * d)
        .map(|(_, m)| m.dot(e) / m_iso)
        .collect();
    let mag = sys.magnetization();
    let m_par = mag.dot(e);
    let h0 = b.length() / MU0;
    LatticeResult {
        n,
        centre_field_dev: (sys.local_field(0) - b).length() / b.length(),
        centre_moment_ratio: sys.moments()[0].dot(e) / m_iso,
        interior_moment_ratio: interior.iter().sum::<f64>() / interior.len() as f64,
        chi_eff: m_par / (h0 - m_par / 3.0),
        magnetization: mag,
    }
}

#[test]
fn uniform_moments_give_zero_dipolar_field_at_the_centre() {
    // The premise (Lorentz): for the cubic-symmetric cut, sum_j B_0j of equal moments is
    // zero. Rounding only: 1e-12 of one nearest-neighbour field mu0 m / (2 pi d^3).
    let d = spacing();
    let pos = cubic_sphere(d, 5.0 * d);
    let m = DVec3::new(0.3, -0.5, 0.8);
    let b: DVec3 = pos[1..].iter().map(|r| dipole_field(-*r, m)).sum();
    let scale = MU0 * m.length() / (2.0 * std::f64::consts::PI * d.powi(3));
    assert!(b.length() < 1e-12 * scale, "{b} vs {scale}");
}

#[test]
fn local_field_converges_to_the_applied_field_with_sample_size() {
    let beta = beta_of(CHI);
    let phi = 0.2;
    let cm = 3.0 * phi * beta / (1.0 - phi * beta);
    // Clausius-Mossotti at phi = 0.2 is the table's Maxwell-Garnett 0.4524 (4 digits).
    assert!((cm - 0.4524).abs() < 5e-5, "{cm}");
    let sizes = [2.0, 3.0, 4.0, 5.0, 6.0]; // R/d: N = 33, 123, 257, 515, 925
    let results: Vec<LatticeResult> = sizes
        .iter()
        .map(|&k| solve_lattice(k, DVec3::new(0.0, 0.0, B0)))
        .collect();
    for (k, r) in sizes.iter().zip(&results) {
        // Observed k * deviation = 0.018, 0.0096, 0.012, 0.013, 0.011: a 1/R decay; the
        // bound 0.025 / k leaves 35 % margin at the smallest sample.
        assert!(
            r.centre_field_dev < 0.025 / k,
            "R = {k} d (N = {}): deviation {}",
            r.n,
            r.centre_field_dev
        );
        // Linear response: the centre moment is chi_part V |B_loc| / mu0, so its ratio to
        // the isolated moment is 1 + the local-field deviation (which is along z at the
        // cubic-symmetric centre); equal to 1e-9 (solve residual 1e-13, law linear to 1e-12).
        let m_dev = (r.centre_moment_ratio - 1.0).abs();
        assert!(
            (m_dev - r.centre_field_dev).abs() < 1e-9,
            "{m_dev} vs {}",
            r.centre_field_dev
        );
    }
    // The deviation decreases monotonically with the sample size.
    for w in results.windows(2) {
        assert!(
            w[1].centre_field_dev < w[0].centre_field_dev,
            "N = {} -> {}: {} -> {}",
            w[0].n,
            w[1].n,
            w[0].centre_field_dev,
            w[1].centre_field_dev
        );
    }
    let big = results.last().unwrap();
    // N = 925: the local field is the applied field to 0.25 % (observed 0.19 %)...
    assert!(big.centre_field_dev < 2.5e-3);
    // ...and so is the mean moment of the interior (r < R/2), against the isolated sphere.
    assert!((big.interior_moment_ratio - 1.0).abs() < 2.5e-3);
    // Clausius-Mossotti against the macroscopic H: 0.12 % at N = 925 (observed), and the
    // error shrinks from the N = 123 sample (0.28 %).
    let err = |r: &LatticeResult| rel(r.chi_eff, cm);
    assert!(err(big) < 2e-3, "chi_eff {} vs {cm}", big.chi_eff);
    assert!(err(big) < 0.6 * err(&results[1]));
    // Not the dilute limit: the mutual induction raises chi_eff 15 % above 3 beta phi.
    assert!(big.chi_eff > 1.1 * 3.0 * beta * phi);
}

#[test]
fn cubic_sample_response_is_isotropic() {
    // The sample is invariant under the cubic group, so its (linear) susceptibility tensor
    // is isotropic: an oblique field gives M parallel to B with the same magnitude as a field
    // along z. Rounding only: 1e-10.
    let along_z = solve_lattice(4.0, DVec3::new(0.0, 0.0, B0));
    let dir = DVec3::new(1.0, 2.0, -0.5).normalize();
    let oblique = solve_lattice(4.0, B0 * dir);
    let m = oblique.magnetization;
    assert!(m.cross(dir).length() < 1e-10 * m.length(), "{m} vs {dir}");
    assert!(rel(m.length(), along_z.magnetization.length()) < 1e-10);
}
