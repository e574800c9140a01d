//! Tangential contacts and rotation (issue 11, item 1): the magnetic torque of induced
//! moments vanishes (Eq. 9); the Hertz-Mindlin law sticks with $F_t = k_t s$ below the
//! Coulomb bound and slides at exactly $\mu F_n$; frictional collisions conserve the total
//! angular momentum; damping gives the requested restitution; a free sphere in Couette flow
//! spins at half the shear rate; a sphere rolling on a wall sphere rolls without slip,
//! $v = \omega a$; the contacts' dissipation matches the Coulomb work and a damped
//! collision's loss; the tangential history does not allocate per evaluation (a counting
//! allocator); a sheared frictional suspension is bitwise the same on 1 and 2 threads.

mod dem_common;

use std::f64::consts::PI;

use dem_common::{ETA, MS, NU, R, Y_SOFT};
use mrfluid::force::{ContactState, FluidVelocity};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{TimeStep, TimeStepScales};
use mrfluid::{
    Anderson, ContactLaw, FieldMethod, ForceContext, FrohlichKennelly, Hertz, HertzMindlin,
    Langevin, MagnetizationModel, Material, Overdamped, SimBox, Stokes, System, Tanh,
    VelocityVerlet, MU0,
};

const DENSITY: f64 = 7874.0;

/// Induced moments are parallel to their local field (Eq. 9 with an isotropic law: the
/// internal field $\mathbf B_\mathrm{ext}/\mu_0 + \alpha\mathbf M$ and $\mathbf M(H_\mathrm{in})$
/// along it), so $\mathbf m\times\mathbf B_\mathrm{loc} = 0$ for every particle of a
/// solved cluster, for each of the three magnetization laws. Exactly parallel at the
/// self-consistent solution; the solver stops at a relative step of 1e-12, and the
/// moments are the law at the fields of the previous iterate, so the angle is bounded by
/// that step: asserted below 1e-10 rad (with the default tolerance 1e-2 the angle was
/// 4e-9, so the bound does depend on the convergence, as the argument says).
#[test]
fn magnetic_torque_vanishes_for_induced_moments() {
    fn check(model: impl MagnetizationModel + 'static, name: &str) {
        let mat = Material::new(model, -1.0 / 3.0).unwrap();
        // a bent, irregular cluster: local fields point in different directions
        let pos: Vec<DVec3> = (0..6)
            .map(|k| {
                let k = k as f64;
                DVec3::new(
                    1.1 * R * (1.3 * k).sin(),
                    2.2 * R * k,
                    0.9 * R * (0.7 * k).cos(),
                )
            })
            .collect();
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, mat)
            .applied_field(DVec3::new(0.02, 0.01, 0.1))
            .fluid_volume(1e-15)
            .field_method(FieldMethod::Direct)
            .solver(Anderson::new(1e-12, 5, 500).unwrap())
            .build()
            .unwrap();
        sys.solve_moments().unwrap();
        for i in 0..sys.n_magnetic() {
            let (m, b) = (sys.moments()[i], sys.local_field(i));
            let sin = m.cross(b).length() / (m.length() * b.length());
            assert!(sin < 1e-10, "{name}: particle {i}: sin(m, B_loc) = {sin:e}");
            // the field of the neighbours matters here: B_loc is not along B_0
            let tilt = b.cross(sys.applied_field()).length() / (b.length() * 0.1);
            assert!(
                tilt > 1e-3,
                "{name}: particle {i}: field not tilted ({tilt:e})"
            );
        }
    }
    check(Tanh::new(MS, 5.7).unwrap(), "tanh");
    check(Langevin::new(MS, 5.7).unwrap(), "langevin");
    check(FrohlichKennelly::new(MS, 5.7).unwrap(), "frohlich-kennelly");
}

