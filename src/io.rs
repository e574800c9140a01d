//! Output: extended XYZ frames (OVITO, ASE), legacy VTK polydata (ParaView, VisIt) and CSV
//! time series; input: extended XYZ frames ([`read_xyz`]), e.g. as initial positions.
//!
//! The writers take any [`std::io::Write`] (wrap files in a [`std::io::BufWriter`]) and a
//! [`Frame`] of borrowed slices, so writing allocates nothing per particle. Numbers are
//! written in Rust's shortest round-trip form (`1.5e-6`): reading a file back gives the
//! same `f64` values bit for bit. Lengths are in \[m\], moments in [A m²], velocities in
//! [m/s], forces in \[N\], time in \[s\]. Errors are [`std::io::Error`]s; inconsistent
//! input (slice lengths, labels with white space) is [`std::io::ErrorKind::InvalidInput`].

use std::fs::File;
use std::io::{self, BufRead, BufWriter, Write};
use std::path::Path;

use glam::DVec3;

use crate::geometry::SimBox;

/// One configuration to write: borrowed per-particle data plus time and box.
///
/// Particles are ordered as in the system: magnetic first (`0..n_magnetic`, the length of
/// the moments slice), then non-magnetic mobile (`..n_mobile`), then fixed (wall)
/// particles. `moments`, `velocities` and `forces` may be shorter than `positions`: the
/// missing trailing entries are written as zeros (the moments of non-magnetic particles,
/// the velocities of fixed ones).
///
/// Unless labels are given ([`with_species`](Self::with_species)), particles are labelled
/// by kind: `M` (magnetic), `N` (non-magnetic mobile), `W` (fixed, e.g. wall).
///
/// ```
/// use mrfluid::{glam::DVec3, io::{write_xyz, Frame}, SimBox};
/// let pos = [DVec3::new(1e-6, 1e-6, 1e-6), DVec3::new(3e-6, 1e-6, 1e-6)];
/// let radii = [0.5e-6; 2];
/// let m = [DVec3::new(0.0, 0.0, 1e-13)];
/// let sim_box = SimBox::slab(4e-6, 4e-6, 0.0, 2e-6)?;
/// let frame = Frame::new(&pos, &radii).with_moments(&m).with_box(&sim_box).with_time(1e-6);
/// let mut out = Vec::new();
/// write_xyz(&mut out, &frame)?;
/// let text = String::from_utf8(out)?;
/// assert!(text.starts_with("2\nLattice=\"4e-6 0 0 0 4e-6 0 0 0 2e-6\""));
/// assert!(text.lines().nth(3).unwrap().starts_with("N 3e-6 1e-6 1e-6 5e-7 0e0 0e0 0e0"));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    positions: &'a [DVec3],
    radii: &'a [f64],
    moments: &'a [DVec3],
    velocities: &'a [DVec3],
    forces: &'a [DVec3],
    species: Option<&'a [&'a str]>,
    n_mobile: usize,
    time: f64,
    sim_box: SimBox,
}

impl<'a> Frame<'a> {
    /// A frame of particles at `positions` \[m\] with `radii` \[m\] (one per position), all
    /// mobile and non-magnetic, at rest, without forces, at time 0 in an open box.
    pub fn new(positions: &'a [DVec3], radii: &'a [f64]) -> Self {
        Self {
            positions,
            radii,
            moments: &[],
            velocities: &[],
            forces: &[],
            species: None,
            n_mobile: positions.len(),
            time: 0.0,
            sim_box: SimBox::OPEN,
        }
    }

    /// Moments [A m²] of the first `moments.len()` (magnetic) particles.
    pub fn with_moments(mut self, moments: &'a [DVec3]) -> Self {
        self.moments = moments;
        self
    }

    /// Velocities [m/s] (trailing particles missing from the slice are written as at rest).
    pub fn with_velocities(mut self, velocities: &'a [DVec3]) -> Self {
        self.velocities = velocities;
        self
    }

    /// Forces \[N\] (trailing particles missing from the slice are written as zero).
    pub fn with_forces(mut self, forces: &'a [DVec3]) -> Self {
        self.forces = forces;
        self
    }

    /// Number of mobile particles (they come first; the rest are labelled `W`).
    pub fn with_mobile(mut self, n_mobile: usize) -> Self {
        self.n_mobile = n_mobile;
        self
    }

