//! Rigid (non-overlapping) contacts for the overdamped scheme: contacts as constraints,
//! enforced by a projection after the drift ([`RigidContacts`], used through
//! [`Overdamped::rigid`](super::Overdamped::rigid)).
//!
//! # The scheme
//! The overdamped drift
//! $\mathbf r^\ast_i = \mathbf r^n_i + \Delta t\\,(\mathbf v_\mathrm{fluid} + \mathbf F_i/\gamma_i)$
//! (paper Eqs. 1 and 5 without inertia) uses every force *but* the contacts. It may leave pairs overlapping; the constraint step then moves the positions
//! to the non-overlap set
//!
//! $$ C_{ij}(\mathbf r) = R_i + R_j - |\mathbf r_i - \mathbf r_j| \le 0 $$
//!
//! (distance by minimum image in the periodic directions) in the mobility metric
//! $\sum_i \gamma_i|\delta\mathbf r_i|^2$: for one overlapping pair with unit normal
//! $\hat{\mathbf n} = (\mathbf r_i - \mathbf r_j)/|\mathbf r_i - \mathbf r_j|$ and mobilities
//! $w_i = 1/\gamma_i$ (zero for wall particles, which do not move),
//!
//! $$ \delta\mathbf r_i = \frac{w_i\\,C_{ij}}{w_i + w_j}\\,\hat{\mathbf n},\qquad
//!    \delta\mathbf r_j = -\frac{w_j\\,C_{ij}}{w_i + w_j}\\,\hat{\mathbf n}, $$
//!
//! the exact metric projection of that pair onto touching. Pairs are projected one after
//! the other (projected Gauss-Seidel, a forward and a backward sweep over the contact
//! neighbour list per iteration, in list order: deterministic whatever the thread count).
//! Each pair accumulates its impulse $\lambda_{ij} = \sum C_{ij}/(w_i + w_j) \ge 0$ over
//! the sweeps of a step; a correction may lower it again (a pair pushed apart too far by an
//! earlier correction is drawn back to touching) but never below zero, so a contact only
//! ever pushes. At convergence this is the complementarity of a rigid contact,
//!
//! $$ \lambda_{ij} \ge 0,\qquad C_{ij} \le 0,\qquad \lambda_{ij}\\,C_{ij} = 0, $$
//!
//! to the tolerance: the iteration stops when a sweep meets no overlap, and no gap held open
//! by an impulse, above $\varepsilon\min(R_i, R_j)$ and a pass that only measures confirms
//! it at the positions returned (a later correction in the sweep may have pushed an earlier
//! constraint beyond the tolerance again), or fails at the iteration cap
//! ([`StepError::ContactsNotConverged`](super::StepError)).
//!
//! # The constraint force
//! The projection is the drift of a force the step did not see: with the displacement
//! $\delta\mathbf r_i$ of the constraint step, the contact force on particle $i$ is
//!
//! $$ \mathbf F^\mathrm c_i = \frac{\gamma_i\\,\delta\mathbf r_i}{\Delta t}
//!    = \frac1{\Delta t}\sum_{\text{corrections of pairs } (i, j)}
//!    \delta\lambda_{ij}\\,\hat{\mathbf n}_{ij}, $$
//!
//! summed pair by pair with opposite signs on the two particles (Newton's third law holds
//! exactly, also for a wall particle, which receives the reaction without moving). It is
//! added to `System::forces` (so wall forces and stresses are the constraint forces) and
//! to the velocities $\mathbf v_i = \mathbf v_\mathrm{fluid} + (\mathbf F_i + \mathbf F^\mathrm
//! c_i)/\gamma_i$, and is kept apart (`System::constraint_forces`) so that the next drift
//! does not use it: the next step's drift again presses the contacts by
//! $\mathbf F\Delta t/\gamma$ and the projection again removes it. In a steady contact the
//! constraint force therefore balances the other forces, as a rigid contact does.
//!
//! # Rigid flat walls
//! With [`RigidContacts::with_box_walls`] the faces $z = z_\mathrm{lo}$ and $z =
//! z_\mathrm{hi}$ of a box with walls are rigid planes for every mobile sphere $i$ (wall
//! particles, if any, are not constrained by them):
//!
//! $$ C_i^\mathrm{lo} = R_i - (z_i - z_\mathrm{lo}) \le 0,\qquad
//!    C_i^\mathrm{hi} = R_i - (z_\mathrm{hi} - z_i) \le 0. $$
//!
//! The plane does not move (its mobility is zero), so the metric projection of one such
//! constraint moves the sphere alone, along the plane's inward normal $\hat{\mathbf n} =
//! \pm\hat{\mathbf z}$ (up from the lower plane, down from the upper one), by the whole
//! overlap: $\delta z_i = \pm C_i$, an impulse $\lambda_i = \sum C_i/w_i \ge 0$. The plane
//! constraints are corrected in the same sweeps as the pairs (after the pairs in a forward
//! sweep, in sphere order, lower plane first; in the reverse order in a backward sweep), with
//! the same accumulated, repulsive impulse, the same complementarity and the same stopping
//! rule (an overlap or a held gap above $\varepsilon R_i$). Their constraint force on the
//! sphere, $\pm\delta\lambda_i\hat{\mathbf z}/\Delta t$ summed over the corrections, is
//! part of `System::constraint_forces` and of `System::forces` like a pair's.
//!
//! The reaction $-\mathbf F^\mathrm c_i$ acts on the plane, which is not a particle: it is
//! not in `System::walls` (the forces on wall particles) but in
//! `System::rigid_wall_forces` (the total per plane). `System::stress` counts each plane
//! constraint in the contact part as a pair of the sphere with its contact point on the
//! plane, $(x_i, y_i, z_\mathrm{lo})$ or $(x_i, y_i, z_\mathrm{hi})$: the term
//! $\mathbf F^\mathrm c_i\otimes(z_i - z_\mathrm{lo})\hat{\mathbf z}$ (lower) or
//! $\mathbf F^\mathrm c_i\otimes(z_i - z_\mathrm{hi})\hat{\mathbf z}$ (upper), as a
//! wall-particle pair counts the force on the sphere times its lever to the wall particle.
//! For a sphere pressed onto the lower plane with the force $P$ this is
//! $\sigma^\mathrm c_{zz} = -P R_i/V$.
//!
//! # What the constraint step does with energy
//! The positions before the step, $\mathbf r^n$, satisfy the constraints (to the
//! tolerance). The constraint step moves only along normals of pairs in contact, with
//! repulsive impulses that vanish on pairs left apart, so it removes the normal part of the
//! drift into a contact and nothing else: to first order the step's displacement is the drift with its normal
//! components into contacts removed, $\delta U = -\Delta t\\,|\mathbf F_\parallel|^2/\gamma
//! \le 0$ for a potential energy $U$ of the non-contact forces (the rigid contact energy is
//! zero on the non-overlap set). `tests/rigid_contacts.rs` checks that the fixed-moment
//! dipole energy never increases over a step, and that the constraint forces do no work.
//!
//! # Friction
//! The constraint is normal only: the scheme has no tangential contact force, no rolling
//! resistance and no contact torque. A scene with a tangential law (e.g.
//! [`crate::HertzMindlin`]) is refused at build time; use the soft [`Overdamped`](super::Overdamped)
//! scheme for friction. A normal contact law given to the scene (e.g. [`crate::Hertz`]) only
//! names which pairs touch: it is not evaluated (its force and elastic energy are replaced by
//! the constraint).
//!
//! # Time step
//! The contacts no longer bound the step (no stiffness enters it). What remains is the
//! magnetic (or other loading) drift: a particle pulled by the force scale $F$ of a touching
//! pair moves $F\Delta t/\gamma$ per step; the drift time $t_d = \gamma R/F$ is the time to
//! move one radius. The step must stay well below it so that a particle cannot pass another
//! in one step ($\Delta t \le t_d/20$ recommended, moving at most $R/20$ per step; limit
//! $t_d/2$), and the magnetic forces, evaluated once per step, change little over a step.

