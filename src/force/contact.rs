//! The contact-law seam: [`ContactLaw`] and what it sees and returns.

use std::collections::HashMap;
use std::fmt::Debug;

use glam::DVec3;

use super::ForceContext;

/// One pair within the cut-off of a contact law, as the law sees it. Built by the system.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct ContactPair {
    /// Index of the first particle (the one the force of [`PairForce`] acts on).
    pub i: usize,
    /// Index of the second particle (it feels minus that force).
    pub j: usize,
    /// Radius $R_i$ \[m\].
    pub r_i: f64,
    /// Radius $R_j$ \[m\].
    pub r_j: f64,
    /// Centre distance $r_{ij}$ \[m\] (minimum image), positive.
    pub distance: f64,
    /// Unit vector $\mathbf r_{ij}/r_{ij}$ from the centre of `j` to that of `i`.
    pub normal: DVec3,
    /// Overlap $\xi = R_i + R_j - r_{ij}$ \[m\] (negative for a gap, inside a cut-off beyond
    /// contact).
    pub overlap: f64,
    /// Relative velocity $\mathbf v_i - \mathbf v_j$ [m/s] of the centres.
    pub relative_velocity: DVec3,
    /// Angular velocity $\boldsymbol\omega_i$ [rad/s] of particle `i` (zero when the
    /// context carries none).
    pub angular_velocity_i: DVec3,
    /// Angular velocity $\boldsymbol\omega_j$ [rad/s] of particle `j` (zero for a wall
    /// particle: wall particles do not rotate).
    pub angular_velocity_j: DVec3,
    /// Time \[s\] since the previous evaluation of the contacts with a kept
    /// [`ContactState`] (what a history law integrates its spring over): 0 on the first
    /// evaluation, when the same state is evaluated again at the same time, and in
    /// [`ContactLaw::add_forces`], which keeps no state.
    pub time_step: f64,
    /// Reduced mass $m_\mathrm{eff} = 1/(1/m_i + 1/m_j)$ \[kg\] ($m_i$ for a fixed
    /// partner), when the context carries the masses
    /// ([`ForceContext::with_inverse_masses`](crate::ForceContext::with_inverse_masses);
    /// the system always sets them); `None` otherwise.
    pub reduced_mass: Option<f64>,
}

impl ContactPair {
    /// Velocity [m/s] of the contact point of `i` relative to that of `j`, for lever arms
    /// `arm_i`, `arm_j` \[m\] from each centre to the contact point (with
    /// $\hat{\mathbf n}$ = [`normal`](Self::normal), pointing from `j` to `i`):
    ///
    /// $$ \mathbf v_c = \mathbf v_i - \mathbf v_j -
    ///    (a_i\\,\boldsymbol\omega_i + a_j\\,\boldsymbol\omega_j)\times\hat{\mathbf n}. $$
    #[inline]
    pub fn contact_velocity(&self, arm_i: f64, arm_j: f64) -> DVec3 {
        self.relative_velocity
            - (arm_i * self.angular_velocity_i + arm_j * self.angular_velocity_j).cross(self.normal)
    }
}

/// What one pair exerts: the force \[N\] on `i` (minus it on `j`) and the torques \[N m\] on
/// each particle about its own centre; for a law with dissipation or a tangential spring,
/// also the energy it dissipated over the pair's [`ContactPair::time_step`] and the energy
/// its spring holds (both 0 for an elastic normal law).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct PairForce {
    /// Force \[N\] on particle `i`; particle `j` feels its negative.
    pub force: DVec3,
    /// Torque \[N m\] on particle `i` about its centre.
    pub torque_i: DVec3,
    /// Torque \[N m\] on particle `j` about its centre.
    pub torque_j: DVec3,
    /// Energy \[J\] the pair dissipated since the previous evaluation (over
    /// [`ContactPair::time_step`]: sliding and viscous damping), $\ge 0$ for the shipped
    /// laws up to rounding. [`ContactLaw::evaluate`] sums it into
    /// [`ContactState::dissipated`].
    pub dissipated: f64,
    /// Elastic energy \[J\] held by the pair's tangential spring after this evaluation
    /// (what [`ContactLaw::pair_energy`] cannot see: it lives in the history).
    /// [`ContactLaw::evaluate`] sums it into [`ContactState::tangential_energy`].
    pub spring_energy: f64,
}

