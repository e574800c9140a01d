//! The stress tensor (`System::stress`, `mrfluid::stress`) and the walls' stress with the
//! solvent (`System::walls`): hand-computed virials, the affine strain derivative of the
//! contact energy, the open-boundary magnetic pair sum, the pure solvent between moving
//! walls, the virial against the wall stress in steady shear, the energy balance of steady
//! shear (frictionless, and with friction and damping through the contacts' dissipation),
//! virtual work of a chain between ideal poles, and thread parity.

use mrfluid::glam::{DMat3, DVec3};
use mrfluid::{
    dipole::dipole_force, Anderson, ContactLaw, DipoleForce, FieldMethod, FluidVelocity, Hertz,
    HertzMindlin, MagneticBoundary, Material, SimBox, Stokes, System, Tanh, VelocityVerlet,
    VolumeSource, MU0,
};

const R: f64 = 0.5e-6;

fn iron() -> Material {
    Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap()
}

/// $\mathbf a\otimes\mathbf b$, row index from `a` (force), column from `b` (lever),
/// written element by element (independent of the crate's column construction).
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    let (a, b) = (a.to_array(), b.to_array());
    let mut cols = [[0.0; 3]; 3];
    for (beta, col) in cols.iter_mut().enumerate() {
        for (alpha, c) in col.iter_mut().enumerate() {
            *c = a[alpha] * b[beta];
        }
    }
    DMat3::from_cols_array_2d(&cols)
}

fn max_abs(m: DMat3) -> f64 {
    m.to_cols_array().iter().fold(0.0f64, |a, b| a.max(b.abs()))
}

/// Two Hertz spheres pressed together across the periodic x face of a slab: the contact
/// part is $-\frac1V\\,\mathbf F_{ij}\otimes\mathbf r_{ij}$ with the minimum-image pair vector
/// and the Hertz force written out here, $F = \tfrac23\frac{Y}{1-\nu^2}\sqrt{R_\mathrm{eff}}\\,
/// \xi^{3/2}$; V is the box volume. Tolerance 1e-12: the same arithmetic in another order.
#[test]
fn two_spheres_contact_virial_by_hand() {
    let (young, nu) = (1e9, 0.3);
    let (lx, gap) = (6e-6, 4e-6);
    let xi = 8e-9;
    // i near x = lx, j just across the face at x ~ 0, offset in y and z
    let d = DVec3::new(1.6, 0.5, 0.9).normalize() * (2.0 * R - xi);
    let pj = DVec3::new(0.3e-6, 2.0e-6, 2.0e-6);
    // pj - d has x < 0: i is stored wrapped to x near lx
    let pos = [pj - d + DVec3::new(lx, 0.0, 0.0), pj];
    assert!(pos[0].x < lx && pos[0].x > 0.5 * lx);
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .sim_box(SimBox::slab(lx, lx, 0.0, gap).unwrap())
        .contacts(Hertz::new(young, nu).unwrap())
        .build()
        .unwrap();
    sys.update_forces().unwrap();
    let s = sys.stress();
    assert_eq!(s.volume_source, VolumeSource::Box);
    let v = lx * lx * gap;
    assert!((s.volume - v).abs() < 1e-15 * v);
    // pair vector from j to i by minimum image: -d (i sits at pj - d, wrapped)
    let r_ij = -d;
    let r_eff = 0.5 * R;
    let f = 2.0 / 3.0 * young / (1.0 - nu * nu) * r_eff.sqrt() * xi.powf(1.5);
    let f_ij = f * r_ij.normalize();
    let want = outer(f_ij, r_ij) * (-1.0 / v);
    let err = max_abs(s.contact - want);
    assert!(err < 1e-12 * max_abs(want), "{:?} vs {want:?}", s.contact);
    // a repulsive contact is compressive: negative trace
    assert!(s.contact.x_axis.x + s.contact.y_axis.y + s.contact.z_axis.z < 0.0);
    assert!((s.max_relative_overlap - xi / R).abs() < 1e-6 * xi / R);
    // nothing else acts
    assert_eq!(s.total(), Some(s.contact));
}

/// A frictional pair (HertzMindlin) after the spring has been stretched by sliding: the
/// contact part carries the tangential force too, and equals $-\frac1V\\,\mathbf F_i\otimes
/// \mathbf r_{ij}$ with $\mathbf F_i$ read from the system's force buffer (the step's force
/// evaluation, not the stress query's). Tolerance 1e-12: the query re-evaluates the same
/// spring (not stretched again), so only rounding differs. The tensor is not symmetric.
#[test]
fn frictional_pair_virial_includes_the_tangential_force() {
    let law = HertzMindlin::new(1e8, 0.3, 0.5).unwrap();
    let pos = [DVec3::new(0.0, 0.0, 2.0 * R - 5e-9), DVec3::ZERO];
    let vel = [DVec3::new(1e-2, 0.0, 0.0), DVec3::ZERO];
    let mut sys = System::builder()
        .non_magnetic_particles(&pos, R)
        .contacts(law)
        .integrator(VelocityVerlet::new())
        .initial_velocities(&vel)
        .fluid_volume(1e-16)
        .allow_overlap(0.05)
        .build()
        .unwrap();
    for _ in 0..6 {
        sys.step(5e-10).unwrap();
    }
    let p = sys.positions().to_vec();
    let f_i = sys.forces()[0];
    assert!(f_i.x.abs() > 1e-3 * f_i.z.abs(), "the spring holds: {f_i}");
    let s = sys.stress();
    let want = outer(f_i, p[0] - p[1]) * (-1.0 / 1e-16);
    let err = max_abs(s.contact - want);
    assert!(err < 1e-12 * max_abs(want), "{:?} vs {want:?}", s.contact);
    assert!((s.contact.z_axis.x - s.contact.x_axis.z).abs() > 1e-3 * max_abs(want));
}

