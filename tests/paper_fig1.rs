//! The `paper` example: its command line, the Fig. 1 stage (paper Sec. 3.2.3, Eqs. 10,
//! 12-14) and the plot helpers shared by all examples (the CSV writer is
//! `mrfluid::io::CsvWriter`, tested in `tests/io.rs`).
//!
//! The example's sources are compiled into this test, so the stage runs in-process on a
//! temporary output directory.

#[allow(dead_code)]
#[path = "../examples/paper/main.rs"]
mod paper;

use std::path::PathBuf;

use paper::plot::{
    pow10_label, tick_label, Axis, Legend, LineStyle, Marker, Plot, PlotError, Series,
};
use paper::{parse_args, Command, Mode, Options, Structure};

const MU0_MS: f64 = 1.709;
const CHI: f64 = 5.7;

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("mrfluid_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn run_opts(args: &[&str]) -> Options {
    match parse_args(args.iter().copied()) {
        Ok(Command::Run(o)) => o,
        other => panic!("{args:?} should parse to a run, got {other:?}"),
    }
}

fn usage_error(args: &[&str]) -> String {
    match parse_args(args.iter().copied()) {
        Err(e) => e.to_string(),
        Ok(c) => panic!("{args:?} should be rejected, parsed to {c:?}"),
    }
}

#[test]
fn cli_defaults_and_flags() {
    let o = run_opts(&[]);
    assert_eq!(o.config.mode, Mode::Default);
    // The DEM-relaxed structure is the default, with the mode's number of steps.
    let [quick, default, full] = paper::structure::RELAX_STEPS;
    assert_eq!(o.config.structure, Structure::Relaxed { steps: default });
    assert!(quick < default && default < full);
    assert_eq!(
        run_opts(&["--quick"]).config.structure,
        Structure::Relaxed { steps: quick }
    );
    assert_eq!(o.config.out_dir, PathBuf::from("out"));
    assert_eq!(o.only, None);

    let o = run_opts(&[
        "--quick",
        "--structure",
        "random",
        "--out=/tmp/x",
        "--only",
        "fig1",
    ]);
    assert_eq!(o.config.mode, Mode::Quick);
    assert_eq!(o.config.structure, Structure::Random);
    assert_eq!(o.config.out_dir, PathBuf::from("/tmp/x"));
    assert_eq!(o.only, Some(vec!["fig1".to_string()]));

    let o = run_opts(&["--full", "--full", "--structure=relaxed", "--out", "res"]);
    assert_eq!(o.config.mode, Mode::Full);
    assert_eq!(o.config.structure, Structure::Relaxed { steps: full });
    assert_eq!(o.config.out_dir, PathBuf::from("res"));
    assert_eq!(o.config.pick(1, 2, 3), 3);

    assert_eq!(parse_args(["--quick", "--help"]), Ok(Command::Help));
    assert_eq!(parse_args(["-h"]), Ok(Command::Help));
    // The help text lists every stage.
    assert!(paper::usage().contains("fig1"));
}

#[test]
fn cli_rejects_bad_input_with_a_message() {
    assert!(usage_error(&["--fast"]).contains("--fast"));
    assert!(usage_error(&["quick"]).contains("quick"));
    assert!(usage_error(&["--quick", "--full"]).contains("exclude"));
    assert!(usage_error(&["--structure"]).contains("needs a value"));
    assert!(usage_error(&["--structure", "lattice"]).contains("random"));
    assert!(usage_error(&["--out"]).contains("needs a value"));
    assert!(usage_error(&["--out="]).contains("non-empty"));
    assert!(usage_error(&["--quick=yes"]).contains("takes no value"));
    let e = usage_error(&["--only", "fig1,fig99"]);
    assert!(e.contains("fig99") && e.contains("fig1"), "{e}");
    assert!(usage_error(&["--only", ","]).contains("at least one"));
}

/// Independent closed forms of the laws, written from the paper's equations:
/// `mu0 M [T]` for the inner field `mu0 H_in [T]`.
fn law_closed_form(k: usize, b_in: f64) -> f64 {
    let x = CHI * b_in / MU0_MS;
    match k {
        0 => MU0_MS * x.tanh(),                                   // Eq. 12
        1 => MU0_MS * (1.0 / (3.0 * x).tanh() - 1.0 / (3.0 * x)), // Eq. 13
        _ => MU0_MS * x / (1.0 + x),                              // Eq. 14
    }
}

