//! Single-particle magnetization laws (paper Eqs. 12-14) and the isolated-particle solve of
//! Eq. 10 with the Eq. 17 conversions.
//!
//! Every check states its tolerance and why. "Relative error" of a computed `a` against a
//! reference `r` is `|a - r| / max(|r|, f64::MIN_POSITIVE)`: a result in the subnormal range
//! has no relative precision to speak of, so there it is an absolute error in units of the
//! smallest normal number. Where a check uses `approx::relative_eq!` instead, the measure is
//! `|a - r| / max(|a|, |r|)` (the same to first order) with `epsilon = 0.0`, so no absolute
//! floor hides an error in small results.

use std::sync::Arc;

use approx::{assert_relative_eq, relative_eq};

use mrfluid::magnetization::{
    chi_material, chi_particle, langevin_derivative, langevin_function, suspension_saturation,
};
use mrfluid::{
    glam::DVec3, FrohlichKennelly, Langevin, MagnetizationModel, Material, ParameterError, Tanh,
    MU0,
};

/// The paper's carbonyl iron: $\mu_0 M_S = 1.709$ T, $\chi = 5.7$ (docs/reference.md section 0).
const MS: f64 = 1.709 / MU0;
const CHI: f64 = 5.7;
const SPHERE: f64 = -1.0 / 3.0;

fn rel(a: f64, r: f64) -> f64 {
    if a == r {
        return 0.0;
    }
    (a - r).abs() / r.abs().max(f64::MIN_POSITIVE)
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Tanh,
    Langevin,
    Fk,
}
const KINDS: [Kind; 3] = [Kind::Tanh, Kind::Langevin, Kind::Fk];

fn law(kind: Kind, ms: f64, chi: f64) -> Arc<dyn MagnetizationModel> {
    match kind {
        Kind::Tanh => Arc::new(Tanh::new(ms, chi).unwrap()),
        Kind::Langevin => Arc::new(Langevin::new(ms, chi).unwrap()),
        Kind::Fk => Arc::new(FrohlichKennelly::new(ms, chi).unwrap()),
    }
}

/// Built through `Material::new` so that the statically dispatched path is the one tested.
fn material(kind: Kind, ms: f64, chi: f64, alpha: f64) -> Material {
    match kind {
        Kind::Tanh => Material::new(Tanh::new(ms, chi).unwrap(), alpha).unwrap(),
        Kind::Langevin => Material::new(Langevin::new(ms, chi).unwrap(), alpha).unwrap(),
        Kind::Fk => Material::new(FrohlichKennelly::new(ms, chi).unwrap(), alpha).unwrap(),
    }
}

/// Log-spaced points from `10^a` to `10^b`, `per_decade` per decade, endpoints included.
fn logspace(a: f64, b: f64, per_decade: usize) -> Vec<f64> {
    let n = ((b - a) * per_decade as f64).round() as usize;
    (0..=n)
        .map(|i| 10f64.powf(a + (b - a) * i as f64 / n as f64))
        .collect()
}

/// Root of Eq. 10, $M = F(h + \alpha M)$, by plain bisection on $[0, M_S]$ until the
/// midpoint equals an end: full double precision, independent of the crate's bracket,
/// start, Newton step and stopping rule. `h > 0`.
fn bisect_eq10(law: &dyn MagnetizationModel, alpha: f64, h: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, law.saturation());
    loop {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            // Return the end with the smaller residual.
            let g = |m: f64| (m - law.magnetization(h + alpha * m)).abs();
            return if g(lo) <= g(hi) { lo } else { hi };
        }
        if mid - law.magnetization(h + alpha * mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
}

// ---------------------------------------------------------------------------------------
// 1. docs/reference.md section 1
// ---------------------------------------------------------------------------------------

/// docs/reference.md section 1: an isolated sphere ($\alpha = -1/3$, Eq. 10) of the paper's iron
/// at applied $\mu_0 H$ = 0.14 / 0.42 / 1.4 T, for the three laws.
///
/// Tolerance: 1e-6 relative, or half a unit of the table's last printed digit (5e-7) where
/// that is larger: the table cannot be compared more finely than it is rounded. That
/// happens once, tanh at 0.14 T (0.16053070 against 0.160531: 1.8e-6 relative, all of it
/// the table's rounding); the other eight agree to 1e-6 relative. Our values must also
/// round to the printed digits. Full-precision accuracy is checked against bisection in
/// `material_matches_full_precision_bisection`.
#[test]
fn reference_isolated_sphere_section1() {
    let table: [(Kind, [&str; 3]); 3] = [
        (Kind::Tanh, ["0.160531", "0.469293", "0.992391"]),
        (Kind::Langevin, ["0.160143", "0.458111", "0.888211"]),
        (Kind::Fk, ["0.151664", "0.394444", "0.763015"]),
    ];
    let mut within_1e6 = 0;
    for (kind, row) in table {
        let mat = material(kind, MS, CHI, SPHERE);
        for (b, expected) in [0.14, 0.42, 1.4].into_iter().zip(row) {
            let ratio = mat.magnetization(b / MU0) / mat.saturation();
            assert_eq!(format!("{ratio:.6}"), expected, "{kind:?} at {b} T");
            let r: f64 = expected.parse().unwrap();
            let tol = (1e-6 * r).max(5e-7);
            assert!((ratio - r).abs() <= tol, "{kind:?} {b} T: {ratio}");
            if rel(ratio, r) <= 1e-6 {
                within_1e6 += 1;
            }
        }
    }
    assert_eq!(
        within_1e6, 8,
        "all but tanh at 0.14 T agree to 1e-6 relative"
    );
    // A regression pin on the unrounded value of that entry (this solver, 1e-13 accurate).
    let tanh = material(Kind::Tanh, MS, CHI, SPHERE);
    assert!((tanh.magnetization(0.14 / MU0) / MS - 0.160_530_705).abs() < 1e-9);
}

