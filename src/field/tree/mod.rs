//! A fast multipole method for the fields and forces of point dipoles: [`FastMultipole`].
//!
//! See [`FastMultipole`] for the method, its accuracy contract and its cost.

use glam::DVec3;

use crate::consts::MU0_OVER_4PI;
use crate::error::ParameterError;
use crate::field::FieldOperator;

mod cells;
mod dispatch;
mod harmonics;
mod near;
#[cfg(test)]
mod rates;

use cells::Tree;
use harmonics::{Batch, Operators, LANES, MAX_ORDER};
use near::Soa;

/// Counters of the last evaluation of a [`FastMultipole`], for performance reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct TreeStats {
    /// Number of dipoles.
    pub particles: usize,
    /// Number of tree cells.
    pub cells: usize,
    /// Number of leaf cells.
    pub leaves: usize,
    /// Depth of the deepest cell (the root has depth 0).
    pub depth: usize,
    /// Cell pairs coupled by multipole-to-local translations (each pair both ways).
    pub m2l_pairs: usize,
    /// Particle pairs summed directly with the exact kernels.
    pub direct_pairs: usize,
    /// Whether the last call rebuilt the tree (positions changed) or reused it.
    pub rebuilt: bool,
    /// Bytes of prepared near-field data (the inverse distances of the directly summed
    /// pairs, 8 per pair) the last call used or filled; 0 when they exceed the memory
    /// budget ([`FastMultipole::with_memory_budget`]).
    pub prepared_bytes: usize,
}

