//! The lattice-sum virial of the periodic dipole sums (`FieldOperator::lattice_virial`,
//! `PeriodicSum::strain_derivative`): the in-plane strain derivative of the dipole energy
//! at fixed moments, checked by computations written differently.
//!
//! - central differences of the energy $U = -\frac12\sum_i\mathbf m_i\cdot\mathbf B_i$ in the
//!   periods $L_x$, $L_y$ (the diagonal);
//! - the rotation identity $D_{yx} - D_{xy} = \sum_i(m_{i,x}B_{i,y} - m_{i,y}B_{i,x})$ (the
//!   antisymmetric part; turning everything about $z$ leaves the energy unchanged);
//! - independence of the Ewald splitting parameter (all parts together);
//! - a 45° rotated supercell of a square cell, where the shear $D_{xy} + D_{yx}$ of the
//!   original becomes a diagonal entry (the off-diagonal parts, from other wave vectors);
//! - the mesh against the plain wave-vector sum;
//! - through `System::stress`: a compact cluster in a wide slab against the open
//!   boundary's pair virial (all nine entries, the rotation identity for sigma_zx,
//!   sigma_zy included), and the strain derivative of the magnetic free energy with the
//!   moments re-solved in every strained cell;
//! - the near-contact correction's pairs (central differences and the rotation identity).

use mrfluid::field::periodic::{PeriodicSum, Periodicity, Reciprocal};
use mrfluid::glam::{DMat2, DMat3, DVec3};
use mrfluid::{
    Anderson, DipoleForce, FieldOperator, MagneticBoundary, Material, SimBox, System, Tanh, MU0,
};

const R: f64 = 0.5e-6;

/// A small deterministic generator (splitmix64) for the scenes.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n` spheres of radius R in [0, lx) x [0, ly) x (z_lo + R, z_hi - R), at least 2R apart
/// (minimum image in x, y), with moments of 1e-13 A m^2 scale, mostly along z.
fn scene(n: usize, lx: f64, ly: f64, h: f64, seed: u64) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut rng = Rng(seed);
    let mut pos: Vec<DVec3> = Vec::new();
    while pos.len() < n {
        let p = DVec3::new(
            lx * rng.next(),
            ly * rng.next(),
            R + (h - 2.0 * R) * rng.next(),
        );
        let ok = pos.iter().all(|q| {
            let mut d = p - *q;
            d.x -= lx * (d.x / lx).round();
            d.y -= ly * (d.y / ly).round();
            d.length() >= 2.0 * R
        });
        if ok {
            pos.push(p);
        }
    }
    let mom = (0..n)
        .map(|_| {
            1e-13
                * DVec3::new(
                    0.6 * (rng.next() - 0.5),
                    0.6 * (rng.next() - 0.5),
                    1.0 + 0.3 * rng.next(),
                )
        })
        .collect();
    (pos, mom)
}

fn geometry(slab: bool, lx: f64, ly: f64, h: f64) -> Periodicity {
    if slab {
        Periodicity::Slab {
            lx,
            ly,
            z_lo: 0.0,
            z_hi: h,
        }
    } else {
        Periodicity::Poles {
            lx,
            ly,
            z_lo: 0.0,
            z_hi: h,
        }
    }
}

/// The reference sum with a fixed real-space cut-off (so alpha does not change with the
/// period in a finite difference).
fn reference(g: Periodicity, cutoff: f64) -> PeriodicSum {
    PeriodicSum::reference(g)
        .unwrap()
        .with_cutoff(cutoff)
        .unwrap()
}

fn energy(op: &mut PeriodicSum, pos: &[DVec3], mom: &[DVec3]) -> f64 {
    let mut b = vec![DVec3::ZERO; pos.len()];
    op.fields(pos, mom, &mut b);
    -0.5 * mom.iter().zip(&b).map(|(m, b)| m.dot(*b)).sum::<f64>()
}

fn fields(op: &mut PeriodicSum, pos: &[DVec3], mom: &[DVec3]) -> Vec<DVec3> {
    let mut b = vec![DVec3::ZERO; pos.len()];
    op.fields(pos, mom, &mut b);
    b
}

fn max_abs2(m: DMat2) -> f64 {
    m.x_axis
        .abs()
        .max_element()
        .max(m.y_axis.abs().max_element())
}