/// docs/reference.md section 1: for Frohlich-Kennelly, Eq. 10 of an isolated particle is the
/// quadratic $(\chi N) m^2 - (1 + \chi h + \chi N) m + \chi h = 0$ in $m = M/M_S$,
/// $h = H/M_S$, $N = -\alpha$, whose root continuous at $N = 0$ is the smaller one for
/// $N > 0$. It is evaluated here without cancellation as $m = 2\chi h/(B + \sqrt D)$ with
/// $D = (1 + \chi h - \chi N)^2 + 4\chi N$ for $N \ge 0$ (both terms positive) and
/// $D = B^2 - 4\chi N\chi h$ for $N < 0$ (also a sum of positives), so it is good to a few
/// ulps; the solver to about 1e-15. Tolerance 1e-12 relative as specified.
#[test]
fn frohlich_kennelly_closed_form() {
    let closed = |chi: f64, alpha: f64, h: f64| {
        let (p, q) = (chi * h, -chi * alpha);
        let b = 1.0 + p + q;
        let d = if q >= 0.0 {
            (1.0 + p - q).powi(2) + 4.0 * q
        } else {
            b * b - 4.0 * q * p
        };
        2.0 * p / (b + d.sqrt())
    };
    // A fixed pseudo-random sequence of (chi, alpha, h), from the crate's generator.
    let mut rng = mrfluid::rng::Rng::new(0x9E37_79B9_7F4A_7C15);
    let mut uniform = move || rng.uniform();
    let mut cases = vec![(CHI, SPHERE)];
    for _ in 0..40 {
        let chi = 10f64.powf(-3.0 + 6.0 * uniform());
        // alpha from -2 to 0.9 / chi
        let alpha = -2.0 + (2.0 + 0.9 / chi) * uniform();
        cases.push((chi, alpha));
    }
    for (chi, alpha) in cases {
        let mat = material(Kind::Fk, MS, chi, alpha);
        for _ in 0..50 {
            let h = MS * 10f64.powf(-8.0 + 12.0 * uniform()); // H / Ms from 1e-8 to 1e4
            let m = mat.magnetization(h) / MS;
            let m_ref = closed(chi, alpha, h / MS);
            assert!(
                relative_eq!(m, m_ref, epsilon = 0.0, max_relative = 1e-12),
                "chi {chi} alpha {alpha} h {h}: {m} vs {m_ref}"
            );
        }
    }
    // The table's material and fields once more through the closed form.
    for (b, r) in [(0.14, 0.151664), (0.42, 0.394444), (1.4, 0.763015)] {
        assert!((closed(CHI, SPHERE, b / 1.709) - r).abs() <= 5e-7);
    }
}

// ---------------------------------------------------------------------------------------
// 3. Langevin numerics against a double-double continued fraction
// ---------------------------------------------------------------------------------------

/// A double-double number `hi + lo` (about 106 bits), enough to make the reference's own
/// rounding negligible (1e-30) against the 1e-14 being tested.
#[derive(Clone, Copy, Debug)]
struct Dd(f64, f64);

impl Dd {
    fn from(x: f64) -> Self {
        Dd(x, 0.0)
    }
    fn two_sum(a: f64, b: f64) -> Self {
        let s = a + b;
        let bb = s - a;
        Dd(s, (a - (s - bb)) + (b - bb))
    }
    fn norm(self) -> Self {
        let s = self.0 + self.1;
        Dd(s, self.1 - (s - self.0))
    }
    fn add(self, o: Dd) -> Dd {
        let s = Dd::two_sum(self.0, o.0);
        Dd(s.0, s.1 + self.1 + o.1).norm()
    }
    fn neg(self) -> Dd {
        Dd(-self.0, -self.1)
    }
    fn sub(self, o: Dd) -> Dd {
        self.add(o.neg())
    }
    fn mul(self, o: Dd) -> Dd {
        let p = self.0 * o.0;
        // mul_add is a correctly rounded fused multiply-add: the exact error of p.
        let e = self.0.mul_add(o.0, -p);
        Dd(p, e + self.0 * o.1 + self.1 * o.0).norm()
    }
    fn div(self, o: Dd) -> Dd {
        let q1 = self.0 / o.0;
        let r = self.sub(o.mul(Dd::from(q1)));
        let q2 = r.0 / o.0;
        let r = r.sub(o.mul(Dd::from(q2)));
        let q3 = r.0 / o.0;
        Dd::from(q1).add(Dd::from(q2)).add(Dd::from(q3))
    }
    fn to_f64(self) -> f64 {
        self.0 + self.1
    }
}

/// Levels of the continued fraction. Its truncation error at $y \le 40$ is far below
/// 1e-30 at 200 levels; `reference_continued_fraction_is_converged` checks it.
const CF_LEVELS: usize = 200;
/// Above this $\lvert y\rvert$ the reference uses $1 - 1/y$ and $1/y^2$, whose neglected
/// terms $2e^{-2y}$ and $4e^{-2y}$ are below 1e-30 relative.
const CF_MAX: f64 = 40.0;

/// Lambert's continued fraction $\mathcal L(y) = y/(3 + y^2/(5 + y^2/(7 + \dots)))$,
/// evaluated bottom-up in double-double with `levels` levels. With $s = y^2$,
/// $T_n = (2n+3) + s/T_{n+1}$ and $D_n = \mathrm dT_n/\mathrm ds = 1/T_{n+1} -
/// s D_{n+1}/T_{n+1}^2$; returns $(T_0, D_0)$, so that $\mathcal L = y/T_0$ and
/// $\mathcal L' = (T_0 - 2 s D_0)/T_0^2$.
fn langevin_cf_parts(s: Dd, levels: usize) -> (Dd, Dd) {
    let mut t = Dd::from((2 * levels + 3) as f64);
    let mut d = Dd::from(0.0);
    for n in (0..levels).rev() {
        let inv = Dd::from(1.0).div(t);
        // D_n uses T_{n+1} (= t before the update).
        d = inv.sub(s.mul(d).mul(inv).mul(inv));
        t = Dd::from((2 * n + 3) as f64).add(s.mul(inv));
    }
    (t, d)
}

/// $\mathcal L'$ from the parts.
fn cf_derivative(s: Dd, (t, d): (Dd, Dd)) -> Dd {
    t.sub(Dd::from(2.0).mul(s).mul(d)).div(t.mul(t))
}

/// $(\mathcal L(y), \mathcal L'(y))$ by the continued fraction, $y \ge 0$.
fn langevin_cf(y: Dd, levels: usize) -> (Dd, Dd) {
    let s = y.mul(y);
    let parts = langevin_cf_parts(s, levels);
    (y.div(parts.0), cf_derivative(s, parts))
}

/// Reference $(\mathcal L(y), \mathcal L'(y))$ in double-double for any finite `y`.
fn langevin_reference(y: Dd) -> (Dd, Dd) {
    let neg = y.0 < 0.0;
    let a = if neg { y.neg() } else { y };
    let (l, dl) = if a.0 <= CF_MAX {
        langevin_cf(a, CF_LEVELS)
    } else {
        let inv = Dd::from(1.0).div(a);
        (Dd::from(1.0).sub(inv), inv.mul(inv))
    };
    (if neg { l.neg() } else { l }, dl)
}

