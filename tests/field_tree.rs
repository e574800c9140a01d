//! Accuracy of `FastMultipole` against the direct sum (`DirectSum`, paper Eqs. 3, 4, 8) on
//! the scenes of an MR-fluid simulation, plus its invariants and degenerate inputs.
//!
//! Errors (as defined in the `FastMultipole` docs): $e_2 = \|\Delta B\|_2/\|B\|_2$ over all
//! particles, $e_{\max} = \max_i|\Delta B_i|/B_{\rm rms}$, and the same for the forces.
//! The contract tested is $e_2(B)\le\varepsilon$; forces are allowed $10\varepsilon$ (they
//! are summed to the same order, but their far-field part is a second derivative of the
//! expansions, and the calibration shows them up to ~6x the field error in dense bundles);
//! the per-particle maximum is allowed $50\varepsilon$ (a handful of particles near
//! unfavourable cell corners, measured up to ~15x). Scenes have 4000 particles so that the
//! reference direct sum stays fast.

use mrfluid::rng::Rng;
use mrfluid::{glam::DVec3, DirectSum, FastMultipole, FieldOperator, ParameterError};

/// Points of the cube [-1, 1)^3 from the crate's seeded generator.
trait Cube {
    fn cube(&mut self) -> DVec3;
}

impl Cube for Rng {
    fn cube(&mut self) -> DVec3 {
        DVec3::new(self.uniform(), self.uniform(), self.uniform()) * 2.0 - DVec3::ONE
    }
}

/// Sphere diameter \[m\].
const D: f64 = 1e-6;
/// Particles per scene.
const N: usize = 4000;

/// `n` non-overlapping spheres placed at random in a box of `size` (random sequential
/// addition; O(n^2) overlap test, fine at these sizes).
fn random_spheres(n: usize, size: DVec3, rng: &mut Rng) -> Vec<DVec3> {
    let mut pts: Vec<DVec3> = Vec::with_capacity(n);
    while pts.len() < n {
        let p = (rng.cube() + DVec3::ONE) * 0.5 * size;
        if pts.iter().all(|q| (*q - p).length_squared() >= D * D) {
            pts.push(p);
        }
    }
    pts
}

/// Random suspension at volume fraction 0.3 in a cube.
fn suspension(n: usize, rng: &mut Rng) -> Vec<DVec3> {
    let side = (n as f64 * std::f64::consts::PI / 6.0 * D * D * D / 0.3).cbrt();
    random_spheres(n, DVec3::splat(side), rng)
}

/// Touching chains of 25 spheres along z, 3 diameters apart on a square lattice.
fn chains(n: usize) -> Vec<DVec3> {
    let side = ((n / 25) as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|k| {
            let (c, s) = (k / 25, k % 25);
            D * DVec3::new(3.0 * (c % side) as f64, 3.0 * (c / side) as f64, s as f64)
        })
        .collect()
}

/// Dense bundle: touching chains of 20 on a square lattice of spacing D, every other chain
/// shifted by D/2 along z (body-centred tetragonal, neighbours 1.118 D apart).
fn bundle(n: usize) -> Vec<DVec3> {
    let side = ((n / 20) as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|k| {
            let (c, s) = (k / 20, k % 20);
            let (i, j) = (c % side, c / side);
            let shift = if (i + j) % 2 == 0 { 0.0 } else { 0.5 };
            D * DVec3::new(i as f64, j as f64, s as f64 + shift)
        })
        .collect()
}

/// Thin slab: 75 um thick (z), 300 um x 300 um, spheres at random.
fn slab(n: usize, rng: &mut Rng) -> Vec<DVec3> {
    random_spheres(n, DVec3::new(300e-6, 300e-6, 75e-6), rng)
}

/// A suspension cluster and three particles 1e3, ~3e3 and ~1e4 diameters away.
fn outliers(n: usize, rng: &mut Rng) -> Vec<DVec3> {
    let mut p = suspension(n - 3, rng);
    p.push(D * DVec3::new(1e3, 0.0, 0.0));
    p.push(D * DVec3::new(0.0, -3e3, 1e3));
    p.push(D * DVec3::new(-6e3, 6e3, -5e3));
    p
}

