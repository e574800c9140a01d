//! The near-contact correction (issue 12 item 3, `src/near_contact.rs`): exact for an
//! isolated pair, continuous at the cut-off, much closer than point dipoles to a converged
//! multipole solution of 3- to 5-sphere chains, convergent on the hard cases of
//! docs/reference.md section 5, forces the gradient of the energy at fixed moments.
//!
//! Every scene is in the linear range of iron's law (B = 1e-6 T: H/M_S ~ 6e-7, the tanh law
//! deviates from linear by a relative ~1e-12), so the exact linear solutions apply. The
//! magnetic boundary is open throughout (no images), largest overlap zero except where a
//! test builds an overlapping pair on purpose.

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::near_contact::{NearContact, NearContactError};
use mrfluid::two_sphere::TwoSpheres;
use mrfluid::{
    Anderson, BuildError, DipoleForce, DirectSum, FieldOperator, Material, Picard, SimBox, System,
    Tanh, MU0,
};

/// Linear-range applied field [T].
const B_LIN: f64 = 1e-6;

fn nc() -> NearContact {
    NearContact::new(1.0).unwrap()
}

fn system(pos: &[DVec3], b: DVec3, near: Option<NearContact>, mat: Material) -> System {
    let builder = System::builder()
        .magnetic_particles(pos, A, mat)
        .fluid_volume(1e-15)
        .applied_field(b)
        .dipoles(DipoleForce::new())
        .solver(Anderson::new(1e-12, 20, 200).unwrap());
    match near {
        Some(n) => builder.near_contact(n),
        None => builder,
    }
    .build()
    .unwrap()
}

fn solved(pos: &[DVec3], b: DVec3, near: Option<NearContact>) -> System {
    let mut sys = system(pos, b, near, iron());
    sys.update_forces().unwrap();
    sys
}

/// The two-sphere reference for sphere 2 at `sep` [m] in the field `b` [T].
fn exact_pair(sep: DVec3, b: DVec3) -> mrfluid::two_sphere::TwoSphereSolution {
    let pair = TwoSpheres::new(A, A, CHI, CHI).unwrap();
    if (sep.length() - 2.0 * A).abs() < 1e-12 * A {
        pair.touching(sep, b / MU0, 128).unwrap()
    } else {
        pair.solve_converged(sep, b / MU0, 1e-11).unwrap()
    }
}

#[test]
fn table_interpolation_error_is_small() {
    let table = nc().table(iron().chi_part()).unwrap();
    assert!((table.chi_sphere() - CHI).abs() < 1e-12 * CHI);
    // the two-sphere solutions at the nodes converged to 1e-10 (touching: the extrapolation)
    assert!(table.node_error() < 1e-9, "{}", table.node_error());
    let err = table.interpolation_error().unwrap();
    eprintln!("interpolation error (chi 5.7, 32 intervals): {err:.2e}");
    // observed 3.4e-8 (module docs); 1e-6 leaves room for other platforms
    assert!(err < 1e-6, "{err}");
    // halving the intervals raises it by about 2^4 (cubic Hermite): at least 4x
    let coarse = nc()
        .with_nodes(16)
        .unwrap()
        .table(iron().chi_part())
        .unwrap();
    let err16 = coarse.interpolation_error().unwrap();
    eprintln!("interpolation error (16 intervals): {err16:.2e}");
    assert!(err16 > 4.0 * err, "{err16} vs {err}");
    // chi_mat = 20 (the hard cases below): observed 1.3e-6, nodes converged to 1e-10
    let t20 = nc().table(material(Law::Tanh, 20.0).chi_part()).unwrap();
    assert!(t20.node_error() < 1e-9, "{}", t20.node_error());
    let e20 = t20.interpolation_error().unwrap();
    assert!(e20 < 1e-5, "{e20}");
}

/// The field at arbitrary points is the inner operator's, bit for bit (the correction acts
/// on the particles' moments and forces only).
#[test]
fn field_at_points_is_the_inner_one() {
    let pos = mixed_cluster();
    let mut rng = Rng::new(8);
    let moments: Vec<DVec3> = (0..pos.len()).map(|_| rng.in_cube(1e-15)).collect();
    let points: Vec<DVec3> = (0..7).map(|_| rng.in_cube(4.0 * A) + 9.0 * A).collect();
    let mut wrapped = nc()
        .wrap(
            Box::new(DirectSum::new()),
            A,
            iron().chi_part(),
            SimBox::open(),
        )
        .unwrap();
    let (mut a, mut b) = (vec![DVec3::ZERO; 7], vec![DVec3::ZERO; 7]);
    wrapped.field_at_points(&pos, &moments, &points, &mut a);
    DirectSum::new().field_at_points(&pos, &moments, &points, &mut b);
    assert_eq!(a, b);
}

/// Isolated pair, moments and forces against the exact solution, inside the exact range
/// (gap <= 0.5 R for the cut-off 1 R with blend 1/2), along, across and oblique.
#[test]
fn isolated_pair_is_exact() {
    let dirs = [
        DVec3::Z,
        DVec3::X,
        DVec3::new(1.0, 0.0, 1.0).normalize(),
        DVec3::new(0.3, -0.5, 0.8).normalize(),
    ];
    let mut worst_m: f64 = 0.0;
    let mut worst_f: f64 = 0.0;
    for g in [0.0, 0.003, 0.02, 0.1, 0.27, 0.5] {
        for (k, e) in [DVec3::Z, DVec3::new(1.0, 2.0, 2.0) / 3.0]
            .into_iter()
            .enumerate()
        {
            let sep = e * (2.0 + g) * A;
            let pos = [DVec3::new(1e-7, 0.0, 0.0), DVec3::new(1e-7, 0.0, 0.0) + sep];
            for h in dirs {
                let b = h * B_LIN;
                let sys = solved(&pos, b, Some(nc()));
                let ex = exact_pair(sep, b);
                let ms = ex.moments[0].length();
                for i in 0..2 {
                    let dm = (sys.moments()[i] - ex.moments[i]).length() / ms;
                    worst_m = worst_m.max(dm);
                }
                let fs = ex.force.length();
                let df = (sys.forces()[1] - ex.force).length() / fs;
                worst_f = worst_f.max(df);
                // Newton's third law, to rounding of the sums
                assert!(
                    (sys.forces()[0] + sys.forces()[1]).length() < 1e-12 * fs,
                    "g {g} line {k}"
                );
            }
        }
    }
    eprintln!("isolated pair: worst moment error {worst_m:.2e}, force error {worst_f:.2e}");
    // moments: the table's interpolation error (observed 1.6e-8; < 1e-6) plus the solver's
    // 1e-12; forces carry the error of the interpolated derivative, one order of the node
    // spacing less (observed 2.4e-5 at 32 intervals, 2.9e-6 at 64): 5e-5
    assert!(worst_m < 1e-6, "{worst_m}");
    assert!(worst_f < 5e-5, "{worst_f}");
    // the plain dipole model misses by several percent at contact (issue 12: 1.268 vs 1.196)
    let sep = DVec3::Z * 2.0 * A;
    let plain = solved(&[DVec3::ZERO, sep], DVec3::Z * B_LIN, None);
    let ex = exact_pair(sep, DVec3::Z * B_LIN);
    assert!(plain.moments()[0].z < 0.95 * ex.moments[0].z);
}

