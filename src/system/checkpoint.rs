//! Save and restart: a [`Checkpoint`] holds every piece of a [`System`]'s dynamic state
//! that influences its future steps, so that a run continued from it is bit for bit the run
//! that was never interrupted.
//!
//! A [`System`] holds trait objects (the contact law, the drag, the user's force fields, the
//! field operator, the integrator), so a checkpoint cannot rebuild a scene by itself. To
//! restart: build the system again with the builder code of the saved run (and repeat any
//! [`set_drag`](System::set_drag) or [`set_solver`](System::set_solver) call made before
//! the save), then [`System::restore`]. The checkpoint carries a [`SceneFingerprint`] and
//! `restore` refuses a scene that differs from the saved one ([`RestoreError::Mismatch`]
//! names the field and both values); on any error the system is unchanged.
//!
//! ```
//! use mrfluid::prelude::*;
//! let build = || {
//!     let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
//!     System::builder()
//!         .magnetic_particles(&[DVec3::ZERO, DVec3::new(0.0, 0.0, 2.2e-6)], 1e-6, iron)
//!         .fluid_volume(1e-15)
//!         .applied_field(DVec3::new(0.0, 0.0, 0.1))
//!         .dipoles(DipoleForce::new())
//!         .contacts(Hertz::new(1e8, 0.3)?)
//!         .drag(Stokes::new(0.1)?)
//!         .build()
//! };
//! let (mut a, mut b) = (build()?, build()?);
//! a.run(20, 1e-7, |_| {})?;
//! b.restore(&a.checkpoint())?; // b continues where a is
//! a.run(20, 1e-7, |_| {})?;
//! b.run(20, 1e-7, |_| {})?;
//! assert_eq!(a.positions(), b.positions()); // bit for bit
//! assert_eq!(b.step_count(), 40);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # What is saved
//! The per-particle state (positions \[m\], velocities [m/s], forces \[N\], moments [A m²],
//! dipolar fields \[T\]), the time \[s\] and step count, the applied field \[T\] and the wall
//! velocities [m/s] (both can change between steps), the angular velocities [rad/s] and
//! torques \[N m\], the tangential contact histories with the time of their last update,
//! and what the integration carries from one step to the next besides the
//! state:
//! - the forces, which velocity Verlet's first half kick of the next step uses;
//! - the moment predictor's last three solutions and the positions \[m\] of the last solve
//!   (the moment policy's reference), with the steps since that solve;
//! - the Anderson secant history of the last solve, which the next dynamics solve reuses
//!   (its columns decide the bits of the next moments);
//! - the positions \[m\] at the last rebuild of the contact neighbour list: `restore`
//!   rebuilds the list at those positions, so the list has the same pairs in the same order
//!   and is rebuilt on the same later step as in the saved run.
//!
//! Not saved, because they are functions of the saved state: the caches of the field
//! methods (the periodic sums' pair cache and spline cache, the multipole tree) are keyed
//! on the positions bit for bit and rebuilt at the first evaluation after a move, as in
//! the saved run; the time-step estimate is recomputed from the scene and the applied
//! field. The rollback snapshot is taken again at the start of every step. The last solve
//! report ([`System::last_report`]) is not kept (`None` after a restore).
//!
//! # The file format (feature `serde`)
//! [`Checkpoint::write_json`] writes one JSON object: `"format": "mrfluid-checkpoint"`,
//! `"version": 2`, then the fields of [`Checkpoint`] under their Rust names, in the units
//! given on each field. A vector is a `[x, y, z]` array, a per-particle quantity an array in
//! particle order (magnetic first, then non-magnetic mobile, then wall particles), an
//! absent value `null`. Numbers are written in the shortest form that reads back to the
//! same `f64` bits (and are parsed back exactly: `serde_json` with `float_roundtrip`);
//! every saved value is finite (a system never holds a non-finite state after a step).
//!
//! Version policy: the version grows when a field is added, removed or changes meaning. A
//! reader accepts its own version and older ones it knows how to read, and refuses a newer
//! one ([`CheckpointError::UnsupportedVersion`]) or a document of another format
//! ([`CheckpointError::WrongFormat`]). Version 1 is the first; version 2 adds the
//! angular velocities, the torques and the time of the last contact evaluation (a version 1
//! document reads as a state without rotation).