/// Arguments for the Langevin checks: log-spaced from 1e-300 to 1e300 (20 per decade),
/// a dense linear sweep of [0, 45] (where both branches and the reference's switch live),
/// and the neighbourhood of the series/closed-form switch at 1, all with both signs.
fn langevin_arguments() -> Vec<f64> {
    let mut ys = logspace(-300.0, 300.0, 20);
    ys.extend((1..=9000).map(|i| i as f64 * 0.005));
    let mut y = 1.0f64;
    for _ in 0..64 {
        ys.push(y);
        y = y.next_up();
    }
    let mut y = 1.0f64;
    for _ in 0..64 {
        y = y.next_down();
        ys.push(y);
    }
    ys.extend((1..16).flat_map(|k| [1.0 + 10f64.powi(-k), 1.0 - 10f64.powi(-k)]));
    ys.extend([
        f64::MIN_POSITIVE,
        1e-308,
        5e-324,
        1.3e154,
        1.4e154,
        1e200,
        f64::MAX,
    ]);
    let negatives: Vec<f64> = ys.iter().map(|y| -y).collect();
    ys.extend(negatives);
    ys
}

/// The reference itself: 200 and 300 levels agree to 1e-28 at the largest argument where
/// it is used, and the asymptotic forms match the fraction at the switch $y = 40$.
#[test]
fn reference_continued_fraction_is_converged() {
    for y in [1.0, 10.0, 25.0, CF_MAX] {
        let (a, da) = langevin_cf(Dd::from(y), CF_LEVELS);
        let (b, db) = langevin_cf(Dd::from(y), 300);
        assert!(a.sub(b).to_f64().abs() <= 1e-28 * b.to_f64(), "L at {y}");
        assert!(
            da.sub(db).to_f64().abs() <= 1e-28 * db.to_f64(),
            "L' at {y}"
        );
    }
    let (l, dl) = langevin_cf(Dd::from(CF_MAX), CF_LEVELS);
    let inv = Dd::from(1.0).div(Dd::from(CF_MAX));
    let el = l.sub(Dd::from(1.0).sub(inv)).to_f64().abs();
    let edl = dl.sub(inv.mul(inv)).to_f64().abs() / inv.mul(inv).to_f64();
    println!("at y = 40: |L - (1 - 1/y)| = {el:e}, L' relative to 1/y^2: {edl:e}");
    assert!(el <= 1e-28 && edl <= 1e-26);
    // and the fraction reproduces closed forms at moderate y: L(2) = coth 2 - 1/2
    let (l2, _) = langevin_cf(Dd::from(2.0), CF_LEVELS);
    assert!(rel(l2.to_f64(), 1.0 / 2f64.tanh() - 0.5) <= 1e-15);
}

/// Requirement 3: `langevin_function` and `langevin_derivative` have relative error below
/// 1e-14 at every tested argument from 1e-300 to 1e300 (and the extremes), both signs.
#[test]
fn langevin_function_and_derivative_to_1e14() {
    let (mut worst_l, mut worst_dl) = (0.0f64, 0.0f64);
    for y in langevin_arguments() {
        let (l, dl) = langevin_reference(Dd::from(y));
        let (l, dl) = (l.to_f64(), dl.to_f64());
        let el = rel(langevin_function(y), l);
        let edl = rel(langevin_derivative(y), dl);
        assert!(el < 1e-14, "L({y:e}) = {} vs {l}", langevin_function(y));
        assert!(
            edl < 1e-14,
            "L'({y:e}) = {} vs {dl}",
            langevin_derivative(y)
        );
        worst_l = worst_l.max(el);
        worst_dl = worst_dl.max(edl);
    }
    println!("worst relative error: L {worst_l:.2e}, L' {worst_dl:.2e}");
    assert_eq!(langevin_function(0.0), 0.0);
    assert_eq!(langevin_derivative(0.0), 1.0 / 3.0);
}

/// Requirement 3 for the law: $M = M_S\mathcal L(3\chi H/M_S)$ and
/// $\mathrm dM/\mathrm dH = 3\chi\mathcal L'$ to 1e-14 relative for $H$ from 1e-300 to
/// 1e300 A/m, both signs, for three materials. The reference argument $3\chi H/M_S$ is
/// formed in double-double; the law rounds $b = 3\chi/M_S$ and $bH$ (up to 1.5 ulp in $y$),
/// which moves $M$ by at most that ($y\mathcal L'/\mathcal L \le 1$) and $M'$ by at most
/// twice that ($\lvert y\mathcal L''/\mathcal L'\rvert \le 2$): well inside 1e-14. For
/// $\lvert y\rvert \le 40$ the reference is $M = 3\chi H/T_0$, which never forms the
/// (possibly subnormal) $y$ itself.
#[test]
fn langevin_law_to_1e14() {
    for (ms, chi) in [(MS, CHI), (1.0e3, 1e-8), (1.0e7, 1.0e6)] {
        let l = Langevin::new(ms, chi).unwrap();
        let mut hs = logspace(-300.0, 300.0, 10);
        // the series/closed-form switch of this law, y = 1
        let h1 = ms / (3.0 * chi);
        hs.extend((-40..=40).map(|k| h1 * (1.0 + k as f64 * 1e-16)));
        hs.extend(logspace(-3.0, 2.0, 200).into_iter().map(|x| x * h1));
        for h in hs.iter().flat_map(|&h| [h, -h]) {
            let three_chi_h = Dd::from(3.0 * chi).mul(Dd::from(h));
            let y = three_chi_h.div(Dd::from(ms));
            let (m_ref, dl_ref) = if y.0.abs() <= CF_MAX {
                let s = y.mul(y);
                let parts = langevin_cf_parts(s, CF_LEVELS);
                (three_chi_h.div(parts.0), cf_derivative(s, parts))
            } else {
                let (l, dl) = langevin_reference(y);
                (Dd::from(ms).mul(l), dl)
            };
            let m_ref = m_ref.to_f64();
            let dm_ref = Dd::from(3.0 * chi).mul(dl_ref).to_f64();
            let (m, dm) = l.magnetization_and_derivative(h);
            assert!(
                rel(m, m_ref) < 1e-14,
                "ms {ms} chi {chi} H {h:e}: M {m} vs {m_ref}"
            );
            assert!(
                rel(dm, dm_ref) < 1e-14,
                "ms {ms} chi {chi} H {h:e}: M' {dm} vs {dm_ref}"
            );
            assert_eq!(l.magnetization(h), m);
            assert_eq!(l.derivative(h), dm);
        }
    }
}

