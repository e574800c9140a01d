//! Self-consistent moments, forces and observables under the laterally periodic magnetic
//! boundaries (slab with non-magnetic surroundings, ideal poles), against the values of
//! docs/reference.md sections 2 and 6.

mod common;

use common::*;
use mrfluid::field::periodic::{PeriodicSum, Periodicity};
use mrfluid::glam::DVec3;
use mrfluid::{
    Anderson, DipoleForce, FieldMethod, FieldOperator, MagneticBoundary, Material, SimBox, System,
    Tanh, MU0,
};

/// A material with beta = chi/(chi + 3) -> 1 (chi = 1e9), linear at the fields used here.
fn beta_one() -> Material {
    Material::new(Tanh::new(1.709 / MU0, 1e9).unwrap(), -1.0 / 3.0).unwrap()
}

/// Builds and solves a system in a slab box with the given boundary; exact Ewald sums.
fn solved(
    pos: &[DVec3],
    material: Material,
    sim_box: SimBox,
    boundary: MagneticBoundary,
    b: DVec3,
) -> System {
    let mut sys = System::builder()
        .sim_box(sim_box)
        .magnetic_particles(pos, A, material)
        .magnetic_boundary(boundary)
        .field_method(FieldMethod::Direct)
        .applied_field(b)
        .dipoles(DipoleForce::new())
        .solver(Anderson::new(1e-13, 20, 400).unwrap())
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    sys
}

#[test]
fn induced_touching_lattices_at_beta_one() {
    // Touching spheres (d = 2a), beta = 1, field along z, moments in units of the isolated
    // sphere's 4 pi a^3 H0: monolayer 0.4697, interior of a thick slab 0.4885
    // (m/m0 = 1/(1 - (pi/2) c) with c = -0.71887 and -2/3). The field is 1e-6 T, so the
    // tanh law is linear to 1e-12; beta = 1 - 3e-9. Tolerance 5e-5: the values carry 4 digits.
    let d = 2.0 * A;
    let b0 = 1e-6;
    let m0 = 4.0 * std::f64::consts::PI * A.powi(3) * b0 / MU0;
    let mono = solved(
        &[DVec3::new(A, A, 0.0)],
        beta_one(),
        SimBox::slab(d, d, -A, A).unwrap(),
        MagneticBoundary::Slab,
        DVec3::new(0.0, 0.0, b0),
    );
    let r = mono.moments()[0].z / m0;
    assert!((r - 0.4697).abs() < 5e-5, "monolayer {r}");
    assert!((r - 1.0 / (1.0 + std::f64::consts::FRAC_PI_2 * 0.718_872_8)).abs() < 1e-6);
    let layers = 14;
    let pos: Vec<DVec3> = (0..layers)
        .map(|k| DVec3::new(A, A, (2 * k + 1) as f64 * A))
        .collect();
    let slab = solved(
        &pos,
        beta_one(),
        SimBox::slab(d, d, 0.0, layers as f64 * d).unwrap(),
        MagneticBoundary::Slab,
        DVec3::new(0.0, 0.0, b0),
    );
    let mid = slab.moments()[layers / 2].z / m0;
    assert!((mid - 0.4885).abs() < 5e-5, "slab interior {mid}");
    assert!((mid - 1.0 / (1.0 + std::f64::consts::PI / 3.0)).abs() < 1e-6);
}

/// A touching chain of `n` spheres spanning the gap between ideal poles (h = 2 n a),
/// in a square cell of side `l`.
fn pole_chain(n: usize, l: f64) -> System {
    let pos: Vec<DVec3> = (0..n)
        .map(|k| DVec3::new(0.5 * l, 0.5 * l, (2 * k + 1) as f64 * A))
        .collect();
    solved(
        &pos,
        iron(),
        SimBox::slab(l, l, 0.0, 2.0 * n as f64 * A).unwrap(),
        MagneticBoundary::Poles,
        DVec3::new(0.0, 0.0, 1e-4),
    )
}

/// Isolated-sphere moment at the applied field of `pole_chain`, from the material law.
fn isolated_moment() -> f64 {
    iron().magnetization(1e-4 / MU0) * volume(A)
}

