//! Structure analysis: contacts, clusters, chains, aligned contacts, gap-spanning clusters,
//! the radial distribution function and the orientation of pair vectors.
//!
//! Everything here reads a state by reference and writes nothing: a [`Snapshot`] borrows the
//! positions and radii (of a [`crate::System`] through [`Snapshot::from_system`], or of any
//! arrays) and the functions return owned, named result structs.
//!
//! # Definitions
//! - **Contact.** Particles $i$ and $j$ are in contact when their minimum-image centre
//!   distance satisfies $r_{ij} \le (R_i + R_j)(1 + \tau)$, with the relative tolerance
//!   $\tau$ of [`ContactRule`] (default [`ContactRule::DEFAULT_TOLERANCE`] = 0.02, that is a
//!   gap of up to 2 % of the contact distance; Hertz overlaps are always inside). A contact
//!   is *particle-particle* when both are members of the analysis (see [`Members`]) and
//!   *particle-wall* when one is a member and the other a wall particle. Contacts between
//!   two wall particles, or with non-members, are not counted.
//! - **Cluster.** A connected component of the members under a [`Linkage`]: contacts, or a
//!   centre-distance cut-off. A single particle is a cluster of size one.
//! - **Chain.** A cluster of at least two particles whose link graph is a path (connected,
//!   $k - 1$ links for $k$ particles, no particle with more than two links). Its length is
//!   its particle count; its orientation is the angle between its end-to-end vector
//!   (summed bond by bond in the minimum image, so it is unwrapped across periodic faces)
//!   and a given field direction.
//! - **Aligned contact.** A particle-particle contact whose bond makes an angle of at most
//!   $\theta_\mathrm{max}$ with the field axis (either sense): $\lvert \hat{\mathbf b} \cdot
//!   \hat{\mathbf e} \rvert \ge \cos\theta_\mathrm{max}$.
//! - **Gap-spanning cluster.** A cluster that touches both walls. A cluster touches the lower
//!   wall when one of its members is linked to a lower-wall particle, or, in a box with walls
//!   ([`SimBox::slab`]), when a member reaches the plane: its centre is within half the link
//!   distance to its mirror image, $z_i - z_\mathrm{lo} \le R_i (1 + \tau)$ for contacts
//!   and $z_i - z_\mathrm{lo} \le r_c/2$ for a cut-off $r_c$. Likewise for the upper wall.
//!
//! # Neighbour search
//! Candidate pairs come from the crate's cell list ([`crate::neighbour::NeighbourList`]),
//! which is $O(N)$ and periodic in x and y. For a distance cut-off every particle is given
//! the pseudo-radius $r_c/2$. As there, the minimum image is exact when the periodic
//! lengths exceed twice the listing distance; [`radial_distribution`] and
//! [`pair_orientation`] require a cut-off of at most half the periodic lengths.
//!
//! # Units
//! Lengths in \[m\], volumes in \[m^3\], angles in degrees where named `_deg`, directions
//! dimensionless (any non-zero length; they are normalised).
//!
//! ```
//! use mrfluid::analysis::{contacts, clusters, ContactRule, Linkage, Snapshot};
//! use mrfluid::{glam::DVec3, SimBox};
//! // five touching spheres of radius 0.5 um along z
//! let pos: Vec<DVec3> = (0..5).map(|k| DVec3::new(0.0, 0.0, k as f64 * 1e-6)).collect();
//! let radii = [0.5e-6; 5];
//! let snap = Snapshot::new(&pos, &radii, SimBox::open())?;
//! let c = contacts(&snap, ContactRule::default());
//! assert_eq!(c.particle_particle, 4);
//! let report = clusters(&snap, Linkage::Contact(ContactRule::default()), DVec3::Z)?;
//! assert_eq!(report.clusters.len(), 1);
//! assert_eq!(report.chains[0].length, 5);
//! # Ok::<(), mrfluid::analysis::AnalysisError>(())
//! ```

use std::ops::Range;

use glam::DVec3;

use crate::error::ParameterError;
use crate::geometry::SimBox;
use crate::neighbour::NeighbourList;
use crate::validate;

/// Bad input to a structure analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// A parameter was rejected (name with unit, value).
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// The position and radius arrays differ in length.
    #[error("{positions} positions but {radii} radii: give one radius [m] per particle")]
    LengthMismatch {
        /// Number of positions.
        positions: usize,
        /// Number of radii.
        radii: usize,
    },
    /// A particle position is NaN or infinite.
    #[error(
        "particle {index} has a non-finite position ({}, {}, {}) [m]",
        crate::error::sci(.x),
        crate::error::sci(.y),
        crate::error::sci(.z)
    )]
    NonFinitePosition {
        /// Particle index.
        index: usize,
        /// x \[m\].
        x: f64,
        /// y \[m\].
        y: f64,
        /// z \[m\].
        z: f64,
    },
    /// A particle radius is not positive and finite.
    #[error(
        "particle {index} has radius {} [m]: radii must be positive and finite",
        crate::error::sci(.radius)
    )]
    BadRadius {
        /// Particle index.
        index: usize,
        /// The rejected radius \[m\].
        radius: f64,
    },
    /// An index range (magnetic particles, a wall) does not fit the particle arrays, or the
    /// two walls overlap.
    #[error(
        "{what} covers indices {start}..{end}, but there are {len} particles and the two walls \
         must not overlap: pass ranges inside 0..{len}, the walls disjoint"
    )]
    BadRange {
        /// Which range (`"magnetic particles"`, `"lower wall"`, `"upper wall"`).
        what: &'static str,
        /// First index.
        start: usize,
        /// One past the last index.
        end: usize,
        /// Number of particles.
        len: usize,
    },
    /// A direction vector is zero or not finite.
    #[error("the {name} ({x}, {y}, {z}) must be a finite, non-zero vector")]
    BadDirection {
        /// Which direction.
        name: &'static str,
        /// x component.
        x: f64,
        /// y component.
        y: f64,
        /// z component.
        z: f64,
    },
    /// A cut-off is too long for the box: beyond half a periodic length pairs would be
    /// counted at more than one image; beyond the gap of a slab the wall correction of
    /// [`radial_distribution`] does not apply.
    #[error(
        "cut-off {} m exceeds {what} ({} m): use a cut-off of at most that or a larger box",
        crate::error::sci(.cutoff),
        crate::error::sci(.limit)
    )]
    CutoffTooLong {
        /// The requested cut-off \[m\].
        cutoff: f64,
        /// The largest admissible cut-off \[m\].
        limit: f64,
        /// What sets the limit.
        what: &'static str,
    },
    /// An open box has no volume: pass one.
    #[error(
        "the box is open, so it has no volume: pass the sample volume [m^3] for the ideal-gas \
         normalisation"
    )]
    VolumeRequired,
    /// More particles than the cell list can index.
    #[error("{len} particles: at most 4294967295 (u32::MAX) are supported")]
    TooManyParticles {
        /// The particle count.
        len: usize,
    },
    /// Too few member particles for the requested measure.
    #[error("{measure} needs at least {needed} member particles, got {got}")]
    TooFewParticles {
        /// The measure.
        measure: &'static str,
        /// The minimum.
        needed: usize,
        /// The number of members.
        got: usize,
    },
    /// A histogram needs between 1 and [`MAX_BINS`] bins.
    #[error("a histogram needs between 1 and 16777216 bins, got {bins}")]
    BadBins {
        /// The rejected bin count.
        bins: usize,
    },
}

