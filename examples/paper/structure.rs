//! Sample structures for the suspension stages: random non-overlapping spheres at a volume
//! fraction $\phi$, in a cube or a disc.
//!
//! # The "random" structure
//! An equilibrium hard-sphere fluid, made by Metropolis Monte Carlo of hard spheres in a
//! periodic box (a "jittered lattice" taken to equilibrium):
//! 1. the box is filled with a rectangular lattice of at least $N$ sites whose spacing is
//!    at least one diameter, and $N$ of its sites are drawn at random (the rest stay
//!    empty), so the start has no overlaps;
//! 2. sweeps of $N$ trial moves each displace a random sphere by a uniform step in
//!    $[-\delta, \delta]^3$ and accept the move unless it creates an overlap (minimum-image
//!    distances, a `mrfluid::neighbour::CellGrid` of cells at least one diameter wide, so
//!    a trial costs $O(1)$); $\delta$ is tuned during the first sweeps towards 40 %
//!    acceptance;
//! 3. it stops when the root-mean-square displacement from the starting sites exceeds
//!    [`MELT_SPACINGS`] lattice spacings (the lattice is forgotten) and at least
//!    [`MIN_SWEEPS`] sweeps were made.
//!
//! Up to the hard-sphere freezing point ($\phi \approx 0.49$) this samples the isotropic
//! hard-sphere fluid, the structure of a field-free suspension of non-magnetic spheres,
//! at a cost of about $10^2$ sweeps; random sequential addition, the other common choice,
//! jams at $\phi \approx 0.38$ and slows down sharply well before that.
//!
//! The periodic box is then *opened*: the magnetic sums are not periodic, so the sample is
//! the set of centres in the box, with the box volume as $V_\mathrm{MRF}$. Because overlaps
//! were checked with minimum-image distances, the open sample has no overlaps either.
//! A disc sample ([`random_disc`]) is the cylinder cut out of a periodic box of the disc's
//! width and thickness.
//!
//! # The "relaxed" structure
//! [`relaxed_sample`]: the random sample relaxed by a short overdamped DEM run in the field
//! [`RELAX_FIELD`] (dipole forces, Hertz contacts, Stokes drag), so that chains form along
//! the field as in the paper's DEM simulations (Sec. 5). [`Sample::aligned_fraction`]
//! measures how far the chaining went.

use std::error::Error;
use std::f64::consts::PI;
use std::fmt;

use mrfluid::analysis::{contacts, AlignedContacts, ContactRule, Snapshot};
use mrfluid::consts::sphere_volume;
use mrfluid::force::{hertz_energy, hertz_force, ForceContext, ForceField};
use mrfluid::glam::DVec3;
use mrfluid::neighbour::CellGrid;
use mrfluid::rng::Rng;
use mrfluid::{MagneticBoundary, SimBox};

/// The lattice is taken as melted when the RMS displacement from the starting sites
/// exceeds this many lattice spacings.
pub const MELT_SPACINGS: f64 = 1.0;
/// Minimum number of Monte Carlo sweeps.
pub const MIN_SWEEPS: usize = 40;
/// Maximum number of Monte Carlo sweeps (the melting criterion is normally met long
/// before, below $\phi \approx 0.45$).
pub const MAX_SWEEPS: usize = 4000;

/// Why a sample could not be made.
#[derive(Debug, Clone, PartialEq)]
pub enum StructureError {
    /// A size or fraction was out of range (name, value, what is allowed).
    BadParameter(&'static str, f64, &'static str),
    /// The volume fraction is too high for the lattice start.
    TooDense {
        /// The requested $\phi$.
        phi: f64,
    },
    /// The DEM relaxation failed.
    Dem(String),
}

impl fmt::Display for StructureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StructureError::BadParameter(name, v, allowed) => {
                write!(f, "{name} = {v} is invalid: {allowed}")
            }
            StructureError::TooDense { phi } => write!(
                f,
                "volume fraction {phi} is too high for the random (hard-sphere fluid) \
                 structure: a lattice start with one diameter spacing does not fit; use \
                 phi <= 0.45"
            ),
            StructureError::Dem(e) => write!(f, "the DEM relaxation failed: {e}"),
        }
    }
}

impl Error for StructureError {}

/// A random sample: sphere centres, their radius and the fluid volume they fill.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Sphere centres \[m\]; the sample is centred on the origin.
    pub positions: Vec<DVec3>,
    /// Sphere radius \[m\].
    pub radius: f64,
    /// The fluid volume $V_\mathrm{MRF}$ [m^3] (box or disc volume).
    pub volume: f64,
    /// Monte Carlo sweeps made.
    pub sweeps: usize,
    /// Acceptance ratio of the trial moves after tuning.
    pub acceptance: f64,
    /// DEM relaxation steps made on it ([`relaxed_sample`]; 0 for an unrelaxed sample).
    pub relax_steps: usize,
}

