use std::sync::{Arc, Mutex};

use glam::DVec3;

use super::params::RunParameters;
use super::parts::{Models, Scratch, State};
use super::{System, VolumeSource};
use crate::consts::{sphere_volume, IRON_DENSITY};
use crate::error::{sci, ParameterError};
use crate::field::periodic::{MagneticBoundary, PeriodicSum, Periodicity};
use crate::field::{DirectSum, FieldOperator};
use crate::force::{ContactLaw, DipoleForce, Drag, ForceField};
use crate::geometry::SimBox;
use crate::integrate::{Integrator, Overdamped, VelocityVerlet};
use crate::magnetization::Material;
use crate::near_contact::{NearContact, NearContactError};
use crate::neighbour::NeighbourList;
use crate::solver::SelfConsistentSolver;

/// Builds a [`System`], validating everything at [`build`](Self::build).
///
/// Particles are stored magnetic first (in the order of the `magnetic_particles` calls),
/// then non-magnetic mobile ones, then the wall particles; indices in queries follow that
/// order.
///
/// Three kinds of settings: the scene (particles, field, box, walls), the models (the
/// force slots [`dipoles`](Self::dipoles), [`contacts`](Self::contacts),
/// [`drag`](Self::drag) and user [`force`](Self::force)s, the integrator, solver and field
/// method), and the run control, one [`RunParameters`] value.
///
/// ```
/// use mrfluid::{glam::DVec3, DipoleForce, Hertz, Material, Stokes, System, Tanh, MU0};
/// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
/// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1.2e-6)];
/// let system = System::builder()
///     .magnetic_particles(&pos, 0.5e-6, iron)
///     .fluid_volume(1e-15)
///     .applied_field(DVec3::new(0.0, 0.0, 0.1))
///     .dipoles(DipoleForce::new())
///     .contacts(Hertz::new(1e7, 0.3)?)
///     .drag(Stokes::new(0.1)?)
///     .build()?;
/// // with a drag the default integrator is overdamped, and the step is checked
/// assert_eq!(system.integrator().name(), "overdamped");
/// assert!(system.time_step().is_some());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// Not `Clone`: the slots and the field operator are trait objects.
#[derive(Debug)]
#[must_use = "a builder does nothing until `.build()`"]
pub struct SystemBuilder {
    magnetic: Vec<(Vec<DVec3>, f64, Material)>,
    non_magnetic: Vec<(Vec<DVec3>, f64)>,
    b_applied: DVec3,
    fluid_volume: Option<f64>,
    dipoles: Option<DipoleForce>,
    contacts: Option<Arc<dyn ContactLaw>>,
    drag: Option<Box<dyn Drag>>,
    forces: Vec<Box<dyn ForceField>>,
    solver: SelfConsistentSolver,
    field: Option<Box<dyn FieldOperator>>,
    field_method: FieldMethod,
    threads: usize,
    magnetic_boundary: Option<MagneticBoundary>,
    allow_overlap: f64,
    sim_box: SimBox,
    walls: Option<(f64, f64)>,
    wall_velocities: (DVec3, DVec3),
    density: f64,
    integrator: Option<Box<dyn Integrator>>,
    run: RunParameters,
    initial_velocities: Option<Vec<DVec3>>,
    near_contact: Option<NearContact>,
}

impl Default for SystemBuilder {
    fn default() -> Self {
        Self {
            magnetic: Vec::new(),
            non_magnetic: Vec::new(),
            b_applied: DVec3::ZERO,
            fluid_volume: None,
            dipoles: None,
            contacts: None,
            drag: None,
            forces: Vec::new(),
            solver: SelfConsistentSolver::default(),
            field: None,
            field_method: FieldMethod::default(),
            threads: if cfg!(feature = "rayon") { 0 } else { 1 },
            magnetic_boundary: None,
            allow_overlap: 0.0,
            sim_box: SimBox::open(),
            walls: None,
            wall_velocities: (DVec3::ZERO, DVec3::ZERO),
            density: IRON_DENSITY,
            integrator: None,
            run: RunParameters::default(),
            initial_velocities: None,
            near_contact: None,
        }
    }
}

/// How the system sums dipole fields and forces (see [`crate::field`]).
///
/// The direct sum is exact to rounding and costs $O(N^2)$; the fast multipole method
/// ([`crate::FastMultipole`]) costs $O(N)$ at a requested relative field error. Measured on
/// this crate's reference machine (see `docs/performance.md`), the fast method at
/// $10^{-7}$ overtakes the AVX-512 direct sum near $N = 1.5\cdot10^4$ particles, at
/// $10^{-5}$ near $8\cdot10^3$.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum FieldMethod {
    /// The direct sum below [`FieldMethod::crossover`] magnetic particles, the fast
    /// multipole method at relative field error `accuracy` above it (default, with
    /// `accuracy` = 1e-7).
    Auto {
        /// Requested relative field error of the fast method.
        accuracy: f64,
    },
    /// Always the direct sum ([`DirectSum::new`], vectorised).
    Direct,
    /// Always the fast multipole method at relative field error `accuracy`.
    Fast {
        /// Requested relative field error.
        accuracy: f64,
    },
}

