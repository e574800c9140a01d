//! The parts of a [`System`](super::System), one struct per concern: the dynamic state,
//! the models (scene and physics), and the scratch. The run parameters are the public
//! [`RunParameters`](super::RunParameters).

use std::ops::Range;
use std::sync::{Arc, Mutex, PoisonError};

use glam::DVec3;

use crate::consts::{sphere_volume, MU0};
use crate::field::periodic::{MagneticBoundary, Periodicity};
use crate::field::FieldOperator;
use crate::force::{ContactLaw, ContactState, DipoleForce, Drag, ForceField};
use crate::geometry::SimBox;
use crate::integrate::{Integrator, TimeStep, TimeStepScales};
use crate::magnetization::Material;
use crate::neighbour::NeighbourList;
use crate::solver::{GmresWorkspace, SelfConsistentSolver, SolveReport, SolverWorkspace};

/// What changes as the system evolves: positions, velocities, moments and the results
/// derived from them. A rollback restores all of it but `last_report`.
#[derive(Debug, Clone, Default)]
pub(crate) struct State {
    pub positions: Vec<DVec3>,
    pub velocities: Vec<DVec3>,
    /// Angular velocities [rad/s], all particles (wall particles: zero, they do not rotate).
    pub angular_velocities: Vec<DVec3>,
    pub forces: Vec<DVec3>,
    /// Torques \[N m\] of the last evaluation, all particles (contacts; under velocity
    /// Verlet also the drag torque).
    pub torques: Vec<DVec3>,
    pub moments: Vec<DVec3>,
    /// $\sum_{j\ne i}\mathbf B_{ij}$ at the magnetic particles, consistent with `moments`.
    pub dipolar_fields: Vec<DVec3>,
    /// Per-pair histories of a tangential contact law.
    pub contacts: ContactState,
    pub time: f64,
    pub step: u64,
    /// Moments are self-consistent for the current positions and applied field.
    pub solved: bool,
    /// Forces are those of the current state.
    pub forces_current: bool,
    pub last_report: Option<SolveReport>,
}

/// The scene and its physics: particles' fixed properties, materials, the applied field,
/// the box and boundary, the force slots, the field operator, solver and integrator.
#[derive(Debug)]
pub(crate) struct Models {
    pub radii: Vec<f64>,
    pub n_magnetic: usize,
    pub n_mobile: usize,
    pub volumes: Vec<f64>,
    pub species: Vec<u32>,
    pub materials: Vec<Material>,
    pub b_applied: DVec3,
    pub fluid_volume: f64,
    pub volume_source: super::VolumeSource,
    pub magnetic_boundary: MagneticBoundary,
    pub periodicity: Option<Periodicity>,
    /// Accuracy of the field method (`None` for the exact sums), for `field_at`.
    pub field_accuracy: Option<f64>,
    pub sim_box: SimBox,
    pub dipoles: Option<DipoleForce>,
    pub contacts: Option<Arc<dyn ContactLaw>>,
    pub drag: Option<Box<dyn Drag>>,
    pub user_forces: Vec<Box<dyn ForceField>>,
    /// Whether some force needs solved moments (the dipole slot or a user force).
    pub needs_moments: bool,
    pub solver: SelfConsistentSolver,
    /// Behind a mutex so that queries taking `&self` can use it (uncontended; `get_mut`
    /// on the `&mut self` paths).
    pub field_op: Mutex<Box<dyn FieldOperator>>,
    pub integrator: Box<dyn Integrator>,
    /// $1/m_i$ of the mobile particles \[1/kg\].
    pub inv_mass: Vec<f64>,
    /// $\gamma_i$ of the mobile particles [kg/s] (empty without a drag).
    pub drag_coefficient: Vec<f64>,
    /// $1/I_i = 5/(2 m_i R_i^2)$ of the mobile particles [1/(kg m²)].
    pub inv_inertia: Vec<f64>,
    /// $1/m_i$ of all particles [1/kg], 0 for the fixed ones (for the contact laws).
    pub inv_mass_all: Vec<f64>,
    /// $\gamma_{r,i}$ of the mobile particles [N m s] (empty without a drag or when the
    /// drag has no rotational resistance).
    pub rotational_drag_coefficient: Vec<f64>,
    /// Prescribed velocities of the fixed particles (indices `n_mobile..`).
    pub prescribed: Vec<DVec3>,
    pub lower_wall: Range<usize>,
    pub upper_wall: Range<usize>,
    /// Particle density [kg/m³], for the time-step estimate.
    pub density: f64,
    /// The builder's `allow_overlap`, for `System::set_positions`.
    pub allow_overlap: f64,
    /// Factor on the magnetic contact load of the time-step estimate: the exact over the
    /// point-dipole force of a touching pair with the near-contact correction
    /// ([`crate::near_contact::NearContactTable::contact_force_ratio`]), 1 without it.
    pub contact_load_factor: f64,
}

