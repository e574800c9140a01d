//! Scene builders: random suspensions between walls, wall layers, and the lattices and
//! chains used as test cases (`REFERENCE.md` sections 3 and 5).
//!
//! Every builder returns plain positions \[m\] (a `Vec<DVec3>`) and is deterministic:
//! the random ones take a seed and use [`crate::rng::Rng`], so the same seed gives the
//! same scene on every platform.

use std::convert::Infallible;
use std::f64::consts::PI;
use std::ops::ControlFlow;

use glam::DVec3;

use crate::consts::sphere_volume;
use crate::error::{ParameterError, SceneError};
use crate::geometry::SimBox;
use crate::neighbour::{CellGrid, NeighbourList};
use crate::progress::{self, Outcome, Progress};
use crate::rng::Rng;
use crate::validate::{finite, finite_vec, positive};

/// Largest number of particles a builder creates.
pub const MAX_PARTICLES: usize = 10_000_000;

/// Largest volume fraction [`random_suspension`] accepts.
pub const MAX_RANDOM_PHI: f64 = 0.45;

/// [`Progress::what`] of the placement stage of [`random_suspension_until`].
const PLACING: &str = "placing spheres";
/// [`Progress::what`] of the relaxation stage of [`random_suspension_until`].
const RELAXING: &str = "removing overlaps";

/// Relative margin kept between particles (and to the walls) by [`random_suspension`].
const MARGIN: f64 = 1e-4;

fn check_count(count: f64) -> Result<usize, SceneError> {
    if count > MAX_PARTICLES as f64 || !count.is_finite() {
        return Err(SceneError::TooManyParticles {
            count,
            limit: MAX_PARTICLES,
        });
    }
    Ok(count as usize)
}

/// Wraps `x` into `[0, l)` (also when rounding of `rem_euclid` would give `l`).
#[inline]
fn wrap01(x: f64, l: f64) -> f64 {
    let w = x.rem_euclid(l);
    if w >= l {
        0.0
    } else {
        w
    }
}

/// A random, non-overlapping suspension of equal spheres of radius `radius` \[m\] in the
/// slab $[0, l_x)\times[0, l_y)\times[z_\mathrm{lo}, z_\mathrm{hi}]$ (lengths \[m\]),
/// periodic in x and y, at volume fraction
///
/// $$ \phi = \frac{N\\,\tfrac43\pi R^3}{l_x l_y (z_\mathrm{hi} - z_\mathrm{lo})}, $$
///
/// with $N$ the nearest integer (so the realised $\phi$ differs from the requested one by
/// less than half a particle). Guarantees: no pair closer than $2R$ (minimum image), no
/// centre closer than $R$ to a wall plane, x and y wrapped into $[0, l_x)$, $[0, l_y)$.
/// Reproducible: the same arguments and `seed` give bit-identical positions.
///
/// Method: random sequential addition with a few attempts per sphere (overlap tests on a
/// [`CellGrid`]), which packs densely up to $\phi\approx 0.3$ without overlaps; the
/// spheres that find no free spot are placed at random anyway, and the overlaps are then
/// removed by a relaxation of a soft harmonic repulsion (each overlapping pair is pushed
/// apart by its overlap, walls are hard constraints) on the [`NeighbourList`] cell list,
/// until no overlap remains. Random
/// packings of this kind jam near $\phi \approx 0.64$; up to [`MAX_RANDOM_PHI`] = 0.45 the
/// relaxation takes a few hundred sweeps. For $N = 10^4$ at $\phi = 0.45$ the build takes
/// a fraction of a second in release mode.
///
/// ```
/// use mrfluid::scene::random_suspension;
/// let r = 0.5e-6;
/// let p = random_suspension(0.3, r, 10e-6, 10e-6, 0.0, 10e-6, 7)?;
/// let phi = p.len() as f64 * mrfluid::consts::sphere_volume(r) / 1e-15;
/// assert!((phi - 0.3).abs() < 0.5 * mrfluid::consts::sphere_volume(r) / 1e-15);
/// assert_eq!(p, random_suspension(0.3, r, 10e-6, 10e-6, 0.0, 10e-6, 7)?);
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// - [`SceneError::Parameter`] for a non-positive or non-finite radius or length, or
///   $\phi \notin (0, 0.45]$, or a box that holds less than one particle at this $\phi$;
/// - [`SceneError::BoxTooSmall`] when the gap is below $2R$ or $l_x$, $l_y$ below $4R$
///   (the contact distance must be below half the period for minimum image);
/// - [`SceneError::TooManyParticles`] above [`MAX_PARTICLES`];
/// - [`SceneError::NotRelaxed`] if the relaxation does not finish (only possible in
///   gaps so narrow that $\phi$ approaches the packing limit of a few layers).
pub fn random_suspension(
    phi: f64,
    radius: f64,
    lx: f64,
    ly: f64,
    z_lo: f64,
    z_hi: f64,
    seed: u64,
) -> Result<Vec<DVec3>, SceneError> {
    let out = random_suspension_until(
        phi,
        radius,
        lx,
        ly,
        z_lo,
        z_hi,
        seed,
        progress::never::<Infallible>,
    )?;
    Ok(out.into_finished())
}

