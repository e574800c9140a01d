//! Line plots as SVG files, shared by the examples (built on `plotters`, SVG backend only).
//!
//! Include it from an example with
//! ```ignore
//! #[path = "../support/plot.rs"]
//! mod plot;
//! ```
//! (from `examples/NAME/main.rs`; from `examples/NAME.rs` the path is `"support/plot.rs"`).
//!
//! A [`Plot`] holds a title, two [`Axis`] (label with its unit, linear or logarithmic scale,
//! optional fixed range), any number of named [`Series`] and a legend position:
//! ```ignore
//! let plot = Plot::new("Chain moment", Axis::linear("N"), Axis::log("m/m0"))
//!     .series(Series::line("along", pts).color(0).marker(Marker::Circle))
//!     .series(Series::line("across", pts2).color(1).style(LineStyle::Dashed));
//! plot.save_svg(Path::new("out/chain.svg"))?;
//! ```
//! Text is written as SVG `<text>` elements, so no font files are needed (plotters' layout
//! uses its built-in width estimate when no font feature is enabled). Points that are not
//! finite, or not positive on a logarithmic axis, are left out and break the line there.
#![allow(dead_code)]

use std::error::Error;
use std::fmt;
use std::path::Path;

use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Errors of [`Plot::save_svg`] / [`Plot::to_svg`].
#[derive(Debug)]
pub enum PlotError {
    /// No series has a point that can be drawn on the axes.
    NoData {
        /// The plot's title.
        title: String,
    },
    /// A fixed axis range is empty, not finite, or not positive on a logarithmic axis.
    BadRange {
        /// Which axis, "x" or "y".
        axis: &'static str,
        /// The range's ends.
        range: (f64, f64),
    },
    /// Drawing or writing the file failed.
    Draw(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::NoData { title } => write!(f, "plot '{title}': no drawable data points"),
            PlotError::BadRange { axis, range } => write!(
                f,
                "invalid {axis} axis range [{}, {}] (empty, not finite, or not positive on a log axis)",
                range.0, range.1
            ),
            PlotError::Draw(msg) => write!(f, "drawing the plot failed: {msg}"),
        }
    }
}

impl Error for PlotError {}

fn draw_err<E: fmt::Display>(e: E) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// Axis scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    /// Linear axis.
    Linear,
    /// Base-10 logarithmic axis (only positive values are drawn).
    Log,
}

/// One axis: label (write the unit in brackets, e.g. `"μ₀H [T]"`), scale and range.
#[derive(Debug, Clone)]
pub struct Axis {
    label: String,
    scale: Scale,
    range: Option<(f64, f64)>,
}

impl Axis {
    /// A linear axis labelled `label`; the range is taken from the data unless set.
    pub fn linear(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            scale: Scale::Linear,
            range: None,
        }
    }

    /// A logarithmic axis labelled `label`; the automatic range snaps to whole decades.
    pub fn log(label: impl Into<String>) -> Self {
        Self {
            scale: Scale::Log,
            ..Self::linear(label)
        }
    }

    /// Fixes the axis range to `[min, max]` (data outside is clipped).
    pub fn range(mut self, min: f64, max: f64) -> Self {
        self.range = Some((min, max));
        self
    }
}

/// How a series' points are joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineStyle {
    /// Solid line.
    Solid,
    /// Dashed line.
    Dashed,
    /// Dotted line.
    Dotted,
    /// No line (markers only; set a [`Marker`]).
    None,
}

/// Marker drawn at every point of a series.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// Filled circle.
    Circle,
    /// Filled square.
    Square,
    /// Filled triangle.
    Triangle,
    /// Diagonal cross.
    Cross,
}

/// A colour-blind-safe palette (Okabe and Ito), cycled by [`Series::color`].
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
    RGBColor(120, 120, 120), // grey
];

/// One named data series.
#[derive(Debug, Clone)]
pub struct Series {
    name: String,
    points: Vec<(f64, f64)>,
    color: Option<RGBColor>,
    style: LineStyle,
    marker: Option<Marker>,
    width: u32,
    yerr: Vec<f64>,
}

impl Series {
    /// A solid line through `points` (x, y), named `name` in the legend (empty: no entry).
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            color: None,
            style: LineStyle::Solid,
            marker: None,
            width: 2,
            yerr: Vec::new(),
        }
    }

    /// Markers only (circles unless [`marker`](Self::marker) says otherwise).
    pub fn scatter(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            style: LineStyle::None,
            marker: Some(Marker::Circle),
            ..Self::line(name, points)
        }
    }

    /// A line from separate x and y slices (the shorter one sets the length).
    pub fn from_xy(name: impl Into<String>, x: &[f64], y: &[f64]) -> Self {
        Self::line(name, x.iter().copied().zip(y.iter().copied()).collect())
    }

    /// Palette colour number `index` (cycled); by default a series takes its position.
    pub fn color(mut self, index: usize) -> Self {
        self.color = Some(PALETTE[index % PALETTE.len()]);
        self
    }

    /// An explicit colour.
    pub fn rgb(mut self, r: u8, g: u8, b: u8) -> Self {
        self.color = Some(RGBColor(r, g, b));
        self
    }

    /// Line style.
    pub fn style(mut self, style: LineStyle) -> Self {
        self.style = style;
        self
    }

    /// Adds markers at the data points.
    pub fn marker(mut self, marker: Marker) -> Self {
        self.marker = Some(marker);
        self
    }

    /// Vertical error bars: half-widths, one per point (in the order of the points).
    pub fn y_errors(mut self, half_widths: Vec<f64>) -> Self {
        self.yerr = half_widths;
        self
    }

    /// Line width in pixels (default 2).
    pub fn width(mut self, width: u32) -> Self {
        self.width = width.max(1);
        self
    }
}