/// A sphere pressed onto a fixed wall sphere (overlap held) and moved tangentially at a
/// constant velocity: the spring grows as $v t$ and the force is $-k_t v t$ (Mindlin
/// $k_t = 8G^\ast\sqrt{R_\mathrm{eff}\xi}$, computed here from $Y$, $\nu$) while that is
/// below $\mu F_n$; above, the contact slides with $|F_t| = \mu F_n$ exactly and the spring
/// stays at $\mu F_n/k_t$. The torques are $-a\\,\hat n\times F_t$ with $a = R - \xi/2$. When
/// the pair separates its history is dropped and a new contact starts from zero. Tolerance
/// 1e-12 relative: a few roundings of the same closed forms.
#[test]
fn sphere_on_a_wall_sphere_sticks_below_coulomb_and_slides_at_it() {
    let (mu, rw) = (0.4, 2.0 * R);
    let law = HertzMindlin::new(Y_SOFT, NU, mu).unwrap();
    let xi = 2e-9;
    let n = DVec3::Z;
    let pos = [n * (R + rw - xi), DVec3::ZERO];
    let radii = [R, rw];
    let v = DVec3::new(1e-3, 0.0, 0.0);
    let vel = [v, DVec3::ZERO];
    // independent closed forms
    let r_eff = R * rw / (R + rw);
    let g_star = Y_SOFT / (4.0 * (1.0 + NU) * (2.0 - NU));
    let k_t = 8.0 * g_star * (r_eff * xi).sqrt();
    let f_n = 2.0 / 3.0 * Y_SOFT / (1.0 - NU * NU) * r_eff.sqrt() * xi.powf(1.5);
    let slide_at = mu * f_n / (k_t * v.x); // time at which the spring reaches the bound
    let dt = slide_at / 40.3;
    let mut state = ContactState::new();
    let mut stuck = 0;
    let mut slid = 0;
    for k in 0..100 {
        let t = k as f64 * dt;
        let ctx = ForceContext::new(&pos, &vel, &radii)
            .with_mobile(1)
            .with_time(t);
        let mut f = [DVec3::ZERO; 2];
        law.evaluate(&ctx, &mut f, &mut state);
        let f_t = f[0] - f[0].dot(n) * n;
        assert!((f[0].dot(n) - f_n).abs() < 1e-12 * f_n, "normal force");
        assert_eq!(f[0] + f[1], DVec3::ZERO);
        let spring = state.history(0, 1).unwrap().tangential_displacement;
        if k_t * v.x * t < mu * f_n {
            let expect = -k_t * v.x * t;
            assert!(
                (f_t.x - expect).abs() <= 1e-12 * mu * f_n,
                "step {k}: stick"
            );
            assert!((spring.x - v.x * t).abs() <= 1e-12 * v.x * slide_at);
            stuck += 1;
        } else {
            assert!(
                (f_t.length() - mu * f_n).abs() <= 1e-12 * mu * f_n,
                "step {k}"
            );
            assert!(f_t.x < 0.0 && f_t.y == 0.0);
            assert!((spring.x - mu * f_n / k_t).abs() <= 1e-12 * mu * f_n / k_t);
            slid += 1;
        }
        assert!(f_t.y == 0.0 && f_t.z.abs() <= 1e-12 * f_n);
        let torques = state.torques();
        let lever = n.cross(f_t);
        assert!((torques[0] + (R - 0.5 * xi) * lever).length() <= 1e-12 * R * mu * f_n);
        assert!((torques[1] + (rw - 0.5 * xi) * lever).length() <= 1e-12 * R * mu * f_n);
    }
    assert!(stuck > 30 && slid > 30, "stuck {stuck}, slid {slid}");
    // separation drops the history; a new contact starts with a zero spring
    let apart = [n * (R + rw + 1e-9), DVec3::ZERO];
    let ctx = ForceContext::new(&apart, &vel, &radii)
        .with_mobile(1)
        .with_time(100.0 * dt);
    law.evaluate(&ctx, &mut [DVec3::ZERO; 2], &mut state);
    assert!(state.history(0, 1).is_none());
    let ctx = ForceContext::new(&pos, &vel, &radii)
        .with_mobile(1)
        .with_time(101.0 * dt);
    let mut f = [DVec3::ZERO; 2];
    law.evaluate(&ctx, &mut f, &mut state);
    let spring = state.history(0, 1).unwrap().tangential_displacement;
    assert!((spring.x - v.x * dt).abs() <= 1e-12 * v.x * dt, "{spring}");
}

/// Total angular moment about the centre of mass, orbital plus spin, of the mobile spheres.
fn angular_momentum(sys: &System) -> DVec3 {
    let m: Vec<f64> = sys.radii()[..sys.n_mobile()]
        .iter()
        .map(|r| DENSITY * 4.0 / 3.0 * PI * r.powi(3))
        .collect();
    let mass: f64 = m.iter().sum();
    let com = (0..m.len())
        .map(|i| m[i] * sys.positions()[i])
        .sum::<DVec3>()
        / mass;
    (0..m.len())
        .map(|i| {
            let r = sys.radii()[i];
            let spin = 0.4 * m[i] * r * r * sys.angular_velocities()[i];
            m[i] * (sys.positions()[i] - com).cross(sys.velocities()[i]) + spin
        })
        .sum()
}

/// Two spheres of different radii colliding obliquely, with friction (they slide and
/// stick during the contact), rolling resistance and damping, velocity Verlet, no drag: the total angular
/// momentum (orbital about the centre of mass plus $\tfrac25 mR^2\omega$) is conserved to
/// 1e-10 relative. The contact force acts at one point for both spheres, so its torques
/// cancel the change of orbital momentum exactly in each half kick and the drifts keep
/// it; the tolerance is the rounding of some thousand steps. The collision must exchange
/// spin and orbital momentum (asserted), or the test would prove nothing.
#[test]
fn oblique_frictional_collision_conserves_angular_momentum() {
    let (r1, r2) = (R, 0.7 * R);
    let pos = [
        DVec3::ZERO,
        DVec3::new(0.3 * R, 0.2 * R, r1 + r2 + 0.02 * R),
    ];
    let law = HertzMindlin::new(Y_SOFT, NU, 0.3)
        .unwrap()
        .with_restitution(0.7)
        .unwrap()
        .with_rolling_friction(0.05)
        .unwrap();
    let mut sys = System::builder()
        .non_magnetic_particles(&pos[..1], r1)
        .non_magnetic_particles(&pos[1..], r2)
        .density(DENSITY)
        .contacts(law)
        .integrator(VelocityVerlet::new())
        .initial_velocities(&[DVec3::new(0.0, 0.0, 0.05), DVec3::new(-0.02, 0.01, -0.05)])
        .build()
        .unwrap();
    let l0 = angular_momentum(&sys);
    let spin0 = sys.angular_velocities()[0];
    // the time-step estimate at the impact speed (0.1 m/s), as a user would ask for it
    let scales = TimeStepScales::new(r2, DENSITY)
        .unwrap()
        .with_contacts(HertzMindlin::new(Y_SOFT, NU, 0.3).unwrap())
        .with_impact_speed(0.1)
        .unwrap();
    let dt = TimeStep::estimate(&scales, &VelocityVerlet::new())
        .unwrap()
        .recommended();
    let mut touched = 0;
    for _ in 0..3000 {
        sys.step(dt).unwrap();
        touched += usize::from(sys.contacts().count > 0);
        let l = angular_momentum(&sys);
        assert!(
            (l - l0).length() <= 1e-10 * l0.length(),
            "step {}: L = {l}, L0 = {l0}",
            sys.step_count()
        );
    }
    assert!(
        touched > 20 && sys.contacts().count == 0,
        "the collision ended"
    );
    assert_eq!(spin0, DVec3::ZERO);
    let spin = sys.angular_velocities()[0].length() * 0.4 * r1 * r1;
    // the spin angular momentum is a sizeable part of the total
    let m1 = DENSITY * 4.0 / 3.0 * PI * r1.powi(3);
    assert!(m1 * spin > 1e-3 * l0.length(), "no spin was exchanged");
}