/// Central differences (step 1e-5 relative) of `energy_at(lx', ly', positions')` in L_x and
/// L_y, the positions scaled with the periods: (dU/d eps_xx, dU/d eps_yy).
fn period_derivatives(
    lx: f64,
    ly: f64,
    pos: &[DVec3],
    mut energy_at: impl FnMut(f64, f64, &[DVec3]) -> f64,
) -> (f64, f64) {
    let step = 1e-5;
    let mut strained = |ax: usize, s: f64| -> f64 {
        let (fx, fy) = if ax == 0 {
            (1.0 + s, 1.0)
        } else {
            (1.0, 1.0 + s)
        };
        let p: Vec<DVec3> = pos
            .iter()
            .map(|r| DVec3::new(r.x * fx, r.y * fy, r.z))
            .collect();
        energy_at(lx * fx, ly * fy, &p)
    };
    let xx = (strained(0, step) - strained(0, -step)) / (2.0 * step);
    let yy = (strained(1, step) - strained(1, -step)) / (2.0 * step);
    (xx, yy)
}

/// Central differences of the energy in L_x and L_y (positions scaled with the period)
/// equal D_xx and D_yy: slab (layer correction and uniform-field term included) and ideal
/// poles, plain wave-vector sum. Step 1e-5 relative: truncation about 1e-10 and rounding
/// about 1e-11 of U per unit strain; the Ewald sums are converged to about 1e-14. Tolerance
/// 1e-7 of |U|.
#[test]
fn diagonal_is_the_derivative_of_the_energy_in_the_periods() {
    let (lx, ly, h) = (3.1e-6, 2.7e-6, 2.9e-6);
    let (pos, mom) = scene(7, lx, ly, h, 11);
    let cutoff = 1.6e-6;
    for slab in [true, false] {
        let mut op = reference(geometry(slab, lx, ly, h), cutoff);
        let u0 = energy(&mut op, &pos, &mom);
        let d = op.lattice_virial(&pos, &mom).expect("periodic");
        let (fd_xx, fd_yy) = period_derivatives(lx, ly, &pos, |lx, ly, p| {
            energy(&mut reference(geometry(slab, lx, ly, h), cutoff), p, &mom)
        });
        let tol = 1e-7 * u0.abs();
        assert!(
            (d.x_axis.x - fd_xx).abs() < tol && (d.y_axis.y - fd_yy).abs() < tol,
            "slab {slab}: D = {d:?}, differences {fd_xx:e}, {fd_yy:e}, U = {u0:e}"
        );
        // not a trivially small number: the strain derivative is of the order of U
        assert!(fd_xx.abs() > 1e-3 * u0.abs());
    }
}

/// Turning the whole system about z changes nothing (slab and poles alike), so the
/// antisymmetric part of D equals the moments' torque term sum_i (m_x B_y - m_y B_x). The
/// real-space pair virial and the k.m term of the wave-vector sum make it; tolerance 1e-9
/// of the largest entry (sums converged to 1e-14).
#[test]
fn antisymmetric_part_is_the_torque_of_the_dipolar_fields() {
    let (lx, ly, h) = (3.1e-6, 2.7e-6, 2.9e-6);
    let (pos, mom) = scene(8, lx, ly, h, 5);
    for slab in [true, false] {
        let mut op = reference(geometry(slab, lx, ly, h), 1.4e-6);
        let b = fields(&mut op, &pos, &mom);
        let d = op.lattice_virial(&pos, &mom).unwrap();
        let torque: f64 = mom.iter().zip(&b).map(|(m, b)| m.x * b.y - m.y * b.x).sum();
        let anti = d.x_axis.y - d.y_axis.x; // D_yx - D_xy
        assert!(
            (anti - torque).abs() < 1e-9 * max_abs2(d),
            "slab {slab}: D_yx - D_xy = {anti:e}, torque term {torque:e}"
        );
        assert!(
            torque.abs() > 1e-4 * max_abs2(d),
            "the scene has a torque term"
        );
    }
}

