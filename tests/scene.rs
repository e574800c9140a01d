//! Scene builders: random suspensions (volume fraction, no overlaps, walls, seeds), wall
//! layers, lattices and chains.

use std::collections::HashSet;

use mrfluid::consts::sphere_volume;
use mrfluid::dipole::dipole_field;
use mrfluid::error::SceneError;
use mrfluid::glam::DVec3;
use mrfluid::scene::{
    bct_bundle, chain, hexagonal_monolayer, random_suspension, simple_cubic_in_sphere, wall_layer,
};
use mrfluid::SimBox;

const R: f64 = 0.5e-6;

/// Smallest minimum-image centre distance over all pairs (double loop).
fn min_distance(p: &[DVec3], b: &SimBox) -> f64 {
    let mut d2 = f64::INFINITY;
    for i in 0..p.len() {
        for j in (i + 1)..p.len() {
            d2 = d2.min(b.separation(p[i], p[j]).length_squared());
        }
    }
    d2.sqrt()
}

fn check_suspension(p: &[DVec3], phi: f64, lx: f64, ly: f64, z_lo: f64, z_hi: f64) {
    let b = SimBox::slab(lx, ly, z_lo, z_hi).unwrap();
    let v = sphere_volume(R);
    let realised = p.len() as f64 * v / (lx * ly * (z_hi - z_lo));
    // N is the nearest integer: within half a particle's volume fraction
    let half = 0.5 * v / (lx * ly * (z_hi - z_lo));
    assert!(
        (realised - phi).abs() <= half * (1.0 + 1e-12),
        "phi {phi}: {realised}"
    );
    assert!(min_distance(p, &b) >= 2.0 * R, "overlap at phi {phi}");
    for q in p {
        assert!(b.contains_sphere(*q, R), "{q} through a wall");
        assert!(
            (0.0..lx).contains(&q.x) && (0.0..ly).contains(&q.y),
            "{q} not wrapped"
        );
    }
}

#[test]
fn random_suspensions_reach_phi_without_overlaps() {
    let (lx, ly, z_lo, z_hi) = (12e-6, 10e-6, -4e-6, 6e-6);
    for phi in [0.01, 0.1, 0.2, 0.3, 0.38, 0.45] {
        let p = random_suspension(phi, R, lx, ly, z_lo, z_hi, 3).unwrap();
        check_suspension(&p, phi, lx, ly, z_lo, z_hi);
    }
    // a narrow gap of 2.5 R (at most two staggered layers) at a moderate fraction
    let p = random_suspension(0.3, R, 10e-6, 10e-6, 0.0, 2.5 * R, 4).unwrap();
    check_suspension(&p, 0.3, 10e-6, 10e-6, 0.0, 2.5 * R);
}

#[test]
fn large_dense_suspension() {
    // N = 10^4 at phi = 0.45 (cubic box); the overlap check is the independent double loop
    let phi = 0.45;
    let l = (1e4 * sphere_volume(R) / phi).cbrt();
    let p = random_suspension(phi, R, l, l, 0.0, l, 1).unwrap();
    assert_eq!(p.len(), 10_000);
    check_suspension(&p, phi, l, l, 0.0, l);
}

#[test]
fn seeds_reproduce_and_differ() {
    let build = |seed| random_suspension(0.35, R, 8e-6, 8e-6, 0.0, 8e-6, seed).unwrap();
    let (a, b, c) = (build(42), build(42), build(43));
    assert_eq!(a, b, "same seed, same positions (bit for bit)");
    assert_eq!(a.len(), c.len());
    let differ = a.iter().zip(&c).filter(|(p, q)| p != q).count();
    assert!(differ > a.len() * 9 / 10, "another seed, another packing");
}