impl Sample {
    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the sample is empty.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The volume fraction $\phi = N V_\mathrm{part}/V_\mathrm{MRF}$.
    pub fn phi(&self) -> f64 {
        self.positions.len() as f64 * sphere_volume(self.radius) / self.volume
    }

    /// The fraction of spheres with at least one near-contact neighbour (centre distance
    /// below [`CONTACT_RADII`] radii) in a direction within [`ALIGNED_DEG`] of the field
    /// axis z: the measure of chaining. A random hard-sphere fluid at $\phi = 0.15$ has
    /// about 0.04, a sample of straight chains 1.
    ///
    /// The library's [`mrfluid::analysis`] measure [`AlignedContacts::particle_fraction`]
    /// (contact tolerance `CONTACT_RADII / 2 - 1`, open box), through the cell list, so it
    /// is $O(N)$.
    pub fn aligned_fraction(&self) -> f64 {
        self.aligned_fraction_in(None)
    }

    /// As [`aligned_fraction`](Self::aligned_fraction), with contacts across the lateral
    /// faces of a periodic cell of period `period` \[m\] (the cube's cell of a sample
    /// measured or relaxed under a periodic boundary); `None`: open box.
    pub fn aligned_fraction_in(&self, period: Option<f64>) -> f64 {
        let radii = vec![self.radius; self.positions.len()];
        // A cell's box spans [0, L) laterally: shift the centred positions into it.
        let (positions, sim_box) = match period {
            None => (self.positions.clone(), Ok(SimBox::open())),
            Some(l) => {
                let (z_lo, z_hi) = self
                    .positions
                    .iter()
                    .fold((-0.5 * l, 0.5 * l), |(a, b), p| (a.min(p.z), b.max(p.z)));
                (
                    self.positions
                        .iter()
                        .map(|p| DVec3::new(p.x + 0.5 * l, p.y + 0.5 * l, p.z))
                        .collect(),
                    SimBox::slab(l, l, z_lo, z_hi),
                )
            }
        };
        let Ok(sim_box) = sim_box else {
            return f64::NAN;
        };
        let aligned = ContactRule::new(0.5 * CONTACT_RADII - 1.0)
            .and_then(|rule| {
                let snapshot = Snapshot::new(&positions, &radii, sim_box)?;
                contacts(&snapshot, rule).aligned(DVec3::Z, ALIGNED_DEG)
            })
            .map(|a: AlignedContacts| a.particle_fraction);
        // The inputs are a sample's finite centres and positive radius, and the constants.
        aligned.unwrap_or(f64::NAN)
    }

    /// Smallest centre distance over all pairs, in diameters (`>= 1` means no overlap).
    /// $O(N^2)$; for tests.
    pub fn min_gap_diameters(&self) -> f64 {
        self.min_distance(None) / (2.0 * self.radius)
    }

    /// Smallest centre distance \[m\] over all pairs, with minimum-image separations in x
    /// and y for a lateral period `period` \[m\] (`None`: plain distances). $O(N^2)$: a
    /// diagnostic, about 0.1 s at $N = 2000$... 10 s at $2\cdot10^4$.
    pub fn min_distance(&self, period: Option<f64>) -> f64 {
        let image = |mut d: DVec3| {
            if let Some(l) = period {
                d.x -= l * (d.x / l).round();
                d.y -= l * (d.y / l).round();
            }
            d
        };
        let mut d2 = f64::INFINITY;
        for (i, &p) in self.positions.iter().enumerate() {
            for &q in &self.positions[i + 1..] {
                d2 = d2.min(image(p - q).length_squared());
            }
        }
        d2.sqrt()
    }

    /// The largest contact overlap $(2a - d_\mathrm{min})/a$ over all pairs, as a fraction of
    /// the radius $a$ (negative: the smallest gap), with the separations of
    /// [`min_distance`](Self::min_distance) for `period`.
    pub fn largest_overlap(&self, period: Option<f64>) -> f64 {
        (2.0 * self.radius - self.min_distance(period)) / self.radius
    }