/// The split between real and reciprocal space is arbitrary: D does not depend on the
/// real-space cut-off (alpha = 6.2 / r_c). Tolerance 1e-9 of the largest entry.
#[test]
fn does_not_depend_on_the_ewald_splitting() {
    let (lx, ly, h) = (3.1e-6, 2.7e-6, 2.9e-6);
    let (pos, mom) = scene(8, lx, ly, h, 23);
    for slab in [true, false] {
        let g = geometry(slab, lx, ly, h);
        let a = reference(g, 1.2e-6).lattice_virial(&pos, &mom).unwrap();
        let b = reference(g, 2.2e-6).lattice_virial(&pos, &mom).unwrap();
        assert!(
            max_abs2(a - b) < 1e-9 * max_abs2(a),
            "slab {slab}: {a:?} vs {b:?}"
        );
    }
}

/// A square cell of side L holds the rotated square cell of side sqrt(2) L spanned by
/// (L, L) and (-L, L), with two copies of the particles. In that cell, turned by -45°
/// (moments with it), the lattice is axis-aligned again and its D' = 2 Q D Q^T (twice the
/// energy; Q the rotation): D'_xx = D_xx + D_yy + D_xy + D_yx, D'_yy = D_xx + D_yy - D_xy -
/// D_yx. The shear entries of D, from the cell's wave vectors, are checked by the
/// diagonal ones of other wave vectors. Tolerance 1e-8 of the largest entry.
#[test]
fn shear_entries_agree_with_a_rotated_supercell() {
    let l = 3.0e-6;
    let h = 2.9e-6;
    let (pos, mom) = scene(6, l, l, h, 8);
    let c = std::f64::consts::FRAC_1_SQRT_2;
    // rotation by -45 degrees about z: x' = c (x + y), y' = c (y - x)
    let rot = |v: DVec3| DVec3::new(c * (v.x + v.y), c * (v.y - v.x), v.z);
    let side = 2f64.sqrt() * l;
    let mut pos2 = Vec::new();
    let mut mom2 = Vec::new();
    for (p, m) in pos.iter().zip(&mom) {
        for shift in [0.0, l] {
            let q = rot(*p + DVec3::new(shift, 0.0, 0.0));
            pos2.push(DVec3::new(q.x.rem_euclid(side), q.y.rem_euclid(side), q.z));
            mom2.push(rot(*m));
        }
    }
    for slab in [true, false] {
        let d = reference(geometry(slab, l, l, h), 1.4e-6)
            .lattice_virial(&pos, &mom)
            .unwrap();
        let d2 = reference(geometry(slab, side, side, h), 1.4e-6)
            .lattice_virial(&pos2, &mom2)
            .unwrap();
        let (xx, yy, xy, yx) = (d.x_axis.x, d.y_axis.y, d.y_axis.x, d.x_axis.y);
        let want_xx = xx + yy + xy + yx;
        let want_yy = xx + yy - xy - yx;
        let tol = 1e-8 * max_abs2(d2);
        assert!(
            (d2.x_axis.x - want_xx).abs() < tol && (d2.y_axis.y - want_yy).abs() < tol,
            "slab {slab}: D = {d:?}, rotated supercell {d2:?}"
        );
        // the scene has a shear entry worth checking
        assert!((xy + yx).abs() > 1e-3 * max_abs2(d));
    }
}

/// The mesh (particle-mesh Ewald, requested field accuracy 1e-7) against the plain sum:
/// the strain derivative to 1e-5 of its largest entry (the mesh's energy error is of the
/// order of the field error; its wave vectors' share of D is a fraction of the whole); and
/// bit for bit the same on one and two threads.
#[test]
fn mesh_agrees_with_the_plain_sum() {
    let (lx, ly, h) = (4.1e-6, 3.7e-6, 3.3e-6);
    let (pos, mom) = scene(20, lx, ly, h, 3);
    for slab in [true, false] {
        let g = geometry(slab, lx, ly, h);
        let want = PeriodicSum::reference(g)
            .unwrap()
            .lattice_virial(&pos, &mom)
            .unwrap();
        let mut by_threads = Vec::new();
        for threads in [1, 2] {
            let op = PeriodicSum::new(g, 1e-7)
                .unwrap()
                .with_reciprocal(Reciprocal::Mesh);
            #[cfg(feature = "rayon")]
            let op = op.with_threads(threads);
            let got = { op }.lattice_virial(&pos, &mom).unwrap();
            assert!(
                max_abs2(got - want) < 1e-5 * max_abs2(want),
                "slab {slab}, {threads} threads: {got:?} vs {want:?}"
            );
            by_threads.push(got);
        }
        // every part is summed in a fixed order: the same bits on 1 and 2 threads
        #[cfg(feature = "rayon")]
        assert_eq!(by_threads[0], by_threads[1], "slab {slab}");
    }
}

