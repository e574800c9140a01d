//! The `paper` example's reproduction pipeline (paper Secs. 4-5, Table 1, Figs. 2-8 and the
//! inverse problem) on small samples, reusing the example's stage modules.
//!
//! Each check is a claim of the paper, an analytic limit, or an invariant:
//! - Table 1: the far-field moment (Eq. 21) and $|\sum m_i|$ (Eq. 24) agree within 1 %;
//! - Figs. 4-6: $M/M_S \in [0, 1]$, $\mu_{r,dif} \ge 1$, falling to 1 at saturation;
//! - Fig. 7: $\chi_{MRF}$ grows with $\phi$, linearly, close to $3\phi\beta$;
//! - effective-medium formulas against docs/reference.md section 3;
//! - the inverse fit recovers the $\chi_{mat}$ a "measurement" was simulated with;
//! - the sample generators make what they promise; the exact two-sphere solution reduces
//!   to the point-dipole one where it must.
//!
//! Run with `cargo test --release --test paper_pipeline` (a few seconds in release).

#[allow(dead_code)]
#[path = "../examples/paper/main.rs"]
mod paper;

use std::path::PathBuf;

use mrfluid::glam::DVec3;
use paper::disc::{self, DiscParams};
use paper::structure::{chains_cube, random_cube, random_disc, Sample, StructureError};
use paper::suspension::{
    self, beta, bruggeman, bruggeman_residual, field_grid, maxwell_garnett, SweepParams, RADIUS,
};
use paper::{contact, fig3, fig7, inverse, parse_args, table1, Command, Structure};

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("mrfluid_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const CHI: f64 = 5.7;

#[test]
fn random_samples_do_not_overlap_and_have_the_asked_volume_fraction() {
    for (n, phi) in [(300, 0.05), (300, 0.35), (200, 0.45)] {
        let s = random_cube(n, phi, RADIUS, 7).expect("sample");
        assert_eq!(s.len(), n);
        // The volume fraction is exact by construction (side from N V / phi): rounding only.
        assert!((s.phi() - phi).abs() < 1e-12, "{}", s.phi());
        // No overlaps: the Monte Carlo accepts only moves with all gaps >= 1 diameter
        // (up to the 1e-9 relative slack of the acceptance test).
        assert!(
            s.min_gap_diameters() >= 1.0 - 1e-9,
            "{}",
            s.min_gap_diameters()
        );
        // Centres inside the cube [-L/2, L/2)^3.
        let half = 0.5 * s.volume.cbrt();
        assert!(s.positions.iter().all(|p| p.abs().max_element() <= half));
        // The lattice start is forgotten: enough sweeps were made.
        assert!(s.sweeps >= paper::structure::MIN_SWEEPS);
        assert!(
            s.acceptance > 0.05 && s.acceptance < 1.0,
            "{}",
            s.acceptance
        );
    }
    // Seeded: the same seed gives the same sample, another seed another one.
    let a = random_cube(100, 0.2, RADIUS, 1).expect("a");
    let b = random_cube(100, 0.2, RADIUS, 1).expect("b");
    let c = random_cube(100, 0.2, RADIUS, 2).expect("c");
    assert_eq!(a.positions, b.positions);
    assert_ne!(a.positions, c.positions);
    // Too dense for the lattice start, or outside (0, 0.5): typed errors, no panic.
    assert!(matches!(
        random_cube(100, 0.6, RADIUS, 0),
        Err(StructureError::BadParameter(..))
    ));
    assert!(matches!(
        random_cube(100, f64::NAN, RADIUS, 0),
        Err(StructureError::BadParameter(..))
    ));
}

#[test]
fn disc_and_chain_samples_have_their_geometry() {
    let (r, t) = (6e-6, 75e-6);
    let d = random_disc(r, t, 0.05, RADIUS, 3).expect("disc");
    assert!(d.min_gap_diameters() >= 1.0 - 1e-9);
    assert!(d
        .positions
        .iter()
        .all(|p| p.x * p.x + p.y * p.y < r * r && p.z.abs() <= 0.5 * t));
    // The count is random (a cylinder cut from a box); its phi is the asked one within
    // the Poisson-like spread of the cut, here +-10 % (N ~ 800: sqrt(N)/N ~ 3.5 %).
    assert!((d.phi() / 0.05 - 1.0).abs() < 0.1, "{}", d.phi());

    let c = chains_cube(800, 0.35, RADIUS, 0).expect("chains");
    // phi = pi nx^2 / (6 k^2) exactly (k = 11, nx = 9 for these numbers).
    assert_eq!(c.len(), 9 * 9 * 11);
    let exact = std::f64::consts::PI * 81.0 / (6.0 * 121.0);
    assert!((c.phi() - exact).abs() < 1e-12);
    // Touching along each chain, no overlaps anywhere.
    assert!((c.positions[1].z - c.positions[0].z - 2.0 * RADIUS).abs() < 1e-15);
    assert!(c.min_gap_diameters() >= 1.0 - 1e-12);
}

#[test]
fn aligned_fraction_counts_spheres_in_field_aligned_contact() {
    // Hand-built: a touching triple along z, a touching pair along x (not aligned), a pair
    // at 20 deg from z with a 1 % gap (aligned, inside the 2 % contact slack), one sphere
    // alone. Aligned: 3 + 2 of 8 spheres.
    let (r, d) = (RADIUS, 2.0 * RADIUS);
    let tilt = 20f64.to_radians();
    let far = 50.0 * d;
    let positions = vec![
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(0.0, 0.0, d),
        DVec3::new(0.0, 0.0, 2.0 * d),
        DVec3::new(far, 0.0, 0.0),
        DVec3::new(far + d, 0.0, 0.0),
        DVec3::new(0.0, far, 0.0),
        DVec3::new(0.0, far, 0.0) + 1.01 * d * DVec3::new(tilt.sin(), 0.0, tilt.cos()),
        DVec3::new(far, far, far),
    ];
    let s = Sample {
        positions,
        radius: r,
        volume: 1e-12,
        sweeps: 0,
        acceptance: 0.0,
        relax_steps: 0,
    };
    // Exact count over 8 spheres: rounding only.
    assert!((s.aligned_fraction() - 5.0 / 8.0).abs() < 1e-15);
    // Straight chains are aligned everywhere.
    assert_eq!(
        chains_cube(300, 0.2, RADIUS, 1)
            .expect("chains")
            .aligned_fraction(),
        1.0
    );
}

#[test]
fn relaxed_structure_forms_chains_and_raises_the_magnetization() {
    let [quick, _, _] = paper::structure::RELAX_STEPS;
    match parse_args(["--quick", "--structure", "random"]) {
        Ok(Command::Run(o)) => assert_eq!(o.config.structure, Structure::Random),
        other => panic!("{other:?}"),
    }
    match parse_args(["--quick"]) {
        Ok(Command::Run(o)) => assert_eq!(o.config.structure, Structure::Relaxed { steps: quick }),
        other => panic!("{other:?}"),
    }
    // The quick mode's relaxation (the shortest one the example uses).
    let relaxed_quick = Structure::Relaxed { steps: quick };
    let (n, phi) = (150, 0.15);
    let random = suspension::sample(Structure::Random, n, phi, 3).unwrap();
    let relaxed = suspension::sample(relaxed_quick, n, phi, 3).unwrap();
    assert_eq!(relaxed.len(), random.len());
    assert_eq!(relaxed.relax_steps, quick);
    // A second call returns the cached sample (same positions, no second DEM run).
    let again = suspension::sample(relaxed_quick, n, phi, 3).unwrap();
    assert_eq!(again.positions, relaxed.positions);
    // Structure: fraction of spheres with a near-contact (gap < 2 % of R) bond within 30 deg
    // of the field. Random hard spheres at phi = 0.15 have few (none in this sample, 0.007
    // at N = 800); the DEM run in the field chains them up (observed 0.43 here; 0.49 at
    // N = 800 after the same 300 steps). Asserted: above 0.3 and three times the random value.
    let (a0, a1) = (random.aligned_fraction(), relaxed.aligned_fraction());
    assert!(
        a1 > 0.3 && a1 > 3.0 * a0,
        "aligned fraction random {a0}, relaxed {a1}"
    );
    // The relaxed state keeps Hertz overlaps small (well inside the systems' 0.25 R).
    assert!(relaxed.min_gap_diameters() > 1.0 - 0.25 / 2.0);
    // Chains along the field raise the low-field magnetization (local field enhancement).
    let m = |s: &paper::structure::Sample| {
        let mut sys = suspension::build(s, suspension::iron().unwrap(), 0.14).unwrap();
        sys.solve_moments().unwrap();
        sys.magnetization().z
    };
    let (m0, m1) = (m(&random), m(&relaxed));
    assert!(m1 > 1.03 * m0, "M_MRF random {m0}, relaxed {m1}");
}

#[test]
fn table1_far_field_moment_equals_the_sum_of_moments() {
    let params = DiscParams {
        disc_radius: 6e-6,
        phi: 0.05,
        structure: Structure::Random,
        seed: 0,
    };
    let run = disc::compute(&params, &disc::FIELDS).expect("disc run");
    let rows = table1::rows(&run);
    assert_eq!(rows.len(), 3);
    for (r, f) in rows.iter().zip(&run.fields) {
        // The paper's claim: Eqs. 21 and 24 agree to better than 1 %. (Observed +0.48 %:
        // the octupole term of this elongated sample, ~ (L/z)^2 at the nearest fit point.)
        assert!(r.diff_percent.abs() < 1.0, "{r:?}");
        // The samples follow c/z^3 to the same order.
        assert!(r.fit_rms < 0.01, "{r:?}");
        // Eq. 24 recomputed here from the moments (rounding only).
        let sum: DVec3 = f.system.moments().iter().copied().sum();
        assert!((sum.length() - r.m_sum).abs() <= 1e-12 * r.m_sum);
        // The moment points along the applied field: the transverse parts of the single
        // moments (a few per cent of each) add up like a random walk, ~ 0.05 / sqrt(N)
        // ~ 2e-3 of the total for N ~ 800 (observed 0.8e-3 to 1.6e-3): 1e-2 asserted.
        assert!(sum.z > 0.0 && sum.x.abs() < 1e-2 * sum.z && sum.y.abs() < 1e-2 * sum.z);
        assert!(r.scaled > 0.0 && r.scaled <= 1.0);
    }
    // The moment grows with the field and nearly saturates at 1.4 T (isolated sphere 0.992).
    assert!(rows[0].m_sum < rows[1].m_sum && rows[1].m_sum < rows[2].m_sum);
    assert!(rows[2].scaled > 0.98);
    // Fig. 3: the far field decays as z^-3; free power-law fit over the fit range, exponent
    // -3 within 0.01 (the octupole term bends it by ~2 (L/z)^2 ~ 0.5 % at the near end).
    let z = disc::log_space(
        disc::FIT_NEAR * params.extent(),
        disc::FIT_FAR * params.extent(),
        20,
    );
    for tail in fig3::tails(&run, &z) {
        let p = fig3::power_law_exponent(&z, &tail);
        assert!((p + 3.0).abs() < 0.01, "{p}");
    }
}

#[test]
fn magnetization_curves_are_bounded_and_mu_r_dif_falls_to_one() {
    let params = SweepParams {
        n: 300,
        fields: field_grid(8, 2.0),
        phis: vec![0.10, 0.35],
        structure: Structure::Random,
        seed: 0,
    };
    // The grid holds Table 1's fields and is sorted from 0.
    assert_eq!(params.fields[0], 0.0);
    for b in [0.14, 0.42, 1.4] {
        assert!(params.fields.contains(&b));
    }
    assert!(params.fields.windows(2).all(|w| w[1] > w[0]));
    let sweeps = suspension::sweeps(&params).expect("sweeps");
    assert_eq!(sweeps.len(), 2);
    for s in sweeps.iter() {
        for r in &s.rows {
            // Eq. 27 is a ratio of |sum m| to sum V Ms: in [0, 1] (rounding: 1e-15).
            assert!(
                r.scaled_magnetization >= 0.0 && r.scaled_magnetization <= 1.0 + 1e-15,
                "{r:?}"
            );
            // Eq. 28: the response is paramagnetic.
            assert!(r.mu_r_dif >= 1.0, "{r:?}");
        }
        for w in s.rows.windows(2) {
            assert!(w[1].magnetization > w[0].magnetization);
            // The tanh law is concave and so is the collective response: mu_r,dif falls
            // with the field (drops between grid points are > 1e-4; no tolerance needed).
            assert!(w[1].mu_r_dif < w[0].mu_r_dif, "{:?} -> {:?}", w[0], w[1]);
        }
        let (first, last) = (&s.rows[0], &s.rows[s.rows.len() - 1]);
        // Towards 1 at saturation: at 2 T the excess over 1 is below 1 % of the zero-field
        // excess (observed 0.2 %), and the fluid is at > 99 % of phi Ms.
        assert!(
            last.mu_r_dif - 1.0 < 0.01 * (first.mu_r_dif - 1.0),
            "{last:?}"
        );
        assert!(last.scaled_magnetization > 0.99);
        // M_MRF -> phi Ms (Sec. 3.2.2): within 1 % at 2 T.
        let ms = 1.709 / mrfluid::MU0;
        assert!((last.magnetization / (s.phi * ms) - 1.0).abs() < 0.01);
    }
    // A second call returns the cached curves (the same allocation).
    let again = suspension::sweeps(&params).expect("cached");
    assert!(std::sync::Arc::ptr_eq(&sweeps, &again));
}

#[test]
fn chi_mrf_grows_linearly_with_phi() {
    let phis = [0.05, 0.15, 0.25, 0.35];
    let points = fig7::chi_vs_phi(Structure::Random, 300, &phis, &[0, 1]).expect("chi");
    for w in points.windows(2) {
        assert!(w[1].mean > w[0].mean, "{:?}", points);
    }
    let fit = fig7::fit(&points);
    // The paper: linear in phi. R^2 > 0.999 (observed 0.9999+).
    assert!(fit.r2 > 0.999, "{fit:?}");
    // For a sphere-like sample Maxwell-Garnett gives chi_MRF = 3 phi beta exactly; the cube
    // and the hard-sphere correlations move it by a few per cent (observed +1 to +2 %): 5 %.
    let b = beta(CHI);
    for p in &points {
        let lin = 3.0 * p.phi * b;
        assert!((p.mean / lin - 1.0).abs() < 0.05, "{p:?} vs {lin}");
    }
}

#[test]
fn effective_medium_formulas_match_reference_table() {
    // docs/reference.md section 3, four decimals: 1e-4 (half a unit plus margin).
    let (dev_mg, dev_br) = fig7::mixing_deviation();
    assert!(dev_mg < 1e-4 && dev_br < 1e-4, "{dev_mg} {dev_br}");
    // Bruggeman's closed form solves its equation (rounding: 1e-13), and has its limits:
    // nothing at phi = 0, the particle material at phi = 1.
    for phi in [0.01, 0.2, 0.5, 0.9] {
        for chi in [0.5, 5.7, 1000.0] {
            let mu = 1.0 + bruggeman(phi, chi);
            assert!(bruggeman_residual(phi, chi, mu).abs() < 1e-13);
        }
    }
    assert!(bruggeman(0.0, CHI).abs() < 1e-15);
    assert!((bruggeman(1.0, CHI) - CHI).abs() < 1e-12);
    // Maxwell-Garnett is the lower of the two (the matrix stays connected).
    assert!(maxwell_garnett(0.3, beta(CHI)) < bruggeman(0.3, CHI));
}

#[test]
fn inverse_fit_recovers_the_material_susceptibility() {
    let n = 500;
    let phi = inverse::PHI;
    let seeds = [1, 2, 3, 4];
    let samples = inverse::samples(Structure::Random, n, phi, &seeds).expect("samples");
    let measured = suspension::sample(Structure::Random, n, phi, inverse::MEASURED_SEED)
        .expect("measured sample");
    let d = inverse::demo(inverse::CHI_TRUE, &measured, &samples).expect("demo");
    assert_eq!(d.fit.per_seed.len(), seeds.len());
    // Each seed's fit solves chi_MRF(chi_mat) = target to the root finder's tolerance
    // (1e-4 relative in chi_mat; chi_MRF moves by less than that).
    let iron_like = |c: f64| suspension::material(c).expect("material");
    for (k, s) in samples.iter().enumerate() {
        let chi = suspension::chi_mrf(s, iron_like(d.fit.per_seed[k])).expect("chi");
        assert!(
            (chi - d.target).abs() < 1e-4 * d.target,
            "{chi} vs {}",
            d.target
        );
    }
    // The measured sample is one more draw of the ensemble, so the recovered mean is off by
    // about one per-seed standard deviation: within 3 std, a bound a Gaussian draw breaks
    // with 0.3 % probability (observed 0.86 std; the samples are seeded, so the outcome is
    // fixed). Note N = 300 makes seed 1000 a 3-sigma outlier of its ensemble.
    let err = (d.fit.mean - inverse::CHI_TRUE).abs();
    assert!(d.fit.std_dev > 0.0);
    assert!(
        err <= 3.0 * d.fit.std_dev,
        "{} +- {} vs {}",
        d.fit.mean,
        d.fit.std_dev,
        inverse::CHI_TRUE
    );
    // With the ensemble's own mean as the target, the sampling error cancels to first order
    // (what remains is second order in the seed-to-seed spread and the root tolerance,
    // 1e-4 x 5.7): the fit lands within 2e-3 of the truth (observed 5e-4), far inside its
    // standard error (observed 0.026).
    let mean_target = d.chi_at_true.iter().sum::<f64>() / d.chi_at_true.len() as f64;
    let f = inverse::fit(mean_target, &samples).expect("fit");
    assert!((f.mean - inverse::CHI_TRUE).abs() < 2e-3, "{f:?}");
    assert!(
        f.std_error > 10.0 * (f.mean - inverse::CHI_TRUE).abs(),
        "{f:?}"
    );
    // Carlson's published value at phi = 0.32 is out of the point-dipole model's reach.
    let published = inverse::carlson_chi(phi);
    assert!((published - 5.762).abs() < 1e-3, "{published}");
    let apparent = published / (1.0 + published / 3.0);
    assert!(matches!(
        inverse::fit(apparent, &samples),
        Err(mrfluid::inverse::InverseError::NotBracketed { .. })
    ));
}

#[test]
fn exact_two_sphere_solution_reduces_to_point_dipoles() {
    let b = beta(CHI);
    // Dipoles only (L = 1): exactly the pair formula of docs/reference.md section 2 (rounding).
    for d in [2.0, 3.0, 5.0] {
        let e = contact::exact_pair(CHI, d, 1);
        assert!((e - contact::dipole_pair(b, d)).abs() < 1e-14);
    }
    assert!((contact::dipole_pair(b, 2.0) - 1.195876).abs() < 1e-6);
    // Far apart the multipoles add the quadrupole feedback 9 beta gamma_2 / d^8 to the
    // denominator (derived by hand from the l = 2 row: A_2 = gamma_2 3 A_1 / d^4 acting back
    // with 3 / d^4); the next term, the octupole, is 16 beta gamma_3 / d^10 ~ 1.3e-7 at d = 6.
    let g2 = 2.0 * CHI / (2.0 * (CHI + 2.0) + 1.0);
    let d: f64 = 6.0;
    let two_terms = 1.0 / (1.0 - 2.0 * b / d.powi(3) - 9.0 * b * g2 / d.powi(8));
    let e = contact::exact_pair(CHI, d, 60);
    assert!((e - two_terms).abs() < 3e-7, "{e} vs {two_terms}");
    assert!((e - contact::dipole_pair(b, d)).abs() > 2e-6);
    // At contact the exact enhancement exceeds the dipole one, converged in L.
    let at = contact::exact_pair(CHI, 2.0, 200);
    assert!((at - contact::exact_pair(CHI, 2.0, 100)).abs() < 1e-8);
    assert!(at > contact::dipole_pair(b, 2.0) + 0.05, "{at}");
    // A vanishing susceptibility gives no mutual induction.
    assert!((contact::exact_pair(1e-9, 2.0, 50) - 1.0).abs() < 1e-9);
}

#[test]
fn quick_stages_write_their_files() {
    let dir = TempDir::new("pipeline");
    let opts = match parse_args([
        "--quick",
        "--only",
        "table1,fig2,fig3,contact",
        "--out",
        dir.0.to_str().expect("utf-8 temp dir"),
    ]) {
        Ok(Command::Run(o)) => o,
        other => panic!("{other:?}"),
    };
    let summary = paper::run(&opts).expect("run");
    assert!(summary.failures.is_empty(), "{:?}", summary.failures);
    for f in [
        "table1_moments.csv",
        "table1_moments.svg",
        "fig2_local_field.csv",
        "fig2_local_field_plane.csv",
        "fig2_local_field.svg",
        "fig3_far_field.csv",
        "fig3_far_field.svg",
        "contact_pair_enhancement.csv",
        "contact_pair_enhancement.svg",
        "summary.md",
    ] {
        let p = dir.0.join(f);
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 100, "{} missing or empty", p.display());
        if f.ends_with(".svg") {
            // Small enough to embed in the docs.
            assert!(len < 200_000, "{f}: {len} bytes");
        }
    }
    // Table 1 from its CSV: the difference column (index 3) is below 1 % in every row.
    let text = std::fs::read_to_string(dir.0.join("table1_moments.csv")).expect("csv");
    let diffs: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(3)
                .expect("column")
                .parse()
                .expect("number")
        })
        .collect();
    assert_eq!(diffs.len(), 3);
    assert!(diffs.iter().all(|d| d.abs() < 1.0), "{diffs:?}");
    assert!(summary.rows.iter().any(|r| r.stage == "table1"));
}