/// Two equal spheres approaching head-on along z at relative speed `speed` [m/s] with
/// contact law `law`, velocity Verlet at a 200th of the Hertz collision time, stepped
/// until they have touched and separated: the system after it, and whether they touched.
fn head_on(law: HertzMindlin, speed: f64) -> (System, bool) {
    let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.0 * R + 1e-3 * R)];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .density(DENSITY)
        .contacts(law)
        .integrator(VelocityVerlet::new())
        .initial_velocities(&[DVec3::Z * 0.5 * speed, -DVec3::Z * 0.5 * speed])
        .build()
        .unwrap();
    let m = DENSITY * 4.0 / 3.0 * PI * R.powi(3);
    let t_c = Hertz::new(Y_SOFT, NU)
        .unwrap()
        .collision_time(R, R, m, m, speed);
    let dt = t_c / 200.0;
    let mut touched = false;
    for _ in 0..100_000 {
        sys.step(dt).unwrap();
        let c = sys.contacts().count;
        touched |= c > 0;
        if touched && c == 0 {
            break;
        }
    }
    (sys, touched)
}

/// Normal restitution of a head-on collision of two equal spheres with the damping set by
/// $e$: the rebound speed over the impact speed equals $e$. The issue allows 2 % because
/// Hertz damping formulas are approximate (the linear-spring closed form misses by 2.6 % at
/// $e = 0.7$); the law calibrates its coefficient on the dimensionless collision, so what
/// remains is the velocity Verlet error of a collision resolved in 200 steps and the RK4
/// error of the calibration: asserted to 0.2 %, at two speeds a factor 10 apart (the
/// restitution of $c_n \propto \xi^{1/4}$ does not depend on the speed).
#[test]
fn damping_gives_the_requested_normal_restitution() {
    for e in [0.9, 0.7, 0.5] {
        let mut measured = Vec::new();
        for speed in [0.01, 0.1] {
            let law = HertzMindlin::new(Y_SOFT, NU, 0.5)
                .unwrap()
                .with_restitution(e)
                .unwrap();
            let (sys, _) = head_on(law, speed);
            let v_rel = sys.velocities()[1].z - sys.velocities()[0].z;
            measured.push(v_rel / speed);
        }
        for got in &measured {
            assert!((got - e).abs() < 0.002 * e, "e = {e}: measured {got}");
        }
    }
}

/// Overdamped rotation: a free sphere in Couette flow (shear rate $\dot\gamma$ along x,
/// gradient along z) feels no torque but the drag's, so it turns with the fluid,
/// $\boldsymbol\omega = \tfrac12\nabla\times\mathbf v = (0, \dot\gamma/2, 0)$, to 1e-12
/// (rounding of the shear rate); a sphere outside the gap (uniform flow) does not turn.
#[test]
fn free_sphere_in_couette_flow_spins_at_half_the_shear_rate() {
    let (h, v_top) = (10e-6, 1e-3);
    let gamma_dot = v_top / h;
    let flow = FluidVelocity::Couette {
        z_lo: 0.0,
        v_lo: DVec3::ZERO,
        z_hi: h,
        v_hi: DVec3::new(v_top, 0.0, 0.0),
    };
    let pos = [DVec3::new(0.0, 0.0, 3e-6), DVec3::new(0.0, 5e-6, 12e-6)];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .contacts(HertzMindlin::new(Y_SOFT, NU, 0.5).unwrap())
        .drag(Stokes::new(ETA).unwrap().with_flow(flow).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    sys.run(20, 1e-6, |_| {}).unwrap();
    let w = sys.angular_velocities()[0];
    assert!(
        (w - DVec3::new(0.0, 0.5 * gamma_dot, 0.0)).length() <= 1e-12 * gamma_dot,
        "{w}"
    );
    assert_eq!(sys.angular_velocities()[1], DVec3::ZERO);
    assert!(sys.rotational_kinetic_energy() > 0.0);
}

/// The same sphere under velocity Verlet relaxes its spin to the fluid's at the rate
/// $\gamma_r/I = 8\pi\eta R^3/(\tfrac25 mR^2) = 20\pi\eta R/m$: after 10 relaxation times
/// it turns at $\dot\gamma/2$ within $e^{-10} = 4.5\times10^{-5}$ (asserted 1e-4, with the
/// first-order drag integration of the scheme well inside at 1/100 of the time).
#[test]
fn verlet_spin_relaxes_to_half_the_shear_rate() {
    let (h, v_top) = (10e-6, 1e-3);
    let gamma_dot = v_top / h;
    let flow = FluidVelocity::Couette {
        z_lo: 0.0,
        v_lo: DVec3::ZERO,
        z_hi: h,
        v_hi: DVec3::new(v_top, 0.0, 0.0),
    };
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::new(0.0, 0.0, 5e-6)], R)
        .density(DENSITY)
        .drag(Stokes::new(ETA).unwrap().with_flow(flow).unwrap())
        .integrator(VelocityVerlet::new())
        .build()
        .unwrap();
    let m = DENSITY * 4.0 / 3.0 * PI * R.powi(3);
    let tau_r = m / (20.0 * PI * ETA * R);
    let dt = tau_r / 100.0;
    sys.run(1000, dt, |_| {}).unwrap();
    let w = sys.angular_velocities()[0].y;
    assert!((w - 0.5 * gamma_dot).abs() < 1e-4 * 0.5 * gamma_dot, "{w}");
    // the drag torque is what turns it: T = gamma_r (omega_fluid - omega) at the half-step
    // spin, omega^(n+1/2) = omega^(n+1) - T dt / 2I, so
    // T = gamma_r (omega_fluid - omega^(n+1)) / (1 - dt / (2 tau_r)) (1e-9: the cancellation in
    // omega_fluid - omega, 5e-5 of omega, costs 4 digits of 1e-16)
    let t = sys.torques()[0].y;
    let gamma_r = 8.0 * PI * ETA * R.powi(3);
    let expect = gamma_r * (0.5 * gamma_dot - w) / (1.0 - dt / (2.0 * tau_r));
    assert!((t - expect).abs() <= 1e-9 * expect.abs(), "{t} vs {expect}");
}

