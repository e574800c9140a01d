//! Physical constants, in SI units.
//!
//! The crate uses the paper's value of the vacuum permeability,
//! $\mu_0 = 4\pi\cdot 10^{-7}\ \mathrm{T\\,m/A}$ (paper, below Eq. 2). Since the 2019
//! redefinition of the SI, $\mu_0$ is a measured quantity; CODATA 2018 gives
//! $\mu_0 = 1.256\\,637\\,062\\,12(19)\cdot 10^{-6}\ \mathrm{T\\,m/A}$, which is larger than
//! $4\pi\cdot 10^{-7}$ by a relative $5.5\cdot 10^{-10}$. That difference is far below
//! every other uncertainty of the model; [`MU0_CODATA2018`] is provided for users who
//! want to quantify it.

/// Vacuum permeability $\mu_0 = 4\pi\cdot 10^{-7}$ [T m/A], as used by the paper.
///
/// ```
/// assert!((mrfluid::MU0 - 1.2566370614359173e-6).abs() < 1e-21);
/// ```
pub const MU0: f64 = 4.0 * std::f64::consts::PI * 1e-7;

/// Vacuum permeability from CODATA 2018, $1.25663706212\cdot 10^{-6}$ [T m/A].
///
/// ```
/// let rel = (mrfluid::consts::MU0_CODATA2018 - mrfluid::MU0) / mrfluid::MU0;
/// assert!(rel > 5.0e-10 && rel < 6.0e-10);
/// ```
pub const MU0_CODATA2018: f64 = 1.256_637_062_12e-6;

/// $\mu_0 / 4\pi = 10^{-7}$ [T m/A], the prefactor of the dipole kernels (Eqs. 2, 3, 8).
pub const MU0_OVER_4PI: f64 = 1e-7;

/// Density of iron [kg/m³], for particle masses in Newtonian dynamics (Eq. 1).
pub const IRON_DENSITY: f64 = 7874.0;

/// Volume of a sphere of radius `radius` \[m\], in \[m³\]: $V = \tfrac{4}{3}\pi R^3$.
///
/// ```
/// let v = mrfluid::consts::sphere_volume(0.5e-6);
/// assert!((v - 5.235987755982988e-19).abs() < 1e-30);
/// ```
#[inline]
pub fn sphere_volume(radius: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * radius * radius * radius
}