    /// The mean contact overlap $(2a - d)/a$ over the pairs that overlap ($d < 2a$), as a
    /// fraction of the radius $a$, with the separations of [`min_distance`](Self::min_distance)
    /// for `period` (0 when no pair overlaps). $O(N^2)$, a diagnostic.
    pub fn mean_overlap(&self, period: Option<f64>) -> f64 {
        let image = |mut d: DVec3| {
            if let Some(l) = period {
                d.x -= l * (d.x / l).round();
                d.y -= l * (d.y / l).round();
            }
            d
        };
        let (mut sum, mut count) = (0.0, 0usize);
        for (i, &p) in self.positions.iter().enumerate() {
            for &q in &self.positions[i + 1..] {
                let d = image(p - q).length();
                if d < 2.0 * self.radius {
                    sum += (2.0 * self.radius - d) / self.radius;
                    count += 1;
                }
            }
        }
        if count == 0 {
            0.0
        } else {
            sum / count as f64
        }
    }

    /// The largest overlap of a sphere with the walls $z = \pm L/2$ of the periodic cell of
    /// its cube ($L = V^{1/3}$), $(a - \text{distance to the wall})/a$ (0 when none touches).
    pub fn largest_wall_overlap(&self) -> f64 {
        let l = self.volume.cbrt();
        self.positions
            .iter()
            .map(|p| (self.radius - (0.5 * l - p.z.abs())) / self.radius)
            .fold(0.0, f64::max)
    }

    /// How many centres lie outside the cube of the sample's volume centred on the origin
    /// ($|x|, |y|$ or $|z| > V^{1/3}/2$): spheres that left a cube sample in an open-box
    /// relaxation.
    pub fn outside_cube(&self) -> usize {
        let h = 0.5 * self.volume.cbrt();
        self.positions
            .iter()
            .filter(|p| p.abs().max_element() > h)
            .count()
    }
}

fn check(
    name: &'static str,
    v: f64,
    allowed: &'static str,
    ok: bool,
) -> Result<(), StructureError> {
    if ok {
        Ok(())
    } else {
        Err(StructureError::BadParameter(name, v, allowed))
    }
}

/// `n` spheres of radius `radius` \[m\] at volume fraction `phi` in a cube of side
/// $L = (N V_\mathrm{part}/\phi)^{1/3}$ centred on the origin; $V_\mathrm{MRF} = L^3$.
///
/// # Errors
/// [`StructureError::BadParameter`] for `n == 0`, a non-positive radius or $\phi \notin (0,
/// 0.5)$; [`StructureError::TooDense`].
pub fn random_cube(n: usize, phi: f64, radius: f64, seed: u64) -> Result<Sample, StructureError> {
    cube_fluid(n, phi, radius, seed, false)
}

/// As [`random_cube`], but the hard-sphere fluid of the cube's laterally periodic cell: periodic in
/// x and y with period $L$, between flat hard walls at $z = \pm L/2$ (centres within
/// $|z| \le L/2 - a$); the start of the relaxation in the periodic cell ([`relaxed_sample`]
/// under a periodic boundary). Same lattice start and sweeps as [`random_cube`] (the
/// lattice start already keeps every sphere inside the walls); a trial move across a wall
/// is rejected.
///
/// # Errors
/// As [`random_cube`].
pub fn random_cube_walls(
    n: usize,
    phi: f64,
    radius: f64,
    seed: u64,
) -> Result<Sample, StructureError> {
    cube_fluid(n, phi, radius, seed, true)
}

fn cube_fluid(
    n: usize,
    phi: f64,
    radius: f64,
    seed: u64,
    walls: bool,
) -> Result<Sample, StructureError> {
    check("particle count", n as f64, "must be at least 1", n > 0)?;
    check(
        "radius [m]",
        radius,
        "must be positive",
        radius > 0.0 && radius.is_finite(),
    )?;
    check("phi", phi, "must be in (0, 0.5)", phi > 0.0 && phi < 0.5)?;
    let side = (n as f64 * sphere_volume(radius) / phi).cbrt();
    let (positions, sweeps, acceptance) =
        hard_sphere_fluid(DVec3::splat(side), n, radius, walls, &mut Rng::new(seed))?;
    Ok(Sample {
        positions,
        radius,
        volume: side * side * side,
        sweeps,
        acceptance,
        relax_steps: 0,
    })
}