fn iron() -> Material {
    Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap()
}

/// Through `System::stress`: four touching spheres (a bent chain and a neighbour) in the
/// middle of a slab cell 40 um wide, the same spheres in an open box. The slab's images
/// are 40 um away, so their share of the stress is of order (2 um / 40 um)^3 ~ 1e-4: all
/// nine entries of the magnetic part (volume-normalised alike) agree to 2e-3 of the
/// largest; sigma_zx and sigma_zy, from the rotation identity under the slab, included.
#[test]
fn wide_slab_matches_the_open_pair_virial() {
    let (l, h) = (40e-6, 6e-6);
    let c = DVec3::new(0.5 * l, 0.5 * l, 0.5 * h);
    let pos = [
        c + DVec3::new(0.0, 0.0, -1.0e-6),
        c + DVec3::new(0.2e-6, 0.1e-6, 0.0),
        c + DVec3::new(0.5e-6, 0.2e-6, 0.95e-6),
        c + DVec3::new(1.2e-6, -0.2e-6, 0.1e-6),
    ];
    let field = DVec3::new(0.03, 0.01, 0.1);
    let v = l * l * h;
    let build = |boundary: MagneticBoundary| {
        let b = System::builder()
            .magnetic_particles(&pos, R, iron())
            .applied_field(field)
            .dipoles(DipoleForce::new())
            .solver(Anderson::new(1e-12, 10, 200).unwrap());
        let b = match boundary {
            MagneticBoundary::Open => b.fluid_volume(v),
            _ => b
                .sim_box(SimBox::slab(l, l, 0.0, h).unwrap())
                .magnetic_boundary(boundary),
        };
        let mut sys = b.build().unwrap();
        sys.update_forces().unwrap();
        sys
    };
    let open = build(MagneticBoundary::Open).stress();
    let slab = build(MagneticBoundary::Slab).stress();
    let a = open.magnetic.tensor().unwrap();
    let b = slab
        .magnetic
        .tensor()
        .expect("the slab's magnetic part has its whole tensor");
    let scale = [a.x_axis, a.y_axis, a.z_axis]
        .iter()
        .map(|c| c.abs().max_element())
        .fold(0.0, f64::max);
    let diff: DMat3 = a - b;
    let err = [diff.x_axis, diff.y_axis, diff.z_axis]
        .iter()
        .map(|c| c.abs().max_element())
        .fold(0.0, f64::max);
    assert!(err < 2e-3 * scale, "open {a:?}\nslab {b:?}");
    // the in-plane block is not trivially small, and sigma_zx differs from sigma_xz
    assert!(a.x_axis.x.abs() > 1e-2 * scale && (a.x_axis.z - a.z_axis.x).abs() > 1e-6 * scale);
}

/// Between ideal poles the magnetic part has its lever-z column and its in-plane block,
/// but no sigma_zx, sigma_zy (a tilt is not a strain the poles allow): `tensor()` is
/// `None`, `in_plane()` is D / V of the operator (the system runs the mesh at its default accuracy: 1e-4 of the largest entry against the plain sum).
#[test]
fn poles_give_the_in_plane_block_and_no_tilt_entries() {
    let (l, h) = (3e-6, 3e-6);
    let pos = [
        DVec3::new(1.5e-6, 1.5e-6, 1.0e-6),
        DVec3::new(1.6e-6, 1.5e-6, 2.05e-6),
    ];
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .sim_box(SimBox::slab(l, l, 0.0, h).unwrap())
        .magnetic_boundary(MagneticBoundary::Poles)
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .dipoles(DipoleForce::new())
        .solver(Anderson::new(1e-12, 10, 200).unwrap())
        .build()
        .unwrap();
    sys.update_forces().unwrap();
    let s = sys.stress();
    assert_eq!(s.magnetic.tensor(), None);
    let block = s.magnetic.in_plane().expect("poles: in-plane block");
    let mut op = PeriodicSum::reference(geometry(false, l, l, h)).unwrap();
    let d = op.lattice_virial(&pos, sys.moments()).unwrap() * (1.0 / (l * l * h));
    assert!(
        max_abs2(block - d) < 1e-4 * max_abs2(d),
        "{block:?} vs {d:?}"
    );
    // two spheres stacked along the field, the upper one 0.1 um further in x: the lateral
    // images repel (sigma_yy < 0), and the pair's own attraction, tilted in x, adds a
    // tension F (dx)^2 / (d V) of about 3 Pa to sigma_xx only (measured: +1.8 and -1.2 Pa)
    assert!(
        block.y_axis.y < 0.0 && block.x_axis.x > block.y_axis.y + 1.0,
        "{block:?}"
    );
    assert!(
        block.x_axis.y.abs() < 1e-9 * block.x_axis.x.abs(),
        "no shear: y is a mirror plane"
    );
}