impl PairForce {
    /// A central force \[N\] on `i` (no torques), e.g. a normal contact force.
    #[inline]
    pub fn central(force: DVec3) -> Self {
        Self {
            force,
            torque_i: DVec3::ZERO,
            torque_j: DVec3::ZERO,
            dissipated: 0.0,
            spring_energy: 0.0,
        }
    }

    /// Sets the torques \[N m\] on `i` and on `j` (tangential laws).
    #[inline]
    pub fn with_torques(mut self, torque_i: DVec3, torque_j: DVec3) -> Self {
        self.torque_i = torque_i;
        self.torque_j = torque_j;
        self
    }

    /// Sets the energy \[J\] dissipated over the pair's time step and the energy \[J\] held
    /// by its tangential spring ([`dissipated`](Self::dissipated),
    /// [`spring_energy`](Self::spring_energy)).
    #[inline]
    pub fn with_energies(mut self, dissipated: f64, spring_energy: f64) -> Self {
        self.dissipated = dissipated;
        self.spring_energy = spring_energy;
        self
    }
}

/// State a pair keeps while it stays in contact (for laws with
/// [`tangential`](ContactLaw::tangential) parts), zero when the contact forms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct ContactHistory {
    /// The tangential spring's elongation \[m\] (the accumulated tangential displacement of
    /// the contact point, as a Cundall-Strack law keeps it).
    pub tangential_displacement: DVec3,
    /// A free slot for a law's own scalar state (e.g. the largest overlap reached, for a
    /// plastic law) in the law's unit.
    pub scalar: f64,
}

/// What the last evaluation of a contact law saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactStats {
    /// Number of pairs within the cut-off (for Hertz: in contact, $\xi > 0$).
    pub contacts: usize,
    /// Largest overlap $\xi$ \[m\] (0 without contacts).
    pub max_overlap: f64,
    /// Largest overlap relative to the smaller radius of its pair, $\xi/\min(R_i, R_j)$.
    pub max_relative_overlap: f64,
}

/// An elastic collision of two spheres at a normal impact speed ([`ContactLaw::collision`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    /// Duration $t_c$ \[s\] of the contact.
    pub duration: f64,
    /// Largest overlap $\xi_\mathrm{max}$ \[m\] reached.
    pub max_overlap: f64,
}

/// Per-pair histories of a tangential contact law, owned by the system (or by a caller of
/// [`ContactLaw::evaluate`]). Cheap when unused: a normal law never touches it.
///
/// It also keeps the contact energy budget of a tangential law: the energy dissipated by
/// the contacts (summed over every evaluation, [`dissipated`](Self::dissipated)) and the
/// energy held by the tangential springs at the last evaluation
/// ([`tangential_energy`](Self::tangential_energy)). Both are plain sums updated in the
/// evaluation loop: no allocation. The pair map keeps its capacity, so once the number of
/// contacts has been reached an evaluation does not allocate either (`tests/friction.rs`
/// counts the allocations).
#[derive(Debug, Clone, Default)]
pub struct ContactState {
    histories: HashMap<(u32, u32), (ContactHistory, u64)>,
    generation: u64,
    torques: Vec<DVec3>,
    /// Simulation time \[s\] of the last evaluation with this state.
    last_time: Option<f64>,
    /// Energy \[J\] dissipated by the contacts over all evaluations with this state.
    dissipated: f64,
    /// Energy \[J\] of the tangential springs after the last evaluation.
    tangential_energy: f64,
}

impl ContactState {
    /// An empty state: no contacts, no torques.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of pairs that carry a history.
    pub fn len(&self) -> usize {
        self.histories.len()
    }

    /// Whether no pair carries a history.
    pub fn is_empty(&self) -> bool {
        self.histories.is_empty()
    }

