//! The exact linear two-sphere problem: two magnetizable spheres in a uniform applied field,
//! solved by a two-centre multipole expansion to any truncation order.
//!
//! The point-dipole model of the paper (Eqs. 3-4, 7-10) gives each sphere one moment at its
//! centre. For two spheres that nearly touch, the field of each sphere is far from uniform
//! over the other, the spheres acquire multipoles of every order, and the dipole model
//! underestimates both the moments and the attraction. This module gives the exact answer of
//! linear magnetostatics (constant permeabilities $\mu_i = 1 + \chi_i$, no saturation), as
//! the reference that near-contact corrections are measured against.
//!
//! ## The expansion
//! Sphere 1 (radius $a_1$, susceptibility $\chi_1$) at the origin, sphere 2 ($a_2$,
//! $\chi_2$) at $d\\,\hat{\mathbf z}$, applied field $\mathbf H_0$. By linearity the problem
//! splits into the field along the line of centres (azimuthal order $m = 0$) and the field
//! across it ($m = 1$). Outside the spheres the scalar potential is
//! $$\varphi = -\mathbf H_0\cdot\mathbf r + \sum_{n\ge1} A_n\\,\frac{P_n^m(\cos\theta_1)}{r_1^{n+1}}\cos m\phi + \sum_{n\ge1} B_n\\,\frac{P_n^m(\cos\theta_2)}{r_2^{n+1}}\cos m\phi,$$
//! inside sphere $i$ a regular series $\sum_l C_l\\,r_i^l P_l^m$. Near centre 1 the
//! multipoles of sphere 2 re-expand as (the addition theorem of solid harmonics along the
//! axis; $P_n^m$ without the Condon-Shortley phase)
//! $$\frac{P_n^m(\cos\theta_2)}{r_2^{n+1}} = \sum_{l\ge m} (-1)^{n+m}\frac{(n+l)!}{(n-m)!\\,(l+m)!}\frac{r_1^l}{d^{\\,n+l+1}}P_l^m(\cos\theta_1),$$
//! and near centre 2 those of sphere 1 carry the sign $(-1)^{l+m}$ instead. With $E_l$ the
//! coefficient of $r_1^l P_l^m$ of everything that is regular at centre 1 (the applied field
//! and sphere 2's multipoles), continuity of $\varphi$ and of $\mu\\,\partial_r\varphi$ on the
//! sphere give, order by order,
//! $$A_l = -\frac{(\mu_1 - 1)\\,l}{\mu_1 l + l + 1}\\,a_1^{2l+1}E_l,$$
//! and likewise for sphere 2. Truncated at order $L$ this is a dense linear system of
//! $2L$ unknowns per azimuthal order, solved here by LU decomposition with partial
//! pivoting. The moment of sphere $i$ is $4\pi$ times its dipole coefficient
//! ($4\pi A_1$, $4\pi B_1$). A single sphere gives
//! $\mathbf m = 4\pi a^3 \frac{\mu - 1}{\mu + 2}\mathbf H_0 = V\frac{3\chi}{\chi + 3}\mathbf H_0$,
//! the paper's Eq. 9 with $\alpha = -1/3$ in its linear range.
//!
//! ## Energy and force
//! For linear materials in a fixed applied field the free energy is
//! $W = -\frac{\mu_0}{2}\mathbf H_0\cdot(\mathbf m_1 + \mathbf m_2)$ and the force on sphere
//! 2 is $\mathbf F_2 = -\nabla_{\mathbf r_2} W$. With $c_\parallel(d)$ and $c_\perp(d)$ the
//! total moment per unit field along and across the line of centres $\hat{\mathbf e}$,
//! $$\mathbf F_2 = \frac{\mu_0}{2}\Big[\big(c_\parallel^\prime H_\parallel^2 + c_\perp^\prime H_\perp^2\big)\hat{\mathbf e} + \frac{2\\,(c_\parallel - c_\perp)\\,H_\parallel}{d}\\,\mathbf H_\perp\Big],$$
//! where the derivatives $c^\prime$ with respect to $d$ are exact derivatives of the truncated
//! system (one more solve with the same LU factors), not finite differences.
//! [`TwoSphereSolution::energy`] is the interaction part, $W$ minus its value for the two
//! spheres apart.
//!
//! ## Convergence
//! The series converge geometrically in $L$ at any gap $d - a_1 - a_2 > 0$, more slowly
//! as the gap closes and as $\chi$ grows (the ratio tends to 1 at contact).
//! [`TwoSpheres::solve_converged`] doubles $L$ until the moments and force change by less
//! than a requested relative amount. At exact contact convergence is only algebraic;
//! [`TwoSpheres::touching`] extrapolates the sequence $L = L_0, 2L_0, 4L_0$ and reports the
//! extrapolation's own change as its error estimate.

