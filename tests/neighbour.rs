//! Cell list against brute force (mixed radii, periodic faces, fixed particles, open
//! boxes, tiny grids), minimum image through the faces, rebuild criterion, buffer reuse;
//! the cell grid's neighbour query against brute force over cells and over minimum images
//! (periodic and walled axes, one- and two-cell axes), insertion and removal, bad input.

use std::collections::BTreeSet;

use mrfluid::glam::DVec3;
use mrfluid::neighbour::{CellGrid, NeighbourList, MAX_GRID_CELLS};
use mrfluid::rng::Rng;
use mrfluid::{ContactLaw, ForceContext, Hertz, SimBox};

/// All pairs i < j with minimum-image distance < R_i + R_j + skin, not both fixed, by a
/// double loop.
fn brute(
    pos: &[DVec3],
    radii: &[f64],
    n_mobile: usize,
    skin: f64,
    b: &SimBox,
) -> BTreeSet<(u32, u32)> {
    let mut out = BTreeSet::new();
    for i in 0..pos.len() {
        for j in (i + 1)..pos.len() {
            if i >= n_mobile && j >= n_mobile {
                continue;
            }
            let cut = radii[i] + radii[j] + skin;
            if b.separation(pos[i], pos[j]).length() < cut {
                out.insert((i as u32, j as u32));
            }
        }
    }
    out
}

fn listed(list: &NeighbourList) -> BTreeSet<(u32, u32)> {
    let set: BTreeSet<_> = list.pairs().iter().copied().collect();
    assert_eq!(set.len(), list.len(), "a pair is listed twice");
    assert!(list.pairs().iter().all(|&(i, j)| i < j));
    set
}

fn random_scene(
    rng: &mut Rng,
    n: usize,
    lo: DVec3,
    hi: DVec3,
    r_min: f64,
    r_max: f64,
) -> (Vec<DVec3>, Vec<f64>) {
    let pos = (0..n)
        .map(|_| {
            DVec3::new(
                rng.range(lo.x, hi.x),
                rng.range(lo.y, hi.y),
                rng.range(lo.z, hi.z),
            )
        })
        .collect();
    let radii = (0..n).map(|_| rng.range(r_min, r_max)).collect();
    (pos, radii)
}

#[test]
fn cell_list_equals_brute_force_in_periodic_slabs() {
    let mut rng = Rng::new(2024);
    // (lx, ly, n): boxes from one cell wide (every image in one cell) to many cells
    for &(lx, ly, n) in &[
        (2.5e-6, 2.5e-6, 20),
        (4e-6, 3e-6, 60),
        (6e-6, 5e-6, 150),
        (20e-6, 20e-6, 1500),
        (30e-6, 4e-6, 400),
    ] {
        let b = SimBox::slab(lx, ly, -1e-6, 5e-6).unwrap();
        let (mut pos, radii) = random_scene(
            &mut rng,
            n,
            DVec3::new(0.0, 0.0, -1e-6),
            DVec3::new(lx, ly, 5e-6),
            0.1e-6,
            0.6e-6,
        );
        // some positions outside the primary cell (unwrapped), and some exactly on faces
        pos[0].x += 3.0 * lx;
        pos[1].y -= 2.0 * ly;
        pos[2].x = 0.0;
        pos[3].x = lx;
        for n_mobile in [n, n / 2, 0] {
            for skin in [0.0, 0.05e-6, 0.3e-6] {
                let mut list = NeighbourList::new(skin).unwrap();
                list.rebuild(&pos, &radii, n_mobile, &b);
                let expect = brute(&pos, &radii, n_mobile, skin, &b);
                assert_eq!(
                    listed(&list),
                    expect,
                    "box {lx} x {ly}, n {n}, n_mobile {n_mobile}, skin {skin}"
                );
                if n_mobile == n && skin > 0.0 {
                    assert!(!expect.is_empty(), "test needs pairs");
                }
            }
        }
    }
}

#[test]
fn cell_list_equals_brute_force_in_open_boxes() {
    let mut rng = Rng::new(7);
    let b = SimBox::open();
    for &(extent, n) in &[(3e-6, 50), (15e-6, 800), (1e-3, 30)] {
        let (mut pos, radii) = random_scene(
            &mut rng,
            n,
            DVec3::splat(-extent),
            DVec3::splat(extent),
            0.2e-6,
            1.0e-6,
        );
        // a tight cluster far from the rest
        for p in pos.iter_mut().take(10) {
            *p = DVec3::splat(5.0 * extent) + 0.1 * (*p / extent) * 1e-6;
        }
        let mut list = NeighbourList::new(0.1e-6).unwrap();
        list.rebuild(&pos, &radii, n, &b);
        assert_eq!(listed(&list), brute(&pos, &radii, n, 0.1e-6, &b));
        // the grid stays O(N) however spread out the particles are
        let cells: usize = list.grid().iter().product();
        assert!(cells <= 8 * n.max(8), "grid {:?}", list.grid());
    }
}

