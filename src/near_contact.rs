//! The near-contact correction: pair couplings of close spheres taken from the exact linear
//! two-sphere solution ([`crate::two_sphere`]) instead of the point-dipole tensor.
//!
//! Optional and off by default; switched on with
//! [`SystemBuilder::near_contact`](crate::SystemBuilder::near_contact).
//!
//! ## The pair coupling
//! In the point-dipole model (Eqs. 7-10, linear range) a sphere of volume $V$ and particle
//! susceptibility $\chi_p$ (the paper's $\chi_\mathrm{part} = \chi_0/(1 - \alpha\chi_0)$,
//! with $\chi_0$ the law's initial susceptibility) carries
//! $\mathbf m_i = V\chi_p\big(\mathbf H_0 + \sum_{j\ne i} \mathsf T_{ij}\mathbf m_j\big)$ with
//! the dipole tensor
//! $\mathsf T(\mathbf r) = K_\parallel\\,\hat{\mathbf e}\hat{\mathbf e} + K_\perp(\mathsf I - \hat{\mathbf e}\hat{\mathbf e})$,
//! $K_\parallel = 2/(4\pi d^3)$ and $K_\perp = -1/(4\pi d^3)$ at centre distance $d$. An
//! isolated pair then has, per sphere, $m = f\\,V\chi_p H_0$ with the enhancement
//! $f = 1/(1 - V\chi_p K)$ along ($K_\parallel$, field component along the line of centres)
//! and across ($K_\perp$). The exact linear solution of two spheres of material
//! susceptibility $\chi$ has its own enhancements $f_\parallel(d)$, $f_\perp(d)$; with
//! $$\chi = \frac{3\chi_p}{3 - \chi_p} \quad\Leftrightarrow\quad \chi_p = \frac{3\chi}{\chi + 3}$$
//! the isolated spheres agree (the model with $\alpha = -1/3$ has $\chi = \chi_0$; for
//! another $\alpha$ the sphere is the one with the same isolated response, which needs
//! $\chi_p < 3$). Choosing
//! $$K^\mathrm{c}\_\parallel(d) = \frac{1}{V\chi_p} - \frac{1}{p_\parallel(d)}, \qquad K^\mathrm{c}\_\perp(d) = \frac{1}{V\chi_p} - \frac{1}{p_\perp(d)},$$
//! with $p(d) = f(d)\\,V\chi_p$ the exact moment per unit field of one sphere of the pair,
//! makes the model's pair moments exact for every field direction (the tensor is diagonal
//! in the line-of-centres frame, so along and across decouple).
//!
//! ## Forces
//! The model's moments are the stationary point of a quadratic functional whose value
//! there is $-\tfrac{\mu_0}{2}\mathbf H_0\cdot\sum_i \mathbf m_i$, the free energy of linear
//! magnetostatics. With the corrected tensor this value is the exact two-sphere free energy
//! at every gap, so the force at fixed (self-consistent) moments,
//! $\mathbf F_j = -\nabla_{\mathbf r_j}\big(-\mu_0\\,\mathbf m_i\cdot\mathsf T^\mathrm{c}\mathbf m_j\big)$,
//! is the exact two-sphere force (tested along, across and oblique in
//! `tests/near_contact.rs`). Writing
//! $\Delta\mathsf T = a\\,\hat{\mathbf e}\hat{\mathbf e} + b(\mathsf I - \hat{\mathbf e}\hat{\mathbf e})$
//! for the correction $\mathsf T^\mathrm{c} - \mathsf T$ and $\mathbf r = \mathbf r_j - \mathbf r_i$,
//! the added force on $j$ is
//! $$\Delta\mathbf F_j = \mu_0\Big[b^\prime(\mathbf m_i\cdot\mathbf m_j) + (a^\prime - b^\prime)(\mathbf m_i\cdot\hat{\mathbf e})(\mathbf m_j\cdot\hat{\mathbf e})\Big]\hat{\mathbf e} + \frac{\mu_0(a - b)}{d}\Big[(\mathbf m_j\cdot\hat{\mathbf e})\mathbf m_i + (\mathbf m_i\cdot\hat{\mathbf e})\mathbf m_j - 2(\mathbf m_i\cdot\hat{\mathbf e})(\mathbf m_j\cdot\hat{\mathbf e})\hat{\mathbf e}\Big],$$
//! ($^\prime = \mathrm d/\mathrm dd$) and $\Delta\mathbf F_i = -\Delta\mathbf F_j$ (Newton's
//! third law holds pair by pair).
//!
//! ## Cut-off and blending
//! With the gap $g = d - 2R$, the correction is applied in full for
//! $g \le g_c(1 - w)$ and switched off smoothly over $g_c(1 - w) < g < g_c$
//! ([`NearContact::new`] takes $g_c/R$, [`NearContact::with_blend`] the fraction $w$,
//! default 1/2) by the quintic switch $S(t) = 1 - 10t^3 + 15t^4 - 6t^5$ of
//! $t = (g - g_c(1 - w))/(g_c w)$: $\Delta\mathsf T = S\\,(\mathsf T^\mathrm{c} - \mathsf T)$,
//! so moments, forces and the force derivatives are continuous at both ends
//! ($S^\prime = S^{\prime\prime} = 0$ there). Pairs beyond $g_c$ keep the dipole tensor.
//! Inside the blend the pair is neither exact nor dipolar.
//!
//! ## Overlap (soft contacts)
//! For an overlapping pair ($g < -10^{-9}R$, beyond rounding) the corrected tensor keeps its contact value,
//! $K^\mathrm{c}(g) = K^\mathrm{c}(0)$: overlap does not inflate the moments (the dipole
//! model's $1/d^3$ does), and the corrected pair has no radial magnetic force while it
//! overlaps (only the torque-like transverse part of $\Delta\mathbf F$ remains). The radial
//! force therefore jumps at $g = 0$ from the exact contact attraction to zero; the contact
//! law, which acts there, dominates.
//!
//! ## Table
//! $K^\mathrm{c}\_\parallel$, $K^\mathrm{c}\_\perp$ and their derivatives (from the exact
//! two-sphere forces) are tabulated once per susceptibility at nodes uniform in
//! $u = \ln(1 + g/g_0)$, $g_0 = 0.01R$ (dense near contact where they vary fastest), from
//! [`TwoSpheres::touching`] at $g = 0$ and [`TwoSpheres::solve_converged`] at relative
//! accuracy $10^{-10}$ elsewhere, and interpolated by cubic Hermite polynomials in $u$.
//! Tables are kept for the process (keyed by $\chi_p$, $g_c$ and the node count), so a
//! second system with the same material does not solve again. Measured interpolation
//! error ([`NearContactTable::interpolation_error`], against direct solves at the midpoints
//! between nodes; `tests/near_contact.rs`), with the default 32 intervals and $g_c = R$:
//! $3.4\cdot10^{-8}$ of the moment at $\chi = 5.7$ ($5.4\cdot10^{-7}$ with 16 intervals),
//! $1.3\cdot10^{-6}$ at $\chi = 20$, $1.3\cdot10^{-3}$ at $\chi = 100$ (whose contact node
//! itself is only good to $1.4\cdot10^{-4}$: the two-sphere series converge slowly at
//! contact). Forces carry the error of the interpolated derivative, one power of the node
//! spacing less: $2.4\cdot10^{-5}$ at $\chi = 5.7$ ($2.9\cdot10^{-6}$ with 64 intervals).
//! Building a table costs 0.23 s of one core at $\chi = 5.7$, a few seconds at
//! $\chi = 100$.
//!
//! ## Saturation
//! The table is built at the law's initial susceptibility, and the correction is the same
//! linear tensor at every field. It is exact for the linear range only. In a saturating
//! law the contact region of a close pair saturates first (the field there is the largest;
//! Ginder and Davis), so the exact nonlinear enhancement falls below the linear one as the
//! field rises: at high field the correction overestimates the coupling of close pairs.
//! The model's own saturation (Eq. 10 of each particle in its corrected local field) still
//! bounds every moment by $V M_S$, so the error is bounded, but results at fields where
//! $M$ approaches $M_S$ should be read as an upper estimate of the near-contact enhancement.
//!
//! ## Clusters and the stability limit
//! The correction is pairwise: three-body terms (the field of a third sphere, distorted by
//! the contact of the other two) are missing. Against a converged multipole solution of
//! whole chains at $\chi = 5.7$ (`tests/near_contact.rs`) the largest moment error of
//! touching 3- to 5-sphere chains falls from 10 % (dipoles) to 2.2-3.9 % along the field
//! and from 1.3-1.7 % to 0.22-0.37 % across it; for a 3-chain bent to 120 degrees (gaps
//! 0.1 R) from 1.1-4.3 % to 0.08-0.43 %, but for an equilateral triangle (gaps 0.1 R,
//! field in its plane) only from 2.7-2.9 % to 1.5-1.6 %. Because pair corrections add up, the
//! corrected coupling of a dense aggregate can exceed what the exact solution allows: the
//! largest eigenvalue of $V\chi_p\mathsf T^\mathrm{c}$ for a touching BCT bundle grows
//! from 0.44 to 0.61 at $\chi = 5.7$, from 0.59 to 0.96 at $\chi = 20$, and from 0.66 to
//! 1.26 at $\chi = 100$. Above 1 the linear model has no stable solution (its quadratic
//! energy is unbounded below) and the self-consistent solve stagnates in the linear range.
//! Use the correction up to $\chi$ of a few tens for touching aggregates (the hard cases of
//! docs/reference.md section 5 converge with it at $\chi = 20$, tested); at $\chi = 100$
//! dense touching aggregates fail.
//!
//! ## Dynamics
//! Forces follow the corrected coupling: a touching pair of iron spheres (linear range)
//! attracts 3.2 times as strongly as in the dipole model (the exact two-sphere contact
//! force). The builder's time-step estimate scales its magnetic contact load by this ratio
//! ([`NearContactTable::contact_force_ratio`]), so the recommended Hertz step shrinks with
//! the correction on (the Hertz stiffness grows as the load to the power $1/3$: the
//! collision time by about $3.2^{1/6} \approx 1.2$, the overdamped contact relaxation time
//! by $3.2^{1/3} \approx 1.5$). The ratio is the linear one; near saturation the real
//! contact force grows less, and the step is then conservative. The pair list is rebuilt whenever a position changes (any
//! bit), and reused while the positions are unchanged (every evaluation of one solve).
//!
//! ## What it does not touch
//! The correction acts on the particles' moments and forces (through
//! [`FieldOperator::fields`] and [`FieldOperator::fields_and_forces`]); the field at
//! arbitrary points ([`FieldOperator::field_at_points`]) stays the point-dipole field of
//! the inner operator. In a periodic magnetic boundary pairs are found by minimum image
//! (the correction is local, so it does not depend on the boundary). All magnetic
//! particles must share one radius and one particle susceptibility.
//!
//! ## Ideal poles
//! Between ideal poles ([`MagneticBoundary::Poles`](crate::MagneticBoundary::Poles); the
//! system builder switches this on, [`NearContactSum::with_ideal_poles`]) a sphere near a
//! pole interacts with the mirror images of itself and of its neighbours, which the inner
//! operator sums as point dipoles $(-m_x, -m_y, m_z)$ at the mirrored centres. The
//! correction treats each (particle, image) pair like a pair of particles at the image's
//! centre distance, with the image's moment, and gives the particle the whole pair force
//! (the image is not a particle; the pole takes the reaction). Two facts make this right:
//! - **A sphere and its own image are exact.** In a field normal to the pole, the mid plane
//!   of an axial pair of equal spheres is an equipotential (the potential is odd under the
//!   reflection), which is the boundary condition of an ideal pole. So a sphere at height
//!   $h$ above the pole has exactly the moment and the pull of one sphere of an axial pair
//!   at centre distance $2h$, and the correction, exact for that pair, is exact for it
//!   (`tests/near_contact.rs`: moments to $6\cdot10^{-7}$, forces to $1.2\cdot10^{-5}$).
//! - **Energy and symmetry.** The reflection maps the pair (particle $i$, image of $j$) onto
//!   (particle $j$, image of $i$), so the image couplings form a symmetric operator, the
//!   forces are the gradient of $-\tfrac12\sum_i \mathbf m_i\cdot\mathbf B_i$ at fixed
//!   moments, and the lateral image forces cancel (an ideal pole takes no lateral force);
//!   all tested.
//!
//! The transverse part of the pair with its own image ($m_x$, $m_y$, mirrored with the
//! opposite sign) is corrected with the table of equal transverse moments, which is not the
//! exact antisymmetric two-sphere coupling: an approximation of the same kind as the
//! pairwise treatment of clusters. Only the first image in each pole is corrected; images
//! of images lie at least two gaps away, beyond the cut-off unless the gap is below
//! $(1 + g_c/2)R$.

