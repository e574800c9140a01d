//! Reproducibility of whole trajectories: the same seed of
//! `mrfluid::scene::random_suspension` gives bit-identical DEM runs (dipole + Hertz +
//! Stokes, overdamped, walls), also when the runs execute concurrently on other threads.
//!
//! Runs on several threads at once agree with a run on the main thread (nothing in a
//! `System` may depend on global or thread state), and with the `rayon` feature, dipole sums
//! split over 1-3 threads give the same trajectory as the serial sum, bit for bit.

mod dem_common;

use dem_common::{iron, ETA, NU, R, Y_SOFT};
use mrfluid::glam::DVec3;
use mrfluid::{DipoleForce, Hertz, Overdamped, SimBox, Stokes, System};

const STEPS: u64 = 40;

struct Trajectory {
    positions: Vec<DVec3>,
    velocities: Vec<DVec3>,
    moments: Vec<DVec3>,
    forces: Vec<DVec3>,
    time: f64,
    evaluations: usize,
}

fn run(seed: u64) -> Trajectory {
    run_with(seed, None)
}

/// With `threads = Some(n)`, the dipole sums run on `n` rayon threads (feature `rayon`).
fn run_with(seed: u64, threads: Option<usize>) -> Trajectory {
    let (lx, ly, gap, r_wall) = (6e-6, 6e-6, 5e-6, 0.5e-6);
    let pos = mrfluid::scene::random_suspension(0.2, R, lx, ly, r_wall, gap - r_wall, seed)
        .expect("valid scene");
    let sys = System::builder()
        .magnetic_particles(&pos, R, iron())
        .applied_field(DVec3::new(0.0, 0.0, 0.42))
        .sim_box(SimBox::slab(lx, ly, 0.0, gap).unwrap())
        .walls(2.0 * r_wall, r_wall)
        .dipoles(DipoleForce::new())
        .contacts(Hertz::new(Y_SOFT, NU).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new());
    #[cfg(feature = "rayon")]
    let sys = match threads {
        Some(n) => sys.field_operator(mrfluid::DirectSum::new().with_threads(n)),
        None => sys,
    };
    #[cfg(not(feature = "rayon"))]
    let _ = threads;
    let mut sys = sys.build().expect("valid system");
    let mut evaluations = 0;
    for _ in 0..STEPS {
        evaluations += sys.step(1e-8).expect("stable step").field_evaluations;
    }
    Trajectory {
        positions: sys.positions().to_vec(),
        velocities: sys.velocities().to_vec(),
        moments: sys.moments().to_vec(),
        forces: sys.forces().to_vec(),
        time: sys.time(),
        evaluations,
    }
}

/// Bitwise equality (`==` on f64 would also accept 0.0 == -0.0).
fn same_bits(a: &[DVec3], b: &[DVec3]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            x.to_array()
                .iter()
                .zip(y.to_array())
                .all(|(u, v)| u.to_bits() == v.to_bits())
        })
}

fn assert_identical(a: &Trajectory, b: &Trajectory) {
    assert!(same_bits(&a.positions, &b.positions), "positions differ");
    assert!(same_bits(&a.velocities, &b.velocities), "velocities differ");
    assert!(same_bits(&a.moments, &b.moments), "moments differ");
    assert!(same_bits(&a.forces, &b.forces), "forces differ");
    assert_eq!(a.time.to_bits(), b.time.to_bits());
    assert_eq!(a.evaluations, b.evaluations);
}

#[test]
fn same_seed_same_trajectory_bit_for_bit_on_any_thread() {
    let reference = run(5);
    // the run did something: particles moved (dipole attraction) and moments are non-zero
    let start = run_start(5);
    let moved = reference
        .positions
        .iter()
        .zip(&start)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(moved > 1e-3 * R, "largest displacement {moved:e} m");
    assert!(reference.moments.iter().all(|m| m.z > 0.0));

    assert_identical(&reference, &run(5));
    let concurrent: Vec<Trajectory> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..3).map(|_| s.spawn(|| run(5))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for t in &concurrent {
        assert_identical(&reference, t);
    }
    // a different seed is a different trajectory (the comparison can fail)
    let other = run(6);
    assert!(!same_bits(&reference.positions, &other.positions));
}

/// The initial positions of `run(seed)` (mobile particles only).
fn run_start(seed: u64) -> Vec<DVec3> {
    mrfluid::scene::random_suspension(0.2, R, 6e-6, 6e-6, 0.5e-6, 4.5e-6, seed).unwrap()
}

/// Serial and parallel dipole sums give bit-identical trajectories: each target's sum has a
/// fixed order whatever the thread split (`DirectSum::with_threads`).
#[cfg(feature = "rayon")]
#[test]
fn serial_and_parallel_field_sums_give_the_same_trajectory() {
    // DirectSum (open boundary) serial against 2 and 3 threads.
    let serial = run_with(11, Some(1));
    for threads in [2, 3] {
        let par = run_with(11, Some(threads));
        assert!(
            same_bits(&serial.positions, &par.positions),
            "{threads} threads: positions differ"
        );
        assert!(
            same_bits(&serial.moments, &par.moments),
            "{threads} threads: moments differ"
        );
        assert!(
            same_bits(&serial.forces, &par.forces),
            "{threads} threads: forces differ"
        );
        assert_eq!(serial.evaluations, par.evaluations);
    }
}

/// The laterally periodic sums (slab and ideal poles, particle-mesh Ewald) give
/// bit-identical trajectories for 1, 2 and 4 threads (`SystemBuilder::threads`).
#[cfg(feature = "rayon")]
#[test]
fn periodic_sums_give_the_same_trajectory_on_any_thread_count() {
    use mrfluid::MagneticBoundary;
    let run_periodic = |boundary: MagneticBoundary, threads: usize| {
        let (lx, ly, gap, r_wall) = (6e-6, 6e-6, 5e-6, 0.5e-6);
        let pos = mrfluid::scene::random_suspension(0.2, R, lx, ly, r_wall, gap - r_wall, 5)
            .expect("valid scene");
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, iron())
            .applied_field(DVec3::new(0.0, 0.0, 0.42))
            .sim_box(SimBox::slab(lx, ly, 0.0, gap).unwrap())
            .magnetic_boundary(boundary)
            .walls(2.0 * r_wall, r_wall)
            .dipoles(DipoleForce::new())
            .contacts(Hertz::new(Y_SOFT, NU).unwrap())
            .drag(Stokes::new(ETA).unwrap())
            .integrator(Overdamped::new())
            .threads(threads)
            .build()
            .expect("valid system");
        for _ in 0..5 {
            sys.step(1e-8).expect("stable step");
        }
        (
            sys.positions().to_vec(),
            sys.moments().to_vec(),
            sys.forces().to_vec(),
        )
    };
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let (p1, m1, f1) = run_periodic(boundary, 1);
        for threads in [2, 4] {
            let (p, m, f) = run_periodic(boundary, threads);
            assert!(
                same_bits(&p1, &p),
                "{boundary}, {threads} threads: positions differ"
            );
            assert!(
                same_bits(&m1, &m),
                "{boundary}, {threads} threads: moments differ"
            );
            assert!(
                same_bits(&f1, &f),
                "{boundary}, {threads} threads: forces differ"
            );
        }
    }
}
