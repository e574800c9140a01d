//! Magnetic boundaries of a gap: dipole sums that are periodic in $x$ and $y$, with
//! non-magnetic surroundings or ideal magnetic poles beyond the walls, and fully periodic
//! sums.
//!
//! # The boundaries and what the applied field means
//! The paper's scene is a gap between two walls at $z_\mathrm{lo}$ and $z_\mathrm{hi}$
//! (height $h$), periodic in $x$ and $y$ with periods $L_x$, $L_y$ (Sec. 2). Its magnetic
//! sums can be closed in three ways ([`MagneticBoundary`]):
//!
//! - **Open**: the particles in the box are a finite sample in vacuum (Table 1, Figs. 2-3);
//!   the applied field $\mathbf B_\mathrm{a}$ is the uniform field far away.
//! - **Slab, non-magnetic surroundings** ([`Periodicity::Slab`]): the dipoles and all their
//!   images $\mathbf r_j + (n_1L_x, n_2L_y, 0)$ in vacuum (or oil, $\mu_r = 1$) on both sides.
//!   The two-dimensional lattice sum converges absolutely, so there is no shape term to
//!   choose. $\mathbf B_\mathrm{a}$ is the uniform field far outside the layer. Inside the
//!   layer the mean field is $\langle\mathbf H\rangle = \mathbf H_\mathrm{a} - \langle M_z\rangle\hat z$
//!   (demagnetizing factor 1 along the normal, 0 in the plane), so $M_\mathrm{MRF}$ and
//!   $\mu_{r,\mathrm{dif}} = 1 + \mu_0\\,\mathrm dM/\mathrm dB_\mathrm{a}$ of a field along $z$
//!   are those of the layer as a whole ("apparent"): with the fluid's own susceptibility
//!   $\chi$ a field along $z$ gives $M = \chi H_\mathrm{a}/(1+\chi)$.
//! - **Ideal poles** ([`Periodicity::Poles`]): walls of $\mu\to\infty$ (the iron of a clutch
//!   or a closed-circuit rheometer). The magnetic scalar potential is constant on each pole,
//!   so a dipole $\mathbf m$ at height $z$ has the image $(-m_x, -m_y, m_z)$ at the mirror
//!   point in each pole; the images of both poles make a system periodic in $z$ with period
//!   $2h$. Summed as a fully periodic system with metallic boundary it gives the gap's
//!   field; the mean $H$ in the gap equals the applied $H_\mathrm{gap}$, so here
//!   $\mathbf B_\mathrm{a} = \mu_0\mathbf H_\mathrm{gap}$ is the magnetomotive force of the coil
//!   over the gap (ampere-turns per gap height, times $\mu_0$) and the flux density through
//!   the gap is $B = \mu_0(H_\mathrm{gap} + M_z)$: the $B$-$H$ curve that closed-circuit
//!   measurements and data sheets report, with no demagnetization correction.
//! - **Fully periodic** ([`Periodicity::Full`]): a bulk sample, metallic ("tinfoil") boundary;
//!   the mean $H$ equals the applied $H$.
//!
//! # The sums
//! Every periodic boundary is computed as a fully periodic dipolar Ewald sum (metallic
//! boundary), with field $\mathbf H_i = \mathbf H_i^{\mathrm{real}} + \mathbf H_i^{\mathrm{rec}} +
//! \frac{\alpha^3}{3\pi^{3/2}}\mathbf m_{i}$ (the last term removes the particle's own
//! screened field from the wave-vector sum):
//! $$ \mathbf H_i^{\mathrm{real}} = \frac{1}{4\pi}\sum_{\mathbf n}\sum_j{}^{\prime}
//!    \Big[B_2(r)(\mathbf m_j\cdot\mathbf r)\mathbf r - B_1(r)\mathbf m_j\Big]\_{\mathbf r = \mathbf r_i-\mathbf r_j-\mathbf n},
//!    \qquad
//!    \mathbf H_i^{\mathrm{rec}} = -\frac{1}{V}\sum_{\mathbf k\ne0}\frac{e^{-k^2/4\alpha^2}}{k^2}
//!    \mathbf k\\,\operatorname{Re}\big[(\mathbf k\cdot\mathbf S(\mathbf k))e^{i\mathbf k\cdot\mathbf r_i}\big], $$
//! with $\mathbf S(\mathbf k) = \sum_j\mathbf m_je^{-i\mathbf k\cdot\mathbf r_j}$,
//! $B_1 = [\operatorname{erfc}(\alpha r) + \frac{2\alpha r}{\sqrt\pi}e^{-\alpha^2r^2}]/r^3$ and $B_2$
//! as in [`crate::dipole`]'s screened relatives (Wang and Holm 2001). The primed sum skips
//! $j = i$ at $\mathbf n = 0$. $\mathbf B = \mu_0\mathbf H$, and the force is
//! $\mathbf F_i = \mu_0\nabla(\mathbf m_i\cdot\mathbf H)(\mathbf r_i)$ at fixed moments (Eq. 4).
//!
//! - *Poles*: the sum runs over the particles and their mirror images in the lower pole,
//!   in a box of height $2h$. The mesh spreads the particles alone: the images' source
//!   density is the particles' one mirrored in the pole planes and negated, exactly (the
//!   B-spline weights of a mirrored point are the mirrored weights), so it is filled in
//!   after the transforms along $x$ and $y$ (`pme.rs`, `Pme::set_mirror`).
//! - *Slab*: the box is padded with vacuum to height $L_z = h + g$; the fully periodic sum
//!   then holds the layer plus copies at $\pm L_z, \pm 2L_z, \dots$ and, summed with
//!   metallic boundary, a uniform field $\langle M_z\rangle = \sum_jm_{j,z}/(L_xL_yL_z)$ along
//!   $z$. Both are subtracted: the uniform field exactly, the copies by the dipolar layer
//!   correction (`layer.rs`: a separable Fourier sum, exponentially convergent in the gap
//!   $g$).
//!
//! The wave-vector sum is either the plain sum ([`Reciprocal::Exact`], the reference) or a
//! smooth particle-mesh Ewald sum with FFTs ([`Reciprocal::Mesh`], the fast method).

use glam::{DMat2, DMat3, DVec3};

use std::f64::consts::PI;

use crate::consts::MU0;
use crate::error::ParameterError;
use crate::geometry::SimBox;

use super::FieldOperator;

mod kspace;
mod layer;
pub(crate) mod pme;
mod real;