/// Spheres at volume fraction `phi` in a disc (cylinder along z) of radius `disc_radius`
/// \[m\] between $z = \pm$ `thickness`/2 \[m\]: the cylinder cut out of a periodic
/// hard-sphere fluid box of $2R \times 2R \times$ `thickness`. The count is random (about
/// $\phi\pi R^2 T/V_\mathrm{part}$); $V_\mathrm{MRF} = \pi R^2 T$.
///
/// # Errors
/// As [`random_cube`], and for a disc smaller than three diameters across.
pub fn random_disc(
    disc_radius: f64,
    thickness: f64,
    phi: f64,
    radius: f64,
    seed: u64,
) -> Result<Sample, StructureError> {
    check(
        "radius [m]",
        radius,
        "must be positive",
        radius > 0.0 && radius.is_finite(),
    )?;
    check(
        "disc radius [m]",
        disc_radius,
        "must be at least three particle diameters",
        disc_radius >= 6.0 * radius && disc_radius.is_finite(),
    )?;
    check(
        "disc thickness [m]",
        thickness,
        "must be at least three particle diameters",
        thickness >= 6.0 * radius && thickness.is_finite(),
    )?;
    check("phi", phi, "must be in (0, 0.5)", phi > 0.0 && phi < 0.5)?;
    let size = DVec3::new(2.0 * disc_radius, 2.0 * disc_radius, thickness);
    let n = (phi * size.element_product() / sphere_volume(radius)).round() as usize;
    let (mut positions, sweeps, acceptance) =
        hard_sphere_fluid(size, n.max(1), radius, false, &mut Rng::new(seed))?;
    positions.retain(|p| p.x * p.x + p.y * p.y < disc_radius * disc_radius);
    Ok(Sample {
        positions,
        radius,
        volume: PI * disc_radius * disc_radius * thickness,
        sweeps,
        acceptance,
        relax_steps: 0,
    })
}

/// Straight chains of touching spheres along z, an idealized stand-in for the DEM-relaxed
/// structure (the chains an MRF forms in a field): about `n` spheres at about volume
/// fraction `phi` in a cube of side $L = 2ak$ ($k$ spheres per chain). The chains stand on
/// an $n_x\times n_x$ square lattice in x-y, $n_x = \mathrm{round}(k\sqrt{6\phi/\pi})$, each
/// displaced laterally by a random jitter (keeping chains apart) and along z by a random
/// offset in $[0, 2a)$, so that neither a lattice nor a body-centred arrangement results.
/// The exact fraction is $\phi = \pi n_x^2/(6k^2)$ ([`Sample::phi`]).
///
/// # Errors
/// [`StructureError::BadParameter`] as for [`random_cube`]; [`StructureError::TooDense`]
/// above $\phi = \pi/6$.
pub fn chains_cube(n: usize, phi: f64, radius: f64, seed: u64) -> Result<Sample, StructureError> {
    check("particle count", n as f64, "must be at least 1", n > 0)?;
    check(
        "radius [m]",
        radius,
        "must be positive",
        radius > 0.0 && radius.is_finite(),
    )?;
    check("phi", phi, "must be in (0, 0.5)", phi > 0.0 && phi < 0.5)?;
    let per = (6.0 * phi / PI).sqrt();
    // N = nx^2 k with nx ~ k per: k ~ (N / per^2)^(1/3). Of the nearby k, take the one
    // whose rounded nx gives the volume fraction closest to phi.
    let k0 = (n as f64 / (per * per)).cbrt().round() as usize;
    let phi_of = |k: usize| {
        let nx = (k as f64 * per).round().max(1.0);
        PI * nx * nx / (6.0 * (k * k) as f64)
    };
    let k = (k0.saturating_sub(2).max(2)..=k0.max(2) + 2)
        .min_by(|&a, &b| (phi_of(a) - phi).abs().total_cmp(&(phi_of(b) - phi).abs()))
        .unwrap_or(2);
    let nx = ((k as f64 * per).round() as usize).max(1);
    if nx > k {
        return Err(StructureError::TooDense { phi });
    }
    let d = 2.0 * radius;
    let side = d * k as f64;
    let spacing = side / nx as f64;
    let jitter = 0.45 * (spacing - d).max(0.0);
    let mut rng = Rng::new(seed);
    let mut positions = Vec::with_capacity(nx * nx * k);
    for ix in 0..nx {
        for iy in 0..nx {
            let x = -0.5 * side + (ix as f64 + 0.5) * spacing + jitter * rng.range(-1.0, 1.0);
            let y = -0.5 * side + (iy as f64 + 0.5) * spacing + jitter * rng.range(-1.0, 1.0);
            let z0 = -0.5 * side + radius + d * rng.uniform();
            for iz in 0..k {
                positions.push(DVec3::new(x, y, z0 + d * iz as f64));
            }
        }
    }
    Ok(Sample {
        positions,
        radius,
        volume: side * side * side,
        sweeps: 0,
        acceptance: 0.0,
        relax_steps: 0,
    })
}

