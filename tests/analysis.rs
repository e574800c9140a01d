//! Structure analysis (`mrfluid::analysis`) on hand-built scenes with known counts: a straight
//! chain, two chains, a chain spanning two walls of wall spheres, a chain across a periodic
//! face, and a dilute ideal gas for g(r) and the pair-orientation histogram.

use mrfluid::analysis::{
    clusters, contacts, pair_orientation, radial_distribution, summary, AnalysisError, ContactKind,
    ContactRule, Linkage, Members, Snapshot, Wall,
};
use mrfluid::glam::DVec3;
use mrfluid::rng::Rng;
use mrfluid::scene::wall_layer;
use mrfluid::SimBox;

/// Particle radius \[m\].
const R: f64 = 0.5e-6;

/// `n` touching spheres of radius `R` from `start` along `dir` (unit).
fn chain(n: usize, start: DVec3, dir: DVec3) -> Vec<DVec3> {
    (0..n).map(|k| start + dir * (2.0 * R * k as f64)).collect()
}

fn by_contact() -> Linkage {
    Linkage::Contact(ContactRule::default())
}

#[test]
fn straight_touching_chain_of_ten_along_z() {
    let pos = chain(10, DVec3::ZERO, DVec3::Z);
    let radii = vec![R; pos.len()];
    let snap = Snapshot::new(&pos, &radii, SimBox::open()).unwrap();

    let c = contacts(&snap, ContactRule::default());
    assert_eq!(c.particle_particle, 9);
    assert_eq!(c.particle_wall, 0);
    assert_eq!(c.contacts.len(), 9);
    // every contact is a nearest-neighbour bond of length 2R (exact multiples of 1 um)
    for k in &c.contacts {
        assert_eq!(k.j, k.i + 1);
        assert!((k.distance - 2.0 * R).abs() < 1e-18);
    }
    assert!((c.mean_coordination() - 1.8).abs() < 1e-15);

    let a = c.aligned(DVec3::Z, 30.0).unwrap();
    assert_eq!((a.aligned, a.total, a.fraction), (9, 9, 1.0));
    assert_eq!(a.particle_fraction, 1.0);
    // the same chain seen from a field across it: nothing aligned
    assert_eq!(c.aligned(DVec3::X, 30.0).unwrap().fraction, 0.0);
    // the field's sense and length do not matter
    assert_eq!(c.aligned(-3.0 * DVec3::Z, 0.0).unwrap().fraction, 1.0);

    let r = clusters(&snap, by_contact(), DVec3::Z).unwrap();
    assert_eq!(r.clusters.len(), 1);
    assert_eq!(r.largest, 10);
    assert_eq!(r.chains.len(), 1);
    let ch = &r.chains[0];
    assert_eq!(ch.length, 10);
    assert_eq!(r.clusters[0].links, 9);
    // the path runs end to end, in order (from either end)
    let mut path = ch.path.clone();
    if path[0] != 0 {
        path.reverse();
    }
    assert_eq!(path, (0..10).collect::<Vec<_>>());
    assert!((ch.end_to_end.length() - 9.0 * 2.0 * R).abs() < 1e-17);
    assert!((ch.cos_to_field - 1.0).abs() < 1e-15);
    assert!(ch.angle_deg < 1e-6);
    assert_eq!(r.spanning, 0);

    let s = summary(&snap, ContactRule::default(), DVec3::Z, 30.0).unwrap();
    assert_eq!(
        (s.members, s.particle_particle, s.clusters, s.chains),
        (10, 9, 1, 1)
    );
    assert_eq!((s.mean_chain_length, s.aligned_fraction), (10.0, 1.0));

    // A distance cut-off between 2R and the second neighbour 4R gives the same clusters;
    // beyond 4R every particle has more than two links and the cluster is no chain.
    let near = clusters(&snap, Linkage::Distance(2.5 * R), DVec3::Z).unwrap();
    assert_eq!((near.clusters.len(), near.chains.len()), (1, 1));
    let far = clusters(&snap, Linkage::Distance(4.5 * R), DVec3::Z).unwrap();
    assert_eq!((far.clusters.len(), far.chains.len()), (1, 0));
}

