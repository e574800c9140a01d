//! The dipole-sum seam: fields and forces of a set of point dipoles.
//!
//! Every method that sums dipole fields - the direct sum here, faster ones later (SIMD,
//! tree codes, laterally periodic sums) - implements [`FieldOperator`]. The
//! self-consistent solver, the tangent solve for $\mu_{r,\mathrm{dif}}$ and the dipole force
//! all go through it, so a new method slots in without touching them.
//!
//! Only magnetic particles enter: the caller passes their positions and moments as
//! contiguous slices. The operator returns the *dipolar* part of the local field,
//! $\sum_{j\ne i}\mathbf B_{ij}$ of Eq. 7, without the applied field.

use std::fmt::Debug;

use glam::{DMat2, DVec3};

use crate::dipole::{dipole_field, dipole_force};

pub(crate) mod lane;
pub(crate) mod pair;
pub mod periodic;
mod simd;
pub mod tree;

/// A method that evaluates the fields (Eqs. 7-8) and forces (Eqs. 3-4) of point dipoles.
///
/// Buffers are caller-owned and are overwritten (not accumulated into); their lengths
/// equal `positions.len()` (or `points.len()`). `&mut self` lets a method keep scratch
/// (trees, SIMD copies) between calls without allocating.
pub trait FieldOperator: Debug + Send + Sync {
    /// Dipolar field $\sum_{j\ne i}\mathbf B_{ij}$ \[T\] at every dipole $i$.
    ///
    /// *Coincident dipoles*: a pair of distinct dipoles at zero separation contributes
    /// nothing, like the self pair, in every method of the crate (the rule of the pair
    /// kernel; the system builder rejects such scenes, so this only concerns direct use of
    /// an operator). Near-coincident pairs are summed as they are.
    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]);

    /// Fields \[T\] as [`fields`](Self::fields) and dipole forces $\mathbf F_i$ \[N\] (Eq. 4).
    ///
    /// The fields should be the same, bit for bit, as those of [`fields`](Self::fields)
    /// for the same input (every method of the crate keeps this, `tests/field_consistency.rs`):
    /// a DEM step takes the dipole forces from the moment solve's last evaluation, and this
    /// property makes that saving invisible in the trajectory.
    fn fields_and_forces(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    );

    /// Field \[T\] of all dipoles at arbitrary `points` \[m\] (no self-exclusion; a point on a
    /// dipole gives a non-finite value: the point field of a dipole is undefined at its
    /// centre).
    fn field_at_points(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: &[DVec3],
        out: &mut [DVec3],
    ) {
        for (p, o) in points.iter().zip(out.iter_mut()) {
            *o = positions
                .iter()
                .zip(moments)
                .fold(DVec3::ZERO, |acc, (&r, &m)| acc + dipole_field(*p - r, m));
        }
    }

    /// The in-plane strain derivative of the dipole energy at fixed moments \[J\], for
    /// methods whose sums are periodic in $x$ and $y$: with the lattice and every position
    /// strained in the plane, $\rho_\alpha\to\rho_\alpha + \varepsilon_{\alpha\beta}\rho_\beta$
    /// ($\alpha, \beta\in\\{x, y\\}$), $D_{\alpha\beta} = \partial U/\partial\varepsilon_{\alpha\beta}$ of
    /// $U = -\tfrac12\sum_i\mathbf m_i\cdot\mathbf B_i$ per periodic cell, column $\beta$ of the
    /// result. It is the lattice-sum virial: $D/V$ is the in-plane block of the magnetic
    /// stress ([`crate::stress`]), which per-particle forces cannot give in a periodic box.
    ///
    /// `None` (the default) for methods without lateral periodicity: there all forces are
    /// pair forces between the particles and the stress follows from the forces alone.
    /// [`PeriodicSum`](periodic::PeriodicSum) computes it (see its docs for the equations);
    /// [`NearContactSum`](crate::near_contact::NearContactSum) adds its pair corrections.
    fn lattice_virial(&mut self, positions: &[DVec3], moments: &[DVec3]) -> Option<DMat2> {
        let _ = (positions, moments);
        None
    }

    /// Short name for reports.
    fn name(&self) -> &'static str;
}

