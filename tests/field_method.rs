//! The automatic choice between the direct sum and the fast multipole method ("model only
//! what a scene needs"), and that both give the same physics within the requested accuracy.

use mrfluid::glam::DVec3;
use mrfluid::{FieldMethod, Material, System, Tanh, MU0};

/// Simple cubic lattice of n^3 spheres of radius 0.5 um at spacing 1.2 um (no overlaps).
fn lattice(n: usize) -> Vec<DVec3> {
    let mut v = Vec::with_capacity(n * n * n);
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                v.push(1.2e-6 * DVec3::new(i as f64, j as f64, k as f64));
            }
        }
    }
    v
}

fn system(pos: &[DVec3], method: FieldMethod) -> System {
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    System::builder()
        .magnetic_particles(pos, 0.5e-6, iron)
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.0, 0.0, 0.14))
        .field_method(method)
        .build()
        .unwrap()
}

#[test]
fn auto_picks_by_particle_count_and_accuracy() {
    // 18^3 = 5832 particles: above the 5e3 crossover at accuracy 1e-3, below 2e4 at 1e-7
    let pos = lattice(18);
    assert_eq!(
        system(&pos, FieldMethod::Auto { accuracy: 1e-3 }).field_method_name(),
        "fmm"
    );
    assert_eq!(
        system(&pos, FieldMethod::Auto { accuracy: 1e-7 }).field_method_name(),
        "direct"
    );
    assert_eq!(
        system(&pos, FieldMethod::default()).field_method_name(),
        "direct"
    );
    assert_eq!(
        system(&pos[..100], FieldMethod::Fast { accuracy: 1e-5 }).field_method_name(),
        "fmm"
    );
    assert_eq!(
        system(&pos, FieldMethod::Direct).field_method_name(),
        "direct"
    );
    assert_eq!(FieldMethod::crossover(1e-7), 20_000);
}

#[test]
fn invalid_accuracy_is_a_typed_error() {
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    for acc in [0.0, -1.0, f64::NAN, 2.0] {
        let r = System::builder()
            .magnetic_particles(&lattice(2), 0.5e-6, iron.clone())
            .fluid_volume(1e-15)
            .field_method(FieldMethod::Auto { accuracy: acc })
            .build();
        assert!(
            matches!(r, Err(mrfluid::BuildError::Parameter(_))),
            "{acc}: {r:?}"
        );
    }
}

#[test]
fn fast_and_direct_moments_agree_within_the_requested_accuracy() {
    // 12^3 = 1728 spheres at 0.14 T: the self-consistent moments with the fast method at
    // 1e-6 differ from the direct ones by about the field error times the local gain
    // (chi_part/3 ~ 0.66 at most): asserted 1e-5 relative to the largest moment.
    let pos = lattice(12);
    let mut direct = system(&pos, FieldMethod::Direct);
    let mut fast = system(&pos, FieldMethod::Fast { accuracy: 1e-6 });
    direct.solve_moments().unwrap();
    fast.solve_moments().unwrap();
    let scale = direct
        .moments()
        .iter()
        .map(|m| m.length())
        .fold(0.0, f64::max);
    let err = direct
        .moments()
        .iter()
        .zip(fast.moments())
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(
        err < 1e-5 * scale,
        "max moment difference {err:e} of {scale:e}"
    );
    // and the observable: M_MRF to 1e-6 relative
    let (md, mf) = (direct.magnetization().z, fast.magnetization().z);
    assert!(((md - mf) / md).abs() < 1e-6, "{md} vs {mf}");
}
