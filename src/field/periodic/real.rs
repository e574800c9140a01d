//! Real-space part of the dipolar Ewald sum: the screened pair terms within a cut-off,
//! over every periodic image that lies within it.
//!
//! With $B_0(r) = \operatorname{erfc}(\alpha r)/r$ and the recursion
//! $$ B_l(r) = \frac{1}{r^2}\left[(2l-1)B_{l-1}(r) + \frac{(2\alpha^2)^l}{\alpha\sqrt\pi}e^{-\alpha^2r^2}\right], $$
//! the screened field of dipole $j$ at separation $\mathbf r$ is
//! $\mathbf H = \frac{1}{4\pi}\left[B_2(\mathbf m_j\cdot\mathbf r)\mathbf r - B_1\mathbf m_j\right]$
//! and its contribution to $\nabla(\mathbf m_i\cdot\mathbf H)$ is
//! $\frac{1}{4\pi}\left[B_2\big((\mathbf m_i\cdot\mathbf m_j)\mathbf r + (\mathbf m_i\cdot\mathbf r)\mathbf m_j +
//! (\mathbf m_j\cdot\mathbf r)\mathbf m_i\big) - B_3(\mathbf m_i\cdot\mathbf r)(\mathbf m_j\cdot\mathbf r)\mathbf r\right]$
//! (Wang and Holm, J. Chem. Phys. 115, 6351, 2001). As $\alpha\to0$ these are the bare
//! dipole terms of Eqs. 3 and 8.

use glam::{DMat3, DVec3};

use std::f64::consts::PI;

use crate::field::lane::{Lane, Wide};

/// The screened radial functions $B_1, B_2, B_3$ at distance $r$ \[m\].
#[inline]
pub(crate) fn screened(alpha: f64, r2: f64) -> (f64, f64, f64) {
    let r = r2.sqrt();
    let ar = alpha * r;
    let inv_r2 = 1.0 / r2;
    let e = (-ar * ar).exp() / (alpha * PI.sqrt());
    let two_a2 = 2.0 * alpha * alpha;
    let b0 = libm::erfc(ar) / r;
    let b1 = (b0 + two_a2 * e) * inv_r2;
    let b2 = (3.0 * b1 + two_a2 * two_a2 * e) * inv_r2;
    let b3 = (5.0 * b2 + two_a2 * two_a2 * two_a2 * e) * inv_r2;
    (b1, b2, b3)
}

/// The screened radial functions in reduced form, $f_l(x) = B_l(r)\\,r^{2l+1}/(2l-1)!!$ at
/// $x = \alpha r$: smooth, $f_l(0) = 1$, decaying like $e^{-x^2}$, with
/// $$ f_1 = \operatorname{erfc} x + \frac{2x}{\sqrt\pi}e^{-x^2},\quad
/// f_2 = f_1 + \frac{4x^3}{3\sqrt\pi}e^{-x^2},\quad
/// f_3 = f_2 + \frac{8x^5}{15\sqrt\pi}e^{-x^2} $$
/// and derivatives $f_1^{\prime} = -\frac{4x^2}{\sqrt\pi}e^{-x^2}$,
/// $f_2^{\prime} = -\frac{8x^4}{3\sqrt\pi}e^{-x^2}$, $f_3^{\prime} = -\frac{16x^6}{15\sqrt\pi}e^{-x^2}$.
fn reduced(x: f64) -> ([f64; 3], [f64; 3]) {
    let e = (-x * x).exp() / PI.sqrt();
    let x2 = x * x;
    let f1 = libm::erfc(x) + 2.0 * x * e;
    let f2 = f1 + 4.0 / 3.0 * x * x2 * e;
    let f3 = f2 + 8.0 / 15.0 * x * x2 * x2 * e;
    let d1 = -4.0 * x2 * e;
    let d2 = -8.0 / 3.0 * x2 * x2 * e;
    let d3 = -16.0 / 15.0 * x2 * x2 * x2 * e;
    ([f1, f2, f3], [d1, d2, d3])
}

/// Intervals per unit of $x = \alpha r$ of [`ScreenedTable`]: cubic Hermite interpolation
/// of the $f_l$ on a spacing $\delta = 1/1024$ errs by at most
/// $\delta^4 \max|f_l^{(4)}|/384 \approx 10^{-13}$ (checked against the closed form in the
/// tests to $2\cdot10^{-13}$ absolute).
const TABLE_PER_UNIT: f64 = 1024.0;

/// Cubic Hermite tables of the reduced screened functions $f_1, f_2, f_3$ on
/// $0 \le \alpha r \le x_{\max}$: about four times cheaper per pair than `erfc` and `exp`.
#[derive(Debug, Clone, Default)]
pub(crate) struct ScreenedTable {
    alpha: f64,
    inv_dx: f64,
    /// Per interval, per function, the cubic's coefficients in the local offset
    /// $t \in [0, 1)$: `[f1: c0..c3, f2: c0..c3, f3: c0..c3]`.
    coeffs: Vec<[f64; 12]>,
}

impl ScreenedTable {
    /// Tables for splitting parameter `alpha` \[1/m\] up to the distance `r_max` \[m\].
    pub(crate) fn new(alpha: f64, r_max: f64) -> Self {
        let x_max = alpha * r_max;
        let n = ((x_max * TABLE_PER_UNIT).ceil() as usize).max(1) + 1;
        let dx = 1.0 / TABLE_PER_UNIT;
        let mut coeffs = Vec::with_capacity(n);
        let (mut f0, mut d0) = reduced(0.0);
        for k in 0..n {
            let (f1, d1) = reduced((k + 1) as f64 * dx);
            let mut c = [0.0; 12];
            for l in 0..3 {
                // Hermite cubic on t in [0, 1] with slopes scaled by dx.
                let (a, b) = (f0[l], f1[l]);
                let (sa, sb) = (d0[l] * dx, d1[l] * dx);
                c[4 * l] = a;
                c[4 * l + 1] = sa;
                c[4 * l + 2] = 3.0 * (b - a) - 2.0 * sa - sb;
                c[4 * l + 3] = 2.0 * (a - b) + sa + sb;
            }
            coeffs.push(c);
            (f0, d0) = (f1, d1);
        }
        Self {
            alpha,
            inv_dx: TABLE_PER_UNIT,
            coeffs,
        }
    }

    /// $B_1, B_2, B_3$ at squared distance `r2` \[m²\] (within the tabulated range).
    #[inline]
    pub(crate) fn at(&self, r2: f64) -> (f64, f64, f64) {
        let r = r2.sqrt();
        let u = self.alpha * r * self.inv_dx;
        let k = (u as usize).min(self.coeffs.len() - 1);
        let t = u - k as f64;
        let c = &self.coeffs[k];
        let f1 = c[0] + t * (c[1] + t * (c[2] + t * c[3]));
        let f2 = c[4] + t * (c[5] + t * (c[6] + t * c[7]));
        let f3 = c[8] + t * (c[9] + t * (c[10] + t * c[11]));
        let inv_r2 = 1.0 / r2;
        let inv_r3 = inv_r2 / r;
        let b1 = f1 * inv_r3;
        let b2 = 3.0 * f2 * inv_r3 * inv_r2;
        let b3 = 15.0 * f3 * inv_r3 * inv_r2 * inv_r2;
        (b1, b2, b3)
    }
}

