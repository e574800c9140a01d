//! The crate's one reproducible pseudo-random number generator: the scene builders, the
//! tests and the examples all draw from [`Rng`], so a seed names the same scene everywhere.
//!
//! [`Rng`] is xoshiro256++ (Blackman and Vigna, 2019: 256 bits of state, period
//! $2^{256}-1$, passes the usual statistical batteries) seeded from one `u64` through
//! SplitMix64, so that nearby seeds give unrelated streams.
//!
//! The same seed gives the same stream on every platform: the generator uses only integer
//! arithmetic, [`Rng::uniform`] takes the top 53 bits, and [`Rng::normal`] uses the
//! Marsaglia polar method with a logarithm implemented here from IEEE-754 basic
//! operations (`+ - * /` and `sqrt` are correctly rounded everywhere, unlike the platform's
//! `ln`, `cos`, ...). Not for cryptography.

use glam::DVec3;

use crate::error::ParameterError;

/// One step of SplitMix64 (Steele, Lea and Flood, 2014): advances `state` by the golden
/// gamma and returns the mixed output (the seeding of [`Rng::new`]; checked against the
/// reference outputs in the tests below).
#[inline]
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The xoshiro256++ generator.
///
/// ```
/// use mrfluid::rng::Rng;
/// let mut a = Rng::new(42);
/// let mut b = Rng::new(42);
/// let x = a.uniform();
/// assert!((0.0..1.0).contains(&x) && x == b.uniform());
/// assert!((-2.0..3.0).contains(&a.range(-2.0, 3.0)));
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<u64>,
}

impl Rng {
    /// A generator whose state is four successive SplitMix64 outputs of `seed`.
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        let s = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        // SplitMix64 is a bijection of its counter, so four outputs are never all zero
        Self { s, spare: None }
    }

    /// A generator with the raw state `state` (for reproducing reference streams).
    ///
    /// # Errors
    /// [`ParameterError::Malformed`] for the all-zero state, a fixed point of xoshiro.
    pub fn from_state(state: [u64; 4]) -> Result<Self, ParameterError> {
        if state == [0; 4] {
            return Err(ParameterError::Malformed {
                name: "xoshiro256++ state",
                reason: "the all-zero state is a fixed point; use Rng::new(seed)",
            });
        }
        Ok(Self {
            s: state,
            spare: None,
        })
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let out = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        out
    }

    /// A uniform number in $[0, 1)$ with 53 random bits (every multiple of $2^{-53}$
    /// equally likely).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform number in $[a, b)$ (or $(b, a]$ when $b < a$), as $a + (b-a)u$.
    #[inline]
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// A uniform integer in $[0, n)$, without modulo bias (Lemire's multiply-and-reject);
    /// 0 when `n == 0`.
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            return 0;
        }
        let threshold = n.wrapping_neg() % n;
        loop {
            let m = u128::from(self.next_u64()) * u128::from(n);
            if (m as u64) >= threshold {
                return (m >> 64) as u64;
            }
        }
    }

    /// A standard normal number (mean 0, variance 1), by the Marsaglia polar method; the
    /// second value of each pair is kept for the next call.
    pub fn normal(&mut self) -> f64 {
        if let Some(bits) = self.spare.take() {
            return f64::from_bits(bits);
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s < 1.0 && s > 0.0 {
                let f = (-2.0 * ln(s) / s).sqrt();
                self.spare = Some((v * f).to_bits());
                return u * f;
            }
        }
    }

    /// A uniformly distributed unit vector (rejection from the cube, then normalised).
    pub fn unit_vector(&mut self) -> DVec3 {
        loop {
            let p = DVec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l2 = p.length_squared();
            if l2 <= 1.0 && l2 > 1e-12 {
                return p / l2.sqrt();
            }
        }
    }

    /// Shuffles `items` in place (Fisher-Yates).
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i as u64 + 1) as usize;
            items.swap(i, j);
        }
    }
}