/// Fast multipole method for the dipolar fields (Eq. 8) and forces (Eqs. 3-4) of $N$ point
/// dipoles in open space, in $O(N)$ operations, at a requested accuracy.
///
/// # Method
/// The field is the gradient of the magnetic scalar potential,
/// $$ \mathbf B(\mathbf r) = -\frac{\mu_0}{4\pi}\nabla\Phi,\qquad
///    \Phi(\mathbf r) = \sum_j \frac{\mathbf m_j\cdot(\mathbf r-\mathbf r_j)}{|\mathbf r-\mathbf r_j|^3}, $$
/// and the force on dipole $i$ at fixed moments is
/// $\mathbf F_i = \nabla(\mathbf m_i\cdot\mathbf B) = -\frac{\mu_0}{4\pi}(\nabla\nabla\Phi)\\,\mathbf m_i$,
/// which equals $\sum_{j\ne i}\mathbf F_{ij}$ of Eq. 3.
///
/// 1. *Tree.* The particles are sorted into an adaptive binary tree: a cell splits in two
///    at the midpoint of the longest side of its particles' bounding box until it holds at
///    most `leaf_size` (32) particles. Each cell has a centre (of that box) and a radius
///    $r$ (largest distance of one of its particles from the centre).
/// 2. *Upward pass.* Each cell carries a multipole expansion of $\Phi$ of order $p$ in
///    solid harmonics, from its dipoles (leaves) or its children (translated).
/// 3. *Dual tree traversal.* Cells $A$, $B$ at centre distance $d$ interact by mutual
///    multipole-to-local translation (M2L) when
///    $$ \rho = \frac{r_A + r_B}{d} < \theta; $$
///    otherwise the larger cell is split. Pairs of leaves that fail the criterion, and pairs
///    of small cells for which it is cheaper, are summed directly with the exact pair
///    formulas of [`crate::dipole`]. An accepted pair is translated at the order
///    $q\le p$ whose truncation factor $(0.6\rho)^{q+1}$ matches $(0.6\theta)^{p+1}$, so
///    well-separated pairs cost less.
/// 4. *Translations* rotate the expansion so that the translation runs along $z$
///    (rotations about $z$ and a fixed axis swap), translate along $z$ and rotate back:
///    $O(p^3)$ each, computed for several pairs at once in vectorizable loops (with an
///    AVX2 copy chosen at run time on x86-64; results are bitwise identical).
/// 5. *Downward pass.* Local expansions are passed down the tree and evaluated at the
///    particles with their gradient (field) and Hessian (force).
///
/// # Accuracy
/// [`new`](Self::new) takes the requested relative error $\varepsilon$ of the field,
/// $$ e_2 = \frac{\big(\sum_i|\mathbf B_i-\mathbf B_i^{\rm direct}|^2\big)^{1/2}}
///                {\big(\sum_i|\mathbf B_i^{\rm direct}|^2\big)^{1/2}} \le \varepsilon, $$
/// over all particles, against the direct sum ([`DirectSum`](crate::DirectSum)), and maps
/// it to $(p, \theta)$ by a table ($\theta = 0.7$ and $p = 6, 8, 12, 14, 17$ for
/// $\varepsilon = 10^{-1}, \dots, 10^{-5}$; $\theta = 0.5$ and $p = 13, 15, 17, 18, 20$
/// for $10^{-6}, \dots, 10^{-10}$; $p$ interpolated in between). The table is calibrated
/// on a random suspension ($\phi = 0.3$, moments aligned or random), touching chains, a
/// dense body-centred bundle of chains (the hardest case), a thin slab and a cluster with
/// far outliers, so that $e_2$ is at least 2x below $\varepsilon$ on all of them
/// (`examples/tree_accuracy.rs --calibrate`, checked by `tests/field_tree.rs`). There, the
/// largest per-particle error relative to the RMS field,
/// $e_{\max} = \max_i|\mathbf B_i-\mathbf B_i^{\rm direct}|/B_{\rm rms}$, stays below
/// about $5\varepsilon$, and the force errors measured the same way below about
/// $3\varepsilon$ ($e_2$) and $30\varepsilon$ ($e_{\max}$). The errors grow slowly with
/// $N$ (about 2x from $10^4$ to $10^5$ particles). They are truncation errors, not a
/// rigorous bound for arbitrary configurations; [`with_parameters`](Self::with_parameters)
/// sets $p$, $\theta$ and the leaf size directly.
///
/// # Cost and state
/// The tree and the interaction lists are rebuilt only when the positions change (compared
/// bitwise with the previous call), so repeated calls at fixed positions, as in the
/// self-consistent moment solve, cost only the expansion passes and the direct sums. The
/// first call after a change of positions can also store the inverse distances of the
/// directly summed pairs for the following calls, within a memory budget
/// ([`with_memory_budget`](Self::with_memory_budget); results do not depend on it). All
/// buffers are kept between calls: at a stable $N$ nothing is allocated. Memory is $O(N)$,
/// 500 to 900 bytes per particle at $\varepsilon = 10^{-5}$ without the prepared data
/// ([`memory_bytes`](Self::memory_bytes)). The translations can use fused multiply-adds
/// on CPUs with FMA ([`with_fused_translations`](Self::with_fused_translations)).
/// Evaluations are deterministic; serial by default, with the far and near fields as three
/// tasks after [`with_threads`](Self::with_threads) (feature `rayon`), bitwise identical
/// either way. See `examples/tree_accuracy.rs` for timings.
///
/// # Degenerate input
/// Coincident particles do not interact (their pair is skipped as a self pair) and do not
/// spoil the other particles. Non-finite positions give non-finite fields and forces for
/// all particles (the tree cannot be built); the operator recovers on the next call.
///
/// # Panics
/// If the buffer lengths differ from `positions.len()` (as for every [`FieldOperator`]).
///
/// ```
/// use mrfluid::{glam::DVec3, DirectSum, FastMultipole, FieldOperator};
/// // a 10 x 10 x 10 cubic lattice of aligned 1 um spheres, 1.2 um apart
/// let pos: Vec<DVec3> = (0..1000)
///     .map(|k| 1.2e-6 * DVec3::new((k % 10) as f64, (k / 10 % 10) as f64, (k / 100) as f64))
///     .collect();
/// let mom = vec![DVec3::new(0.0, 0.0, 3e-13); 1000];
/// let (mut b_fast, mut b_direct) = (vec![DVec3::ZERO; 1000], vec![DVec3::ZERO; 1000]);
/// FastMultipole::new(1e-6)?.fields(&pos, &mom, &mut b_fast);
/// DirectSum::new().fields(&pos, &mom, &mut b_direct);
/// let err: f64 = b_fast.iter().zip(&b_direct).map(|(a, b)| (*a - *b).length_squared()).sum();
/// let norm: f64 = b_direct.iter().map(|b| b.length_squared()).sum();
/// assert!((err / norm).sqrt() < 1e-6);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Clone)]
pub struct FastMultipole {
    accuracy: Option<f64>,
    theta: f64,
    leaf_size: usize,
    ops: Operators,
    tree: Tree,
    cached: Vec<DVec3>,
    valid: bool,
    scale: f64,
    /// M2L pairs by translation order `q` (index `q`, $q\le p$).
    m2l: Vec<Vec<[u32; 2]>>,
    /// `split[q]`: pairs `m2l[q][..split[q]]` form the first translation segment, the rest
    /// the second (see `split_translations`).
    split: Vec<usize>,
    p2p: Vec<[u32; 2]>,
    p2p_self: Vec<u32>,
    stack: Vec<[u32; 2]>,
    mult: Vec<f64>,
    local: Vec<f64>,
    has_local: Vec<bool>,
    /// Local expansions from the second translation segment, added to `local` in a fixed
    /// order before the downward pass.
    local2: Vec<f64>,
    has_local2: Vec<bool>,
    soa: Soa,
    /// Prepared inverse distances of the directly summed pairs (`near::FILL`/`LOAD`).
    inv_r: Vec<f64>,
    /// Whether `inv_r` holds the current geometry's values.
    inv_r_ready: bool,
    /// Largest size of `inv_r` \[bytes\].
    budget: usize,
    /// What this evaluation's direct sums do with `inv_r`.
    near_mode: u8,
    batch: Batch,
    batch2: Batch,
    rows: Vec<harmonics::Row>,
    stats: TreeStats,
    simd: dispatch::Simd,
    fused: bool,
    threads: usize,
}