use std::sync::{Arc, Mutex, OnceLock};

use glam::{DMat2, DVec3};

use crate::consts::MU0;
use crate::error::{sci, ParameterError};
use crate::field::FieldOperator;
use crate::geometry::SimBox;
use crate::neighbour::NeighbourList;
use crate::two_sphere::{TwoSphereError, TwoSpheres};

/// Why a near-contact correction could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NearContactError {
    /// A parameter (cut-off, blend fraction, node count) was rejected.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// The particle susceptibility is zero or not finite: there is nothing to correct.
    #[error(
        "the near-contact correction needs a positive, finite initial particle \
         susceptibility, got chi_part = {}: use a magnetic law with a non-zero initial \
         slope, or leave the correction off",
        sci(.chi_part)
    )]
    Susceptibility {
        /// The particle susceptibility $\chi_p$.
        chi_part: f64,
    },
    /// $\chi_p \ge 3$ has no equivalent sphere ($\chi_p = 3\chi/(\chi + 3) < 3$ for every
    /// linear sphere); only possible with $\alpha > -1/3$.
    #[error(
        "the particle susceptibility chi_part = {} has no equivalent linear sphere \
         (a sphere has chi_part = 3 chi / (chi + 3) < 3): use alpha = -1/3, or a smaller \
         susceptibility, or leave the near-contact correction off",
        sci(.chi_part)
    )]
    NoEquivalentSphere {
        /// The particle susceptibility $\chi_p$.
        chi_part: f64,
    },
    /// The magnetic particles differ in radius or particle susceptibility.
    #[error(
        "the near-contact correction needs one radius and one particle susceptibility for \
         all magnetic particles; found radius {} m / chi_part {} and radius {} m / \
         chi_part {}: use one species, or leave the correction off",
        sci(.radius_1),
        sci(.chi_1),
        sci(.radius_2),
        sci(.chi_2)
    )]
    MixedSpecies {
        /// Radius of the first species \[m\].
        radius_1: f64,
        /// Particle susceptibility of the first species.
        chi_1: f64,
        /// Radius of the differing species \[m\].
        radius_2: f64,
        /// Particle susceptibility of the differing species.
        chi_2: f64,
    },
    /// A two-sphere solve for the table failed.
    #[error("building the near-contact table failed: {0}")]
    TwoSphere(#[from] TwoSphereError),
}