use std::sync::PoisonError;

use glam::DVec3;

use super::System;
use crate::force::{ContactHistory, ContactState};
use crate::neighbour::NeighbourList;
use crate::solver::SelfConsistentSolver;

/// The `"format"` of a checkpoint document.
pub const CHECKPOINT_FORMAT: &str = "mrfluid-checkpoint";

/// The version of the checkpoint document this crate writes (and the newest it reads).
pub const CHECKPOINT_VERSION: u32 = 2;

/// The dynamic state of a [`System`] ([`System::checkpoint`]), to restore into a system
/// built the same way ([`System::restore`]); see the [module docs](self) for what is saved
/// and why. Per-particle vectors are in particle order (magnetic first).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub struct Checkpoint {
    /// What the scene must be for the state to apply to it.
    pub scene: SceneFingerprint,
    /// Simulation time \[s\].
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// The applied field \[T\].
    pub applied_field: DVec3,
    /// Prescribed velocities [m/s] of the fixed (wall) particles, indices `n_mobile..`.
    pub wall_velocities: Vec<DVec3>,
    /// Particle centres \[m\], all particles.
    pub positions: Vec<DVec3>,
    /// Particle velocities [m/s], all particles.
    pub velocities: Vec<DVec3>,
    /// Forces \[N\] of the last evaluation, all particles.
    pub forces: Vec<DVec3>,
    /// Moments [A m²] of the magnetic particles.
    pub moments: Vec<DVec3>,
    /// Dipolar fields $\sum_{j\ne i}\mathbf B_{ij}$ \[T\] at the magnetic particles.
    pub dipolar_fields: Vec<DVec3>,
    /// Whether the moments are self-consistent for the positions and the applied field.
    pub solved: bool,
    /// Whether `forces` are those of the current state.
    pub forces_current: bool,
    /// Per-pair histories of a tangential contact law, sorted by pair.
    pub contact_histories: Vec<PairHistory>,
    /// Contact torques \[N m\] of the last evaluation (empty for a normal law).
    pub contact_torques: Vec<DVec3>,
    /// Simulation time \[s\] of the last contact evaluation (the start of the next
    /// tangential spring increment; `None` before the first). Version 2; absent in version 1
    /// documents (read as `None`).
    #[cfg_attr(feature = "serde", serde(default))]
    pub contact_time: Option<f64>,
    /// Angular velocities [rad/s], all particles. Version 2; empty in version 1 documents
    /// (read as zero rotation).
    #[cfg_attr(feature = "serde", serde(default))]
    pub angular_velocities: Vec<DVec3>,
    /// Torques \[N m\] of the last evaluation, all particles (what velocity Verlet's next
    /// half kick of the rotation uses). Version 2; empty in version 1 documents (read as
    /// zero).
    #[cfg_attr(feature = "serde", serde(default))]
    pub torques: Vec<DVec3>,
    /// The moment predictor and the moment policy's bookkeeping.
    pub predictor: PredictorState,
    /// Anderson secant history columns of the last solve, as the next solve reuses them.
    pub anderson: AndersonHistory,
    /// Positions \[m\] of all particles at the last rebuild of the contact neighbour list
    /// (`None` without a list, or before its first build).
    pub neighbour_reference: Option<Vec<DVec3>>,
}

/// The history of one contact pair ([`ContactHistory`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PairHistory {
    /// First particle of the pair.
    pub i: u32,
    /// Second particle of the pair, `j > i`.
    pub j: u32,
    /// The tangential spring's elongation \[m\].
    pub tangential_displacement: DVec3,
    /// The law's own scalar, in the law's unit.
    pub scalar: f64,
}

/// What the moment predictor and the moment policy keep between steps.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PredictorState {
    /// The last solution [A m²] (empty or one per magnetic particle).
    pub m_last: Vec<DVec3>,
    /// The solution before it [A m²].
    pub m_prev: Vec<DVec3>,
    /// The one before that [A m²].
    pub m_prev2: Vec<DVec3>,
    /// How many of the three are valid (0 to 3).
    pub history: u8,
    /// Positions \[m\] of the magnetic particles at the last solve.
    pub at_solve: Vec<DVec3>,
    /// Steps since the last solve.
    pub since_solve: u32,
}

