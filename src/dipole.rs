//! Pure point-dipole kernels (paper Eqs. 2, 3, 8).
//!
//! Conventions as in the paper: $\mathbf r_{ij} = \mathbf r_i - \mathbf r_j$ points from
//! $j$ to $i$; moments in [A m²]; fields in \[T\]; energies in \[J\]; forces in \[N\].
//! The kernels are not defined at $\mathbf r_{ij} = 0$ (they return non-finite values);
//! callers exclude self-pairs; the field sums drop coincident pairs (the rule of
//! `field::pair`), and the system builder rejects coincident particles.
//!
//! These are the crate's one pair kernel (`field::pair`, the same algebra the direct sums
//! and the multipole near field vectorise) evaluated for one pair in `f64`.

use glam::DVec3;

use crate::consts::MU0_OVER_4PI;
use crate::field::pair::{dot, Pair};

/// The pair of separation `r_ij` as one `f64` lane, with $u = 1/r$.
#[inline(always)]
fn pair(r_ij: DVec3) -> Pair<f64> {
    let d = r_ij.to_array();
    let r2 = dot(&d, &d);
    Pair::new(d, 1.0 / r2.sqrt())
}

/// Field \[T\] at $\mathbf r_i$ of a dipole $\mathbf m_j$ at $\mathbf r_j$, with
/// `r_ij` $= \mathbf r_i - \mathbf r_j$ (Eq. 8):
///
/// $$ \mathbf B_{ij} = \frac{\mu_0}{4\pi}\left[\frac{3(\mathbf m_j\cdot\mathbf r_{ij})\\,
///    \mathbf r_{ij}}{r_{ij}^5} - \frac{\mathbf m_j}{r_{ij}^3}\right]. \tag{8} $$
///
/// ```
/// use mrfluid::{dipole::dipole_field, glam::DVec3, MU0};
/// // On the axis: B = mu0 m / (2 pi z^3) (Eq. 20)
/// let b = dipole_field(DVec3::new(0.0, 0.0, 2.0), DVec3::new(0.0, 0.0, 1.0));
/// assert!((b.z - MU0 / (2.0 * std::f64::consts::PI * 8.0)).abs() < 1e-22);
/// ```
#[inline]
pub fn dipole_field(r_ij: DVec3, m_j: DVec3) -> DVec3 {
    let p = pair(r_ij);
    let m = m_j.to_array();
    let b = p.field_terms(&m, dot(&m, &p.d));
    MU0_OVER_4PI * p.u3 * DVec3::from_array(b)
}

/// Interaction energy \[J\] of dipoles $\mathbf m_i$, $\mathbf m_j$ at separation `r_ij` (Eq. 2):
///
/// $$ E_{ij} = \frac{\mu_0}{4\pi}\left[\frac{\mathbf m_i\cdot\mathbf m_j}{r_{ij}^3} -
///    \frac{3(\mathbf m_i\cdot\mathbf r_{ij})(\mathbf m_j\cdot\mathbf r_{ij})}{r_{ij}^5}\right]
///    = {}-\mathbf m_i\cdot\mathbf B_{ij}. \tag{2} $$
///
/// ```
/// use mrfluid::{dipole::dipole_energy, glam::DVec3};
/// // head to tail is attractive, side by side repulsive
/// let m = DVec3::Z;
/// assert!(dipole_energy(DVec3::Z, m, m) < 0.0);
/// assert!(dipole_energy(DVec3::X, m, m) > 0.0);
/// ```
#[inline]
pub fn dipole_energy(r_ij: DVec3, m_i: DVec3, m_j: DVec3) -> f64 {
    let p = pair(r_ij);
    let (mi, mj) = (m_i.to_array(), m_j.to_array());
    let b = p.field_terms(&mj, dot(&mj, &p.d));
    -MU0_OVER_4PI * p.u3 * dot(&mi, &b)
}

/// Force \[N\] on dipole $i$ from dipole $j$ (Eq. 3), $\mathbf F_{ij} = -\nabla_i E_{ij}$ at
/// fixed moments:
///
/// $$ \mathbf F_{ij} = \frac{3\mu_0}{4\pi}\left[\frac{(\mathbf m_i\cdot\mathbf m_j)\mathbf r_{ij} +
///   (\mathbf m_j\cdot\mathbf r_{ij})\mathbf m_i + (\mathbf m_i\cdot\mathbf r_{ij})\mathbf m_j}{r_{ij}^5} -
///   5\frac{(\mathbf m_i\cdot\mathbf r_{ij})(\mathbf m_j\cdot\mathbf r_{ij})\\,\mathbf r_{ij}}{r_{ij}^7}\right]. \tag{3} $$
///
/// Antisymmetric up to rounding: `dipole_force(-r, m_j, m_i)` $= {}-$`dipole_force(r, m_i, m_j)`.
///
/// ```
/// use mrfluid::{dipole::dipole_force, glam::DVec3};
/// // two dipoles along z, i above j: i is pulled down (attraction)
/// let f = dipole_force(DVec3::Z, DVec3::Z, DVec3::Z);
/// assert!(f.z < 0.0 && f.x == 0.0);
/// ```
#[inline]
pub fn dipole_force(r_ij: DVec3, m_i: DVec3, m_j: DVec3) -> DVec3 {
    let p = pair(r_ij);
    let (mi, mj) = (m_i.to_array(), m_j.to_array());
    let g = p.force_terms(&mi, &mj, dot(&mi, &p.d), dot(&mj, &p.d));
    3.0 * MU0_OVER_4PI * p.u5() * DVec3::from_array(g)
}