/// The contact part is the affine strain derivative of the elastic energy,
/// $\sigma^\mathrm c_{\alpha\beta} = \frac1V\\,\partial E/\partial\varepsilon_{\alpha\beta}$ for
/// $\mathbf r\to(I+\varepsilon)\mathbf r$ (every pair vector strained alike), by central
/// differences of `potential_energy` over a cluster of overlapping Hertz spheres in an open
/// box. Step 1e-6 of strain, tolerance 1e-6 of the largest component: the truncation error
/// is O(eps^2) times the ratio of the third to the first energy derivative, and the
/// energy's rounding 1e-16 E / 1e-6 is far below.
#[test]
fn contact_stress_is_the_strain_derivative_of_the_elastic_energy() {
    let base = [
        DVec3::ZERO,
        DVec3::new(0.99e-6, 0.0, 0.0),
        DVec3::new(0.48e-6, 0.86e-6, 0.0),
        DVec3::new(0.5e-6, 0.3e-6, 0.8e-6),
        DVec3::new(1.3e-6, 0.6e-6, 0.75e-6),
    ];
    let v = 1e-16;
    let mut sys = System::builder()
        .non_magnetic_particles(&base, R)
        .contacts(Hertz::new(1e9, 0.3).unwrap())
        .fluid_volume(v)
        .build()
        .unwrap();
    sys.update_forces().unwrap();
    let s = sys.stress();
    assert!(s.max_relative_overlap > 0.0);
    let h = 1e-6;
    let mut fd = [[0.0; 3]; 3];
    for (beta, col) in fd.iter_mut().enumerate() {
        for (alpha, c) in col.iter_mut().enumerate() {
            let mut e = [0.0; 2];
            for (k, sign) in [1.0, -1.0].into_iter().enumerate() {
                let strained: Vec<DVec3> = base
                    .iter()
                    .map(|p| {
                        let mut q = *p;
                        q[alpha] += sign * h * p[beta];
                        q
                    })
                    .collect();
                sys.set_positions(&strained).unwrap();
                e[k] = sys.potential_energy();
            }
            *c = (e[0] - e[1]) / (2.0 * h) / v;
        }
    }
    let fd = DMat3::from_cols_array_2d(&fd);
    let err = max_abs(s.contact - fd);
    assert!(err < 1e-6 * max_abs(fd), "{:?} vs {fd:?}", s.contact);
}

/// Open magnetic boundary: the magnetic part is the pair virial
/// $-\frac1V\sum_{i<j}\mathbf F_{ij}\otimes\mathbf r_{ij}$ written here with
/// `mrfluid::dipole::dipole_force` over the solved moments, $O(N^2)$; the API sums
/// per-particle forces of the field operator with one-body levers. Tolerance 1e-10 of the
/// largest component: the direct sum and the pair loop add the same terms in other orders,
/// and cancellation between the levers from the centroid loses a few digits.
#[test]
fn open_boundary_magnetic_part_is_the_pair_virial() {
    let pos = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(0.1e-6, 0.05e-6, 1.02e-6),
        DVec3::new(1.1e-6, -0.2e-6, 0.3e-6),
        DVec3::new(0.9e-6, 0.8e-6, 1.4e-6),
        DVec3::new(-0.7e-6, 0.9e-6, 0.6e-6),
    ];
    let v = 2e-17;
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.02, 0.0, 0.1))
        .fluid_volume(v)
        .dipoles(DipoleForce::new())
        .solver(Anderson::new(1e-12, 10, 200).unwrap())
        .build()
        .unwrap();
    sys.update_forces().unwrap();
    let s = sys.stress();
    assert_eq!(s.magnetic_boundary, MagneticBoundary::Open);
    let m = sys.moments().to_vec();
    let mut want = DMat3::ZERO;
    for i in 0..pos.len() {
        for j in (i + 1)..pos.len() {
            let r = pos[i] - pos[j];
            want += outer(dipole_force(r, m[i], m[j]), r);
        }
    }
    let want = want * (-1.0 / v);
    let got = s.magnetic.tensor().expect("open boundary: full tensor");
    let err = max_abs(got - want);
    assert!(err < 1e-10 * max_abs(want), "{got:?} vs {want:?}");
    assert_eq!(s.magnetic.z_column(), got.z_axis);
    // attraction along the field: sigma_zz of the magnetic part is tensile (positive)
    assert!(got.z_axis.z > 0.0);
}