#[test]
fn pair_across_the_periodic_face_is_found_and_pushed_apart() {
    let r = 0.5e-6;
    let (lx, ly) = (8e-6, 8e-6);
    let b = SimBox::slab(lx, ly, 0.0, 4e-6).unwrap();
    // 0.1 um from the x = 0 face and 0.85 um from the x = lx face: 0.95 um apart through
    // the face, an overlap of 50 nm
    let pos = [
        DVec3::new(0.1e-6, 3e-6, 2e-6),
        DVec3::new(lx - 0.85e-6, 3e-6, 2e-6),
    ];
    let radii = [r, r];
    let mut list = NeighbourList::new(0.05e-6).unwrap();
    list.rebuild(&pos, &radii, 2, &b);
    assert_eq!(list.pairs(), &[(0, 1)]);
    let d = b.separation(pos[0], pos[1]);
    assert!((d.x - 0.95e-6).abs() < 1e-20 && d.y == 0.0 && d.z == 0.0);

    let hertz = Hertz::new(1e9, 0.3).unwrap();
    let vel = [DVec3::ZERO; 2];
    let mut f = [DVec3::ZERO; 2];
    let stats = hertz.add_forces(
        &ForceContext::new(&pos, &vel, &radii)
            .with_box(&b)
            .with_neighbours(&list),
        &mut f,
    );
    // particle 0 is pushed towards +x (away from its image neighbour at x = -0.85 um),
    // particle 1 towards -x; the magnitude is the 50 nm Hertz force
    let expect = hertz.force_magnitude(r, r, 0.05e-6);
    // 1e-9: the overlap is 1 um - 0.95 um, recovered to ~1e-21 m
    assert!(
        (f[0].x - expect).abs() < 1e-9 * expect,
        "{} vs {expect}",
        f[0].x
    );
    assert!((f[1].x + expect).abs() < 1e-9 * expect);
    assert_eq!((f[0].y, f[0].z), (0.0, 0.0));
    assert_eq!(stats.contacts, 1);
    // without the box (open boundaries) the two are 6.05 um apart: no contact
    let mut f = [DVec3::ZERO; 2];
    hertz.add_forces(&ForceContext::new(&pos, &vel, &radii), &mut f);
    assert_eq!(f, [DVec3::ZERO; 2]);
}

#[test]
fn rebuild_criterion_and_buffer_reuse() {
    let skin = 0.2e-6;
    let b = SimBox::slab(10e-6, 10e-6, 0.0, 5e-6).unwrap();
    let mut rng = Rng::new(99);
    let (pos, radii) = random_scene(
        &mut rng,
        300,
        DVec3::ZERO,
        DVec3::new(10e-6, 10e-6, 5e-6),
        0.3e-6,
        0.5e-6,
    );
    let mut list = NeighbourList::new(skin).unwrap();
    assert!(list.needs_rebuild(&pos), "a new list is stale");
    assert!(list.update(&pos, &radii, 300, &b));
    assert!(!list.needs_rebuild(&pos));
    assert!(!list.update(&pos, &radii, 300, &b));
    assert_eq!(list.rebuild_count(), 1);

    // a displacement just below skin/2 keeps the list, just above needs a rebuild
    let mut moved = pos.clone();
    moved[17] += DVec3::new(0.0, 0.0999e-6, 0.0);
    assert!(!list.needs_rebuild(&moved));
    moved[17] += DVec3::new(0.0, 0.0002e-6, 0.0);
    assert!(list.needs_rebuild(&moved));
    // a wall particle (fixed) moving counts too (sheared walls)
    let mut moved = pos.clone();
    moved[299].x += 0.11e-6;
    assert!(list.needs_rebuild(&moved));
    // wrapping a particle through a periodic face is no displacement
    let mut wrapped = pos.clone();
    wrapped[5].x += 10e-6;
    wrapped[6].y -= 10e-6;
    assert!(!list.needs_rebuild(&wrapped));
    // a different particle count is stale
    assert!(list.needs_rebuild(&pos[..299]));

    // while the list is valid, every pair in contact is listed (the point of the skin)
    let mut rng = Rng::new(5);
    let mut jiggled = pos.clone();
    for p in &mut jiggled {
        *p += 0.099e-6 * rng.unit_vector();
    }
    assert!(!list.needs_rebuild(&jiggled));
    let listed = listed(&list);
    for pair in brute(&jiggled, &radii, 300, 0.0, &b) {
        assert!(listed.contains(&pair), "contact {pair:?} missed");
    }

    // rebuilding the same scene reuses the pair buffer
    list.rebuild(&jiggled, &radii, 300, &b);
    let ptr = list.pairs().as_ptr();
    for _ in 0..3 {
        list.rebuild(&jiggled, &radii, 300, &b);
        assert_eq!(list.pairs().as_ptr(), ptr);
    }
    assert_eq!(list.rebuild_count(), 5);
}