    /// One label per particle (no white space or quotes), replacing the kind labels.
    pub fn with_species(mut self, species: &'a [&'a str]) -> Self {
        self.species = Some(species);
        self
    }

    /// Simulation time \[s\].
    pub fn with_time(mut self, time: f64) -> Self {
        self.time = time;
        self
    }

    /// The simulation box (written as the periodic cell).
    pub fn with_box(mut self, sim_box: &SimBox) -> Self {
        self.sim_box = *sim_box;
        self
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the frame has no particles.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Kind of particle `i`: 0 magnetic, 1 non-magnetic mobile, 2 fixed.
    fn kind(&self, i: usize) -> u8 {
        if i < self.moments.len() {
            0
        } else if i < self.n_mobile {
            1
        } else {
            2
        }
    }

    fn label(&self, i: usize) -> &'a str {
        match self.species {
            Some(s) => s[i],
            None => ["M", "N", "W"][self.kind(i) as usize],
        }
    }

    fn validate(&self) -> io::Result<()> {
        let n = self.positions.len();
        let bad = |what: &str| {
            Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                what.to_string(),
            ))
        };
        if self.radii.len() != n {
            return bad("frame: radii and positions differ in length");
        }
        if self.moments.len() > n || self.velocities.len() > n || self.forces.len() > n {
            return bad("frame: moments, velocities or forces longer than positions");
        }
        if let Some(s) = self.species {
            if s.len() != n {
                return bad("frame: species and positions differ in length");
            }
            if s.iter()
                .any(|l| l.is_empty() || l.contains(|c: char| c.is_whitespace() || c == '"'))
            {
                return bad(
                    "frame: species labels must be non-empty, without white space or quotes",
                );
            }
        }
        Ok(())
    }
}

#[inline]
fn at(v: &[DVec3], i: usize) -> DVec3 {
    v.get(i).copied().unwrap_or(DVec3::ZERO)
}

/// Writes a vector as three space-separated numbers.
#[inline]
fn vec3(out: &mut impl Write, v: DVec3) -> io::Result<()> {
    write!(out, "{:e} {:e} {:e}", v.x, v.y, v.z)
}

/// Writes one extended XYZ frame (readable by OVITO and ASE; append frames to one file for
/// a trajectory):
///
/// ```text
/// N
/// Lattice="lx 0 0 0 ly 0 0 0 lz" Origin="0 0 z_lo" pbc="T T F" Properties=species:S:1:pos:R:3:radius:R:1:moment:R:3:velo:R:3:force:R:3 Time=t
/// M x y z R mx my mz vx vy vz fx fy fz
/// ...
/// ```
///
/// For an open box `Lattice` and `Origin` are left out and `pbc="F F F"`.
///
/// # Errors
/// Any error of `out`; [`io::ErrorKind::InvalidInput`] for inconsistent frame data.
pub fn write_xyz(mut out: impl Write, frame: &Frame<'_>) -> io::Result<()> {
    frame.validate()?;
    let n = frame.len();
    writeln!(out, "{n}")?;
    let b = &frame.sim_box;
    if b.is_periodic_xy() {
        let l = b.lengths();
        let o = b.lo();
        // a slab without walls would have an infinite z edge: use the particles' extent
        let lz = if l.z.is_finite() { l.z } else { 0.0 };
        let oz = if o.z.is_finite() { o.z } else { 0.0 };
        write!(
            out,
            "Lattice=\"{:e} 0 0 0 {:e} 0 0 0 {:e}\" Origin=\"{:e} {:e} {:e}\" pbc=\"T T F\" ",
            l.x, l.y, lz, o.x, o.y, oz
        )?;
    } else {
        write!(out, "pbc=\"F F F\" ")?;
    }
    writeln!(
        out,
        "Properties=species:S:1:pos:R:3:radius:R:1:moment:R:3:velo:R:3:force:R:3 Time={:e}",
        frame.time
    )?;
    for i in 0..n {
        write!(out, "{} ", frame.label(i))?;
        vec3(&mut out, frame.positions[i])?;
        write!(out, " {:e} ", frame.radii[i])?;
        vec3(&mut out, at(frame.moments, i))?;
        out.write_all(b" ")?;
        vec3(&mut out, at(frame.velocities, i))?;
        out.write_all(b" ")?;
        vec3(&mut out, at(frame.forces, i))?;
        out.write_all(b"\n")?;
    }
    Ok(())
}