/// The largest histogram bin count accepted, $2^{24}$.
///
/// ```
/// assert_eq!(mrfluid::analysis::MAX_BINS, 16_777_216);
/// ```
pub const MAX_BINS: usize = 1 << 24;

/// Which non-wall particles an analysis looks at.
///
/// ```
/// use mrfluid::analysis::{Members, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::X * 1e-6, DVec3::X * 2e-6];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 3], SimBox::open())?
///     .with_magnetic(2)?
///     .with_members(Members::Magnetic);
/// assert_eq!(snap.member_count(), 2);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Members {
    /// Every particle that is not a wall particle (the default).
    #[default]
    NonWall,
    /// Only the magnetic particles.
    Magnetic,
}

/// A borrowed view of a state: positions, radii, which particles are magnetic or wall
/// particles, and the box. Validated once by its constructors.
///
/// ```
/// use mrfluid::analysis::Snapshot;
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1e-6)];
/// let snap = Snapshot::new(&pos, &[0.5e-6, 0.5e-6], SimBox::open())?;
/// assert_eq!(snap.len(), 2);
/// assert_eq!(snap.member_count(), 2);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Snapshot<'a> {
    positions: &'a [DVec3],
    radii: &'a [f64],
    sim_box: SimBox,
    n_magnetic: usize,
    lower_wall: Range<usize>,
    upper_wall: Range<usize>,
    members: Members,
}

impl<'a> Snapshot<'a> {
    /// A view of `positions` \[m\] and `radii` \[m\] in `sim_box`: all particles magnetic,
    /// none of them wall particles, [`Members::NonWall`].
    ///
    /// ```
    /// use mrfluid::analysis::{AnalysisError, Snapshot};
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let pos = [DVec3::ZERO, DVec3::new(f64::NAN, 0.0, 0.0)];
    /// let err = Snapshot::new(&pos, &[1e-6; 2], SimBox::open()).unwrap_err();
    /// assert!(matches!(err, AnalysisError::NonFinitePosition { index: 1, .. }));
    /// ```
    ///
    /// # Errors
    /// [`AnalysisError::LengthMismatch`], [`AnalysisError::NonFinitePosition`],
    /// [`AnalysisError::BadRadius`] (zero, negative, NaN or infinite),
    /// [`AnalysisError::TooManyParticles`].
    pub fn new(
        positions: &'a [DVec3],
        radii: &'a [f64],
        sim_box: SimBox,
    ) -> Result<Self, AnalysisError> {
        if positions.len() != radii.len() {
            return Err(AnalysisError::LengthMismatch {
                positions: positions.len(),
                radii: radii.len(),
            });
        }
        if positions.len() > u32::MAX as usize {
            return Err(AnalysisError::TooManyParticles {
                len: positions.len(),
            });
        }
        for (index, p) in positions.iter().enumerate() {
            if !p.is_finite() {
                return Err(AnalysisError::NonFinitePosition {
                    index,
                    x: p.x,
                    y: p.y,
                    z: p.z,
                });
            }
        }
        for (index, &radius) in radii.iter().enumerate() {
            if !(radius > 0.0 && radius.is_finite()) {
                return Err(AnalysisError::BadRadius { index, radius });
            }
        }
        Ok(Self {
            positions,
            radii,
            sim_box,
            n_magnetic: positions.len(),
            lower_wall: 0..0,
            upper_wall: 0..0,
            members: Members::NonWall,
        })
    }

    /// A view of a [`crate::System`]'s current state: its positions, radii, box, magnetic
    /// particles `0..n_magnetic()` and wall ranges.
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::{glam::DVec3, Material, System, Tanh};
    /// let iron = Material::new(Tanh::new(1.36e6, 5.7)?, -1.0 / 3.0)?;
    /// let sys = System::builder()
    ///     .magnetic_particles(&[DVec3::ZERO, DVec3::new(0.0, 0.0, 1e-6)], 0.5e-6, iron)
    ///     .fluid_volume(1e-15)
    ///     .build()?;
    /// let snap = Snapshot::from_system(&sys);
    /// assert_eq!(snap.member_count(), 2);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[must_use]
    pub fn from_system(system: &'a crate::System) -> Self {
        let crate::system::Walls {
            lower: lower_wall,
            upper: upper_wall,
        } = system.walls().particles;
        Self {
            positions: system.positions(),
            radii: system.radii(),
            sim_box: *system.sim_box(),
            n_magnetic: system.n_magnetic(),
            lower_wall,
            upper_wall,
            members: Members::NonWall,
        }
    }

    /// Marks particles `0..n_magnetic` as magnetic (the others are not).
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let pos = [DVec3::ZERO, DVec3::X * 1e-6];
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
    /// assert!(snap.clone().with_magnetic(3).is_err());
    /// assert_eq!(snap.with_magnetic(1)?.n_magnetic(), 1);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    ///
    /// # Errors
    /// [`AnalysisError::BadRange`] if `n_magnetic` exceeds the particle count.
    pub fn with_magnetic(mut self, n_magnetic: usize) -> Result<Self, AnalysisError> {
        self.n_magnetic = n_magnetic;
        self.check_ranges()?;
        Ok(self)
    }