/// Steps of the DEM relaxation of [`relaxed_sample`] in the quick / default / full modes.
/// Aligned-contact fractions ([`Sample::aligned_fraction`]) at $\phi = 0.05 / 0.20 / 0.35$:
/// 0.23 / 0.60 / 0.70 after 300 steps ($N = 800$, seed 0, `--quick`; random start
/// 0.003 / 0.015 / 0.043). With the example's former SplitMix64 stream (before it drew
/// from `mrfluid::rng::Rng`; `docs/validation.md`): 0.20 / 0.64 / 0.75 after 300 steps,
/// 0.44 / 0.83 / 0.90 after 700 steps ($N = 2000$), against 0.003 / 0.02 / 0.08 for the
/// random start.
/// The 2000 steps of the full mode were not run here.
pub const RELAX_STEPS: [usize; 3] = [300, 700, 2000];

/// The applied field of the relaxation, $\mu_0 H$ \[T\]: Table 1's middle field, a typical
/// working field (the `chain_formation` scene). One relaxed structure serves every field of
/// a sweep, as a fluid first structured in the working field and then swept.
pub const RELAX_FIELD: f64 = 0.42;

/// A bond counts as a near contact when the centre distance is below this many radii
/// (a gap of 2 % of the radius; the relaxed state's Hertz overlaps are inside it).
pub const CONTACT_RADII: f64 = 2.04;
/// ...and as aligned with the field when it is within this angle of z, in degrees.
pub const ALIGNED_DEG: f64 = 30.0;

/// The largest contact overlap, as a fraction of the radius, that the relaxation accepts
/// (`SystemBuilder::max_overlap`; a step beyond it fails) and the stages' systems accept in
/// a relaxed sample (`allow_overlap`).
pub const MAX_OVERLAP: f64 = 0.4;

/// Young's modulus of the relaxation's contacts \[Pa\]: softened from iron's 200 GPa so
/// the step can be long (as in `examples/chain_formation.rs`); in the relaxation field of
/// 0.42 T chain contacts overlap by about a tenth of the radius.
pub const YOUNG_RELAX: f64 = 3e7;

/// How the relaxation treats the contacts between spheres (`--contacts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Contacts {
    /// Hertz contacts softened to [`YOUNG_RELAX`] (the default, the numbers of
    /// `docs/validation.md`): overlaps of 0.2-0.3 R in the chains.
    #[default]
    Soft,
    /// Rigid contacts (`mrfluid::Overdamped::rigid`, overlaps projected below
    /// [`RIGID_TOLERANCE`] R), over the same physical time as the soft run at the rigid
    /// scheme's recommended step. In the periodic cell the flat walls are rigid planes too
    /// (`RigidContacts::with_box_walls`, the same tolerance) instead of [`FlatWalls`].
    Rigid,
}

impl fmt::Display for Contacts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Contacts::Soft => "soft Hertz contacts",
            Contacts::Rigid => "rigid contacts",
        })
    }
}

/// Default overlap tolerance of [`Contacts::Rigid`], a fraction of the radius (the
/// `--rigid-tolerance` flag sets another, [`super::suspension::set_rigid_tolerance`]).
pub const RIGID_TOLERANCE: f64 = 1e-3;

/// Requested relative field error of the periodic sums ([`mrfluid::PeriodicSum`]) during a
/// relaxation in the periodic cell ([`relaxed_sample`]): 1e-3, a compromise for speed (about
/// four times faster per step than the library default 1e-7 at $N = 800$); the
/// magnetization stages then measure the relaxed samples at the default 1e-7.
/// `docs/validation.md` ("The magnetic boundary") gives the measured cost and effect.
pub const RELAX_ACCURACY: f64 = 1e-3;