/// Moments and forces are continuous at the cut-off (1 R) and at the inner blend edge
/// (0.5 R); beyond the cut-off the correction adds exactly nothing.
#[test]
fn continuous_at_the_cutoff_and_bitwise_off_beyond_it() {
    let b = DVec3::new(0.6, 0.0, 0.8) * B_LIN;
    let at = |g: f64, near| solved(&[DVec3::ZERO, DVec3::Z * (2.0 + g) * A], b, near);
    for edge in [1.0, 0.5] {
        let eps = 1e-7;
        let (inner, outer) = (at(edge - eps, Some(nc())), at(edge + eps, Some(nc())));
        let dm = (inner.moments()[0] - outer.moments()[0]).length() / outer.moments()[0].length();
        let df = (inner.forces()[1] - outer.forces()[1]).length() / outer.forces()[1].length();
        // a 2e-7 R step changes a smooth curve by about 1e-7 of its slope scale: 1e-6
        assert!(dm < 1e-6 && df < 1e-6, "edge {edge}: {dm} {df}");
    }
    // Just beyond the cut-off: bitwise the uncorrected results.
    for g in [1.0 + 1e-9, 1.5, 3.0] {
        let (on, off) = (at(g, Some(nc())), at(g, None));
        assert_eq!(on.moments(), off.moments(), "g {g}");
        assert_eq!(on.forces(), off.forces(), "g {g}");
    }
    // Off by default: the default builder does not wrap the operator.
    let plain = at(0.1, None);
    assert_eq!(plain.field_method_name(), "direct");
    assert_eq!(
        at(0.1, Some(nc())).field_method_name(),
        "direct+near-contact"
    );
    // Inside the blend the correction is partial: between dipole and exact.
    let (on, off) = (at(0.75, Some(nc())), at(0.75, None));
    let ex = exact_pair(DVec3::Z * 2.75 * A, b);
    let (m_on, m_off, m_ex) = (on.moments()[0].z, off.moments()[0].z, ex.moments[0].z);
    assert!(m_off < m_on && m_on < m_ex, "{m_off} {m_on} {m_ex}");
}

/// Overlapping pair (soft contacts): the corrected tensor keeps its contact value, so the
/// moments equal the touching ones (not inflated by overlap) and the radial force vanishes.
#[test]
fn overlap_uses_the_contact_value() {
    let b = DVec3::Z * B_LIN;
    let touching = solved(&[DVec3::ZERO, DVec3::Z * 2.0 * A], b, Some(nc()));
    let mut sys = System::builder()
        .magnetic_particles(&[DVec3::ZERO, DVec3::Z * 1.8 * A], A, iron())
        .fluid_volume(1e-15)
        .applied_field(b)
        .dipoles(DipoleForce::new())
        .allow_overlap(0.3)
        .solver(Anderson::new(1e-12, 20, 200).unwrap())
        .near_contact(nc())
        .build()
        .unwrap();
    sys.update_forces().unwrap();
    let rel = (sys.moments()[0] - touching.moments()[0]).length() / touching.moments()[0].length();
    // same linear system: solver tolerance 1e-12
    assert!(rel < 1e-10, "{rel}");
    // field along the line: no transverse part either; rounding of dipole + correction
    // (each ~ the touching force) cancels to ~1e-15 of it
    let scale = touching.forces()[1].length();
    assert!(
        sys.forces()[1].length() < 1e-12 * scale,
        "{:?}",
        sys.forces()[1]
    );
}

// ---------------------------------------------------------------------------------------
// N spheres on one axis: converged multipole reference.