use glam::DVec3;

use crate::consts::MU0;
use crate::error::{sci, ParameterError};

/// Why a two-sphere solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TwoSphereError {
    /// An argument was rejected.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// The spheres overlap: the expansion needs $d \ge a_1 + a_2$.
    #[error(
        "the spheres overlap: centre distance {} m < sum of radii {} m; the two-sphere \
         expansion needs separate or touching spheres",
        sci(.distance),
        sci(.contact)
    )]
    Overlap {
        /// Centre distance \[m\].
        distance: f64,
        /// Sum of the radii \[m\].
        contact: f64,
    },
    /// The series did not reach the requested accuracy by the largest order.
    #[error(
        "the two-sphere series did not converge: relative change {} at order {order} is \
         above the requested {}; raise the order limit or ask for less (the series converge \
         slowly for nearly touching, highly permeable spheres)",
        sci(.change),
        sci(.tolerance)
    )]
    NotConverged {
        /// The largest order tried.
        order: usize,
        /// Relative change of the result between the last two orders.
        change: f64,
        /// The requested relative accuracy.
        tolerance: f64,
    },
}

/// Two spheres of linear, isotropic material (see the [module docs](self)).
///
/// ```
/// use mrfluid::two_sphere::TwoSpheres;
/// use mrfluid::glam::DVec3;
/// // Two iron spheres of radius 0.5 um, chi = 5.7, 0.2 um apart, field along the line
/// let pair = TwoSpheres::new(0.5e-6, 0.5e-6, 5.7, 5.7)?;
/// let h = DVec3::new(0.0, 0.0, 1e4); // [A/m]
/// let s = pair.solve_converged(DVec3::new(0.0, 0.0, 1.2e-6), h, 1e-10)?;
/// // each moment exceeds the isolated sphere's V 3 chi / (chi + 3) H
/// let iso = 4.0 / 3.0 * std::f64::consts::PI * 0.5e-6f64.powi(3) * 3.0 * 5.7 / 8.7 * 1e4;
/// assert!(s.moments[0].z > iso && s.moments[1].z > iso);
/// // and they attract: the force on the second sphere points to the first
/// assert!(s.force.z < 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoSpheres {
    radii: [f64; 2],
    chi: [f64; 2],
}

/// The solution of [`TwoSpheres::solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[must_use]
pub struct TwoSphereSolution {
    /// The dipole moments \[A m²\] of sphere 1 and sphere 2.
    pub moments: [DVec3; 2],
    /// The force \[N\] on sphere 2 (sphere 1 feels its negative).
    pub force: DVec3,
    /// The interaction free energy \[J\]: $W$ minus its value at infinite separation.
    pub energy: f64,
    /// The truncation order $L$ used.
    pub order: usize,
    /// Estimated relative error: the relative change of the moments and force from the
    /// previous order ([`TwoSpheres::solve_converged`], [`TwoSpheres::touching`]); NaN
    /// from [`TwoSpheres::solve`] alone.
    pub error: f64,
}

/// The dipole coefficients per unit field of one azimuthal order and their derivatives
/// with respect to the centre distance: `(p1, p2, dp1, dp2)`, with the moment of sphere
/// `i` equal to `p_i H` [A m^2 per A/m = m^3].
type Axis = [f64; 4];

