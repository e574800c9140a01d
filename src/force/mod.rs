//! Force laws acting on the particles (paper Sec. 2).
//!
//! A scene has three typed slots for the physics the integrators and the time-step check
//! must understand, and an open list for everything else:
//!
//! | slot | trait | shipped | what the system asks of it |
//! |---|---|---|---|
//! | dipole interaction | - | [`DipoleForce`] (Eqs. 3-4) | forces through the field operator |
//! | contacts | [`ContactLaw`] | [`Hertz`] (Eq. 6), [`HertzMindlin`] (Eq. 6 with friction) | pair forces and torques, stiffness, collision time, cut-off |
//! | drag | [`Drag`] | [`Stokes`] (Eq. 5) | drag coefficients (the overdamped mobilities), fluid velocity and vorticity |
//! | user forces | [`ForceField`] | - | forces, energy |
//!
//! Each slot and each [`ForceField`] sees the current state in a [`ForceContext`] and adds
//! its forces on all particles into one buffer, in the order of the table (a `dyn` call per
//! slot per force evaluation; the pair loops inside are compiled per law). Only what a scene
//! adds runs: a static magnetization study has none.

use std::fmt::Debug;

use glam::DVec3;

use crate::field::FieldOperator;
use crate::geometry::SimBox;
use crate::neighbour::NeighbourList;

mod contact;
mod dipole;
mod drag;
mod hertz;
mod hertz_mindlin;
mod stokes;

pub(crate) use contact::for_each_pair_force;
pub use contact::{
    Collision, ContactHistory, ContactLaw, ContactPair, ContactState, ContactStats, PairForce,
};
pub use dipole::DipoleForce;
pub use drag::Drag;
pub use hertz::{hertz_energy, hertz_force, Hertz};
pub use hertz_mindlin::HertzMindlin;
pub use stokes::{FluidVelocity, Stokes};

/// What a force field needs the system to prepare before it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct Requirements {
    /// Solved magnetic moments (the system re-solves them as its policy says).
    pub moments: bool,
    /// A contact neighbour list (pairs closer than the sum of radii plus a skin).
    pub contacts: bool,
}

impl Requirements {
    /// Nothing beyond positions, velocities and radii.
    pub const NONE: Self = Self {
        moments: false,
        contacts: false,
    };
    /// Solved moments.
    pub const MOMENTS: Self = Self {
        moments: true,
        contacts: false,
    };
    /// A contact neighbour list.
    pub const CONTACTS: Self = Self {
        moments: false,
        contacts: true,
    };
}

/// The state a force field sees. Particles are ordered magnetic first: indices
/// `0..n_magnetic()` are the magnetic particles, whose moments are `moments()`; indices
/// `0..n_mobile()` are integrated, the rest (wall particles, prescribed motion) are not.
#[derive(Debug)]
pub struct ForceContext<'a> {
    positions: &'a [DVec3],
    velocities: &'a [DVec3],
    angular_velocities: &'a [DVec3],
    inverse_masses: &'a [f64],
    radii: &'a [f64],
    moments: &'a [DVec3],
    sim_box: &'a SimBox,
    neighbours: Option<&'a NeighbourList>,
    time: f64,
    n_mobile: usize,
    field: Option<&'a mut dyn FieldOperator>,
}

impl<'a> ForceContext<'a> {
    /// A context for `positions` \[m\], `velocities` \[m/s\] and `radii` \[m\] (equal lengths)
    /// in an open box with no magnetic particles; add the rest with the `with_*` methods.
    /// Used by the system, and by tests of force fields written outside the crate.
    pub fn new(positions: &'a [DVec3], velocities: &'a [DVec3], radii: &'a [f64]) -> Self {
        const OPEN: SimBox = SimBox::OPEN;
        Self {
            positions,
            velocities,
            angular_velocities: &[],
            inverse_masses: &[],
            radii,
            moments: &[],
            sim_box: &OPEN,
            neighbours: None,
            time: 0.0,
            n_mobile: positions.len(),
            field: None,
        }
    }

    /// Sets the moments \[A m²\] of the first `moments.len()` (magnetic) particles and the
    /// field operator that sums their interactions.
    pub fn with_moments(mut self, moments: &'a [DVec3], field: &'a mut dyn FieldOperator) -> Self {
        self.moments = moments;
        self.field = Some(field);
        self
    }