impl std::fmt::Debug for FastMultipole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FastMultipole")
            .field("accuracy", &self.accuracy)
            .field("order", &self.ops.p)
            .field("theta", &self.theta)
            .field("leaf_size", &self.leaf_size)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Default memory budget of the prepared near-field data \[bytes\]: none (measured a net
/// loss for solves of fewer than 13 to 45 evaluations at N = 1e5, `docs/performance.md`).
const DEFAULT_BUDGET: usize = 0;

/// Smallest accuracy accepted by [`FastMultipole::new`].
pub const MIN_ACCURACY: f64 = 1e-10;

impl FastMultipole {
    /// A fast multipole operator with requested relative field error `accuracy`
    /// (dimensionless, $10^{-10}\le\varepsilon<1$; see the type docs for its definition).
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] if `accuracy` is NaN or outside $[10^{-10}, 1)$.
    ///
    /// ```
    /// use mrfluid::FastMultipole;
    /// let fmm = FastMultipole::new(1e-5)?;
    /// assert!(fmm.order() >= 4);
    /// assert!(FastMultipole::new(0.0).is_err() && FastMultipole::new(f64::NAN).is_err());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn new(accuracy: f64) -> Result<Self, ParameterError> {
        if !(MIN_ACCURACY..1.0).contains(&accuracy) {
            return Err(ParameterError::OutOfRange {
                name: "accuracy (relative field error)",
                value: accuracy,
                range: "[1e-10, 1)",
            });
        }
        let (order, theta, leaf_size) = parameters_for(accuracy);
        let mut s = Self::build(order, theta, leaf_size);
        s.accuracy = Some(accuracy);
        Ok(s)
    }

    /// An operator with explicit method parameters, for tuning and studies: expansion order
    /// `order` ($2\le p\le 24$), opening parameter `theta` ($0<\theta<1$, dimensionless; the
    /// multipole acceptance criterion is $r_A + r_B < \theta d$) and `leaf_size` (largest
    /// number of particles in a leaf, $\ge 1$).
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] for a parameter outside its range (NaN included).
    ///
    /// ```
    /// use mrfluid::FastMultipole;
    /// let fmm = FastMultipole::with_parameters(8, 0.5, 32)?;
    /// assert_eq!((fmm.order(), fmm.theta(), fmm.leaf_size()), (8, 0.5, 32));
    /// assert!(FastMultipole::with_parameters(8, 1.0, 32).is_err());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn with_parameters(
        order: usize,
        theta: f64,
        leaf_size: usize,
    ) -> Result<Self, ParameterError> {
        if !(2..=MAX_ORDER).contains(&order) {
            return Err(ParameterError::OutOfRange {
                name: "order (expansion order)",
                value: order as f64,
                range: "[2, 24]",
            });
        }
        if !(theta > 0.0 && theta < 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "theta (opening parameter)",
                value: theta,
                range: "(0, 1)",
            });
        }
        if leaf_size == 0 {
            return Err(ParameterError::OutOfRange {
                name: "leaf_size (particles per leaf)",
                value: 0.0,
                range: "[1, inf)",
            });
        }
        Ok(Self::build(order, theta, leaf_size))
    }

    fn build(order: usize, theta: f64, leaf_size: usize) -> Self {
        let ops = Operators::new(order);
        let nc = ops.nc;
        Self {
            accuracy: None,
            theta,
            leaf_size,
            ops,
            tree: Tree::default(),
            cached: Vec::new(),
            valid: false,
            scale: 1.0,
            m2l: vec![Vec::new(); order + 1],
            split: vec![0; order + 1],
            p2p: Vec::new(),
            p2p_self: Vec::new(),
            stack: Vec::new(),
            mult: Vec::new(),
            local: Vec::new(),
            has_local: Vec::new(),
            local2: Vec::new(),
            has_local2: Vec::new(),
            soa: Soa::default(),
            inv_r: Vec::new(),
            inv_r_ready: false,
            budget: DEFAULT_BUDGET,
            near_mode: near::COMPUTE,
            batch: Batch::new(order),
            batch2: Batch::new(order),
            rows: vec![[0.0; LANES]; 4 * nc],
            stats: TreeStats::default(),
            simd: dispatch::Simd::detect(),
            fused: false,
            threads: 1,
        }
    }

    /// Runs the far-field passes and the near-field direct sums of each evaluation as rayon
    /// tasks when `threads` is not 1 (`0` or `>= 2`; feature `rayon`); `1` (the default) is
    /// serial. The near field is one task; the far field is the upward pass followed by the
    /// translations split into two segments (balanced against the near field by a cost
    /// model of the tree alone, never by the thread count), each accumulating into its own local expansions, which the
    /// downward pass adds in a fixed order. The tasks touch disjoint buffers and keep the
    /// serial order of operations (the serial path runs the same segments), so the results
    /// are bitwise identical to the serial ones, for any pool size. They run on the current
    /// rayon pool (choose it with [`rayon::ThreadPool::install`]); the tree build and the
    /// downward pass stay serial, so at most three cores are used and the speed-up on two is
    /// below two (measured in `docs/performance.md`).
    ///
    /// ```
    /// let fmm = mrfluid::FastMultipole::new(1e-5)?.with_threads(2);
    /// assert_eq!(fmm.threads(), 2);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    #[cfg(feature = "rayon")]
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads;
        self
    }

    /// Sets the memory budget `bytes` \[bytes\] of the data prepared once per geometry: the
    /// inverse distances $u = 1/r$ of the directly summed pairs, 8 bytes per pair (about 840
    /// pairs per particle at $\varepsilon = 10^{-5}$, i.e. about 6.8 kB per particle). They are
    /// computed by the first evaluation after the positions change and read by the following
    /// ones (the moment iterations of a self-consistent solve), which then skip a square
    /// root and a division per pair. The values are the very bits the direct sums compute,
    /// so results do not depend on the budget. When they need more than `bytes` they are
    /// not stored and every evaluation computes them. Default `0` (off): on the AMD EPYC
    /// test machine at $N = 10^5$ storing them cost as much CPU time as 13 to 45 later
    /// evaluations save, so they pay only when many evaluations share one geometry (see
    /// `docs/performance.md`); $2^{30}$ (1 GiB) prepares up to about $1.5\cdot10^5$
    /// particles at $\varepsilon = 10^{-5}$.
    ///
    /// ```
    /// let fmm = mrfluid::FastMultipole::new(1e-5)?.with_memory_budget(1 << 30);
    /// assert_eq!(fmm.memory_budget(), 1 << 30);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn with_memory_budget(mut self, bytes: usize) -> Self {
        self.budget = bytes;
        self
    }

    /// The memory budget of the prepared data \[bytes\]; see
    /// [`with_memory_budget`](Self::with_memory_budget).
    pub fn memory_budget(&self) -> usize {
        self.budget
    }

    /// Whether the translations (M2L) may use fused multiply-add instructions, on CPUs that
    /// have them (x86-64 with AVX2 and FMA; detected at run time). With `true` the fields
    /// and forces differ in the last bits from those of a CPU without FMA (far below the
    /// requested accuracy). Default `false`, which gives bitwise the same results on every
    /// instruction set: on the AMD EPYC test machine the fused translations were not
    /// measurably faster (`docs/performance.md`). Either way results are bitwise the same
    /// for every thread count and memory budget.
    ///
    /// ```
    /// let fmm = mrfluid::FastMultipole::new(1e-5)?.with_fused_translations(true);
    /// assert!(fmm.fused_translations());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn with_fused_translations(mut self, fused: bool) -> Self {
        self.fused = fused;
        self
    }

    /// The setting of [`with_fused_translations`](Self::with_fused_translations).
    pub fn fused_translations(&self) -> bool {
        self.fused
    }

    /// The thread setting (`1` serial, otherwise far and near field side by side); see
    /// `with_threads` (feature `rayon`).
    ///
    /// ```
    /// assert_eq!(mrfluid::FastMultipole::new(1e-5)?.threads(), 1);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The requested accuracy, if built by [`new`](Self::new).
    pub fn accuracy(&self) -> Option<f64> {
        self.accuracy
    }

    /// Expansion order $p$.
    pub fn order(&self) -> usize {
        self.ops.p
    }

    /// Opening parameter $\theta$ of the acceptance criterion $r_A + r_B < \theta d$.
    pub fn theta(&self) -> f64 {
        self.theta
    }

    /// Largest number of particles in a leaf cell.
    pub fn leaf_size(&self) -> usize {
        self.leaf_size
    }

    /// Counters of the last evaluation.
    pub fn stats(&self) -> TreeStats {
        self.stats
    }

    /// Bytes held by the operator's buffers (tree, expansions, lists, scratch).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        self.tree.bytes()
            + self.cached.capacity() * size_of::<DVec3>()
            + (self.m2l.iter().map(Vec::capacity).sum::<usize>()
                + self.p2p.capacity()
                + self.stack.capacity())
                * size_of::<[u32; 2]>()
            + self.p2p_self.capacity() * size_of::<u32>()
            + self.inv_r.capacity() * size_of::<f64>()
            + (self.mult.capacity() + self.local.capacity() + self.local2.capacity())
                * size_of::<f64>()
            + self.rows.capacity() * size_of::<harmonics::Row>()
            + self.has_local.capacity()
            + self.has_local2.capacity()
            + self.split.capacity() * size_of::<usize>()
            + self.soa.bytes()
            + (self.batch.x.len() * 4 + self.batch2.x.len() * 4) * size_of::<harmonics::Row>()
    }

    /// Rebuilds the tree and the interaction lists for `positions` (all finite).
    fn rebuild(&mut self, positions: &[DVec3]) {
        self.tree.build(positions, self.leaf_size);
        self.soa.set_positions(&self.tree.pos);
        self.cached.clear();
        self.cached.extend_from_slice(positions);
        self.valid = true;
        self.inv_r_ready = false;
        let root = self.tree.cells[0];
        self.scale = if root.radius > 0.0 {
            0.5 / root.radius
        } else {
            1.0
        };
        let ncell = self.tree.cells.len();
        let w = 2 * self.ops.nc;
        self.mult.resize(ncell * w, 0.0);
        self.local.resize(ncell * w, 0.0);
        self.has_local.resize(ncell, false);
        self.local2.resize(ncell * w, 0.0);
        self.has_local2.resize(ncell, false);
        self.traverse();
        // pairs sharing a cell next to each other: its expansions stay in cache
        for list in self.m2l.iter_mut() {
            list.sort_unstable();
        }
        self.p2p.sort_unstable();
        let cells = &self.tree.cells;
        self.stats = TreeStats {
            particles: positions.len(),
            cells: ncell,
            leaves: cells.iter().filter(|c| c.is_leaf()).count(),
            depth: self.tree.depth as usize,
            m2l_pairs: self.m2l.iter().map(Vec::len).sum(),
            direct_pairs: self
                .p2p
                .iter()
                .map(|&[a, b]| cells[a as usize].count() * cells[b as usize].count())
                .sum::<usize>()
                + self
                    .p2p_self
                    .iter()
                    .map(|&a| {
                        let k = cells[a as usize].count();
                        k * (k - 1) / 2
                    })
                    .sum::<usize>(),
            rebuilt: true,
            prepared_bytes: 0,
        };
        self.split_translations();
    }

    /// Splits the translation lists into two segments, the second accumulating into its own
    /// local expansions, so that the translations can run as two tasks beside the near
    /// field, balanced as first segment = near field + second segment (modelled cost). The split depends on the tree only, never on the thread
    /// count, and the serial path runs the same two segments: results are bitwise identical
    /// for any thread count. Cost model: a mutual M2L of order $q$ costs about
    /// `direct_cost(q)` direct pairs; the first segment (run after the upward pass, on
    /// the first task) takes half of translations plus near field, the second task runs the
    /// near field and then the rest.
    fn split_translations(&mut self) {
        let m2l_cost: usize = (self.m2l.iter().enumerate())
            .map(|(q, list)| list.len() * direct_cost(q))
            .sum();
        let mut remaining = m2l_cost.div_ceil(2) + self.stats.direct_pairs / 2;
        for (q, list) in self.m2l.iter().enumerate() {
            // direct_cost grows with q: once a list is cut, the later ones are all second
            let k = list.len().min(remaining / direct_cost(q));
            self.split[q] = k;
            remaining -= k * direct_cost(q);
        }
    }

    /// Dual tree traversal: fills the M2L and direct interaction lists.
    fn traverse(&mut self) {
        let cells = &self.tree.cells;
        let p = self.ops.p;
        for list in self.m2l.iter_mut() {
            list.clear();
        }
        self.p2p.clear();
        self.p2p_self.clear();
        self.stack.clear();
        self.stack.push([0, 0]);
        while let Some([a, b]) = self.stack.pop() {
            let (ca, cb) = (&cells[a as usize], &cells[b as usize]);
            if a == b {
                if ca.is_leaf() {
                    self.p2p_self.push(a);
                } else {
                    for i in ca.children() {
                        for j in i..ca.children().end {
                            self.stack.push([i as u32, j as u32]);
                        }
                    }
                }
                continue;
            }
            let np = ca.count() * cb.count();
            let d = (ca.centre - cb.centre).length();
            let ratio = (ca.radius + cb.radius) / d;
            if ratio < self.theta {
                let q = translation_order(ratio, self.theta, p);
                if np <= direct_cost(q) {
                    self.p2p.push([a, b]);
                } else {
                    self.m2l[q].push([a, b]);
                }
                continue;
            }
            if (ca.is_leaf() && cb.is_leaf()) || np <= direct_cost(p) {
                self.p2p.push([a, b]);
                continue;
            }
            if !ca.is_leaf() && (cb.is_leaf() || ca.radius >= cb.radius) {
                for c in ca.children() {
                    self.stack.push([c as u32, b]);
                }
            } else {
                for c in cb.children() {
                    self.stack.push([a, c as u32]);
                }
            }
        }
    }

    /// Fields (and forces if `forces` is given) for the current positions and moments.
    fn evaluate(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        mut forces: Option<&mut [DVec3]>,
    ) {
        let n = positions.len();
        assert_eq!(moments.len(), n, "moments.len() must equal positions.len()");
        assert_eq!(fields.len(), n, "fields.len() must equal positions.len()");
        if let Some(f) = forces.as_deref() {
            assert_eq!(f.len(), n, "forces.len() must equal positions.len()");
        }
        if n < 2 {
            fields.fill(DVec3::ZERO);
            if let Some(f) = forces.as_deref_mut() {
                f.fill(DVec3::ZERO);
            }
            self.stats = TreeStats {
                particles: n,
                ..TreeStats::default()
            };
            return;
        }
        if self.valid && self.cached.as_slice() == positions {
            self.stats.rebuilt = false;
        } else {
            if !positions.iter().all(|p| p.is_finite()) {
                self.valid = false;
                fields.fill(DVec3::NAN);
                if let Some(f) = forces.as_deref_mut() {
                    f.fill(DVec3::NAN);
                }
                return;
            }
            self.rebuild(positions);
        }
        let want_forces = forces.is_some();
        self.soa.set_moments(moments, &self.tree.perm, want_forces);
        let prepared = self.stats.direct_pairs * std::mem::size_of::<f64>();
        self.near_mode = if prepared == 0 || prepared > self.budget {
            self.inv_r = Vec::new();
            self.inv_r_ready = false;
            self.stats.prepared_bytes = 0;
            near::COMPUTE
        } else if self.inv_r_ready {
            near::LOAD
        } else {
            self.inv_r.clear();
            self.inv_r.resize(self.stats.direct_pairs, 0.0);
            near::FILL
        };
        dispatch::passes(self, want_forces);
        if self.near_mode == near::FILL {
            self.inv_r_ready = true;
            self.stats.prepared_bytes = prepared;
        }
        let s = &self.soa;
        for (k, &i) in self.tree.perm.iter().enumerate() {
            fields[i as usize] = MU0_OVER_4PI * DVec3::new(s.bx[k], s.by[k], s.bz[k]);
        }
        if let Some(f) = forces {
            for (k, &i) in self.tree.perm.iter().enumerate() {
                f[i as usize] = MU0_OVER_4PI * DVec3::new(s.fx[k], s.fy[k], s.fz[k]);
            }
        }
    }

    /// The far-field passes (upward pass, translations) and the near-field direct sums of
    /// the current positions and moments. They read and write disjoint buffers, so they can
    /// run side by side (see [`dispatch`]).
    fn jobs(&mut self) -> (FarJob<'_>, NearJob<'_>) {
        let (near, moments) = self.soa.views();
        (
            FarJob {
                ops: &self.ops,
                tree: &self.tree,
                scale: self.scale,
                m2l: &self.m2l,
                split: &self.split,
                moments,
                mult: &mut self.mult,
                local: [&mut self.local, &mut self.local2],
                has_local: [&mut self.has_local, &mut self.has_local2],
                batch: [&mut self.batch, &mut self.batch2],
                rows: &mut self.rows,
            },
            NearJob {
                cells: &self.tree.cells,
                p2p_self: &self.p2p_self,
                p2p: &self.p2p,
                near,
                mode: self.near_mode,
                inv_r: &mut self.inv_r,
            },
        )
    }

    /// L2L down the tree level by level (in batches of `LANES` children), L2P at the leaves
    /// (`LANES` particles at a time).
    #[inline(always)]
    fn downward(&mut self, forces: bool) {
        // the second translation segment, added in a fixed order
        for (l, &l2) in self.local.iter_mut().zip(&self.local2) {
            *l += l2;
        }
        for (h, &h2) in self.has_local.iter_mut().zip(&self.has_local2) {
            *h |= h2;
        }
        let ops = &self.ops;
        let w = 2 * ops.nc;
        let cells = &self.tree.cells;
        let levels = &self.tree.levels;
        let batch = &mut self.batch;
        let mut dest = [0usize; LANES];
        for lev in 0..levels.len().saturating_sub(2) {
            let mut fill = 0;
            for parent in levels[lev] as usize..levels[lev + 1] as usize {
                if !self.has_local[parent] {
                    continue;
                }
                let pc = cells[parent];
                for ch in pc.children() {
                    let src = &self.local[parent * w..(parent + 1) * w];
                    for (row, &v) in batch.x.iter_mut().zip(src) {
                        row[fill] = v;
                    }
                    let d = (cells[ch].centre - pc.centre) * self.scale;
                    batch.set_shift(ops, fill, Some(d));
                    dest[fill] = ch;
                    self.has_local[ch] = true;
                    fill += 1;
                    if fill == LANES {
                        flush_l2l(ops, batch, &dest, fill, &mut self.local, w);
                        fill = 0;
                    }
                }
            }
            if fill > 0 {
                flush_l2l(ops, batch, &dest, fill, &mut self.local, w);
            }
        }
        let kb = -self.scale.powi(3);
        let kf = -self.scale.powi(4);
        let scr = &mut self.rows[..w];
        for (c, cell) in cells.iter().enumerate() {
            if !cell.is_leaf() || !self.has_local[c] {
                continue;
            }
            let lc = &self.local[c * w..(c + 1) * w];
            let (lo, hi) = (cell.lo as usize, cell.hi as usize);
            let mut k0 = lo;
            while k0 < hi {
                let nt = LANES.min(hi - k0);
                let mut rho = [[0.0; LANES]; 3];
                for (t, &pos) in self.tree.pos[k0..k0 + nt].iter().enumerate() {
                    let x = (pos - cell.centre) * self.scale;
                    rho[0][t] = x.x;
                    rho[1][t] = x.y;
                    rho[2][t] = x.z;
                }
                let (g, h) = ops.l2p_lanes(lc, &rho, forces, scr);
                let s = &mut self.soa;
                for t in 0..nt {
                    let k = k0 + t;
                    s.bx[k] += kb * g[0][t];
                    s.by[k] += kb * g[1][t];
                    s.bz[k] += kb * g[2][t];
                    if forces {
                        let m = s.moment(k);
                        s.fx[k] += kf * (h[0][t] * m.x + h[3][t] * m.y + h[4][t] * m.z);
                        s.fy[k] += kf * (h[3][t] * m.x + h[1][t] * m.y + h[5][t] * m.z);
                        s.fz[k] += kf * (h[4][t] * m.x + h[5][t] * m.y + h[2][t] * m.z);
                    }
                }
                k0 += LANES;
            }
        }
    }
}