use kspace::KSpace;
use layer::LayerCorrection;
use real::RealSpace;

/// Which magnetic boundary the dipole sums of a system obey (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum MagneticBoundary {
    /// Sums over the particles only: a finite sample in vacuum.
    Open,
    /// Periodic in $x$ and $y$, non-magnetic ($\mu_r = 1$) beyond the walls. The default for
    /// a periodic box ([`SimBox::slab`]).
    #[default]
    Slab,
    /// Periodic in $x$ and $y$, ideal magnetic poles ($\mu\to\infty$) at the wall planes.
    Poles,
}

impl MagneticBoundary {
    /// Short lower-case name (`"open"`, `"slab"`, `"poles"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Open => "open",
            Self::Slab => "slab",
            Self::Poles => "poles",
        }
    }

    /// The demagnetizing factor of the sample along `direction` for a field that is uniform
    /// on the scale of the box: 1 along the normal of the slab, 0 in its plane and
    /// everywhere between ideal poles; `None` for an open sample (it depends on its shape).
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, MagneticBoundary};
    /// assert_eq!(MagneticBoundary::Slab.demagnetizing_factor(DVec3::Z), Some(1.0));
    /// assert_eq!(MagneticBoundary::Poles.demagnetizing_factor(DVec3::Z), Some(0.0));
    /// ```
    pub fn demagnetizing_factor(self, direction: DVec3) -> Option<f64> {
        let e = direction.try_normalize()?;
        match self {
            Self::Open => None,
            Self::Slab => Some(e.z * e.z),
            Self::Poles => Some(0.0),
        }
    }
}

impl std::fmt::Display for MagneticBoundary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The periodic geometry of a [`PeriodicSum`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Periodicity {
    /// Periodic in $x$ on $[0, L_x)$ and $y$ on $[0, L_y)$, vacuum beyond `z_lo` and `z_hi`.
    Slab {
        /// Period in $x$ \[m\].
        lx: f64,
        /// Period in $y$ \[m\].
        ly: f64,
        /// Lower wall plane \[m\].
        z_lo: f64,
        /// Upper wall plane \[m\].
        z_hi: f64,
    },
    /// Periodic in $x$ and $y$, ideal magnetic poles at the planes `z_lo` and `z_hi`.
    Poles {
        /// Period in $x$ \[m\].
        lx: f64,
        /// Period in $y$ \[m\].
        ly: f64,
        /// Lower pole plane \[m\].
        z_lo: f64,
        /// Upper pole plane \[m\].
        z_hi: f64,
    },
    /// Periodic in all three directions, metallic boundary.
    Full {
        /// Lower corner of the cell \[m\].
        lo: DVec3,
        /// Edge lengths \[m\].
        lengths: DVec3,
    },
}

impl Periodicity {
    /// The geometry that `boundary` gives the box `sim_box`; `None` for
    /// [`MagneticBoundary::Open`].
    ///
    /// # Errors
    /// [`ParameterError::Malformed`] when a periodic boundary is asked of a box that is not
    /// periodic in $x$ and $y$ with walls (use [`SimBox::slab`], or the open boundary).
    pub fn for_box(
        sim_box: &SimBox,
        boundary: MagneticBoundary,
    ) -> Result<Option<Self>, ParameterError> {
        if boundary == MagneticBoundary::Open {
            return Ok(None);
        }
        let (Some((lx, ly)), true) = (sim_box.periodic_lengths(), sim_box.has_walls()) else {
            return Err(ParameterError::Malformed {
                name: "magnetic boundary",
                reason: "a laterally periodic magnetic boundary needs a box periodic in x and y \
                         with walls in z (SimBox::slab); use MagneticBoundary::Open for a finite \
                         sample",
            });
        };
        let (z_lo, z_hi) = (sim_box.lo().z, sim_box.hi().z);
        Ok(Some(match boundary {
            MagneticBoundary::Slab => Self::Slab { lx, ly, z_lo, z_hi },
            _ => Self::Poles { lx, ly, z_lo, z_hi },
        }))
    }

    /// Volume of one periodic cell of the sample \[m³\]: $L_xL_yh$ between the walls.
    pub fn cell_volume(&self) -> f64 {
        match *self {
            Self::Slab { lx, ly, z_lo, z_hi } | Self::Poles { lx, ly, z_lo, z_hi } => {
                lx * ly * (z_hi - z_lo)
            }
            Self::Full { lengths, .. } => lengths.x * lengths.y * lengths.z,
        }
    }

    fn validate(&self) -> Result<(), ParameterError> {
        let lens: [(&'static str, f64); 3] = match *self {
            Self::Slab { lx, ly, z_lo, z_hi } | Self::Poles { lx, ly, z_lo, z_hi } => [
                ("period lx [m]", lx),
                ("period ly [m]", ly),
                ("gap z_hi - z_lo [m]", z_hi - z_lo),
            ],
            Self::Full { lengths, .. } => [
                ("period lx [m]", lengths.x),
                ("period ly [m]", lengths.y),
                ("period lz [m]", lengths.z),
            ],
        };
        for (name, v) in lens {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ParameterError::NotPositive { name, value: v });
            }
        }
        Ok(())
    }
}

/// How the wave-vector part of a [`PeriodicSum`] is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Reciprocal {
    /// The plain sum over wave vectors, $O(N N_k)$: the reference.
    Exact,
    /// Smooth particle-mesh Ewald with FFTs, $O(N\log N)$: the fast method.
    Mesh,
}

/// Parameters of an Ewald sum that [`PeriodicSum`] chose (or was given).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EwaldParameters {
    /// Splitting parameter $\alpha$ \[1/m\].
    pub alpha: f64,
    /// Real-space cut-off $r_c$ \[m\].
    pub cutoff: f64,
    /// Mesh points per axis (zero for [`Reciprocal::Exact`]).
    pub mesh: [usize; 3],
    /// B-spline order of the mesh (zero for [`Reciprocal::Exact`]).
    pub order: usize,
    /// Wave vectors of the plain sum (zero for [`Reciprocal::Mesh`]).
    pub wave_vectors: usize,
    /// Vacuum padding $g$ of a slab \[m\] (zero otherwise).
    pub slab_gap: f64,
    /// Wave vectors of the layer correction of a slab.
    pub layer_wave_vectors: usize,
}

#[derive(Debug)]
enum Recip {
    Exact(KSpace),
    Mesh(Box<pme::Pme>),
}

