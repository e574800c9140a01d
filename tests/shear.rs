//! The shear protocols (`mrfluid::shear`): the statistics on synthetic series with known
//! answers, the Bingham fit and the Mason number against independent computations, pure
//! solvent between the walls, the typed errors, and a magnetic chain between ideal poles.

use mrfluid::glam::DVec3;
use mrfluid::rng::Rng;
use mrfluid::shear::{
    bingham_fit, block_average, detect_transient, mason_number, sphere_contrast, ShearError,
    ShearProtocol,
};
use mrfluid::{
    FrohlichKennelly, Hertz, HertzMindlin, MagneticBoundary, Material, Overdamped, SimBox, Stokes,
    System, MU0,
};

/// A stationary AR(1) series x_{t+1} = phi x_t + e_t, e_t ~ N(0, 1), started from its
/// stationary distribution.
fn ar1(n: usize, phi: f64, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    let mut x = rng.normal() / (1.0 - phi * phi).sqrt();
    (0..n)
        .map(|_| {
            let y = x;
            x = phi * x + rng.normal();
            y
        })
        .collect()
}

/// Exact variance of the mean of n samples of that series, from its autocovariance
/// C(k) = phi^k / (1 - phi^2) summed term by term: Var = (1/n^2) sum_{i,j} C(|i - j|).
fn ar1_variance_of_mean(n: usize, phi: f64) -> f64 {
    let c0 = 1.0 / (1.0 - phi * phi);
    let mut sum = n as f64 * c0;
    let mut ck = c0;
    for k in 1..n {
        ck *= phi;
        sum += 2.0 * (n - k) as f64 * ck;
    }
    sum / (n as f64 * n as f64)
}

#[test]
fn block_averaging_recovers_the_error_of_the_mean_of_an_ar1_series() {
    let (n, phi) = (1usize << 16, 0.9);
    let exact = ar1_variance_of_mean(n, phi).sqrt();
    let seeds = 10;
    let mut ratio_sum = 0.0;
    for seed in 0..seeds {
        let y = ar1(n, phi, 100 + seed);
        let b = block_average(&y).unwrap();
        // the mean is the plain mean of all samples (summed differently here)
        let mean = y.iter().fold(0.0, |a, v| a + v) / n as f64;
        assert!((b.mean - mean).abs() < 1e-12 * (1.0 + mean.abs()));
        assert!(b.plateau, "seed {seed}: no plateau, levels {:?}", b.levels);
        // the correlation time is -1/ln(0.9) = 9.5 samples: the plateau starts at blocks
        // of a few correlation times (the variance of a block mean approaches its
        // asymptote as 1 - O(tau/b)), far below the 8-block end
        assert!(
            b.block_size >= 16 && b.block_size <= 2048,
            "block {}",
            b.block_size
        );
        ratio_sum += b.error / exact;
        // single samples underestimate the error by sqrt((1 + phi)/(1 - phi)) = 4.4
        assert!(b.levels[0].error < 0.3 * exact);
    }
    let ratio = ratio_sum / seeds as f64;
    // Each estimate has a relative uncertainty 1/sqrt(2 (n_b - 1)) of a few % at the
    // plateau (n_b ~ 500-2000 blocks), so the mean of 10 is good to ~1 %; the rule stops
    // where the next levels rise by less than that uncertainty, a bias of up to ~5 % low
    // for an AR(1) series (its block variance approaches the asymptote as 1 - 2 tau/b).
    // Tolerance: -10 % / +5 %.
    assert!(
        ratio > 0.90 && ratio < 1.05,
        "estimated/exact error = {ratio}"
    );
}

#[test]
fn block_averaging_of_a_constant_series_has_zero_error() {
    let b = block_average(&[3.25; 100]).unwrap();
    assert_eq!(b.mean, 3.25);
    assert_eq!(b.error, 0.0);
    assert!(b.plateau);
    assert_eq!(b.block_size, 1);
}

