//! The direct dipole sums of `DirectSum`: every vectorised kernel against the scalar
//! reference (paper Eqs. 3-4 and 7-8), against independent sums of the pure pair kernels,
//! Newton's third law, serial against parallel, and scratch reuse.
//!
//! # How errors are measured
//! Per particle, `rel_i = |B_i - B_ref,i| / max(|B_ref,i|, s)` with `s` the RMS of
//! `|B_ref|` over the particles. Dividing by `|B_ref,i|` alone would be unfair where the
//! sum cancels (a particle whose neighbours' fields nearly cancel has a tiny `|B_i|` but
//! rounding errors of the size of the individual terms); the floor `s` measures those
//! errors against the typical field instead. When the configuration contains
//! near-coincident pairs, `s` is dominated by their huge mutual fields and would make the
//! floor meaningless for everyone else, so those tests use the per-particle scale of the
//! standard summation error bound instead: `S_i = sum_j |B_ij|`, `rel_i = |dB_i| / S_i`
//! (`S_i >= |B_i|`, equal without cancellation).
//!
//! Tolerance 1e-14 throughout: each pair term is evaluated to a few ulp (1 ulp = 1.1e-16
//! relative) and the reference sums run sequentially over up to a few hundred terms, so
//! observed errors are a few 1e-16 to 1e-15; 1e-14 leaves a margin of about ten while still
//! catching any wrong term (a single dropped or mis-scaled pair shows up at 1e-3 or more).

use mrfluid::dipole::{dipole_field, dipole_force};
use mrfluid::field::{FieldError, Kernel};
use mrfluid::glam::DVec3;
use mrfluid::rng::Rng;
use mrfluid::{DirectSum, FieldOperator};

const TOL: f64 = 1e-14;
/// Typical particle spacing \[m\] (micron-sized iron spheres).
const SPACING: f64 = 2e-6;
/// Typical moment [A m^2]: a saturated 1 um sphere, mu0 Ms = 1.709 T.
const MOMENT: f64 = 7e-13;

/// Points of the cube [-1, 1)^3 from the crate's seeded generator, so every run sees the
/// same inputs.
trait Cube {
    fn cube(&mut self) -> DVec3;
}

impl Cube for Rng {
    fn cube(&mut self) -> DVec3 {
        DVec3::new(self.uniform(), self.uniform(), self.uniform()) * 2.0 - DVec3::ONE
    }
}

/// `n` particles uniform in a cube with about `SPACING` between neighbours, moments of
/// random direction and magnitude in [0.2, 1] `MOMENT`.
fn uniform_scene(n: usize, seed: u64) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut rng = Rng::new(seed);
    let half = 0.5 * SPACING * (n as f64).cbrt();
    let pos = (0..n).map(|_| half * rng.cube()).collect();
    let mom = (0..n)
        .map(|_| MOMENT * (0.2 + 0.8 * rng.uniform()) * rng.unit_vector())
        .collect();
    (pos, mom)
}

/// A uniform scene of `n` particles in which particles 1, 3, 5 sit at 1e-6 `SPACING` from
/// particles 0, 2, 4 and particles n-1, n-2, n-3 are 1e6 `SPACING` away from the rest.
fn extreme_scene(n: usize, seed: u64) -> (Vec<DVec3>, Vec<DVec3>) {
    let (mut pos, mom) = uniform_scene(n, seed);
    let mut rng = Rng::new(seed ^ 0xDEAD_BEEF);
    for k in [1, 3, 5] {
        pos[k] = pos[k - 1] + 1e-6 * SPACING * rng.unit_vector();
    }
    for k in [n - 1, n - 2, n - 3] {
        pos[k] = 1e6 * SPACING * rng.unit_vector();
    }
    (pos, mom)
}

/// The vectorised kernels this CPU can run.
fn fast_kernels() -> Vec<Kernel> {
    [Kernel::Portable, Kernel::Avx2, Kernel::Avx512]
        .into_iter()
        .filter(|k| k.is_available())
        .collect()
}

