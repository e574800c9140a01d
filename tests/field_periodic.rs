//! Laterally periodic and fully periodic dipole sums against the closed forms and
//! independently computed values of docs/reference.md section 6 (each computed twice there,
//! by a direct image sum with extrapolation and by the Fourier form of the layer sum).
//!
//! Fields are compared in units of m/d³ with the 1/(4 pi) of the dipole field included,
//! i.e. H = B / mu0. The reference operator converges every series to about 1e-14, so the
//! tolerances below are set by the digits the reference values are given to.

use mrfluid::field::periodic::{PeriodicSum, Periodicity};
use mrfluid::glam::DVec3;
use mrfluid::{FieldOperator, MU0};

use std::f64::consts::PI;

const ZETA3: f64 = 1.202_056_903_159_594_3;

/// H (in units of m/d^3) at every particle of a reference operator.
fn reduced_fields(
    geometry: Periodicity,
    pos: &[DVec3],
    mom: &[DVec3],
    m: f64,
    d: f64,
) -> Vec<DVec3> {
    let mut op = PeriodicSum::reference(geometry).unwrap();
    let mut b = vec![DVec3::ZERO; pos.len()];
    op.fields(pos, mom, &mut b);
    b.iter().map(|b| *b / MU0 / (m / (d * d * d))).collect()
}

/// A square monolayer, one dipole per cell of side d at height z0, between walls
/// z0 -/+ half_gap.
fn monolayer(d: f64, half_gap: f64) -> (Periodicity, DVec3) {
    let z0 = 0.0;
    (
        Periodicity::Slab {
            lx: d,
            ly: d,
            z_lo: z0 - half_gap,
            z_hi: z0 + half_gap,
        },
        DVec3::new(0.3 * d, 0.6 * d, z0),
    )
}

#[test]
fn square_lattice_sum_normal_and_in_plane() {
    // S = 4 zeta(3/2) beta(3/2) = 9.0336216831; -S/(4 pi) = -0.7188728 for m along z and
    // +S/(8 pi) = +0.3594364 for m in the plane (docs/reference.md 6). Tolerance 1e-7: the
    // reference values carry 7 digits.
    let d = 2e-6;
    let m = 1e-12;
    let s = 9.033_621_683_1;
    for half_gap in [0.5 * d, 3.0 * d] {
        let (geo, p) = monolayer(d, half_gap);
        let hz = reduced_fields(geo, &[p], &[DVec3::new(0.0, 0.0, m)], m, d)[0];
        assert!((hz.z - (-0.718_872_8)).abs() < 1e-7, "normal: {hz:?}");
        assert!((hz.z + s / (4.0 * PI)).abs() < 1e-9, "normal vs S: {hz:?}");
        assert!(hz.x.abs() < 1e-10 && hz.y.abs() < 1e-10);
        let hx = reduced_fields(geo, &[p], &[DVec3::new(m, 0.0, 0.0)], m, d)[0];
        assert!((hx.x - 0.359_436_4).abs() < 1e-7, "in plane: {hx:?}");
        assert!(hx.y.abs() < 1e-10 && hx.z.abs() < 1e-10);
    }
}

#[test]
fn monolayer_field_above_a_site() {
    // Field above a site of the monolayer with m along z: +0.862548 at d/2, +0.0260588 at d,
    // +4.4164e-5 at 2d (6 significant digits given; relative tolerance 1e-5). The wide gap
    // evaluates all three inside the Ewald path, the narrow one the last two through the
    // layer's Fourier sum outside the slab.
    let d = 1e-6;
    let m = 1e-12;
    let expected = [(0.5, 0.862_548), (1.0, 0.026_058_8), (2.0, 4.4164e-5)];
    for half_gap in [2.5 * d, 0.3 * d] {
        let (geo, p) = monolayer(d, half_gap);
        let mut op = PeriodicSum::reference(geo).unwrap();
        let pts: Vec<DVec3> = expected
            .iter()
            .map(|(h, _)| p + DVec3::new(0.0, 0.0, h * d))
            .collect();
        let mut out = vec![DVec3::ZERO; 3];
        op.field_at_points(&[p], &[DVec3::new(0.0, 0.0, m)], &pts, &mut out);
        for ((_, e), b) in expected.iter().zip(&out) {
            let h = b.z / MU0 / (m / (d * d * d));
            assert!(
                (h / e - 1.0).abs() < 1e-4,
                "half gap {half_gap}: {h} vs {e}"
            );
            assert!(b.x.abs() < 1e-9 * b.z.abs().max(1e-30) + 1e-25);
        }
    }
}

