//! What the suspension stages (Figs. 4-8, `inverse`, `carlson`) share: the paper's particle
//! material (Sec. 5: 1 um spheres, tanh law of Sec. 3.2.3), the samples, the field grid of
//! the sweeps, the magnetization-curve sweeps themselves (computed once per run and shared by
//! Figs. 4-6), effective-medium formulas and a least-squares line.
//!
//! # Which susceptibility
//! The simulation measures the paper's $\chi_\mathrm{MRF} = \mu_{r,\mathrm{dif}}(0) - 1$
//! (Eq. 29), the response of $M_\mathrm{MRF}$ to the *applied* field $H_0$ of a finite
//! sample. Effective-medium theories (Maxwell-Garnett, Bruggeman) and bench measurements in a
//! closed magnetic circuit (Carlson's B-H curves) give instead the *intrinsic*
//! $\chi_\mathrm{eff} = M/H_\mathrm{in}$ against the macroscopic field inside the fluid,
//! $H_\mathrm{in} = H_0 - N_d M$. The two are related by the sample's demagnetizing factor
//! $N_d$: $\chi_\mathrm{eff} = \chi_\mathrm{MRF}/(1 - N_d\chi_\mathrm{MRF})$. The suspension
//! samples here are cubes, whose magnetometric demagnetizing factor is $1/3$ by symmetry in
//! the weak-susceptibility limit (the trace of the demagnetizing tensor is 1), as for a
//! sphere; [`DEMAG_CUBE`] is that value. For a sphere the Maxwell-Garnett $\chi_\mathrm{eff}$
//! turns into exactly $\chi_\mathrm{MRF} = 3\phi\beta$, linear in $\phi$.

use std::error::Error;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use mrfluid::glam::DVec3;
use mrfluid::{CurveRow, Material, ParameterError, System, Tanh, MU0};

use super::fig1::{ALPHA, CHI_MAT, MU0_MS};
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};

use mrfluid::{MagneticBoundary, SimBox};

use super::progress::Bar;
use super::structure::{
    random_cube, random_cube_walls, relaxed_sample, Contacts, Sample, StructureError, MAX_OVERLAP,
    RELAX_FIELD,
};
use super::{Config, Structure};

/// Particle radius \[m\]: spheres of 1 um diameter (Sec. 5).
pub const RADIUS: f64 = 0.5e-6;
/// Volume fractions of Figs. 5-7.
pub const PHIS: [f64; 7] = [0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35];
/// Highest applied field of the sweeps, $\mu_0 H$ \[T\].
pub const B_MAX: f64 = 2.0;
/// Demagnetizing factor of the cube samples (see the module docs).
pub const DEMAG_CUBE: f64 = 1.0 / 3.0;

/// The magnetic boundary of the suspension stages (`--boundary`), as 0 open, 1 slab,
/// 2 poles.
static BOUNDARY: AtomicU8 = AtomicU8::new(0);

/// Sets the magnetic boundary of the suspension stages (Figs. 4-8, the inverse fit, the
/// Carlson comparison); Table 1 and Figs. 2-3 stay open (finite samples by definition).
pub fn set_boundary(b: MagneticBoundary) {
    BOUNDARY.store(
        match b {
            MagneticBoundary::Slab => 1,
            MagneticBoundary::Poles => 2,
            _ => 0,
        },
        Ordering::Relaxed,
    );
}

/// The magnetic boundary of the suspension stages.
pub fn boundary() -> MagneticBoundary {
    boundary_from(BOUNDARY.load(Ordering::Relaxed))
}

/// An overlap (fraction of the radius) for a report line: three decimals from 0.01 up, two
/// significant digits below (rigid contacts' overlaps are about 1e-4).
pub fn overlap_text(x: f64) -> String {
    if x.abs() >= 0.01 {
        format!("{x:.3}")
    } else {
        format!("{x:.1e}")
    }
}