/// Which implementation of the direct sum a [`DirectSum`] runs.
///
/// All kernels compute the same sums (Eqs. 3-4 and 7-8) in `f64` and agree with
/// [`Kernel::Scalar`] to about $10^{-15}$ relative (tested to $10^{-14}$); they differ in
/// speed and in summation order. [`Kernel::best`] picks the fastest one this CPU supports.
/// All evaluate the crate's one pair kernel, instantiated per instruction set and chosen
/// at run time (`docs/design.md`, "Pair kernel and SIMD").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Kernel {
    /// The scalar reference: visits each unordered pair once ($N(N-1)/2$ pair
    /// evaluations) and adds $\pm$ the pair terms to both particles. Always serial.
    Scalar,
    /// Portable per-target loop in plain Rust over eight emulated lanes, vectorised by the
    /// compiler for the build target. Runs everywhere.
    Portable,
    /// x86-64 AVX2 + FMA, four `f64` lanes.
    Avx2,
    /// x86-64 AVX-512F, eight `f64` lanes. The fastest kernel on CPUs that have it; on some
    /// older server CPUs heavy 512-bit work lowers the core clock, where [`Kernel::Avx2`]
    /// may be worth measuring against it.
    Avx512,
}

impl Kernel {
    /// Whether this CPU can run the kernel (runtime detection on x86-64; the SIMD kernels
    /// are never available on other architectures).
    ///
    /// ```
    /// use mrfluid::field::Kernel;
    /// assert!(Kernel::Scalar.is_available() && Kernel::Portable.is_available());
    /// ```
    pub fn is_available(self) -> bool {
        match self {
            Kernel::Scalar | Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Kernel::Avx2 | Kernel::Avx512 => false,
        }
    }

    /// The fastest kernel available on this CPU: AVX-512F, else AVX2 + FMA, else portable.
    ///
    /// ```
    /// use mrfluid::field::Kernel;
    /// let k = Kernel::best();
    /// assert!(k.is_available() && k != Kernel::Scalar);
    /// ```
    pub fn best() -> Kernel {
        [Kernel::Avx512, Kernel::Avx2]
            .into_iter()
            .find(|k| k.is_available())
            .unwrap_or(Kernel::Portable)
    }

    /// Short lower-case name (`"scalar"`, `"portable"`, `"avx2"`, `"avx512"`).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
        }
    }
}

impl std::fmt::Display for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A field operator could not be configured as requested.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FieldError {
    /// The requested kernel needs instructions this CPU lacks.
    #[error(
        "the {requested} kernel is not supported by this CPU; the best available is {best} \
         (use DirectSum::new() to pick it automatically)"
    )]
    KernelUnavailable {
        /// The kernel asked for.
        requested: Kernel,
        /// What [`Kernel::best`] returns on this CPU.
        best: Kernel,
    },
}

/// The direct $O(N^2)$ sum over all pairs (Eqs. 3-4, 7-8), exact up to rounding: the
/// reference every approximate method is tested against, and the fastest method for small
/// $N$.
///
/// [`DirectSum::new`] runs the fastest vectorised kernel the CPU supports
/// ([`Kernel::best`]: AVX-512F, AVX2 + FMA, or portable), [`DirectSum::scalar`] the scalar
/// reference loop. With the `rayon` feature, [`DirectSum::with_threads`] splits the targets
/// over threads. The vectorised kernels evaluate the sum for each target $i$ in a fixed
/// order, so their results do not depend on the thread count, bit for bit.
///
/// The operator keeps a copy of the sources (structure of arrays) as scratch: calls with
/// an unchanged particle count allocate nothing.
///
/// ```
/// use mrfluid::{glam::DVec3, DirectSum, FieldOperator, MU0};
/// // Two dipoles m = 1 A m^2 along z, 2 m apart on the z axis: B = mu0 m / (2 pi z^3) (Eq. 20)
/// let pos = [DVec3::ZERO, DVec3::new(0.0, 0.0, 2.0)];
/// let mom = [DVec3::Z, DVec3::Z];
/// let mut b = [DVec3::ZERO; 2];
/// let mut op = DirectSum::new();
/// op.fields(&pos, &mom, &mut b);
/// let expected = MU0 / (2.0 * std::f64::consts::PI * 8.0);
/// assert!((b[0].z - expected).abs() < 1e-15 * expected);
/// assert!((b[1].z - expected).abs() < 1e-15 * expected);
/// ```
#[derive(Debug, Clone)]
pub struct DirectSum {
    kernel: Kernel,
    /// Number of parts the targets are split into (0: one per thread of the current pool).
    threads: usize,
    sources: simd::Sources,
}

impl Default for DirectSum {
    fn default() -> Self {
        Self::new()
    }
}

impl DirectSum {
    /// The fastest direct sum on this CPU ([`Kernel::best`]), serial.
    pub fn new() -> Self {
        Self {
            kernel: Kernel::best(),
            threads: 1,
            sources: simd::Sources::default(),
        }
    }