/// The upward pass and the translations: they read the sorted moments and write the
/// multipole and local expansions (the two translation segments into their own buffers).
pub(super) struct FarJob<'a> {
    ops: &'a Operators,
    tree: &'a Tree,
    scale: f64,
    m2l: &'a [Vec<[u32; 2]>],
    split: &'a [usize],
    moments: [&'a [f64]; 3],
    mult: &'a mut [f64],
    local: [&'a mut [f64]; 2],
    has_local: [&'a mut [bool]; 2],
    batch: [&'a mut Batch; 2],
    rows: &'a mut [harmonics::Row],
}

impl<'a> FarJob<'a> {
    /// Upward pass, then both translation segments (serial); `F`: fused translations.
    #[inline(always)]
    pub(super) fn run<const F: bool>(mut self) {
        self.upward();
        for job in self.segments() {
            job.run::<F>();
        }
    }

    /// The two translation segments, which can run side by side after the upward pass.
    pub(super) fn segments(self) -> [M2lJob<'a>; 2] {
        let mult: &'a [f64] = self.mult;
        let [l0, l1] = self.local;
        let [h0, h1] = self.has_local;
        let [b0, b1] = self.batch;
        let job = |second, local, has_local, batch| M2lJob {
            ops: self.ops,
            cells: &self.tree.cells,
            scale: self.scale,
            m2l: self.m2l,
            split: self.split,
            second,
            mult,
            local,
            has_local,
            batch,
        };
        [job(false, l0, h0, b0), job(true, l1, h1, b1)]
    }

    /// P2M at the leaves, M2M up the tree level by level (in batches of `LANES` children).
    #[inline(always)]
    pub(super) fn upward(&mut self) {
        let ops = self.ops;
        let nc = ops.nc;
        let w = 2 * nc;
        let cells = &self.tree.cells;
        let (acc, rest) = self.rows.split_at_mut(w);
        let (scr, _) = rest.split_at_mut(w);
        self.mult.fill(0.0);
        for (c, cell) in cells.iter().enumerate() {
            if !cell.is_leaf() {
                continue;
            }
            acc.fill([0.0; LANES]);
            let (lo, hi) = (cell.lo as usize, cell.hi as usize);
            let mut k0 = lo;
            while k0 < hi {
                let mut a = [[0.0; LANES]; 3];
                let mut mom = [[0.0; LANES]; 3];
                for t in 0..LANES.min(hi - k0) {
                    let k = k0 + t;
                    let x = (self.tree.pos[k] - cell.centre) * self.scale;
                    a[0][t] = x.x;
                    a[1][t] = x.y;
                    a[2][t] = x.z;
                    let m = DVec3::new(self.moments[0][k], self.moments[1][k], self.moments[2][k]);
                    mom[0][t] = m.x;
                    mom[1][t] = m.y;
                    mom[2][t] = m.z;
                }
                ops.p2m_lanes(&a, &mom, acc, scr);
                k0 += LANES;
            }
            for (m, row) in self.mult[c * w..(c + 1) * w].iter_mut().zip(acc.iter()) {
                *m = row.iter().sum();
            }
        }
        let levels = &self.tree.levels;
        let batch = &mut *self.batch[0];
        let mut dest = [0usize; LANES];
        for lev in (0..levels.len().saturating_sub(2)).rev() {
            let mut fill = 0;
            for parent in levels[lev] as usize..levels[lev + 1] as usize {
                let pc = cells[parent];
                for ch in pc.children() {
                    let src = &self.mult[ch * w..(ch + 1) * w];
                    for (row, &v) in batch.x.iter_mut().zip(src) {
                        row[fill] = v;
                    }
                    let d = (cells[ch].centre - pc.centre) * self.scale;
                    batch.set_shift(ops, fill, Some(d));
                    dest[fill] = parent;
                    fill += 1;
                    if fill == LANES {
                        flush_m2m(ops, batch, &dest, fill, self.mult, w);
                        fill = 0;
                    }
                }
            }
            if fill > 0 {
                flush_m2m(ops, batch, &dest, fill, self.mult, w);
            }
        }
    }
}

/// One segment of the translations: reads the multipoles, writes its own local expansions.
pub(super) struct M2lJob<'a> {
    ops: &'a Operators,
    cells: &'a [cells::Cell],
    scale: f64,
    m2l: &'a [Vec<[u32; 2]>],
    split: &'a [usize],
    second: bool,
    mult: &'a [f64],
    local: &'a mut [f64],
    has_local: &'a mut [bool],
    batch: &'a mut Batch,
}

impl M2lJob<'_> {
    /// Mutual M2L over the segment's part of the interaction lists, in batches of
    /// `LANES / 2` pairs; `F`: with fused multiply-adds.
    #[inline(always)]
    pub(super) fn run<const F: bool>(self) {
        let ops = self.ops;
        let w = 2 * ops.nc;
        let half = LANES / 2;
        self.local.fill(0.0);
        self.has_local.fill(false);
        let cells = self.cells;
        let batch = &mut *self.batch;
        let nc = ops.nc;
        for (q, list) in self.m2l.iter().enumerate() {
            let (first, second) = list.split_at(self.split[q]);
            let list = if self.second { second } else { first };
            // rows of degree <= q: real parts 0..nq, imaginary parts nc..nc + nq
            let nq = harmonics::ncoef(q);
            let rows = (0..nq).chain(nc..nc + nq);
            for chunk in list.chunks(half) {
                for (i, &[a, b]) in chunk.iter().enumerate() {
                    let (a, b) = (a as usize, b as usize);
                    let ma = &self.mult[a * w..(a + 1) * w];
                    let mb = &self.mult[b * w..(b + 1) * w];
                    for k in rows.clone() {
                        batch.x[k][2 * i] = ma[k];
                        batch.x[k][2 * i + 1] = mb[k];
                    }
                    let d = (cells[b].centre - cells[a].centre) * self.scale;
                    batch.set_pair(ops, i, Some(d), q);
                }
                for i in chunk.len()..half {
                    batch.set_pair(ops, i, None, q);
                }
                ops.m2l_batch::<F>(batch, q);
                for (i, &[a, b]) in chunk.iter().enumerate() {
                    let (a, b) = (a as usize, b as usize);
                    for k in rows.clone() {
                        let row = &batch.x[k];
                        self.local[b * w + k] += row[2 * i];
                        self.local[a * w + k] += row[2 * i + 1];
                    }
                    self.has_local[a] = true;
                    self.has_local[b] = true;
                }
            }
        }
    }
}

/// The direct sums over the near-field lists: they read the sorted positions and moments
/// and write the accumulated fields and forces.
pub(super) struct NearJob<'a> {
    cells: &'a [cells::Cell],
    p2p_self: &'a [u32],
    p2p: &'a [[u32; 2]],
    near: near::Near<'a>,
    /// `near::COMPUTE`, `FILL` or `LOAD` the prepared inverse distances `inv_r`.
    mode: u8,
    inv_r: &'a mut [f64],
}

