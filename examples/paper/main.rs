//! Reproduces the results of the paper *Magnetization models for particle-based simulations
//! of magnetorheological fluids* into an output directory, one stage per figure or table.
//!
//! ```text
//! cargo run --release --example paper                 # default sample sizes
//! cargo run --release --example paper -- --quick      # every stage on small samples (CI)
//! cargo run --release --example paper -- --full       # the paper's sample sizes
//! cargo run --release --example paper -- --only fig1 --out /tmp/res
//! ```
//! The suspension stages start from the DEM-relaxed structure (`--structure relaxed`, the
//! default: the paper's curves are DEM results in the field) or from the random hard-sphere
//! fluid as generated (`--structure random`); see [`Structure`].
//!
//! Stages: `fig1`, `table1`, `fig2` ... `fig8` (the paper's figures), `inverse` (Sec. 6),
//! `carlson` (against Carlson 2005's B-H fit), `gap` (soft against rigid contacts, against
//! Carlson) and `contact` (exact two-sphere multipoles);
//! `docs/validation.md` discusses their results. Run with `--help` for all flags. Each stage prints a progress line, writes its CSV and
//! SVG files into the output directory (`out/` by default) and contributes rows to the
//! summary table printed at the end (and written to `summary.md`).
//!
//! # Adding a stage
//! Write `pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>>` (in its
//! own file `examples/paper/NAME.rs`, declared with `mod NAME;`), and add one line to
//! [`STAGES`]. Take sample sizes from [`Config::pick`], file paths from [`Output::path`],
//! and report numbers with [`Output::row`].

use std::error::Error;
use std::ffi::OsString;
use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use mrfluid::MagneticBoundary;

#[path = "../support/cputime.rs"]
pub mod cputime;
#[path = "../support/plot.rs"]
pub mod plot;
#[path = "../support/progress.rs"]
pub mod progress;

pub mod carlson;
pub mod contact;
pub mod disc;
pub mod fig1;
pub mod fig2;
pub mod fig3;
pub mod fig4;
pub mod fig5;
pub mod fig6;
pub mod fig7;
pub mod fig8;
pub mod gap;
pub mod inverse;
pub mod structure;
pub mod suspension;
pub mod table1;

/// A stage's entry point.
pub type StageFn = fn(&Config, &mut Output) -> Result<(), Box<dyn Error>>;

/// One result of the paper.
pub struct Stage {
    /// Short name, used by `--only` and in the summary (e.g. `"fig1"`).
    pub name: &'static str,
    /// What it computes, one line.
    pub about: &'static str,
    /// The computation.
    pub run: StageFn,
}

/// All stages, in the order they run. Adding a stage is one line here.
pub const STAGES: &[Stage] = &[
    Stage {
        name: "fig1",
        about: "magnetization laws M(H_in) (Eqs. 12-14) and isolated spheres M(H_ext) (Eq. 10)",
        run: fig1::run,
    },
    Stage {
        name: "table1",
        about: "MRF moment of a disc sample: far-field fit (Eq. 21) vs sum of moments (Eq. 24)",
        run: table1::run,
    },
    Stage {
        name: "fig2",
        about: "field of the MRF at y = 0, averaged over x, vs measuring position z0 (Eq. 18)",
        run: fig2::run,
    },
    Stage {
        name: "fig3",
        about: "far field |B - B_applied| of the MRF on its axis, log-log, with c/z^3 (Eq. 19)",
        run: fig3::run,
    },
    Stage {
        name: "fig4",
        about: "scaled magnetization (Eq. 27) of the MRF at phi = 0.35 vs a single sphere",
        run: fig4::run,
    },
    Stage {
        name: "fig5",
        about: "magnetization curves M_MRF(H) (Eq. 25) for phi = 0.05 ... 0.35",
        run: fig5::run,
    },
    Stage {
        name: "fig6",
        about: "relative differential permeability mu_r,dif(H) (Eq. 28) for phi = 0.05 ... 0.35",
        run: fig6::run,
    },
    Stage {
        name: "fig7",
        about: "chi_MRF vs phi (Eq. 29): linear fit, Maxwell-Garnett, Bruggeman",
        run: fig7::run,
    },
    Stage {
        name: "fig8",
        about: "chi_MRF vs material susceptibility chi_mat for several phi",
        run: fig8::run,
    },
    Stage {
        name: "inverse",
        about: "inverse problem: chi_mat from a measured chi_MRF (fit over seeds)",
        run: inverse::run,
    },
    Stage {
        name: "carlson",
        about: "simulated curves vs Carlson (2005)'s empirical B-H fit at phi = 0.22, 0.32, 0.40",
        run: carlson::run,
    },
    Stage {
        name: "gap",
        about: "intrinsic chi_eff(phi), soft vs rigid contacts, against Carlson (2005)",
        run: gap::run,
    },
    Stage {
        name: "contact",
        about: "touching pair: exact multipole moment enhancement vs point dipoles",
        run: contact::run,
    },
];

