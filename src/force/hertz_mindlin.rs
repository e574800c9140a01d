//! Hertz-Mindlin contacts with Coulomb friction (a Cundall-Strack tangential spring) and
//! optional viscous damping set by a restitution coefficient.

use glam::DVec3;

use super::contact::{Collision, ContactHistory, ContactLaw, ContactPair, PairForce};
use super::hertz::Hertz;
use crate::error::ParameterError;

/// Restitution coefficient of the dimensionless head-on Hertz collision with the damping
/// coefficient `c`: $\ddot x = -\max(x^{3/2} + c\\,x^{1/4}\dot x,\\, 0)$, $x(0) = 0$,
/// $\dot x(0) = 1$, integrated with RK4 until $x$ returns to 0; the result is
/// $-\dot x$ there. (Overlap in units of $X$, time in units of $T$ with
/// $m_\mathrm{eff}X/T^2 = KX^{3/2}$ and $X/T$ the impact speed, $F = K\xi^{3/2}$: the
/// collision of any speed and size maps onto this one.)
fn scaled_restitution(c: f64) -> f64 {
    let accel = |x: f64, v: f64| {
        if x <= 0.0 {
            0.0
        } else {
            -(x * x.sqrt() + c * x.sqrt().sqrt() * v).max(0.0)
        }
    };
    let h = 1e-3;
    let (mut x, mut v) = (0.0f64, 1.0f64);
    // the undamped collision lasts 2 * 1.4716 time units; damping shortens it
    for _ in 0..20_000 {
        let (k1x, k1v) = (v, accel(x, v));
        let (k2x, k2v) = (
            v + 0.5 * h * k1v,
            accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v),
        );
        let (k3x, k3v) = (
            v + 0.5 * h * k2v,
            accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v),
        );
        let (k4x, k4v) = (v + h * k3v, accel(x + h * k3x, v + h * k3v));
        let x_new = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        let v_new = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        if x_new <= 0.0 && v_new < 0.0 {
            // free flight after the force vanished: the crossing speed is v_new
            return -v_new;
        }
        x = x_new;
        v = v_new;
    }
    0.0
}

