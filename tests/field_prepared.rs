//! The fast multipole operator prepared once per geometry (`FastMultipole`, paper Eqs. 3, 4,
//! 8; open boundary): the first evaluation after a position change stores the inverse
//! distances of its directly summed pairs, the following ones (the iterations of a
//! self-consistent solve) read them. The stored values are the bits the direct sums compute,
//! so the prepared operator must equal the unprepared one (memory budget 0) bit for bit, on
//! every scene of `tests/field_tree.rs`, for fields and forces; the cache must be rebuilt on
//! any change of a position, down to one unit in the last place; and the thread count must
//! not change a bit. Tolerances: none (`==` on `f64`), except the one comparison with the
//! direct sum, which uses the accuracy contract $e_2\le\varepsilon$.

use mrfluid::rng::Rng;
use mrfluid::{glam::DVec3, DirectSum, FastMultipole, FieldOperator};

/// Sphere diameter \[m\].
const D: f64 = 1e-6;
/// A memory budget \[bytes\] that holds the prepared data of every scene here (the
/// default is 0: nothing prepared).
const BUDGET: usize = 1 << 30;

fn cube(rng: &mut Rng) -> DVec3 {
    DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 2.0 - DVec3::ONE
}

/// `n` non-overlapping spheres at random in a box of `size` (random sequential addition).
fn random_spheres(n: usize, size: DVec3, rng: &mut Rng) -> Vec<DVec3> {
    let mut pts: Vec<DVec3> = Vec::with_capacity(n);
    while pts.len() < n {
        let p = (cube(rng) + DVec3::ONE) * 0.5 * size;
        if pts.iter().all(|q| (*q - p).length_squared() >= D * D) {
            pts.push(p);
        }
    }
    pts
}

/// The scenes of `tests/field_tree.rs`: random suspension (phi = 0.3), touching chains, a
/// dense body-centred bundle, a thin slab and a cluster with far outliers.
fn scenes(n: usize, rng: &mut Rng) -> Vec<(&'static str, Vec<DVec3>)> {
    let side = (n as f64 * std::f64::consts::PI / 6.0 * D * D * D / 0.3).cbrt();
    let suspension = random_spheres(n, DVec3::splat(side), rng);
    let lattice = |per: usize, pitch: f64, shift: bool| -> Vec<DVec3> {
        let s = ((n / per) as f64).sqrt().ceil() as usize;
        (0..n)
            .map(|k| {
                let (c, z) = (k / per, k % per);
                let (i, j) = (c % s, c / s);
                let dz = if shift && (i + j) % 2 == 1 { 0.5 } else { 0.0 };
                D * DVec3::new(pitch * i as f64, pitch * j as f64, z as f64 + dz)
            })
            .collect()
    };
    let mut outliers = random_spheres(n - 3, DVec3::splat(side), rng);
    outliers.push(D * DVec3::new(1e3, 0.0, 0.0));
    outliers.push(D * DVec3::new(0.0, -3e3, 1e3));
    outliers.push(D * DVec3::new(-6e3, 6e3, -5e3));
    vec![
        ("suspension", suspension),
        ("chains", lattice(25, 3.0, false)),
        ("bundle", lattice(20, 1.0, true)),
        (
            "slab",
            random_spheres(n, DVec3::new(150e-6, 150e-6, 40e-6), rng),
        ),
        ("outliers", outliers),
    ]
}

/// Moments \[A m^2\] along z with +-20 % magnitude and a tilt up to ~0.1 rad.
fn moments(n: usize, rng: &mut Rng) -> Vec<DVec3> {
    (0..n)
        .map(|_| {
            let t = 0.1 * cube(rng);
            7.1e-13 * (0.8 + 0.4 * rng.uniform()) * DVec3::new(t.x, t.y, 1.0).normalize()
        })
        .collect()
}