/// The Anderson secant pairs a dynamics solve hands to the next one.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AndersonHistory {
    /// Differences of successive residuals [A m²], one column per pair, each a vector over
    /// the magnetic particles.
    pub delta_residual: Vec<Vec<DVec3>>,
    /// Differences of successive fixed-point images [A m²], as `delta_residual`.
    pub delta_image: Vec<Vec<DVec3>>,
    /// Ring position of the next column.
    pub next: usize,
}

/// What identifies the scene a state belongs to. [`System::restore`] compares each field
/// with the system's and refuses a difference. Floating-point values compare bit for bit;
/// the solver, the run parameters and the materials compare as their `Debug` text (which
/// prints every parameter, floats in round-trip form).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub struct SceneFingerprint {
    /// Number of particles.
    pub n_particles: usize,
    /// Number of magnetic particles.
    pub n_magnetic: usize,
    /// Number of mobile particles.
    pub n_mobile: usize,
    /// Radii \[m\], all particles.
    pub radii: Vec<f64>,
    /// Species index of each magnetic particle.
    pub species: Vec<u32>,
    /// `Debug` text of each material.
    pub materials: Vec<String>,
    /// The box: `[lx, ly, z_lo, z_hi]` \[m\] for a slab, `None` for an open box.
    pub sim_box: Option<[f64; 4]>,
    /// The magnetic boundary's name (`"open"`, `"slab"`, `"poles"`).
    pub magnetic_boundary: String,
    /// The field method's name ([`System::field_method_name`]).
    pub field_method: String,
    /// The field method's accuracy (`None` for the exact sums).
    pub field_accuracy: Option<f64>,
    /// The integrator's name.
    pub integrator: String,
    /// Whether the dipole slot is filled.
    pub dipoles: bool,
    /// The contact law's name, if any.
    pub contact_law: Option<String>,
    /// The drag law's name, if any.
    pub drag: Option<String>,
    /// Drag coefficients [kg/s] of the mobile particles (empty without a drag).
    pub drag_coefficients: Vec<f64>,
    /// The drag's fluid velocity [m/s] at each mobile particle's saved position and the
    /// saved time (empty without a drag): a changed flow is refused.
    pub fluid_velocities: Vec<DVec3>,
    /// Names of the user's force fields, in order.
    pub user_forces: Vec<String>,
    /// `Debug` text of the moment solver.
    pub solver: String,
    /// `Debug` text of the run parameters.
    pub run_parameters: String,
    /// Fluid volume \[m³\] of the magnetization; `None` for the unbounded volume of an
    /// open box without magnetic particles ([`crate::VolumeSource::Unbounded`]; JSON has no
    /// infinity).
    pub fluid_volume: Option<f64>,
    /// Particle density [kg/m³].
    pub density: f64,
}

/// Why [`System::restore`] refused a checkpoint. The system is unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RestoreError {
    /// The checkpoint was saved from another scene.
    #[error(
        "the checkpoint belongs to another scene: {field} is {checkpoint} in the checkpoint \
         but {system} in this system; build the system with the builder code of the saved \
         run (and repeat its set_drag / set_solver calls), then restore"
    )]
    Mismatch {
        /// The fingerprint field that differs.
        field: &'static str,
        /// Its value in the checkpoint.
        checkpoint: String,
        /// Its value in the system.
        system: String,
    },
    /// A vector of the checkpoint has the wrong length (a damaged or hand-edited file).
    #[error(
        "checkpoint field {field} has {found} entries where the scene needs {expected}: \
         the checkpoint is damaged; save it again"
    )]
    Length {
        /// The checkpoint field.
        field: &'static str,
        /// Its length.
        found: usize,
        /// The length the scene needs.
        expected: usize,
    },
    /// A value of the checkpoint is not finite, or an index is out of range.
    #[error(
        "checkpoint field {field} is invalid at entry {index}: {reason}; the checkpoint is \
         damaged, save it again"
    )]
    Invalid {
        /// The checkpoint field.
        field: &'static str,
        /// The entry.
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
}

