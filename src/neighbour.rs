//! Neighbour search: the crate's one cell grid geometry, used by [`NeighbourList`] (all
//! candidate pairs for short-range forces, with a Verlet skin) and [`CellGrid`] (particles
//! near a point, with insertion and removal: random sequential addition, Monte Carlo).
//!
//! For [`NeighbourList`], a pair $(i, j)$ is a *candidate* when its minimum-image centre distance is below the
//! contact distance plus the skin,
//!
//! $$ r_{ij} < R_i + R_j + s, $$
//!
//! so a contact force ([`crate::Hertz`]) only has to test the candidates as long as no
//! particle has moved more than $s/2$ since the list was built
//! ([`NeighbourList::needs_rebuild`]).
//!
//! The cells are at least $2R_\mathrm{max} + s$ wide (the largest contact distance plus the
//! skin), so every candidate lies in the same or an adjacent cell whatever the mix of
//! radii. The build is $O(N)$: a counting sort of the particles into cells (with
//! cell-ordered copies of the wrapped positions), then each cell is compared with its 27
//! neighbouring cells (fewer when the grid is only one or two cells wide), each pair
//! tested once. In a periodic slab the
//! cells tile $[0, l_x)\times[0, l_y)$ and wrap; in z (and in all directions of an open box)
//! they cover the bounding box of the particles. The number of cells is capped at about
//! $8N$ (cells are enlarged for sparse, spread-out scenes), which keeps memory $O(N)$.
//!
//! Pairs of two fixed particles (indices `>= n_mobile`, e.g. two wall particles) are left
//! out: their contact force never changes the dynamics.
//!
//! Minimum image is exact when the periodic lengths exceed twice the cut-off, $l_x, l_y >
//! 2(2R_\mathrm{max} + s)$; for smaller boxes a pair is listed once, at its nearest image.

use glam::DVec3;

use crate::error::ParameterError;
use crate::geometry::SimBox;
use crate::validate::{finite_vec, non_negative, positive};

/// Candidate pairs `(i, j)`, `i < j`, of particles that may be in contact, built by a cell
/// list and reused while no particle moved more than half the skin.
///
/// The list owns its scratch buffers: rebuilding it for the same number of particles does
/// not allocate (once the pair buffer has grown to its working size).
///
/// ```
/// use mrfluid::{glam::DVec3, neighbour::NeighbourList, SimBox};
/// let r = 0.5e-6;
/// let sim_box = SimBox::slab(10e-6, 10e-6, 0.0, 5e-6)?;
/// // particles 0 and 1 touch through the periodic x face, particle 2 is far away
/// let pos = [
///     DVec3::new(0.2e-6, 5e-6, 2e-6),
///     DVec3::new(9.3e-6, 5e-6, 2e-6),
///     DVec3::new(5e-6, 5e-6, 2e-6),
/// ];
/// let mut list = NeighbourList::new(0.1e-6)?;
/// list.rebuild(&pos, &[r; 3], 3, &sim_box);
/// assert_eq!(list.pairs(), &[(0, 1)]);
/// assert!(!list.needs_rebuild(&pos));
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Default)]
pub struct NeighbourList {
    pairs: Vec<(u32, u32)>,
    skin: f64,
    cutoff: f64,
    built: bool,
    rebuilds: u64,
    reference: Vec<DVec3>,
    reference_box: SimBox,
    grid: [usize; 3],
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    sorted_pos: Vec<DVec3>,
    sorted_radii: Vec<f64>,
}

/// Geometry of the cell grid along one axis.
#[derive(Debug, Clone, Copy)]
struct Axis {
    origin: f64,
    width: f64,
    cells: usize,
    periodic: bool,
}

impl Axis {
    fn new(lo: f64, length: f64, min_width: f64, periodic: bool) -> Self {
        let cells = if length.is_finite() && min_width > 0.0 {
            // at least one cell; floor so the width is never below the cut-off
            ((length / min_width).floor() as usize).max(1)
        } else {
            1
        };
        Self {
            origin: lo,
            width: if cells > 1 {
                length / cells as f64
            } else {
                f64::INFINITY
            },
            cells,
            periodic,
        }
    }