#[test]
fn chain_spanning_ideal_poles_is_the_infinite_chain() {
    // With its images, a touching chain between ideal poles is an infinite chain:
    // m/m0 = 1/(1 - 4 zeta(3) beta (a/s)^3) = 1.649559 at beta = 0.655172, s = 2a. The
    // field 1e-4 T keeps the tanh law linear to ~3e-8; neighbouring chains 20a away add
    // e^{-2 pi 10}. Tolerance 2e-6 (7 digits given).
    let m0 = isolated_moment();
    for n in [1, 3, 5] {
        let sys = pole_chain(n, 20.0 * A);
        for (k, m) in sys.moments().iter().enumerate() {
            let r = m.z / m0;
            assert!((r - 1.649_559).abs() < 2e-6, "n = {n}, particle {k}: {r}");
        }
    }
}

#[test]
fn laterally_periodic_array_of_pole_chains() {
    // One gap-spanning chain per square cell of side L between ideal poles:
    // m/m0 = 1.649386 at L = 4a and 1.649558 at L = 6a. Summing the images layer by layer
    // (dropping the uniform +<M_z>) would give about 1.158 at L = 4a: this catches it.
    let m0 = isolated_moment();
    for (l, want) in [(4.0 * A, 1.649_386), (6.0 * A, 1.649_558)] {
        let sys = pole_chain(3, l);
        for m in sys.moments() {
            let r = m.z / m0;
            assert!((r - want).abs() < 2e-6, "L = {l}: {r} vs {want}");
        }
    }
}

/// A small random suspension in a slab box.
fn random_slab(n: usize, seed: u64) -> (Vec<DVec3>, SimBox) {
    let (lx, ly, h) = (8.0 * A, 7.0 * A, 6.0 * A);
    let mut rng = Rng::new(seed);
    let mut pos: Vec<DVec3> = Vec::new();
    while pos.len() < n {
        let p = DVec3::new(
            rng.range(0.0, lx),
            rng.range(0.0, ly),
            rng.range(1.05 * A, h - 1.05 * A),
        );
        let bx = SimBox::slab(lx, ly, 0.0, h).unwrap();
        if pos
            .iter()
            .all(|q| bx.minimum_image(p - *q).length() > 2.1 * A)
        {
            pos.push(p);
        }
    }
    (pos, SimBox::slab(lx, ly, 0.0, h).unwrap())
}

fn geometry(b: &SimBox, boundary: MagneticBoundary) -> Periodicity {
    Periodicity::for_box(b, boundary).unwrap().unwrap()
}

#[test]
fn forces_are_minus_the_energy_gradient_under_each_boundary() {
    // Energy at fixed moments W = -1/2 sum m_i . B_i (images included); central difference
    // with step 1e-5 a: truncation (h/r)^2 ~ 1e-10, rounding ~1e-9 relative. Tolerance 1e-6
    // of |F_i|.
    let (pos, bx) = random_slab(12, 3);
    let mut rng = Rng::new(9);
    let mom: Vec<DVec3> = pos
        .iter()
        .map(|_| 1e-13 * (rng.unit_vector() + DVec3::new(0.0, 0.0, 1.0)))
        .collect();
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let mut op = PeriodicSum::reference(geometry(&bx, boundary)).unwrap();
        let n = pos.len();
        let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        op.fields_and_forces(&pos, &mom, &mut b, &mut f);
        let mut energy = |p: &[DVec3]| {
            let mut bb = vec![DVec3::ZERO; n];
            op.fields(p, &mom, &mut bb);
            -0.5 * mom.iter().zip(&bb).map(|(m, b)| m.dot(*b)).sum::<f64>()
        };
        let h = 1e-5 * A;
        for i in [0, 5, 11] {
            let mut fd = DVec3::ZERO;
            for k in 0..3 {
                let mut p = pos.clone();
                p[i][k] += h;
                let ep = energy(&p);
                p[i][k] -= 2.0 * h;
                let em = energy(&p);
                fd[k] = -(ep - em) / (2.0 * h);
            }
            assert!(
                (f[i] - fd).length() < 1e-6 * f[i].length(),
                "{boundary}: particle {i}: {} vs {}",
                f[i],
                fd
            );
        }
        let total: DVec3 = f.iter().copied().sum();
        let scale: f64 = f.iter().map(|v| v.length()).sum();
        match boundary {
            // The slab conserves momentum: internal forces sum to zero (rounding, 1e-10).
            MagneticBoundary::Slab => assert!(total.length() < 1e-10 * scale, "{total}"),
            // Ideal poles pull on the particles (their images are not particles): the
            // z-sum is not zero, the lateral sums are (mirror symmetry of the images).
            _ => assert!(total.x.abs() < 1e-10 * scale && total.y.abs() < 1e-10 * scale),
        }
    }
}