/// (contact scheme, largest, mean) contact overlap \[R\] of every relaxed sample made in
/// this run, in the order they were made (the summary's overlap lines,
/// [`relaxed_overlaps`]).
static OVERLAPS: Mutex<Vec<(Contacts, f64, f64)>> = Mutex::new(Vec::new());

/// The (largest, mean) contact overlaps, as fractions of the radius, of the relaxed samples
/// made so far in this process with the contact scheme `scheme` (as the stages' systems see
/// them: minimum images in the periodic cell, plain distances in the open box). The `gap`
/// stage relaxes samples with both schemes in one run.
pub fn relaxed_overlaps(scheme: Contacts) -> Vec<(f64, f64)> {
    OVERLAPS
        .lock()
        .map(|v| {
            v.iter()
                .filter(|o| o.0 == scheme)
                .map(|o| (o.1, o.2))
                .collect()
        })
        .unwrap_or_default()
}

/// The (largest, mean) contact overlap of `sample` as the stages' systems see it under the
/// current [`boundary`], fractions of the radius: plain distances in the open box, minimum
/// images across the lateral faces of the periodic cell otherwise (the numbers of the
/// progress line of [`sample`]).
pub fn overlaps_seen(sample: &Sample) -> (f64, f64) {
    let period = (boundary() != MagneticBoundary::Open).then(|| sample.volume.cbrt());
    (sample.largest_overlap(period), sample.mean_overlap(period))
}

/// The bits of the near-contact correction's gap cut-off in radii ([`set_near_contact`]);
/// 0 means off.
static NEAR_BITS: AtomicU64 = AtomicU64::new(0);

/// Largest $\chi_\mathrm{mat}$ the suspension stages solve with the near-contact
/// correction on. Pair corrections add up, and for dense touching aggregates the corrected
/// coupling becomes unstable above $\chi$ of a few tens (`mrfluid::near_contact`, "Clusters
/// and the stability limit"; the hard cases converge at 20, tested). Fig. 8 and the inverse
/// fit stop here when the correction is on, and the "ceiling" becomes $\chi_\mathrm{eff}$
/// at this $\chi_\mathrm{mat}$.
pub const NEAR_CHI_MAX: f64 = 20.0;

/// Switches the near-contact correction (`--near-contact`) on in every magnetic solve of
/// the suspension stages, with the gap cut-off `cutoff` in radii, or off (`None`). The DEM
/// relaxations are not affected (their structures stay the dipole-relaxed ones); the `gap`
/// stage solves with and without the correction whatever is set here.
pub fn set_near_contact(cutoff: Option<f64>) {
    NEAR_BITS.store(cutoff.map_or(0, f64::to_bits), Ordering::Relaxed);
}

/// The gap cut-off of the near-contact correction in radii, if it is on
/// ([`set_near_contact`]).
pub fn near_cutoff() -> Option<f64> {
    match NEAR_BITS.load(Ordering::Relaxed) {
        0 => None,
        bits => Some(f64::from_bits(bits)),
    }
}

/// The near-contact correction of the suspension stages' solves, if it is on.
///
/// # Errors
/// The cut-off set is not one `NearContact::new` accepts (the command line checks it).
pub fn near_contact(
) -> Result<Option<mrfluid::near_contact::NearContact>, mrfluid::near_contact::NearContactError> {
    near_cutoff()
        .map(mrfluid::near_contact::NearContact::new)
        .transpose()
}

/// The largest $\chi_\mathrm{mat}$ the stages solve: [`NEAR_CHI_MAX`] with the
/// near-contact correction on, unbounded without.
pub fn chi_mat_max() -> f64 {
    if near_cutoff().is_some() {
        NEAR_CHI_MAX
    } else {
        f64::INFINITY
    }
}

/// How the magnetic solves of the suspension stages couple the spheres, for report lines.
pub fn coupling_text() -> String {
    match near_cutoff() {
        None => "point dipoles".into(),
        Some(gc) => format!(
            "point dipoles with the near-contact correction (gap cut-off {gc} R, chi_mat <= \
             {NEAR_CHI_MAX})"
        ),
    }
}

