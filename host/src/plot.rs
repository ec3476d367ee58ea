//! The paper's figures from a sweep: `shearjam plot`.
//!
//! This module owns the drawing of Olsson & Teitel's Figs. 1a, 1b, 2, 3 and 4
//! from a sweep table ([`crate::table`]), the collapse fit that the analysis
//! wrote ([`CollapseFit`]) and each point's `gx.csv`. Every figure is written
//! as SVG and PNG, and beside it the CSV of exactly the numbers it plots, so it
//! can be redrawn elsewhere (matplotlib, gnuplot).
//!
//! Text is drawn with DejaVu Sans embedded in the binary (`host/assets/`,
//! through plotters' `ab_glyph` feature): no system font, fontconfig or
//! freetype is needed at build or run time. Colours are Okabe & Ito's
//! colour-blind-safe set (its yellow left out: too pale on white), combined
//! with five marker shapes.
//!
//! What is drawn:
//! - jammed points and points without a positive `inv_eta` never are (they are
//!   counted in the notes);
//! - Figs. 2, 3 and 4 use, at each density, the largest N that has drawable
//!   points (the paper's "systems large enough that finite size effects are
//!   negligible"); one density keeps one colour and marker in all three;
//! - with a fit, points above `rho_c` are filled and points below are open;
//!   points the fit did not use are drawn faded in Fig. 3.

use crate::table::{CollapseFit, Estimate, Point};
use ab_glyph::{Font, FontRef, ScaleFont};
use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, FontTransform};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The embedded font (DejaVu Sans 2.37; licence in `host/assets/`).
const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The font family every text uses. Registered under this name, so that the
/// SVG files ask for DejaVu Sans first and the viewer's sans-serif after it.
pub const FONT_FAMILY: &str = "DejaVu Sans, sans-serif";

/// The figures, in the order they are drawn.
pub const FIGURES: [&str; 5] = ["fig1a", "fig1b", "fig2", "fig3", "fig4"];

/// Figure size in SVG units; the PNG has [`PNG_SCALE`] times as many pixels.
const BASE: (f64, f64) = (1000.0, 680.0);
/// Pixels per SVG unit in the PNG files.
const PNG_SCALE: f64 = 1.5;

/// Okabe & Ito's palette without its yellow, ordered so that neighbours
/// contrast: blue, vermillion, bluish green, reddish purple, orange, sky
/// blue, black.
const PALETTE: [RGBColor; 7] = [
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

/// What `shearjam plot` did: the files written and notes for the user.
#[derive(Clone, Debug, Default)]
pub struct PlotReport {
    /// Every file written (SVG, PNG and CSV), in order.
    pub files: Vec<PathBuf>,
    /// One line each: what was left out and why, figures skipped.
    pub notes: Vec<String>,
}

/// Draws all figures into `out` (created), prints the notes to stdout, and
/// returns the files written. See [`plot_figures`].
pub fn plot_all(
    sweep_dir: &Path,
    points: &[Point],
    fit: Option<&CollapseFit>,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let report = plot_figures(sweep_dir, points, fit, out)?;
    for note in &report.notes {
        println!("plot: {note}");
    }
    Ok(report.files)
}

/// Draws the figures into `out` (created if needed) from the table `points`
/// of the sweep in `sweep_dir` (where each point's `dir` holds its
/// `gx.csv`) and the collapse fit, if any. Without a fit, Figs. 1b, 3 and 4
/// are skipped (with a note) and Figs. 1a and 2 are drawn without the fitted
/// lines.
pub fn plot_figures(
    sweep_dir: &Path,
    points: &[Point],
    fit: Option<&CollapseFit>,
    out: &Path,
) -> Result<PlotReport> {
    register_font()?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the figure directory {}", out.display()))?;
    let mut report = PlotReport::default();
    let data = Data::new(points, fit);
    report.notes.push(data.summary_note());

    let figures: Vec<Result<Figure, String>> = vec![
        fig1a(&data),
        fig1b(&data),
        fig2(&data),
        fig3(&data),
        fig4(&data, sweep_dir),
    ];
    for figure in figures {
        match figure {
            Ok(fig) => {
                report.notes.extend(fig.notes.iter().cloned());
                report.files.extend(write_figure(&fig, out)?);
            }
            Err(skipped) => report.notes.push(skipped),
        }
    }
    Ok(report)
}

// ---------------------------------------------------------------------------
// The data: which points each figure draws.

/// Which side of `rho_c` a point is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Branch {
    Below,
    Above,
    At,
    /// No fit, so no `rho_c`.
    Unknown,
}

impl Branch {
    fn of(rho: f64, fit: Option<&CollapseFit>) -> Branch {
        match fit {
            None => Branch::Unknown,
            Some(f) if rho > f.rho_c.value => Branch::Above,
            Some(f) if rho < f.rho_c.value => Branch::Below,
            Some(_) => Branch::At,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Branch::Below => "below",
            Branch::Above => "above",
            Branch::At => "at",
            Branch::Unknown => "",
        }
    }
}

/// One plotted point: its table identity and its plotted coordinates.
#[derive(Clone, Debug)]
struct Row {
    index: usize,
    rho: f64,
    sigma: f64,
    n: usize,
    branch: Branch,
    x: f64,
    y: f64,
    y_err: Option<f64>,
    /// Used by the fit (Fig. 3 only; `None` elsewhere).
    used: Option<bool>,
}

impl Row {
    fn new(p: &Point, fit: Option<&CollapseFit>, x: f64, y: f64, y_err: Option<f64>) -> Row {
        Row {
            index: p.index,
            rho: p.rho,
            sigma: p.sigma,
            n: p.n,
            branch: Branch::of(p.rho, fit),
            x,
            y,
            y_err: y_err.filter(|e| e.is_finite() && *e >= 0.0),
            used: None,
        }
    }
}

/// The table split into what can be drawn and what cannot.
struct Data<'a> {
    fit: Option<&'a CollapseFit>,
    /// The whole table.
    all: &'a [Point],
    /// Not jammed, with a finite positive inv_eta.
    drawable: Vec<&'a Point>,
    total: usize,
    jammed: usize,
    no_inv_eta: usize,
    /// Distinct densities of the drawable points, sorted: the index of a
    /// density here is its series style in Figs. 2-4.
    rhos: Vec<f64>,
    /// Decimals that tell every density apart.
    rho_decimals: usize,
}