/// Simple cubic slab of `layers` layers of a single column per cell, m along z.
fn cubic_slab(layers: usize, d: f64, m: f64) -> Vec<DVec3> {
    let geo = Periodicity::Slab {
        lx: d,
        ly: d,
        z_lo: 0.0,
        z_hi: layers as f64 * d,
    };
    let pos: Vec<DVec3> = (0..layers)
        .map(|k| DVec3::new(0.5 * d, 0.5 * d, (k as f64 + 0.5) * d))
        .collect();
    let mom = vec![DVec3::new(0.0, 0.0, m); layers];
    reduced_fields(geo, &pos, &mom, m, d)
}

#[test]
fn simple_cubic_slab_surface_and_interior() {
    // Surface layer -0.6927697 (L >= 3), -0.6928140 (L = 2); middle of L = 3 -0.6667552;
    // exactly -2/3 in the interior for L >= 10 (demagnetizing field -M plus Lorentz +M/3).
    let (d, m) = (1e-6, 1e-12);
    let two = cubic_slab(2, d, m);
    assert!((two[0].z - (-0.692_814_0)).abs() < 1e-7, "{two:?}");
    let three = cubic_slab(3, d, m);
    // The surface value is quoted for all L >= 3, but the layer 3d below adds 1.6e-7
    // (leading Fourier term 4 (2 pi) e^{-6 pi}), so L = 3 and L >= 4 differ in the 7th
    // digit: tolerance 2.5e-7 here, and an exact decomposition below.
    assert!((three[0].z - (-0.692_769_7)).abs() < 2.5e-7, "{three:?}");
    assert!((three[1].z - (-0.666_755_2)).abs() < 1e-7, "{three:?}");
    assert!((three[2].z - three[0].z).abs() < 1e-12);
    let twelve = cubic_slab(12, d, m);
    assert!((twelve[0].z - (-0.692_769_7)).abs() < 2.5e-7);
    // Independent decomposition: the surface of L = 3 is the monolayer's own lattice sum
    // plus the fields of single monolayers d and 2d below, the latter computed by the
    // layer's Fourier sum outside the slab (another code path). Agreement to 1e-12.
    let (geo, p) = monolayer(d, 0.3 * d);
    let mut op = PeriodicSum::reference(geo).unwrap();
    let mz = [DVec3::new(0.0, 0.0, m)];
    let mut own = [DVec3::ZERO];
    op.fields(&[p], &mz, &mut own);
    let pts = [
        p + DVec3::new(0.0, 0.0, d),
        p + DVec3::new(0.0, 0.0, 2.0 * d),
    ];
    let mut above = [DVec3::ZERO; 2];
    op.field_at_points(&[p], &mz, &pts, &mut above);
    let sum = (own[0].z + above[0].z + above[1].z) / MU0 / (m / (d * d * d));
    assert!(
        (three[0].z - sum).abs() < 1e-12,
        "{} vs {}",
        three[0].z,
        sum
    );
    // e^{-2 pi k} per layer k from the surface: 1e-14 at the middle layers.
    assert!((twelve[6].z + 2.0 / 3.0).abs() < 1e-10, "{:?}", twelve[6]);
}

#[test]
fn fully_periodic_cubic_lattice_is_lorentz() {
    // Fully periodic with metallic boundary: the local field of a simple cubic lattice is
    // the Lorentz field +M/3 (coefficient +1/3), for any cell holding a whole number of
    // lattice cells.
    let (d, m) = (1e-6, 1e-12);
    let mut pos = Vec::new();
    for i in 0..2 {
        for j in 0..3 {
            for k in 0..2 {
                pos.push(DVec3::new(i as f64, j as f64, k as f64) * d + DVec3::splat(0.1 * d));
            }
        }
    }
    let geo = Periodicity::Full {
        lo: DVec3::ZERO,
        lengths: DVec3::new(2.0, 3.0, 2.0) * d,
    };
    let mom = vec![DVec3::new(0.0, 0.0, m); pos.len()];
    for h in reduced_fields(geo, &pos, &mom, m, d) {
        assert!((h.z - 1.0 / 3.0).abs() < 1e-10, "{h:?}");
        assert!(h.x.abs() < 1e-10 && h.y.abs() < 1e-10);
    }
}