    #[inline]
    fn index(&self, x: f64) -> usize {
        if self.cells == 1 {
            return 0;
        }
        let t = if self.periodic {
            (x - self.origin).rem_euclid(self.width * self.cells as f64)
        } else {
            x - self.origin
        };
        // `as usize` saturates (negative and NaN give 0); clamp the top edge
        ((t / self.width) as usize).min(self.cells - 1)
    }

    /// The distinct neighbour cells of cell `c` (itself included), at most three.
    #[inline]
    fn neighbours(&self, c: usize) -> ([usize; 3], usize) {
        let n = self.cells;
        let mut out = [c; 3];
        let mut len = 1;
        let mut push = |v: usize| {
            if !out[..len].contains(&v) {
                out[len] = v;
                len += 1;
            }
        };
        if self.periodic {
            push((c + n - 1) % n);
            push((c + 1) % n);
        } else {
            if c > 0 {
                push(c - 1);
            }
            if c + 1 < n {
                push(c + 1);
            }
        }
        (out, len)
    }
}

impl Axis {
    /// The neighbour cells of cell `c` along this axis as at most two runs of consecutive
    /// cells `(first, last)`, covering each neighbour once.
    #[inline]
    fn neighbour_runs(&self, c: usize) -> ([(usize, usize); 2], usize) {
        let n = self.cells;
        if self.periodic {
            if n <= 3 {
                ([(0, n - 1), (0, 0)], 1)
            } else if c == 0 {
                ([(0, 1), (n - 1, n - 1)], 2)
            } else if c == n - 1 {
                ([(n - 2, n - 1), (0, 0)], 2)
            } else {
                ([(c - 1, c + 1), (0, 0)], 1)
            }
        } else {
            ([(c.saturating_sub(1), (c + 1).min(n - 1)), (0, 0)], 1)
        }
    }
}

impl NeighbourList {
    /// An empty list with Verlet skin `skin` \[m\] (the extra distance beyond contact within
    /// which pairs are listed). A skin of a few percent to a tenth of the radius is typical:
    /// larger skins rebuild less often but list more pairs.
    ///
    /// # Errors
    /// [`ParameterError::Negative`] for a negative or non-finite skin.
    pub fn new(skin: f64) -> Result<Self, ParameterError> {
        let skin = non_negative("neighbour skin [m]", skin)?;
        Ok(Self {
            skin,
            ..Self::default()
        })
    }

    /// The candidate pairs `(i, j)` with `i < j`; a force field must still test the
    /// distance.
    pub fn pairs(&self) -> &[(u32, u32)] {
        &self.pairs
    }

    /// Number of candidate pairs.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether there are no candidate pairs.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// The skin \[m\].
    pub fn skin(&self) -> f64 {
        self.skin
    }

    /// The listing distance of the last build, $2R_\mathrm{max} + s$ \[m\] (the largest
    /// pair cut-off; also the smallest cell width).
    pub fn cutoff(&self) -> f64 {
        self.cutoff
    }

    /// Cells along x, y and z in the last build.
    pub fn grid(&self) -> [usize; 3] {
        self.grid
    }

    /// How many times the list was rebuilt.
    pub fn rebuild_count(&self) -> u64 {
        self.rebuilds
    }

    /// Whether the list must be rebuilt before it is used with `positions` \[m\]: it was
    /// never built, the particle count changed, or some particle moved (minimum image) by
    /// more than half the skin since the last build.
    ///
    /// All particles are checked, not only the mobile ones, so that wall particles with a
    /// prescribed motion (a sheared wall) also trigger a rebuild.
    pub fn needs_rebuild(&self, positions: &[DVec3]) -> bool {
        if !self.built || positions.len() != self.reference.len() {
            return true;
        }
        let limit2 = 0.25 * self.skin * self.skin;
        positions
            .iter()
            .zip(&self.reference)
            .any(|(&p, &q)| !(self.reference_box.minimum_image(p - q).length_squared() <= limit2))
    }

