//! The linear limit of the self-consistent problem against a dense direct solve.
//!
//! At a tiny applied field every law is linear, M = chi_part H_loc (Eqs. 15-17), so the
//! moments solve the 3N x 3N linear system
//!
//!   m_i - c_i sum_{j != i} T_ij m_j = c_i H0,   c_i = chi_part,i V_i,
//!   T_ij m = (3 r (r . m) / r^5 - m / r^3) / (4 pi),  r = r_i - r_j   (Eq. 8 divided by mu0),
//!
//! which the test assembles and solves by Gaussian elimination with partial pivoting,
//! written here independently of the crate's solvers.

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::{Anderson, Material, Picard, SelfConsistentSolver, System, MU0};

/// mu0 H0 = 1e-6 T: M/Ms ~ 2e-6, so the laws' cubic terms are ~1e-12 relative.
const B0: f64 = 1e-6;

/// Dense LU with partial pivoting on a row-major n x n matrix; solves in place.
fn gauss_solve(mut a: Vec<f64>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for k in 0..n {
        let p = (k..n)
            .max_by(|&x, &y| a[x * n + k].abs().total_cmp(&a[y * n + k].abs()))
            .unwrap();
        assert!(a[p * n + k].abs() > 0.0, "singular test matrix");
        if p != k {
            for c in 0..n {
                a.swap(k * n + c, p * n + c);
            }
            b.swap(k, p);
        }
        let pivot = a[k * n + k];
        let (top, rest) = a.split_at_mut((k + 1) * n);
        let row_k = &top[k * n..];
        for r in 0..(n - k - 1) {
            let row = &mut rest[r * n..(r + 1) * n];
            let f = row[k] / pivot;
            if f != 0.0 {
                for c in k..n {
                    row[c] -= f * row_k[c];
                }
                b[k + 1 + r] -= f * b[k];
            }
        }
    }
    for k in (0..n).rev() {
        let s: f64 = ((k + 1)..n).map(|c| a[k * n + c] * b[c]).sum();
        b[k] = (b[k] - s) / a[k * n + k];
    }
    b
}

/// Linear moments [A m^2] of particles at `pos` with `c_i = chi_part V_i` [m^3] in the
/// applied field `h0` [A/m], by the dense solve.
fn dense_moments(pos: &[DVec3], c: &[f64], h0: DVec3) -> Vec<DVec3> {
    let n = pos.len();
    let dim = 3 * n;
    let mut a = vec![0.0; dim * dim];
    let mut rhs = vec![0.0; dim];
    let inv4pi = 1.0 / (4.0 * std::f64::consts::PI);
    for i in 0..n {
        for p in 0..3 {
            a[(3 * i + p) * dim + 3 * i + p] = 1.0;
            rhs[3 * i + p] = c[i] * h0[p];
        }
        for j in 0..n {
            if i == j {
                continue;
            }
            let r = pos[i] - pos[j];
            let r2 = r.length_squared();
            let r5 = r2 * r2 * r2.sqrt();
            for p in 0..3 {
                for q in 0..3 {
                    let delta = if p == q { 1.0 } else { 0.0 };
                    let t = inv4pi * (3.0 * r[p] * r[q] - delta * r2) / r5;
                    a[(3 * i + p) * dim + 3 * j + q] = -c[i] * t;
                }
            }
        }
    }
    let x = gauss_solve(a, rhs);
    (0..n)
        .map(|i| DVec3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]))
        .collect()
}

/// A two-species random suspension: `n` centres placed as spheres of the large radius, the
/// last third given the smaller radius (so no pair overlaps).
struct Scene {
    pos: Vec<DVec3>,
    n_large: usize,
    a_large: f64,
    a_small: f64,
    large: Material,
    small: Material,
}

impl Scene {
    fn random(n: usize, phi: f64, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let a_large = A;
        let pos = random_spheres(n, a_large, cube_side(n, a_large, phi), &mut rng);
        Self {
            pos,
            n_large: n - n / 3,
            a_large,
            a_small: 0.35e-6,
            large: iron(),
            small: material(Law::Langevin, 20.0),
        }
    }