    /// Marks the index ranges `lower` and `upper` as the particles of the lower and the upper
    /// wall. Wall particles are never members of an analysis, whatever their magnetic flag.
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let pos = [DVec3::ZERO, DVec3::Z * 1e-6, DVec3::Z * 2e-6];
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 3], SimBox::open())?
    ///     .with_magnetic(1)?
    ///     .with_walls(1..2, 2..3)?;
    /// assert_eq!(snap.member_count(), 1);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    ///
    /// # Errors
    /// [`AnalysisError::BadRange`] if a range leaves the arrays or the two ranges overlap.
    pub fn with_walls(
        mut self,
        lower: Range<usize>,
        upper: Range<usize>,
    ) -> Result<Self, AnalysisError> {
        self.lower_wall = lower;
        self.upper_wall = upper;
        self.check_ranges()?;
        Ok(self)
    }

    /// Selects the member particles of the analyses.
    ///
    /// ```
    /// use mrfluid::analysis::{Members, Snapshot};
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let pos = [DVec3::ZERO, DVec3::X * 1e-6];
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?.with_magnetic(0)?;
    /// assert_eq!(snap.clone().with_members(Members::Magnetic).member_count(), 0);
    /// assert_eq!(snap.member_count(), 2);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn with_members(mut self, members: Members) -> Self {
        self.members = members;
        self
    }

    fn check_ranges(&self) -> Result<(), AnalysisError> {
        let len = self.positions.len();
        let bad = |what: &'static str, r: &Range<usize>| AnalysisError::BadRange {
            what,
            start: r.start,
            end: r.end,
            len,
        };
        for (what, r) in [
            ("magnetic particles", &(0..self.n_magnetic)),
            ("lower wall", &self.lower_wall),
            ("upper wall", &self.upper_wall),
        ] {
            if r.start > r.end || r.end > len {
                return Err(bad(what, r));
            }
        }
        let (lo, hi) = (&self.lower_wall, &self.upper_wall);
        if lo.start.max(hi.start) < lo.end.min(hi.end) {
            return Err(bad("upper wall", hi));
        }
        Ok(())
    }

    /// Number of particles, members or not.
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let snap = Snapshot::new(&[DVec3::ZERO], &[1e-6], SimBox::open())?;
    /// assert_eq!(snap.len(), 1);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether there are no particles.
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::SimBox;
    /// assert!(Snapshot::new(&[], &[], SimBox::open())?.is_empty());
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Number of magnetic particles (indices `0..n_magnetic()`).
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let snap = Snapshot::new(&[DVec3::ZERO], &[1e-6], SimBox::open())?;
    /// assert_eq!(snap.n_magnetic(), 1);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn n_magnetic(&self) -> usize {
        self.n_magnetic
    }

    /// Number of member particles (see [`Members`]).
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let pos = [DVec3::ZERO, DVec3::Z * 1e-6];
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?.with_walls(1..2, 2..2)?;
    /// assert_eq!(snap.member_count(), 1);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn member_count(&self) -> usize {
        (0..self.len()).filter(|&i| self.is_member(i)).count()
    }

    /// The box.
    ///
    /// ```
    /// use mrfluid::analysis::Snapshot;
    /// use mrfluid::SimBox;
    /// let snap = Snapshot::new(&[], &[], SimBox::open())?;
    /// assert!(!snap.sim_box().has_walls());
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn sim_box(&self) -> &SimBox {
        &self.sim_box
    }

    fn wall_of(&self, i: usize) -> Option<Wall> {
        if self.lower_wall.contains(&i) {
            Some(Wall::Lower)
        } else if self.upper_wall.contains(&i) {
            Some(Wall::Upper)
        } else {
            None
        }
    }

    fn is_member(&self, i: usize) -> bool {
        self.wall_of(i).is_none()
            && match self.members {
                Members::NonWall => true,
                Members::Magnetic => i < self.n_magnetic,
            }
    }

    fn max_radius(&self) -> f64 {
        self.radii.iter().copied().fold(0.0, f64::max)
    }
}

/// One of the two walls of a slab.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wall {
    /// The wall at $z_\mathrm{lo}$.
    Lower,
    /// The wall at $z_\mathrm{hi}$.
    Upper,
}

/// The contact criterion $r_{ij} \le (R_i + R_j)(1 + \tau)$.
///
/// ```
/// use mrfluid::analysis::ContactRule;
/// let rule = ContactRule::new(0.05)?;
/// assert_eq!(rule.tolerance(), 0.05);
/// assert_eq!(ContactRule::default().tolerance(), 0.02);
/// assert!(ContactRule::new(f64::NAN).is_err());
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactRule {
    tolerance: f64,
}

impl ContactRule {
    /// The default relative tolerance $\tau = 0.02$: two spheres of radius $R$ touch up to a
    /// centre distance of $2.04 R$.
    pub const DEFAULT_TOLERANCE: f64 = 0.02;

    /// A rule with relative tolerance `tolerance` (dimensionless, $\ge 0$; 0 means touching
    /// or overlapping only).
    ///
    /// ```
    /// use mrfluid::analysis::ContactRule;
    /// assert_eq!(ContactRule::new(0.0)?.tolerance(), 0.0);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    ///
    /// # Errors
    /// [`ParameterError::Negative`] (inside [`AnalysisError::Parameter`]) for a negative,
    /// NaN or infinite tolerance.
    pub fn new(tolerance: f64) -> Result<Self, AnalysisError> {
        validate::non_negative("contact tolerance (relative)", tolerance)?;
        Ok(Self { tolerance })
    }

    /// The relative tolerance $\tau$.
    ///
    /// ```
    /// use mrfluid::analysis::ContactRule;
    /// assert_eq!(ContactRule::default().tolerance(), 0.02);
    /// ```
    #[must_use]
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The contact distance $(R_i + R_j)(1 + \tau)$ \[m\] of radii `r_i`, `r_j` \[m\].
    ///
    /// ```
    /// use mrfluid::analysis::ContactRule;
    /// let d = ContactRule::default().contact_distance(0.5e-6, 0.5e-6);
    /// assert!((d - 1.02e-6).abs() < 1e-20);
    /// ```
    #[must_use]
    pub fn contact_distance(&self, r_i: f64, r_j: f64) -> f64 {
        (r_i + r_j) * (1.0 + self.tolerance)
    }
}

impl Default for ContactRule {
    fn default() -> Self {
        Self {
            tolerance: Self::DEFAULT_TOLERANCE,
        }
    }
}

/// What a contact is between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactKind {
    /// Two member particles.
    ParticleParticle,
    /// A member particle (`i`) and a wall particle (`j`).
    ParticleWall(Wall),
}

/// One contact.
///
/// ```
/// use mrfluid::analysis::{contacts, ContactKind, ContactRule, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1e-6)];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
/// let c = &contacts(&snap, ContactRule::default()).contacts[0];
/// assert_eq!((c.i, c.j, c.kind), (0, 1, ContactKind::ParticleParticle));
/// assert!((c.bond.z - 1e-6).abs() < 1e-20 && (c.distance - 1e-6).abs() < 1e-20);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// A member particle.
    pub i: usize,
    /// The other particle: a member with `j > i`, or a wall particle.
    pub j: usize,
    /// What the contact is between.
    pub kind: ContactKind,
    /// Minimum-image bond $\mathbf r_j - \mathbf r_i$ \[m\].
    pub bond: DVec3,
    /// Centre distance $\lvert \mathbf r_j - \mathbf r_i \rvert$ \[m\].
    pub distance: f64,
}

/// All contacts of a snapshot under a [`ContactRule`].
///
/// ```
/// use mrfluid::analysis::{contacts, ContactRule, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 1.01e-6), DVec3::new(0.0, 0.0, 3e-6)];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 3], SimBox::open())?;
/// let c = contacts(&snap, ContactRule::default());
/// assert_eq!((c.particle_particle, c.particle_wall, c.members), (1, 0, 3));
/// assert!((c.mean_coordination() - 2.0 / 3.0).abs() < 1e-15);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct Contacts {
    /// Every contact, particle-particle ones with `i < j`, in no particular order.
    pub contacts: Vec<Contact>,
    /// Number of particle-particle contacts.
    pub particle_particle: usize,
    /// Number of particle-wall contacts (both walls).
    pub particle_wall: usize,
    /// Particle-wall contacts with the lower wall.
    pub lower_wall: usize,
    /// Particle-wall contacts with the upper wall.
    pub upper_wall: usize,
    /// Number of member particles.
    pub members: usize,
    /// The rule used.
    pub rule: ContactRule,
}