/// One extended XYZ frame read back by [`read_xyz`]. Per-particle data is in file order;
/// the columns a file lacks are `None`.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct XyzFrame {
    /// The label of each particle (`M`, `N`, `W` as [`write_xyz`] writes them, or the
    /// species given to [`Frame::with_species`]); empty strings without a species column.
    pub species: Vec<String>,
    /// Particle centres \[m\] (column `pos`).
    pub positions: Vec<DVec3>,
    /// Radii \[m\] (column `radius`).
    pub radii: Option<Vec<f64>>,
    /// Moments [A m²] (column `moment`).
    pub moments: Option<Vec<DVec3>>,
    /// Velocities [m/s] (column `velo`).
    pub velocities: Option<Vec<DVec3>>,
    /// Forces \[N\] (column `force`).
    pub forces: Option<Vec<DVec3>>,
    /// `Time=` \[s\] of the comment line.
    pub time: Option<f64>,
    /// The box: a slab from `Lattice`, `Origin` and `pbc="T T F"`, open for `pbc="F F F"`
    /// or without a lattice.
    pub sim_box: SimBox,
}

impl XyzFrame {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the frame has no particles.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Positions \[m\] of the particles labelled `label`, in file order: e.g. `"M"` for the
    /// magnetic and `"N"` for the non-magnetic mobile particles of a frame that
    /// [`write_xyz`] wrote from a system, as initial positions for a builder.
    pub fn positions_of(&self, label: &str) -> Vec<DVec3> {
        self.positions
            .iter()
            .zip(&self.species)
            .filter(|(_, s)| *s == label)
            .map(|(p, _)| *p)
            .collect()
    }
}

/// Why [`read_xyz`] could not read a frame. Line numbers count from 1 at the first line
/// read (the particle count).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// Reading failed.
    #[error("reading the XYZ frame failed: {0}")]
    Io(#[from] io::Error),
    /// The input ended before the frame did.
    #[error(
        "the XYZ frame ends at line {line}, but its count line announced {expected} particles \
         (found {found}): the file is truncated"
    )]
    Truncated {
        /// The last line read (0 for empty input).
        line: usize,
        /// Particles announced.
        expected: usize,
        /// Particle lines found.
        found: usize,
    },
    /// The first line is not a particle count.
    #[error("line {line}: {text:?} is not a particle count (a non-negative integer)")]
    BadCount {
        /// The line.
        line: usize,
        /// Its text.
        text: String,
    },
    /// The comment line cannot be used.
    #[error("line {line}: {reason}")]
    BadHeader {
        /// The line.
        line: usize,
        /// What is wrong and how to fix it.
        reason: &'static str,
    },
    /// A particle line has too few or too many fields for the `Properties`.
    #[error(
        "line {line}: {found} fields where the Properties of the comment line give {expected}"
    )]
    FieldCount {
        /// The line.
        line: usize,
        /// Fields the properties need.
        expected: usize,
        /// Fields found.
        found: usize,
    },
    /// A field is not a number.
    #[error("line {line}, field {field}: {text:?} is not a number")]
    BadNumber {
        /// The line.
        line: usize,
        /// The field (1 is the first).
        field: usize,
        /// Its text.
        text: String,
    },
}

/// A column of the `Properties` key: its name, type letter and width.
struct Column {
    name: String,
    kind: u8,
    width: usize,
}

/// `key=value` pairs of an extended XYZ comment line (values may be double-quoted).
fn header_pairs(line: &str) -> Option<Vec<(String, String)>> {
    let mut out = Vec::new();
    let mut rest = line.trim();
    while !rest.is_empty() {
        let eq = rest.find('=')?;
        let key = rest[..eq].trim().to_string();
        if key.is_empty() || key.contains(char::is_whitespace) {
            return None;
        }
        let after = &rest[eq + 1..];
        let (value, tail) = if let Some(quoted) = after.strip_prefix('"') {
            let end = quoted.find('"')?;
            (&quoted[..end], &quoted[end + 1..])
        } else {
            let end = after.find(char::is_whitespace).unwrap_or(after.len());
            (&after[..end], &after[end..])
        };
        out.push((key, value.to_string()));
        rest = tail.trim_start();
    }
    Some(out)
}