    /// The scalar reference ([`Kernel::Scalar`]): symmetric pair loop, always serial.
    ///
    /// ```
    /// use mrfluid::{field::Kernel, DirectSum};
    /// assert_eq!(DirectSum::scalar().kernel(), Kernel::Scalar);
    /// ```
    pub fn scalar() -> Self {
        Self {
            kernel: Kernel::Scalar,
            ..Self::new()
        }
    }

    /// A direct sum running `kernel`.
    ///
    /// # Errors
    /// [`FieldError::KernelUnavailable`] if this CPU lacks the kernel's instructions (see
    /// [`Kernel::is_available`]).
    ///
    /// ```
    /// use mrfluid::{field::Kernel, DirectSum};
    /// let op = DirectSum::with_kernel(Kernel::Portable)?;
    /// assert_eq!(op.kernel(), Kernel::Portable);
    /// # Ok::<(), mrfluid::field::FieldError>(())
    /// ```
    pub fn with_kernel(kernel: Kernel) -> Result<Self, FieldError> {
        if !kernel.is_available() {
            return Err(FieldError::KernelUnavailable {
                requested: kernel,
                best: Kernel::best(),
            });
        }
        Ok(Self {
            kernel,
            ..Self::new()
        })
    }

    /// Splits the target loop of the vectorised kernels into `threads` contiguous parts run
    /// on the current rayon thread pool (so at most that pool's thread count run at once;
    /// call inside [`rayon::ThreadPool::install`] to choose the pool). `1` is serial; `0`
    /// means one part per thread of the current pool, decided at each call. The
    /// [`Kernel::Scalar`] reference stays serial. Results are bitwise identical for every
    /// value.
    ///
    /// ```
    /// use mrfluid::DirectSum;
    /// assert_eq!(DirectSum::new().with_threads(4).threads(), 4);
    /// ```
    #[cfg(feature = "rayon")]
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads;
        self
    }

    /// The kernel this operator runs.
    ///
    /// ```
    /// use mrfluid::{field::Kernel, DirectSum};
    /// assert_eq!(DirectSum::new().kernel(), Kernel::best());
    /// ```
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The thread setting (`1` serial, `0` one part per pool thread); see `with_threads`
    /// (feature `rayon`).
    ///
    /// ```
    /// assert_eq!(mrfluid::DirectSum::new().threads(), 1);
    /// ```
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Number of target parts for `n` targets (1 when serial).
    fn parts(&self, n: usize) -> usize {
        #[cfg(feature = "rayon")]
        let t = if self.threads == 0 {
            rayon::current_num_threads()
        } else {
            self.threads
        };
        #[cfg(not(feature = "rayon"))]
        let t = 1;
        t.clamp(1, n.max(1))
    }
}

/// Scalar reference field sum: each unordered pair once.
fn scalar_fields(positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
    let n = positions.len();
    fields.fill(DVec3::ZERO);
    for i in 0..n {
        let (ri, mi) = (positions[i], moments[i]);
        let mut bi = DVec3::ZERO;
        for j in (i + 1)..n {
            let r = ri - positions[j];
            if r == DVec3::ZERO {
                continue; // coincident: dropped, the rule of `pair`
            }
            bi += dipole_field(r, moments[j]);
            fields[j] += dipole_field(r, mi);
        }
        fields[i] += bi;
    }
}

/// Scalar reference field and force sums: each unordered pair once, $\mathbf F_{ji}
/// = -\mathbf F_{ij}$.
fn scalar_fields_and_forces(
    positions: &[DVec3],
    moments: &[DVec3],
    fields: &mut [DVec3],
    forces: &mut [DVec3],
) {
    let n = positions.len();
    fields.fill(DVec3::ZERO);
    forces.fill(DVec3::ZERO);
    for i in 0..n {
        let (ri, mi) = (positions[i], moments[i]);
        let mut bi = DVec3::ZERO;
        let mut fi = DVec3::ZERO;
        for j in (i + 1)..n {
            let r = ri - positions[j];
            if r == DVec3::ZERO {
                continue; // coincident: dropped, the rule of `pair`
            }
            let mj = moments[j];
            bi += dipole_field(r, mj);
            fields[j] += dipole_field(r, mi);
            let f = dipole_force(r, mi, mj);
            fi += f;
            forces[j] -= f;
        }
        fields[i] += bi;
        forces[i] += fi;
    }
}