impl Contacts {
    /// Mean number of particle-particle contacts per member, $2 n_\mathrm{pp}/N$ (0 without
    /// members).
    ///
    /// ```
    /// use mrfluid::analysis::{contacts, ContactRule, Snapshot};
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let pos = [DVec3::ZERO, DVec3::X * 1e-6];
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
    /// assert_eq!(contacts(&snap, ContactRule::default()).mean_coordination(), 1.0);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn mean_coordination(&self) -> f64 {
        if self.members == 0 {
            0.0
        } else {
            2.0 * self.particle_particle as f64 / self.members as f64
        }
    }

    /// The particle-particle contacts within `max_angle_deg` degrees (in $[0, 90]$) of the
    /// axis `field_direction` (any non-zero length, either sense).
    ///
    /// ```
    /// use mrfluid::analysis::{contacts, ContactRule, Snapshot};
    /// use mrfluid::{glam::DVec3, SimBox};
    /// // a bond along z and one along x
    /// let pos = [DVec3::ZERO, DVec3::Z * 1e-6, DVec3::new(1e-6, 0.0, 1e-6)];
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 3], SimBox::open())?;
    /// let a = contacts(&snap, ContactRule::default()).aligned(DVec3::Z, 30.0)?;
    /// assert_eq!((a.aligned, a.total), (1, 2));
    /// assert_eq!(a.fraction, 0.5);
    /// assert!((a.particle_fraction - 2.0 / 3.0).abs() < 1e-15);
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    ///
    /// # Errors
    /// [`AnalysisError::BadDirection`] for a zero or non-finite direction;
    /// [`ParameterError::OutOfRange`] (inside [`AnalysisError::Parameter`]) for an angle
    /// outside $[0, 90]$ or NaN.
    pub fn aligned(
        &self,
        field_direction: DVec3,
        max_angle_deg: f64,
    ) -> Result<AlignedContacts, AnalysisError> {
        let e = unit("field direction", field_direction)?;
        if !(0.0..=90.0).contains(&max_angle_deg) {
            return Err(ParameterError::OutOfRange {
                name: "alignment angle [deg]",
                value: max_angle_deg,
                range: "[0, 90]",
            }
            .into());
        }
        let cos_min = max_angle_deg.to_radians().cos();
        let mut aligned = 0;
        let mut total = 0;
        let mut marked = std::collections::BTreeSet::new();
        for c in &self.contacts {
            if c.kind != ContactKind::ParticleParticle {
                continue;
            }
            total += 1;
            if c.bond.dot(e).abs() >= cos_min * c.distance {
                aligned += 1;
                marked.insert(c.i);
                marked.insert(c.j);
            }
        }
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        Ok(AlignedContacts {
            aligned,
            total,
            fraction: ratio(aligned, total),
            particles_aligned: marked.len(),
            particle_fraction: ratio(marked.len(), self.members),
            max_angle_deg,
        })
    }
}

/// Aligned contacts (see [`Contacts::aligned`]).
///
/// ```
/// use mrfluid::analysis::{contacts, ContactRule, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::Z * 1e-6];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
/// let a = contacts(&snap, ContactRule::default()).aligned(DVec3::X, 30.0)?;
/// assert_eq!((a.aligned, a.fraction, a.particle_fraction), (0, 0.0, 0.0));
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[must_use]
pub struct AlignedContacts {
    /// Particle-particle contacts within the angle.
    pub aligned: usize,
    /// All particle-particle contacts.
    pub total: usize,
    /// `aligned / total` (0 without contacts).
    pub fraction: f64,
    /// Members with at least one aligned contact.
    pub particles_aligned: usize,
    /// `particles_aligned` over the members (0 without members): the fraction of particles
    /// that have a bond along the field.
    pub particle_fraction: f64,
    /// The angle used \[deg\].
    pub max_angle_deg: f64,
}

/// All contacts of `snapshot` under `rule`. $O(N)$ through the cell list.
///
/// ```
/// use mrfluid::analysis::{contacts, ContactRule, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// // two spheres touching through the periodic x face of a 10 um box
/// let b = SimBox::slab(10e-6, 10e-6, 0.0, 5e-6)?;
/// let pos = [DVec3::new(0.3e-6, 5e-6, 2e-6), DVec3::new(9.3e-6, 5e-6, 2e-6)];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 2], b)?;
/// let c = contacts(&snap, ContactRule::default());
/// assert_eq!(c.particle_particle, 1);
/// assert!((c.contacts[0].bond.x + 1e-6).abs() < 1e-18);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn contacts(snapshot: &Snapshot<'_>, rule: ContactRule) -> Contacts {
    let mut out = Contacts {
        contacts: Vec::new(),
        particle_particle: 0,
        particle_wall: 0,
        lower_wall: 0,
        upper_wall: 0,
        members: snapshot.member_count(),
        rule,
    };
    let r_max = snapshot.max_radius();
    let skin = listing_margin(2.0 * r_max * rule.tolerance, r_max);
    for (a, b) in candidate_pairs(snapshot.positions, snapshot.radii, &snapshot.sim_box, skin) {
        let (ma, mb) = (snapshot.is_member(a), snapshot.is_member(b));
        let (i, j, kind) = match (ma, mb) {
            (true, true) => (a.min(b), a.max(b), ContactKind::ParticleParticle),
            (true, false) => match snapshot.wall_of(b) {
                Some(w) => (a, b, ContactKind::ParticleWall(w)),
                None => continue,
            },
            (false, true) => match snapshot.wall_of(a) {
                Some(w) => (b, a, ContactKind::ParticleWall(w)),
                None => continue,
            },
            (false, false) => continue,
        };
        let bond = snapshot
            .sim_box
            .minimum_image(snapshot.positions[j] - snapshot.positions[i]);
        let distance = bond.length();
        if distance <= rule.contact_distance(snapshot.radii[i], snapshot.radii[j]) {
            match kind {
                ContactKind::ParticleParticle => out.particle_particle += 1,
                ContactKind::ParticleWall(w) => {
                    out.particle_wall += 1;
                    match w {
                        Wall::Lower => out.lower_wall += 1,
                        Wall::Upper => out.upper_wall += 1,
                    }
                }
            }
            out.contacts.push(Contact {
                i,
                j,
                kind,
                bond,
                distance,
            });
        }
    }
    out
}

