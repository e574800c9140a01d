//! The conserved energy of induced moments (`System::magnetic_free_energy`,
//! `System::total_energy`) and the coenergy density of the laws behind it.
//!
//! - `MagnetizationModel::coenergy_density`, $\mu_0\Phi(H) = \mu_0\int_0^H M$: the closed
//!   forms of the three laws (Eqs. 12-14) against the trait's default quadrature, its
//!   derivative against $\mu_0 M(H)$, evenness, and the limits of tiny and huge fields.
//! - The free energy $F(\mathbf m)$ is stationary at the self-consistent moments (Eqs. 7-10):
//!   perturbing them by $\epsilon$ changes $F$ by $O(\epsilon^2)$, against an $F$ written
//!   here with its own inverse of the law and its own pair sum (Eq. 2).
//! - The dipole forces (Eqs. 3-4) are $-\nabla F$ with the moments re-solved at every
//!   displaced configuration (not $-\nabla$ of the fixed-moment energy).
//! - Velocity Verlet (Eq. 1) with moments re-solved every step conserves
//!   `total_energy()` to an error that shrinks like $\Delta t^2$, while
//!   `kinetic_energy() + potential_energy()` drifts by far more in the same runs.

use mrfluid::dipole::dipole_energy;
use mrfluid::glam::DVec3;
use mrfluid::{
    Anderson, DipoleForce, FieldMethod, FrohlichKennelly, Hertz, Langevin, MagneticBoundary,
    MagnetizationModel, Material, SimBox, System, Tanh, VelocityVerlet, MU0,
};

/// Carbonyl iron of the paper (Sec. 3.2.3): mu0 Ms = 1.709 T [A/m], chi_mat = 5.7.
const MS: f64 = 1.709 / MU0;
const CHI: f64 = 5.7;
/// Uniformly magnetized sphere (Eq. 9).
const ALPHA: f64 = -1.0 / 3.0;
/// Sphere radius \[m\].
const R: f64 = 0.5e-6;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

/// A law with the coenergy left to the trait's default quadrature: every other method
/// forwards to the wrapped law.
#[derive(Debug)]
struct Quadrature<L>(L);

impl<L: MagnetizationModel> MagnetizationModel for Quadrature<L> {
    fn saturation(&self) -> f64 {
        self.0.saturation()
    }
    fn susceptibility(&self) -> f64 {
        self.0.susceptibility()
    }
    fn magnetization(&self, h: f64) -> f64 {
        self.0.magnetization(h)
    }
    fn derivative(&self, h: f64) -> f64 {
        self.0.derivative(h)
    }
}

/// A linear law clipped at saturation, with a kink at H = Ms / chi; its integral is
/// written here in closed form: chi H^2 / 2 below the kink, Ms^2 / (2 chi) + Ms (H - Ms /
/// chi) above.
#[derive(Debug)]
struct Clip;

impl MagnetizationModel for Clip {
    fn saturation(&self) -> f64 {
        MS
    }
    fn susceptibility(&self) -> f64 {
        CHI
    }
    fn magnetization(&self, h: f64) -> f64 {
        (CHI * h).clamp(-MS, MS)
    }
    fn derivative(&self, h: f64) -> f64 {
        if (CHI * h).abs() < MS {
            CHI
        } else {
            0.0
        }
    }
}

fn laws() -> [Box<dyn MagnetizationModel>; 3] {
    [
        Box::new(Tanh::new(MS, CHI).unwrap()),
        Box::new(Langevin::new(MS, CHI).unwrap()),
        Box::new(FrohlichKennelly::new(MS, CHI).unwrap()),
    ]
}

fn quadratures() -> [Box<dyn MagnetizationModel>; 3] {
    [
        Box::new(Quadrature(Tanh::new(MS, CHI).unwrap())),
        Box::new(Quadrature(Langevin::new(MS, CHI).unwrap())),
        Box::new(Quadrature(FrohlichKennelly::new(MS, CHI).unwrap())),
    ]
}

/// Fields from 1e-4 to 1e4 times the knee Ms / chi, 8 per decade, both signs [A/m].
fn fields() -> Vec<f64> {
    let knee = MS / CHI;
    (-32..=32)
        .map(|k| knee * 10f64.powf(f64::from(k) / 8.0))
        .flat_map(|h| [h, -h])
        .collect()
}

