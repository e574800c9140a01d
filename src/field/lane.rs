//! Lane types for the pair kernel ([`super::pair`]): what the kernel needs of a number, for
//! one `f64` and for a vector of them.
//!
//! - `f64`: one lane, the scalar path (`crate::dipole`, the scalar reference sum).
//! - [`Wide`]: `N` lanes as a plain array, element by element; the compiler vectorises the
//!   loops for whatever instruction set the calling function is compiled with. With
//!   `FUSED = false` every operation is one correctly rounded IEEE operation (no fused
//!   multiply-add), so the results are the same, bit for bit, on every instruction set:
//!   the multipole near field relies on that. `FUSED = true` uses `f64::mul_add` and must
//!   only run inside functions compiled with FMA (elsewhere it is a slow library call).
//! - `x86::Avx512` (eight lanes, AVX-512F): intrinsics, fused multiply-adds, and
//!   $1/\sqrt x$ from the 14-bit estimate `vrsqrt14pd` refined to full precision. The one
//!   intrinsic type: measured against portable lanes compiled for the same instruction set
//!   it is about twice as fast (docs/performance.md); for AVX2 + FMA the portable
//!   `Wide<4, true>` is as fast as intrinsics were, so none are kept there.
//!
//! All reductions ([`Lane::sum`]) add the upper half of the lanes onto the lower half until
//! one is left, the same fixed order in every type.

use std::ops::{Add, Mul, Sub};

/// A number, or a vector of numbers, as the pair kernel uses it.
pub(crate) trait Lane:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self>
{
    /// Number of `f64` lanes.
    const WIDTH: usize;
    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    /// `self * b + c` (fused, one rounding, where the type says so).
    fn mul_add(self, b: Self, c: Self) -> Self;
    /// `self * b - c` (fused where `mul_add` is).
    fn mul_sub(self, b: Self, c: Self) -> Self;
    /// `c - self * b` (fused where `mul_add` is).
    fn neg_mul_add(self, b: Self, c: Self) -> Self;
    /// $1/\sqrt x$ of every lane, to about one ulp.
    fn inv_sqrt(self) -> Self;
    /// `self` in the lanes where `r2 > 0`, zero elsewhere (also where `r2` is NaN).
    fn keep_positive(self, r2: Self) -> Self;
    /// `self` with zero in the lanes `l` whose index `j0 + l` is `>= n` or `== skip`.
    fn keep_lanes(self, j0: usize, n: usize, skip: usize) -> Self;
    /// The first `WIDTH` values of `s`.
    fn load(s: &[f64]) -> Self;
    /// Writes the lanes to the first `WIDTH` values of `s`.
    fn store(self, s: &mut [f64]);
    /// Sum of the lanes, upper half onto lower half, repeatedly.
    fn sum(self) -> f64;
}

impl Lane for f64 {
    const WIDTH: usize = 1;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        self * b + c
    }
    #[inline(always)]
    fn mul_sub(self, b: Self, c: Self) -> Self {
        self * b - c
    }
    #[inline(always)]
    fn neg_mul_add(self, b: Self, c: Self) -> Self {
        c - self * b
    }
    #[inline(always)]
    fn inv_sqrt(self) -> Self {
        1.0 / self.sqrt()
    }
    #[inline(always)]
    fn keep_positive(self, r2: Self) -> Self {
        if r2 > 0.0 {
            self
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn keep_lanes(self, j0: usize, n: usize, skip: usize) -> Self {
        if j0 < n && j0 != skip {
            self
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn load(s: &[f64]) -> Self {
        s[0]
    }
    #[inline(always)]
    fn store(self, s: &mut [f64]) {
        s[0] = self;
    }
    #[inline(always)]
    fn sum(self) -> f64 {
        self
    }
}

/// `N` lanes as an array, operated on element by element (see the module docs for
/// `FUSED`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wide<const N: usize, const FUSED: bool>(pub(crate) [f64; N]);

impl<const N: usize, const FUSED: bool> Wide<N, FUSED> {
    #[inline(always)]
    fn map2(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = f(self.0[l], o.0[l]);
        }
        Wide(r)
    }
}

impl<const N: usize, const FUSED: bool> Add for Wide<N, FUSED> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.map2(o, |a, b| a + b)
    }
}

impl<const N: usize, const FUSED: bool> Sub for Wide<N, FUSED> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.map2(o, |a, b| a - b)
    }
}

impl<const N: usize, const FUSED: bool> Mul for Wide<N, FUSED> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self.map2(o, |a, b| a * b)
    }
}