fn parse_properties(spec: &str) -> Option<Vec<Column>> {
    let parts: Vec<&str> = spec.split(':').collect();
    if parts.is_empty() || !parts.len().is_multiple_of(3) {
        return None;
    }
    parts
        .chunks(3)
        .map(|c| {
            let kind = match c[1] {
                "S" | "R" | "I" | "L" => c[1].as_bytes()[0],
                _ => return None,
            };
            let width = c[2].parse().ok().filter(|w| *w > 0)?;
            Some(Column {
                name: c[0].to_string(),
                kind,
                width,
            })
        })
        .collect()
}

fn numbers(text: &str) -> Option<Vec<f64>> {
    text.split_whitespace().map(|t| t.parse().ok()).collect()
}

/// The box of a comment line: `pbc="T T F"` with a diagonal `Lattice` and an `Origin` at
/// x = y = 0 (as [`write_xyz`] writes a slab) gives the slab; `pbc="F F F"` or no lattice
/// an open box.
fn header_box(pairs: &[(String, String)], line: usize) -> Result<SimBox, ReadError> {
    let get = |k: &str| {
        pairs
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
    };
    let bad = |reason| Err(ReadError::BadHeader { line, reason });
    let pbc = get("pbc").map(|p| p.split_whitespace().collect::<Vec<_>>());
    let periodic = match pbc.as_deref() {
        None | Some(["F", "F", "F"]) => false,
        Some(["T", "T", "F"]) => true,
        _ => {
            return bad(
                "pbc must be \"T T F\" (a slab periodic in x and y) or \"F F F\" (open); \
                 other periodicities are not mrfluid boxes",
            )
        }
    };
    if !periodic {
        return Ok(SimBox::OPEN);
    }
    let Some(lattice) = get("Lattice").and_then(numbers).filter(|l| l.len() == 9) else {
        return bad("a periodic frame needs Lattice=\"lx 0 0 0 ly 0 0 0 lz\" (nine numbers)");
    };
    if [1, 2, 3, 5, 6, 7].iter().any(|&k| lattice[k] != 0.0) {
        return bad("the Lattice must be diagonal (an orthorhombic slab)");
    }
    let origin = match get("Origin").map(numbers) {
        None => vec![0.0; 3],
        Some(Some(o)) if o.len() == 3 => o,
        Some(_) => return bad("Origin must be three numbers \"x y z\""),
    };
    if origin[0] != 0.0 || origin[1] != 0.0 {
        return bad("the Origin of a slab must be at x = y = 0 (mrfluid's periodic cell)");
    }
    SimBox::slab(lattice[0], lattice[4], origin[2], origin[2] + lattice[8]).or(bad(
        "the Lattice lengths must be positive and finite (a slab needs walls: lz > 0)",
    ))
}