/// A sphere pressed onto a large wall sphere (radius 100 R) by a downward flow and pushed
/// along x by the flow's tangential part, overdamped with translational and rotational
/// Stokes drag, below the Coulomb bound: it rolls without slip. In the frame of the contact
/// (normal $\hat n$, tangent $\hat t = \hat y\times\hat n$) with the lever arm
/// $a = R - \xi/2$, the contact point is at rest, $\mathbf v\cdot\hat t = \omega_y a$,
/// hence $v = \omega R$ to $\xi/R$; and the speed is the balance of the two drags,
/// $v_t = u_t\\,(a^2/\gamma_r)/(1/\gamma + a^2/\gamma_r)$, about $\tfrac37 u_t$. After 60
/// relaxation times the transient is gone; what remains is quasi-static: as the sphere
/// rolls over the wall sphere the normal turns at $\Omega = v/d$ ($d$ the centre
/// distance), the tangential load grows with the tilt, and the spring $s = F_t/k_t$
/// stretches at about $s\Omega$, which is the slip. Both are asserted to
/// $3 s\Omega/v = 3F_t/(k_t d)$ relative (about 4e-6 here).
#[test]
fn sphere_rolls_without_slip_on_a_wall_sphere() {
    let rw = 100.0 * R;
    let (lx, gap) = (4.0 * rw, 2.5 * rw);
    let u = 1e-4;
    let flow = DVec3::new(u, 0.0, -u);
    let build = |p: DVec3| {
        System::builder()
            .non_magnetic_particles(&[p], R)
            .sim_box(SimBox::slab(lx, lx, 0.0, gap).unwrap())
            .walls(2.0 * rw, rw)
            .contacts(HertzMindlin::new(Y_SOFT, NU, 0.8).unwrap())
            .drag(
                Stokes::new(ETA)
                    .unwrap()
                    .with_flow(FluidVelocity::Uniform(flow))
                    .unwrap(),
            )
            .integrator(Overdamped::new())
            .build()
            .unwrap()
    };
    let probe = build(DVec3::new(lx / 2.0, lx / 2.0, gap / 2.0));
    let lower = probe.walls().particles.lower;
    let top = probe.positions()[lower.start];
    let mut sys = build(top + DVec3::Z * (rw + R));
    // the contact at the load F_n = gamma u: relaxation gamma / k_n (normal), about
    // gamma / (1.75 k_t) (tangential, translation and rotation together)
    let gamma = 6.0 * PI * ETA * R;
    let gamma_r = 8.0 * PI * ETA * R.powi(3);
    let law = HertzMindlin::new(Y_SOFT, NU, 0.8).unwrap();
    let r_eff = R * rw / (R + rw);
    let xi0 = law.normal().overlap_at_force(R, rw, gamma * u);
    let k_n = law.normal().stiffness(R, rw, xi0);
    let k_t = law.tangential_stiffness(R, rw, xi0);
    let tau = (gamma / k_n).min(gamma / (1.75 * k_t));
    let dt = tau / 10.0;
    sys.run(600, dt, |_| {}).unwrap();
    assert_eq!(sys.contacts().count, 1);
    let (p, v, w) = (
        sys.positions()[0],
        sys.velocities()[0],
        sys.angular_velocities()[0],
    );
    let n = (p - top).normalize();
    let t_hat = DVec3::Y.cross(n);
    let xi = R + rw - (p - top).length();
    let a = R - 0.5 * xi;
    assert!(xi > 0.0 && xi < 1e-3 * R && r_eff > 0.0);
    let v_t = v.dot(t_hat);
    let u_t = flow.dot(t_hat);
    let f_t = gamma * (u_t - v_t);
    let tol = 3.0 * f_t / (k_t * (p - top).length());
    assert!(tol < 1e-5, "{tol}");
    assert!(w.x.abs() <= 1e-12 * w.y.abs() && w.z.abs() <= 1e-12 * w.y.abs());
    assert!(
        (v_t - w.y * a).abs() < tol * v_t,
        "v_t = {v_t}, omega a = {}",
        w.y * a
    );
    assert!(
        (v_t - w.y * R).abs() < xi / R * v_t,
        "v = omega R to xi / R"
    );
    let expect = u_t * (a * a / gamma_r) / (1.0 / gamma + a * a / gamma_r);
    assert!(
        (v_t - expect).abs() < tol * expect,
        "v_t = {v_t}, expected {expect}"
    );
    // it sticks: the tangential force is below mu F_n
    assert!(f_t < 0.8 * gamma * u);
}

/// The time-step estimate accounts for the tangential mode: with Hertz-Mindlin the
/// contact stiffness is multiplied by $\tfrac72 k_t/k_n = 7(1-\nu)/(2-\nu)$, so the
/// loaded-contact limit of velocity Verlet shrinks by its square root (to 1e-12, the
/// rounding of the estimate's closed forms).
#[test]
fn time_step_estimate_covers_the_tangential_mode() {
    let scales = |law: &dyn Fn(TimeStepScales) -> TimeStepScales| {
        law(TimeStepScales::new(R, DENSITY).unwrap())
            .with_force(3e-7)
            .unwrap()
    };
    let hertz = scales(&|s| s.with_contacts(Hertz::new(Y_SOFT, NU).unwrap()));
    let mindlin = scales(&|s| s.with_contacts(HertzMindlin::new(Y_SOFT, NU, 0.5).unwrap()));
    let vv = VelocityVerlet::new();
    let (a, b) = (
        TimeStep::estimate(&hertz, &vv).unwrap(),
        TimeStep::estimate(&mindlin, &vv).unwrap(),
    );
    let factor = 7.0 * (1.0 - NU) / (2.0 - NU);
    let ratio = a.limit() / b.limit();
    assert!((ratio - factor.sqrt()).abs() < 1e-12 * ratio, "{ratio}");
    let law = HertzMindlin::new(Y_SOFT, NU, 0.5).unwrap();
    assert!((law.tangential_stiffness_ratio() * 3.5 - factor).abs() < 1e-15);
    let _ = MU0;
}