#[test]
fn mser_cuts_an_exponential_start_up_where_it_sinks_into_the_noise() {
    // y = A exp(-i / tau) + sigma e_i around a plateau of 0
    let (n, a, tau, sigma) = (10_000usize, 20.0, 100.0, 1.0);
    let mut cuts = Vec::new();
    for seed in 0..5 {
        let mut rng = Rng::new(7 + seed);
        let y: Vec<f64> = (0..n)
            .map(|i| a * (-(i as f64) / tau).exp() + sigma * rng.normal())
            .collect();
        let t = detect_transient(&y).unwrap();
        assert!(t.settled);
        let d = t.discarded;
        cuts.push(d);
        // MSER keeps cutting while a batch of 5 stands out of the batch noise sigma/sqrt(5):
        // the cut is near tau ln(A sqrt(5) / sigma) = 380 samples; a factor 2 either way
        assert!((150..=800).contains(&d), "seed {seed}: cut {d}");
        let kept = &y[d..];
        let se = sigma / (kept.len() as f64).sqrt();
        let mean_kept = kept.iter().sum::<f64>() / kept.len() as f64;
        // what remains of the transient adds A tau e^{-d/tau}/n (about 1 standard error at
        // the cut) to the noise of the mean: within 5 standard errors of the plateau
        assert!(
            mean_kept.abs() < 5.0 * se,
            "seed {seed}: {mean_kept} vs se {se}"
        );
        // without the cut the mean is biased by A tau / n = 0.2 = 20 standard errors
        let mean_all = y.iter().sum::<f64>() / n as f64;
        assert!(mean_all > 10.0 * se, "uncut mean {mean_all}");
    }
    // a series that decays through the whole run has not settled
    let slow: Vec<f64> = (0..1000).map(|i| (-(i as f64) / 2000.0).exp()).collect();
    let t = detect_transient(&slow).unwrap();
    assert!(!t.settled);
    assert_eq!(t.discarded, 500);
}

