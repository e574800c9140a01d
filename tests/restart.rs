//! Save and restart (issue 14, item 3): a run of 2k steps and a run of k steps, saved,
//! restored into a freshly built system (through a JSON file when the `serde` feature is
//! on) and continued for k steps end bit for bit in the same state; a checkpoint of another
//! scene is refused and leaves the system as it was; the JSON format rejects other
//! documents and carries every f64 exactly; extended XYZ frames read back bit for bit and
//! malformed ones are rejected with their line number.
//!
//! Every comparison of states is exact (`to_bits`): the claim is bitwise identity, so no
//! tolerance is allowed. The scenes are chosen so that the continuation has something to
//! get wrong: particles in contact at the checkpoint, a contact-list rebuild after it,
//! moments solved every step with the predictor and the Anderson history of the previous
//! step, and (third scene) tangential contact histories that are nonzero.

mod dem_common;

use dem_common::{iron, ETA, NU, R, Y_SOFT};
use mrfluid::force::{ContactHistory, ContactLaw, ContactPair, FluidVelocity, PairForce};
use mrfluid::glam::DVec3;
use mrfluid::io::{read_xyz, write_xyz, ReadError};
use mrfluid::{
    Checkpoint, DipoleForce, FieldMethod, Hertz, MagneticBoundary, Overdamped, RestoreError,
    RunParameters, SimBox, StepReport, Stokes, System, VelocityVerlet,
};

/// The bits of every per-particle vector and of time and step count of `sys`.
fn state_bits(sys: &System) -> Vec<u64> {
    let mut bits = vec![sys.time().to_bits(), sys.step_count()];
    for v in [
        sys.positions(),
        sys.velocities(),
        sys.moments(),
        sys.forces(),
        sys.angular_velocities(),
        sys.torques(),
    ] {
        bits.extend(v.iter().flat_map(|x| x.to_array().map(f64::to_bits)));
    }
    bits
}

/// `cp` through a JSON document and back (feature `serde`), or unchanged.
fn through_file(cp: &Checkpoint) -> Checkpoint {
    #[cfg(feature = "serde")]
    {
        let mut file = Vec::new();
        cp.write_json(&mut file).expect("a checkpoint serializes");
        let back = Checkpoint::read_json(&file[..]).expect("a written checkpoint reads back");
        // the document read back writes the same bytes: nothing was lost or reordered
        let mut again = Vec::new();
        back.write_json(&mut again).unwrap();
        assert_eq!(file, again);
        back
    }
    #[cfg(not(feature = "serde"))]
    {
        cp.clone()
    }
}

/// What the continuation of a saved run did, to check that the scene tests something.
struct Continuation {
    /// Step reports of the k steps after the checkpoint (uninterrupted run).
    reports: Vec<StepReport>,
    /// Touching pairs at the checkpoint.
    contacts_at_save: usize,
    /// The checkpoint.
    checkpoint: Checkpoint,
}

/// Runs `build()` for `2k` steps of `dt` straight through, and again as k steps, a
/// checkpoint, a fresh system (that first takes `warm` steps of its own, so that its
/// caches hold another state), a restore and k steps. Asserts bitwise equality of the
/// final states and of the checkpoint the restored system gives back.
fn restart_matches(
    build: impl Fn() -> System,
    prepare: impl Fn(&mut System),
    k: u64,
    dt: f64,
    warm: u64,
) -> Continuation {
    let mut straight = build();
    prepare(&mut straight);
    straight.run(k, dt, |_| {}).expect("stable steps");
    let checkpoint = straight.checkpoint();
    let contacts_at_save = straight.contacts().count;
    let reports: Vec<StepReport> = (0..k)
        .map(|_| straight.step(dt).expect("stable step"))
        .collect();

    let mut restarted = build();
    restarted.run(warm, dt, |_| {}).expect("stable steps");
    restarted
        .restore(&through_file(&checkpoint))
        .expect("the same scene restores");
    assert_eq!(
        format!("{:?}", restarted.checkpoint()),
        format!("{checkpoint:?}"),
        "the restored system must give back the checkpoint it was restored from"
    );
    restarted.run(k, dt, |_| {}).expect("stable steps");
    assert_eq!(restarted.step_count(), 2 * k);
    assert_eq!(
        state_bits(&restarted),
        state_bits(&straight),
        "restarted run differs from the uninterrupted one"
    );
    Continuation {
        reports,
        contacts_at_save,
        checkpoint,
    }
}