/// Equal and opposite constant loads $\pm P\hat z$ pressing two spheres together (a user
/// force with its potential $P(z_0 - z_1)$).
#[derive(Debug)]
struct Press(f64);

impl mrfluid::ForceField for Press {
    fn name(&self) -> &'static str {
        "press"
    }
    fn add_forces(&mut self, _ctx: &mut ForceContext<'_>, forces: &mut [DVec3]) {
        forces[0].z -= self.0;
        forces[1].z += self.0;
    }
}

/// Energy of the pressed pair, written from the closed forms: kinetic (translation and
/// spin, $I = \tfrac25 mR^2$), Hertz $\tfrac25 F\xi$, the tangential spring
/// $\tfrac12 k_t s^2$ from the pair's history, and the load's potential.
fn pressed_pair_energy(sys: &System, law: &HertzMindlin, load: f64, spring: DVec3) -> f64 {
    let m = DENSITY * 4.0 / 3.0 * PI * R.powi(3);
    let kinetic: f64 = (0..2)
        .map(|i| {
            0.5 * m * sys.velocities()[i].length_squared()
                + 0.5 * 0.4 * m * R * R * sys.angular_velocities()[i].length_squared()
        })
        .sum();
    let p = sys.positions();
    let xi = 2.0 * R - (p[0] - p[1]).length();
    let hertz = 0.4 * law.normal().force_magnitude(R, R, xi) * xi;
    kinetic + hertz + law.tangential_energy(R, R, xi, spring) + load * (p[0].z - p[1].z)
}

/// A sticking tangential oscillation without damping: two spheres pressed together by a
/// constant load and set sliding past each other below the Coulomb bound oscillate on the
/// tangential spring (translation and spin together). Velocity Verlet conserves the
/// energy to $O(\Delta t^2)$: the largest energy error over four periods drops by
/// $4 \pm 1$ when the step is halved (the spring's $\tfrac12 k_t s^2$ is exact at constant
/// overlap; the small tilt of the line of centres changes the overlap only at second order
/// in the amplitude, which would show as an error that does not shrink with the step).
#[test]
fn sticking_oscillation_conserves_energy_to_second_order() {
    let law = HertzMindlin::new(Y_SOFT, NU, 0.5).unwrap();
    let load = 1e-9;
    let xi0 = law.normal().overlap_at_force(R, R, load);
    let k_t = law.tangential_stiffness(R, R, xi0);
    let m = DENSITY * 4.0 / 3.0 * PI * R.powi(3);
    // tangential mode of the pair: k_t (1/m_eff)(7/2), m_eff = m/2
    let omega_t = (3.5 * k_t / (0.5 * m)).sqrt();
    // spring amplitude a third of the Coulomb bound: s = v_rel / omega_t
    let v_rel = 0.3 * 0.5 * load / k_t * omega_t;
    let period = 2.0 * PI / omega_t;
    let run = |dt: f64| {
        let pos = [DVec3::new(0.0, 0.0, 2.0 * R - xi0), DVec3::ZERO];
        let mut sys = System::builder()
            .non_magnetic_particles(&pos, R)
            .density(DENSITY)
            .contacts(law)
            .force(Press(load))
            .integrator(VelocityVerlet::new())
            .initial_velocities(&[DVec3::X * 0.5 * v_rel, -DVec3::X * 0.5 * v_rel])
            .build()
            .unwrap();
        let spring = |sys: &System| {
            let cp = sys.checkpoint();
            cp.contact_histories[0].tangential_displacement
        };
        sys.step(dt).unwrap();
        let e0 = pressed_pair_energy(&sys, &law, load, spring(&sys));
        let mut worst = 0.0f64;
        let mut s_max = 0.0f64;
        for _ in 0..(4.0 * period / dt) as usize {
            sys.step(dt).unwrap();
            let s = spring(&sys);
            s_max = s_max.max(s.length());
            worst = worst.max((pressed_pair_energy(&sys, &law, load, s) - e0).abs());
        }
        // the oscillation stuck: the spring stayed below the Coulomb bound
        assert!(s_max < 0.5 * load / k_t && s_max > 0.1 * 0.5 * load / k_t);
        // relative to the oscillation's energy, 1/2 m_eff v_rel^2
        worst / (0.25 * m * v_rel * v_rel)
    };
    let (coarse, fine) = (run(period / 50.0), run(period / 100.0));
    let ratio = coarse / fine;
    assert!(
        (3.0..=5.0).contains(&ratio),
        "errors {coarse:e}, {fine:e}: ratio {ratio}"
    );
    assert!(coarse < 1e-2, "{coarse:e}");
}

