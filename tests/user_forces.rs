//! A drag law and a contact law written here, outside the crate, take part in overdamped
//! (and velocity Verlet) integration and in the time-step check exactly as the shipped
//! `Stokes` and `Hertz` do: the same arithmetic gives bitwise the same trajectory and the
//! same time step; a stiffer law or a linear spring changes the recommended step as the
//! formulas of `TimeStep` say. And the tangential seam of `ContactLaw`: per-pair histories
//! that live while a pair stays in contact, and torques.

mod dem_common;

use std::f64::consts::PI;

use dem_common::{iron, ETA, NU, R, Y_SOFT};
use mrfluid::force::{ContactHistory, ContactPair, ContactState, PairForce};
use mrfluid::glam::DVec3;
use mrfluid::integrate::TimeStep;
use mrfluid::{
    ContactLaw, DipoleForce, Drag, ForceContext, ForceField, Hertz, Overdamped, StepError, Stokes,
    System, SystemBuilder, VelocityVerlet,
};

/// Stokes drag (Eq. 5) written again: gamma = 6 pi eta R, fluid at rest.
#[derive(Debug)]
struct MyStokes {
    eta: f64,
}

impl Drag for MyStokes {
    fn name(&self) -> &'static str {
        "my-stokes"
    }
    fn drag_coefficient(&self, radius: f64) -> f64 {
        6.0 * PI * self.eta * radius
    }
}

/// The elastic Hertz law (Eq. 6) written again, with a stiffness factor on the modulus.
#[derive(Debug)]
struct MyHertz {
    /// Contact modulus Y / (1 - nu^2) [Pa].
    modulus: f64,
}

impl MyHertz {
    fn new(young: f64, poisson: f64) -> Self {
        Self {
            modulus: young / (1.0 - poisson * poisson),
        }
    }
    /// K = 2/3 E' sqrt(R_eff), F = K xi^(3/2).
    fn k(&self, r_i: f64, r_j: f64) -> f64 {
        2.0 / 3.0 * self.modulus * (1.0 / (1.0 / r_i + 1.0 / r_j)).sqrt()
    }
}

impl ContactLaw for MyHertz {
    fn name(&self) -> &'static str {
        "my-hertz"
    }
    fn force(&self, pair: &ContactPair, _history: &mut ContactHistory) -> PairForce {
        let xi = pair.overlap;
        let f = self.k(pair.r_i, pair.r_j) * xi * xi.sqrt();
        PairForce::central(f * pair.normal)
    }
    fn pair_energy(&self, pair: &ContactPair) -> f64 {
        let xi = pair.overlap.max(0.0);
        0.4 * self.k(pair.r_i, pair.r_j) * xi * xi.sqrt() * xi
    }
    fn stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        1.5 * self.k(r_i, r_j) * overlap.max(0.0).sqrt()
    }
    fn overlap_at_force(&self, r_i: f64, r_j: f64, force: f64) -> f64 {
        (force.max(0.0) / self.k(r_i, r_j)).powf(2.0 / 3.0)
    }
}

/// A linear spring F = k xi: stiffness k whatever the load.
#[derive(Debug)]
struct Spring {
    /// Stiffness [N/m].
    k: f64,
}

impl ContactLaw for Spring {
    fn name(&self) -> &'static str {
        "spring"
    }
    fn force(&self, pair: &ContactPair, _history: &mut ContactHistory) -> PairForce {
        PairForce::central(self.k * pair.overlap * pair.normal)
    }
    fn stiffness(&self, _r_i: f64, _r_j: f64, _overlap: f64) -> f64 {
        self.k
    }
    fn overlap_at_force(&self, _r_i: f64, _r_j: f64, force: f64) -> f64 {
        force / self.k
    }
}