#[test]
fn rigid_relaxation_keeps_overlaps_below_its_tolerance_and_lowers_chi() {
    use paper::structure::{relaxed_sample, Contacts, RELAX_FIELD, RIGID_TOLERANCE};
    // The quick mode's relaxation of a small cube, once per contact scheme, called directly
    // (not through the example's global contact setting, which other tests share).
    let [quick, _, _] = paper::structure::RELAX_STEPS;
    let random = random_cube(150, 0.15, RADIUS, 3).expect("sample");
    let relax = |c| {
        relaxed_sample(
            &random,
            RELAX_FIELD,
            quick,
            mrfluid::MagneticBoundary::Open,
            c,
        )
        .expect("relaxation")
    };
    let (soft, rigid) = (relax(Contacts::Soft), relax(Contacts::Rigid));
    // Rigid: the projection leaves every overlap below its tolerance (1e-3 R) at the end of
    // each step; the default-size runs measured 3.7e-4 to 8.4e-4 R. Asserted: the tolerance.
    let rigid_overlap = rigid.largest_overlap(None);
    assert!(
        rigid_overlap < RIGID_TOLERANCE,
        "rigid largest overlap {rigid_overlap} R"
    );
    // Soft Hertz at Y = 3e7 Pa overlaps by tenths of R in 0.42 T chains (0.18-0.25 R at the
    // default size): asserted above 0.05 R, 50 times the rigid bound, so the two schemes are
    // really different relaxations.
    let soft_overlap = soft.largest_overlap(None);
    assert!(soft_overlap > 0.05, "soft largest overlap {soft_overlap} R");
    // Both chain up (the random start has almost no aligned contacts): the rigid scheme runs
    // the same physical time.
    assert!(rigid.aligned_fraction() > 0.3 && soft.aligned_fraction() > 0.3);
    // Point dipoles couple as 1/r^3, so the soft overlaps inflate the low-field
    // susceptibility: the rigid sample's chi_MRF is lower (by 6-10 % at the default size,
    // docs/validation.md). Asserted: lower at all, which fails if the rigid contacts were
    // not applied or the overlaps did not matter.
    let chi = |s: &Sample| suspension::chi_mrf(s, suspension::iron().unwrap()).unwrap();
    let (chi_soft, chi_rigid) = (chi(&soft), chi(&rigid));
    assert!(
        chi_rigid < chi_soft,
        "chi_MRF soft {chi_soft}, rigid {chi_rigid}"
    );
}