impl System {
    /// The dynamic state of the system, to continue the run later or elsewhere with
    /// [`restore`](Self::restore) (see [`Checkpoint`]). Allocates a copy of the state.
    #[must_use]
    pub fn checkpoint(&self) -> Checkpoint {
        let (st, sc) = (&self.state, &self.scratch);
        let (d_f, d_g, next) = sc.ws.anderson_history();
        Checkpoint {
            scene: self.fingerprint(&st.positions, st.time),
            time: st.time,
            step: st.step,
            applied_field: self.models.b_applied,
            wall_velocities: self.models.prescribed.clone(),
            positions: st.positions.clone(),
            velocities: st.velocities.clone(),
            forces: st.forces.clone(),
            moments: st.moments.clone(),
            dipolar_fields: st.dipolar_fields.clone(),
            solved: st.solved,
            forces_current: st.forces_current,
            contact_histories: st
                .contacts
                .entries()
                .into_iter()
                .map(|((i, j), h)| PairHistory {
                    i,
                    j,
                    tangential_displacement: h.tangential_displacement,
                    scalar: h.scalar,
                })
                .collect(),
            contact_torques: st.contacts.torques().to_vec(),
            contact_time: st.contacts.last_time(),
            angular_velocities: st.angular_velocities.clone(),
            torques: st.torques.clone(),
            predictor: PredictorState {
                m_last: sc.m_last.clone(),
                m_prev: sc.m_prev.clone(),
                m_prev2: sc.m_prev2.clone(),
                history: sc.history,
                at_solve: sc.at_solve.clone(),
                since_solve: sc.since_solve,
            },
            anderson: AndersonHistory {
                delta_residual: d_f.to_vec(),
                delta_image: d_g.to_vec(),
                next,
            },
            neighbour_reference: sc
                .neighbours
                .as_ref()
                .and_then(|l| l.reference())
                .map(<[DVec3]>::to_vec),
        }
    }