/// The Ewald box and real-space parameters for one particle count.
#[derive(Debug, Clone, Copy)]
struct Layout {
    lo: DVec3,
    lengths: DVec3,
    gap: f64,
    extent: f64,
    z_centre: f64,
    alpha: f64,
    cutoff: f64,
    n_src: usize,
}

/// Largest mesh memory [`PeriodicSum::plan`] accepts \[bytes\]: 8 GiB.
pub const MAX_MESH_BYTES: usize = 8 << 30;

/// Prepared state for one particle count and cell.
#[derive(Debug)]
struct Prepared {
    n: usize,
    params: EwaldParameters,
    /// The fully periodic box the Ewald sum runs in.
    lo: DVec3,
    lengths: DVec3,
    real: RealSpace,
    recip: Recip,
    layer: Option<LayerCorrection>,
}

/// Dipole sums under a laterally periodic (slab, ideal poles) or fully periodic boundary,
/// at a requested relative field error: a [`FieldOperator`] (see the [module docs](self)
/// for the equations).
///
/// # Accuracy
/// [`new`](Self::new) takes the requested relative error $\varepsilon$ of the field in the
/// same measure as [`FastMultipole`](crate::FastMultipole): the RMS over the particles of
/// $|\mathbf B_i - \mathbf B_i^\mathrm{ref}|$ relative to the RMS of $|\mathbf B_i^\mathrm{ref}|$,
/// against [`PeriodicSum::reference`]. It sets $\alpha r_c$ from $\varepsilon$, the cut-off
/// from the particle density (about 120 neighbours), the mesh from $\alpha$ and $\varepsilon$,
/// and for a slab the vacuum padding and the layer correction's wave vectors. Tested on
/// random suspensions and on chains (`tests/field_periodic.rs`).
///
/// # Cost and state
/// The parameters, cell lists and mesh weights are prepared for the particle count and
/// reused while the positions are bitwise unchanged (as in a self-consistent solve); only
/// the moment-dependent sums are redone per call.
///
/// ```
/// use mrfluid::{glam::DVec3, field::periodic::{Periodicity, PeriodicSum}, FieldOperator, MU0};
/// // One dipole midway between ideal poles 2 um apart, alone in a wide periodic cell:
/// // its images give B = mu0 * 4 zeta(3)/(4 pi) m/h^3 along m (docs/reference.md, sec. 6).
/// let h = 2e-6;
/// let geometry = Periodicity::Poles { lx: 40e-6, ly: 40e-6, z_lo: 0.0, z_hi: h };
/// let mut op = PeriodicSum::reference(geometry)?;
/// let (pos, mom) = ([DVec3::new(20e-6, 20e-6, h / 2.0)], [DVec3::new(0.0, 0.0, 1e-12)]);
/// let mut b = [DVec3::ZERO];
/// op.fields(&pos, &mom, &mut b);
/// let zeta3 = 1.2020569031595942;
/// let expected = MU0 * 4.0 * zeta3 / (4.0 * std::f64::consts::PI) * 1e-12 / (h * h * h);
/// assert!((b[0].z / expected - 1.0).abs() < 1e-6);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug)]
pub struct PeriodicSum {
    geometry: Periodicity,
    accuracy: f64,
    reciprocal: Reciprocal,
    threads: usize,
    cutoff_override: Option<f64>,
    prepared: Option<Prepared>,
    /// Sources (particles, and images for poles).
    src_pos: Vec<DVec3>,
    src_mom: Vec<DVec3>,
    /// Per-source reciprocal field and gradient scratch (mesh method).
    rec_h: Vec<DVec3>,
    rec_g: Vec<DVec3>,
    /// Per-call results in target (cell) order before they are scattered.
    slot_h: Vec<DVec3>,
    slot_g: Vec<DVec3>,
    times: EvaluationTimes,
    pair_cache_budget: usize,
    /// The layer correction currently covers probe points beyond the walls.
    layer_for_points: bool,
}

/// Wall-clock split of the last evaluation of a [`PeriodicSum`] \[s\].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EvaluationTimes {
    /// Sorting the sources into cells and the whole mesh (or plain wave-vector) sum.
    pub reciprocal: f64,
    /// The source sums of the slab's layer correction.
    pub layer_sums: f64,
    /// The per-target loop: real-space pairs, layer correction at the targets, and for the
    /// plain wave-vector sum its evaluation.
    pub per_target: f64,
}

/// A clone has the same settings and no prepared state (it prepares on its first call).
impl Clone for PeriodicSum {
    fn clone(&self) -> Self {
        Self {
            geometry: self.geometry,
            accuracy: self.accuracy,
            reciprocal: self.reciprocal,
            threads: self.threads,
            cutoff_override: self.cutoff_override,
            prepared: None,
            src_pos: Vec::new(),
            src_mom: Vec::new(),
            rec_h: Vec::new(),
            rec_g: Vec::new(),
            slot_h: Vec::new(),
            slot_g: Vec::new(),
            times: EvaluationTimes::default(),
            pair_cache_budget: self.pair_cache_budget,
            layer_for_points: false,
        }
    }
}

/// Default memory for the real-space pair cache \[bytes\]: 1 GiB (120 neighbours of about
/// $2.8\cdot10^5$ particles, 32 bytes a pair).
pub const DEFAULT_PAIR_CACHE: usize = 1 << 30;

/// The mesh sum is asked for this multiple of the requested accuracy, relative to its own RMS
/// field: the wave-vector part is a fraction of the total field (measured in the tests).
const PME_TARGET_FACTOR: f64 = 4.0;

/// Mean number of neighbours within the real-space cut-off chosen from the density: with
/// the pair cache the real-space part is cheap per call, so a longer cut-off (smaller
/// alpha, coarser mesh) pays (measured in docs/performance.md).
const NEIGHBOURS: f64 = 120.0;

/// Vacuum padding of the slab's 3D-periodic cell in units of the larger lateral period (at
/// least the gap itself).
const SLAB_PADDING: f64 = 0.6;

/// Padding (in units of the lateral period) where [`SLAB_PADDING`] would make the mesh
/// larger than [`SLAB_MESH_BYTES`].
const SLAB_PADDING_LARGE: f64 = 0.3;

/// Largest mesh memory \[bytes\] that the slab padding [`SLAB_PADDING`] may cost: 2 GiB.
const SLAB_MESH_BYTES: usize = 2 << 30;