/// The settings of the near-contact correction (see the [module docs](self)).
///
/// ```
/// use mrfluid::near_contact::NearContact;
/// let nc = NearContact::new(1.0)?; // correct pairs with a gap below one radius
/// assert_eq!(nc.cutoff(), 1.0);
/// assert_eq!(nc.blend(), 0.5); // exact up to 0.5 R, blended to the dipole by 1 R
/// assert!(NearContact::new(0.0).is_err());
/// # Ok::<(), mrfluid::near_contact::NearContactError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearContact {
    cutoff: f64,
    blend: f64,
    nodes: usize,
}

impl NearContact {
    /// The correction for pairs whose gap $d - 2R$ is below `cutoff` $\cdot R$
    /// (dimensionless, in radii; `(0, 4]`), blended over the outer half of that range.
    ///
    /// # Errors
    /// [`NearContactError::Parameter`] for a cut-off outside `(0, 4]`.
    pub fn new(cutoff: f64) -> Result<Self, NearContactError> {
        if !(cutoff > 0.0 && cutoff <= 4.0) {
            return Err(ParameterError::OutOfRange {
                name: "near-contact cut-off (gap / radius)",
                value: cutoff,
                range: "(0, 4]",
            }
            .into());
        }
        Ok(Self {
            cutoff,
            blend: 0.5,
            nodes: 32,
        })
    }