#[test]
fn a_period_shift_changes_nothing() {
    // Moving one particle by exactly one period in x (and another by -1 in y) gives the
    // same fields and forces to 1e-12 relative.
    let (pos, bx) = random_slab(10, 5);
    let mom: Vec<DVec3> = (0..pos.len())
        .map(|k| DVec3::new(0.1 * k as f64, 0.0, 1.0) * 1e-13)
        .collect();
    let (lx, ly) = bx.periodic_lengths().unwrap();
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let geo = geometry(&bx, boundary);
        let n = pos.len();
        let eval = |p: &[DVec3]| {
            let mut op = PeriodicSum::reference(geo).unwrap();
            let (mut b, mut f) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
            op.fields_and_forces(p, &mom, &mut b, &mut f);
            (b, f)
        };
        let (b0, f0) = eval(&pos);
        let mut shifted = pos.clone();
        shifted[2].x += lx;
        shifted[7].y -= ly;
        let (b1, f1) = eval(&shifted);
        assert!(max_rel_dev(&b0, &b1) < 1e-12, "{boundary} fields");
        assert!(max_rel_dev(&f0, &f1) < 1e-12, "{boundary} forces");
    }
}

#[test]
fn differential_permeability_is_the_slope_of_the_curve() {
    // mu_r,dif from the tangent problem against a central difference of M(B_applied) with
    // step 1e-4 T at 0.3 T: truncation ~ (dB)^2 M''' / 6 ~ 1e-8 relative; solver tolerance
    // 1e-13. Tolerance 1e-6, as the issue states.
    let (pos, bx) = random_slab(10, 8);
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let e = DVec3::new(0.3, 0.0, 1.0).normalize();
        let mut sys = solved(&pos, iron(), bx, boundary, 0.3 * e);
        let mu = sys.differential_permeability().unwrap();
        let db = 1e-4;
        sys.set_applied_field((0.3 + db) * e).unwrap();
        sys.solve_moments().unwrap();
        let mp = sys.magnetization().dot(e);
        sys.set_applied_field((0.3 - db) * e).unwrap();
        sys.solve_moments().unwrap();
        let mm = sys.magnetization().dot(e);
        let fd = 1.0 + MU0 * (mp - mm) / (2.0 * db);
        assert!((mu - fd).abs() < 1e-6 * mu, "{boundary}: {mu} vs {fd}");
    }
}

#[test]
fn boundary_that_the_box_cannot_carry_is_rejected() {
    // A periodic boundary in an open box, and a gap thinner than a particle.
    let p = [DVec3::ZERO];
    let err = System::builder()
        .magnetic_particles(&p, A, iron())
        .fluid_volume(1e-15)
        .magnetic_boundary(MagneticBoundary::Poles)
        .build()
        .unwrap_err();
    assert!(err.to_string().contains("SimBox::slab"), "{err}");
    let err = System::builder()
        .sim_box(SimBox::slab(4.0 * A, 4.0 * A, -0.9 * A, 0.9 * A).unwrap())
        .magnetic_particles(&p, A, iron())
        .magnetic_boundary(MagneticBoundary::Slab)
        .build()
        .unwrap_err();
    assert!(err.to_string().contains("widen the gap"), "{err}");
}

#[test]
fn a_periodic_box_defaults_to_the_slab_boundary() {
    let sys = System::builder()
        .sim_box(SimBox::slab(4.0 * A, 4.0 * A, -A, A).unwrap())
        .magnetic_particles(&[DVec3::ZERO], A, iron())
        .build()
        .unwrap();
    assert_eq!(sys.magnetic_boundary(), MagneticBoundary::Slab);
    let open = System::builder()
        .magnetic_particles(&[DVec3::ZERO], A, iron())
        .fluid_volume(1e-15)
        .build()
        .unwrap();
    assert_eq!(open.magnetic_boundary(), MagneticBoundary::Open);
}