#[test]
fn contact_tolerance_decides_near_contacts() {
    // a gap of 3 % of the contact distance: outside the default 2 %, inside 5 %
    let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.06 * R)];
    let snap = Snapshot::new(&pos, &[R; 2], SimBox::open()).unwrap();
    assert_eq!(contacts(&snap, ContactRule::default()).particle_particle, 0);
    let loose = ContactRule::new(0.05).unwrap();
    assert_eq!(contacts(&snap, loose).particle_particle, 1);
    // mixed radii: 0.5 + 0.3 um at 0.81 um is within 2 % of 0.8 um
    let pos = [DVec3::ZERO, DVec3::new(0.81e-6, 0.0, 0.0)];
    let snap = Snapshot::new(&pos, &[0.5e-6, 0.3e-6], SimBox::open()).unwrap();
    assert_eq!(contacts(&snap, ContactRule::default()).particle_particle, 1);
    assert_eq!(
        contacts(&snap, ContactRule::new(0.0).unwrap()).particle_particle,
        0
    );
}

#[test]
fn two_separate_chains_are_two_clusters() {
    let mut pos = chain(6, DVec3::ZERO, DVec3::Z);
    // 3 um away in x (a gap of 2 um between surfaces), tilted 45 degrees in the x-z plane
    let tilted = DVec3::new(1.0, 0.0, 1.0).normalize();
    pos.extend(chain(4, DVec3::new(3e-6, 0.0, 0.0), tilted));
    let radii = vec![R; pos.len()];
    let snap = Snapshot::new(&pos, &radii, SimBox::open()).unwrap();

    let c = contacts(&snap, ContactRule::default());
    assert_eq!(c.particle_particle, 5 + 3);
    let r = clusters(&snap, by_contact(), DVec3::Z).unwrap();
    assert_eq!(r.clusters.len(), 2);
    assert_eq!(r.chains.len(), 2);
    assert_eq!(r.largest, 6);
    assert_eq!(r.clusters[0].members, (0..6).collect::<Vec<_>>());
    assert_eq!(r.clusters[1].members, (6..10).collect::<Vec<_>>());
    assert_eq!(r.cluster_of[3], Some(0));
    assert_eq!(r.cluster_of[8], Some(1));
    assert_eq!(r.mean_chain_length(), 5.0);
    let (a, b) = (&r.chains[0], &r.chains[1]);
    assert_eq!((a.length, b.length), (6, 4));
    assert!(a.angle_deg < 1e-6);
    assert!((b.angle_deg - 45.0).abs() < 1e-9, "{}", b.angle_deg);
    // within 30 degrees: only the first chain's 5 bonds
    let al = c.aligned(DVec3::Z, 30.0).unwrap();
    assert_eq!((al.aligned, al.total), (5, 8));
    assert_eq!(al.particles_aligned, 6);
    assert!((al.particle_fraction - 0.6).abs() < 1e-15);
    // a cut-off reaching across the 2 um gap joins them into one cluster, no chain
    let joined = clusters(&snap, Linkage::Distance(3.05e-6), DVec3::Z).unwrap();
    assert_eq!(joined.clusters.len(), 1);
}

/// A slab with a layer of wall spheres (radius R, touching, 1 um pitch) on each side and a
/// touching chain of `n` between them standing on a wall sphere's column. Returns the
/// positions (chain first, then lower wall, then upper wall), the wall ranges and the box.
fn walled_chain(
    n: usize,
) -> (
    Vec<DVec3>,
    std::ops::Range<usize>,
    std::ops::Range<usize>,
    SimBox,
) {
    let (lx, ly) = (6e-6, 6e-6);
    let z_lower = 0.0;
    let z_upper = z_lower + 2.0 * R * (n as f64 + 1.0);
    let lower = wall_layer(lx, ly, z_lower, 2.0 * R, R).unwrap();
    let upper = wall_layer(lx, ly, z_upper, 2.0 * R, R).unwrap();
    // wall sphere columns sit at (i + 1/2) um: stand the chain on (2.5, 2.5) um
    let column = DVec3::new(2.5e-6, 2.5e-6, z_lower + 2.0 * R);
    assert!(lower
        .iter()
        .any(|w| (w.x - column.x).abs() < 1e-15 && (w.y - column.y).abs() < 1e-15));
    let mut pos = chain(n, column, DVec3::Z);
    let lo = pos.len()..pos.len() + lower.len();
    pos.extend(lower);
    let hi = pos.len()..pos.len() + upper.len();
    pos.extend(upper);
    // the box planes lie a radius outside the wall spheres' centres
    let sim_box = SimBox::slab(lx, ly, z_lower - R, z_upper + R).unwrap();
    (pos, lo, hi, sim_box)
}