/// Moments [A m^2] of nearly saturated spheres along z: magnitude 0.8-1.2 m0, tilt up to
/// ~0.1 rad; or isotropic random directions.
fn moments(n: usize, random_axes: bool, rng: &mut Rng) -> Vec<DVec3> {
    let m0 = 7.1e-13;
    (0..n)
        .map(|_| {
            if random_axes {
                loop {
                    let v = rng.cube();
                    if v.length_squared() <= 1.0 && v.length_squared() > 1e-3 {
                        return m0 * v.normalize();
                    }
                }
            }
            let t = 0.1 * rng.cube();
            m0 * (0.8 + 0.4 * rng.uniform()) * DVec3::new(t.x, t.y, 1.0).normalize()
        })
        .collect()
}

/// (e_2, e_max) of `got` against `reference` (see the module docs).
fn errors(got: &[DVec3], reference: &[DVec3]) -> (f64, f64) {
    let e2: f64 = got
        .iter()
        .zip(reference)
        .map(|(a, b)| (*a - *b).length_squared())
        .sum();
    let n2: f64 = reference.iter().map(|b| b.length_squared()).sum();
    let emax = got
        .iter()
        .zip(reference)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    (
        (e2 / n2).sqrt(),
        emax / (n2 / reference.len() as f64).sqrt(),
    )
}

/// Checks one scene at accuracies 1e-3, 1e-5, 1e-7 against the direct sum; returns the
/// field errors e_2 in that order.
fn check_scene(name: &str, pos: &[DVec3], mom: &[DVec3]) -> [f64; 3] {
    let n = pos.len();
    let (mut b_ref, mut f_ref) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    DirectSum::new().fields_and_forces(pos, mom, &mut b_ref, &mut f_ref);
    let mut out = [0.0; 3];
    for (k, eps) in [1e-3, 1e-5, 1e-7].into_iter().enumerate() {
        let mut fmm = FastMultipole::new(eps).unwrap();
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        fmm.fields_and_forces(pos, mom, &mut b, &mut f);
        let (eb2, ebm) = errors(&b, &b_ref);
        let (ef2, efm) = errors(&f, &f_ref);
        println!(
            "{name:>10} eps {eps:.0e} (p {}): e2(B) {eb2:.2e} emax(B) {ebm:.2e} e2(F) {ef2:.2e} \
             emax(F) {efm:.2e}",
            fmm.order()
        );
        assert!(eb2 <= eps, "{name}: field e2 {eb2:.3e} > {eps:.0e}");
        assert!(
            ebm <= 50.0 * eps,
            "{name}: field emax {ebm:.3e} > 50 x {eps:.0e}"
        );
        assert!(
            ef2 <= 10.0 * eps,
            "{name}: force e2 {ef2:.3e} > 10 x {eps:.0e}"
        );
        assert!(
            efm <= 500.0 * eps,
            "{name}: force emax {efm:.3e} > 500 x {eps:.0e}"
        );
        // Newton's third law: the direct pairs cancel exactly, the far field up to its
        // truncation error, so the net force is at most ~eps of the summed magnitudes.
        let net: DVec3 = f.iter().copied().sum();
        let total: f64 = f.iter().map(|v| v.length()).sum();
        assert!(
            net.length() <= 10.0 * eps * total,
            "{name}: net force {net} vs sum |F| {total:.3e}"
        );
        // a second call at the same positions reuses the tree and gives the same result
        let (mut b2, mut f2) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        fmm.fields_and_forces(pos, mom, &mut b2, &mut f2);
        assert!(!fmm.stats().rebuilt);
        assert_eq!(
            (b2, f2),
            (b, f),
            "{name}: reused tree must be deterministic"
        );
        out[k] = eb2;
    }
    out
}