use glam::DVec3;

use crate::error::ParameterError;
use crate::geometry::SimBox;

/// The rigid-contact projection of [`Overdamped::rigid`](super::Overdamped::rigid): the
/// overlap tolerance and the iteration cap (see the [module docs](self)).
///
/// ```
/// use mrfluid::integrate::RigidContacts;
/// let rigid = RigidContacts::new(1e-3)?.with_max_iterations(500)?;
/// assert_eq!((rigid.tolerance(), rigid.max_iterations()), (1e-3, 500));
/// assert!(RigidContacts::new(0.0).is_err() && RigidContacts::new(f64::NAN).is_err());
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidContacts {
    tolerance: f64,
    max_iterations: u32,
    box_walls: bool,
}

/// The partner index of a sphere's constraint against the lower rigid plane $z =
/// z_\mathrm{lo}$ in the per-pair constraint forces (`Scratch::constraint_pairs`).
pub(crate) const LOWER_PLANE: u32 = u32::MAX;
/// The same for the upper rigid plane $z = z_\mathrm{hi}$.
pub(crate) const UPPER_PLANE: u32 = u32::MAX - 1;

/// Default iteration cap of the projection (forward plus backward sweep each).
pub const DEFAULT_MAX_ITERATIONS: u32 = 200;

impl RigidContacts {
    /// Contacts projected until no overlap exceeds `tolerance` times the smaller radius of
    /// its pair (dimensionless, e.g. `1e-3`), at most [`DEFAULT_MAX_ITERATIONS`] iterations.
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite tolerance, or one of
    /// 0.1 or more (not a rigid contact: use a soft contact law instead).
    pub fn new(tolerance: f64) -> Result<Self, ParameterError> {
        if !(tolerance > 0.0 && tolerance.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "rigid-contact overlap tolerance (fraction of the radius)",
                value: tolerance,
            });
        }
        if !(tolerance < 0.1) {
            return Err(ParameterError::Malformed {
                name: "rigid-contact overlap tolerance (fraction of the radius)",
                reason: "must be below 0.1 (e.g. 1e-3); larger overlaps are not rigid \
                         contacts: use the soft Overdamped scheme with a contact law",
            });
        }
        Ok(Self {
            tolerance,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            box_walls: false,
        })
    }

    /// The same with the iteration cap `max_iterations` (at least 1).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for zero.
    pub fn with_max_iterations(mut self, max_iterations: u32) -> Result<Self, ParameterError> {
        if max_iterations == 0 {
            return Err(ParameterError::NotPositive {
                name: "rigid-contact iteration cap",
                value: 0.0,
            });
        }
        self.max_iterations = max_iterations;
        Ok(self)
    }

    /// The same with the z faces of the box rigid planes for the mobile spheres (`true`)
    /// or not (`false`, the default): the constraints $C_i^\mathrm{lo} \le 0$ and
    /// $C_i^\mathrm{hi} \le 0$ of the [module docs](self#rigid-flat-walls), projected in
    /// the same sweeps as the pairs. The system must have a box with walls
    /// ([`SimBox::has_walls`], e.g. [`SimBox::slab`]) whose gap holds the largest mobile
    /// sphere; `SystemBuilder::build` refuses it otherwise
    /// ([`BuildError::Inconsistent`](crate::BuildError)).
    ///
    /// ```
    /// use mrfluid::integrate::RigidContacts;
    /// let rigid = RigidContacts::new(1e-3)?.with_box_walls(true);
    /// assert!(rigid.box_walls() && !RigidContacts::new(1e-3)?.box_walls());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    #[must_use]
    pub fn with_box_walls(mut self, on: bool) -> Self {
        self.box_walls = on;
        self
    }

    /// Whether the z faces of the box are rigid planes ([`with_box_walls`](Self::with_box_walls)).
    pub fn box_walls(&self) -> bool {
        self.box_walls
    }

    /// Overlap tolerance, a fraction of the smaller radius of a pair.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// Iteration cap (one iteration is a forward and a backward sweep).
    pub fn max_iterations(&self) -> u32 {
        self.max_iterations
    }

    /// Projects `positions` \[m\] (all particles; the first `mobility.len()` are mobile with
    /// mobilities $1/\gamma_i$ [s/kg], the rest immobile) onto the non-overlap set of the
    /// candidate `pairs` (radii `radii` \[m\], minimum image of `sim_box`), and with
    /// [`box_walls`](Self::box_walls) of the rigid planes at the z faces of `sim_box`, adding
    /// the constraint forces $\gamma_i\delta\mathbf r_i/\Delta t$ \[N\] of a step `dt` \[s\]
    /// to `forces` (all particles). Returns what the iteration did; the positions are left
    /// at the last sweep also when it did not converge. `impulses` is scratch (one per
    /// constraint); `pair_forces` receives each constraint's force \[N\] on its first
    /// particle (the second feels the opposite), for the contact virial of
    /// [`crate::System::stress`]: first the pairs in list order, then, with the planes, two
    /// per mobile sphere $i$ (index `pairs.len() + 2 i` the lower plane, `+ 1` the upper).
    pub(crate) fn project(
        &self,
        input: ProjectionInput<'_>,
        positions: &mut [DVec3],
        forces: &mut [DVec3],
        impulses: &mut Vec<f64>,
        pair_forces: &mut Vec<DVec3>,
        dt: f64,
    ) -> ProjectionReport {
        let ProjectionInput {
            radii,
            mobility,
            pairs,
            sim_box,
        } = input;
        let nm = mobility.len();
        let inv_dt = 1.0 / dt;
        let np = pairs.len();
        let planes = self.box_walls && sim_box.has_walls();
        let (z_lo, z_hi) = (sim_box.z_lo(), sim_box.z_hi());
        let n_constraints = if planes { np + 2 * nm } else { np };
        impulses.clear();
        impulses.resize(n_constraints, 0.0);
        pair_forces.clear();
        pair_forces.resize(n_constraints, DVec3::ZERO);
        // `apply = false` only measures the constraint (the confirming pass)
        let mut correct = |k: usize, worst: &mut f64, moved: &mut bool, apply: bool| {
            if k >= np {
                // a sphere against an immobile plane: the sphere takes the whole correction
                let (i, upper) = ((k - np) / 2, (k - np) % 2 == 1);
                let (gap, sign) = if upper {
                    (z_hi - positions[i].z, -1.0)
                } else {
                    (positions[i].z - z_lo, 1.0)
                };
                let c = radii[i] - gap;
                let held = impulses[k];
                if !(c > 0.0) && held == 0.0 {
                    return;
                }
                let w = mobility[i];
                *worst = worst.max(c.abs() / radii[i]);
                if !apply {
                    return;
                }
                let Some(s) = push_impulse(&mut impulses[k], c, w) else {
                    return;
                };
                positions[i].z += sign * (w * s);
                let f = sign * (s * inv_dt);
                forces[i].z += f;
                pair_forces[k].z += f;
                *moved = true;
                return;
            }
            let (i, j) = (pairs[k].0 as usize, pairs[k].1 as usize);
            let d = sim_box.minimum_image(positions[i] - positions[j]);
            let dist = d.length();
            let c = radii[i] + radii[j] - dist;
            let held = impulses[k];
            if !(c > 0.0) && held == 0.0 {
                return;
            }
            let (wi, wj) = (
                if i < nm { mobility[i] } else { 0.0 },
                if j < nm { mobility[j] } else { 0.0 },
            );
            let w = wi + wj;
            if !(w > 0.0) {
                return;
            }
            // an overlap, or a gap that a pushing impulse of this step still holds open
            *worst = worst.max(c.abs() / radii[i].min(radii[j]));
            if !apply {
                return;
            }
            let Some(s) = push_impulse(&mut impulses[k], c, w) else {
                return;
            };
            // coincident centres: a fixed direction keeps the result deterministic
            let n = if dist > 0.0 { d / dist } else { DVec3::Z };
            positions[i] += (wi * s) * n;
            positions[j] -= (wj * s) * n;
            let f = (s * inv_dt) * n;
            forces[i] += f;
            forces[j] -= f;
            pair_forces[k] += f;
            *moved = true;
        };
        let mut first = None;
        let mut residual = 0.0;
        // A sweep whose constraints were all within the tolerance when met may still have
        // pushed an earlier one beyond it with a later correction (a plane correction at the
        // end of a forward sweep into the last pair, say): a pass that only measures confirms
        // that every constraint is within the tolerance at the positions returned.
        fn confirm(n: usize, correct: &mut impl FnMut(usize, &mut f64, &mut bool, bool)) -> f64 {
            let (mut after, mut unused) = (0.0f64, false);
            for k in 0..n {
                correct(k, &mut after, &mut unused, false);
            }
            after
        }
        for it in 1..=self.max_iterations {
            let (mut worst, mut moved) = (0.0f64, false);
            for k in 0..n_constraints {
                correct(k, &mut worst, &mut moved, true);
            }
            if first.is_none() {
                first = Some(worst);
            }
            if worst <= self.tolerance {
                let after = confirm(n_constraints, &mut correct);
                if after <= self.tolerance {
                    return ProjectionReport {
                        iterations: it,
                        initial_overlap: first.unwrap_or(0.0),
                        residual: worst.max(after),
                        converged: true,
                        moved,
                    };
                }
            }
            let mut back = 0.0f64;
            for k in (0..n_constraints).rev() {
                correct(k, &mut back, &mut moved, true);
            }
            let after = if back <= self.tolerance {
                confirm(n_constraints, &mut correct)
            } else {
                back
            };
            residual = back.max(after);
            if after <= self.tolerance {
                return ProjectionReport {
                    iterations: it,
                    initial_overlap: first.unwrap_or(0.0),
                    residual: back.max(after),
                    converged: true,
                    moved,
                };
            }
        }
        ProjectionReport {
            iterations: self.max_iterations,
            initial_overlap: first.unwrap_or(0.0),
            residual,
            converged: false,
            moved: true,
        }
    }
}