    /// The fraction $w$ of the cut-off range over which the correction is switched off
    /// (`(0, 1]`; default 0.5): exact for gaps up to $(1 - w)g_c$.
    ///
    /// # Errors
    /// [`NearContactError::Parameter`] for a fraction outside `(0, 1]`.
    pub fn with_blend(mut self, fraction: f64) -> Result<Self, NearContactError> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "near-contact blend fraction",
                value: fraction,
                range: "(0, 1]",
            }
            .into());
        }
        self.blend = fraction;
        Ok(self)
    }

    /// The number of table intervals (`[4, 1024]`, default 32); the interpolation error
    /// falls as its fourth power.
    ///
    /// # Errors
    /// [`NearContactError::Parameter`] outside `[4, 1024]`.
    pub fn with_nodes(mut self, nodes: usize) -> Result<Self, NearContactError> {
        if !(4..=1024).contains(&nodes) {
            return Err(ParameterError::OutOfRange {
                name: "near-contact table intervals",
                value: nodes as f64,
                range: "[4, 1024]",
            }
            .into());
        }
        self.nodes = nodes;
        Ok(self)
    }

    /// The cut-off gap $g_c/R$ (dimensionless).
    pub fn cutoff(&self) -> f64 {
        self.cutoff
    }

    /// The blend fraction $w$.
    pub fn blend(&self) -> f64 {
        self.blend
    }

    /// The number of table intervals.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// The table for particle susceptibility `chi_part` (shared for the process: built on
    /// first use, then reused).
    ///
    /// # Errors
    /// [`NearContactError::Susceptibility`], [`NearContactError::NoEquivalentSphere`], or
    /// [`NearContactError::TwoSphere`] if a two-sphere solve fails.
    pub fn table(&self, chi_part: f64) -> Result<Arc<NearContactTable>, NearContactError> {
        type Cache = Mutex<Vec<((u64, u64, usize), Arc<NearContactTable>)>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let key = (chi_part.to_bits(), self.cutoff.to_bits(), self.nodes);
        let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
        if let Some((_, t)) = cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .iter()
            .find(|(k, _)| *k == key)
        {
            return Ok(Arc::clone(t));
        }
        let table = Arc::new(NearContactTable::build(chi_part, self.cutoff, self.nodes)?);
        cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .push((key, Arc::clone(&table)));
        Ok(table)
    }

    /// Wraps `inner` with the correction for spheres of radius `radius` \[m\] and particle
    /// susceptibility `chi_part`, finding pairs by minimum image in `sim_box` (pass
    /// [`SimBox::open`] when the inner sums are not periodic).
    ///
    /// # Errors
    /// As [`table`](Self::table); [`NearContactError::Parameter`] for a bad radius.
    pub fn wrap(
        &self,
        inner: Box<dyn FieldOperator>,
        radius: f64,
        chi_part: f64,
        sim_box: SimBox,
    ) -> Result<NearContactSum, NearContactError> {
        if !(radius > 0.0 && radius.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "near-contact sphere radius [m]",
                value: radius,
            }
            .into());
        }
        let table = self.table(chi_part)?;
        let list = NeighbourList::new(self.cutoff * radius)?;
        Ok(NearContactSum {
            inner,
            table,
            settings: *self,
            radius,
            sim_box,
            list,
            cached: Vec::new(),
            radii: Vec::new(),
            pairs: Vec::new(),
            valid: false,
            poles: None,
            image_list: NeighbourList::new(self.cutoff * radius)?,
            image_points: Vec::new(),
            image_radii: Vec::new(),
            image_source: Vec::new(),
            image_pairs: Vec::new(),
        })
    }
}

/// The tabulated corrected couplings $K^\mathrm{c}\_\parallel$, $K^\mathrm{c}\_\perp$ of one
/// particle susceptibility, for spheres of unit radius (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct NearContactTable {
    chi_part: f64,
    chi_sphere: f64,
    cutoff: f64,
    /// $u$ step between nodes.
    du: f64,
    /// Per node: gap, $K_\parallel$, $\mathrm dK_\parallel/\mathrm dg$, $K_\perp$,
    /// $\mathrm dK_\perp/\mathrm dg$ (unit radius).
    nodes: Vec<[f64; 5]>,
    /// Largest estimated relative error of the two-sphere solutions at the nodes.
    node_error: f64,
}

/// $g_0$ of the node map $u = \ln(1 + g/g_0)$ (gap in radii).
const G0: f64 = 0.01;