#[test]
fn bingham_fit_recovers_exact_lines_and_its_errors_are_the_least_squares_ones() {
    let rates = [10.0, 20.0, 50.0, 100.0, 200.0, 400.0];
    let (tau_y, eta_pl) = (120.0, 0.35);
    let exact: Vec<f64> = rates.iter().map(|g| tau_y + eta_pl * g).collect();
    let fit = bingham_fit(&rates, &exact, None).unwrap();
    // exact data: recovered to rounding (values ~ 1e2)
    assert!((fit.yield_stress - tau_y).abs() < 1e-11);
    assert!((fit.plastic_viscosity - eta_pl).abs() < 1e-13);
    assert!(fit.yield_stress_error < 1e-10 && fit.plastic_viscosity_error < 1e-12);
    assert!(!fit.weighted);

    // weighted errors against Cramer's rule on the uncentred normal equations
    let sig = [1.0, 2.0, 1.5, 3.0, 2.5, 4.0];
    let fit = bingham_fit(&rates, &exact, Some(&sig)).unwrap();
    let (mut s, mut sx, mut sxx) = (0.0, 0.0, 0.0);
    for (x, e) in rates.iter().zip(&sig) {
        let w = 1.0 / (e * e);
        s += w;
        sx += w * x;
        sxx += w * x * x;
    }
    let det = s * sxx - sx * sx;
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    // two algebraically equal forms: agree to rounding (1e-12)
    assert!(rel(fit.yield_stress_error, (sxx / det).sqrt()) < 1e-12);
    assert!(rel(fit.plastic_viscosity_error, (s / det).sqrt()) < 1e-12);
    assert!(rel(fit.covariance, -sx / det) < 1e-12);

    // Monte Carlo: the scatter of the fitted parameters over noisy realizations equals the
    // reported errors
    let mut rng = Rng::new(2024);
    let trials = 400;
    let (mut m1, mut m2, mut p1, mut p2) = (0.0, 0.0, 0.0, 0.0);
    for _ in 0..trials {
        let noisy: Vec<f64> = exact
            .iter()
            .zip(&sig)
            .map(|(y, e)| y + e * rng.normal())
            .collect();
        let f = bingham_fit(&rates, &noisy, Some(&sig)).unwrap();
        m1 += f.yield_stress;
        m2 += f.yield_stress * f.yield_stress;
        p1 += f.plastic_viscosity;
        p2 += f.plastic_viscosity * f.plastic_viscosity;
    }
    let nt = trials as f64;
    let sd_tau = (m2 / nt - (m1 / nt).powi(2)).sqrt() * (nt / (nt - 1.0)).sqrt();
    let sd_eta = (p2 / nt - (p1 / nt).powi(2)).sqrt() * (nt / (nt - 1.0)).sqrt();
    // a standard deviation from 400 samples is good to 1/sqrt(2 * 399) = 3.5 %: 12 %
    assert!(
        rel(sd_tau, fit.yield_stress_error) < 0.12,
        "{sd_tau} vs {}",
        fit.yield_stress_error
    );
    assert!(rel(sd_eta, fit.plastic_viscosity_error) < 0.12);
    // unbiased: the mean over trials within 4 standard errors of the truth
    assert!((m1 / nt - tau_y).abs() < 4.0 * fit.yield_stress_error / nt.sqrt());
    assert!((p1 / nt - eta_pl).abs() < 4.0 * fit.plastic_viscosity_error / nt.sqrt());

    // bad data
    let bad = |r: Result<_, ShearError>| matches!(r, Err(ShearError::BadFitData { .. }));
    assert!(bad(bingham_fit(&rates[..2], &exact[..2], None)));
    assert!(bad(bingham_fit(&[5.0; 4], &[1.0, 2.0, 3.0, 4.0], None)));
    assert!(bad(bingham_fit(&rates, &exact[..5], None)));
    assert!(bad(bingham_fit(&rates, &exact, Some(&[0.0; 6]))));
    let mut nan = exact.clone();
    nan[2] = f64::NAN;
    assert!(bad(bingham_fit(&rates, &nan, None)));
}

#[test]
fn mason_number_and_contrast_by_hand() {
    // eta gamma_dot = 0.05 * 400 = 20 Pa; 2 mu0 beta^2 H^2 = 2 (4 pi 1e-7)(0.64)(4e10)
    // = 20480 pi Pa, so Mn = 1 / (1024 pi)
    let mn = mason_number(0.05, 400.0, 2e5, 0.8);
    assert!((mn * 1024.0 * std::f64::consts::PI - 1.0).abs() < 1e-14);
    // a sphere of a linear-range material (alpha = -1/3): beta = chi/(chi + 3), i.e.
    // (mu_p - 1)/(mu_p + 2) with mu_p = 1 + chi, at a field far below saturation
    let chi = 40.0;
    let iron = Material::new(FrohlichKennelly::new(1.36e6, chi).unwrap(), -1.0 / 3.0).unwrap();
    let beta = sphere_contrast(&iron, 1e-3);
    // the law's curvature at H = 1e-3 A/m changes M by ~chi H / Ms ~ 3e-8 relative
    assert!((beta - chi / (chi + 3.0)).abs() < 1e-6, "beta {beta}");
    assert!((sphere_contrast(&iron, 0.0) - chi / (chi + 3.0)).abs() < 1e-12);
}

const R: f64 = 0.5e-6;
const ETA: f64 = 0.1;

/// A laterally periodic slab 4 x 4 um with wall layers of touching spheres R_w = R.
fn slab(gap: f64) -> SimBox {
    SimBox::slab(4e-6, 4e-6, 0.0, gap).unwrap()
}