impl<'a> Data<'a> {
    fn new(points: &'a [Point], fit: Option<&'a CollapseFit>) -> Data<'a> {
        let jammed = points.iter().filter(|p| p.jammed).count();
        let drawable: Vec<&Point> = points
            .iter()
            .filter(|p| !p.jammed && p.inv_eta.is_some_and(|v| v.is_finite() && v > 0.0))
            .collect();
        let no_inv_eta = points.len() - jammed - drawable.len();
        let rhos = distinct(drawable.iter().map(|p| p.rho));
        let rho_decimals = decimals_to_tell_apart(&rhos);
        Data {
            fit,
            all: points,
            drawable,
            total: points.len(),
            jammed,
            no_inv_eta,
            rhos,
            rho_decimals,
        }
    }

    fn summary_note(&self) -> String {
        format!(
            "{} points in the table: {} drawable, {} jammed and {} without a positive inv_eta not drawn",
            self.total,
            self.drawable.len(),
            self.jammed,
            self.no_inv_eta
        )
    }

    fn rho_style(&self, rho: f64) -> Style {
        let i = self.rhos.iter().position(|r| same(*r, rho)).unwrap_or(0);
        Style::nth(i)
    }

    fn rho_label(&self, rho: f64) -> String {
        // At least the decimals that tell the densities apart, and as many
        // as this density needs to be written exactly.
        let d = (self.rho_decimals..=6)
            .find(|&d| (format!("{rho:.d$}").parse::<f64>().unwrap_or(0.0) - rho).abs() < 1e-9)
            .unwrap_or(6);
        format!("ρ = {rho:.d$}")
    }

    /// At each density, the drawable points of the largest N there.
    fn largest_n_per_rho(&self) -> Vec<&'a Point> {
        let mut best: Vec<(f64, usize)> = Vec::new();
        for p in &self.drawable {
            match best.iter_mut().find(|(r, _)| same(*r, p.rho)) {
                Some((_, n)) => *n = (*n).max(p.n),
                None => best.push((p.rho, p.n)),
            }
        }
        self.drawable
            .iter()
            .copied()
            .filter(|p| best.iter().any(|(r, n)| same(*r, p.rho) && *n == p.n))
            .collect()
    }

    fn jammed_note(&self) -> Option<String> {
        (self.jammed > 0).then(|| format!("{} jammed points not shown", self.jammed))
    }
}

/// Same value up to rounding in the table.
fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// Sorted distinct values (up to [`same`]).
fn distinct(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| same(*a, *b));
    v
}

fn decimals_to_tell_apart(values: &[f64]) -> usize {
    (3..=6)
        .find(|&d| {
            let s: Vec<String> = values.iter().map(|v| format!("{v:.d$}")).collect();
            s.windows(2).all(|w| w[0] != w[1])
        })
        .unwrap_or(6)
}

/// The amplitude `A` of `y = A x^slope` that best fits `(x, y)` in log space.
fn amplitude(pts: impl Iterator<Item = (f64, f64)>, slope: f64) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (x, y) in pts.filter(|(x, y)| *x > 0.0 && *y > 0.0) {
        sum += y.ln() - slope * x.ln();
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).exp())
}

/// The ratio `a / b` of two estimates, with its error (uncorrelated).
fn ratio(a: Estimate, b: Estimate) -> Estimate {
    let value = a.value / b.value;
    let rel = ((a.err / a.value).powi(2) + (b.err / b.value).powi(2)).sqrt();
    Estimate {
        value,
        err: (value * rel).abs(),
    }
}

/// `value ± err` with the error to two significant digits.
fn fmt_estimate(e: Estimate) -> String {
    if !(e.err.is_finite() && e.err > 0.0) {
        return sig(e.value, 4);
    }
    let d = (1 - e.err.log10().floor() as i32).max(0) as usize;
    format!("{:.d$} ± {:.d$}", e.value, e.err)
}