#[test]
fn cli_sets_the_rigid_tolerance_and_rejects_bad_values() {
    use paper::structure::{Contacts, RIGID_TOLERANCE};
    let opts = |args: &[&str]| match parse_args(args.iter().copied()) {
        Ok(Command::Run(o)) => o,
        other => panic!("{other:?}"),
    };
    // Default: the documented 1e-3 R, soft contacts.
    let o = opts(&["--quick"]);
    assert_eq!(o.config.rigid_tolerance, RIGID_TOLERANCE);
    assert_eq!(o.config.contacts, Contacts::Soft);
    // Both spellings; parsed exactly (1e-4 is the decimal literal's double).
    for args in [
        ["--contacts", "rigid", "--rigid-tolerance", "1e-4"].as_slice(),
        ["--contacts=rigid", "--rigid-tolerance=1e-4"].as_slice(),
    ] {
        let o = opts(args);
        assert_eq!(o.config.rigid_tolerance, 1e-4);
        assert_eq!(o.config.contacts, Contacts::Rigid);
    }
    // Out of (0, 0.1), not a number, or missing: a usage error naming the flag.
    for bad in [
        ["--rigid-tolerance", "0"].as_slice(),
        ["--rigid-tolerance", "0.5"].as_slice(),
        ["--rigid-tolerance", "-1e-3"].as_slice(),
        ["--rigid-tolerance", "tight"].as_slice(),
        ["--rigid-tolerance", "NaN"].as_slice(),
        ["--rigid-tolerance"].as_slice(),
    ] {
        match parse_args(bad.iter().copied()) {
            Err(e) => assert!(e.0.contains("--rigid-tolerance"), "{bad:?}: {e}"),
            other => panic!("{bad:?} accepted: {other:?}"),
        }
    }
}