#[test]
fn fig1_stage_writes_curves_plot_and_summary() {
    let tmp = TempDir::new("paper_fig1");
    let out = tmp.0.to_str().expect("utf-8 temp path");
    let opts = run_opts(&["--quick", "--only", "fig1", "--out", out]);
    let summary = paper::run(&opts).expect("run");
    assert!(summary.failures.is_empty(), "{:?}", summary.failures);
    assert_eq!(summary.rows.len(), 3);
    assert!(summary.rows.iter().all(|r| r.stage == "fig1"));

    // CSV: header with units, then 401 rows of 7 numbers.
    let text = std::fs::read_to_string(tmp.0.join("fig1_magnetization_laws.csv")).expect("csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(header.len(), 7);
    assert!(header.iter().all(|h| h.ends_with("[T]")), "{header:?}");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), 401);
    assert!(rows.iter().all(|r| r.len() == 7));
    assert_eq!(
        rows[0],
        vec![0.0; 7],
        "all laws are exactly zero at zero field"
    );
    assert!((rows[400][0] - 2.0).abs() < 1e-15);

    for (i, r) in rows.iter().enumerate().skip(1) {
        let b = r[0];
        for k in 0..3 {
            let (law, sphere) = (r[1 + k], r[4 + k]);
            // The law columns are the laws themselves. Tolerance 1e-12 T: the closed
            // forms are accurate to a few ulps, except Langevin's coth(z) - 1/z, which
            // cancels to an absolute error ~ eps Ms / z <= 3e-14 T for z = 3x >= 0.017
            // (the smallest argument met here, the sphere's inner field at 5 mT).
            let want = law_closed_form(k, b);
            assert!(
                (law - want).abs() < 1e-12,
                "law {k} at {b} T: {law} vs {want}"
            );
            // The sphere columns solve Eq. 10, M = F(H_ext + alpha M) with alpha = -1/3:
            // the residual is at the root-finder's accuracy (~1e-15 relative); 1e-12 T.
            let residual = sphere - law_closed_form(k, b - sphere / 3.0);
            assert!(
                residual.abs() < 1e-12,
                "sphere {k} at {b} T: residual {residual}"
            );
            // Invariants: a sphere's inner field is below the applied one, so its M is
            // below the law's at the same H; nothing exceeds saturation; curves increase.
            assert!(sphere < law && law <= MU0_MS, "row {i}, law {k}");
            assert!(law > rows[i - 1][1 + k] && sphere > rows[i - 1][4 + k]);
        }
        // Froehlich-Kennelly sphere in closed form (docs/reference.md section 1): the smaller
        // root of (chi N) m^2 - (1 + chi h + chi N) m + chi h = 0, N = 1/3, h = H/Ms, written
        // in the cancellation-free form 2c / (b + sqrt(b^2 - 4ac)). Tolerance 1e-12 T.
        let h = b / MU0_MS;
        let (qa, qb, qc) = (CHI / 3.0, 1.0 + CHI * h + CHI / 3.0, CHI * h);
        let m = 2.0 * qc / (qb + (qb * qb - 4.0 * qa * qc).sqrt());
        assert!((r[6] - MU0_MS * m).abs() < 1e-12, "FK sphere at {b} T");
    }

    // docs/reference.md section 1, M/Ms at 0.14 / 0.42 / 1.4 T applied, given to 6 decimals:
    // tolerance 1e-6 (the rounding of the table, plus margin).
    let reference = [
        [0.160531, 0.469293, 0.992391],
        [0.160143, 0.458111, 0.888211],
        [0.151664, 0.394444, 0.763015],
    ];
    for (j, (row, b)) in [(28, 0.14), (84, 0.42), (280, 1.4)].into_iter().enumerate() {
        assert_eq!(rows[row][0], b, "the grid holds {b} T exactly");
        for k in 0..3 {
            let got = rows[row][4 + k] / MU0_MS;
            assert!(
                (got - reference[k][j]).abs() < 1e-6,
                "law {k} at {b} T: {got}"
            );
        }
    }
    // The summary rows carry the same numbers.
    assert!(summary.rows[0]
        .value
        .starts_with("0.160531 / 0.469293 / 0.992391"));

    // SVG: a complete document with the title, axis labels, every legend entry and the
    // tick labels of the fixed 0..2 T axis.
    let svg = std::fs::read_to_string(tmp.0.join("fig1_magnetization_laws.svg")).expect("svg");
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    for needle in [
        "Fig. 1",
        "μ₀M [T]",
        "μ₀H [T]",
        "\n0.0\n",
        "\n1.5\n",
        "\n2.0\n",
    ] {
        assert!(svg.contains(needle), "SVG lacks {needle:?}");
    }
    // Legend entries as read (subscripts are smaller, lowered tspans: `H_in` draws "in"
    // below the line).
    let texts = svg_texts(&svg);
    for entry in [
        "tanh (Eq. 12), law M(Hin)",
        "modified Langevin (Eq. 13), sphere M(Hext)",
        "Fröhlich-Kennelly (Eq. 14), sphere M(Hext)",
    ] {
        assert!(
            texts.iter().any(|t| t == entry),
            "SVG lacks {entry:?}: {texts:?}"
        );
    }
    assert!(
        svg.contains("font-size=\"12.2\">in</tspan>"),
        "H_in as a subscript"
    );
    assert!(
        !texts.iter().any(|t| t.contains('_')),
        "no raw underscores: {texts:?}"
    );
    assert!(
        svg.matches("<polyline").count() >= 6,
        "one path per curve at least"
    );
    let summary_md = std::fs::read_to_string(tmp.0.join("summary.md")).expect("summary.md");
    assert!(summary_md.contains("| fig1 |"));
}