    /// Puts the system into the state of `checkpoint`, taken from a system built the same
    /// way (the same builder code; the same later `set_drag` and `set_solver` calls): the
    /// steps that follow are bit for bit those the saved system would have taken. The
    /// applied field and the wall velocities become the saved ones.
    ///
    /// # Errors
    /// [`RestoreError::Mismatch`] when the scene differs from the saved one (particle
    /// counts, radii, box, magnetic boundary, field method, integrator, laws, solver, run
    /// parameters, ...), naming the field and both values; [`RestoreError::Length`] and
    /// [`RestoreError::Invalid`] for a damaged checkpoint. On error nothing changes.
    pub fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), RestoreError> {
        let c = checkpoint;
        compare(
            &c.scene,
            &self.fingerprint(&c.positions, c.time),
            c.positions.len() == self.state.positions.len(),
        )?;
        self.validate_checkpoint(c)?;
        let (st, sc, m) = (&mut self.state, &mut self.scratch, &mut self.models);
        st.positions.clone_from(&c.positions);
        st.velocities.clone_from(&c.velocities);
        st.forces.clone_from(&c.forces);
        st.moments.clone_from(&c.moments);
        st.dipolar_fields.clone_from(&c.dipolar_fields);
        st.contacts = ContactState::from_entries(
            c.contact_histories.iter().map(|h| {
                let history = ContactHistory {
                    tangential_displacement: h.tangential_displacement,
                    scalar: h.scalar,
                };
                ((h.i, h.j), history)
            }),
            c.contact_torques.clone(),
            c.contact_time,
        );
        let n = st.positions.len();
        for (dst, src) in [
            (&mut st.angular_velocities, &c.angular_velocities),
            (&mut st.torques, &c.torques),
        ] {
            if src.is_empty() {
                dst.clear();
                dst.resize(n, DVec3::ZERO);
            } else {
                dst.clone_from(src);
            }
        }
        st.time = c.time;
        st.step = c.step;
        st.solved = c.solved;
        st.forces_current = c.forces_current;
        if m.integrator.rigid_contacts().is_some() {
            // the saved forces hold the constraint forces, which the next drift must not
            // use: re-evaluate (the constraint part returns with the next projection)
            st.forces_current = false;
            sc.constraint_forces.fill(DVec3::ZERO);
            sc.constraint_pairs.clear();
        }
        st.last_report = None;
        m.b_applied = c.applied_field;
        m.prescribed.clone_from(&c.wall_velocities);
        let p = &c.predictor;
        sc.m_last.clone_from(&p.m_last);
        sc.m_prev.clone_from(&p.m_prev);
        sc.m_prev2.clone_from(&p.m_prev2);
        sc.history = p.history;
        sc.at_solve.clone_from(&p.at_solve);
        sc.since_solve = p.since_solve;
        sc.ws.set_anderson_history(
            c.anderson.delta_residual.clone(),
            c.anderson.delta_image.clone(),
            c.anderson.next,
        );
        if let Some(list) = sc.neighbours.as_mut() {
            match &c.neighbour_reference {
                Some(reference) => list.rebuild(reference, &m.radii, m.n_mobile, &m.sim_box),
                // never built in the saved run: neither here (same skin, first update builds)
                None => {
                    if let Ok(fresh) = NeighbourList::new(list.skin()) {
                        *list = fresh;
                    }
                }
            }
        }
        self.refresh_time_step();
        Ok(())
    }

    /// The fingerprint of this system's scene; the fluid velocities are taken at
    /// `positions` (the mobile ones) and `time`.
    fn fingerprint(&self, positions: &[DVec3], time: f64) -> SceneFingerprint {
        let m = &self.models;
        let sim_box = m.sim_box.is_periodic_xy().then(|| {
            let (lo, hi) = (m.sim_box.lo(), m.sim_box.hi());
            [hi.x - lo.x, hi.y - lo.y, lo.z, hi.z]
        });
        let fluid_velocities = match &m.drag {
            Some(d) => positions
                .iter()
                .take(m.n_mobile)
                .map(|p| d.fluid_velocity(*p, time))
                .collect(),
            None => Vec::new(),
        };
        SceneFingerprint {
            n_particles: m.radii.len(),
            n_magnetic: m.n_magnetic,
            n_mobile: m.n_mobile,
            radii: m.radii.clone(),
            species: m.species.clone(),
            materials: m.materials.iter().map(|x| format!("{x:?}")).collect(),
            sim_box,
            magnetic_boundary: m.magnetic_boundary.name().to_string(),
            field_method: m
                .field_op
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .name()
                .to_string(),
            field_accuracy: m.field_accuracy,
            integrator: m.integrator.name().to_string(),
            dipoles: m.dipoles.is_some(),
            contact_law: m.contacts.as_ref().map(|l| l.name().to_string()),
            drag: m.drag.as_ref().map(|d| d.name().to_string()),
            drag_coefficients: m.drag_coefficient.clone(),
            fluid_velocities,
            user_forces: m.user_forces.iter().map(|f| f.name().to_string()).collect(),
            solver: format!("{:?}", m.solver),
            run_parameters: format!("{:?}", self.params),
            fluid_volume: m.fluid_volume.is_finite().then_some(m.fluid_volume),
            density: m.density,
        }
    }

    /// Lengths, finiteness and indices of the state in `c` against this scene (whose
    /// fingerprint already matched).
    fn validate_checkpoint(&self, c: &Checkpoint) -> Result<(), RestoreError> {
        let m = &self.models;
        let (n, nm) = (m.radii.len(), m.n_magnetic);
        let exact = [
            ("positions", c.positions.len(), n),
            ("velocities", c.velocities.len(), n),
            ("forces", c.forces.len(), n),
            ("moments", c.moments.len(), nm),
            ("dipolar_fields", c.dipolar_fields.len(), nm),
            ("wall_velocities", c.wall_velocities.len(), n - m.n_mobile),
        ];
        for (field, found, expected) in exact {
            if found != expected {
                return Err(RestoreError::Length {
                    field,
                    found,
                    expected,
                });
            }
        }
        let p = &c.predictor;
        let empty_or_nm = [
            ("predictor.m_last", p.m_last.len()),
            ("predictor.m_prev", p.m_prev.len()),
            ("predictor.m_prev2", p.m_prev2.len()),
            ("predictor.at_solve", p.at_solve.len()),
        ];
        for (field, found) in empty_or_nm {
            if found != 0 && found != nm {
                return Err(RestoreError::Length {
                    field,
                    found,
                    expected: nm,
                });
            }
        }
        let empty_or_n = [
            ("contact_torques", c.contact_torques.len()),
            ("angular_velocities", c.angular_velocities.len()),
            ("torques", c.torques.len()),
        ];
        for (field, found) in empty_or_n {
            if found != 0 && found != n {
                return Err(RestoreError::Length {
                    field,
                    found,
                    expected: n,
                });
            }
        }
        if let Some(r) = &c.neighbour_reference {
            if r.len() != n {
                return Err(RestoreError::Length {
                    field: "neighbour_reference",
                    found: r.len(),
                    expected: n,
                });
            }
        }
        let a = &c.anderson;
        let depth = match &m.solver {
            SelfConsistentSolver::Anderson(s) => s.depth(),
            _ => usize::MAX,
        };
        if a.delta_image.len() != a.delta_residual.len() || a.delta_residual.len() > depth {
            return Err(RestoreError::Length {
                field: "anderson.delta_image",
                found: a.delta_image.len(),
                expected: a.delta_residual.len().min(depth),
            });
        }
        for col in a.delta_residual.iter().chain(&a.delta_image) {
            if col.len() != nm {
                return Err(RestoreError::Length {
                    field: "anderson columns",
                    found: col.len(),
                    expected: nm,
                });
            }
        }
        if p.history > 3 {
            return Err(RestoreError::Invalid {
                field: "predictor.history",
                index: 0,
                reason: "at most 3 solutions are kept",
            });
        }
        let vectors: [(&'static str, &[DVec3]); 11] = [
            ("angular_velocities", &c.angular_velocities),
            ("torques", &c.torques),
            ("positions", &c.positions),
            ("velocities", &c.velocities),
            ("forces", &c.forces),
            ("moments", &c.moments),
            ("dipolar_fields", &c.dipolar_fields),
            ("wall_velocities", &c.wall_velocities),
            ("contact_torques", &c.contact_torques),
            ("predictor.at_solve", &p.at_solve),
            (
                "neighbour_reference",
                c.neighbour_reference.as_deref().unwrap_or(&[]),
            ),
        ];
        for (field, v) in vectors {
            if let Some(index) = v.iter().position(|x| !x.is_finite()) {
                return Err(RestoreError::Invalid {
                    field,
                    index,
                    reason: "not finite",
                });
            }
        }
        if !(c.time.is_finite()
            && c.applied_field.is_finite()
            && c.contact_time.is_none_or(f64::is_finite))
        {
            return Err(RestoreError::Invalid {
                field: "time, applied_field or contact_time",
                index: 0,
                reason: "not finite",
            });
        }
        let mut last = None;
        for (index, h) in c.contact_histories.iter().enumerate() {
            if !(h.i < h.j && (h.j as usize) < n) {
                return Err(RestoreError::Invalid {
                    field: "contact_histories",
                    index,
                    reason: "a pair needs i < j < number of particles",
                });
            }
            if last.is_some_and(|k| k >= (h.i, h.j)) {
                return Err(RestoreError::Invalid {
                    field: "contact_histories",
                    index,
                    reason: "pairs must be sorted and appear once",
                });
            }
            last = Some((h.i, h.j));
        }
        Ok(())
    }
}