/// A short chain along the field, 0.1 R gaps: the dipoles pull it together, the contacts
/// stop it, the drag damps it.
fn chain() -> SystemBuilder {
    let pos: Vec<DVec3> = (0..4)
        .map(|k| DVec3::new(0.01 * R * k as f64, 0.0, 2.1 * R * k as f64))
        .collect();
    System::builder()
        .magnetic_particles(&pos, R, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .dipoles(DipoleForce::new())
}

fn run(mut sys: System, steps: usize) -> Vec<DVec3> {
    let dt = sys.time_step().expect("a bounded step").recommended();
    for _ in 0..steps {
        sys.step(dt).unwrap();
    }
    assert!(sys.contacts().count > 0, "the chain must close");
    sys.positions().to_vec()
}

#[test]
fn user_drag_equals_stokes_bitwise_in_both_integrators_and_the_time_step() {
    let shipped = chain()
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    let user = chain()
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(MyStokes { eta: ETA })
        .build()
        .unwrap();
    // a drag makes the scene overdamped by default, for the user's drag as for Stokes
    assert!(user.integrator().is_overdamped());
    assert_eq!(shipped.time_step(), user.time_step());
    assert_eq!(run(shipped, 300), run(user, 300));

    // under velocity Verlet the drag is a force: again bitwise the same
    let vv = |drag: bool| {
        let b = chain()
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .integrator(VelocityVerlet::new());
        let b = if drag {
            b.drag(Stokes::new(ETA).unwrap())
        } else {
            b.drag(MyStokes { eta: ETA })
        };
        b.build().unwrap()
    };
    let (a, b) = (vv(true), vv(false));
    assert_eq!(a.time_step(), b.time_step());
    let dt = a.time_step().unwrap().recommended();
    let (mut a, mut b) = (a, b);
    for _ in 0..200 {
        a.step(dt).unwrap();
        b.step(dt).unwrap();
    }
    assert_eq!(a.positions(), b.positions());
    assert_eq!(a.velocities(), b.velocities());
}

#[test]
fn user_contact_law_equals_hertz_bitwise_and_sets_the_time_step() {
    let shipped = chain()
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    let user = chain()
        .contacts(MyHertz::new(Y_SOFT, NU))
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    assert_eq!(shipped.time_step(), user.time_step());
    let (e_shipped, e_user) = (shipped.potential_energy(), user.potential_energy());
    assert_eq!(e_shipped, e_user);
    assert_eq!(run(shipped, 300), run(user, 300));

    // eight times stiffer: F = K xi^(3/2) at the same load F has k = 1.5 K^(2/3) F^(1/3),
    // four times larger, so the overdamped contact relaxation gamma / 2k and the step
    // recommended from it (a fifth of it) are four times shorter
    let soft = chain()
        .contacts(MyHertz::new(Y_SOFT, NU))
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap()
        .time_step()
        .unwrap();
    let stiff = chain()
        .contacts(MyHertz::new(8.0 * Y_SOFT, NU))
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap()
        .time_step()
        .unwrap();
    let ratio = soft.recommended() / stiff.recommended();
    assert!((ratio - 4.0).abs() < 1e-12, "ratio {ratio}");
    assert!((soft.limit() / stiff.limit() - 4.0).abs() < 1e-12);
}

#[test]
fn linear_spring_time_step_and_mobility_follow_the_formulas() {
    let k = 0.05; // N/m
    let sys = chain()
        .contacts(Spring { k })
        .drag(MyStokes { eta: ETA })
        .build()
        .unwrap();
    let ts: TimeStep = sys.time_step().unwrap();
    // overdamped: recommended tau_c / 5, limit tau_c, with tau_c = gamma / (2 k)
    let gamma = 6.0 * PI * ETA * R;
    let tau_c = gamma / (2.0 * k);
    assert!((ts.contact_relaxation.unwrap() - tau_c).abs() < 1e-15 * tau_c);
    assert!((ts.recommended() - tau_c / 5.0).abs() < 1e-15 * tau_c);
    assert!((ts.limit() - tau_c).abs() < 1e-15 * tau_c);
    // the system refuses a step above the limit and takes one below it
    let mut sys = sys;
    assert!(matches!(
        sys.step(1.01 * tau_c),
        Err(StepError::TimeStepTooLarge { .. })
    ));
    assert!(sys.step(0.99 * tau_c).is_ok());

    // the spring and the user's mobility move an overlapping pair apart at k xi / gamma
    let xi = 0.01 * R;
    let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.0 * R - xi)];
    let mut pair = System::builder()
        .non_magnetic_particles(&pos, R)
        .contacts(Spring { k })
        .drag(MyStokes { eta: ETA })
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    pair.step(1e-12).unwrap();
    let v = pair.velocities()[1].z;
    let expect = k * xi / gamma;
    // xi is recovered from the positions to ~1e-21 m of 5e-9 m
    assert!((v - expect).abs() < 1e-10 * expect, "{v} vs {expect}");
    assert_eq!(pair.velocities()[0].z, -v);
}

/// A law with a tangential part: it counts, in its history, the evaluations a contact has
/// lived through, and returns a torque on each particle.
#[derive(Debug)]
struct Counting;

impl ContactLaw for Counting {
    fn name(&self) -> &'static str {
        "counting"
    }
    fn force(&self, _pair: &ContactPair, history: &mut ContactHistory) -> PairForce {
        history.scalar += 1.0;
        PairForce::central(DVec3::ZERO).with_torques(DVec3::X, -DVec3::X * history.scalar)
    }
    fn stiffness(&self, _r_i: f64, _r_j: f64, _overlap: f64) -> f64 {
        1.0
    }
    fn overlap_at_force(&self, _r_i: f64, _r_j: f64, force: f64) -> f64 {
        force
    }
    fn tangential(&self) -> bool {
        true
    }
}

