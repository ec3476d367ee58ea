//! A small chart toolkit on plotters: what the figures are made of, and how
//! it is drawn.
//!
//! This module owns the description of a figure independent of the backend
//! ([`Figure`]: panels side by side, each a [`Panel`] of [`Series`] and
//! [`Guide`] lines on linear or log [`Axis`]es, with a legend), and drawing
//! it as SVG and PNG with the CSVs beside it ([`write_figure`]): our own
//! ticks and tick labels, label markup (`^{..}` superscripts, `_{..}`
//! subscripts), markers with error bars, clipping, legends. A point of a
//! series is any type that says where it goes ([`Plotted`]); what the points
//! mean is the figures' business (`figures.rs`).
//!
//! Text is drawn with DejaVu Sans embedded in the binary (`host/assets/`,
//! through plotters' `ab_glyph` feature): no system font, fontconfig or
//! freetype is needed at build or run time. Colours are Okabe & Ito's
//! colour-blind-safe set (its yellow left out: too pale on white), combined
//! with five marker shapes.

use crate::io::table::{self, Sci};
use ab_glyph::{Font, FontRef, ScaleFont};
use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, FontTransform};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod axes;
#[cfg(test)]
mod tests;
mod text;

use axes::*;
use text::*;

/// The embedded font (DejaVu Sans 2.37; licence in `host/assets/`).
pub(super) const FONT_BYTES: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");

/// The font family every text uses. Registered under this name, so that the
/// SVG files ask for DejaVu Sans first and the viewer's sans-serif after it.
pub const FONT_FAMILY: &str = "DejaVu Sans, sans-serif";

/// Figure size in SVG units; the PNG has [`PNG_SCALE`] times as many pixels.
pub(super) const BASE: (f64, f64) = (1000.0, 680.0);
/// Pixels per SVG unit in the PNG files.
const PNG_SCALE: f64 = 1.5;

/// Okabe & Ito's palette without its yellow, ordered so that neighbours
/// contrast: blue, vermillion, bluish green, reddish purple, orange, sky
/// blue, black.
pub(super) const PALETTE: [RGBColor; 7] = [
    RGBColor(0x00, 0x72, 0xB2),
    RGBColor(0xD5, 0x5E, 0x00),
    RGBColor(0x00, 0x9E, 0x73),
    RGBColor(0xCC, 0x79, 0xA7),
    RGBColor(0xE6, 0x9F, 0x00),
    RGBColor(0x56, 0xB4, 0xE9),
    RGBColor(0x00, 0x00, 0x00),
];
/// Guide lines (fits, power laws).
const GUIDE: RGBColor = RGBColor(0x33, 0x33, 0x33);
const GREY: RGBColor = RGBColor(0x55, 0x55, 0x55);

/// What the toolkit needs of a plotted point, in data units.
pub(super) trait Plotted {
    /// Its x.
    fn x(&self) -> f64;
    /// Its y.
    fn y(&self) -> f64;
    /// The half-length of its error bar, if it has one.
    fn y_err(&self) -> Option<f64>;
    /// Whether its marker is filled, in a series with [`Fill::PerPoint`].
    fn filled(&self) -> bool;
    /// Whether it is drawn faded.
    fn faded(&self) -> bool;
}

/// A plain point: x, y and an optional error bar, filled, never faded (the
/// points of the run and throughput figures).
pub(super) struct Point {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) err: Option<f64>,
}

impl Plotted for Point {
    fn x(&self) -> f64 {
        self.x
    }
    fn y(&self) -> f64 {
        self.y
    }
    fn y_err(&self) -> Option<f64> {
        self.err
    }
    fn filled(&self) -> bool {
        true
    }
    fn faded(&self) -> bool {
        false
    }
}