impl NearContactTable {
    fn build(chi_part: f64, cutoff: f64, n: usize) -> Result<Self, NearContactError> {
        if !(chi_part > 0.0 && chi_part.is_finite()) {
            return Err(NearContactError::Susceptibility { chi_part });
        }
        if chi_part >= 3.0 {
            return Err(NearContactError::NoEquivalentSphere { chi_part });
        }
        let chi = 3.0 * chi_part / (3.0 - chi_part);
        let pair = TwoSpheres::new(1.0, 1.0, chi, chi)?;
        let vchi = std::f64::consts::PI * 4.0 / 3.0 * chi_part;
        let du = (1.0 + cutoff / G0).ln() / n as f64;
        let mut nodes = Vec::with_capacity(n + 1);
        let mut node_error: f64 = 0.0;
        let base = if chi < 20.0 { 128 } else { 256 };
        for k in 0..=n {
            let g = if k == n {
                cutoff
            } else {
                G0 * ((k as f64 * du).exp() - 1.0)
            };
            let mut row = [g, 0.0, 0.0, 0.0, 0.0];
            for (c, h) in [(1, DVec3::Z), (3, DVec3::X)] {
                let s = if k == 0 {
                    pair.touching(DVec3::Z, h, base)?
                } else {
                    let sep = DVec3::Z * (2.0 + g);
                    match pair.solve_converged(sep, h, 1e-10) {
                        Ok(s) => s,
                        Err(TwoSphereError::NotConverged { change, .. }) => {
                            let s = pair.solve(sep, h, 1024)?;
                            crate::two_sphere::TwoSphereSolution { error: change, ..s }
                        }
                        Err(e) => return Err(e.into()),
                    }
                };
                node_error = node_error.max(s.error);
                // per sphere: moment per unit field and its derivative in d (the force on
                // sphere 2 along e is (mu0 / 2) dc/dd H^2 with c = 2 p)
                let p = if c == 1 {
                    s.moments[0].z
                } else {
                    s.moments[0].x
                };
                let dp = s.force.z / MU0;
                row[c] = 1.0 / vchi - 1.0 / p;
                row[c + 1] = dp / (p * p);
            }
            nodes.push(row);
        }
        Ok(Self {
            chi_part,
            chi_sphere: chi,
            cutoff,
            du,
            nodes,
            node_error,
        })
    }

    /// The particle susceptibility $\chi_p$ the table was built for.
    pub fn chi_part(&self) -> f64 {
        self.chi_part
    }

    /// The equivalent sphere's material susceptibility $\chi = 3\chi_p/(3 - \chi_p)$.
    pub fn chi_sphere(&self) -> f64 {
        self.chi_sphere
    }

    /// The ratio of the exact attraction of two touching spheres in a field along their
    /// line of centres (linear range) to the point-dipole model's for the same spheres and
    /// field: $(p^\mathrm{c}/p^\mathrm{d})^2\\,K^{\mathrm c\prime}\_\parallel/K^\prime\_\parallel$ at
    /// contact, with the moments per unit field $p = V\chi_p/(1 - V\chi_p K)$ of the
    /// corrected and the dipole coupling. 3.2 for iron ($\chi = 5.7$); the system's
    /// time-step estimate scales its magnetic contact load by it.
    pub fn contact_force_ratio(&self) -> f64 {
        let c = 1.0 / (4.0 * std::f64::consts::PI);
        let v = 4.0 / 3.0 * std::f64::consts::PI; // unit radius
        let vchi = v * self.chi_part;
        let (k_d, dk_d) = (2.0 * c / 8.0, -6.0 * c / 16.0); // at d = 2
        let k = self.coupling(0.0);
        let (p_c, p_d) = (vchi / (1.0 - vchi * k[0]), vchi / (1.0 - vchi * k_d));
        (p_c / p_d).powi(2) * k[1] / dk_d
    }

    /// The largest error estimate of the two-sphere solutions at the nodes (relative).
    pub fn node_error(&self) -> f64 {
        self.node_error
    }

    /// The gaps of the nodes (in radii), contact first.
    pub fn node_gaps(&self) -> Vec<f64> {
        self.nodes.iter().map(|r| r[0]).collect()
    }

    /// The corrected couplings at gap `gap` (in radii) for unit radius:
    /// $(K^\mathrm{c}\_\parallel, \mathrm dK^\mathrm{c}\_\parallel/\mathrm dg, K^\mathrm{c}\_\perp, \mathrm dK^\mathrm{c}\_\perp/\mathrm dg)$
    /// in units of $R^{-3}$ and $R^{-4}$ (divide by $R^3$, $R^4$ for radius $R$). Gaps
    /// below $-10^{-9}$ (overlap beyond rounding) give the contact value and zero
    /// derivative; gaps between that and zero count as touching (value and derivative at
    /// contact); gaps beyond the cut-off are clamped to it.
    pub fn coupling(&self, gap: f64) -> [f64; 4] {
        // overlap beyond rounding (1e-9 R, the builder's touching tolerance): contact value
        if !(gap >= -1e-9) {
            let r = &self.nodes[0];
            return [r[1], 0.0, r[3], 0.0];
        }
        let g = gap.clamp(0.0, self.cutoff);
        let u = (1.0 + g / G0).ln();
        let last = self.nodes.len() - 2;
        let k = ((u / self.du) as usize).min(last);
        let (a, b) = (&self.nodes[k], &self.nodes[k + 1]);
        let (ua, ub) = ((1.0 + a[0] / G0).ln(), (1.0 + b[0] / G0).ln());
        let h = ub - ua;
        let t = ((u - ua) / h).clamp(0.0, 1.0);
        // dg/du = g + g0
        let (ja, jb) = (a[0] + G0, b[0] + G0);
        let jac = g + G0;
        let mut out = [0.0; 4];
        for (o, c) in [(0, 1), (2, 3)] {
            let (y0, y1) = (a[c], b[c]);
            let (m0, m1) = (a[c + 1] * ja * h, b[c + 1] * jb * h);
            let (t2, t3) = (t * t, t * t * t);
            let value = (2.0 * t3 - 3.0 * t2 + 1.0) * y0
                + (t3 - 2.0 * t2 + t) * m0
                + (-2.0 * t3 + 3.0 * t2) * y1
                + (t3 - t2) * m1;
            let dvalue_dt = (6.0 * t2 - 6.0 * t) * y0
                + (3.0 * t2 - 4.0 * t + 1.0) * m0
                + (-6.0 * t2 + 6.0 * t) * y1
                + (3.0 * t2 - 2.0 * t) * m1;
            out[o] = value;
            out[o + 1] = dvalue_dt / h / jac;
        }
        out
    }

