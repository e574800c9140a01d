//! The stress tensor (`System::stress`, `mrfluid::stress`) and the walls' stress with the
//! solvent (`System::walls`): hand-computed virials, the affine strain derivative of the
//! contact energy, the open-boundary magnetic pair sum, the pure solvent between moving
//! walls, the virial against the wall stress in steady shear, the energy balance of steady
//! shear, virtual work of a chain between ideal poles, and thread parity.

use mrfluid::glam::{DMat3, DVec3};
use mrfluid::{
    dipole::dipole_force, Anderson, DipoleForce, FieldMethod, FluidVelocity, Hertz, HertzMindlin,
    MagneticBoundary, Material, SimBox, Stokes, System, Tanh, VelocityVerlet, VolumeSource, MU0,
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

/// Under the slab and pole boundaries the in-plane columns of the magnetic part are not
/// available (no lattice-sum virial), nor those of the drag in a periodic box: `None`, and
/// so is the total; the lever-z column is given.
#[test]
fn periodic_in_plane_magnetic_and_drag_columns_are_unavailable() {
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
        assert_eq!(s.magnetic.tensor(), None);
        assert_eq!(s.drag.tensor(), None);
        assert_eq!(s.total(), None);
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