impl Models {
    /// Whether the scene has any force at all.
    pub fn has_forces(&self) -> bool {
        self.dipoles.is_some()
            || self.contacts.is_some()
            || self.drag.is_some()
            || !self.user_forces.is_empty()
    }

    /// The field operator, on a `&mut self` path.
    pub fn field_op_mut(op: &mut Mutex<Box<dyn FieldOperator>>) -> &mut dyn FieldOperator {
        &mut **op.get_mut().unwrap_or_else(PoisonError::into_inner)
    }

    /// The stability limit of the scene's integrator, from the smallest mobile radius, the
    /// contact law, the drag and the load on the contacts: the dipole force between touching
    /// particles at the applied field (isolated-sphere moments enhanced 1.5 times, a touching
    /// pair's upper range; times the exact-to-dipole force ratio of a touching pair with the
    /// near-contact correction) or a user force's [`ForceField::contact_load`], the larger.
    /// Every input comes from a slot's trait methods, so user laws count as the shipped ones.
    pub fn time_step(&self) -> Option<TimeStep> {
        let radii = &self.radii[..self.n_mobile];
        if radii.is_empty() {
            return None;
        }
        let r = radii.iter().cloned().fold(f64::INFINITY, f64::min);
        let mut scales = TimeStepScales::new(r, self.density).ok()?;
        if let Some(law) = &self.contacts {
            scales = scales.with_shared_contacts(Arc::clone(law));
        }
        if let Some(d) = &self.drag {
            scales = scales.with_drag_coefficient(d.drag_coefficient(r)).ok()?;
        }
        let mut load = 0.0f64;
        if self.dipoles.is_some() && !self.species.is_empty() {
            let h = self.b_applied.length() / MU0;
            let m = self
                .materials
                .iter()
                .map(|mat| {
                    1.5 * mat.magnetization(h.max(1e-3 * mat.saturation())) * sphere_volume(r)
                })
                .fold(0.0, f64::max);
            // Head-to-tail force of touching dipoles: 3 mu0 m^2 / (2 pi d^4), d = 2 r; with
            // the near-contact correction the exact pair pulls harder.
            load = self.contact_load_factor * 3.0 * MU0 * m * m
                / (2.0 * std::f64::consts::PI * (2.0 * r).powi(4));
        }
        for f in &self.user_forces {
            if let Some(l) = f.contact_load(r, self.b_applied) {
                if l.is_finite() {
                    load = load.max(l);
                }
            }
        }
        if load > 0.0 {
            scales = scales.with_force(load).ok()?;
        }
        TimeStep::estimate(&scales, &*self.integrator).ok()
    }
}

/// Buffers and caches that hold no state of their own beyond what `State` implies:
/// solver workspaces, the neighbour list, the moment predictor's history, the rollback
/// snapshot, the time-step estimate.
#[derive(Debug, Default)]
pub(crate) struct Scratch {
    pub ws: SolverWorkspace,
    pub gmres_ws: GmresWorkspace,
    pub fluid_velocity: Vec<DVec3>,
    pub fluid_angular_velocity: Vec<DVec3>,
    pub neighbours: Option<NeighbourList>,
    pub m_last: Vec<DVec3>,
    pub m_prev: Vec<DVec3>,
    pub m_prev2: Vec<DVec3>,
    pub history: u8,
    pub at_solve: Vec<DVec3>,
    pub since_solve: u32,
    pub time_step: Option<TimeStep>,
    /// The applied field \[T\] that `time_step` was estimated for.
    pub time_step_field: DVec3,
    pub snapshot: Snapshot,
    /// Rigid contacts only: the constraint forces \[N\] of the last projection (all
    /// particles), part of `state.forces` but not of the next drift.
    pub constraint_forces: Vec<DVec3>,
    /// Rigid contacts only: the forces the drift uses, `state.forces` less the constraint
    /// forces (mobile particles).
    pub drift_forces: Vec<DVec3>,
    /// Rigid contacts only: mobilities $1/\gamma_i$ [s/kg] of the mobile particles.
    pub mobility: Vec<f64>,
    /// Rigid contacts only: the accumulated impulse of each candidate pair in the last
    /// projection [N s] (scratch).
    pub impulses: Vec<f64>,
    /// Rigid contacts only: scratch for the constraint force of each candidate pair.
    pub pair_forces: Vec<DVec3>,
    /// Rigid contacts only: the pairs of the last projection with a constraint force, and
    /// that force \[N\] on the first particle of the pair.
    pub constraint_pairs: Vec<(u32, u32, DVec3)>,
}

/// Saved state for rollback.
#[derive(Debug, Clone, Default)]
pub(crate) struct Snapshot {
    pub state: State,
    pub m_last: Vec<DVec3>,
    pub m_prev: Vec<DVec3>,
    pub m_prev2: Vec<DVec3>,
    pub at_solve: Vec<DVec3>,
    pub since_solve: u32,
    pub history: u8,
    pub constraint_forces: Vec<DVec3>,
    pub constraint_pairs: Vec<(u32, u32, DVec3)>,
}