/// With the near-contact correction (`NearContactSum`, gap cut-off 1 R, particle
/// susceptibility chi_p = 3 chi / (chi + 3) of chi = 5.7) around
/// the plain sums: the corrected pairs add -dF (x) r, the (particle, pole image) pairs half
/// of it in the plane. Checked as above: central differences of the corrected energy in
/// L_x, L_y (tolerance 1e-7 of |U|; the table's interpolant is smooth, its force its
/// derivative) and the rotation identity with the corrected fields (1e-9).
#[test]
fn near_contact_correction_adds_its_pair_virial() {
    use mrfluid::near_contact::NearContact;
    let (lx, ly, h) = (3.1e-6, 2.7e-6, 2.9e-6);
    let (pos, mom) = scene(8, lx, ly, h, 11);
    let cutoff = 1.6e-6;
    for slab in [true, false] {
        let op_for = |lx: f64, ly: f64| {
            let sim_box = SimBox::slab(lx, ly, 0.0, h).unwrap();
            let inner = Box::new(reference(geometry(slab, lx, ly, h), cutoff));
            let op = NearContact::new(1.0)
                .unwrap()
                .wrap(inner, R, 3.0 * 5.7 / 8.7, sim_box)
                .unwrap();
            if slab {
                op
            } else {
                op.with_ideal_poles(0.0, h).unwrap()
            }
        };
        let energy_of = |op: &mut dyn FieldOperator, p: &[DVec3]| -> f64 {
            let mut b = vec![DVec3::ZERO; p.len()];
            op.fields(p, &mom, &mut b);
            -0.5 * mom.iter().zip(&b).map(|(m, b)| m.dot(*b)).sum::<f64>()
        };
        let mut op = op_for(lx, ly);
        let u0 = energy_of(&mut op, &pos);
        let d = op.lattice_virial(&pos, &mom).unwrap();
        let mut plain = reference(geometry(slab, lx, ly, h), cutoff);
        let d_plain = plain.lattice_virial(&pos, &mom).unwrap();
        assert!(
            max_abs2(d - d_plain) > 1e-3 * max_abs2(d),
            "the scene has corrected pairs"
        );
        let (fd_xx, fd_yy) =
            period_derivatives(lx, ly, &pos, |lx, ly, p| energy_of(&mut op_for(lx, ly), p));
        let tol = 1e-7 * u0.abs();
        assert!(
            (d.x_axis.x - fd_xx).abs() < tol && (d.y_axis.y - fd_yy).abs() < tol,
            "slab {slab}: D = {d:?}, differences {fd_xx:e}, {fd_yy:e}, U = {u0:e}"
        );
        let mut b = vec![DVec3::ZERO; pos.len()];
        op.fields(&pos, &mom, &mut b);
        let torque: f64 = mom.iter().zip(&b).map(|(m, b)| m.x * b.y - m.y * b.x).sum();
        let anti = d.x_axis.y - d.y_axis.x;
        assert!(
            (anti - torque).abs() < 1e-9 * max_abs2(d),
            "slab {slab}: {anti:e} vs {torque:e}"
        );
    }
}