/// `n` magnetic spheres on a slightly bent line along the field, in touching pairs (gap
/// 1e-4 R) with `gap` \[m\] between the pairs: the pairs press into contact at once, and the
/// dipole forces pull the pairs together.
fn line_of_spheres(n: usize, gap: f64) -> Vec<DVec3> {
    let mut z = 0.0;
    (0..n)
        .map(|k| {
            let wobble = 0.05 * R * (k as f64 * 1.7).sin();
            let p = DVec3::new(wobble, -wobble, z);
            z += 2.0 * R + if k % 2 == 0 { 1e-4 * R } else { gap };
            p
        })
        .collect()
}

/// A fine contact-list skin, so that the list is rebuilt several times in a short run.
fn fine_skin() -> RunParameters {
    RunParameters {
        neighbour_skin: Some(0.01 * R),
        ..RunParameters::default()
    }
}

/// Velocity Verlet (its half kick uses the saved forces), direct dipole sums, damped Hertz
/// contacts and Stokes drag as a force, open box.
#[test]
fn verlet_direct_hertz_restart_equals_the_continuous_run_bit_for_bit() {
    let build = || {
        System::builder()
            .magnetic_particles(&line_of_spheres(6, 0.3 * R), R, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::new(0.0, 0.0, 0.2))
            .field_method(FieldMethod::Direct)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(Y_SOFT, NU).unwrap().with_damping(1e-10).unwrap())
            .drag(Stokes::new(ETA).unwrap())
            .integrator(VelocityVerlet::new())
            .run_parameters(fine_skin())
            .build()
            .expect("valid scene")
    };
    let dt = build().time_step().expect("bounded").recommended();
    let k = 300;
    let c = restart_matches(build, |_| {}, k, dt, 0);
    assert!(c.contacts_at_save > 0, "no contact at the checkpoint");
    assert!(
        c.reports.iter().any(|r| r.neighbours_rebuilt),
        "no neighbour-list rebuild after the checkpoint"
    );
    assert!(c.reports.iter().all(|r| r.moments_solved));
    assert!(!c.checkpoint.anderson.delta_residual.is_empty());
}

/// Overdamped dynamics in a slab between walls of spheres, the particle-mesh periodic sum
/// with the slab boundary, a sheared upper wall, a Couette flow and an applied field changed
/// before the save (so that restore must carry the field and the wall velocities). The
/// restored system has taken steps of its own before the restore (its field-method caches
/// hold another configuration).
#[test]
fn overdamped_slab_pme_restart_equals_the_continuous_run_bit_for_bit() {
    let (lx, ly, gap, r_wall) = (6e-6, 6e-6, 5e-6, 0.5e-6);
    let pos = mrfluid::scene::random_suspension(0.2, R, lx, ly, r_wall, gap - r_wall, 7)
        .expect("valid scene");
    let flow = FluidVelocity::Couette {
        z_lo: 0.0,
        v_lo: DVec3::ZERO,
        z_hi: gap,
        v_hi: DVec3::new(1e-4, 0.0, 0.0),
    };
    let build = || {
        System::builder()
            .magnetic_particles(&pos, R, iron())
            .applied_field(DVec3::new(0.0, 0.0, 0.3))
            .sim_box(SimBox::slab(lx, ly, 0.0, gap).unwrap())
            .magnetic_boundary(MagneticBoundary::Slab)
            .field_method(FieldMethod::Fast { accuracy: 1e-5 })
            .walls(2.0 * r_wall, r_wall)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(Stokes::new(ETA).unwrap().with_flow(flow.clone()).unwrap())
            .integrator(Overdamped::new())
            .run_parameters(fine_skin())
            .build()
            .expect("valid scene")
    };
    assert_eq!(build().field_method_name(), "slab-pme");
    let prepare = |sys: &mut System| {
        sys.set_applied_field(DVec3::new(0.0, 0.05, 0.42)).unwrap();
        sys.set_wall_velocities(DVec3::ZERO, DVec3::new(1e-4, 0.0, 0.0))
            .unwrap();
    };
    let k = 20;
    let c = restart_matches(build, prepare, k, 1e-8, 3);
    assert!(c.contacts_at_save > 0, "no contact at the checkpoint");
    assert!(
        c.reports.iter().any(|r| r.neighbours_rebuilt),
        "no neighbour-list rebuild after the checkpoint"
    );
    assert_eq!(c.checkpoint.applied_field, DVec3::new(0.0, 0.05, 0.42));
}