    /// Sets the angular velocities [rad/s] of all particles (same length as the positions;
    /// without them every particle counts as not rotating).
    pub fn with_angular_velocities(mut self, angular_velocities: &'a [DVec3]) -> Self {
        self.angular_velocities = angular_velocities;
        self
    }

    /// Sets the inverse masses $1/m_i$ [1/kg] of all particles (same length as the
    /// positions, 0 for fixed ones); contact laws with a damping set by a restitution
    /// coefficient need them ([`ContactPair::reduced_mass`]).
    pub fn with_inverse_masses(mut self, inverse_masses: &'a [f64]) -> Self {
        self.inverse_masses = inverse_masses;
        self
    }

    /// Sets the box.
    pub fn with_box(mut self, sim_box: &'a SimBox) -> Self {
        self.sim_box = sim_box;
        self
    }

    /// Sets the contact neighbour list.
    pub fn with_neighbours(mut self, neighbours: &'a NeighbourList) -> Self {
        self.neighbours = Some(neighbours);
        self
    }

    /// Sets the number of mobile (integrated) particles; they come first.
    pub fn with_mobile(mut self, n_mobile: usize) -> Self {
        self.n_mobile = n_mobile.min(self.positions.len());
        self
    }

    /// Sets the simulation time \[s\].
    pub fn with_time(mut self, time: f64) -> Self {
        self.time = time;
        self
    }

    /// All particle positions \[m\].
    pub fn positions(&self) -> &'a [DVec3] {
        self.positions
    }
    /// All particle velocities \[m/s\].
    pub fn velocities(&self) -> &'a [DVec3] {
        self.velocities
    }
    /// Angular velocities [rad/s] of all particles (empty when not set).
    pub fn angular_velocities(&self) -> &'a [DVec3] {
        self.angular_velocities
    }
    /// Inverse masses [1/kg] of all particles, 0 for fixed ones (empty when not set).
    pub fn inverse_masses(&self) -> &'a [f64] {
        self.inverse_masses
    }
    /// All particle radii \[m\].
    pub fn radii(&self) -> &'a [f64] {
        self.radii
    }
    /// Number of magnetic particles (they come first).
    pub fn n_magnetic(&self) -> usize {
        self.moments.len()
    }
    /// Number of mobile (integrated) particles: indices `0..n_mobile()`; the rest are fixed
    /// or prescribed (wall particles).
    pub fn n_mobile(&self) -> usize {
        self.n_mobile
    }
    /// Moments \[A m²\] of the magnetic particles.
    pub fn moments(&self) -> &'a [DVec3] {
        self.moments
    }
    /// The simulation box.
    pub fn sim_box(&self) -> &'a SimBox {
        self.sim_box
    }
    /// The contact neighbour list, when some force field asked for one.
    pub fn neighbours(&self) -> Option<&'a NeighbourList> {
        self.neighbours
    }
    /// Simulation time \[s\].
    pub fn time(&self) -> f64 {
        self.time
    }
    /// The dipole-sum operator, when moments were set.
    pub fn field_operator(&mut self) -> Option<&mut (dyn FieldOperator + 'a)> {
        self.field.as_deref_mut()
    }
}

/// A force law of the user's (added with `SystemBuilder::force`). Implementable outside
/// the crate. Drags and contact laws have their own traits, [`Drag`] and [`ContactLaw`], so
/// that the integrators and the time-step check can use them.
pub trait ForceField: Debug + Send + Sync {
    /// Short name for reports and timings.
    fn name(&self) -> &'static str;

    /// What the system must prepare (moments, neighbour list) before calling this field.
    fn requirements(&self) -> Requirements {
        Requirements::NONE
    }

    /// Adds this law's force \[N\] on every particle to `forces` (length = all particles).
    fn add_forces(&mut self, ctx: &mut ForceContext<'_>, forces: &mut [DVec3]);

    /// The law's potential energy \[J\], where one exists (`None` for dissipative forces).
    /// A query: it takes `&self` (allocate any scratch it needs).
    fn energy(&self, _ctx: &mut ForceContext<'_>) -> Option<f64> {
        None
    }

    /// The force \[N\] with which this field presses two touching mobile particles of
    /// radius `radius` \[m\] together, at the applied field `b_applied` \[T\], if it does:
    /// the time-step check linearises the contacts at the largest such load (with the
    /// dipole slot's). Default `None`: the field does not load contacts.
    fn contact_load(&self, _radius: f64, _b_applied: glam::DVec3) -> Option<f64> {
        None
    }
}