/// Smallest accuracy accepted by [`PeriodicSum::new`].
pub const MIN_ACCURACY: f64 = 1e-12;

impl PeriodicSum {
    /// The fast method ([`Reciprocal::Mesh`]) for `geometry` at requested relative field
    /// error `accuracy`.
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] for an accuracy outside $[10^{-12}, 0.1]$;
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite period or gap.
    pub fn new(geometry: Periodicity, accuracy: f64) -> Result<Self, ParameterError> {
        if !(MIN_ACCURACY..=0.1).contains(&accuracy) {
            return Err(ParameterError::OutOfRange {
                name: "accuracy (relative field error)",
                value: accuracy,
                range: "[1e-12, 0.1]",
            });
        }
        geometry.validate()?;
        Ok(Self {
            geometry,
            accuracy,
            reciprocal: Reciprocal::Mesh,
            threads: 1,
            cutoff_override: None,
            prepared: None,
            src_pos: Vec::new(),
            src_mom: Vec::new(),
            rec_h: Vec::new(),
            rec_g: Vec::new(),
            slot_h: Vec::new(),
            slot_g: Vec::new(),
            times: EvaluationTimes::default(),
            pair_cache_budget: DEFAULT_PAIR_CACHE,
            layer_for_points: false,
        })
    }

    /// The reference: plain wave-vector sum with every series converged to about
    /// $10^{-14}$ relative ([`Reciprocal::Exact`]), for tests and small systems ($O(N^2)$).
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn reference(geometry: Periodicity) -> Result<Self, ParameterError> {
        let mut s = Self::new(geometry, MIN_ACCURACY)?;
        s.reciprocal = Reciprocal::Exact;
        s.accuracy = 1e-15;
        Ok(s)
    }

    /// Uses `reciprocal` for the wave-vector part (the accuracy stays as requested).
    pub fn with_reciprocal(mut self, reciprocal: Reciprocal) -> Self {
        self.reciprocal = reciprocal;
        self.prepared = None;
        self
    }

    /// Sets the real-space cut-off $r_c$ \[m\] instead of choosing it from the density
    /// ($\alpha$ follows from it and the accuracy).
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for a non-positive or non-finite cut-off.
    pub fn with_cutoff(mut self, cutoff: f64) -> Result<Self, ParameterError> {
        if !(cutoff > 0.0 && cutoff.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "real-space cut-off [m]",
                value: cutoff,
            });
        }
        self.cutoff_override = Some(cutoff);
        self.prepared = None;
        Ok(self)
    }

    /// Splits the per-particle work over `threads` parts on the current rayon pool (`1`
    /// serial). Results are bitwise identical for every value.
    #[cfg(feature = "rayon")]
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self.prepared = None;
        self
    }

    /// The geometry.
    pub fn geometry(&self) -> Periodicity {
        self.geometry
    }

    /// The requested accuracy.
    pub fn accuracy(&self) -> f64 {
        self.accuracy
    }

    /// The parameters chosen for the last evaluated particle count (`None` before the first
    /// call).
    pub fn parameters(&self) -> Option<EwaldParameters> {
        self.prepared.as_ref().map(|p| p.params)
    }

    /// Memory the real-space pair cache may use \[bytes\] (default [`DEFAULT_PAIR_CACHE`]; 0
    /// turns it off). While the positions stay fixed, as within a self-consistent solve,
    /// the cache holds each pair's source, periodic image and screened radial functions, so
    /// that a field evaluation only multiplies and adds; 32 bytes per neighbour. Results
    /// with and without the cache agree to rounding.
    pub fn with_pair_cache(mut self, bytes: usize) -> Self {
        self.pair_cache_budget = bytes;
        self
    }

    /// Where the time of the last evaluation went.
    pub fn last_times(&self) -> EvaluationTimes {
        self.times
    }

    /// Bytes of scratch held.
    pub fn memory_bytes(&self) -> usize {
        let v = (self.src_pos.capacity()
            + self.src_mom.capacity()
            + self.rec_h.capacity()
            + self.rec_g.capacity())
            * 24;
        v + self.prepared.as_ref().map_or(0, |p| {
            p.real.memory_bytes()
                + match &p.recip {
                    Recip::Exact(k) => k.len() * 64,
                    Recip::Mesh(m) => m.memory_bytes(),
                }
                + p.layer.as_ref().map_or(0, |l| l.len() * 64)
        })
    }

    /// Fills the source arrays (images for poles).
    fn load_sources(&mut self, positions: &[DVec3], moments: &[DVec3]) {
        self.src_pos.clear();
        self.src_mom.clear();
        self.src_pos.extend_from_slice(positions);
        self.src_mom.extend_from_slice(moments);
        if let Periodicity::Poles { z_lo, .. } = self.geometry {
            for (&r, &m) in positions.iter().zip(moments) {
                self.src_pos.push(DVec3::new(r.x, r.y, 2.0 * z_lo - r.z));
                self.src_mom.push(DVec3::new(-m.x, -m.y, m.z));
            }
        }
    }

    /// Chooses the parameters for `n` particles (skipped if already prepared for `n`).
    /// The Ewald box, padding and real-space parameters for `n` particles.
    fn layout(&self, n: usize) -> Layout {
        // Real space: alpha r_c from the accuracy, r_c from the density.
        let x = if self.reciprocal == Reciprocal::Exact {
            6.2
        } else {
            ((1.0 / self.accuracy).ln()).sqrt() + 0.2
        };
        let density = n.max(1) as f64 / self.geometry.cell_volume();
        let cutoff = self
            .cutoff_override
            .unwrap_or_else(|| (3.0 * NEIGHBOURS / (4.0 * PI * density)).cbrt());
        let alpha = x / cutoff;
        let n_src = if matches!(self.geometry, Periodicity::Poles { .. }) {
            2 * n
        } else {
            n
        };
        let (lo, lengths, gap, extent, z_centre) = match self.geometry {
            Periodicity::Full { lo, lengths } => (lo, lengths, 0.0, 0.0, 0.0),
            Periodicity::Poles { lx, ly, z_lo, z_hi } => {
                let h = z_hi - z_lo;
                (
                    DVec3::new(0.0, 0.0, z_lo - h),
                    DVec3::new(lx, ly, 2.0 * h),
                    0.0,
                    0.0,
                    0.0,
                )
            }
            Periodicity::Slab { lx, ly, z_lo, z_hi } => {
                // Vacuum padding of at least the gap and 0.6 of the lateral period: the image
                // layers are then far enough that the layer correction needs about 30 wave
                // vectors or fewer however wide the cell (their number grows as
                // (L / padding)^2). The mesh transforms skip the padding (only the particles'
                // planes are transformed in x and y, and the convolution along z runs over
                // them alone), so it costs memory, not time: measured at N = 1e5,
                // eps = 1e-5, 0.6 L instead of 0.3 L took the warm evaluation from 0.73 s
                // to 0.55 s CPU in a 93 um x 93 um x 20 um cell and from 1.24 s to 0.58 s
                // in the 139 um x 139 um x 9 um DEM cell (docs/performance.md). Where the
                // taller mesh would exceed `SLAB_MESH_BYTES` the padding falls back to
                // 0.3 L.
                let h = z_hi - z_lo;
                let l = lx.max(ly);
                let box_for = |pad: f64| {
                    let gap = h.max(pad * l);
                    (gap, DVec3::new(lx, ly, h + gap))
                };
                let (mut gap, mut lengths) = box_for(SLAB_PADDING);
                if self.reciprocal == Reciprocal::Mesh {
                    let (mesh, _) = pme::Pme::parameters_for_particles(
                        lengths,
                        alpha,
                        PME_TARGET_FACTOR * self.accuracy,
                        n_src.max(1),
                    );
                    let points = mesh.iter().map(|&k| k as f64).product::<f64>();
                    if points * 24.0 > SLAB_MESH_BYTES as f64 {
                        (gap, lengths) = box_for(SLAB_PADDING_LARGE);
                    }
                }
                (
                    DVec3::new(0.0, 0.0, z_lo - 0.5 * gap),
                    lengths,
                    gap,
                    h,
                    0.5 * (z_lo + z_hi),
                )
            }
        };
        Layout {
            lo,
            lengths,
            gap,
            extent,
            z_centre,
            alpha,
            cutoff,
            n_src: n_src.max(1),
        }
    }

    /// Checks that the fast method can be prepared for `n` particles: its mesh must fit in
    /// [`MAX_MESH_BYTES`]. Returns the parameters it will use (without allocating the mesh).
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] when the requested accuracy needs a larger mesh (the
    /// box is too large for it, or the cut-off too short): lower the accuracy, set a longer
    /// cut-off ([`with_cutoff`](Self::with_cutoff)), or use a smaller cell.
    ///
    /// ```
    /// use mrfluid::{PeriodicSum, Periodicity};
    /// let geo = Periodicity::Slab { lx: 1e-3, ly: 1e-3, z_lo: 0.0, z_hi: 2e-5 };
    /// // 1e-10 with a 1 um cut-off over a 1 mm cell needs far more than the memory limit.
    /// let op = PeriodicSum::new(geo, 1e-10)?.with_cutoff(1e-6)?;
    /// assert!(op.plan(100_000).is_err());
    /// assert!(PeriodicSum::new(geo, 1e-3)?.plan(100_000).is_ok());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn plan(&self, n: usize) -> Result<EwaldParameters, ParameterError> {
        let l = self.layout(n);
        let (mesh, order) = if self.reciprocal == Reciprocal::Exact {
            ([0; 3], 0)
        } else {
            pme::Pme::parameters_for_particles(
                l.lengths,
                l.alpha,
                PME_TARGET_FACTOR * self.accuracy,
                l.n_src,
            )
        };
        let points = mesh.iter().map(|&k| k as f64).product::<f64>();
        // One real mesh and two half-spectrum complex buffers: about 24 bytes a point.
        if points * 24.0 > MAX_MESH_BYTES as f64 {
            return Err(ParameterError::OutOfRange {
                name: "mesh memory of the periodic sum [bytes] (accuracy, cell size and cut-off)",
                value: points * 24.0,
                range: "at most MAX_MESH_BYTES = 8 GiB: lower the accuracy, set a longer cut-off \
                        (PeriodicSum::with_cutoff) or use a smaller cell",
            });
        }
        Ok(EwaldParameters {
            alpha: l.alpha,
            cutoff: l.cutoff,
            mesh,
            order,
            wave_vectors: 0,
            slab_gap: l.gap,
            layer_wave_vectors: 0,
        })
    }

    /// Chooses the parameters for `n` particles (skipped if already prepared for `n`).
    fn prepare(&mut self, n: usize) {
        if self.prepared.as_ref().is_some_and(|p| p.n == n) {
            return;
        }
        let eps = self.accuracy;
        let exact = self.reciprocal == Reciprocal::Exact;
        let Layout {
            lo,
            lengths,
            gap,
            extent,
            z_centre,
            alpha,
            cutoff,
            n_src,
        } = self.layout(n);
        let real = RealSpace::new(lo, lengths, alpha, cutoff, !exact);
        let (recip, mesh, order, nk) = if exact {
            let k = KSpace::new(lengths, alpha, 1e-17);
            let nk = k.len();
            (Recip::Exact(k), [0; 3], 0, nk)
        } else {
            let (mesh, order) =
                pme::Pme::parameters_for_particles(lengths, alpha, PME_TARGET_FACTOR * eps, n_src);
            let mut p = pme::Pme::new(lo, lengths, alpha, mesh, order);
            p.set_threads(self.threads);
            // The pole images are the particles mirrored in the planes z_lo (the middle of
            // the box) and z_lo - h (its edge): the mesh fills them in instead of spreading.
            p.set_mirror(matches!(self.geometry, Periodicity::Poles { .. }));
            let (mesh, order) = (p.mesh(), p.order());
            (Recip::Mesh(Box::new(p)), mesh, order, 0)
        };
        let layer = matches!(self.geometry, Periodicity::Slab { .. }).then(|| {
            let tol = if exact { 1e-17 } else { 0.05 * eps };
            LayerCorrection::new(lengths.x, lengths.y, lengths.z, extent, z_centre, tol)
        });
        let params = EwaldParameters {
            alpha,
            cutoff,
            mesh,
            order,
            wave_vectors: nk,
            slab_gap: gap,
            layer_wave_vectors: layer.as_ref().map_or(0, |l| l.len()),
        };
        self.prepared = Some(Prepared {
            n,
            params,
            lo,
            lengths,
            real,
            recip,
            layer,
        });
    }

    /// The common evaluation: `h` (and `g`) at the first `targets.len()` sources, or at
    /// arbitrary points.
    fn evaluate(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: Option<&[DVec3]>,
        h_out: &mut [DVec3],
        mut g_out: Option<&mut [DVec3]>,
    ) {
        let n = positions.len();
        self.load_sources(positions, moments);
        self.prepare(n);
        let grad = g_out.is_some();
        let p = self.prepared.as_mut().expect("prepared above");
        let t0 = std::time::Instant::now();
        p.real.load(&self.src_pos, &self.src_mom);
        match &mut p.recip {
            Recip::Exact(k) => k.load(&self.src_pos, &self.src_mom),
            Recip::Mesh(m) => {
                // For poles the mesh takes the particles alone and fills in their images
                // (`Pme::set_mirror`); the real-space sum needs the images explicitly.
                let mesh_sources = if matches!(self.geometry, Periodicity::Poles { .. }) {
                    n
                } else {
                    self.src_pos.len()
                };
                let (mesh_pos, mesh_mom) =
                    (&self.src_pos[..mesh_sources], &self.src_mom[..mesh_sources]);
                if let Some(pts) = points {
                    self.rec_h.resize(pts.len(), DVec3::ZERO);
                    m.field_at_points(mesh_pos, mesh_mom, pts, &mut self.rec_h);
                } else {
                    // Fields at the particles only (not at the mirror images of poles).
                    self.rec_h.resize(n, DVec3::ZERO);
                    if grad {
                        self.rec_g.resize(n, DVec3::ZERO);
                        m.apply(mesh_pos, mesh_mom, &mut self.rec_h, Some(&mut self.rec_g));
                    } else {
                        m.apply(mesh_pos, mesh_mom, &mut self.rec_h, None);
                    }
                }
            }
        }
        let t1 = std::time::Instant::now();
        if let Some(l) = &mut p.layer {
            // Probe points reach a quarter gap beyond the walls: while they are evaluated the
            // correction's wave vectors cover that reach (rebuilt per call; probes are few).
            if points.is_some() || self.layer_for_points {
                let settings = (self.geometry, self.reciprocal, self.accuracy);
                *l = Self::layer_with_reach(settings, p.lo, p.lengths, points.is_some());
                self.layer_for_points = points.is_some();
            }
            l.load(&self.src_pos, &self.src_mom, self.threads);
        }
        // The real-space pair cache serves every call at the particles while they stay put
        // (the iterations of a solve, its tangent problem and the forces after it); probe
        // points are computed on the fly.
        // A build also evaluates the real-space sum at the targets (fused: the neighbours
        // are visited once after a move, not once to build and once to evaluate).
        let fused = points.is_none()
            && self.pair_cache_budget > 0
            && p.real.build_cache(
                n,
                self.pair_cache_budget,
                self.threads,
                grad.then_some(&self.src_mom[..n]),
            );
        let use_cache = points.is_none() && p.real.has_cache();
        // Targets at the particles run in cell order (memory locality), probe points in
        // their own order.
        if points.is_none() {
            p.real.target_order(n);
        }
        let t2 = std::time::Instant::now();
        let alpha = p.params.alpha;
        let self_coeff = alpha * alpha * alpha / (3.0 * PI * PI.sqrt());
        // Uniform field of the metallic boundary that a slab must lose.
        let uniform = if p.layer.is_some() {
            let mz: f64 = self.src_mom.iter().map(|m| m.z).sum();
            DVec3::new(0.0, 0.0, mz / (p.lengths.x * p.lengths.y * p.lengths.z))
        } else {
            DVec3::ZERO
        };
        let (src_pos, src_mom) = (&self.src_pos, &self.src_mom);
        let (rec_h, rec_g) = (&self.rec_h, &self.rec_g);
        let p = &*p;
        let order: Option<&[usize]> = points.is_none().then(|| p.real.targets());
        let one = |k: usize| -> (DVec3, DVec3) {
            let i = order.map_or(k, |o| o[k]);
            let (pt, m, skip) = match points {
                Some(pts) => (pts[i], DVec3::ZERO, None),
                None => (src_pos[i], src_mom[i], Some(i)),
            };
            let (mut h, mut g) = if fused {
                let (fh, fg) = p.real.fused();
                (fh[k], if grad { fg[k] } else { DVec3::ZERO })
            } else if use_cache {
                if grad {
                    p.real.cached_field_and_gradient(k, m)
                } else {
                    (p.real.cached_field(k), DVec3::ZERO)
                }
            } else {
                match skip {
                    Some(i) => p.real.at_particle(pt, m, i, grad),
                    None => p.real.at(pt, m, None, grad),
                }
            };
            match &p.recip {
                Recip::Exact(k) => {
                    let (hr, gr) = k.at(pt, m, grad);
                    h += hr;
                    g += gr;
                }
                Recip::Mesh(_) => {
                    h += rec_h[i];
                    if grad {
                        g += rec_g[i];
                    }
                }
            }
            if skip.is_some() {
                h += self_coeff * m;
            }
            h -= uniform;
            if let Some(l) = &p.layer {
                let (hl, gl) = l.at(pt, m, grad);
                h -= hl;
                g -= gl;
            }
            (h, g)
        };
        let m_targets = h_out.len();
        let threads = self.threads;
        match order {
            None => run_targets(threads, m_targets, h_out, g_out.as_deref_mut(), &one),
            Some(order) => {
                let (sh, sg) = (&mut self.slot_h, &mut self.slot_g);
                sh.resize(m_targets, DVec3::ZERO);
                sg.resize(if grad { m_targets } else { 0 }, DVec3::ZERO);
                run_targets(threads, m_targets, sh, grad.then_some(&mut sg[..]), &one);
                for (k, &i) in order.iter().enumerate() {
                    h_out[i] = sh[k];
                }
                if let Some(g) = g_out.as_deref_mut() {
                    for (k, &i) in order.iter().enumerate() {
                        g[i] = sg[k];
                    }
                }
            }
        }
        let t3 = std::time::Instant::now();
        self.times = EvaluationTimes {
            reciprocal: (t1 - t0).as_secs_f64(),
            layer_sums: (t2 - t1).as_secs_f64(),
            per_target: (t3 - t2).as_secs_f64(),
        };
        for h in h_out.iter_mut() {
            *h *= MU0;
        }
        if let Some(g) = g_out {
            for f in g.iter_mut() {
                *f *= MU0;
            }
        }
    }
}