/// A number to `digits` significant digits, without trailing zeros.
pub(super) fn sig(v: f64, digits: i32) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let d = (digits - 1 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.d$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Unicode superscript of an integer (`-4` → `⁻⁴`).
fn superscript(n: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut s = String::new();
    if n < 0 {
        s.push('⁻');
    }
    for c in n.unsigned_abs().to_string().chars() {
        s.push(DIGITS[c.to_digit(10).unwrap_or(0) as usize]);
    }
    s
}

/// `m × 10^e` in Unicode (`2×10⁻³`, `10⁻⁵`), with up to three significant
/// digits in the mantissa.
pub(super) fn fmt_sci(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let mut e = v.abs().log10().floor() as i32;
    let mut m = v / 10f64.powi(e);
    if (m.abs() * 100.0).round() >= 1000.0 {
        e += 1;
        m /= 10.0;
    }
    let m = sig(m, 3);
    let sign = if v < 0.0 { "−" } else { "" };
    match m.trim_start_matches('-') {
        "1" => format!("{sign}10{}", superscript(e)),
        mm => format!("{sign}{mm}×10{}", superscript(e)),
    }
}

// ---------------------------------------------------------------------------
// Figure descriptions, independent of the backend.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Shape {
    Circle,
    Square,
    TriangleUp,
    Diamond,
    TriangleDown,
}

/// A series' colour and marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Style {
    pub(super) colour: RGBColor,
    pub(super) shape: Shape,
}

impl Style {
    /// The n-th style: 7 colours times 5 shapes give 35 distinct pairs.
    pub(super) fn nth(i: usize) -> Style {
        const SHAPES: [Shape; 5] = [
            Shape::Circle,
            Shape::Square,
            Shape::TriangleUp,
            Shape::Diamond,
            Shape::TriangleDown,
        ];
        Style {
            colour: PALETTE[i % PALETTE.len()],
            shape: SHAPES[i % SHAPES.len()],
        }
    }
}

/// How a series' markers are filled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Fill {
    /// As each point says ([`Plotted::filled`]); the legend's sample as the
    /// first point says.
    PerPoint,
    Always,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Mode {
    /// Markers with error bars, joined by a thin line.
    Points,
    /// A curve without markers.
    Curve,
}

/// One series of points (or one curve) of a panel.
pub(super) struct Series<P> {
    pub(super) label: String,
    pub(super) style: Style,
    pub(super) fill: Fill,
    pub(super) mode: Mode,
    pub(super) points: Vec<P>,
    pub(super) in_legend: bool,
    /// Join the markers by a thin line (a guide to the eye).
    pub(super) join: bool,
}

/// A straight guide line in the plot's (log) coordinates: `y = amp x^slope`
/// on log-log axes, drawn across the whole x range.
pub(super) struct Guide {
    pub(super) label: String,
    pub(super) amp: f64,
    pub(super) slope: f64,
}

/// An axis of a panel.
#[derive(Clone, Debug)]
pub(super) struct Axis {
    /// Label markup: `^{..}` superscript, `_{..}` subscript.
    pub(super) label: String,
    pub(super) log: bool,
    /// Fixed range (data units), else from the data.
    pub(super) range: Option<(f64, f64)>,
}

impl Axis {
    pub(super) fn log(label: &str) -> Axis {
        Axis {
            label: label.into(),
            log: true,
            range: None,
        }
    }
    pub(super) fn lin(label: &str) -> Axis {
        Axis {
            label: label.into(),
            log: false,
            range: None,
        }
    }
    fn to_display(&self, v: f64) -> f64 {
        if self.log {
            v.log10()
        } else {
            v
        }
    }
    fn to_data(&self, d: f64) -> f64 {
        if self.log {
            10f64.powf(d)
        } else {
            d
        }
    }
}

/// Where a panel's legend goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum LegendAt {
    /// A column right of the plot.
    Right,
    /// Inside the plot, top right.
    InsideTopRight,
}

