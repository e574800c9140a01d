//! The dipole pair kernel, written once for every lane type ([`Lane`]): the scalar pair
//! functions of `crate::dipole`, the scalar reference and the vectorised direct sums
//! ([`super::simd`]) and the multipole near field (`super::tree`) all evaluate their pairs
//! here.
//!
//! For a target $i$ and a source $j$ with $\mathbf d = \mathbf r_i - \mathbf r_j$ and
//! $u = 1/|\mathbf d|$, the kernel forms (without the prefactors)
//!
//! $$ \mathbf b_{ij} = \mathbf m_j\cdot\mathbf d\\,3u^2\\,\mathbf d - \mathbf m_j, \qquad
//! \mathbf g_{ij} = \big(\mathbf m_i\cdot\mathbf m_j - 5u^2(\mathbf m_i\cdot\mathbf d)
//! (\mathbf m_j\cdot\mathbf d)\big)\mathbf d + (\mathbf m_j\cdot\mathbf d)\mathbf m_i +
//! (\mathbf m_i\cdot\mathbf d)\mathbf m_j, $$
//!
//! so that the field at $i$ is $\frac{\mu_0}{4\pi}u^3\mathbf b_{ij}$ (Eq. 8), the field at
//! $j$ is $\frac{\mu_0}{4\pi}u^3\mathbf b_{ji}$ ($\mathbf b_{ji}$ is $\mathbf b_{ij}$ with
//! $\mathbf m_i$ for $\mathbf m_j$: the expression is even in $\mathbf d$), the force on $i$
//! is $\frac{3\mu_0}{4\pi}u^5\mathbf g_{ij}$ (Eq. 3) and the force on $j$ its negative. A
//! caller takes the terms it needs; the others are never computed (everything is inlined).
//!
//! # The rule for excluded and coincident pairs
//! The kernel never tests $r = 0$: it uses the $u$ it is given. A lane whose $u$ is zero
//! contributes exactly zero to every term (all terms carry $u^3$ or $u^5$, and the
//! bracketed vectors stay finite for finite inputs), and that is how every caller drops
//! pairs: the self pair, the padding of the last vector, and whatever the caller excludes
//! ([`Lane::keep_lanes`], [`Lane::keep_positive`]). A pair at $r = 0$ that is not dropped
//! has $u = \infty$ and gives non-finite terms.
//!
//! The crate has one rule for coincident particles: **a pair of distinct particles at zero
//! separation contributes nothing**, like the self pair, in every field method (direct sums,
//! multipole method, periodic sums). How each method keeps it: the multipole near field
//! drops every pair at $r = 0$ with [`Lane::keep_positive`] (its leaves hold the target
//! itself too); the direct sums drop the self pair by index in the hot loop and sum a target
//! that came out non-finite again pair by pair without its $r = 0$ pairs (`drop_coincident`
//! in `super`), which costs nothing when no two particles coincide; the periodic real-space
//! sum skips zero separations. The system builder rejects coincident particles, so the rule
//! only matters to direct users of a [`FieldOperator`](super::FieldOperator).

//! # Rounding
//! With a fused lane type ([`Lane::mul_add`] with one rounding) the dot products and the
//! accumulations are fused multiply-adds; with an unfused one every operation is one IEEE
//! operation, in the same order on every instruction set.

use super::lane::Lane;

/// The geometry of one lane of pairs: separation $\mathbf d$ and the powers of $u = 1/r$.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pair<L> {
    /// $\mathbf d = \mathbf r_i - \mathbf r_j$.
    pub(crate) d: [L; 3],
    /// $u^2$.
    pub(crate) u2: L,
    /// $u^3$.
    pub(crate) u3: L,
}

/// $\mathbf a\cdot\mathbf b$, as $a_z b_z + (a_y b_y + a_x b_x)$ in multiply-adds.
#[inline(always)]
pub(crate) fn dot<L: Lane>(a: &[L; 3], b: &[L; 3]) -> L {
    a[2].mul_add(b[2], a[1].mul_add(b[1], a[0] * b[0]))
}

impl<L: Lane> Pair<L> {
    /// $\mathbf d = \mathbf r_i - \mathbf r_j$ and $r^2 = |\mathbf d|^2$.
    #[inline(always)]
    pub(crate) fn separation(ri: &[L; 3], rj: &[L; 3]) -> ([L; 3], L) {
        let d = [ri[0] - rj[0], ri[1] - rj[1], ri[2] - rj[2]];
        let r2 = dot(&d, &d);
        (d, r2)
    }

    /// The pair from its separation and $u = 1/r$ (zero for a dropped lane).
    #[inline(always)]
    pub(crate) fn new(d: [L; 3], u: L) -> Self {
        let u2 = u * u;
        Pair { d, u2, u3: u2 * u }
    }

    /// $u^5$.
    #[inline(always)]
    pub(crate) fn u5(&self) -> L {
        self.u3 * self.u2
    }

    /// $\mathbf b_{ij}$ for the source moment `m` with $\mathbf m\cdot\mathbf d$ = `md`:
    /// $3u^2(\mathbf m\cdot\mathbf d)\\,\mathbf d - \mathbf m$.
    #[inline(always)]
    pub(crate) fn field_terms(&self, m: &[L; 3], md: L) -> [L; 3] {
        let s = L::splat(3.0) * (md * self.u2);
        [
            s.mul_sub(self.d[0], m[0]),
            s.mul_sub(self.d[1], m[1]),
            s.mul_sub(self.d[2], m[2]),
        ]
    }

    /// $\mathbf g_{ij}$ for the moments `mi`, `mj` with $\mathbf m_i\cdot\mathbf d$ = `mid`,
    /// $\mathbf m_j\cdot\mathbf d$ = `mjd`.
    #[inline(always)]
    pub(crate) fn force_terms(&self, mi: &[L; 3], mj: &[L; 3], mid: L, mjd: L) -> [L; 3] {
        let w = mjd * self.u2;
        let c = (L::splat(5.0) * w).neg_mul_add(mid, dot(mi, mj));
        let g = |k: usize| c.mul_add(self.d[k], mjd.mul_add(mi[k], mid * mj[k]));
        [g(0), g(1), g(2)]
    }
}

/// `acc += s * v`, per component (fused where the lane type is).
#[inline(always)]
pub(crate) fn accumulate<L: Lane>(acc: &mut [L; 3], s: L, v: &[L; 3]) {
    for k in 0..3 {
        acc[k] = s.mul_add(v[k], acc[k]);
    }
}