/// The DEM-relaxed structure: the random sample relaxed by `steps` DEM steps in the applied
/// field `b_applied` \[T\] along z (chains and columns form along it), as the paper's Sec. 5
/// does, under the magnetic boundary `boundary`.
///
/// The run: overdamped dynamics (`mrfluid::Overdamped`) with dipole forces (Eqs. 3-4),
/// Hertz contacts (Eq. 6, Young's modulus softened to [`YOUNG_RELAX`]) and Stokes drag (Eq. 5,
/// eta = 0.1 Pa s), moments re-solved every step; `steps` steps ([`RELAX_STEPS`] per mode)
/// of the recommended `mrfluid::integrate::TimeStep`. With `scheme` [`Contacts::Rigid`]
/// the sphere contacts are rigid instead (`Overdamped::rigid`), over the same physical time
/// in the steps of the rigid scheme's recommended step (at least the soft one). The returned sample keeps `random`'s
/// fluid volume. Contact overlaps of the relaxed state are allowed by the stages' systems
/// through `allow_overlap`.
///
/// - [`MagneticBoundary::Open`]: the sample is finite, as in the magnetization stages, so
///   the run is in an open box; over this short relaxation the sample keeps its volume (the
///   aggregation is local), but some spheres leave the cube.
/// - A periodic boundary (`Slab`, `Poles`): the run is in the cell the stages then measure
///   in, `SimBox::slab(L, L, -L/2, L/2)` with the stage's magnetic boundary (field error
///   [`RELAX_ACCURACY`]), so contacts and dipole forces act across the lateral faces, and
///   flat Hertz walls ([`FlatWalls`], the same contact law against a plane) at the cell's
///   faces $z = \pm L/2$ (the poles, or the non-magnetic walls), $L = V^{1/3}$ of the cube
///   sample; with [`Contacts::Rigid`] these faces are rigid planes of the projection
///   instead (`mrfluid::integrate::RigidContacts::with_box_walls`), so the spheres touch
///   them within the rigid tolerance. `random` must be a sample of that cell
///   ([`random_cube_walls`]); the relaxed centres are wrapped back into $[-L/2, L/2)$ in x
///   and y.
///
/// # Errors
/// [`StructureError::Dem`] if the system cannot be built or a step fails;
/// [`StructureError::BadParameter`] for a periodic boundary and a `random` that is not a
/// sample of the periodic cell.
pub fn relaxed_sample(
    random: &Sample,
    b_applied: f64,
    steps: usize,
    boundary: MagneticBoundary,
    scheme: Contacts,
) -> Result<Sample, StructureError> {
    use mrfluid::integrate::{TimeStep, TimeStepScales};
    use mrfluid::{DipoleForce, FieldMethod, Hertz, Overdamped, Stokes, System, MU0};
    let dem = |e: &dyn std::fmt::Display| StructureError::Dem(e.to_string());
    let r = random.radius;
    let iron = super::suspension::iron().map_err(|e| dem(&e))?;
    let hertz = Hertz::new(YOUNG_RELAX, 0.3).map_err(|e| dem(&e))?;
    let eta = 0.1;
    let b = b_applied.max(0.05);
    let mut builder = System::builder()
        .magnetic_particles(&random.positions, r, iron.clone())
        .applied_field(DVec3::new(0.0, 0.0, b))
        .fluid_volume(random.volume)
        .dipoles(DipoleForce::new())
        .contacts(hertz)
        .drag(Stokes::new(eta).map_err(|e| dem(&e))?)
        .integrator(match scheme {
            Contacts::Soft => Overdamped::new(),
            // in the periodic cell the faces z = +-L/2 are rigid planes too
            Contacts::Rigid => Overdamped::with_rigid_contacts(
                mrfluid::integrate::RigidContacts::new(super::suspension::rigid_tolerance())
                    .map_err(|e| dem(&e))?
                    .with_box_walls(boundary != MagneticBoundary::Open),
            ),
        })
        .solver(mrfluid::Anderson::new(1e-6, 20, 200).map_err(|e| dem(&e))?)
        // Between ideal poles, gap-spanning chains carry about 1.3 times the contact load of
        // the open cube's chains (no demagnetizing field, infinite-chain moments): their
        // softened contacts reach 0.29 R, above the library's default limit of 0.3 R.
        .run_parameters(mrfluid::RunParameters {
            max_overlap: MAX_OVERLAP,
            ..Default::default()
        });
    let period = match boundary {
        MagneticBoundary::Open => None,
        periodic => {
            let l = random.volume.cbrt();
            if let Some(p) = random.positions.iter().find(|p| p.z.abs() > 0.5 * l - r) {
                return Err(StructureError::BadParameter(
                    "z of a centre [m]",
                    p.z,
                    "a periodic boundary relaxes a sample of the cube's periodic cell, centres \
                     within |z| <= L/2 - a (random_cube_walls)",
                ));
            }
            builder = builder
                .sim_box(SimBox::slab(l, l, -0.5 * l, 0.5 * l).map_err(|e| dem(&e))?)
                .magnetic_boundary(periodic)
                .field_method(FieldMethod::Fast {
                    accuracy: RELAX_ACCURACY,
                });
            if scheme == Contacts::Soft {
                builder = builder.force(FlatWalls {
                    z_lo: -0.5 * l,
                    z_hi: 0.5 * l,
                    modulus: 2.0 * hertz.modulus(),
                });
            }
            Some(l)
        }
    };
    let mut sys = builder.build().map_err(|e| dem(&e))?;
    // Time step from the contact loaded by a touching pair with 1.5 times the isolated moment.
    let v = sphere_volume(r);
    let m = 1.5 * iron.magnetization(b / MU0) * v;
    let load = 3.0 * MU0 * m * m / (2.0 * PI * (2.0 * r).powi(4));
    let scales = TimeStepScales::new(r, mrfluid::consts::IRON_DENSITY)
        .map_err(|e| dem(&e))?
        .with_contacts(hertz)
        .with_viscosity(eta)
        .map_err(|e| dem(&e))?
        .with_force(load)
        .map_err(|e| dem(&e))?;
    let mut dt = TimeStep::estimate(&scales, &Overdamped::new())
        .map_err(|e| dem(&e))?
        .recommended();
    let mut steps = steps;
    if scheme == Contacts::Rigid {
        // the same physical time as the soft run, at the rigid scheme's own step
        let t = steps as f64 * dt;
        let rigid_dt = sys.time_step().map_or(dt, |ts| ts.recommended()).max(dt);
        steps = (t / rigid_dt).ceil().max(1.0) as usize;
        dt = t / steps as f64;
    }
    let mut bar = super::progress::Bar::new("      structure");
    let start = sys.step_count();
    sys.run(steps as u64, dt, |s| {
        bar.steps("DEM relaxation", s.step_count() - start, steps as u64)
    })
    .map_err(|e| dem(&e))?;
    bar.finish();
    let mut out = random.clone();
    out.positions = sys.positions().to_vec();
    if let Some(l) = period {
        for p in &mut out.positions {
            p.x -= l * (p.x / l).round();
            p.y -= l * (p.y / l).round();
        }
    }
    out.relax_steps = random.relax_steps + steps;
    Ok(out)
}