/// Natural logarithm from basic IEEE-754 operations only (bit-reproducible everywhere),
/// accurate to about an ulp for positive normal `x`: with $x = 2^e m$,
/// $m \in [\sqrt{1/2}, \sqrt 2)$ and $s = (m-1)/(m+1)$,
/// $\ln x = e\ln 2 + 2\\,\mathrm{artanh}\\,s$, the series truncated after $s^{25}$
/// ($|s| \le 0.172$, so the first omitted term is below $10^{-20}$).
/// Non-positive, subnormal and non-finite arguments give NaN. Internal to [`Rng::normal`].
fn ln(x: f64) -> f64 {
    if !(x >= f64::MIN_POSITIVE && x.is_finite()) {
        return f64::NAN;
    }
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    // 2 artanh(s) = 2 s (1 + z/3 + z^2/5 + ... + z^12/25), Horner from the top
    let mut poly = 0.0;
    for k in (1..=12).rev() {
        poly = (poly + 1.0 / (2 * k + 1) as f64) * z;
    }
    let artanh2 = 2.0 * s + 2.0 * s * poly;
    // ln 2 = LN2_HI + LN2_LO; LN2_HI has 21 trailing zero bits, so e * LN2_HI is exact
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    let ef = e as f64;
    ef * LN2_HI + (artanh2 + ef * LN2_LO)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_reference_stream() {
        // xoshiro256++ from the state (0, 0, 0, 1): the first ten outputs of the reference
        // C implementation (as tabulated by the xoshiro-fortran test data)
        let expect: [u64; 10] = [
            0x0000_0000_0080_0000,
            0x0000_0000_0080_0011,
            0x0002_2000_0080_0011,
            0x0002_2000_4400_0020,
            0x0002_2000_4480_08a1,
            0x0110_2100_8022_08a0,
            0x0114_0022_8420_0880,
            0x0402_8966_44a6_4095,
            0x8a14_a0a2_44ac_c891,
            0x8c88_ba46_80b2_0495,
        ];
        let mut rng = Rng::from_state([0, 0, 0, 1]).unwrap();
        for e in expect {
            assert_eq!(rng.next_u64(), e);
        }
        // by hand from the definition: rotl(s0 + s3, 23) + s0 = rotl(5, 23) + 1
        let mut rng = Rng::from_state([1, 2, 3, 4]).unwrap();
        assert_eq!(rng.next_u64(), (5u64 << 23) + 1);
        assert!(Rng::from_state([0; 4]).is_err());
    }

    #[test]
    fn seeding_uses_splitmix64() {
        // SplitMix64 from 0: first outputs of the reference implementation
        let mut s = 0u64;
        assert_eq!(splitmix64(&mut s), 0xe220_a839_7b1d_cdaf);
        assert_eq!(splitmix64(&mut s), 0x6e78_9e6a_a1b9_65f4);
        let mut sm = 0u64;
        let state = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        let (mut a, mut b) = (Rng::new(0), Rng::from_state(state).unwrap());
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        assert_ne!(Rng::new(1).next_u64(), Rng::new(2).next_u64());
    }

    #[test]
    fn uniform_range_below_statistics() {
        let mut rng = Rng::new(123);
        let n = 200_000;
        let (mut sum, mut sum2) = (0.0, 0.0);
        for _ in 0..n {
            let u = rng.uniform();
            assert!((0.0..1.0).contains(&u));
            sum += u;
            sum2 += u * u;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        // mean 1/2 with standard error sqrt(1/12 / n) = 6.5e-4: 5 sigma
        assert!((mean - 0.5).abs() < 3.3e-3, "{mean}");
        // variance 1/12; its standard error is sqrt(1/180 / n) = 1.7e-4: 5 sigma
        assert!((var - 1.0 / 12.0).abs() < 8.5e-4, "{var}");
        for _ in 0..1000 {
            let x = rng.range(-3.0, -1.0);
            assert!((-3.0..-1.0).contains(&x));
        }
        // below(n): in range, every value hit, roughly uniform (chi^2 with 6 dof < 30)
        let mut hist = [0u32; 7];
        for _ in 0..70_000 {
            hist[rng.below(7) as usize] += 1;
        }
        let chi2: f64 = hist.iter().map(|&h| (h as f64 - 1e4).powi(2) / 1e4).sum();
        assert!(chi2 < 30.0, "{hist:?}");
        assert_eq!(rng.below(0), 0);
        assert_eq!(rng.below(1), 0);
        let mut items = [1, 2, 3, 4, 5, 6, 7, 8];
        rng.shuffle(&mut items);
        let mut sorted = items;
        sorted.sort();
        assert_eq!(sorted, [1, 2, 3, 4, 5, 6, 7, 8]);
    }

    #[test]
    fn normal_moments() {
        let mut rng = Rng::new(9);
        let n = 200_000;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let x = rng.normal();
            s1 += x;
            s2 += x * x;
            s4 += x * x * x * x;
        }
        let nf = n as f64;
        // standard errors: mean 1/sqrt(n) = 2.2e-3, variance sqrt(2/n) = 3.2e-3,
        // fourth moment sqrt(96/n) = 0.022; bounds at 5 sigma
        assert!((s1 / nf).abs() < 0.011);
        assert!((s2 / nf - 1.0).abs() < 0.016);
        assert!((s4 / nf - 3.0).abs() < 0.11);
        let v = rng.unit_vector();
        assert!((v.length() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn ln_matches_std_to_an_ulp_or_two() {
        let mut rng = Rng::new(5);
        let mut worst = 0.0f64;
        for k in 0..20_000 {
            // log-uniform over 600 decades, plus values next to 1 and to powers of 2
            let x = match k % 3 {
                0 => 10f64.powf(rng.range(-300.0, 300.0)),
                1 => 1.0 + rng.range(-1e-3, 1e-3),
                _ => 2f64.powi(rng.range(-50.0, 50.0) as i32) * rng.range(0.99, 1.01),
            };
            let (a, b) = (ln(x), x.ln());
            // absolute error relative to max(|ln x|, ulp-scale of the argument's mantissa)
            let err = (a - b).abs() / b.abs().max(f64::EPSILON);
            worst = worst.max(err);
        }
        assert!(worst < 4.0 * f64::EPSILON, "worst relative error {worst:e}");
        assert_eq!(ln(1.0), 0.0);
        assert!(ln(0.0).is_nan() && ln(-1.0).is_nan() && ln(f64::NAN).is_nan());
        assert!(ln(f64::INFINITY).is_nan());
    }
}
