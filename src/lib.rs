//! # mrfluid
//!
//! Particle-based (Discrete Element Method) simulation of magnetorheological fluids:
//! micron-sized iron spheres in oil, modelled as point dipoles whose moments follow a
//! saturating single-particle law of their inner field and are found self-consistently
//! from the applied field plus the fields of all other particles. The crate implements
//! the model of *Magnetization models for particle-based simulations of
//! magnetorheological fluids* (equation numbers in these docs are the paper's).
//!
//! ## Quick start
//! ```
//! use mrfluid::{Material, Tanh, MU0};
//! // Carbonyl iron: mu0 Ms = 1.709 T, chi_mat = 5.7; a uniformly magnetized sphere.
//! let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
//! // An isolated sphere in mu0 H = 0.42 T is at 46.9 % of saturation (Eq. 10).
//! let m = iron.magnetization(0.42 / MU0) / iron.saturation();
//! assert!((m - 0.469293).abs() < 1e-6);
//! # Ok::<(), mrfluid::ParameterError>(())
//! ```
//!
//! ## Where things are
//! - [`magnetization`]: the single-particle laws (Eqs. 12-14) and [`Material`] (Eqs. 9-10, 17).
//! - [`System`] (built by [`SystemBuilder`]): the scene, the self-consistent moments
//!   (Eqs. 7-8, 10; [`solver`]), the observables (Eqs. 19-29), and DEM stepping (Eq. 1).
//! - [`force`]: the typed slots of a scene, [`DipoleForce`] (Eqs. 3-4), a [`ContactLaw`]
//!   ([`Hertz`], Eq. 6) and a [`Drag`] ([`Stokes`], Eq. 5), and [`ForceField`] for the
//!   user's own forces.
//! - [`field`]: the dipole sums behind one [`FieldOperator`] seam: [`DirectSum`] (SIMD,
//!   `rayon`) and [`FastMultipole`] for open samples; [`PeriodicSum`] for the magnetic
//!   boundaries of a gap ([`MagneticBoundary`]: laterally periodic with non-magnetic walls,
//!   the default in a periodic box, or between ideal iron poles; see `docs/boundaries.md`);
//!   [`FieldMethod`] chooses between them.
//! - [`scene`], [`geometry`], [`neighbour`], [`integrate`], [`io`]: suspensions, the box,
//!   cell lists, the [`Integrator`]s and time steps, XYZ/VTK/CSV output.
//! - [`progress`]: observers of long work (sweeps, the tangent solve, random placement)
//!   that report [`Progress`] and stop cleanly through `ControlFlow`.
//! - [`inverse`]: the material susceptibility from a measured fluid susceptibility.
//! - [`near_contact`]: the optional near-contact correction, pair couplings of close spheres
//!   from the exact two-sphere solution inside the self-consistent solve and the forces.
//! - [`two_sphere`]: the exact linear two-sphere problem (moments, force, energy at any gap),
//!   the reference for the point-dipole model near contact.
//! - [`analysis`]: structure measures that read a state (contacts, clusters, chains,
//!   gap-spanning clusters, radial and angular distributions).
//!
//! Examples: `paper` (every result of the paper into `out/`), `chain_formation`,
//! `speed_vs_error`, `custom_law`, `tree_accuracy`, `field_rates`.
//!
//! ## Units and conventions
//! SI throughout, plain `f64` and [`glam::DVec3`] (re-exported as [`mrfluid::glam`](glam)):
//! fields $H$, $M$ in [A/m], induction $B$ in \[T\], lengths in \[m\], moments in [A m²],
//! forces in \[N\], energies in \[J\]. $\mu_0 = 4\pi\cdot 10^{-7}$ T m/A as in the paper
//! ([`MU0`]). Pair vectors follow the paper: $\mathbf r_{ij} = \mathbf r_i - \mathbf r_j$.
//!
//! ## Feature flags
//! - `rayon`: parallel field sums, chosen with `SystemBuilder::threads` (off by default;
//!   results are bitwise identical to serial ones either way).
//! - `serde`: checkpoints as JSON files (`Checkpoint::write_json`,
//!   `Checkpoint::read_json`; `serde`, `serde_json`, glam's `serde`). Without it
//!   [`System::checkpoint`] and [`System::restore`] still restart a run in memory.
//!
//! ## MSRV
//! Rust 1.89 (the AVX-512 intrinsics of the direct field sum were stabilised in 1.89).