    /// The largest relative error of the interpolated moment per unit field $p$ of one
    /// sphere of the pair, $\lvert \Delta p\rvert / p$ with
    /// $p = 1/(1/(V\chi_p) - K^\mathrm{c})$, along and across, at the midpoints (in $u$) of
    /// every interval, against direct two-sphere solves at relative accuracy $10^{-10}$.
    ///
    /// # Errors
    /// [`NearContactError::TwoSphere`] if a reference solve fails.
    pub fn interpolation_error(&self) -> Result<f64, NearContactError> {
        let pair = TwoSpheres::new(1.0, 1.0, self.chi_sphere, self.chi_sphere)?;
        let vchi = std::f64::consts::PI * 4.0 / 3.0 * self.chi_part;
        let mut worst: f64 = 0.0;
        for w in self.nodes.windows(2) {
            let (ua, ub) = ((1.0 + w[0][0] / G0).ln(), (1.0 + w[1][0] / G0).ln());
            let g = G0 * ((0.5 * (ua + ub)).exp() - 1.0);
            let k = self.coupling(g);
            for (h, kc) in [(DVec3::Z, k[0]), (DVec3::X, k[2])] {
                let s = pair.solve_converged(DVec3::Z * (2.0 + g), h, 1e-10)?;
                let exact = s.moments[0].dot(h);
                let interp = 1.0 / (1.0 / vchi - kc);
                worst = worst.max((interp - exact).abs() / exact);
            }
        }
        Ok(worst)
    }
}

/// One close pair, cached while the positions are unchanged: indices, unit vector
/// $\hat{\mathbf e}$ from `i` to `j`, distance, the correction $a$, $b$ \[1/m³\] and their
/// derivatives $a^\prime$, $b^\prime$ \[1/m⁴\].
#[derive(Debug, Clone, Copy)]
struct Pair {
    i: usize,
    j: usize,
    e: DVec3,
    d: f64,
    a: f64,
    b: f64,
    da: f64,
    db: f64,
}

/// A [`FieldOperator`] that adds the near-contact correction to an inner operator's fields
/// and forces (see the [module docs](self)); built by [`NearContact::wrap`], or by the
/// system builder.
#[derive(Debug)]
pub struct NearContactSum {
    inner: Box<dyn FieldOperator>,
    table: Arc<NearContactTable>,
    settings: NearContact,
    radius: f64,
    sim_box: SimBox,
    list: NeighbourList,
    cached: Vec<DVec3>,
    /// One radius per particle, for the cell list (kept between rebuilds).
    radii: Vec<f64>,
    pairs: Vec<Pair>,
    valid: bool,
    /// The planes $z_\mathrm{lo}$, $z_\mathrm{hi}$ \[m\] of ideal poles, whose mirror images
    /// are corrected too ([`NearContactSum::with_ideal_poles`]).
    poles: Option<(f64, f64)>,
    image_list: NeighbourList,
    /// Scratch of the image search: the particles near one pole, then their mirror images.
    image_points: Vec<DVec3>,
    image_radii: Vec<f64>,
    /// Particle index of each entry of `image_points` (real ones first).
    image_source: Vec<usize>,
    /// Close (particle, mirror image) pairs: `i` the particle, `j` the particle whose image
    /// it is, `e` from `i` to the image.
    image_pairs: Vec<Pair>,
}

/// The quintic switch $S(t)$ (1 at $t \le 0$, 0 at $t \ge 1$) and $\mathrm dS/\mathrm dt$.
fn switch(t: f64) -> (f64, f64) {
    if t <= 0.0 {
        (1.0, 0.0)
    } else if t >= 1.0 {
        (0.0, 0.0)
    } else {
        let t2 = t * t;
        (
            1.0 - t2 * t * (10.0 - 15.0 * t + 6.0 * t2),
            -30.0 * t2 * (1.0 - t) * (1.0 - t),
        )
    }
}

impl NearContactSum {
    /// The table in use.
    pub fn table(&self) -> &NearContactTable {
        &self.table
    }

    /// The settings in use.
    pub fn settings(&self) -> NearContact {
        self.settings
    }

    /// Number of corrected pairs at the last evaluation.
    pub fn corrected_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// Number of corrected (particle, pole image) pairs at the last evaluation (zero
    /// unless [`with_ideal_poles`](Self::with_ideal_poles)); a particle near a pole and
    /// its own image count as one.
    pub fn corrected_image_pairs(&self) -> usize {
        self.image_pairs.len()
    }