/// The vectorised kernels never test $r = 0$ in their inner loop (they exclude the self
/// pair by index). A target with a coincident partner therefore comes out non-finite;
/// this sums such targets again pair by pair, dropping every pair at $r = 0$, so that the
/// direct sums follow the crate's one rule for coincident particles (`pair`). Costs one
/// pass over the outputs when nothing coincides; deterministic, so serial and parallel
/// runs stay bitwise equal.
fn drop_coincident(
    positions: &[DVec3],
    moments: &[DVec3],
    fields: &mut [DVec3],
    mut forces: Option<&mut [DVec3]>,
) {
    let mut inputs_checked = false;
    for i in 0..positions.len() {
        let bad = !fields[i].is_finite() || forces.as_ref().is_some_and(|f| !f[i].is_finite());
        if !bad {
            continue;
        }
        if !inputs_checked {
            // non-finite inputs give non-finite sums whatever is dropped: leave them
            if !positions.iter().chain(moments).all(|v| v.is_finite()) {
                return;
            }
            inputs_checked = true;
        }
        let (ri, mi) = (positions[i], moments[i]);
        let (mut b, mut f) = (DVec3::ZERO, DVec3::ZERO);
        for (&rj, &mj) in positions.iter().zip(moments) {
            let r = ri - rj;
            if r == DVec3::ZERO {
                continue;
            }
            b += dipole_field(r, mj);
            if forces.is_some() {
                f += dipole_force(r, mi, mj);
            }
        }
        fields[i] = b;
        if let Some(out) = forces.as_deref_mut() {
            out[i] = f;
        }
    }
}

impl FieldOperator for DirectSum {
    fn fields(&mut self, positions: &[DVec3], moments: &[DVec3], fields: &mut [DVec3]) {
        let n = positions.len();
        let (moments, fields) = (&moments[..n], &mut fields[..n]);
        if self.kernel == Kernel::Scalar {
            return scalar_fields(positions, moments, fields);
        }
        self.sources.load(positions, moments);
        let (kernel, src, parts) = (self.kernel, &self.sources, self.parts(n));
        #[cfg(feature = "rayon")]
        if parts > 1 {
            use rayon::prelude::*;
            let chunk = n.div_ceil(parts);
            fields
                .par_chunks_mut(chunk)
                .enumerate()
                .for_each(|(c, out)| simd::fields(kernel, src, c * chunk, out));
            return drop_coincident(positions, moments, fields, None);
        }
        debug_assert_eq!(parts, 1);
        simd::fields(kernel, src, 0, fields);
        drop_coincident(positions, moments, fields, None);
    }

    fn fields_and_forces(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        let n = positions.len();
        let (moments, fields, forces) = (&moments[..n], &mut fields[..n], &mut forces[..n]);
        if self.kernel == Kernel::Scalar {
            return scalar_fields_and_forces(positions, moments, fields, forces);
        }
        self.sources.load(positions, moments);
        let (kernel, src, parts) = (self.kernel, &self.sources, self.parts(n));
        #[cfg(feature = "rayon")]
        if parts > 1 {
            use rayon::prelude::*;
            let chunk = n.div_ceil(parts);
            fields
                .par_chunks_mut(chunk)
                .zip(forces.par_chunks_mut(chunk))
                .enumerate()
                .for_each(|(c, (b, f))| simd::fields_and_forces(kernel, src, c * chunk, b, f));
            return drop_coincident(positions, moments, fields, Some(forces));
        }
        debug_assert_eq!(parts, 1);
        simd::fields_and_forces(kernel, src, 0, fields, forces);
        drop_coincident(positions, moments, fields, Some(forces));
    }

    /// Vectorised (and split over threads) like [`fields`](FieldOperator::fields); the
    /// scalar kernel sums each point in source order.
    fn field_at_points(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: &[DVec3],
        out: &mut [DVec3],
    ) {
        let out = &mut out[..points.len()];
        if self.kernel == Kernel::Scalar {
            for (p, o) in points.iter().zip(out.iter_mut()) {
                *o = positions
                    .iter()
                    .zip(moments)
                    .fold(DVec3::ZERO, |acc, (&r, &m)| acc + dipole_field(*p - r, m));
            }
            return;
        }
        self.sources.load(positions, moments);
        let (kernel, src, parts) = (self.kernel, &self.sources, self.parts(points.len()));
        #[cfg(feature = "rayon")]
        if parts > 1 {
            use rayon::prelude::*;
            let chunk = points.len().div_ceil(parts);
            out.par_chunks_mut(chunk)
                .zip(points.par_chunks(chunk))
                .for_each(|(o, p)| simd::field_at_points(kernel, src, p, o));
            return;
        }
        debug_assert_eq!(parts, 1);
        simd::field_at_points(kernel, src, points, out);
    }

    fn name(&self) -> &'static str {
        "direct"
    }
}