/// Tighter accuracy must give smaller errors (by at least a factor 10 per two decades
/// requested, well inside the calibrated orders).
fn assert_monotone(name: &str, e: [f64; 3]) {
    assert!(
        e[1] < 0.1 * e[0] && e[2] < 0.1 * e[1],
        "{name}: errors {e:?} not decreasing with accuracy"
    );
}

#[test]
fn suspension_phi_0_3() {
    let mut rng = Rng::new(1);
    let pos = suspension(N, &mut rng);
    let mom = moments(N, false, &mut rng);
    assert_monotone("suspension", check_scene("suspension", &pos, &mom));
}

#[test]
fn suspension_random_moment_directions() {
    let mut rng = Rng::new(2);
    let pos = suspension(N, &mut rng);
    let mom = moments(N, true, &mut rng);
    assert_monotone("random", check_scene("random", &pos, &mom));
}

#[test]
fn touching_chains() {
    let mut rng = Rng::new(3);
    let pos = chains(N);
    let mom = moments(N, false, &mut rng);
    assert_monotone("chains", check_scene("chains", &pos, &mom));
}

#[test]
fn dense_bundle_of_chains() {
    let mut rng = Rng::new(4);
    let pos = bundle(N);
    let mom = moments(N, false, &mut rng);
    assert_monotone("bundle", check_scene("bundle", &pos, &mom));
}

#[test]
fn thin_slab() {
    let mut rng = Rng::new(5);
    let pos = slab(N, &mut rng);
    let mom = moments(N, false, &mut rng);
    assert_monotone("slab", check_scene("slab", &pos, &mom));
}

#[test]
fn cluster_with_distant_outliers() {
    let mut rng = Rng::new(6);
    let pos = outliers(N, &mut rng);
    let mom = moments(N, false, &mut rng);
    assert_monotone("outliers", check_scene("outliers", &pos, &mom));
}

#[test]
fn new_moments_new_positions_and_cache() {
    // Changing the moments at fixed positions reuses the tree; moving a particle rebuilds
    // it; both must agree with a fresh operator to rounding (same tree => same operations).
    let mut rng = Rng::new(7);
    let n = 1500;
    let mut pos = suspension(n, &mut rng);
    let mom1 = moments(n, false, &mut rng);
    let mom2 = moments(n, true, &mut rng);
    let mut fmm = FastMultipole::new(1e-6).unwrap();
    let mut b = vec![DVec3::ZERO; n];
    fmm.fields(&pos, &mom1, &mut b);
    assert!(fmm.stats().rebuilt);
    fmm.fields(&pos, &mom2, &mut b);
    assert!(!fmm.stats().rebuilt);
    let mut fresh = vec![DVec3::ZERO; n];
    FastMultipole::new(1e-6)
        .unwrap()
        .fields(&pos, &mom2, &mut fresh);
    assert_eq!(b, fresh);
    pos[17] += DVec3::new(0.3e-6, 0.0, 0.0);
    fmm.fields(&pos, &mom2, &mut b);
    assert!(fmm.stats().rebuilt);
    let mut direct = vec![DVec3::ZERO; n];
    DirectSum::new().fields(&pos, &mom2, &mut direct);
    let (e2, _) = errors(&b, &direct);
    assert!(e2 <= 1e-6, "after the move: e2 {e2:.2e}");
}