impl<const N: usize, const FUSED: bool> Lane for Wide<N, FUSED> {
    const WIDTH: usize = N;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Wide([x; N])
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = if FUSED {
                self.0[l].mul_add(b.0[l], c.0[l])
            } else {
                self.0[l] * b.0[l] + c.0[l]
            };
        }
        Wide(r)
    }
    #[inline(always)]
    fn mul_sub(self, b: Self, c: Self) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = if FUSED {
                self.0[l].mul_add(b.0[l], -c.0[l])
            } else {
                self.0[l] * b.0[l] - c.0[l]
            };
        }
        Wide(r)
    }
    #[inline(always)]
    fn neg_mul_add(self, b: Self, c: Self) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = if FUSED {
                (-self.0[l]).mul_add(b.0[l], c.0[l])
            } else {
                c.0[l] - self.0[l] * b.0[l]
            };
        }
        Wide(r)
    }
    #[inline(always)]
    fn inv_sqrt(self) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = 1.0 / self.0[l].sqrt();
        }
        Wide(r)
    }
    #[inline(always)]
    fn keep_positive(self, r2: Self) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = if r2.0[l] > 0.0 { self.0[l] } else { 0.0 };
        }
        Wide(r)
    }
    #[inline(always)]
    fn keep_lanes(self, j0: usize, n: usize, skip: usize) -> Self {
        let mut r = self.0;
        for (l, v) in r.iter_mut().enumerate() {
            let j = j0 + l;
            if j >= n || j == skip {
                *v = 0.0;
            }
        }
        Wide(r)
    }
    #[inline(always)]
    fn load(s: &[f64]) -> Self {
        let mut r = [0.0; N];
        r.copy_from_slice(&s[..N]);
        Wide(r)
    }
    #[inline(always)]
    fn store(self, s: &mut [f64]) {
        s[..N].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn sum(self) -> f64 {
        let mut a = self.0;
        let mut h = N;
        while h > 1 {
            h /= 2;
            for l in 0..h {
                a[l] += a[l + h];
            }
        }
        a[0]
    }
}