/// One plot: axes, series, guide lines, legend.
pub(super) struct Panel<P> {
    pub(super) title: String,
    pub(super) x: Axis,
    pub(super) y: Axis,
    pub(super) series: Vec<Series<P>>,
    pub(super) guides: Vec<Guide>,
    /// A horizontal reference line at this y (data units).
    pub(super) hline: Option<f64>,
    pub(super) legend: LegendAt,
    /// Short lines under the legend.
    pub(super) legend_notes: Vec<String>,
    /// Drawn in the middle instead of a plot (nothing to plot).
    pub(super) message: Option<String>,
}

impl<P> Panel<P> {
    pub(super) fn new(title: String, x: Axis, y: Axis) -> Panel<P> {
        Panel {
            title,
            x,
            y,
            series: Vec::new(),
            guides: Vec::new(),
            hline: None,
            legend: LegendAt::Right,
            legend_notes: Vec::new(),
            message: None,
        }
    }
}

/// A CSV beside the figure.
pub(super) struct Csv {
    pub(super) name: String,
    pub(super) text: String,
}

/// A figure: panels side by side, the CSVs written beside it, and notes
/// for the user.
pub(super) struct Figure<P> {
    pub(super) name: &'static str,
    /// Size in SVG units.
    pub(super) size: (f64, f64),
    /// Side by side, with their share of the width.
    pub(super) panels: Vec<(Panel<P>, f64)>,
    pub(super) csvs: Vec<Csv>,
    pub(super) notes: Vec<String>,
}

/// One row of a `NAME_lines.csv`: an end point of a guide line as drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct LineRow {
    /// The line's label, markup removed.
    pub(super) line: String,
    pub(super) x: Option<Sci>,
    pub(super) y: Option<Sci>,
}

/// The guide lines as drawn: their end points across the panel's x range,
/// clipped to its y range.
pub(super) fn guides_csv<P: Plotted>(panel: &Panel<P>) -> Option<String> {
    if panel.guides.is_empty() {
        return None;
    }
    let (xr, yr) = panel_ranges(panel)?;
    let mut rows = Vec::new();
    for g in &panel.guides {
        if let Some(((x0, y0), (x1, y1))) = guide_segment(panel, g, xr, yr) {
            for (x, y) in [(x0, y0), (x1, y1)] {
                rows.push(LineRow {
                    line: plain_label(&g.label),
                    x: Sci::finite(panel.x.to_data(x)),
                    y: Sci::finite(panel.y.to_data(y)),
                });
            }
        }
    }
    table::write_rows(&rows)
        .ok()
        .and_then(|b| String::from_utf8(b).ok())
}

/// A label without its markup (the braces of `^{..}` and `_{..}`), as a
/// table cell has it.
pub(super) fn plain_label(label: &str) -> String {
    label.chars().filter(|c| !matches!(c, '{' | '}')).collect()
}

// ---------------------------------------------------------------------------
// Output.

/// Registers the embedded font with plotters (once).
pub(super) fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
            && plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        bail!("the embedded font (DejaVuSans.ttf) could not be loaded")
    }
}

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e:?}")
}

/// Writes `NAME.svg`, `NAME.png` and the figure's CSVs; returns their paths.
pub(super) fn write_figure<P: Plotted>(fig: &Figure<P>, out: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let svg = out.join(format!("{}.svg", fig.name));
    {
        let size = (fig.size.0.round() as u32, fig.size.1.round() as u32);
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        let s = Sz {
            k: 1.0,
            per_glyph: false,
        };
        draw_figure(&root, fig, s)?;
        root.present().map_err(draw_err)?;
    }
    files.push(svg);
    let png = out.join(format!("{}.png", fig.name));
    {
        let size = (
            (fig.size.0 * PNG_SCALE).round() as u32,
            (fig.size.1 * PNG_SCALE).round() as u32,
        );
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        let s = Sz {
            k: PNG_SCALE,
            per_glyph: true,
        };
        draw_figure(&root, fig, s)?;
        root.present().map_err(draw_err)?;
    }
    files.push(png);
    for csv in &fig.csvs {
        let path = out.join(&csv.name);
        std::fs::write(&path, &csv.text)
            .with_context(|| format!("cannot write {}", path.display()))?;
        files.push(path);
    }
    Ok(files)
}