/// Where the legend goes: the preferred corner inside the plot. If the legend would cover
/// data there, the first free one of the other corners is taken, and if none is free the
/// legend goes below the chart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Legend {
    /// Inside the plot, upper left corner.
    UpperLeft,
    /// Inside the plot, upper right corner.
    UpperRight,
    /// Inside the plot, lower left corner.
    LowerLeft,
    /// Inside the plot, lower right corner.
    LowerRight,
    /// No legend.
    Hidden,
}

/// A line plot with several named series; see the module docs.
#[derive(Debug, Clone)]
pub struct Plot {
    title: String,
    x: Axis,
    y: Axis,
    series: Vec<Series>,
    legend: Legend,
    size: (u32, u32),
}

impl Plot {
    /// An empty plot, 800 x 560 pixels, legend in the upper left corner.
    pub fn new(title: impl Into<String>, x: Axis, y: Axis) -> Self {
        Self {
            title: title.into(),
            x,
            y,
            series: Vec::new(),
            legend: Legend::UpperLeft,
            size: (800, 560),
        }
    }

    /// Adds a series.
    pub fn series(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// Adds a series in place.
    pub fn push(&mut self, series: Series) {
        self.series.push(series);
    }

    /// Sets the legend position.
    pub fn legend(mut self, legend: Legend) -> Self {
        self.legend = legend;
        self
    }

    /// Sets the image size in pixels.
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.size = (width.max(200), height.max(150));
        self
    }

    /// Writes the plot to `path` as SVG.
    pub fn save_svg(&self, path: &Path) -> Result<(), PlotError> {
        let svg = self.to_svg()?;
        std::fs::write(path, svg).map_err(|e| PlotError::Draw(format!("{}: {e}", path.display())))
    }

    /// The plot as an SVG document.
    ///
    /// The title is wrapped to lines that fit the width. The legend goes into the preferred
    /// corner if it covers no data there, else into the first free one of the other corners,
    /// else below the chart (the image grows by its height). Text markup `_{…}` / `_word`
    /// (subscript) and `^{…}` (superscript) is drawn as raised or lowered text.
    pub fn to_svg(&self) -> Result<String, PlotError> {
        let xr = axis_range(&self.x, "x", self.drawable().map(|p| p.0))?;
        let yr = axis_range(&self.y, "y", self.drawable_y())?;
        let (Some(xr), Some(yr)) = (xr, yr) else {
            return Err(PlotError::NoData {
                title: self.title.clone(),
            });
        };
        // First pass: the chart alone, to see where the data are drawn.
        let first = self.render(xr, yr, None)?;
        match first.1 {
            Some(_) => Ok(rich_text(&first.0)),
            None if self.legend == Legend::Hidden || self.entries().next().is_none() => {
                Ok(rich_text(&first.0))
            }
            None => {
                let below = self.render(xr, yr, Some(self.legend_below_height()))?;
                Ok(rich_text(&below.0))
            }
        }
    }