/// Cell grid over a fully periodic box for the real-space sum.
#[derive(Debug, Clone, Default)]
pub(crate) struct RealSpace {
    lo: DVec3,
    lengths: DVec3,
    alpha: f64,
    cutoff: f64,
    cells: [usize; 3],
    reach: [i64; 3],
    /// Start of each cell in `order` (length cells + 1).
    start: Vec<usize>,
    /// Source indices sorted by cell.
    order: Vec<usize>,
    /// Wrapped source positions in `order`'s order.
    sorted_pos: Vec<DVec3>,
    sorted_mom: Vec<DVec3>,
    /// Cell of each source.
    cell_of: Vec<usize>,
    /// Positions the grid was built for (bitwise), to skip rebuilding.
    built_for: Vec<DVec3>,
    /// Pair terms per target while the geometry is unchanged, in one part per range of the
    /// targets (`cache_chunk` targets each), kept from call to call so that a rebuild
    /// after a move writes into memory already mapped.
    cache: Vec<CachePart>,
    /// The sorted source positions by coordinate (the neighbour search loads four at a
    /// time), each followed by [`LANES`] infinite entries (never within the cut-off).
    sorted_x: Vec<f64>,
    sorted_y: Vec<f64>,
    sorted_z: Vec<f64>,
    /// Whether the CPU runs AVX2: the cache's kernels then run in their AVX2 copy (the same
    /// results, bit for bit, as the baseline copy).
    avx2: bool,
    /// Wrapped position of every target slot (the origin of its cached separations).
    target_pos: Vec<DVec3>,
    /// Targets per part of `cache`.
    cache_chunk: usize,
    /// Per target slot: start and end of its pairs in its part's vector.
    cache_span: Vec<[usize; 2]>,
    cache_valid: bool,
    /// Tabulated radial functions (the fast method); `None`: `erfc` and `exp` per pair
    /// (the exact reference).
    table: Option<ScreenedTable>,
    /// The targets (sources with index below `targets_for`) in cell order: visited in this
    /// order, neighbouring targets read the same source cells (memory locality at large N).
    targets: Vec<usize>,
    /// Target count `targets` was built for (`usize::MAX`: stale).
    targets_for: usize,
    /// Real-space $\mathbf H$ per target slot, computed while the cache was built (the
    /// evaluation fused with the build, [`build_cache`](Self::build_cache)).
    fused_h: Vec<DVec3>,
    /// $\nabla(\mathbf m_i\cdot\mathbf H)$ per target slot, likewise (when asked for).
    fused_g: Vec<DVec3>,
}

/// One part of the pair cache (the pairs of a contiguous range of target slots), as
/// structure of arrays: per pair the source (its position in the sorted arrays), the
/// periodic image (period multiples; the separation is recomputed from the positions,
/// which costs less than storing it) and the screened radial functions $B_1, B_2, B_3$
/// divided by $4\pi$. Each target's pairs are padded with inert pairs (all $B_l = 0$) to a
/// multiple of [`LANES`], so that every evaluation runs in whole blocks of four.
///
/// The vectors are kept at least `len` long from call to call: a rebuild after a move
/// writes into memory already mapped, past `len` is scratch space for the neighbour search.
#[derive(Debug, Clone, Default)]
struct CachePart {
    len: usize,
    source: Vec<u32>,
    /// The shift's three period multiples as the low bytes (two's complement).
    shift: Vec<u32>,
    b1: Vec<f64>,
    b2: Vec<f64>,
    b3: Vec<f64>,
    /// Scratch: the cell runs of one target's search (source range, image origin, shift).
    cells: Vec<(usize, usize, DVec3, [i64; 3])>,
}

impl CachePart {
    /// Makes room for `extra` more pairs after `len` (scratch space, contents arbitrary).
    #[inline]
    fn room(&mut self, extra: usize) {
        let need = self.len + extra;
        if self.source.len() < need {
            // Growth by an eighth: amortized, and the capacity stays close to the budget.
            let n = need.max(self.source.len() + self.source.len() / 8);
            self.source.resize(n, 0);
            self.shift.resize(n, 0);
            self.b1.resize(n, 0.0);
            self.b2.resize(n, 0.0);
            self.b3.resize(n, 0.0);
        }
    }

    fn bytes(&self) -> usize {
        self.source.capacity() * 4
            + self.shift.capacity() * 4
            + (self.b1.capacity() + self.b2.capacity() + self.b3.capacity()) * 8
    }
}

/// One part's build job: the target slots `k0..k0 + spans.len()`, their pairs into
/// `part`, their spans, and the fused evaluation into `hs` (and `gs` with `moments`, the
/// targets' moments by source index); `per_target` is the expected pairs per target.
struct PartBuild<'a> {
    k0: usize,
    part: &'a mut CachePart,
    spans: &'a mut [[usize; 2]],
    hs: &'a mut [DVec3],
    gs: &'a mut [DVec3],
    moments: Option<&'a [DVec3]>,
    per_target: f64,
}

/// Pairs per block of the cache's evaluation (four `f64` lanes: one AVX2 register).
const LANES: usize = 4;

/// Four lanes, without fused multiply-adds: the same IEEE operations on every instruction
/// set, so the AVX2 and baseline copies of the kernels below agree bit for bit.
type W4 = Wide<LANES, false>;

/// Bytes per cached pair: source (4), image (4) and $B_1, B_2, B_3$ (24).
pub(crate) const PAIR_BYTES: usize = 32;

/// $1/(4\pi)$.
const INV_4PI: f64 = 1.0 / (4.0 * PI);

impl RealSpace {
    /// The grid for the box with corner `lo` \[m\] and edges `lengths` \[m\]; `tabulated`
    /// selects [`ScreenedTable`] over the closed form per pair.
    pub(crate) fn new(lo: DVec3, lengths: DVec3, alpha: f64, cutoff: f64, tabulated: bool) -> Self {
        let mut cells = [1usize; 3];
        let mut reach = [1i64; 3];
        for a in 0..3 {
            let l = lengths[a];
            // Cells at least half the cut-off wide (two cells of reach: with the cell-box
            // distance test below, about a third fewer candidates than cut-off-wide cells), at
            // most 256 per axis.
            let n = ((2.0 * l / cutoff).floor() as usize).clamp(1, 256);
            cells[a] = n;
            reach[a] = (cutoff / (l / n as f64)).ceil().max(1.0) as i64;
        }
        Self {
            lo,
            lengths,
            alpha,
            cutoff,
            cells,
            reach,
            table: tabulated.then(|| ScreenedTable::new(alpha, cutoff)),
            avx2: detect_avx2(),
            ..Self::default()
        }
    }

