//! Bad and degenerate input: typed errors from the builder, the solvers and the
//! observables, and exact zeros (never NaN) for empty systems, zero fields and zero local
//! fields.

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::{
    Anderson, BuildError, DipoleForce, DirectSum, FieldOperator, ParameterError, Picard,
    StopReason, SweepError, System,
};

fn pair(d: f64) -> [DVec3; 2] {
    [
        DVec3::new(0.0, 0.0, -0.5 * d),
        DVec3::new(0.0, 0.0, 0.5 * d),
    ]
}

#[test]
fn overlapping_magnetic_particles_are_rejected_naming_the_pair() {
    // Particles 1 and 3 overlap by 10 % of the radius; the others are far apart.
    let pos = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(10.0 * A, 0.0, 0.0),
        DVec3::new(0.0, 10.0 * A, 0.0),
        DVec3::new(10.0 * A, 1.9 * A, 0.0),
    ];
    let err = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .build()
        .unwrap_err();
    match err {
        BuildError::Overlap {
            i,
            j,
            distance,
            contact,
            allowed,
        } => {
            assert_eq!((i, j), (1, 3));
            assert!(rel(distance, 1.9 * A) < 1e-12);
            assert!(rel(contact, 2.0 * A) < 1e-15);
            assert_eq!(allowed, 0.0);
        }
        other => panic!("{other:?}"),
    }
    // Across species: indices follow the build order (species 0 first).
    let err = System::builder()
        .magnetic_particles(&[DVec3::ZERO, DVec3::new(5.0 * A, 0.0, 0.0)], A, iron())
        .fluid_volume(1e-15)
        .magnetic_particles(&[DVec3::new(5.0 * A, 1.2 * A, 0.0)], 0.3e-6, iron())
        .build()
        .unwrap_err();
    assert!(
        matches!(err, BuildError::Overlap { i: 1, j: 2, .. }),
        "{err:?}"
    );
    // The message tells the user what to do.
    assert!(err.to_string().contains("allow_overlap"));
}

#[test]
fn overlap_across_a_periodic_face_is_rejected_naming_the_pair() {
    // In a periodic cell 20 a wide, particle 0 at x = 0.05 a and particle 2 at x = 19.0 a
    // are 1.05 a apart through the face x = 0 (minimum image), though 18.95 a apart in the
    // plain coordinates; particle 1 is far from both.
    let l = 20.0 * A;
    let pos = [
        DVec3::new(0.05 * A, 5.0 * A, 5.0 * A),
        DVec3::new(10.0 * A, 5.0 * A, 5.0 * A),
        DVec3::new(19.0 * A, 5.0 * A, 5.0 * A),
    ];
    let err = System::builder()
        .magnetic_particles(&pos, A, iron())
        .sim_box(mrfluid::SimBox::slab(l, l, 0.0, l).unwrap())
        .build()
        .unwrap_err();
    match err {
        BuildError::Overlap { i, j, distance, .. } => {
            assert_eq!((i, j), (0, 2));
            // 1.05 a to rounding of the coordinates (a few ulp of 20 a).
            assert!(rel(distance, 1.05 * A) < 1e-12, "{distance:e}");
        }
        other => panic!("{other:?}"),
    }
    // The same three particles in an open box are far apart: the build succeeds.
    assert!(System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .build()
        .is_ok());
}

#[test]
fn coincident_particles_are_always_rejected() {
    let pos = [DVec3::new(1e-6, 2e-6, 3e-6), DVec3::new(1e-6, 2e-6, 3e-6)];
    for allow in [0.0, 0.5, 0.99] {
        let err = System::builder()
            .magnetic_particles(&pos, A, iron())
            .fluid_volume(1e-15)
            .allow_overlap(allow)
            .build()
            .unwrap_err();
        assert!(
            matches!(err, BuildError::Overlap { i: 0, j: 1, distance, .. } if distance == 0.0),
            "{err:?}"
        );
    }
}

