//! Self-consistent particle moments (paper Sec. 3.1, Eqs. 7, 8, 10, 11) and the tangent
//! (linearized) problem behind $\mu_{r,\mathrm{dif}}$ (Eq. 28).
//!
//! # The fixed-point problem
//! For magnetic particles $i = 1\dots N$ at fixed positions, with volumes $V_i$, the local
//! field (Eq. 7) is $\mathbf B_i = \mathbf B_\mathrm{applied} + \sum_{j\ne i} \mathbf B_{ij}(\mathbf m_j)$
//! and the moment is $\mathbf m_i = V_i \mathbf M_i(\mathbf B_i)$ with $\mathbf M_i$ the
//! isolated-particle response of Eq. 10 ([`Material::magnetization_vector`]). Writing the
//! moments as one vector $x$, the solution is a fixed point $x = G(x)$ of the map
//! $G(x)\_i = V_i \mathbf M_i(\mathbf B_\mathrm{applied} + [T x]\_i)$, where $T$ is the dipole
//! field operator ([`FieldOperator`]). One evaluation of $G$ costs one field evaluation
//! (none at $x = 0$) and $N$ scalar root finds of Eq. 10.
//!
//! # Methods
//! - [`Picard`]: the paper's algorithm exactly (steps 1-4 of Sec. 3.1): $x_{n+1} = G(x_n)$
//!   from $x_0 = 0$ until $\max_i \lvert \mathbf M_i(n) - \mathbf M_i(n-1)\rvert < \epsilon$
//!   (Eq. 11). In the linear regime $G$ is affine with Jacobian $\beta K$ (per particle
//!   $\beta = \chi_\mathrm{part}/3$, $K$ the coupling matrix in units of $a^3$), and Picard
//!   converges only when the spectral radius $\rho(\beta K) < 1$; it diverges in dense
//!   aggregates at high $\chi_\mathrm{mat}$ (REFERENCE.md section 5). Note that Eq. 11 bounds
//!   the *step*, not the error: near $\rho = 1$ the error is about step$/(1-\rho)$.
//! - [`Anderson`] (the default): Anderson mixing (type II, Walker and Ni 2011) of the
//!   residual $f(x) = G(x) - x$ over the last `depth` iterates. For an affine $G$ it is
//!   equivalent to GMRES on $(I - \beta K) x = b$, so it converges whatever the sign and
//!   size of the eigenvalues of $\beta K$, in the 10-25 evaluations that a Krylov method
//!   needs. It stops on the **relative residual of Eq. 10 itself**,
//!   $\lVert G(x) - x\rVert_2 / \lVert G(x)\rVert_2 \le$ `tolerance`, i.e. how far the
//!   returned moments are from satisfying Eq. 10 in their own local fields.
//!
//! Both return a [`SolveReport`]; failure (divergence, stagnation, the iteration cap, a
//! non-finite value) is an `Err(`[`SolveError::NotConverged`]`)` carrying the report, and the
//! caller's moments are left as they were.

use glam::DVec3;

use crate::consts::MU0;
use crate::error::ParameterError;
use crate::field::FieldOperator;
use crate::magnetization::Material;

mod krylov;

pub(crate) use krylov::{gmres, GmresWorkspace};

/// The paper's plain fixed-point iteration (Sec. 3.1, criterion Eq. 11).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Picard {
    tolerance: f64,
    max_iterations: usize,
}

impl Picard {
    /// Picard iteration stopping when $\max_i\lvert\mathbf M_i(n)-\mathbf M_i(n-1)\rvert <$
    /// `epsilon` [A/m] (Eq. 11), or failing after `max_iterations`.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite `epsilon` or a zero
    /// iteration cap.
    pub fn new(epsilon: f64, max_iterations: usize) -> Result<Self, ParameterError> {
        if !(epsilon > 0.0 && epsilon.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "Picard epsilon [A/m]",
                value: epsilon,
            });
        }
        if max_iterations == 0 {
            return Err(ParameterError::NotPositive {
                name: "Picard max_iterations",
                value: 0.0,
            });
        }
        Ok(Self {
            tolerance: epsilon,
            max_iterations,
        })
    }

    /// The step tolerance $\epsilon$ of Eq. 11 [A/m].
    pub fn epsilon(&self) -> f64 {
        self.tolerance
    }

    /// The iteration cap.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }
}