// ---------------------------------------------------------------------------
// Drawing.

/// Sizes scaled to the backend (1 for SVG, [`PNG_SCALE`] for PNG).
#[derive(Clone, Copy)]
struct Sz {
    k: f64,
    /// Draw text glyph by glyph (the bitmap backend).
    per_glyph: bool,
}

impl Sz {
    fn px(self, v: f64) -> i32 {
        (v * self.k).round() as i32
    }
    fn f(self, v: f64) -> f64 {
        v * self.k
    }
}

const TITLE: f64 = 19.0;
const AXIS_TITLE: f64 = 22.0;
const TICK: f64 = 17.0;
const LEGEND: f64 = 15.5;

fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FONT_FAMILY, size).into_font()).color(&BLACK)
}

fn draw_figure<DB: DrawingBackend, P: Plotted>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure<P>,
    s: Sz,
) -> Result<()> {
    root.fill(&WHITE).map_err(draw_err)?;
    let (w, _) = root.dim_in_pixel();
    let mut x0 = 0;
    for (i, (panel, share)) in fig.panels.iter().enumerate() {
        let width = if i + 1 == fig.panels.len() {
            w as i32 - x0
        } else {
            (w as f64 * share).round() as i32
        };
        let area = root
            .clone()
            .shrink((x0, 0), (width as u32, root.dim_in_pixel().1));
        draw_panel(root, &area, panel, s)?;
        x0 += width;
    }
    Ok(())
}
/// Draws one marker centred at pixel `c`.
fn draw_marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    c: (i32, i32),
    shape: Shape,
    colour: RGBAColor,
    filled: bool,
    r: f64,
    s: Sz,
) -> Result<()> {
    let stroke = ShapeStyle {
        color: colour,
        filled: false,
        stroke_width: s.px(1.6).max(1) as u32,
    };
    // Open markers are filled white, hiding the error bar inside them.
    let fill = ShapeStyle {
        color: if filled { colour } else { WHITE.to_rgba() },
        filled: true,
        stroke_width: 1,
    };
    let ri = r.round() as i32;
    let poly = |pts: &[(f64, f64)]| -> Vec<(i32, i32)> {
        pts.iter()
            .map(|(x, y)| (c.0 + (x * r).round() as i32, c.1 + (y * r).round() as i32))
            .collect()
    };
    let outline = match shape {
        Shape::Circle => {
            area.draw(&Circle::new(c, ri, fill)).map_err(draw_err)?;
            area.draw(&Circle::new(c, ri, stroke)).map_err(draw_err)?;
            return Ok(());
        }
        Shape::Square => poly(&[(-0.85, -0.85), (0.85, -0.85), (0.85, 0.85), (-0.85, 0.85)]),
        Shape::TriangleUp => poly(&[(0.0, -1.15), (1.05, 0.75), (-1.05, 0.75)]),
        Shape::TriangleDown => poly(&[(0.0, 1.15), (1.05, -0.75), (-1.05, -0.75)]),
        Shape::Diamond => poly(&[(0.0, -1.2), (1.0, 0.0), (0.0, 1.2), (-1.0, 0.0)]),
    };
    area.draw(&Polygon::new(outline.clone(), fill))
        .map_err(draw_err)?;
    let mut closed = outline.clone();
    closed.push(outline[0]);
    area.draw(&PathElement::new(closed, stroke))
        .map_err(draw_err)?;
    Ok(())
}

/// One legend entry's sample.
enum Sample {
    Marker(Style, bool),
    Curve(RGBColor),
    Guide,
}

