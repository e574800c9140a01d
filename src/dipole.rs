//! Pure point-dipole kernels (paper Eqs. 2, 3, 8).
//!
//! Conventions as in the paper: $\mathbf r_{ij} = \mathbf r_i - \mathbf r_j$ points from
//! $j$ to $i$; moments in [A m²]; fields in \[T\]; energies in \[J\]; forces in \[N\].
//! The kernels are not defined at $\mathbf r_{ij} = 0$ (they return non-finite values);
//! callers exclude self-pairs, and the system builder rejects coincident particles.

use glam::DVec3;

use crate::consts::MU0_OVER_4PI;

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
    let r2 = r_ij.length_squared();
    let inv_r2 = 1.0 / r2;
    let inv_r3 = inv_r2 * inv_r2.sqrt();
    let mr = m_j.dot(r_ij);
    MU0_OVER_4PI * inv_r3 * (3.0 * mr * inv_r2 * r_ij - m_j)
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
    let r2 = r_ij.length_squared();
    let inv_r2 = 1.0 / r2;
    let inv_r3 = inv_r2 * inv_r2.sqrt();
    MU0_OVER_4PI * inv_r3 * (m_i.dot(m_j) - 3.0 * m_i.dot(r_ij) * m_j.dot(r_ij) * inv_r2)
}

/// Force \[N\] on dipole $i$ from dipole $j$ (Eq. 3), $\mathbf F_{ij} = -\nabla_i E_{ij}$ at
/// fixed moments:
///
/// $$ \mathbf F_{ij} = \frac{3\mu_0}{4\pi}\left[\frac{(\mathbf m_i\cdot\mathbf m_j)\mathbf r_{ij} +
///   (\mathbf m_j\cdot\mathbf r_{ij})\mathbf m_i + (\mathbf m_i\cdot\mathbf r_{ij})\mathbf m_j}{r_{ij}^5} -
///   5\frac{(\mathbf m_i\cdot\mathbf r_{ij})(\mathbf m_j\cdot\mathbf r_{ij})\\,\mathbf r_{ij}}{r_{ij}^7}\right]. \tag{3} $$
///
/// Antisymmetric: `dipole_force(-r, m_j, m_i) == -dipole_force(r, m_i, m_j)`.
///
/// ```
/// use mrfluid::{dipole::dipole_force, glam::DVec3};
/// // two dipoles along z, i above j: i is pulled down (attraction)
/// let f = dipole_force(DVec3::Z, DVec3::Z, DVec3::Z);
/// assert!(f.z < 0.0 && f.x == 0.0);
/// ```
#[inline]
pub fn dipole_force(r_ij: DVec3, m_i: DVec3, m_j: DVec3) -> DVec3 {
    let r2 = r_ij.length_squared();
    let inv_r2 = 1.0 / r2;
    let inv_r5 = inv_r2 * inv_r2 * inv_r2.sqrt();
    let mi_r = m_i.dot(r_ij);
    let mj_r = m_j.dot(r_ij);
    3.0 * MU0_OVER_4PI
        * inv_r5
        * (m_i.dot(m_j) * r_ij + mj_r * m_i + mi_r * m_j - 5.0 * mi_r * mj_r * inv_r2 * r_ij)
}