impl Default for Picard {
    /// $\epsilon = 10^{-2}$ A/m (about $10^{-8} M_S$ for iron), at most 1000 iterations.
    fn default() -> Self {
        Self {
            tolerance: 1e-2,
            max_iterations: 1000,
        }
    }
}

/// Anderson mixing of the self-consistency residual (the default method).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anderson {
    tolerance: f64,
    depth: usize,
    max_iterations: usize,
    mixing: f64,
}

impl Anderson {
    /// Anderson mixing stopping at a relative residual $\lVert G(x)-x\rVert/\lVert G(x)\rVert
    /// \le$ `tolerance`, with history `depth` and at most `max_iterations` evaluations of
    /// $G$. Mixing parameter 1.
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] unless `0 < tolerance < 1`; [`ParameterError::NotPositive`]
    /// for a zero depth or iteration cap.
    pub fn new(
        tolerance: f64,
        depth: usize,
        max_iterations: usize,
    ) -> Result<Self, ParameterError> {
        if !(tolerance > 0.0 && tolerance < 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "Anderson tolerance (relative residual)",
                value: tolerance,
                range: "(0, 1)",
            });
        }
        if depth == 0 {
            return Err(ParameterError::NotPositive {
                name: "Anderson depth",
                value: 0.0,
            });
        }
        if max_iterations == 0 {
            return Err(ParameterError::NotPositive {
                name: "Anderson max_iterations",
                value: 0.0,
            });
        }
        Ok(Self {
            tolerance,
            depth,
            max_iterations,
            mixing: 1.0,
        })
    }

    /// Sets the mixing (relaxation) parameter $\beta \in (0, 1]$ (default 1).
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] unless `0 < mixing <= 1`.
    pub fn with_mixing(mut self, mixing: f64) -> Result<Self, ParameterError> {
        if !(mixing > 0.0 && mixing <= 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "Anderson mixing",
                value: mixing,
                range: "(0, 1]",
            });
        }
        self.mixing = mixing;
        Ok(self)
    }

    /// The relative-residual tolerance.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The history depth.
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// The cap on evaluations of $G$.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }
}

impl Default for Anderson {
    /// Relative residual $10^{-8}$, depth 20, at most 200 evaluations.
    fn default() -> Self {
        Self {
            tolerance: 1e-8,
            depth: 20,
            max_iterations: 200,
            mixing: 1.0,
        }
    }
}

/// The self-consistent moment solver.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum SelfConsistentSolver {
    /// The paper's fixed-point iteration.
    Picard(Picard),
    /// Anderson mixing (default).
    Anderson(Anderson),
}

impl Default for SelfConsistentSolver {
    fn default() -> Self {
        Self::Anderson(Anderson::default())
    }
}

impl From<Picard> for SelfConsistentSolver {
    fn from(p: Picard) -> Self {
        Self::Picard(p)
    }
}

impl From<Anderson> for SelfConsistentSolver {
    fn from(a: Anderson) -> Self {
        Self::Anderson(a)
    }
}

impl SelfConsistentSolver {
    /// Name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Picard(_) => "picard",
            Self::Anderson(_) => "anderson",
        }
    }
}

/// Why an iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StopReason {
    /// The convergence criterion was met.
    Converged,
    /// There is nothing to solve: no magnetic particles, or zero applied field, where the
    /// solution is exactly zero moments (the laws are anhysteretic, $G(0) = 0$), returned
    /// whatever the warm start.
    Trivial,
    /// The iterates grew instead of converging.
    Diverged,
    /// The residual stopped decreasing.
    Stagnated,
    /// The iteration cap was reached.
    MaxIterations,
    /// A non-finite value appeared.
    NonFinite,
}