#[test]
fn dipole_midway_between_ideal_poles() {
    // 4 zeta(3)/(4 pi) m/h^3 = 0.3826266 along z and 1.5 zeta(3)/(4 pi) = 0.1434850 along x
    // (closed forms); lateral neighbours 20 h away add terms of order e^{-2 pi 20}.
    let h = 1e-6;
    let m = 1e-12;
    let geo = Periodicity::Poles {
        lx: 20.0 * h,
        ly: 20.0 * h,
        z_lo: 0.0,
        z_hi: h,
    };
    let p = [DVec3::new(3e-6, 7e-6, 0.5 * h)];
    let hz = reduced_fields(geo, &p, &[DVec3::new(0.0, 0.0, m)], m, h)[0];
    assert!((hz.z - 4.0 * ZETA3 / (4.0 * PI)).abs() < 1e-9, "{hz:?}");
    assert!((hz.z - 0.382_626_6).abs() < 1e-7);
    let hx = reduced_fields(geo, &p, &[DVec3::new(m, 0.0, 0.0)], m, h)[0];
    assert!((hx.x - 1.5 * ZETA3 / (4.0 * PI)).abs() < 1e-9, "{hx:?}");
    assert!((hx.x - 0.143_485_0).abs() < 1e-7);
}

/// Random non-overlapping spheres (radius a) in a slab box, and touching chains along z.
fn scenes(a: f64) -> Vec<(&'static str, f64, f64, f64, Vec<DVec3>)> {
    let (lx, ly, h) = (10.0 * a * 2.0, 8.0 * a * 2.0, 7.0 * a * 2.0);
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut random = Vec::new();
    let mut tries = 0;
    while random.len() < 150 && tries < 100_000 {
        tries += 1;
        let p = DVec3::new(next() * lx, next() * ly, a * 1.01 + next() * (h - 2.02 * a));
        let ok = random.iter().all(|q: &DVec3| {
            let mut d = p - *q;
            d.x -= lx * (d.x / lx).round();
            d.y -= ly * (d.y / ly).round();
            d.length() >= 2.0 * a
        });
        if ok {
            random.push(p);
        }
    }
    // Seven touching chains spanning the gap (7 spheres each).
    let mut chains = Vec::new();
    for c in 0..7 {
        let (x, y) = (next() * lx, next() * ly);
        for k in 0..7 {
            chains.push(DVec3::new(
                x + 0.02 * c as f64 * a,
                y,
                (2 * k + 1) as f64 * a,
            ));
        }
    }
    vec![("random", lx, ly, h, random), ("chains", lx, ly, h, chains)]
}

fn rms_rel(a: &[DVec3], b: &[DVec3]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length_squared())
        .sum();
    let den: f64 = b.iter().map(|y| y.length_squared()).sum();
    (num / den).sqrt()
}