impl NearJob<'_> {
    #[inline(always)]
    pub(super) fn run<const FORCES: bool>(self) {
        match self.mode {
            near::FILL => self.run_mode::<FORCES, { near::FILL }>(),
            near::LOAD => self.run_mode::<FORCES, { near::LOAD }>(),
            _ => self.run_mode::<FORCES, { near::COMPUTE }>(),
        }
    }

    #[inline(always)]
    fn run_mode<const FORCES: bool, const MODE: u8>(mut self) {
        let cells = self.cells;
        let mut at = 0;
        for &a in self.p2p_self {
            let c = cells[a as usize];
            self.near
                .self_block::<FORCES, MODE>(c.lo as usize..c.hi as usize, self.inv_r, &mut at);
        }
        for &[a, b] in self.p2p {
            let (ca, cb) = (cells[a as usize], cells[b as usize]);
            self.near.pair_block::<FORCES, MODE>(
                ca.lo as usize..ca.hi as usize,
                cb.lo as usize..cb.hi as usize,
                self.inv_r,
                &mut at,
            );
        }
    }
}

/// Runs a batch of `fill` M2M columns and adds column `c` to the multipole of `dest[c]`.
#[inline(always)]
fn flush_m2m(
    ops: &Operators,
    batch: &mut Batch,
    dest: &[usize; LANES],
    fill: usize,
    mult: &mut [f64],
    w: usize,
) {
    for c in fill..LANES {
        batch.set_shift(ops, c, None);
    }
    ops.m2m_batch(batch);
    for (c, &d) in dest.iter().enumerate().take(fill) {
        for (m, row) in mult[d * w..(d + 1) * w].iter_mut().zip(batch.x.iter()) {
            *m += row[c];
        }
    }
}