impl Default for FieldMethod {
    fn default() -> Self {
        Self::Auto { accuracy: 1e-7 }
    }
}

impl FieldMethod {
    /// The particle count above which [`FieldMethod::Auto`] picks the fast method for a
    /// requested `accuracy`: $2\cdot10^4$ at $10^{-7}$ and tighter, $10^4$ down to
    /// $10^{-6}$, $5\cdot10^3$ for looser accuracies.
    pub fn crossover(accuracy: f64) -> usize {
        if accuracy >= 1e-4 {
            5_000
        } else if accuracy >= 1e-6 {
            10_000
        } else {
            20_000
        }
    }

    /// The operator for `n_magnetic` magnetic particles, on `threads` threads (see
    /// [`SystemBuilder::threads`]; ignored without the `rayon` feature).
    fn operator(
        self,
        n_magnetic: usize,
        threads: usize,
        periodicity: Option<Periodicity>,
    ) -> Result<Box<dyn FieldOperator>, ParameterError> {
        // 0: every thread of the current rayon pool, fixed at build time
        #[cfg(feature = "rayon")]
        let threads = if threads == 0 {
            rayon::current_num_threads()
        } else {
            threads
        };
        if let Some(geometry) = periodicity {
            // Periodic boundaries: the exact Ewald reference for `Direct`, the particle-mesh
            // Ewald sum at the requested accuracy otherwise.
            let op = match self {
                Self::Direct => PeriodicSum::reference(geometry)?,
                Self::Fast { accuracy } | Self::Auto { accuracy } => {
                    PeriodicSum::new(geometry, accuracy)?
                }
            };
            op.plan(n_magnetic)?;
            #[cfg(feature = "rayon")]
            let op = op.with_threads(threads);
            return Ok(Box::new(op));
        }
        let direct = || {
            let op = DirectSum::new();
            #[cfg(feature = "rayon")]
            let op = op.with_threads(threads);
            Box::new(op)
        };
        let fast = |accuracy| {
            let op = crate::FastMultipole::new(accuracy)?;
            #[cfg(feature = "rayon")]
            let op = op.with_threads(threads);
            Ok::<_, ParameterError>(Box::new(op))
        };
        #[cfg(not(feature = "rayon"))]
        let _ = threads;
        Ok(match self {
            Self::Direct => direct(),
            Self::Fast { accuracy } => fast(accuracy)?,
            Self::Auto { accuracy } => {
                // Validate the accuracy even when the direct sum is chosen.
                let fast = fast(accuracy)?;
                if n_magnetic > Self::crossover(accuracy) {
                    fast
                } else {
                    direct()
                }
            }
        })
    }
}

/// Overlap below this fraction of the smaller radius is rounding, not overlap.
pub(super) const TOUCH_TOLERANCE: f64 = 1e-9;

impl SystemBuilder {
    /// An empty scene: no particles, zero applied field, no forces, the default solver
    /// ([`crate::solver::Anderson`]), the default field method ([`FieldMethod::Auto`]) and
    /// the default [`RunParameters`].
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds magnetic spheres of one species: centres `positions` \[m\], radius `radius` \[m\],
    /// material `material`. Call again for further species.
    pub fn magnetic_particles(
        mut self,
        positions: &[DVec3],
        radius: f64,
        material: Material,
    ) -> Self {
        self.magnetic.push((positions.to_vec(), radius, material));
        self
    }

    /// Adds non-magnetic spheres (they never enter magnetic sums): centres \[m\], radius \[m\].
    pub fn non_magnetic_particles(mut self, positions: &[DVec3], radius: f64) -> Self {
        self.non_magnetic.push((positions.to_vec(), radius));
        self
    }

    /// The applied field $\mathbf B_\mathrm{applied} = \mu_0\mathbf H_\mathrm{applied}$ \[T\].
    pub fn applied_field(mut self, b_applied: DVec3) -> Self {
        self.b_applied = b_applied;
        self
    }

    /// The fluid volume $V_\mathrm{MRF}$ \[m³\] that Eq. 25 divides by
    /// ($\mathbf M_\mathrm{MRF} = \sum_i \mathbf m_i / V_\mathrm{MRF}$, and
    /// $\mu_{r,\mathrm{dif}} - 1$ likewise).
    ///
    /// Default: the volume of the box, $L_x L_y (z_\mathrm{hi} - z_\mathrm{lo})$, for a box
    /// that has one (a gap between walls that is periodic in x and y, a fully periodic box).
    /// An open box has no volume, so a system with magnetic particles in an open box needs
    /// this call: [`build`](Self::build) fails with [`BuildError::FluidVolumeRequired`]
    /// otherwise. There is no guessed default, because every guess biases the result: the
    /// spheres' bounding box made $M_\mathrm{MRF}$ of a simple cubic cube 13.6 % too low. For
    /// a sample of $N$ spheres of volume $V_p$ at volume fraction $\phi$ give
    /// $N V_p/\phi$. [`System::volume_source`] says which volume a system uses.
    pub fn fluid_volume(mut self, volume: f64) -> Self {
        self.fluid_volume = Some(volume);
        self
    }