    /// Labelled series, in order.
    fn entries(&self) -> impl Iterator<Item = &Series> + '_ {
        self.series.iter().filter(|s| !s.name.is_empty())
    }

    /// Legend geometry: (entry width, entry height, number of entries).
    fn legend_cell(&self) -> (i32, i32, i32) {
        let text = self
            .entries()
            .map(|s| text_width(&s.name, LEGEND_FONT_PX))
            .fold(0.0f64, f64::max);
        let n = self.entries().count() as i32;
        (LEGEND_SAMPLE + 10 + text.ceil() as i32 + 12, LEGEND_ROW, n)
    }

    /// Columns of the legend below the chart.
    fn legend_below_columns(&self) -> i32 {
        let (w, _, n) = self.legend_cell();
        ((self.size.0 as i32 - 2 * MARGIN) / w.max(1)).clamp(1, n.max(1))
    }

    /// Height added below the chart for the legend there.
    fn legend_below_height(&self) -> u32 {
        let (_, h, n) = self.legend_cell();
        let cols = self.legend_below_columns();
        let rows = (n + cols - 1) / cols;
        (rows * h + 2 * LEGEND_PAD + 8) as u32
    }

    /// Draws the plot; `below` is the height of a legend area under the chart, or `None`
    /// to put the legend inside. Returns the SVG and, for an inside legend, whether a free
    /// corner was found (`None`: none was, and the SVG has no legend).
    fn render(
        &self,
        xr: (f64, f64),
        yr: (f64, f64),
        below: Option<u32>,
    ) -> Result<(String, Option<()>), PlotError> {
        let mut svg = String::new();
        let mut placed = None;
        {
            let (w, h) = (self.size.0, self.size.1 + below.unwrap_or(0));
            let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
            root.fill(&WHITE).map_err(draw_err)?;
            let lines = wrap(&self.title, w as f64 - 2.0 * MARGIN as f64, TITLE_FONT_PX);
            let title_h = 10 + TITLE_ROW * lines.len() as i32;
            for (i, line) in lines.iter().enumerate() {
                let style = TextStyle::from(("sans-serif", TITLE_FONT).into_font())
                    .pos(Pos::new(HPos::Center, VPos::Center));
                root.draw(&Text::new(
                    line.clone(),
                    (w as i32 / 2, 8 + TITLE_ROW * i as i32 + TITLE_ROW / 2),
                    style,
                ))
                .map_err(draw_err)?;
            }
            let (_, rest) = root.split_vertically(title_h);
            let (chart_area, legend_area) = rest.split_vertically(self.size.1 as i32 - title_h);
            let x = AxisCoord::new(self.x.scale, xr);
            let y = AxisCoord::new(self.y.scale, yr);
            let (xd, yd) = (x.labels, y.labels);
            let mut chart = ChartBuilder::on(&chart_area)
                .margin(MARGIN)
                .margin_top(8)
                // Room for half of the last x tick label.
                .margin_right(MARGIN + 34)
                .x_label_area_size(56)
                .y_label_area_size(84)
                .build_cartesian_2d(x, y)
                .map_err(draw_err)?;
            self.draw(&mut chart, xd, yd)?;
            if self.legend != Legend::Hidden && self.entries().next().is_some() {
                match below {
                    Some(_) => {
                        let (x0, _) = legend_area.get_base_pixel();
                        let (_, y0) = legend_area.get_base_pixel();
                        let cols = self.legend_below_columns();
                        let (cw, _, _) = self.legend_cell();
                        let total = cols * cw + 2 * LEGEND_PAD;
                        let left = x0 + (w as i32 - total) / 2;
                        self.draw_legend(&root, (left, y0 + 4), cols)?;
                        placed = Some(());
                    }
                    None => {
                        if let Some(corner) = self.free_corner(&chart) {
                            self.draw_legend(&root, corner, 1)?;
                            placed = Some(());
                        }
                    }
                }
            } else {
                placed = Some(());
            }
            root.present().map_err(draw_err)?;
        }
        Ok((svg, placed))
    }

    /// All points that the axes can show (x and y both finite and, on log axes, positive).
    fn drawable(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|&(x, y)| fits(self.x.scale, x) && fits(self.y.scale, y))
    }

    /// The y values the axis must show: the drawable points and the ends of error bars.
    fn drawable_y(&self) -> impl Iterator<Item = f64> + '_ {
        self.series.iter().flat_map(move |s| {
            s.points.iter().enumerate().flat_map(move |(i, &(x, y))| {
                let ok = fits(self.x.scale, x) && fits(self.y.scale, y);
                let e = s
                    .yerr
                    .get(i)
                    .copied()
                    .filter(|e| e.is_finite())
                    .unwrap_or(0.0);
                let vals = if ok {
                    vec![y, y - e, y + e]
                } else {
                    Vec::new()
                };
                vals.into_iter()
            })
        })
    }

    /// The top-left pixel of a legend box inside the plotting area that covers no drawn
    /// point, line or error bar: the preferred corner first, then the others.
    fn free_corner(&self, chart: &Chart<'_, '_>) -> Option<(i32, i32)> {
        let (cw, ch, n) = self.legend_cell();
        let (bw, bh) = (cw + 2 * LEGEND_PAD, n * ch + 2 * LEGEND_PAD);
        let (px, py) = chart.plotting_area().get_pixel_range();
        let inset = 10;
        let left = px.start + inset;
        let right = px.end - inset - bw;
        let top = py.start + inset;
        let bottom = py.end - inset - bh;
        if right < left || bottom < top {
            return None;
        }
        let corner = |l: Legend| match l {
            Legend::UpperLeft | Legend::Hidden => (left, top),
            Legend::UpperRight => (right, top),
            Legend::LowerLeft => (left, bottom),
            Legend::LowerRight => (right, bottom),
        };
        let mut order = vec![self.legend];
        for l in [
            Legend::UpperLeft,
            Legend::UpperRight,
            Legend::LowerRight,
            Legend::LowerLeft,
        ] {
            if !order.contains(&l) {
                order.push(l);
            }
        }
        let pixels = self.ink(chart);
        order.into_iter().map(corner).find(|&(x0, y0)| {
            let pad = 4;
            !pixels.iter().any(|&(x, y)| {
                x >= x0 - pad && x <= x0 + bw + pad && y >= y0 - pad && y <= y0 + bh + pad
            })
        })
    }

    /// Pixels covered by the data: points along every drawn line (every 2 px), markers
    /// (their bounding box corners) and error bars.
    fn ink(&self, chart: &Chart<'_, '_>) -> Vec<(i32, i32)> {
        let (xs, ys) = (self.x.scale, self.y.scale);
        let mut out = Vec::new();
        for s in &self.series {
            let mut prev: Option<(i32, i32)> = None;
            for (i, &(x, y)) in s.points.iter().enumerate() {
                if !(fits(xs, x) && fits(ys, y)) {
                    prev = None;
                    continue;
                }
                let p = chart.backend_coord(&(x, y));
                if s.style != LineStyle::None {
                    if let Some(q) = prev {
                        let (dx, dy) = ((p.0 - q.0) as f64, (p.1 - q.1) as f64);
                        let steps = ((dx.hypot(dy) / 2.0).ceil() as i32).clamp(1, 100_000);
                        for k in 0..=steps {
                            let t = f64::from(k) / f64::from(steps);
                            out.push((
                                (f64::from(q.0) + t * dx).round() as i32,
                                (f64::from(q.1) + t * dy).round() as i32,
                            ));
                        }
                    }
                }
                out.push(p);
                if s.marker.is_some() {
                    for d in [(-5, -5), (5, -5), (-5, 5), (5, 5)] {
                        out.push((p.0 + d.0, p.1 + d.1));
                    }
                }
                if let Some(&e) = s.yerr.get(i).filter(|e| e.is_finite() && **e > 0.0) {
                    let a = chart.backend_coord(&(x, y - e));
                    let b = chart.backend_coord(&(x, y + e));
                    let (lo, hi) = (a.1.min(b.1), a.1.max(b.1));
                    let mut yy = lo;
                    while yy <= hi {
                        out.push((p.0, yy));
                        yy += 2;
                    }
                }
                prev = Some(p);
            }
        }
        out
    }

    /// Draws the legend with its top-left corner at `at`, entries in `cols` columns.
    fn draw_legend(
        &self,
        root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
        at: (i32, i32),
        cols: i32,
    ) -> Result<(), PlotError> {
        let (cw, ch, n) = self.legend_cell();
        let rows = (n + cols - 1) / cols;
        let (bw, bh) = (cols * cw + 2 * LEGEND_PAD, rows * ch + 2 * LEGEND_PAD);
        root.draw(&Rectangle::new(
            [at, (at.0 + bw, at.1 + bh)],
            ShapeStyle::from(WHITE.mix(0.9)).filled(),
        ))
        .map_err(draw_err)?;
        root.draw(&Rectangle::new(
            [at, (at.0 + bw, at.1 + bh)],
            ShapeStyle::from(RGBColor(150, 150, 150)).stroke_width(1),
        ))
        .map_err(draw_err)?;
        let font = TextStyle::from(("sans-serif", LEGEND_FONT).into_font())
            .pos(Pos::new(HPos::Left, VPos::Center));
        for (k, (index, s)) in self
            .series
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.name.is_empty())
            .enumerate()
        {
            let (col, row) = (k as i32 / rows, k as i32 % rows);
            let x = at.0 + LEGEND_PAD + col * cw;
            let y = at.1 + LEGEND_PAD + row * ch + ch / 2;
            let color = s.color.unwrap_or(PALETTE[index % PALETTE.len()]);
            draw_sample(root, s, color, (x, y))?;
            root.draw(&Text::new(
                s.name.clone(),
                (x + LEGEND_SAMPLE + 10, y),
                font.clone(),
            ))
            .map_err(draw_err)?;
        }
        Ok(())
    }

    fn draw(&self, chart: &mut Chart<'_, '_>, xd: Labels, yd: Labels) -> Result<(), PlotError> {
        let x_fmt = move |v: &f64| tick_text(*v, xd);
        let y_fmt = move |v: &f64| tick_text(*v, yd);
        chart
            .configure_mesh()
            .x_desc(self.x.label.as_str())
            .y_desc(self.y.label.as_str())
            .axis_desc_style(("sans-serif", 21))
            .label_style(("sans-serif", 18))
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .bold_line_style(RGBColor(215, 215, 215))
            .light_line_style(RGBColor(240, 240, 240))
            .axis_style(BLACK)
            .draw()
            .map_err(draw_err)?;

        let (xs, ys) = (self.x.scale, self.y.scale);
        for (index, s) in self.series.iter().enumerate() {
            let color = s.color.unwrap_or(PALETTE[index % PALETTE.len()]);
            let line = ShapeStyle::from(color).stroke_width(s.width);
            // Error bars first, so that markers sit on top.
            if !s.yerr.is_empty() {
                let bar = ShapeStyle::from(color).stroke_width(1);
                for (&(px, py), &e) in s.points.iter().zip(&s.yerr) {
                    if !(fits(xs, px) && fits(ys, py) && e.is_finite() && e > 0.0) {
                        continue;
                    }
                    let (lo, hi) = (py - e, py + e);
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(px, lo), (px, hi)],
                            bar,
                        )))
                        .map_err(draw_err)?;
                    chart
                        .draw_series([lo, hi].into_iter().map(|v| {
                            EmptyElement::at((px, v)) + PathElement::new(vec![(-5, 0), (5, 0)], bar)
                        }))
                        .map_err(draw_err)?;
                }
            }
            // Split the series at points the axes cannot show.
            let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for &(px, py) in &s.points {
                if fits(xs, px) && fits(ys, py) {
                    if let Some(run) = runs.last_mut() {
                        run.push((px, py));
                    }
                } else if runs.last().is_some_and(|r| !r.is_empty()) {
                    runs.push(Vec::new());
                }
            }
            for run in runs.into_iter().filter(|r| !r.is_empty()) {
                let pts = run.iter().copied();
                match s.style {
                    LineStyle::Solid => {
                        chart
                            .draw_series(LineSeries::new(pts, line))
                            .map_err(draw_err)?;
                    }
                    LineStyle::Dashed => {
                        chart
                            .draw_series(DashedLineSeries::new(pts, 10, 6, line))
                            .map_err(draw_err)?;
                    }
                    LineStyle::Dotted => {
                        chart
                            .draw_series(DashedLineSeries::new(
                                pts,
                                2 * s.width,
                                2 * s.width + 2,
                                line,
                            ))
                            .map_err(draw_err)?;
                    }
                    LineStyle::None => {}
                }
                if let Some(m) = s.marker {
                    draw_markers(chart, &run, m, color)?;
                }
            }
        }
        Ok(())
    }
}