/// Adds the correction of constraint value `c` \[m\] (mobility sum `w` \[s/kg\]) to the
/// accumulated `impulse` of a constraint, keeping it repulsive: a constraint pushed too far
/// in an earlier sweep is drawn back, never pulled beyond what it was pushed. Returns the
/// increment, or `None` when it is zero (nothing moves).
fn push_impulse(impulse: &mut f64, c: f64, w: f64) -> Option<f64> {
    let total = (*impulse + c / w).max(0.0);
    let s = total - *impulse;
    if s == 0.0 {
        return None;
    }
    *impulse = total;
    Some(s)
}

/// The fixed inputs of a projection (radii, mobilities, candidate pairs, box).
pub(crate) struct ProjectionInput<'a> {
    pub radii: &'a [f64],
    pub mobility: &'a [f64],
    pub pairs: &'a [(u32, u32)],
    pub sim_box: &'a SimBox,
}

/// What the rigid-contact projection of a step did (`StepReport::projection`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct ProjectionReport {
    /// Iterations taken (a forward and a backward sweep each; the last may be a forward
    /// sweep only).
    pub iterations: u32,
    /// Largest overlap met in the first sweep, relative to the smaller radius of its pair
    /// (to the sphere's radius for a rigid plane): what the drift pressed into the contacts.
    pub initial_overlap: f64,
    /// Largest overlap, or gap held open by a pushing impulse, met in the last sweep and
    /// in its confirming pass, relative to the smaller radius (the sphere's for a rigid
    /// plane; at most the tolerance when converged).
    pub residual: f64,
    /// Whether the residual reached the tolerance.
    pub converged: bool,
    /// Whether any particle was moved.
    pub moved: bool,
}