impl PeriodicSum {
    /// The slab's layer correction for the Ewald box `lo`, `lengths`, reaching the
    /// particles' planes or, with `probes`, a quarter gap beyond the walls.
    fn layer_with_reach(
        (geometry, reciprocal, accuracy): (Periodicity, Reciprocal, f64),
        lo: DVec3,
        lengths: DVec3,
        probes: bool,
    ) -> LayerCorrection {
        let h = geometry.cell_volume() / (lengths.x * lengths.y);
        let tol = if reciprocal == Reciprocal::Exact {
            1e-17
        } else {
            0.05 * accuracy
        };
        let reach = if probes { 1.5 * h } else { h };
        let z_centre = lo.z + 0.5 * lengths.z;
        LayerCorrection::new(lengths.x, lengths.y, lengths.z, reach, z_centre, tol)
    }

    /// Loads the sources into the real-space grid, the plain wave-vector sum and the layer
    /// correction, as an evaluation at the particles does, without evaluating (the mesh is
    /// solved by its strain terms).
    fn load_for_strain(&mut self, positions: &[DVec3], moments: &[DVec3]) {
        self.load_sources(positions, moments);
        self.prepare(positions.len());
        let p = self.prepared.as_mut().expect("prepared above");
        p.real.load(&self.src_pos, &self.src_mom);
        if let Recip::Exact(k) = &mut p.recip {
            k.load(&self.src_pos, &self.src_mom);
        }
        if let Some(l) = &mut p.layer {
            if self.layer_for_points {
                let settings = (self.geometry, self.reciprocal, self.accuracy);
                *l = Self::layer_with_reach(settings, p.lo, p.lengths, false);
                self.layer_for_points = false;
            }
            l.load(&self.src_pos, &self.src_mom, self.threads);
        }
    }
}