/// What a solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// Method name (`"picard"`, `"anderson"`, `"gmres"`).
    pub method: &'static str,
    /// Iterations (evaluations of $G$, or Krylov matrix-vector products).
    pub iterations: usize,
    /// Field evaluations (calls of the field operator).
    pub field_evaluations: usize,
    /// Final relative residual $\lVert G(x)-x\rVert_2/\lVert G(x)\rVert_2$ (linear solves:
    /// $\lVert b - Ax\rVert/\lVert b\rVert$).
    pub residual: f64,
    /// Final Eq. 11 step $\max_i \lvert\mathbf M_i(n)-\mathbf M_i(n-1)\rvert$ [A/m].
    pub max_step: f64,
    /// Why it stopped.
    pub stop: StopReason,
}

/// What the observer sees after each iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iterate {
    /// Iteration number, from 1.
    pub iteration: usize,
    /// Field evaluations so far.
    pub field_evaluations: usize,
    /// Relative residual of this iterate.
    pub residual: f64,
    /// Eq. 11 step of this iterate [A/m].
    pub max_step: f64,
}

/// The magnetic part of a scene at fixed positions.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MagneticProblem<'a> {
    pub positions: &'a [DVec3],
    pub volumes: &'a [f64],
    pub species: &'a [u32],
    pub materials: &'a [Material],
    pub b_applied: DVec3,
}

impl MagneticProblem<'_> {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// $G(x)$: writes the new moments into `g` given the dipolar fields of `x` in `fields`.
    fn apply_law(&self, x: &[DVec3], fields: &[DVec3], g: &mut [DVec3]) {
        for i in 0..self.len() {
            let b = self.b_applied + fields[i];
            let bn = b.length();
            g[i] = if bn == 0.0 || !bn.is_finite() {
                if bn == 0.0 {
                    DVec3::ZERO
                } else {
                    DVec3::splat(f64::NAN)
                }
            } else {
                let mat = &self.materials[self.species[i] as usize];
                let guess = x[i].length() / self.volumes[i];
                let m = mat.solve(bn / MU0, guess).magnetization;
                b * (self.volumes[i] * m / bn)
            };
        }
    }

    /// Per-particle Jacobian $\partial \mathbf m_i/\partial \mathbf B_i$ [A m²/T] at the local
    /// fields `applied + fields`, as (parallel gain, perpendicular gain, unit field direction).
    pub fn jacobians(&self, fields: &[DVec3], out: &mut Vec<Jacobian>) {
        out.clear();
        for i in 0..self.len() {
            let mat = &self.materials[self.species[i] as usize];
            let v = self.volumes[i];
            let b = self.b_applied + fields[i];
            let bn = b.length();
            let h = bn / MU0;
            let jac = if h > 1e-200 && bn.is_finite() {
                let crate::magnetization::Eq10Solution {
                    magnetization: m,
                    derivative: dmdh,
                    ..
                } = mat.solve(h, f64::NAN);
                Jacobian {
                    parallel: v * dmdh / MU0,
                    perpendicular: v * m / bn,
                    direction: b / bn,
                }
            } else {
                let c = v * mat.chi_part() / MU0;
                Jacobian {
                    parallel: c,
                    perpendicular: c,
                    direction: DVec3::Z,
                }
            };
            out.push(jac);
        }
    }
}

/// The symmetric 3x3 response $\partial\mathbf m/\partial\mathbf B = a_\perp I + (a_\parallel -
/// a_\perp)\hat b\hat b^T$ of one particle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Jacobian {
    pub parallel: f64,
    pub perpendicular: f64,
    pub direction: DVec3,
}

impl Jacobian {
    #[inline]
    pub fn apply(&self, v: DVec3) -> DVec3 {
        self.perpendicular * v
            + (self.parallel - self.perpendicular) * self.direction.dot(v) * self.direction
    }
}

