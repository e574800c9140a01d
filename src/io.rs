//! Output: extended XYZ frames (OVITO, ASE), legacy VTK polydata (ParaView, VisIt) and CSV
//! time series.
//!
//! The writers take any [`std::io::Write`] (wrap files in a [`std::io::BufWriter`]) and a
//! [`Frame`] of borrowed slices, so writing allocates nothing per particle. Numbers are
//! written in Rust's shortest round-trip form (`1.5e-6`): reading a file back gives the
//! same `f64` values bit for bit. Lengths are in \[m\], moments in [A m²], velocities in
//! [m/s], forces in \[N\], time in \[s\]. Errors are [`std::io::Error`]s; inconsistent
//! input (slice lengths, labels with white space) is [`std::io::ErrorKind::InvalidInput`].

use std::fs::File;
use std::io::{self, BufWriter, Write};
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