/// Under the slab the magnetic part has its whole tensor (the lattice-sum virial and the
/// rotation identity, `tests/lattice_virial.rs`); between ideal poles only its in-plane
/// block and lever-z column (no sigma_zx, sigma_zy). The drag's in-plane columns are zero
/// in a periodic box, so the slab has the total tensor and the poles its in-plane block.
#[test]
fn periodic_magnetic_in_plane_block_and_drag_columns() {
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let pos = [
            DVec3::new(1.5e-6, 1.5e-6, 1.0e-6),
            DVec3::new(1.6e-6, 1.5e-6, 2.05e-6),
        ];
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, iron())
            .sim_box(SimBox::slab(3e-6, 3e-6, 0.0, 3e-6).unwrap())
            .magnetic_boundary(boundary)
            .applied_field(DVec3::new(0.0, 0.0, 0.1))
            .dipoles(DipoleForce::new())
            .drag(Stokes::new(0.1).unwrap())
            .build()
            .unwrap();
        sys.update_forces().unwrap();
        let s = sys.stress();
        assert_eq!(s.magnetic_boundary, boundary);
        let block = s.magnetic.in_plane().expect("in-plane block under both");
        assert!(block.x_axis.is_finite() && block.y_axis.y != 0.0);
        match boundary {
            MagneticBoundary::Slab => {
                let t = s.magnetic.tensor().expect("slab: whole tensor");
                assert_eq!(t.z_axis, s.magnetic.z_column());
                assert_eq!((t.x_axis.x, t.y_axis.y), (block.x_axis.x, block.y_axis.y));
            }
            _ => assert_eq!(s.magnetic.tensor(), None),
        }
        // the drag, a one-body force, has zero in-plane columns in a periodic box
        let drag = s
            .drag
            .tensor()
            .expect("periodic box: in-plane columns zero");
        assert_eq!((drag.x_axis, drag.y_axis), (DVec3::ZERO, DVec3::ZERO));
        assert_eq!(drag.z_axis, s.drag.z_column());
        assert_eq!(s.total().is_some(), boundary == MagneticBoundary::Slab);
        let all = s.total_in_plane().expect("in-plane block of all parts");
        let (n1, n2) = s.normal_stress_differences().unwrap();
        assert_eq!(n1, all.x_axis.x - s.z_column().z);
        assert_eq!(n2, s.z_column().z - all.y_axis.y);
        assert!(s.magnetic.z_column().is_finite() && s.magnetic.z_column() != DVec3::ZERO);
    }
}

/// Pure solvent between moving walls (particles that never touch, carried by the Couette
/// flow at its own velocity): the walls' stress is $\eta\dot\gamma$, to 1e-12 (the same
/// product computed twice), and so is the virial's shear stress; the particles add nothing
/// (no contacts, no slip, the kinetic part of the peculiar velocities is zero).
#[test]
fn pure_solvent_between_moving_walls_gives_eta_gamma_dot() {
    let (l, gap, eta) = (4e-6, 10e-6, 0.08);
    let (v_lo, v_hi) = (
        DVec3::new(-0.4e-3, 0.1e-3, 0.0),
        DVec3::new(1.1e-3, 0.3e-3, 0.0),
    );
    let gamma_dot = (v_hi - v_lo) / gap;
    let flow = FluidVelocity::Couette {
        z_lo: 0.0,
        v_lo,
        z_hi: gap,
        v_hi,
    };
    let pos = [DVec3::new(1e-6, 1e-6, 3e-6), DVec3::new(3e-6, 3e-6, 6e-6)];
    let vel: Vec<DVec3> = pos.iter().map(|p| flow.at(*p, 0.0)).collect();
    for with_particles in [false, true] {
        let mut b = System::builder()
            .sim_box(SimBox::slab(l, l, 0.0, gap).unwrap())
            .walls(1e-6, R)
            .wall_velocities(v_lo, v_hi)
            .contacts(Hertz::new(1e9, 0.3).unwrap())
            .drag(Stokes::new(eta).unwrap().with_flow(flow.clone()).unwrap())
            .integrator(VelocityVerlet::new());
        if with_particles {
            b = b.non_magnetic_particles(&pos, R).initial_velocities(&vel);
        }
        let mut sys = b.build().unwrap();
        for _ in 0..20 {
            sys.step(1e-9).unwrap();
        }
        let w = sys.walls();
        let want = eta * gamma_dot.x;
        assert_eq!(w.stress.upper, DVec3::ZERO);
        assert!((w.fluid_stress().x - want).abs() <= 1e-12 * want);
        assert!((w.fluid_stress().y - eta * gamma_dot.y).abs() <= 1e-12 * eta * gamma_dot.y);
        assert!(
            (w.total.upper.x + want).abs() <= 1e-12 * want,
            "upper wall held back"
        );
        let s = sys.stress();
        assert_eq!(s.viscosity, Some(eta));
        assert!((s.shear_stress() - want).abs() <= 1e-12 * want);
        assert!(
            (s.solvent.x_axis.z - want).abs() <= 1e-12 * want,
            "symmetric"
        );
    }
}