#[test]
fn degenerate_inputs() {
    let b = SimBox::slab(4e-6, 4e-6, 0.0, 2e-6).unwrap();
    let mut list = NeighbourList::new(0.1e-6).unwrap();
    list.rebuild(&[], &[], 0, &b);
    assert!(list.is_empty());
    list.rebuild(&[DVec3::ONE], &[1e-6], 1, &b);
    assert!(list.is_empty());
    // a non-finite position is never paired, and nothing panics
    let pos = [
        DVec3::new(1e-6, 1e-6, 1e-6),
        DVec3::new(f64::NAN, 1e-6, 1e-6),
        DVec3::new(1.5e-6, 1e-6, 1e-6),
    ];
    list.rebuild(&pos, &[0.5e-6; 3], 3, &b);
    assert_eq!(list.pairs(), &[(0, 2)]);
    // invalid skins
    assert!(NeighbourList::new(-1e-9).is_err());
    assert!(NeighbourList::new(f64::NAN).is_err());
    assert!(NeighbourList::new(f64::INFINITY).is_err());
}

/// Minimum-image separation in the box `lo..hi`, periodic along `periodic`.
fn grid_image(mut d: DVec3, lo: DVec3, hi: DVec3, periodic: [bool; 3]) -> DVec3 {
    for k in 0..3 {
        if periodic[k] {
            let l = hi[k] - lo[k];
            d[k] -= l * (d[k] / l).round();
        }
    }
    d
}

#[test]
fn cell_grid_near_equals_brute_force() {
    let w = 1.0e-6;
    let lo = DVec3::new(-1e-6, -2e-6, 0.5e-6);
    // one cell in x (shorter than w), two in y, five in z
    let hi = lo + DVec3::new(0.7e-6, 2.4e-6, 5.3e-6);
    let mut rng = Rng::new(5);
    for periodic in [
        [true, true, true],
        [true, true, false],
        [false, true, true],
        [false, false, false],
    ] {
        let mut grid = CellGrid::new(lo, hi, periodic, w).unwrap();
        assert_eq!(grid.cells(), [1, 2, 5]);
        // some points beyond the box: wrapped along periodic axes, clamped along the others
        let span = hi - lo;
        let pos: Vec<DVec3> = (0..300)
            .map(|_| {
                DVec3::new(
                    rng.range(lo.x - 0.3 * span.x, hi.x + 0.3 * span.x),
                    rng.range(lo.y - 0.3 * span.y, hi.y + 0.3 * span.y),
                    rng.range(lo.z - 0.3 * span.z, hi.z + 0.3 * span.z),
                )
            })
            .collect();
        for (i, p) in pos.iter().enumerate() {
            grid.insert(i, *p);
        }
        assert_eq!(grid.len(), pos.len());
        let mut excluded = 0;
        for _ in 0..200 {
            let q = DVec3::new(
                rng.range(lo.x - span.x, hi.x + span.x),
                rng.range(lo.y - span.y, hi.y + span.y),
                rng.range(lo.z - span.z, hi.z + span.z),
            );
            let near: Vec<usize> = grid.near(q).collect();
            let set: BTreeSet<usize> = near.iter().copied().collect();
            assert_eq!(set.len(), near.len(), "an index listed twice");
            // brute force over cells: the same or an adjacent cell (cyclically where
            // periodic) along every axis
            let (cq, n) = (grid.cell_of(q), grid.cells());
            let adjacent = |a: usize, b: usize, k: usize| {
                let d = a.abs_diff(b);
                d <= 1 || (periodic[k] && n[k] - d <= 1)
            };
            let by_cells: BTreeSet<usize> = (0..pos.len())
                .filter(|&j| {
                    let cj = grid.cell_of(pos[j]);
                    (0..3).all(|k| adjacent(cq[k], cj[k], k))
                })
                .collect();
            assert_eq!(set, by_cells, "periodic {periodic:?}, q {q}");
            excluded += pos.len() - set.len();
            // brute force over minimum images: every particle closer than the cell width
            // is listed (1e-9 below w, clear of the rounding of cell edges)
            for (j, p) in pos.iter().enumerate() {
                let d = grid_image(*p - q, lo, hi, periodic).length();
                if d < w * (1.0 - 1e-9) {
                    assert!(set.contains(&j), "periodic {periodic:?}: {j} at {d} missed");
                }
            }
        }
        assert!(excluded > 0, "the query must not list everything");
    }
}