/// Outer margin of the chart [px].
const MARGIN: i32 = 16;
/// Title font size (plotters units; the SVG font size is this / 1.24).
const TITLE_FONT: f64 = 26.0;
const TITLE_FONT_PX: f64 = TITLE_FONT / 1.24;
/// Height of one title line [px].
const TITLE_ROW: i32 = 28;
/// Legend font size (plotters units) and its SVG size.
const LEGEND_FONT: f64 = 18.0;
const LEGEND_FONT_PX: f64 = LEGEND_FONT / 1.24;
/// Legend row height, sample length and inner padding [px].
const LEGEND_ROW: i32 = 24;
const LEGEND_SAMPLE: i32 = 30;
const LEGEND_PAD: i32 = 8;

/// Estimated width in pixels of `text` (with `_{…}` / `^{…}` markup) in a sans-serif font
/// of `px` pixels: a generous 0.62 em per character (DejaVu Sans, the usual fallback, is
/// wide), 0.72 of that in sub- and superscripts.
pub fn text_width(text: &str, px: f64) -> f64 {
    rich_segments(text)
        .iter()
        .map(|(t, shift)| {
            let scale = if *shift == 0 { 1.0 } else { SCRIPT_SCALE };
            t.chars().count() as f64 * 0.62 * px * scale
        })
        .sum()
}