/// As [`random_suspension`], calling `observer` as the work goes on (the convention of
/// [`crate::progress`]): after every sphere placed, with [`Progress`] `{ what: "placing
/// spheres", done: spheres placed, total: Some(N) }`, then after every relaxation sweep,
/// with `{ what: "removing overlaps", done: sweeps, total: None, residual: Some(overlapping
/// pairs) }` (this stage ends when the residual is 0; it is often a single sweep below
/// $\phi \approx 0.3$). `ControlFlow::Break(value)` stops the work and returns
/// [`Outcome::Stopped`] with `value` and no positions (a part-way placement may overlap).
/// Without a stop the positions equal [`random_suspension`]'s bit for bit: the observer
/// does not touch the generator.
///
/// ```
/// use std::ops::ControlFlow;
/// use mrfluid::{progress::Outcome, scene::random_suspension_until};
/// // stop after 10 spheres
/// let out = random_suspension_until(0.3, 0.5e-6, 10e-6, 10e-6, 0.0, 10e-6, 7, |p| {
///     if p.done == 10 { ControlFlow::Break(p.total) } else { ControlFlow::Continue(()) }
/// })?;
/// assert_eq!(out, Outcome::Stopped { partial: (), value: Some(573) });
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// As [`random_suspension`].
#[allow(clippy::too_many_arguments)]
pub fn random_suspension_until<B>(
    phi: f64,
    radius: f64,
    lx: f64,
    ly: f64,
    z_lo: f64,
    z_hi: f64,
    seed: u64,
    mut observer: impl FnMut(&Progress) -> ControlFlow<B>,
) -> Result<Outcome<Vec<DVec3>, B>, SceneError> {
    if !(phi > 0.0 && phi <= MAX_RANDOM_PHI) {
        return Err(ParameterError::OutOfRange {
            name: "volume fraction phi",
            value: phi,
            range: "(0, 0.45]",
        }
        .into());
    }
    let radius = positive("radius [m]", radius)?;
    let lx = positive("box length lx [m]", lx)?;
    let ly = positive("box length ly [m]", ly)?;
    finite("z_lo [m]", z_lo)?;
    let gap = positive("gap z_hi - z_lo [m]", z_hi - z_lo)?;
    let wall_clearance = radius * (1.0 + MARGIN);
    for (name, value, minimum) in [
        ("gap z_hi - z_lo", gap, 2.0 * wall_clearance),
        ("box length lx", lx, 4.0 * radius),
        ("box length ly", ly, 4.0 * radius),
    ] {
        if !(value >= minimum) {
            return Err(SceneError::BoxTooSmall {
                name,
                value,
                minimum,
            });
        }
    }
    let n = check_count((phi * lx * ly * gap / sphere_volume(radius)).round())?;
    if n == 0 {
        return Err(ParameterError::OutOfRange {
            name: "volume fraction phi",
            value: phi,
            range: "large enough that the box holds at least one particle",
        }
        .into());
    }
    let (zmin, zmax) = (z_lo + wall_clearance, z_hi - wall_clearance);
    let mut rng = Rng::new(seed);
    let contact = 2.0 * radius * (1.0 + MARGIN);
    let sim_box = SimBox::slab(lx, ly, z_lo, z_hi)?;
    let mut positions = match insert(n, &sim_box, zmin, zmax, contact, &mut rng, &mut observer)? {
        ControlFlow::Continue(positions) => positions,
        ControlFlow::Break(value) => return Ok(Outcome::Stopped { partial: (), value }),
    };
    let relaxed = relax(
        &mut positions,
        radius,
        contact,
        &sim_box,
        zmin,
        zmax,
        &mut observer,
    )?;
    Ok(match relaxed {
        ControlFlow::Continue(()) => Outcome::Finished(positions),
        ControlFlow::Break(value) => Outcome::Stopped { partial: (), value },
    })
}