    fn cell_coords(&self, p: DVec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let u = ((p[a] - self.lo[a]) / self.lengths[a]).rem_euclid(1.0);
            c[a] = ((u * self.cells[a] as f64) as usize).min(self.cells[a] - 1);
        }
        c
    }

    fn wrap(&self, p: DVec3) -> DVec3 {
        let mut q = p;
        for a in 0..3 {
            q[a] = self.lo[a] + (p[a] - self.lo[a]).rem_euclid(self.lengths[a]);
            if q[a] >= self.lo[a] + self.lengths[a] {
                q[a] = self.lo[a];
            }
        }
        q
    }

    /// Sorts the sources into cells (skipped when the positions are bitwise unchanged).
    pub(crate) fn load(&mut self, positions: &[DVec3], moments: &[DVec3]) {
        let n = positions.len();
        if self.built_for.as_slice() != positions {
            let ncell = self.cells[0] * self.cells[1] * self.cells[2];
            self.start.clear();
            self.start.resize(ncell + 1, 0);
            self.cell_of.clear();
            for &p in positions {
                let c = self.cell_coords(p);
                let k = (c[2] * self.cells[1] + c[1]) * self.cells[0] + c[0];
                self.cell_of.push(k);
                self.start[k + 1] += 1;
            }
            for k in 0..ncell {
                self.start[k + 1] += self.start[k];
            }
            self.order.clear();
            self.order.resize(n, 0);
            // The cell starts as running cursors, shifted back afterwards.
            for (i, &k) in self.cell_of.iter().enumerate() {
                self.order[self.start[k]] = i;
                self.start[k] += 1;
            }
            for k in (1..=ncell).rev() {
                self.start[k] = self.start[k - 1];
            }
            self.start[0] = 0;
            let mut sorted = std::mem::take(&mut self.sorted_pos);
            sorted.clear();
            sorted.extend(self.order.iter().map(|&i| self.wrap(positions[i])));
            self.sorted_pos = sorted;
            for (v, a) in [
                (&mut self.sorted_x, 0),
                (&mut self.sorted_y, 1),
                (&mut self.sorted_z, 2),
            ] {
                v.clear();
                v.extend(self.sorted_pos.iter().map(|p| p[a]));
                v.extend([f64::INFINITY; LANES]);
            }
            self.built_for.clear();
            self.built_for.extend_from_slice(positions);
            self.cache_valid = false;
            self.targets_for = usize::MAX;
        }
        self.sorted_mom.clear();
        self.sorted_mom
            .extend(self.order.iter().map(|&i| moments[i]));
    }

    /// The first `n_targets` sources in cell order (see `targets`), after [`load`](Self::load).
    pub(crate) fn target_order(&mut self, n_targets: usize) -> &[usize] {
        if self.targets_for != n_targets {
            self.targets.clear();
            self.targets
                .extend(self.order.iter().copied().filter(|&i| i < n_targets));
            self.targets_for = n_targets;
        }
        &self.targets
    }

    /// Calls `visit(sources, origin, shift)` for every run of cells whose image (period
    /// multiples `shift`) may hold sources within the cut-off of the wrapped point `pw`, in
    /// a fixed order (z, then y, then x of the cell offsets); `sources` is the run's range
    /// in the sorted arrays, `origin` is `pw` moved back by the shift (separations to that
    /// image's sources are `origin - position`).
    #[inline(always)]
    fn for_each_cell(
        &self,
        pw: DVec3,
        mut visit: impl FnMut(std::ops::Range<usize>, DVec3, [i64; 3]),
    ) {
        let c = self.cell_coords(pw);
        let rc2 = self.cutoff * self.cutoff;
        let [nx, ny, nz] = self.cells;
        let [kx, ky, kz] = self.reach;
        let w = DVec3::new(
            self.lengths.x / nx as f64,
            self.lengths.y / ny as f64,
            self.lengths.z / nz as f64,
        );
        // Distance along one axis from the point to a cell `o` cells away (0 for its own).
        let gap = |o: i64, u: f64, width: f64| -> f64 {
            match o {
                0 => 0.0,
                o if o > 0 => ((o as f64) * width - u).max(0.0),
                o => (u - (o as f64 + 1.0) * width).max(0.0),
            }
        };
        // The point's offset inside its own cell.
        let frac =
            (pw - self.lo) - DVec3::new(c[0] as f64 * w.x, c[1] as f64 * w.y, c[2] as f64 * w.z);
        for oz in -kz..=kz {
            let (cz, sz) = wrap_index(c[2] as i64 + oz, nz);
            let dz = gap(oz, frac.z, w.z);
            if dz * dz >= rc2 {
                continue;
            }
            for oy in -ky..=ky {
                let (cy, sy) = wrap_index(c[1] as i64 + oy, ny);
                let dy = gap(oy, frac.y, w.y);
                let dyz = dy * dy + dz * dz;
                if dyz >= rc2 {
                    continue;
                }
                // The cells of one row that pass the distance test form runs of
                // consecutive cells with one image shift: their sources are contiguous in
                // the sorted arrays.
                let mut run: Option<(usize, usize, i64)> = None;
                for ox in -kx..=kx {
                    let dx = gap(ox, frac.x, w.x);
                    if dx * dx + dyz >= rc2 {
                        continue;
                    }
                    let (cx, sx) = wrap_index(c[0] as i64 + ox, nx);
                    let k = (cz * ny + cy) * nx + cx;
                    run = match run {
                        Some((k0, k1, s)) if s == sx && k == k1 + 1 => Some((k0, k, s)),
                        Some((k0, k1, s)) => {
                            let shift = [s, sy, sz];
                            visit(
                                self.start[k0]..self.start[k1 + 1],
                                self.image_origin(pw, shift),
                                shift,
                            );
                            Some((k, k, sx))
                        }
                        None => Some((k, k, sx)),
                    };
                }
                if let Some((k0, k1, s)) = run {
                    let shift = [s, sy, sz];
                    visit(
                        self.start[k0]..self.start[k1 + 1],
                        self.image_origin(pw, shift),
                        shift,
                    );
                }
            }
        }
    }

    /// Calls `visit(s, r, r2, shift)` for every source image within the cut-off of `p` (`s`
    /// the position in the sorted arrays, `r` the separation from the image to `p`, `r2` its
    /// square, `shift` the image's period multiples), skipping the source `skip` at zero
    /// shift and coincident points.
    #[inline]
    fn for_each_neighbour(
        &self,
        p: DVec3,
        skip: Option<usize>,
        mut visit: impl FnMut(usize, DVec3, f64, [i64; 3]),
    ) {
        let rc2 = self.cutoff * self.cutoff;
        self.for_each_cell(self.wrap(p), |sources, origin, shift| {
            let zero_shift = shift == [0, 0, 0];
            for s in sources {
                if zero_shift && skip == Some(self.order[s]) {
                    continue;
                }
                let r = origin - self.sorted_pos[s];
                let r2 = r.length_squared();
                if !(r2 < rc2) || r2 == 0.0 {
                    continue;
                }
                visit(s, r, r2, shift);
            }
        });
    }

    /// Adds the real-space $\mathbf H$ [A/m] (and, with `grad`, $\nabla(\mathbf m\cdot\mathbf H)$)
    /// at the point `p` with moment `m_target`, excluding the source `skip` at zero shift.
    #[inline]
    pub(crate) fn at(
        &self,
        p: DVec3,
        m_target: DVec3,
        skip: Option<usize>,
        grad: bool,
    ) -> (DVec3, DVec3) {
        let alpha = self.alpha;
        let mut h = DVec3::ZERO;
        let mut g = DVec3::ZERO;
        self.for_each_neighbour(p, skip, |s, r, r2, _| {
            let mj = self.sorted_mom[s];
            let (b1, b2, b3) = match &self.table {
                Some(t) => t.at(r2),
                None => screened(alpha, r2),
            };
            let mj_r = mj.dot(r);
            h += b2 * mj_r * r - b1 * mj;
            if grad {
                let mi_r = m_target.dot(r);
                g += b2 * (m_target.dot(mj) * r + mi_r * mj + mj_r * m_target)
                    - b3 * mi_r * mj_r * r;
            }
        });
        (h / (4.0 * PI), g / (4.0 * PI))
    }

    /// $\sum_j \nabla(\mathbf m_i\cdot\mathbf H_j)(\mathbf r)\otimes\mathbf r$ [A m² A/m, i.e.
    /// J/μ0] over the source images $j$ within the cut-off of the target at `p` with moment
    /// `m_target` (excluding the source `skip` at zero shift), $\mathbf r$ the separation from
    /// the image to `p`: the target's row of the real-space pair virial. Column $\beta$ of the
    /// result holds the lever component $\beta$. The same pairs and radial functions as
    /// [`at`](Self::at); not cached (a stress query, not a solver's kernel).
    pub(crate) fn pair_virial(&self, p: DVec3, m_target: DVec3, skip: Option<usize>) -> DMat3 {
        let alpha = self.alpha;
        let mut w = DMat3::ZERO;
        self.for_each_neighbour(p, skip, |s, r, r2, _| {
            let mj = self.sorted_mom[s];
            let (_, b2, b3) = match &self.table {
                Some(t) => t.at(r2),
                None => screened(alpha, r2),
            };
            let (mi_r, mj_r) = (m_target.dot(r), mj.dot(r));
            let g =
                b2 * (m_target.dot(mj) * r + mi_r * mj + mj_r * m_target) - b3 * mi_r * mj_r * r;
            w += DMat3::from_cols(g * r.x, g * r.y, g * r.z);
        });
        w * (1.0 / (4.0 * PI))
    }

    /// The real-space $\mathbf H$ \[A/m\] (and, with `grad`, $\nabla(\mathbf m\cdot\mathbf H)$)
    /// at source `i` at `p` with moment `m`, without the cache: the cache's block kernels
    /// on a per-thread scratch part (the same pairs, order and arithmetic as a cached
    /// evaluation, so the same bits), or [`at`](Self::at) where an image shift does not
    /// fit the compact form.
    pub(crate) fn at_particle(&self, p: DVec3, m: DVec3, i: usize, grad: bool) -> (DVec3, DVec3) {
        thread_local! {
            static SCRATCH: std::cell::RefCell<CachePart> =
                std::cell::RefCell::new(CachePart::default());
        }
        let pw = self.wrap(p);
        let r = SCRATCH.with(|c| {
            let mut part = c.borrow_mut();
            part.len = 0;
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                // SAFETY: `avx2` is only set by `detect_avx2`, after the CPU reported AVX2.
                return unsafe { self.scratch_eval_avx2(pw, &mut part, m, grad) };
            }
            self.scratch_eval(pw, &mut part, m, grad)
        });
        r.unwrap_or_else(|| self.at(p, m, Some(i), grad))
    }

    /// The pairs of the target at `pw` into `part`, then their sums (`None` if a shift does
    /// not fit the compact form).
    #[inline(always)]
    fn scratch_eval(
        &self,
        pw: DVec3,
        part: &mut CachePart,
        m: DVec3,
        grad: bool,
    ) -> Option<(DVec3, DVec3)> {
        if !self.search_target(pw, part) {
            return None;
        }
        let n = part.len;
        Some(if grad {
            self.eval_span::<true>(pw, part, 0, n, m)
        } else {
            (self.eval_span::<false>(pw, part, 0, n, m).0, DVec3::ZERO)
        })
    }

    /// [`scratch_eval`](Self::scratch_eval) compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn scratch_eval_avx2(
        &self,
        pw: DVec3,
        part: &mut CachePart,
        m: DVec3,
        grad: bool,
    ) -> Option<(DVec3, DVec3)> {
        self.scratch_eval(pw, part, m, grad)
    }

    /// The point `pw` moved back by the image shift `shift` (period multiples): the origin
    /// from which the separations to the sources of that image are taken. The cache
    /// evaluation recomputes the separations with this same arithmetic (bitwise the same).
    #[inline(always)]
    fn image_origin(&self, pw: DVec3, shift: [i64; 3]) -> DVec3 {
        pw - DVec3::new(
            shift[0] as f64 * self.lengths.x,
            shift[1] as f64 * self.lengths.y,
            shift[2] as f64 * self.lengths.z,
        )
    }

    /// Appends the pairs of the target at the wrapped point `pw` to `part` (from
    /// `part.len` on): every source image within the cut-off, in the cell order of
    /// [`for_each_cell`](Self::for_each_cell) and the sorted order within a cell, padded to
    /// whole blocks of [`LANES`], with their radial functions. The self pair and coincident
    /// points are left out by their separation of exactly zero (a target's wrapped position
    /// and that of its own source are the same computation on the same input). `false` if
    /// a shift does not fit the compact form (a cut-off of more than 127 periods).
    #[inline(always)]
    fn search_target(&self, pw: DVec3, part: &mut CachePart) -> bool {
        let rc2 = self.cutoff * self.cutoff;
        let first = part.len;
        let mut fits = true;
        // The cells first (a closure this size is not reliably inlined, and then it would
        // not run with the AVX2 features of its caller), then their sources.
        let mut cells = std::mem::take(&mut part.cells);
        cells.clear();
        self.for_each_cell(pw, |sources, origin, shift| {
            cells.push((sources.start, sources.end, origin, shift));
        });
        for &(a, b, origin, shift) in &cells {
            if a == b {
                continue;
            }
            let sh = shift.map(|v| v.clamp(-127, 127) as i8);
            fits &= sh.iter().zip(shift).all(|(&x, y)| i64::from(x) == y);
            let sh = u32::from_le_bytes([sh[0] as u8, sh[1] as u8, sh[2] as u8, 0]);
            part.room(b - a + LANES);
            let len = compact(
                [&self.sorted_x, &self.sorted_y, &self.sorted_z],
                a..b,
                origin,
                rc2,
                sh,
                (&mut part.source, &mut part.shift, &mut part.b1),
                part.len,
            );
            part.len = len;
        }
        part.cells = cells;
        // Pad to whole blocks with copies of the first pair, made inert below.
        let kept = part.len - first;
        let padded = kept.div_ceil(LANES) * LANES;
        part.room(LANES);
        for j in first + kept..first + padded {
            part.source[j] = part.source[first];
            part.shift[j] = part.shift[first];
            part.b1[j] = part.b1[first];
        }
        // The radial functions from the squared separations (held in `b1` until now).
        let mut j = first;
        while j < first + padded {
            let (b1, b2, b3) = self.radial(W4::load(&part.b1[j..]));
            b1.store(&mut part.b1[j..]);
            b2.store(&mut part.b2[j..]);
            b3.store(&mut part.b3[j..]);
            j += LANES;
        }
        for j in first + kept..first + padded {
            part.b1[j] = 0.0;
            part.b2[j] = 0.0;
            part.b3[j] = 0.0;
        }
        part.len = first + padded;
        fits
    }

    /// $B_1, B_2, B_3$ divided by $4\pi$ at four squared separations `r2` \[m²\] (each
    /// within the cut-off and positive): lane by lane the arithmetic of
    /// [`ScreenedTable::at`] (or of [`screened`] for the exact reference).
    #[inline(always)]
    fn radial(&self, r2: W4) -> (W4, W4, W4) {
        let Some(t) = &self.table else {
            let mut out = [[0.0; LANES]; 3];
            for (l, &d2) in r2.0.iter().enumerate() {
                let (b1, b2, b3) = screened(self.alpha, d2);
                out[0][l] = b1 * INV_4PI;
                out[1][l] = b2 * INV_4PI;
                out[2][l] = b3 * INV_4PI;
            }
            return (Wide(out[0]), Wide(out[1]), Wide(out[2]));
        };
        let mut r = [0.0; LANES];
        for (v, &d2) in r.iter_mut().zip(&r2.0) {
            *v = d2.sqrt();
        }
        let r = Wide(r);
        let u = W4::splat(t.alpha) * r * W4::splat(t.inv_dx);
        let last = t.coeffs.len() - 1;
        let mut frac = [0.0; LANES];
        let mut c = [[0.0; LANES]; 12];
        for l in 0..LANES {
            // floor(u) for 0 <= u < 2^31, as an index without a saturating conversion:
            // adding 2^52 puts the integer part in the low mantissa bits.
            let fl = u.0[l].floor();
            let k = ((fl + 4_503_599_627_370_496.0).to_bits() as u32 as usize).min(last);
            frac[l] = u.0[l] - fl;
            let row = &t.coeffs[k];
            for (q, v) in c.iter_mut().enumerate() {
                v[l] = row[q];
            }
        }
        let tt = Wide(frac);
        let cubic = |q: usize| {
            Wide(c[q]) + tt * (Wide(c[q + 1]) + tt * (Wide(c[q + 2]) + tt * Wide(c[q + 3])))
        };
        let (f1, f2, f3) = (cubic(0), cubic(4), cubic(8));
        let mut inv_r2 = [0.0; LANES];
        let mut inv_r3 = [0.0; LANES];
        for l in 0..LANES {
            inv_r2[l] = 1.0 / r2.0[l];
            inv_r3[l] = inv_r2[l] / r.0[l];
        }
        let (inv_r2, inv_r3) = (Wide(inv_r2), Wide(inv_r3));
        let k = W4::splat(INV_4PI);
        let b1 = f1 * inv_r3;
        let b2 = W4::splat(3.0) * f2 * inv_r3 * inv_r2;
        let b3 = W4::splat(15.0) * f3 * inv_r3 * inv_r2 * inv_r2;
        (b1 * k, b2 * k, b3 * k)
    }

    /// Real-space $\mathbf H$ \[A/m\] and, with `GRAD`, $\nabla(\mathbf m_i\cdot\mathbf H)$
    /// of the target at the wrapped point `pw` with moment `mi`, from the cached pairs
    /// `a..b` of `part` (whole blocks) and the moments of the last [`load`](Self::load).
    /// Lane `l` of the accumulators sums the pairs `a + l`, `a + l + 4`, ...; the lanes are
    /// added in the fixed order of [`Lane::sum`]. The field is the same, bit for bit, with
    /// and without `GRAD`.
    #[inline(always)]
    fn eval_span<const GRAD: bool>(
        &self,
        pw: DVec3,
        part: &CachePart,
        a: usize,
        b: usize,
        mi: DVec3,
    ) -> (DVec3, DVec3) {
        let z = W4::splat(0.0);
        let (mut hx, mut hy, mut hz) = (z, z, z);
        let (mut gx, mut gy, mut gz) = (z, z, z);
        let (mix, miy, miz) = (W4::splat(mi.x), W4::splat(mi.y), W4::splat(mi.z));
        let len = self.lengths;
        let blocks = part.source[a..b]
            .chunks_exact(LANES)
            .zip(part.shift[a..b].chunks_exact(LANES))
            .zip(part.b1[a..b].chunks_exact(LANES))
            .zip(part.b2[a..b].chunks_exact(LANES))
            .zip(part.b3[a..b].chunks_exact(LANES));
        for ((((src, shf), b1), b2), b3) in blocks {
            let mut r = [[0.0; LANES]; 3];
            let mut m = [[0.0; LANES]; 3];
            for q in 0..LANES {
                let s = src[q] as usize;
                let sh = shf[q].to_le_bytes().map(|v| v as i8);
                let p = self.sorted_pos[s];
                let mj = self.sorted_mom[s];
                // The image origin as `image_origin` computes it (a zero shift subtracts
                // an exact zero).
                r[0][q] = (pw.x - f64::from(sh[0]) * len.x) - p.x;
                r[1][q] = (pw.y - f64::from(sh[1]) * len.y) - p.y;
                r[2][q] = (pw.z - f64::from(sh[2]) * len.z) - p.z;
                m[0][q] = mj.x;
                m[1][q] = mj.y;
                m[2][q] = mj.z;
            }
            let (rx, ry, rz) = (Wide(r[0]), Wide(r[1]), Wide(r[2]));
            let (mx, my, mz) = (Wide(m[0]), Wide(m[1]), Wide(m[2]));
            let b1 = W4::load(b1);
            let b2 = W4::load(b2);
            let mj_r = mx * rx + my * ry + mz * rz;
            let t = b2 * mj_r;
            hx = hx + (t * rx - b1 * mx);
            hy = hy + (t * ry - b1 * my);
            hz = hz + (t * rz - b1 * mz);
            if GRAD {
                let b3 = W4::load(b3);
                let mi_r = mix * rx + miy * ry + miz * rz;
                let mm = mix * mx + miy * my + miz * mz;
                let u = b3 * mi_r * mj_r;
                gx = gx + (b2 * (mm * rx + mi_r * mx + mj_r * mix) - u * rx);
                gy = gy + (b2 * (mm * ry + mi_r * my + mj_r * miy) - u * ry);
                gz = gz + (b2 * (mm * rz + mi_r * mz + mj_r * miz) - u * rz);
            }
        }
        (
            DVec3::new(hx.sum(), hy.sum(), hz.sum()),
            DVec3::new(gx.sum(), gy.sum(), gz.sum()),
        )
    }

    /// [`eval_span`](Self::eval_span) compiled with AVX2 (the same operations, so the same
    /// results bit for bit).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn eval_span_avx2<const GRAD: bool>(
        &self,
        pw: DVec3,
        part: &CachePart,
        a: usize,
        b: usize,
        mi: DVec3,
    ) -> (DVec3, DVec3) {
        self.eval_span::<GRAD>(pw, part, a, b, mi)
    }

    /// Builds one cache part (see [`PartBuild`]): the pairs of its targets, their spans and
    /// the fused evaluation.
    #[inline(always)]
    fn build_part_inline(&self, job: PartBuild<'_>) -> bool {
        let PartBuild {
            k0,
            part,
            spans,
            hs,
            gs,
            moments,
            per_target,
        } = job;
        part.len = 0;
        part.room((1.1 * per_target * spans.len() as f64) as usize + 16);
        let mut fits = true;
        for (d, span) in spans.iter_mut().enumerate() {
            let k = k0 + d;
            let pw = self.target_pos[k];
            let before = part.len;
            fits &= self.search_target(pw, part);
            *span = [before, part.len];
            match moments {
                Some(m) => {
                    let mi = m[self.targets[k]];
                    (hs[d], gs[d]) = self.eval_span::<true>(pw, part, before, part.len, mi);
                }
                None => {
                    hs[d] = self
                        .eval_span::<false>(pw, part, before, part.len, DVec3::ZERO)
                        .0;
                }
            }
        }
        fits
    }

    /// [`build_part_inline`](Self::build_part_inline) compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn build_part_avx2(&self, job: PartBuild<'_>) -> bool {
        self.build_part_inline(job)
    }

    /// [`build_part_inline`](Self::build_part_inline) in the best copy for this CPU.
    fn build_part(&self, job: PartBuild<'_>) -> bool {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is only set by `detect_avx2`, after the CPU reported AVX2.
            return unsafe { self.build_part_avx2(job) };
        }
        self.build_part_inline(job)
    }

    /// Builds (or keeps, if the sources are unchanged) the pair cache of the first
    /// `n_targets` sources as targets (by slot in [`target_order`](Self::target_order)),
    /// if it fits in `budget` bytes. Parallel over `threads`
    /// contiguous parts; the cache is the same for every thread count.
    ///
    /// A build also evaluates the real-space sum at every target from the pairs just
    /// written (still in cache), with the moments of the last [`load`](Self::load) and, with
    /// `moments` (the targets' moments, by source index), the force quantity: the same
    /// kernel as [`cached_field`](Self::cached_field) and
    /// [`cached_field_and_gradient`](Self::cached_field_and_gradient), so bitwise the same
    /// values, which [`fused`](Self::fused) returns. The first evaluation after a move then
    /// reads the neighbours once instead of twice. Returns whether it built (and so
    /// evaluated).
    pub(crate) fn build_cache(
        &mut self,
        n_targets: usize,
        budget: usize,
        threads: usize,
        moments: Option<&[DVec3]>,
    ) -> bool {
        if self.cache_valid && self.cache_span.len() == n_targets {
            return false;
        }
        self.target_order(n_targets);
        self.cache_valid = false;
        // Expected pairs: density times the cut-off sphere. The density is that of the
        // sources' own layer, not of the periodic cell: a slab's cell is mostly vacuum
        // padding, and its mean density would underestimate the pairs (and let the cache
        // outgrow its budget several times). A layer thinner than 4/3 of the cut-off counts
        // as that thick, which is exact for a monolayer (pi r_c^2 per unit area).
        let n_src = self.sorted_pos.len();
        let (z_min, z_max) = self
            .sorted_pos
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.z), b.max(p.z))
            });
        let thickness = (z_max - z_min)
            .max(4.0 / 3.0 * self.cutoff)
            .min(self.lengths.z);
        let volume = self.lengths.x * self.lengths.y * thickness;
        let expected =
            n_targets as f64 * n_src as f64 / volume * 4.0 / 3.0 * PI * self.cutoff.powi(3);
        if expected * PAIR_BYTES as f64 > budget as f64 {
            self.cache.clear();
            self.cache_span.clear();
            return false;
        }
        // Targets in contiguous parts, each part's pairs in its own (reused) vectors.
        let per_target = expected / n_targets.max(1) as f64;
        #[cfg(feature = "rayon")]
        let parts = if threads > 1 && n_targets > 64 {
            threads
        } else {
            1
        };
        #[cfg(not(feature = "rayon"))]
        let parts = {
            let _ = threads;
            1
        };
        let chunk = n_targets.div_ceil(parts).max(1);
        let parts = n_targets.div_ceil(chunk).max(1);
        let mut target_pos = std::mem::take(&mut self.target_pos);
        target_pos.clear();
        target_pos.extend(self.targets.iter().map(|&i| self.wrap(self.built_for[i])));
        self.target_pos = target_pos;
        let mut cache = std::mem::take(&mut self.cache);
        let mut spans = std::mem::take(&mut self.cache_span);
        cache.resize_with(parts, CachePart::default);
        cache.truncate(parts);
        spans.resize(n_targets, [0, 0]);
        let mut fused_h = std::mem::take(&mut self.fused_h);
        let mut fused_g = std::mem::take(&mut self.fused_g);
        fused_h.resize(n_targets, DVec3::ZERO);
        fused_g.resize(if moments.is_some() { n_targets } else { 0 }, DVec3::ZERO);
        let this = &*self;
        #[cfg(feature = "rayon")]
        let fits = if parts > 1 {
            use rayon::prelude::*;
            let mut g_parts: Vec<&mut [DVec3]> = if moments.is_some() {
                fused_g.chunks_mut(chunk).collect()
            } else {
                (0..parts).map(|_| Default::default()).collect()
            };
            cache
                .par_iter_mut()
                .zip(spans.par_chunks_mut(chunk))
                .zip(fused_h.par_chunks_mut(chunk))
                .zip(g_parts.par_iter_mut())
                .enumerate()
                .map(|(c, (((part, spans), hs), gs))| {
                    this.build_part(PartBuild {
                        k0: c * chunk,
                        part,
                        spans,
                        hs,
                        gs,
                        moments,
                        per_target,
                    })
                })
                .reduce(|| true, |a, b| a && b)
        } else {
            this.build_part(PartBuild {
                k0: 0,
                part: &mut cache[0],
                spans: &mut spans,
                hs: &mut fused_h,
                gs: &mut fused_g,
                moments,
                per_target,
            })
        };
        #[cfg(not(feature = "rayon"))]
        let fits = this.build_part(PartBuild {
            k0: 0,
            part: &mut cache[0],
            spans: &mut spans,
            hs: &mut fused_h,
            gs: &mut fused_g,
            moments,
            per_target,
        });
        self.cache = cache;
        self.cache_span = spans;
        self.fused_h = fused_h;
        self.fused_g = fused_g;
        self.cache_chunk = chunk;
        self.cache_valid = fits;
        fits
    }

    /// The real-space $\mathbf H$ and $\nabla(\mathbf m_i\cdot\mathbf H)$ per target slot
    /// of the last [`build_cache`](Self::build_cache) that returned `true` (the gradient
    /// empty unless it was asked for).
    pub(crate) fn fused(&self) -> (&[DVec3], &[DVec3]) {
        (&self.fused_h, &self.fused_g)
    }

    /// The target order of the last [`target_order`](Self::target_order) call.
    pub(crate) fn targets(&self) -> &[usize] {
        &self.targets
    }

    /// Whether the pair cache holds the current geometry.
    pub(crate) fn has_cache(&self) -> bool {
        self.cache_valid
    }

    /// The cached evaluation of target slot `k` in the best copy for this CPU.
    #[inline]
    fn cached<const GRAD: bool>(&self, k: usize, mi: DVec3) -> (DVec3, DVec3) {
        let [a, b] = self.cache_span[k];
        let part = &self.cache[k / self.cache_chunk];
        let pw = self.target_pos[k];
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is only set by `detect_avx2`, after the CPU reported AVX2.
            return unsafe { self.eval_span_avx2::<GRAD>(pw, part, a, b, mi) };
        }
        self.eval_span::<GRAD>(pw, part, a, b, mi)
    }

    /// Real-space $\mathbf H$ at the target of slot `k` (of
    /// [`target_order`](Self::target_order)) from the cache and $\nabla(\mathbf m_i\cdot\mathbf H)$
    /// for its moment `mi`, with the moments of the last [`load`](Self::load) (kept in cell
    /// order, so that neighbours are near in memory).
    #[inline]
    pub(crate) fn cached_field_and_gradient(&self, k: usize, mi: DVec3) -> (DVec3, DVec3) {
        self.cached::<true>(k, mi)
    }

    /// Real-space $\mathbf H$ at the target of slot `k` from the cache (see
    /// [`cached_field_and_gradient`](Self::cached_field_and_gradient)).
    #[inline]
    pub(crate) fn cached_field(&self, k: usize) -> DVec3 {
        self.cached::<false>(k, DVec3::ZERO).0
    }

    pub(crate) fn memory_bytes(&self) -> usize {
        (self.start.capacity() + self.order.capacity() + self.cell_of.capacity()) * 8
            + self.cache_span.capacity() * 16
            + self.cache.iter().map(CachePart::bytes).sum::<usize>()
            + (self.sorted_x.capacity() + self.sorted_y.capacity() + self.sorted_z.capacity()) * 8
            + (self.target_pos.capacity() + self.fused_h.capacity() + self.fused_g.capacity()) * 24
            + (self.sorted_pos.capacity() + self.sorted_mom.capacity() + self.built_for.capacity())
                * 24
    }
}