/// Reads one extended XYZ frame, as [`write_xyz`] writes it (and as OVITO and ASE write
/// the columns it knows): the particle count, a comment line with `Properties=` (required,
/// with a `pos:R:3` column; `species:S:1`, `radius:R:1`, `moment:R:3`, `velo:R:3`,
/// `force:R:3` are read when present, other columns are skipped), `Time=`, `Lattice=`,
/// `Origin=` and `pbc=`, then one line per particle. Numbers parse to the `f64` that was
/// written, bit for bit. Call it again on the same reader (`&mut reader`) for the next
/// frame of a trajectory.
///
/// ```
/// use mrfluid::glam::DVec3;
/// use mrfluid::io::{read_xyz, write_xyz, Frame};
/// use mrfluid::SimBox;
/// let pos = [DVec3::new(1e-6, 2e-6, 1e-6), DVec3::new(3e-6, 1e-6, 1.5e-6)];
/// let radii = [0.5e-6, 0.4e-6];
/// let m = [DVec3::new(0.0, 0.0, 1e-13)];
/// let sim_box = SimBox::slab(4e-6, 4e-6, 0.0, 2e-6)?;
/// let mut text = Vec::new();
/// write_xyz(&mut text, &Frame::new(&pos, &radii).with_moments(&m).with_box(&sim_box))?;
/// let frame = read_xyz(&text[..])?;
/// assert_eq!(frame.positions, pos);
/// assert_eq!(frame.radii.as_deref(), Some(&radii[..]));
/// assert_eq!(frame.positions_of("M"), [pos[0]]);
/// assert_eq!(frame.sim_box, sim_box);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// [`ReadError::BadCount`], [`ReadError::BadHeader`] (no `Properties`, no `pos` column, a
/// box that is not a slab), [`ReadError::FieldCount`], [`ReadError::BadNumber`] with the
/// line number; [`ReadError::Truncated`] when the input ends early; [`ReadError::Io`].
pub fn read_xyz(mut input: impl BufRead) -> Result<XyzFrame, ReadError> {
    let mut buf = String::new();
    let mut line_no = 0usize;
    let mut next_line = |buf: &mut String| -> Result<bool, ReadError> {
        buf.clear();
        let read = input.read_line(buf)?;
        if read > 0 {
            line_no += 1;
        }
        Ok(read > 0)
    };
    if !next_line(&mut buf)? {
        return Err(ReadError::Truncated {
            line: 0,
            expected: 1,
            found: 0,
        });
    }
    let n: usize = buf.trim().parse().map_err(|_| ReadError::BadCount {
        line: 1,
        text: buf.trim_end().to_string(),
    })?;
    if !next_line(&mut buf)? {
        return Err(ReadError::Truncated {
            line: 1,
            expected: n,
            found: 0,
        });
    }
    let bad_header = |reason| ReadError::BadHeader { line: 2, reason };
    let pairs = header_pairs(buf.trim_end()).ok_or(bad_header(
        "the comment line must be key=value pairs (values with spaces in double quotes)",
    ))?;
    let get = |k: &str| {
        pairs
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
    };
    let columns = get("Properties").ok_or(bad_header(
        "no Properties= key: this is not an extended XYZ frame (write it with write_xyz)",
    ))?;
    let columns = parse_properties(columns).ok_or(bad_header(
        "Properties must be name:type:width triples, type S, R, I or L, width at least 1",
    ))?;
    let find = |name: &str, kind: u8, width: usize| -> Result<Option<usize>, ReadError> {
        let mut offset = 0;
        for c in &columns {
            if c.name == name {
                return if c.kind == kind && c.width == width {
                    Ok(Some(offset))
                } else {
                    Err(bad_header(
                        "a known column has the wrong type or width (pos, moment, velo, \
                         force are R:3; radius is R:1; species is S:1)",
                    ))
                };
            }
            offset += c.width;
        }
        Ok(None)
    };
    let pos_at = find("pos", b'R', 3)?.ok_or(bad_header(
        "Properties has no pos:R:3 column: positions are needed",
    ))?;
    let species_at = find("species", b'S', 1)?;
    let radius_at = find("radius", b'R', 1)?;
    let moment_at = find("moment", b'R', 3)?;
    let velo_at = find("velo", b'R', 3)?;
    let force_at = find("force", b'R', 3)?;
    let width: usize = columns.iter().map(|c| c.width).sum();
    let time =
        match get("Time") {
            Some(t) => Some(t.parse::<f64>().map_err(|_| {
                bad_header("Time= must be a number (the simulation time in seconds)")
            })?),
            None => None,
        };
    let sim_box = header_box(&pairs, 2)?;
    let mut frame = XyzFrame {
        species: Vec::with_capacity(n),
        positions: Vec::with_capacity(n),
        radii: radius_at.map(|_| Vec::with_capacity(n)),
        moments: moment_at.map(|_| Vec::with_capacity(n)),
        velocities: velo_at.map(|_| Vec::with_capacity(n)),
        forces: force_at.map(|_| Vec::with_capacity(n)),
        time,
        sim_box,
    };
    for k in 0..n {
        if !next_line(&mut buf)? {
            return Err(ReadError::Truncated {
                line: 2 + k,
                expected: n,
                found: k,
            });
        }
        let line = 3 + k;
        let fields: Vec<&str> = buf.split_whitespace().collect();
        if fields.len() != width {
            return Err(ReadError::FieldCount {
                line,
                expected: width,
                found: fields.len(),
            });
        }
        let number = |at: usize| -> Result<f64, ReadError> {
            fields[at].parse().map_err(|_| ReadError::BadNumber {
                line,
                field: at + 1,
                text: fields[at].to_string(),
            })
        };
        let vector = |at: usize| -> Result<DVec3, ReadError> {
            Ok(DVec3::new(number(at)?, number(at + 1)?, number(at + 2)?))
        };
        frame.positions.push(vector(pos_at)?);
        frame
            .species
            .push(species_at.map_or(String::new(), |at| fields[at].to_string()));
        if let (Some(at), Some(v)) = (radius_at, frame.radii.as_mut()) {
            v.push(number(at)?);
        }
        for (at, v) in [
            (moment_at, frame.moments.as_mut()),
            (velo_at, frame.velocities.as_mut()),
            (force_at, frame.forces.as_mut()),
        ] {
            if let (Some(at), Some(v)) = (at, v) {
                v.push(vector(at)?);
            }
        }
    }
    Ok(frame)
}