/// How clusters are linked.
///
/// ```
/// use mrfluid::analysis::{ContactRule, Linkage};
/// let by_contact = Linkage::Contact(ContactRule::default());
/// let by_distance = Linkage::Distance(1.1e-6);
/// assert_ne!(by_contact, by_distance);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Linkage {
    /// Linked when in contact under the rule.
    Contact(ContactRule),
    /// Linked when the minimum-image centre distance is at most this cut-off \[m\].
    Distance(f64),
}

/// A chain: a cluster whose link graph is a path.
///
/// ```
/// use mrfluid::analysis::{clusters, ContactRule, Linkage, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// // three touching spheres along x, field along z
/// let pos: Vec<DVec3> = (0..3).map(|k| DVec3::X * (k as f64 * 1e-6)).collect();
/// let snap = Snapshot::new(&pos, &[0.5e-6; 3], SimBox::open())?;
/// let r = clusters(&snap, Linkage::Contact(ContactRule::default()), DVec3::Z)?;
/// let chain = &r.chains[0];
/// assert_eq!(chain.length, 3);
/// assert!(chain.cos_to_field.abs() < 1e-15);
/// assert!((chain.angle_deg - 90.0).abs() < 1e-12);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// Index of the cluster in [`ClusterReport::clusters`].
    pub cluster: usize,
    /// Number of particles.
    pub length: usize,
    /// The particles in path order, from one end to the other.
    pub path: Vec<usize>,
    /// End-to-end vector \[m\], summed over the minimum-image bonds along the path.
    pub end_to_end: DVec3,
    /// $\lvert \hat{\mathbf u} \cdot \hat{\mathbf e} \rvert$ of the end-to-end direction and
    /// the field axis, in $[0, 1]$.
    pub cos_to_field: f64,
    /// The angle between the chain axis and the field axis \[deg\], in $[0, 90]$.
    pub angle_deg: f64,
}

/// A cluster: a connected component of the members.
///
/// ```
/// use mrfluid::analysis::{clusters, ContactRule, Linkage, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::Z * 1e-6];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
/// let r = clusters(&snap, Linkage::Contact(ContactRule::default()), DVec3::Z)?;
/// let c = &r.clusters[0];
/// assert_eq!((c.members.len(), c.links), (2, 1));
/// assert_eq!(c.chain, Some(0));
/// assert!(!c.spans_gap());
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Cluster {
    /// Member particle indices, ascending.
    pub members: Vec<usize>,
    /// Links between members (contacts or pairs within the cut-off).
    pub links: usize,
    /// Whether it touches the lower wall (a wall particle or the plane).
    pub touches_lower: bool,
    /// Whether it touches the upper wall.
    pub touches_upper: bool,
    /// Index into [`ClusterReport::chains`] if the cluster is a chain.
    pub chain: Option<usize>,
}

impl Cluster {
    /// Whether the cluster touches both walls.
    ///
    /// ```
    /// use mrfluid::analysis::{clusters, ContactRule, Linkage, Snapshot};
    /// use mrfluid::{glam::DVec3, SimBox};
    /// // a chain of three from plane to plane of a 3 um gap
    /// let b = SimBox::slab(10e-6, 10e-6, 0.0, 3e-6)?;
    /// let pos: Vec<DVec3> = (0..3).map(|k| DVec3::new(5e-6, 5e-6, 0.5e-6 + k as f64 * 1e-6)).collect();
    /// let snap = Snapshot::new(&pos, &[0.5e-6; 3], b)?;
    /// let r = clusters(&snap, Linkage::Contact(ContactRule::default()), DVec3::Z)?;
    /// assert!(r.clusters[0].spans_gap());
    /// assert_eq!(r.spanning, 1);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[must_use]
    pub fn spans_gap(&self) -> bool {
        self.touches_lower && self.touches_upper
    }
}

/// Clusters and chains of a snapshot (see [`clusters`]).
///
/// ```
/// use mrfluid::analysis::{clusters, Linkage, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// // two pairs 5 um apart, linked by a 1.5 um cut-off
/// let pos = [DVec3::ZERO, DVec3::X * 1.2e-6, DVec3::Y * 5e-6, DVec3::new(0.0, 6e-6, 0.0)];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 4], SimBox::open())?;
/// let r = clusters(&snap, Linkage::Distance(1.5e-6), DVec3::Z)?;
/// assert_eq!((r.clusters.len(), r.chains.len(), r.largest), (2, 2, 2));
/// assert_eq!(r.mean_chain_length(), 2.0);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct ClusterReport {
    /// The clusters, ordered by their smallest member index.
    pub clusters: Vec<Cluster>,
    /// For each particle, its cluster index (`None` for walls and non-members).
    pub cluster_of: Vec<Option<usize>>,
    /// The chains (clusters of at least two particles whose link graph is a path).
    pub chains: Vec<Chain>,
    /// Size of the largest cluster (0 without members).
    pub largest: usize,
    /// Number of clusters touching both walls.
    pub spanning: usize,
}

impl ClusterReport {
    /// Mean chain length in particles (0 without chains).
    ///
    /// ```
    /// use mrfluid::analysis::{clusters, Linkage, Snapshot};
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let snap = Snapshot::new(&[DVec3::ZERO], &[0.5e-6], SimBox::open())?;
    /// let r = clusters(&snap, Linkage::Distance(1e-6), DVec3::Z)?;
    /// assert_eq!((r.clusters.len(), r.chains.len(), r.mean_chain_length()), (1, 0, 0.0));
    /// # Ok::<(), mrfluid::analysis::AnalysisError>(())
    /// ```
    #[must_use]
    pub fn mean_chain_length(&self) -> f64 {
        if self.chains.is_empty() {
            0.0
        } else {
            self.chains.iter().map(|c| c.length).sum::<usize>() as f64 / self.chains.len() as f64
        }
    }
}

