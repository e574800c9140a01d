//! docs/reference.md section 5: hard cases for the self-consistent solver at chi_mat = 100
//! (beta = 100/103 = 0.971), each from a cold start.
//!
//! In the linear regime the Picard map has the Jacobian beta K (K the dipole coupling in
//! units of a^3, symmetric for equal spheres), so Picard converges only if
//! rho(beta K) < 1. The tests bound rho(K) from below by a Rayleigh quotient
//! |x^T K x| / |x|^2 <= rho(K) after a few power iterations, which proves the divergence
//! of Picard where they assert it. Anderson mixing (the default) must converge anyway, to a
//! relative residual <= 1e-8 in at most 25 field evaluations. Observed (both fields):
//! BCT bundle 19, hexagonal monolayer 11, dense clusters 19-20, 60-sphere chains 14 (along)
//! and 9 (across).

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::solver::Iterate;
use mrfluid::{Anderson, DirectSum, FieldOperator, Picard, SolveError, StopReason, System};

const CHI_HARD: f64 = 100.0;
/// Low field (linear, the hardest) and the paper's lowest field.
const FIELDS: [f64; 2] = [1e-4, 0.14];
const MAX_EVALS: usize = 25;

/// A lower bound of the spectral radius of K (units a^3) for spheres of radius `A`: the
/// Rayleigh quotient of the 60th power iterate of a fixed start vector.
fn rho_k_lower_bound(pos: &[DVec3]) -> f64 {
    let n = pos.len();
    let mut op = DirectSum::new();
    let mut rng = Rng::new(77);
    let mut x: Vec<DVec3> = (0..n).map(|_| rng.in_cube(1.0)).collect();
    let mut y = vec![DVec3::ZERO; n];
    let mut q = 0.0;
    for _ in 0..60 {
        let nx = x.iter().map(|v| v.length_squared()).sum::<f64>().sqrt();
        x.iter_mut().for_each(|v| *v /= nx);
        op.fields(pos, &x, &mut y);
        // K x = a^3 (3 r (r . x) / r^5 - x / r^3) = a^3 B(x) / (mu0 / 4 pi).
        y.iter_mut().for_each(|v| *v *= A * A * A / 1e-7);
        q = x.iter().zip(&y).map(|(a, b)| a.dot(*b)).sum::<f64>();
        std::mem::swap(&mut x, &mut y);
    }
    q.abs()
}

fn hard_system(pos: &[DVec3], b: DVec3) -> System {
    System::builder()
        .magnetic_particles(pos, A, material(Law::Tanh, CHI_HARD))
        .fluid_volume(1e-15)
        .applied_field(b)
        .build()
        .unwrap()
}

/// Cold solve with the default solver (Anderson), asserting the budget and finiteness.
fn assert_default_converges(name: &str, pos: &[DVec3]) {
    for b in FIELDS {
        let mut sys = hard_system(pos, DVec3::new(0.0, 0.0, b));
        assert_eq!(sys.solver().name(), "anderson");
        let report = sys
            .solve_moments()
            .unwrap_or_else(|e| panic!("{name} at {b} T: {e}"));
        assert_eq!(report.stop, StopReason::Converged, "{name}: {report:?}");
        assert!(report.residual <= 1e-8, "{name} at {b} T: {report:?}");
        assert!(
            report.field_evaluations <= MAX_EVALS,
            "{name} at {b} T: {} field evaluations",
            report.field_evaluations
        );
        assert!(sys.moments().iter().all(|m| m.is_finite()));
        // Independent check of the claimed residual: the moments satisfy Eq. 10 in their
        // own local fields to ~1e-8 (relative to the largest moment: 1e-7 asserted).
        let mat = material(Law::Tanh, CHI_HARD);
        let scale = sys.moments().iter().map(|m| m.length()).fold(0.0, f64::max);
        for i in 0..pos.len() {
            let bl = sys.local_field(i);
            let want = bl.normalize() * volume(A) * mat.magnetization(bl.length() / mrfluid::MU0);
            assert!(
                (sys.moments()[i] - want).length() < 1e-7 * scale,
                "{name} {i}"
            );
        }
    }
}