    fn system(&self, b: DVec3, solver: impl Into<SelfConsistentSolver>) -> System {
        let (big, small) = self.pos.split_at(self.n_large);
        System::builder()
            .magnetic_particles(big, self.a_large, self.large.clone())
            .magnetic_particles(small, self.a_small, self.small.clone())
            .applied_field(b)
            .fluid_volume(1e-15)
            .solver(solver)
            .build()
            .unwrap()
    }

    fn c(&self) -> Vec<f64> {
        (0..self.pos.len())
            .map(|i| {
                if i < self.n_large {
                    self.large.chi_part() * volume(self.a_large)
                } else {
                    self.small.chi_part() * volume(self.a_small)
                }
            })
            .collect()
    }
}

#[test]
fn anderson_matches_dense_linear_solve_for_random_suspensions() {
    for (n, phi, seed) in [(60, 0.3, 1), (250, 0.2, 2)] {
        let scene = Scene::random(n, phi, seed);
        let dir = Rng::new(seed + 100).unit_vector();
        let b = B0 * dir;
        let want = dense_moments(&scene.pos, &scene.c(), b / MU0);
        // Default settings (relative residual 1e-8): the moment error is about the
        // residual times 1 / (1 - rho(beta K)) ~ 2, so 1e-7 relative.
        let mut sys = scene.system(b, Anderson::default());
        let report = sys.solve_moments().unwrap();
        let dev = max_rel_dev(sys.moments(), &want);
        assert!(
            dev < 1e-7,
            "N={n}: default Anderson deviates by {dev} ({report:?})"
        );
        // A tight tolerance (1e-13) converges onto the dense solution to 1e-10; the
        // remaining gap is rounding and the laws' 1e-12 nonlinearity.
        let mut sys = scene.system(b, Anderson::new(1e-13, 20, 200).unwrap());
        sys.solve_moments().unwrap();
        let dev = max_rel_dev(sys.moments(), &want);
        assert!(dev < 1e-10, "N={n}: tight Anderson deviates by {dev}");
        // The moments are not trivially the isolated responses (mutual induction matters
        // at this density): at least a 5 % spread against c_i H0.
        let iso_dev = max_rel_dev(
            &scene.c().iter().map(|c| *c * b / MU0).collect::<Vec<_>>(),
            &want,
        );
        assert!(iso_dev > 0.05, "{iso_dev}");
    }
}

#[test]
fn picard_matches_dense_linear_solve_for_a_dilute_suspension() {
    let scene = Scene::random(100, 0.1, 3);
    let b = DVec3::new(0.0, 0.0, B0);
    let want = dense_moments(&scene.pos, &scene.c(), b / MU0);
    // Eq. 11 bounds the step by epsilon; the error is about step / (1 - rho) with
    // rho ~ 0.5 here. M ~ 2 A/m, so epsilon = 1e-10 A/m gives ~1e-10 relative: 1e-8 asserted.
    let mut sys = scene.system(b, Picard::new(1e-10, 500).unwrap());
    let report = sys.solve_moments().unwrap();
    let dev = max_rel_dev(sys.moments(), &want);
    assert!(dev < 1e-8, "Picard deviates by {dev} ({report:?})");
}

#[test]
fn low_field_susceptibility_matches_dense_solve() {
    // chi_MRF = mu0 dM/dB at zero field = e . sum_i m_i(H0 = e [A/m]) / V_MRF: one dense
    // solve with a unit field. The crate solves the zero-field tangent problem by GMRES to
    // a relative residual 1e-11: agreement to 1e-9.
    let scene = Scene::random(150, 0.25, 4);
    for e in [DVec3::Z, DVec3::new(1.0, -1.0, 0.5).normalize()] {
        let unit = dense_moments(&scene.pos, &scene.c(), e);
        let want = e.dot(unit.iter().copied().sum::<DVec3>()) / 1e-15;
        // The system's field only picks the direction; its magnitude does not matter.
        let sys = scene.system(0.3 * e, Anderson::default());
        let got = sys.low_field_susceptibility().unwrap();
        assert!(rel(got, want) < 1e-9, "{got} vs {want}");
        // ... and so does mu_r,dif - 1 at a linear-regime field (Eq. 29).
        let mut sys = scene.system(B0 * e, Anderson::new(1e-12, 20, 200).unwrap());
        let mu = sys.differential_permeability().unwrap();
        assert!(rel(mu - 1.0, want) < 1e-8, "{} vs {want}", mu - 1.0);
    }
}