/// Writes a legacy VTK polydata file (ASCII, format version 3.0; ParaView and VisIt read
/// it): the particles as `POINTS` with one vertex cell each, the time as field data
/// `TIME`, and point data `radius` \[m\], `kind` (0 magnetic, 1 non-magnetic mobile,
/// 2 fixed), `moment` [A m²], `velocity` [m/s] and `force` \[N\]. Species labels are not
/// written (VTK has no string point data in this format); use `kind`. Render with the
/// Glyph filter, sphere glyphs scaled by `radius`. One file per frame.
///
/// ```
/// use mrfluid::{glam::DVec3, io::{write_vtk, Frame}};
/// let (pos, radii) = ([DVec3::ZERO, DVec3::X], [0.5, 0.5]);
/// let mut out = Vec::new();
/// write_vtk(&mut out, &Frame::new(&pos, &radii))?;
/// let text = String::from_utf8(out)?;
/// assert!(text.contains("POINTS 2 double\n0e0 0e0 0e0\n1e0 0e0 0e0\n"));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// Any error of `out`; [`io::ErrorKind::InvalidInput`] for inconsistent frame data.
pub fn write_vtk(mut out: impl Write, frame: &Frame<'_>) -> io::Result<()> {
    frame.validate()?;
    let n = frame.len();
    writeln!(out, "# vtk DataFile Version 3.0")?;
    writeln!(out, "mrfluid particles, time {:e} s", frame.time)?;
    writeln!(out, "ASCII")?;
    writeln!(out, "DATASET POLYDATA")?;
    writeln!(out, "FIELD FieldData 1")?;
    writeln!(out, "TIME 1 1 double")?;
    writeln!(out, "{:e}", frame.time)?;
    writeln!(out, "POINTS {n} double")?;
    for p in frame.positions {
        vec3(&mut out, *p)?;
        out.write_all(b"\n")?;
    }
    writeln!(out, "VERTICES {n} {}", 2 * n)?;
    for i in 0..n {
        writeln!(out, "1 {i}")?;
    }
    writeln!(out, "POINT_DATA {n}")?;
    writeln!(out, "SCALARS radius double 1")?;
    writeln!(out, "LOOKUP_TABLE default")?;
    for r in frame.radii {
        writeln!(out, "{r:e}")?;
    }
    writeln!(out, "SCALARS kind int 1")?;
    writeln!(out, "LOOKUP_TABLE default")?;
    for i in 0..n {
        writeln!(out, "{}", frame.kind(i))?;
    }
    for (name, data) in [
        ("moment", frame.moments),
        ("velocity", frame.velocities),
        ("force", frame.forces),
    ] {
        writeln!(out, "VECTORS {name} double")?;
        for i in 0..n {
            vec3(&mut out, at(data, i))?;
            out.write_all(b"\n")?;
        }
    }
    Ok(())
}