    /// The history of the pair `(i, j)`, `i < j`, if it is in contact.
    pub fn history(&self, i: usize, j: usize) -> Option<&ContactHistory> {
        let key = (i.min(j) as u32, i.max(j) as u32);
        self.histories.get(&key).map(|(h, _)| h)
    }

    /// Torques \[N m\] of the last evaluation, one per particle (empty for a normal law).
    pub fn torques(&self) -> &[DVec3] {
        &self.torques
    }

    /// Simulation time \[s\] of the last evaluation with this state (`None` before the
    /// first).
    pub fn last_time(&self) -> Option<f64> {
        self.last_time
    }

    /// Energy \[J\] the contacts dissipated (sliding and damping,
    /// [`PairForce::dissipated`]) summed over every evaluation with this state since it was
    /// created, $W_\mathrm{diss} = \sum_\mathrm{evaluations}\sum_\mathrm{pairs}
    /// \Delta W_{ij}$. A system's state starts at zero when it is built, when its particles
    /// are replaced and when it is restored from a checkpoint (checkpoints do not carry the
    /// sum); differences over a window are what is meaningful.
    pub fn dissipated(&self) -> f64 {
        self.dissipated
    }

    /// Elastic energy \[J\] held by the tangential springs after the last evaluation,
    /// $\sum_{ij}\tfrac12 k_t|\mathbf s_{ij}|^2$ for [`crate::HertzMindlin`]
    /// ([`PairForce::spring_energy`] summed; 0 before the first evaluation and after a
    /// checkpoint restore until the next one).
    pub fn tangential_energy(&self) -> f64 {
        self.tangential_energy
    }

    /// Sets the time \[s\] of the last evaluation (rollback snapshots).
    pub(crate) fn set_last_time(&mut self, t: Option<f64>) {
        self.last_time = t;
    }

    /// Every pair's history with its key `(i, j)`, `i < j`, sorted by key (for checkpoints).
    pub(crate) fn entries(&self) -> Vec<((u32, u32), ContactHistory)> {
        let mut v: Vec<_> = self.histories.iter().map(|(k, (h, _))| (*k, *h)).collect();
        v.sort_unstable_by_key(|(k, _)| *k);
        v
    }

    /// A state holding `entries` (all of the current generation), `torques` \[N m\] and the
    /// time \[s\] of the last evaluation, as [`entries`](Self::entries),
    /// [`torques`](Self::torques) and [`last_time`](Self::last_time) gave them.
    pub(crate) fn from_entries(
        entries: impl IntoIterator<Item = ((u32, u32), ContactHistory)>,
        torques: Vec<DVec3>,
        last_time: Option<f64>,
    ) -> Self {
        Self {
            histories: entries.into_iter().map(|(k, h)| (k, (h, 0))).collect(),
            generation: 0,
            torques,
            last_time,
            dissipated: 0.0,
            tangential_energy: 0.0,
        }
    }
}