/// Overdamped dynamics of an open sample with the fast multipole method.
#[test]
fn overdamped_open_multipole_restart_equals_the_continuous_run_bit_for_bit() {
    let pos =
        mrfluid::scene::random_suspension(0.2, R, 6e-6, 6e-6, 0.0, 5e-6, 3).expect("valid scene");
    let build = || {
        System::builder()
            .magnetic_particles(&pos, R, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::new(0.0, 0.0, 0.42))
            .field_method(FieldMethod::Fast { accuracy: 1e-5 })
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(Stokes::new(ETA).unwrap())
            .run_parameters(fine_skin())
            .build()
            .expect("valid scene")
    };
    assert_eq!(build().field_method_name(), "fmm");
    let c = restart_matches(build, |_| {}, 20, 1e-8, 2);
    assert!(c.contacts_at_save > 0, "no contact at the checkpoint");
    assert!(c.reports.iter().any(|r| r.neighbours_rebuilt));
}

/// A tangential contact law written here: Hertz normal force plus a tangential spring of
/// stiffness `K_T` [N/m] whose elongation grows by the tangential relative velocity times
/// `TAU` \[s\] per evaluation (a stand-in for the time step) and is kept in the pair's history.
#[derive(Debug)]
struct Sticky(Hertz);

const K_T: f64 = 1e-2;
const TAU: f64 = 1e-8;

impl ContactLaw for Sticky {
    fn name(&self) -> &'static str {
        "sticky-test"
    }
    fn force(&self, pair: &ContactPair, history: &mut ContactHistory) -> PairForce {
        let normal = self.0.force(pair, &mut ContactHistory::default()).force;
        let n = pair.normal;
        let v_t = pair.relative_velocity - pair.relative_velocity.dot(n) * n;
        history.tangential_displacement += TAU * v_t;
        history.scalar = history.scalar.max(pair.overlap);
        let f_t = -K_T * history.tangential_displacement;
        let arm = -pair.r_i * n;
        PairForce::central(normal + f_t).with_torques(arm.cross(f_t), arm.cross(f_t))
    }
    fn stiffness(&self, r_i: f64, r_j: f64, overlap: f64) -> f64 {
        self.0.stiffness(r_i, r_j, overlap)
    }
    fn overlap_at_force(&self, r_i: f64, r_j: f64, force: f64) -> f64 {
        self.0.overlap_at_force(r_i, r_j, force)
    }
    fn tangential(&self) -> bool {
        true
    }
}

