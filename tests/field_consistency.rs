//! Every field method returns the same fields, bit for bit, from `fields` and from
//! `fields_and_forces` (and the same forces on repeated calls): the dynamics relies on it
//! when the self-consistent solve's last evaluation also delivers the dipole forces
//! (`System::step`), so that this saving cannot change a trajectory.

use mrfluid::field::periodic::{PeriodicSum, Periodicity};
use mrfluid::field::Kernel;
use mrfluid::glam::DVec3;
use mrfluid::{DirectSum, FastMultipole, FieldOperator};

/// Seeded random points in a 12 um cube (centre spacing about 1.3 um, 800 points) with
/// moments of random direction and magnitude; z in [1, 11] um for the slab geometries.
fn scene(n: usize) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut u = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let pos = (0..n)
        .map(|_| 1e-6 * DVec3::new(12.0 * u(), 12.0 * u(), 1.0 + 10.0 * u()))
        .collect();
    let mom = (0..n)
        .map(|_| 1e-13 * DVec3::new(u() - 0.5, u() - 0.5, u() + 0.5))
        .collect();
    (pos, mom)
}

fn operators() -> Vec<(String, Box<dyn FieldOperator>)> {
    let mut ops: Vec<(String, Box<dyn FieldOperator>)> =
        vec![("scalar".into(), Box::new(DirectSum::scalar()))];
    for k in [Kernel::Portable, Kernel::Avx2, Kernel::Avx512] {
        if let Ok(op) = DirectSum::with_kernel(k) {
            ops.push((k.name().into(), Box::new(op)));
            ops.push((
                format!("{}-2-threads", k.name()),
                Box::new(DirectSum::with_kernel(k).unwrap().with_threads(2)),
            ));
        }
    }
    for eps in [1e-3, 1e-6] {
        ops.push((
            format!("fmm {eps}"),
            Box::new(FastMultipole::new(eps).unwrap()),
        ));
        ops.push((
            format!("fmm {eps} 2 threads"),
            Box::new(FastMultipole::new(eps).unwrap().with_threads(2)),
        ));
    }
    let (lx, ly, z_lo, z_hi) = (12e-6, 12e-6, 0.0, 12e-6);
    for geo in [
        Periodicity::Slab { lx, ly, z_lo, z_hi },
        Periodicity::Poles { lx, ly, z_lo, z_hi },
        Periodicity::Full {
            lo: DVec3::ZERO,
            lengths: DVec3::splat(12e-6),
        },
    ] {
        for eps in [1e-3, 1e-6] {
            ops.push((
                format!("{geo:?} {eps}"),
                Box::new(PeriodicSum::new(geo, eps).unwrap()),
            ));
            ops.push((
                format!("{geo:?} {eps} uncached"),
                Box::new(PeriodicSum::new(geo, eps).unwrap().with_pair_cache(0)),
            ));
        }
    }
    ops
}

fn bits(v: &[DVec3]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|b| [b.x.to_bits(), b.y.to_bits(), b.z.to_bits()])
        .collect()
}

#[test]
fn fields_do_not_depend_on_whether_forces_are_asked_for() {
    let (pos, mom) = scene(800);
    let n = pos.len();
    for (name, mut op) in operators() {
        let (mut b1, mut b2, mut b3) = (
            vec![DVec3::ZERO; n],
            vec![DVec3::ZERO; n],
            vec![DVec3::ZERO; n],
        );
        let (mut f2, mut f3) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
        // first call with forces (a cold operator), then fields only, then both again
        op.fields_and_forces(&pos, &mom, &mut b2, &mut f2);
        op.fields(&pos, &mom, &mut b1);
        op.fields_and_forces(&pos, &mom, &mut b3, &mut f3);
        assert!(
            b1.iter().all(|b| b.is_finite() && *b != DVec3::ZERO),
            "{name}"
        );
        assert_eq!(
            bits(&b1),
            bits(&b2),
            "{name}: fields differ with forces (cold)"
        );
        assert_eq!(
            bits(&b1),
            bits(&b3),
            "{name}: fields differ with forces (warm)"
        );
        assert_eq!(bits(&f2), bits(&f3), "{name}: forces differ between calls");
    }
}