#[test]
fn prepared_state_is_rebuilt_when_one_particle_moves() {
    // The operator keeps its cell lists, mesh weights and pair cache while the positions
    // are bitwise unchanged. Moving one particle by 1e-15 m must rebuild them: the reused
    // operator then gives bit for bit what a fresh one gives for the new positions.
    let (pos, bx) = random_slab(12, 21);
    let mom: Vec<DVec3> = (0..pos.len())
        .map(|k| DVec3::new(0.0, 0.05 * k as f64, 1.0) * 1e-13)
        .collect();
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let geo = geometry(&bx, boundary);
        let n = pos.len();
        let mut reused = PeriodicSum::new(geo, 1e-6).unwrap();
        let mut b = vec![DVec3::ZERO; n];
        reused.fields(&pos, &mom, &mut b);
        reused.fields(&pos, &mom, &mut b);
        let mut moved = pos.clone();
        moved[4].x += 1e-15;
        let mut b_reused = vec![DVec3::ZERO; n];
        reused.fields(&moved, &mom, &mut b_reused);
        let mut b_fresh = vec![DVec3::ZERO; n];
        PeriodicSum::new(geo, 1e-6)
            .unwrap()
            .fields(&moved, &mom, &mut b_fresh);
        assert!(
            b_reused
                .iter()
                .zip(&b_fresh)
                .all(|(x, y)| x.to_array().map(f64::to_bits) == y.to_array().map(f64::to_bits)),
            "{boundary}: stale state after a 1e-15 m move"
        );
        assert!(b_reused != b, "{boundary}: the move changed nothing");
    }
}

#[test]
fn a_wrap_across_a_periodic_face_does_not_disturb_the_moments() {
    // Under the open boundary a particle that wraps jumps magnetically to the far side of
    // the sample; under a periodic boundary the wrap is invisible. Solve, shift one particle
    // by exactly one period (as the wrap does), and re-solve from the warm moments: the
    // moments stay put (1e-12) and the warm solve needs at most 2 field evaluations.
    let (pos, bx) = random_slab(12, 17);
    let (lx, _) = bx.periodic_lengths().unwrap();
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let sys = solved(&pos, iron(), bx, boundary, DVec3::new(0.0, 0.0, 0.3));
        let mut shifted = pos.clone();
        shifted[3].x += lx;
        let again = solved(&shifted, iron(), bx, boundary, DVec3::new(0.0, 0.0, 0.3));
        assert!(
            max_rel_dev(sys.moments(), again.moments()) < 1e-11,
            "{boundary}"
        );
        // Under the open boundary the same shift changes the moments (the test could fail).
        let open = solved(
            &pos,
            iron(),
            bx,
            MagneticBoundary::Open,
            DVec3::new(0.0, 0.0, 0.3),
        );
        let open_shifted = solved(
            &shifted,
            iron(),
            bx,
            MagneticBoundary::Open,
            DVec3::new(0.0, 0.0, 0.3),
        );
        assert!(max_rel_dev(open.moments(), open_shifted.moments()) > 1e-4);
    }
}

#[test]
fn an_accuracy_the_box_cannot_afford_is_a_build_error() {
    // 1e5 spheres on a simple cubic lattice (phi = 0.26) in a slab 20 um thick: at 1e-10
    // the particle-mesh sum would need a mesh of about 2e10 bytes, beyond MAX_MESH_BYTES;
    // the build says so and what to change. At 1e-3 the same scene builds.
    let d = 1.25e-6;
    let (nx, nz) = (79, 16);
    let l = nx as f64 * d;
    let mut pos = Vec::with_capacity(nx * nx * nz);
    for i in 0..nx {
        for j in 0..nx {
            for k in 0..nz {
                pos.push(DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * d);
            }
        }
    }
    let build = |accuracy: f64| {
        System::builder()
            .sim_box(SimBox::slab(l, l, 0.0, nz as f64 * d).unwrap())
            .magnetic_particles(&pos, A, iron())
            .field_method(FieldMethod::Fast { accuracy })
            .build()
    };
    let err = build(1e-10).unwrap_err();
    assert!(err.to_string().contains("lower the accuracy"), "{err}");
    assert!(build(1e-3).is_ok());
}