/// The first difference between the fingerprints `saved` and `here`. `same_n` tells whether
/// the checkpoint's positions have the system's length (the fluid velocities of `here` were
/// taken at them).
fn compare(
    saved: &SceneFingerprint,
    here: &SceneFingerprint,
    same_n: bool,
) -> Result<(), RestoreError> {
    let mismatch = |field: &'static str, checkpoint: String, system: String| {
        Err(RestoreError::Mismatch {
            field,
            checkpoint,
            system,
        })
    };
    let counts = [
        ("n_particles", saved.n_particles, here.n_particles),
        ("n_magnetic", saved.n_magnetic, here.n_magnetic),
        ("n_mobile", saved.n_mobile, here.n_mobile),
    ];
    for (field, a, b) in counts {
        if a != b {
            return mismatch(field, a.to_string(), b.to_string());
        }
    }
    compare_floats("radii [m]", &saved.radii, &here.radii)?;
    if saved.species != here.species {
        return mismatch(
            "species",
            format!("{:?}", saved.species),
            format!("{:?}", here.species),
        );
    }
    compare_texts("materials", &saved.materials, &here.materials)?;
    let bits = |b: &Option<[f64; 4]>| b.map(|a| a.map(f64::to_bits));
    if bits(&saved.sim_box) != bits(&here.sim_box) {
        let show = |b: &Option<[f64; 4]>| match b {
            Some([lx, ly, lo, hi]) => {
                format!("a slab lx = {lx:e}, ly = {ly:e}, z_lo = {lo:e}, z_hi = {hi:e} [m]")
            }
            None => "an open box".to_string(),
        };
        return mismatch("sim_box", show(&saved.sim_box), show(&here.sim_box));
    }
    let texts = [
        (
            "magnetic_boundary",
            &saved.magnetic_boundary,
            &here.magnetic_boundary,
        ),
        ("field_method", &saved.field_method, &here.field_method),
        ("integrator", &saved.integrator, &here.integrator),
        ("solver", &saved.solver, &here.solver),
        (
            "run_parameters",
            &saved.run_parameters,
            &here.run_parameters,
        ),
    ];
    for (field, a, b) in texts {
        if a != b {
            return mismatch(field, a.clone(), b.clone());
        }
    }
    let show_opt = |x: &Option<String>| x.clone().unwrap_or_else(|| "none".to_string());
    let options = [
        ("contact_law", &saved.contact_law, &here.contact_law),
        ("drag", &saved.drag, &here.drag),
    ];
    for (field, a, b) in options {
        if a != b {
            return mismatch(field, show_opt(a), show_opt(b));
        }
    }
    if saved.dipoles != here.dipoles {
        return mismatch(
            "dipoles",
            saved.dipoles.to_string(),
            here.dipoles.to_string(),
        );
    }
    compare_texts("user_forces", &saved.user_forces, &here.user_forces)?;
    let accuracy = |a: Option<f64>| a.map(f64::to_bits);
    if accuracy(saved.field_accuracy) != accuracy(here.field_accuracy) {
        let show = |a: Option<f64>| a.map_or("exact".to_string(), |a| format!("{a:e}"));
        return mismatch(
            "field_accuracy",
            show(saved.field_accuracy),
            show(here.field_accuracy),
        );
    }
    compare_floats(
        "fluid_volume [m³]",
        &[saved.fluid_volume.unwrap_or(f64::INFINITY)],
        &[here.fluid_volume.unwrap_or(f64::INFINITY)],
    )?;
    compare_floats("density [kg/m³]", &[saved.density], &[here.density])?;
    compare_floats(
        "drag_coefficients [kg/s]",
        &saved.drag_coefficients,
        &here.drag_coefficients,
    )?;
    if same_n {
        let flat = |v: &[DVec3]| v.iter().flat_map(|x| x.to_array()).collect::<Vec<f64>>();
        compare_floats(
            "fluid_velocities [m/s] (the drag's flow)",
            &flat(&saved.fluid_velocities),
            &flat(&here.fluid_velocities),
        )?;
    }
    Ok(())
}