/// Runs a batch of `fill` L2L columns and adds column `c` to the local expansion of
/// `dest[c]`.
#[inline(always)]
fn flush_l2l(
    ops: &Operators,
    batch: &mut Batch,
    dest: &[usize; LANES],
    fill: usize,
    local: &mut [f64],
    w: usize,
) {
    for c in fill..LANES {
        batch.set_shift(ops, c, None);
    }
    ops.l2l_batch(batch);
    for (c, &d) in dest.iter().enumerate().take(fill) {
        for (l, row) in local[d * w..(d + 1) * w].iter_mut().zip(batch.x.iter()) {
            *l += row[c];
        }
    }
}

/// Translation order for a pair of cells at `ratio` $= (r_A + r_B)/d < \theta$: the order
/// $q\le p$ whose truncation factor $(c\\,\rho)^{q+1}$ matches that of the worst accepted
/// pair, $(c\\,\theta)^{p+1}$. The particles of a cell sit on average well inside its
/// radius; $c = 0.6$ accounts for that (with $c = 1$, the worst-case bound, pairs far
/// inside the criterion would be truncated too early and dominate the error).
fn translation_order(ratio: f64, theta: f64, p: usize) -> usize {
    const C: f64 = 0.6;
    let q = if ratio > 0.0 {
        ((p + 1) as f64 * (C * theta).ln() / (C * ratio).ln()).ceil() as usize
    } else {
        0
    };
    q.saturating_sub(1).clamp(p.min(2), p)
}