/// Clusters of the members of `snapshot` under `linkage`, their chains with the orientation
/// relative to `field_direction` (any non-zero length), and the gap-spanning clusters.
/// $O(N)$ through the cell list plus a union-find.
///
/// ```
/// use mrfluid::analysis::{clusters, ContactRule, Linkage, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// // a T of four touching spheres is one cluster, but not a chain (not a path)
/// let pos = [DVec3::ZERO, DVec3::X * 1e-6, -DVec3::X * 1e-6, DVec3::Z * 1e-6];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 4], SimBox::open())?;
/// let r = clusters(&snap, Linkage::Contact(ContactRule::default()), DVec3::Z)?;
/// assert_eq!((r.clusters.len(), r.chains.len(), r.largest), (1, 0, 4));
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
///
/// # Errors
/// [`AnalysisError::BadDirection`] for a zero or non-finite field direction;
/// [`ParameterError::NotPositive`] (inside [`AnalysisError::Parameter`]) for a cut-off that
/// is not positive and finite.
pub fn clusters(
    snapshot: &Snapshot<'_>,
    linkage: Linkage,
    field_direction: DVec3,
) -> Result<ClusterReport, AnalysisError> {
    let e = unit("field direction", field_direction)?;
    let n = snapshot.len();
    // Links (member-member) and wall touches.
    let mut links: Vec<(usize, usize, DVec3)> = Vec::new();
    let mut touch_lower = vec![false; n];
    let mut touch_upper = vec![false; n];
    let plane_reach: Box<dyn Fn(usize) -> f64> = match linkage {
        Linkage::Contact(rule) => {
            for c in contacts(snapshot, rule).contacts {
                match c.kind {
                    ContactKind::ParticleParticle => links.push((c.i, c.j, c.bond)),
                    ContactKind::ParticleWall(Wall::Lower) => touch_lower[c.i] = true,
                    ContactKind::ParticleWall(Wall::Upper) => touch_upper[c.i] = true,
                }
            }
            let radii = snapshot.radii;
            Box::new(move |i| radii[i] * (1.0 + rule.tolerance))
        }
        Linkage::Distance(cutoff) => {
            let cutoff = positive("cluster cut-off [m]", cutoff)?;
            let pseudo = vec![0.5 * cutoff; n];
            let skin = listing_margin(0.0, cutoff);
            for (a, b) in candidate_pairs(snapshot.positions, &pseudo, &snapshot.sim_box, skin) {
                let (i, j) = (a.min(b), a.max(b));
                let bond = snapshot
                    .sim_box
                    .minimum_image(snapshot.positions[j] - snapshot.positions[i]);
                if !(bond.length() <= cutoff) {
                    continue;
                }
                match (snapshot.is_member(i), snapshot.is_member(j)) {
                    (true, true) => links.push((i, j, bond)),
                    (true, false) => mark_wall(snapshot, i, j, &mut touch_lower, &mut touch_upper),
                    (false, true) => mark_wall(snapshot, j, i, &mut touch_lower, &mut touch_upper),
                    (false, false) => {}
                }
            }
            Box::new(move |_| 0.5 * cutoff)
        }
    };
    if snapshot.sim_box.has_walls() {
        let (z_lo, z_hi) = (snapshot.sim_box.z_lo(), snapshot.sim_box.z_hi());
        for i in (0..n).filter(|&i| snapshot.is_member(i)) {
            let z = snapshot.positions[i].z;
            let reach = plane_reach(i);
            touch_lower[i] |= z - z_lo <= reach;
            touch_upper[i] |= z_hi - z <= reach;
        }
    }

    // Union-find over the members.
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for &(i, j, _) in &links {
        let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
        if ri != rj {
            parent[ri.max(rj)] = ri.min(rj);
        }
    }
    let mut cluster_of: Vec<Option<usize>> = vec![None; n];
    let mut clusters: Vec<Cluster> = Vec::new();
    let mut root_cluster: Vec<Option<usize>> = vec![None; n];
    for i in (0..n).filter(|&i| snapshot.is_member(i)) {
        let root = find(&mut parent, i);
        let k = *root_cluster[root].get_or_insert_with(|| {
            clusters.push(Cluster {
                members: Vec::new(),
                links: 0,
                touches_lower: false,
                touches_upper: false,
                chain: None,
            });
            clusters.len() - 1
        });
        cluster_of[i] = Some(k);
        let c = &mut clusters[k];
        c.members.push(i);
        c.touches_lower |= touch_lower[i];
        c.touches_upper |= touch_upper[i];
    }
    // Adjacency (for the path test and the walk).
    let mut degree = vec![0usize; n];
    let mut adjacency: Vec<Vec<(usize, DVec3)>> = vec![Vec::new(); n];
    for &(i, j, bond) in &links {
        degree[i] += 1;
        degree[j] += 1;
        adjacency[i].push((j, bond));
        adjacency[j].push((i, -bond));
        if let Some(k) = cluster_of[i] {
            clusters[k].links += 1;
        }
    }
    let mut chains = Vec::new();
    for (k, c) in clusters.iter_mut().enumerate() {
        let size = c.members.len();
        let is_path = size >= 2 && c.links == size - 1 && c.members.iter().all(|&i| degree[i] <= 2);
        if !is_path {
            continue;
        }
        let Some(&start) = c.members.iter().find(|&&i| degree[i] == 1) else {
            continue;
        };
        let mut path = Vec::with_capacity(size);
        let mut end_to_end = DVec3::ZERO;
        let (mut prev, mut at) = (usize::MAX, start);
        path.push(at);
        while let Some(&(next, bond)) = adjacency[at].iter().find(|(j, _)| *j != prev) {
            end_to_end += bond;
            prev = at;
            at = next;
            path.push(at);
        }
        let len = end_to_end.length();
        let cos_to_field = if len > 0.0 {
            (end_to_end.dot(e) / len).abs().min(1.0)
        } else {
            1.0
        };
        c.chain = Some(chains.len());
        chains.push(Chain {
            cluster: k,
            length: size,
            path,
            end_to_end,
            cos_to_field,
            angle_deg: cos_to_field.acos().to_degrees(),
        });
    }
    let largest = clusters.iter().map(|c| c.members.len()).max().unwrap_or(0);
    let spanning = clusters.iter().filter(|c| c.spans_gap()).count();
    Ok(ClusterReport {
        clusters,
        cluster_of,
        chains,
        largest,
        spanning,
    })
}

fn mark_wall(
    snapshot: &Snapshot<'_>,
    member: usize,
    other: usize,
    lo: &mut [bool],
    hi: &mut [bool],
) {
    match snapshot.wall_of(other) {
        Some(Wall::Lower) => lo[member] = true,
        Some(Wall::Upper) => hi[member] = true,
        None => {}
    }
}

/// The radial distribution function $g(r)$ of the members (see [`radial_distribution`]).
///
/// ```
/// use mrfluid::analysis::{radial_distribution, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::X * 1.2e-6];
/// let snap = Snapshot::new(&pos, &[0.1e-6; 2], SimBox::open())?;
/// let g = radial_distribution(&snap, 2e-6, 4, Some(1e-15))?;
/// assert_eq!(g.counts, vec![0, 0, 1, 0]);
/// assert!((g.bin_width - 0.5e-6).abs() < 1e-20);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct Rdf {
    /// Bin centres \[m\].
    pub r: Vec<f64>,
    /// $g(r)$ per bin.
    pub g: Vec<f64>,
    /// Unordered pairs per bin.
    pub counts: Vec<u64>,
    /// Bin width \[m\].
    pub bin_width: f64,
    /// Members $N$.
    pub particles: usize,
    /// The normalising volume $V$ \[m^3\].
    pub volume: f64,
    /// Number density $N/V$ [1/m^3].
    pub density: f64,
}