/// Flat rigid walls at `z_lo` and `z_hi` with the Hertz contact of a sphere against a
/// rigid plane, $F = \frac43 E^*\sqrt{a}\,\xi^{3/2}$ with $E^* = Y/(1-\nu^2)$ and the
/// overlap $\xi = a - $ (distance to the plane): in the crate's form of Eq. 6,
/// `hertz_force(2 Y/(1-nu^2), a, inf, xi)`, twice the contact modulus of a sphere pair of
/// the same material (the rigid plane does not deform). The poles or the non-magnetic walls
/// of the periodic cell in [`relaxed_sample`]; the same load then gives a sphere and its
/// pole image the centre distance of a loaded sphere pair. Acts on the mobile particles
/// only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatWalls {
    /// Lower wall \[m\].
    pub z_lo: f64,
    /// Upper wall \[m\].
    pub z_hi: f64,
    /// The `modulus` argument of `hertz_force` \[Pa\]: $2Y/(1-\nu^2)$ for a rigid plane,
    /// twice `Hertz::modulus`.
    pub modulus: f64,
}

impl ForceField for FlatWalls {
    fn name(&self) -> &'static str {
        "flat walls (Hertz)"
    }

    fn add_forces(&mut self, ctx: &mut ForceContext<'_>, forces: &mut [DVec3]) {
        let (p, r) = (ctx.positions(), ctx.radii());
        for i in 0..ctx.n_mobile() {
            let lo = r[i] - (p[i].z - self.z_lo);
            let hi = r[i] - (self.z_hi - p[i].z);
            forces[i].z += hertz_force(self.modulus, r[i], f64::INFINITY, lo)
                - hertz_force(self.modulus, r[i], f64::INFINITY, hi);
        }
    }

    fn energy(&self, ctx: &mut ForceContext<'_>) -> Option<f64> {
        let (p, r) = (ctx.positions(), ctx.radii());
        Some(
            (0..ctx.n_mobile())
                .map(|i| {
                    hertz_energy(
                        self.modulus,
                        r[i],
                        f64::INFINITY,
                        r[i] - (p[i].z - self.z_lo),
                    ) + hertz_energy(
                        self.modulus,
                        r[i],
                        f64::INFINITY,
                        r[i] - (self.z_hi - p[i].z),
                    )
                })
                .sum(),
        )
    }
}

fn minimum_image(mut d: DVec3, size: DVec3) -> DVec3 {
    d -= size * (d / size).round();
    d
}

fn wrap(p: DVec3, size: DVec3) -> DVec3 {
    // into [-L/2, L/2)
    let mut q = p - size * (p / size + DVec3::splat(0.5)).floor();
    for k in 0..3 {
        if q[k] >= 0.5 * size[k] {
            q[k] -= size[k];
        }
    }
    q
}