/// The text of every `<text>` element of `svg`, tags removed and trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| t.split_once('>').and_then(|(_, r)| r.split_once("</text>")))
        .map(|(body, _)| {
            let mut plain = String::new();
            let mut in_tag = false;
            for c in body.chars() {
                match c {
                    '<' => in_tag = true,
                    '>' => in_tag = false,
                    c if !in_tag => plain.push(c),
                    _ => {}
                }
            }
            plain.trim().to_string()
        })
        .collect()
}

#[test]
fn plot_log_axes_markers_and_gaps() {
    let pts: Vec<(f64, f64)> = (0..=20)
        .map(|i| {
            let x = 10f64.powf(-3.0 + 0.25 * i as f64);
            (x, x * x)
        })
        .collect();
    let mut with_gaps = pts.clone();
    with_gaps[3].1 = f64::NAN; // not finite: left out
    with_gaps[7].1 = -1.0; // not positive on a log axis: left out
    let plot = Plot::new(
        "log-log <test> & co",
        Axis::log("x [m]"),
        Axis::log("y [m^2]"),
    )
    .series(Series::line("y = x^2", pts).marker(Marker::Circle))
    .series(Series::scatter("gappy", with_gaps).marker(Marker::Triangle))
    .series(Series::line("", vec![(1e-3, 1e-6), (10.0, 100.0)]).style(LineStyle::Dashed))
    .legend(Legend::UpperLeft);
    let svg = plot.to_svg().expect("svg");
    // Text is escaped, both named series are in the legend, the unnamed one is not.
    assert!(svg.contains("log-log &lt;test&gt; &amp; co"));
    assert!(svg.contains("\ny = x^2\n") && svg.contains("\ngappy\n"));
    // Auto range on log axes snaps to decades: x from 1e-3 to 1e2 (plain labels, all
    // moderate), y from 1e-6 to 1e4 (powers of ten, one per decade).
    for label in [
        "\n0.001\n",
        "\n0.1\n",
        "\n100\n",
        "\n10⁻⁶\n",
        "\n1\n",
        "\n10⁴\n",
    ] {
        assert!(svg.contains(label), "missing tick {label:?}");
    }
    assert!(!svg.contains("×10"), "10 decades: no 2x or 5x labels");
    assert!(!svg.contains("\n1e-6\n") && !svg.contains("\n10000\n"));

    // Two decades on a log axis: 1-2-5 labels.
    let short = Plot::new("t", Axis::log("x").range(1.0, 100.0), Axis::linear("y"))
        .series(Series::line("a", vec![(1.0, 0.0), (100.0, 1.0)]));
    let svg2 = short.to_svg().expect("svg");
    for label in ["\n1\n", "\n2\n", "\n5\n", "\n20\n", "\n50\n", "\n100\n"] {
        assert!(svg2.contains(label), "missing tick {label:?}");
    }

    let tmp = TempDir::new("paper_plot");
    let path = tmp.0.join("loglog.svg");
    plot.save_svg(&path).expect("save");
    assert_eq!(std::fs::read_to_string(&path).expect("read"), svg);
}