#[test]
fn cli_sets_the_near_contact_cutoff_and_rejects_bad_values() {
    let opts = |args: &[&str]| match parse_args(args.iter().copied()) {
        Ok(Command::Run(o)) => o,
        other => panic!("{other:?}"),
    };
    // Default: point dipoles.
    assert_eq!(opts(&["--quick"]).config.near_contact, None);
    // Both spellings, parsed exactly.
    for args in [
        ["--near-contact", "1"].as_slice(),
        ["--near-contact=1.0"].as_slice(),
    ] {
        assert_eq!(opts(args).config.near_contact, Some(1.0));
    }
    // A cut-off NearContact::new refuses (not positive, not finite), not a number, or
    // missing: a usage error naming the flag.
    for bad in [
        ["--near-contact", "0"].as_slice(),
        ["--near-contact", "-1"].as_slice(),
        ["--near-contact", "inf"].as_slice(),
        ["--near-contact", "NaN"].as_slice(),
        ["--near-contact", "wide"].as_slice(),
        ["--near-contact"].as_slice(),
    ] {
        match parse_args(bad.iter().copied()) {
            Err(e) => assert!(e.0.contains("--near-contact"), "{bad:?}: {e}"),
            other => panic!("{bad:?} accepted: {other:?}"),
        }
    }
}