/// `text` cut at spaces into as few lines no wider than `width` pixels as greedy filling
/// gives (a single word may be wider), then evened out: the narrowest width that still
/// needs no more lines.
pub fn wrap(text: &str, width: f64, px: f64) -> Vec<String> {
    let lines = wrap_greedy(text, width, px);
    if lines.len() < 2 {
        return lines;
    }
    let mut best = lines.clone();
    let mut w = width;
    while w > 0.3 * width {
        w -= 0.02 * width;
        let l = wrap_greedy(text, w, px);
        if l.len() > lines.len() {
            break;
        }
        best = l;
    }
    best
}

/// The words of `text` for wrapping: "= 5.7", "Eq. 28" and "3 seeds" stay together.
fn wrap_words(text: &str) -> Vec<String> {
    let mut words: Vec<String> = Vec::new();
    let mut glue_next = false;
    for w in text.split(' ') {
        let glue = glue_next
            || w == "="
            || words.last().is_some_and(|p| {
                p.ends_with(|c: char| c.is_ascii_digit())
                    && w.chars().next().is_some_and(char::is_alphabetic)
                    && w.chars().count() <= 6
            });
        match words.last_mut() {
            Some(last) if glue => {
                last.push(' ');
                last.push_str(w);
            }
            _ => words.push(w.to_string()),
        }
        glue_next = w == "=" || w.ends_with("Eq.") || w.ends_with("Eqs.");
    }
    words
}

fn wrap_greedy(text: &str, width: f64, px: f64) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut cur = String::new();
    for word in wrap_words(text) {
        let word = word.as_str();
        let candidate = if cur.is_empty() {
            word.to_string()
        } else {
            format!("{cur} {word}")
        };
        if !cur.is_empty() && text_width(&candidate, px) > width {
            lines.push(std::mem::take(&mut cur));
            cur = word.to_string();
        } else {
            cur = candidate;
        }
    }
    if !cur.is_empty() || lines.is_empty() {
        lines.push(cur);
    }
    lines
}