/// Picard from a cold start must fail within its cap, and leave the moments (zero) alone.
fn assert_picard_fails(name: &str, pos: &[DVec3], b: f64, cap: usize) {
    let mut sys = hard_system(pos, DVec3::new(0.0, 0.0, b));
    sys.set_solver(Picard::new(1e-2, cap).unwrap());
    match sys.solve_moments() {
        Err(SolveError::NotConverged { report }) => {
            assert!(report.iterations <= cap, "{name}: {report:?}");
            assert!(
                matches!(
                    report.stop,
                    StopReason::Diverged
                        | StopReason::Stagnated
                        | StopReason::MaxIterations
                        | StopReason::NonFinite
                ),
                "{name}: {report:?}"
            );
        }
        other => panic!("{name} at {b} T: Picard should fail, got {other:?}"),
    }
    assert!(sys.moments().iter().all(|m| *m == DVec3::ZERO), "{name}");
    assert!(!sys.is_solved());
}

#[test]
fn bct_bundle_of_touching_chains() {
    let pos = bct_bundle(4, 4, 8, A); // 128 spheres
    assert!(min_gap_ratio(&pos, A) >= 1.0 - 1e-12);
    // Nearest chains touch: every sphere has touching neighbours in other chains.
    assert!(((pos[0] - pos[8]).length() - 2.0 * A).abs() < 1e-12 * A);
    // rho(beta K) > 1 (observed K in [-1.27, 0.68]; docs/reference.md section 5, infinite:
    // [-1.36, 0.73]).
    let rho = rho_k_lower_bound(&pos);
    assert!(beta_of(CHI_HARD) * rho > 1.1, "rho(K) >= {rho}");
    // Observed: 19 evaluations at both fields.
    assert_default_converges("bct", &pos);
    for b in FIELDS {
        assert_picard_fails("bct", &pos, b, 100);
    }
}

#[test]
fn hexagonal_monolayer_normal_to_the_field() {
    let pos = hex_monolayer(8, A); // 217 spheres in z = 0, field along z
    assert!(min_gap_ratio(&pos, A) >= 1.0 - 1e-12);
    // Observed K in [-1.16, 0.68]: beta rho(K) = 1.13.
    let rho = rho_k_lower_bound(&pos);
    assert!(beta_of(CHI_HARD) * rho > 1.05, "rho(K) >= {rho}");
    assert_default_converges("hex", &pos);
    // Linear regime: the alternating mode grows until Picard flags divergence. At 0.14 T
    // saturation bounds it into an oscillation, which runs into the cap.
    for b in FIELDS {
        assert_picard_fails("hex", &pos, b, 100);
    }
}

#[test]
fn dense_random_clusters() {
    let mut rng = Rng::new(21);
    for phi in [0.4, 0.5] {
        let pos = dense_cluster(150, A, phi, &mut rng);
        assert!(min_gap_ratio(&pos, A) >= 1.0);
        assert_default_converges(&format!("dense phi={phi}"), &pos);
    }
    // At phi = 0.5 the coupling is strong enough for Picard to diverge as well (observed
    // beta rho(K) >= 1.096 for this cluster).
    let pos = dense_cluster(150, A, 0.5, &mut rng);
    let rho = rho_k_lower_bound(&pos);
    assert!(beta_of(CHI_HARD) * rho > 1.05, "rho(K) >= {rho}");
    assert_picard_fails("dense", &pos, 1e-4, 100);
}

#[test]
fn long_touching_chains() {
    // Along the field and across it; Picard converges here (rho(beta K) ~ 0.58), Anderson
    // must not be slower than the budget.
    let along = chain(60, 2.0 * A, DVec3::Z);
    assert_default_converges("chain along", &along);
    let across = chain(60, 2.0 * A, DVec3::X);
    assert_default_converges("chain across", &across);
}