/// A CSV writer for time series: a header of column names with units, then one row of
/// numbers per call.
///
/// ```
/// use mrfluid::io::CsvWriter;
/// let mut csv = CsvWriter::new(Vec::new(), &[("time", "s"), ("M_MRF", "A/m")])?;
/// csv.write_row(&[0.0, 1.5e5])?;
/// csv.write_row(&[1e-6, 2.5e5])?;
/// let text = String::from_utf8(csv.into_inner()).unwrap();
/// assert_eq!(text, "time [s],M_MRF [A/m]\n0e0,1.5e5\n1e-6,2.5e5\n");
/// # Ok::<(), std::io::Error>(())
/// ```
///
/// Numbers are written in Rust's shortest round-trip scientific form (`{:e}`: `1.5e5`,
/// `0e0`), so parsing a field with `str::parse::<f64>` gives the written value bit for
/// bit. For a file, [`CsvWriter::create`] opens it and names its path in every error.
#[derive(Debug)]
pub struct CsvWriter<W: Write> {
    out: W,
    columns: usize,
    /// Prefix of error messages (the file's path), if any.
    name: Option<Box<str>>,
}

/// Writes `field` as CSV: as is, or in double quotes with inner quotes doubled (RFC 4180)
/// if it holds a comma, quote or line break.
fn csv_field(out: &mut impl Write, field: &str) -> io::Result<()> {
    if field.contains([',', '"', '\n', '\r']) {
        write!(out, "\"{}\"", field.replace('"', "\"\""))
    } else {
        out.write_all(field.as_bytes())
    }
}

impl CsvWriter<BufWriter<File>> {
    /// Creates (or truncates) the file `path`, buffered, and writes `header` as with
    /// [`CsvWriter::with_header`]: one field per column, each holding its unit (e.g.
    /// `"mu0*H [T]"`). Every error of this writer, from here on, starts with the path.
    ///
    /// ```
    /// use mrfluid::io::CsvWriter;
    /// let path = std::env::temp_dir().join(format!("mrfluid_doc_csv_{}.csv", std::process::id()));
    /// let mut csv = CsvWriter::create(&path, &["mu0*H [T]", "M/M_S, Eq. 10"])?;
    /// csv.write_row(&[0.5, 0.25])?;
    /// let e = csv.write_row(&[1.0]).unwrap_err();
    /// assert!(e.to_string().starts_with(&path.display().to_string()));
    /// csv.flush()?;
    /// let text = std::fs::read_to_string(&path)?;
    /// assert_eq!(text, "mu0*H [T],\"M/M_S, Eq. 10\"\n5e-1,2.5e-1\n");
    /// std::fs::remove_file(&path)?;
    /// # Ok::<(), std::io::Error>(())
    /// ```
    ///
    /// # Errors
    /// Those of [`File::create`] and [`CsvWriter::with_header`], with the path in the
    /// message.
    pub fn create<T: AsRef<str>>(path: impl AsRef<Path>, header: &[T]) -> io::Result<Self> {
        let path = path.as_ref();
        let name: Box<str> = path.display().to_string().into();
        let annotate = |e: io::Error| io::Error::new(e.kind(), format!("{name}: {e}"));
        if header.is_empty() {
            // refuse before creating (or truncating) the file
            return Err(annotate(io::Error::new(
                io::ErrorKind::InvalidInput,
                "CSV header: at least one column",
            )));
        }
        let file = File::create(path).map_err(annotate)?;
        let mut csv = Self::with_header(BufWriter::new(file), header).map_err(annotate)?;
        csv.name = Some(name);
        Ok(csv)
    }
}