/// Size of sub- and superscripts relative to the text.
const SCRIPT_SCALE: f64 = 0.72;

/// `text` split into runs of normal text (0), subscript (1) and superscript (-1):
/// `_{…}` and `^{…}` take the braces' contents, `_` followed by letters or digits takes
/// that run of letters and digits (`χ_MRF`, `H_in`; write `μ_{r,dif}` for more).
pub fn rich_segments(text: &str) -> Vec<(String, i8)> {
    let chars: Vec<char> = text.chars().collect();
    let mut out: Vec<(String, i8)> = Vec::new();
    let mut cur = String::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let shift = match c {
            '_' => 1,
            '^' => -1,
            _ => 0,
        };
        if shift != 0 && i + 1 < chars.len() {
            let (script, next) = if chars[i + 1] == '{' {
                match chars[i + 2..].iter().position(|&c| c == '}') {
                    Some(len) => (
                        chars[i + 2..i + 2 + len].iter().collect::<String>(),
                        i + 3 + len,
                    ),
                    None => (String::new(), i),
                }
            } else if shift == 1 {
                let len = chars[i + 1..]
                    .iter()
                    .take_while(|c| c.is_alphanumeric())
                    .count();
                (chars[i + 1..i + 1 + len].iter().collect(), i + 1 + len)
            } else {
                (String::new(), i)
            };
            if !script.is_empty() {
                if !cur.is_empty() {
                    out.push((std::mem::take(&mut cur), 0));
                }
                out.push((script, shift));
                i = next;
                continue;
            }
        }
        cur.push(c);
        i += 1;
    }
    if !cur.is_empty() {
        out.push((cur, 0));
    }
    out
}

/// Rewrites the text of every SVG `<text>` element with sub- and superscript markup
/// (see [`rich_segments`]) as `<tspan>`s shifted by `dy` and drawn smaller.
fn rich_text(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len() + svg.len() / 8);
    let mut rest = svg;
    while let Some(open) = rest.find("<text") {
        let Some(gt) = rest[open..].find('>').map(|g| open + g + 1) else {
            break;
        };
        let Some(close) = rest[gt..].find("</text>").map(|c| gt + c) else {
            break;
        };
        let tag = &rest[open..gt];
        out.push_str(&rest[..open]);
        let px = tag
            .split("font-size=\"")
            .nth(1)
            .and_then(|t| t.split('"').next())
            .and_then(|t| t.parse::<f64>().ok())
            .unwrap_or(16.0);
        let content = &rest[gt..close];
        let segments = rich_segments(content);
        if segments.iter().all(|(_, s)| *s == 0) {
            out.push_str(tag);
            out.push_str(content);
        } else {
            // Spaces at the edges of a tspan are kept only with xml:space="preserve"
            // (librsvg; browsers also honour the CSS).
            out.push_str("<text xml:space=\"preserve\" style=\"white-space:pre\"");
            out.push_str(&tag["<text".len()..]);
            let mut level = 0.0f64;
            for (t, shift) in segments {
                let target = match shift {
                    1 => 0.28 * px,
                    -1 => -0.4 * px,
                    _ => 0.0,
                };
                let t = t.trim_matches('\n');
                let dy = target - level;
                level = target;
                let size = if shift == 0 {
                    String::new()
                } else {
                    format!(" font-size=\"{:.1}\"", px * SCRIPT_SCALE)
                };
                out.push_str(&format!("<tspan dy=\"{dy:.1}\"{size}>{t}</tspan>"));
            }
        }
        rest = &rest[close..];
    }
    out.push_str(rest);
    out
}

/// The legend sample of `s`, a line of [`LEGEND_SAMPLE`] px in the series' style with its
/// marker in the middle, starting at `at`.
fn draw_sample(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    s: &Series,
    color: RGBColor,
    at: (i32, i32),
) -> Result<(), PlotError> {
    let (x, y) = at;
    let line = ShapeStyle::from(color).stroke_width(s.width);
    let end = (x + LEGEND_SAMPLE, y);
    match s.style {
        LineStyle::Solid => root.draw(&PathElement::new(vec![(x, y), end], line)),
        LineStyle::Dashed => root.draw(&DashedPathElement::new(vec![(x, y), end], 8, 4, line)),
        LineStyle::Dotted => root.draw(&DashedPathElement::new(
            vec![(x, y), end],
            2 * s.width,
            2 * s.width + 2,
            line,
        )),
        LineStyle::None => Ok(()),
    }
    .map_err(draw_err)?;
    let mid = (x + LEGEND_SAMPLE / 2, y);
    if !s.yerr.is_empty() {
        let bar = ShapeStyle::from(color).stroke_width(1);
        root.draw(&PathElement::new(vec![(mid.0, y - 8), (mid.0, y + 8)], bar))
            .map_err(draw_err)?;
        for yy in [y - 8, y + 8] {
            root.draw(&PathElement::new(
                vec![(mid.0 - 4, yy), (mid.0 + 4, yy)],
                bar,
            ))
            .map_err(draw_err)?;
        }
    }
    let fill = ShapeStyle::from(color).filled();
    let stroke = ShapeStyle::from(color).stroke_width(2);
    match s.marker {
        None => Ok(()),
        Some(Marker::Circle) => root.draw(&Circle::new(mid, 4, fill)),
        Some(Marker::Square) => root.draw(&Rectangle::new(
            [(mid.0 - 4, y - 4), (mid.0 + 4, y + 4)],
            fill,
        )),
        Some(Marker::Triangle) => root.draw(&TriangleMarker::new(mid, 5, fill)),
        Some(Marker::Cross) => root.draw(&Cross::new(mid, 4, stroke)),
    }
    .map_err(draw_err)
}