/// Bitwise comparison of two float lists, reporting the first difference.
fn compare_floats(field: &'static str, saved: &[f64], here: &[f64]) -> Result<(), RestoreError> {
    if saved.len() != here.len() {
        return Err(RestoreError::Mismatch {
            field,
            checkpoint: format!("{} values", saved.len()),
            system: format!("{} values", here.len()),
        });
    }
    match saved
        .iter()
        .zip(here)
        .position(|(a, b)| a.to_bits() != b.to_bits())
    {
        Some(k) if saved.len() == 1 => Err(RestoreError::Mismatch {
            field,
            checkpoint: format!("{:e}", saved[k]),
            system: format!("{:e}", here[k]),
        }),
        Some(k) => Err(RestoreError::Mismatch {
            field,
            checkpoint: format!("{:e} at entry {k}", saved[k]),
            system: format!("{:e}", here[k]),
        }),
        None => Ok(()),
    }
}

/// Comparison of two text lists, reporting the first difference.
fn compare_texts(
    field: &'static str,
    saved: &[String],
    here: &[String],
) -> Result<(), RestoreError> {
    if saved != here {
        return Err(RestoreError::Mismatch {
            field,
            checkpoint: format!("{saved:?}"),
            system: format!("{here:?}"),
        });
    }
    Ok(())
}