/// The contact scheme of the relaxations ([`set_contacts`]; default soft).
static CONTACTS: AtomicU8 = AtomicU8::new(0);

/// The bits of the rigid scheme's overlap tolerance ([`set_rigid_tolerance`]); 0 means
/// [`super::structure::RIGID_TOLERANCE`].
static RIGID_TOL_BITS: AtomicU64 = AtomicU64::new(0);

/// Sets the overlap tolerance of [`Contacts::Rigid`] relaxations (`--rigid-tolerance`), a
/// fraction of the radius; the relaxed-sample cache is keyed by it.
pub fn set_rigid_tolerance(tolerance: f64) {
    RIGID_TOL_BITS.store(tolerance.to_bits(), Ordering::Relaxed);
}

/// The overlap tolerance of [`Contacts::Rigid`] relaxations, a fraction of the radius
/// (default [`super::structure::RIGID_TOLERANCE`]).
pub fn rigid_tolerance() -> f64 {
    match RIGID_TOL_BITS.load(Ordering::Relaxed) {
        0 => super::structure::RIGID_TOLERANCE,
        bits => f64::from_bits(bits),
    }
}

/// Sets the contact scheme of the DEM relaxations (`--contacts`).
pub fn set_contacts(c: Contacts) {
    CONTACTS.store(u8::from(c == Contacts::Rigid), Ordering::Relaxed);
}

/// The contact scheme of the DEM relaxations ([`set_contacts`]).
pub fn contacts() -> Contacts {
    if CONTACTS.load(Ordering::Relaxed) == 1 {
        Contacts::Rigid
    } else {
        Contacts::Soft
    }
}

fn boundary_from(v: u8) -> MagneticBoundary {
    match v {
        1 => MagneticBoundary::Slab,
        2 => MagneticBoundary::Poles,
        _ => MagneticBoundary::Open,
    }
}

/// The demagnetizing factor along the field (z) that relates the computed (apparent) and
/// the intrinsic susceptibility under the current boundary: 1/3 for the open cube, 1 for
/// the slab (field normal to it), 0 between ideal poles.
pub fn demag() -> f64 {
    match boundary() {
        MagneticBoundary::Slab => 1.0,
        MagneticBoundary::Poles => 0.0,
        _ => DEMAG_CUBE,
    }
}

/// The paper's particle material with material susceptibility `chi_mat`: tanh law (Eq. 12),
/// $\mu_0 M_S = 1.709$ T, $\alpha = -1/3$.
///
/// # Errors
/// [`ParameterError`] for a non-positive `chi_mat`.
pub fn material(chi_mat: f64) -> Result<Material, ParameterError> {
    Material::new(Tanh::new(MU0_MS / MU0, chi_mat)?, ALPHA)
}

/// The paper's material, $\chi_\mathrm{mat} = 5.7$.
///
/// # Errors
/// Only if the constants were made invalid.
pub fn iron() -> Result<Material, ParameterError> {
    material(CHI_MAT)
}

/// $\beta = \chi_\mathrm{mat}/(\chi_\mathrm{mat} + 3)$ (REFERENCE.md conventions).
pub fn beta(chi_mat: f64) -> f64 {
    chi_mat / (chi_mat + 3.0)
}

/// Applied fields \[T\] that every sweep includes (those of Table 1).
pub const TABLE1_FIELDS: [f64; 3] = [0.14, 0.42, 1.4];

/// `count` applied fields from 0 to `max` \[T\], denser at low field,
/// $B_k = B_\mathrm{max}(k/(n-1))^{1.6}$, plus the fields of [`TABLE1_FIELDS`] below `max`
/// (sorted; a grid point within 10 mT of one of them is replaced by it).
pub fn field_grid(count: usize, max: f64) -> Vec<f64> {
    let n = count.max(2);
    let mut grid: Vec<f64> = (0..n)
        .map(|k| max * (k as f64 / (n - 1) as f64).powf(1.6))
        .collect();
    for b in TABLE1_FIELDS.into_iter().filter(|&b| b < max) {
        grid.retain(|g| (g - b).abs() > 0.01);
        grid.push(b);
    }
    grid.sort_by(f64::total_cmp);
    grid
}