#[test]
fn touching_is_fine_and_allow_overlap_accepts_small_overlaps() {
    // Exactly touching (up to the rounding of the coordinates).
    assert!(System::builder()
        .magnetic_particles(&pair(2.0 * A), A, iron())
        .fluid_volume(1e-15)
        .build()
        .is_ok());
    // Touching chains and lattices from the generators too.
    assert!(System::builder()
        .magnetic_particles(&bct_bundle(3, 3, 4, A), A, iron())
        .fluid_volume(1e-15)
        .magnetic_particles(&[DVec3::new(0.0, 0.0, 100.0 * A)], A, iron())
        .build()
        .is_ok());
    // A 2 % overlap: rejected by default, accepted with allow_overlap(0.05).
    let p = pair(1.98 * A);
    let err = System::builder()
        .magnetic_particles(&p, A, iron())
        .fluid_volume(1e-15)
        .build()
        .unwrap_err();
    assert!(matches!(err, BuildError::Overlap { i: 0, j: 1, .. }));
    let mut sys = System::builder()
        .magnetic_particles(&p, A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .allow_overlap(0.05)
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    assert!(sys.moments().iter().all(|m| m.is_finite() && m.z > 0.0));
    // ...but not a 6 % overlap.
    let err = System::builder()
        .magnetic_particles(&pair(1.94 * A), A, iron())
        .fluid_volume(1e-15)
        .allow_overlap(0.05)
        .build()
        .unwrap_err();
    assert!(matches!(err, BuildError::Overlap { allowed, .. } if allowed == 0.05));
    // Non-magnetic particles may overlap anything (walls are dense ensembles).
    assert!(System::builder()
        .magnetic_particles(&[DVec3::ZERO], A, iron())
        .fluid_volume(1e-15)
        .non_magnetic_particles(&[DVec3::new(A, 0.0, 0.0), DVec3::new(1.5 * A, 0.0, 0.0)], A)
        .build()
        .is_ok());
}

#[test]
fn invalid_overlap_fractions_are_parameter_errors() {
    for f in [-0.1, 1.0, f64::NAN, f64::INFINITY] {
        let err = System::builder()
            .magnetic_particles(&pair(3.0 * A), A, iron())
            .fluid_volume(1e-15)
            .allow_overlap(f)
            .build()
            .unwrap_err();
        assert!(
            matches!(
                err,
                BuildError::Parameter(ParameterError::OutOfRange { .. })
            ),
            "{f}: {err:?}"
        );
    }
}

#[test]
fn non_finite_inputs_give_typed_errors() {
    // Positions: the index is the build index (magnetic first, then non-magnetic).
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let err = System::builder()
            .magnetic_particles(&[DVec3::ZERO, DVec3::new(0.0, bad, 0.0)], A, iron())
            .fluid_volume(1e-15)
            .build()
            .unwrap_err();
        assert!(
            matches!(err, BuildError::NonFinitePosition { index: 1, .. }),
            "{err:?}"
        );
        let err = System::builder()
            .magnetic_particles(&[DVec3::ZERO], A, iron())
            .fluid_volume(1e-15)
            .non_magnetic_particles(
                &[DVec3::new(5.0 * A, 0.0, 0.0), DVec3::new(bad, 0.0, 0.0)],
                A,
            )
            .build()
            .unwrap_err();
        assert!(
            matches!(err, BuildError::NonFinitePosition { index: 2, .. }),
            "{err:?}"
        );
    }
    // Radii: magnetic and non-magnetic.
    for r in [0.0, -A, f64::NAN, f64::INFINITY] {
        let err = System::builder()
            .magnetic_particles(&[DVec3::ZERO], r, iron())
            .fluid_volume(1e-15)
            .build()
            .unwrap_err();
        assert!(
            matches!(
                err,
                BuildError::Parameter(ParameterError::NotPositive { .. })
            ),
            "{r}: {err:?}"
        );
        let err = System::builder()
            .non_magnetic_particles(&[DVec3::ZERO], r)
            .build()
            .unwrap_err();
        assert!(matches!(
            err,
            BuildError::Parameter(ParameterError::NotPositive { .. })
        ));
    }
    // Applied field at build time and later.
    for bad in [f64::NAN, f64::INFINITY] {
        let err = System::builder()
            .magnetic_particles(&[DVec3::ZERO], A, iron())
            .fluid_volume(1e-15)
            .applied_field(DVec3::new(0.0, bad, 0.1))
            .build()
            .unwrap_err();
        assert!(
            matches!(err, BuildError::Parameter(ParameterError::NotFinite { .. })),
            "{err:?}"
        );
    }
    let mut sys = System::builder()
        .magnetic_particles(&pair(2.0 * A), A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    let before = sys.moments().to_vec();
    let err = sys
        .set_applied_field(DVec3::new(f64::NAN, 0.0, 0.0))
        .unwrap_err();
    assert!(matches!(err, ParameterError::NotFinite { .. }));
    // Nothing changed: same field, still solved, same moments.
    assert_eq!(sys.applied_field(), DVec3::new(0.0, 0.0, 0.14));
    assert!(sys.is_solved());
    assert_eq!(sys.moments(), &before[..]);
    // Fluid volume.
    for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = System::builder()
            .magnetic_particles(&[DVec3::ZERO], A, iron())
            .fluid_volume(v)
            .build()
            .unwrap_err();
        assert!(matches!(
            err,
            BuildError::Parameter(ParameterError::NotPositive { .. })
        ));
    }
}