/// FNV-1a hash of the bits of every coordinate.
fn fingerprint(p: &[DVec3]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in p
        .iter()
        .flat_map(|q| q.to_array())
        .flat_map(|v| v.to_bits().to_le_bytes())
    {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[test]
fn random_suspensions_are_bitwise_stable() {
    // Exact: the builder promises the same bits on every platform (integer RNG, correctly
    // rounded arithmetic), so any change of a position is a change of the scene. The
    // hashes were recorded before the builder moved to neighbour::CellGrid (commit
    // 31d39bf) and still hold: sparse, dense, a narrow gap, a box of two cells in x and
    // y, and one of a single cell per axis.
    let cases = [
        (
            0.01,
            12e-6,
            10e-6,
            -4e-6,
            6e-6,
            0,
            23,
            0x4a26_4e5e_4ab5_58be_u64,
        ),
        (
            0.3,
            12e-6,
            10e-6,
            -4e-6,
            6e-6,
            7,
            688,
            0x1177_9e34_564c_3150,
        ),
        (
            0.45,
            12e-6,
            10e-6,
            -4e-6,
            6e-6,
            1,
            1031,
            0x2f37_32f9_442a_46f0,
        ),
        (
            0.3,
            10e-6,
            10e-6,
            0.0,
            2.5 * R,
            12345,
            72,
            0x2029_1a04_b553_ec81,
        ),
        (
            0.2,
            4.0 * R,
            5.0 * R,
            0.0,
            6e-6,
            0,
            11,
            0x58bc_43d9_852e_2cf2,
        ),
        (0.2, 2.5e-6, 3e-6, 0.0, 2.1 * R, 7, 3, 0xa253_2eff_6786_c6c5),
    ];
    for (phi, lx, ly, z_lo, z_hi, seed, n, hash) in cases {
        let p = random_suspension(phi, R, lx, ly, z_lo, z_hi, seed).unwrap();
        assert_eq!(p.len(), n, "phi {phi}, seed {seed}");
        assert_eq!(
            fingerprint(&p),
            hash,
            "phi {phi}, seed {seed}: positions changed"
        );
    }
}

#[test]
fn impossible_requests_are_typed_errors() {
    let ok = |r: Result<Vec<DVec3>, SceneError>| r.map(|_| ());
    assert!(matches!(
        ok(random_suspension(0.5, R, 1e-5, 1e-5, 0.0, 1e-5, 0)),
        Err(SceneError::Parameter(_))
    ));
    for phi in [0.0, -0.1, f64::NAN] {
        assert!(random_suspension(phi, R, 1e-5, 1e-5, 0.0, 1e-5, 0).is_err());
    }
    // gap below one diameter, periods below two diameters
    assert!(matches!(
        ok(random_suspension(0.1, R, 1e-5, 1e-5, 0.0, 1.9 * R, 0)),
        Err(SceneError::BoxTooSmall { .. })
    ));
    assert!(matches!(
        ok(random_suspension(0.1, R, 3.0 * R, 1e-5, 0.0, 1e-5, 0)),
        Err(SceneError::BoxTooSmall { .. })
    ));
    // upside-down walls, NaN radius, a box too small for one particle at this phi
    assert!(random_suspension(0.1, R, 1e-5, 1e-5, 1e-5, 0.0, 0).is_err());
    assert!(random_suspension(0.1, f64::NAN, 1e-5, 1e-5, 0.0, 1e-5, 0).is_err());
    assert!(random_suspension(1e-4, R, 2.5e-6, 2.5e-6, 0.0, 1.1e-6, 0).is_err());
    // a gap of 3 R at phi = 0.45 needs 97 % of the close packing of that gap (the buckled
    // square phase, 1.33 spheres per diameter squared), out of reach of a random
    // packing: the relaxation reports failure instead of returning overlaps
    assert!(matches!(
        ok(random_suspension(0.45, R, 8e-6, 8e-6, 0.0, 3.0 * R, 0)),
        Err(SceneError::NotRelaxed { .. })
    ));
    // absurd sizes
    assert!(matches!(
        ok(random_suspension(0.4, R, 1.0, 1.0, 0.0, 1.0, 0)),
        Err(SceneError::TooManyParticles { .. })
    ));
}

#[test]
fn wall_layer_tiles_the_periodic_box() {
    let (lx, ly) = (10e-6, 7e-6);
    let w = wall_layer(lx, ly, -0.5e-6, 0.9e-6, 0.5e-6).unwrap();
    // ceil(10/0.9) = 12 columns, ceil(7/0.9) = 8 rows
    assert_eq!(w.len(), 96);
    let b = SimBox::slab(lx, ly, -1e-6, 1e-6).unwrap();
    // seamless: the nearest neighbour distance across the faces equals the one inside,
    // lx / 12 in x (rounding of the positions: 1e-20 m)
    let (dx, dy) = (lx / 12.0, ly / 8.0);
    for p in &w {
        assert_eq!(p.z, -0.5e-6);
        let nearest = w
            .iter()
            .filter(|q| *q != p)
            .map(|q| b.separation(*p, *q).length())
            .fold(f64::INFINITY, f64::min);
        assert!((nearest - dx.min(dy)).abs() < 1e-20, "{nearest}");
    }
    // an exact multiple of the spacing is not rounded up to an extra column
    assert_eq!(
        wall_layer(10e-6, 10e-6, 0.0, 1e-6, 0.5e-6).unwrap().len(),
        100
    );
    // a spacing wider than a diameter leaves holes: rejected
    assert!(wall_layer(lx, ly, 0.0, 1.1e-6, 0.5e-6).is_err());
    assert!(wall_layer(lx, ly, f64::NAN, 1e-6, 0.5e-6).is_err());
}

#[test]
fn simple_cubic_sphere_is_cubic_and_cancels_the_lorentz_sum() {
    // counts of integer points in a ball, counted independently: 1, 7, 19, 27, 33, 123
    for (q, count) in [
        (0.5, 1),
        (1.0, 7),
        (2f64.sqrt(), 19),
        (3f64.sqrt(), 27),
        (2.0, 33),
        (3.0, 123),
    ] {
        assert_eq!(
            simple_cubic_in_sphere(1e-6, q * 1e-6).unwrap().len(),
            count,
            "radius {q}"
        );
    }
    let a = 1e-6;
    let p = simple_cubic_in_sphere(a, 6.5 * a).unwrap();
    // cubic symmetry: every permutation and sign change of a point is a point
    let key = |v: DVec3| {
        let r = (v / a).round();
        (r.x as i64, r.y as i64, r.z as i64)
    };
    let set: HashSet<_> = p.iter().map(|v| key(*v)).collect();
    for &(x, y, z) in &set {
        for q in [
            (y, x, z),
            (z, y, x),
            (x, z, y),
            (-x, y, z),
            (x, -y, z),
            (x, y, -z),
        ] {
            assert!(set.contains(&q));
        }
    }
    // Lorentz: the dipole fields of equal moments on a cubic set cancel at the centre;
    // the sum is zero by symmetry to rounding, against a single neighbour's field
    let m = DVec3::new(0.3, -0.2, 1.0);
    let sum: DVec3 = p
        .iter()
        .filter(|r| r.length() > 0.0)
        .map(|r| dipole_field(-*r, m))
        .sum();
    let one = dipole_field(DVec3::new(0.0, 0.0, a), m).length();
    assert!(sum.length() < 1e-12 * one, "{sum} vs {one}");
}

#[test]
fn chains() {
    let dir = DVec3::new(1.0, 1.0, 0.0);
    let c = chain(5, 2.0 * R, dir, DVec3::new(1e-6, 2e-6, 3e-6)).unwrap();
    assert_eq!(c.len(), 5);
    let mean: DVec3 = c.iter().sum::<DVec3>() / 5.0;
    assert!((mean - DVec3::new(1e-6, 2e-6, 3e-6)).length() < 1e-20);
    for w in c.windows(2) {
        let d = w[1] - w[0];
        // touching: 2R apart along the normalised direction
        assert!((d.length() - 2.0 * R).abs() < 1e-20);
        assert!((d.normalize() - dir.normalize()).length() < 1e-12);
    }
    assert!(chain(0, 1e-6, DVec3::Z, DVec3::ZERO).unwrap().is_empty());
    assert!(chain(3, 1e-6, DVec3::ZERO, DVec3::ZERO).is_err());
    assert!(chain(3, -1e-6, DVec3::Z, DVec3::ZERO).is_err());
}

/// Number of other points within `d (1 + 1e-9)` of point `i`.
fn contacts(p: &[DVec3], i: usize, d: f64) -> usize {
    p.iter()
        .enumerate()
        .filter(|(j, q)| *j != i && (p[i] - **q).length() <= d * (1.0 + 1e-9))
        .count()
}

#[test]
fn bct_bundle_geometry() {
    let p = bct_bundle(3, 3, 5, R, DVec3::ZERO).unwrap();
    assert_eq!(p.len(), 45);
    // no two spheres closer than a diameter (up to rounding)
    let b = SimBox::open();
    assert!(min_distance(&p, &b) > 2.0 * R * (1.0 - 1e-12));
    // the middle sphere of the central chain touches its 2 chain neighbours and, above and
    // below, one sphere in each of the 4 nearest chains: 10 contacts
    let centre = 4 * 5 + 2;
    assert_eq!(contacts(&p, centre, 2.0 * R), 10);
    // the chains run along z
    assert!((p[centre + 1] - p[centre] - DVec3::new(0.0, 0.0, 2.0 * R)).length() < 1e-20);
    // centred
    let mean: DVec3 = p.iter().sum::<DVec3>() / p.len() as f64;
    assert!(mean.length() < 0.5 * R);
}

#[test]
fn hexagonal_monolayer_geometry() {
    for rings in 0..5 {
        let p = hexagonal_monolayer(rings, 2.0 * R, DVec3::new(0.0, 0.0, 1e-6)).unwrap();
        assert_eq!(p.len(), 1 + 3 * rings * (rings + 1));
        assert!(p.iter().all(|q| q.z == 1e-6));
    }
    let p = hexagonal_monolayer(3, 2.0 * R, DVec3::ZERO).unwrap();
    // every point of the inner rings has 6 touching neighbours; nothing is closer
    for (i, q) in p.iter().enumerate() {
        if q.length() < 2.0 * 2.0 * R * 1.01 {
            assert_eq!(contacts(&p, i, 2.0 * R), 6);
        }
    }
    assert!(min_distance(&p, &SimBox::open()) > 2.0 * R * (1.0 - 1e-12));
}

#[test]
fn a_suspension_in_the_gap_fits_the_wall_spheres_and_counts_phi_in_the_box() {
    use mrfluid::scene::Suspension;
    use mrfluid::{BuildError, Material, SimBox, System, Tanh, MU0};
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    let r = 0.5e-6;
    for (phi, gap, r_wall, seed) in [
        (0.05, 6e-6, 0.5e-6, 1),
        (0.3, 6e-6, 0.5e-6, 2),
        (0.35, 10e-6, 0.25e-6, 3),
        (0.2, 4e-6, 0.0, 4),
    ] {
        let sim_box = SimBox::slab(9e-6, 7e-6, -1e-6, gap - 1e-6).unwrap();
        let pos = Suspension::new(phi, r)
            .with_seed(seed)
            .in_gap(&sim_box, r_wall)
            .unwrap();
        // phi in the whole box, to half a particle (the count is rounded)
        let v = mrfluid::consts::sphere_volume(r);
        let box_volume = 9e-6 * 7e-6 * gap;
        assert!((pos.len() as f64 * v / box_volume - phi).abs() <= 0.5 * v / box_volume);
        // every centre at least R + R_w from each plane
        for p in &pos {
            assert!(p.z - sim_box.z_lo() >= r + r_wall && sim_box.z_hi() - p.z >= r + r_wall);
        }
        if r_wall > 0.0 {
            let built = System::builder()
                .magnetic_particles(&pos, r, iron.clone())
                .sim_box(sim_box)
                .walls(2.0 * r_wall, r_wall)
                .build();
            assert!(
                !matches!(built, Err(BuildError::WallOverlap { .. })),
                "{built:?}"
            );
            built.unwrap();
        }
    }
    // not a periodic slab; a negative wall radius; too dense between the walls' spheres
    let open = SimBox::open();
    assert!(Suspension::new(0.2, r).in_gap(&open, 0.5e-6).is_err());
    let slab = SimBox::slab(9e-6, 7e-6, 0.0, 3e-6).unwrap();
    assert!(Suspension::new(0.2, r).in_gap(&slab, -1e-7).is_err());
    assert!(Suspension::new(0.44, r).in_gap(&slab, 0.5e-6).is_err());
}