    /// The dipole interaction (Eqs. 3-4) between the magnetic particles, summed by the
    /// field method. None by default: a static magnetization study needs no forces. Its
    /// force scale at the applied field enters the time-step check.
    pub fn dipoles(mut self, dipoles: DipoleForce) -> Self {
        self.dipoles = Some(dipoles);
        self
    }

    /// The contact law between all spheres, wall particles included (e.g. [`crate::Hertz`];
    /// any [`ContactLaw`]). Its stiffness and collision time enter the time-step check.
    pub fn contacts(mut self, law: impl ContactLaw + 'static) -> Self {
        self.contacts = Some(Arc::new(law));
        self
    }

    /// The drag of the carrier fluid on the mobile particles (e.g. [`crate::Stokes`]; any
    /// [`Drag`]): a force under [`VelocityVerlet`], the mobility of [`Overdamped`]. Its
    /// drag coefficient enters the time-step check.
    pub fn drag(mut self, drag: impl Drag + 'static) -> Self {
        self.drag = Some(Box::new(drag));
        self
    }

    /// Adds a force field of the user's. Evaluated after the slots, in the order added.
    pub fn force<F: ForceField + 'static>(mut self, force: F) -> Self {
        self.forces.push(Box::new(force));
        self
    }

    /// Two walls, each a dense flat square layer of fixed non-magnetic spheres of radius
    /// `radius` \[m\] at centre spacing `spacing` \[m\] (at most `2 radius`), centred on the
    /// planes `z_lo` and `z_hi` of the slab box (paper Sec. 2). Needs a
    /// [`SimBox::slab`] box.
    pub fn walls(mut self, spacing: f64, radius: f64) -> Self {
        self.walls = Some((spacing, radius));
        self
    }

    /// Prescribed velocities [m/s] of the lower and the upper wall (default at rest); e.g.
    /// an upper wall moving along x shears the fluid as in a clutch.
    pub fn wall_velocities(mut self, lower: DVec3, upper: DVec3) -> Self {
        self.wall_velocities = (lower, upper);
        self
    }

    /// Initial velocities [m/s] of the mobile particles, in particle order (magnetic
    /// first); default zero. Checked at build: one per mobile particle, finite.
    pub fn initial_velocities(mut self, velocities: &[DVec3]) -> Self {
        self.initial_velocities = Some(velocities.to_vec());
        self
    }

    /// Particle density [kg/m³] for the masses of Eq. 1 (default iron, 7874).
    pub fn density(mut self, density: f64) -> Self {
        self.density = density;
        self
    }

    /// The integrator (any [`Integrator`]). Default: [`Overdamped`] when the scene has a
    /// [`drag`](Self::drag), [`VelocityVerlet`] otherwise.
    pub fn integrator(mut self, integrator: impl Integrator + 'static) -> Self {
        self.integrator = Some(Box::new(integrator));
        self
    }

    /// The run control of dynamics: moment policy and predictor, overlap limit, observer
    /// period, neighbour skin, time-step check (default [`RunParameters::default`]).
    pub fn run_parameters(mut self, run: RunParameters) -> Self {
        self.run = run;
        self
    }

    /// The self-consistent solver (default: Anderson mixing).
    pub fn solver(mut self, solver: impl Into<SelfConsistentSolver>) -> Self {
        self.solver = solver.into();
        self
    }

    /// How dipole sums are computed (default [`FieldMethod::Auto`] at accuracy 1e-7: the
    /// direct sum up to 2e4 magnetic particles, the fast multipole method above).
    pub fn field_method(mut self, method: FieldMethod) -> Self {
        self.field_method = method;
        self
    }

    /// Threads for the built-in dipole sums chosen by [`field_method`](Self::field_method)
    /// (feature `rayon`; default 0 = every thread of the current rayon pool at build time,
    /// which is the machine's cores unless you installed another pool; 1 = serial): the direct
    /// sum splits its targets ([`DirectSum::with_threads`]), the fast multipole method runs
    /// its far and near fields side by side ([`crate::FastMultipole::with_threads`]). Results
    /// are bitwise identical to serial ones either way. Not applied to an operator given by
    /// [`field_operator`](Self::field_operator).
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, Material, System, Tanh, consts::MU0};
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.5e-6)];
    /// let build = |threads| {
    ///     System::builder()
    ///         .magnetic_particles(&pos, 1e-6, iron.clone())
    ///         .fluid_volume(1e-15)
    ///         .applied_field(DVec3::new(0.0, 0.0, 0.1))
    ///         .threads(threads)
    ///         .build()
    /// };
    /// let (mut serial, mut parallel) = (build(1)?, build(2)?);
    /// serial.solve_moments()?;
    /// parallel.solve_moments()?;
    /// assert_eq!(serial.moments(), parallel.moments());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[cfg(feature = "rayon")]
    pub fn threads(mut self, threads: usize) -> Self {
        self.threads = threads;
        self
    }

    /// A dipole-sum operator of your own (overrides [`field_method`](Self::field_method)),
    /// e.g. `DirectSum::new().with_threads(2)` or `DirectSum::scalar()`.
    pub fn field_operator<F: FieldOperator + 'static>(mut self, op: F) -> Self {
        self.field = Some(Box::new(op));
        self
    }

    /// Switches on the near-contact correction ([`crate::near_contact`]; off by default):
    /// close pairs of magnetic spheres couple through the exact linear two-sphere tensor
    /// instead of the point-dipole one, in the moments, the tangent problem and the forces.
    /// Applied around the field method's operator or the one given by
    /// [`field_operator`](Self::field_operator). [`build`](Self::build) fails with
    /// [`BuildError::NearContact`] if the magnetic particles differ in radius or particle
    /// susceptibility, if the law's initial susceptibility is zero, or if the particle
    /// susceptibility has no equivalent linear sphere ($\chi_p \ge 3$, only with
    /// $\alpha > -1/3$). Builds (or reuses) the coupling table: 0.23 s of CPU at iron's
    /// $\chi = 5.7$ on first use.
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, near_contact::NearContact, Material, System, Tanh, MU0};
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1.0e-6)]; // touching, R = 0.5 um
    /// let build = |nc: Option<NearContact>| {
    ///     let b = System::builder()
    ///         .magnetic_particles(&pos, 0.5e-6, iron.clone())
    ///         .fluid_volume(1e-16)
    ///         .applied_field(DVec3::new(0.0, 0.0, 1e-4));
    ///     match nc { Some(nc) => b.near_contact(nc), None => b }.build()
    /// };
    /// let (mut plain, mut corrected) = (build(None)?, build(Some(NearContact::new(1.0)?))?);
    /// plain.solve_moments()?;
    /// corrected.solve_moments()?;
    /// // touching spheres along the field: exact enhancement 1.268 against 1.196 for dipoles
    /// let ratio = corrected.moments()[0].z / plain.moments()[0].z;
    /// assert!((ratio - 1.26836 / 1.19584).abs() < 1e-4);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn near_contact(mut self, correction: NearContact) -> Self {
        self.near_contact = Some(correction);
        self
    }

    /// The magnetic boundary of the dipole sums (see [`crate::field::periodic`]). Default:
    /// [`MagneticBoundary::Slab`] (laterally periodic, non-magnetic walls) for a periodic box
    /// ([`SimBox::slab`]), [`MagneticBoundary::Open`] otherwise. Choose
    /// [`MagneticBoundary::Poles`] for the iron poles of a clutch or rheometer (the applied
    /// field is then $\mu_0 H_\mathrm{gap}$), or [`MagneticBoundary::Open`] for a finite
    /// sample in a periodic box (the magnetic sums then ignore the periodicity).
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, MagneticBoundary, Material, SimBox, System, Tanh, MU0};
    /// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    /// let system = System::builder()
    ///     .sim_box(SimBox::slab(4e-6, 4e-6, 0.0, 2e-6)?)
    ///     .magnetic_particles(&[DVec3::new(2e-6, 2e-6, 1e-6)], 0.5e-6, iron)
    ///     .magnetic_boundary(MagneticBoundary::Poles)
    ///     .build()?;
    /// assert_eq!(system.magnetic_boundary(), MagneticBoundary::Poles);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn magnetic_boundary(mut self, boundary: MagneticBoundary) -> Self {
        self.magnetic_boundary = Some(boundary);
        self
    }

    /// The simulation box (default: open, no walls).
    pub fn sim_box(mut self, sim_box: SimBox) -> Self {
        self.sim_box = sim_box;
        self
    }

    /// Accepts magnetic particles that overlap each other, and particles that overlap wall
    /// spheres, by up to `fraction` of the smaller radius (default 0: touching is fine,
    /// overlap is an error; non-magnetic particles may overlap each other freely). Use it to restart from a relaxed DEM state, where Hertz contacts leave small
    /// overlaps; coincident centres are always rejected.
    pub fn allow_overlap(mut self, fraction: f64) -> Self {
        self.allow_overlap = fraction;
        self
    }

    /// Validates the scene and builds the system.
    ///
    /// # Errors
    /// [`BuildError::Parameter`] for a non-positive radius or fluid volume, a non-finite
    /// field or an overlap fraction outside `[0, 1)`; [`BuildError::NonFinitePosition`];
    /// [`BuildError::Overlap`] naming the first overlapping (or coincident) pair of magnetic
    /// particles, by minimum image across periodic faces; [`BuildError::WallOverlap`] for a
    /// particle that overlaps a wall sphere.
    pub fn build(self) -> Result<System, BuildError> {
        let b = self.b_applied;
        if !b.is_finite() {
            let bad = [b.x, b.y, b.z]
                .into_iter()
                .find(|v| !v.is_finite())
                .unwrap_or(f64::NAN);
            return Err(ParameterError::NotFinite {
                name: "applied field B_applied [T]",
                value: bad,
            }
            .into());
        }
        if !(self.allow_overlap >= 0.0 && self.allow_overlap < 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "allow_overlap (fraction of the smaller radius)",
                value: self.allow_overlap,
                range: "[0, 1)",
            }
            .into());
        }
        let mut positions = Vec::new();
        let mut radii = Vec::new();
        let mut volumes = Vec::new();
        let mut species = Vec::new();
        let mut materials = Vec::new();
        for (s, (pos, r, mat)) in self.magnetic.into_iter().enumerate() {
            check_radius(r)?;
            materials.push(mat);
            for p in pos {
                positions.push(p);
                radii.push(r);
                volumes.push(sphere_volume(r));
                species.push(s as u32);
            }
        }
        let n_magnetic = positions.len();
        for (pos, r) in self.non_magnetic {
            check_radius(r)?;
            for p in pos {
                positions.push(p);
                radii.push(r);
            }
        }
        let n_mobile = positions.len();
        let mut lower_wall = n_mobile..n_mobile;
        let mut upper_wall = n_mobile..n_mobile;
        if let Some((spacing, radius)) = self.walls {
            if !self.sim_box.has_walls() {
                return Err(BuildError::Inconsistent {
                    reason: "walls need a slab box: set .sim_box(SimBox::slab(..))",
                });
            }
            let l = self.sim_box.lengths();
            for (z, range) in [
                (self.sim_box.z_lo(), &mut lower_wall),
                (self.sim_box.z_hi(), &mut upper_wall),
            ] {
                let layer = crate::scene::wall_layer(l.x, l.y, z, spacing, radius).map_err(
                    |e| match e {
                        crate::error::SceneError::Parameter(p) => BuildError::Parameter(p),
                        _ => BuildError::Inconsistent {
                            reason: "the wall layer could not be generated (too many particles?)",
                        },
                    },
                )?;
                let start = positions.len();
                for p in layer {
                    positions.push(p);
                    radii.push(radius);
                }
                *range = start..positions.len();
            }
        }
        for (index, p) in positions.iter().enumerate() {
            if !p.is_finite() {
                return Err(BuildError::NonFinitePosition {
                    index,
                    x: p.x,
                    y: p.y,
                    z: p.z,
                });
            }
        }
        let allowed = self.allow_overlap.max(TOUCH_TOLERANCE);
        // magnetic pairs and mobile-wall pairs (a wall layer may be denser than touching)
        if let Some(found) = find_overlap(
            &positions,
            &radii,
            n_magnetic,
            n_mobile,
            allowed,
            &self.sim_box,
        ) {
            return Err(BuildError::overlap(
                &positions,
                &radii,
                found,
                n_mobile,
                &lower_wall,
                &self.sim_box,
                self.allow_overlap,
            ));
        }
        let (fluid_volume, volume_source) = match self.fluid_volume {
            Some(v) => {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(ParameterError::NotPositive {
                        name: "fluid volume V_MRF [m^3]",
                        value: v,
                    }
                    .into());
                }
                (v, VolumeSource::Given)
            }
            None => box_volume(&self.sim_box, n_magnetic)?,
        };
        check_in_box(&positions[..n_mobile], &self.sim_box)?;
        let magnetic_boundary = self.magnetic_boundary.unwrap_or(
            if self.sim_box.is_periodic_xy() && self.sim_box.has_walls() {
                MagneticBoundary::Slab
            } else {
                MagneticBoundary::Open
            },
        );
        let periodicity = Periodicity::for_box(&self.sim_box, magnetic_boundary)?;
        if periodicity.is_some() {
            let gap = self.sim_box.z_hi() - self.sim_box.z_lo();
            let r_max = radii[..n_magnetic].iter().cloned().fold(0.0, f64::max);
            if gap < 2.0 * r_max {
                return Err(BuildError::Parameter(ParameterError::OutOfRange {
                    name: "gap z_hi - z_lo [m] of a periodic magnetic boundary",
                    value: gap,
                    range: "at least one particle diameter: widen the gap or use smaller particles",
                }));
            }
        }
        if !(self.density > 0.0 && self.density.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "density [kg/m^3]",
                value: self.density,
            }
            .into());
        }
        self.run.validate()?;
        let integrator: Box<dyn Integrator> = match self.integrator {
            Some(i) => i,
            None if self.drag.is_some() => Box::new(Overdamped::new()),
            None => Box::new(VelocityVerlet::new()),
        };
        if integrator.is_overdamped() && self.drag.is_none() {
            return Err(BuildError::Inconsistent {
                reason: "the overdamped integrator needs a drag: add .drag(Stokes::new(eta)?)",
            });
        }
        let rigid = integrator.rigid_contacts().is_some();
        if rigid && !integrator.is_overdamped() {
            return Err(BuildError::Inconsistent {
                reason: "rigid contacts are a projection of the overdamped scheme: the \
                         integrator must be overdamped",
            });
        }
        if rigid && self.contacts.as_ref().is_some_and(|law| law.tangential()) {
            return Err(BuildError::Inconsistent {
                reason: "rigid contacts have no tangential force (no friction, no rolling \
                         resistance): drop the tangential contact law, or use the soft \
                         Overdamped::new() with it",
            });
        }
        if integrator.rigid_contacts().is_some_and(|r| r.box_walls()) {
            if !self.sim_box.has_walls() {
                return Err(BuildError::Inconsistent {
                    reason: "rigid box walls (RigidContacts::with_box_walls(true)) need a box \
                             with walls: give .sim_box(SimBox::slab(..)), or drop \
                             with_box_walls",
                });
            }
            let gap = self.sim_box.z_hi() - self.sim_box.z_lo();
            let r_max = radii[..n_mobile].iter().cloned().fold(0.0, f64::max);
            if gap < 2.0 * r_max {
                return Err(BuildError::Parameter(ParameterError::OutOfRange {
                    name: "gap z_hi - z_lo [m] between rigid box walls",
                    value: gap,
                    range: "at least the largest mobile sphere's diameter: widen the gap or \
                            use smaller particles",
                }));
            }
        }
        let needs_contacts = rigid
            || self.contacts.is_some()
            || self.forces.iter().any(|f| f.requirements().contacts);
        let needs_moments =
            self.dipoles.is_some() || self.forces.iter().any(|f| f.requirements().moments);
        let r_max = radii.iter().cloned().fold(0.0, f64::max);
        let neighbours = if needs_contacts {
            // A law that reaches beyond touching widens the list by its excess.
            let reach = match &self.contacts {
                Some(law) => (law.cutoff(r_max, r_max) - 2.0 * r_max).max(0.0),
                None => 0.0,
            };
            let skin = self.run.neighbour_skin.unwrap_or(0.3 * r_max) + reach;
            let mut list = NeighbourList::new(skin)?;
            list.rebuild(&positions, &radii, n_mobile, &self.sim_box);
            Some(list)
        } else {
            None
        };
        let inv_mass: Vec<f64> = radii[..n_mobile]
            .iter()
            .map(|r| 1.0 / (self.density * sphere_volume(*r)))
            .collect();
        let drag_coefficient: Vec<f64> = match &self.drag {
            Some(d) => radii[..n_mobile]
                .iter()
                .map(|r| d.drag_coefficient(*r))
                .collect(),
            None => Vec::new(),
        };
        if let Some(&gamma) = drag_coefficient
            .iter()
            .find(|g| !(**g > 0.0 && g.is_finite()))
        {
            return Err(ParameterError::NotPositive {
                name: "drag coefficient [kg/s] of the drag law",
                value: gamma,
            }
            .into());
        }
        let rotational_drag_coefficient = match &self.drag {
            Some(d) => super::control::rotational_drag(&**d, &radii[..n_mobile])?,
            None => Vec::new(),
        };
        let inv_inertia: Vec<f64> = inv_mass
            .iter()
            .zip(&radii[..n_mobile])
            .map(|(w, r)| 2.5 * w / (r * r))
            .collect();
        let mut inv_mass_all = inv_mass.clone();
        inv_mass_all.resize(radii.len(), 0.0);
        let n_fixed = positions.len() - n_mobile;
        let mut prescribed = vec![DVec3::ZERO; n_fixed];
        for i in lower_wall.clone() {
            prescribed[i - n_mobile] = self.wall_velocities.0;
        }
        for i in upper_wall.clone() {
            prescribed[i - n_mobile] = self.wall_velocities.1;
        }
        let n = positions.len();
        let mut velocities = vec![DVec3::ZERO; n];
        velocities[n_mobile..].copy_from_slice(&prescribed);
        if let Some(v0) = &self.initial_velocities {
            if v0.len() != n_mobile {
                return Err(BuildError::Inconsistent {
                    reason: "initial_velocities needs exactly one velocity per mobile particle",
                });
            }
            if let Some(bad) = v0.iter().find(|v| !v.is_finite()) {
                return Err(ParameterError::NotFinite {
                    name: "initial velocity [m/s]",
                    value: bad.x + bad.y + bad.z,
                }
                .into());
            }
            velocities[..n_mobile].copy_from_slice(v0);
        }
        let field_op = match self.field {
            Some(op) => op,
            None => self
                .field_method
                .operator(n_magnetic, self.threads, periodicity)?,
        };
        let mut contact_load_factor = 1.0f64;
        let field_op = match (self.near_contact, n_magnetic) {
            (Some(nc), n) if n > 0 => {
                let (r0, chi0) = (radii[0], materials[species[0] as usize].chi_part());
                for i in 1..n {
                    let (r, chi) = (radii[i], materials[species[i] as usize].chi_part());
                    if r != r0 || chi != chi0 {
                        return Err(NearContactError::MixedSpecies {
                            radius_1: r0,
                            chi_1: chi0,
                            radius_2: r,
                            chi_2: chi,
                        }
                        .into());
                    }
                }
                // the correction is local: pairs by minimum image when the sums are periodic
                let images = if periodicity.is_some() {
                    self.sim_box
                } else {
                    SimBox::open()
                };
                let sum = nc.wrap(field_op, r0, chi0, images)?;
                contact_load_factor = sum.table().contact_force_ratio().max(1.0);
                // between ideal poles a sphere near a pole couples to its mirror image
                match magnetic_boundary {
                    MagneticBoundary::Poles => {
                        Box::new(sum.with_ideal_poles(self.sim_box.z_lo(), self.sim_box.z_hi())?)
                    }
                    _ => Box::new(sum),
                }
            }
            _ => field_op,
        };
        let models = Models {
            radii,
            n_magnetic,
            n_mobile,
            volumes,
            species,
            materials,
            b_applied: b,
            fluid_volume,
            volume_source,
            magnetic_boundary,
            periodicity,
            field_accuracy: match self.field_method {
                FieldMethod::Direct => None,
                FieldMethod::Auto { accuracy } | FieldMethod::Fast { accuracy } => Some(accuracy),
            },
            sim_box: self.sim_box,
            dipoles: self.dipoles,
            contacts: self.contacts,
            drag: self.drag,
            user_forces: self.forces,
            needs_moments,
            solver: self.solver,
            field_op: Mutex::new(field_op),
            integrator,
            inv_mass,
            drag_coefficient,
            inv_inertia,
            inv_mass_all,
            rotational_drag_coefficient,
            prescribed,
            lower_wall,
            upper_wall,
            density: self.density,
            allow_overlap: self.allow_overlap,
            contact_load_factor,
        };
        let time_step = if self.run.check_time_step {
            models.time_step()
        } else {
            None
        };
        let scratch = Scratch {
            constraint_forces: if rigid {
                vec![DVec3::ZERO; n]
            } else {
                Vec::new()
            },
            drift_forces: if rigid {
                vec![DVec3::ZERO; n_mobile]
            } else {
                Vec::new()
            },
            mobility: if rigid {
                models.drag_coefficient.iter().map(|g| 1.0 / g).collect()
            } else {
                Vec::new()
            },
            fluid_velocity: vec![DVec3::ZERO; n_mobile],
            fluid_angular_velocity: vec![DVec3::ZERO; n_mobile],
            neighbours,
            time_step,
            time_step_field: b,
            ..Default::default()
        };
        let state = State {
            velocities,
            angular_velocities: vec![DVec3::ZERO; n],
            forces: vec![DVec3::ZERO; n],
            torques: vec![DVec3::ZERO; n],
            moments: vec![DVec3::ZERO; n_magnetic],
            dipolar_fields: vec![DVec3::ZERO; n_magnetic],
            positions,
            ..Default::default()
        };
        Ok(System {
            state,
            models,
            params: self.run,
            scratch,
        })
    }
}