/// $g(r)$ of the members on `bins` equal bins of $[0, r_\mathrm{max}]$, `r_max` \[m\].
///
/// Normalised by the ideal-gas count of unordered pairs,
/// $g_k = n_k / (N(N - 1) \Delta V_k f_k / (2V))$, with $\Delta V_k$ the volume of the
/// spherical shell of bin $k$ and $V$ = `volume` \[m^3\] if given, else the box volume
/// ([`SimBox::volume`]; an open box needs `volume`). In a slab the walls cut off pairs: for
/// centres spread uniformly over the gap $h$ only the fraction $1 - r/(2h)$ of a shell at
/// $r \le h$ lies between the walls, and $f_k$ is that fraction averaged over the shell
/// (exact for an ideal gas, so $g \to 1$ for an uncorrelated fluid); elsewhere $f_k = 1$,
/// and a finite open sample shows the deficit of its surface at large $r$.
///
/// ```
/// use mrfluid::analysis::{radial_distribution, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// // a simple cubic lattice of spacing 1 um in a periodic 4 x 4 um slab of gap 4 um:
/// // 6 first neighbours per site, each pair once: 64 * 6 / 2 pairs near r = 1 um
/// let b = SimBox::slab(4e-6, 4e-6, 0.0, 4e-6)?;
/// let mut pos = Vec::new();
/// for i in 0..4 { for j in 0..4 { for k in 0..4 {
///     pos.push(DVec3::new(i as f64, j as f64, k as f64 + 0.5) * 1e-6);
/// } } }
/// let snap = Snapshot::new(&pos, &[0.1e-6; 64], b)?;
/// let g = radial_distribution(&snap, 1.1e-6, 2, None)?;
/// // z is not periodic: the 16 columns have 3 bonds along z, not 4
/// assert_eq!(g.counts, vec![0, 64 * 6 / 2 - 16]);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// [`ParameterError::NotPositive`] for `r_max` or `volume` not positive and finite;
/// [`AnalysisError::BadBins`]; [`AnalysisError::CutoffTooLong`] when `r_max` exceeds half a
/// periodic length (or, in a slab, the gap); [`AnalysisError::VolumeRequired`] for an open
/// box without `volume`; [`AnalysisError::TooFewParticles`] below two members.
pub fn radial_distribution(
    snapshot: &Snapshot<'_>,
    r_max: f64,
    bins: usize,
    volume: Option<f64>,
) -> Result<Rdf, AnalysisError> {
    let r_max = positive("g(r) range r_max [m]", r_max)?;
    if bins == 0 || bins > MAX_BINS {
        return Err(AnalysisError::BadBins { bins });
    }
    check_cutoff(&snapshot.sim_box, r_max)?;
    let slab_gap = snapshot.sim_box.has_walls().then(|| snapshot.sim_box.gap());
    if let Some(h) = slab_gap {
        if r_max > h {
            return Err(AnalysisError::CutoffTooLong {
                cutoff: r_max,
                limit: h,
                what: "the wall gap",
            });
        }
    }
    let volume = match volume {
        Some(v) => positive("normalising volume [m^3]", v)?,
        None => snapshot
            .sim_box
            .volume()
            .ok_or(AnalysisError::VolumeRequired)?,
    };
    let members = member_positions(snapshot);
    let n = members.len();
    if n < 2 {
        return Err(AnalysisError::TooFewParticles {
            measure: "g(r)",
            needed: 2,
            got: n,
        });
    }
    let width = r_max / bins as f64;
    let mut counts = vec![0u64; bins];
    for_pairs_within(&members, &snapshot.sim_box, r_max, |d| {
        let r = d.length();
        let k = ((r / width) as usize).min(bins - 1);
        counts[k] += 1;
    });
    let pairs_per_volume = n as f64 * (n as f64 - 1.0) / (2.0 * volume);
    // Shell volume times the mean in-slab fraction: the integral of 4 pi r^2 (1 - r/(2h)).
    let shell = |r: f64| match slab_gap {
        Some(h) => 4.0 * std::f64::consts::PI * (r.powi(3) / 3.0 - r.powi(4) / (8.0 * h)),
        None => 4.0 * std::f64::consts::PI * r.powi(3) / 3.0,
    };
    let r: Vec<f64> = (0..bins).map(|k| (k as f64 + 0.5) * width).collect();
    let g = (0..bins)
        .map(|k| {
            let ideal =
                pairs_per_volume * (shell((k + 1) as f64 * width) - shell(k as f64 * width));
            counts[k] as f64 / ideal
        })
        .collect();
    Ok(Rdf {
        r,
        g,
        counts,
        bin_width: width,
        particles: n,
        volume,
        density: n as f64 / volume,
    })
}

/// Distribution of pair orientations relative to the field (see [`pair_orientation`]).
///
/// ```
/// use mrfluid::analysis::{pair_orientation, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::Z * 1e-6];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
/// let a = pair_orientation(&snap, 1.5e-6, DVec3::Z, 2)?;
/// assert_eq!((a.pairs, a.counts.clone()), (1, vec![0, 1]));
/// assert_eq!(a.density, vec![0.0, 2.0]);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct AngularDistribution {
    /// Bin centres in $\lvert\cos\theta\rvert$, on $[0, 1]$.
    pub cos_theta: Vec<f64>,
    /// Pairs per bin.
    pub counts: Vec<u64>,
    /// Probability density in $\lvert\cos\theta\rvert$: 1 in every bin for isotropic pairs
    /// (all zero without pairs).
    pub density: Vec<f64>,
    /// Pairs within the cut-off.
    pub pairs: usize,
}

/// Histogram of $\lvert\cos\theta\rvert = \lvert \hat{\mathbf r}_{ij} \cdot \hat{\mathbf e}
/// \rvert$ on `bins` equal bins of $[0, 1]$, over the member pairs with minimum-image centre
/// distance at most `cutoff` \[m\]; $\hat{\mathbf e}$ is `field_direction` normalised. Pairs
/// are unordered, so only the axis counts. An isotropic fluid gives a flat density of 1;
/// chains along the field pile up at $\lvert\cos\theta\rvert = 1$.
///
/// ```
/// use mrfluid::analysis::{pair_orientation, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// // a chain of 4 along x: 3 + 2 + 1 pairs within 3.5 um, all at cos = 0
/// let pos: Vec<DVec3> = (0..4).map(|k| DVec3::X * (k as f64 * 1e-6)).collect();
/// let snap = Snapshot::new(&pos, &[0.5e-6; 4], SimBox::open())?;
/// let a = pair_orientation(&snap, 3.5e-6, DVec3::Z, 10)?;
/// assert_eq!((a.pairs, a.counts[0]), (6, 6));
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
///
/// # Errors
/// [`ParameterError::NotPositive`] for a cut-off that is not positive and finite;
/// [`AnalysisError::BadBins`]; [`AnalysisError::BadDirection`];
/// [`AnalysisError::CutoffTooLong`] beyond half a periodic length.
pub fn pair_orientation(
    snapshot: &Snapshot<'_>,
    cutoff: f64,
    field_direction: DVec3,
    bins: usize,
) -> Result<AngularDistribution, AnalysisError> {
    let cutoff = positive("pair cut-off [m]", cutoff)?;
    let e = unit("field direction", field_direction)?;
    if bins == 0 || bins > MAX_BINS {
        return Err(AnalysisError::BadBins { bins });
    }
    check_cutoff(&snapshot.sim_box, cutoff)?;
    let members = member_positions(snapshot);
    let mut counts = vec![0u64; bins];
    let mut pairs = 0usize;
    for_pairs_within(&members, &snapshot.sim_box, cutoff, |d| {
        let r = d.length();
        if r > 0.0 {
            let c = (d.dot(e) / r).abs().min(1.0);
            counts[((c * bins as f64) as usize).min(bins - 1)] += 1;
            pairs += 1;
        }
    });
    let density = counts
        .iter()
        .map(|&c| {
            if pairs == 0 {
                0.0
            } else {
                c as f64 * bins as f64 / pairs as f64
            }
        })
        .collect();
    Ok(AngularDistribution {
        cos_theta: (0..bins).map(|k| (k as f64 + 0.5) / bins as f64).collect(),
        counts,
        density,
        pairs,
    })
}