/// Fields alone, then fields and forces, for each moment set in turn (as in a solve).
fn run(fmm: &mut FastMultipole, pos: &[DVec3], moms: &[Vec<DVec3>]) -> Vec<[Vec<DVec3>; 3]> {
    let n = pos.len();
    moms.iter()
        .map(|mom| {
            let mut b = vec![DVec3::ZERO; n];
            fmm.fields(pos, mom, &mut b);
            let (mut bf, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            fmm.fields_and_forces(pos, mom, &mut bf, &mut f);
            [b, bf, f]
        })
        .collect()
}

#[test]
fn prepared_equals_unprepared_bitwise_on_every_scene() {
    let mut rng = Rng::new(0xfeed);
    for (name, pos) in scenes(2500, &mut rng) {
        let n = pos.len();
        let moms = [moments(n, &mut rng), moments(n, &mut rng)];
        for eps in [1e-3, 1e-5, 1e-7] {
            let mut plain = FastMultipole::new(eps).unwrap().with_memory_budget(0);
            let mut prepared = FastMultipole::new(eps).unwrap().with_memory_budget(BUDGET);
            let a = run(&mut plain, &pos, &moms);
            assert_eq!(plain.stats().prepared_bytes, 0, "{name}: budget 0");
            let b = run(&mut prepared, &pos, &moms);
            let st = prepared.stats();
            // the cache exists and was read (the last calls reused the tree)
            assert_eq!(st.prepared_bytes, 8 * st.direct_pairs, "{name} {eps}");
            assert!(st.direct_pairs > 0 && !st.rebuilt, "{name} {eps}");
            for (k, (x, y)) in a.iter().zip(&b).enumerate() {
                assert!(x[0].iter().all(|v| v.is_finite() && v.length() > 0.0));
                assert!(x[2].iter().any(|v| v.length() > 0.0));
                assert!(x[0] == y[0], "{name} {eps} call {k}: fields");
                assert!(x[1] == y[1], "{name} {eps} call {k}: fields with forces");
                assert!(x[2] == y[2], "{name} {eps} call {k}: forces");
            }
        }
    }
}

/// The prepared path against the direct sum: $e_2(B)\le\varepsilon$ (the contract) and
/// $e_2(F)\le 10\varepsilon$ (as in `tests/field_tree.rs`), on the calls that read the
/// prepared data.
#[test]
fn prepared_meets_the_accuracy_contract() {
    let mut rng = Rng::new(7);
    let (_, pos) = scenes(3000, &mut rng).swap_remove(2); // the bundle, the hardest scene
    let n = pos.len();
    let mom = moments(n, &mut rng);
    let (mut b_ref, mut f_ref) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    DirectSum::new().fields_and_forces(&pos, &mom, &mut b_ref, &mut f_ref);
    let e2 = |got: &[DVec3], r: &[DVec3]| {
        let num: f64 = got
            .iter()
            .zip(r)
            .map(|(a, b)| (*a - *b).length_squared())
            .sum();
        let den: f64 = r.iter().map(|b| b.length_squared()).sum();
        (num / den).sqrt()
    };
    for eps in [1e-3, 1e-5, 1e-7] {
        let mut fmm = FastMultipole::new(eps).unwrap().with_memory_budget(BUDGET);
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        fmm.fields(&pos, &mom, &mut b); // fills the prepared data
        fmm.fields_and_forces(&pos, &mom, &mut b, &mut f); // reads them
        assert!(fmm.stats().prepared_bytes > 0 && !fmm.stats().rebuilt);
        let (eb, ef) = (e2(&b, &b_ref), e2(&f, &f_ref));
        assert!(
            eb <= eps && ef <= 10.0 * eps,
            "{eps}: e2(B) {eb:.2e}, e2(F) {ef:.2e}"
        );
    }
}

/// Moving one particle by 1e-15 m, or by one unit in the last place of one coordinate,
/// rebuilds the tree and the prepared data, and the result equals a fresh operator's.
#[test]
fn any_position_change_rebuilds_the_prepared_data() {
    let mut rng = Rng::new(3);
    let (_, pos) = scenes(2000, &mut rng).swap_remove(0);
    let n = pos.len();
    let mom = moments(n, &mut rng);
    let mut fmm = FastMultipole::new(1e-5).unwrap().with_memory_budget(BUDGET);
    let mut b = vec![DVec3::ZERO; n];
    fmm.fields(&pos, &mom, &mut b);
    fmm.fields(&pos, &mom, &mut b);
    assert!(!fmm.stats().rebuilt && fmm.stats().prepared_bytes > 0);
    let moves: [fn(DVec3) -> DVec3; 2] = [
        |p| p + DVec3::new(1e-15, 0.0, 0.0),
        |p| DVec3::new(p.x, f64::from_bits(p.y.to_bits() + 1), p.z),
    ];
    for (k, mv) in moves.into_iter().enumerate() {
        let mut moved = pos.clone();
        moved[n / 2] = mv(moved[n / 2]);
        assert_ne!(moved[n / 2], pos[n / 2], "move {k} is representable");
        let mut b_moved = vec![DVec3::ZERO; n];
        fmm.fields(&moved, &mom, &mut b_moved);
        assert!(fmm.stats().rebuilt, "move {k}: rebuilt");
        let mut fresh = FastMultipole::new(1e-5).unwrap();
        let mut b_fresh = vec![DVec3::ZERO; n];
        fresh.fields(&moved, &mom, &mut b_fresh);
        assert!(b_moved == b_fresh, "move {k}: first call after the move");
        // the next call reads the data prepared for the moved particle
        fmm.fields(&moved, &mom, &mut b_moved);
        assert!(!fmm.stats().rebuilt && fmm.stats().prepared_bytes > 0);
        fresh.fields(&moved, &mom, &mut b_fresh);
        assert!(b_moved == b_fresh, "move {k}: prepared call after the move");
        // and back: the original positions give the original fields again
        fmm.fields(&pos, &mom, &mut b_moved);
        assert!(fmm.stats().rebuilt && b_moved == b, "move {k}: moved back");
    }
}

/// A budget below the prepared data's size turns the preparation off (nothing stored) with
/// the same results, and so does the default (0).
#[test]
fn memory_budget_is_respected() {
    let mut rng = Rng::new(11);
    let (_, pos) = scenes(2000, &mut rng).swap_remove(1);
    let n = pos.len();
    let moms = [moments(n, &mut rng), moments(n, &mut rng)];
    let mut default = FastMultipole::new(1e-5).unwrap();
    assert_eq!(default.memory_budget(), 0);
    let d = run(&mut default, &pos, &moms);
    assert_eq!(default.stats().prepared_bytes, 0);
    let mut full = FastMultipole::new(1e-5).unwrap().with_memory_budget(BUDGET);
    let a = run(&mut full, &pos, &moms);
    let need = full.stats().prepared_bytes;
    assert!(need > 0);
    let mut small = FastMultipole::new(1e-5)
        .unwrap()
        .with_memory_budget(need - 1);
    let b = run(&mut small, &pos, &moms);
    assert_eq!(small.stats().prepared_bytes, 0);
    // the operator holds the prepared data on top of everything else
    assert!(full.memory_bytes() >= small.memory_bytes() + need);
    let mut exact = FastMultipole::new(1e-5).unwrap().with_memory_budget(need);
    let c = run(&mut exact, &pos, &moms);
    assert_eq!(exact.stats().prepared_bytes, need);
    assert!(a == b && a == c && a == d);
}

/// Thread counts 1, 2 and 4 (inside a 4-thread pool, so that the tasks really overlap),
/// with and without the prepared data, with fused or unfused translations: bitwise
/// identical fields and forces.
#[cfg(feature = "rayon")]
#[test]
fn thread_counts_agree_bitwise_with_and_without_preparation() {
    let mut rng = Rng::new(0xabc);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(4)
        .build()
        .expect("thread pool");
    for (name, pos) in scenes(3000, &mut rng).into_iter().step_by(2) {
        let n = pos.len();
        let moms = [moments(n, &mut rng), moments(n, &mut rng)];
        let go = |threads: usize, budget: usize, fused: bool| {
            pool.install(|| {
                let mut fmm = FastMultipole::new(1e-6)
                    .unwrap()
                    .with_threads(threads)
                    .with_memory_budget(budget)
                    .with_fused_translations(fused);
                run(&mut fmm, &pos, &moms)
            })
        };
        // fused translations (FMA where the CPU has it) round differently, so each
        // setting of `fused` has its own reference
        for fused in [false, true] {
            let reference = go(1, 0, fused);
            for threads in [1, 2, 4] {
                for budget in [0, BUDGET] {
                    assert!(
                        go(threads, budget, fused) == reference,
                        "{name}: {threads} threads, budget {budget}, fused {fused}"
                    );
                }
            }
        }
    }
}
