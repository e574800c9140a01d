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
    /// Pair terms per target while the geometry is unchanged (CSR by target).
    cache: Vec<CachedPair>,
    cache_start: Vec<usize>,
    cache_valid: bool,
}

/// One cached real-space pair term: source index, separation \[m\] and the screened
/// radial functions divided by $4\pi$.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CachedPair {
    source: u32,
    r: [f64; 3],
    b1: f64,
    b2: f64,
}

impl RealSpace {
    pub(crate) fn new(lo: DVec3, lengths: DVec3, alpha: f64, cutoff: f64) -> Self {
        let mut cells = [1usize; 3];
        let mut reach = [1i64; 3];
        for a in 0..3 {
            let l = lengths[a];
            // Cells at least as wide as the cut-off, at most 256 per axis.
            let n = ((l / cutoff).floor() as usize).clamp(1, 256);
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
            let mut fill = self.start.clone();
            self.order.clear();
            self.order.resize(n, 0);
            for (i, &k) in self.cell_of.iter().enumerate() {
                self.order[fill[k]] = i;
                fill[k] += 1;
            }
            let mut sorted = std::mem::take(&mut self.sorted_pos);
            sorted.clear();
            sorted.extend(self.order.iter().map(|&i| self.wrap(positions[i])));
            self.sorted_pos = sorted;
            self.built_for.clear();
            self.built_for.extend_from_slice(positions);
            self.cache_valid = false;
        }
        self.sorted_mom.clear();
        self.sorted_mom
            .extend(self.order.iter().map(|&i| moments[i]));
    }

    /// Calls `visit(s, r)` for every source image within the cut-off of `p` (`s` the
    /// position in the sorted arrays, `r` the separation from the image to `p`), skipping the
    /// source `skip` at zero shift and coincident points.
    #[inline]
    fn for_each_neighbour(
        &self,
        p: DVec3,
        skip: Option<usize>,
        mut visit: impl FnMut(usize, DVec3, f64),
    ) {
        let pw = self.wrap(p);
        let c = self.cell_coords(pw);
        let rc2 = self.cutoff * self.cutoff;
        let [nx, ny, nz] = self.cells;
        let [kx, ky, kz] = self.reach;
        for oz in -kz..=kz {
            let (cz, sz) = wrap_index(c[2] as i64 + oz, nz);
            for oy in -ky..=ky {
                let (cy, sy) = wrap_index(c[1] as i64 + oy, ny);
                for ox in -kx..=kx {
                    let (cx, sx) = wrap_index(c[0] as i64 + ox, nx);
                    let shift = DVec3::new(
                        sx as f64 * self.lengths.x,
                        sy as f64 * self.lengths.y,
                        sz as f64 * self.lengths.z,
                    );
                    let k = (cz * ny + cy) * nx + cx;
                    let zero_shift = sx == 0 && sy == 0 && sz == 0;
                    let origin = pw - shift;
                    for s in self.start[k]..self.start[k + 1] {
                        if zero_shift && skip == Some(self.order[s]) {
                            continue;
                        }
                        let r = origin - self.sorted_pos[s];
                        let r2 = r.length_squared();
                        if !(r2 < rc2) || r2 == 0.0 {
                            continue;
                        }
                        visit(s, r, r2);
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
        self.for_each_neighbour(p, skip, |s, r, r2| {
            let mj = self.sorted_mom[s];
            let (b1, b2, b3) = screened(alpha, r2);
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

    /// The pair terms of target `i` (a source, self excluded) for the cache: source index
    /// and $(\mathbf r, B_1, B_2)$, appended to `out`.
    fn cache_target(&self, p: DVec3, i: usize, out: &mut Vec<CachedPair>) {
        let alpha = self.alpha;
        self.for_each_neighbour(p, Some(i), |s, r, r2| {
            let (b1, b2, _) = screened(alpha, r2);
            out.push(CachedPair {
                source: self.order[s] as u32,
                r: [r.x, r.y, r.z],
                b1: b1 / (4.0 * PI),
                b2: b2 / (4.0 * PI),
            });
        });
    }

    /// Builds (or keeps, if the sources are unchanged) the pair cache of the first
    /// `n_targets` sources as targets, if it fits in `budget` bytes. Parallel over `threads`
    /// contiguous parts; the cache is the same for every thread count.
    pub(crate) fn build_cache(&mut self, n_targets: usize, budget: usize, threads: usize) {
        if self.cache_valid && self.cache_start.len() == n_targets + 1 {
            return;
        }
        self.cache_valid = false;
        self.cache.clear();
        self.cache_start.clear();
        // Expected pairs: density times the cut-off sphere.
        let n_src = self.sorted_pos.len();
        let volume = self.lengths.x * self.lengths.y * self.lengths.z;
        let expected =
            n_targets as f64 * n_src as f64 / volume * 4.0 / 3.0 * PI * self.cutoff.powi(3);
        if expected * std::mem::size_of::<CachedPair>() as f64 > budget as f64 {
            return;
        }
        let targets: Vec<(usize, DVec3)> = (0..n_targets).map(|i| (i, self.built_for[i])).collect();
        let build = |part: &[(usize, DVec3)]| {
            let mut pairs = Vec::new();
            let mut counts = Vec::with_capacity(part.len());
            for &(i, p) in part {
                let before = pairs.len();
                self.cache_target(p, i, &mut pairs);
                counts.push(pairs.len() - before);
            }
            (pairs, counts)
        };
        let parts: Vec<(Vec<CachedPair>, Vec<usize>)> = {
            #[cfg(feature = "rayon")]
            {
                use rayon::prelude::*;
                if threads > 1 && n_targets > 64 {
                    let chunk = n_targets.div_ceil(threads);
                    targets.par_chunks(chunk).map(build).collect()
                } else {
                    vec![build(&targets)]
                }
            }
            #[cfg(not(feature = "rayon"))]
            {
                let _ = threads;
                vec![build(&targets)]
            }
        };
        self.cache_start.push(0);
        for (pairs, counts) in parts {
            for c in counts {
                let last = *self.cache_start.last().expect("non-empty");
                self.cache_start.push(last + c);
            }
            self.cache.extend_from_slice(&pairs);
        }
        self.cache_valid = true;
    }

    /// Whether the pair cache holds the current geometry.
    pub(crate) fn has_cache(&self) -> bool {
        self.cache_valid
    }

    /// Real-space $\mathbf H$ at target `i` from the cache, with the sources' `moments`
    /// (original order).
    #[inline]
    pub(crate) fn cached_field(&self, i: usize, moments: &[DVec3]) -> DVec3 {
        let mut h = DVec3::ZERO;
        for c in &self.cache[self.cache_start[i]..self.cache_start[i + 1]] {
            let r = DVec3::from_array(c.r);
            let mj = moments[c.source as usize];
            h += c.b2 * mj.dot(r) * r - c.b1 * mj;
        }
        h
    }

    pub(crate) fn memory_bytes(&self) -> usize {
        (self.start.capacity()
            + self.order.capacity()
            + self.cell_of.capacity()
            + self.cache_start.capacity())
            * 8
            + self.cache.capacity() * std::mem::size_of::<CachedPair>()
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