#[test]
fn chain_spanning_between_two_walls_of_wall_spheres() {
    let n = 8;
    let (pos, lo, hi, sim_box) = walled_chain(n);
    let radii = vec![R; pos.len()];
    let snap = Snapshot::new(&pos, &radii, sim_box)
        .unwrap()
        .with_walls(lo.clone(), hi.clone())
        .unwrap();
    assert_eq!(snap.member_count(), n);

    let c = contacts(&snap, ContactRule::default());
    // the wall spheres touch each other (1 um pitch), but those contacts are not counted
    assert_eq!(c.particle_particle, n - 1);
    assert_eq!(c.particle_wall, 2);
    assert_eq!((c.lower_wall, c.upper_wall), (1, 1));
    let walls: Vec<_> = c
        .contacts
        .iter()
        .filter(|k| matches!(k.kind, ContactKind::ParticleWall(_)))
        .collect();
    assert_eq!(walls.len(), 2);
    for k in walls {
        assert!(k.i < n);
        let expected = if k.i == 0 { Wall::Lower } else { Wall::Upper };
        assert_eq!(k.kind, ContactKind::ParticleWall(expected));
        assert!(if k.i == 0 {
            lo.contains(&k.j)
        } else {
            hi.contains(&k.j)
        });
    }

    let r = clusters(&snap, by_contact(), DVec3::Z).unwrap();
    assert_eq!(r.clusters.len(), 1);
    assert_eq!(r.spanning, 1);
    assert!(r.clusters[0].spans_gap());
    assert_eq!(r.chains.len(), 1);
    assert_eq!(r.chains[0].length, n);
    // wall particles belong to no cluster
    assert!(r.cluster_of[n..].iter().all(Option::is_none));

    // one sphere short of the upper wall: touches only the lower one, spans nothing
    let pos_short: Vec<DVec3> = pos
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != n - 1)
        .map(|(_, p)| *p)
        .collect();
    let radii_short = vec![R; pos_short.len()];
    let shifted = |r: &std::ops::Range<usize>| r.start - 1..r.end - 1;
    let snap_short = Snapshot::new(&pos_short, &radii_short, sim_box)
        .unwrap()
        .with_walls(shifted(&lo), shifted(&hi))
        .unwrap();
    let r = clusters(&snap_short, by_contact(), DVec3::Z).unwrap();
    assert_eq!(r.spanning, 0);
    assert!(r.clusters[0].touches_lower && !r.clusters[0].touches_upper);
    assert_eq!(
        contacts(&snap_short, ContactRule::default()).particle_wall,
        1
    );
}

#[test]
fn chain_spanning_between_wall_planes_without_wall_spheres() {
    // 6 touching spheres filling a 6 um gap from plane to plane
    let sim_box = SimBox::slab(10e-6, 10e-6, 0.0, 6e-6).unwrap();
    let pos = chain(6, DVec3::new(5e-6, 5e-6, R), DVec3::Z);
    let snap = Snapshot::new(&pos, &[R; 6], sim_box).unwrap();
    let r = clusters(&snap, by_contact(), DVec3::Z).unwrap();
    assert_eq!((r.clusters.len(), r.spanning), (1, 1));
    assert_eq!(contacts(&snap, ContactRule::default()).particle_wall, 0);
    // lifted by 0.05 um (10 % of R, beyond the 2 % tolerance) it no longer reaches the
    // lower plane, and now touches only the upper one
    let lifted: Vec<DVec3> = chain(6, DVec3::new(5e-6, 5e-6, R + 0.05e-6), DVec3::Z);
    let snap = Snapshot::new(&lifted, &[R; 6], sim_box).unwrap();
    let r = clusters(&snap, by_contact(), DVec3::Z).unwrap();
    assert_eq!(r.spanning, 0);
    assert!(!r.clusters[0].touches_lower && r.clusters[0].touches_upper);
}