/// Random sequential addition on a [`CellGrid`] of cells at least `contact` wide; spheres
/// with no free spot after a few attempts are placed at random; `observe`'s break value
/// when it stopped the placement.
fn insert<B>(
    n: usize,
    sim_box: &SimBox,
    zmin: f64,
    zmax: f64,
    contact: f64,
    rng: &mut Rng,
    observe: &mut dyn FnMut(&Progress) -> ControlFlow<B>,
) -> Result<ControlFlow<B, Vec<DVec3>>, SceneError> {
    const ATTEMPTS: usize = 24;
    let (lx, ly) = sim_box.periodic_lengths().unwrap_or((1.0, 1.0));
    let mut grid = CellGrid::new(
        DVec3::new(0.0, 0.0, zmin),
        // zmax < zmin only by rounding, in a gap of exactly two clearances
        DVec3::new(lx, ly, zmax.max(zmin)),
        [true, true, false],
        contact,
    )?;
    let mut positions: Vec<DVec3> = Vec::with_capacity(n);
    let contact2 = contact * contact;
    for _ in 0..n {
        let mut candidate = DVec3::ZERO;
        for _ in 0..ATTEMPTS {
            candidate = DVec3::new(
                wrap01(rng.range(0.0, lx), lx),
                wrap01(rng.range(0.0, ly), ly),
                rng.range(zmin, zmax),
            );
            let taken = grid.near(candidate).any(|k| {
                sim_box
                    .minimum_image(candidate - positions[k])
                    .length_squared()
                    < contact2
            });
            if !taken {
                break;
            }
        }
        grid.insert(positions.len(), candidate);
        positions.push(candidate);
        let progress = Progress::counted(PLACING, positions.len() as u64, n as u64);
        if let ControlFlow::Break(value) = observe(&progress) {
            return Ok(ControlFlow::Break(value));
        }
    }
    Ok(ControlFlow::Continue(positions))
}

/// Removes overlaps by Jacobi sweeps of pairwise pushes (each pair closer than `contact`
/// is moved apart by its full overlap, half to each side); walls are projected;
/// `observe`'s break value when it stopped the relaxation.
fn relax<B>(
    positions: &mut [DVec3],
    radius: f64,
    contact: f64,
    sim_box: &SimBox,
    zmin: f64,
    zmax: f64,
    observe: &mut dyn FnMut(&Progress) -> ControlFlow<B>,
) -> Result<ControlFlow<B>, SceneError> {
    const SWEEPS: usize = 20_000;
    let n = positions.len();
    let (lx, ly) = sim_box
        .periodic_lengths()
        .unwrap_or((f64::INFINITY, f64::INFINITY));
    let radii = vec![radius; n];
    let mut list = NeighbourList::new(0.3 * radius)?;
    let mut shift = vec![DVec3::ZERO; n];
    let (overlap2, contact2) = ((2.0 * radius).powi(2), contact * contact);
    let mut overlaps = 0;
    for sweep in 0..SWEEPS {
        list.update(positions, &radii, n, sim_box);
        overlaps = 0;
        shift.fill(DVec3::ZERO);
        for &(i, j) in list.pairs() {
            let (i, j) = (i as usize, j as usize);
            let d = sim_box.minimum_image(positions[i] - positions[j]);
            let r2 = d.length_squared();
            if r2 < contact2 {
                if r2 < overlap2 {
                    overlaps += 1;
                }
                let r = r2.sqrt();
                // coincident centres: separate along a fixed, index-dependent direction
                let dir = if r > 0.0 {
                    d / r
                } else {
                    DVec3::new(1.0, (i % 7) as f64, (j % 5) as f64).normalize()
                };
                let push = 0.5 * (contact - r) * dir;
                shift[i] += push;
                shift[j] -= push;
            }
        }
        let progress = Progress::iterative(RELAXING, sweep as u64 + 1, overlaps as f64);
        if let ControlFlow::Break(value) = observe(&progress) {
            return Ok(ControlFlow::Break(value));
        }
        if overlaps == 0 {
            return Ok(ControlFlow::Continue(()));
        }
        // over-relax mildly in the first sweeps, where most pairs have a single contact
        let omega = if sweep < 50 { 1.2 } else { 1.0 };
        for (p, s) in positions.iter_mut().zip(&shift) {
            let q = *p + omega * *s;
            *p = DVec3::new(wrap01(q.x, lx), wrap01(q.y, ly), q.z.clamp(zmin, zmax));
        }
    }
    Err(SceneError::NotRelaxed {
        overlaps,
        iterations: SWEEPS,
    })
}