#[test]
fn pure_solvent_gives_eta_gamma_dot_with_zero_error() {
    // one non-magnetic sphere in mid-gap moves with the Couette flow and never touches
    let gap = 6e-6;
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::new(2e-6, 2e-6, 0.5 * gap)], R)
        .sim_box(slab(gap))
        .walls(2.0 * R, R)
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    let rate = 500.0;
    let shear = ShearProtocol::new(ETA, 1e-7).unwrap();
    let r = shear.steady(&mut sys, rate, 400).unwrap();
    let expect = ETA * rate;
    assert!((r.shear_stress.mean - expect).abs() <= 1e-12 * expect);
    assert_eq!(r.shear_stress.error, 0.0);
    assert_eq!(r.normal_stress.mean, 0.0);
    assert_eq!(r.transient.discarded, 0);
    assert_eq!(r.max_overlap, 0.0);
    assert_eq!(r.solvent_stress, expect);
    // strain reached = gamma_dot t (400 steps of 0.1 us), up to the rounding of the sum
    assert!((r.strain - rate * 400.0 * 1e-7).abs() < 1e-12);
    // the sphere travelled with the fluid at mid-gap: gamma_dot gap / 2 (wrapped in x)
    let x_expect = (2e-6 + 0.5 * rate * gap * 4e-5) % 4e-6;
    assert!((sys.positions()[0].x - x_expect).abs() < 1e-15);
    assert_eq!(r.boundary, sys.magnetic_boundary());
    // the upper wall moves at gamma_dot gap
    let upper = sys.walls().particles.upper;
    assert_eq!(
        sys.velocities()[upper.start],
        DVec3::new(rate * gap, 0.0, 0.0)
    );
}

#[test]
fn bad_input_is_rejected_with_typed_errors_and_changes_nothing() {
    assert!(matches!(
        ShearProtocol::new(0.0, 1e-7),
        Err(ShearError::NoViscosity { .. })
    ));
    assert!(matches!(
        ShearProtocol::new(f64::NAN, 1e-7),
        Err(ShearError::NoViscosity { .. })
    ));
    assert!(matches!(
        ShearProtocol::new(0.1, -1.0),
        Err(ShearError::InvalidTimeStep { .. })
    ));
    let gap = 6e-6;
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::new(2e-6, 2e-6, 0.5 * gap)], R)
        .sim_box(slab(gap))
        .walls(2.0 * R, R)
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    let shear = ShearProtocol::new(ETA, 1e-7).unwrap();
    let before = (
        sys.positions().to_vec(),
        sys.velocities().to_vec(),
        sys.time(),
    );
    for rate in [-1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            shear.steady(&mut sys, rate, 200),
            Err(ShearError::InvalidRate { .. })
        ));
    }
    // the wall may move 0.05 R = 25 nm per step of 0.1 us: 250 mm/s over the 6 um gap,
    // i.e. gamma_dot up to 4.17e4 1/s
    let err = shear.steady(&mut sys, 5e4, 200).unwrap_err();
    match &err {
        ShearError::RateTooHigh {
            dt_max, rate_max, ..
        } => {
            assert!((rate_max - 0.05 * R / (1e-7 * gap)).abs() < 1e-9 * rate_max);
            assert!((dt_max - 0.05 * R / (5e4 * gap)).abs() < 1e-9 * dt_max);
        }
        e => panic!("expected RateTooHigh, got {e}"),
    }
    assert!(err.to_string().contains("lower the time step"));
    // nothing changed by the rejected calls
    assert_eq!(
        (
            sys.positions().to_vec(),
            sys.velocities().to_vec(),
            sys.time()
        ),
        before
    );
    assert!(shear
        .steady(&mut sys, 4e4, 200)
        .is_ok_and(|r| r.steps == 200));
    let mut sys2 = System::builder()
        .non_magnetic_particles(&[DVec3::new(2e-6, 2e-6, 0.5 * gap)], R)
        .sim_box(slab(gap))
        .drag(Stokes::new(ETA).unwrap())
        .build()
        .unwrap();
    assert!(matches!(
        shear.steady(&mut sys2, 10.0, 200),
        Err(ShearError::NoWalls)
    ));
    assert!(matches!(
        shear.steady(&mut sys2, 10.0, 50),
        Err(ShearError::TooFewSamples { .. })
    ));
    assert!(shear.with_sample_every(0).is_err());
    assert!(shear.with_max_wall_step(0.0).is_err());
    assert!(shear.with_ramp_window(4).is_err());
    assert!(matches!(
        shear.strain_ramp(&mut sys2, 0.0, 0.1),
        Err(ShearError::InvalidRate { .. })
    ));

    // a failed step: under velocity Verlet the drag's relaxation time m / (6 pi eta R)
    // bounds the step; ten times that limit at rate 0 (the wall check passes) fails, and
    // the system stays at its state before the step
    let mut sys3 = System::builder()
        .non_magnetic_particles(&[DVec3::new(2e-6, 2e-6, 0.5 * gap)], R)
        .sim_box(slab(gap))
        .walls(2.0 * R, R)
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(mrfluid::VelocityVerlet::new())
        .build()
        .unwrap();
    let limit = sys3.time_step().expect("the drag bounds the step").limit();
    let before3 = (sys3.positions().to_vec(), sys3.time());
    let big = ShearProtocol::new(ETA, 10.0 * limit).unwrap();
    assert!(matches!(
        big.steady(&mut sys3, 0.0, 200),
        Err(ShearError::Step(_))
    ));
    assert_eq!((sys3.positions().to_vec(), sys3.time()), before3);
}