fn check_radius(r: f64) -> Result<(), ParameterError> {
    if r > 0.0 && r.is_finite() {
        Ok(())
    } else {
        Err(ParameterError::NotPositive {
            name: "particle radius [m]",
            value: r,
        })
    }
}

/// The fluid volume when none is given: the box's (between the walls, times the lateral
/// periods); an open box has none, which is an error if there are magnetic particles and
/// an unbounded volume (so that $\mathbf M_\mathrm{MRF} = 0$) if there are none.
fn box_volume(sim_box: &SimBox, n_magnetic: usize) -> Result<(f64, VolumeSource), BuildError> {
    let v = (sim_box.hi() - sim_box.lo()).element_product();
    if v.is_finite() && v > 0.0 {
        Ok((v, VolumeSource::Box))
    } else if n_magnetic == 0 {
        Ok((f64::INFINITY, VolumeSource::Unbounded))
    } else {
        Err(BuildError::FluidVolumeRequired { n_magnetic })
    }
}

/// First pair (lowest `i`, then lowest `j`) whose overlap exceeds `allowed` times the
/// smaller radius, or whose centres coincide, from the crate's cell list
/// ([`NeighbourList`] with no skin, distances by minimum image), $O(N)$ for bounded radius
/// ratios. Tested: pairs of two magnetic particles (`..n_magnetic`, where the point-dipole
/// model fails) and pairs of a mobile particle with a wall sphere (`n_mobile..`, a scene
/// that does not fit its walls); pairs of two non-magnetic or two wall spheres are not.
pub(super) fn find_overlap(
    positions: &[DVec3],
    radii: &[f64],
    n_magnetic: usize,
    n_mobile: usize,
    allowed: f64,
    sim_box: &SimBox,
) -> Option<(usize, usize, f64)> {
    if positions.len() < 2 {
        return None;
    }
    // Distances by minimum image: in a periodic box two spheres can overlap across a
    // periodic face.
    let mut list = NeighbourList::new(0.0).ok()?;
    list.rebuild(positions, radii, n_mobile, sim_box);
    list.pairs()
        .iter()
        .filter_map(|&(i, j)| {
            let (i, j) = (i.min(j) as usize, i.max(j) as usize);
            if !(j < n_magnetic || j >= n_mobile) {
                return None;
            }
            let d = sim_box.minimum_image(positions[i] - positions[j]).length();
            let limit = radii[i] + radii[j] - allowed * radii[i].min(radii[j]);
            (d == 0.0 || d < limit).then_some((i, j, d))
        })
        .min_by_key(|&(i, j, _)| (i, j))
}