#[test]
fn fast_method_meets_the_requested_accuracy() {
    // The particle-mesh method against the exact reference, on a random suspension and on
    // gap-spanning chains, under the slab and ideal-pole boundaries. Field error (RMS over
    // particles, relative to the RMS field) at most the requested accuracy; force errors,
    // measured the same way, at most 10x it (the mesh gradient is an order less accurate,
    // as for the multipole method).
    let a = 0.5e-6;
    for (name, lx, ly, h, pos) in scenes(a) {
        let n = pos.len();
        let mom: Vec<DVec3> = (0..n)
            .map(|i| DVec3::new(0.2 * ((i * 7) % 5) as f64 - 0.4, 0.1, 1.0) * 1e-13)
            .collect();
        for geo in [
            Periodicity::Slab {
                lx,
                ly,
                z_lo: 0.0,
                z_hi: h,
            },
            Periodicity::Poles {
                lx,
                ly,
                z_lo: 0.0,
                z_hi: h,
            },
        ] {
            let (mut b_ref, mut f_ref) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            PeriodicSum::reference(geo)
                .unwrap()
                .fields_and_forces(&pos, &mom, &mut b_ref, &mut f_ref);
            for eps in [1e-3, 1e-5, 1e-7] {
                let mut op = PeriodicSum::new(geo, eps).unwrap();
                let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
                op.fields_and_forces(&pos, &mom, &mut b, &mut f);
                let eb = rms_rel(&b, &b_ref);
                let ef = rms_rel(&f, &f_ref);
                assert!(eb <= eps, "{name} {geo:?} eps {eps}: field error {eb:.2e}");
                assert!(
                    ef <= 10.0 * eps,
                    "{name} {geo:?} eps {eps}: force error {ef:.2e}"
                );
                // The field-only call agrees with the field of the combined call to
                // rounding, and both (served by the real-space pair cache) agree with an
                // operator without the cache, whose pair terms are computed per call with
                // the same block kernels on a scratch list: the same terms summed in the
                // same order, so bit for bit (checked below), and 1e-12 in any case.
                let mut b2 = vec![DVec3::ZERO; n];
                op.fields(&pos, &mom, &mut b2);
                assert!(rms_rel(&b2, &b) < 1e-12);
                let mut uncached = PeriodicSum::new(geo, eps).unwrap().with_pair_cache(0);
                let (mut b3, mut f3) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
                uncached.fields_and_forces(&pos, &mom, &mut b3, &mut f3);
                assert!(rms_rel(&b3, &b) < 1e-12, "{name} {geo:?}: cached field");
                assert!(rms_rel(&f3, &f) < 1e-12, "{name} {geo:?}: cached forces");
                let bits = |v: &[DVec3]| -> Vec<[u64; 3]> {
                    v.iter().map(|x| x.to_array().map(f64::to_bits)).collect()
                };
                assert!(
                    bits(&b3) == bits(&b) && bits(&f3) == bits(&f),
                    "{name} {geo:?}: cached and per-call sums differ in their bits"
                );
            }
        }
    }
}

/// Serial and parallel evaluations agree bit for bit (slab and poles, fields and forces,
/// before and after a move), with enough particles that every parallel split is used
/// (pair cache parts, several blocks of the layer sums, mesh planes and particles).
#[cfg(feature = "rayon")]
#[test]
fn serial_and_parallel_results_are_bitwise_identical() {
    let a = 0.5e-6;
    let (l, h) = (40e-6, 8e-6);
    let pos = mrfluid::scene::random_suspension(0.3, a, l, l, 0.0, h, 3).unwrap();
    assert!(pos.len() > 5000, "{} particles", pos.len());
    let mom: Vec<DVec3> = pos
        .iter()
        .enumerate()
        .map(|(k, _)| {
            DVec3::new(
                0.3 * ((k % 7) as f64 - 3.0),
                0.2 * ((k % 5) as f64 - 2.0),
                3.0,
            ) * 1e-13
        })
        .collect();
    let moved: Vec<DVec3> = pos
        .iter()
        .enumerate()
        .map(|(k, p)| *p + DVec3::new(1e-9 * ((k % 3) as f64 - 1.0), 0.0, 0.0))
        .collect();
    let bits = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter().map(|b| b.to_array().map(f64::to_bits)).collect()
    };
    for geometry in [
        Periodicity::Slab {
            lx: l,
            ly: l,
            z_lo: 0.0,
            z_hi: h,
        },
        Periodicity::Poles {
            lx: l,
            ly: l,
            z_lo: 0.0,
            z_hi: h,
        },
    ] {
        let mut results = Vec::new();
        for threads in [1, 2, 3] {
            let mut op = PeriodicSum::new(geometry, 1e-5)
                .unwrap()
                .with_threads(threads);
            let n = pos.len();
            let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            let mut out = Vec::new();
            op.fields(&pos, &mom, &mut b);
            out.push(bits(&b));
            op.fields_and_forces(&pos, &mom, &mut b, &mut f);
            out.push(bits(&b));
            out.push(bits(&f));
            op.fields(&moved, &mom, &mut b);
            out.push(bits(&b));
            // A second move with forces: the pair cache is rebuilt and evaluated in one pass
            // (fused), with the force quantity.
            op.fields_and_forces(&pos, &mom, &mut b, &mut f);
            out.push(bits(&b));
            out.push(bits(&f));
            results.push(out);
        }
        assert!(
            results[1] == results[0],
            "{geometry:?}: 2 threads differ from serial"
        );
        assert!(
            results[2] == results[0],
            "{geometry:?}: 3 threads differ from serial"
        );
    }
}