/// Four touching iron spheres over a hollow of the lower wall layer, spanning the gap to the
/// hollow above in the upper layer (square layers of touching spheres, spacing 2R, in the
/// 4 um cell of `slab`): the positions, the box and the wall spacing.
fn pole_chain() -> (Vec<DVec3>, SimBox, f64) {
    let s = 2.0 * R; // wall sphere spacing = diameter: a touching square layer
    let l = s / 2f64.sqrt(); // lateral distance from a hollow to its four wall spheres
    let h_touch = ((2.0 * R).powi(2) - l * l).sqrt();
    let n = 4;
    let bond = 2.0 * R * (1.0 + 1e-3);
    let gap = 2.0 * h_touch + (n - 1) as f64 * bond + 2e-9;
    let sim_box = slab(gap);
    let probe = System::builder()
        .non_magnetic_particles(&[DVec3::new(1e-6, 1e-6, 0.5 * gap)], R)
        .sim_box(sim_box)
        .walls(s, R)
        .build()
        .unwrap();
    let w = probe.positions();
    let lower = probe.walls().particles.lower;
    let hollow = w[lower.start] + DVec3::new(0.5 * s, 0.5 * s, 0.0);
    let pos = (0..n)
        .map(|k| DVec3::new(hollow.x, hollow.y, h_touch + 1e-9 + k as f64 * bond))
        .collect();
    (pos, sim_box, s)
}