/// A number to `digits` significant digits, without trailing zeros.
fn sig(v: f64, digits: i32) -> String {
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
fn fmt_sci(v: f64) -> String {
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
enum Shape {
    Circle,
    Square,
    TriangleUp,
    Diamond,
    TriangleDown,
}

/// A series' colour and marker.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Style {
    colour: RGBColor,
    shape: Shape,
}

impl Style {
    /// The n-th style: 7 colours times 5 shapes give 35 distinct pairs.
    fn nth(i: usize) -> Style {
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
enum Fill {
    /// Filled above `rho_c`, open below (and open without a fit).
    ByBranch,
    Always,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// Markers with error bars, joined by a thin line.
    Points,
    /// A curve without markers.
    Curve,
}

struct Series {
    label: String,
    style: Style,
    fill: Fill,
    mode: Mode,
    rows: Vec<Row>,
    in_legend: bool,
    /// Join the markers by a thin line (a guide to the eye).
    join: bool,
}

/// A straight guide line in the plot's (log) coordinates: `y = amp x^slope`
/// on log-log axes, drawn across the whole x range.
struct Guide {
    label: String,
    amp: f64,
    slope: f64,
}

#[derive(Clone, Debug)]
struct Axis {
    /// Label markup: `^{..}` superscript, `_{..}` subscript.
    label: String,
    log: bool,
    /// Fixed range (data units), else from the data.
    range: Option<(f64, f64)>,
}

impl Axis {
    fn log(label: &str) -> Axis {
        Axis {
            label: label.into(),
            log: true,
            range: None,
        }
    }
    fn lin(label: &str) -> Axis {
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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LegendAt {
    /// A column right of the plot.
    Right,
    /// Inside the plot, top right.
    InsideTopRight,
}

struct Panel {
    title: String,
    x: Axis,
    y: Axis,
    series: Vec<Series>,
    guides: Vec<Guide>,
    /// A horizontal reference line at this y (data units).
    hline: Option<f64>,
    legend: LegendAt,
    /// Short lines under the legend.
    legend_notes: Vec<String>,
    /// Drawn in the middle instead of a plot (nothing to plot).
    message: Option<String>,
}

impl Panel {
    fn new(title: String, x: Axis, y: Axis) -> Panel {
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
struct Csv {
    name: String,
    text: String,
}

struct Figure {
    name: &'static str,
    /// Size in SVG units.
    size: (f64, f64),
    /// Side by side, with their share of the width.
    panels: Vec<(Panel, f64)>,
    csvs: Vec<Csv>,
    notes: Vec<String>,
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:e}")
    } else {
        String::new()
    }
}

fn rows_csv(rows: &[&Row], with_used: bool) -> String {
    let mut s = String::from("index,rho,sigma,n,branch,x,y,y_err");
    s.push_str(if with_used { ",used\n" } else { "\n" });
    for r in rows {
        let _ = write!(
            s,
            "{},{},{},{},{},{},{},{}",
            r.index,
            num(r.rho),
            num(r.sigma),
            r.n,
            r.branch.name(),
            num(r.x),
            num(r.y),
            r.y_err.map(num).unwrap_or_default()
        );
        if with_used {
            let _ = write!(s, ",{}", r.used.map(|u| u.to_string()).unwrap_or_default());
        }
        s.push('\n');
    }
    s
}

fn panel_rows(panel: &Panel) -> Vec<&Row> {
    panel
        .series
        .iter()
        .filter(|s| s.mode == Mode::Points)
        .flat_map(|s| s.rows.iter())
        .collect()
}

/// The guide lines as drawn: their end points across the panel's x range,
/// clipped to its y range.
fn guides_csv(panel: &Panel) -> Option<String> {
    if panel.guides.is_empty() {
        return None;
    }
    let (xr, yr) = panel_ranges(panel)?;
    let mut s = String::from("line,x,y\n");
    for g in &panel.guides {
        if let Some(((x0, y0), (x1, y1))) = guide_segment(panel, g, xr, yr) {
            for (x, y) in [(x0, y0), (x1, y1)] {
                let _ = writeln!(
                    s,
                    "{},{},{}",
                    csv_text(&g.label),
                    num(panel.x.to_data(x)),
                    num(panel.y.to_data(y))
                );
            }
        }
    }
    Some(s)
}

/// The CSVs beside a panel of points: `NAME.csv` with the plotted rows and,
/// when the panel has guide lines, `NAME_lines.csv` with them as drawn.
fn panel_csvs(name: &str, panel: &Panel, rows: &[&Row], with_used: bool) -> Vec<Csv> {
    let mut csvs = vec![Csv {
        name: format!("{name}.csv"),
        text: rows_csv(rows, with_used),
    }];
    if let Some(text) = guides_csv(panel) {
        csvs.push(Csv {
            name: format!("{name}_lines.csv"),
            text,
        });
    }
    csvs
}

/// A label as one CSV field (quoted when needed), markup removed.
fn csv_text(label: &str) -> String {
    let plain: String = label.chars().filter(|c| !matches!(c, '{' | '}')).collect();
    if plain.contains([',', '"']) {
        format!("\"{}\"", plain.replace('"', "\"\""))
    } else {
        plain
    }
}

// ---------------------------------------------------------------------------
// The five figures.

fn fig1a(data: &Data) -> Result<Figure, String> {
    let sigmas = distinct(data.drawable.iter().map(|p| p.sigma));
    let Some(&sigma) = sigmas.first() else {
        return Err("fig1a skipped: no drawable points".into());
    };
    let at: Vec<&Point> = data
        .drawable
        .iter()
        .copied()
        .filter(|p| same(p.sigma, sigma))
        .collect();
    let ns = distinct(at.iter().map(|p| p.n as f64));
    let mut panel = Panel::new(
        format!("(a) inverse viscosity at σ = {}", fmt_sci(sigma)),
        Axis::lin("ρ"),
        Axis::log("η^{−1}"),
    );
    for (i, n) in ns.iter().enumerate() {
        let mut rows: Vec<Row> = at
            .iter()
            .filter(|p| p.n as f64 == *n)
            .map(|p| Row::new(p, data.fit, p.rho, p.inv_eta.unwrap_or(0.0), p.inv_eta_err))
            .collect();
        rows.sort_by(|a, b| a.x.total_cmp(&b.x));
        panel.series.push(Series {
            label: format!("N = {n}"),
            style: Style::nth(i),
            fill: Fill::Always,
            mode: Mode::Points,
            rows,
            in_legend: true,
            join: true,
        });
    }
    let jammed_here = data
        .all
        .iter()
        .filter(|p| p.jammed && same(p.sigma, sigma))
        .count();
    if jammed_here > 0 {
        panel
            .legend_notes
            .push(format!("{jammed_here} jammed points not shown"));
    }
    let rows = panel_rows(&panel);
    let csv = rows_csv(&rows, false);
    let notes = vec![format!(
        "fig1a: {} points at sigma = {sigma:e} (the smallest sigma with drawable points), {} system sizes",
        rows.len(),
        ns.len()
    )];
    Ok(Figure {
        name: "fig1a",
        size: BASE,
        panels: vec![(panel, 1.0)],
        csvs: vec![Csv {
            name: "fig1a.csv".into(),
            text: csv,
        }],
        notes,
    })
}

fn fig1b(data: &Data) -> Result<Figure, String> {
    let Some(fit) = data.fit else {
        return Err(
            "fig1b skipped: it needs the collapse fit (--fit FIT.json) for rho_c and beta".into(),
        );
    };
    let rho_c = fit.rho_c.value;
    let sigmas = distinct(data.drawable.iter().map(|p| p.sigma));
    let Some(&sigma) = sigmas.first() else {
        return Err("fig1b skipped: no drawable points".into());
    };
    let at: Vec<&Point> = data
        .drawable
        .iter()
        .copied()
        .filter(|p| same(p.sigma, sigma) && p.rho < rho_c)
        .collect();
    if at.is_empty() {
        return Err(format!(
            "fig1b skipped: no drawable point below rho_c = {rho_c} at sigma = {sigma:e}"
        ));
    }
    let ns = distinct(at.iter().map(|p| p.n as f64));
    let mut panel = Panel::new(
        format!(
            "(b) η^{{−1}} against ρ_{{c}} − ρ at σ = {}, ρ_{{c}} = {}",
            fmt_sci(sigma),
            fmt_estimate(fit.rho_c)
        ),
        Axis::log("ρ_{c} − ρ"),
        Axis::log("η^{−1}"),
    );
    for (i, n) in ns.iter().enumerate() {
        let mut rows: Vec<Row> = at
            .iter()
            .filter(|p| p.n as f64 == *n)
            .map(|p| {
                Row::new(
                    p,
                    data.fit,
                    rho_c - p.rho,
                    p.inv_eta.unwrap_or(0.0),
                    p.inv_eta_err,
                )
            })
            .collect();
        rows.sort_by(|a, b| a.x.total_cmp(&b.x));
        panel.series.push(Series {
            label: format!("N = {n}"),
            style: Style::nth(i),
            fill: Fill::Always,
            mode: Mode::Points,
            rows,
            in_legend: true,
            join: true,
        });
    }
    // The line through the largest system's points, slope beta.
    let beta = fit.beta;
    let largest = panel.series.last().map(|s| &s.rows);
    if let Some(amp) = largest.and_then(|r| amplitude(r.iter().map(|r| (r.x, r.y)), beta.value)) {
        panel.guides.push(Guide {
            label: format!("slope β = {}", fmt_estimate(beta)),
            amp,
            slope: beta.value,
        });
    }
    let rows = panel_rows(&panel);
    let csvs = panel_csvs("fig1b", &panel, &rows, false);
    let notes = vec![format!(
        "fig1b: {} points below rho_c at sigma = {sigma:e}; the slope-beta line is fitted to the largest N's points",
        rows.len()
    )];
    Ok(Figure {
        name: "fig1b",
        size: BASE,
        panels: vec![(panel, 1.0)],
        csvs,
        notes,
    })
}

/// Series by density for Figs. 2-4, in density order.
fn by_rho(data: &Data, rows: Vec<Row>, fill: Fill) -> Vec<Series> {
    let mut groups: Vec<(f64, Vec<Row>)> = Vec::new();
    for r in rows {
        match groups.iter_mut().find(|(rho, _)| same(*rho, r.rho)) {
            Some((_, g)) => g.push(r),
            None => groups.push((r.rho, vec![r])),
        }
    }
    groups.sort_by(|a, b| a.0.total_cmp(&b.0));
    groups
        .into_iter()
        .map(|(rho, mut rows)| {
            rows.sort_by(|a, b| a.x.total_cmp(&b.x));
            let n = rows.first().map(|r| r.n).unwrap_or(0);
            Series {
                label: format!("{} (N={n})", data.rho_label(rho)),
                style: data.rho_style(rho),
                fill,
                mode: Mode::Points,
                rows,
                in_legend: true,
                join: true,
            }
        })
        .collect()
}

/// The branch key under the density legend.
fn branch_notes(data: &Data) -> Vec<String> {
    match data.fit {
        Some(f) => vec![
            format!("filled: ρ > ρ_{{c}} = {}", sig(f.rho_c.value, 5)),
            "open: ρ < ρ_{c}".into(),
        ],
        None => Vec::new(),
    }
}

/// The amplitude `A` of the critical power law `y = A sigma^slope` (at
/// `rho_c`; `Y = A z^slope` in the collapse, the same `A`), fitted to the
/// points nearest criticality: the fifth of `pts` (at least 3) with the
/// largest `z = sigma / |rho - rho_c|^Delta`. Returns `A` and how many
/// points set it.
fn critical_amplitude(
    pts: &[&Point],
    fit: &CollapseFit,
    y_of: impl Fn(&Point) -> Option<f64>,
    slope: f64,
) -> Option<(f64, usize)> {
    let mut zs: Vec<(f64, f64, f64)> = pts
        .iter()
        .filter_map(|p| {
            let d = (p.rho - fit.rho_c.value).abs();
            let y = y_of(p).filter(|y| y.is_finite() && *y > 0.0)?;
            (d > 0.0).then(|| (p.sigma / d.powf(fit.delta.value), p.sigma, y))
        })
        .collect();
    zs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let take = zs.len().div_ceil(5).max(3).min(zs.len());
    let amp = amplitude(zs[..take].iter().map(|&(_, s, y)| (s, y)), slope)?;
    Some((amp, take))
}

fn inv_xi(p: &Point) -> Option<f64> {
    p.xi.filter(|x| *x > 0.0).map(|x| 1.0 / x)
}

fn fig2(data: &Data) -> Result<Figure, String> {
    let pts = data.largest_n_per_rho();
    if pts.is_empty() {
        return Err("fig2 skipped: no drawable points".into());
    }
    let rows: Vec<Row> = pts
        .iter()
        .map(|p| {
            Row::new(
                p,
                data.fit,
                p.sigma,
                p.inv_eta.unwrap_or(0.0),
                p.inv_eta_err,
            )
        })
        .collect();
    let mut panel = Panel::new(
        "η^{−1} against σ at fixed ρ".into(),
        Axis::log("σ"),
        Axis::log("η^{−1}"),
    );
    let mut notes = Vec::new();
    if let Some(fit) = data.fit {
        let r = ratio(fit.beta, fit.delta);
        if let Some((amp, k)) = critical_amplitude(&pts, fit, |p| p.inv_eta, r.value) {
            panel.guides.push(Guide {
                label: format!("σ^{{β/Δ}}, β/Δ = {}", fmt_estimate(r)),
                amp,
                slope: r.value,
            });
            notes.push(format!(
                "fig2, fig3: the critical power law goes through the {k} points of largest sigma/|rho - rho_c|^Delta"
            ));
        }
    } else {
        notes.push("fig2: no fit, so no critical power law and no branches".into());
    }
    panel.series = by_rho(data, rows, Fill::ByBranch);
    panel.legend_notes = branch_notes(data);
    panel.legend_notes.extend(data.jammed_note());
    let rows = panel_rows(&panel);
    notes.push(format!(
        "fig2: {} points at {} densities (the largest N at each)",
        rows.len(),
        panel.series.len()
    ));
    let csvs = panel_csvs("fig2", &panel, &rows, false);
    Ok(Figure {
        name: "fig2",
        size: (BASE.0 + 120.0, BASE.1),
        panels: vec![(panel, 1.0)],
        csvs,
        notes,
    })
}

fn fit_title(fit: &CollapseFit, with_nu: bool) -> String {
    let mut s = format!(
        "{}: ρ_{{c}} = {}, β = {}, Δ = {}",
        if with_nu {
            "collapse of ξ^{−1}"
        } else {
            "collapse of η^{−1}"
        },
        fmt_estimate(fit.rho_c),
        fmt_estimate(fit.beta),
        fmt_estimate(fit.delta)
    );
    if with_nu {
        if let Some(nu) = fit.nu {
            let _ = write!(s, ", ν = {}", fmt_estimate(nu));
        }
    }
    s
}

fn fig3(data: &Data) -> Result<Figure, String> {
    let Some(fit) = data.fit else {
        return Err("fig3 skipped: the collapse needs the fit (--fit FIT.json)".into());
    };
    let (rho_c, beta, delta) = (fit.rho_c.value, fit.beta.value, fit.delta.value);
    let pts = data.largest_n_per_rho();
    let mut at_rho_c = 0;
    let mut rows = Vec::new();
    for p in &pts {
        let d = (p.rho - rho_c).abs();
        if d == 0.0 {
            at_rho_c += 1;
            continue;
        }
        let scale = d.powf(-beta);
        let mut row = Row::new(
            p,
            data.fit,
            p.sigma / d.powf(delta),
            p.inv_eta.unwrap_or(0.0) * scale,
            p.inv_eta_err.map(|e| e * scale),
        );
        row.used = Some(fit.used.is_empty() || fit.used.contains(&p.index));
        rows.push(row);
    }
    if rows.is_empty() {
        return Err("fig3 skipped: no drawable point off rho_c".into());
    }
    let mut panel = Panel::new(
        fit_title(fit, false),
        Axis::log("σ / |ρ − ρ_{c}|^{Δ}"),
        Axis::log("|ρ − ρ_{c}|^{−β} η^{−1}"),
    );
    let r = ratio(fit.beta, fit.delta);
    let mut notes = Vec::new();
    if let Some((amp, _)) = critical_amplitude(&pts, fit, |p| p.inv_eta, r.value) {
        // At rho_c, inv_eta = A sigma^(beta/Delta) is y = A z^(beta/Delta).
        panel.guides.push(Guide {
            label: format!("z^{{β/Δ}}, β/Δ = {}", fmt_estimate(r)),
            amp,
            slope: r.value,
        });
    }
    let faded = rows.iter().filter(|r| r.used == Some(false)).count();
    panel.series = by_rho(data, rows, Fill::ByBranch);
    panel.series.iter_mut().for_each(|s| s.join = false);
    panel.legend_notes = branch_notes(data);
    if faded > 0 {
        panel.legend_notes.push("faded: not used by the fit".into());
    }
    panel.legend_notes.extend(data.jammed_note());
    let rows = panel_rows(&panel);
    notes.push(format!(
        "fig3: {} points in the collapse ({} not used by the fit, drawn faded){}",
        rows.len(),
        faded,
        if at_rho_c > 0 {
            format!(", {at_rho_c} at rho = rho_c left out")
        } else {
            String::new()
        }
    ));
    let csvs = panel_csvs("fig3", &panel, &rows, true);
    Ok(Figure {
        name: "fig3",
        size: (BASE.0 + 120.0, BASE.1),
        panels: vec![(panel, 1.0)],
        csvs,
        notes,
    })
}

/// One `gx.csv`: `(x, g, err)` rows where g is defined.
fn read_gx(path: &Path) -> Result<Vec<(f64, f64, Option<f64>)>> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| anyhow!("no column {name}"))
    };
    let (cx, cg, ce) = (col("x")?, col("g")?, col("err").ok());
    let mut out = Vec::new();
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize| cells.get(c).and_then(|s| s.parse::<f64>().ok());
        if let (Some(x), Some(g)) = (get(cx), get(cg)) {
            if x.is_finite() && g.is_finite() {
                out.push((x, g, ce.and_then(get).filter(|e| e.is_finite())));
            }
        }
    }
    if out.is_empty() {
        bail!("no defined g(x)");
    }
    Ok(out)
}

/// g(x) at `x` by linear interpolation.
fn interpolate(curve: &[(f64, f64, Option<f64>)], x: f64) -> Option<f64> {
    curve.windows(2).find_map(|w| {
        let ((x0, g0, _), (x1, g1, _)) = (w[0], w[1]);
        (x0 <= x && x <= x1 && x1 > x0).then(|| g0 + (g1 - g0) * (x - x0) / (x1 - x0))
    })
}

/// The g(x) panel: up to three densities of one (N, sigma), chosen as the
/// (N, sigma) with most densities that have `gx.csv` and xi (below `rho_c`
/// when there is a fit, as in the paper's inset).
fn gx_panel(data: &Data, sweep_dir: &Path, notes: &mut Vec<String>) -> (Panel, String) {
    let mut panel = Panel::new(
        "g(x)/g(0) along the flow".into(),
        Axis::lin("x"),
        Axis::lin("g(x)/g(0)"),
    );
    panel.legend = LegendAt::InsideTopRight;
    panel.hline = Some(0.0);
    let mut csv = String::from("index,rho,sigma,n,kind,x,g,g_err\n");
    let below = |p: &Point| data.fit.is_none_or(|f| p.rho < f.rho_c.value);
    let gx_path = |p: &Point| p.dir.as_ref().map(|d| sweep_dir.join(d).join("gx.csv"));
    let candidates: Vec<&Point> = data
        .drawable
        .iter()
        .copied()
        .filter(|p| p.xi.is_some() && gx_path(p).is_some_and(|f| f.is_file()))
        .collect();
    let pool: Vec<&Point> = if candidates.iter().any(|p| below(p)) {
        candidates.iter().copied().filter(|p| below(p)).collect()
    } else {
        candidates
    };
    // Group by (N, sigma): most densities, then largest N, then smallest sigma.
    let mut groups: BTreeMap<(usize, i64), Vec<&Point>> = BTreeMap::new();
    for p in &pool {
        let key = (p.n, (p.sigma.log10() * 1e6).round() as i64);
        groups.entry(key).or_default().push(p);
    }
    let best = groups.into_iter().max_by(|(ka, a), (kb, b)| {
        a.len()
            .cmp(&b.len())
            .then(ka.0.cmp(&kb.0))
            .then(kb.1.cmp(&ka.1))
    });
    let Some((_, mut group)) = best else {
        panel.message = Some("no point with gx.csv and ξ".into());
        notes.push("fig4: no point has both gx.csv and xi: no g(x) panel".into());
        return (panel, csv);
    };
    group.sort_by(|a, b| a.rho.total_cmp(&b.rho));
    let chosen: Vec<&Point> = match group.len() {
        0..=3 => group.clone(),
        n => vec![group[0], group[n / 2], group[n - 1]],
    };
    let mut xmax: f64 = 0.0;
    for (i, p) in chosen.iter().enumerate() {
        let path = gx_path(p).unwrap_or_default();
        let curve = match read_gx(&path) {
            Ok(c) => c,
            Err(e) => {
                notes.push(format!("fig4: {} left out: {e}", path.display()));
                continue;
            }
        };
        // Curves are told apart by colour alone: the first colours.
        let style = Style {
            colour: PALETTE[i % PALETTE.len()],
            shape: Shape::Circle,
        };
        let rows: Vec<Row> = curve
            .iter()
            .map(|&(x, g, err)| Row::new(p, data.fit, x, g, err))
            .collect();
        for r in &rows {
            let _ = writeln!(
                csv,
                "{},{},{},{},curve,{},{},{}",
                r.index,
                num(r.rho),
                num(r.sigma),
                r.n,
                num(r.x),
                num(r.y),
                r.y_err.map(num).unwrap_or_default()
            );
        }
        xmax = xmax.max(curve.last().map(|c| c.0).unwrap_or(0.0));
        panel.series.push(Series {
            label: data.rho_label(p.rho),
            style,
            fill: Fill::Always,
            mode: Mode::Curve,
            rows,
            in_legend: true,
            join: true,
        });
        let xi = p.xi.unwrap_or(0.0);
        if let Some(g) = interpolate(&curve, xi) {
            let _ = writeln!(
                csv,
                "{},{},{},{},xi,{},{},",
                p.index,
                num(p.rho),
                num(p.sigma),
                p.n,
                num(xi),
                num(g)
            );
            panel.series.push(Series {
                label: "ξ".into(),
                style,
                fill: Fill::Always,
                mode: Mode::Points,
                rows: vec![Row::new(p, data.fit, xi, g, None)],
                in_legend: false,
                join: false,
            });
        }
    }
    if let Some(p) = chosen.first() {
        panel.title = format!("g(x)/g(0), N = {}, σ = {}", p.n, fmt_sci(p.sigma));
        panel.legend_notes.push("markers: ξ (the minimum)".into());
        panel.x.range = Some((0.0, xmax.max(1.0)));
    }
    (panel, csv)
}

fn fig4(data: &Data, sweep_dir: &Path) -> Result<Figure, String> {
    let Some(fit) = data.fit else {
        return Err("fig4 skipped: the collapse needs the fit (--fit FIT.json)".into());
    };
    let (rho_c, delta) = (fit.rho_c.value, fit.delta.value);
    let mut main = Panel::new(
        fit_title(fit, true),
        Axis::log("σ / |ρ − ρ_{c}|^{Δ}"),
        Axis::log("|ρ − ρ_{c}|^{−ν} ξ^{−1}"),
    );
    let mut own_notes = Vec::new();
    let mut csvs = Vec::new();
    let pts: Vec<&Point> = data
        .largest_n_per_rho()
        .into_iter()
        .filter(|p| p.xi.is_some_and(|x| x.is_finite() && x > 0.0))
        .collect();
    match fit.nu {
        None => {
            main.message = Some("ν was not fitted: no ξ^{−1} collapse".into());
            own_notes.push("fig4: the fit has no nu: the collapse panel is empty".into());
        }
        Some(nu) => {
            let mut rows = Vec::new();
            for p in &pts {
                let d = (p.rho - rho_c).abs();
                if d == 0.0 {
                    continue;
                }
                let xi = p.xi.unwrap_or(1.0);
                let scale = d.powf(-nu.value);
                rows.push(Row::new(
                    p,
                    data.fit,
                    p.sigma / d.powf(delta),
                    scale / xi,
                    p.xi_err.map(|e| e / (xi * xi) * scale),
                ));
            }
            let r = ratio(nu, fit.delta);
            if let Some((amp, _)) = critical_amplitude(&pts, fit, inv_xi, r.value) {
                main.guides.push(Guide {
                    label: format!("z^{{ν/Δ}}, ν/Δ = {}", fmt_estimate(r)),
                    amp,
                    slope: r.value,
                });
            }
            if rows.is_empty() {
                main.message = Some("no point with ξ".into());
            }
            main.series = by_rho(data, rows, Fill::ByBranch);
            main.series.iter_mut().for_each(|s| s.join = false);
            main.legend_notes = branch_notes(data);
            let rows = panel_rows(&main);
            own_notes.push(format!(
                "fig4: {} points with xi in the collapse",
                rows.len()
            ));
            csvs.extend(panel_csvs("fig4", &main, &rows, false));
        }
    }
    let (gx, gx_csv) = gx_panel(data, sweep_dir, &mut own_notes);
    csvs.push(Csv {
        name: "fig4_gx.csv".into(),
        text: gx_csv,
    });
    Ok(Figure {
        name: "fig4",
        size: (BASE.0 + 560.0, BASE.1),
        panels: vec![(main, 0.65), (gx, 0.35)],
        csvs,
        notes: own_notes,
    })
}

// ---------------------------------------------------------------------------
// Output.

fn register_font() -> Result<()> {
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
fn write_figure(fig: &Figure, out: &Path) -> Result<Vec<PathBuf>> {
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

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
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

/// A linear axis in display coordinates with our own ticks: `major` are
/// labelled (and get bold grid lines), `minor` get light grid lines.
#[derive(Clone, Debug)]
struct TickedAxis {
    lo: f64,
    hi: f64,
    major: Vec<f64>,
    minor: Vec<f64>,
}

impl TickedAxis {
    fn new((lo, hi): (f64, f64), major: Vec<f64>, minor: Vec<f64>) -> TickedAxis {
        TickedAxis {
            lo,
            hi,
            major,
            minor,
        }
    }
}

impl Ranged for TickedAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = if self.hi > self.lo {
            (v - self.lo) / (self.hi - self.lo)
        } else {
            0.5
        };
        limit.0 + (t * f64::from(limit.1 - limit.0)).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.clone()
        } else {
            self.major.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// Display-coordinate ranges of a panel (log10 on log axes).
fn panel_ranges(panel: &Panel) -> Option<((f64, f64), (f64, f64))> {
    let rows: Vec<&Row> = panel.series.iter().flat_map(|s| s.rows.iter()).collect();
    let pick = |axis: &Axis, vals: Vec<f64>| -> Option<(f64, f64)> {
        if let Some((a, b)) = axis.range {
            return Some((axis.to_display(a), axis.to_display(b)));
        }
        let vals: Vec<f64> = vals
            .into_iter()
            .filter(|v| v.is_finite() && (!axis.log || *v > 0.0))
            .map(|v| axis.to_display(v))
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !lo.is_finite() {
            return None;
        }
        let span = hi - lo;
        let pad = if axis.log {
            (0.06 * span).max(0.12)
        } else if span > 0.0 {
            0.06 * span
        } else {
            0.05 * lo.abs().max(1e-3)
        };
        Some((lo - pad, hi + pad))
    };
    let xs = rows.iter().map(|r| r.x).collect();
    let mut ys: Vec<f64> = Vec::new();
    for r in &rows {
        ys.push(r.y);
        if let Some(e) = r.y_err {
            // Error bars widen the range, but at most threefold on log axes.
            let (lo, hi) = (r.y - e, r.y + e);
            if panel.y.log {
                ys.push(hi.min(3.0 * r.y));
                if lo > 0.0 {
                    ys.push(lo.max(r.y / 3.0));
                }
            } else {
                ys.extend([lo, hi]);
            }
        }
    }
    if let Some(h) = panel.hline {
        ys.push(h);
    }
    Some((pick(&panel.x, xs)?, pick(&panel.y, ys)?))
}

/// Major (labelled) and minor ticks in display coordinates.
fn ticks(axis: &Axis, (lo, hi): (f64, f64)) -> (Vec<f64>, Vec<f64>) {
    if axis.log {
        let decades: Vec<i32> = ((lo.ceil() as i32)..=(hi.floor() as i32)).collect();
        let span = hi - lo;
        let in_range = |v: f64| v >= lo - 1e-9 && v <= hi + 1e-9;
        let multiples = |ms: &[f64]| -> Vec<f64> {
            let mut v = Vec::new();
            for d in (lo.floor() as i32)..=(hi.ceil() as i32) {
                for m in ms {
                    let t = d as f64 + m.log10();
                    if in_range(t) {
                        v.push(t);
                    }
                }
            }
            v
        };
        let all: Vec<f64> = multiples(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        let major: Vec<f64> = if decades.len() >= 3 {
            let step = decades.len().div_ceil(7).max(1);
            decades
                .iter()
                .filter(|d| d.rem_euclid(step as i32) == 0)
                .map(|d| *d as f64)
                .collect()
        } else {
            let m125 = multiples(&[1.0, 2.0, 5.0]);
            if m125.len() >= 3 {
                m125
            } else {
                all.clone()
            }
        };
        let minor = if span <= 6.0 { all } else { Vec::new() };
        (major, minor)
    } else {
        let step = nice_step((hi - lo) / 6.0);
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        let major: Vec<f64> = (first..=last).map(|i| i as f64 * step).collect();
        let minor_step = step / 5.0;
        let minor = ((lo / minor_step).ceil() as i64..=(hi / minor_step).floor() as i64)
            .map(|i| i as f64 * minor_step)
            .collect();
        (major, minor)
    }
}

fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let nice = if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * p
}

/// The tick label at display coordinate `d`.
fn tick_label(axis: &Axis, d: f64, step: f64) -> String {
    if axis.log {
        if step < 0.99 && (-2.0..3.0).contains(&d) {
            // 1-2-5 ticks near 1: plain numbers read better.
            return sig(10f64.powf(d), 3);
        }
        let e = (d + 1e-9).floor();
        let m = 10f64.powf(d - e).round();
        let e = e as i32;
        if m == 1.0 {
            format!("10{}", superscript(e))
        } else {
            format!("{m}×10{}", superscript(e))
        }
    } else {
        let dec = (-(step.log10().floor()) as i32).max(0) as usize;
        let s = format!("{:.*}", dec, d);
        let s = if s.trim_start_matches(['-', '0', '.']).is_empty() {
            format!("{:.*}", dec, 0.0)
        } else {
            s
        };
        s.replace('-', "−")
    }
}

/// Where the guide line crosses the panel, in display coordinates.
fn guide_segment(
    panel: &Panel,
    g: &Guide,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    if !(panel.x.log && panel.y.log && g.amp > 0.0) {
        return None;
    }
    let f = |x: f64| g.amp.log10() + g.slope * x;
    clip_segment((x0, f(x0)), (x1, f(x1)), (x0, x1), (y0, y1))
}

/// Liang-Barsky clipping of a segment to a rectangle.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    (xmin, xmax): (f64, f64),
    (ymin, ymax): (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - xmin),
        (dx, xmax - a.0),
        (-dy, a.1 - ymin),
        (dy, ymax - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    let ends = (
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    );
    (t0 < t1).then_some(ends)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Script {
    Normal,
    Sup,
    Sub,
}

/// Splits label markup into runs: `^{..}` is a superscript, `_{..}` a
/// subscript.
fn parse_rich(s: &str) -> Vec<(String, Script)> {
    let mut out: Vec<(String, Script)> = Vec::new();
    let mut chars = s.chars().peekable();
    let mut cur = String::new();
    while let Some(c) = chars.next() {
        let script = match c {
            '^' => Script::Sup,
            '_' => Script::Sub,
            _ => {
                cur.push(c);
                continue;
            }
        };
        if chars.peek() != Some(&'{') {
            cur.push(c);
            continue;
        }
        chars.next();
        if !cur.is_empty() {
            out.push((std::mem::take(&mut cur), Script::Normal));
        }
        let mut inner = String::new();
        for c in chars.by_ref() {
            if c == '}' {
                break;
            }
            inner.push(c);
        }
        out.push((inner, script));
    }
    if !cur.is_empty() {
        out.push((cur, Script::Normal));
    }
    out
}

fn run_size(size: f64, script: Script) -> f64 {
    match script {
        Script::Normal => size,
        _ => 0.72 * size,
    }
}

/// The embedded font's outlines and metrics (for text widths, and for
/// placing PNG glyphs one by one).
fn face() -> Option<&'static FontRef<'static>> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
}

/// Advance width of `text` at font size `size` (plotters' scale: the font's
/// ascent-to-descent height is `size` pixels), with kerning.
fn text_width(text: &str, size: f64) -> f64 {
    let Some(face) = face() else { return 0.0 };
    let font = face.as_scaled(size as f32);
    let mut w = 0.0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            w += font.kern(p, id);
        }
        w += font.h_advance(id);
        prev = Some(id);
    }
    f64::from(w)
}

/// `1.24 × em / height` of the embedded font (see [`draw_label`]).
fn svg_em_fix() -> f64 {
    face()
        .and_then(|f| Some(f.units_per_em()? / f.height_unscaled()))
        .map(|r| 1.24 * f64::from(r))
        .unwrap_or(1.0)
}

fn rich_width(s: &str, size: f64) -> i32 {
    parse_rich(s)
        .iter()
        .map(|(t, sc)| text_width(t, run_size(size, *sc)))
        .sum::<f64>()
        .round() as i32
}

/// A line of label markup to draw.
#[derive(Clone, Copy)]
struct Label<'a> {
    text: &'a str,
    size: f64,
    h: HPos,
    /// Rotated a quarter turn, reading upwards.
    vertical: bool,
    colour: RGBColor,
}