/// Solves `a x = b` (row-major, n x n) by Gaussian elimination with partial pivoting.
fn gauss(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Vec<f64> {
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
            .unwrap();
        if p != c {
            for k in 0..n {
                a.swap(p * n + k, c * n + k);
            }
            b.swap(p, c);
        }
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            if f != 0.0 {
                for k in c..n {
                    a[r * n + k] -= f * a[c * n + k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r * n + k] * b[k]).sum();
        b[r] = (b[r] - s) / a[r * n + r];
    }
    b
}

/// Moments per unit field (in units of the isolated sphere's) of equal spheres (radius 1,
/// susceptibility `chi`) centred at `z` on one axis, field along the axis (`m = 0`) or
/// across (`m = 1`), truncated at degree `order`.
///
/// Written independently of `src/two_sphere.rs`: with $A^{(k)}_l$ the degree-l exterior
/// coefficient of sphere k, the boundary conditions give
/// $A_l = -\kappa_l E_l$, $\kappa_l = \chi l/((\chi + 2) l + 1)$, where $E_l$ is the regular
/// coefficient at centre k of the applied potential ($-H$ at degree 1 for both m) and of
/// every other sphere's multipoles, re-expanded along the axis: a degree-n source q at
/// signed offset $\delta = z_q - z_k$ contributes to degree l the coefficient
/// $s\\,\frac{(n+l)!}{(n-m)!\\,(l+m)!}\\,|\delta|^{-(n+l+1)}$ with
/// $s = (-1)^{n+m}$ for $\delta > 0$ and $(-1)^{l+m}$ for $\delta < 0$.
fn axial_cluster(z: &[f64], chi: f64, m: usize, order: usize) -> Vec<f64> {
    let ns = z.len();
    let n = ns * order;
    // ln k!
    let mut lnf = vec![0.0f64; 2 * order + 3];
    for k in 1..lnf.len() {
        lnf[k] = lnf[k - 1] + (k as f64).ln();
    }
    let kappa = |l: usize| {
        let l = l as f64;
        chi * l / ((chi + 2.0) * l + 1.0)
    };
    let mut a = vec![0.0; n * n];
    let mut b = vec![0.0; n];
    for k in 0..ns {
        for l in 1..=order {
            let row = k * order + l - 1;
            a[row * n + row] = 1.0;
            if l == 1 {
                b[row] = kappa(1); // A_1 = kappa H for H = 1
            }
            for q in 0..ns {
                if q == k {
                    continue;
                }
                let delta = z[q] - z[k];
                let dist = delta.abs();
                for nn in 1..=order {
                    let c =
                        (lnf[nn + l] - lnf[nn - m] - lnf[l + m] - (nn + l + 1) as f64 * dist.ln())
                            .exp();
                    let odd = if delta > 0.0 { nn + m } else { l + m };
                    let s = if odd % 2 == 0 { 1.0 } else { -1.0 };
                    a[row * n + q * order + nn - 1] += kappa(l) * s * c;
                }
            }
        }
    }
    let x = gauss(a, b, n);
    (0..ns).map(|k| x[k * order] / kappa(1)).collect()
}

/// The model's moments (units of the isolated sphere's) for the same chain, radius A.
fn model_chain(z: &[f64], field_along: bool, near: Option<NearContact>) -> Vec<f64> {
    let pos: Vec<DVec3> = z.iter().map(|&zi| DVec3::Z * zi * A).collect();
    let h = if field_along { DVec3::Z } else { DVec3::X };
    let sys = solved(&pos, h * B_LIN, near);
    let iso = volume(A) * iron().chi_part() * B_LIN / MU0;
    sys.moments().iter().map(|m| m.dot(h) / iso).collect()
}

#[test]
fn axial_reference_reproduces_the_two_sphere_solver() {
    // independent check of the test's own reference: two spheres at gap 0.1 R
    let pair = TwoSpheres::new(1.0, 1.0, CHI, CHI).unwrap();
    let iso = 4.0 * std::f64::consts::PI / 3.0 * iron().chi_part();
    for (m, h) in [(0, DVec3::Z), (1, DVec3::X)] {
        let ex = pair.solve_converged(DVec3::Z * 2.1, h, 1e-12).unwrap();
        let ours = axial_cluster(&[0.0, 2.1], CHI, m, 96);
        // both converged to ~1e-12; different summation: 1e-10
        assert!(
            (ours[0] - ex.moments[0].dot(h) / iso).abs() < 1e-10,
            "m {m}"
        );
    }
}

/// Chains of 3, 4 and 5 spheres (gap 0.05 R and touching), along and across the field:
/// the corrected moments are much closer to the exact ones than the dipole moments.
#[test]
fn chains_are_much_closer_to_the_multipole_solution() {
    let mut report = String::new();
    for gap in [0.0, 0.05] {
        for ns in [3, 4, 5] {
            let z: Vec<f64> = (0..ns).map(|k| k as f64 * (2.0 + gap)).collect();
            for (m, along) in [(0, true), (1, false)] {
                // reference at L = 64 and 128: converged to `conv`
                let ref64 = axial_cluster(&z, CHI, m, 64);
                let exact = axial_cluster(&z, CHI, m, 128);
                let conv = ref64
                    .iter()
                    .zip(&exact)
                    .map(|(a, b)| (a - b).abs() / b)
                    .fold(0.0, f64::max);
                assert!(conv < 1e-6, "reference not converged: {conv}");
                let err = |v: &[f64]| {
                    v.iter()
                        .zip(&exact)
                        .map(|(a, b)| (a - b).abs() / b)
                        .fold(0.0, f64::max)
                };
                let e_dip = err(&model_chain(&z, along, None));
                let e_nc = err(&model_chain(&z, along, Some(nc())));
                report += &format!(
                    "gap {gap} N {ns} {}: dipole {e_dip:.2e} corrected {e_nc:.2e}\n",
                    if along { "along" } else { "across" }
                );
                // pairwise corrections are not exact for clusters (three-body terms), but
                // must beat the dipoles by at least 2x (observed 2.5x to 7.6x; docs/validation.md)
                assert!(e_nc < e_dip / 2.0, "{report}");
            }
        }
    }
    eprintln!("{report}");
}

// ---------------------------------------------------------------------------------------
// Forces, energy, tangent, threads.

/// A small cluster with pairs in every regime: exact range, blend, beyond the cut-off.
fn mixed_cluster() -> Vec<DVec3> {
    vec![
        DVec3::ZERO,
        DVec3::new(0.0, 0.0, 2.1 * A),
        DVec3::new(2.3 * A, 0.0, 0.4 * A),
        DVec3::new(1.1 * A, 2.05 * A, 1.7 * A),
        DVec3::new(-1.2 * A, -2.9 * A, 0.3 * A),
        DVec3::new(4.6 * A, 0.5 * A, 1.2 * A),
    ]
}

/// Asserts that `forces` (from `op` at `pos`, `moments`) are minus the central-difference
/// gradient of the fixed-moment energy -1/2 sum m_i . B_i; returns the largest force.
fn assert_forces_are_the_energy_gradient(
    op: &mut dyn FieldOperator,
    pos: &[DVec3],
    moments: &[DVec3],
    forces: &[DVec3],
) -> f64 {
    let n = pos.len();
    let mut energy = |p: &[DVec3]| {
        let mut bb = vec![DVec3::ZERO; n];
        op.fields(p, moments, &mut bb);
        -0.5 * moments.iter().zip(&bb).map(|(m, x)| m.dot(*x)).sum::<f64>()
    };
    let h = 1e-6 * A;
    let scale = forces.iter().map(|v| v.length()).fold(0.0, f64::max);
    for i in 0..n {
        for axis in 0..3 {
            let mut dp = DVec3::ZERO;
            dp[axis] = h;
            let (mut p1, mut p2) = (pos.to_vec(), pos.to_vec());
            p1[i] += dp;
            p2[i] -= dp;
            let fd = -(energy(&p1) - energy(&p2)) / (2.0 * h);
            // central difference: truncation (h/A)^2 ~ 1e-12, rounding eps E / h ~ 1e-10
            // of the force scale: 1e-7
            assert!(
                (fd - forces[i][axis]).abs() < 1e-7 * scale,
                "particle {i} axis {axis}: {fd} vs {}",
                forces[i][axis]
            );
        }
    }
    scale
}

#[test]
fn forces_are_minus_the_gradient_of_the_energy_at_fixed_moments() {
    let pos = mixed_cluster();
    let mut rng = Rng::new(5);
    let moments: Vec<DVec3> = (0..pos.len()).map(|_| rng.in_cube(1e-15)).collect();
    let mut op = nc()
        .wrap(
            Box::new(DirectSum::scalar()),
            A,
            iron().chi_part(),
            SimBox::open(),
        )
        .unwrap();
    let n = pos.len();
    let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    op.fields_and_forces(&pos, &moments, &mut b, &mut f);
    assert!(op.corrected_pairs() >= 3, "{}", op.corrected_pairs());
    // fields() gives the same fields bit for bit
    let mut b2 = vec![DVec3::ZERO; n];
    op.fields(&pos, &moments, &mut b2);
    assert_eq!(b, b2);
    let scale = assert_forces_are_the_energy_gradient(&mut op, &pos, &moments, &f);
    // Newton's third law: the forces sum to zero (rounding of the largest pair force)
    let total: DVec3 = f.iter().copied().sum();
    assert!(total.length() < 1e-13 * scale * n as f64, "{total}");
}

/// The tangent solve (mu_r,dif, Eq. 28) sees the corrected operator: it matches a central
/// difference of the magnetization curve, and differs from the uncorrected one.
#[test]
fn tangent_matches_a_central_difference() {
    let pos = mixed_cluster();
    let b0 = 0.3; // [T], into the nonlinear range of the tanh law
    let mu = |b: f64, near| {
        let mut s = system(&pos, DVec3::Z * b, near, iron());
        s.solve_moments().unwrap();
        (s.magnetization().z, s.differential_permeability().unwrap())
    };
    let db = 1e-4;
    let (mp, _) = mu(b0 + db, Some(nc()));
    let (mm, _) = mu(b0 - db, Some(nc()));
    let (_, tangent) = mu(b0, Some(nc()));
    let fd = 1.0 + MU0 * (mp - mm) / (2.0 * db);
    // truncation (db/b)^2 ~ 1e-7 relative of the curve's curvature; solver 1e-12: 1e-6 of
    // the susceptibility mu - 1
    assert!(
        ((tangent - 1.0) - (fd - 1.0)).abs() < 1e-6 * (fd - 1.0),
        "{tangent} vs {fd}"
    );
    let (_, plain) = mu(b0, None);
    assert!(
        (plain - tangent).abs() > 1e-3 * (tangent - 1.0),
        "{plain} {tangent}"
    );
}

#[cfg(feature = "rayon")]
#[test]
fn threads_give_bitwise_equal_results() {
    let mut rng = Rng::new(9);
    let pos = dense_cluster(120, A, 0.4, &mut rng);
    let run = |threads| {
        let mut s = System::builder()
            .magnetic_particles(&pos, A, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::Z * 0.1)
            .dipoles(DipoleForce::new())
            .near_contact(nc())
            .threads(threads)
            .build()
            .unwrap();
        s.update_forces().unwrap();
        (s.moments().to_vec(), s.forces().to_vec())
    };
    assert_eq!(run(1), run(2));
}

// ---------------------------------------------------------------------------------------
// Hard cases (docs/reference.md section 5) with the correction.

fn hard(
    pos: &[DVec3],
    chi: f64,
    b: f64,
    solver: Option<Picard>,
) -> Result<mrfluid::SolveReport, String> {
    let mut s = System::builder()
        .magnetic_particles(pos, A, material(Law::Tanh, chi))
        .fluid_volume(1e-15)
        .applied_field(DVec3::Z * b)
        .near_contact(nc())
        .build()
        .unwrap();
    if let Some(p) = solver {
        s.set_solver(p);
    }
    let r = s.solve_moments().map_err(|e| e.to_string())?;
    assert!(s.moments().iter().all(|m| m.is_finite()));
    Ok(r)
}

fn hard_scenes() -> Vec<(&'static str, Vec<DVec3>)> {
    let mut rng = Rng::new(21);
    vec![
        ("bct", bct_bundle(4, 4, 8, A)),
        ("hex", hex_monolayer(8, A)),
        ("dense 0.5", dense_cluster(150, A, 0.5, &mut rng)),
        ("chain along", chain(60, 2.0 * A, DVec3::Z)),
        ("chain across", chain(60, 2.0 * A, DVec3::X)),
    ]
}

/// The scenes of tests/scf_hard_cases.rs at chi_mat = 20 (beta = 0.87: the dipole
/// coupling's most negative eigenvalue -1.27 of the BCT bundle already makes Picard
/// diverge there): Anderson converges with the correction.
#[test]
fn hard_cases_converge_with_anderson() {
    let mut report = String::new();
    for (name, pos) in &hard_scenes() {
        for b in [1e-4, 0.14] {
            let r = hard(pos, 20.0, b, None).unwrap_or_else(|e| panic!("{name} {b}: {e}"));
            assert!(r.residual <= 1e-8, "{name} {b}: {r:?}");
            // uncorrected budget 25 evaluations (tests/scf_hard_cases.rs); allow 40
            assert!(r.field_evaluations <= 40, "{name} {b}: {r:?}");
            let picard = hard(pos, 20.0, b, Some(Picard::new(1e-2, 100).unwrap()));
            report += &format!(
                "{name} at {b} T: anderson {} evaluations; picard {}\n",
                r.field_evaluations,
                match picard {
                    Ok(p) => format!("converged in {}", p.iterations),
                    Err(_) => "fails".to_string(),
                }
            );
        }
    }
    eprintln!("{report}");
}

/// The limit of a pairwise linear correction: at chi_mat = 100 the corrected coupling of a
/// dense touching aggregate has an eigenvalue of V chi_p T above 1 (the quadratic energy
/// is no longer bounded below), so the linear problem has no stable solution and the
/// solve cannot converge in the linear range. Documented in src/near_contact.rs.
#[test]
fn at_chi_100_dense_aggregates_lose_stability() {
    let pos = bct_bundle(4, 4, 8, A);
    let cp = material(Law::Tanh, 100.0).chi_part();
    let lambda = |near: bool| {
        let inner: Box<dyn FieldOperator> = Box::new(DirectSum::new());
        let mut op: Box<dyn FieldOperator> = if near {
            Box::new(nc().wrap(inner, A, cp, SimBox::open()).unwrap())
        } else {
            inner
        };
        let n = pos.len();
        let mut rng = Rng::new(3);
        let mut x: Vec<DVec3> = (0..n).map(|_| rng.in_cube(1.0)).collect();
        let mut y = vec![DVec3::ZERO; n];
        let mut q = 0.0;
        // power iteration on V chi_p T + 2 I (the shift makes the largest eigenvalue
        // dominant); the Rayleigh quotient is a lower bound of lambda_max
        for _ in 0..200 {
            let nx = x.iter().map(|v| v.length_squared()).sum::<f64>().sqrt();
            x.iter_mut().for_each(|v| *v /= nx);
            op.fields(&pos, &x, &mut y);
            let s = volume(A) * cp / MU0;
            for (yy, xx) in y.iter_mut().zip(&x) {
                *yy = *yy * s + 2.0 * *xx;
            }
            q = x.iter().zip(&y).map(|(a, b)| a.dot(*b)).sum::<f64>() - 2.0;
            std::mem::swap(&mut x, &mut y);
        }
        q
    };
    // observed 0.656 (dipoles) and 1.261 (corrected)
    let (plain, corrected) = (lambda(false), lambda(true));
    assert!(plain < 1.0 && corrected > 1.1, "{plain} {corrected}");
    assert!(hard(&pos, 100.0, 1e-4, None).is_err());
}

// ---------------------------------------------------------------------------------------
// Bad input.

#[test]
fn bad_settings_are_typed_errors() {
    for c in [0.0, -1.0, f64::NAN, 4.5] {
        assert!(matches!(
            NearContact::new(c),
            Err(NearContactError::Parameter(_))
        ));
    }
    assert!(nc().with_blend(0.0).is_err() && nc().with_blend(1.5).is_err());
    assert!(nc().with_nodes(2).is_err());
    let pos = [DVec3::ZERO, DVec3::Z * 2.0 * A];
    let b = DVec3::Z * 0.1;
    // two species of different radius
    let err = System::builder()
        .magnetic_particles(&pos[..1], A, iron())
        .magnetic_particles(&pos[1..], 1.1 * A, iron())
        .allow_overlap(0.2)
        .fluid_volume(1e-15)
        .applied_field(b)
        .near_contact(nc())
        .build()
        .unwrap_err();
    assert!(
        matches!(
            err,
            BuildError::NearContact(NearContactError::MixedSpecies { .. })
        ),
        "{err}"
    );
    assert!(err.to_string().contains("one radius"), "{err}");
    // alpha = 0 and chi = 5.7: chi_part = 5.7 >= 3 has no equivalent sphere
    let mat = Material::new(Tanh::new(MS, CHI).unwrap(), 0.0).unwrap();
    let err = System::builder()
        .magnetic_particles(&pos, A, mat)
        .fluid_volume(1e-15)
        .applied_field(b)
        .near_contact(nc())
        .build()
        .unwrap_err();
    assert!(
        matches!(
            err,
            BuildError::NearContact(NearContactError::NoEquivalentSphere { .. })
        ),
        "{err}"
    );
    // a zero susceptibility
    assert!(matches!(
        nc().table(0.0),
        Err(NearContactError::Susceptibility { .. })
    ));
}

// ---------------------------------------------------------------------------------------
// Periodic boxes and saturation.

/// In a slab box (magnetic boundary `Slab`, exact Ewald sums) a touching pair that
/// straddles the periodic x face is found by minimum image: its corrected moments equal
/// those of the same pair in the middle of the box (translation invariance of the periodic
/// system), and differ from the uncorrected ones by the correction.
#[test]
fn periodic_pairs_are_corrected_by_minimum_image() {
    let (l, gap) = (8.0 * A, 4.0 * A);
    let e = DVec3::new(1.0, 0.0, 1.0).normalize() * 2.0 * A;
    let run = |centre: DVec3, near: bool| {
        let pos = [centre - 0.5 * e, centre + 0.5 * e];
        let pos: Vec<DVec3> = pos
            .iter()
            .map(|p| DVec3::new(p.x.rem_euclid(l), p.y, p.z))
            .collect();
        let builder = System::builder()
            .sim_box(SimBox::slab(l, l, 0.0, gap).unwrap())
            .magnetic_particles(&pos, A, iron())
            .applied_field(DVec3::Z * B_LIN)
            .field_method(mrfluid::FieldMethod::Direct)
            .solver(Anderson::new(1e-12, 20, 200).unwrap());
        let mut s = if near {
            builder.near_contact(nc())
        } else {
            builder
        }
        .build()
        .unwrap();
        s.solve_moments().unwrap();
        assert_eq!(s.magnetic_boundary(), mrfluid::MagneticBoundary::Slab);
        s.moments()[0]
    };
    let mid = DVec3::new(0.5 * l, 0.5 * l, 0.5 * gap);
    let face = DVec3::new(0.0, 0.5 * l, 0.5 * gap);
    let (m_mid, m_face) = (run(mid, true), run(face, true));
    let plain = run(face, false);
    // the Ewald reference is translation invariant to ~1e-13; solver 1e-12: 1e-10
    assert!(
        (m_mid - m_face).length() < 1e-10 * m_mid.length(),
        "{m_mid} {m_face}"
    );
    // the correction is several percent for a touching pair: applied across the face too
    assert!((m_face - plain).length() > 1e-2 * plain.length());
}

/// Fixed-chi treatment of saturation: the table is the law's initial susceptibility
/// (the same for every law with the same chi_part), and at high field the model's own
/// saturation (Eq. 10) bounds the corrected moments by V M_S, so the relative effect of the
/// correction shrinks as the field rises.
#[test]
fn saturation_bounds_the_corrected_moments() {
    for law in Law::ALL {
        assert_eq!(material(law, CHI).chi_part(), iron().chi_part());
    }
    let pos = [DVec3::ZERO, DVec3::Z * 2.0 * A];
    let ratio = |b: f64| {
        let (on, off) = (
            solved(&pos, DVec3::Z * b, Some(nc())),
            solved(&pos, DVec3::Z * b, None),
        );
        let m = on.moments()[0].z;
        // V M_S bound (Eq. 10 saturates): rounding 1e-12
        assert!(m <= volume(A) * MS * (1.0 + 1e-12), "{b} T: {m}");
        m / off.moments()[0].z
    };
    let (low, mid, high) = (ratio(1e-4), ratio(0.5), ratio(3.0));
    // exact linear ratio 1.26836 / 1.19584 at low field (module docs), then shrinking
    assert!((low - 1.26836 / 1.19584).abs() < 1e-4, "{low}");
    assert!(low > mid && mid > high && high >= 1.0, "{low} {mid} {high}");
    eprintln!("m_corrected / m_dipole of a touching pair: {low:.4} (1e-4 T), {mid:.4} (0.5 T), {high:.4} (3 T)");
}

// ---------------------------------------------------------------------------------------
// Spheres in general position: a full multipole reference.

/// Associated Legendre functions $P_n^m(x)$, $0 \le m \le n \le L$, without the
/// Condon-Shortley phase, as `p[n][m]`.
fn legendre_table(l_max: usize, x: f64) -> Vec<Vec<f64>> {
    let s = (1.0 - x * x).max(0.0).sqrt();
    let mut p = vec![vec![0.0; l_max + 1]; l_max + 1];
    let mut pmm = 1.0;
    for m in 0..=l_max {
        if m > 0 {
            pmm *= (2 * m - 1) as f64 * s;
        }
        p[m][m] = pmm;
        if m < l_max {
            p[m + 1][m] = x * (2 * m + 1) as f64 * pmm;
        }
        for n in m + 2..=l_max {
            p[n][m] = ((2 * n - 1) as f64 * x * p[n - 1][m] - (n + m - 1) as f64 * p[n - 2][m])
                / (n - m) as f64;
        }
    }
    p
}

/// The real angular basis of degrees 1..=L at direction (cos theta, phi), in the order
/// (n, m, cos) for m = 0..=n, then (n, m, sin) for m = 1..=n; with the degree of each.
fn angular_basis(l_max: usize, ct: f64, phi: f64, out: &mut Vec<(usize, f64)>) {
    out.clear();
    let p = legendre_table(l_max, ct);
    for n in 1..=l_max {
        for m in 0..=n {
            out.push((n, p[n][m] * (m as f64 * phi).cos()));
        }
        for m in 1..=n {
            out.push((n, p[n][m] * (m as f64 * phi).sin()));
        }
    }
}

/// Gauss-Legendre nodes and weights on [-1, 1] (Newton on the Legendre recurrence).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                    p0 = p1;
                    p1 = p2;
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                let dx = p1 / dp;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// Moments (in units of the isolated sphere's, as vectors) of equal spheres of unit
/// radius and susceptibility `chi` at `centres`, for each unit applied field of `fields`, by a
/// multipole expansion to degree `order` on every sphere. The regular part of the
/// potential at each sphere (the applied field and the other spheres' multipoles) is
/// projected onto the real spherical harmonics by quadrature on its surface (Gauss-Legendre
/// in cos theta times a uniform rule in phi, 3L x 6L points: exact to degree 6L - 1 for
/// the products, so the aliasing of degrees above 5L is all that is left), and the
/// boundary condition of each degree, $A_{nm} = -\kappa_n E_{nm}$ with
/// $\kappa_n = \chi n/((\chi + 2)n + 1)$, closes a dense linear system for the exterior
/// coefficients $A$. The dipole coefficients give $\mathbf m = 4\pi (A_{11c}, A_{11s}, A_{10})$.
fn multipole_cluster(
    centres: &[DVec3],
    chi: f64,
    fields: &[DVec3],
    order: usize,
) -> Vec<Vec<DVec3>> {
    let nb = order * (order + 2);
    let ns = centres.len();
    let kappa = |n: usize| {
        let n = n as f64;
        chi * n / ((chi + 2.0) * n + 1.0)
    };
    let nodes = gauss_legendre(3 * order);
    let n_phi = 6 * order;
    let mut dirs = Vec::new(); // (unit vector, weight)
    for &(ct, w) in &nodes {
        let st = (1.0 - ct * ct).sqrt();
        for j in 0..n_phi {
            let phi = 2.0 * std::f64::consts::PI * j as f64 / n_phi as f64;
            dirs.push((
                DVec3::new(st * phi.cos(), st * phi.sin(), ct),
                w * 2.0 * std::f64::consts::PI / n_phi as f64,
            ));
        }
    }
    let mut buf = Vec::new();
    // projector rows: w Y / (a^n N) with a = 1, stored basis-major (`proj[b * np + p]`)
    let np = dirs.len();
    let mut proj = vec![0.0; np * nb];
    let mut norms = vec![0.0; nb];
    for (p, (u, w)) in dirs.iter().enumerate() {
        angular_basis(order, u.z, u.y.atan2(u.x), &mut buf);
        for (b, &(_, y)) in buf.iter().enumerate() {
            proj[b * np + p] = w * y;
            norms[b] += w * y * y;
        }
    }
    for b in 0..nb {
        for p in 0..np {
            proj[b * np + p] /= norms[b];
        }
    }
    let degree: Vec<usize> = {
        angular_basis(order, 1.0, 0.0, &mut buf);
        buf.iter().map(|&(n, _)| n).collect()
    };
    let n = ns * nb;
    let mut a = vec![0.0; n * n];
    let mut irr = vec![0.0; np * nb];
    for k in 0..ns {
        for b in 0..nb {
            a[(k * nb + b) * n + k * nb + b] = 1.0;
        }
        for q in 0..ns {
            if q == k {
                continue;
            }
            // irregular basis of sphere q at the quadrature points of sphere k
            for (p, (u, _)) in dirs.iter().enumerate() {
                let x = centres[k] + *u - centres[q];
                let r = x.length();
                angular_basis(order, x.z / r, x.y.atan2(x.x), &mut buf);
                for (b, &(nn, y)) in buf.iter().enumerate() {
                    irr[b * np + p] = y / r.powi(nn as i32 + 1);
                }
            }
            for row in 0..nb {
                let kr = kappa(degree[row]);
                let pr = &proj[row * np..(row + 1) * np];
                for col in 0..nb {
                    let ic = &irr[col * np..(col + 1) * np];
                    let s: f64 = pr.iter().zip(ic).map(|(x, y)| x * y).sum();
                    a[(k * nb + row) * n + q * nb + col] = kr * s;
                }
            }
        }
    }
    let iso = kappa(1); // isolated sphere: A_1 = kappa_1 H
    fields
        .iter()
        .map(|h| {
            // applied field: E_{10c} = -H_z, E_{11c} = -H_x, E_{11s} = -H_y
            let mut rhs = vec![0.0; n];
            for k in 0..ns {
                for (b, e) in [(0, -h.z), (1, -h.x), (2, -h.y)] {
                    rhs[k * nb + b] = -kappa(1) * e;
                }
            }
            let x = gauss(a.clone(), rhs, n);
            (0..ns)
                .map(|k| DVec3::new(x[k * nb + 1], x[k * nb + 2], x[k * nb]) / iso)
                .collect()
        })
        .collect()
}

/// The model's moments as vectors in units of the isolated sphere's, radius A.
fn model_cluster(centres: &[DVec3], h: DVec3, near: Option<NearContact>) -> Vec<DVec3> {
    let pos: Vec<DVec3> = centres.iter().map(|&c| c * A).collect();
    let sys = solved(&pos, h * B_LIN, near);
    let iso = volume(A) * iron().chi_part() * B_LIN / MU0;
    sys.moments().iter().map(|m| *m / iso).collect()
}

fn max_vec_err(a: &[DVec3], b: &[DVec3]) -> f64 {
    let scale = b.iter().map(|v| v.length()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length() / scale)
        .fold(0.0, f64::max)
}

#[test]
fn general_multipole_reference_reproduces_the_axial_one() {
    // a tilted collinear 3-chain at gap 0.1: superpose the axial solutions along/across
    let e = DVec3::new(1.0, 2.0, 2.0) / 3.0;
    let centres: Vec<DVec3> = (0..3).map(|k| e * 2.1 * k as f64).collect();
    let h = DVec3::new(0.3, -0.4, 0.866).normalize();
    let z: Vec<f64> = (0..3).map(|k| 2.1 * k as f64).collect();
    let (par, perp) = (axial_cluster(&z, CHI, 0, 64), axial_cluster(&z, CHI, 1, 64));
    let hp = h.dot(e);
    let want: Vec<DVec3> = (0..3)
        .map(|k| par[k] * hp * e + perp[k] * (h - hp * e))
        .collect();
    let got = multipole_cluster(&centres, CHI, &[h], 12).remove(0);
    let err = max_vec_err(&got, &want);
    // truncation at L = 12 for gap 0.1 R: 5e-6 for a pair (two-sphere series); quadrature
    // aliasing below that: 2e-5
    assert!(err < 2e-5, "{err}");
}

/// A bent 3-chain (120 degrees between its bonds) and an equilateral triangle, gaps 0.1 R, fields in the
/// plane and normal to it: the corrected moments beat the dipole ones.
#[test]
fn bent_and_triangular_clusters_are_closer_to_the_multipole_solution() {
    let s = 2.1;
    let bent = vec![
        DVec3::new(-s, 0.0, 0.0),
        DVec3::ZERO,
        DVec3::new(s * 0.5, 0.0, s * 0.75f64.sqrt()),
    ];
    let tri = vec![
        DVec3::ZERO,
        DVec3::new(s, 0.0, 0.0),
        DVec3::new(0.5 * s, 0.0, s * 0.75f64.sqrt()),
    ];
    let mut report = String::new();
    let fields = [DVec3::Z, DVec3::X, DVec3::Y];
    for (name, c) in [("bent", &bent), ("triangle", &tri)] {
        let coarse = multipole_cluster(c, CHI, &fields, 11);
        let fine = multipole_cluster(c, CHI, &fields, 14);
        for (f, h) in fields.into_iter().enumerate() {
            let conv = max_vec_err(&coarse[f], &fine[f]);
            // the reference is converged far below the errors compared (>= 8e-4): 5e-5
            assert!(conv < 5e-5, "{name} {h}: reference {conv}");
            let e_dip = max_vec_err(&model_cluster(c, h, None), &fine[f]);
            let e_nc = max_vec_err(&model_cluster(c, h, Some(nc())), &fine[f]);
            report += &format!(
                "{name} field {h}: dipole {e_dip:.2e} corrected {e_nc:.2e} (reference {conv:.1e})\n"
            );
            // bent chain: observed 7-13x better; the triangle of three mutually close
            // spheres keeps a larger three-body residual (observed 1.7-2x better)
            let factor = if name == "bent" { 4.0 } else { 1.4 };
            assert!(e_nc < e_dip / factor, "{report}");
        }
    }
    eprintln!("{report}");
}

// ---------------------------------------------------------------------------------------
// Dynamics and checkpoints.

fn dem_system(pos: &[DVec3], near: bool) -> System {
    let b = System::builder()
        .magnetic_particles(pos, A, iron())
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .fluid_volume(1e-15)
        .dipoles(DipoleForce::new())
        .contacts(mrfluid::Hertz::new(3e7, 0.3).unwrap())
        .drag(mrfluid::Stokes::new(0.1).unwrap())
        .integrator(mrfluid::Overdamped::new())
        .solver(Anderson::new(1e-12, 20, 200).unwrap());
    if near { b.near_contact(nc()) } else { b }.build().unwrap()
}

/// After DEM steps (positions change, so the pair cache must be rebuilt), the forces equal
/// those of a system freshly built at the new positions; a checkpoint of a corrected
/// system restores into a corrected one, and not into an uncorrected one.
#[test]
fn steps_rebuild_the_pair_cache_and_checkpoints_name_the_correction() {
    let pos = mixed_cluster();
    let mut sys = dem_system(&pos, true);
    let dt = sys.time_step().unwrap().recommended();
    for _ in 0..5 {
        sys.step(dt).unwrap();
    }
    sys.update_forces().unwrap();
    let moved = sys.positions()[..pos.len()].to_vec();
    assert!(moved != pos);
    let mut fresh = dem_system(&moved, true);
    fresh.update_forces().unwrap();
    let scale = fresh
        .forces()
        .iter()
        .map(|f| f.length())
        .fold(0.0, f64::max);
    for (a, b) in sys.forces().iter().zip(fresh.forces()) {
        // warm against cold solve, both to a relative residual 1e-12: 1e-9 of the force
        assert!((*a - *b).length() < 1e-9 * scale, "{a} {b}");
    }
    let cp = sys.checkpoint();
    assert!(dem_system(&pos, false).restore(&cp).is_err());
    let mut again = dem_system(&pos, true);
    again.restore(&cp).unwrap();
    assert_eq!(again.moments(), sys.moments());
}

/// Between ideal poles (`MagneticBoundary::Poles`) a sphere at height `a` above a pole
/// couples to its mirror image as to a twin at distance `2a`: in a normal field the mid
/// plane of an axial sphere pair is an equipotential, i.e. exactly an ideal pole, so the
/// sphere's exact moment and the pole's pull are the axial two-sphere solution at
/// separation `2a` (sphere 2 of the pair is the real sphere). Box 200 R wide and high, so
/// the lateral copies and the far pole change the moment by ~1e-6 (lattice sum of the
/// copies' fields, estimated as 9.03 V chi_p / (4 pi L^3), doubled for their images).
#[test]
fn a_sphere_near_an_ideal_pole_couples_to_its_image_exactly() {
    let (l, h) = (200.0 * A, 200.0 * A);
    let run = |a: f64, near: bool| {
        let builder = System::builder()
            .sim_box(SimBox::slab(l, l, 0.0, h).unwrap())
            .magnetic_boundary(mrfluid::MagneticBoundary::Poles)
            .magnetic_particles(&[DVec3::new(0.5 * l, 0.5 * l, a)], A, iron())
            .applied_field(DVec3::Z * B_LIN)
            .field_method(mrfluid::FieldMethod::Direct)
            .dipoles(DipoleForce::new())
            .solver(Anderson::new(1e-12, 20, 200).unwrap());
        let mut s = if near {
            builder.near_contact(nc())
        } else {
            builder
        }
        .build()
        .unwrap();
        s.update_forces().unwrap();
        (s.moments()[0], s.forces()[0])
    };
    for g in [0.0, 0.02, 0.1, 0.3, 0.5] {
        // gap to the image g R: the height above the pole is (1 + g/2) R
        let a = (1.0 + 0.5 * g) * A;
        let (m, f) = run(a, true);
        let ex = exact_pair(DVec3::Z * 2.0 * a, DVec3::Z * B_LIN);
        let (me, fe) = (ex.moments[1], ex.force);
        eprintln!(
            "pole image, gap {g}: moment error {:.1e}, force error {:.1e}",
            (m - me).length() / me.length(),
            (f - fe).length() / fe.length()
        );
        // moment: the table (3.4e-8) plus the far environment (~1.5e-6): 1e-5
        assert!(
            (m - me).length() < 1e-5 * me.length(),
            "g {g}: moment {m} vs exact {me}"
        );
        // force: the interpolated derivative (2.4e-5 of the pair force) and the
        // environment: 1e-4; the pull is towards the pole
        assert!(fe.z < 0.0);
        assert!(
            (f - fe).length() < 1e-4 * fe.length(),
            "g {g}: force {f} vs exact {fe}"
        );
        if g == 0.0 {
            // without the correction the touching sphere misses by several percent
            let (m0, f0) = run(a, false);
            assert!(m0.z < 0.95 * me.z, "{m0} vs {me}");
            assert!(f0.z.abs() < 0.7 * fe.z.abs(), "{f0} vs {fe}");
        }
    }
}

/// A field operator that adds nothing, so that a wrapped correction is tested alone.
#[derive(Debug)]
struct Nothing;

impl FieldOperator for Nothing {
    fn fields(&mut self, _: &[DVec3], _: &[DVec3], _: &mut [DVec3]) {}
    fn fields_and_forces(&mut self, _: &[DVec3], _: &[DVec3], _: &mut [DVec3], _: &mut [DVec3]) {}
    fn field_at_points(&mut self, _: &[DVec3], _: &[DVec3], _: &[DVec3], _: &mut [DVec3]) {}
    fn name(&self) -> &'static str {
        "nothing"
    }
}