/// Samples per volume fraction for Fig. 7 and the inverse fit: 3 / 3 / 8 (quick / default /
/// full). Each relaxed sample costs a DEM run (about 15 s at $N = 2000$ and 700 steps on one
/// core), so the default mode takes 3 to stay within 15 minutes; the seed-to-seed spread of
/// $\chi_\mathrm{MRF}$ is below 1 % anyway.
pub fn seed_count(cfg: &Config) -> u64 {
    cfg.pick(3, 3, 8)
}

type SampleKey = (Structure, usize, u64, u64, MagneticBoundary, Contacts, u64);
static RELAXED: Mutex<Vec<(SampleKey, Sample)>> = Mutex::new(Vec::new());

/// A sample of `n` spheres at volume fraction `phi` in a cube, for `structure`. A relaxed
/// sample is relaxed in [`RELAX_FIELD`] on first use, under the stages' [`boundary`] (in the
/// periodic cell of the cube for `slab` and `poles`, from a hard-sphere fluid between its
/// walls, [`random_cube_walls`]; see [`relaxed_sample`]), printing one progress line with
/// the aligned-contact fraction before and after and the largest contact overlap, and kept
/// for later calls with the same arguments and boundary, so the stages share it.
///
/// # Errors
/// [`StructureError`] from the generator or the DEM relaxation.
pub fn sample(
    structure: Structure,
    n: usize,
    phi: f64,
    seed: u64,
) -> Result<Sample, StructureError> {
    let Structure::Relaxed { steps } = structure else {
        return random_cube(n, phi, RADIUS, seed);
    };
    let boundary = boundary();
    let scheme = contacts();
    // The tolerance matters only to rigid relaxations; soft samples share one key.
    let tol = match scheme {
        Contacts::Rigid => rigid_tolerance().to_bits(),
        Contacts::Soft => 0,
    };
    let key = (structure, n, phi.to_bits(), seed, boundary, scheme, tol);
    let poisoned = || StructureError::Dem("relaxed-sample cache poisoned".into());
    if let Some((_, s)) = RELAXED
        .lock()
        .map_err(|_| poisoned())?
        .iter()
        .find(|(k, _)| *k == key)
    {
        return Ok(s.clone());
    }
    let t = Instant::now();
    let cpu = super::cputime::cpu_seconds();
    let random = match boundary {
        MagneticBoundary::Open => random_cube(n, phi, RADIUS, seed)?,
        _ => random_cube_walls(n, phi, RADIUS, seed)?,
    };
    let relaxed = relaxed_sample(&random, RELAX_FIELD, steps, boundary, scheme)?;
    let seconds = t.elapsed().as_secs_f64();
    let cpu = super::cputime::cpu_seconds() - cpu;
    // The overlaps as the stage's system sees them: minimum images across the lateral faces
    // in the periodic cell; for an open-box sample also as wrapped into the cube's cell (the
    // periodic boundaries' view of an open-relaxed sample, docs/validation.md).
    let l = relaxed.volume.cbrt();
    let period = (boundary != MagneticBoundary::Open).then_some(l);
    let seen = overlaps_seen(&relaxed);
    OVERLAPS
        .lock()
        .map_err(|_| poisoned())?
        .push((scheme, seen.0, seen.1));
    let overlaps = match boundary {
        MagneticBoundary::Open => format!(
            "{scheme}: largest overlap {} R, mean {} R (wrapped into the periodic cell of the \
             cube: {:.3} R, {} centres outside the cube)",
            overlap_text(seen.0),
            overlap_text(seen.1),
            relaxed.largest_overlap(Some(l)),
            relaxed.outside_cube()
        ),
        _ => format!(
            "{scheme}: largest overlap {} R, mean {} R (minimum images), with the walls {} R",
            overlap_text(seen.0),
            overlap_text(seen.1),
            overlap_text(relaxed.largest_wall_overlap())
        ),
    };
    println!(
        "      relaxed phi = {phi:.2}, seed {seed}: N = {n}, {} DEM steps in {RELAX_FIELD} T \
         ({}), aligned-contact fraction {:.3} -> {:.3}, {overlaps}, {seconds:.1} s (CPU {cpu:.1} s)",
        relaxed.relax_steps - random.relax_steps,
        match boundary {
            MagneticBoundary::Open => "open box".to_string(),
            b => format!("periodic cell, {b}"),
        },
        random.aligned_fraction_in(period),
        relaxed.aligned_fraction_in(period),
    );
    RELAXED
        .lock()
        .map_err(|_| poisoned())?
        .push((key, relaxed.clone()));
    Ok(relaxed)
}