fn op(kernel: Kernel) -> DirectSum {
    DirectSum::with_kernel(kernel).expect("only available kernels are requested")
}

fn eval_fields(op: &mut DirectSum, pos: &[DVec3], mom: &[DVec3]) -> Vec<DVec3> {
    // garbage in the buffer: the operator must overwrite, not accumulate
    let mut b = vec![DVec3::splat(1e3); pos.len()];
    op.fields(pos, mom, &mut b);
    b
}

fn eval_both(op: &mut DirectSum, pos: &[DVec3], mom: &[DVec3]) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut b = vec![DVec3::splat(-7.0); pos.len()];
    let mut f = vec![DVec3::splat(3.0); pos.len()];
    op.fields_and_forces(pos, mom, &mut b, &mut f);
    (b, f)
}

fn rms(v: &[DVec3]) -> f64 {
    (v.iter().map(|x| x.length_squared()).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// max_i |a_i - b_i| / max(|b_i|, RMS of |b|).
fn max_rel_rms(a: &[DVec3], b: &[DVec3]) -> f64 {
    let s = rms(b);
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length() / y.length().max(s))
        .fold(0.0, f64::max)
}

/// max_i |a_i - b_i| / scale_i.
fn max_rel_scaled(a: &[DVec3], b: &[DVec3], scale: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(scale)
        .map(|((x, y), s)| (*x - *y).length() / s)
        .fold(0.0, f64::max)
}

/// Field sum by the pure kernel `dipole_field`, per target in reverse source order with
/// Neumaier compensation (so it is accurate to about one rounding of the result and shares
/// no summation order with the operators), and the scale `S_i = sum_j |B_ij|`.
fn pure_fields(pos: &[DVec3], mom: &[DVec3]) -> (Vec<DVec3>, Vec<f64>) {
    let n = pos.len();
    (0..n)
        .map(|i| {
            let terms: Vec<DVec3> = (0..n)
                .rev()
                .filter(|&j| j != i)
                .map(|j| dipole_field(pos[i] - pos[j], mom[j]))
                .collect();
            (
                compensated(&terms),
                terms.iter().map(|t| t.length()).sum::<f64>(),
            )
        })
        .unzip()
}

/// As [`pure_fields`] for the force `dipole_force` (Eq. 3 summed by Eq. 4).
fn pure_forces(pos: &[DVec3], mom: &[DVec3]) -> (Vec<DVec3>, Vec<f64>) {
    let n = pos.len();
    (0..n)
        .map(|i| {
            let terms: Vec<DVec3> = (0..n)
                .rev()
                .filter(|&j| j != i)
                .map(|j| dipole_force(pos[i] - pos[j], mom[i], mom[j]))
                .collect();
            (
                compensated(&terms),
                terms.iter().map(|t| t.length()).sum::<f64>(),
            )
        })
        .unzip()
}

/// Neumaier-compensated sum, componentwise.
fn compensated(terms: &[DVec3]) -> DVec3 {
    let mut out = [0.0; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let (mut s, mut comp) = (0.0f64, 0.0f64);
        for t in terms {
            let x = t[c];
            let u = s + x;
            comp += if s.abs() >= x.abs() {
                (s - u) + x
            } else {
                (x - u) + s
            };
            s = u;
        }
        *o = s + comp;
    }
    DVec3::from_array(out)
}

/// Sizes around and between the vector widths 4 and 8 (tails), and one larger.
const SIZES: [usize; 12] = [1, 2, 3, 4, 5, 7, 8, 9, 13, 16, 17, 203];

#[test]
fn vector_kernels_match_scalar_reference_uniform() {
    for &n in &SIZES {
        let (pos, mom) = uniform_scene(n, 17 + n as u64);
        let b_ref = eval_fields(&mut DirectSum::scalar(), &pos, &mom);
        let (b_ref2, f_ref) = eval_both(&mut DirectSum::scalar(), &pos, &mom);
        assert_eq!(
            b_ref, b_ref2,
            "the scalar reference's two paths share the field code"
        );
        for k in fast_kernels() {
            let b = eval_fields(&mut op(k), &pos, &mom);
            let (b2, f) = eval_both(&mut op(k), &pos, &mom);
            let (eb, eb2, ef) = (
                max_rel_rms(&b, &b_ref),
                max_rel_rms(&b2, &b_ref),
                max_rel_rms(&f, &f_ref),
            );
            eprintln!(
                "n = {n:3} {k:8}: field {eb:.1e}, field (with forces) {eb2:.1e}, force {ef:.1e}"
            );
            assert!(
                eb <= TOL && eb2 <= TOL && ef <= TOL,
                "{k}, n = {n}: {eb} {eb2} {ef}"
            );
            if n == 1 {
                assert_eq!(b[0], DVec3::ZERO, "a lone dipole feels no dipolar field");
                assert_eq!(f[0], DVec3::ZERO);
            }
        }
    }
}

#[test]
fn vector_kernels_match_scalar_reference_extreme_separations() {
    // r ~ 1e-6 and 1e6 times the spacing: fields span ~36 orders of magnitude.
    for n in [11, 203] {
        let (pos, mom) = extreme_scene(n, 99 + n as u64);
        let (_, sb) = pure_fields(&pos, &mom);
        let (_, sf) = pure_forces(&pos, &mom);
        let b_ref = eval_fields(&mut DirectSum::scalar(), &pos, &mom);
        let (_, f_ref) = eval_both(&mut DirectSum::scalar(), &pos, &mom);
        assert!(b_ref.iter().chain(&f_ref).all(|v| v.is_finite()));
        for k in fast_kernels() {
            let b = eval_fields(&mut op(k), &pos, &mom);
            let (b2, f) = eval_both(&mut op(k), &pos, &mom);
            let (eb, eb2, ef) = (
                max_rel_scaled(&b, &b_ref, &sb),
                max_rel_scaled(&b2, &b_ref, &sb),
                max_rel_scaled(&f, &f_ref, &sf),
            );
            eprintln!("extreme n = {n:3} {k:8}: field {eb:.1e} / {eb2:.1e}, force {ef:.1e}");
            assert!(
                eb <= TOL && eb2 <= TOL && ef <= TOL,
                "{k}, n = {n}: {eb} {eb2} {ef}"
            );
        }
    }
}

#[test]
fn fields_and_forces_equal_sums_of_the_pure_pair_kernels() {
    // The pure kernels `dipole_field` (Eq. 8) and `dipole_force` (Eq. 3), summed per target
    // in another order with compensation: an independent computation. Same tolerance.
    for n in [9, 203] {
        for (pos, mom) in [
            uniform_scene(n, 5 + n as u64),
            extreme_scene(n, 6 + n as u64),
        ] {
            let (b_pure, sb) = pure_fields(&pos, &mom);
            let (f_pure, sf) = pure_forces(&pos, &mom);
            let mut kernels = fast_kernels();
            kernels.push(Kernel::Scalar);
            for k in kernels {
                let (b, f) = eval_both(&mut op(k), &pos, &mom);
                let (eb, ef) = (
                    max_rel_scaled(&b, &b_pure, &sb),
                    max_rel_scaled(&f, &f_pure, &sf),
                );
                assert!(eb <= TOL && ef <= TOL, "{k}, n = {n}: {eb} {ef}");
            }
        }
    }
}

#[test]
fn forces_sum_to_zero() {
    // Newton's third law, F_ji = -F_ij (Eq. 3 is odd in r_ij). The vector kernels evaluate
    // F_ij and F_ji separately, so the total vanishes only to rounding: each F_i carries an
    // error of at most a few ulp times S_i = sum_j |F_ij| plus its summation error, and the
    // n forces are summed once more, so |sum_i F_i| <= (n + 10) eps sum_i S_i is a safe
    // worst-case bound (observed values are far below it).
    for n in [17, 203] {
        for (pos, mom) in [
            uniform_scene(n, 41 + n as u64),
            extreme_scene(n, 42 + n as u64),
        ] {
            let (_, sf) = pure_forces(&pos, &mom);
            let scale: f64 = sf.iter().sum();
            let mut kernels = fast_kernels();
            kernels.push(Kernel::Scalar);
            for k in kernels {
                let (_, f) = eval_both(&mut op(k), &pos, &mom);
                let total: DVec3 = f.iter().sum();
                let bound = (n as f64 + 10.0) * f64::EPSILON * scale;
                assert!(
                    total.length() <= bound,
                    "{k}, n = {n}: |sum F| = {total}, bound {bound}"
                );
                // and the forces are not trivially zero
                assert!(f.iter().map(|x| x.length()).sum::<f64>() > 1e-3 * scale);
            }
        }
    }
}

#[test]
fn field_at_points_matches_direct_evaluation() {
    // Probe points off the dipoles: compare with the compensated pure-kernel sum, with the
    // RMS-floored relative error (no near-coincident points here).
    let (pos, mom) = uniform_scene(101, 7);
    let mut rng = Rng::new(8);
    let points: Vec<DVec3> = (0..37).map(|_| 3.0 * SPACING * rng.cube()).collect();
    let exact: Vec<DVec3> = points
        .iter()
        .map(|p| {
            let terms: Vec<DVec3> = pos
                .iter()
                .zip(&mom)
                .map(|(r, m)| dipole_field(*p - *r, *m))
                .collect();
            compensated(&terms)
        })
        .collect();
    let mut kernels = fast_kernels();
    kernels.push(Kernel::Scalar);
    for k in kernels {
        let mut out = vec![DVec3::splat(5.0); points.len()];
        op(k).field_at_points(&pos, &mom, &points, &mut out);
        let e = max_rel_rms(&out, &exact);
        assert!(e <= TOL, "{k}: {e}");
        // a point on a dipole gives a non-finite value (documented on the trait)
        let mut on = [DVec3::ZERO];
        op(k).field_at_points(&pos, &mom, &pos[3..4], &mut on);
        assert!(!on[0].is_finite(), "{k}: {}", on[0]);
    }
}

#[test]
fn scratch_reuse_across_particle_counts() {
    // One operator called with growing and shrinking N must give what a fresh one gives
    // (bitwise: same kernel, same inputs, same order).
    for k in fast_kernels() {
        let mut reused = op(k);
        for n in [203, 5, 64, 0, 1, 17, 203] {
            let (pos, mom) = uniform_scene(n, 1000 + n as u64);
            let b = eval_fields(&mut reused, &pos, &mom);
            let (b2, f) = eval_both(&mut reused, &pos, &mom);
            let (b3, f3) = eval_both(&mut op(k), &pos, &mom);
            assert_eq!(b, eval_fields(&mut op(k), &pos, &mom), "{k}, n = {n}");
            assert_eq!((b2, f), (b3, f3), "{k}, n = {n}");
        }
    }
}

#[test]
fn kernel_selection_and_errors() {
    assert_eq!(DirectSum::new().kernel(), Kernel::best());
    assert_eq!(DirectSum::default().kernel(), Kernel::best());
    assert_eq!(DirectSum::scalar().kernel(), Kernel::Scalar);
    // the best kernel is the widest available one
    if Kernel::Avx512.is_available() {
        assert_eq!(Kernel::best(), Kernel::Avx512);
    } else if Kernel::Avx2.is_available() {
        assert_eq!(Kernel::best(), Kernel::Avx2);
    } else {
        assert_eq!(Kernel::best(), Kernel::Portable);
    }
    for k in [
        Kernel::Scalar,
        Kernel::Portable,
        Kernel::Avx2,
        Kernel::Avx512,
    ] {
        match DirectSum::with_kernel(k) {
            Ok(op) => {
                assert!(k.is_available());
                assert_eq!(op.kernel(), k);
            }
            Err(e) => {
                assert!(!k.is_available());
                assert_eq!(
                    e,
                    FieldError::KernelUnavailable {
                        requested: k,
                        best: Kernel::best()
                    }
                );
                assert!(e.to_string().contains(k.name()));
            }
        }
    }
}

#[test]
fn coincident_particles_contribute_nothing_in_every_kernel() {
    // The crate's one rule for coincident particles (`field::pair`, the same as the
    // multipole method's in tests/field_tree.rs): a pair of distinct particles at zero
    // separation is dropped like the self pair. Expected values: the scalar pair functions
    // of `mrfluid::dipole` summed here over the pairs with r > 0 (an independent loop).
    // Tolerance 1e-14 relative to the field scale: the kernels' stated agreement with the
    // scalar reference (module docs), on a scene without near-coincident pairs.
    let (mut pos, mom) = uniform_scene(12, 3);
    pos[7] = pos[2];
    let mut expected = vec![DVec3::ZERO; pos.len()];
    let mut expected_f = vec![DVec3::ZERO; pos.len()];
    for i in 0..pos.len() {
        for j in 0..pos.len() {
            let r = pos[i] - pos[j];
            if r.length_squared() > 0.0 {
                expected[i] += dipole_field(r, mom[j]);
                expected_f[i] += dipole_force(r, mom[i], mom[j]);
            }
        }
    }
    let scale_b = expected.iter().map(|b| b.length()).fold(0.0, f64::max);
    let scale_f = expected_f.iter().map(|f| f.length()).fold(0.0, f64::max);
    let mut kernels = fast_kernels();
    kernels.push(Kernel::Scalar);
    for k in kernels {
        let b = eval_fields(&mut op(k), &pos, &mom);
        let (mut b2, mut f2) = (vec![DVec3::ZERO; pos.len()], vec![DVec3::ZERO; pos.len()]);
        op(k).fields_and_forces(&pos, &mom, &mut b2, &mut f2);
        for i in 0..pos.len() {
            assert!(
                (b[i] - expected[i]).length() <= 1e-14 * scale_b,
                "{k} field {i}"
            );
            assert!(
                (b2[i] - expected[i]).length() <= 1e-14 * scale_b,
                "{k} field+force {i}"
            );
            assert!(
                (f2[i] - expected_f[i]).length() <= 1e-14 * scale_f,
                "{k} force {i}"
            );
        }
    }
}

#[cfg(feature = "rayon")]
#[test]
fn serial_equals_parallel_for_any_thread_count() {
    // Each target's sum runs in a fixed order whatever the split, so results are bitwise
    // equal (stronger than the 1e-14 asked for) and identical from run to run. A 4-thread
    // pool makes the parts really run concurrently on this 2-core machine too.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(4)
        .build()
        .expect("a 4-thread pool");
    for n in [3, 203] {
        let (pos, mom) = if n < 11 {
            uniform_scene(n, 77)
        } else {
            extreme_scene(n, 77)
        };
        let points: Vec<DVec3> = pos
            .iter()
            .map(|p| *p + DVec3::splat(0.3 * SPACING))
            .collect();
        for k in fast_kernels() {
            let mut serial = op(k);
            let b1 = eval_fields(&mut serial, &pos, &mom);
            let bf1 = eval_both(&mut serial, &pos, &mom);
            let mut p1 = vec![DVec3::ZERO; points.len()];
            serial.field_at_points(&pos, &mom, &points, &mut p1);
            for threads in [0, 1, 2, 3, 4] {
                let mut par = op(k).with_threads(threads);
                assert_eq!(par.threads(), threads);
                for _run in 0..2 {
                    let (b, bf, p) = pool.install(|| {
                        let b = eval_fields(&mut par, &pos, &mom);
                        let bf = eval_both(&mut par, &pos, &mom);
                        let mut p = vec![DVec3::ZERO; points.len()];
                        par.field_at_points(&pos, &mom, &points, &mut p);
                        (b, bf, p)
                    });
                    assert_eq!(b, b1, "{k}, n = {n}, threads = {threads}");
                    assert_eq!(bf, bf1, "{k}, n = {n}, threads = {threads}");
                    assert_eq!(p, p1, "{k}, n = {n}, threads = {threads}");
                }
            }
        }
    }
}