/// The frictionless, undamped law is the Hertz law: an oblique collision under Hertz and
/// under Hertz-Mindlin with $\mu = 0$ gives the same trajectory bit for bit (compared with
/// `==`, so a zero's sign may differ), the spins stay exactly zero and the torques too: the
/// rotation added to the state feeds nothing back into a frictionless scene.
#[test]
fn frictionless_mindlin_is_bitwise_hertz() {
    let pos = [DVec3::ZERO, DVec3::new(0.4 * R, 0.0, 1.97 * R)];
    let run = |law: &dyn Fn(mrfluid::SystemBuilder) -> mrfluid::SystemBuilder| {
        let mut sys = law(System::builder())
            .non_magnetic_particles(&pos, R)
            .density(DENSITY)
            .integrator(VelocityVerlet::new())
            .initial_velocities(&[DVec3::ZERO, DVec3::new(0.0, 0.0, -0.05)])
            .build()
            .unwrap();
        let mut trajectory = Vec::new();
        for _ in 0..2000 {
            sys.step(2e-10).unwrap();
            trajectory.push((sys.positions().to_vec(), sys.velocities().to_vec()));
            assert!(sys.angular_velocities().iter().all(|w| *w == DVec3::ZERO));
            assert!(sys.torques().iter().all(|t| *t == DVec3::ZERO));
        }
        trajectory
    };
    let hertz = run(&|b| b.contacts(Hertz::new(Y_SOFT, NU).unwrap()));
    let mindlin = run(&|b| b.contacts(HertzMindlin::new(Y_SOFT, NU, 0.0).unwrap()));
    assert!(hertz == mindlin);
    // the collision happened: the upper sphere was deflected sideways
    assert!(hertz.last().unwrap().1[1].x > 0.0);
}

/// Rolling resistance: a sphere pressed on a wall sphere and turning relative to it feels
/// $-\mu_r R_\mathrm{eff}F_n\hat{\boldsymbol\omega}_\mathrm{rel}$ (its partner the
/// opposite), whatever the axis: about the normal (twist, where the contact point does not
/// move and the spring stays zero, so the torque is that alone) and about a tangent axis
/// (rolling, where the spring adds its own torque, $-a\hat n\times F_t$, checked
/// separately). No force comes from it. Tolerance 1e-12: the same closed forms.
#[test]
fn rolling_resistance_opposes_the_relative_rotation() {
    let (mu_r, rw, xi) = (0.05, 2.0 * R, 2e-9);
    let law = HertzMindlin::new(Y_SOFT, NU, 0.4)
        .unwrap()
        .with_rolling_friction(mu_r)
        .unwrap();
    let n = DVec3::Z;
    let pos = [n * (R + rw - xi), DVec3::ZERO];
    let (vel, radii) = ([DVec3::ZERO; 2], [R, rw]);
    let r_eff = R * rw / (R + rw);
    let f_n = law.normal().force_magnitude(R, rw, xi);
    let t_r = mu_r * r_eff * f_n;
    for (axis, spring_free) in [(DVec3::Z, true), (DVec3::new(0.6, 0.8, 0.0), false)] {
        let w = [axis * 300.0, DVec3::ZERO];
        let mut state = ContactState::new();
        let mut f = [DVec3::ZERO; 2];
        for t in [0.0, 1e-9] {
            let ctx = ForceContext::new(&pos, &vel, &radii)
                .with_angular_velocities(&w)
                .with_mobile(1)
                .with_time(t);
            f = [DVec3::ZERO; 2];
            law.evaluate(&ctx, &mut f, &mut state);
        }
        let torques = state.torques();
        let f_t = f[0] - f[0].dot(n) * n;
        let spring_torque_i = -(R - 0.5 * xi) * n.cross(f_t);
        let spring_torque_j = -(rw - 0.5 * xi) * n.cross(f_t);
        assert!((torques[0] - spring_torque_i + t_r * axis).length() <= 1e-12 * t_r);
        assert!((torques[1] - spring_torque_j - t_r * axis).length() <= 1e-12 * t_r);
        assert!((f[0].dot(n) - f_n).abs() <= 1e-12 * f_n);
        if spring_free {
            assert_eq!(f_t, DVec3::ZERO);
        } else {
            assert!(f_t.length() > 0.0, "rolling stretches the spring");
        }
    }
}

/// A drag written here that says it has no rotational resistance (`None`): overdamped
/// spheres in its shear flow do not turn (their angular velocities stay exactly zero). One
/// that returns a negative rotational coefficient is refused at build and by `set_drag`
/// with a typed error naming the value, and `set_drag` then keeps the old law.
#[test]
fn a_drag_can_have_no_rotational_resistance_and_bad_ones_are_refused() {
    #[derive(Debug)]
    struct Plain(Option<f64>);
    impl mrfluid::Drag for Plain {
        fn name(&self) -> &'static str {
            "plain"
        }
        fn drag_coefficient(&self, radius: f64) -> f64 {
            6.0 * PI * ETA * radius
        }
        fn fluid_velocity(&self, p: DVec3, _t: f64) -> DVec3 {
            DVec3::new(100.0 * p.z, 0.0, 0.0)
        }
        fn fluid_angular_velocity(&self, _p: DVec3, _t: f64) -> DVec3 {
            DVec3::new(0.0, 50.0, 0.0)
        }
        fn rotational_drag_coefficient(&self, _radius: f64) -> Option<f64> {
            self.0
        }
    }
    let build = |d: Plain| {
        System::builder()
            .non_magnetic_particles(&[DVec3::new(0.0, 0.0, 1e-6)], R)
            .drag(d)
            .integrator(Overdamped::new())
            .build()
    };
    let mut sys = build(Plain(None)).unwrap();
    sys.run(5, 1e-6, |_| {}).unwrap();
    assert_eq!(sys.angular_velocities()[0], DVec3::ZERO);
    // with a coefficient it turns with the fluid
    let mut turning = build(Plain(Some(1e-20))).unwrap();
    turning.run(5, 1e-6, |_| {}).unwrap();
    assert_eq!(turning.angular_velocities()[0], DVec3::new(0.0, 50.0, 0.0));
    let err = build(Plain(Some(-1.0))).unwrap_err();
    assert!(
        err.to_string().contains("rotational drag coefficient"),
        "{err}"
    );
    assert!(turning.set_drag(Plain(Some(f64::NAN))).is_err());
    turning.run(1, 1e-6, |_| {}).unwrap();
    assert_eq!(turning.angular_velocities()[0], DVec3::new(0.0, 50.0, 0.0));
}