/// The per-pair histories of a tangential law survive the restart, and with them the
/// trajectory; velocity Verlet with a crosswise initial velocity gives tangential motion.
#[test]
fn tangential_histories_restart_bit_for_bit() {
    let build = || {
        let pos = line_of_spheres(4, 0.2 * R);
        let vel: Vec<DVec3> = (0..4)
            .map(|k| DVec3::new(if k % 2 == 0 { 1e-3 } else { -1e-3 }, 0.0, 0.0))
            .collect();
        System::builder()
            .magnetic_particles(&pos, R, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::new(0.0, 0.0, 0.2))
            .field_method(FieldMethod::Direct)
            .dipoles(DipoleForce::new())
            .contacts(Sticky(Hertz::new(Y_SOFT, NU).unwrap()))
            .drag(Stokes::new(ETA).unwrap())
            .integrator(VelocityVerlet::new())
            .initial_velocities(&vel)
            .run_parameters(fine_skin())
            .build()
            .expect("valid scene")
    };
    let dt = build().time_step().expect("bounded").recommended();
    let c = restart_matches(build, |_| {}, 300, dt, 0);
    let h = &c.checkpoint.contact_histories;
    assert!(!h.is_empty(), "no pair carries a history at the checkpoint");
    assert!(h
        .iter()
        .any(|p| p.tangential_displacement != DVec3::ZERO && p.scalar > 0.0));
    assert!(c
        .checkpoint
        .contact_torques
        .iter()
        .any(|t| *t != DVec3::ZERO));
}

/// Rotation restarts bit for bit: the shipped Hertz-Mindlin law with friction and damping
/// between magnetic spheres that collide obliquely with spin (velocity Verlet, drag torque
/// in a Couette flow), and the same scene overdamped. At the checkpoint the spheres turn,
/// carry torques and nonzero springs, so the angular velocities, the torques (Verlet's
/// next half kick of the spin) and the time of the last spring update must all be saved.
#[test]
fn rotating_frictional_contacts_restart_bit_for_bit() {
    use mrfluid::HertzMindlin;
    for overdamped in [false, true] {
        let build = || {
            let pos = line_of_spheres(4, 0.2 * R);
            let vel: Vec<DVec3> = (0..4)
                .map(|k| DVec3::new(if k % 2 == 0 { 1e-3 } else { -1e-3 }, 2e-4, 0.0))
                .collect();
            let flow = FluidVelocity::Couette {
                z_lo: -2.0 * R,
                v_lo: DVec3::ZERO,
                z_hi: 10.0 * R,
                v_hi: DVec3::new(2e-3, 0.0, 0.0),
            };
            let b = System::builder()
                .magnetic_particles(&pos, R, iron())
                .fluid_volume(1e-15)
                .applied_field(DVec3::new(0.0, 0.0, 0.2))
                .field_method(FieldMethod::Direct)
                .dipoles(DipoleForce::new())
                .contacts(
                    HertzMindlin::new(Y_SOFT, NU, 0.3)
                        .unwrap()
                        .with_restitution(0.6)
                        .unwrap(),
                )
                .drag(Stokes::new(ETA).unwrap().with_flow(flow).unwrap())
                .run_parameters(fine_skin());
            if overdamped {
                b.integrator(Overdamped::new())
                    .build()
                    .expect("valid scene")
            } else {
                b.integrator(VelocityVerlet::new())
                    .initial_velocities(&vel)
                    .build()
                    .expect("valid scene")
            }
        };
        let dt = build().time_step().expect("bounded").recommended();
        let c = restart_matches(build, |_| {}, 200, dt, 3);
        let cp = &c.checkpoint;
        assert!(c.contacts_at_save > 0, "no contact at the checkpoint");
        assert!(cp
            .contact_histories
            .iter()
            .any(|p| p.tangential_displacement != DVec3::ZERO));
        assert!(cp.angular_velocities.iter().any(|w| w.length() > 0.0));
        assert!(cp.torques.iter().any(|t| t.length() > 0.0));
        assert!(cp.contact_time.is_some());
    }
}