    /// Corrects also the pairs of a particle and the mirror image of a particle (itself
    /// included) in the ideal poles at `z_lo` and `z_hi` \[m\] (the planes of a
    /// [`MagneticBoundary::Poles`](crate::MagneticBoundary::Poles) box; the system builder
    /// sets this). See "Ideal poles" in the [module docs](self).
    ///
    /// # Errors
    /// [`NearContactError::Parameter`] unless `z_lo < z_hi`, both finite.
    pub fn with_ideal_poles(mut self, z_lo: f64, z_hi: f64) -> Result<Self, NearContactError> {
        if !(z_lo.is_finite() && z_hi.is_finite()) {
            return Err(ParameterError::NotFinite {
                name: "pole plane z [m]",
                value: if z_lo.is_finite() { z_hi } else { z_lo },
            }
            .into());
        }
        if !(z_lo < z_hi) {
            return Err(ParameterError::OutOfRange {
                name: "upper pole plane z_hi [m] (must exceed z_lo)",
                value: z_hi,
                range: "(z_lo, inf)",
            }
            .into());
        }
        self.poles = Some((z_lo, z_hi));
        self.valid = false;
        Ok(self)
    }

    /// The correction of one pair at centre distance `d` \[m\]: $(a, b, a^\prime, b^\prime)$.
    fn correction(&self, d: f64) -> Option<[f64; 4]> {
        let r = self.radius;
        let g = d / r - 2.0;
        let gc = self.settings.cutoff;
        if !(g < gc) {
            return None;
        }
        let start = gc * (1.0 - self.settings.blend);
        let (s, ds_dt) = switch((g - start) / (gc * self.settings.blend));
        let ds = ds_dt / (gc * self.settings.blend); // per unit gap (radii)
        let k = self.table.coupling(g);
        let c = 1.0 / (4.0 * std::f64::consts::PI);
        let dd = d / r; // distance in radii
        let (kpar, kperp) = (2.0 * c / dd.powi(3), -c / dd.powi(3));
        let (dkpar, dkperp) = (-6.0 * c / dd.powi(4), 3.0 * c / dd.powi(4));
        let a = s * (k[0] - kpar);
        let b = s * (k[2] - kperp);
        let da = ds * (k[0] - kpar) + s * (k[1] - dkpar);
        let db = ds * (k[2] - kperp) + s * (k[3] - dkperp);
        let (r3, r4) = (r * r * r, r * r * r * r);
        Some([a / r3, b / r3, da / r4, db / r4])
    }

    /// Rebuilds the pair cache unless `positions` equal the cached ones bit for bit.
    fn update(&mut self, positions: &[DVec3]) {
        let same = self.valid
            && self.cached.len() == positions.len()
            && self.cached.iter().zip(positions).all(|(a, b)| {
                a.x.to_bits() == b.x.to_bits()
                    && a.y.to_bits() == b.y.to_bits()
                    && a.z.to_bits() == b.z.to_bits()
            });
        if same {
            return;
        }
        self.cached.clear();
        self.cached.extend_from_slice(positions);
        self.pairs.clear();
        let n = positions.len();
        if n >= 2 {
            self.radii.resize(n, self.radius);
            self.list.rebuild(positions, &self.radii, n, &self.sim_box);
            let mut pairs = std::mem::take(&mut self.pairs);
            for &(i, j) in self.list.pairs() {
                let (i, j) = (i.min(j) as usize, i.max(j) as usize);
                let r = self.sim_box.minimum_image(positions[j] - positions[i]);
                let d = r.length();
                if !(d > 0.0) {
                    continue; // coincident: dropped, the rule of the dipole sums
                }
                if let Some([a, b, da, db]) = self.correction(d) {
                    pairs.push(Pair {
                        i,
                        j,
                        e: r / d,
                        d,
                        a,
                        b,
                        da,
                        db,
                    });
                }
            }
            // a fixed order, independent of how the cell list enumerates pairs
            pairs.sort_unstable_by_key(|p| (p.i, p.j));
            self.pairs = pairs;
        }
        self.update_images(positions);
        self.valid = true;
    }

    /// Rebuilds the (particle, pole image) pairs for `positions`.
    fn update_images(&mut self, positions: &[DVec3]) {
        self.image_pairs.clear();
        let Some((z_lo, z_hi)) = self.poles else {
            return;
        };
        // A particle and the image of another in the plane z0 are closer than the cut-off
        // distance (2 + g_c) R only if both centres lie within it of the plane.
        let reach = (2.0 + self.settings.cutoff) * self.radius;
        let mut pairs = std::mem::take(&mut self.image_pairs);
        for (pole, z0) in [z_lo, z_hi].into_iter().enumerate() {
            self.image_points.clear();
            self.image_source.clear();
            for (k, p) in positions.iter().enumerate() {
                if (p.z - z0).abs() < reach {
                    self.image_points.push(*p);
                    self.image_source.push(k);
                }
            }
            let n_real = self.image_points.len();
            if n_real == 0 {
                continue;
            }
            for k in 0..n_real {
                let p = self.image_points[k];
                self.image_points.push(DVec3::new(p.x, p.y, 2.0 * z0 - p.z));
                self.image_source.push(self.image_source[k]);
            }
            self.image_radii.clear();
            self.image_radii.resize(2 * n_real, self.radius);
            // the images are listed as fixed particles: only (particle, image) pairs and the
            // particles' own pairs (skipped here) come out
            self.image_list
                .rebuild(&self.image_points, &self.image_radii, n_real, &self.sim_box);
            for &(a, b) in self.image_list.pairs() {
                let (a, b) = (a.min(b) as usize, a.max(b) as usize);
                if a >= n_real || b < n_real {
                    continue;
                }
                let (i, j) = (self.image_source[a], self.image_source[b]);
                let r = self
                    .sim_box
                    .minimum_image(self.image_points[b] - positions[i]);
                let d = r.length();
                if !(d > 0.0) {
                    continue; // a centre on the pole plane: its own image coincides
                }
                if let Some([a, b, da, db]) = self.correction(d) {
                    pairs.push(Pair {
                        i,
                        j: j + pole * positions.len(),
                        e: r / d,
                        d,
                        a,
                        b,
                        da,
                        db,
                    });
                }
            }
        }
        pairs.sort_unstable_by_key(|p| (p.i, p.j));
        for p in &mut pairs {
            p.j %= positions.len();
        }
        self.image_pairs = pairs;
    }