/// A [`System`] of `sample` with `material` in the applied field `b` \[T\] along z; the fluid
/// volume is the sample's; with the near-contact correction if it is on
/// ([`set_near_contact`]).
///
/// # Errors
/// [`mrfluid::BuildError`] (e.g. overlapping spheres), a bad near-contact cut-off.
pub fn build(sample: &Sample, material: Material, b: f64) -> Result<System, Box<dyn Error>> {
    Ok(build_with(sample, material, b, near_contact()?)?)
}

/// As [`build`], with the near-contact correction `near` (`mrfluid::near_contact`) in the
/// magnetic solve where given.
///
/// # Errors
/// [`mrfluid::BuildError`] (e.g. overlapping spheres, a material the correction rejects).
pub fn build_with(
    sample: &Sample,
    material: Material,
    b: f64,
    near: Option<mrfluid::near_contact::NearContact>,
) -> Result<System, mrfluid::BuildError> {
    let builder = System::builder()
        .magnetic_particles(&sample.positions, sample.radius, material)
        .applied_field(DVec3::new(0.0, 0.0, b))
        // Relaxed samples keep Hertz overlaps of 0.2-0.3 R (docs/validation.md); the
        // relaxation's own limit.
        .allow_overlap(MAX_OVERLAP);
    let builder = match near {
        Some(nc) => builder.near_contact(nc),
        None => builder,
    };
    match boundary() {
        MagneticBoundary::Open => builder.fluid_volume(sample.volume).build(),
        periodic => {
            // The cube as one cell of a laterally periodic layer of its own height (walls at
            // its faces, moved out to hold every centre of a relaxed sample); the fluid
            // volume is the cell between the walls.
            let l = sample.volume.cbrt();
            if sample.relax_steps > 0 {
                // Under a periodic boundary a relaxed sample was relaxed in this very cell
                // (`sample`): its walls are the cell's faces, and they hold every centre.
                return builder
                    .sim_box(SimBox::slab(l, l, -0.5 * l, 0.5 * l)?)
                    .magnetic_boundary(periodic)
                    .build();
            }
            let (zmin, zmax) = sample
                .positions
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p.z), b.max(p.z))
                });
            let z_lo = (-0.5 * l).min(zmin - sample.radius);
            let z_hi = (0.5 * l).max(zmax + sample.radius);
            builder
                .sim_box(SimBox::slab(l, l, z_lo, z_hi)?)
                .magnetic_boundary(periodic)
                .build()
        }
    }
}

/// The low-field $\chi_\mathrm{MRF}$ (Eq. 29) of `sample` made of `material`.
///
/// # Errors
/// Building or the tangent solve failed.
pub fn chi_mrf(sample: &Sample, material: Material) -> Result<f64, Box<dyn Error>> {
    let sys = build(sample, material, 0.0)?;
    Ok(sys.low_field_susceptibility()?)
}