/// The neighbour search in one cell: appends every source `s` in `range` whose separation
/// from `origin` (coordinates `pos`, padded with [`LANES`] infinite entries) is nonzero
/// and below the cut-off (squared: `rc2`) to the outputs at `len` on (source, packed shift,
/// squared separation), returning the new end. The outputs need room for the whole range
/// plus [`LANES`]. Written as a function of slices so that their base addresses stay in
/// registers (the stores cannot alias them).
#[inline(always)]
fn compact(
    pos: [&[f64]; 3],
    range: std::ops::Range<usize>,
    origin: DVec3,
    rc2: f64,
    shift: u32,
    out: (&mut [u32], &mut [u32], &mut [f64]),
    mut len: usize,
) -> usize {
    let (src, shf, d2s) = out;
    let [px, py, pz] = pos;
    let (a, b) = (range.start, range.end);
    let mut s = a;
    while s < b {
        let (bx, by, bz) = (&px[s..s + LANES], &py[s..s + LANES], &pz[s..s + LANES]);
        let mut r2 = [0.0; LANES];
        for l in 0..LANES {
            // The same separation as `for_each_neighbour`'s.
            let rx = origin.x - bx[l];
            let ry = origin.y - by[l];
            let rz = origin.z - bz[l];
            r2[l] = rx * rx + ry * ry + rz * rz;
        }
        // Branch-free compaction within the block: lane `l` goes to the slot after the
        // kept lanes before it; every lane is written, the kept ones advance the end.
        let o_src: &mut [u32; LANES] = (&mut src[len..len + LANES]).try_into().expect("room");
        let o_shf: &mut [u32; LANES] = (&mut shf[len..len + LANES]).try_into().expect("room");
        let o_d2: &mut [f64; LANES] = (&mut d2s[len..len + LANES]).try_into().expect("room");
        let mut at = 0usize;
        for (l, &d2) in r2.iter().enumerate() {
            let keep = d2 < rc2 && d2 != 0.0 && s + l < b;
            o_src[at & (LANES - 1)] = (s + l) as u32;
            o_shf[at & (LANES - 1)] = shift;
            o_d2[at & (LANES - 1)] = d2;
            at += usize::from(keep);
        }
        len += at;
        s += LANES;
    }
    len
}