#[test]
fn chain_across_the_periodic_x_face_is_one_cluster() {
    let sim_box = SimBox::slab(10e-6, 10e-6, 0.0, 5e-6).unwrap();
    // 5 touching spheres along x at x = 8, 9, 10 = 0, 1, 2 um (wrapped into the box)
    let pos: Vec<DVec3> = chain(5, DVec3::new(8e-6, 5e-6, 2.5e-6), DVec3::X)
        .into_iter()
        .map(|p| sim_box.wrap(p))
        .collect();
    assert!(pos.iter().all(|p| p.x >= 0.0 && p.x < 10e-6));
    let snap = Snapshot::new(&pos, &[R; 5], sim_box).unwrap();
    let c = contacts(&snap, ContactRule::default());
    assert_eq!(c.particle_particle, 4);
    let r = clusters(&snap, by_contact(), DVec3::X).unwrap();
    assert_eq!(r.clusters.len(), 1);
    assert_eq!(r.chains.len(), 1);
    // the end-to-end vector is unwrapped: 4 um along x, not across the box
    let ch = &r.chains[0];
    assert!((ch.end_to_end.length() - 4e-6).abs() < 1e-15);
    assert!((ch.cos_to_field - 1.0).abs() < 1e-12);
    // the same scene in an open box (no periodicity) falls apart at the face
    let open = Snapshot::new(&pos, &[R; 5], SimBox::open()).unwrap();
    assert_eq!(
        clusters(&open, by_contact(), DVec3::X)
            .unwrap()
            .clusters
            .len(),
        2
    );
}

/// Uniform points in the slab `sim_box` (ideal gas) of radius `r`.
fn ideal_gas(n: usize, sim_box: &SimBox, seed: u64) -> Vec<DVec3> {
    let mut rng = Rng::new(seed);
    let (lo, hi) = (sim_box.lo(), sim_box.hi());
    (0..n)
        .map(|_| {
            DVec3::new(
                rng.range(lo.x, hi.x),
                rng.range(lo.y, hi.y),
                rng.range(lo.z, hi.z),
            )
        })
        .collect()
}