/// How much work each stage does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Small samples; the whole run takes well under two minutes (CI).
    Quick,
    /// Sample sizes that give the paper's curves with visible but small noise.
    Default,
    /// The paper's sample sizes.
    Full,
}

/// The particle configurations that the suspension stages start from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Structure {
    /// Random, non-overlapping placement at the target volume fraction (a hard-sphere
    /// fluid, [`structure`]): the structure of the fluid *before* the field acts.
    Random,
    /// The random placement relaxed by `steps` steps of an overdamped DEM run in the
    /// applied field (chains and columns form along it); see
    /// [`structure::relaxed_sample`]. The paper's curves (Sec. 5) are "DEM-simulation
    /// results", so this is the default; the mode sets `steps` (quick / default / full:
    /// [`structure::RELAX_STEPS`]).
    Relaxed {
        /// DEM steps of the recommended time step.
        steps: usize,
    },
}

impl Structure {
    /// The relaxed structure with the number of DEM steps of `mode`.
    pub fn relaxed_for(mode: Mode) -> Self {
        let [quick, default, full] = structure::RELAX_STEPS;
        Structure::Relaxed {
            steps: mode.pick(quick, default, full),
        }
    }
}

impl Mode {
    /// The value for this mode: `quick`, `default` or `full`.
    pub fn pick<T>(self, quick: T, default: T, full: T) -> T {
        match self {
            Mode::Quick => quick,
            Mode::Default => default,
            Mode::Full => full,
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Mode::Quick => "quick",
            Mode::Default => "default",
            Mode::Full => "full",
        })
    }
}

impl fmt::Display for Structure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Structure::Random => f.write_str("random"),
            Structure::Relaxed { steps } => match suspension::contacts() {
                structure::Contacts::Soft => write!(f, "relaxed ({steps} DEM steps)"),
                structure::Contacts::Rigid => write!(
                    f,
                    "relaxed (rigid contacts, the time of {steps} soft DEM steps)"
                ),
            },
        }
    }
}

/// Settings every stage sees.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Sample sizes.
    pub mode: Mode,
    /// Starting configurations of the suspension stages.
    pub structure: Structure,
    /// Output directory.
    pub out_dir: PathBuf,
    /// Magnetic boundary of the suspension stages (Figs. 4-8, inverse fit, Carlson).
    pub boundary: MagneticBoundary,
    /// Contacts of the DEM relaxations (`--contacts soft|rigid`, default soft).
    pub contacts: structure::Contacts,
    /// Overlap tolerance of rigid relaxations, a fraction of the radius
    /// (`--rigid-tolerance`, default [`structure::RIGID_TOLERANCE`]).
    pub rigid_tolerance: f64,
    /// Gap cut-off in radii of the near-contact correction in the suspension stages'
    /// magnetic solves (`--near-contact GC`; `None`, the default: point dipoles). See
    /// [`suspension::set_near_contact`].
    pub near_contact: Option<f64>,
}

impl Config {
    /// The value for the current mode, e.g. `cfg.pick(200, 2_000, 20_000)` particles.
    pub fn pick<T>(&self, quick: T, default: T, full: T) -> T {
        self.mode.pick(quick, default, full)
    }
}

/// One line of the summary table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The stage that produced it.
    pub stage: &'static str,
    /// What was measured.
    pub quantity: String,
    /// The computed value(s), with units.
    pub value: String,
    /// The paper's or REFERENCE.md's value, or `""`.
    pub reference: String,
}

/// What a stage produces: files in the output directory and summary rows.
#[derive(Debug)]
pub struct Output {
    stage: &'static str,
    dir: PathBuf,
    files: Vec<PathBuf>,
    rows: Vec<Row>,
}