fn legend_entries<P: Plotted>(panel: &Panel<P>) -> Vec<(Sample, String)> {
    let mut v = Vec::new();
    for sr in panel.series.iter().filter(|s| s.in_legend) {
        let sample = match sr.mode {
            Mode::Curve => Sample::Curve(sr.style.colour),
            Mode::Points => {
                let filled = match sr.fill {
                    Fill::Always => true,
                    Fill::PerPoint => sr.points.first().is_some_and(|r| r.filled()),
                };
                Sample::Marker(sr.style, filled)
            }
        };
        v.push((sample, sr.label.clone()));
    }
    for g in &panel.guides {
        v.push((Sample::Guide, g.label.clone()));
    }
    v
}

fn draw_sample<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    sample: &Sample,
    (x, y): (i32, i32),
    s: Sz,
) -> Result<()> {
    let half = s.px(14.0);
    match sample {
        Sample::Marker(style, filled) => draw_marker(
            root,
            (x, y),
            style.shape,
            style.colour.to_rgba(),
            *filled,
            s.f(5.0),
            s,
        ),
        Sample::Curve(c) => root
            .draw(&PathElement::new(
                vec![(x - half, y), (x + half, y)],
                c.stroke_width(s.px(2.2) as u32),
            ))
            .map_err(draw_err),
        Sample::Guide => root
            .draw(&DashedPathElement::new(
                vec![(x - half, y), (x + half, y)],
                s.px(7.0),
                s.px(4.0),
                GUIDE.stroke_width(s.px(1.8) as u32),
            ))
            .map_err(draw_err),
    }
}

/// The width a right-hand legend needs.
fn legend_width<P: Plotted>(panel: &Panel<P>, s: Sz) -> i32 {
    let size = s.f(LEGEND);
    let texts = legend_entries(panel)
        .into_iter()
        .map(|(_, t)| t)
        .chain(panel.legend_notes.iter().cloned());
    let widest = texts.map(|t| rich_width(&t, size)).max().unwrap_or(0);
    widest + s.px(58.0)
}

