//! The fluid volume $V_\mathrm{MRF}$ that $\mathbf M_\mathrm{MRF}$ (Eq. 25) and
//! $\mu_{r,\mathrm{dif}}$ (Eq. 28) divide by: the box's where the box has one, given by the
//! user for an open sample, never guessed (the spheres' bounding box, the old default,
//! made $M_\mathrm{MRF}$ of a simple cubic cube 13.6 % low without a warning).

mod common;

use common::*;
use mrfluid::glam::DVec3;
use mrfluid::{BuildError, SimBox, System, VolumeSource};

/// A simple cubic cube of 3^3 spheres at spacing 2.6 A: its natural volume is (3 * 2.6 A)^3,
/// its spheres' bounding box ((2 * 2.6 + 2) A)^3 is 24 % smaller.
fn cube() -> Vec<DVec3> {
    let s = 2.6 * A;
    let mut pos = Vec::new();
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                pos.push(DVec3::new(i as f64, j as f64, k as f64) * s);
            }
        }
    }
    pos
}

#[test]
fn an_open_sample_without_a_volume_is_rejected_and_the_error_says_what_to_give() {
    let err = System::builder()
        .magnetic_particles(&cube(), A, iron())
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .build()
        .unwrap_err();
    assert!(
        matches!(err, BuildError::FluidVolumeRequired { n_magnetic: 27 }),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("fluid_volume") && text.contains("phi"),
        "{text}"
    );
}

#[test]
fn a_given_volume_is_what_the_magnetization_divides_by() {
    // the cube's own cell, (3 * 2.6 A)^3, not the spheres' bounding box
    let v = (3.0 * 2.6 * A).powi(3);
    let mut sys = System::builder()
        .magnetic_particles(&cube(), A, iron())
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .fluid_volume(v)
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    assert_eq!(sys.volume_source(), VolumeSource::Given);
    assert_eq!(sys.fluid_volume(), v);
    // Eq. 25 recomputed from the moments, summed in a different order; the sums of 27
    // terms of one sign agree to a few ulp
    let total: DVec3 = sys.moments().iter().rev().copied().sum();
    let m = sys.magnetization();
    assert!(
        (m.z - total.z / v).abs() <= 1e-14 * m.z.abs(),
        "{m} vs {}",
        total / v
    );
    // mu_r,dif - 1 divides by the same volume: scaling V by 2 halves it (bit for bit
    // apart from the one division, so 1e-14)
    let chi = sys.differential_permeability().unwrap() - 1.0;
    let mut doubled = System::builder()
        .magnetic_particles(&cube(), A, iron())
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .fluid_volume(2.0 * v)
        .build()
        .unwrap();
    let chi2 = doubled.differential_permeability().unwrap() - 1.0;
    assert!((chi2 - 0.5 * chi).abs() <= 1e-12 * chi, "{chi} {chi2}");
}

#[test]
fn a_periodic_gap_uses_the_volume_between_its_walls() {
    let (lx, ly, z_lo, z_hi) = (8e-6, 6e-6, -1e-6, 5e-6);
    let pos = [DVec3::new(4e-6, 3e-6, 2e-6)];
    let sys = System::builder()
        .magnetic_particles(&pos, A, iron())
        .sim_box(SimBox::slab(lx, ly, z_lo, z_hi).unwrap())
        .build()
        .unwrap();
    assert_eq!(sys.volume_source(), VolumeSource::Box);
    // the box's volume written out: 8 um * 6 um * 6 um = 2.88e-16 m^3
    assert!((sys.fluid_volume() - 2.88e-16).abs() <= 1e-15 * 2.88e-16);
}

#[test]
fn an_open_box_without_magnetic_particles_has_zero_magnetization_not_an_arbitrary_volume() {
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::ZERO], A)
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .build()
        .unwrap();
    assert_eq!(sys.volume_source(), VolumeSource::Unbounded);
    assert_eq!(sys.fluid_volume(), f64::INFINITY);
    assert_eq!(sys.magnetization(), DVec3::ZERO);
    // no magnetic particles: mu_r,dif = 1 exactly
    assert_eq!(sys.differential_permeability().unwrap(), 1.0);
    // an empty system: the same, not 1 m^3
    let empty = System::builder().build().unwrap();
    assert_eq!(empty.volume_source(), VolumeSource::Unbounded);
    assert_eq!(empty.magnetization(), DVec3::ZERO);
}