/// Exact zero at zero; no NaN and no overflow at huge arguments (1e300, f64::MAX, infinity)
/// for the three laws and for `Material` (with $\alpha$ of each sign): $M \to \pm M_S$
/// (within 1e-15 relative: the laws' $1 - O(1/x)$ tails are below that at these fields),
/// derivatives finite and non-negative.
#[test]
fn zero_and_huge_arguments() {
    for kind in KINDS {
        for (ms, chi) in [(MS, CHI), (1.0, 1e6), (1e7, 1e-8)] {
            let l = law(kind, ms, chi);
            assert_eq!(l.magnetization(0.0), 0.0, "{kind:?}");
            assert_eq!(l.magnetization(-0.0), 0.0, "{kind:?}");
            assert_eq!(l.derivative(0.0), chi, "{kind:?}");
            for h in [1e300, f64::MAX, f64::INFINITY] {
                for s in [1.0, -1.0] {
                    let (m, d) = l.magnetization_and_derivative(s * h);
                    assert!(
                        relative_eq!(m, s * ms, epsilon = 0.0, max_relative = 1e-15),
                        "{kind:?} {h}: {m}"
                    );
                    assert!(m.is_finite() && m.abs() <= ms, "{kind:?} {h}");
                    assert!(d.is_finite() && d >= 0.0, "{kind:?} {h}: {d}");
                    assert_eq!(l.magnetization(s * h), m);
                    assert_eq!(l.derivative(s * h), d);
                }
            }
            for alpha in [SPHERE, 0.0, 0.5 / chi] {
                let mat = material(kind, ms, chi, alpha);
                let sol = mat.solve(0.0, f64::NAN);
                assert_eq!(
                    (sol.magnetization, sol.derivative, sol.iterations),
                    (0.0, mat.chi_part(), 0)
                );
                for h in [1e300, f64::MAX, f64::INFINITY] {
                    for s in [1.0, -1.0] {
                        let sol = mat.solve(s * h, f64::NAN);
                        let (m, d, _) = (sol.magnetization, sol.derivative, sol.iterations);
                        assert!(m.is_finite() && d.is_finite() && d >= 0.0, "{kind:?} {h}");
                        assert!(
                            relative_eq!(m, s * ms, epsilon = 0.0, max_relative = 1e-15),
                            "{kind:?} {h}: {m}"
                        );
                        let dd = mat.magnetization_derivative(s * h);
                        assert!(dd.is_finite() && dd >= 0.0);
                    }
                }
                assert!(mat.magnetization(f64::NAN).is_nan());
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// 4. Hard inputs and accuracy of Material
// ---------------------------------------------------------------------------------------

/// Requirement 4: `Material::magnetization` against a full-precision bisection for
/// `h_ext` = 0 and from 1e-300 to 1e12 A/m (log-spaced), for the three laws, three
/// susceptibilities (5.7, 1e-8, 1e6) and $\alpha\chi$ from $-\chi$ (alpha = -1) to 0.9.
///
/// Tolerance: 1e-13 relative times $\max(1, 1/g')$, $g' = 1 - \alpha F'$ at the root. For
/// $\alpha \le 0$ this is 1e-13 exactly ($g' \ge 1$). For $\alpha > 0$ rounding noise in
/// $g$, about $\epsilon M$ for both methods, moves either root by that over $g'$: the
/// problem itself, not the method, limits agreement there (to 1e-12 at $\alpha\chi = 0.9$).
#[test]
fn material_matches_full_precision_bisection() {
    let mut hs = vec![0.0];
    hs.extend(logspace(-300.0, 12.0, 4));
    hs.extend(logspace(2.0, 8.0, 40));
    let mut worst = 0.0f64;
    for kind in KINDS {
        for chi in [CHI, 1e-8, 1e6] {
            for alpha in [-1.0, SPHERE, 0.0, 0.5 / chi, 0.9 / chi] {
                let mat = material(kind, MS, chi, alpha);
                for &h in &hs {
                    let m = mat.magnetization(h);
                    if h == 0.0 {
                        assert_eq!(m, 0.0);
                        continue;
                    }
                    let r = bisect_eq10(mat.law(), alpha, h);
                    let gp = 1.0 - alpha * mat.law().derivative(h + alpha * r);
                    let e = rel(m, r);
                    worst = worst.max(e * gp.min(1.0));
                    assert!(
                        e <= 1e-13 / gp.min(1.0),
                        "{kind:?} chi {chi} alpha {alpha} h {h:e}: {m} vs {r} ({e:e})"
                    );
                    assert_eq!(mat.magnetization(-h), -m, "odd");
                }
            }
        }
    }
    println!("worst relative error * min(1, g'): {worst:.2e}");
}

/// Requirement 4: $\alpha\chi = 1 - 10^{-9}$, the edge of the admissible domain. The root is
/// ill-conditioned there (forward relative error up to $\epsilon/(1-\alpha F')$, i.e. 1e-7
/// in the linear regime), so the meaningful checks are the Eq. 10 residual at the
/// rounding level (16 ulps of $M$, plus the smallest normal for subnormal $M$; the law
/// evaluated by the test and inside the solver may differ by a few ulps),
/// monotonicity in the field, the bracket $F(h) \le M \le M_S$, agreement with bisection to
/// the conditioning bound $10\epsilon/g'$, and a bounded iteration count.
#[test]
fn near_self_feedback_limit() {
    let mut hs = logspace(-300.0, 12.0, 2);
    hs.extend(logspace(-6.0, 8.0, 20));
    hs.sort_by(f64::total_cmp);
    for kind in KINDS {
        for chi in [CHI, 1e-8, 1e6] {
            let alpha = (1.0 - 1e-9) / chi;
            let mat = material(kind, MS, chi, alpha);
            let l = mat.law();
            let mut last = 0.0;
            let mut max_iterations = 0;
            for &h in &hs {
                let sol = mat.solve(h, f64::NAN);
                let (m, d, it) = (sol.magnetization, sol.derivative, sol.iterations);
                max_iterations = max_iterations.max(it);
                let residual = (m - l.magnetization(h + alpha * m)).abs();
                assert!(
                    residual <= 16.0 * f64::EPSILON * m + f64::MIN_POSITIVE,
                    "{kind:?} chi {chi} h {h:e}: residual {residual:e}, M {m:e}"
                );
                let f = l.magnetization(h);
                assert!(
                    m >= f * (1.0 - 4.0 * f64::EPSILON) && m <= MS,
                    "{kind:?} bracket"
                );
                assert!(m >= last, "{kind:?} chi {chi} h {h:e}: not monotone");
                assert!(d.is_finite() && d >= 0.0);
                last = m;
                let r = bisect_eq10(l, alpha, h);
                let gp = 1.0 - alpha * l.derivative(h + alpha * r);
                assert!(
                    rel(m, r) <= 10.0 * f64::EPSILON / gp + 1e-15,
                    "{kind:?} chi {chi} h {h:e}: {m} vs {r}, g' {gp:e}"
                );
            }
            assert!(max_iterations <= 40, "{kind:?} chi {chi}: {max_iterations}");
        }
    }
}

/// Requirement 4: tiny and huge fields and susceptibilities. At $h = 10^{-300}$ the
/// response is linear, $M = \chi_\mathrm{part} h$ to the rounding of the law (the dropped
/// nonlinear terms are $O(x^2) \approx 10^{-580}$): 4 ulps times the conditioning
/// $\max(1, 1/(1-\alpha\chi))$ (rounding in $1 - \alpha\chi$ alone moves
/// $\chi_\mathrm{part}$ by $\epsilon/(1-\alpha\chi)$). Negative fields mirror exactly.
/// `alpha = 0` gives $M = F(h)$ exactly, with no iteration.
#[test]
fn hard_inputs() {
    for kind in KINDS {
        for chi in [1e-8, CHI, 1e6] {
            for alpha in [SPHERE, 0.0, 0.5 / chi, (1.0 - 1e-9) / chi] {
                let mat = material(kind, MS, chi, alpha);
                let tol = 4.0 * f64::EPSILON / (1.0 - alpha * chi).min(1.0);
                let sol = mat.solve(1e-300, f64::NAN);
                let (m, d, _) = (sol.magnetization, sol.derivative, sol.iterations);
                assert!(
                    rel(m, mat.chi_part() * 1e-300) <= tol,
                    "{kind:?} {chi} {alpha}"
                );
                assert!(rel(d, mat.chi_part()) <= tol, "{kind:?} {chi} {alpha}");
                let sol = mat.solve(-1e-300, f64::NAN);
                let (mn, dn, _) = (sol.magnetization, sol.derivative, sol.iterations);
                assert_eq!((mn, dn), (-m, d));
                for h in [1e3, 1e6, 1e300] {
                    assert_eq!(mat.magnetization(-h), -mat.magnetization(h));
                    assert_eq!(
                        mat.magnetization_derivative(-h),
                        mat.magnetization_derivative(h)
                    );
                }
            }
            let free = material(kind, MS, chi, 0.0);
            for h in [1e-300, 1.0, 1e5, 1e300] {
                let sol = free.solve(h, f64::NAN);
                let (m, d, it) = (sol.magnetization, sol.derivative, sol.iterations);
                let (f, fp) = free.law().magnetization_and_derivative(h);
                assert_eq!((m, d, it), (f, fp, 0));
            }
        }
    }
}

/// Requirement 4: iteration counts of `Material::solve` for the paper's materials over a
/// log sweep of 1e-6 to 1e12 A/m (10 per decade): median at most 8 (it is 1 or 2) and maximum at
/// most 8 (it is 5); a `guess` that is the answer ends in at most 2 iterations, one 1 %
/// off in at most 5, at the same result to 8 ulps (the stopping level).
#[test]
fn solve_iteration_counts() {
    let hs = logspace(-6.0, 12.0, 10);
    for kind in KINDS {
        for alpha in [SPHERE, -1.0, 0.5 / CHI] {
            let mat = material(kind, MS, CHI, alpha);
            let mut its: Vec<usize> = hs
                .iter()
                .map(|&h| mat.solve(h, f64::NAN).iterations)
                .collect();
            its.sort_unstable();
            let median = its[its.len() / 2];
            let max = *its.last().unwrap();
            println!("{kind:?} alpha {alpha:.3}: median {median}, max {max}");
            assert!(
                median <= 8 && max <= 8,
                "{kind:?} alpha {alpha}: {median} {max}"
            );
            for &h in &hs {
                let m = mat.magnetization(h);
                if m > 0.0 && m < MS {
                    let sol = mat.solve(h, m);
                    let (m2, _, it) = (sol.magnetization, sol.derivative, sol.iterations);
                    assert!(it <= 2, "{kind:?} h {h}: warm start took {it}");
                    assert_relative_eq!(m2, m, epsilon = 0.0, max_relative = 8.0 * f64::EPSILON);
                    // a guess 1 % off, as from a self-consistency iteration
                    let sol = mat.solve(h, 0.99 * m);
                    let (m3, _, it) = (sol.magnetization, sol.derivative, sol.iterations);
                    assert!(it <= 5, "{kind:?} h {h}: warm start took {it}");
                    assert_relative_eq!(m3, m, epsilon = 0.0, max_relative = 8.0 * f64::EPSILON);
                }
            }
        }
    }
}

/// The derivative returned by `solve` (possibly extrapolated by a cubic Hermite step, see
/// its docs) against the full-precision `magnetization_derivative`: below 1e-10 relative,
/// the documented bound (the extrapolation error is about $F''''\,\delta u^2\,\delta M$
/// with the last two steps $\delta u \lesssim 10^{-4}$, $\delta M \lesssim 10^{-8}$
/// relative; observed 3e-12).
#[test]
fn solve_derivative_close_to_exact() {
    let mut worst = 0.0f64;
    for kind in KINDS {
        for alpha in [SPHERE, -1.0, 0.0, 0.5 / CHI, 0.9 / CHI] {
            let mat = material(kind, MS, CHI, alpha);
            for h in logspace(-3.0, 9.0, 50) {
                let d = mat.solve(h, f64::NAN).derivative;
                let exact = mat.magnetization_derivative(h);
                worst = worst.max(rel(d, exact));
                assert!(rel(d, exact) <= 1e-10, "{kind:?} alpha {alpha} h {h}");
            }
        }
    }
    println!("worst relative difference of solve's dM/dh: {worst:.2e}");
}

// ---------------------------------------------------------------------------------------
// Constructors
// ---------------------------------------------------------------------------------------

/// Requirement 4: each constructor rejects NaN, infinities, zero and negative $M_S$ and
/// $\chi$ with `NotPositive` naming the parameter (in the variant and in the message).
#[test]
fn law_constructors_reject_bad_parameters() {
    type Ctor = fn(f64, f64) -> Result<Arc<dyn MagnetizationModel>, ParameterError>;
    let ctors: [(&str, Ctor); 3] = [
        ("tanh", |ms, chi| Ok(Arc::new(Tanh::new(ms, chi)?))),
        ("langevin", |ms, chi| Ok(Arc::new(Langevin::new(ms, chi)?))),
        ("fk", |ms, chi| {
            Ok(Arc::new(FrohlichKennelly::new(ms, chi)?))
        }),
    ];
    let bad = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        0.0,
        -0.0,
        -1.0,
        -1e6,
    ];
    for (name, ctor) in ctors {
        assert!(ctor(MS, CHI).is_ok());
        for v in bad {
            for (ms, chi, param) in [(v, CHI, "Ms"), (MS, v, "chi")] {
                let err = match ctor(ms, chi) {
                    Err(e) => e,
                    Ok(_) => panic!("{name} accepted {param} = {v}"),
                };
                match &err {
                    ParameterError::NotPositive { name: n, value } => {
                        assert!(n.contains(param), "{name}: {n}");
                        assert!(value.is_nan() && v.is_nan() || *value == v);
                    }
                    other => panic!("{name} {param} = {v}: wrong variant {other:?}"),
                }
                let msg = err.to_string();
                assert!(msg.contains(param) && msg.contains("positive"), "{msg}");
            }
        }
    }
}

/// A user law reporting whatever $M_S$, $\chi$ and maximum slope it is given.
#[derive(Debug)]
struct Reported {
    ms: f64,
    chi: f64,
    max_slope: f64,
}
impl MagnetizationModel for Reported {
    fn saturation(&self) -> f64 {
        self.ms
    }
    fn susceptibility(&self) -> f64 {
        self.chi
    }
    fn magnetization(&self, h: f64) -> f64 {
        (self.chi * h).clamp(-self.ms, self.ms)
    }
    fn derivative(&self, h: f64) -> f64 {
        if (self.chi * h).abs() < self.ms {
            self.chi
        } else {
            0.0
        }
    }
    fn max_slope(&self) -> f64 {
        self.max_slope
    }
}

/// Requirement 4: `Material::new` and `from_arc` reject non-finite alpha (`NotFinite`
/// naming "alpha"), $\alpha\chi \ge 1$ (`SelfFeedback` with the product, message naming
/// alpha and chi), also when only the law's maximum slope makes the product reach 1, and a
/// user law that reports a bad $M_S$ or $\chi$ (`NotPositive`).
#[test]
fn material_constructor_rejections() {
    for kind in KINDS {
        for alpha in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let err = Material::from_arc(law(kind, MS, CHI), alpha).unwrap_err();
            assert!(matches!(
                err,
                ParameterError::NotFinite { name: "alpha", .. }
            ));
            assert!(err.to_string().contains("alpha"));
        }
        for alpha in [1.0 / CHI, 1.5 / CHI, 1e300] {
            let err = Material::from_arc(law(kind, MS, CHI), alpha).unwrap_err();
            match err {
                ParameterError::SelfFeedback {
                    alpha: a,
                    chi,
                    product,
                } => {
                    assert_eq!((a, chi), (alpha, CHI));
                    assert_eq!(product, alpha * CHI);
                    assert!(product >= 1.0);
                }
                ref other => panic!("wrong variant {other:?}"),
            }
            let msg = err.to_string();
            assert!(msg.contains("alpha") && msg.contains("chi"), "{msg}");
        }
        // the largest admissible alpha below 1 / chi is accepted
        assert!(Material::from_arc(law(kind, MS, CHI), (1.0 - 1e-12) / CHI).is_ok());
    }
    // A law steeper somewhere than at zero: alpha * max_slope decides.
    let steep = Reported {
        ms: 1e6,
        chi: 2.0,
        max_slope: 4.0,
    };
    let err = Material::new(steep, 0.3).unwrap_err(); // 0.3 * 2 < 1 <= 0.3 * 4
    assert!(matches!(err, ParameterError::SelfFeedback { chi, .. } if chi == 4.0));
    for (ms, chi, param) in [(f64::NAN, 1.0, "Ms"), (1e6, -2.0, "chi"), (0.0, 1.0, "Ms")] {
        let err = Material::new(
            Reported {
                ms,
                chi,
                max_slope: chi,
            },
            SPHERE,
        )
        .unwrap_err();
        assert!(matches!(err, ParameterError::NotPositive { name, .. } if name.contains(param)));
        assert!(err.to_string().contains(param));
    }
}

/// `suspension_saturation` (Sec. 3.2.2, $M_S = \phi M_{S,\mathrm{bulk}}$): value, and
/// rejections naming the parameter.
#[test]
fn suspension_saturation_values_and_rejections() {
    assert_eq!(suspension_saturation(0.0, MS).unwrap(), 0.0);
    assert_eq!(suspension_saturation(1.0, MS).unwrap(), MS);
    assert_relative_eq!(
        suspension_saturation(0.3, MS).unwrap(),
        0.3 * MS,
        epsilon = 0.0,
        max_relative = f64::EPSILON
    );
    for phi in [f64::NAN, -0.1, 1.0 + 1e-12, f64::INFINITY] {
        let err = suspension_saturation(phi, MS).unwrap_err();
        assert!(matches!(err, ParameterError::OutOfRange { .. }));
        assert!(err.to_string().contains("phi"));
    }
    for ms in [f64::NAN, -1.0, f64::INFINITY] {
        let err = suspension_saturation(0.3, ms).unwrap_err();
        assert!(matches!(err, ParameterError::Negative { .. }));
        assert!(err.to_string().contains("saturation magnetization"));
    }
}

// ---------------------------------------------------------------------------------------
// Eq. 17 and the vector form
// ---------------------------------------------------------------------------------------

/// Eq. 17 both ways (the round trip to 4 ulps times its condition number $1 + \lvert\alpha
/// \rvert\chi$: recovering $\chi_\mathrm{mat}$ from $\chi_\mathrm{part} \approx
/// 1/\lvert\alpha\rvert$ cancels), the sphere value $\chi_\mathrm{sphere} = 3\chi/(3+\chi)$,
/// and that the
/// low-field slope of `Material::magnetization` is $\chi_\mathrm{part}$ (Eq. 16): at
/// $x \le 10^{-10}$ the nonlinear terms are at most $x/(1-\alpha\chi) \le 2\cdot10^{-10}$
/// relative (FK, amplified by the self-field feedback), so 1e-9.
#[test]
fn eq17_conversions_and_low_field_slope() {
    for chi in [1e-3, 1.0, CHI, 1e3] {
        for alpha in [-1.0, SPHERE, 0.0, 0.5 / chi] {
            let cp = chi_particle(chi, alpha);
            let tol = 4.0 * f64::EPSILON * (1.0 + alpha.abs() * chi);
            assert!(rel(chi_material(cp, alpha), chi) <= tol, "{chi} {alpha}");
            for kind in KINDS {
                let mat = material(kind, MS, chi, alpha);
                assert_eq!(mat.chi_part(), cp);
                assert_eq!(mat.chi_mat(), chi);
                let c = 0.5 * chi;
                assert!(rel(mat.to_chi_mat(mat.to_chi_part(c)), c) <= tol);
                let h = 1e-10 * MS / cp.max(chi);
                let e = rel(mat.magnetization(h) / h, cp);
                assert!(e <= 1e-9, "{kind:?} chi {chi} alpha {alpha}: {e:e}");
                assert_eq!(mat.magnetization_derivative(0.0), cp);
            }
        }
        assert!(rel(chi_particle(chi, SPHERE), 3.0 * chi / (3.0 + chi)) <= 4.0 * f64::EPSILON);
    }
}

/// The vector form of Eq. 10: parallel to $\mathbf B$, of length `magnetization(|B|/mu0)`;
/// zero for zero; finite for components up to f64::MAX and down to subnormal; NaN for NaN.
#[test]
fn magnetization_vector() {
    let mat = material(Kind::Langevin, MS, CHI, SPHERE);
    for b in [
        DVec3::new(0.3, -0.2, 0.9),
        DVec3::new(1e-3, 0.0, 0.0),
        DVec3::new(0.0, 0.0, -2.0),
    ] {
        let m = mat.magnetization_vector(b);
        assert!(rel(m.length(), mat.magnetization(b.length() / MU0)) <= 1e-15);
        assert!((m.normalize() - b.normalize()).length() <= 1e-15);
    }
    assert_eq!(mat.magnetization_vector(DVec3::ZERO), DVec3::ZERO);
    let huge = DVec3::new(f64::MAX, -f64::MAX, 1.0);
    let m = mat.magnetization_vector(huge);
    assert!(rel(m.length(), MS) <= 1e-15);
    assert!((m / MS - DVec3::new(1.0, -1.0, 0.0) / 2f64.sqrt()).length() <= 1e-15);
    let tiny = DVec3::new(3e-200, 4e-200, 0.0); // |B|^2 underflows
    let m = mat.magnetization_vector(tiny); // |M|^2 underflows too: compare components
    let expected = mat.chi_part() * 5e-200 / MU0;
    assert!(
        rel(m.x, 0.6 * expected) <= 1e-15 && rel(m.y, 0.8 * expected) <= 1e-15,
        "{m}"
    );
    assert_eq!(m.z, 0.0);
    assert!(mat
        .magnetization_vector(DVec3::new(f64::NAN, 0.0, 1.0))
        .is_nan());
    assert!(mat
        .magnetization_vector(DVec3::new(f64::INFINITY, 0.0, 1.0))
        .is_nan());
}

// ---------------------------------------------------------------------------------------
// 2. Properties
// ---------------------------------------------------------------------------------------

mod properties {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::FileFailurePersistence;

    fn kind() -> impl Strategy<Value = Kind> {
        prop_oneof![Just(Kind::Tanh), Just(Kind::Langevin), Just(Kind::Fk)]
    }
    /// A law of random kind with $M_S$ in 1e3..1e7 A/m and $\chi$ in 1e-3..1e3 (log).
    fn any_law() -> impl Strategy<Value = (Kind, f64, f64)> {
        (kind(), 3.0..7.0f64, -3.0..3.0f64)
            .prop_map(|(k, lms, lchi)| (k, 10f64.powf(lms), 10f64.powf(lchi)))
    }
    /// A field in units of the law's scale $M_S/\chi$: $x$ log-uniform in 1e-12..1e6.
    fn scaled_field() -> impl Strategy<Value = f64> {
        (-12.0..6.0f64, any::<bool>()).prop_map(|(e, neg)| {
            let x = 10f64.powf(e);
            if neg {
                -x
            } else {
                x
            }
        })
    }
    /// alpha with alpha * chi in [-5, 0.95], a third of the cases exactly 0, a third > 0.
    fn alpha_for(chi: f64) -> impl Strategy<Value = f64> {
        prop_oneof![
            (-5.0..0.0f64).prop_map(move |p| p / chi),
            Just(0.0),
            (0.0..0.95f64).prop_map(move |p| p / chi),
        ]
    }

    proptest! {
        // Failing seeds are kept in proptest-regressions/ (committed) and replayed first.
        #![proptest_config(ProptestConfig {
            cases: 512,
            failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
                "proptest-regressions/magnetization.txt",
            ))),
            ..ProptestConfig::default()
        })]

        /// Odd, bitwise: $M(-h) = -M(h)$ and $M'(-h) = M'(h)$.
        #[test]
        fn odd((k, ms, chi) in any_law(), x in scaled_field()) {
            let l = law(k, ms, chi);
            let h = x * ms / chi;
            prop_assert_eq!(l.magnetization(-h), -l.magnetization(h));
            prop_assert_eq!(l.derivative(-h), l.derivative(h));
        }

        /// Monotone non-decreasing and bounded by $M_S$, for random pairs of fields.
        #[test]
        fn monotone_and_bounded((k, ms, chi) in any_law(), x1 in scaled_field(),
                                x2 in scaled_field()) {
            let l = law(k, ms, chi);
            let (a, b) = if x1 <= x2 { (x1, x2) } else { (x2, x1) };
            let (ma, mb) = (l.magnetization(a * ms / chi), l.magnetization(b * ms / chi));
            prop_assert!(ma <= mb, "{:?}: M({}) = {} > M({}) = {}", k, a, ma, b, mb);
            prop_assert!(ma.abs() <= ms && mb.abs() <= ms);
            prop_assert!(l.derivative(a * ms / chi) >= 0.0);
        }

        /// Slope at zero is $\chi$ to 1e-12: the derivative at 0, and the secant
        /// $M(h)/h$ at $x = 10^{-13}$ (nonlinear terms $\le x = 10^{-13}$ relative, FK).
        #[test]
        fn slope_at_zero((k, ms, chi) in any_law()) {
            let l = law(k, ms, chi);
            prop_assert!(rel(l.derivative(0.0), chi) <= 1e-12);
            let h = 1e-13 * ms / chi;
            prop_assert!(rel(l.magnetization(h) / h, chi) <= 1e-12);
        }

        /// The derivative equals a central difference of the magnetization. In $x$-units
        /// the step is $\delta = 10^{-5}\max(1, \lvert x\rvert)$: the truncation error
        /// $\lvert f'''\rvert\delta^2/6 \le 3.4\cdot10^{-11}\max(1,x^2)/\max(1,x^3)$ (all
        /// three $f'''$ are bounded by 2, and decay like $x^{-3}$) and the rounding error
        /// $\epsilon\lvert f\rvert/\delta \le 2.2\cdot10^{-11}$, both in units of $\chi$.
        /// Tolerance 1e-9 $\chi$. FK has a kink in $f''$ at 0, where the central difference
        /// is off by $O(\delta)$: it is tested for $\lvert x\rvert > 10^{-3}$ only.
        #[test]
        fn derivative_is_central_difference((k, ms, chi) in any_law(),
                                            x in -30.0..30.0f64) {
            prop_assume!(!matches!(k, Kind::Fk) || x.abs() > 1e-3);
            let l = law(k, ms, chi);
            let u = ms / chi;
            let dx = 1e-5 * x.abs().max(1.0);
            let cd = (l.magnetization((x + dx) * u) - l.magnetization((x - dx) * u))
                / (2.0 * dx * u);
            let d = l.derivative(x * u);
            prop_assert!((d - cd).abs() <= 1e-9 * chi, "{:?} x {}: {} vs {}", k, x, d, cd);
        }

        /// Continuity across the Langevin series/closed-form switch $\lvert y\rvert = 1$:
        /// at the last fields before and the first after it, $M$ and $M'$ step by no more
        /// than their true change ($\le$ slope times the field step) plus 8 ulps (each
        /// side carries up to about 4 ulps of rounding).
        #[test]
        fn langevin_switch_continuity(ms in 1e3..1e7f64, chi in 1e-3..1e3f64,
                                      neg in any::<bool>()) {
            let l = Langevin::new(ms, chi).unwrap();
            let b = 3.0 * chi / ms;
            let s = if neg { -1.0 } else { 1.0 };
            let mut h = s * (1.0 - 1e-15) / b;
            let (mut m0, mut d0) = l.magnetization_and_derivative(h);
            for _ in 0..40 {
                let h1 = if neg { h.next_down() } else { h.next_up() };
                let (m1, d1) = l.magnetization_and_derivative(h1);
                let dh = (h1 - h).abs();
                prop_assert!((m1 - m0).abs() <= chi * dh + 8.0 * f64::EPSILON * m0.abs());
                // |M''| = 3 chi b |L''| <= 0.2 chi b near y = 1
                prop_assert!((d1 - d0).abs() <= 0.2 * chi * b * dh + 8.0 * f64::EPSILON * d0);
                // monotone up to rounding (see `monotone_at_branch_switches`)
                prop_assert!(s * (m1 - m0) >= -4.0 * f64::EPSILON * m0.abs(), "jump down");
                h = h1; m0 = m1; d0 = d1;
            }
            prop_assert!(h.abs() * b > 1.0, "the sweep crossed the switch");
        }

        /// Eq. 10 residual $\lvert M - F(h + \alpha M)\rvert \le 10^{-12} M_S$ for random
        /// (law, chi, alpha, h_ext) in the valid domain, alpha of each sign and 0; also the
        /// bracket: $M$ between 0 and $F(h)$ for $\alpha < 0$, between $F(h)$ and $M_S$
        /// for $\alpha > 0$.
        #[test]
        fn eq10_residual(((k, ms, chi), alpha) in any_law()
                             .prop_flat_map(|(k, ms, chi)| (Just((k, ms, chi)), alpha_for(chi))),
                         x in scaled_field()) {
            let mat = material(k, ms, chi, alpha);
            let h = x * ms / chi;
            let m = mat.magnetization(h);
            let l = mat.law();
            let residual = (m - l.magnetization(h + alpha * m)).abs();
            prop_assert!(residual <= 1e-12 * ms, "{:?} alpha {} h {}: {}", k, alpha, h, residual);
            let f = l.magnetization(h);
            // (4 ulps: the test's F(h) and the solver's may round differently)
            let slack = 4.0 * f64::EPSILON * f.abs();
            if alpha < 0.0 {
                prop_assert!(m.abs() <= f.abs() + slack && m * h >= 0.0);
            } else {
                prop_assert!(m.abs() >= f.abs() - slack && m.abs() <= ms);
            }
        }

        /// `Material::magnetization_derivative` equals a central difference of
        /// `Material::magnetization`. Step $\delta = 10^{-5}\max(h, M_S/\chi)$; with
        /// $\alpha\chi \le 0.5$ the particle curve's third derivative is bounded like the
        /// law's (times $(1-\alpha\chi)^{-4} \le 16$), so truncation $\le 6\cdot10^{-10}$ and
        /// rounding $\le 2.2\cdot10^{-11}$ in units of $\chi_\mathrm{part}$; tolerance
        /// 2e-9 $\chi_\mathrm{part}$. FK is kept away from its kink at 0.
        #[test]
        fn material_derivative_is_central_difference(
            ((k, ms, chi), alpha) in any_law().prop_flat_map(|(k, ms, chi)| {
                (Just((k, ms, chi)), prop_oneof![
                    (-5.0..0.0f64).prop_map(move |p| p / chi),
                    Just(0.0),
                    (0.0..0.5f64).prop_map(move |p| p / chi),
                ])
            }),
            x in -30.0..30.0f64,
        ) {
            prop_assume!(!matches!(k, Kind::Fk) || x.abs() > 1e-3);
            let mat = material(k, ms, chi, alpha);
            let u = ms / chi;
            let dx = 1e-5 * x.abs().max(1.0);
            let cd = (mat.magnetization((x + dx) * u) - mat.magnetization((x - dx) * u))
                / (2.0 * dx * u);
            let d = mat.magnetization_derivative(x * u);
            prop_assert!((d - cd).abs() <= 2e-9 * mat.chi_part(),
                "{:?} alpha {} x {}: {} vs {}", k, alpha, x, d, cd);
        }
    }
}