    fn add_fields(&self, moments: &[DVec3], fields: &mut [DVec3]) {
        for p in &self.pairs {
            let (mi, mj) = (moments[p.i], moments[p.j]);
            let ab = p.a - p.b;
            fields[p.i] += MU0 * (p.b * mj + ab * p.e.dot(mj) * p.e);
            fields[p.j] += MU0 * (p.b * mi + ab * p.e.dot(mi) * p.e);
        }
        for p in &self.image_pairs {
            let mj = pole_image(moments[p.j]);
            fields[p.i] += MU0 * (p.b * mj + (p.a - p.b) * p.e.dot(mj) * p.e);
        }
    }

    fn add_forces(&self, moments: &[DVec3], forces: &mut [DVec3]) {
        for p in &self.pairs {
            let f = pair_force(p, moments[p.i], moments[p.j]);
            forces[p.j] += f;
            forces[p.i] -= f;
        }
        // the image is not a particle: the particle takes the whole pair force
        for p in &self.image_pairs {
            forces[p.i] -= pair_force(p, moments[p.i], pole_image(moments[p.j]));
        }
    }
}

/// The moment of the mirror image of `m` in an ideal pole, $(-m_x, -m_y, m_z)$.
fn pole_image(m: DVec3) -> DVec3 {
    DVec3::new(-m.x, -m.y, m.z)
}

/// The corrected-minus-dipole force \[N\] on the second member of pair `p` with moments
/// `mi`, `mj` \[A m²\] (the first feels the opposite).
fn pair_force(p: &Pair, mi: DVec3, mj: DVec3) -> DVec3 {
    let (ei, ej) = (mi.dot(p.e), mj.dot(p.e));
    let radial = p.db * mi.dot(mj) + (p.da - p.db) * ei * ej;
    MU0 * (radial * p.e + (p.a - p.b) / p.d * (ej * mi + ei * mj - 2.0 * ei * ej * p.e))
}

impl FieldOperator for NearContactSum {
    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
        self.inner.fields(positions, moments, fields);
        self.update(positions);
        self.add_fields(moments, fields);
    }

    fn fields_and_forces(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        self.inner
            .fields_and_forces(positions, moments, fields, forces);
        self.update(positions);
        self.add_fields(moments, fields);
        self.add_forces(moments, forces);
    }

    /// The inner operator's strain derivative (`None` if it has none) plus that of the
    /// corrections: $-\Delta\mathbf F_{ij}\otimes\mathbf r_{ij}$ per corrected pair ($\Delta\mathbf F$
    /// the corrected-minus-dipole force on $j$, $\mathbf r_{ij}$ the minimum-image vector from
    /// $i$ to $j$), and half of it per (particle, pole image) pair with the in-plane part of
    /// the vector to the image (each such pair is half of the energy it corrects; a
    /// sphere's own image lies straight above or below it and adds nothing).
    fn lattice_virial(&mut self, positions: &[DVec3], moments: &[DVec3]) -> Option<DMat2> {
        let inner = self.inner.lattice_virial(positions, moments)?;
        self.update(positions);
        let mut d = inner;
        for p in &self.pairs {
            let f = pair_force(p, moments[p.i], moments[p.j]).truncate();
            let r = (p.d * p.e).truncate();
            d -= DMat2::from_cols(f * r.x, f * r.y);
        }
        for p in &self.image_pairs {
            let f = pair_force(p, moments[p.i], pole_image(moments[p.j])).truncate();
            let r = (p.d * p.e).truncate();
            d -= 0.5 * DMat2::from_cols(f * r.x, f * r.y);
        }
        Some(d)
    }

    /// The inner operator's point-dipole field, uncorrected (see the [module docs](self)).
    fn field_at_points(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: &[DVec3],
        out: &mut [DVec3],
    ) {
        self.inner.field_at_points(positions, moments, points, out);
    }

    fn name(&self) -> &'static str {
        match self.inner.name() {
            "direct" => "direct+near-contact",
            "fmm" => "fmm+near-contact",
            "slab-pme" => "slab-pme+near-contact",
            "poles-pme" => "poles-pme+near-contact",
            "slab-ewald" => "slab-ewald+near-contact",
            "poles-ewald" => "poles-ewald+near-contact",
            _ => "near-contact",
        }
    }
}