/// Whether the CPU runs AVX2 (always `false` off x86-64): the one detection of the
/// periodic sums' AVX2 kernel copies (real space here, the mesh in `pme`).
pub(super) fn detect_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Wraps a cell index into `0..n` and returns how many periods it moved (the image shift).
#[inline]
fn wrap_index(c: i64, n: usize) -> (usize, i64) {
    let n = n as i64;
    // Within one period of the box (every cell offset of a cut-off no longer than the
    // cells reach) without a division.
    if (0..n).contains(&c) {
        return (c as usize, 0);
    }
    if (-n..0).contains(&c) {
        return ((c + n) as usize, -1);
    }
    if (n..2 * n).contains(&c) {
        return ((c - n) as usize, 1);
    }
    let w = c.rem_euclid(n);
    (w as usize, (c - w) / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tables against the closed form `screened` over the whole tabulated range,
    /// compared in reduced form $B_l r^{2l+1}/(2l-1)!!$ (values in $[0, 1]$): the Hermite
    /// error bound is about 1e-13 (see `TABLE_PER_UNIT`); 2e-13 leaves room for rounding.
    #[test]
    fn table_matches_closed_form() {
        let alpha = 1.3e6; // 1/m
        let rc = 6.3 / alpha; // the exact reference's alpha r_c
        let t = ScreenedTable::new(alpha, rc);
        let mut worst: f64 = 0.0;
        for k in 1..=20_000 {
            // Irrational steps so the samples fall everywhere inside the intervals.
            let r = rc * (k as f64 * 0.618_033_988_749_895).fract().max(1e-6);
            let r2 = r * r;
            let (a1, a2, a3) = t.at(r2);
            let (e1, e2, e3) = screened(alpha, r2);
            let s = [r.powi(3), r.powi(5) / 3.0, r.powi(7) / 15.0];
            for (a, e, s) in [(a1, e1, s[0]), (a2, e2, s[1]), (a3, e3, s[2])] {
                worst = worst.max(((a - e) * s).abs());
            }
        }
        assert!(worst < 2e-13, "largest reduced error {worst:e}");
    }

    /// The reduced derivatives used by the Hermite tables against a central difference of
    /// the reduced functions (step 1e-5: truncation about 1e-10, rounding about 1e-11).
    #[test]
    fn reduced_derivatives() {
        for &x in &[0.1, 0.7, 1.5, 2.5, 4.0] {
            let (_, d) = reduced(x);
            let (fp, _) = reduced(x + 1e-5);
            let (fm, _) = reduced(x - 1e-5);
            for l in 0..3 {
                let fd = (fp[l] - fm[l]) / 2e-5;
                assert!((fd - d[l]).abs() < 1e-9, "x {x}, l {l}: {fd} vs {}", d[l]);
            }
        }
    }
}

#[cfg(test)]
mod cache_tests {
    use super::*;
    use crate::rng::Rng;

    /// A random cloud in a periodic box (positions partly outside it, to exercise the
    /// wrapping), its moments, and a grid for it: about 40 neighbours per point.
    fn scene(n: usize, seed: u64) -> (RealSpace, Vec<DVec3>, Vec<DVec3>) {
        let mut rng = Rng::new(seed);
        let lengths = DVec3::new(9e-6, 7e-6, 5e-6);
        let lo = DVec3::new(-1e-6, 0.0, 2e-6);
        let pos: Vec<DVec3> = (0..n)
            .map(|_| {
                lo + DVec3::new(
                    rng.range(-0.2, 1.2) * lengths.x,
                    rng.range(0.0, 1.0) * lengths.y,
                    rng.range(-0.1, 1.0) * lengths.z,
                )
            })
            .collect();
        let mom: Vec<DVec3> = (0..n).map(|_| 1e-13 * rng.unit_vector()).collect();
        let density = n as f64 / lengths.element_product();
        let cutoff = (3.0 * 40.0 / (4.0 * PI * density)).cbrt();
        let alpha = 3.0 / cutoff;
        let mut rs = RealSpace::new(lo, lengths, alpha, cutoff, true);
        rs.load(&pos, &mom);
        (rs, pos, mom)
    }

    /// The pair lists of the block kernel are exactly the neighbours of the scalar search,
    /// in the same order (sources and image shifts compared exactly), and their radial
    /// functions are the table's to rounding (the cache multiplies by 1/(4 pi) where the
    /// scalar path divides: 4 ulp relative is far above that one rounding).
    #[test]
    fn block_search_finds_the_scalar_neighbours_in_order() {
        let (mut rs, pos, _) = scene(700, 5);
        assert!(rs.build_cache(pos.len(), usize::MAX, 1, None));
        let t = rs.table.clone().expect("tabulated");
        let mut total = 0;
        for (k, &i) in rs.targets().to_vec().iter().enumerate() {
            let mut want = Vec::new();
            rs.for_each_neighbour(pos[i], Some(i), |s, _, r2, shift| {
                want.push((s as u32, shift, r2))
            });
            let [a, b] = rs.cache_span[k];
            let part = &rs.cache[k / rs.cache_chunk];
            assert_eq!((b - a) % LANES, 0, "whole blocks");
            assert!(b - a >= want.len() && b - a < want.len() + LANES, "padding");
            for (j, &(s, shift, r2)) in want.iter().enumerate() {
                let got_shift = part.shift[a + j].to_le_bytes().map(|v| i64::from(v as i8));
                assert_eq!(part.source[a + j], s, "target {i}, pair {j}");
                assert_eq!(got_shift[..3], shift, "target {i}, pair {j}");
                let (b1, b2, b3) = t.at(r2);
                for (got, want) in [
                    (part.b1[a + j], b1),
                    (part.b2[a + j], b2),
                    (part.b3[a + j], b3),
                ] {
                    let want = want / (4.0 * PI);
                    assert!((got - want).abs() <= 4.0 * f64::EPSILON * want.abs());
                }
            }
            for j in a + want.len()..b {
                assert_eq!(
                    (part.b1[j], part.b2[j], part.b3[j]),
                    (0.0, 0.0, 0.0),
                    "inert padding"
                );
            }
            total += want.len();
        }
        assert!(total > 700 * 20, "{total} pairs: the scene has neighbours");
    }

    /// The AVX2 copy of the kernels and the baseline copy give the same pairs, fields and
    /// force quantities bit for bit (no fused multiply-adds in either): checked where the
    /// CPU has AVX2, and otherwise the baseline copy against itself.
    #[test]
    fn avx2_and_baseline_copies_agree_bitwise() {
        let (mut rs, pos, mom) = scene(900, 11);
        let n = pos.len();
        let run = |rs: &mut RealSpace, avx2: bool| {
            rs.avx2 = avx2 && detect_avx2();
            rs.cache_valid = false;
            assert!(rs.build_cache(n, usize::MAX, 1, Some(&mom)));
            let (h, g) = rs.fused();
            let (h, g) = (h.to_vec(), g.to_vec());
            let cached: Vec<(DVec3, DVec3)> = (0..n)
                .map(|k| {
                    (
                        rs.cached_field(k),
                        rs.cached_field_and_gradient(k, mom[rs.targets()[k]]).1,
                    )
                })
                .collect();
            let bits = |v: &[DVec3]| {
                v.iter()
                    .flat_map(|x| x.to_array().map(f64::to_bits))
                    .collect::<Vec<_>>()
            };
            (
                bits(&h),
                bits(&g),
                cached
                    .iter()
                    .map(|(a, b)| {
                        (
                            a.to_array().map(f64::to_bits),
                            b.to_array().map(f64::to_bits),
                        )
                    })
                    .collect::<Vec<_>>(),
            )
        };
        let fast = run(&mut rs, true);
        let base = run(&mut rs, false);
        assert!(fast == base, "AVX2 and baseline copies differ");
        // The fused evaluation equals the cached one (fields and force quantities).
        for (k, (h, g)) in base.2.iter().enumerate() {
            assert_eq!(*h, [base.0[3 * k], base.0[3 * k + 1], base.0[3 * k + 2]]);
            assert_eq!(*g, [base.1[3 * k], base.1[3 * k + 1], base.1[3 * k + 2]]);
        }
    }
}