/// Scratch for the solvers, owned by the system and reused between solves.
#[derive(Debug, Clone, Default)]
pub(crate) struct SolverWorkspace {
    g: Vec<DVec3>,
    f: Vec<DVec3>,
    f_prev: Vec<DVec3>,
    g_prev: Vec<DVec3>,
    entry: Vec<DVec3>,
    entry_fields: Vec<DVec3>,
    d_f: Vec<Vec<DVec3>>,
    d_g: Vec<Vec<DVec3>>,
    gamma: Vec<f64>,
    gram: Vec<f64>,
    rhs: Vec<f64>,
    scale: Vec<f64>,
    /// Start Anderson with the secant history of the previous solve (set by the dynamics,
    /// where consecutive solves differ by one small step).
    pub keep_history: bool,
    hist_len: usize,
    hist_next: usize,
    /// Also evaluate the dipole forces in the evaluation that is expected to be the last
    /// one (set by the dynamics, which needs the forces of the solved moments next).
    pub speculate_forces: bool,
    /// Dipole forces \[N\] (Eq. 4) of the returned moments, valid when `forces_ready`.
    pub forces: Vec<DVec3>,
    /// Whether `forces` belongs to the moments and fields the last solve returned.
    pub forces_ready: bool,
}

impl SolverWorkspace {
    /// Forgets the Anderson secant history kept for the next dynamics solve.
    pub(crate) fn reset_history(&mut self) {
        self.hist_len = 0;
        self.hist_next = 0;
    }

    /// The Anderson secant history a dynamics solve would reuse: the columns in use of
    /// $\Delta F$ and $\Delta G$ (in ring order) and the next ring position (for checkpoints).
    pub(crate) fn anderson_history(&self) -> (&[Vec<DVec3>], &[Vec<DVec3>], usize) {
        let k = self.hist_len.min(self.d_f.len()).min(self.d_g.len());
        (&self.d_f[..k], &self.d_g[..k], self.hist_next)
    }

    /// Sets the history that [`anderson_history`](Self::anderson_history) returned.
    pub(crate) fn set_anderson_history(
        &mut self,
        d_f: Vec<Vec<DVec3>>,
        d_g: Vec<Vec<DVec3>>,
        next: usize,
    ) {
        self.hist_len = d_f.len();
        self.hist_next = next;
        self.d_f = d_f;
        self.d_g = d_g;
    }
}

fn norm(v: &[DVec3]) -> f64 {
    v.iter().map(|a| a.length_squared()).sum::<f64>().sqrt()
}

fn dot(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum()
}

fn max_step(a: &[DVec3], b: &[DVec3], volumes: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(volumes)
        .map(|((x, y), v)| (*x - *y).length() / v)
        .fold(0.0, f64::max)
}

fn all_zero(v: &[DVec3]) -> bool {
    v.iter().all(|a| *a == DVec3::ZERO)
}

/// Dipolar fields of `x` (and, with `forces`, its dipole forces), skipping the operator
/// when every moment is zero.
fn eval_fields(
    op: &mut dyn FieldOperator,
    p: &MagneticProblem<'_>,
    x: &[DVec3],
    fields: &mut [DVec3],
    forces: Option<&mut Vec<DVec3>>,
    count: &mut usize,
) {
    let zero = all_zero(x);
    match forces {
        Some(f) => {
            f.clear();
            f.resize(x.len(), DVec3::ZERO);
            if !zero {
                op.fields_and_forces(p.positions, x, fields, f);
            }
        }
        None if !zero => op.fields(p.positions, x, fields),
        None => {}
    }
    if zero {
        fields.fill(DVec3::ZERO);
    } else {
        *count += 1;
    }
}

/// Contraction of the Anderson residual per iteration assumed before two residuals of the
/// solve are known (measured in dynamics solves with the secant history kept: 0.2-0.35 per
/// iteration near the tolerance, N = 1e5, slab, `docs/performance.md`).
const ASSUMED_CONTRACTION: f64 = 0.3;