#[test]
fn dilute_ideal_gas_has_flat_g_and_isotropic_pairs() {
    // N = 3000 points in a 20 x 20 x 20 um slab, radius 10 nm: phi = 1.6e-6, and the
    // expected number of pairs within 20 nm is N^2/2 * (4/3 pi (20 nm)^3) / V ~ 2e-5.
    let sim_box = SimBox::slab(20e-6, 20e-6, 0.0, 20e-6).unwrap();
    let n = 3000;
    let r = 10e-9;
    let pos = ideal_gas(n, &sim_box, 7);
    let radii = vec![r; n];
    let snap = Snapshot::new(&pos, &radii, sim_box).unwrap();
    let c = contacts(&snap, ContactRule::default());
    assert_eq!(c.contacts.len(), 0);
    let cl = clusters(&snap, by_contact(), DVec3::Z).unwrap();
    assert_eq!((cl.clusters.len(), cl.chains.len(), cl.largest), (n, 0, 1));

    // g(r) on 20 bins of 0.5 um up to 10 um (half the periodic length). The expected pair
    // count of a bin, N^2/(2V) 4 pi r^2 dr (1 - r/(2h)), grows from 3.4e4 (3 to 3.5 um) to
    // 2.5e5 (9.5 to 10 um): Poisson errors of 0.5 % to 0.2 % per bin. Tolerances: every bin
    // beyond 3 um within 4 % (8 sigma at 3 um), and the pooled ratio of those bins within
    // 1 % (pair counts sharing particles are not independent, so no sigma is claimed;
    // observed -0.2 %, worst bin 1.0 %). Without the slab's wall factor 1 - r/(2h) the
    // pooled ratio would be about 0.81.
    let g = radial_distribution(&snap, 10e-6, 20, None).unwrap();
    assert_eq!(g.particles, n);
    assert!((g.volume - 8e-15).abs() < 1e-27);
    let (mut got, mut want) = (0.0, 0.0);
    for k in 6..20 {
        assert!((g.g[k] - 1.0).abs() < 0.04, "g({}) = {}", g.r[k], g.g[k]);
        got += g.counts[k] as f64;
        want += g.counts[k] as f64 / g.g[k];
    }
    assert!((got / want - 1.0).abs() < 0.01, "pooled g = {}", got / want);
    let worst = (6..20).map(|k| (g.g[k] - 1.0).abs()).fold(0.0, f64::max);
    eprintln!(
        "g beyond 3 um: pooled {:.4}, worst bin off by {worst:.4}; counts {} (3 um) to {} (10 um)",
        got / want,
        g.counts[6],
        g.counts[19]
    );

    // Pair orientations against z, 10 bins of |cos theta|. An unbounded ideal gas gives a
    // flat density 1. Between the walls a pair at distance r and |cos| = c survives with
    // probability 1 - r c/h, so within the cut-off r_c the density is
    // p(c) = (1 - a c)/(1 - a/2) with a = 3 r_c/(4 h) = 0.1875 (the r^2-weighted mean of r,
    // over h): from 1.09 at c = 0.05 down to 0.91 at c = 0.95. Pairs within 5 um: about
    // N^2/(2V) 4 pi (r_c^3/3 - r_c^4/(8h)) ~ 2.7e5, 2.7e4 per bin, a Poisson error of
    // 0.6 % per bin: tolerance 0.03 (5 sigma).
    let a = pair_orientation(&snap, 5e-6, DVec3::Z, 10).unwrap();
    assert!(a.pairs > 250_000, "{}", a.pairs);
    let mean: f64 = a.density.iter().sum::<f64>() / 10.0;
    assert!((mean - 1.0).abs() < 1e-12);
    let slope = 0.75 * 5e-6 / 20e-6;
    for (k, d) in a.density.iter().enumerate() {
        let want = (1.0 - slope * a.cos_theta[k]) / (1.0 - 0.5 * slope);
        assert!((d - want).abs() < 0.03, "bin {k}: {d} vs {want}");
    }
    eprintln!("orientation: {} pairs, density {:.3?}", a.pairs, a.density);
}

#[test]
fn aligned_chains_pile_up_at_cos_one() {
    // 16 parallel chains of 10 along z on a 4 x 4 grid of 3 um pitch
    let mut pos = Vec::new();
    for i in 0..4 {
        for j in 0..4 {
            pos.extend(chain(
                10,
                DVec3::new(3e-6 * i as f64, 3e-6 * j as f64, 0.0),
                DVec3::Z,
            ));
        }
    }
    let radii = vec![R; pos.len()];
    let snap = Snapshot::new(&pos, &radii, SimBox::open()).unwrap();
    let a = pair_orientation(&snap, 1.5e-6, DVec3::Z, 4).unwrap();
    // nearest neighbours only (3 um pitch > 1.5 um): 16 * 9 bonds, all at |cos| = 1
    assert_eq!(a.pairs, 144);
    assert_eq!(a.counts, vec![0, 0, 0, 144]);
    let s = summary(&snap, ContactRule::default(), DVec3::Z, 10.0).unwrap();
    assert_eq!((s.clusters, s.chains, s.largest_cluster), (16, 16, 10));
    assert_eq!(s.aligned_fraction, 1.0);
}