/// A contact law between spheres. Implementable outside the crate.
///
/// The system loops over the pairs of its contact neighbour list and calls the law for
/// every pair closer than the law's [`cutoff`](Self::cutoff), with the pair as a
/// [`ContactPair`]; the law returns a [`PairForce`]. The same loop serves a law evaluated on
/// its own ([`add_forces`](Self::add_forces)), so a law written outside the crate takes part
/// in dynamics exactly as [`crate::Hertz`] does; the time-step estimate asks the law for its
/// [`stiffness`](Self::stiffness) at the load where
/// [`overlap_at_force`](Self::overlap_at_force) puts it and, where it has one, its
/// [`collision`](Self::collision) duration.
///
/// # Tangential contacts
/// The signature already carries what friction needs, so that tangential laws (a tangential
/// spring with Coulomb sliding, tangential damping, rolling resistance) are further
/// implementations, not a rewrite:
/// - a law that returns `true` from [`tangential`](Self::tangential) gets a
///   [`ContactHistory`] per pair: created zero when the pair comes into contact, kept while
///   it stays within the cut-off (across neighbour-list rebuilds), dropped when it
///   separates, and restored with the rest of the state when a step is rolled back
///   ([`ContactState`]);
/// - [`PairForce`] has a torque on each particle besides the force; the system sums the
///   torques per particle;
/// - [`ContactPair`] carries the angular velocities of the pair, the time since the last
///   evaluation (what a spring integrates over) and the reduced mass (what a damping set by
///   a restitution coefficient needs).
///
/// The system integrates rotation (`System::angular_velocities`): the torques turn the
/// particles under every shipped integrator. Shipped laws: the normal law [`crate::Hertz`]
/// and the frictional [`crate::HertzMindlin`].
///
/// # Methods
/// Only [`name`](Self::name), [`force`](Self::force), [`stiffness`](Self::stiffness) and
/// [`overlap_at_force`](Self::overlap_at_force) are required. The provided
/// [`add_forces`](Self::add_forces), [`evaluate`](Self::evaluate) and
/// [`energy`](Self::energy) are the loops the system runs; they are compiled for each law
/// (no virtual call per pair) and are not meant to be overridden.
pub trait ContactLaw: Debug + Send + Sync {
    /// Short name for reports.
    fn name(&self) -> &'static str;

    /// The force \[N\] (and torques \[N m\]) of one pair within the cut-off. `history` is the
    /// pair's [`ContactHistory`] for a [`tangential`](Self::tangential) law (a scratch value,
    /// zero on every call, otherwise).
    fn force(&self, pair: &ContactPair, history: &mut ContactHistory) -> PairForce;

    /// Elastic energy \[J\] stored in one pair within the cut-off (0 for a law without one).
    fn pair_energy(&self, _pair: &ContactPair) -> f64 {
        0.0
    }

    /// The largest centre distance \[m\] at which spheres of radii `r_i`, `r_j` \[m\]
    /// interact (default: touching, $R_i + R_j$). The contact neighbour list is widened by
    /// any excess over $R_i + R_j$ at the largest radius.
    fn cutoff(&self, r_i: f64, r_j: f64) -> f64 {
        r_i + r_j
    }

    /// Normal stiffness $k = \mathrm dF/\mathrm d\xi$ [N/m] of a contact of radii `r_i`,
    /// `r_j` \[m\] at overlap `overlap` \[m\]; the time-step estimate linearises the contact
    /// with it.
    fn stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64;

    /// Overlap \[m\] at which the normal force between spheres of radii `r_i`, `r_j` \[m\]
    /// equals `force` \[N\] (where the time-step estimate linearises a loaded contact).
    fn overlap_at_force(&self, r_i: f64, r_j: f64, force: f64) -> f64;

    /// The elastic collision of spheres of radii `r_i`, `r_j` \[m\] and masses `m_i`, `m_j`
    /// \[kg\] (infinite for a fixed partner) at normal impact speed `speed` [m/s], where the
    /// law has a closed form (default `None`: the time-step estimate then uses the loaded
    /// stiffness only).
    fn collision(
        &self,
        _r_i: f64,
        _r_j: f64,
        _m_i: f64,
        _m_j: f64,
        _speed: f64,
    ) -> Option<Collision> {
        None
    }

    /// Whether the law has tangential parts: the system then keeps a [`ContactHistory`] per
    /// pair and sums torques (default `false`).
    fn tangential(&self) -> bool {
        false
    }

    /// Ratio $k_t/k_n$ of the law's tangential to its normal stiffness (default 0: no
    /// tangential spring). The time-step estimate stiffens the contact by
    /// $\max(1, \tfrac72 k_t/k_n)$: a tangential spring between free solid spheres moves
    /// the contact point through both translation and rotation, $1/m + a^2/I = \tfrac72/m$
    /// for $I = \tfrac25 mR^2$, so its mode is faster than the normal one by
    /// $\sqrt{\tfrac72 k_t/k_n}$.
    fn tangential_stiffness_ratio(&self) -> f64 {
        0.0
    }