/// A flat, dense square layer of wall particles at height `z` \[m\] covering the periodic
/// cell $[0, l_x)\times[0, l_y)$ (lengths \[m\]), with centre spacing at most `spacing`
/// \[m\]: $n_x = \lceil l_x/s\rceil$ columns at $(i + \tfrac12)\\,l_x/n_x$, likewise in y, so
/// the layer tiles the periodic box seamlessly. `radius` \[m\] is the wall particles'
/// radius; the layer is dense (no gap between neighbours) only if `spacing <= 2 radius`.
///
/// ```
/// let wall = mrfluid::scene::wall_layer(10e-6, 6e-6, 0.0, 1e-6, 0.5e-6)?;
/// assert_eq!(wall.len(), 60);
/// assert!((wall[1].x - wall[0].x - 1e-6).abs() < 1e-18);
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// [`SceneError::Parameter`] for non-positive or non-finite arguments or
/// `spacing > 2 radius` (a layer with holes); [`SceneError::TooManyParticles`].
pub fn wall_layer(
    lx: f64,
    ly: f64,
    z: f64,
    spacing: f64,
    radius: f64,
) -> Result<Vec<DVec3>, SceneError> {
    let lx = positive("box length lx [m]", lx)?;
    let ly = positive("box length ly [m]", ly)?;
    finite("wall height z [m]", z)?;
    let spacing = positive("wall spacing [m]", spacing)?;
    let radius = positive("wall particle radius [m]", radius)?;
    if spacing > 2.0 * radius {
        return Err(ParameterError::OutOfRange {
            name: "wall spacing [m]",
            value: spacing,
            range: "(0, 2 radius]: wider spacing leaves holes in the wall",
        }
        .into());
    }
    // the tolerance keeps l = k s from rounding up to k + 1 columns
    let count = |l: f64| ((l / spacing) * (1.0 - 1e-12)).ceil().max(1.0);
    let (nx, ny) = (count(lx), count(ly));
    check_count(nx * ny)?;
    let (nx, ny) = (nx as usize, ny as usize);
    let (dx, dy) = (lx / nx as f64, ly / ny as f64);
    let mut out = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            out.push(DVec3::new((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dy, z));
        }
    }
    Ok(out)
}

/// The points of a simple cubic lattice of spacing `spacing` \[m\] (a lattice point at the
/// origin) inside the sphere of radius `sample_radius` \[m\] centred at the origin. The set
/// has cubic symmetry, so the dipole fields of a uniform magnetization cancel at every
/// interior point in the linear limit (Lorentz; `REFERENCE.md` section 3).
///
/// ```
/// let p = mrfluid::scene::simple_cubic_in_sphere(1.0, 1.0)?;
/// assert_eq!(p.len(), 7); // the centre and its six neighbours
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// [`SceneError::Parameter`] for non-positive or non-finite arguments;
/// [`SceneError::TooManyParticles`].
pub fn simple_cubic_in_sphere(spacing: f64, sample_radius: f64) -> Result<Vec<DVec3>, SceneError> {
    let a = positive("lattice spacing [m]", spacing)?;
    let rs = positive("sample radius [m]", sample_radius)?;
    let q = rs / a;
    check_count(4.0 / 3.0 * PI * (q + 1.0).powi(3))?;
    let k = q.floor() as i64;
    // the tolerance keeps lattice points exactly on the surface
    let limit = q * q * (1.0 + 1e-12);
    let mut out = Vec::new();
    for i in -k..=k {
        for j in -k..=k {
            for l in -k..=k {
                let (x, y, z) = (i as f64, j as f64, l as f64);
                if x * x + y * y + z * z <= limit {
                    out.push(a * DVec3::new(x, y, z));
                }
            }
        }
    }
    Ok(out)
}