/// Whether the next Anderson evaluation is expected to meet `tolerance`, from the last
/// two residuals (`prev` the latest): $r_k \approx r_{k-1}^2 / r_{k-2}$, or
/// $r_{k-1}$ times [`ASSUMED_CONTRACTION`] with one residual. Only the residuals of the
/// current solve enter, so the decision is a function of the solve's inputs (a restarted
/// run decides as the original one).
fn expect_convergence(prev: f64, before: f64, tolerance: f64) -> bool {
    let rate = if before.is_finite() && before > 0.0 {
        (prev / before).min(1.0)
    } else {
        ASSUMED_CONTRACTION
    };
    prev.is_finite() && prev * rate <= tolerance
}

fn not_converged(report: SolveReport) -> SolveError {
    SolveError::NotConverged {
        report: Box::new(report),
    }
}

/// Solves the self-consistent moments in place. `moments` holds the initial guess (zero
/// for a cold start) and, on success, the solution; `fields` receives the dipolar fields of
/// the returned moments. On error both are restored.
pub(crate) fn solve(
    solver: &SelfConsistentSolver,
    problem: &MagneticProblem<'_>,
    op: &mut dyn FieldOperator,
    moments: &mut [DVec3],
    fields: &mut [DVec3],
    ws: &mut SolverWorkspace,
    observer: &mut dyn FnMut(&Iterate),
) -> Result<SolveReport, SolveError> {
    let n = problem.len();
    let method = solver.name();
    ws.forces_ready = false;
    if n == 0 {
        return Ok(SolveReport {
            method,
            iterations: 0,
            field_evaluations: 0,
            residual: 0.0,
            max_step: 0.0,
            stop: StopReason::Trivial,
        });
    }
    if problem.b_applied == DVec3::ZERO {
        // x = 0 is an exact fixed point (G(0) = 0). Iterating towards it from a warm start
        // cannot meet a relative residual (both |G(x) - x| and |G(x)| go to zero), so the
        // iteration would stagnate; return the exact solution instead.
        moments.fill(DVec3::ZERO);
        fields.fill(DVec3::ZERO);
        return Ok(SolveReport {
            method,
            iterations: 0,
            field_evaluations: 0,
            residual: 0.0,
            max_step: 0.0,
            stop: StopReason::Trivial,
        });
    }
    for buf in [
        &mut ws.g,
        &mut ws.f,
        &mut ws.f_prev,
        &mut ws.g_prev,
        &mut ws.entry,
        &mut ws.entry_fields,
    ] {
        buf.clear();
        buf.resize(n, DVec3::ZERO);
    }
    // Keep the caller's state for restoration on failure.
    ws.entry.copy_from_slice(moments);
    ws.entry_fields.copy_from_slice(fields);
    let result = match solver {
        SelfConsistentSolver::Picard(p) => picard(p, problem, op, moments, fields, ws, observer),
        SelfConsistentSolver::Anderson(a) => {
            anderson(a, problem, op, moments, fields, ws, observer)
        }
    };
    // A failed solve restores the caller's moments: no forces belong to them.
    ws.forces_ready &= result.is_ok();
    result
}

/// Picard gives up when the Eq. 11 step has not reached a new minimum for this many
/// iterations (a convergent iteration, however slow, sets a new minimum every iteration).
const PICARD_STAGNATION: usize = 50;