impl Output {
    fn new(stage: &'static str, dir: &Path) -> Self {
        Self {
            stage,
            dir: dir.to_path_buf(),
            files: Vec::new(),
            rows: Vec::new(),
        }
    }

    /// The path of the output file `name` (e.g. `"fig1_magnetization_laws.csv"`); the file
    /// is listed in the stage's progress line.
    pub fn path(&mut self, name: &str) -> PathBuf {
        let path = self.dir.join(name);
        self.files.push(path.clone());
        path
    }

    /// Adds a row to the summary table: what, the computed value, and the value to compare
    /// with (or `""`).
    pub fn row(
        &mut self,
        quantity: impl Into<String>,
        value: impl Into<String>,
        reference: impl Into<String>,
    ) {
        self.rows.push(Row {
            stage: self.stage,
            quantity: quantity.into(),
            value: value.into(),
            reference: reference.into(),
        });
    }

    /// The rows added so far.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The files announced so far.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

/// A parsed command line.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Print the usage text.
    Help,
    /// Run the selected stages.
    Run(Options),
}

/// What to run and how.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Settings passed to the stages.
    pub config: Config,
    /// Names of the stages to run (`--only`), all of them when `None`.
    pub only: Option<Vec<String>>,
}

/// A command-line error (exit code 2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsageError(pub String);

impl fmt::Display for UsageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl Error for UsageError {}

/// The `--help` text.
pub fn usage() -> String {
    let [quick, default, full] = structure::RELAX_STEPS;
    let mut s = format!(
        "Reproduces the paper's figures and tables (CSV + SVG) into an output directory.\n\n\
         Usage: cargo run --release --example paper -- [OPTIONS]\n\n\
         Options:\n  \
           --quick                    every stage on small samples (CI; < 2 min in all)\n  \
           --full                     the paper's sample sizes (slow)\n                             \
           (neither: default sample sizes)\n  \
           --structure relaxed|random starting configurations of the suspension stages\n                             \
           relaxed (default): a random sample relaxed by an overdamped\n                             \
           DEM run in 0.42 T (dipole + Hertz + Stokes), so chains form\n                             \
           along the field; the paper's curves are DEM results (Sec. 5).\n                             \
           DEM steps: {quick} quick / {default} default / {full} full.\n                             \
           random: the hard-sphere fluid as generated (no field history)\n  \
           --boundary open|slab|poles magnetic boundary of the suspension stages (Figs. 4-8,\n                             \
           inverse fit, Carlson): open (default, the paper's finite cube),\n                             \
           slab (the cube as a cell of a periodic layer, non-magnetic walls)\n                             \
           or poles (the same between ideal iron poles, the clutch)\n  \
           --contacts soft|rigid      contacts of the DEM relaxations: soft (default, Hertz\n                             \
           softened to Y = 30 MPa, overlaps of 0.2-0.3 R) or rigid\n                             \
           (overlaps projected below 1e-3 R, same physical time)\n  \
           --rigid-tolerance TOL      overlap tolerance of rigid contacts, a fraction of\n                             \
           the radius (default 1e-3; 0 < TOL < 0.1)\n  \
           --near-contact GC          solve the suspension stages' moments with the\n                             \
           near-contact correction (mrfluid::near_contact; exact two-\n                             \
           sphere coupling for gaps below GC/2 radii, blended out by GC;\n                             \
           e.g. 1); chi_mat is then capped at 20 (Fig. 8, inverse fit).\n                             \
           Relaxations stay point-dipole. Default: point dipoles\n  \
           --out DIR                  output directory (default: out)\n  \
           --only NAME[,NAME...]      run only these stages\n  \
           -h, --help                 this text\n\nStages:\n"
    );
    for stage in STAGES {
        s.push_str(&format!("  {:<8} {}\n", stage.name, stage.about));
    }
    s
}