/// The damping prefactor $D$ of $c_n = D\sqrt{k_n m_\mathrm{eff}}$ for which a head-on
/// collision has restitution `e`: the dimensionless coefficient of
/// [`scaled_restitution`] is $c = D\sqrt{3/2}$ (from $k_n = \tfrac32 K\xi^{1/2}$), found by
/// bisection (60 halvings, far below the RK4 error of about 1e-7).
fn calibrated_prefactor(e: f64) -> f64 {
    if e >= 1.0 {
        return 0.0;
    }
    // e decreases with c; the Tsuji value brackets from below after halving
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while scaled_restitution(hi) > e {
        hi *= 2.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if scaled_restitution(mid) > e {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi) / 1.5f64.sqrt()
}

/// Hertz normal contact (paper Eq. 6) with Mindlin's tangential stiffness, Coulomb friction
/// and optional normal and tangential viscous damping, between spheres and between spheres
/// and wall spheres (a wall sphere is a particle of infinite mass that does not rotate).
///
/// # Forces and torques
/// With $\hat{\mathbf n} = \mathbf r_{ij}/r_{ij}$ (from `j` to `i`), overlap
/// $\xi = R_i + R_j - r_{ij} > 0$, $R_\mathrm{eff} = R_iR_j/(R_i+R_j)$, contact radius
/// $a = \sqrt{R_\mathrm{eff}\\,\xi}$ and the contact modulus $E^\prime = Y/(1-\nu^2)$ of
/// [`Hertz`]:
///
/// $$ F_n = \max\left(\tfrac23 E^\prime\sqrt{R_\mathrm{eff}}\\,\xi^{3/2} +
///    c_n\dot\xi,\\; 0\right),\qquad k_n = E^\prime a, $$
///
/// $$ \mathbf F_t = -k_t\\,\mathbf s - c_t\\,\mathbf v_t,\qquad
///    |\mathbf F_t| \le \mu F_n,\qquad k_t = 8G^\ast a,\qquad
///    G^\ast = \frac{Y}{4(1+\nu)(2-\nu)}, $$
///
/// on `i` (minus them on `j`), $\mathbf F_i = F_n\hat{\mathbf n} + \mathbf F_t$.
///
/// | symbol | meaning | unit |
/// |---|---|---|
/// | $Y$, $\nu$ | Young's modulus, Poisson's ratio (both spheres of one material) | \[Pa\], 1 |
/// | $G^\ast$ | effective shear modulus, $1/G^\ast = 2(2-\nu)/G$ with $G = Y/(2(1+\nu))$ | \[Pa\] |
/// | $\mu$ | Coulomb friction coefficient | 1 |
/// | $\mathbf s$ | tangential spring elongation ([`ContactHistory::tangential_displacement`]) | \[m\] |
/// | $\mathbf v_t$ | tangential velocity of the contact point of `i` relative to that of `j` | [m/s] |
/// | $c_n$, $c_t$ | damping coefficients (0 by default) | [kg/s] |
///
/// The contact point lies at $a_i = R_i - \xi/2$ from the centre of `i` and $a_j = R_j -
/// \xi/2$ from that of `j` along the line of centres (one point for both, so the pair's
/// torques and forces conserve angular momentum). Its relative velocity is
/// $\mathbf v_c = \mathbf v_i - \mathbf v_j - (a_i\boldsymbol\omega_i +
/// a_j\boldsymbol\omega_j)\times\hat{\mathbf n}$ ([`ContactPair::contact_velocity`]) and
/// $\mathbf v_t = \mathbf v_c - (\mathbf v_c\cdot\hat{\mathbf n})\hat{\mathbf n}$. The
/// torques about the centres are
///
/// $$ \mathbf T_i = -a_i\\,\hat{\mathbf n}\times\mathbf F_t,\qquad
///    \mathbf T_j = -a_j\\,\hat{\mathbf n}\times\mathbf F_t. $$
///
/// # The spring (Cundall-Strack)
/// Each evaluation, over the time $\Delta t$ since the previous one
/// ([`ContactPair::time_step`]), the spring is first turned onto the current tangent plane
/// (its projection rescaled to the old length, so a rotating pair carries its elongation
/// along) and then stretched, $\mathbf s \mathrel{+}= \mathbf v_t\Delta t$. If the trial
/// force exceeds the Coulomb bound, the contact slides: $\mathbf F_t$ is scaled to
/// $\mu F_n$ and the spring is reset to the elongation that gives it,
/// $\mathbf s = -(\mathbf F_t + c_t\mathbf v_t)/k_t$. The spring starts at zero when a
/// contact forms and is forgotten when it separates (the system drops the history). With
/// the total-elongation form the stored elastic energy is $\tfrac12 k_t s^2$, exact at
/// constant overlap.
///
/// # Damping
/// Off by default. [`with_restitution`](Self::with_restitution) sets a restitution
/// coefficient $e$ and with it the viscous coefficients of the Tsuji et al. (1992) form
///
/// $$ c_n = D\sqrt{k_n m_\mathrm{eff}},\qquad c_t = D\sqrt{k_t m_\mathrm{eff}}, $$
///
/// with $m_\mathrm{eff}$ the reduced mass of the pair ([`ContactPair::reduced_mass`]; $m_i$
/// against a wall sphere). Since $k_n \propto \xi^{1/2}$, $c_n \propto \xi^{1/4}$, and the
/// restitution of a head-on collision does not depend on the impact speed or the sizes:
/// all collisions map onto one dimensionless one. The closed form often used with Hertz
/// contacts (Tsuji et al. 1992), $D = 2\sqrt{5/6}\\,\beta$ with
/// $\beta = -\ln e/\sqrt{\ln^2 e + \pi^2}$, is the linear spring's damping ratio carried
/// over to Hertz; with the normal force clipped at zero, as here (a contact never pulls),
/// it gave a restitution of 0.718 for $e = 0.7$ in `tests/friction.rs`, 2.6 % high. This law instead
/// calibrates $D$ once, at construction: it integrates the dimensionless collision
/// $\ddot x = -\max(x^{3/2} + D\sqrt{3/2}\\,x^{1/4}\dot x, 0)$ (RK4) and bisects $D$ until
/// its restitution is $e$ ([`damping_prefactor`](Self::damping_prefactor)), so a head-on
/// collision rebounds with $e$ up to the time-step error. The tangential damping uses the
/// same $D$ (it has no restitution of its own to match). A context without masses (a bare
/// [`crate::ForceContext`] without
/// [`with_inverse_masses`](crate::ForceContext::with_inverse_masses)) gets no damping; the
/// system always gives the masses.
///
/// # Energy
/// Each evaluation reports ([`PairForce::dissipated`], [`PairForce::spring_energy`]) the
/// energy the pair dissipated over $\Delta t$,
///
/// $$ \Delta W = (F_n - F_n^\mathrm{el})\\,\dot\xi\\,\Delta t +
///    c_t|\mathbf v_t|^2\Delta t + \tfrac12 k_t\left(|\mathbf s_\mathrm{trial}|^2 -
///    |\mathbf s|^2\right), $$
///
/// with $F_n^\mathrm{el}$ the elastic Hertz force, $\dot\xi = -\mathbf v_{ij}\cdot
/// \hat{\mathbf n}$ the closing speed (so the first term is the normal damping's work,
/// also where the clip at $F_n = 0$ acts) and $\mathbf s_\mathrm{trial}$ the stretched
/// spring before a slip reset (the last term is zero while the contact sticks and
/// $\tfrac12 k_t|\mathbf s_\mathrm{trial}|^2 - \tfrac12(\mu F_n)^2/k_t$ when it slides
/// without damping), and the spring's energy $\tfrac12 k_t|\mathbf s|^2$ after it. The
/// system sums both (`System::contact_dissipation`, `System::tangential_spring_energy`),
/// which closes the energy balance of a frictional run up to the time-step error and the
/// spring's non-conservative part: $k_t \propto \sqrt\xi$ changes with the overlap at a
/// fixed elongation, which no term here accounts for (`tests/stress.rs` measures the whole
/// residual at 1.7e-3 of the dissipation in a sheared suspension).
///
/// # Time step
/// $k_t/k_n = 2(1-\nu)/(2-\nu)$ ([`ContactLaw::tangential_stiffness_ratio`], 0.82 for
/// $\nu = 0.3$); the tangential mode of two free solid spheres is stiffened by translation
/// and rotation together by $\tfrac72$, so the time-step estimate multiplies the normal
/// stiffness by $\tfrac72 k_t/k_n$ (2.9 for $\nu = 0.3$: a step $1/\sqrt{2.9} = 0.59$ times
/// the frictionless one).
///
/// # Magnetic torque
/// None: the induced moments are parallel to the local field (Eq. 9), so
/// $\mathbf m\times\mathbf B_\mathrm{loc} = 0$ and the torques are those of the contacts
/// (and of the drag).
///
/// # Rolling resistance
/// Off by default; [`with_rolling_friction`](Self::with_rolling_friction) adds a torque of
/// constant magnitude against the relative rotation $\boldsymbol\omega_\mathrm{rel} =
/// \boldsymbol\omega_i - \boldsymbol\omega_j$ (the constant directional torque model),
///
/// $$ \mathbf T_i^r = -\mu_r R_\mathrm{eff} F_n\\,
///    \frac{\boldsymbol\omega_\mathrm{rel}}{|\boldsymbol\omega_\mathrm{rel}|},\qquad
///    \mathbf T_j^r = -\mathbf T_i^r, $$
///
/// zero when the pair does not turn relative to itself. It resists rolling and twisting
/// alike and exerts no force, so angular momentum stays conserved. Near
/// $\boldsymbol\omega_\mathrm{rel} = 0$ an explicit scheme makes it flip sign from step
/// to step: the relative spin then dithers at about $\Delta t\\,|\mathbf T^r|/I$
/// instead of stopping exactly.
///
/// ```
/// use mrfluid::{glam::DVec3, ContactLaw, ForceContext, HertzMindlin};
/// let law = HertzMindlin::new(1e8, 0.3, 0.5)?;
/// // a sphere pressed 1 nm onto another, sliding past it along x at 1 mm/s
/// let r = 0.5e-6;
/// let pos = [DVec3::new(0.0, 0.0, 2.0 * r - 1e-9), DVec3::ZERO];
/// let (vel, radii) = ([DVec3::new(1e-3, 0.0, 0.0), DVec3::ZERO], [r, r]);
/// let mut f = [DVec3::ZERO; 2];
/// let mut state = mrfluid::force::ContactState::new();
/// let ctx = ForceContext::new(&pos, &vel, &radii).with_time(0.0);
/// law.evaluate(&ctx, &mut f, &mut state);
/// // one nanosecond later the spring is 1 pm long and pulls i back along x
/// let ctx = ForceContext::new(&pos, &vel, &radii).with_time(1e-9);
/// f = [DVec3::ZERO; 2];
/// law.evaluate(&ctx, &mut f, &mut state);
/// let k_t = law.tangential_stiffness(r, r, 1e-9);
/// assert!((f[0].x + k_t * 1e-12).abs() < 1e-12 * k_t * 1e-12);
/// # Ok::<(), mrfluid::ParameterError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HertzMindlin {
    normal: Hertz,
    shear: f64,
    friction: f64,
    restitution: f64,
    prefactor: f64,
    rolling: f64,
}