impl PeriodicSum {
    /// The in-plane strain derivative of the dipole energy at fixed moments \[J\]: with the
    /// lattice and every position strained in the plane, $\rho_\alpha \to \rho_\alpha +
    /// \varepsilon_{\alpha\beta}\rho_\beta$ ($\alpha, \beta \in \\{x, y\\}$, $z$ unchanged),
    /// $D_{\alpha\beta} = \partial U/\partial\varepsilon_{\alpha\beta}$, column $\beta$ of the
    /// result (`x_axis` $= (D_{xx}, D_{yx})$). $U = -\tfrac12\sum_i\mathbf m_i\cdot\mathbf B_i$ is
    /// the energy of one periodic cell; between ideal poles the images follow the particles
    /// (the poles are planes, unchanged by an in-plane strain), and $U$ is half the energy of
    /// the doubled box. $D/V$ is the lattice-sum virial stress (see [`crate::stress`]).
    ///
    /// The parts, for the Ewald box of volume $V_E$ (Wang and Holm 2001 for the field;
    /// the strain derivative in the manner of Essmann et al. 1995 for the mesh):
    /// real space, $-\tfrac12\sum_i\sum_{j,\mathbf n}\mathbf F^\mathrm{real}\_{ij}\otimes\mathbf r$
    /// over the screened pairs within the cut-off; reciprocal space, with
    /// $E(\mathbf k) = \frac{\mu_0}{2V_E}\frac{e^{-k^2/4\alpha^2}}{k^2}|\mathbf k\cdot\mathbf S(\mathbf k)|^2$
    /// and $U_\mathrm{rec} = \sum_{\mathbf k}E$,
    ///
    /// $$ D^\mathrm{rec}\_{\alpha\beta} = -\delta_{\alpha\beta}U_\mathrm{rec} +
    ///    \sum_{\mathbf k\ne0}E(\mathbf k)\\,2k_\alpha k_\beta\Big(\frac{1}{k^2} + \frac{1}{4\alpha^2}\Big) +
    ///    \mu_0\sum_i H^\mathrm{rec}\_{i,\alpha}m_{i,\beta}, $$
    ///
    /// the last term from $\mathbf k\cdot\mathbf m$ changing with the wave vector
    /// ($\mathbf k\to(1 - \varepsilon^\mathsf T)\mathbf k$, $\mathbf k\cdot\mathbf r$ unchanged); for a
    /// slab also $-\delta_{\alpha\beta}\mu_0 M_z^2/(2V_E)$ of the subtracted uniform field, and
    /// the layer correction's part by a central difference in the strain ($\pm10^{-5}$, on
    /// its wave vectors; relative error about $10^{-10}$ of that part). The self term does
    /// not depend on the strain. With the mesh the structure factor is the mesh's and the
    /// convolution along $z$ runs over the whole period. Cost: about two field evaluations
    /// and, for a slab, eight layer sums; the mesh part in a fixed order (the same bits for
    /// every thread setting); the real-space part is not cached.
    ///
    /// Tested against central differences of the energy in $L_x$, $L_y$, the rotation
    /// identity $D_{yx} - D_{xy} = \sum_i(m_{i,x}B_{i,y} - m_{i,y}B_{i,x})$, the splitting
    /// parameter and a 45° rotated cell (`tests/lattice_virial.rs`).
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, field::periodic::{Periodicity, PeriodicSum}, FieldOperator};
    /// // a square lattice of parallel dipoles along z in a wide slab: side-by-side dipoles
    /// // repel, so stretching the lattice lowers the energy (D_xx = D_yy < 0)
    /// let geometry = Periodicity::Slab { lx: 4e-6, ly: 4e-6, z_lo: 0.0, z_hi: 2e-6 };
    /// let mut op = PeriodicSum::reference(geometry)?;
    /// let pos = [DVec3::new(1e-6, 1e-6, 1e-6), DVec3::new(3e-6, 3e-6, 1e-6)];
    /// let mom = [DVec3::new(0.0, 0.0, 1e-13); 2];
    /// let d = op.lattice_virial(&pos, &mom).expect("periodic in x and y");
    /// assert!(d.x_axis.x < 0.0 && (d.x_axis.x - d.y_axis.y).abs() < 1e-9 * d.x_axis.x.abs());
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn strain_derivative(&mut self, positions: &[DVec3], moments: &[DVec3]) -> DMat2 {
        let n = positions.len();
        if n == 0 {
            return DMat2::ZERO;
        }
        self.load_for_strain(positions, moments);
        let poles = matches!(self.geometry, Periodicity::Poles { .. });
        let half = if poles { 0.5 } else { 1.0 };
        let p = self.prepared.as_mut().expect("prepared by the evaluation");
        let alpha = p.params.alpha;
        let (src_pos, src_mom) = (&self.src_pos, &self.src_mom);
        // real space: -1/2 sum_i sum_b F_ib (x) r, from the particles' rows
        let mut w = DMat3::ZERO;
        for i in 0..n {
            w += p.real.pair_virial(src_pos[i], src_mom[i], Some(i));
        }
        let mut d = -0.5 * MU0 * w;
        // reciprocal space
        let (e, t, moment) = match &mut p.recip {
            Recip::Exact(k) => {
                let (e, t) = k.strain_terms(alpha);
                let mut hm = DMat3::ZERO;
                for i in 0..n {
                    let (hr, _) = k.at(src_pos[i], src_mom[i], false);
                    hm += outer(hr, src_mom[i]);
                }
                (e, t, hm)
            }
            Recip::Mesh(m) => {
                let mesh_sources = if poles { n } else { src_pos.len() };
                self.rec_h.resize(n, DVec3::ZERO);
                let (e, t) = m.strain_terms(
                    &src_pos[..mesh_sources],
                    &src_mom[..mesh_sources],
                    &mut self.rec_h[..n],
                );
                let hm = (0..n).fold(DMat3::ZERO, |a, i| a + outer(self.rec_h[i], src_mom[i]));
                (e, t, hm)
            }
        };
        d += half * 0.5 * MU0 * (t - e * DMat3::IDENTITY) + MU0 * moment;
        if let Some(layer) = &p.layer {
            // the subtracted uniform field: U_s = mu0 Mz^2 / (2 V_E)
            let mz: f64 = src_mom.iter().map(|m| m.z).sum();
            let v = p.lengths.x * p.lengths.y * p.lengths.z;
            let u_s = 0.5 * MU0 * mz * mz / v;
            d -= u_s * DMat3::IDENTITY;
            // the layer correction (subtracted, so +mu0/2 of its self sums)
            const STEP: f64 = 1e-5;
            let mut strains = Vec::with_capacity(8);
            for (a, b) in [(0, 0), (1, 1), (0, 1), (1, 0)] {
                for sign in [1.0, -1.0] {
                    let mut e = [[0.0; 2]; 2];
                    e[a][b] = sign * STEP;
                    strains.push(e);
                }
            }
            let sums = layer.strained_self_sums(src_pos, src_mom, &strains);
            let der = |k: usize| 0.5 * MU0 * (sums[2 * k] - sums[2 * k + 1]) / (2.0 * STEP);
            d.x_axis.x += der(0);
            d.y_axis.y += der(1);
            d.y_axis.x += der(2);
            d.x_axis.y += der(3);
        }
        DMat2::from_cols(d.x_axis.truncate(), d.y_axis.truncate())
    }
}