/// The pole-image part of the correction is the gradient of the energy
/// -1/2 sum m_i . B_i at fixed moments (each particle takes the whole force of its pairs
/// with images, which is what the energy's derivative gives: a particle's own image moves
/// with it at twice the rate, and the pair (i, image of j) has the same energy as
/// (j, image of i)); the lateral forces of the images cancel (mirror symmetry: an ideal pole
/// takes no lateral force). Spheres near both poles of a thin periodic cell, some
/// overlapping the pole plane (whose image pair keeps its contact value, no radial force),
/// some pairs across the periodic faces, random moments.
#[test]
fn pole_image_corrections_are_the_energy_gradient_and_carry_no_lateral_force() {
    let (l, h) = (8.0 * A, 6.0 * A);
    let pos = vec![
        // 0.02 R above the lower pole (at exactly touching the radial force jumps)
        DVec3::new(1.0 * A, 1.0 * A, 1.01 * A),
        DVec3::new(3.05 * A, 1.2 * A, 1.15 * A), // beside it, its image in the blend
        DVec3::new(7.6 * A, 1.1 * A, 0.97 * A),  // across the x face, into the pole
        DVec3::new(4.0 * A, 5.0 * A, 1.4 * A),   // alone near the lower pole
        DVec3::new(2.0 * A, 6.0 * A, 4.9 * A),   // near the upper pole
        DVec3::new(2.2 * A, 7.9 * A, 5.05 * A),  // beside it across the y face
        DVec3::new(5.0 * A, 3.0 * A, 3.0 * A),   // mid gap: no image pairs
    ];
    let n = pos.len();
    let mut rng = Rng::new(11);
    let moments: Vec<DVec3> = (0..n).map(|_| rng.in_cube(1e-15)).collect();
    let mut op = nc()
        .wrap(
            Box::new(Nothing),
            A,
            iron().chi_part(),
            SimBox::slab(l, l, 0.0, h).unwrap(),
        )
        .unwrap()
        .with_ideal_poles(0.0, h)
        .unwrap();
    let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    op.fields_and_forces(&pos, &moments, &mut b, &mut f);
    // five particles near a pole have their own image within the cut-off, plus pairs
    // with neighbours' images
    assert!(
        op.corrected_image_pairs() >= 7,
        "{}",
        op.corrected_image_pairs()
    );
    let scale = assert_forces_are_the_energy_gradient(&mut op, &pos, &moments, &f);
    let total: DVec3 = f.iter().copied().sum();
    assert!(
        total.x.abs() < 1e-13 * scale * n as f64 && total.y.abs() < 1e-13 * scale * n as f64,
        "{total}"
    );
    // the normal force does not cancel: the poles pull
    assert!(total.z.abs() > 1e-3 * scale, "{total}");
    // bad planes are typed errors
    let wrap = || {
        nc().wrap(Box::new(Nothing), A, iron().chi_part(), SimBox::open())
            .unwrap()
    };
    assert!(wrap().with_ideal_poles(1.0, 1.0).is_err());
    assert!(wrap().with_ideal_poles(f64::NAN, 1.0).is_err());
}