/// [`BuildError::OutsideBox`] for the first mobile particle outside the walls.
pub(super) fn check_in_box(mobile: &[DVec3], sim_box: &SimBox) -> Result<(), BuildError> {
    if sim_box.has_walls() {
        let (lo, hi) = (sim_box.z_lo(), sim_box.z_hi());
        if let Some(index) = mobile.iter().position(|p| p.z < lo || p.z > hi) {
            return Err(BuildError::OutsideBox {
                index,
                z: mobile[index].z,
                z_min: lo,
                z_max: hi,
            });
        }
    }
    Ok(())
}

impl BuildError {
    /// The error for the overlap `(i, j, distance)` found by `find_overlap`: a wall
    /// overlap when `j` is a wall sphere, a magnetic pair otherwise.
    pub(super) fn overlap(
        positions: &[DVec3],
        radii: &[f64],
        (i, j, distance): (usize, usize, f64),
        n_mobile: usize,
        lower_wall: &std::ops::Range<usize>,
        sim_box: &SimBox,
        allow_overlap: f64,
    ) -> Self {
        let contact = radii[i] + radii[j];
        if j < n_mobile {
            return BuildError::Overlap {
                i,
                j,
                distance,
                contact,
                allowed: allow_overlap,
            };
        }
        let (wall, wall_z) = if lower_wall.contains(&j) {
            ("lower", sim_box.z_lo())
        } else {
            ("upper", sim_box.z_hi())
        };
        let allowed = allow_overlap.max(TOUCH_TOLERANCE);
        BuildError::WallOverlap {
            particle: i,
            wall_particle: j,
            wall,
            distance,
            contact,
            clearance: (positions[i].z - wall_z).abs(),
            needed: contact - allowed * radii[i].min(radii[j]),
            allowed: allow_overlap,
        }
    }
}