/// Counts the heap allocations made on the current thread while `COUNTING` is set (the test
/// harness runs tests on several threads; only the measuring thread's are counted).
struct CountingAlloc;

std::thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

// SAFETY: forwards every call to the system allocator unchanged; the bookkeeping touches
// only const-initialised thread-locals (no allocation, no destructor).
unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        let _ = COUNTING.try_with(|c| {
            if c.get() {
                let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
            }
        });
        // SAFETY: the caller's contract is passed on unchanged
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: the caller's contract is passed on unchanged
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        let _ = COUNTING.try_with(|c| {
            if c.get() {
                let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
            }
        });
        // SAFETY: the caller's contract is passed on unchanged
        unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Allocations made on this thread by `f`.
fn allocations_of(f: impl FnOnce()) -> usize {
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(|a| a.get())
}

/// The tangential history does not allocate per step (issue 11): a 4 x 4 square of spheres
/// pressed slightly together (24 contacts) with every sphere moving, evaluated by
/// `HertzMindlin` with damping through a kept `ContactState`; after the first evaluation
/// (which creates the histories) 200 further evaluations, the springs stretching, sliding
/// and the energy sums updating, make zero heap allocations (counted by a global allocator
/// on this thread). The counter itself is checked: the first evaluation does allocate.
#[test]
fn tangential_history_does_not_allocate_per_step() {
    let law = HertzMindlin::new(Y_SOFT, NU, 0.3)
        .unwrap()
        .with_restitution(0.5)
        .unwrap();
    let d = 2.0 * R - 2e-9;
    let pos: Vec<DVec3> = (0..16)
        .map(|k| DVec3::new((k % 4) as f64 * d, (k / 4) as f64 * d, 0.0))
        .collect();
    let vel: Vec<DVec3> = (0..16)
        .map(|k| DVec3::new(1e-3 * (k % 3) as f64, -1e-3 * (k % 5) as f64, 0.0))
        .collect();
    let radii = vec![R; 16];
    let inv_m = vec![1.0 / (DENSITY * 4.0 / 3.0 * PI * R.powi(3)); 16];
    let mut state = ContactState::new();
    let mut forces = vec![DVec3::ZERO; 16];
    let eval = |t: f64, state: &mut ContactState, forces: &mut [DVec3]| {
        let ctx = ForceContext::new(&pos, &vel, &radii)
            .with_inverse_masses(&inv_m)
            .with_time(t);
        forces.fill(DVec3::ZERO);
        law.evaluate(&ctx, forces, state)
    };
    let first = allocations_of(|| {
        eval(0.0, &mut state, &mut forces);
    });
    assert!(
        first > 0,
        "the counter counts (the first evaluation allocates)"
    );
    assert_eq!(state.len(), 24);
    let later = allocations_of(|| {
        for k in 1..=200 {
            eval(k as f64 * 1e-9, &mut state, &mut forces);
        }
    });
    assert_eq!(later, 0, "allocations in 200 evaluations");
    assert_eq!(state.len(), 24);
    assert!(state.dissipated() > 0.0 && state.tangential_energy() > 0.0);
}

/// The contacts' energy bookkeeping against closed forms. (a) A sphere pressed on a wall
/// sphere (as in the stick-slip test above) and pushed at a constant tangential speed $v$:
/// while it sticks nothing is dissipated and the spring holds $\tfrac12 k_t (vt)^2$; once
/// it slides the spring holds $(\mu F_n)^2/(2k_t)$ and each evaluation over $\Delta t$
/// dissipates the Coulomb work $\mu F_n v\Delta t$ plus the explicit stretch's
/// $\tfrac12 k_t(v\Delta t)^2$ (the spring is stretched by $v\Delta t$ beyond the bound and
/// reset), both to 1e-10 relative (roundings). (b) A damped head-on collision of two free
/// spheres ($e = 0.5$, velocity Verlet, 200 steps per contact): the dissipated energy
/// equals the kinetic energy lost, $\tfrac12 m_\mathrm{eff}(v_\mathrm{in}^2 -
/// v_\mathrm{out}^2)$, to 1 % (the law sums the damping power by the rectangle rule at the
/// evaluation's velocities, the integrator by its own rule: the difference is the
/// time-step error, measured about 1e-3); without damping ($e = 1$) nothing is dissipated,
/// exactly.
#[test]
fn contact_dissipation_matches_the_coulomb_work_and_the_collision_loss() {
    // (a) sliding
    let (mu, rw) = (0.4, 2.0 * R);
    let law = HertzMindlin::new(Y_SOFT, NU, mu).unwrap();
    let xi = 2e-9;
    let n = DVec3::Z;
    let pos = [n * (R + rw - xi), DVec3::ZERO];
    let radii = [R, rw];
    let v = 1e-3;
    let vel = [DVec3::new(v, 0.0, 0.0), DVec3::ZERO];
    let r_eff = R * rw / (R + rw);
    let g_star = Y_SOFT / (4.0 * (1.0 + NU) * (2.0 - NU));
    let k_t = 8.0 * g_star * (r_eff * xi).sqrt();
    let f_n = 2.0 / 3.0 * Y_SOFT / (1.0 - NU * NU) * r_eff.sqrt() * xi.powf(1.5);
    let slide_at = mu * f_n / (k_t * v);
    let dt = slide_at / 40.3;
    let mut state = ContactState::new();
    let mut sliding_steps = 0;
    for k in 0..100 {
        let t = k as f64 * dt;
        let before = state.dissipated();
        let ctx = ForceContext::new(&pos, &vel, &radii)
            .with_mobile(1)
            .with_time(t);
        law.evaluate(&ctx, &mut [DVec3::ZERO; 2], &mut state);
        let step = state.dissipated() - before;
        if k_t * v * t < mu * f_n {
            assert_eq!(step, 0.0, "step {k}: sticking dissipates nothing");
            let want = 0.5 * k_t * (v * t).powi(2);
            assert!((state.tangential_energy() - want).abs() <= 1e-10 * want.max(1e-300));
        } else if k_t * v * (t - dt) >= mu * f_n {
            // slid in the previous step too: a full sliding step
            let want = mu * f_n * v * dt + 0.5 * k_t * (v * dt).powi(2);
            assert!(
                (step - want).abs() <= 1e-10 * want,
                "step {k}: {step} vs {want}"
            );
            let stored = (mu * f_n).powi(2) / (2.0 * k_t);
            assert!((state.tangential_energy() - stored).abs() <= 1e-10 * stored);
            sliding_steps += 1;
        }
    }
    assert!(sliding_steps > 30);
    // (b) damped collision
    for e in [0.5, 1.0] {
        let law = HertzMindlin::new(Y_SOFT, NU, 0.5)
            .unwrap()
            .with_restitution(e)
            .unwrap();
        let speed = 0.05;
        let (sys, touched) = head_on(law, speed);
        let m = DENSITY * 4.0 / 3.0 * PI * R.powi(3);
        assert!(touched);
        let v_out = sys.velocities()[1].z - sys.velocities()[0].z;
        let loss = 0.5 * (0.5 * m) * (speed * speed - v_out * v_out);
        let w = sys.contact_dissipation();
        println!("e = {e}: dissipated {w:.6e} J, kinetic energy lost {loss:.6e} J");
        if e == 1.0 {
            assert_eq!(w, 0.0);
        } else {
            assert!(loss > 0.5 * 0.5 * m * speed * speed * 0.5, "a strong loss");
            assert!((w - loss).abs() < 1e-2 * loss, "{w} vs {loss}");
        }
        assert_eq!(sys.tangential_spring_energy(), 0.0, "head-on: no spring");
    }
}