fn picard(
    settings: &Picard,
    p: &MagneticProblem<'_>,
    op: &mut dyn FieldOperator,
    moments: &mut [DVec3],
    fields: &mut [DVec3],
    ws: &mut SolverWorkspace,
    observer: &mut dyn FnMut(&Iterate),
) -> Result<SolveReport, SolveError> {
    let n = p.len();
    let (entry, entry_fields) = (&ws.entry, &ws.entry_fields);
    let mut evals = 0;
    let mut min_step = f64::INFINITY;
    let mut min_step_it = 0;
    let mut step = f64::INFINITY;
    let mut residual = f64::NAN;
    let report = |iterations, evals, residual, step, stop| SolveReport {
        method: "picard",
        iterations,
        field_evaluations: evals,
        residual,
        max_step: step,
        stop,
    };
    // Step 1 (or warm start): B_ext from the current moments.
    eval_fields(op, p, moments, fields, None, &mut evals);
    for it in 1..=settings.max_iterations {
        // Step 2: solve Eq. 10 for every particle.
        p.apply_law(moments, fields, &mut ws.g);
        step = max_step(&ws.g, moments, p.volumes);
        // Relative residual of the iterate before the update (free: G was just applied).
        for i in 0..n {
            ws.f[i] = ws.g[i] - moments[i];
        }
        let gn = norm(&ws.g);
        residual = if gn > 0.0 { norm(&ws.f) / gn } else { 0.0 };
        moments.copy_from_slice(&ws.g);
        // Step 3: update the local fields (with the forces when this is the last
        // evaluation: the Eq. 11 test below passes exactly when `step` is small).
        let last = step < settings.tolerance;
        let forces = (ws.speculate_forces && last).then_some(&mut ws.forces);
        eval_fields(op, p, moments, fields, forces, &mut evals);
        ws.forces_ready = ws.speculate_forces && last;
        observer(&Iterate {
            iteration: it,
            field_evaluations: evals,
            residual,
            max_step: step,
        });
        if !step.is_finite() || moments.iter().any(|m| !m.is_finite()) {
            moments.copy_from_slice(entry);
            fields.copy_from_slice(entry_fields);
            return Err(not_converged(report(
                it,
                evals,
                f64::NAN,
                step,
                StopReason::NonFinite,
            )));
        }
        // Step 4: Eq. 11.
        if step < settings.tolerance {
            p.apply_law(moments, fields, &mut ws.g);
            for i in 0..n {
                ws.f[i] = ws.g[i] - moments[i];
            }
            let gn = norm(&ws.g);
            let residual = if gn > 0.0 { norm(&ws.f) / gn } else { 0.0 };
            return Ok(report(it, evals, residual, step, StopReason::Converged));
        }
        if step < min_step {
            min_step = step;
            min_step_it = it;
        }
        if it - min_step_it >= PICARD_STAGNATION {
            // The step has not reached a new minimum for many iterations: an unstable mode
            // oscillating at a level bounded by saturation.
            moments.copy_from_slice(entry);
            fields.copy_from_slice(entry_fields);
            return Err(not_converged(report(
                it,
                evals,
                residual,
                step,
                StopReason::Stagnated,
            )));
        }
        if it > 5 && step > 10.0 * min_step {
            moments.copy_from_slice(entry);
            fields.copy_from_slice(entry_fields);
            return Err(not_converged(report(
                it,
                evals,
                residual,
                step,
                StopReason::Diverged,
            )));
        }
    }
    moments.copy_from_slice(entry);
    fields.copy_from_slice(entry_fields);
    Err(not_converged(report(
        settings.max_iterations,
        evals,
        residual,
        step,
        StopReason::MaxIterations,
    )))
}