#![doc(test(attr(deny(warnings))))]

pub use glam;

pub mod analysis;
pub mod consts;
pub mod dipole;
pub mod error;
pub mod field;
pub mod force;
pub mod geometry;
pub mod integrate;
pub mod inverse;
pub mod io;
pub mod magnetization;
pub mod near_contact;
pub mod neighbour;
pub mod progress;
pub mod rng;
pub mod scene;
pub mod shear;
pub mod solver;
pub mod stress;
pub mod system;
pub mod two_sphere;
mod validate;

pub use analysis::{
    AlignedContacts, AnalysisError, AngularDistribution, Chain, Cluster, ClusterReport, Contact,
    ContactKind, ContactRule, Contacts, Linkage, Members, Rdf, Snapshot, StructureSummary,
};
pub use consts::MU0;
pub use error::{ParameterError, SceneError};
pub use field::periodic::{MagneticBoundary, PeriodicSum, Periodicity};
pub use field::tree::{FastMultipole, TreeStats};
pub use field::{DirectSum, FieldOperator};
pub use force::{
    ContactLaw, DipoleForce, Drag, FluidVelocity, ForceContext, ForceField, Hertz, HertzMindlin,
    Requirements, Stokes,
};
pub use geometry::SimBox;
pub use integrate::StepError;
pub use integrate::{Integrator, Overdamped, TimeStep, VelocityVerlet};
pub use io::{read_xyz, write_vtk, write_xyz, CsvWriter, Frame, XyzFrame};
pub use magnetization::{
    Eq10Solution, FrohlichKennelly, Langevin, MagnetizationModel, Material, Tanh,
};
pub use progress::{Outcome, Progress};
pub use scene::random_suspension;
pub use solver::SolveError;
pub use solver::{Anderson, Picard, SelfConsistentSolver, SolveReport, StopReason};
pub use stress::{PartialStress, StressReport};
#[cfg(feature = "serde")]
pub use system::CheckpointError;
pub use system::{
    BuildError, Checkpoint, ContactSummary, CurveRow, FarFieldFit, FieldMethod, MagnetizationRow,
    MomentPolicy, RestoreError, RunParameters, StepReport, SweepError, System, SystemBuilder,
    VolumeSource, WallReport, Walls,
};

/// What nearly every program uses, in one import: `use mrfluid::prelude::*;`.
///
/// ```
/// use mrfluid::prelude::*;
/// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
/// let mut sys = System::builder()
///     .magnetic_particles(&[DVec3::ZERO], 0.5e-6, iron)
///     .applied_field(DVec3::new(0.0, 0.0, 0.1))
///     .fluid_volume(1e-17) // an open box has no volume of its own [m^3]
///     .build()?;
/// sys.solve_moments()?;
/// assert!(sys.moments()[0].z > 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub mod prelude {
    pub use crate::glam::DVec3;
    pub use crate::progress::{Outcome, Progress};
    pub use crate::{
        random_suspension, read_xyz, write_xyz, BuildError, Checkpoint, DipoleForce, FieldMethod,
        FluidVelocity, FrohlichKennelly, Hertz, Langevin, MagneticBoundary, MagnetizationModel,
        Material, Overdamped, RestoreError, RunParameters, SimBox, SolveError, StepError, Stokes,
        System, Tanh, TimeStep, VelocityVerlet, MU0,
    };
}

/// The README's code examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