impl HertzMindlin {
    /// The law for Young's modulus `young` \[Pa\], Poisson's ratio `poisson` and the Coulomb
    /// friction coefficient `friction` (dimensionless, 0 for frictionless sliding with a
    /// tangential spring that never holds), without damping.
    ///
    /// # Errors
    /// As [`Hertz::new`] for `young` and `poisson`; [`ParameterError::Negative`] for a
    /// negative or non-finite `friction`.
    pub fn new(young: f64, poisson: f64, friction: f64) -> Result<Self, ParameterError> {
        let normal = Hertz::new(young, poisson)?;
        if !(friction >= 0.0 && friction.is_finite()) {
            return Err(ParameterError::Negative {
                name: "friction coefficient mu",
                value: friction,
            });
        }
        Ok(Self {
            normal,
            shear: young / (4.0 * (1.0 + poisson) * (2.0 - poisson)),
            friction,
            restitution: 1.0,
            prefactor: 0.0,
            rolling: 0.0,
        })
    }

    /// Sets normal and tangential damping by the restitution coefficient `restitution`
    /// $e$ (1: none; see the type docs for the coefficients and their calibration, which
    /// takes about a millisecond).
    ///
    /// ```
    /// let law = mrfluid::HertzMindlin::new(1e8, 0.3, 0.5)?.with_restitution(0.7)?;
    /// // the calibrated prefactor is above the linear-spring closed form 2 sqrt(5/6) beta
    /// let ln_e = 0.7f64.ln();
    /// let beta = -ln_e / (ln_e * ln_e + std::f64::consts::PI.powi(2)).sqrt();
    /// let tsuji = 2.0 * (5.0f64 / 6.0).sqrt() * beta;
    /// assert!(law.damping_prefactor() > 1.0 * tsuji && law.damping_prefactor() < 1.3 * tsuji);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    ///
    /// # Errors
    /// [`ParameterError::OutOfRange`] unless $0 < e \le 1$.
    pub fn with_restitution(mut self, restitution: f64) -> Result<Self, ParameterError> {
        if !(restitution > 0.0 && restitution <= 1.0) {
            return Err(ParameterError::OutOfRange {
                name: "restitution coefficient e",
                value: restitution,
                range: "(0, 1]",
            });
        }
        self.restitution = restitution;
        self.prefactor = calibrated_prefactor(restitution);
        Ok(self)
    }