/// The time-step estimate sees the correction's stronger contact pull: the table's
/// exact-to-dipole force ratio of a touching pair equals the two-sphere solver's contact
/// force over the point-dipole pair force computed by hand, and the recommended overdamped
/// Hertz step shrinks by that ratio to the power 1/3 (contact stiffness grows as the load to
/// the 1/3).
#[test]
fn time_step_estimate_takes_the_exact_contact_force() {
    let ratio = nc().table(iron().chi_part()).unwrap().contact_force_ratio();
    // by hand: linear dipole pair along the field, touching (d = 2A)
    let h0 = B_LIN / MU0;
    let v = 4.0 / 3.0 * std::f64::consts::PI * A.powi(3);
    let chi_p = iron().chi_part();
    let k = 2.0 / (4.0 * std::f64::consts::PI * (2.0 * A).powi(3));
    let m = v * chi_p * h0 / (1.0 - v * chi_p * k);
    let f_dip = 3.0 * MU0 * m * m / (2.0 * std::f64::consts::PI * (2.0 * A).powi(4));
    let f_exact = exact_pair(DVec3::Z * 2.0 * A, DVec3::Z * B_LIN)
        .force
        .z
        .abs();
    // the table's contact node is good to ~1e-8 and its derivative to ~2e-5: 1e-4
    assert!(
        (ratio - f_exact / f_dip).abs() < 1e-4 * ratio,
        "{ratio} vs {}",
        f_exact / f_dip
    );
    assert!(ratio > 3.0 && ratio < 3.5, "{ratio}");
    let dt = |near: bool| {
        let pos = [DVec3::ZERO, DVec3::Z * 2.0 * A];
        let b = System::builder()
            .magnetic_particles(&pos, A, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::Z * 0.1)
            .dipoles(DipoleForce::new())
            .contacts(mrfluid::Hertz::new(3e7, 0.3).unwrap())
            .drag(mrfluid::Stokes::new(0.1).unwrap())
            .integrator(mrfluid::Overdamped::new());
        match near {
            true => b.near_contact(nc()),
            false => b,
        }
        .build()
        .unwrap()
        .time_step()
        .unwrap()
        .recommended()
    };
    let (plain, near) = (dt(false), dt(true));
    eprintln!("recommended dt: {plain:e} without, {near:e} with the correction");
    // the contact relaxation bounds the overdamped step here; cube root to rounding
    assert!(
        (plain / near - ratio.cbrt()).abs() < 1e-9 * ratio.cbrt(),
        "{plain} / {near} vs {}",
        ratio.cbrt()
    );
}
