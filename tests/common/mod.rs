//! Shared helpers for the `scf_*` integration tests and the `scf` benchmark: a seeded PRNG,
//! the paper's material, and scene generators (random non-overlapping spheres, chains, a
//! BCT bundle, a hexagonal monolayer, a simple cubic lattice cut to a sphere, jittered
//! lattices and relaxed dense clusters).
//!
//! Every generator returns centres in \[m\] for spheres of radius `a` \[m\] that do not
//! overlap (touching is allowed; the builder tolerates a relative rounding of 1e-9).
#![allow(dead_code)]

use mrfluid::glam::DVec3;
use mrfluid::{FrohlichKennelly, Langevin, Material, Tanh, MU0};

/// Saturation magnetization of carbonyl iron, mu0 Ms = 1.709 T (paper Sec. 3.2.3) [A/m].
pub const MS: f64 = 1.709 / MU0;
/// Material susceptibility of the paper, chi_mat = 5.7.
pub const CHI: f64 = 5.7;
/// Particle radius used by most tests: 1 um diameter spheres (paper Sec. 5) \[m\].
pub const A: f64 = 0.5e-6;
/// Self-field coupling of a uniformly magnetized sphere (Eq. 9).
pub const ALPHA: f64 = -1.0 / 3.0;

/// The three laws of Sec. 3.2.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    Tanh,
    Langevin,
    FrohlichKennelly,
}

impl Law {
    pub const ALL: [Law; 3] = [Law::Tanh, Law::Langevin, Law::FrohlichKennelly];
}

/// A sphere material with saturation `MS`, susceptibility `chi` and alpha = -1/3.
pub fn material(law: Law, chi: f64) -> Material {
    match law {
        Law::Tanh => Material::new(Tanh::new(MS, chi).unwrap(), ALPHA).unwrap(),
        Law::Langevin => Material::new(Langevin::new(MS, chi).unwrap(), ALPHA).unwrap(),
        Law::FrohlichKennelly => {
            Material::new(FrohlichKennelly::new(MS, chi).unwrap(), ALPHA).unwrap()
        }
    }
}

/// The paper's iron: tanh law, chi_mat = 5.7.
pub fn iron() -> Material {
    material(Law::Tanh, CHI)
}

/// beta = chi / (chi + 3), the linear-regime coupling (chi_sphere = 3 beta).
pub fn beta_of(chi: f64) -> f64 {
    chi / (chi + 3.0)
}

/// chi_mat that gives a prescribed beta < 1: chi = 3 beta / (1 - beta).
pub fn chi_of_beta(beta: f64) -> f64 {
    3.0 * beta / (1.0 - beta)
}

/// Sphere volume [m^3].
pub fn volume(a: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * a * a * a
}

pub use mrfluid::rng::Rng;

/// Uniform points of a cube from the crate's seeded generator ([`mrfluid::rng::Rng`]).
pub trait InCube {
    /// Uniform in the cube [-h, h)^3.
    fn in_cube(&mut self, h: f64) -> DVec3;
}

impl InCube for Rng {
    fn in_cube(&mut self, h: f64) -> DVec3 {
        DVec3::new(self.range(-h, h), self.range(-h, h), self.range(-h, h))
    }
}

/// Smallest centre distance divided by the contact distance 2a (>= 1 for valid scenes).
pub fn min_gap_ratio(pos: &[DVec3], a: f64) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..pos.len() {
        for j in (i + 1)..pos.len() {
            best = best.min((pos[i] - pos[j]).length() / (2.0 * a));
        }
    }
    best
}

/// Side of a cube holding `n` spheres of radius `a` at volume fraction `phi` \[m\].
pub fn cube_side(n: usize, a: f64, phi: f64) -> f64 {
    (n as f64 * volume(a) / phi).cbrt()
}

/// `n` non-overlapping spheres of radius `a` placed by random sequential addition with
/// centres uniform in a cube of side `side` centred at the origin. Practical up to
/// phi of about 0.3; panics (a test-setup error) if it cannot place them.
pub fn random_spheres(n: usize, a: f64, side: f64, rng: &mut Rng) -> Vec<DVec3> {
    let mut pos: Vec<DVec3> = Vec::with_capacity(n);
    let d2 = (2.0 * a) * (2.0 * a);
    let mut attempts = 0usize;
    while pos.len() < n {
        attempts += 1;
        assert!(attempts < 1000 * n + 10_000, "random_spheres: too dense");
        let p = rng.in_cube(0.5 * side);
        if pos.iter().all(|q| (p - *q).length_squared() >= d2) {
            pos.push(p);
        }
    }
    pos
}

/// A dense amorphous cluster: `n` spheres of radius `a` at volume fraction `phi` in a cube
/// (`phi` up to about 0.5), obtained by relaxing random positions: overlapping pairs are
/// pushed apart symmetrically and the centres clamped to the cube until no pair is closer
/// than 2a (relative slack 1e-12).
pub fn dense_cluster(n: usize, a: f64, phi: f64, rng: &mut Rng) -> Vec<DVec3> {
    let side = cube_side(n, a, phi);
    let h = 0.5 * side - a;
    assert!(h > 0.0, "dense_cluster: cube too small");
    let mut pos: Vec<DVec3> = (0..n).map(|_| rng.in_cube(h)).collect();
    let target = 2.0 * a * (1.0 + 1e-9);
    for _sweep in 0..20_000 {
        let mut worst: f64 = 0.0;
        for i in 0..n {
            for j in (i + 1)..n {
                let d = pos[i] - pos[j];
                let l = d.length();
                if l < target {
                    worst = worst.max(target - l);
                    let dir = if l > 0.0 { d / l } else { rng.unit_vector() };
                    // Push a little further than needed so the relaxation terminates.
                    let push = 0.5 * (target - l) * 1.05 + 1e-6 * a;
                    pos[i] += push * dir;
                    pos[j] -= push * dir;
                }
            }
        }
        for p in pos.iter_mut() {
            *p = p.clamp(DVec3::splat(-h), DVec3::splat(h));
        }
        if worst == 0.0 && min_gap_ratio(&pos, a) >= 1.0 {
            return pos;
        }
    }
    panic!("dense_cluster: relaxation did not finish (phi too high?)");
}