#[test]
fn cell_grid_insert_move_remove() {
    let b = SimBox::slab(6e-6, 6e-6, 0.0, 3e-6).unwrap();
    let mut grid = CellGrid::for_box(&b, 1e-6).unwrap();
    assert_eq!(grid.cells(), [6, 6, 3]);
    assert_eq!(grid.min_width(), 1e-6);
    assert!(grid.is_empty());
    let a = DVec3::new(0.5e-6, 0.5e-6, 0.5e-6);
    let far = DVec3::new(3.5e-6, 3.5e-6, 2.5e-6);
    // indices need not be dense
    grid.insert(10, a);
    grid.insert(3, a);
    grid.insert(7, far);
    assert_eq!(grid.len(), 3);
    assert!(grid.contains(3) && grid.contains(7) && grid.contains(10));
    assert!(!grid.contains(4) && !grid.contains(1000));
    let near = |g: &CellGrid, p| g.near(p).collect::<BTreeSet<_>>();
    assert_eq!(near(&grid, a), BTreeSet::from([3, 10]));
    // moving: inserting again relocates, the count stays
    grid.insert(10, far);
    assert_eq!(grid.len(), 3);
    assert_eq!(near(&grid, a), BTreeSet::from([3]));
    assert_eq!(near(&grid, far), BTreeSet::from([7, 10]));
    // removal from the middle, the head and the tail of a cell's list
    grid.insert(8, far);
    assert!(grid.remove(10));
    assert!(!grid.remove(10), "removed twice");
    assert!(!grid.remove(99), "never inserted");
    assert_eq!(near(&grid, far), BTreeSet::from([7, 8]));
    assert!(grid.remove(8) && grid.remove(7));
    assert!(near(&grid, far).is_empty());
    assert_eq!(grid.len(), 1);
    grid.clear();
    assert!(grid.is_empty() && near(&grid, a).is_empty() && !grid.contains(3));
    grid.insert(3, a);
    assert_eq!(near(&grid, a), BTreeSet::from([3]));
    // a non-finite position is binned (into cell 0 of its axis) without a panic
    grid.insert(4, DVec3::new(f64::NAN, 0.5e-6, 0.5e-6));
    assert_eq!(grid.cell_of(DVec3::new(f64::NAN, 0.5e-6, 0.5e-6))[0], 0);
    assert!(grid.remove(4));
}

#[test]
fn cell_grid_bad_input_and_huge_grids() {
    let (lo, hi) = (DVec3::ZERO, DVec3::splat(1e-6));
    for w in [0.0, -1e-6, f64::NAN, f64::INFINITY] {
        assert!(CellGrid::new(lo, hi, [true; 3], w).is_err(), "width {w}");
    }
    assert!(CellGrid::new(DVec3::splat(f64::NAN), hi, [false; 3], 1e-7).is_err());
    assert!(CellGrid::new(lo, DVec3::new(1e-6, f64::INFINITY, 1e-6), [false; 3], 1e-7).is_err());
    // hi < lo, and a periodic axis without period
    assert!(CellGrid::new(hi, lo, [false; 3], 1e-7).is_err());
    let flat = DVec3::new(1e-6, 1e-6, 0.0);
    assert!(CellGrid::new(lo, flat, [true; 3], 1e-7).is_err());
    assert_eq!(
        CellGrid::new(lo, flat, [true, true, false], 1e-7)
            .unwrap()
            .cells(),
        [10, 10, 1]
    );
    assert!(CellGrid::for_box(&SimBox::OPEN, 1e-6).is_err());
    // a very fine grid is coarsened to at most MAX_GRID_CELLS cells, never below the
    // asked width (cells along an axis at most length / width)
    let grid = CellGrid::new(lo, hi, [true; 3], 1e-10).unwrap();
    let n = grid.cells();
    assert!(n.iter().product::<usize>() <= MAX_GRID_CELLS, "{n:?}");
    assert!(n.iter().all(|&c| c > 1 && c <= 10_000), "{n:?}");
}