type Chart<'a, 's> = ChartContext<'a, SVGBackend<'s>, Cartesian2d<AxisCoord, AxisCoord>>;

/// Draws a marker at every point of `run`.
fn draw_markers(
    chart: &mut Chart<'_, '_>,
    run: &[(f64, f64)],
    marker: Marker,
    color: RGBColor,
) -> Result<(), PlotError> {
    let fill = ShapeStyle::from(color).filled();
    let stroke = ShapeStyle::from(color).stroke_width(2);
    let pts = run.iter().copied();
    match marker {
        Marker::Circle => {
            chart.draw_series(pts.map(|p| EmptyElement::at(p) + Circle::new((0, 0), 4, fill)))
        }
        Marker::Square => chart.draw_series(
            pts.map(|p| EmptyElement::at(p) + Rectangle::new([(-4, -4), (4, 4)], fill)),
        ),
        Marker::Triangle => chart
            .draw_series(pts.map(|p| EmptyElement::at(p) + TriangleMarker::new((0, 0), 5, fill))),
        Marker::Cross => {
            chart.draw_series(pts.map(|p| EmptyElement::at(p) + Cross::new((0, 0), 4, stroke)))
        }
    }
    .map(|_| ())
    .map_err(draw_err)
}

/// One axis' coordinate map (linear or base-10 logarithmic) with precomputed ticks.
struct AxisCoord {
    scale: Scale,
    range: (f64, f64),
    /// Labelled ticks (bold grid lines).
    bold: Vec<f64>,
    /// All grid lines.
    light: Vec<f64>,
    /// How the tick labels are written.
    labels: Labels,
}

impl AxisCoord {
    fn new(scale: Scale, range: (f64, f64)) -> Self {
        let (bold, light) = ticks(scale, range);
        let moderate = bold
            .iter()
            .all(|v| v.abs() < 1e5 && (*v == 0.0 || v.abs() >= 1e-3));
        let labels = match (scale, bold.as_slice()) {
            (Scale::Linear, [a, b, ..]) if moderate => {
                let step = (b - a).abs();
                // A 1-2-5 step of 10^k needs -k decimals (none for k >= 0).
                Labels::Fixed((-(step.log10() + 1e-9).floor()).max(0.0) as usize)
            }
            (Scale::Log, _) if !moderate => Labels::Pow10,
            _ => Labels::Short,
        };
        Self {
            scale,
            range,
            bold,
            light,
            labels,
        }
    }

    /// The position of `v` along the axis, 0 at the start and 1 at the end.
    fn fraction(&self, v: f64) -> f64 {
        let (a, b) = self.range;
        match self.scale {
            Scale::Linear => (v - a) / (b - a),
            Scale::Log => (v / a).ln() / (b / a).ln(),
        }
    }
}

impl Ranged for AxisCoord {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let t = self.fraction(*value);
        let pixel = f64::from(limit.0) + t * f64::from(limit.1 - limit.0);
        // Far-off points (clipped anyway) must not overflow the pixel type.
        pixel.round().clamp(-1.0e6, 1.0e6) as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.light.clone()
        } else {
            self.bold.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.range.0..self.range.1
    }
}

/// Whether `v` can be placed on an axis of this scale.
fn fits(scale: Scale, v: f64) -> bool {
    v.is_finite() && (scale == Scale::Linear || v > 0.0)
}