impl TwoSpheres {
    /// Two spheres of radii `radius_1`, `radius_2` \[m\] and material susceptibilities
    /// `chi_1`, `chi_2` ($\mu_r = 1 + \chi$, the paper's $\chi_\mathrm{mat}$ in the linear
    /// range; zero gives a non-magnetic sphere).
    ///
    /// # Errors
    /// [`ParameterError`] for a non-positive or non-finite radius, or a negative or
    /// non-finite susceptibility.
    pub fn new(
        radius_1: f64,
        radius_2: f64,
        chi_1: f64,
        chi_2: f64,
    ) -> Result<Self, ParameterError> {
        for (name, r) in [
            ("sphere 1 radius [m]", radius_1),
            ("sphere 2 radius [m]", radius_2),
        ] {
            if !(r > 0.0 && r.is_finite()) {
                return Err(ParameterError::NotPositive { name, value: r });
            }
        }
        for (name, c) in [
            ("sphere 1 susceptibility", chi_1),
            ("sphere 2 susceptibility", chi_2),
        ] {
            if !(c >= 0.0 && c.is_finite()) {
                return Err(ParameterError::Negative { name, value: c });
            }
        }
        Ok(Self {
            radii: [radius_1, radius_2],
            chi: [chi_1, chi_2],
        })
    }

    /// The moment \[A m²\] of sphere `i` (0 or 1) alone in the field `h` \[A/m\]:
    /// $V_i \frac{3\chi_i}{\chi_i + 3}\mathbf H_0$.
    #[must_use]
    pub fn isolated_moment(&self, i: usize, h: DVec3) -> DVec3 {
        let (a, chi) = (self.radii[i & 1], self.chi[i & 1]);
        4.0 * std::f64::consts::PI * a.powi(3) * chi / (chi + 3.0) * h
    }

    /// Solves at truncation order `order` (multipole degrees $1..L$ on each sphere) for
    /// sphere 2 at `separation` $= \mathbf r_2 - \mathbf r_1$ \[m\] in the applied field `h`
    /// \[A/m\].
    ///
    /// # Errors
    /// [`TwoSphereError::Overlap`] if the spheres overlap; [`TwoSphereError::Parameter`]
    /// for a non-finite argument or `order` outside `1..=4096`.
    ///
    /// Cost: two dense LU decompositions (one per azimuthal order) of $2L$ unknowns
    /// ($\tfrac{16}{3}L^3$ flops each) and $32 L^2$ bytes; measured 0.003 s at $L = 128$,
    /// 0.19 s at 512 and 2.1 s at 1024 (one core of the 2-core Xeon of
    /// `docs/performance.md`, under load). Two equal spheres (same radius and
    /// susceptibility) use the mirror symmetry between them: $L$ unknowns, an eighth of the
    /// work.
    pub fn solve(
        &self,
        separation: DVec3,
        h: DVec3,
        order: usize,
    ) -> Result<TwoSphereSolution, TwoSphereError> {
        let (d, e) = self.check(separation, h)?;
        if !(1..=4096).contains(&order) {
            return Err(ParameterError::OutOfRange {
                name: "two-sphere truncation order",
                value: order as f64,
                range: "[1, 4096]",
            }
            .into());
        }
        let along = self.axis(d, order, 0);
        let across = self.axis(d, order, 1);
        Ok(self.assemble(d, e, h, along, across, order, f64::NAN))
    }

    /// Solves with the order doubled from 16 until the moments and the force change by
    /// less than `tolerance` (relative to their largest magnitudes), up to order 1024
    /// (a few seconds; see [`solve`](Self::solve) for the cost).
    ///
    /// # Errors
    /// As [`solve`](Self::solve); [`TwoSphereError::NotConverged`] if order 1024 does not
    /// reach `tolerance` (touching spheres: use [`touching`](Self::touching)).
    pub fn solve_converged(
        &self,
        separation: DVec3,
        h: DVec3,
        tolerance: f64,
    ) -> Result<TwoSphereSolution, TwoSphereError> {
        if !(tolerance > 0.0 && tolerance.is_finite()) {
            return Err(ParameterError::NotPositive {
                name: "two-sphere tolerance",
                value: tolerance,
            }
            .into());
        }
        let mut order = 16;
        let mut last = self.solve(separation, h, order)?;
        loop {
            order *= 2;
            let next = self.solve(separation, h, order)?;
            let change = relative_change(&last, &next);
            if change <= tolerance {
                return Ok(TwoSphereSolution {
                    error: change,
                    ..next
                });
            }
            if order >= 1024 {
                return Err(TwoSphereError::NotConverged {
                    order,
                    change,
                    tolerance,
                });
            }
            last = next;
        }
    }