/// Why reading a checkpoint file failed.
#[cfg(feature = "serde")]
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("checkpoint I/O failed: {0}")]
    Io(#[from] std::io::Error),
    /// The text is not JSON, or a field is missing or of the wrong type.
    #[error("checkpoint is not a valid mrfluid checkpoint document: {0}")]
    Json(#[from] serde_json::Error),
    /// The document is not a checkpoint.
    #[error(
        "the document's \"format\" is {found:?}, not \"mrfluid-checkpoint\": this is not an \
         mrfluid checkpoint"
    )]
    WrongFormat {
        /// The format found (empty when missing).
        found: String,
    },
    /// The document is of a newer version than this crate reads (or has no version).
    #[error(
        "checkpoint version {found} is not one this version of mrfluid reads (1 to \
         {supported}; 0 means the \"version\" field is missing): a newer file needs a newer \
         mrfluid"
    )]
    UnsupportedVersion {
        /// The version found (0 when missing).
        found: u64,
        /// The newest version this crate reads.
        supported: u32,
    },
}

#[cfg(feature = "serde")]
#[derive(serde::Serialize)]
struct DocumentOut<'a> {
    format: &'static str,
    version: u32,
    #[serde(flatten)]
    checkpoint: &'a Checkpoint,
}

#[cfg(feature = "serde")]
#[derive(serde::Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u64>,
}

#[cfg(feature = "serde")]
#[derive(serde::Deserialize)]
struct DocumentIn {
    #[serde(flatten)]
    checkpoint: Checkpoint,
}

#[cfg(feature = "serde")]
impl Checkpoint {
    /// Writes the checkpoint as one JSON document (format in the [module docs](self)) to
    /// `out` (wrap a file in a [`std::io::BufWriter`]).
    ///
    /// # Errors
    /// [`CheckpointError::Io`] or [`CheckpointError::Json`] if writing fails.
    pub fn write_json(&self, out: impl std::io::Write) -> Result<(), CheckpointError> {
        let doc = DocumentOut {
            format: CHECKPOINT_FORMAT,
            version: CHECKPOINT_VERSION,
            checkpoint: self,
        };
        serde_json::to_writer(out, &doc)?;
        Ok(())
    }

    /// Reads a checkpoint written by [`write_json`](Self::write_json).
    ///
    /// ```
    /// use mrfluid::prelude::*;
    /// use mrfluid::{Checkpoint, CheckpointError};
    /// let sys = System::builder().non_magnetic_particles(&[DVec3::ZERO], 1e-6).build()?;
    /// let mut file = Vec::new();
    /// sys.checkpoint().write_json(&mut file)?;
    /// assert!(file.starts_with(br#"{"format":"mrfluid-checkpoint","version":2,"#));
    /// assert_eq!(Checkpoint::read_json(&file[..])?, sys.checkpoint());
    /// let other = br#"{"format":"something-else","version":1}"#;
    /// assert!(matches!(
    ///     Checkpoint::read_json(&other[..]),
    ///     Err(CheckpointError::WrongFormat { .. })
    /// ));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// [`CheckpointError::WrongFormat`] for a document without `"format":
    /// "mrfluid-checkpoint"`; [`CheckpointError::UnsupportedVersion`] for a version newer
    /// than [`CHECKPOINT_VERSION`] (or a missing one); [`CheckpointError::Json`] for
    /// malformed JSON or missing fields; [`CheckpointError::Io`] if reading fails.
    pub fn read_json(mut input: impl std::io::Read) -> Result<Checkpoint, CheckpointError> {
        let mut text = String::new();
        input.read_to_string(&mut text)?;
        let header: Header = serde_json::from_str(&text)?;
        let format = header.format.unwrap_or_default();
        if format != CHECKPOINT_FORMAT {
            return Err(CheckpointError::WrongFormat { found: format });
        }
        match header.version {
            Some(v) if (1..=u64::from(CHECKPOINT_VERSION)).contains(&v) => {}
            v => {
                return Err(CheckpointError::UnsupportedVersion {
                    found: v.unwrap_or(0),
                    supported: CHECKPOINT_VERSION,
                })
            }
        }
        let doc: DocumentIn = serde_json::from_str(&text)?;
        Ok(doc.checkpoint)
    }
}