/// No jump at the internal branch switches of the laws, where two formulas meet (tanh:
/// $\lvert x\rvert = 10^{-8}$ and $0.55$; Langevin: $\lvert y\rvert = 1$; FK:
/// $\lvert x\rvert = 1$): over 200 consecutive doubles around each, $M$ never decreases by
/// more than 4 ulps. Exact monotonicity at the scale of single ulps is out of reach of any
/// implementation that is not correctly rounded: near $y = 1$ the true increment per ulp
/// of the field is about one ulp of $M$, comparable to the few-ulp evaluation error.
#[test]
fn monotone_at_branch_switches() {
    let cases: [(Kind, &[f64]); 3] = [
        (Kind::Tanh, &[1e-8, 0.55]),
        (Kind::Langevin, &[1.0 / 3.0]),
        (Kind::Fk, &[1.0]),
    ];
    for (kind, switches) in cases {
        for (ms, chi) in [(MS, CHI), (1e3, 1e-3), (1e7, 1e3)] {
            let l = law(kind, ms, chi);
            for &x in switches {
                for s in [1.0, -1.0] {
                    let mut h = s * x * ms / chi;
                    for _ in 0..100 {
                        h = h.next_down();
                    }
                    let mut last = l.magnetization(h);
                    let mut last_both = l.magnetization_and_derivative(h).0;
                    for _ in 0..200 {
                        h = h.next_up();
                        let m = l.magnetization(h);
                        let m_both = l.magnetization_and_derivative(h).0;
                        let ulps = 4.0 * f64::EPSILON * last.abs();
                        assert!(m >= last - ulps, "{kind:?} ms {ms} chi {chi} at {h:e}");
                        assert!(m_both >= last_both - ulps, "{kind:?} {ms} {chi} at {h:e}");
                        last = m;
                        last_both = m_both;
                    }
                }
            }
        }
    }
}