/// The scene handed to `SystemBuilder::build` was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BuildError {
    /// A parameter of the scene was rejected.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// A particle position is NaN or infinite.
    #[error(
        "particle {index} has a non-finite position ({}, {}, {}) [m]",
        sci(.x),
        sci(.y),
        sci(.z)
    )]
    NonFinitePosition {
        /// Particle index in build order.
        index: usize,
        /// x \[m\].
        x: f64,
        /// y \[m\].
        y: f64,
        /// z \[m\].
        z: f64,
    },
    /// Two magnetic particles (distances by minimum image across periodic faces) overlap by
    /// more than the allowed fraction of the smaller radius. The point-dipole
    /// model is not valid there; set `SystemBuilder::allow_overlap` to restart from a
    /// relaxed DEM state with small contact overlaps.
    #[error(
        "magnetic particles {i} and {j} overlap: centre distance {} m < \
         sum of radii {} m (allowed overlap fraction {allowed}); \
         the point-dipole model is invalid there: separate them or raise allow_overlap",
        sci(.distance),
        sci(.contact)
    )]
    Overlap {
        /// First particle index.
        i: usize,
        /// Second particle index.
        j: usize,
        /// Centre distance \[m\].
        distance: f64,
        /// Sum of radii \[m\].
        contact: f64,
        /// Allowed overlap as a fraction of the smaller radius.
        allowed: f64,
    },
    /// A particle overlaps a sphere of a wall layer ([`SystemBuilder::walls`]): its centre
    /// is too close to the wall plane. Wall spheres are centred on the planes `z_lo` and
    /// `z_hi`, so a particle of radius $R$ needs its centre at least $R + R_w$ from the
    /// plane ($R_w$ the wall spheres' radius); fill the gap between `z_lo + R_w` and
    /// `z_hi - R_w` (for example with `scene::random_suspension`).
    #[error(
        "particle {particle} overlaps sphere {wall_particle} of the {wall} wall: centre \
         distance {} m < sum of radii {} m (allowed overlap fraction \
         {allowed}); its centre is {} m from the wall plane, it needs \
         {} m: keep particle centres at least R + R_wall from the wall planes",
        sci(.distance),
        sci(.contact),
        sci(.clearance),
        sci(.needed)
    )]
    WallOverlap {
        /// The mobile particle's index in build order.
        particle: usize,
        /// The wall sphere's index in build order (walls come last).
        wall_particle: usize,
        /// `"lower"` or `"upper"`.
        wall: &'static str,
        /// Centre distance \[m\].
        distance: f64,
        /// Sum of radii \[m\].
        contact: f64,
        /// Distance of the particle's centre from the wall plane \[m\].
        clearance: f64,
        /// The smallest distance from the plane that avoids the overlap \[m\].
        needed: f64,
        /// Allowed overlap as a fraction of the smaller radius.
        allowed: f64,
    },
    /// The box is open (not periodic, no walls), so it has no volume for
    /// $\mathbf M_\mathrm{MRF}$ (Eq. 25), and none was given.
    #[error(
        "the box is open, so it has no volume to divide the moment of the {n_magnetic} \
         magnetic particles by (M_MRF, Eq. 25): give the fluid volume with \
         SystemBuilder::fluid_volume (for N spheres of volume V_p at volume fraction phi: \
         N V_p / phi), or use a periodic box"
    )]
    FluidVolumeRequired {
        /// Number of magnetic particles.
        n_magnetic: usize,
    },
    /// A particle lies outside the simulation box (through a wall).
    #[error(
        "particle {index} at z = {} m lies outside the walls [{}, {}] m",
        sci(.z),
        sci(.z_min),
        sci(.z_max)
    )]
    OutsideBox {
        /// Particle index in build order.
        index: usize,
        /// Its z coordinate \[m\].
        z: f64,
        /// Lower bound \[m\].
        z_min: f64,
        /// Upper bound \[m\].
        z_max: f64,
    },
    /// The near-contact correction could not be set up ([`SystemBuilder::near_contact`]).
    #[error(transparent)]
    NearContact(#[from] NearContactError),
    /// The scene is inconsistent (e.g. an integrator without the force it needs).
    #[error("inconsistent scene: {reason}")]
    Inconsistent {
        /// What is missing and how to fix it.
        reason: &'static str,
    },
}