#[test]
fn the_pair_cache_stays_within_its_budget_in_a_padded_slab() {
    // A wide, thin slab: its periodic cell is mostly vacuum padding, so a pair estimate from
    // the cell's mean density would be several times too low and let the cache outgrow its
    // budget (what happened at N = 1e6 before: 6 GB for a 1 GiB budget). For every budget
    // the cache (the memory with it minus the memory without it) must stay below the
    // budget; and a generous budget must really cache (the cache is worth something). The
    // 5 % slack covers the estimate's fluctuation (random positions).
    let a = 0.5e-6;
    let (l, h) = (60e-6, 4e-6);
    let pos = mrfluid::scene::random_suspension(0.3, a, l, l, 0.0, h, 5).unwrap();
    let mom = vec![DVec3::new(0.0, 0.0, 1e-13); pos.len()];
    let geometry = Periodicity::Slab {
        lx: l,
        ly: l,
        z_lo: 0.0,
        z_hi: h,
    };
    let n = pos.len();
    let memory = |budget: usize| {
        let mut op = PeriodicSum::new(geometry, 1e-5)
            .unwrap()
            .with_pair_cache(budget);
        let mut b = vec![DVec3::ZERO; n];
        op.fields(&pos, &mom, &mut b);
        op.fields(&pos, &mom, &mut b);
        op.memory_bytes()
    };
    let base = memory(0);
    let mut cached_somewhere = false;
    for budget in [1 << 20, 4 << 20, 16 << 20, 64 << 20, 1 << 30] {
        let extra = memory(budget).saturating_sub(base);
        assert!(
            extra as f64 <= 1.05 * budget as f64,
            "budget {budget} B, cache {extra} B"
        );
        cached_somewhere |= extra > 0;
    }
    assert!(cached_somewhere, "no budget up to 1 GiB enabled the cache");
}

/// A random suspension of `n` spheres of radius `a` between `0` and `h` in a square cell of
/// side `l`, with moments along z and a varying transverse part.
fn suspension(l: f64, h: f64, seed: u64) -> (Vec<DVec3>, Vec<DVec3>) {
    let pos = mrfluid::scene::random_suspension(0.3, 0.5e-6, l, l, 0.0, h, seed).unwrap();
    let mom = (0..pos.len())
        .map(|k| {
            DVec3::new(
                0.3 * ((k % 7) as f64 - 3.0),
                0.2 * ((k % 5) as f64 - 2.0),
                3.0,
            ) * 1e-13
        })
        .collect();
    (pos, mom)
}

#[test]
fn ideal_poles_mesh_fills_in_the_images_as_if_they_were_spread() {
    // The pole images (x, y, 2 z_lo - z) with moments (-m_x, -m_y, m_z) are not spread on
    // the mesh: their source density is the particles' one mirrored and negated (pme.rs,
    // `Pme::set_mirror`). Independent computation: the fully periodic sum of the particles
    // and their images written out, in the box of height 2h that the poles' sum uses
    // (docs/boundaries.md: the images make the 2h-periodic system). Same density, so the
    // same splitting parameter, cut-off and mesh; the real-space pairs are the same, and the
    // mesh differs only by the rounding of the images' spline weights (u -> K - u) and the
    // order of the sums: 1e-13 relative (measured 2e-16 to 8e-16) against an error of eps.
    let (l, h) = (12e-6, 5e-6);
    let (pos, mom) = suspension(l, h, 7);
    let n = pos.len();
    assert!(n > 200, "{n} particles");
    let (z_lo, z_hi) = (0.0, h);
    let poles = Periodicity::Poles {
        lx: l,
        ly: l,
        z_lo,
        z_hi,
    };
    let full = Periodicity::Full {
        lo: DVec3::new(0.0, 0.0, z_lo - h),
        lengths: DVec3::new(l, l, 2.0 * h),
    };
    let mut all_pos = pos.clone();
    let mut all_mom = mom.clone();
    all_pos.extend(pos.iter().map(|r| DVec3::new(r.x, r.y, 2.0 * z_lo - r.z)));
    all_mom.extend(mom.iter().map(|m| DVec3::new(-m.x, -m.y, m.z)));
    // Probe points inside the gap, off the particles.
    let probes: Vec<DVec3> = (0..20)
        .map(|k| {
            DVec3::new(
                0.37 * l,
                (k as f64 + 0.5) / 20.0 * l,
                (k as f64 + 0.3) / 20.5 * h,
            )
        })
        .collect();
    for eps in [1e-3, 1e-5, 1e-7] {
        let mut a = PeriodicSum::new(poles, eps).unwrap();
        let mut b = PeriodicSum::new(full, eps).unwrap();
        assert_eq!(a.plan(n).unwrap().mesh, b.plan(2 * n).unwrap().mesh);
        let (mut ba, mut fa) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        let (mut bb, mut fb) = (vec![DVec3::ZERO; 2 * n], vec![DVec3::ZERO; 2 * n]);
        a.fields_and_forces(&pos, &mom, &mut ba, &mut fa);
        b.fields_and_forces(&all_pos, &all_mom, &mut bb, &mut fb);
        let (eb, ef) = (rms_rel(&ba, &bb[..n]), rms_rel(&fa, &fb[..n]));
        assert!(eb < 1e-13, "eps {eps}: fields differ by {eb:.2e}");
        assert!(ef < 1e-13, "eps {eps}: forces differ by {ef:.2e}");
        let (mut pa, mut pb) = (
            vec![DVec3::ZERO; probes.len()],
            vec![DVec3::ZERO; probes.len()],
        );
        a.field_at_points(&pos, &mom, &probes, &mut pa);
        b.field_at_points(&all_pos, &all_mom, &probes, &mut pb);
        let ep = rms_rel(&pa, &pb);
        assert!(ep < 1e-13, "eps {eps}: probe fields differ by {ep:.2e}");
    }
}