    /// Adds rolling resistance with the dimensionless coefficient `mu_r` $\mu_r$ (0 switches
    /// it off; see the type docs).
    ///
    /// # Errors
    /// [`ParameterError::Negative`] for a negative or non-finite `mu_r`.
    pub fn with_rolling_friction(mut self, mu_r: f64) -> Result<Self, ParameterError> {
        if !(mu_r >= 0.0 && mu_r.is_finite()) {
            return Err(ParameterError::Negative {
                name: "rolling friction coefficient mu_r",
                value: mu_r,
            });
        }
        self.rolling = mu_r;
        Ok(self)
    }

    /// The rolling friction coefficient $\mu_r$ (0: none).
    pub fn rolling_friction(&self) -> f64 {
        self.rolling
    }

    /// The normal Hertz law (elastic part).
    pub fn normal(&self) -> &Hertz {
        &self.normal
    }

    /// The Coulomb friction coefficient $\mu$.
    pub fn friction(&self) -> f64 {
        self.friction
    }

    /// The restitution coefficient $e$ (1 without damping).
    pub fn restitution(&self) -> f64 {
        self.restitution
    }

    /// The damping prefactor $D$ of $c = D\sqrt{k m_\mathrm{eff}}$, calibrated to the
    /// restitution coefficient (0 without damping).
    pub fn damping_prefactor(&self) -> f64 {
        self.prefactor
    }

    /// The effective shear modulus $G^\ast = Y/(4(1+\nu)(2-\nu))$ \[Pa\].
    pub fn shear_modulus(&self) -> f64 {
        self.shear
    }

    /// Mindlin's tangential stiffness $k_t = 8G^\ast\sqrt{R_\mathrm{eff}\\,\xi}$ [N/m] of a
    /// contact of radii `r_i`, `r_j` \[m\] at overlap `overlap` \[m\] (0 without contact).
    pub fn tangential_stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        let r_eff = 1.0 / (1.0 / r_i + 1.0 / r_j);
        8.0 * self.shear * (r_eff * overlap.max(0.0)).sqrt()
    }
}