/// $\mathbf a\otimes\mathbf b$, $a$ the row index.
#[inline]
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Runs `one(i)` for every target, in parallel parts when `threads > 1`.
fn run_targets<F>(threads: usize, n: usize, h: &mut [DVec3], g: Option<&mut [DVec3]>, one: &F)
where
    F: Fn(usize) -> (DVec3, DVec3) + Sync,
{
    #[cfg(feature = "rayon")]
    if threads > 1 && n > 64 {
        use rayon::prelude::*;
        let chunk = n.div_ceil(threads);
        match g {
            Some(g) => h
                .par_chunks_mut(chunk)
                .zip(g.par_chunks_mut(chunk))
                .enumerate()
                .for_each(|(c, (hc, gc))| {
                    for k in 0..hc.len() {
                        let (a, b) = one(c * chunk + k);
                        hc[k] = a;
                        gc[k] = b;
                    }
                }),
            None => h.par_chunks_mut(chunk).enumerate().for_each(|(c, hc)| {
                for k in 0..hc.len() {
                    hc[k] = one(c * chunk + k).0;
                }
            }),
        }
        return;
    }
    #[cfg(not(feature = "rayon"))]
    let _ = threads;
    match g {
        Some(g) => {
            for i in 0..n {
                let (a, b) = one(i);
                h[i] = a;
                g[i] = b;
            }
        }
        None => {
            for i in 0..n {
                h[i] = one(i).0;
            }
        }
    }
}