    /// Adds the law's forces \[N\] on every particle to `forces` (length = all particles)
    /// for the state in `ctx` and returns what it saw. Pairs from the context's neighbour
    /// list (all pairs with a mobile particle without one, $O(N^2)$, for tests and small
    /// scenes); pairs of two fixed particles (both indices `>= n_mobile`) are skipped,
    /// forces on fixed particles are added (they are wall loads). A tangential law gets a
    /// fresh history per pair here; use [`evaluate`](Self::evaluate) to keep them.
    fn add_forces(&self, ctx: &ForceContext<'_>, forces: &mut [DVec3]) -> ContactStats {
        accumulate(self, ctx, forces, None)
    }

    /// As [`add_forces`](Self::add_forces), keeping the per-pair histories and torques of a
    /// [`tangential`](Self::tangential) law in `state`.
    fn evaluate(
        &self,
        ctx: &ForceContext<'_>,
        forces: &mut [DVec3],
        state: &mut ContactState,
    ) -> ContactStats {
        accumulate(self, ctx, forces, Some(state))
    }

    /// Total elastic energy \[J\] of the pairs of `ctx` ([`pair_energy`](Self::pair_energy)
    /// summed over the pairs [`add_forces`](Self::add_forces) visits).
    fn energy(&self, ctx: &ForceContext<'_>) -> f64 {
        let mut e = 0.0;
        visit_pairs(ctx, |i, j| {
            if let Some(pair) = make_pair(self, ctx, i, j) {
                e += self.pair_energy(&pair);
            }
        });
        e
    }
}

/// Calls `one(i, j)` for every candidate pair of `ctx`, in the neighbour list's order.
#[inline]
fn visit_pairs(ctx: &ForceContext<'_>, mut one: impl FnMut(usize, usize)) {
    let n_mobile = ctx.n_mobile();
    match ctx.neighbours() {
        Some(list) => {
            for &(i, j) in list.pairs() {
                let (i, j) = (i as usize, j as usize);
                if i < n_mobile || j < n_mobile {
                    one(i, j);
                }
            }
        }
        None => {
            let n = ctx.positions().len();
            for i in 0..n.min(n_mobile) {
                for j in (i + 1)..n {
                    one(i, j);
                }
            }
        }
    }
}

/// The pair `(i, j)` if it lies within the law's cut-off (a zero normal for coincident
/// centres).
#[inline]
fn make_pair<L: ContactLaw + ?Sized>(
    law: &L,
    ctx: &ForceContext<'_>,
    i: usize,
    j: usize,
) -> Option<ContactPair> {
    let (p, radii) = (ctx.positions(), ctx.radii());
    let d = ctx.sim_box().minimum_image(p[i] - p[j]);
    let (r_i, r_j) = (radii[i], radii[j]);
    let cut = law.cutoff(r_i, r_j);
    let r2 = d.length_squared();
    if !(r2 < cut * cut) {
        return None;
    }
    let r = r2.sqrt();
    let normal = if r > 0.0 { d / r } else { DVec3::ZERO };
    Some(pair_of(ctx, i, j, r, normal, 0.0))
}

/// The [`ContactPair`] of `(i, j)` at centre distance `r` \[m\] along `normal`, with
/// `time_step` \[s\] since the last evaluation.
#[inline]
fn pair_of(
    ctx: &ForceContext<'_>,
    i: usize,
    j: usize,
    r: f64,
    normal: DVec3,
    time_step: f64,
) -> ContactPair {
    let (radii, v, w) = (ctx.radii(), ctx.velocities(), ctx.angular_velocities());
    let omega = |k: usize| w.get(k).copied().unwrap_or(DVec3::ZERO);
    let inv_m = ctx.inverse_masses();
    let reduced_mass = if inv_m.len() == radii.len() {
        Some(1.0 / (inv_m[i] + inv_m[j]))
    } else {
        None
    };
    ContactPair {
        i,
        j,
        r_i: radii[i],
        r_j: radii[j],
        distance: r,
        normal,
        overlap: radii[i] + radii[j] - r,
        relative_velocity: v[i] - v[j],
        angular_velocity_i: omega(i),
        angular_velocity_j: omega(j),
        time_step,
        reduced_mass,
    }
}