fn draw_legend<DB: DrawingBackend, P: Plotted>(
    root: &DrawingArea<DB, Shift>,
    panel: &Panel<P>,
    (x, y): (i32, i32),
    s: Sz,
) -> Result<()> {
    let size = s.f(LEGEND);
    let line = s.px(LEGEND * 1.45);
    let mut y = y + line / 2;
    for (sample, text) in legend_entries(panel) {
        draw_sample(root, &sample, (x + s.px(16.0), y), s)?;
        let label = Label::new(&text, size);
        draw_label(root, label, x + s.px(38.0), y + s.px(LEGEND * 0.36), s)?;
        y += line;
    }
    y += line / 3;
    for note in &panel.legend_notes {
        let label = Label::new(note, size * 0.95).colour(GREY);
        draw_label(root, label, x + s.px(4.0), y + s.px(LEGEND * 0.36), s)?;
        y += line;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend, P: Plotted>(
    root: &DrawingArea<DB, Shift>,
    area: &DrawingArea<DB, Shift>,
    panel: &Panel<P>,
    s: Sz,
) -> Result<()> {
    let (ax, ay) = area.get_pixel_range();
    let title_h = s.px(44.0);
    let title = Label::new(&panel.title, s.f(TITLE)).align(HPos::Center);
    draw_label(
        root,
        title,
        (ax.start + ax.end) / 2,
        ay.start + s.px(30.0),
        s,
    )?;
    let ranges = panel_ranges(panel);
    let Some(((x0, x1), (y0, y1))) = ranges.filter(|_| panel.message.is_none()) else {
        let msg = panel.message.clone().unwrap_or_else(|| "no data".into());
        let label = Label::new(&msg, s.f(AXIS_TITLE))
            .align(HPos::Center)
            .colour(GREY);
        draw_label(
            root,
            label,
            (ax.start + ax.end) / 2,
            (ay.start + ay.end) / 2,
            s,
        )?;
        return Ok(());
    };
    let legend_w = match panel.legend {
        LegendAt::Right => legend_width(panel, s),
        LegendAt::InsideTopRight => 0,
    };
    let (xt, xm) = ticks(&panel.x, (x0, x1));
    let (yt, ym) = ticks(&panel.y, (y0, y1));
    let xstep = xt.windows(2).map(|w| w[1] - w[0]).next().unwrap_or(1.0);
    let ystep = yt.windows(2).map(|w| w[1] - w[0]).next().unwrap_or(1.0);
    let y_label_w = yt
        .iter()
        .map(|t| rich_width(&tick_label(&panel.y, *t, ystep), s.f(TICK)))
        .max()
        .unwrap_or(0)
        + s.px(14.0);
    let y_area = y_label_w + s.px(AXIS_TITLE * 1.6);
    let x_area = s.px(TICK * 1.6 + AXIS_TITLE * 1.7);
    // Tick labels are drawn below, as our own text.
    let no_label = |_: &f64| String::new();
    let mut chart = ChartBuilder::on(area)
        .margin_top(title_h)
        .margin_right(s.px(18.0) + legend_w)
        .margin_left(s.px(8.0))
        .margin_bottom(s.px(6.0))
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(
            TickedAxis::new((x0, x1), xt.clone(), xm),
            TickedAxis::new((y0, y1), yt.clone(), ym),
        )
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(222, 222, 222).stroke_width(1))
        .light_line_style(RGBColor(243, 243, 243).stroke_width(1))
        .axis_style(BLACK.stroke_width(s.px(1.2).max(1) as u32))
        .label_style(font(s.f(TICK)))
        .set_all_tick_mark_size(s.px(6.0))
        .x_label_formatter(&no_label)
        .y_label_formatter(&no_label)
        .draw()
        .map_err(draw_err)?;
    let plot = chart.plotting_area();
    let (px, py) = plot.get_pixel_range();
    // A frame on all four sides.
    root.draw(&Rectangle::new(
        [(px.start, py.start), (px.end - 1, py.end - 1)],
        BLACK.stroke_width(s.px(1.2).max(1) as u32),
    ))
    .map_err(draw_err)?;
    let to_px = |x: f64, y: f64| chart.backend_coord(&(x, y));
    // Tick labels.
    let tick = s.f(TICK);
    for t in &xt {
        let text = tick_label(&panel.x, *t, xstep);
        let label = Label::new(&text, tick).align(HPos::Center);
        let base = py.end + s.px(6.0 + 6.0) + s.px(TICK * 0.76);
        draw_label(root, label, to_px(*t, y0).0, base, s)?;
    }
    for t in &yt {
        let text = tick_label(&panel.y, *t, ystep);
        let label = Label::new(&text, tick).align(HPos::Right);
        let base = to_px(x0, *t).1 + s.px(TICK * 0.36);
        draw_label(root, label, px.start - s.px(6.0 + 6.0), base, s)?;
    }
    // Axis titles.
    let x_title = Label::new(&panel.x.label, s.f(AXIS_TITLE)).align(HPos::Center);
    let base = py.end + x_area - s.px(AXIS_TITLE * 0.45);
    draw_label(root, x_title, (px.start + px.end) / 2, base, s)?;
    let y_title = Label::new(&panel.y.label, s.f(AXIS_TITLE))
        .align(HPos::Center)
        .vertical();
    let base = px.start - y_area + s.px(AXIS_TITLE * 1.05);
    draw_label(root, y_title, (py.start + py.end) / 2, base, s)?;
    // Reference line.
    if let Some(h) = panel.hline {
        let yh = panel.y.to_display(h);
        if yh > y0 && yh < y1 {
            root.draw(&PathElement::new(
                vec![to_px(x0, yh), to_px(x1, yh)],
                GREY.stroke_width(1),
            ))
            .map_err(draw_err)?;
        }
    }
    // Guide lines under the data.
    for g in &panel.guides {
        if let Some((a, b)) = guide_segment(panel, g, (x0, x1), (y0, y1)) {
            root.draw(&DashedPathElement::new(
                vec![to_px(a.0, a.1), to_px(b.0, b.1)],
                s.px(9.0),
                s.px(5.0),
                GUIDE.stroke_width(s.px(1.8) as u32),
            ))
            .map_err(draw_err)?;
        }
    }
    let inside = |x: f64, y: f64| x >= x0 && x <= x1 && y >= y0 && y <= y1;
    for sr in &panel.series {
        let pts: Vec<(f64, f64, &P)> = sr
            .points
            .iter()
            .filter(|r| (!panel.x.log || r.x() > 0.0) && (!panel.y.log || r.y() > 0.0))
            .map(|r| (panel.x.to_display(r.x()), panel.y.to_display(r.y()), r))
            .collect();
        let colour = sr.style.colour;
        // Joining line (guide to the eye) or the curve itself.
        let (width, alpha) = match sr.mode {
            Mode::Curve => (s.px(2.2), 1.0),
            Mode::Points => (s.px(1.0).max(1), 0.45),
        };
        let joined = if sr.join || sr.mode == Mode::Curve {
            pts.len()
        } else {
            0
        };
        for w in pts[..joined].windows(2) {
            if let Some((a, b)) =
                clip_segment((w[0].0, w[0].1), (w[1].0, w[1].1), (x0, x1), (y0, y1))
            {
                root.draw(&PathElement::new(
                    vec![to_px(a.0, a.1), to_px(b.0, b.1)],
                    colour.mix(alpha).stroke_width(width as u32),
                ))
                .map_err(draw_err)?;
            }
        }
        if sr.mode == Mode::Curve {
            continue;
        }
        for &(x, y, r) in &pts {
            if !inside(x, y) {
                continue;
            }
            let faded = r.faded();
            let c = if faded {
                colour.mix(0.3)
            } else {
                colour.to_rgba()
            };
            if let Some(e) = r.y_err() {
                let (lo, hi) = (r.y() - e, r.y() + e);
                let dlo = if panel.y.log {
                    if lo > 0.0 {
                        lo.log10()
                    } else {
                        f64::NEG_INFINITY
                    }
                } else {
                    lo
                };
                let dhi = panel.y.to_display(hi);
                let (clo, chi) = (dlo.max(y0), dhi.min(y1));
                if chi > clo {
                    let (pa, pb) = (to_px(x, clo), to_px(x, chi));
                    let st = ShapeStyle {
                        color: c,
                        filled: false,
                        stroke_width: s.px(1.2).max(1) as u32,
                    };
                    root.draw(&PathElement::new(vec![pa, pb], st))
                        .map_err(draw_err)?;
                    let cap = s.px(3.5);
                    for (end, clipped) in [(pa, dlo < y0), (pb, dhi > y1)] {
                        if !clipped {
                            root.draw(&PathElement::new(
                                vec![(end.0 - cap, end.1), (end.0 + cap, end.1)],
                                st,
                            ))
                            .map_err(draw_err)?;
                        }
                    }
                }
            }
            let filled = match sr.fill {
                Fill::Always => true,
                Fill::PerPoint => r.filled(),
            };
            draw_marker(root, to_px(x, y), sr.style.shape, c, filled, s.f(5.0), s)?;
        }
    }
    // Legend.
    match panel.legend {
        LegendAt::Right => draw_legend(root, panel, (px.end + s.px(18.0), py.start), s)?,
        LegendAt::InsideTopRight => {
            let w = legend_width(panel, s);
            draw_legend(root, panel, (px.end - w, py.start + s.px(6.0)), s)?;
        }
    }
    Ok(())
}