#[test]
fn solver_settings_are_validated() {
    for eps in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Picard::new(eps, 10),
            Err(ParameterError::NotPositive { .. })
        ));
    }
    assert!(Picard::new(1e-3, 0).is_err());
    for tol in [0.0, 1.0, -1e-8, f64::NAN] {
        assert!(matches!(
            Anderson::new(tol, 10, 10),
            Err(ParameterError::OutOfRange { .. })
        ));
    }
    assert!(Anderson::new(1e-8, 0, 10).is_err());
    assert!(Anderson::new(1e-8, 10, 0).is_err());
    for mix in [0.0, 1.5, f64::NAN] {
        assert!(Anderson::default().with_mixing(mix).is_err());
    }
    assert!(Anderson::default().with_mixing(0.5).is_ok());
}

#[test]
fn observable_arguments_are_validated() {
    let mut sys = System::builder()
        .magnetic_particles(&pair(2.0 * A), A, iron())
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    let d = [1e-3, 2e-3];
    assert!(matches!(
        sys.far_field_fit(DVec3::ZERO, DVec3::Z, &d[..1]),
        Err(ParameterError::Malformed { .. })
    ));
    for dir in [DVec3::ZERO, DVec3::new(f64::NAN, 0.0, 1.0)] {
        assert!(matches!(
            sys.far_field_fit(DVec3::ZERO, dir, &d),
            Err(ParameterError::Malformed { .. })
        ));
    }
    for z in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            sys.far_field_fit(DVec3::ZERO, DVec3::Z, &[1e-3, z]),
            Err(ParameterError::NotPositive { .. })
        ));
    }
    let mut out = [DVec3::ZERO; 1];
    assert!(sys.fields_at(&[DVec3::X, DVec3::Y], &mut out).is_err());
    assert!(matches!(
        sys.magnetization_curve(DVec3::ZERO, &[0.1]),
        Err(SweepError::Parameter(ParameterError::Malformed { .. }))
    ));
    assert!(matches!(
        sys.magnetization_curve(DVec3::Z, &[0.1, f64::NAN]),
        Err(SweepError::Parameter(ParameterError::NotFinite { .. }))
    ));
}

