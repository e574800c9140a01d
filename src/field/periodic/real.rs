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

use glam::DVec3;

use std::f64::consts::PI;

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
    /// Pair terms per target while the geometry is unchanged, in one vector per part of
    /// the targets (`cache_chunk` targets each), kept from call to call so that a rebuild
    /// after a move writes into memory already mapped.
    cache: Vec<Vec<CachedPair>>,
    /// $B_3/(4\pi)$ of every cached pair, same layout as `cache`.
    cache_b3: Vec<Vec<f64>>,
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

/// One cached real-space pair term: source index (in cell order), the periodic image (the
/// separation is recomputed from the positions, 24 bytes a pair instead of 48) and the
/// screened radial functions $B_1, B_2$ divided by $4\pi$ ($B_3$, used only for forces, in
/// a separate array).
#[derive(Debug, Clone, Copy)]
pub(crate) struct CachedPair {
    source: u32,
    shift: [i8; 3],
    b1: f64,
    b2: f64,
}

/// Bytes per cached pair: the [`CachedPair`] and its $B_3$.
pub(crate) const PAIR_BYTES: usize = std::mem::size_of::<CachedPair>() + 8;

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
        let pw = self.wrap(p);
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
                for ox in -kx..=kx {
                    let dx = gap(ox, frac.x, w.x);
                    if dx * dx + dyz >= rc2 {
                        continue;
                    }
                    let (cx, sx) = wrap_index(c[0] as i64 + ox, nx);
                    let k = (cz * ny + cy) * nx + cx;
                    let zero_shift = sx == 0 && sy == 0 && sz == 0;
                    let origin = self.image_origin(pw, [sx, sy, sz]);
                    for s in self.start[k]..self.start[k + 1] {
                        if zero_shift && skip == Some(self.order[s]) {
                            continue;
                        }
                        let r = origin - self.sorted_pos[s];
                        let r2 = r.length_squared();
                        if !(r2 < rc2) || r2 == 0.0 {
                            continue;
                        }
                        visit(s, r, r2, [sx, sy, sz]);
                    }
                }
            }
        }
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

    /// The pair terms of target `i` (a source, self excluded) for the cache: source index,
    /// image shift and $B_1, B_2$ appended to `out`, $B_3$ to `out_b3`. `false` if a shift
    /// does not fit the compact form (a cut-off of more than 127 periods).
    fn cache_target(
        &self,
        p: DVec3,
        i: usize,
        out: &mut Vec<CachedPair>,
        out_b3: &mut Vec<f64>,
    ) -> bool {
        let alpha = self.alpha;
        let mut fits = true;
        self.for_each_neighbour(p, Some(i), |s, _, r2, shift| {
            let (b1, b2, b3) = match &self.table {
                Some(t) => t.at(r2),
                None => screened(alpha, r2),
            };
            let sh = shift.map(|v| v.clamp(-127, 127) as i8);
            fits &= sh.iter().zip(shift).all(|(&a, b)| a as i64 == b);
            out.push(CachedPair {
                source: s as u32,
                shift: sh,
                b1: b1 / (4.0 * PI),
                b2: b2 / (4.0 * PI),
            });
            out_b3.push(b3 / (4.0 * PI));
        });
        fits
    }

    /// Builds (or keeps, if the sources are unchanged) the pair cache of the first
    /// `n_targets` sources as targets (CSR by slot in [`target_order`](Self::target_order)),
    /// if it fits in `budget` bytes. Parallel over `threads`
    /// contiguous parts; the cache is the same for every thread count.
    ///
    /// A build also evaluates the real-space sum at every target from the pairs just
    /// written (still in cache), with the moments of the last [`load`](Self::load) and, with
    /// `moments` (the targets' moments, by source index), the force quantity: the same
    /// arithmetic as [`cached_field`](Self::cached_field) and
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
        // Targets in contiguous parts, each part's pairs in its own (reused) vector.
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
        let mut cache = std::mem::take(&mut self.cache);
        let mut cache_b3 = std::mem::take(&mut self.cache_b3);
        let mut spans = std::mem::take(&mut self.cache_span);
        cache.resize_with(parts, Vec::new);
        cache.truncate(parts);
        cache_b3.resize_with(parts, Vec::new);
        cache_b3.truncate(parts);
        spans.resize(n_targets, [0, 0]);
        let mut target_pos = std::mem::take(&mut self.target_pos);
        target_pos.clear();
        target_pos.extend(self.targets.iter().map(|&i| self.wrap(self.built_for[i])));
        let mut fused_h = std::mem::take(&mut self.fused_h);
        let mut fused_g = std::mem::take(&mut self.fused_g);
        fused_h.resize(n_targets, DVec3::ZERO);
        fused_g.resize(if moments.is_some() { n_targets } else { 0 }, DVec3::ZERO);
        let target_pos_ref = &target_pos;
        let build = |c: usize,
                     (pairs, b3s): (&mut Vec<CachedPair>, &mut Vec<f64>),
                     spans: &mut [[usize; 2]],
                     hs: &mut [DVec3],
                     gs: &mut [DVec3]| {
            pairs.clear();
            b3s.clear();
            let expect = (1.1 * per_target * spans.len() as f64) as usize + 16;
            pairs.reserve(expect);
            b3s.reserve(expect);
            let mut fits = true;
            for (d, span) in spans.iter_mut().enumerate() {
                let k = c * chunk + d;
                let i = self.targets[k];
                let before = pairs.len();
                fits &= self.cache_target(self.built_for[i], i, pairs, b3s);
                *span = [before, pairs.len()];
                let (p, b) = (&pairs[before..], &b3s[before..]);
                let pw = target_pos_ref[k];
                match moments {
                    Some(m) => (hs[d], gs[d]) = self.pair_field_and_gradient(pw, p, b, m[i]),
                    None => hs[d] = self.pair_field(pw, p),
                }
            }
            fits
        };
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
                .zip(cache_b3.par_iter_mut())
                .zip(spans.par_chunks_mut(chunk))
                .zip(fused_h.par_chunks_mut(chunk))
                .zip(g_parts.par_iter_mut())
                .enumerate()
                .map(|(c, ((((pairs, b3s), sp), hs), gs))| build(c, (pairs, b3s), sp, hs, gs))
                .reduce(|| true, |a, b| a && b)
        } else {
            build(
                0,
                (&mut cache[0], &mut cache_b3[0]),
                &mut spans,
                &mut fused_h,
                &mut fused_g,
            )
        };
        #[cfg(not(feature = "rayon"))]
        let fits = build(
            0,
            (&mut cache[0], &mut cache_b3[0]),
            &mut spans,
            &mut fused_h,
            &mut fused_g,
        );
        self.cache = cache;
        self.cache_b3 = cache_b3;
        self.cache_span = spans;
        self.target_pos = target_pos;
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

    /// The cached pairs of target slot `k`, and their $B_3$.
    #[inline]
    fn cached_pairs(&self, k: usize) -> (&[CachedPair], &[f64]) {
        let [a, b] = self.cache_span[k];
        let part = k / self.cache_chunk;
        (&self.cache[part][a..b], &self.cache_b3[part][a..b])
    }

    /// The target order of the last [`target_order`](Self::target_order) call.
    pub(crate) fn targets(&self) -> &[usize] {
        &self.targets
    }

    /// Whether the pair cache holds the current geometry.
    pub(crate) fn has_cache(&self) -> bool {
        self.cache_valid
    }

    /// The separation of a cached pair from the target at `pw`, as the cache build took it.
    #[inline(always)]
    fn cached_separation(&self, pw: DVec3, c: &CachedPair) -> DVec3 {
        let shift = c.shift.map(i64::from);
        let origin = if shift == [0, 0, 0] {
            pw
        } else {
            self.image_origin(pw, shift)
        };
        origin - self.sorted_pos[c.source as usize]
    }

    /// Real-space $\mathbf H$ at the target of slot `k` (of
    /// [`target_order`](Self::target_order)) from the cache and $\nabla(\mathbf m_i\cdot\mathbf H)$
    /// for its moment `mi`, with the moments of the last [`load`](Self::load) (kept in cell
    /// order, so that neighbours are near in memory).
    #[inline]
    pub(crate) fn cached_field_and_gradient(&self, k: usize, mi: DVec3) -> (DVec3, DVec3) {
        let (pairs, b3s) = self.cached_pairs(k);
        self.pair_field_and_gradient(self.target_pos[k], pairs, b3s, mi)
    }

    /// The sum of [`cached_field_and_gradient`](Self::cached_field_and_gradient) over the
    /// pairs `pairs` (and their `b3s`) of the target at `pw` with moment `mi`.
    #[inline(always)]
    fn pair_field_and_gradient(
        &self,
        pw: DVec3,
        pairs: &[CachedPair],
        b3s: &[f64],
        mi: DVec3,
    ) -> (DVec3, DVec3) {
        let moments = &self.sorted_mom;
        let mut h = DVec3::ZERO;
        let mut g = DVec3::ZERO;
        for (c, &b3) in pairs.iter().zip(b3s) {
            let r = self.cached_separation(pw, c);
            let mj = moments[c.source as usize];
            let mj_r = mj.dot(r);
            let mi_r = mi.dot(r);
            h += c.b2 * mj_r * r - c.b1 * mj;
            g += c.b2 * (mi.dot(mj) * r + mi_r * mj + mj_r * mi) - b3 * mi_r * mj_r * r;
        }
        (h, g)
    }

    /// Real-space $\mathbf H$ at the target of slot `k` from the cache (see
    /// [`cached_field_and_gradient`](Self::cached_field_and_gradient)).
    #[inline]
    pub(crate) fn cached_field(&self, k: usize) -> DVec3 {
        self.pair_field(self.target_pos[k], self.cached_pairs(k).0)
    }

    /// The sum of [`cached_field`](Self::cached_field) over the pairs `pairs` of the target
    /// at `pw`.
    #[inline(always)]
    fn pair_field(&self, pw: DVec3, pairs: &[CachedPair]) -> DVec3 {
        let moments = &self.sorted_mom;
        let mut h = DVec3::ZERO;
        for c in pairs {
            let r = self.cached_separation(pw, c);
            let mj = moments[c.source as usize];
            h += c.b2 * mj.dot(r) * r - c.b1 * mj;
        }
        h
    }

    pub(crate) fn memory_bytes(&self) -> usize {
        (self.start.capacity() + self.order.capacity() + self.cell_of.capacity()) * 8
            + self.cache_span.capacity() * 16
            + self
                .cache
                .iter()
                .map(|c| c.capacity() * std::mem::size_of::<CachedPair>())
                .sum::<usize>()
            + self
                .cache_b3
                .iter()
                .map(|c| c.capacity() * 8)
                .sum::<usize>()
            + (self.target_pos.capacity() + self.fused_h.capacity() + self.fused_g.capacity()) * 24
            + (self.sorted_pos.capacity() + self.sorted_mom.capacity() + self.built_for.capacity())
                * 24
    }
}

/// Wraps a cell index into `0..n` and returns how many periods it moved (the image shift).
#[inline]
fn wrap_index(c: i64, n: usize) -> (usize, i64) {
    let n = n as i64;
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