/// A one-line structure summary: contacts, clusters, chains, alignment and spanning.
///
/// ```
/// use mrfluid::analysis::{summary, ContactRule, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos: Vec<DVec3> = (0..4).map(|k| DVec3::Z * (k as f64 * 1e-6)).collect();
/// let snap = Snapshot::new(&pos, &[0.5e-6; 4], SimBox::open())?;
/// let s = summary(&snap, ContactRule::default(), DVec3::Z, 30.0)?;
/// assert_eq!((s.particle_particle, s.clusters, s.chains, s.largest_cluster), (3, 1, 1, 4));
/// assert_eq!(s.aligned_fraction, 1.0);
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[must_use]
pub struct StructureSummary {
    /// Member particles.
    pub members: usize,
    /// Particle-particle contacts.
    pub particle_particle: usize,
    /// Particle-wall contacts.
    pub particle_wall: usize,
    /// Clusters (by contact).
    pub clusters: usize,
    /// Largest cluster size.
    pub largest_cluster: usize,
    /// Chains.
    pub chains: usize,
    /// Mean chain length in particles (0 without chains).
    pub mean_chain_length: f64,
    /// Fraction of particle-particle contacts within the angle of the field.
    pub aligned_fraction: f64,
    /// Fraction of members with an aligned contact.
    pub aligned_particle_fraction: f64,
    /// Gap-spanning clusters.
    pub spanning: usize,
}

/// [`contacts`], [`clusters`] (linked by the same contacts) and [`Contacts::aligned`] in one
/// call, for a field along `field_direction` and alignment within `max_angle_deg` \[deg\].
///
/// ```
/// use mrfluid::analysis::{summary, ContactRule, Snapshot};
/// use mrfluid::{glam::DVec3, SimBox};
/// let pos = [DVec3::ZERO, DVec3::X * 1e-6];
/// let snap = Snapshot::new(&pos, &[0.5e-6; 2], SimBox::open())?;
/// let s = summary(&snap, ContactRule::default(), DVec3::Z, 30.0)?;
/// assert_eq!((s.aligned_fraction, s.mean_chain_length), (0.0, 2.0));
/// # Ok::<(), mrfluid::analysis::AnalysisError>(())
/// ```
///
/// # Errors
/// As [`Contacts::aligned`].
pub fn summary(
    snapshot: &Snapshot<'_>,
    rule: ContactRule,
    field_direction: DVec3,
    max_angle_deg: f64,
) -> Result<StructureSummary, AnalysisError> {
    let c = contacts(snapshot, rule);
    let aligned = c.aligned(field_direction, max_angle_deg)?;
    let cl = clusters(snapshot, Linkage::Contact(rule), field_direction)?;
    Ok(StructureSummary {
        members: c.members,
        particle_particle: c.particle_particle,
        particle_wall: c.particle_wall,
        clusters: cl.clusters.len(),
        largest_cluster: cl.largest,
        chains: cl.chains.len(),
        mean_chain_length: cl.mean_chain_length(),
        aligned_fraction: aligned.fraction,
        aligned_particle_fraction: aligned.particle_fraction,
        spanning: cl.spanning,
    })
}

// ---------------------------------------------------------------------------------------
// helpers

/// A listing margin a little above `extra` \[m\] (by 1e-9 of `scale` \[m\]), so that pairs
/// exactly at the criterion are listed despite the cell list's strict comparison.
fn listing_margin(extra: f64, scale: f64) -> f64 {
    extra * (1.0 + 1e-9) + 1e-9 * scale
}

/// Candidate pairs `(i, j)` with minimum-image distance below `R_i + R_j + skin`, all
/// particles (none fixed).
fn candidate_pairs(
    positions: &[DVec3],
    radii: &[f64],
    sim_box: &SimBox,
    skin: f64,
) -> Vec<(usize, usize)> {
    if positions.len() < 2 {
        return Vec::new();
    }
    // The skin is finite and non-negative by construction.
    let Ok(mut list) = NeighbourList::new(skin) else {
        return Vec::new();
    };
    list.rebuild(positions, radii, positions.len(), sim_box);
    list.pairs()
        .iter()
        .map(|&(i, j)| (i as usize, j as usize))
        .collect()
}

/// Calls `f` with the minimum-image separation of every unordered pair of `positions`
/// within `cutoff` \[m\].
fn for_pairs_within(positions: &[DVec3], sim_box: &SimBox, cutoff: f64, mut f: impl FnMut(DVec3)) {
    let pseudo = vec![0.5 * cutoff; positions.len()];
    let skin = listing_margin(0.0, cutoff);
    for (i, j) in candidate_pairs(positions, &pseudo, sim_box, skin) {
        let d = sim_box.minimum_image(positions[j] - positions[i]);
        if d.length() <= cutoff {
            f(d);
        }
    }
}

fn member_positions(snapshot: &Snapshot<'_>) -> Vec<DVec3> {
    (0..snapshot.len())
        .filter(|&i| snapshot.is_member(i))
        .map(|i| snapshot.positions[i])
        .collect()
}

fn check_cutoff(sim_box: &SimBox, cutoff: f64) -> Result<(), AnalysisError> {
    if let Some((lx, ly)) = sim_box.periodic_lengths() {
        let half_length = 0.5 * lx.min(ly);
        if cutoff > half_length {
            return Err(AnalysisError::CutoffTooLong {
                cutoff,
                limit: half_length,
                what: "half the smallest periodic length",
            });
        }
    }
    Ok(())
}

fn positive(name: &'static str, value: f64) -> Result<f64, AnalysisError> {
    Ok(validate::positive(name, value)?)
}

fn unit(name: &'static str, v: DVec3) -> Result<DVec3, AnalysisError> {
    let len = v.length();
    if !(len > 0.0 && len.is_finite()) {
        return Err(AnalysisError::BadDirection {
            name,
            x: v.x,
            y: v.y,
            z: v.z,
        });
    }
    Ok(v / len)
}