#[test]
fn magnetic_members_only() {
    // particles 0..3 magnetic, 3 non-magnetic bridging to a fourth non-magnetic one
    let pos = chain(5, DVec3::ZERO, DVec3::Z);
    let snap = Snapshot::new(&pos, &[R; 5], SimBox::open())
        .unwrap()
        .with_magnetic(3)
        .unwrap();
    assert_eq!(clusters(&snap, by_contact(), DVec3::Z).unwrap().largest, 5);
    let mag = snap.with_members(Members::Magnetic);
    assert_eq!(mag.member_count(), 3);
    assert_eq!(contacts(&mag, ContactRule::default()).particle_particle, 2);
    assert_eq!(clusters(&mag, by_contact(), DVec3::Z).unwrap().largest, 3);
}

#[test]
fn bad_input_is_rejected_with_typed_errors() {
    let pos = [DVec3::ZERO, DVec3::Z * 1e-6];
    let open = SimBox::open();
    assert!(matches!(
        Snapshot::new(&pos, &[R], open),
        Err(AnalysisError::LengthMismatch {
            positions: 2,
            radii: 1
        })
    ));
    for bad in [0.0, -R, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Snapshot::new(&pos, &[R, bad], open),
            Err(AnalysisError::BadRadius { index: 1, .. })
        ));
    }
    let inf = [DVec3::ZERO, DVec3::new(0.0, f64::INFINITY, 0.0)];
    assert!(matches!(
        Snapshot::new(&inf, &[R; 2], open),
        Err(AnalysisError::NonFinitePosition { index: 1, .. })
    ));
    let snap = Snapshot::new(&pos, &[R; 2], open).unwrap();
    // ranges out of bounds, or overlapping walls
    assert!(matches!(
        snap.clone().with_walls(1..3, 0..0),
        Err(AnalysisError::BadRange {
            what: "lower wall",
            ..
        })
    ));
    assert!(matches!(
        snap.clone().with_magnetic(3),
        Err(AnalysisError::BadRange {
            what: "magnetic particles",
            ..
        })
    ));
    assert!(snap.clone().with_walls(1..2, 0..0).is_ok());
    assert!(matches!(
        snap.clone().with_walls(0..2, 1..2),
        Err(AnalysisError::BadRange {
            what: "upper wall",
            ..
        })
    ));
    assert!(ContactRule::new(-0.1).is_err() && ContactRule::new(f64::NAN).is_err());
    let c = contacts(&snap, ContactRule::default());
    assert!(matches!(
        c.aligned(DVec3::ZERO, 30.0),
        Err(AnalysisError::BadDirection { .. })
    ));
    assert!(c.aligned(DVec3::Z, f64::NAN).is_err() && c.aligned(DVec3::Z, 91.0).is_err());
    assert!(clusters(&snap, Linkage::Distance(f64::NAN), DVec3::Z).is_err());
    assert!(clusters(
        &snap,
        Linkage::Distance(1e-6),
        DVec3::new(f64::NAN, 0.0, 0.0)
    )
    .is_err());
    // g(r): an open box needs a volume; a periodic box limits the range; bins
    assert!(matches!(
        radial_distribution(&snap, 1e-6, 10, None),
        Err(AnalysisError::VolumeRequired)
    ));
    assert!(radial_distribution(&snap, 1e-6, 10, Some(-1.0)).is_err());
    assert!(matches!(
        radial_distribution(&snap, 1e-6, 0, Some(1e-15)),
        Err(AnalysisError::BadBins { bins: 0 })
    ));
    let slab = SimBox::slab(4e-6, 6e-6, 0.0, 10e-6).unwrap();
    let in_slab = Snapshot::new(&pos, &[R; 2], slab).unwrap();
    assert!(matches!(
        radial_distribution(&in_slab, 2.5e-6, 10, None),
        Err(AnalysisError::CutoffTooLong { limit, .. }) if limit == 2e-6
    ));
    assert!(pair_orientation(&in_slab, 2.5e-6, DVec3::Z, 4).is_err());
    let one = Snapshot::new(&pos[..1], &[R], slab).unwrap();
    assert!(matches!(
        radial_distribution(&one, 1e-6, 10, None),
        Err(AnalysisError::TooFewParticles { got: 1, .. })
    ));
    // error messages say what to fix
    let msg = radial_distribution(&snap, 1e-6, 10, None)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("volume"), "{msg}");
}