/// `n` points on a straight line along `direction` (any length, normalised here) with
/// spacing `spacing` \[m\], centred on `centre` \[m\]: $\mathbf r_k = \mathbf c +
/// (k - \tfrac{n-1}{2})\\,s\\,\hat{\mathbf d}$. Touching spheres of radius $R$: $s = 2R$.
///
/// ```
/// use mrfluid::{glam::DVec3, scene::chain};
/// let c = chain(3, 1e-6, DVec3::Z, DVec3::ZERO)?;
/// assert_eq!(c, vec![-1e-6 * DVec3::Z, DVec3::ZERO, 1e-6 * DVec3::Z]);
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// [`SceneError::Parameter`] for a non-positive spacing, a zero or non-finite direction,
/// or a non-finite centre; [`SceneError::TooManyParticles`].
pub fn chain(
    n: usize,
    spacing: f64,
    direction: DVec3,
    centre: DVec3,
) -> Result<Vec<DVec3>, SceneError> {
    let s = positive("chain spacing [m]", spacing)?;
    finite_vec("chain direction", direction)?;
    let centre = finite_vec("chain centre [m]", centre)?;
    let d = direction
        .try_normalize()
        .ok_or(ParameterError::NotPositive {
            name: "chain direction length",
            value: direction.length(),
        })?;
    check_count(n as f64)?;
    let mid = 0.5 * (n as f64 - 1.0);
    Ok((0..n)
        .map(|k| centre + ((k as f64 - mid) * s) * d)
        .collect())
}

/// A body-centred tetragonal (BCT) bundle of touching chains along z, the ground state of
/// dipolar spheres in a strong field and a hard case for the self-consistent solver
/// (`REFERENCE.md` section 5).
///
/// `nx` $\times$ `ny` chains of `chain_length` touching spheres of radius `radius` \[m\]
/// (spacing $2R$ along z). Chain $(i, j)$ sits at $(i, j)\sqrt3 R$ in the xy plane and is
/// shifted along z by $+R/2$ when $i + j$ is odd and $-R/2$ when even, so each sphere
/// touches the spheres of the four neighbouring chains above and below:
/// $\sqrt{(\sqrt3R)^2 + R^2} = 2R$. This is the BCT lattice with $a = \sqrt6R$, $c = 2R$
/// (corner chains and body-centre chains), volume fraction $\pi/3 \approx 0.698$ inside.
/// The bundle is centred on `centre` \[m\].
///
/// ```
/// use mrfluid::{glam::DVec3, scene::bct_bundle};
/// let r = 0.5e-6;
/// let p = bct_bundle(2, 2, 3, r, DVec3::ZERO)?;
/// assert_eq!(p.len(), 12);
/// // nearest neighbours touch
/// let dmin = p.iter().enumerate()
///     .flat_map(|(i, a)| p[i + 1..].iter().map(move |b| (*a - *b).length()))
///     .fold(f64::INFINITY, f64::min);
/// assert!((dmin - 2.0 * r).abs() < 1e-15);
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// [`SceneError::Parameter`] for a non-positive radius or a non-finite centre;
/// [`SceneError::TooManyParticles`].
pub fn bct_bundle(
    nx: usize,
    ny: usize,
    chain_length: usize,
    radius: f64,
    centre: DVec3,
) -> Result<Vec<DVec3>, SceneError> {
    let r = positive("radius [m]", radius)?;
    let centre = finite_vec("bundle centre [m]", centre)?;
    check_count(nx as f64 * ny as f64 * chain_length as f64)?;
    let a = 3f64.sqrt() * r;
    let (mx, my) = (0.5 * (nx as f64 - 1.0), 0.5 * (ny as f64 - 1.0));
    let mz = 0.5 * (chain_length as f64 - 1.0);
    let mut out = Vec::with_capacity(nx * ny * chain_length);
    for i in 0..nx {
        for j in 0..ny {
            let shift = if (i + j) % 2 == 1 { 0.5 * r } else { -0.5 * r };
            for k in 0..chain_length {
                out.push(
                    centre
                        + DVec3::new(
                            (i as f64 - mx) * a,
                            (j as f64 - my) * a,
                            (k as f64 - mz) * 2.0 * r + shift,
                        ),
                );
            }
        }
    }
    Ok(out)
}