/// A sheared frictional, damped suspension (`HertzMindlin`, $\mu = 0.3$, $e = 0.5$): 27
/// magnetic spheres in nine laterally jittered columns of three (nearly touching along
/// the field) between walls of spheres, the upper wall
/// moving, Stokes drag in the Couette flow, velocity Verlet, the slab boundary (the
/// particle-mesh sums run on the threads). Runs on 1 and on 2 threads are bitwise
/// identical after 400 steps: positions, velocities, spins, the tangential springs of every
/// contact (from the checkpoint), the stress report, the walls' forces and the contacts'
/// dissipated and stored energies. The run must actually exercise friction: springs held
/// and energy dissipated (asserted).
#[cfg(feature = "rayon")]
#[test]
fn frictional_shear_is_bitwise_identical_on_one_and_two_threads() {
    use mrfluid::MagneticBoundary;
    let run = |threads: usize| {
        let (l, h, speed) = (4e-6, 4.006e-6, 0.25);
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut jitter = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut pos = Vec::new();
        for k in 0..3 {
            for i in 0..3 {
                for j in 0..3 {
                    pos.push(DVec3::new(
                        (i as f64 + 0.5) * l / 3.0 + 0.1e-6 * jitter(),
                        (j as f64 + 0.5) * l / 3.0 + 0.1e-6 * jitter(),
                        1e-6 + 1.002e-6 * k as f64,
                    ));
                }
            }
        }
        let v_hi = DVec3::new(speed, 0.0, 0.0);
        let flow = FluidVelocity::Couette {
            z_lo: 0.0,
            v_lo: DVec3::ZERO,
            z_hi: h,
            v_hi,
        };
        let vel: Vec<DVec3> = pos.iter().map(|p| flow.at(*p, 0.0)).collect();
        let law = HertzMindlin::new(Y_SOFT, NU, 0.3)
            .unwrap()
            .with_restitution(0.5)
            .unwrap();
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, dem_common::iron())
            .sim_box(SimBox::slab(l, l, 0.0, h).unwrap())
            .walls(1e-6, R)
            .wall_velocities(DVec3::ZERO, v_hi)
            .magnetic_boundary(MagneticBoundary::Slab)
            .applied_field(DVec3::new(0.0, 0.0, 0.2))
            .dipoles(mrfluid::DipoleForce::new())
            .contacts(law)
            .drag(Stokes::new(0.02).unwrap().with_flow(flow).unwrap())
            .integrator(VelocityVerlet::new())
            .initial_velocities(&vel)
            .solver(Anderson::new(1e-10, 10, 200).unwrap())
            .threads(threads)
            .build()
            .unwrap();
        sys.run(400, 1e-9, |_| {}).unwrap();
        sys
    };
    let (one, two) = (run(1), run(2));
    let bits = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    };
    assert_eq!(bits(one.positions()), bits(two.positions()));
    assert_eq!(bits(one.velocities()), bits(two.velocities()));
    assert_eq!(
        bits(one.angular_velocities()),
        bits(two.angular_velocities())
    );
    let (c1, c2) = (one.checkpoint(), two.checkpoint());
    assert!(!c1.contact_histories.is_empty(), "contacts with springs");
    let springs = |c: &mrfluid::Checkpoint| -> Vec<(u32, u32, [u64; 3])> {
        c.contact_histories
            .iter()
            .map(|h| {
                let s = h.tangential_displacement;
                (h.i, h.j, [s.x.to_bits(), s.y.to_bits(), s.z.to_bits()])
            })
            .collect()
    };
    assert_eq!(springs(&c1), springs(&c2));
    assert!(c1
        .contact_histories
        .iter()
        .any(|h| h.tangential_displacement != DVec3::ZERO));
    assert_eq!(one.stress(), two.stress());
    assert_eq!(one.walls(), two.walls());
    assert!(one.contact_dissipation() > 0.0 && one.tangential_spring_energy() > 0.0);
    assert_eq!(
        one.contact_dissipation().to_bits(),
        two.contact_dissipation().to_bits()
    );
    assert_eq!(
        one.tangential_spring_energy().to_bits(),
        two.tangential_spring_energy().to_bits()
    );
    assert_eq!(c1, c2);
}