#[test]
fn failed_picard_leaves_a_warm_state_untouched() {
    let pos = bct_bundle(4, 4, 8, A);
    let mut sys = hard_system(&pos, DVec3::new(0.0, 0.0, 0.14));
    let good = sys.solve_moments().unwrap();
    let moments = sys.moments().to_vec();
    let fields: Vec<DVec3> = (0..pos.len()).map(|i| sys.local_field(i)).collect();
    sys.set_applied_field(DVec3::new(0.0, 0.0, 1e-4)).unwrap();
    sys.set_solver(Picard::new(1e-2, 100).unwrap());
    let err = sys.solve_moments().unwrap_err();
    let SolveError::NotConverged { report } = &err else {
        panic!("{err:?}")
    };
    assert_eq!(report.method, "picard");
    // Bitwise the state before the call (the dipolar fields too).
    assert_eq!(sys.moments(), &moments[..]);
    for i in 0..pos.len() {
        let dip_before = fields[i] - DVec3::new(0.0, 0.0, 0.14);
        let dip_after = sys.local_field(i) - DVec3::new(0.0, 0.0, 1e-4);
        assert!((dip_before - dip_after).length() <= 1e-15 * dip_before.length() + 1e-16);
    }
    assert!(!sys.is_solved());
    assert_eq!(sys.last_report(), Some(&good));
    // The error message names the method and what happened.
    let msg = err.to_string();
    assert!(msg.contains("picard") && msg.contains("unchanged"), "{msg}");
    // Anderson picks up from that state and converges.
    sys.set_solver(Anderson::default());
    assert!(sys.solve_moments().is_ok());
}

#[test]
fn warm_start_needs_fewer_evaluations_after_a_small_field_change() {
    for pos in [bct_bundle(4, 4, 8, A), hex_monolayer(6, A)] {
        let mut sys = hard_system(&pos, DVec3::new(0.0, 0.0, 0.14));
        sys.solve_moments().unwrap();
        sys.set_applied_field(DVec3::new(0.0, 0.0, 0.141)).unwrap();
        let warm = sys.solve_moments().unwrap();
        let warm_moments = sys.moments().to_vec();
        sys.reset_moments();
        assert!(sys.moments().iter().all(|m| *m == DVec3::ZERO));
        let cold = sys.solve_moments().unwrap();
        assert!(
            warm.field_evaluations < cold.field_evaluations,
            "warm {} vs cold {}",
            warm.field_evaluations,
            cold.field_evaluations
        );
        // Both reach the same solution (each within its 1e-8 residual: 1e-7 relative).
        assert!(max_rel_dev(&warm_moments, sys.moments()) < 1e-7);
    }
}

#[test]
fn observer_is_called_once_per_iteration() {
    let pos = bct_bundle(3, 3, 6, A);
    for picard in [false, true] {
        let mut sys = hard_system(&pos, DVec3::new(0.0, 0.0, 0.14));
        if picard {
            // chi = 100 on this small bundle diverges under Picard; use the paper's iron.
            sys = System::builder()
                .magnetic_particles(&pos, A, iron())
                .fluid_volume(1e-15)
                .applied_field(DVec3::new(0.0, 0.0, 0.14))
                .solver(Picard::default())
                .build()
                .unwrap();
        }
        let mut seen: Vec<Iterate> = Vec::new();
        let report = sys.solve_moments_with(|it| seen.push(*it)).unwrap();
        assert_eq!(seen.len(), report.iterations, "{report:?}");
        for (k, it) in seen.iter().enumerate() {
            assert_eq!(it.iteration, k + 1);
            assert!(it.max_step.is_finite());
            if !picard {
                assert!(it.residual.is_finite());
            }
        }
        assert!(seen
            .windows(2)
            .all(|w| w[1].field_evaluations >= w[0].field_evaluations));
        let last = seen.last().unwrap();
        assert_eq!(last.field_evaluations, report.field_evaluations);
        if !picard {
            assert_eq!(last.residual, report.residual);
        } else {
            // Picard stops on Eq. 11: the last step is below epsilon.
            assert!(last.max_step < Picard::default().epsilon());
        }
        assert!(sys.moments().iter().all(|m| m.is_finite()));
    }
    // On failure the observer still saw every iteration.
    let pos = hex_monolayer(8, A);
    let mut sys = hard_system(&pos, DVec3::new(0.0, 0.0, 1e-4));
    sys.set_solver(Picard::new(1e-2, 100).unwrap());
    let mut calls = 0;
    let err = sys.solve_moments_with(|_| calls += 1).unwrap_err();
    let SolveError::NotConverged { report } = err else {
        unreachable!()
    };
    assert_eq!(calls, report.iterations);
}