#[test]
fn closed_forms_match_the_default_quadrature() {
    // Both sides are accurate to a few ulps: the closed forms avoid every cancellation
    // but a factor of at most 3.5 (Langevin at y = 2, FK at a = 1), and the quadrature of
    // an analytic integrand converges geometrically, accepted at 1e-15 of the running
    // total over at most ~20 doubling pieces here. 1e-12 leaves a margin of 100.
    for (law, quad) in laws().iter().zip(quadratures().iter()) {
        for h in fields() {
            let (c, q) = (law.coenergy_density(h), quad.coenergy_density(h));
            assert!(
                rel(c, q) < 1e-12,
                "{} at H = {h:e} A/m: closed {c:e} vs quadrature {q:e}",
                law.name()
            );
        }
    }
}

#[test]
fn default_quadrature_resolves_a_kink() {
    // The clipped law's kink at the knee (and beyond it on a doubling piece's edge only
    // by chance): the bisection isolates it. Exact integral written above; the panels
    // that straddle the kink are bisected to a width where their error (the jump in
    // slope times the width squared) is below 1e-15 of the total: 1e-13 leaves 100.
    let knee = MS / CHI;
    for h in [0.3 * knee, knee, 1.37 * knee, 1e3 * knee, -7.1 * knee] {
        let a = h.abs();
        let want = if a <= knee {
            0.5 * CHI * a * a
        } else {
            0.5 * MS * MS / CHI + MS * (a - knee)
        };
        let got = Clip.coenergy_density(h) / MU0;
        assert!(rel(got, want) < 1e-13, "H = {h:e}: {got:e} vs {want:e}");
    }
}

#[test]
fn coenergy_derivative_is_the_magnetization() {
    // Central difference with step d = 1e-4 |H|: truncation d^2 M'' / 6 ~ 1e-9 M at
    // most (M'' ~ M / H^2 or smaller); rounding eps Phi / d ~ 1e-12 M. Tolerance 1e-7.
    for law in laws() {
        for h in fields() {
            let d = 1e-4 * h.abs();
            let fd = (law.coenergy_density(h + d) - law.coenergy_density(h - d)) / (2.0 * d);
            let m = MU0 * law.magnetization(h);
            assert!(
                rel(fd, m) < 1e-7,
                "{} at H = {h:e}: dPhi/dH {fd:e} vs mu0 M {m:e}",
                law.name()
            );
        }
    }
}

#[test]
fn coenergy_is_even_and_finite_at_extreme_fields() {
    for (law, quad) in laws().iter().zip(quadratures().iter()) {
        let name = law.name();
        for h in fields() {
            // Evenness is exact: every form works on |H|.
            assert_eq!(law.coenergy_density(h), law.coenergy_density(-h), "{name}");
            assert!(law.coenergy_density(h) > 0.0, "{name}: Phi({h:e}) > 0");
        }
        assert_eq!(law.coenergy_density(0.0), 0.0, "{name}");
        // Tiny fields: the linear regime, Phi = chi H^2 / 2, with a relative correction
        // of at most 2 x / 3 (FK, odd in x = chi H / Ms; x^2 for tanh and Langevin):
        // tolerance rounding (1e-15) plus x.
        for h in [1e-150, 1e-9, 1e-3] {
            let want = MU0 * 0.5 * CHI * h * h;
            let tol = 1e-15 + CHI * h / MS;
            for w in [law.coenergy_density(h), quad.coenergy_density(h)] {
                assert!(rel(w, want) < tol, "{name} at {h:e}: {w:e} vs {want:e}");
            }
        }
        // Below the smallest normal square, finite and non-negative (underflow to zero
        // allowed).
        let w = law.coenergy_density(1e-300);
        assert!(w.is_finite() && w >= 0.0, "{name}: {w:e}");
        // Huge fields: Phi = Ms H minus a constant (tanh) or a logarithm (Langevin, FK),
        // finite and approaching mu0 Ms H: (Ms H - Phi) / (Ms H) <= ln(H chi / Ms) / (H chi
        // / Ms) ~ 1e-3 already at 1e4 knees and 1e-297 at 1e300 A/m.
        for h in [1e10, 1e100, 1e300] {
            let w = law.coenergy_density(h);
            let q = quad.coenergy_density(h);
            let top = MU0 * MS * h;
            assert!(
                w.is_finite() && w <= top && rel(w, top) < 1e-3,
                "{name} at {h:e}"
            );
            // the quadrature too (about log2(H chi / Ms) doubling pieces)
            assert!(
                rel(q, w) < 1e-12,
                "{name} at {h:e}: quadrature {q:e} vs {w:e}"
            );
        }
        assert_eq!(law.coenergy_density(f64::INFINITY), f64::INFINITY, "{name}");
        assert_eq!(
            quad.coenergy_density(f64::INFINITY),
            f64::INFINITY,
            "{name}"
        );
        assert!(law.coenergy_density(f64::NAN).is_nan(), "{name}");
    }
}