/// The chain scene of the virtual-work test: two magnetic spheres between a lower wall
/// sphere A at $(x_0, y_0, 0)$ and the upper wall sphere B above it, under ideal poles, the
/// upper wall moved laterally by `shift` \[m\]. Returns the system (moments solved at the
/// guess) and the inversion centre $\mathbf c = (x_0 + \text{shift}/2, y_0, h/2)$.
fn pole_chain(shift: f64) -> (System, DVec3) {
    let (l, h) = (4e-6, 6.0 * R * (1.0 - 2e-3));
    let (x0, y0) = (1.5e-6, 1.5e-6);
    let c = DVec3::new(x0 + 0.5 * shift, y0, 0.5 * h);
    let p1 = DVec3::new(x0 + shift / 6.0, y0, 2.0 * R * (1.0 - 1e-3));
    let pos = [p1, 2.0 * c - p1];
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .sim_box(SimBox::slab(l, l, 0.0, h).unwrap())
        .walls(2.0 * R, R)
        .magnetic_boundary(MagneticBoundary::Poles)
        .field_method(FieldMethod::Direct)
        .applied_field(DVec3::new(0.0, 0.0, 0.05))
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(1e8, 0.3).unwrap())
        .integrator(VelocityVerlet::new())
        .solver(Anderson::new(1e-13, 20, 500).unwrap())
        .allow_overlap(0.05)
        .build()
        .unwrap();
    if shift != 0.0 {
        // move the upper wall (and only it: the mobile particles are put back) by one tiny
        // step at the velocity that covers `shift`
        let dt = 1e-12;
        sys.set_wall_velocities(DVec3::ZERO, DVec3::new(shift / dt, 0.0, 0.0))
            .unwrap();
        sys.step(dt).unwrap();
        sys.set_wall_velocities(DVec3::ZERO, DVec3::ZERO).unwrap();
        sys.set_positions(&pos).unwrap();
    }
    let upper = sys.walls().particles.upper;
    let b = sys.positions()[upper]
        .iter()
        .copied()
        .find(|p| (p.y - y0).abs() < 1e-9 && (p.x - x0 - shift).abs() < 1e-9)
        .expect("the wall sphere above A, moved by shift");
    assert!((b.z - h).abs() < 1e-15);
    (sys, c)
}

/// Relaxes the inversion-symmetric chain ($\mathbf r_2 = 2\mathbf c - \mathbf r_1$, $y$ fixed
/// by the mirror symmetry) by Newton's method on $(x_1, z_1)$ with a central-difference
/// Jacobian; returns the largest force component left on a mobile particle \[N\].
fn relax(sys: &mut System, c: DVec3) -> f64 {
    let y0 = c.y;
    let mut q = [sys.positions()[0].x, sys.positions()[0].z];
    let residual = |sys: &mut System, q: [f64; 2]| -> [f64; 2] {
        let p1 = DVec3::new(q[0], y0, q[1]);
        sys.set_positions(&[p1, 2.0 * c - p1]).unwrap();
        let f = sys.update_forces().unwrap()[0];
        [f.x, f.z]
    };
    let hq = 1e-12;
    for _ in 0..30 {
        let r = residual(sys, q);
        if r[0].abs().max(r[1].abs()) < 1e-19 {
            break;
        }
        let mut jac = [[0.0; 2]; 2];
        for k in 0..2 {
            let (mut a, mut b) = (q, q);
            a[k] += hq;
            b[k] -= hq;
            let (ra, rb) = (residual(sys, a), residual(sys, b));
            for row in 0..2 {
                jac[row][k] = (ra[row] - rb[row]) / (2.0 * hq);
            }
        }
        let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
        let dx = (jac[1][1] * r[0] - jac[0][1] * r[1]) / det;
        let dz = (-jac[1][0] * r[0] + jac[0][0] * r[1]) / det;
        q = [q[0] - dx, q[1] - dz];
    }
    residual(sys, q);
    let f = sys.forces();
    f[0].abs().max(f[1].abs()).max_element()
}

/// Virtual work: a chain of two magnetic spheres pressed between a wall sphere of each wall
/// under ideal poles, relaxed to its static equilibrium. The force the particles exert on
/// the upper wall along x equals minus the derivative of the energy (magnetic free energy
/// with re-solved moments plus the Hertz energy, `total_energy` less the negligible kinetic
/// energy of the wall move) with respect to the wall's lateral position, by a central
/// difference over relaxed chains at shift +-delta. With delta = 2e-3 R the truncation
/// error is below 1e-5 of the force; the free energy is stationary in the moments and the
/// energy in the positions, so solver (1e-13) and relaxation residuals enter squared.
/// Tolerance 1e-3 of the force. At the equilibrium the virial's lever-z column (contact
/// plus magnetic, pole images included) equals the walls' mean traction to 1e-6 of the
/// normal stress: at rest the momentum identity holds exactly.
#[test]
fn virtual_work_of_a_chain_between_ideal_poles() {
    let shift0 = 0.1 * R;
    let delta = 2e-3 * R;
    let energy = |shift: f64| {
        let (mut sys, c) = pole_chain(shift);
        let left = relax(&mut sys, c);
        let e = sys.total_energy() - sys.kinetic_energy() - sys.rotational_kinetic_energy();
        (sys, e, left)
    };
    let (sys, _, left) = energy(shift0);
    let w = sys.walls();
    let f_wall = w.force.upper.x;
    let f_scale = w.force.upper.length();
    assert!(
        left < 1e-9 * f_scale,
        "relaxed: {left} N left of {f_scale} N"
    );
    // the gap is 0.2 % short of three diameters: the leaning chain is compressed (by the
    // walls and by its magnetic attraction) and pushes the upper wall on along its lean
    assert!(f_wall > 1e-3 * f_scale, "{f_wall}");
    let (_, e_plus, _) = energy(shift0 + delta);
    let (_, e_minus, _) = energy(shift0 - delta);
    let de_dx = (e_plus - e_minus) / (2.0 * delta);
    assert!(
        (f_wall + de_dx).abs() < 1e-3 * f_wall.abs(),
        "wall force {f_wall} N vs -dE/dx {} N",
        -de_dx
    );
    // the stress: virial column against the walls (no drag, no motion)
    let s = sys.stress();
    assert_eq!(s.magnetic_boundary, MagneticBoundary::Poles);
    let (col, walls) = (s.z_column(), w.fluid_stress());
    let scale = walls.z.abs();
    assert!(
        (col - walls).abs().max_element() < 1e-6 * scale,
        "virial {col} vs walls {walls} Pa"
    );
    assert!(
        s.magnetic.z_column().x != 0.0,
        "the magnetic part carries shear"
    );
    println!(
        "virtual work: F_wall = {f_wall:.6e} N, -dE/dx = {:.6e} N; tau = {:.4e} Pa \
         (contact {:.4e}, magnetic {:.4e}); max overlap {:.3e} R",
        -de_dx,
        col.x,
        s.contact.z_axis.x,
        s.magnetic.z_column().x,
        s.max_relative_overlap
    );
}