/// `n` spheres of `radius` \[m\] on the z axis, 3 R apart.
fn spaced(n: usize) -> Vec<DVec3> {
    (0..n)
        .map(|k| DVec3::new(0.0, 0.0, 3.0 * R * k as f64))
        .collect()
}

fn small_scene(radius: f64, n: usize) -> System {
    System::builder()
        .magnetic_particles(&spaced(n), radius, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .field_method(FieldMethod::Direct)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .expect("valid scene")
}

/// A checkpoint of another scene is refused with the differing field and both values, a
/// damaged one with the field; the system is exactly as before (its own checkpoint, which
/// holds every saved bit, is unchanged).
#[test]
fn mismatched_or_damaged_checkpoints_are_refused_and_change_nothing() {
    let mut saved = small_scene(R, 4);
    saved.run(5, 1e-8, |_| {}).unwrap();
    let cp = saved.checkpoint();

    let mut other = small_scene(R, 4);
    other.run(2, 1e-8, |_| {}).unwrap();

    // different radii
    let mut wider = small_scene(1.01 * R, 4);
    let wider_before = format!("{:?}", wider.checkpoint());
    match wider.restore(&cp) {
        Err(RestoreError::Mismatch {
            field,
            checkpoint,
            system,
        }) => {
            assert_eq!(field, "radii [m]");
            assert!(checkpoint.starts_with("5e-7"), "{checkpoint}");
            assert!(system.starts_with("5.04999"), "{system}");
        }
        other => panic!("expected a radii mismatch, got {other:?}"),
    }
    assert_eq!(format!("{:?}", wider.checkpoint()), wider_before);

    // different particle count
    let mut more = small_scene(R, 5);
    let err = more.restore(&cp).unwrap_err();
    assert!(
        matches!(&err, RestoreError::Mismatch { field: "n_particles", checkpoint, system }
            if checkpoint == "4" && system == "5"),
        "{err:?}"
    );
    assert!(err.to_string().contains("builder code"), "{err}");

    // different box, integrator, run parameters
    let mut in_box = System::builder()
        .magnetic_particles(&spaced(4), R, iron())
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .field_method(FieldMethod::Direct)
        .sim_box(SimBox::slab(2e-5, 2e-5, -2e-6, 1e-5).unwrap())
        .magnetic_boundary(MagneticBoundary::Open)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    assert!(matches!(
        in_box.restore(&cp),
        Err(RestoreError::Mismatch {
            field: "sim_box",
            ..
        })
    ));
    let mut verlet = System::builder()
        .magnetic_particles(&spaced(4), R, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .field_method(FieldMethod::Direct)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(VelocityVerlet::new())
        .build()
        .unwrap();
    assert!(matches!(
        verlet.restore(&cp),
        Err(RestoreError::Mismatch {
            field: "integrator",
            ..
        })
    ));
    // a changed drag law (set_drag in the saved run, not repeated)
    other.set_drag(Stokes::new(2.0 * ETA).unwrap()).unwrap();
    let before_drag = format!("{:?}", other.checkpoint());
    assert!(matches!(
        other.restore(&cp),
        Err(RestoreError::Mismatch {
            field: "drag_coefficients [kg/s]",
            ..
        })
    ));
    assert_eq!(format!("{:?}", other.checkpoint()), before_drag);
    other.set_drag(Stokes::new(ETA).unwrap()).unwrap();
    let before = format!("{:?}", other.checkpoint());
    let unchanged = |sys: &System| assert_eq!(format!("{:?}", sys.checkpoint()), before);
    unchanged(&other);

    // damaged: a moment missing, a non-finite velocity, an unsorted history list
    let mut short = cp.clone();
    short.moments.pop();
    assert_eq!(
        other.restore(&short),
        Err(RestoreError::Length {
            field: "moments",
            found: 3,
            expected: 4
        })
    );
    unchanged(&other);
    let mut nan = cp.clone();
    nan.velocities[2].y = f64::NAN;
    assert!(matches!(
        other.restore(&nan),
        Err(RestoreError::Invalid {
            field: "velocities",
            index: 2,
            ..
        })
    ));
    unchanged(&other);

    // and the good one restores
    other.restore(&cp).unwrap();
    assert_eq!(format!("{:?}", other.checkpoint()), format!("{cp:?}"));
}

#[cfg(feature = "serde")]
mod json {
    use super::*;
    use mrfluid::CheckpointError;

    fn document(sys: &System) -> String {
        let mut out = Vec::new();
        sys.checkpoint().write_json(&mut out).unwrap();
        String::from_utf8(out).unwrap()
    }

    /// The header is checked before the body: another format, a newer version and a
    /// missing version are typed errors; a damaged body is a JSON error.
    #[test]
    fn other_formats_and_newer_versions_are_rejected() {
        let sys = small_scene(R, 3);
        let text = document(&sys);
        assert!(text.starts_with(r#"{"format":"mrfluid-checkpoint","version":2,"#));
        let wrong = text.replacen("mrfluid-checkpoint", "mrfluid-frame", 1);
        match Checkpoint::read_json(wrong.as_bytes()) {
            Err(CheckpointError::WrongFormat { found }) => assert_eq!(found, "mrfluid-frame"),
            other => panic!("{other:?}"),
        }
        let newer = text.replacen(r#""version":2"#, r#""version":3"#, 1);
        let err = Checkpoint::read_json(newer.as_bytes()).unwrap_err();
        assert!(
            matches!(
                err,
                CheckpointError::UnsupportedVersion {
                    found: 3,
                    supported: 2
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("newer mrfluid"), "{err}");
        let missing = text.replacen(r#""version":2,"#, "", 1);
        assert!(matches!(
            Checkpoint::read_json(missing.as_bytes()),
            Err(CheckpointError::UnsupportedVersion { found: 0, .. })
        ));
        let no_format = r#"{"version":1}"#;
        assert!(matches!(
            Checkpoint::read_json(no_format.as_bytes()),
            Err(CheckpointError::WrongFormat { .. })
        ));
        let cut = &text[..text.len() / 2];
        assert!(matches!(
            Checkpoint::read_json(cut.as_bytes()),
            Err(CheckpointError::Json(_))
        ));
        let no_body = r#"{"format":"mrfluid-checkpoint","version":1}"#;
        assert!(matches!(
            Checkpoint::read_json(no_body.as_bytes()),
            Err(CheckpointError::Json(_))
        ));
    }

    /// An open box without magnetic particles has an unbounded fluid volume (infinite,
    /// which JSON cannot write): its checkpoint still writes, reads back and restores.
    #[test]
    fn a_system_with_an_unbounded_volume_round_trips() {
        let build = || {
            System::builder()
                .non_magnetic_particles(&[DVec3::ZERO, DVec3::new(0.0, 0.0, 3.0 * R)], R)
                .build()
                .unwrap()
        };
        let sys = build();
        assert_eq!(sys.fluid_volume(), f64::INFINITY);
        let text = document(&sys);
        let back = Checkpoint::read_json(text.as_bytes()).unwrap();
        let mut other = build();
        other.restore(&back).unwrap();
        assert_eq!(
            format!("{:?}", other.checkpoint()),
            format!("{:?}", sys.checkpoint())
        );
    }

    /// f64 values that a naive decimal round trip loses: the smallest subnormal, a
    /// subnormal with a full mantissa, the smallest normal, negative zero, the largest
    /// finite value, 0.1 + 0.2, a value one ulp above 1, and large and small exponents.
    /// Every bit must come back.
    #[test]
    fn f64_edge_values_round_trip_exactly() {
        let values = [
            f64::from_bits(1),
            f64::from_bits(0x000F_FFFF_FFFF_FFFF),
            f64::MIN_POSITIVE,
            -0.0,
            f64::MAX,
            -f64::MAX,
            0.1 + 0.2,
            1.0 + f64::EPSILON,
            1.234_567_890_123_456_7e300,
            -9.876_543_210_987_654e-300,
            std::f64::consts::PI * 1e-7,
            5e-324 * 3.0,
        ];
        let mut cp = small_scene(R, 4).checkpoint();
        for (k, chunk) in values.chunks(3).enumerate() {
            cp.positions[k] = DVec3::new(chunk[0], chunk[1], chunk[2]);
        }
        cp.time = -0.0;
        cp.applied_field = DVec3::new(f64::from_bits(1), -0.0, f64::MAX);
        let mut file = Vec::new();
        cp.write_json(&mut file).unwrap();
        let back = Checkpoint::read_json(&file[..]).unwrap();
        let bits = |v: &[DVec3]| -> Vec<u64> {
            v.iter()
                .flat_map(|x| x.to_array().map(f64::to_bits))
                .collect()
        };
        assert_eq!(bits(&back.positions), bits(&cp.positions));
        assert_eq!(back.time.to_bits(), (-0.0f64).to_bits());
        assert_eq!(bits(&[back.applied_field]), bits(&[cp.applied_field]));
        assert_eq!(back, cp);
    }
}

/// A frame of a system with walls, moments, velocities and forces, written and read back:
/// every number bit for bit, the labels, the time and the box; the magnetic positions it
/// gives build a system whose positions equal the written ones.
#[test]
fn read_xyz_reads_back_what_write_xyz_wrote() {
    let (lx, ly, gap, r_wall) = (6e-6, 6e-6, 5e-6, 0.5e-6);
    let pos = mrfluid::scene::random_suspension(0.15, R, lx, ly, r_wall, gap - r_wall, 11)
        .expect("valid scene");
    let sim_box = SimBox::slab(lx, ly, 0.0, gap).unwrap();
    let build = |p: &[DVec3]| {
        System::builder()
            .magnetic_particles(p, R, iron())
            .applied_field(DVec3::new(0.0, 0.0, 0.42))
            .sim_box(sim_box)
            .walls(2.0 * r_wall, r_wall)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(Stokes::new(ETA).unwrap())
            .build()
            .unwrap()
    };
    let mut sys = build(&pos);
    sys.run(3, 1e-8, |_| {}).unwrap();
    let mut text = Vec::new();
    write_xyz(&mut text, &sys.frame()).unwrap();
    let frame = read_xyz(&text[..]).unwrap();
    let bits = |v: &[DVec3]| -> Vec<u64> {
        v.iter()
            .flat_map(|x| x.to_array().map(f64::to_bits))
            .collect()
    };
    let n = sys.len();
    assert_eq!(frame.len(), n);
    assert_eq!(bits(&frame.positions), bits(sys.positions()));
    let radii: Vec<u64> = sys.radii().iter().map(|r| r.to_bits()).collect();
    let read_radii: Vec<u64> = frame
        .radii
        .as_ref()
        .unwrap()
        .iter()
        .map(|r| r.to_bits())
        .collect();
    assert_eq!(read_radii, radii);
    let mut moments = sys.moments().to_vec();
    moments.resize(n, DVec3::ZERO); // non-magnetic particles are written with zero moments
    assert_eq!(bits(frame.moments.as_ref().unwrap()), bits(&moments));
    assert_eq!(
        bits(frame.velocities.as_ref().unwrap()),
        bits(sys.velocities())
    );
    assert_eq!(bits(frame.forces.as_ref().unwrap()), bits(sys.forces()));
    assert_eq!(frame.time.map(f64::to_bits), Some(sys.time().to_bits()));
    assert_eq!(frame.sim_box, sim_box);
    let magnetic = frame.positions_of("M");
    assert_eq!(magnetic.len(), sys.n_magnetic());
    assert_eq!(frame.positions_of("W").len(), n - sys.n_mobile());
    // as initial positions of a new system
    let again = build(&magnetic);
    assert_eq!(
        bits(&again.positions()[..sys.n_magnetic()]),
        bits(&sys.positions()[..sys.n_magnetic()])
    );
}

/// An open-box frame has no lattice and reads back as an open box; a second frame on the
/// same reader is the next frame.
#[test]
fn read_xyz_reads_consecutive_frames_of_an_open_box() {
    let pos = [
        DVec3::new(1.5e-6, -2.0e-7, 0.0),
        DVec3::new(-0.0, 1e-300, 3e-6),
    ];
    let radii = [0.5e-6, 0.25e-6];
    let mut text = Vec::new();
    let frame = mrfluid::Frame::new(&pos, &radii).with_time(2.5e-3);
    write_xyz(&mut text, &frame).unwrap();
    write_xyz(&mut text, &frame.with_time(5e-3)).unwrap();
    let mut reader = &text[..];
    let first = read_xyz(&mut reader).unwrap();
    let second = read_xyz(&mut reader).unwrap();
    assert_eq!(first.sim_box, SimBox::OPEN);
    assert_eq!(first.positions[1].x.to_bits(), (-0.0f64).to_bits());
    assert_eq!(first.time, Some(2.5e-3));
    assert_eq!(second.time, Some(5e-3));
    assert_eq!(second.positions, pos);
    assert_eq!(first.species, ["N", "N"]);
}

/// Malformed input is a typed error carrying the line number (counted from 1).
#[test]
fn malformed_xyz_is_rejected_with_the_line_number() {
    let good = "2\nProperties=species:S:1:pos:R:3:radius:R:1 Time=0e0\n\
                M 0e0 0e0 0e0 5e-7\nN 1e-6 0e0 0e0 5e-7\n";
    assert!(read_xyz(good.as_bytes()).is_ok());
    type Check = fn(&ReadError) -> bool;
    let cases: [(&str, Check); 8] = [
        ("two\nProperties=pos:R:3\n", |e| {
            matches!(e, ReadError::BadCount { line: 1, .. })
        }),
        ("1\nTime=0\n0 0 0\n", |e| {
            matches!(e, ReadError::BadHeader { line: 2, .. })
        }),
        ("1\nProperties=species:S:1:radius:R:1\nM 1\n", |e| {
            matches!(e, ReadError::BadHeader { line: 2, .. })
        }),
        ("1\nProperties=pos:R:3 pbc=\"T F F\"\n0 0 0\n", |e| {
            matches!(e, ReadError::BadHeader { line: 2, .. })
        }),
        (
            "2\nProperties=species:S:1:pos:R:3:radius:R:1\nM 0 0 0 5e-7\nN 1e-6 0x0 0 5e-7\n",
            |e| matches!(e, ReadError::BadNumber { line: 4, field: 3, text } if text == "0x0"),
        ),
        (
            "2\nProperties=species:S:1:pos:R:3:radius:R:1\nM 0 0 0 5e-7\nN 1e-6 0 0\n",
            |e| {
                matches!(
                    e,
                    ReadError::FieldCount {
                        line: 4,
                        expected: 5,
                        found: 4
                    }
                )
            },
        ),
        (
            "3\nProperties=species:S:1:pos:R:3\nM 0 0 0\nM 1 0 0\n",
            |e| {
                matches!(
                    e,
                    ReadError::Truncated {
                        line: 4,
                        expected: 3,
                        found: 2
                    }
                )
            },
        ),
        ("", |e| matches!(e, ReadError::Truncated { line: 0, .. })),
    ];
    for (text, expected) in cases {
        let err = read_xyz(text.as_bytes()).expect_err(text);
        assert!(expected(&err), "{text:?}: {err:?}");
        assert!(!err.to_string().is_empty());
    }
    let err = read_xyz(cases[4].0.as_bytes()).unwrap_err();
    assert!(err.to_string().starts_with("line 4, field 3"), "{err}");
}