/// A hexagonal (triangular-lattice) monolayer in the plane normal to z through `centre`
/// \[m\], with nearest-neighbour spacing `spacing` \[m\] ($2R$ for touching spheres),
/// shaped as a hexagon of `rings` rings around the central sphere: $1 + 3r(r+1)$ points,
/// those $i\mathbf a_1 + j\mathbf a_2$ with $\max(|i|, |j|, |i+j|) \le r$,
/// $\mathbf a_1 = s\hat{\mathbf x}$, $\mathbf a_2 = s(\tfrac12, \tfrac{\sqrt3}{2}, 0)$.
/// A hard case for the solver with the field along z (`REFERENCE.md` section 5).
///
/// ```
/// use mrfluid::{glam::DVec3, scene::hexagonal_monolayer};
/// let p = hexagonal_monolayer(2, 1e-6, DVec3::ZERO)?;
/// assert_eq!(p.len(), 19);
/// assert!(p.iter().all(|q| q.z == 0.0));
/// # Ok::<(), mrfluid::error::SceneError>(())
/// ```
///
/// # Errors
/// [`SceneError::Parameter`] for a non-positive spacing or a non-finite centre;
/// [`SceneError::TooManyParticles`].
pub fn hexagonal_monolayer(
    rings: usize,
    spacing: f64,
    centre: DVec3,
) -> Result<Vec<DVec3>, SceneError> {
    let s = positive("lattice spacing [m]", spacing)?;
    let centre = finite_vec("monolayer centre [m]", centre)?;
    let r = rings as f64;
    check_count(1.0 + 3.0 * r * (r + 1.0))?;
    let rings = rings as i64;
    let a1 = DVec3::new(s, 0.0, 0.0);
    let a2 = DVec3::new(0.5 * s, 0.5 * 3f64.sqrt() * s, 0.0);
    let mut out = Vec::new();
    for j in -rings..=rings {
        for i in -rings..=rings {
            if (i + j).abs() <= rings {
                out.push(centre + i as f64 * a1 + j as f64 * a2);
            }
        }
    }
    Ok(out)
}

/// A random suspension to fill a gap between walls, described by name instead of by
/// position ([`random_suspension`] takes seven numbers): volume fraction, sphere radius and
/// seed, with the box and the walls' spheres taken from the scene itself.
///
/// ```
/// use mrfluid::{scene::Suspension, Material, SimBox, System, Tanh, MU0};
/// let sim_box = SimBox::slab(8e-6, 8e-6, 0.0, 6e-6)?;
/// let (r, r_wall) = (0.5e-6, 0.5e-6);
/// let pos = Suspension::new(0.2, r).with_seed(3).in_gap(&sim_box, r_wall)?;
/// // phi is counted in the whole box between the wall planes, as System's fluid volume is
/// let phi = pos.len() as f64 * mrfluid::consts::sphere_volume(r) / (8e-6 * 8e-6 * 6e-6);
/// assert!((phi - 0.2).abs() < 0.5 * mrfluid::consts::sphere_volume(r) / 3.84e-16);
/// let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
/// let sys = System::builder()
///     .magnetic_particles(&pos, r, iron)
///     .sim_box(sim_box)
///     .walls(2.0 * r_wall, r_wall) // fits: no sphere overlaps the wall layers
///     .build()?;
/// assert_eq!(sys.n_magnetic(), pos.len());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Suspension {
    /// Volume fraction $\phi$ of the spheres in the box between the wall planes.
    pub volume_fraction: f64,
    /// Sphere radius $R$ \[m\].
    pub radius: f64,
    /// Seed of the generator; the same seed gives bit-identical positions.
    pub seed: u64,
}

impl Suspension {
    /// A suspension at `volume_fraction` of spheres of `radius` \[m\], seed 0.
    pub fn new(volume_fraction: f64, radius: f64) -> Self {
        Self {
            volume_fraction,
            radius,
            seed: 0,
        }
    }