/// [`chi_mrf`] with the near-contact correction `near` in the solve, or without any
/// (`None`), whatever [`set_near_contact`] set.
///
/// # Errors
/// Building or the tangent solve failed.
pub fn chi_mrf_with(
    sample: &Sample,
    material: Material,
    near: Option<mrfluid::near_contact::NearContact>,
) -> Result<f64, Box<dyn Error>> {
    let sys = build_with(sample, material, 0.0, near)?;
    Ok(sys.low_field_susceptibility()?)
}

/// One magnetization curve (Eqs. 25, 27, 28) of `sample` over `fields` \[T\] along z, from a
/// cold start (the paper's step 1) at the first field.
///
/// # Errors
/// Building or a solve failed.
pub fn curve(
    sample: &Sample,
    material: Material,
    fields: &[f64],
) -> Result<Vec<CurveRow>, Box<dyn Error>> {
    let mut sys = build(sample, material, 0.0)?;
    sys.reset_moments();
    // a bar on a terminal (hidden in logs), one step per field
    let mut bar = Bar::new(format!("      N = {}", sample.len()));
    let rows = sys
        .magnetization_curve_until(DVec3::Z, fields, |p, _| bar.observe(p))?
        .into_result()?;
    bar.finish();
    Ok(rows)
}

/// Settings of the magnetization-curve sweeps.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepParams {
    /// Spheres per sample.
    pub n: usize,
    /// Applied fields \[T\].
    pub fields: Vec<f64>,
    /// Volume fractions.
    pub phis: Vec<f64>,
    /// Starting structure.
    pub structure: Structure,
    /// Seed of the samples.
    pub seed: u64,
}

impl SweepParams {
    /// The sizes for `cfg`'s mode at the volume fractions `phis`: 800 / 2000 / 20000 spheres
    /// and 8 / 20 / 40 fields (quick / default / full).
    pub fn for_config(cfg: &Config, phis: &[f64]) -> Self {
        Self {
            n: cfg.pick(800, 2_000, 20_000),
            fields: field_grid(cfg.pick(8, 20, 40), B_MAX),
            phis: phis.to_vec(),
            structure: cfg.structure,
            seed: 0,
        }
    }
}

/// A magnetization curve at one volume fraction.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// Requested volume fraction.
    pub phi: f64,
    /// Spheres in the sample.
    pub n: usize,
    /// One row per applied field.
    pub rows: Vec<CurveRow>,
    /// Field evaluations in all.
    pub field_evaluations: usize,
    /// Aligned-contact fraction of the sample ([`Sample::aligned_fraction`]).
    pub aligned: f64,
    /// Wall time \[s\] (with the relaxation, if the sample was made for this sweep).
    pub seconds: f64,
}

type SweepCache = Mutex<Vec<(SweepParams, Arc<Vec<Sweep>>)>>;
static SWEEPS: SweepCache = Mutex::new(Vec::new());

/// The sweeps for `params`, computed on first use and shared by later stages (Figs. 4-6 use
/// the same curves). Prints one progress line per volume fraction.
///
/// # Errors
/// A sample could not be made or a solve failed.
pub fn sweeps(params: &SweepParams) -> Result<Arc<Vec<Sweep>>, Box<dyn Error>> {
    if let Some((_, s)) = SWEEPS
        .lock()
        .map_err(|_| "sweep cache poisoned")?
        .iter()
        .find(|(p, _)| p == params)
    {
        return Ok(Arc::clone(s));
    }
    let iron = iron()?;
    let mut out = Vec::with_capacity(params.phis.len());
    for &phi in &params.phis {
        let t = Instant::now();
        let s = sample(params.structure, params.n, phi, params.seed)?;
        let rows = curve(&s, iron.clone(), &params.fields)?;
        let evals = rows.iter().map(|r| r.field_evaluations).sum();
        let seconds = t.elapsed().as_secs_f64();
        println!(
            "      sweep phi = {phi:.2}: N = {}, {} fields 0-{B_MAX} T, {evals} field evaluations, {seconds:.1} s",
            s.len(),
            rows.len()
        );
        out.push(Sweep {
            phi,
            n: s.len(),
            rows,
            field_evaluations: evals,
            // Contacts across the lateral faces count under a periodic boundary.
            aligned: s.aligned_fraction_in(
                (boundary() != MagneticBoundary::Open).then(|| s.volume.cbrt()),
            ),
            seconds,
        });
    }
    let out = Arc::new(out);
    SWEEPS
        .lock()
        .map_err(|_| "sweep cache poisoned")?
        .push((params.clone(), Arc::clone(&out)));
    Ok(out)
}