#[test]
fn coincident_particles_do_not_spoil_the_others() {
    // Particles 0..5 all at the same point (and particle 9 duplicated): their mutual pairs
    // are skipped; every field stays finite, and the others match the direct sum over the
    // distinct pairs.
    let mut rng = Rng::new(8);
    let n = 600;
    let mut pos = suspension(n, &mut rng);
    let mom = moments(n, false, &mut rng);
    for k in 1..5 {
        pos[k] = pos[0];
    }
    pos[10] = pos[9];
    let mut fmm = FastMultipole::new(1e-7).unwrap();
    let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    fmm.fields_and_forces(&pos, &mom, &mut b, &mut f);
    assert!(b.iter().chain(&f).all(|v| v.is_finite()));
    let mut worst: f64 = 0.0;
    for i in 11..n {
        let mut bi = DVec3::ZERO;
        for j in 0..n {
            let r = pos[i] - pos[j];
            if r.length_squared() > 0.0 {
                bi += mrfluid::dipole::dipole_field(r, mom[j]);
            }
        }
        worst = worst.max((b[i] - bi).length() / bi.length());
    }
    // relative per-particle error at accuracy 1e-7 (per-particle slack as in the scenes)
    assert!(worst < 5e-6, "worst relative error {worst:.2e}");
    // all coincident: no interactions at all
    let same = vec![DVec3::splat(1e-6); 50];
    let mut b = vec![DVec3::ONE; 50];
    fmm.fields(&same, &mom[..50], &mut b);
    assert!(b.iter().all(|v| *v == DVec3::ZERO));
}

#[test]
fn small_and_degenerate_inputs() {
    let mut fmm = FastMultipole::new(1e-5).unwrap();
    // empty and single particle: zero field, no panic
    fmm.fields(&[], &[], &mut []);
    let mut b = [DVec3::ONE];
    fmm.fields(&[DVec3::ZERO], &[DVec3::Z], &mut b);
    assert_eq!(b[0], DVec3::ZERO);
    // two particles: the pair kernel (summed directly; same formula, rounding only)
    let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2e-6)];
    let mom = [DVec3::new(0.0, 0.0, 1e-13); 2];
    let (mut b, mut f) = ([DVec3::ZERO; 2], [DVec3::ZERO; 2]);
    fmm.fields_and_forces(&pos, &mom, &mut b, &mut f);
    let b1 = mrfluid::dipole::dipole_field(pos[1] - pos[0], mom[0]);
    let f1 = mrfluid::dipole::dipole_force(pos[1] - pos[0], mom[1], mom[0]);
    assert!((b[1] - b1).length() <= 1e-14 * b1.length());
    assert!((f[1] - f1).length() <= 1e-14 * f1.length());
    assert_eq!(f[0], -f[1]);
    // non-finite positions: NaN out, no panic, and the next valid call works again
    let bad = [DVec3::ZERO, DVec3::new(f64::NAN, 0.0, 0.0), DVec3::X];
    let mut b = [DVec3::ZERO; 3];
    fmm.fields(&bad, &[DVec3::Z; 3], &mut b);
    assert!(b.iter().all(|v| v.is_nan()));
    let mut b = [DVec3::ZERO; 2];
    fmm.fields(&pos, &mom, &mut b);
    assert!(b[0].is_finite() && b[0].z > 0.0); // on the axis of the other dipole
}

#[test]
fn parameters_are_validated() {
    for bad in [0.0, -1e-3, 1.0, 2.0, 1e-11, f64::NAN, f64::INFINITY] {
        assert!(
            matches!(
                FastMultipole::new(bad),
                Err(ParameterError::OutOfRange { .. })
            ),
            "{bad} accepted"
        );
    }
    assert!(FastMultipole::with_parameters(0, 0.5, 32).is_err());
    assert!(FastMultipole::with_parameters(1, 0.5, 32).is_err());
    assert!(FastMultipole::with_parameters(25, 0.5, 32).is_err());
    assert!(FastMultipole::with_parameters(8, 0.0, 32).is_err());
    assert!(FastMultipole::with_parameters(8, f64::NAN, 32).is_err());
    assert!(FastMultipole::with_parameters(8, 0.5, 0).is_err());
    // a stricter accuracy never loosens the opening criterion, nor lowers the order at the
    // same opening criterion
    let params: Vec<(f64, usize)> = [0.5, 1e-2, 1e-3, 3e-4, 1e-5, 1e-6, 1e-8, 1e-10]
        .iter()
        .map(|&e| {
            let f = FastMultipole::new(e).unwrap();
            (f.theta(), f.order())
        })
        .collect();
    for w in params.windows(2) {
        assert!(w[1].0 <= w[0].0, "{params:?}");
        if w[1].0 == w[0].0 {
            assert!(w[1].1 >= w[0].1, "{params:?}");
        }
    }
}