/// The sheared suspension of the steady-shear tests: 36 magnetic spheres (four staggered
/// layers, phi = 0.19; chains of four do not fit upright and press on the walls) in a
/// 5 um x 5 um x 4 um gap between walls of spheres, the upper wall moving at `speed` [m/s] along x, Stokes drag in
/// the matching Couette flow, velocity Verlet, Hertz contacts, the given magnetic boundary.
fn sheared(speed: f64, boundary: MagneticBoundary, threads: usize) -> System {
    sheared_with(
        speed,
        boundary,
        threads,
        Hertz::new(1e8, 0.3).unwrap(),
        0.02,
    )
}

/// [`sheared`] with the contact law `law` and the solvent viscosity `eta` \[Pa s\].
fn sheared_with(
    speed: f64,
    boundary: MagneticBoundary,
    threads: usize,
    law: impl ContactLaw + 'static,
    eta: f64,
) -> System {
    let (l, h) = (5e-6, 4e-6);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut jitter = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut pos = Vec::new();
    // four layers 2/3 um apart, alternate ones offset by half the lateral spacing
    for k in 0..4 {
        let off = if k % 2 == 0 { 0.25 } else { 0.75 };
        for i in 0..3 {
            for j in 0..3 {
                pos.push(DVec3::new(
                    (i as f64 + off) * l / 3.0 + 0.1e-6 * jitter(),
                    (j as f64 + off) * l / 3.0 + 0.1e-6 * jitter(),
                    1e-6 * (1.0 + 2.0 * k as f64 / 3.0),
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
    let b = System::builder()
        .magnetic_particles(&pos, R, iron())
        .sim_box(SimBox::slab(l, l, 0.0, h).unwrap())
        .walls(1e-6, R)
        .wall_velocities(DVec3::ZERO, v_hi)
        .magnetic_boundary(boundary)
        .applied_field(DVec3::new(0.0, 0.0, 0.2))
        .dipoles(DipoleForce::new())
        .contacts(law)
        .drag(Stokes::new(eta).unwrap().with_flow(flow).unwrap())
        .integrator(VelocityVerlet::new())
        .initial_velocities(&vel)
        .solver(Anderson::new(1e-12, 10, 200).unwrap());
    #[cfg(feature = "rayon")]
    let b = b.threads(threads);
    let _ = threads;
    b.build().unwrap()
}

/// $\sum_i m_i(z_i - z_0)v_{i,x}$ and $\sum_i m_i\dot\gamma(z_i - z_\mathrm{lo})^2/2$ \[kg m²/s\]
/// (masses from the iron density): their rates are the difference between the walls' mean
/// traction and the virial with peculiar velocities, the boundary term of the time average.
fn boundary_terms(sys: &System, gamma_dot: f64) -> f64 {
    let mass = 7874.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let z0 = 0.5 * (sys.sim_box().z_lo() + sys.sim_box().z_hi());
    let n = sys.n_mobile();
    sys.positions()[..n]
        .iter()
        .zip(&sys.velocities()[..n])
        .map(|(p, v)| mass * ((p.z - z0) * v.x - 0.5 * gamma_dot * p.z * p.z))
        .sum()
}

/// Virial stress equals wall stress in steady shear: after a start-up of 6000 steps
/// (strain 0.375; the structure still coarsens slowly, which the boundary term absorbs), the
/// time averages over 12000 steps (strain 0.75) of the particles' part of the virial's
/// $\sigma_{xz}$ (kinetic, contact, magnetic, drag; the solvent's is the same number on both
/// sides) and of the walls' mean traction agree within three standard errors, both that of
/// the wall stress and that of the difference (20 blocks of 600 steps; the two are
/// correlated, so the difference is known far better). Independently, the difference of
/// the two averages is the boundary term of the momentum balance, the change of
/// $\sum_i m_i[(z_i - z_0)v_{i,x} - \dot\gamma z_i^2/2]$ over the window divided by $VT$,
/// up to the time discretisation: checked to a quarter of the standard error. The magnetic
/// boundary is open (pair forces between the particles; the lever-z identity holds for
/// every boundary, the scene only needs to be cheap).
#[test]
fn virial_equals_wall_stress_in_steady_shear() {
    let speed = 0.25;
    let mut sys = sheared(speed, MagneticBoundary::Open, 1);
    // below the recommended step (2.2e-9 s, a tenth of the Stokes relaxation time)
    let dt = 1e-9;
    let gamma_dot = speed / 4e-6;
    sys.run(6000, dt, |_| {}).unwrap();
    let g0 = boundary_terms(&sys, gamma_dot);
    let (blocks, per) = (20usize, 600usize);
    let (mut wall_b, mut vir_b) = (vec![0.0; blocks], vec![0.0; blocks]);
    let mut max_overlap = 0.0f64;
    let mut parts = [0.0f64; 5];
    for b in 0..blocks {
        for _ in 0..per {
            sys.step(dt).unwrap();
            let s = sys.stress();
            let w = sys.walls();
            // the particles' parts (the solvent's eta gamma_dot is the same on both sides)
            wall_b[b] += 0.5 * (w.stress.lower.x - w.stress.upper.x) / per as f64;
            vir_b[b] += (s.shear_stress() - s.solvent.z_axis.x) / per as f64;
            max_overlap = max_overlap.max(s.max_relative_overlap);
            for (acc, v) in parts.iter_mut().zip([
                s.kinetic.z_axis.x,
                s.contact.z_axis.x,
                s.magnetic.shear(),
                s.drag.shear(),
                s.solvent.z_axis.x,
            ]) {
                *acc += v / (blocks * per) as f64;
            }
        }
    }
    let g1 = boundary_terms(&sys, gamma_dot);
    let nb = blocks as f64;
    let wall = wall_b.iter().sum::<f64>() / nb;
    let vir = vir_b.iter().sum::<f64>() / nb;
    let diffs: Vec<f64> = wall_b.iter().zip(&vir_b).map(|(w, v)| w - v).collect();
    let mean_d = diffs.iter().sum::<f64>() / nb;
    let var = diffs.iter().map(|d| (d - mean_d).powi(2)).sum::<f64>() / (nb - 1.0);
    let se = (var / nb).sqrt();
    let wall_var = wall_b.iter().map(|w| (w - wall).powi(2)).sum::<f64>() / (nb - 1.0);
    let wall_se = (wall_var / nb).sqrt();
    let volume = 5e-6 * 5e-6 * 4e-6;
    let t = (blocks * per) as f64 * dt;
    let boundary = (g1 - g0) / (volume * t);
    println!(
        "steady shear (open magnetic boundary, gamma_dot = {gamma_dot:.3e} 1/s, dt = {dt:e} s, \
         max overlap {max_overlap:.3e} R): wall {wall:.5e} +- {wall_se:.2e} Pa, virial \
         {vir:.5e} Pa, difference {mean_d:.3e} +- {se:.2e} Pa, boundary term {boundary:.3e} Pa; \
         parts kinetic/contact/magnetic/drag/solvent {parts:?}"
    );
    assert!(
        parts[1] != 0.0 && parts[2] != 0.0 && parts[3] != 0.0,
        "{parts:?}"
    );
    assert!(
        wall_se > 0.0 && wall.abs() > 3.0 * wall_se,
        "the walls carry a stress"
    );
    assert!(
        (wall - vir).abs() < 3.0 * wall_se,
        "{wall} vs {vir} +- {wall_se}"
    );
    assert!(
        (wall - vir).abs() < 3.0 * se,
        "{wall} vs {vir}: difference +- {se}"
    );
    assert!(
        (mean_d - boundary).abs() < 0.25 * se,
        "{mean_d} vs {boundary}"
    );
}

/// `steps` steps of `dt`, the trapezoidal time integrals of the three `powers` (with
/// `[eta, speed, h]` of the scene and its period `l` in x); asserts that no particle
/// wraps in x during the window; `each` sees the system after every step.
fn integrate_powers(
    sys: &mut System,
    dt: f64,
    steps: usize,
    [eta, speed, h, l]: [f64; 4],
    mut each: impl FnMut(&System),
) -> [f64; 3] {
    let mut p_prev = powers(sys, eta, speed, h);
    let mut integral = [0.0f64; 3];
    let mut x_prev: Vec<f64> = sys.positions()[..sys.n_mobile()]
        .iter()
        .map(|p| p.x)
        .collect();
    for _ in 0..steps {
        sys.step(dt).unwrap();
        let p = powers(sys, eta, speed, h);
        for k in 0..3 {
            integral[k] += 0.5 * dt * (p_prev[k] + p[k]);
        }
        p_prev = p;
        for (x, q) in x_prev.iter_mut().zip(sys.positions()) {
            assert!(
                (q.x - *x).abs() < 0.5 * l,
                "a particle wrapped in the window"
            );
            *x = q.x;
        }
        each(sys);
    }
    integral
}

/// The powers of one state of the sheared scene \[W\]: (walls' input $-\sum_w\mathbf F_w
/// \cdot\mathbf v_w$, the flow's input $\sum_i\gamma(\mathbf u - \mathbf v_i)\cdot\mathbf u +
/// \gamma_r(\boldsymbol\omega_f - \boldsymbol\omega_i)\cdot\boldsymbol\omega_f$, the drag's
/// dissipation $\sum_i\gamma|\mathbf v_i - \mathbf u|^2 + \gamma_r|\boldsymbol\omega_i -
/// \boldsymbol\omega_f|^2$), with Stokes $\gamma = 6\pi\eta R$, $\gamma_r = 8\pi\eta R^3$ and
/// the Couette flow written out here.
fn powers(sys: &System, eta: f64, speed: f64, h: f64) -> [f64; 3] {
    let w = sys.walls();
    let v = sys.velocities();
    let p_walls = -(w.force.upper.dot(v[w.particles.upper.start])
        + w.force.lower.dot(v[w.particles.lower.start]));
    let pi = std::f64::consts::PI;
    let (g, g_r) = (6.0 * pi * eta * R, 8.0 * pi * eta * R.powi(3));
    let omega_f = DVec3::new(0.0, 0.5 * speed / h, 0.0);
    let (mut p_flow, mut diss) = (0.0, 0.0);
    for i in 0..sys.n_mobile() {
        let u = DVec3::new(speed * sys.positions()[i].z / h, 0.0, 0.0);
        let (dv, dw) = (u - v[i], omega_f - sys.angular_velocities()[i]);
        p_flow += g * dv.dot(u) + g_r * dw.dot(omega_f);
        diss += g * dv.length_squared() + g_r * dw.length_squared();
    }
    [p_walls, p_flow, diss]
}

/// Energy balance in shear: over a window of 4000 steps after a start-up of 12000 (strain
/// 0.75; the chains are still forming, so the stored energy still falls), the energy put in
/// by the walls (through the contacts with wall spheres and through the solvent's flow,
/// which the walls drive) equals the drag's dissipation (translation and rotation) plus the
/// change of the stored energy `total_energy` (kinetic, rotational, magnetic free energy
/// with re-solved moments, Hertz), to 1 % of the dissipation. Powers are
/// integrated by the trapezoidal rule over the steps; dt = 2.5e-10 s is 1/90 of the Stokes
/// relaxation time, so velocity Verlet's energy error is far below the tolerance. Hertz
/// contacts without damping or friction: the drag is the only dissipation here (the
/// frictional, damped case is [`energy_balance_in_shear_with_friction_and_damping`]). The
/// open magnetic boundary's energy jumps when a particle wraps across a
/// periodic face: the test checks that none does in the window.
#[test]
fn energy_balance_in_shear() {
    let (speed, eta, h, l) = (0.25, 0.02, 4e-6, 5e-6);
    let mut sys = sheared(speed, MagneticBoundary::Open, 1);
    sys.run(12000, 1e-9, |_| {}).unwrap();
    let dt = 2.5e-10;
    let e0 = sys.total_energy();
    let integral = integrate_powers(&mut sys, dt, 4000, [eta, speed, h, l], |_| {});
    let de = sys.total_energy() - e0;
    let [w_walls, w_flow, diss] = integral;
    let input = w_walls + w_flow;
    let residual = input - diss - de;
    assert!(diss > 0.0);
    println!(
        "energy balance over {:.1e} s: walls {w_walls:.4e} J + flow {w_flow:.4e} J = \
         dissipation {diss:.4e} J + change {de:.4e} J, residual {residual:.3e} J ({:.2e} of the \
         dissipation); \
         max overlap {:.3e} R, open magnetic boundary",
        4000.0 * dt,
        residual / diss,
        sys.stress().max_relative_overlap
    );
    assert!(w_walls.abs() > 0.1 * diss, "the walls' contacts do work");
    assert!(residual.abs() < 1e-2 * diss, "{residual} of {diss}");
}

/// The energy budget of the sheared scene with the contact law `law` and viscosity `eta`
/// \[Pa s\] over a window of 4000 steps (dt = 2.5e-10 s) after a start-up of 24000 steps
/// (1e-9 s, below the recommended 1.4e-9 s of the frictional law; strain 1.5): (walls' input
/// including the flow's, drag dissipation, contact dissipation, change of the stored
/// energy `total_energy` + `tangential_spring_energy`, largest relative overlap), all \[J\]
/// but the last. Panics if a particle wraps across a periodic face in the window (the
/// open boundary's energy jumps there).
fn frictional_budget(law: HertzMindlin, eta: f64) -> [f64; 5] {
    let (speed, h, l) = (0.25, 4e-6, 5e-6);
    let mut sys = sheared_with(speed, MagneticBoundary::Open, 1, law, eta);
    sys.run(24000, 1e-9, |_| {}).unwrap();
    let dt = 2.5e-10;
    let stored = |s: &System| s.total_energy() + s.tangential_spring_energy();
    let (e0, c0) = (stored(&sys), sys.contact_dissipation());
    let mut max_overlap = 0.0f64;
    let integral = integrate_powers(&mut sys, dt, 4000, [eta, speed, h, l], |sys| {
        max_overlap = max_overlap.max(sys.contacts().max_relative_overlap);
    });
    let de = stored(&sys) - e0;
    let w_contacts = sys.contact_dissipation() - c0;
    let [w_walls, w_flow, w_drag] = integral;
    let input = w_walls + w_flow;
    let residual = input - w_drag - w_contacts - de;
    println!(
        "energy balance (mu = {}, e = {}, eta = {eta} Pa s) over {:.1e} s: walls {w_walls:.4e} J \
         + flow {w_flow:.4e} J = drag {w_drag:.4e} J + contacts {w_contacts:.4e} J + change \
         {de:.4e} J, residual {residual:.3e} J ({:.2e} of the dissipation); spring energy \
         {:.3e} J; max overlap {max_overlap:.3e} R, open magnetic boundary",
        law.friction(),
        law.restitution(),
        4000.0 * dt,
        residual / (w_drag + w_contacts),
        sys.tangential_spring_energy()
    );
    [input, w_drag, w_contacts, de, max_overlap]
}

/// Energy balance in shear with friction, and with friction and damping: the scene of
/// [`energy_balance_in_shear`] with `HertzMindlin` contacts ($Y = 10^8$ Pa, $\nu = 0.3$,
/// $\mu = 0.3$), first without damping (the contacts dissipate only by sliding), then with
/// restitution $e = 0.5$ (normal and tangential viscous damping as well). The window starts
/// later than the frictionless test's (strain 1.5 instead of 0.75): earlier, the drag
/// mostly dissipates the magnetic energy the coarsening structure releases, and the
/// contacts' share stays below 10 %. In both runs the energy put in by the walls (their
/// contacts, now with tangential forces, and the solvent's flow) equals the drag's
/// dissipation plus the contacts' (`System::contact_dissipation`, computed inside the
/// law) plus the change of the stored energy (`total_energy` plus the tangential springs'
/// `System::tangential_spring_energy`), to 1 % of the total dissipation (issue 11's
/// tolerance). The contacts' share of the dissipation is asserted above 10 % in both runs,
/// so leaving it out (the frictionless accounting) would miss the balance by ten times the
/// tolerance; in the run without damping that share is the sliding friction's alone. The
/// damping's own bookkeeping is checked where it is large, in a head-on collision
/// (`tests/friction.rs`). What is left is the time discretisation and the Mindlin spring's
/// non-conservative part ($k_t$ changes with the overlap at fixed elongation).
#[test]
fn energy_balance_in_shear_with_friction_and_damping() {
    let eta = 0.02;
    for restitution in [1.0, 0.5] {
        let law = HertzMindlin::new(1e8, 0.3, 0.3)
            .unwrap()
            .with_restitution(restitution)
            .unwrap();
        let [input, w_drag, w_contacts, de, _] = frictional_budget(law, eta);
        let diss = w_drag + w_contacts;
        let residual = input - diss - de;
        assert!(w_drag > 0.0 && w_contacts > 0.0);
        assert!(
            w_contacts > 0.1 * diss,
            "e = {restitution}: the contacts dissipate a sizeable share: {w_contacts} of {diss}"
        );
        assert!(
            residual.abs() < 1e-2 * diss,
            "e = {restitution}: {residual} of {diss}"
        );
    }
}

/// Serial and parallel (threads 1 and 2) runs give bitwise identical stress reports: the
/// sheared scene under the slab boundary (particle-mesh sums), 15 steps.
#[test]
fn stress_is_identical_with_one_and_two_threads() {
    let run = |threads: usize| {
        let mut sys = sheared(0.25, MagneticBoundary::Slab, threads);
        sys.run(15, 1e-9, |_| {}).unwrap();
        (sys.stress(), sys.walls())
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.0, two.0);
    assert_eq!(one.1, two.1);
    assert_eq!(one.0.magnetic_boundary, MagneticBoundary::Slab);
    assert!(one.0.magnetic.z_column() != DVec3::ZERO);
}

/// Rigid contacts (`Overdamped::rigid`): the contact part is the virial of the last
/// projection's pair constraint forces. Checked against the per-particle constraint forces
/// of `System::constraint_forces`, written as $-\frac1V\sum_i \mathbf F^c_i\otimes
/// \mathbf r_i$ (open box: every constraint force is internal, so the per-particle sum and
/// the pair sum are the same identity, in another order of summation); a chain of four
/// along a strong field along z is compressed along z, so $\sigma_{zz} < 0$ and it dominates.
/// Tolerance 1e-10 relative: rounding of two summation orders.
#[test]
fn rigid_contacts_stress_is_the_constraint_virial() {
    let pos: Vec<DVec3> = (0..4)
        .map(|k| {
            DVec3::new(
                if k % 2 == 0 { 0.02 } else { -0.02 } * R,
                0.0,
                k as f64 * 2.02 * R,
            )
        })
        .collect();
    let v = 1e-17;
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, 1.0))
        .fluid_volume(v)
        .dipoles(DipoleForce::new())
        .drag(Stokes::new(0.1).unwrap())
        .integrator(mrfluid::Overdamped::rigid(1e-4).unwrap())
        .build()
        .unwrap();
    let dt = sys.time_step().unwrap().recommended();
    for _ in 0..200 {
        sys.step(dt).unwrap();
    }
    let s = sys.stress();
    let mut expected = DMat3::ZERO;
    for (f, r) in sys.constraint_forces().iter().zip(sys.positions()) {
        expected -= outer(*f, *r) / v;
    }
    let contact = s.contact;
    let scale = max_abs(expected);
    assert!(scale > 0.0, "the chain is pressed together");
    assert!(
        max_abs(contact - expected) <= 1e-10 * scale,
        "{contact} vs {expected}"
    );
    assert!(contact.z_axis.z < 0.0 && contact.z_axis.z.abs() >= 0.9 * scale);
}