impl ContactLaw for HertzMindlin {
    fn name(&self) -> &'static str {
        "hertz-mindlin"
    }

    fn force(&self, pair: &ContactPair, history: &mut ContactHistory) -> PairForce {
        let (xi, n) = (pair.overlap, pair.normal);
        if !(xi > 0.0) {
            *history = ContactHistory::default();
            return PairForce::default();
        }
        let k_n = self.normal.stiffness(pair.r_i, pair.r_j, xi);
        let k_t = self.tangential_stiffness(pair.r_i, pair.r_j, xi);
        let (c_n, c_t) = match pair.reduced_mass {
            Some(m) if self.prefactor > 0.0 && m.is_finite() => (
                self.prefactor * (k_n * m).sqrt(),
                self.prefactor * (k_t * m).sqrt(),
            ),
            _ => (0.0, 0.0),
        };
        let closing = -pair.relative_velocity.dot(n);
        let f_el = self.normal.force_magnitude(pair.r_i, pair.r_j, xi);
        let f_n = (f_el + c_n * closing).max(0.0);
        // the normal damping force f_n - f_el against the closing speed (clipped included)
        let mut dissipated = (f_n - f_el) * closing * pair.time_step;
        let (arm_i, arm_j) = (pair.r_i - 0.5 * xi, pair.r_j - 0.5 * xi);
        let v_c = pair.contact_velocity(arm_i, arm_j);
        let v_t = v_c - v_c.dot(n) * n;
        // turn the spring onto the current tangent plane, keeping its length
        let s_old = history.tangential_displacement;
        let mut s = s_old - s_old.dot(n) * n;
        let (len_old, len_new) = (s_old.length(), s.length());
        if len_new > 0.0 {
            s *= len_old / len_new;
        }
        s += pair.time_step * v_t;
        let mut f_t = -k_t * s - c_t * v_t;
        let bound = self.friction * f_n;
        let f_t_len = f_t.length();
        let spring_energy_trial = 0.5 * k_t * s.length_squared();
        let mut spring_energy = spring_energy_trial;
        if f_t_len > bound {
            f_t *= bound / f_t_len;
            s = -(f_t + c_t * v_t) / k_t;
            spring_energy = 0.5 * k_t * s.length_squared();
            // what the slip reset took out of the spring
            dissipated += spring_energy_trial - spring_energy;
        }
        dissipated += c_t * v_t.length_squared() * pair.time_step;
        history.tangential_displacement = s;
        let lever = n.cross(f_t);
        let (mut torque_i, mut torque_j) = (-arm_i * lever, -arm_j * lever);
        if self.rolling > 0.0 {
            let w_rel = pair.angular_velocity_i - pair.angular_velocity_j;
            let len = w_rel.length();
            if len > 0.0 {
                let r_eff = 1.0 / (1.0 / pair.r_i + 1.0 / pair.r_j);
                let t_r = (-self.rolling * r_eff * f_n / len) * w_rel;
                torque_i += t_r;
                torque_j -= t_r;
            }
        }
        PairForce::central(f_n * n + f_t)
            .with_torques(torque_i, torque_j)
            .with_energies(dissipated, spring_energy)
    }

    /// The elastic energy of the normal part ([`Hertz::energy_of`]); the tangential spring's
    /// $\tfrac12 k_t s^2$ lives in the pair's history, which this method does not see.
    fn pair_energy(&self, pair: &ContactPair) -> f64 {
        self.normal.energy_of(pair.r_i, pair.r_j, pair.overlap)
    }

    fn stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        self.normal.stiffness(r_i, r_j, overlap)
    }

    fn overlap_at_force(&self, r_i: f64, r_j: f64, force: f64) -> f64 {
        self.normal.overlap_at_force(r_i, r_j, force)
    }

    /// The elastic Hertz collision ([`Hertz::collision_time`]); damping shortens the
    /// rebound slightly, which the estimate ignores.
    fn collision(&self, r_i: f64, r_j: f64, m_i: f64, m_j: f64, speed: f64) -> Option<Collision> {
        ContactLaw::collision(&self.normal, r_i, r_j, m_i, m_j, speed)
    }

    fn tangential(&self) -> bool {
        true
    }

    fn tangential_stiffness_ratio(&self) -> f64 {
        let nu = self.normal.poisson();
        2.0 * (1.0 - nu) / (2.0 - nu)
    }
}

impl HertzMindlin {
    /// Elastic energy $\tfrac12 k_t|\mathbf s|^2$ \[J\] of the tangential spring `spring`
    /// \[m\] of a contact of radii `r_i`, `r_j` \[m\] at overlap `overlap` \[m\].
    pub fn tangential_energy(&self, r_i: f64, r_j: f64, overlap: f64, spring: DVec3) -> f64 {
        0.5 * self.tangential_stiffness(r_i, r_j, overlap) * spring.length_squared()
    }
}