/// Lattice counts per axis with spacing `>= diameter` and at least `n` sites, or `None`.
fn lattice_dims(size: DVec3, n: usize, diameter: f64) -> Option<[usize; 3]> {
    let max = [size.x, size.y, size.z].map(|l| (l / diameter * (1.0 + 1e-12)).floor() as usize);
    if max.iter().product::<usize>() < n || max.contains(&0) {
        return None;
    }
    let s = (size.element_product() / n as f64).cbrt();
    let mut dims = [0usize; 3];
    for k in 0..3 {
        dims[k] = ((size[k] / s).round() as usize).clamp(1, max[k]);
    }
    while dims.iter().product::<usize>() < n {
        // Refine the axis with the widest spacing that can still take one more site.
        let k = (0..3)
            .filter(|&k| dims[k] < max[k])
            .max_by(|&a, &b| (size[a] / dims[a] as f64).total_cmp(&(size[b] / dims[b] as f64)))?;
        dims[k] += 1;
    }
    Some(dims)
}

/// Hard-sphere Monte Carlo in a periodic box `size` \[m\] centred on the origin: `n`
/// spheres of radius `radius`; returns (centres, sweeps, acceptance). With `walls`, z is
/// bounded by flat hard walls at $\pm$`size.z`/2 instead of periodic: a move that takes a
/// sphere across a wall is rejected. (The overlap test may keep using minimum images in z:
/// two spheres inside the walls are at least a diameter apart across the z face.)
fn hard_sphere_fluid(
    size: DVec3,
    n: usize,
    radius: f64,
    walls: bool,
    rng: &mut Rng,
) -> Result<(Vec<DVec3>, usize, f64), StructureError> {
    let diameter = 2.0 * radius;
    let phi = n as f64 * sphere_volume(radius) / size.element_product();
    let dims = lattice_dims(size, n, diameter).ok_or(StructureError::TooDense { phi })?;
    let spacing = size / DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64);
    // Draw n of the sites: a partial Fisher-Yates shuffle.
    let total = dims.iter().product::<usize>();
    let mut sites: Vec<usize> = (0..total).collect();
    for k in 0..n {
        let j = k + rng.below((total - k) as u64) as usize;
        sites.swap(k, j);
    }
    let mut positions: Vec<DVec3> = sites[..n]
        .iter()
        .map(|&s| {
            let (ix, iy, iz) = (
                s % dims[0],
                (s / dims[0]) % dims[1],
                s / (dims[0] * dims[1]),
            );
            let c = DVec3::new(ix as f64 + 0.5, iy as f64 + 0.5, iz as f64 + 0.5);
            wrap(c * spacing - 0.5 * size, size)
        })
        .collect();
    let mut displacement = vec![DVec3::ZERO; n];
    let contact2 = diameter * diameter * (1.0 + 1e-9);
    // periodic along z too, also with walls: the overlap test uses minimum images in z
    let mut grid = CellGrid::new(-0.5 * size, 0.5 * size, [true; 3], contact2.sqrt())
        .map_err(|_| StructureError::BadParameter("box size [m]", size.min_element(), "> 0"))?;
    for (i, p) in positions.iter().enumerate() {
        grid.insert(i, *p);
    }
    let melt2 = (MELT_SPACINGS * spacing.min_element()).powi(2);
    let z_max = 0.5 * size.z - radius;
    let mut delta = 0.2 * radius;
    let max_delta = diameter.min(0.25 * size.min_element());
    let (mut tried, mut accepted) = (0usize, 0usize);
    let mut sweeps = 0;
    while sweeps < MAX_SWEEPS {
        let (mut t, mut a) = (0usize, 0usize);
        for _ in 0..n {
            let i = rng.below(n as u64) as usize;
            let step = delta
                * DVec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                );
            let trial = positions[i] + step;
            t += 1;
            if walls && trial.z.abs() > z_max {
                continue;
            }
            let trial = wrap(trial, size);
            let overlaps = grid.near(trial).any(|j| {
                j != i && minimum_image(trial - positions[j], size).length_squared() < contact2
            });
            if !overlaps {
                positions[i] = trial;
                grid.insert(i, trial); // moves i to its new cell
                displacement[i] += step;
                a += 1;
            }
        }
        sweeps += 1;
        let ratio = a as f64 / t as f64;
        if sweeps <= MIN_SWEEPS / 2 {
            // Tune the step towards 40 % acceptance.
            delta = (delta * (ratio / 0.4).clamp(0.5, 2.0)).clamp(1e-3 * radius, max_delta);
        } else {
            tried += t;
            accepted += a;
        }
        if sweeps >= MIN_SWEEPS {
            let msd = displacement.iter().map(|d| d.length_squared()).sum::<f64>() / n as f64;
            if msd > melt2 {
                break;
            }
        }
    }
    Ok((positions, sweeps, accepted as f64 / tried.max(1) as f64))
}