fn anderson(
    settings: &Anderson,
    p: &MagneticProblem<'_>,
    op: &mut dyn FieldOperator,
    moments: &mut [DVec3],
    fields: &mut [DVec3],
    ws: &mut SolverWorkspace,
    observer: &mut dyn FnMut(&Iterate),
) -> Result<SolveReport, SolveError> {
    let n = p.len();
    let (entry, entry_fields) = (&ws.entry, &ws.entry_fields);
    let depth = settings.depth;
    let beta = settings.mixing;
    ws.d_f.truncate(depth);
    ws.d_g.truncate(depth);
    // Columns in use and ring position; a dynamics solve reuses the previous solve's
    // secant pairs (the coupling changes little in one step), others start empty.
    let reuse = ws.keep_history
        && ws.hist_len <= depth
        && ws.d_f.len() >= ws.hist_len
        && ws.d_f.iter().take(ws.hist_len).all(|c| c.len() == n);
    let mut hist_len = if reuse { ws.hist_len } else { 0 };
    let mut hist_next = if reuse { ws.hist_next % depth } else { 0 };
    ws.hist_len = 0;
    ws.hist_next = 0;
    let mut evals = 0;
    let mut best_res = f64::INFINITY;
    let mut best_it = 0;
    let mut restarts = 0;
    let mut last_step = f64::NAN;
    // The last two residuals, for the guess whether an evaluation will be the last.
    let (mut res_prev, mut res_before) = (f64::INFINITY, f64::INFINITY);
    // Small least-squares buffers, reused between solves.
    ws.gamma.resize(depth, 0.0);
    ws.gram.resize(depth * depth, 0.0);
    ws.rhs.resize(depth, 0.0);
    ws.scale.resize(depth, 0.0);
    let (gamma, gram, rhs, scale) = (&mut ws.gamma, &mut ws.gram, &mut ws.rhs, &mut ws.scale);
    let fail = |moments: &mut [DVec3], fields: &mut [DVec3], it, evals, res, step, stop| {
        moments.copy_from_slice(entry);
        fields.copy_from_slice(entry_fields);
        Err(not_converged(SolveReport {
            method: "anderson",
            iterations: it,
            field_evaluations: evals,
            residual: res,
            max_step: step,
            stop,
        }))
    };
    for it in 1..=settings.max_iterations {
        // G(x) and the residual f = G(x) - x; with the dipole forces of x when this
        // evaluation is expected to meet the tolerance (a wrong guess costs the forces'
        // share of one evaluation, a right one saves the separate force evaluation).
        let speculate =
            ws.speculate_forces && expect_convergence(res_prev, res_before, settings.tolerance);
        eval_fields(
            op,
            p,
            moments,
            fields,
            speculate.then_some(&mut ws.forces),
            &mut evals,
        );
        p.apply_law(moments, fields, &mut ws.g);
        for i in 0..n {
            ws.f[i] = ws.g[i] - moments[i];
        }
        let gn = norm(&ws.g);
        let fnorm = norm(&ws.f);
        let res = if gn > 0.0 {
            fnorm / gn
        } else if fnorm == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        last_step = max_step(&ws.g, moments, p.volumes);
        observer(&Iterate {
            iteration: it,
            field_evaluations: evals,
            residual: res,
            max_step: last_step,
        });
        if !res.is_finite() || !gn.is_finite() {
            return fail(
                moments,
                fields,
                it,
                evals,
                res,
                last_step,
                StopReason::NonFinite,
            );
        }
        if res <= settings.tolerance {
            ws.hist_len = hist_len;
            ws.hist_next = hist_next;
            ws.forces_ready = speculate;
            return Ok(SolveReport {
                method: "anderson",
                iterations: it,
                field_evaluations: evals,
                residual: res,
                max_step: last_step,
                stop: StopReason::Converged,
            });
        }
        (res_before, res_prev) = (res_prev, res);
        if res < 0.9 * best_res {
            best_res = res;
            best_it = it;
        }
        if res > 1e3 * best_res {
            // Extrapolation went astray: restart the history from a plain mixing step.
            restarts += 1;
            hist_len = 0;
            hist_next = 0;
            if restarts > 5 {
                return fail(
                    moments,
                    fields,
                    it,
                    evals,
                    res,
                    last_step,
                    StopReason::Diverged,
                );
            }
        }
        if it - best_it > 30 {
            return fail(
                moments,
                fields,
                it,
                evals,
                res,
                last_step,
                StopReason::Stagnated,
            );
        }
        // History update.
        if it > 1 {
            if ws.d_f.len() < depth {
                ws.d_f.push(vec![DVec3::ZERO; n]);
                ws.d_g.push(vec![DVec3::ZERO; n]);
            }
            let col = hist_next;
            ws.d_f[col].resize(n, DVec3::ZERO);
            ws.d_g[col].resize(n, DVec3::ZERO);
            for i in 0..n {
                ws.d_f[col][i] = ws.f[i] - ws.f_prev[i];
                ws.d_g[col][i] = ws.g[i] - ws.g_prev[i];
            }
            hist_next = (hist_next + 1) % depth;
            hist_len = (hist_len + 1).min(depth);
        }
        ws.f_prev.copy_from_slice(&ws.f);
        ws.g_prev.copy_from_slice(&ws.g);
        // Least squares min || f - dF gamma || by column-scaled, regularized normal equations.
        let m = hist_len;
        let mut solved = m > 0;
        if m > 0 {
            for a in 0..m {
                scale[a] = norm(&ws.d_f[a]).max(f64::MIN_POSITIVE);
            }
            for a in 0..m {
                for b in a..m {
                    let v = dot(&ws.d_f[a], &ws.d_f[b]) / (scale[a] * scale[b]);
                    gram[a * m + b] = v;
                    gram[b * m + a] = v;
                }
                gram[a * m + a] += 1e-12;
                rhs[a] = dot(&ws.d_f[a], &ws.f) / scale[a];
            }
            solved = solve_dense(&mut gram[..m * m], &mut rhs[..m], m);
            if solved {
                for a in 0..m {
                    gamma[a] = rhs[a] / scale[a];
                }
            }
        }
        // x_new = x + beta f - sum gamma_c (dX_c + beta dF_c), with dX = dG - dF.
        for i in 0..n {
            let mut xi = moments[i] + beta * ws.f[i];
            if solved {
                for a in 0..m {
                    let df = ws.d_f[a][i];
                    let dx = ws.d_g[a][i] - df;
                    xi -= gamma[a] * (dx + beta * df);
                }
            }
            moments[i] = xi;
        }
    }
    fail(
        moments,
        fields,
        settings.max_iterations,
        evals,
        f64::NAN,
        last_step,
        StopReason::MaxIterations,
    )
}