/// The stress is the strain derivative of the free energy with the moments re-solved: for
/// six iron spheres (tanh law, chi = 5.7) in an oblique field, the magnetic part's
/// sigma_xx V and sigma_yy V of `System::stress` equal central differences of
/// `System::magnetic_free_energy` over systems built in cells stretched by 1 +- 1e-5 in x
/// (or y), each solved to 1e-13 (the exact Ewald sums: `FieldMethod::Direct`). The free
/// energy is stationary in the moments, so the derivative at fixed moments (the lattice
/// virial) is the whole derivative; solver residuals enter squared. Slab and ideal poles;
/// tolerance 1e-6 of the free energy's dipolar scale |U| (truncation about 1e-10).
#[test]
fn magnetic_stress_is_the_free_energy_derivative_with_resolved_moments() {
    use mrfluid::FieldMethod;
    let (lx, ly, h) = (3.3e-6, 2.9e-6, 3.1e-6);
    let (pos, _) = scene(6, lx, ly, h, 17);
    let field = DVec3::new(0.04, -0.02, 0.1);
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let build = |lx: f64, ly: f64, p: &[DVec3]| {
            let mut sys = System::builder()
                .magnetic_particles(p, R, iron())
                .sim_box(SimBox::slab(lx, ly, 0.0, h).unwrap())
                .magnetic_boundary(boundary)
                .field_method(FieldMethod::Direct)
                .applied_field(field)
                .dipoles(DipoleForce::new())
                .solver(Anderson::new(1e-13, 10, 400).unwrap())
                .build()
                .unwrap();
            sys.update_forces().unwrap();
            sys
        };
        let sys = build(lx, ly, &pos);
        let s = sys.stress();
        let block = s.magnetic.in_plane().unwrap() * s.volume;
        let u_dip: f64 = {
            // the dipolar energy scale -1/2 sum m.B_dip from the operator
            let mut op =
                PeriodicSum::reference(geometry(boundary == MagneticBoundary::Slab, lx, ly, h))
                    .unwrap();
            energy(&mut op, &pos, sys.moments())
        };
        let (fd_xx, fd_yy) = period_derivatives(lx, ly, &pos, |lx, ly, p| {
            build(lx, ly, p).magnetic_free_energy()
        });
        let tol = 1e-6 * u_dip.abs();
        assert!(
            (block.x_axis.x - fd_xx).abs() < tol && (block.y_axis.y - fd_yy).abs() < tol,
            "{boundary}: V sigma = {block:?}, free-energy differences {fd_xx:e}, {fd_yy:e}, U = {u_dip:e}"
        );
        assert!(fd_xx.abs() > 1e-3 * u_dip.abs());
    }
}

/// The mesh's strain derivative follows the requested field accuracy (the knob of
/// `PeriodicSum::new`), measured in the natural unit of a strain derivative, the dipolar
/// energy |U| of the cell: at 1e-3, 1e-5 and 1e-7, on 40 spheres of the slab and the pole
/// cells, its largest deviation from the plain sum stays below 10 times the accuracy times
/// |U|, and falls with the accuracy. Measured (printed): 0.2-0.6 times for the slab, 5-9
/// times between ideal poles (docs/performance.md: ask the poles for a tenth of the stress
/// accuracy wanted).
#[test]
fn mesh_error_follows_the_requested_accuracy() {
    let (lx, ly, h) = (6.1e-6, 5.7e-6, 4.3e-6);
    let (pos, mom) = scene(40, lx, ly, h, 29);
    for slab in [true, false] {
        let g = geometry(slab, lx, ly, h);
        let mut reference = PeriodicSum::reference(g).unwrap();
        let want = reference.lattice_virial(&pos, &mom).unwrap();
        let u = energy(&mut reference, &pos, &mom).abs();
        let mut previous = f64::INFINITY;
        for acc in [1e-3, 1e-5, 1e-7] {
            let got = PeriodicSum::new(g, acc)
                .unwrap()
                .lattice_virial(&pos, &mom)
                .unwrap();
            let err = max_abs2(got - want);
            eprintln!(
                "slab {slab}: accuracy {acc:e}: error of D {:.2e} of |D|, {:.2e} of |U|",
                err / max_abs2(want),
                err / u
            );
            assert!(
                err < 10.0 * acc * u,
                "slab {slab}, accuracy {acc:e}: {err:e} of {u:e}"
            );
            assert!(
                err < 0.1 * previous,
                "slab {slab}: no convergence at {acc:e}"
            );
            previous = err;
        }
    }
}