    /// The same with another seed.
    #[must_use]
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Positions \[m\] filling the laterally periodic gap of `sim_box` between walls of
    /// spheres of radius `wall_radius` \[m\] centred on the wall planes (as
    /// `SystemBuilder::walls` makes them; 0 for flat walls): every centre at least
    /// $R + R_w$ from a plane, so that nothing overlaps the walls. $\phi$ is counted in the
    /// whole box $l_x l_y (z_\mathrm{hi} - z_\mathrm{lo})$, the fluid volume the system
    /// uses for such a box, so the spheres fill the narrower region between the walls'
    /// spheres at $\phi (z_\mathrm{hi} - z_\mathrm{lo})/(z_\mathrm{hi} - z_\mathrm{lo} -
    /// 2R_w)$.
    ///
    /// # Errors
    /// [`SceneError::Parameter`] if the box is not a periodic slab, the wall radius is
    /// negative or not finite, or the volume fraction in the region between the walls'
    /// spheres exceeds [`MAX_RANDOM_PHI`]; otherwise as [`random_suspension`].
    pub fn in_gap(&self, sim_box: &SimBox, wall_radius: f64) -> Result<Vec<DVec3>, SceneError> {
        Ok(self
            .in_gap_until(sim_box, wall_radius, progress::never::<Infallible>)?
            .into_finished())
    }

    /// As [`in_gap`](Self::in_gap), reporting the placement to `observer` as
    /// [`random_suspension_until`] does (spheres placed of $N$, then relaxation sweeps), and
    /// stopping on `ControlFlow::Break` with [`Outcome::Stopped`]. Without a stop the
    /// positions equal [`in_gap`](Self::in_gap)'s bit for bit.
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// use mrfluid::{scene::Suspension, SimBox};
    /// let sim_box = SimBox::slab(8e-6, 8e-6, 0.0, 6e-6)?;
    /// let mut placed = 0;
    /// let out = Suspension::new(0.2, 0.5e-6).in_gap_until(&sim_box, 0.5e-6, |p| {
    ///     if p.what == "placing spheres" {
    ///         placed = p.done;
    ///     }
    ///     ControlFlow::<()>::Continue(())
    /// })?;
    /// assert_eq!(placed, out.finished().map_or(0, |pos| pos.len() as u64));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// As [`in_gap`](Self::in_gap).
    pub fn in_gap_until<B>(
        &self,
        sim_box: &SimBox,
        wall_radius: f64,
        observer: impl FnMut(&Progress) -> ControlFlow<B>,
    ) -> Result<Outcome<Vec<DVec3>, B>, SceneError> {
        let Some((lx, ly)) = sim_box.periodic_lengths().filter(|_| sim_box.has_walls()) else {
            return Err(ParameterError::Malformed {
                name: "Suspension::in_gap box",
                reason:
                    "needs a laterally periodic box with walls: SimBox::slab(lx, ly, z_lo, z_hi)",
            }
            .into());
        };
        if !(wall_radius >= 0.0 && wall_radius.is_finite()) {
            return Err(ParameterError::Negative {
                name: "wall sphere radius [m]",
                value: wall_radius,
            }
            .into());
        }
        let (z_lo, z_hi) = (sim_box.z_lo(), sim_box.z_hi());
        let gap = z_hi - z_lo;
        let inner = gap - 2.0 * wall_radius;
        if !(inner > 0.0) {
            return Err(SceneError::BoxTooSmall {
                name: "gap z_hi - z_lo",
                value: gap,
                minimum: 2.0 * wall_radius,
            });
        }
        let phi = self.volume_fraction * gap / inner;
        if phi > MAX_RANDOM_PHI && self.volume_fraction <= MAX_RANDOM_PHI {
            return Err(ParameterError::OutOfRange {
                name: "volume fraction between the walls' spheres",
                value: phi,
                range: "at most MAX_RANDOM_PHI = 0.45: lower phi or widen the gap",
            }
            .into());
        }
        random_suspension_until(
            phi,
            self.radius,
            lx,
            ly,
            z_lo + wall_radius,
            z_hi - wall_radius,
            self.seed,
            observer,
        )
    }
}