    /// Touching spheres ($d = a_1 + a_2$ along the unit `direction`) in the field `h`
    /// \[A/m\]. At contact the series converge algebraically, as $L^{-p}$; the result is
    /// the extrapolation of orders $L_0, 2L_0, 4L_0$ (`base_order` $= L_0$, at most 1024)
    /// to $L \to \infty$ by fitting $x_L = x_\infty + c\\,L^{-p}$ to the three, component by
    /// component, and [`TwoSphereSolution::error`] is the extrapolation's change from the
    /// last order, an estimate of its error. The order reported is $4L_0$. For the $\chi$ of
    /// iron (5.7) the orders agree to $10^{-8}$ by $L = 128$ even at contact; for very
    /// permeable spheres convergence at contact is slow (at $\chi = 10^4$, $L_0 = 128$
    /// reports an error of 5 %), so read `error` before using the result.
    ///
    /// # Errors
    /// As [`solve`](Self::solve).
    pub fn touching(
        &self,
        direction: DVec3,
        h: DVec3,
        base_order: usize,
    ) -> Result<TwoSphereSolution, TwoSphereError> {
        let e = direction.try_normalize().ok_or(ParameterError::Malformed {
            name: "touching direction",
            reason: "the direction must be a non-zero finite vector",
        })?;
        if !(1..=1024).contains(&base_order) {
            return Err(ParameterError::OutOfRange {
                name: "two-sphere base order",
                value: base_order as f64,
                range: "[1, 1024]",
            }
            .into());
        }
        let separation = e * (self.radii[0] + self.radii[1]);
        let s = [
            self.solve(separation, h, base_order)?,
            self.solve(separation, h, 2 * base_order)?,
            self.solve(separation, h, 4 * base_order)?,
        ];
        let flat = |x: &TwoSphereSolution| {
            let m = x.moments;
            [
                m[0].x, m[0].y, m[0].z, m[1].x, m[1].y, m[1].z, x.force.x, x.force.y, x.force.z,
                x.energy,
            ]
        };
        let (f0, f1, f2) = (flat(&s[0]), flat(&s[1]), flat(&s[2]));
        let mut out = [0.0; 10];
        for k in 0..10 {
            out[k] = aitken(f0[k], f1[k], f2[k]);
        }
        let v = |o: usize| DVec3::new(out[o], out[o + 1], out[o + 2]);
        let extrapolated = TwoSphereSolution {
            moments: [v(0), v(3)],
            force: v(6),
            energy: out[9],
            order: 4 * base_order,
            error: 0.0,
        };
        let error = relative_change(&s[2], &extrapolated);
        Ok(TwoSphereSolution {
            error,
            ..extrapolated
        })
    }

    fn check(&self, separation: DVec3, h: DVec3) -> Result<(f64, DVec3), TwoSphereError> {
        if !separation.is_finite() {
            return Err(ParameterError::Malformed {
                name: "two-sphere separation [m]",
                reason: "every component must be finite",
            }
            .into());
        }
        if !h.is_finite() {
            return Err(ParameterError::Malformed {
                name: "applied field [A/m]",
                reason: "every component must be finite",
            }
            .into());
        }
        let d = separation.length();
        let contact = self.radii[0] + self.radii[1];
        // touching within rounding counts as touching
        if !(d >= contact * (1.0 - 4.0 * f64::EPSILON)) {
            return Err(TwoSphereError::Overlap {
                distance: d,
                contact,
            });
        }
        Ok((d.max(contact), separation / d))
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        &self,
        d: f64,
        e: DVec3,
        h: DVec3,
        along: Axis,
        across: Axis,
        order: usize,
        error: f64,
    ) -> TwoSphereSolution {
        let h_par = h.dot(e);
        let h_perp = h - h_par * e;
        let moments = [
            along[0] * h_par * e + across[0] * h_perp,
            along[1] * h_par * e + across[1] * h_perp,
        ];
        let (c_par, c_perp) = (along[0] + along[1], across[0] + across[1]);
        let (dc_par, dc_perp) = (along[2] + along[3], across[2] + across[3]);
        let force = 0.5
            * MU0
            * ((dc_par * h_par * h_par + dc_perp * h_perp.length_squared()) * e
                + 2.0 * (c_par - c_perp) * h_par / d * h_perp);
        let isolated = self.isolated_moment(0, h) + self.isolated_moment(1, h);
        let energy = -0.5 * MU0 * h.dot(moments[0] + moments[1] - isolated);
        TwoSphereSolution {
            moments,
            force,
            energy,
            order,
            error,
        }
    }

