//! Chain formation (paper Secs. 2 and 5): a random suspension at phi = 0.1 between two
//! walls, overdamped dynamics with dipole forces (Eqs. 3-4, self-consistent moments of
//! Eqs. 7-10), Hertz contacts (Eq. 6) and Stokes drag (Eq. 5), in a field along z. The
//! particles form chains along the field: the fraction of particles with a contact bond
//! within 30 degrees of the field rises far above its value in the random configuration,
//! and so does the magnetization M_MRF (Eq. 25), because particles in chains along the
//! field magnetise each other (docs/reference.md section 2).
//!
//! Cost: about 4 s in release (N = 400 magnetic spheres and 2 x 289 wall spheres, 700
//! steps, 6.5 field evaluations per step with the predictor; the O(N^2) field sums
//! dominate).

mod dem_common;

use std::time::Instant;

use dem_common::{aligned_fraction, coaxial_dipole_force, iron, ETA, NU, R};
use mrfluid::glam::DVec3;
use mrfluid::integrate::{TimeStep, TimeStepScales};
use mrfluid::{DipoleForce, Hertz, Overdamped, SimBox, Stokes, System, MU0};

/// Applied field \[T\].
const B: f64 = 0.42;
/// Softened Young's modulus \[Pa\]: overlaps of a few percent of R under the dipole loads.
const Y: f64 = 3e7;
/// Volume fraction of the fluid between the walls.
const PHI: f64 = 0.1;
/// Bonds within this angle of the field count as aligned \[deg\].
const ANGLE: f64 = 30.0;
/// Centres closer than 2 R (1 + TOUCH) are bonded.
const TOUCH: f64 = 0.02;

#[test]
fn field_turns_a_random_suspension_into_chains() {
    let t0 = Instant::now();
    let (gap, r_wall) = (8e-6, 0.5e-6);
    let n_target = 400.0;
    let l = (n_target * dem_common::volume(R) / (PHI * gap)).sqrt();
    // particles fill [r_wall, gap - r_wall] so that they clear the wall spheres; scale the
    // generator's phi so that N V / (lx ly gap) = PHI
    let phi_gen = PHI * gap / (gap - 2.0 * r_wall);
    let pos =
        mrfluid::scene::random_suspension(phi_gen, R, l, l, r_wall, gap - r_wall, 2024).unwrap();
    let n = pos.len();
    let phi = n as f64 * dem_common::volume(R) / (l * l * gap);
    assert!((phi - PHI).abs() < 0.002, "phi = {phi}");

    let hertz = Hertz::new(Y, NU).unwrap();
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, B))
        .sim_box(SimBox::slab(l, l, 0.0, gap).unwrap())
        .walls(2.0 * r_wall, r_wall)
        .dipoles(DipoleForce::new())
        .contacts(hertz)
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();

    // The random configuration: structure and M_MRF with the field switched on.
    sys.solve_moments().unwrap();
    let m_random = sys.magnetization().z;
    let s_random = aligned_fraction(&sys, n, R, TOUCH, ANGLE);

    // Time step: the overdamped contact relaxation at the load of a touching pair with
    // moments 1.5 times the isolated sphere's (the builder's own estimate), recommended
    // step tau_c / 5.
    let m_iso = iron().magnetization(B / MU0) * dem_common::volume(R);
    let load = coaxial_dipole_force(1.5 * m_iso, 2.0 * R);
    let scales = TimeStepScales::new(R, 7874.0)
        .unwrap()
        .with_contacts(hertz)
        .with_viscosity(ETA)
        .unwrap()
        .with_force(load)
        .unwrap();
    let dt = TimeStep::estimate(&scales, &Overdamped::new())
        .unwrap()
        .recommended();

    let steps = 700;
    let mut evaluations = 0usize;
    let mut worst_overlap = 0.0f64;
    for _ in 0..steps {
        let report = sys.step(dt).unwrap();
        evaluations += report.field_evaluations;
        worst_overlap = worst_overlap.max(sys.contacts().max_relative_overlap);
    }
    let m_chains = sys.magnetization().z;
    let s_chains = aligned_fraction(&sys, n, R, TOUCH, ANGLE);
    let summary = sys.contacts();
    let (contacts, _) = (summary.count, summary.max_relative_overlap);
    eprintln!(
        "N = {n}, phi = {phi:.4}, dt = {dt:.3e} s, {steps} steps ({:.3e} s), \
         {:.2} field evaluations per step, {:.2} s",
        sys.time(),
        evaluations as f64 / steps as f64,
        t0.elapsed().as_secs_f64()
    );
    eprintln!(
        "aligned fraction {s_random:.3} -> {s_chains:.3}; M_MRF {m_random:.5e} -> \
         {m_chains:.5e} A/m (x{:.4}); {contacts} contacts, largest overlap {worst_overlap:.3} R",
        m_chains / m_random
    );

    // Random value: in an equilibrium fluid at phi = 0.1 a particle has ~0.03 neighbours
    // within 2.04 R and 13 % of directions lie within 30 degrees of z, under 1 % aligned;
    // the generator's overlap relaxation leaves extra touching pairs (measured 2.5 %).
    assert!(s_random < 0.05, "random aligned fraction {s_random}");
    // chains: most particles have a bond along the field (measured 0.67)
    assert!(
        s_chains > 0.5 && s_chains > 10.0 * s_random,
        "aligned fraction {s_chains}"
    );
    // most particles touch another one or a wall (a chain of k has k - 1 bonds)
    assert!(contacts > n / 4, "{contacts} contacts");
    // M_MRF rises: chained particles along the field magnetise each other (a touching
    // pair is 17 % above the isolated sphere at 0.42 T, docs/reference.md section 2; measured
    // +17 % here)
    assert!(
        m_chains > 1.08 * m_random,
        "M_MRF {m_random:e} -> {m_chains:e}"
    );
}