#[test]
fn plot_rejects_what_it_cannot_draw() {
    let empty = Plot::new("empty", Axis::linear("x"), Axis::linear("y"));
    assert!(matches!(empty.to_svg(), Err(PlotError::NoData { .. })));
    let only_nan = empty.clone().series(Series::line(
        "nan",
        vec![(f64::NAN, 1.0), (1.0, f64::INFINITY)],
    ));
    assert!(matches!(only_nan.to_svg(), Err(PlotError::NoData { .. })));
    let pts = vec![(1.0, 1.0), (2.0, 4.0)];
    let bad_log = Plot::new("t", Axis::log("x").range(0.0, 1.0), Axis::linear("y"))
        .series(Series::line("a", pts.clone()));
    assert!(matches!(
        bad_log.to_svg(),
        Err(PlotError::BadRange { axis: "x", .. })
    ));
    let reversed = Plot::new("t", Axis::linear("x"), Axis::linear("y").range(2.0, 1.0))
        .series(Series::line("a", pts.clone()));
    assert!(matches!(
        reversed.to_svg(),
        Err(PlotError::BadRange { axis: "y", .. })
    ));
    // A single point still gets a non-empty range.
    let single = Plot::new("t", Axis::linear("x"), Axis::linear("y"))
        .series(Series::scatter("p", vec![(3.0, 0.0)]).marker(Marker::Square));
    assert!(single.to_svg().is_ok());
    // Writing into a missing directory is an error, not a panic.
    let e = single
        .save_svg(std::path::Path::new("/nonexistent-dir/x.svg"))
        .expect_err("no such directory");
    assert!(e.to_string().contains("nonexistent-dir"));
}

#[test]
fn tick_labels_are_short() {
    assert_eq!(tick_label(0.0), "0");
    assert_eq!(tick_label(-0.0), "0");
    assert_eq!(tick_label(0.5), "0.5");
    assert_eq!(tick_label(2.0), "2");
    assert_eq!(tick_label(0.1 + 0.2), "0.3");
    assert_eq!(tick_label(-1250.0), "-1250");
    assert_eq!(tick_label(1e-6), "1e-6");
    assert_eq!(tick_label(2.5e7), "2.5e7");
    assert_eq!(pow10_label(1e-6), "10⁻⁶");
    assert_eq!(pow10_label(1e12), "10¹²");
    assert_eq!(pow10_label(2e-6), "2×10⁻⁶");
    assert_eq!(pow10_label(-5e7), "−5×10⁷");
    assert_eq!(pow10_label(0.999_999_999_9e3), "10³");
}

#[test]
fn plot_legend_hides_no_data_and_text_is_typeset() {
    let height = |svg: &str| -> u32 {
        let h = svg.split("height=\"").nth(1).expect("height");
        h[..h.find('"').expect("quote")].parse().expect("number")
    };
    // Data along the top edge: the legend leaves the upper corners for a lower one.
    let top: Vec<(f64, f64)> = (0..=50).map(|i| (f64::from(i), 1.0)).collect();
    let plot = Plot::new("t", Axis::linear("x"), Axis::linear("y").range(0.0, 1.05))
        .series(Series::line("top", top))
        .legend(Legend::UpperLeft)
        .size(800, 560);
    let svg = plot.to_svg().expect("svg");
    assert_eq!(height(&svg), 560, "a free corner exists");
    let legend_y: i32 = svg_texts(&svg)
        .iter()
        .position(|t| t == "top")
        .and_then(|_| {
            let at = svg.find(">top<").or_else(|| svg.find(">\ntop\n<"))?;
            let tag = &svg[svg[..at].rfind("<text")?..at];
            let y = tag.split(" y=\"").nth(1)?;
            y[..y.find('"')?].parse().ok()
        })
        .expect("legend text");
    assert!(
        legend_y > 280,
        "legend in a lower corner, at y = {legend_y}"
    );

    // Data everywhere: the legend goes below the chart, which keeps its size.
    let zigzag: Vec<(f64, f64)> = (0..=400)
        .map(|i| (f64::from(i), f64::from(i % 2)))
        .collect();
    let full = Plot::new("t", Axis::linear("x"), Axis::linear("y"))
        .series(Series::line("zigzag", zigzag))
        .size(800, 560);
    let svg = full.to_svg().expect("svg");
    assert!(height(&svg) > 560, "legend below: {}", height(&svg));

    // Error bars widen the automatic range; minus signs and subscripts are typeset.
    let bars = Plot::new("χ_{MRF} vs φ", Axis::linear("x"), Axis::linear("y"))
        .series(
            Series::scatter("mean ± std", vec![(0.0, 0.0), (1.0, 1.0)]).y_errors(vec![2.0, 0.1]),
        )
        .legend(Legend::Hidden);
    let svg = bars.to_svg().expect("svg");
    assert!(
        svg.contains("\n−2\n"),
        "range down to -2, with a real minus sign"
    );
    assert!(!svg.contains("\n-2\n"));
    assert!(svg_texts(&svg).iter().any(|t| t == "χMRF vs φ"));
    assert!(svg.contains(">MRF</tspan>"));
}