    /// The truncated system of azimuthal order `m` (0: along the line of centres, 1:
    /// across) at centre distance `d`, its dipole coefficients and their derivatives.
    fn axis(&self, d: f64, order: usize, m: usize) -> Axis {
        let [a1, a2] = self.radii;
        let (t1, t2) = (a1 / d, a2 / d);
        let (ln1, ln2) = (t1.ln(), t2.ln());
        let l_max = order;
        let lnf = log_factorials(2 * l_max + 2);
        let k = |chi: f64, l: usize| {
            let l = l as f64;
            chi * l / ((chi + 1.0) * l + l + 1.0)
        };
        if self.radii[0] == self.radii[1] && self.chi[0] == self.chi[1] {
            return self.mirrored_axis(d, order, m, &lnf, ln1);
        }
        // unknowns: alpha_1..alpha_L (sphere 1), then beta_1..beta_L (sphere 2), scaled as
        // A_l = H a1^(l+2) alpha_l, B_l = H a2^(l+2) beta_l
        let n = 2 * l_max;
        let mut mat = vec![0.0; n * n];
        let mut dmat = vec![0.0; n * n];
        for l in 1..=l_max {
            let (k1, k2) = (k(self.chi[0], l), k(self.chi[1], l));
            let (r1, r2) = (l - 1, l_max + l - 1);
            mat[r1 * n + r1] = 1.0;
            mat[r2 * n + r2] = 1.0;
            for s in 1..=l_max {
                // (s + l)! / ((s - m)! (l + m)!), s >= 1 >= m
                let ln_c = lnf[s + l] - lnf[s - m] - lnf[l + m];
                // sphere 2's degree-s multipole seen at centre 1: sign (-1)^(s+m)
                let g2 = (ln_c + (l - 1) as f64 * ln1 + (s + 2) as f64 * ln2).exp();
                let g2 = if (s + m).is_multiple_of(2) { g2 } else { -g2 };
                // sphere 1's degree-s multipole seen at centre 2: sign (-1)^(l+m)
                let g1 = (ln_c + (l - 1) as f64 * ln2 + (s + 2) as f64 * ln1).exp();
                let g1 = if (l + m).is_multiple_of(2) { g1 } else { -g1 };
                let power = (s + l + 1) as f64 / d;
                mat[r1 * n + l_max + s - 1] = k1 * g2;
                mat[r2 * n + s - 1] = k2 * g1;
                dmat[r1 * n + l_max + s - 1] = -power * k1 * g2;
                dmat[r2 * n + s - 1] = -power * k2 * g1;
            }
        }
        let mut rhs = vec![0.0; n];
        rhs[0] = k(self.chi[0], 1);
        rhs[l_max] = k(self.chi[1], 1);
        let (x, dx) = solve_with_derivative(mat, &dmat, rhs, n);
        let four_pi = 4.0 * std::f64::consts::PI;
        [
            four_pi * a1.powi(3) * x[0],
            four_pi * a2.powi(3) * x[l_max],
            four_pi * a1.powi(3) * dx[0],
            four_pi * a2.powi(3) * dx[l_max],
        ]
    }