/// Gaussian elimination with partial pivoting, in place; `rhs` becomes the solution.
/// Returns false for a (numerically) singular matrix.
pub(crate) fn solve_dense(a: &mut [f64], rhs: &mut [f64], m: usize) -> bool {
    for k in 0..m {
        let (piv, pmax) = (k..m)
            .map(|r| (r, a[r * m + k].abs()))
            .fold((k, -1.0), |acc, x| if x.1 > acc.1 { x } else { acc });
        if !(pmax > 1e-300) {
            return false;
        }
        if piv != k {
            for c in 0..m {
                a.swap(k * m + c, piv * m + c);
            }
            rhs.swap(k, piv);
        }
        for r in (k + 1)..m {
            let f = a[r * m + k] / a[k * m + k];
            if f != 0.0 {
                for c in k..m {
                    a[r * m + c] -= f * a[k * m + c];
                }
                rhs[r] -= f * rhs[k];
            }
        }
    }
    for k in (0..m).rev() {
        let mut s = rhs[k];
        for c in (k + 1)..m {
            s -= a[k * m + c] * rhs[c];
        }
        rhs[k] = s / a[k * m + k];
    }
    rhs.iter().all(|v| v.is_finite())
}

/// Why a self-consistent or tangent solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// The iteration diverged, stagnated, produced a non-finite value or hit its cap. The
    /// system's moments were left as they were before the call; the report says what
    /// happened. Try [`crate::solver::Anderson`] (if Picard was used), a larger iteration
    /// cap, or a looser tolerance.
    #[error(
        "self-consistent moments did not converge ({}): {:?} after {} iterations \
         ({} field evaluations), relative residual {}; the moments were left unchanged",
        report.method,
        report.stop,
        report.iterations,
        report.field_evaluations,
        crate::error::Sci(report.residual)
    )]
    NotConverged {
        /// The full iteration report.
        report: Box<SolveReport>,
    },
}