#[test]
fn tangential_laws_keep_a_history_per_contact_and_return_torques() {
    let law = Counting;
    let radii = [R; 3];
    let vel = [DVec3::ZERO; 3];
    let touching = [
        DVec3::ZERO,
        DVec3::new(0.0, 0.0, 1.99 * R),
        DVec3::new(0.0, 0.0, 3.98 * R),
    ];
    let mut state = ContactState::new();
    let mut f = [DVec3::ZERO; 3];
    for _ in 0..3 {
        law.evaluate(
            &ForceContext::new(&touching, &vel, &radii),
            &mut f,
            &mut state,
        );
    }
    assert_eq!(state.len(), 2);
    assert_eq!(state.history(0, 1).unwrap().scalar, 3.0);
    // particle 1 is the second of pair (0, 1) and the first of (1, 2)
    assert_eq!(state.torques()[1], DVec3::X - 3.0 * DVec3::X);
    // the third sphere moves away: its contact's history is dropped, the other lives on
    let apart = [touching[0], touching[1], DVec3::new(0.0, 0.0, 5.0 * R)];
    law.evaluate(&ForceContext::new(&apart, &vel, &radii), &mut f, &mut state);
    assert_eq!(state.len(), 1);
    assert_eq!(state.history(0, 1).unwrap().scalar, 4.0);
    assert!(state.history(1, 2).is_none());
    // back in contact: a fresh history
    law.evaluate(
        &ForceContext::new(&touching, &vel, &radii),
        &mut f,
        &mut state,
    );
    assert_eq!(state.history(1, 2).unwrap().scalar, 1.0);
    // evaluated on its own (no state), every call starts from a zero history
    let stats = law.add_forces(&ForceContext::new(&touching, &vel, &radii), &mut f);
    assert_eq!(stats.contacts, 2);
}

/// A user force that loads the contacts (here it exerts nothing, it only declares a load).
#[derive(Debug)]
struct Press {
    /// Load [N].
    load: f64,
}

impl ForceField for Press {
    fn name(&self) -> &'static str {
        "press"
    }
    fn add_forces(&mut self, _ctx: &mut ForceContext<'_>, _forces: &mut [DVec3]) {}
    fn contact_load(&self, _radius: f64, _b_applied: DVec3) -> Option<f64> {
        Some(self.load)
    }
}

#[test]
fn a_user_force_loading_the_contacts_enters_the_time_step() {
    let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.5 * R)];
    let scene = || {
        System::builder()
            .non_magnetic_particles(&pos, R)
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(Stokes::new(ETA).unwrap())
    };
    // no load on the contacts: nothing bounds an overdamped step
    assert!(scene().build().unwrap().time_step().is_none());
    let load = 3e-7;
    let ts = scene()
        .force(Press { load })
        .build()
        .unwrap()
        .time_step()
        .unwrap();
    let hertz = Hertz::new(Y_SOFT, NU).unwrap();
    let k = hertz.stiffness(R, R, hertz.overlap_at_force(R, R, load));
    let tau_c = 6.0 * PI * ETA * R / (2.0 * k);
    assert!((ts.contact_relaxation.unwrap() - tau_c).abs() < 1e-14 * tau_c);
}

#[test]
fn the_time_step_getter_is_the_limit_the_step_check_enforces() {
    // Under velocity Verlet (the bound is the Hertz collision time): a step just above
    // `time_step().limit()` is refused with the typed error and leaves the state as it
    // was; one at the limit itself is accepted. After the applied field changes (the
    // bound is re-estimated for the new dipole load), the getter still reports exactly the
    // bound the check enforces.
    let mut sys = chain()
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(VelocityVerlet::new())
        .build()
        .unwrap();
    let ts = sys.time_step().expect("a bounded step");
    assert!(ts.recommended() <= ts.limit());
    let before = sys.positions().to_vec();
    // 1e-9 above the limit: far above rounding, far below any physical change.
    match sys.step(ts.limit() * (1.0 + 1e-9)) {
        Err(StepError::TimeStepTooLarge { .. }) => {}
        other => panic!("expected TimeStepTooLarge, got {other:?}"),
    }
    assert_eq!(sys.positions(), &before[..]);
    assert!(sys.step(ts.limit()).is_ok());

    sys.set_applied_field(DVec3::new(0.0, 0.0, 1.0)).unwrap();
    let stronger = sys.time_step().expect("a bounded step");
    match sys.step(stronger.limit() * (1.0 + 1e-9)) {
        Err(StepError::TimeStepTooLarge { .. }) => {}
        other => panic!("expected TimeStepTooLarge, got {other:?}"),
    }
    assert!(sys.step(stronger.limit()).is_ok());
}