#[test]
fn an_empty_system_has_exactly_zero_everything() {
    let mut sys = System::builder()
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .dipoles(DipoleForce::new())
        .build()
        .unwrap();
    assert!(sys.is_empty());
    let report = sys.solve_moments().unwrap();
    assert_eq!(report.stop, StopReason::Trivial);
    assert_eq!(report.field_evaluations, 0);
    assert_eq!(sys.total_moment(), DVec3::ZERO);
    assert_eq!(sys.magnetization(), DVec3::ZERO);
    assert_eq!(sys.scaled_magnetization(), 0.0);
    assert_eq!(sys.differential_permeability().unwrap(), 1.0);
    assert_eq!(sys.low_field_susceptibility().unwrap(), 0.0);
    assert_eq!(sys.field_at(DVec3::X), DVec3::new(0.0, 0.0, 0.14));
    assert!(sys.forces().is_empty());
    assert_eq!(sys.potential_energy(), 0.0);
    // Only non-magnetic particles: the same, and their forces are zero.
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::ZERO, DVec3::X], A)
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .dipoles(DipoleForce::new())
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    assert_eq!(sys.n_magnetic(), 0);
    assert_eq!(sys.forces(), &[DVec3::ZERO; 2]);
    assert_eq!(sys.scaled_magnetization(), 0.0);
}

#[test]
fn zero_applied_field_gives_exactly_zero_moments() {
    let pos = bct_bundle(3, 3, 4, A);
    let mut sys = System::builder()
        .magnetic_particles(&pos, A, material(Law::Tanh, 100.0))
        .fluid_volume(1e-15)
        .dipoles(DipoleForce::new())
        .build()
        .unwrap();
    let report = sys.solve_moments().unwrap();
    assert_eq!(report.stop, StopReason::Trivial);
    assert!(sys.moments().iter().all(|m| *m == DVec3::ZERO));
    assert!(sys.forces().iter().all(|f| *f == DVec3::ZERO));
    assert_eq!(sys.local_field(0), DVec3::ZERO);
    assert_eq!(sys.potential_energy(), 0.0);
    assert_eq!(sys.scaled_magnetization(), 0.0);
    // At zero field mu_r,dif is 1 + chi_MRF (Eq. 29), finite.
    let mu = sys.differential_permeability().unwrap();
    let chi = sys.low_field_susceptibility().unwrap();
    assert!(mu.is_finite() && rel(mu - 1.0, chi) < 1e-12, "{mu} {chi}");
}

#[test]
fn switching_the_field_off_after_a_solve_gives_exactly_zero_moments() {
    // From a magnetized (warm) state, the zero-field solution is still exactly zero (the
    // laws are anhysteretic). Before the fix in solver::solve, Anderson stagnated here (the
    // relative residual |G(x) - x| / |G(x)| stays O(1) as x -> 0) and Picard "converged"
    // onto ~1e-22 moments; the default solver failed on a plain 20-sphere chain.
    for pos in [chain(20, 2.0 * A, DVec3::Z), bct_bundle(4, 4, 8, A)] {
        for solver in [
            mrfluid::SelfConsistentSolver::from(Anderson::default()),
            Picard::default().into(),
        ] {
            let mut sys = System::builder()
                .magnetic_particles(&pos, A, iron())
                .fluid_volume(1e-15)
                .applied_field(DVec3::new(0.0, 0.0, 0.14))
                .solver(solver)
                .build()
                .unwrap();
            sys.solve_moments().unwrap();
            sys.set_applied_field(DVec3::ZERO).unwrap();
            let report = sys.solve_moments().unwrap();
            assert_eq!(report.stop, StopReason::Trivial);
            assert!(sys.moments().iter().all(|m| *m == DVec3::ZERO));
        }
    }
    // A sweep through zero works too and gives M = 0 there.
    let mut sys = System::builder()
        .magnetic_particles(&chain(10, 2.0 * A, DVec3::Z), A, iron())
        .fluid_volume(1e-15)
        .build()
        .unwrap();
    let rows = sys
        .magnetization_curve(DVec3::Z, &[0.2, 0.0, -0.2])
        .unwrap();
    assert_eq!(rows[1].magnetization, 0.0);
    // Odd response: M(-B) = -M(B) (the law is odd; rounding only).
    assert!(rel(-rows[2].magnetization, rows[0].magnetization) < 1e-12);
}