// ---------------------------------------------------------------------------------------
// The free energy of a cluster

/// Four spheres, not on a lattice and not in a plane, 0.05 R to 0.6 R apart at their
/// closest \[m\].
fn cluster_positions() -> Vec<DVec3> {
    [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(0.3, 0.2, 2.1),
        DVec3::new(2.4, 0.1, 0.5),
        DVec3::new(2.2, -0.4, 2.75),
    ]
    .iter()
    .map(|p| *p * R)
    .collect()
}

fn tanh_iron() -> Material {
    Material::new(Tanh::new(MS, CHI).unwrap(), ALPHA).unwrap()
}

fn fk_iron() -> Material {
    Material::new(FrohlichKennelly::new(MS, CHI).unwrap(), ALPHA).unwrap()
}

/// The cluster in 0.25 T along z, slightly tilted (moments off the symmetry axes), with
/// dipole forces and a tight solver, moments solved.
fn solved_cluster(material: Material) -> System {
    let mut sys = System::builder()
        .magnetic_particles(&cluster_positions(), R, material)
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.03, 0.0, 0.25))
        .dipoles(DipoleForce::new())
        .solver(Anderson::new(1e-13, 20, 500).unwrap())
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    sys
}

/// The inner field [A/m] at which `law` gives `m` [A/m] (0 <= m < Ms), by bisection on
/// [0, hi] with hi doubled until M(hi) > m: an inverse of the law written here, not the
/// local field the crate uses.
fn inverse_law(law: &dyn MagnetizationModel, m: f64) -> f64 {
    let mut hi = MS / CHI;
    while law.magnetization(hi) < m {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid == lo || mid == hi {
            break;
        }
        if law.magnetization(mid) < m {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// F(m) [J] of moments `m` [A m^2] at `pos` \[m\], written out: sum_i V g(|m_i| / V) with
/// g(M) = mu0 [M H(M) - Phi(H(M)) - alpha M^2 / 2] at the exact inverse H(M) of the law,
/// minus sum_i m_i . B0, plus the pair energies of Eq. 2 (= -1/2 sum m . B_dip).
fn free_energy(material: &Material, pos: &[DVec3], m: &[DVec3], b0: DVec3) -> f64 {
    let v = mrfluid::consts::sphere_volume(R);
    let mut f = 0.0;
    for mi in m {
        let mag = mi.length() / v;
        let h = inverse_law(material.law(), mag);
        let g = MU0 * (mag * h - ALPHA * mag * mag / 2.0) - material.law().coenergy_density(h);
        f += v * g - mi.dot(b0);
    }
    for i in 0..pos.len() {
        for j in (i + 1)..pos.len() {
            f += dipole_energy(pos[i] - pos[j], m[i], m[j]);
        }
    }
    f
}

#[test]
fn free_energy_is_stationary_at_the_self_consistent_moments() {
    for material in [tanh_iron(), fk_iron()] {
        let name = material.law().name();
        let sys = solved_cluster(material.clone());
        let (pos, m0, b0) = (
            sys.positions().to_vec(),
            sys.moments().to_vec(),
            sys.applied_field(),
        );
        let f0 = free_energy(&material, &pos, &m0, b0);
        // The crate's value (inner field from the local field) equals the one written here
        // (inner field from the inverse law): they differ by the second order of the
        // solver's residual (1e-13) and rounding: 1e-11 of |F|.
        let f_sys = sys.magnetic_free_energy();
        assert!(
            rel(f_sys, f0) < 1e-11,
            "{name}: system F {f_sys:e} vs {f0:e}"
        );
        // A fixed, arbitrary direction in moment space, of the size of the moments.
        let scale = m0.iter().map(|m| m.length()).fold(0.0, f64::max);
        let dir: Vec<DVec3> = (0..m0.len())
            .map(|i| {
                let k = i as f64;
                DVec3::new(
                    (1.3 * k + 0.4).sin(),
                    (2.1 * k + 1.0).cos(),
                    (0.7 * k - 0.2).sin(),
                ) * scale
            })
            .collect();
        let delta_f = |eps: f64| {
            let m: Vec<DVec3> = m0.iter().zip(&dir).map(|(m, d)| *m + eps * *d).collect();
            free_energy(&material, &pos, &m, b0) - f0
        };
        // The first-order term would be eps (dir . grad F); its natural size is eps |dir|
        // |B| ~ eps 4 scale 0.3 T. The odd part of the change isolates it (with the cubic
        // term, ~eps^3): it must be a tiny fraction of that size, while the even part is
        // positive-definite of order eps^2 (a minimum along every direction: g is convex
        // and dominates the dipolar coupling here).
        let natural = 4.0 * scale * 0.3;
        let mut even = Vec::new();
        for eps in [1e-3, 5e-4, 2.5e-4] {
            let (up, down) = (delta_f(eps), delta_f(-eps));
            let odd = 0.5 * (up - down);
            // residual 1e-13 of the moments and the eps^3 term (eps^2 relative to the
            // even part): below 1e-5 of the natural first-order size at eps <= 1e-3
            assert!(
                odd.abs() < 1e-5 * eps * natural,
                "{name}, eps {eps}: first-order change {odd:e} vs {:e}",
                eps * natural
            );
            even.push(0.5 * (up + down));
        }
        for w in even.windows(2) {
            // halving eps divides the quadratic change by 4 (eps^4 terms: 1e-6 relative)
            let ratio = w[0] / w[1];
            assert!(
                w[1] > 0.0 && (ratio - 4.0).abs() < 1e-3,
                "{name}: ratio {ratio}"
            );
        }
    }
}

#[test]
fn dipole_forces_are_minus_the_free_energy_gradient_with_resolved_moments() {
    for material in [tanh_iron(), fk_iron()] {
        let name = material.law().name();
        let mut sys = solved_cluster(material);
        let pos = sys.positions().to_vec();
        let forces = sys.forces().to_vec();
        // h = 1e-4 R: truncation (h / gap)^2 ~ 1e-6 at the closest gap (0.05 R) times the
        // force's own curvature scale; the solver residual 1e-13 enters F at second
        // order only; rounding eps |F| / h ~ 1e-16 * 1e-13 J / 5e-11 m ~ 1e-19 N against
        // forces of 1e-9 N. Tolerance 1e-5 of |F_i|.
        let h = 1e-4 * R;
        let mut naive_miss = 0.0f64;
        for i in 0..pos.len() {
            let mut fd = DVec3::ZERO;
            let mut fd_fixed = DVec3::ZERO;
            for k in 0..3 {
                let mut energies = [0.0; 2];
                let mut fixed = [0.0; 2];
                for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                    let mut p = pos.clone();
                    p[i][k] += sign * h;
                    sys.set_positions(&p).unwrap();
                    sys.solve_moments().unwrap();
                    energies[s] = sys.magnetic_free_energy();
                    fixed[s] = sys.potential_energy();
                }
                fd[k] = -(energies[0] - energies[1]) / (2.0 * h);
                fd_fixed[k] = -(fixed[0] - fixed[1]) / (2.0 * h);
            }
            let f = forces[i];
            assert!(f.length() > 1e-12, "{name}: particle {i} feels no force");
            assert!(
                (f - fd).length() < 1e-5 * f.length(),
                "{name}, particle {i}: force {f} vs -grad F {fd}"
            );
            naive_miss = naive_miss.max((f - fd_fixed).length() / f.length());
        }
        // The fixed-moment dipole energy, differentiated along the same re-solved path,
        // is not the potential of these forces: it misses them by more than 5 %.
        assert!(
            naive_miss > 0.05,
            "{name}: naive gradient within {naive_miss:e}"
        );
    }
}

// ---------------------------------------------------------------------------------------
// Dynamics

/// Largest energy errors \[J\] over a fixed physical time, with `substeps` steps per
/// recommended step: (total_energy, kinetic + potential_energy, the largest kinetic
/// energy of the run).
fn run(material: Material, substeps: u32) -> (f64, f64, f64) {
    let hertz = Hertz::new(1e8, 0.3).unwrap();
    let mut sys = System::builder()
        .magnetic_particles(&cluster_positions(), R, material)
        .fluid_volume(1e-15)
        .applied_field(DVec3::new(0.03, 0.0, 0.25))
        .dipoles(DipoleForce::new())
        .contacts(hertz)
        .integrator(VelocityVerlet::new())
        .solver(Anderson::new(1e-12, 20, 500).unwrap())
        .build()
        .unwrap();
    sys.solve_moments().unwrap();
    let dt0 = sys.time_step().unwrap().recommended();
    let dt = dt0 / f64::from(substeps);
    let steps = 1500 * u64::from(substeps);
    let e0 = sys.total_energy();
    let n0 = sys.kinetic_energy() + sys.potential_energy();
    let (mut worst, mut worst_naive, mut kin_max) = (0.0f64, 0.0f64, 0.0f64);
    let mut touched = 0;
    for _ in 0..steps {
        sys.step(dt).unwrap();
        touched = touched.max(sys.contacts().count);
        worst = worst.max((sys.total_energy() - e0).abs());
        worst_naive = worst_naive.max((sys.kinetic_energy() + sys.potential_energy() - n0).abs());
        kin_max = kin_max.max(sys.kinetic_energy());
    }
    eprintln!(
        "dt0/{substeps}: dt = {dt:.3e} s, T = {:.3e} s, contacts {}, max kinetic {kin_max:.3e} J, \
         max |dE| {worst:.3e} J, naive {worst_naive:.3e} J",
        sys.time(),
        touched
    );
    (worst, worst_naive, kin_max)
}

fn second_order(material: fn() -> Material) {
    // Steps of 1/4, 1/8 and 1/16 of the recommended one, over the same 3.4-3.5 us: the spheres
    // close two contacts and the cluster rattles. Coarser steps are outside the
    // asymptotic range: the contact onset (F ~ xi^1.5, an unbounded second derivative)
    // adds an error of order dt^2.5 that dominates there (measured ratio 5.63 = 2^2.5
    // from 1/2 to 1/4 with the FK law).
    let runs = [run(material(), 4), run(material(), 8), run(material(), 16)];
    let name = material().law().name();
    // The scale of the errors: the largest kinetic energy (the energy that flows between
    // the terms; E0 itself has no natural zero), of the finest run, for all three.
    let scale = runs[2].2;
    for w in runs.windows(2) {
        let ratio = w[0].0 / w[1].0;
        // dt^2: halving dt divides the error by 4; the Hertz contact onset (F ~ xi^1.5)
        // perturbs this slightly, as in tests/dem_conservation.rs: accept 3..5.5
        assert!((3.0..=5.5).contains(&ratio), "{name}: error ratio {ratio}");
    }
    // small: below 1e-3 of the flowing energy already at the coarsest step
    assert!(
        runs[0].0 < 1e-3 * scale,
        "{name}: energy error {:e}",
        runs[0].0 / scale
    );
    for (e, naive, _) in runs {
        // The fixed-moment sum drifts by an amount of the order of the energy that flows,
        // independent of dt: at least 100 times the conserved energy's error, and 5 % of
        // the scale.
        assert!(
            naive > 100.0 * e && naive > 0.05 * scale,
            "{name}: naive {naive:e} J vs {e:e} J"
        );
    }
}

#[test]
fn verlet_with_resolved_moments_conserves_total_energy_tanh() {
    second_order(tanh_iron);
}

#[test]
fn verlet_with_resolved_moments_conserves_total_energy_frohlich_kennelly() {
    second_order(fk_iron);
}

/// The same gradient check under the laterally periodic boundaries (slab and ideal poles),
/// with the converged image sums (`FieldMethod::Direct`): the free energy F uses the field
/// operator's own sums, so its gradient must be the dipole forces there too. The cell is
/// 6 R wide, so the nearest images sit 2-6 R away and carry a large part of the field.
#[test]
fn forces_are_minus_the_free_energy_gradient_under_periodic_boundaries() {
    for boundary in [MagneticBoundary::Slab, MagneticBoundary::Poles] {
        let shift = DVec3::new(1.5 * R, 1.5 * R, 1.5 * R);
        let pos: Vec<DVec3> = cluster_positions().iter().map(|p| *p + shift).collect();
        let mut sys = System::builder()
            .magnetic_particles(&pos, R, tanh_iron())
            .sim_box(SimBox::slab(6.0 * R, 6.0 * R, 0.0, 6.0 * R).unwrap())
            .magnetic_boundary(boundary)
            .field_method(FieldMethod::Direct)
            .applied_field(DVec3::new(0.03, 0.0, 0.25))
            .dipoles(DipoleForce::new())
            .solver(Anderson::new(1e-13, 20, 500).unwrap())
            .build()
            .unwrap();
        sys.solve_moments().unwrap();
        let forces = sys.update_forces().unwrap().to_vec();
        // as in the open case: h = 1e-4 R, tolerance 1e-5 of |F_i| (the image sums are
        // converged far below that)
        let h = 1e-4 * R;
        for i in 0..pos.len() {
            let mut fd = DVec3::ZERO;
            for k in 0..3 {
                let mut e = [0.0; 2];
                for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                    let mut p = pos.clone();
                    p[i][k] += sign * h;
                    sys.set_positions(&p).unwrap();
                    sys.solve_moments().unwrap();
                    e[s] = sys.magnetic_free_energy();
                }
                fd[k] = -(e[0] - e[1]) / (2.0 * h);
            }
            let f = forces[i];
            assert!(
                (f - fd).length() < 1e-5 * f.length(),
                "{boundary:?}, particle {i}: force {f} vs -grad F {fd}"
            );
        }
    }
}