/// Maxwell-Garnett (Clausius-Mossotti) $\chi_\mathrm{eff} = 3\phi\beta/(1-\phi\beta)$
/// (REFERENCE.md section 3).
pub fn maxwell_garnett(phi: f64, beta: f64) -> f64 {
    3.0 * phi * beta / (1.0 - phi * beta)
}

/// Bruggeman's symmetric effective medium for spheres of relative permeability
/// $\mu_p = 1 + \chi_\mathrm{mat}$ at volume fraction $\phi$ in a non-magnetic carrier: the
/// root $\mu > 0$ of
/// $\phi\frac{\mu_p-\mu}{\mu_p+2\mu} + (1-\phi)\frac{1-\mu}{1+2\mu} = 0$, returned as
/// $\chi_\mathrm{eff} = \mu - 1$.
///
/// Clearing the denominators gives the quadratic $2\mu^2 - b\mu - \mu_p = 0$ with
/// $b = \phi(2\mu_p - 1) + (1-\phi)(2-\mu_p)$, whose positive root is
/// $\mu = (b + \sqrt{b^2 + 8\mu_p})/4$.
pub fn bruggeman(phi: f64, chi_mat: f64) -> f64 {
    let mu_p = 1.0 + chi_mat;
    let b = phi * (2.0 * mu_p - 1.0) + (1.0 - phi) * (2.0 - mu_p);
    (b + (b * b + 8.0 * mu_p).sqrt()) / 4.0 - 1.0
}

/// The left-hand side of Bruggeman's equation at $\mu$ (zero at the root).
pub fn bruggeman_residual(phi: f64, chi_mat: f64, mu: f64) -> f64 {
    let mu_p = 1.0 + chi_mat;
    phi * (mu_p - mu) / (mu_p + 2.0 * mu) + (1.0 - phi) * (1.0 - mu) / (1.0 + 2.0 * mu)
}

/// Intrinsic from apparent susceptibility: $\chi_\mathrm{eff} = \chi/(1 - N_d\chi)$.
pub fn intrinsic(chi_apparent: f64, demag: f64) -> f64 {
    chi_apparent / (1.0 - demag * chi_apparent)
}

/// Apparent from intrinsic susceptibility: $\chi = \chi_\mathrm{eff}/(1 + N_d\chi_\mathrm{eff})$.
pub fn apparent(chi_intrinsic: f64, demag: f64) -> f64 {
    chi_intrinsic / (1.0 + demag * chi_intrinsic)
}

/// A least-squares line $y = a x + b$.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// Slope $a$.
    pub slope: f64,
    /// Intercept $b$.
    pub intercept: f64,
    /// Coefficient of determination $R^2$.
    pub r2: f64,
}

/// Fits a line through `(x, y)` by least squares (needs two distinct x values; otherwise the
/// slope is NaN).
pub fn line_fit(x: &[f64], y: &[f64]) -> LineFit {
    let n = x.len().min(y.len()) as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ss_res: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (b - slope * a - intercept).powi(2))
        .sum();
    LineFit {
        slope,
        intercept,
        r2: 1.0 - ss_res / syy,
    }
}

/// Mean and sample standard deviation (0 for one value).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

/// The row of `rows` whose applied field is nearest to `b` \[T\] (`None` if empty).
pub fn row_near(rows: &[CurveRow], b: f64) -> Option<&CurveRow> {
    rows.iter()
        .min_by(|p, q| (p.b_applied - b).abs().total_cmp(&(q.b_applied - b).abs()))
}