    /// Rebuilds the list for `positions` \[m\] and `radii` \[m\] in `sim_box`. Particles
    /// `n_mobile..` are fixed: pairs of two fixed particles are not listed.
    ///
    /// Non-finite positions are binned into an edge cell and never paired (their distance
    /// test fails). The build does not allocate when the particle count is unchanged and
    /// the pair buffer is already large enough.
    ///
    /// # Panics
    /// If `radii.len() != positions.len()`, or if there are more than `u32::MAX` particles.
    pub fn rebuild(
        &mut self,
        positions: &[DVec3],
        radii: &[f64],
        n_mobile: usize,
        sim_box: &SimBox,
    ) {
        assert_eq!(
            positions.len(),
            radii.len(),
            "NeighbourList::rebuild: one radius per position"
        );
        let n = positions.len();
        assert!(n <= u32::MAX as usize, "NeighbourList: too many particles");
        let n_mobile = n_mobile.min(n);
        self.pairs.clear();
        self.reference.clear();
        self.reference.extend_from_slice(positions);
        self.reference_box = *sim_box;
        self.built = true;
        self.rebuilds += 1;

        let r_max = radii
            .iter()
            .copied()
            .filter(|r| r.is_finite())
            .fold(0.0_f64, f64::max);
        self.cutoff = 2.0 * r_max + self.skin;
        if n < 2 || n_mobile == 0 {
            self.grid = [1; 3];
            return;
        }

        let axes = self.grid_axes(positions, sim_box, n);
        self.grid = [axes[0].cells, axes[1].cells, axes[2].cells];
        let n_cells = self.grid.iter().product::<usize>();

        // counting sort of the particles into cells
        self.cell_of.clear();
        self.cell_start.clear();
        self.cell_start.resize(n_cells + 1, 0);
        for p in positions {
            let c = axes[0].index(p.x)
                + axes[0].cells * (axes[1].index(p.y) + axes[1].cells * axes[2].index(p.z));
            self.cell_of.push(c as u32);
            self.cell_start[c + 1] += 1;
        }
        for c in 0..n_cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.sorted.clear();
        self.sorted.resize(n, 0);
        {
            // reuse cell_start[c] as the insertion cursor, then restore it
            for (i, &c) in self.cell_of.iter().enumerate() {
                let slot = &mut self.cell_start[c as usize];
                self.sorted[*slot as usize] = i as u32;
                *slot += 1;
            }
            for c in (1..=n_cells).rev() {
                self.cell_start[c] = self.cell_start[c - 1];
            }
            self.cell_start[0] = 0;
        }

        // cell-ordered copies of the wrapped positions and the radii: the pair loop then
        // reads memory in order, and two wrapped coordinates differ by less than a period,
        // so one conditional shift gives the minimum image
        let periodic = sim_box.is_periodic_xy();
        let (blo, period) = (sim_box.lo(), sim_box.lengths());
        self.sorted_pos.clear();
        self.sorted_radii.clear();
        for &k in &self.sorted {
            let mut p = positions[k as usize];
            if periodic {
                p.x = blo.x + (p.x - blo.x).rem_euclid(period.x);
                p.y = blo.y + (p.y - blo.y).rem_euclid(period.y);
            }
            self.sorted_pos.push(p);
            self.sorted_radii.push(radii[k as usize]);
        }
        let image = |mut d: DVec3| {
            if periodic {
                if d.x > 0.5 * period.x {
                    d.x -= period.x;
                } else if d.x < -0.5 * period.x {
                    d.x += period.x;
                }
                if d.y > 0.5 * period.y {
                    d.y -= period.y;
                } else if d.y < -0.5 * period.y {
                    d.y += period.y;
                }
            }
            d
        };

        let skin = self.skin;
        let [nx, ny, _] = self.grid;
        // local borrows, so the loop keeps the slices in registers
        let (start, sorted) = (&self.cell_start[..], &self.sorted[..]);
        let (sp, sr) = (&self.sorted_pos[..], &self.sorted_radii[..]);
        let pairs = &mut self.pairs;
        for c in 0..n_cells {
            let (a0, a1) = (start[c] as usize, start[c + 1] as usize);
            if a0 == a1 {
                continue;
            }
            let (cx, cy, cz) = (c % nx, (c / nx) % ny, c / (nx * ny));
            let (xs, lx) = axes[0].neighbour_runs(cx);
            let (ys, ly) = axes[1].neighbours(cy);
            let (zs, lz) = axes[2].neighbours(cz);
            for &z in &zs[..lz] {
                for &y in &ys[..ly] {
                    let row = nx * (y + ny * z);
                    // neighbouring cells along x are contiguous in the sorted order
                    for &(x_first, x_last) in &xs[..lx] {
                        let (b0, b1) = (
                            start[row + x_first] as usize,
                            start[row + x_last + 1] as usize,
                        );
                        // every cell pair is visited from both sides: keep the visit with
                        // the larger sorted index second, so each pair is tested once
                        for ka in a0..a1 {
                            let i = sorted[ka];
                            let i_fixed = i as usize >= n_mobile;
                            let (pi, ri) = (sp[ka], sr[ka] + skin);
                            for kb in b0.max(ka + 1)..b1 {
                                let j = sorted[kb];
                                if i_fixed && j as usize >= n_mobile {
                                    continue;
                                }
                                let cut = ri + sr[kb];
                                let d = image(pi - sp[kb]);
                                if d.length_squared() < cut * cut {
                                    pairs.push(if i < j { (i, j) } else { (j, i) });
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// The positions \[m\] of the last build (`None` before the first): the reference of the
    /// rebuild schedule, saved by a checkpoint so that a restored run rebuilds when the
    /// saved one would.
    pub(crate) fn reference(&self) -> Option<&[DVec3]> {
        self.built.then_some(&self.reference[..])
    }

    /// Rebuilds if [`needs_rebuild`](Self::needs_rebuild); returns whether it did.
    pub fn update(
        &mut self,
        positions: &[DVec3],
        radii: &[f64],
        n_mobile: usize,
        sim_box: &SimBox,
    ) -> bool {
        let stale = self.needs_rebuild(positions);
        if stale {
            self.rebuild(positions, radii, n_mobile, sim_box);
        }
        stale
    }

    /// The cell grid: periodic axes tile the box, the others the particles' bounding box.
    fn grid_axes(&self, positions: &[DVec3], sim_box: &SimBox, n: usize) -> [Axis; 3] {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in positions.iter().filter(|p| p.is_finite()) {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if !(lo.x <= hi.x) {
            // no finite position at all
            lo = DVec3::ZERO;
            hi = DVec3::ZERO;
        }
        let periodic = sim_box.is_periodic_xy();
        let (blo, bhi) = (sim_box.lo(), sim_box.hi());
        let max_cells = (8 * n).max(64) as f64;
        let mut width = self.cutoff;
        loop {
            let axis = |k: usize, p: bool| {
                if p {
                    Axis::new(blo[k], bhi[k] - blo[k], width, true)
                } else {
                    Axis::new(lo[k], hi[k] - lo[k], width, false)
                }
            };
            let axes = [axis(0, periodic), axis(1, periodic), axis(2, false)];
            let total = axes.iter().map(|a| a.cells as f64).product::<f64>();
            if total <= max_cells || !(width > 0.0) {
                return axes;
            }
            // too many cells for the particle count (sparse scene): enlarge them
            width *= (total / max_cells).cbrt().max(1.01);
        }
    }
}

/// End of a linked list of [`CellGrid`].
const NONE: u32 = u32::MAX;

/// Most cells a [`CellGrid`] allocates (4 bytes each): finer grids are coarsened, evenly
/// along all axes, until they fit.
pub const MAX_GRID_CELLS: usize = 1 << 24;

/// A cell grid of particle indices for queries of the form "which particles may lie within
/// `min_width` of this point": random sequential addition, Monte Carlo overlap tests.
///
/// The grid covers the box `lo..hi` \[m\] with cells at least `min_width` \[m\] wide along
/// every axis that has more than one cell; periodic axes wrap (the box length is the
/// period), the others clamp points beyond `lo` or `hi` into their edge cells.
/// [`CellGrid::near`] lists the particles in the cell of a point and its neighbour cells
/// (27 in all, fewer along axes with fewer than three cells or at the edge of a
/// non-periodic axis; each cell once): a superset of the particles within `min_width` of
/// the point in the minimum-image distance of the periodic axes. The caller tests the
/// distance.
///
/// Insertion and removal are $O(1)$ (intrusive doubly linked lists: 4 bytes per cell and
/// 12 per index, with indices up to the largest inserted one). [`NeighbourList`] uses
/// the same cell geometry, but sorts all particles into cells at once for its pair
/// sweep, which is faster when every pair is wanted.
///
/// ```
/// use mrfluid::{glam::DVec3, neighbour::CellGrid, SimBox};
/// let sim_box = SimBox::slab(10e-6, 10e-6, 0.0, 5e-6)?;
/// let mut grid = CellGrid::for_box(&sim_box, 1e-6)?;
/// assert_eq!(grid.cells(), [10, 10, 5]);
/// grid.insert(0, DVec3::new(0.2e-6, 5e-6, 2e-6));
/// grid.insert(1, DVec3::new(9.7e-6, 5e-6, 2e-6)); // next to 0 through the periodic x face
/// grid.insert(2, DVec3::new(5e-6, 5e-6, 2e-6));
/// let mut near: Vec<usize> = grid.near(DVec3::new(0.0, 5e-6, 2e-6)).collect();
/// near.sort();
/// assert_eq!(near, [0, 1]);
/// assert!(grid.remove(1));
/// assert_eq!(grid.near(DVec3::new(0.0, 5e-6, 2e-6)).collect::<Vec<_>>(), [0]);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone)]
pub struct CellGrid {
    axes: [Axis; 3],
    min_width: f64,
    /// First index in each cell, or [`NONE`].
    head: Vec<u32>,
    next: Vec<u32>,
    prev: Vec<u32>,
    /// The cell of each index, or [`NONE`] when it is not in the grid.
    cell: Vec<u32>,
    len: usize,
}

impl CellGrid {
    /// An empty grid over `lo..hi` \[m\] with cells at least `min_width` \[m\] wide,
    /// periodic along the axes where `periodic` is true (period `hi - lo`). An axis whose
    /// length is below `min_width` (or zero, for a non-periodic axis) has one cell.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `min_width`, or
    /// `hi <= lo` along a periodic axis (no period); [`ParameterError::NotFinite`] for
    /// non-finite corners; [`ParameterError::Negative`] for `hi < lo` along a non-periodic
    /// axis.
    pub fn new(
        lo: DVec3,
        hi: DVec3,
        periodic: [bool; 3],
        min_width: f64,
    ) -> Result<Self, ParameterError> {
        let min_width = positive("cell grid minimum width [m]", min_width)?;
        finite_vec("cell grid lower corner [m]", lo)?;
        finite_vec("cell grid upper corner [m]", hi)?;
        let length = hi - lo;
        for k in 0..3 {
            if periodic[k] {
                positive("cell grid period hi - lo [m]", length[k])?;
            } else {
                non_negative("cell grid length hi - lo [m]", length[k])?;
            }
        }
        let mut width = min_width;
        let axes = loop {
            let axes = [0, 1, 2].map(|k| Axis::new(lo[k], length[k], width, periodic[k]));
            let total = axes.iter().map(|a| a.cells as f64).product::<f64>();
            if total <= MAX_GRID_CELLS as f64 {
                break axes;
            }
            width *= (total / MAX_GRID_CELLS as f64).cbrt().max(1.01);
        };
        let n_cells = axes.iter().map(|a| a.cells).product::<usize>();
        Ok(Self {
            axes,
            min_width,
            head: vec![NONE; n_cells],
            next: Vec::new(),
            prev: Vec::new(),
            cell: Vec::new(),
            len: 0,
        })
    }

    /// An empty grid over the slab `sim_box` (x and y periodic, z between the walls) with
    /// cells at least `min_width` \[m\] wide.
    ///
    /// # Errors
    /// [`ParameterError::Malformed`] for an open box (it has no extent: use
    /// [`CellGrid::new`] with the particles' bounds); those of [`CellGrid::new`].
    pub fn for_box(sim_box: &SimBox, min_width: f64) -> Result<Self, ParameterError> {
        if !sim_box.is_periodic_xy() || !sim_box.lengths().is_finite() {
            return Err(ParameterError::Malformed {
                name: "cell grid box",
                reason: "an open box has no extent; use CellGrid::new with the particles' bounds",
            });
        }
        Self::new(sim_box.lo(), sim_box.hi(), [true, true, false], min_width)
    }

    /// Cells along x, y and z.
    pub fn cells(&self) -> [usize; 3] {
        self.axes.map(|a| a.cells)
    }

    /// The guaranteed smallest cell width \[m\] (the `min_width` of the constructor): every
    /// particle within this distance of a point is listed by [`CellGrid::near`].
    pub fn min_width(&self) -> f64 {
        self.min_width
    }

    /// The cell of point `p` \[m\] (`[ix, iy, iz]`): wrapped along periodic axes, clamped to
    /// the edge cells along the others; a non-finite coordinate gives cell 0 on its axis.
    pub fn cell_of(&self, p: DVec3) -> [usize; 3] {
        [
            self.axes[0].index(p.x),
            self.axes[1].index(p.y),
            self.axes[2].index(p.z),
        ]
    }

    #[inline]
    fn flat(&self, [ix, iy, iz]: [usize; 3]) -> usize {
        ix + self.axes[0].cells * (iy + self.axes[1].cells * iz)
    }

    /// Number of indices in the grid.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the grid holds no index.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether index `i` is in the grid.
    pub fn contains(&self, i: usize) -> bool {
        self.cell.get(i).is_some_and(|&c| c != NONE)
    }

    /// Puts index `i` into the cell of `p` \[m\]; an `i` already in the grid is moved
    /// there.
    ///
    /// # Panics
    /// If `i >= u32::MAX` (the lists store `u32` indices, as [`NeighbourList`] does).
    pub fn insert(&mut self, i: usize, p: DVec3) {
        assert!(i < NONE as usize, "CellGrid: index too large");
        if i >= self.cell.len() {
            self.cell.resize(i + 1, NONE);
            self.next.resize(i + 1, NONE);
            self.prev.resize(i + 1, NONE);
        }
        if self.cell[i] == NONE {
            self.len += 1;
        } else {
            self.unlink(i);
        }
        let c = self.flat(self.cell_of(p));
        let h = self.head[c];
        self.next[i] = h;
        self.prev[i] = NONE;
        if h != NONE {
            self.prev[h as usize] = i as u32;
        }
        self.head[c] = i as u32;
        self.cell[i] = c as u32;
    }

    /// Takes index `i` out of the grid; returns whether it was there.
    pub fn remove(&mut self, i: usize) -> bool {
        if !self.contains(i) {
            return false;
        }
        self.unlink(i);
        self.cell[i] = NONE;
        self.len -= 1;
        true
    }

    /// Removes every index (keeps the allocations).
    pub fn clear(&mut self) {
        self.head.fill(NONE);
        self.cell.fill(NONE);
        self.len = 0;
    }

    /// Unlinks `i` (which is in the grid) from its cell's list.
    fn unlink(&mut self, i: usize) {
        let (n, p) = (self.next[i], self.prev[i]);
        if p == NONE {
            self.head[self.cell[i] as usize] = n;
        } else {
            self.next[p as usize] = n;
        }
        if n != NONE {
            self.prev[n as usize] = p;
        }
    }

    /// The indices in the cell of `p` \[m\] and in its neighbour cells, each once, in no
    /// particular order: all particles within [`CellGrid::min_width`] of `p` (minimum image
    /// along periodic axes) and possibly others.
    pub fn near(&self, p: DVec3) -> Near<'_> {
        let [cx, cy, cz] = self.cell_of(p);
        let (xs, nx) = self.axes[0].neighbours(cx);
        let (ys, ny) = self.axes[1].neighbours(cy);
        let (zs, nz) = self.axes[2].neighbours(cz);
        let mut cells = [0u32; 27];
        let mut n_cells = 0;
        for &z in &zs[..nz] {
            for &y in &ys[..ny] {
                for &x in &xs[..nx] {
                    cells[n_cells] = self.flat([x, y, z]) as u32;
                    n_cells += 1;
                }
            }
        }
        Near {
            grid: self,
            cells,
            n_cells,
            next_cell: 0,
            node: NONE,
        }
    }
}

/// Iterator over the indices near a point, from [`CellGrid::near`].
#[derive(Debug, Clone)]
pub struct Near<'a> {
    grid: &'a CellGrid,
    cells: [u32; 27],
    n_cells: usize,
    next_cell: usize,
    node: u32,
}

impl Iterator for Near<'_> {
    type Item = usize;

    #[inline]
    fn next(&mut self) -> Option<usize> {
        while self.node == NONE {
            if self.next_cell == self.n_cells {
                return None;
            }
            self.node = self.grid.head[self.cells[self.next_cell] as usize];
            self.next_cell += 1;
        }
        let i = self.node;
        self.node = self.grid.next[i as usize];
        Some(i as usize)
    }
}