/// A field operator that, on top of the direct sum, cancels the applied field exactly at
/// particle 0: a stand-in for a geometry where the dipolar field at one particle cancels
/// the applied field (hard to hit exactly with real geometry in floating point).
#[derive(Debug)]
struct CancelAtZero {
    b_applied: DVec3,
    inner: DirectSum,
}

impl FieldOperator for CancelAtZero {
    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
        self.inner.fields(positions, moments, fields);
        fields[0] = -self.b_applied;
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
        fields[0] = -self.b_applied;
    }
    fn name(&self) -> &'static str {
        "cancel-at-zero"
    }
}

#[test]
fn a_particle_in_zero_local_field_has_zero_moment() {
    let b = DVec3::new(0.0, 0.0, 0.14);
    let pos = [
        DVec3::ZERO,
        DVec3::new(4.0 * A, 0.0, 0.0),
        DVec3::new(-4.0 * A, 0.0, 0.0),
    ];
    let build = |solver: mrfluid::SelfConsistentSolver| {
        System::builder()
            .magnetic_particles(&pos, A, iron())
            .fluid_volume(1e-15)
            .applied_field(b)
            .field_operator(CancelAtZero {
                b_applied: b,
                inner: DirectSum::new(),
            })
            .solver(solver)
            .build()
            .unwrap()
    };
    // Picard returns G(x): Eq. 10 at B_loc = 0 gives exactly zero.
    let mut sys = build(Picard::default().into());
    sys.solve_moments().unwrap();
    assert_eq!(sys.local_field(0), DVec3::ZERO);
    assert_eq!(sys.moments()[0], DVec3::ZERO);
    assert!(sys.moments()[1].z > 0.0 && sys.moments().iter().all(|m| m.is_finite()));
    // Anderson returns its extrapolated iterate x (consistent with the stored fields), whose
    // zero component is exact only up to the relative residual (1e-8 of the largest moment).
    let mut sys = build(Anderson::default().into());
    let report = sys.solve_moments().unwrap();
    let scale = sys.moments()[1].length();
    assert!(sys.moments()[0].length() <= report.residual * scale * 10.0);
    assert!(sys.moments().iter().all(|m| m.is_finite()));
    // The tangent problem at a zero local field falls back to the linear response: finite.
    let mu = sys.differential_permeability().unwrap();
    assert!(mu.is_finite() && mu > 1.0);
}

#[test]
fn non_magnetic_particles_never_change_the_moments() {
    let mut rng = Rng::new(31);
    let pos = random_spheres(40, A, cube_side(40, A, 0.2), &mut rng);
    // A wall of non-magnetic spheres right next to (and overlapping) the cluster.
    let wall: Vec<DVec3> = (0..100)
        .map(|k| DVec3::new((k % 10) as f64 * A, (k / 10) as f64 * A, 0.0))
        .collect();
    let b = DVec3::new(0.1, 0.0, 0.3);
    let mut with = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .non_magnetic_particles(&wall, 0.7 * A)
        .applied_field(b)
        .build()
        .unwrap();
    let mut without = System::builder()
        .magnetic_particles(&pos, A, iron())
        .fluid_volume(1e-15)
        .applied_field(b)
        .build()
        .unwrap();
    let r1 = with.solve_moments().unwrap();
    let r2 = without.solve_moments().unwrap();
    // Bitwise identical: the non-magnetic particles never enter the magnetic sums.
    assert_eq!(with.moments(), without.moments());
    assert_eq!(r1, r2);
    assert_eq!(with.total_moment(), without.total_moment());
    assert_eq!(
        with.differential_permeability().unwrap(),
        without.differential_permeability().unwrap()
    );
}