/// Intrinsic lane types. Their methods execute AVX-512F instructions, so a value of these
/// types may only be created and used inside a function compiled with that feature, after
/// run-time detection: the kernels of [`super::simd`] instantiate them only in such
/// functions. The methods are
/// `#[inline(always)]`, so they are compiled into (and with the features of) those
/// functions.
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use super::Lane;
    use std::arch::x86_64::*;
    use std::ops::{Add, Mul, Sub};

    macro_rules! lane_ops {
        ($t:ident, $v:ty, $w:expr, $add:ident, $sub:ident, $mul:ident, $set1:ident,
         $fmadd:ident, $fmsub:ident, $fnmadd:ident, $loadu:ident, $storeu:ident) => {
            impl Add for $t {
                type Output = Self;
                #[inline(always)]
                fn add(self, o: Self) -> Self {
                    // SAFETY: see the module docs (feature enabled and detected).
                    $t(unsafe { $add(self.0, o.0) })
                }
            }
            impl Sub for $t {
                type Output = Self;
                #[inline(always)]
                fn sub(self, o: Self) -> Self {
                    // SAFETY: see the module docs.
                    $t(unsafe { $sub(self.0, o.0) })
                }
            }
            impl Mul for $t {
                type Output = Self;
                #[inline(always)]
                fn mul(self, o: Self) -> Self {
                    // SAFETY: see the module docs.
                    $t(unsafe { $mul(self.0, o.0) })
                }
            }
            impl $t {
                #[inline(always)]
                fn set1(x: f64) -> $v {
                    // SAFETY: see the module docs.
                    unsafe { $set1(x) }
                }
                #[inline(always)]
                fn fmadd(a: $v, b: $v, c: $v) -> $v {
                    // SAFETY: see the module docs.
                    unsafe { $fmadd(a, b, c) }
                }
                #[inline(always)]
                fn fmsub(a: $v, b: $v, c: $v) -> $v {
                    // SAFETY: see the module docs.
                    unsafe { $fmsub(a, b, c) }
                }
                #[inline(always)]
                fn fnmadd(a: $v, b: $v, c: $v) -> $v {
                    // SAFETY: see the module docs.
                    unsafe { $fnmadd(a, b, c) }
                }
                #[inline(always)]
                fn loadu(s: &[f64]) -> $v {
                    assert!(s.len() >= $w);
                    // SAFETY: `s` holds at least one vector's worth of contiguous f64
                    // (asserted above); the feature: see the module docs.
                    unsafe { $loadu(s.as_ptr()) }
                }
                #[inline(always)]
                fn storeu(v: $v, s: &mut [f64]) {
                    assert!(s.len() >= $w);
                    // SAFETY: as in `loadu`, for a store.
                    unsafe { $storeu(s.as_mut_ptr(), v) }
                }
            }
        };
    }

    /// Eight lanes, AVX-512F; $1/\sqrt x$ from the 14-bit estimate `vrsqrt14pd` refined to
    /// full precision.
    ///
    /// With $y_0 \approx x^{-1/2}$ of relative error $|\delta| < 2^{-14}$ and
    /// $\epsilon = 1 - x y_0^2$ ($|\epsilon| < 2^{-13}$), the exact value is
    /// $x^{-1/2} = y_0 (1-\epsilon)^{-1/2}$; the kernel evaluates the binomial series
    /// through $\epsilon^4$ (Horner form, fused multiply-adds),
    ///
    /// $$ x^{-1/2} \approx y_0 + y_0\\,\epsilon\left(\tfrac12 + \tfrac38\epsilon +
    ///    \tfrac{5}{16}\epsilon^2 + \tfrac{35}{128}\epsilon^3\right), $$
    ///
    /// whose truncation error $\tfrac{63}{256}\epsilon^5 < 10^{-20}$ (relative) is far
    /// below one unit in the last place ($1.1\cdot 10^{-16}$); the result is within about
    /// one ulp of $1/\sqrt x$ for positive normal $x$.
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Avx512(pub(crate) __m512d);

    lane_ops!(
        Avx512,
        __m512d,
        8,
        _mm512_add_pd,
        _mm512_sub_pd,
        _mm512_mul_pd,
        _mm512_set1_pd,
        _mm512_fmadd_pd,
        _mm512_fmsub_pd,
        _mm512_fnmadd_pd,
        _mm512_loadu_pd,
        _mm512_storeu_pd
    );

    impl Lane for Avx512 {
        const WIDTH: usize = 8;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Avx512(Self::set1(x))
        }
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            Avx512(Self::fmadd(self.0, b.0, c.0))
        }
        #[inline(always)]
        fn mul_sub(self, b: Self, c: Self) -> Self {
            Avx512(Self::fmsub(self.0, b.0, c.0))
        }
        #[inline(always)]
        fn neg_mul_add(self, b: Self, c: Self) -> Self {
            Avx512(Self::fnmadd(self.0, b.0, c.0))
        }
        #[inline(always)]
        fn inv_sqrt(self) -> Self {
            let x = self.0;
            // SAFETY: see the module docs.
            let y = unsafe { _mm512_rsqrt14_pd(x) };
            let e = Self::fnmadd(unsafe_mul(x, y), y, Self::set1(1.0));
            let mut p = Self::fmadd(e, Self::set1(35.0 / 128.0), Self::set1(5.0 / 16.0));
            p = Self::fmadd(e, p, Self::set1(3.0 / 8.0));
            p = Self::fmadd(e, p, Self::set1(0.5));
            p = unsafe_mul(e, p);
            Avx512(Self::fmadd(y, p, y))
        }
        #[inline(always)]
        fn keep_positive(self, r2: Self) -> Self {
            // SAFETY: see the module docs.
            Avx512(unsafe {
                let k = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(r2.0, _mm512_setzero_pd());
                _mm512_maskz_mov_pd(k, self.0)
            })
        }
        #[inline(always)]
        fn keep_lanes(self, j0: usize, n: usize, skip: usize) -> Self {
            let real = n.saturating_sub(j0);
            let mut k: u8 = if real >= 8 { 0xFF } else { (1u8 << real) - 1 };
            let s = skip.wrapping_sub(j0);
            if s < 8 {
                k &= !(1u8 << s);
            }
            // SAFETY: see the module docs.
            Avx512(unsafe { _mm512_maskz_mov_pd(k, self.0) })
        }
        #[inline(always)]
        fn load(s: &[f64]) -> Self {
            Avx512(Self::loadu(s))
        }
        #[inline(always)]
        fn store(self, s: &mut [f64]) {
            Self::storeu(self.0, s)
        }
        #[inline(always)]
        fn sum(self) -> f64 {
            // SAFETY: see the module docs.
            unsafe { _mm512_reduce_add_pd(self.0) }
        }
    }

    #[inline(always)]
    fn unsafe_mul(a: __m512d, b: __m512d) -> __m512d {
        // SAFETY: see the module docs.
        unsafe { _mm512_mul_pd(a, b) }
    }

    #[cfg(test)]
    mod tests {
        use super::*;
        use crate::field::Kernel;

        /// `inv_sqrt` against `1 / sqrt` (two correct roundings, so itself within one
        /// ulp of the truth) over the whole range a pair distance can take: within
        /// 2 ulp (4.4e-16 relative), the documented "about one ulp" plus the
        /// reference's own rounding.
        #[target_feature(enable = "avx512f")]
        fn check_inv_sqrt() {
            let mut worst = 0.0f64;
            for e in -300..=300 {
                for mantissa in [1.0, 1.1, 1.5, 2.0, 3.7, 7.9] {
                    let x = mantissa * 10f64.powi(e);
                    let y = _mm512_cvtsd_f64(Avx512(_mm512_set1_pd(x)).inv_sqrt().0);
                    let r = 1.0 / x.sqrt();
                    worst = worst.max(((y - r) / r).abs());
                }
            }
            assert!(worst <= 2.0 * f64::EPSILON, "worst relative error {worst}");
        }

        #[test]
        fn inv_sqrt_within_two_ulp() {
            if Kernel::Avx512.is_available() {
                // SAFETY: AVX-512F was detected on this CPU just above.
                unsafe { check_inv_sqrt() }
            }
        }
    }
}