impl FieldOperator for PeriodicSum {
    /// Always `Some`: [`PeriodicSum::strain_derivative`].
    fn lattice_virial(&mut self, positions: &[DVec3], moments: &[DVec3]) -> Option<DMat2> {
        Some(self.strain_derivative(positions, moments))
    }

    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
        let n = positions.len();
        self.evaluate(positions, moments, None, &mut fields[..n], None);
    }

    fn fields_and_forces(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        let n = positions.len();
        self.evaluate(
            positions,
            moments,
            None,
            &mut fields[..n],
            Some(&mut forces[..n]),
        );
    }

    /// Field at arbitrary points. For a slab, points more than a quarter of the vacuum
    /// padding outside the wall planes get the layer's Fourier sum instead (exponentially
    /// convergent there).
    fn field_at_points(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: &[DVec3],
        out: &mut [DVec3],
    ) {
        let out = &mut out[..points.len()];
        if let Periodicity::Slab { lx, ly, z_lo, z_hi } = self.geometry {
            let h = z_hi - z_lo;
            let margin = 0.25 * h;
            let outside =
                |p: &DVec3| p.z < z_lo - margin || p.z > z_hi + margin || positions.is_empty();
            if points.iter().any(outside) {
                for (p, o) in points.iter().zip(out.iter_mut()) {
                    *o = if outside(p) {
                        MU0 * layer::layer_field_outside(lx, ly, positions, moments, *p, 1e-16)
                    } else {
                        let mut one = [DVec3::ZERO];
                        self.evaluate(
                            positions,
                            moments,
                            Some(std::slice::from_ref(p)),
                            &mut one,
                            None,
                        );
                        one[0]
                    };
                }
                return;
            }
        }
        self.evaluate(positions, moments, Some(points), out, None);
    }

    fn name(&self) -> &'static str {
        match (self.geometry, self.reciprocal) {
            (Periodicity::Slab { .. }, Reciprocal::Mesh) => "slab-pme",
            (Periodicity::Slab { .. }, Reciprocal::Exact) => "slab-ewald",
            (Periodicity::Poles { .. }, Reciprocal::Mesh) => "poles-pme",
            (Periodicity::Poles { .. }, Reciprocal::Exact) => "poles-ewald",
            (Periodicity::Full { .. }, Reciprocal::Mesh) => "periodic-pme",
            (Periodicity::Full { .. }, Reciprocal::Exact) => "periodic-ewald",
        }
    }
}