/// A direct sum that records its calls: whether forces were asked for, and a fingerprint
/// of the moments (their bits), so a test can see which evaluations repeated one.
#[derive(Debug)]
struct Recording {
    inner: DirectSum,
    calls: std::sync::Arc<std::sync::Mutex<Vec<(bool, u64)>>>,
}

fn fingerprint(moments: &[DVec3]) -> u64 {
    // FNV-1a over the bits: distinct moment sets give distinct values in practice
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for m in moments {
        for v in m.to_array() {
            h = (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

impl FieldOperator for Recording {
    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
        self.calls
            .lock()
            .unwrap()
            .push((false, fingerprint(moments)));
        self.inner.fields(positions, moments, fields);
    }
    fn fields_and_forces(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        self.calls
            .lock()
            .unwrap()
            .push((true, fingerprint(moments)));
        self.inner
            .fields_and_forces(positions, moments, fields, forces);
    }
    fn name(&self) -> &'static str {
        "recording direct sum"
    }
}

/// A DEM step takes the dipole forces from the moment solve's last field evaluation when
/// the solver expected it to be the last (Picard knows it; Anderson guesses from its
/// residuals). Checked: after every step the forces equal, bit for bit, a fresh evaluation
/// of all forces at the final state (so a trajectory is the one a separate force
/// evaluation would give, by induction over the steps); every step evaluated the forces
/// once; and the separate force evaluation (a call with the moments of the call before it)
/// was saved in most steps. Both solvers.
#[test]
fn dem_steps_take_the_forces_from_the_last_solve_evaluation() {
    use mrfluid::{
        Anderson, DipoleForce, Hertz, Material, Overdamped, Picard, SimBox, Stokes, System, Tanh,
        MU0,
    };
    let (r, lx, gap) = (0.5e-6, 6e-6, 5e-6);
    let pos = mrfluid::scene::random_suspension(0.2, r, lx, lx, r, gap - r, 7).unwrap();
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    for (solver, name) in [
        (
            mrfluid::SelfConsistentSolver::from(Anderson::new(1e-6, 5, 200).unwrap()),
            "anderson",
        ),
        (Picard::new(1e-3, 500).unwrap().into(), "picard"),
    ] {
        let calls = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut sys = System::builder()
            .magnetic_particles(&pos, r, iron.clone())
            .applied_field(DVec3::new(0.0, 0.0, 0.42))
            .sim_box(SimBox::slab(lx, lx, 0.0, gap).unwrap())
            .walls(2.0 * r, r)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(1e8, 0.3).unwrap())
            .drag(Stokes::new(0.1).unwrap())
            .integrator(Overdamped::new())
            .solver(solver)
            .field_operator(Recording {
                inner: DirectSum::new(),
                calls: calls.clone(),
            })
            .build()
            .unwrap();
        sys.step(1e-8).unwrap(); // the cold first step
        let steps = 30;
        let (mut saved, mut reported) = (0, 0);
        for _ in 0..steps {
            calls.lock().unwrap().clear();
            let report = sys.step(1e-8).unwrap();
            let log = calls.lock().unwrap().clone();
            reported += report.field_evaluations;
            assert_eq!(
                report.field_evaluations,
                log.len(),
                "{name}: evaluations reported"
            );
            assert_eq!(
                log.iter().filter(|c| c.0).count().min(1),
                1,
                "{name}: the forces were evaluated"
            );
            let repeated = log.windows(2).any(|w| w[1].0 && w[1].1 == w[0].1);
            saved += usize::from(!repeated);
            let forces = sys.forces().to_vec();
            let fresh = sys.update_forces().unwrap().to_vec();
            assert_eq!(
                bits(&forces),
                bits(&fresh),
                "{name}: forces differ from a fresh evaluation"
            );
        }
        // Picard knows its last evaluation: every step saves. Anderson's guess is right in
        // most steps of this scene (2-3 evaluations per step); half is a loose floor.
        let floor = if name == "picard" { steps } else { steps / 2 };
        eprintln!("{name}: saved in {saved} of {steps} steps, {reported} evaluations");
        assert!(saved >= floor, "{name}: saved the force evaluation in {saved} of {steps} steps ({reported} evaluations)");
    }
}