impl<W: Write> CsvWriter<W> {
    /// Writes the header `name [unit],...` for `columns` (pairs of name and unit; an empty
    /// unit writes the bare name) and returns the writer.
    ///
    /// # Errors
    /// Any error of `out`; [`io::ErrorKind::InvalidInput`] for no columns, or names or
    /// units containing commas, quotes or line breaks.
    pub fn new(mut out: W, columns: &[(&str, &str)]) -> io::Result<Self> {
        let bad = |s: &str| s.contains([',', '"', '\n', '\r']);
        if columns.is_empty() || columns.iter().any(|(n, u)| bad(n) || bad(u)) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "CSV columns: at least one, without commas, quotes or line breaks",
            ));
        }
        for (k, (name, unit)) in columns.iter().enumerate() {
            if k > 0 {
                out.write_all(b",")?;
            }
            if unit.is_empty() {
                write!(out, "{name}")?;
            } else {
                write!(out, "{name} [{unit}]")?;
            }
        }
        out.write_all(b"\n")?;
        Ok(Self {
            out,
            columns: columns.len(),
            name: None,
        })
    }

    /// Writes the header fields `header` as given (each should name its unit, e.g.
    /// `"mu0*H [T]"`, or `"M/M_S"` for a ratio), quoted like [`CsvWriter::write_record`]
    /// where needed, and returns the writer; for headers that are composed already or hold
    /// commas, which [`CsvWriter::new`] refuses.
    ///
    /// ```
    /// use mrfluid::io::CsvWriter;
    /// let mut csv = CsvWriter::with_header(Vec::new(), &["z [um]", "B_z, mean [mT]"])?;
    /// csv.write_row(&[1.0, -0.5])?;
    /// let text = String::from_utf8(csv.into_inner()).unwrap();
    /// assert_eq!(text, "z [um],\"B_z, mean [mT]\"\n1e0,-5e-1\n");
    /// # Ok::<(), std::io::Error>(())
    /// ```
    ///
    /// # Errors
    /// Any error of `out`; [`io::ErrorKind::InvalidInput`] for an empty header.
    pub fn with_header<T: AsRef<str>>(mut out: W, header: &[T]) -> io::Result<Self> {
        if header.is_empty() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "CSV header: at least one column",
            ));
        }
        for (k, f) in header.iter().enumerate() {
            if k > 0 {
                out.write_all(b",")?;
            }
            csv_field(&mut out, f.as_ref())?;
        }
        out.write_all(b"\n")?;
        Ok(Self {
            out,
            columns: header.len(),
            name: None,
        })
    }

    /// `e` with the writer's name (the file's path) in front of its message, if it has one.
    fn annotate(&self, e: io::Error) -> io::Error {
        match &self.name {
            Some(name) => io::Error::new(e.kind(), format!("{name}: {e}")),
            None => e,
        }
    }

    /// Writes one row; `values` has one number per column.
    ///
    /// # Errors
    /// Any error of the output; [`io::ErrorKind::InvalidInput`] for a wrong count.
    pub fn write_row(&mut self, values: &[f64]) -> io::Result<()> {
        self.write_numbers(values).map_err(|e| self.annotate(e))
    }

    fn write_numbers(&mut self, values: &[f64]) -> io::Result<()> {
        if values.len() != self.columns {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "CSV row: one value per column",
            ));
        }
        for (k, v) in values.iter().enumerate() {
            if k > 0 {
                self.out.write_all(b",")?;
            }
            write!(self.out, "{v:e}")?;
        }
        self.out.write_all(b"\n")
    }

    /// Writes one row of text fields (labels beside numbers, e.g. a method's name), one
    /// per column; a field holding a comma, quote or line break is quoted as in RFC 4180
    /// (in double quotes, inner quotes doubled). Format numbers with `{:e}` to match
    /// [`CsvWriter::write_row`].
    ///
    /// ```
    /// use mrfluid::io::CsvWriter;
    /// let mut csv = CsvWriter::new(Vec::new(), &[("method", ""), ("time", "s")])?;
    /// csv.write_record(&["fmm, 1e-6", &format!("{:e}", 0.25)])?;
    /// let text = String::from_utf8(csv.into_inner()).unwrap();
    /// assert_eq!(text, "method,time [s]\n\"fmm, 1e-6\",2.5e-1\n");
    /// # Ok::<(), std::io::Error>(())
    /// ```
    ///
    /// # Errors
    /// Any error of the output; [`io::ErrorKind::InvalidInput`] for a wrong count.
    pub fn write_record<T: AsRef<str>>(&mut self, fields: &[T]) -> io::Result<()> {
        self.write_fields(fields).map_err(|e| self.annotate(e))
    }

    fn write_fields<T: AsRef<str>>(&mut self, fields: &[T]) -> io::Result<()> {
        if fields.len() != self.columns {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "CSV row: one field per column",
            ));
        }
        for (k, f) in fields.iter().enumerate() {
            if k > 0 {
                self.out.write_all(b",")?;
            }
            csv_field(&mut self.out, f.as_ref())?;
        }
        self.out.write_all(b"\n")
    }

    /// Flushes the output; call it before dropping a file writer to see write errors
    /// (dropping a [`BufWriter`] flushes too, but ignores them).
    ///
    /// # Errors
    /// Any error of the output.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush().map_err(|e| self.annotate(e))
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}