#[test]
fn a_chain_between_ideal_poles_resists_shear_more_in_a_stronger_field() {
    // laterally periodic, ideal poles
    let (pos, sim_box, s) = pole_chain();
    // the paper's iron: tanh law, mu0 Ms = 1.709 T, chi_mat = 5.7
    let ms = 1.709 / MU0; // [A/m]
    let iron = Material::new(mrfluid::Tanh::new(ms, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    let mu = 0.3;
    let contacts = HertzMindlin::new(3e7, 0.3, mu).unwrap();
    let mut yields = Vec::new();
    for b in [0.02, 0.08] {
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, iron.clone())
            .applied_field(DVec3::new(0.0, 0.0, b))
            .sim_box(sim_box)
            .magnetic_boundary(MagneticBoundary::Poles)
            .walls(s, R)
            .dipoles(mrfluid::DipoleForce::new())
            .contacts(contacts)
            .drag(Stokes::new(ETA).unwrap())
            .integrator(Overdamped::new())
            .build()
            .unwrap();
        let dt = sys.time_step().unwrap().recommended();
        // settle at rest in the field, then ramp to a strain of 0.3 (a few hundred steps);
        // the solvent's eta gamma_dot = 500 Pa is subtracted below
        let shear = ShearProtocol::new(ETA, dt).unwrap();
        let rest = shear.steady(&mut sys, 0.0, 200).unwrap();
        let rate = 5000.0;
        let ramp = shear.strain_ramp(&mut sys, rate, 0.3).unwrap();
        let tau = ramp.static_yield_stress - ETA * rate;
        eprintln!(
            "mu0 H = {b} T: dt {dt:.3e} s, peak tau {:.4e} Pa at strain {:.3} (yielded {}), \
             max overlap {:.3e}",
            ramp.static_yield_stress, ramp.peak_strain, ramp.yielded, ramp.max_overlap
        );
        assert!(tau > 0.0, "the chain carries no shear stress: {tau}");
        // at rest the straight chain is mirror-symmetric in x: no shear stress beyond
        // rounding and the small asymmetry of its settling (1 % of the peak)
        assert!(
            rest.shear_stress.mean.abs() < 0.01 * tau,
            "at rest {}",
            rest.shear_stress.mean
        );
        // Bound: the chain's shear force is carried across each bond by the magnetic
        // tangential force (at most the axial pair force 3 mu0 m^2 / (2 pi d^4), summed
        // over the neighbours along the image-continued chain: zeta(4) = 1.0823) plus
        // friction mu F_n with F_n at most the same attraction; with saturated moments
        // m = Ms V this bounds the force by (1 + mu) zeta(4) F_pair(Ms V), over the area
        // 16 um^2 of the one chain.
        let m_sat = ms * mrfluid::consts::sphere_volume(R);
        let f_pair = 3.0 * MU0 * m_sat * m_sat / (2.0 * std::f64::consts::PI * (2.0 * R).powi(4));
        let bound = (1.0 + mu) * 1.0823 * f_pair / (4e-6 * 4e-6);
        assert!(tau < bound, "tau {tau} above the bound {bound}");
        yields.push(tau);
    }
    // four times the field: the moments grow (beta H, below saturation), and with them the
    // dipole forces as m^2: the stress must grow
    assert!(yields[1] > yields[0], "{yields:?}");
}

#[test]
fn pure_solvent_flow_curve_is_newtonian_with_zero_yield_stress() {
    let gap = 6e-6;
    let mut sys = System::builder()
        .non_magnetic_particles(&[DVec3::new(2e-6, 2e-6, 0.5 * gap)], R)
        .sim_box(slab(gap))
        .walls(2.0 * R, R)
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .applied_field(DVec3::new(0.0, 0.0, 0.1))
        .build()
        .unwrap();
    let shear = ShearProtocol::new(ETA, 1e-7).unwrap();
    let rates = [1e3, 2e3, 4e3];
    let beta = 0.5;
    // strain 0.01 needs 100, 50, 25 steps: every point is raised to 100 samples
    let curve = shear.flow_curve(&mut sys, beta, &rates, 0.01).unwrap();
    assert_eq!(curve.points.len(), 3);
    let h = 0.1 / MU0;
    for (p, g) in curve.points.iter().zip(rates) {
        assert!((p.shear_stress - ETA * g).abs() <= 1e-12 * ETA * g);
        assert_eq!(p.shear_stress_error, 0.0);
        // Mn by hand: eta gamma_dot / (2 mu0 beta^2 H^2)
        let mn = ETA * g / (2.0 * MU0 * beta * beta * h * h);
        assert!((p.mason_number - mn).abs() <= 1e-14 * mn);
        assert!(p.strain >= 0.01 * (1.0 - 1e-12));
    }
    // zero errors: the unweighted fit, a Newtonian line through the origin with slope eta
    let fit = curve.bingham.expect("three points");
    assert!(!fit.weighted);
    assert!(fit.yield_stress.abs() < 1e-9 * ETA * 4e3);
    assert!((fit.plastic_viscosity - ETA).abs() < 1e-12 * ETA);
    assert_eq!(curve.field, 0.1);
    // a bad rate anywhere in the list is rejected before the first step
    let t0 = sys.time();
    assert!(matches!(
        shear.flow_curve(&mut sys, beta, &[1e3, -5.0], 0.01),
        Err(ShearError::InvalidRate { .. })
    ));
    assert_eq!(sys.time(), t0);
}

/// The stress-tensor samples of steady shear (`ShearProtocol::with_stress_tensor`): a
/// straight chain of four iron spheres between ideal poles at rest, in a square cell over
/// a hollow of the square wall layers, is symmetric under x <-> y, so sigma_xx = sigma_yy
/// and N1 + N2 = sigma_xx - sigma_yy vanishes (to 1e-6 of N1: the chain settles
/// symmetrically up to rounding); one tensor sample per 10 samples; the last sample is the
/// stress query of the final state, bit for bit; the means are the plain means of the
/// samples after the transient (block averaging's mean).
#[test]
fn normal_stress_differences_of_a_chain_at_rest_are_symmetric() {
    let (pos, sim_box, s) = pole_chain();
    let iron = Material::new(mrfluid::Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    let mut sys = System::builder()
        .magnetic_particles(&pos, R, iron)
        .applied_field(DVec3::new(0.0, 0.0, 0.05))
        .sim_box(sim_box)
        .magnetic_boundary(MagneticBoundary::Poles)
        .walls(s, R)
        .dipoles(mrfluid::DipoleForce::new())
        .contacts(Hertz::new(3e7, 0.3).unwrap())
        .drag(Stokes::new(ETA).unwrap())
        .integrator(Overdamped::new())
        .build()
        .unwrap();
    let dt = sys.time_step().unwrap().recommended();
    assert!(matches!(
        ShearProtocol::new(ETA, dt).unwrap().with_stress_tensor(0),
        Err(ShearError::Parameter(_))
    ));
    let shear = ShearProtocol::new(ETA, dt)
        .unwrap()
        .with_stress_tensor(10)
        .unwrap();
    let rest = shear.steady(&mut sys, 0.0, 400).unwrap();
    let series = &rest.series;
    assert_eq!(series.first_normal_difference.len(), 40);
    let every_tenth: Vec<usize> = (0..40).map(|j| 10 * j + 9).collect();
    assert_eq!(series.tensor_samples, every_tenth);
    let (n1, n2) = sys.stress().normal_stress_differences().unwrap();
    assert_eq!(series.first_normal_difference[39], n1);
    assert_eq!(series.second_normal_difference[39], n2);
    for (a, b) in series
        .first_normal_difference
        .iter()
        .zip(&series.second_normal_difference)
    {
        assert!((a + b).abs() <= 1e-6 * a.abs(), "N1 {a} N2 {b}");
        assert!(*a != 0.0);
    }
    let (m1, m2) = rest.normal_stress_differences.expect("40 samples");
    let after: Vec<usize> = (0..40)
        .filter(|&j| series.tensor_samples[j] >= rest.transient.discarded)
        .collect();
    assert!(after.len() >= 16, "block averaging needs 2 MIN_BLOCKS = 16");
    let mean = |v: &[f64]| after.iter().map(|&k| v[k]).sum::<f64>() / after.len() as f64;
    assert!((m1.mean - mean(&series.first_normal_difference)).abs() <= 1e-12 * m1.mean.abs());
    assert!((m2.mean - mean(&series.second_normal_difference)).abs() <= 1e-12 * m2.mean.abs());
}