    /// [`axis`](Self::axis) for two equal spheres: the mirror plane between them maps each
    /// onto the other, and both the axial potential (odd under the mirror) and the
    /// transverse one (even) give $B_n = (-1)^{n+1} A_n$, so the $L$ unknowns of sphere 1
    /// suffice: $\alpha_l + k_l\sum_s (-1)^{s+1} S_{ls}\\,\alpha_s = k_l\\,\delta_{l1}$, a
    /// system half the size (an eighth of the work) of the general one.
    fn mirrored_axis(&self, d: f64, order: usize, m: usize, lnf: &[f64], ln_t: f64) -> Axis {
        let (a, chi) = (self.radii[0], self.chi[0]);
        let k = |l: usize| {
            let l = l as f64;
            chi * l / ((chi + 1.0) * l + l + 1.0)
        };
        let n = order;
        let mut mat = vec![0.0; n * n];
        let mut dmat = vec![0.0; n * n];
        for l in 1..=n {
            let kl = k(l);
            mat[(l - 1) * n + l - 1] = 1.0;
            for s in 1..=n {
                let ln_c = lnf[s + l] - lnf[s - m] - lnf[l + m];
                let g = (ln_c + (l + s + 1) as f64 * ln_t).exp();
                // sign (-1)^(s+m) of the re-expansion times (-1)^(s+1) of the mirror
                let g = if (m + 1).is_multiple_of(2) { g } else { -g };
                let power = (s + l + 1) as f64 / d;
                mat[(l - 1) * n + s - 1] += kl * g;
                dmat[(l - 1) * n + s - 1] = -power * kl * g;
            }
        }
        let mut rhs = vec![0.0; n];
        rhs[0] = k(1);
        let (x, dx) = solve_with_derivative(mat, &dmat, rhs, n);
        let p = 4.0 * std::f64::consts::PI * a.powi(3);
        [p * x[0], p * x[0], p * dx[0], p * dx[0]]
    }
}

/// Solves $M x = b$ and the derivative $M x^\prime = -M^\prime x$ of the same system with
/// one LU decomposition of the `n x n` row-major `mat` ($M$; `dmat` is $M^\prime$).
fn solve_with_derivative(
    mat: Vec<f64>,
    dmat: &[f64],
    rhs: Vec<f64>,
    n: usize,
) -> (Vec<f64>, Vec<f64>) {
    let lu = Lu::factor(mat, n);
    let x = lu.solve(rhs);
    let b = dmat
        .chunks_exact(n)
        .map(|row| -row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>())
        .collect();
    let dx = lu.solve(b);
    (x, dx)
}

/// Largest relative change between two solutions: moments against the largest moment,
/// force against the largest force component.
fn relative_change(a: &TwoSphereSolution, b: &TwoSphereSolution) -> f64 {
    let m_scale = b.moments[0].length().max(b.moments[1].length());
    let dm = (a.moments[0] - b.moments[0])
        .length()
        .max((a.moments[1] - b.moments[1]).length());
    let f_scale = b.force.length();
    let df = (a.force - b.force).length();
    let rel = |x: f64, s: f64| if s > 0.0 { x / s } else { x };
    rel(dm, m_scale).max(rel(df, f_scale))
}

/// Aitken's extrapolation of $x_L = x_\infty + c\\,r^k$ (equal ratios between the
/// doubled orders, which is what $c\\,L^{-p}$ gives), falling back to the last value when
/// the differences do not shrink geometrically.
fn aitken(x0: f64, x1: f64, x2: f64) -> f64 {
    let (d1, d2) = (x1 - x0, x2 - x1);
    let denom = d2 - d1;
    if d1 == 0.0 || denom == 0.0 || !(d2 / d1 > 0.0 && d2 / d1 < 1.0) {
        return x2;
    }
    x2 - d2 * d2 / denom
}

/// $\ln k!$ for $k = 0..=n$, summed from the logarithms (absolute error about
/// $n \epsilon \ln n$).
fn log_factorials(n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n + 1);
    let mut acc = 0.0;
    out.push(0.0);
    for k in 1..=n {
        acc += (k as f64).ln();
        out.push(acc);
    }
    out
}

/// Dense LU decomposition with partial pivoting (row-major, in place).
struct Lu {
    a: Vec<f64>,
    piv: Vec<usize>,
    n: usize,
}

