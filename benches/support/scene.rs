//! The seeded scene of the direct-sum benchmarks (`field`, `direct_avx2`), shared by
//! `#[path]` inclusion.

use mrfluid::glam::DVec3;

/// Seeded scene: `n` points uniform in a cube at about 2 um spacing, moments of random
/// direction near saturation of a 1 um iron sphere.
pub fn scene(n: usize) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut state = 0x1234_5678_9ABC_DEF0u64 ^ n as u64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let half = 1e-6 * (n as f64).cbrt();
    let mut v3 = move || DVec3::new(uniform(), uniform(), uniform());
    let pos: Vec<DVec3> = (0..n).map(|_| half * v3()).collect();
    let mom: Vec<DVec3> = (0..n)
        .map(|_| 7e-13 * v3().try_normalize().unwrap_or(DVec3::Z))
        .collect();
    (pos, mom)
}