#[test]
fn a_suspension_that_overlaps_the_wall_spheres_is_rejected_naming_both() {
    // The trap of a first day: `random_suspension` keeps centres at least R from z_lo and
    // z_hi, while `SystemBuilder::walls` centres its wall spheres on those very planes, so
    // filling [z_lo, z_hi] puts spheres into the walls. The build must say so, naming the
    // particle and the wall sphere, and the suggested fix (fill [z_lo + R_w, z_hi - R_w])
    // must build.
    let (lx, ly, z_lo, z_hi) = (8e-6, 8e-6, 0.0, 6e-6);
    let r_wall = A;
    let sim_box = mrfluid::geometry::SimBox::slab(lx, ly, z_lo, z_hi).unwrap();
    let pos = mrfluid::scene::random_suspension(0.2, A, lx, ly, z_lo, z_hi, 3).unwrap();
    let err = System::builder()
        .magnetic_particles(&pos, A, iron())
        .sim_box(sim_box)
        .walls(2.0 * r_wall, r_wall)
        .build()
        .unwrap_err();
    let BuildError::WallOverlap {
        particle,
        wall_particle,
        distance,
        contact,
        clearance,
        needed,
        ..
    } = err
    else {
        panic!("expected WallOverlap, got {err:?}");
    };
    assert!(
        particle < pos.len() && wall_particle >= pos.len(),
        "{err:?}"
    );
    // the reported numbers are the geometry's: contact = R + R_w, the particle's centre is
    // closer to its plane than R + R_w, and the distance is below the contact; `needed` is
    // R + R_w less the builder's touching tolerance (1e-9 of the radius: rounding of
    // touching coordinates)
    assert_eq!(contact, A + r_wall);
    assert!(distance < contact && clearance < needed, "{err:?}");
    assert!((needed - (A + r_wall)).abs() <= 1e-8 * A, "{err:?}");
    let plane = if err.to_string().contains("lower wall") {
        z_lo
    } else {
        z_hi
    };
    assert!(((pos[particle].z - plane).abs() - clearance).abs() < 1e-18);
    let msg = err.to_string();
    assert!(msg.contains(&particle.to_string()) && msg.contains(&wall_particle.to_string()));
    // the fix the message names
    let pos =
        mrfluid::scene::random_suspension(0.2, A, lx, ly, z_lo + r_wall, z_hi - r_wall, 3).unwrap();
    System::builder()
        .magnetic_particles(&pos, A, iron())
        .sim_box(sim_box)
        .walls(2.0 * r_wall, r_wall)
        .build()
        .expect("centres at least R + R_w from the planes fit the walls");
}

#[test]
fn a_particle_touching_a_wall_sphere_is_fine_and_allow_overlap_covers_wall_contacts() {
    // One magnetic sphere right above a wall sphere of the lower wall (`scene::wall_layer`
    // puts its sites at ((i + 1/2) s, (j + 1/2) s), here s = 2R).
    let (lx, ly) = (8e-6, 8e-6);
    let sim_box = mrfluid::geometry::SimBox::slab(lx, ly, 0.0, 6e-6).unwrap();
    let build = |z: f64, allow: f64| {
        System::builder()
            .magnetic_particles(&[DVec3::new(A, A, z)], A, iron())
            .sim_box(sim_box)
            .walls(2.0 * A, A)
            .allow_overlap(allow)
            .build()
    };
    // touching (centre 2R above the plane): accepted
    assert!(build(2.0 * A, 0.0).is_ok());
    // overlapping by 0.1 R: rejected by default, accepted with allow_overlap(0.2)
    assert!(matches!(
        build(1.9 * A, 0.0),
        Err(BuildError::WallOverlap { particle: 0, .. })
    ));
    assert!(build(1.9 * A, 0.2).is_ok());
}