#[test]
fn extreme_outlier_stays_finite_and_accurate() {
    // A cluster of 800 and one particle 1e7 diameters away: the depth limit stops the tree
    // before the translation factors could overflow; the result must stay accurate.
    let mut rng = Rng::new(9);
    let mut pos = suspension(800, &mut rng);
    pos.push(D * DVec3::new(1e7, -3e6, 2e6));
    let mom = moments(pos.len(), false, &mut rng);
    let n = pos.len();
    let (mut b_ref, mut f_ref) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    DirectSum::new().fields_and_forces(&pos, &mom, &mut b_ref, &mut f_ref);
    let mut fmm = FastMultipole::new(1e-7).unwrap();
    let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    fmm.fields_and_forces(&pos, &mom, &mut b, &mut f);
    assert!(b.iter().chain(&f).all(|v| v.is_finite()));
    let (eb2, _) = errors(&b, &b_ref);
    let (ef2, _) = errors(&f, &f_ref);
    assert!(
        eb2 <= 1e-7 && ef2 <= 1e-6,
        "e2(B) {eb2:.2e}, e2(F) {ef2:.2e}"
    );
    // the lone particle's field (from the far cluster) to the same relative accuracy
    let (lb, lr) = (b[n - 1], b_ref[n - 1]);
    assert!((lb - lr).length() <= 1e-6 * lr.length(), "{lb} vs {lr}");
}

/// With the `rayon` feature, `FastMultipole::with_threads` runs the far-field passes and
/// the near-field sums side by side; the results must equal the serial ones bit for bit
/// (each buffer written by one task, in the serial order), for every thread setting, for
/// fields and forces, on a first call (tree built) and on calls reusing the tree with new
/// moments. Tolerance: none (`==` on `f64`). Run inside a 4-thread pool so that the tasks
/// really run concurrently even on a smaller machine; `0` means "the pool's threads".
#[cfg(feature = "rayon")]
#[test]
fn threads_give_bitwise_identical_results() {
    let mut rng = Rng::new(0x5eed);
    let scenes = [
        ("suspension", suspension(3000, &mut rng), 1e-5),
        ("bundle", bundle(3000), 1e-7),
        ("outliers", outliers(3000, &mut rng), 1e-3),
    ];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(4)
        .build()
        .expect("thread pool");
    for (name, pos, eps) in &scenes {
        let n = pos.len();
        let moms = [moments(n, false, &mut rng), moments(n, true, &mut rng)];
        let run = |threads: usize| {
            pool.install(|| {
                let mut fmm = FastMultipole::new(*eps).unwrap().with_threads(threads);
                let mut out = Vec::new();
                for mom in &moms {
                    let mut b = vec![DVec3::ZERO; n];
                    fmm.fields(pos, mom, &mut b);
                    let (mut bf, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
                    fmm.fields_and_forces(pos, mom, &mut bf, &mut f);
                    out.push((b, bf, f));
                }
                out
            })
        };
        let serial = run(1);
        // the comparison is not vacuous: finite, non-zero fields and forces
        for (b, bf, f) in &serial {
            assert!(b.iter().chain(bf).chain(f).all(|v| v.is_finite()), "{name}");
            assert!(b.iter().all(|v| v.length() > 0.0), "{name}");
            assert!(f.iter().any(|v| v.length() > 0.0), "{name}");
            assert_eq!(b, bf, "{name}: fields alone vs with forces");
        }
        for threads in [2, 3, 4, 0] {
            let par = run(threads);
            for (k, (s, p)) in serial.iter().zip(&par).enumerate() {
                assert!(s.0 == p.0, "{name}, {threads} threads, moments {k}: fields");
                assert!(
                    s.1 == p.1,
                    "{name}, {threads} threads, moments {k}: fields (F)"
                );
                assert!(s.2 == p.2, "{name}, {threads} threads, moments {k}: forces");
            }
        }
    }
}