/// Parses the arguments after the program name.
///
/// # Errors
/// [`UsageError`] for an unknown flag, a missing or invalid value, conflicting modes, an
/// unknown stage name, or an argument that is not valid UTF-8.
pub fn parse_args<I, A>(args: I) -> Result<Command, UsageError>
where
    I: IntoIterator<Item = A>,
    A: Into<OsString>,
{
    let mut mode = None;
    let mut relaxed = true;
    let mut boundary = MagneticBoundary::Open;
    let mut contact_scheme = structure::Contacts::Soft;
    let mut rigid_tolerance = structure::RIGID_TOLERANCE;
    let mut near_contact = None;
    let mut out_dir = PathBuf::from("out");
    let mut only = None;
    let mut args = args.into_iter().map(Into::into);
    while let Some(raw) = args.next() {
        let arg = raw
            .to_str()
            .ok_or_else(|| UsageError(format!("argument {raw:?} is not valid UTF-8")))?
            .to_string();
        // Accept both `--flag value` and `--flag=value`.
        let (flag, inline) = match arg.split_once('=') {
            Some((f, v)) if f.starts_with("--") => (f.to_string(), Some(v.to_string())),
            _ => (arg.clone(), None),
        };
        let mut value = |name: &str| -> Result<OsString, UsageError> {
            match inline.clone() {
                Some(v) => Ok(v.into()),
                None => args
                    .next()
                    .ok_or_else(|| UsageError(format!("{name} needs a value"))),
            }
        };
        let set_mode = |mode: &mut Option<Mode>, m: Mode| match *mode {
            Some(old) if old != m => {
                Err(UsageError(format!("--{old} and --{m} exclude each other")))
            }
            _ => {
                *mode = Some(m);
                Ok(())
            }
        };
        match flag.as_str() {
            "-h" | "--help" => return Ok(Command::Help),
            "--quick" | "--full" if inline.is_some() => {
                return Err(UsageError(format!("{flag} takes no value")))
            }
            "--quick" => set_mode(&mut mode, Mode::Quick)?,
            "--full" => set_mode(&mut mode, Mode::Full)?,
            "--structure" => {
                let v = value("--structure")?;
                relaxed = match v.to_str() {
                    Some("random") => false,
                    Some("relaxed") => true,
                    _ => {
                        return Err(UsageError(format!(
                            "--structure must be 'random' or 'relaxed', got {v:?}"
                        )))
                    }
                };
            }
            "--boundary" => {
                let v = value("--boundary")?;
                boundary = match v.to_str() {
                    Some("open") => MagneticBoundary::Open,
                    Some("slab") => MagneticBoundary::Slab,
                    Some("poles") => MagneticBoundary::Poles,
                    _ => {
                        return Err(UsageError(format!(
                            "--boundary must be 'open', 'slab' or 'poles', got {v:?}"
                        )))
                    }
                };
            }
            "--contacts" => {
                let v = value("--contacts")?;
                contact_scheme = match v.to_str() {
                    Some("soft") => structure::Contacts::Soft,
                    Some("rigid") => structure::Contacts::Rigid,
                    _ => {
                        return Err(UsageError(format!(
                            "--contacts must be 'soft' or 'rigid', got {v:?}"
                        )))
                    }
                };
            }
            "--rigid-tolerance" => {
                let v = value("--rigid-tolerance")?;
                rigid_tolerance = match v.to_str().and_then(|t| t.parse::<f64>().ok()) {
                    Some(t) if t > 0.0 && t < 0.1 => t,
                    _ => {
                        return Err(UsageError(format!(
                            "--rigid-tolerance must be a number between 0 and 0.1 (a fraction \
                             of the radius, e.g. 1e-4), got {v:?}"
                        )))
                    }
                };
            }
            "--near-contact" => {
                let v = value("--near-contact")?;
                let gc = v.to_str().and_then(|t| t.parse::<f64>().ok());
                match gc.map(mrfluid::near_contact::NearContact::new) {
                    Some(Ok(_)) => near_contact = gc,
                    Some(Err(e)) => {
                        return Err(UsageError(format!("--near-contact {v:?}: {e}")));
                    }
                    None => {
                        return Err(UsageError(format!(
                            "--near-contact needs a gap cut-off in radii (a number, e.g. 1), \
                             got {v:?}"
                        )))
                    }
                }
            }
            "--out" => {
                let v = value("--out")?;
                if v.is_empty() {
                    return Err(UsageError("--out needs a non-empty directory".into()));
                }
                out_dir = PathBuf::from(v);
            }
            "--only" => {
                let v = value("--only")?;
                let list = v
                    .to_str()
                    .ok_or_else(|| UsageError(format!("--only {v:?} is not valid UTF-8")))?;
                let mut names = Vec::new();
                for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
                    if !STAGES.iter().any(|s| s.name == name) {
                        let known: Vec<&str> = STAGES.iter().map(|s| s.name).collect();
                        return Err(UsageError(format!(
                            "unknown stage '{name}' (stages: {})",
                            known.join(", ")
                        )));
                    }
                    names.push(name.to_string());
                }
                if names.is_empty() {
                    return Err(UsageError("--only needs at least one stage name".into()));
                }
                only = Some(names);
            }
            other => {
                return Err(UsageError(format!(
                    "unknown argument '{other}' (see --help)"
                )))
            }
        }
    }
    let mode = mode.unwrap_or(Mode::Default);
    Ok(Command::Run(Options {
        config: Config {
            mode,
            structure: if relaxed {
                Structure::relaxed_for(mode)
            } else {
                Structure::Random
            },
            out_dir,
            boundary,
            contacts: contact_scheme,
            rigid_tolerance,
            near_contact,
        },
        only,
    }))
}