impl Lu {
    fn factor(mut a: Vec<f64>, n: usize) -> Self {
        let mut piv: Vec<usize> = (0..n).collect();
        for c in 0..n {
            let p = (c..n)
                .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
                .unwrap_or(c);
            if p != c {
                for j in 0..n {
                    a.swap(p * n + j, c * n + j);
                }
                piv.swap(p, c);
            }
            let pivot = a[c * n + c];
            if pivot == 0.0 {
                continue;
            }
            let (upper, lower) = a.split_at_mut((c + 1) * n);
            let row_c = &upper[c * n..(c + 1) * n];
            for row in lower.chunks_exact_mut(n) {
                let f = row[c] / pivot;
                if f != 0.0 {
                    row[c] = f;
                    for j in c + 1..n {
                        row[j] -= f * row_c[j];
                    }
                } else {
                    row[c] = 0.0;
                }
            }
        }
        Self { a, piv, n }
    }

    fn solve(&self, b: Vec<f64>) -> Vec<f64> {
        let n = self.n;
        let mut x: Vec<f64> = self.piv.iter().map(|&p| b[p]).collect();
        for i in 0..n {
            let s: f64 = (0..i).map(|j| self.a[i * n + j] * x[j]).sum();
            x[i] -= s;
        }
        for i in (0..n).rev() {
            let s: f64 = (i + 1..n).map(|j| self.a[i * n + j] * x[j]).sum();
            x[i] = (x[i] - s) / self.a[i * n + i];
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// $P_l^m(x)$ for m = 0, 1 without the Condon-Shortley phase, by the upward recurrence.
    fn legendre(l: usize, m: usize, x: f64) -> f64 {
        let mut p_prev = 0.0;
        let mut p = if m == 0 { 1.0 } else { (1.0 - x * x).sqrt() };
        for k in m..l {
            let next = ((2 * k + 1) as f64 * x * p - (k + m) as f64 * p_prev) / (k + 1 - m) as f64;
            p_prev = p;
            p = next;
        }
        p
    }

    /// The addition theorem the expansion rests on, checked numerically at a point near
    /// centre 1: the irregular harmonic of centre 2 against its regular series.
    #[test]
    fn the_axial_addition_theorem_holds_for_both_azimuthal_orders() {
        let d = 1.0;
        let r = DVec3::new(0.12, 0.05, -0.2); // |r| = 0.24 < d: the series converges
        let lnf = log_factorials(200);
        for m in 0..=1 {
            for n in 1..=4 {
                let r2 = r - DVec3::Z * d;
                let rho2 = r2.length();
                let phi = r.y.atan2(r.x);
                let azimuth = (m as f64 * phi).cos();
                let direct = legendre(n, m, r2.z / rho2) / rho2.powi(n as i32 + 1) * azimuth;
                let r1 = r.length();
                let mut series = 0.0;
                for l in m..90 {
                    let c = (lnf[n + l] - lnf[n - m] - lnf[l + m]).exp();
                    let sign = if (n + m).is_multiple_of(2) { 1.0 } else { -1.0 };
                    series += sign * c * r1.powi(l as i32) / d.powi((n + l + 1) as i32)
                        * legendre(l, m, r.z / r1)
                        * azimuth;
                }
                // 90 terms of ratio 0.24: truncation far below rounding; rounding of the
                // alternating-free sum about 1e-14 of the largest term
                assert!(
                    (series - direct).abs() <= 1e-12 * direct.abs().max(1.0),
                    "m {m} n {n}: {series} vs {direct}"
                );
            }
        }
    }

    #[test]
    fn lu_solves_a_small_system() {
        // [[2, 1], [4, 3]] x = [3, 7] -> x = [1, 1]; needs a pivot swap
        let lu = Lu::factor(vec![2.0, 1.0, 4.0, 3.0], 2);
        let x = lu.solve(vec![3.0, 7.0]);
        assert!(
            (x[0] - 1.0).abs() < 1e-15 && (x[1] - 1.0).abs() < 1e-15,
            "{x:?}"
        );
    }
}