fn accumulate<L: ContactLaw + ?Sized>(
    law: &L,
    ctx: &ForceContext<'_>,
    forces: &mut [DVec3],
    mut state: Option<&mut ContactState>,
) -> ContactStats {
    let (p, radii) = (ctx.positions(), ctx.radii());
    let tangential = law.tangential();
    let mut time_step = 0.0;
    if let Some(s) = state.as_deref_mut() {
        if let Some(t0) = s.last_time {
            time_step = (ctx.time() - t0).max(0.0);
        }
        s.last_time = Some(ctx.time());
        s.generation += 1;
        if tangential {
            s.torques.clear();
            s.torques.resize(p.len(), DVec3::ZERO);
        } else {
            s.torques.clear();
            s.histories.clear();
        }
    }
    let mut stats = ContactStats::default();
    let (mut dissipated, mut spring_energy) = (0.0f64, 0.0f64);
    visit_pairs(ctx, |i, j| {
        let d = ctx.sim_box().minimum_image(p[i] - p[j]);
        let (r_i, r_j) = (radii[i], radii[j]);
        let cut = law.cutoff(r_i, r_j);
        let r2 = d.length_squared();
        if !(r2 < cut * cut) {
            return;
        }
        let r = r2.sqrt();
        let xi = r_i + r_j - r;
        stats.contacts += 1;
        stats.max_overlap = stats.max_overlap.max(xi);
        stats.max_relative_overlap = stats.max_relative_overlap.max(xi / r_i.min(r_j));
        if !(r > 0.0) {
            // coincident centres: the direction is undefined
            return;
        }
        let pair = pair_of(ctx, i, j, r, d / r, time_step);
        let f = match (tangential, state.as_deref_mut()) {
            (true, Some(s)) => {
                let generation = s.generation;
                let entry = s
                    .histories
                    .entry((i as u32, j as u32))
                    .or_insert((ContactHistory::default(), generation));
                entry.1 = generation;
                let f = law.force(&pair, &mut entry.0);
                s.torques[i] += f.torque_i;
                s.torques[j] += f.torque_j;
                dissipated += f.dissipated;
                spring_energy += f.spring_energy;
                f
            }
            _ => law.force(&pair, &mut ContactHistory::default()),
        };
        forces[i] += f.force;
        forces[j] -= f.force;
    });
    if let Some(s) = state {
        if tangential {
            let generation = s.generation;
            s.histories.retain(|_, (_, g)| *g == generation);
            // the per-evaluation sum is added once: the running total does not depend on
            // how many pairs there are (fewer roundings of a large total)
            s.dissipated += dissipated;
        }
        s.tangential_energy = spring_energy;
    }
    stats
}

/// Calls `visit(pair, force)` for every pair of `ctx` within the law's cut-off (in the
/// neighbour list's order, the pairs [`ContactLaw::add_forces`] visits), with the force the
/// law gives the pair in the current state, without changing anything: a tangential law
/// sees a copy of the pair's stored history from `state` (zero when the pair has none) and
/// a [`ContactPair::time_step`] of 0, so its spring is not stretched again and the force is
/// the one of the last evaluation at the same positions and velocities. For queries (the
/// stress tensor); pairs with coincident centres are skipped, as in the evaluation.
pub(crate) fn for_each_pair_force<L: ContactLaw + ?Sized>(
    law: &L,
    ctx: &ForceContext<'_>,
    state: Option<&ContactState>,
    mut visit: impl FnMut(&ContactPair, &PairForce),
) {
    let tangential = law.tangential();
    visit_pairs(ctx, |i, j| {
        let Some(pair) = make_pair(law, ctx, i, j) else {
            return;
        };
        if !(pair.distance > 0.0) {
            return;
        }
        let mut history = match (tangential, state) {
            (true, Some(s)) => s.history(i, j).copied().unwrap_or_default(),
            _ => ContactHistory::default(),
        };
        let f = law.force(&pair, &mut history);
        visit(&pair, &f);
    });
}