/// The axis range: fixed, or from the data (with a 3 % margin on linear axes, whole decades
/// on log axes). `None` when there are no data.
fn axis_range(
    axis: &Axis,
    name: &'static str,
    values: impl Iterator<Item = f64>,
) -> Result<Option<(f64, f64)>, PlotError> {
    if let Some((a, b)) = axis.range {
        if !(a.is_finite() && b.is_finite() && b > a) || (axis.scale == Scale::Log && !(a > 0.0)) {
            return Err(PlotError::BadRange {
                axis: name,
                range: (a, b),
            });
        }
        return Ok(Some((a, b)));
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|&v| fits(axis.scale, v)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(hi >= lo) {
        return Ok(None);
    }
    Ok(Some(match axis.scale {
        Scale::Linear => {
            if hi == lo {
                let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
                (lo - pad, hi + pad)
            } else {
                let pad = 0.03 * (hi - lo);
                (lo - pad, hi + pad)
            }
        }
        Scale::Log => {
            let a = 10f64.powf(lo.log10().floor());
            let mut b = 10f64.powf(hi.log10().ceil());
            if b <= a {
                b = 10.0 * a;
            }
            (a, b)
        }
    }))
}

/// Labelled (bold) and grid-only (light) tick positions for the range `r`.
fn ticks(scale: Scale, r: (f64, f64)) -> (Vec<f64>, Vec<f64>) {
    let inside = |v: &f64| *v >= r.0 * (1.0 - 1e-12) - 1e-300 && *v <= r.1 * (1.0 + 1e-12) + 1e-300;
    match scale {
        Scale::Linear => {
            let step = nice_step((r.1 - r.0) / 6.0);
            let first = (r.0 / step).ceil() as i64;
            let last = (r.1 / step).floor() as i64;
            let bold: Vec<f64> = (first..=last).map(|k| k as f64 * step).collect();
            let light_step = step / 5.0;
            let light = ((r.0 / light_step).ceil() as i64..=(r.1 / light_step).floor() as i64)
                .map(|k| k as f64 * light_step)
                .collect();
            (bold, light)
        }
        Scale::Log => {
            let (d0, d1) = (r.0.log10().floor() as i32, r.1.log10().ceil() as i32);
            let decades = d1 - d0;
            let labelled: &[f64] = if decades <= 2 {
                &[1.0, 2.0, 5.0]
            } else {
                &[1.0]
            };
            let mut bold = Vec::new();
            let mut light = Vec::new();
            for d in d0..=d1 {
                let p = 10f64.powi(d);
                for k in 1..10 {
                    let v = k as f64 * p;
                    if !inside(&v) {
                        continue;
                    }
                    if labelled.contains(&(k as f64)) {
                        bold.push(v);
                    }
                    light.push(v);
                }
            }
            if bold.len() < 2 {
                // Less than a decade: fall back to evenly spaced labels.
                bold = (0..=4)
                    .map(|i| r.0 * (r.1 / r.0).powf(i as f64 / 4.0))
                    .collect();
            }
            (bold, light)
        }
    }
}

/// The 1-2-5 number nearest above `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw > 0.0) || !raw.is_finite() {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let nice = if m <= 1.0 {
        1.0
    } else if m <= 2.0 {
        2.0
    } else if m <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * p
}

/// How an axis writes its tick labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Labels {
    /// A fixed number of decimals, the same on every tick (linear axes).
    Fixed(usize),
    /// Each label as short as it can be ([`tick_label`]).
    Short,
    /// Powers of ten, `10⁻⁶` or `2×10⁻⁶` (log axes over large or tiny values).
    Pow10,
}

/// A tick label with a real minus sign (U+2212) instead of the hyphen.
fn tick_text(v: f64, labels: Labels) -> String {
    let text = match labels {
        Labels::Fixed(d) => {
            let s = format!("{v:.d$}");
            // No "-0.0" from rounding noise around zero.
            if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
                s[1..].to_string()
            } else {
                s
            }
        }
        Labels::Short => tick_label(v),
        Labels::Pow10 => pow10_label(v),
    };
    text.replace('-', "−")
}

/// `v` as a power of ten with Unicode superscripts: `10⁻⁶`, `2×10³`, `−10²`.
pub fn pow10_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return tick_label(v);
    }
    let mut exp = v.abs().log10().floor() as i32;
    let mut mant = v.abs() / 10f64.powi(exp);
    // Rounding noise: 9.9999999 x 10^k is 10^(k+1).
    if mant >= 9.999_999 {
        mant = 1.0;
        exp += 1;
    }
    let digits: String = exp
        .to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            '0' => '⁰',
            '1' => '¹',
            '2' => '²',
            '3' => '³',
            '4' => '⁴',
            '5' => '⁵',
            '6' => '⁶',
            '7' => '⁷',
            '8' => '⁸',
            '9' => '⁹',
            other => other,
        })
        .collect();
    let sign = if v < 0.0 { "−" } else { "" };
    let mant = tick_label((mant * 1e4).round() / 1e4);
    if mant == "1" {
        format!("{sign}10{digits}")
    } else {
        format!("{sign}{mant}×10{digits}")
    }
}

/// A short tick label: plain decimals for moderate magnitudes, otherwise `1.5e-6`.
pub fn tick_label(v: f64) -> String {
    if v == 0.0 || v.abs() < 1e-300 {
        return "0".to_string();
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.6}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" {
            "0".to_string()
        } else {
            s.to_string()
        }
    } else {
        let s = format!("{v:.4e}");
        match s.split_once('e') {
            Some((mant, exp)) => {
                let mant = if mant.contains('.') {
                    mant.trim_end_matches('0').trim_end_matches('.')
                } else {
                    mant
                };
                format!("{mant}e{exp}")
            }
            None => s,
        }
    }
}