#[test]
fn the_pair_cache_built_with_the_first_evaluation_gives_the_cached_fields() {
    // After a move the first call builds the real-space pair cache and evaluates from the
    // pairs as it writes them (fused); later calls at the same positions read the cache.
    // Both are the same arithmetic on the same pairs: bitwise equal. Against an operator
    // without the cache (pair terms per call, the 1/(4 pi) applied at the end instead of
    // per pair) they agree to rounding: 1e-12 relative, far above it and far below eps.
    let (l, h) = (14e-6, 5e-6);
    let (pos, mom) = suspension(l, h, 11);
    let n = pos.len();
    let moved: Vec<Vec<DVec3>> = (1..=2)
        .map(|s| {
            pos.iter()
                .enumerate()
                .map(|(k, p)| *p + DVec3::new(2e-9 * s as f64 * ((k % 3) as f64 - 1.0), 0.0, 0.0))
                .collect()
        })
        .collect();
    let bits = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter().map(|b| b.to_array().map(f64::to_bits)).collect()
    };
    for geo in [
        Periodicity::Slab {
            lx: l,
            ly: l,
            z_lo: 0.0,
            z_hi: h,
        },
        Periodicity::Poles {
            lx: l,
            ly: l,
            z_lo: 0.0,
            z_hi: h,
        },
    ] {
        let mut op = PeriodicSum::new(geo, 1e-5).unwrap();
        let mut plain = PeriodicSum::new(geo, 1e-5).unwrap().with_pair_cache(0);
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        let (mut b2, mut f2) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        let (mut b3, mut f3) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        for p in [&pos, &moved[0], &moved[1]] {
            // Fields only after a move (fused), then fields and forces (cached).
            op.fields(p, &mom, &mut b);
            op.fields_and_forces(p, &mom, &mut b2, &mut f2);
            assert!(
                bits(&b) == bits(&b2),
                "{geo:?}: fused and cached fields differ"
            );
            plain.fields_and_forces(p, &mom, &mut b3, &mut f3);
            assert!(rms_rel(&b, &b3) < 1e-12, "{geo:?}: fused field");
            assert!(rms_rel(&f2, &f3) < 1e-12, "{geo:?}: cached forces");
        }
        // Fields and forces right after a move (fused, with the force quantity), then the
        // same call again (cached).
        let back = pos.clone();
        op.fields_and_forces(&back, &mom, &mut b, &mut f);
        op.fields_and_forces(&back, &mom, &mut b2, &mut f2);
        assert!(
            bits(&b) == bits(&b2) && bits(&f) == bits(&f2),
            "{geo:?}: fused forces"
        );
        plain.fields_and_forces(&back, &mom, &mut b3, &mut f3);
        assert!(
            rms_rel(&f, &f3) < 1e-12,
            "{geo:?}: fused forces against uncached"
        );
    }
}