/// What a run produced.
#[derive(Debug, Default)]
pub struct Summary {
    /// All stages' rows, in stage order.
    pub rows: Vec<Row>,
    /// `(stage, error message)` of the stages that failed.
    pub failures: Vec<(&'static str, String)>,
}

/// Runs the selected stages, printing progress, then the summary table; writes
/// `summary.md` into the output directory. A failing stage is reported and the others
/// still run.
///
/// # Errors
/// When the output directory cannot be created or the summary cannot be written.
pub fn run(opts: &Options) -> Result<Summary, Box<dyn Error>> {
    let cfg = &opts.config;
    suspension::set_boundary(cfg.boundary);
    suspension::set_contacts(cfg.contacts);
    suspension::set_rigid_tolerance(cfg.rigid_tolerance);
    suspension::set_near_contact(cfg.near_contact);
    println!(
        "magnetic boundary of the suspension stages: {} (Table 1 and Figs. 2-3: open), moments \
         of {}; DEM relaxations with {}{}",
        cfg.boundary,
        suspension::coupling_text(),
        cfg.contacts,
        match cfg.contacts {
            structure::Contacts::Rigid => format!(" (tolerance {:.0e} R)", cfg.rigid_tolerance),
            structure::Contacts::Soft => String::new(),
        }
    );
    std::fs::create_dir_all(&cfg.out_dir).map_err(|e| {
        format!(
            "cannot create the output directory {}: {e}",
            cfg.out_dir.display()
        )
    })?;
    let selected: Vec<&Stage> = STAGES
        .iter()
        .filter(|s| {
            opts.only
                .as_ref()
                .is_none_or(|o| o.iter().any(|n| n == s.name))
        })
        .collect();
    println!(
        "mrfluid paper reproduction: mode {}, structure {}, output {}",
        cfg.mode,
        cfg.structure,
        cfg.out_dir.display()
    );
    let sweep = suspension::SweepParams::for_config(cfg, &suspension::PHIS);
    let disc = disc::DiscParams::for_config(cfg);
    println!(
        "sizes: cube samples of N = {} spheres ({} fields per curve, {} seeds for Fig. 7 and \
         the inverse fit); disc of radius {:.0} um at phi = {:.2}",
        sweep.n,
        sweep.fields.len(),
        suspension::seed_count(cfg),
        disc.disc_radius * 1e6,
        disc.phi
    );
    let start = Instant::now();
    let mut summary = Summary::default();
    for (i, stage) in selected.iter().enumerate() {
        println!(
            "[{}/{}] {}: {}",
            i + 1,
            selected.len(),
            stage.name,
            stage.about
        );
        let t = Instant::now();
        let cpu = cputime::cpu_seconds();
        let mut out = Output::new(stage.name, &cfg.out_dir);
        let result = (stage.run)(cfg, &mut out);
        let secs = t.elapsed().as_secs_f64();
        let cpu = cputime::cpu_seconds() - cpu;
        match result {
            Ok(()) => {
                let files: Vec<String> =
                    out.files.iter().map(|p| p.display().to_string()).collect();
                println!(
                    "      done in {secs:.2} s (CPU {cpu:.1} s, all threads); wrote {}",
                    files.join(", ")
                );
            }
            Err(e) => {
                println!("      FAILED after {secs:.2} s: {e}");
                summary.failures.push((stage.name, e.to_string()));
            }
        }
        summary.rows.append(&mut out.rows);
    }
    // Every relaxed-structure result carries the contact overlaps of its samples: one line
    // for all of them (each sample's own is on its progress line).
    for scheme in [structure::Contacts::Soft, structure::Contacts::Rigid] {
        let seen = suspension::relaxed_overlaps(scheme);
        if seen.is_empty() {
            continue;
        }
        let range = |f: fn(&(f64, f64)) -> f64| {
            let lo = seen.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = seen.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            format!("{lo:.1e} to {hi:.1e}")
        };
        summary.rows.push(Row {
            stage: "relax",
            quantity: format!(
                "largest / mean contact overlap of the {} relaxed samples ({}, {} boundary)",
                seen.len(),
                scheme,
                cfg.boundary
            ),
            value: format!("{} / {} R", range(|o| o.0), range(|o| o.1)),
            reference: format!(
                "rigid contacts (--contacts rigid): below {:.0e} R",
                cfg.rigid_tolerance
            ),
        });
    }
    if cfg.near_contact.is_some() {
        summary.rows.push(Row {
            stage: "solve",
            quantity: format!(
                "moments of the suspension stages ({} boundary)",
                cfg.boundary
            ),
            value: suspension::coupling_text(),
            reference: "mrfluid::near_contact; relaxations point-dipole; linear tensor at every \
                        field (an upper estimate of the contact coupling near saturation)"
                .into(),
        });
    }
    let table = summary_table(&summary.rows);
    println!(
        "\nSummary ({:.1} s in all)\n{table}",
        start.elapsed().as_secs_f64()
    );
    for (name, e) in &summary.failures {
        println!("stage {name} FAILED: {e}");
    }
    let md = summary_markdown(&summary);
    let path = cfg.out_dir.join("summary.md");
    std::fs::write(&path, md).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(summary)
}

const HEADINGS: [&str; 4] = ["stage", "quantity", "value", "reference"];

fn cells(r: &Row) -> [&str; 4] {
    [r.stage, &r.quantity, &r.value, &r.reference]
}

/// The rows as an aligned plain-text table.
pub fn summary_table(rows: &[Row]) -> String {
    let mut width = HEADINGS.map(|h| h.chars().count());
    for r in rows {
        for (w, c) in width.iter_mut().zip(cells(r)) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |c: [&str; 4]| {
        let padded: Vec<String> = c
            .iter()
            .zip(width)
            .map(|(s, w)| format!("{s}{}", " ".repeat(w - s.chars().count())))
            .collect();
        padded.join("  ").trim_end().to_string()
    };
    let mut s = line(HEADINGS);
    s.push('\n');
    s.push_str(&line(
        width.map(|w| "-".repeat(w)).each_ref().map(String::as_str),
    ));
    for r in rows {
        s.push('\n');
        s.push_str(&line(cells(r)));
    }
    s
}

/// The summary as a Markdown table.
fn summary_markdown(summary: &Summary) -> String {
    let mut s =
        String::from("# Summary\n\n| stage | quantity | value | reference |\n|---|---|---|---|\n");
    for r in &summary.rows {
        let c = cells(r).map(|c| c.replace('|', "\\|"));
        s.push_str(&format!("| {} | {} | {} | {} |\n", c[0], c[1], c[2], c[3]));
    }
    for (name, e) in &summary.failures {
        s.push_str(&format!("\nStage {name} FAILED: {e}\n"));
    }
    s
}

fn main() -> ExitCode {
    match parse_args(std::env::args_os().skip(1)) {
        Err(e) => {
            eprintln!("paper: {e}");
            eprintln!("Run with --help for the list of options.");
            ExitCode::from(2)
        }
        Ok(Command::Help) => {
            print!("{}", usage());
            ExitCode::SUCCESS
        }
        Ok(Command::Run(opts)) => match run(&opts) {
            Ok(summary) if summary.failures.is_empty() => ExitCode::SUCCESS,
            Ok(summary) => {
                eprintln!("paper: {} stage(s) failed", summary.failures.len());
                ExitCode::FAILURE
            }
            Err(e) => {
                eprintln!("paper: {e}");
                ExitCode::FAILURE
            }
        },
    }
}