impl<'a> Label<'a> {
    fn new(text: &'a str, size: f64) -> Label<'a> {
        Label {
            text,
            size,
            h: HPos::Left,
            vertical: false,
            colour: BLACK,
        }
    }
    fn align(self, h: HPos) -> Self {
        Label { h, ..self }
    }
    fn vertical(self) -> Self {
        Label {
            vertical: true,
            ..self
        }
    }
    fn colour(self, colour: RGBColor) -> Self {
        Label { colour, ..self }
    }
}

/// Draws `label` with its baseline through `(along, baseline)`: for
/// horizontal text `along` is x and `baseline` y; for vertical text
/// `along` is y and `baseline` the x of the baseline.
fn draw_label<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: Label,
    along: i32,
    baseline: i32,
    s: Sz,
) -> Result<()> {
    let width = f64::from(rich_width(label.text, label.size));
    let mut u = match label.h {
        HPos::Left => 0.0,
        HPos::Center => -width / 2.0,
        HPos::Right => -width,
    };
    for (text, script) in parse_rich(label.text) {
        let sz = run_size(label.size, script);
        let shift = match script {
            Script::Normal => 0.0,
            Script::Sup => -0.40 * label.size,
            Script::Sub => 0.16 * label.size,
        };
        // With a bottom anchor both backends put the baseline about 0.29
        // of the size above the anchor.
        let v = (f64::from(baseline) + shift + 0.29 * sz).round() as i32;
        // The SVG backend writes font-size = size / 1.24, but our widths
        // (and plotters' own layout) take `size` as the font's ascent-to-
        // descent height: scale so that the viewer's em matches.
        let font_size = if s.per_glyph { sz } else { sz * svg_em_fix() };
        let mut style = font(font_size)
            .color(&label.colour)
            .pos(Pos::new(HPos::Left, VPos::Bottom));
        if label.vertical {
            style = style.transform(FontTransform::Rotate270);
        }
        let at = |u: f64| {
            let u = u.round() as i32;
            if label.vertical {
                (v, along - u)
            } else {
                (along + u, v)
            }
        };
        if s.per_glyph {
            // plotters' ab_glyph renderer drops each glyph's left side
            // bearing, which spaces letters unevenly: place them one by one.
            let Some(face) = face() else { continue };
            let font = face.as_scaled(sz as f32);
            let mut prev = None;
            let mut buf = [0u8; 4];
            for c in text.chars() {
                let id = font.glyph_id(c);
                if let Some(p) = prev {
                    u += f64::from(font.kern(p, id));
                }
                prev = Some(id);
                let glyph = id.with_scale(sz as f32);
                if let Some(outline) = face.outline_glyph(glyph) {
                    let lsb = f64::from(outline.px_bounds().min.x);
                    area.draw_text(c.encode_utf8(&mut buf), &style, at(u + lsb))
                        .map_err(draw_err)?;
                }
                u += f64::from(font.h_advance(id));
            }
        } else {
            // SVG viewers drop a text element's leading and trailing
            // spaces: step over them instead.
            let body = text.trim_matches(' ');
            let lead = text.len() - text.trim_start_matches(' ').len();
            u += text_width(&text[..lead], sz);
            area.draw_text(body, &style, at(u)).map_err(draw_err)?;
            u += text_width(&text[lead..], sz);
        }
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

fn legend_entries(panel: &Panel) -> Vec<(Sample, String)> {
    let mut v = Vec::new();
    for sr in panel.series.iter().filter(|s| s.in_legend) {
        let sample = match sr.mode {
            Mode::Curve => Sample::Curve(sr.style.colour),
            Mode::Points => {
                let filled = match sr.fill {
                    Fill::Always => true,
                    Fill::ByBranch => sr.rows.first().is_some_and(|r| r.branch == Branch::Above),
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
fn legend_width(panel: &Panel, s: Sz) -> i32 {
    let size = s.f(LEGEND);
    let texts = legend_entries(panel)
        .into_iter()
        .map(|(_, t)| t)
        .chain(panel.legend_notes.iter().cloned());
    let widest = texts.map(|t| rich_width(&t, size)).max().unwrap_or(0);
    widest + s.px(58.0)
}

fn draw_legend<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panel: &Panel,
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

fn draw_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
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
        let pts: Vec<(f64, f64, &Row)> = sr
            .rows
            .iter()
            .filter(|r| (!panel.x.log || r.x > 0.0) && (!panel.y.log || r.y > 0.0))
            .map(|r| (panel.x.to_display(r.x), panel.y.to_display(r.y), r))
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
            let faded = r.used == Some(false);
            let c = if faded {
                colour.mix(0.3)
            } else {
                colour.to_rgba()
            };
            if let Some(e) = r.y_err {
                let (lo, hi) = (r.y - e, r.y + e);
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
                Fill::ByBranch => r.branch == Branch::Above,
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

/// A labelled curve of `(n, median, min, max)` points.
pub type Curve = (String, Vec<(f64, f64, f64, f64)>);

/// Draws `throughput.svg` and `throughput.png` into `out`: particle-steps
/// per second against N, one curve per code. Each curve is a label and
/// `(n, median, min, max)` points; the bars span min to max.
pub fn plot_throughput(curves: &[Curve], title: &str, out: &Path) -> Result<Vec<PathBuf>> {
    register_font()?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the figure directory {}", out.display()))?;
    let mut panel = Panel::new(
        title.into(),
        Axis::log("N"),
        Axis::log("particle-steps per second"),
    );
    for (k, (label, points)) in curves.iter().enumerate() {
        let rows = points
            .iter()
            .map(|&(n, median, lo, hi)| Row {
                index: k,
                rho: 0.84,
                sigma: 0.0,
                n: n as usize,
                branch: Branch::Unknown,
                x: n,
                y: median,
                // Symmetric bars in the log plot would misstate a skewed
                // spread: the larger side is drawn.
                y_err: Some((hi - median).max(median - lo)).filter(|e| e.is_finite()),
                used: None,
            })
            .collect();
        panel.series.push(Series {
            label: label.clone(),
            style: Style::nth(k),
            fill: Fill::Always,
            mode: Mode::Points,
            rows,
            in_legend: true,
            join: true,
        });
    }
    let mut text = String::from("code,n,particle_steps_per_s,min,max\n");
    for (label, points) in curves {
        for &(n, m, lo, hi) in points {
            let _ = writeln!(
                text,
                "{},{},{},{},{}",
                csv_text(label),
                n,
                num(m),
                num(lo),
                num(hi)
            );
        }
    }
    let fig = Figure {
        name: "throughput",
        size: (BASE.0 + 260.0, BASE.1),
        panels: vec![(panel, 1.0)],
        csvs: vec![Csv {
            name: "throughput.csv".into(),
            text,
        }],
        notes: Vec::new(),
    };
    write_figure(&fig, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_format_for_labels() {
        assert_eq!(superscript(-4), "⁻⁴");
        assert_eq!(superscript(12), "¹²");
        assert_eq!(fmt_sci(1e-5), "10⁻⁵");
        assert_eq!(fmt_sci(2.5e-4), "2.5×10⁻⁴");
        assert_eq!(fmt_sci(0.0012), "1.2×10⁻³");
        assert_eq!(fmt_sci(9.999e-3), "10⁻²");
        let e = |value, err| Estimate { value, err };
        assert_eq!(fmt_estimate(e(0.84153, 0.00042)), "0.84153 ± 0.00042");
        assert_eq!(fmt_estimate(e(1.65, 0.08)), "1.650 ± 0.080");
        assert_eq!(fmt_estimate(e(1.2, 0.0)), "1.2");
        assert_eq!(sig(0.000123456, 3), "0.000123");
    }

    #[test]
    fn markup_splits_into_runs() {
        let runs = parse_rich("|ρ − ρ_{c}|^{−β} η^{−1}");
        assert_eq!(
            runs,
            vec![
                ("|ρ − ρ".to_string(), Script::Normal),
                ("c".to_string(), Script::Sub),
                ("|".to_string(), Script::Normal),
                ("−β".to_string(), Script::Sup),
                (" η".to_string(), Script::Normal),
                ("−1".to_string(), Script::Sup),
            ]
        );
        assert_eq!(
            parse_rich("a^b_c"),
            vec![("a^b_c".to_string(), Script::Normal)]
        );
    }

    #[test]
    fn log_ticks_label_decades_or_finer() {
        let ax = Axis::log("y");
        let (major, minor) = ticks(&ax, (-5.2, -1.9));
        assert_eq!(major, vec![-5.0, -4.0, -3.0, -2.0]);
        assert!(minor.len() > 20);
        assert_eq!(tick_label(&ax, -4.0, 1.0), "10⁻⁴");
        // Less than a decade: 1-2-5 multiples, labelled with a mantissa.
        let (major, _) = ticks(&ax, (-3.9, -3.1));
        assert!(major.len() >= 2, "{major:?}");
        let labels: Vec<String> = major.iter().map(|t| tick_label(&ax, *t, 0.3)).collect();
        assert!(labels.contains(&"2×10⁻⁴".to_string()), "{labels:?}");
        // Two decades near 1: 1-2-5 ticks as plain numbers.
        let (major, _) = ticks(&ax, (-0.5, 1.2));
        let labels: Vec<String> = major
            .iter()
            .map(|t| tick_label(&ax, *t, major[1] - major[0]))
            .collect();
        assert_eq!(labels, ["0.5", "1", "2", "5", "10"]);
        // Many decades: every other one.
        let (major, minor) = ticks(&ax, (-12.0, 2.0));
        assert!(major.len() <= 8 && major.len() >= 4, "{major:?}");
        assert!(minor.is_empty());
    }

    #[test]
    fn linear_ticks_are_nice() {
        let ax = Axis::lin("x");
        let (major, _) = ticks(&ax, (0.78, 0.86));
        assert!(major.len() >= 4, "{major:?}");
        assert_eq!(tick_label(&ax, major[0], major[1] - major[0]), "0.78");
        assert_eq!(tick_label(&ax, -0.5, 0.5), "−0.5");
        assert_eq!(tick_label(&ax, -1e-17, 0.5), "0.0");
    }

    #[test]
    fn segments_clip_to_the_box() {
        let c = clip_segment((-1.0, -1.0), (2.0, 2.0), (0.0, 1.0), (0.0, 1.0)).unwrap();
        assert!((c.0 .0).abs() < 1e-12 && (c.1 .1 - 1.0).abs() < 1e-12);
        assert!(clip_segment((-1.0, 5.0), (2.0, 5.0), (0.0, 1.0), (0.0, 1.0)).is_none());
    }

    #[test]
    fn amplitude_recovers_a_power_law() {
        let pts = (1..6).map(|i| {
            let x = 10f64.powi(-i);
            (x, 3.0 * x.powf(1.4))
        });
        assert!((amplitude(pts, 1.4).unwrap() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_font_covers_every_label_character() {
        use ab_glyph::{Font, FontRef};
        let font = FontRef::try_from_slice(FONT_BYTES).unwrap();
        let labels = "σρηξβΔνgx()/|−^{}_ ⁰¹²³⁴⁵⁶⁷⁸⁹⁻×±=,.:<>0123456789NabcdefghijklmnopqrstuvwxyzI";
        for c in labels.chars() {
            assert_ne!(font.glyph_id(c).0, 0, "the font has no glyph for {c:?}");
        }
    }
}