/// Largest number of particle pairs summed directly rather than by a mutual M2L of order
/// `q`, which costs about as much as `100 + q^3 / 4` direct pairs (measured).
fn direct_cost(q: usize) -> usize {
    100 + q * q * q / 4
}

/// Orders at opening parameter 0.7 for $\varepsilon = 10^{-1}..10^{-5}$ and at 0.5 for
/// $\varepsilon = 10^{-5}..10^{-10}$: the smallest orders whose field error $e_2$ on every
/// calibration scene (`examples/tree_accuracy.rs --calibrate`; the dense bundle of chains is
/// the hardest) is at least 2x below the decade.
const ORDERS_THETA_07: [usize; 5] = [6, 8, 12, 14, 17];
const ORDERS_THETA_05: [usize; 6] = [11, 13, 15, 17, 18, 20];

/// Leaf size: balances the direct near field against the translations.
const LEAF_SIZE: usize = 32;

/// Maps a requested relative field error to (order, theta, leaf size), interpolating the
/// order linearly in $\log_{10}\varepsilon$ between the calibrated decades and rounding up.
fn parameters_for(accuracy: f64) -> (usize, f64, usize) {
    let x = -accuracy.log10(); // 0 < x <= 10
    let interpolate = |table: &[usize], first_decade: f64| {
        let t = (x - first_decade).max(0.0);
        let k = (t.floor() as usize).min(table.len() - 1);
        let lo = table[k] as f64;
        let hi = table[(k + 1).min(table.len() - 1)] as f64;
        (lo + (t - k as f64).min(1.0) * (hi - lo) - 1e-9).ceil() as usize
    };
    if x <= 5.0 {
        (interpolate(&ORDERS_THETA_07, 1.0), 0.7, LEAF_SIZE)
    } else {
        (interpolate(&ORDERS_THETA_05, 5.0), 0.5, LEAF_SIZE)
    }
}

impl FieldOperator for FastMultipole {
    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
        self.evaluate(positions, moments, fields, None);
    }

    fn fields_and_forces(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        self.evaluate(positions, moments, fields, Some(forces));
    }

    fn name(&self) -> &'static str {
        "fmm"
    }
}