/// A straight chain of `n` spheres along the unit `dir` with centre spacing `s` \[m\],
/// centred at the origin.
pub fn chain(n: usize, s: f64, dir: DVec3) -> Vec<DVec3> {
    let c = 0.5 * (n as f64 - 1.0);
    (0..n).map(|k| (k as f64 - c) * s * dir).collect()
}

/// A body-centred tetragonal bundle: `nx` x `ny` touching chains of `nz` spheres of radius
/// `a` along z, on a square lattice of constant sqrt(3) a; chains with odd `ix + iy` are
/// shifted by a along z, so that nearest chains touch (distance sqrt(3 a^2 + a^2) = 2a).
pub fn bct_bundle(nx: usize, ny: usize, nz: usize, a: f64) -> Vec<DVec3> {
    let d = 3f64.sqrt() * a;
    let mut pos = Vec::with_capacity(nx * ny * nz);
    let (cx, cy) = (0.5 * (nx as f64 - 1.0), 0.5 * (ny as f64 - 1.0));
    for ix in 0..nx {
        for iy in 0..ny {
            let shift = if (ix + iy) % 2 == 1 { a } else { 0.0 };
            for iz in 0..nz {
                pos.push(DVec3::new(
                    (ix as f64 - cx) * d,
                    (iy as f64 - cy) * d,
                    (iz as f64 - 0.5 * (nz as f64 - 1.0)) * 2.0 * a + shift,
                ));
            }
        }
    }
    pos
}

/// A hexagon-shaped patch of a touching triangular lattice (spacing 2a) in the plane z = 0
/// with `rings` rings around the centre: 1 + 3 rings (rings + 1) spheres, centre first.
pub fn hex_monolayer(rings: i64, a: f64) -> Vec<DVec3> {
    let s = 2.0 * a;
    let e1 = DVec3::new(s, 0.0, 0.0);
    let e2 = DVec3::new(0.5 * s, 0.5 * 3f64.sqrt() * s, 0.0);
    let mut pos = vec![DVec3::ZERO];
    for i in -rings..=rings {
        for j in -rings..=rings {
            // Hexagonal distance on the triangular lattice.
            let k = -i - j;
            let dist = i.abs().max(j.abs()).max(k.abs());
            if dist <= rings && !(i == 0 && j == 0) {
                pos.push(i as f64 * e1 + j as f64 * e2);
            }
        }
    }
    pos
}

/// Sites of a simple cubic lattice of constant `d` \[m\] within distance `r` \[m\] of the
/// origin (a site sits at the origin), origin first. The set is invariant under the cubic
/// point group about the origin.
pub fn cubic_sphere(d: f64, r: f64) -> Vec<DVec3> {
    let k = (r / d).floor() as i64;
    let mut pos = vec![DVec3::ZERO];
    for i in -k..=k {
        for j in -k..=k {
            for l in -k..=k {
                if i == 0 && j == 0 && l == 0 {
                    continue;
                }
                // Integer test of |site| <= r/d avoids rounding at the shell edge.
                let n2 = i * i + j * j + l * l;
                if (n2 as f64) <= (r / d) * (r / d) + 1e-9 {
                    pos.push(d * DVec3::new(i as f64, j as f64, l as f64));
                }
            }
        }
    }
    pos
}

/// A random suspension: `n` spheres of radius `a` at volume fraction `phi` in a cube, on a
/// simple cubic lattice whose sites are jittered randomly within the free room (valid and
/// fast for phi < pi/6; lattice sites beyond `n` are dropped at random).
pub fn jittered_lattice(n: usize, a: f64, phi: f64, rng: &mut Rng) -> Vec<DVec3> {
    let side = cube_side(n, a, phi);
    let k = (n as f64).cbrt().ceil() as usize;
    let d = side / k as f64;
    assert!(
        d > 2.0 * a,
        "jittered_lattice: phi too high for a cubic lattice"
    );
    let room = 0.5 * (d - 2.0 * a) * 0.999;
    let mut sites = Vec::with_capacity(k * k * k);
    let c = 0.5 * (k as f64 - 1.0);
    for i in 0..k {
        for j in 0..k {
            for l in 0..k {
                let base = d * DVec3::new(i as f64 - c, j as f64 - c, l as f64 - c);
                // Jitter inside a sphere of radius `room`: neighbours stay >= 2a apart.
                let jit = loop {
                    let v = rng.in_cube(1.0);
                    if v.length_squared() <= 1.0 {
                        break v * room;
                    }
                };
                sites.push(base + jit);
            }
        }
    }
    // Partial Fisher-Yates to choose n sites.
    for i in 0..n {
        let j = i + rng.below((sites.len() - i) as u64) as usize;
        sites.swap(i, j);
    }
    sites.truncate(n);
    sites
}

/// Relative difference |x - y| / |y|.
pub fn rel(x: f64, y: f64) -> f64 {
    (x - y).abs() / y.abs()
}

/// Largest relative deviation of moment vectors, max_i |a_i - b_i| / max_i |b_i|.
pub fn max_rel_dev(a: &[DVec3], b: &[DVec3]) -> f64 {
    let scale = b.iter().map(|v| v.length()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length())
        .fold(0.0, f64::max)
        / scale
}
