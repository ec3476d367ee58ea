//! The paper's figures from a sweep: Olsson & Teitel's Figs. 1a, 1b, 2, 3
//! and 4.
//!
//! This module owns which points each figure draws, from a sweep table
//! ([`crate::table`]), the collapse fit that the analysis wrote
//! ([`CollapseFit`]) and each point's `gx.csv`; what is plotted against
//! what, the fitted guide lines, titles, legends and notes; and the CSV of
//! exactly the numbers each figure plots, so that it can be redrawn
//! elsewhere (matplotlib, gnuplot). The drawing itself is the chart
//! toolkit's (`chart/`).
//!
//! What is drawn:
//! - jammed points and points without a positive `inv_eta` never are (they are
//!   counted in the notes);
//! - rows that repeat a state point (other seeds) are drawn once, averaged
//!   as the fit averages them ([`crate::collapse::average_seeds`]);
//! - Figs. 2, 3 and 4 use, at each density, the fit's main N there: the
//!   largest N with at least half the most drawable points (the paper's
//!   one N per density, "large enough that finite size effects are
//!   negligible"; the other N of a Fig. 1a series stay in Fig. 1a); one
//!   density keeps one colour and marker in all three;
//! - with a fit, points above `rho_c` are filled and points below are open;
//!   points the fit did not use are drawn faded in Fig. 3.

use super::chart::{
    fmt_sci, guides_csv, register_font, sig, write_figure, Axis, Csv, Figure, Fill, Guide,
    LegendAt, Mode, Panel, Plotted, Series, Shape, Style, BASE, PALETTE,
};
use crate::io::table::{self, Sci};
use crate::io::GxRow;
use crate::table::{CollapseFit, Estimate, Point};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The figures, in the order they are drawn.
pub const FIGURES: [&str; 5] = ["fig1a", "fig1b", "fig2", "fig3", "fig4"];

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
        crate::outln!("plot: {note}")?;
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
    // Repeated seeds of a state point are drawn once, averaged as the fit
    // averages them.
    let (drawable, mut shown): (Vec<&Point>, Vec<Point>) = {
        let (d, rest): (Vec<&Point>, Vec<&Point>) = points.iter().partition(|p| is_drawable(p));
        (d, rest.into_iter().cloned().collect())
    };
    let (averaged, merged) = crate::collapse::average_seeds(&drawable);
    shown.extend(averaged);
    shown.sort_by_key(|p| p.index);
    if !merged.is_empty() {
        report.notes.push(format!(
            "{} rows repeat a state point (other seeds) and are drawn averaged into its first row",
            merged.len()
        ));
    }
    let data = Data::new(&shown, fit);
    report.notes.push(data.summary_note());

    let figures: Vec<Result<Figure<Row>, String>> = vec![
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

/// Densities within this of `rho_c` count as at `rho_c`: left out of Figs.
/// 1b, 3 and 4 (where `|rho - rho_c|` is an axis or a scale), so that a
/// density that differs from `rho_c` only by rounding cannot put a point at
/// `rho_c - rho = 1e-13` and stretch the axes.
pub const AT_RHO_C: f64 = 1e-6;

impl Branch {
    fn of(rho: f64, fit: Option<&CollapseFit>) -> Branch {
        match fit {
            None => Branch::Unknown,
            Some(f) if (rho - f.rho_c.value).abs() <= AT_RHO_C => Branch::At,
            Some(f) if rho > f.rho_c.value => Branch::Above,
            Some(_) => Branch::Below,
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

impl Plotted for Row {
    fn x(&self) -> f64 {
        self.x
    }
    fn y(&self) -> f64 {
        self.y
    }
    fn y_err(&self) -> Option<f64> {
        self.y_err
    }
    /// Filled above `rho_c`, open below (and open without a fit).
    fn filled(&self) -> bool {
        self.branch == Branch::Above
    }
    /// Left out of the fit (Fig. 3).
    fn faded(&self) -> bool {
        self.used == Some(false)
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
        let drawable: Vec<&Point> = points.iter().filter(|p| is_drawable(p)).collect();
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

    /// At each density, the drawable points of its main N (the largest N
    /// with at least half the most points there: the fit's rule).
    fn main_n_per_rho(&self) -> Vec<&'a Point> {
        let best = crate::collapse::main_n_per_rho(&self.drawable);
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

/// Not jammed, with a finite positive inv_eta.
fn is_drawable(p: &Point) -> bool {
    !p.jammed && p.inv_eta.is_some_and(|v| v.is_finite() && v > 0.0)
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

/// One row of a figure's CSV (`fig1a.csv`, ...): a plotted point, with its
/// table identity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct PlottedRow {
    index: usize,
    rho: Option<Sci>,
    sigma: Option<Sci>,
    n: usize,
    /// `below`, `above`, `at`, or empty without a fit.
    branch: String,
    x: Option<Sci>,
    y: Option<Sci>,
    y_err: Option<Sci>,
}

/// [`PlottedRow`] with whether the fit used the point (`fig3.csv`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct PlottedUsedRow {
    index: usize,
    rho: Option<Sci>,
    sigma: Option<Sci>,
    n: usize,
    branch: String,
    x: Option<Sci>,
    y: Option<Sci>,
    y_err: Option<Sci>,
    /// Used by the fit; empty when unknown.
    used: Option<bool>,
}

impl PlottedRow {
    fn of(r: &Row) -> PlottedRow {
        PlottedRow {
            index: r.index,
            rho: Sci::finite(r.rho),
            sigma: Sci::finite(r.sigma),
            n: r.n,
            branch: r.branch.name().to_string(),
            x: Sci::finite(r.x),
            y: Sci::finite(r.y),
            y_err: r.y_err.and_then(Sci::finite),
        }
    }
    fn with_used(self, used: Option<bool>) -> PlottedUsedRow {
        let PlottedRow {
            index,
            rho,
            sigma,
            n,
            branch,
            x,
            y,
            y_err,
        } = self;
        PlottedUsedRow {
            index,
            rho,
            sigma,
            n,
            branch,
            x,
            y,
            y_err,
            used,
        }
    }
}

/// A table's bytes as the text of a [`Csv`] (rows of numbers and plain
/// words: nothing fails).
fn text(bytes: Result<Vec<u8>>) -> String {
    bytes
        .ok()
        .and_then(|b| String::from_utf8(b).ok())
        .unwrap_or_default()
}

fn rows_csv(rows: &[&Row], with_used: bool) -> String {
    let plotted = rows.iter().map(|r| PlottedRow::of(r));
    if with_used {
        let rows: Vec<PlottedUsedRow> = rows
            .iter()
            .zip(plotted)
            .map(|(r, p)| p.with_used(r.used))
            .collect();
        text(table::write_rows(&rows))
    } else {
        text(table::write_rows(&plotted.collect::<Vec<_>>()))
    }
}

fn panel_rows(panel: &Panel<Row>) -> Vec<&Row> {
    panel
        .series
        .iter()
        .filter(|s| s.mode == Mode::Points)
        .flat_map(|s| s.points.iter())
        .collect()
}

/// The CSVs beside a panel of points: `NAME.csv` with the plotted rows and,
/// when the panel has guide lines, `NAME_lines.csv` with them as drawn.
fn panel_csvs(name: &str, panel: &Panel<Row>, rows: &[&Row], with_used: bool) -> Vec<Csv> {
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

// ---------------------------------------------------------------------------
// The five figures.

fn fig1a(data: &Data) -> Result<Figure<Row>, String> {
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
    // Linear axes from zero, as the paper's Fig. 1a (its Fig. 1b is the
    // log-log replot): eta^-1 vanishing continuously is what it shows.
    let top = at
        .iter()
        .filter_map(|p| p.inv_eta.map(|v| v + p.inv_eta_err.unwrap_or(0.0)))
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold(0.0f64, f64::max);
    let mut y = Axis::lin("η^{−1}");
    if top > 0.0 {
        y.range = Some((0.0, 1.05 * top));
    }
    let mut panel = Panel::new(
        format!("(a) inverse viscosity at σ = {}", fmt_sci(sigma)),
        Axis::lin("ρ"),
        y,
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
            points: rows,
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
        "fig1a: {} point{} at sigma = {sigma:e} (the smallest sigma with drawable points), {} system size{}",
        rows.len(),
        if rows.len() == 1 { "" } else { "s" },
        ns.len(),
        if ns.len() == 1 { "" } else { "s" }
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

fn fig1b(data: &Data) -> Result<Figure<Row>, String> {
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
        .filter(|p| same(p.sigma, sigma) && Branch::of(p.rho, data.fit) == Branch::Below)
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
            points: rows,
            in_legend: true,
            join: true,
        });
    }
    // The line through the largest system's points, slope beta.
    let beta = fit.beta;
    let largest = panel.series.last().map(|s| &s.points);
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
fn by_rho(data: &Data, rows: Vec<Row>, fill: Fill) -> Vec<Series<Row>> {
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
                points: rows,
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
            (d > AT_RHO_C).then(|| (p.sigma / d.powf(fit.delta.value), p.sigma, y))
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

fn fig2(data: &Data) -> Result<Figure<Row>, String> {
    let pts = data.main_n_per_rho();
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
    panel.series = by_rho(data, rows, Fill::PerPoint);
    panel.legend_notes = branch_notes(data);
    panel.legend_notes.extend(data.jammed_note());
    let rows = panel_rows(&panel);
    notes.push(format!(
        "fig2: {} points at {} densities (the main N at each)",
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

fn fig3(data: &Data) -> Result<Figure<Row>, String> {
    let Some(fit) = data.fit else {
        return Err("fig3 skipped: the collapse needs the fit (--fit FIT.json)".into());
    };
    let (rho_c, beta, delta) = (fit.rho_c.value, fit.beta.value, fit.delta.value);
    let pts = data.main_n_per_rho();
    let mut at_rho_c = 0;
    let mut rows = Vec::new();
    for p in &pts {
        let d = (p.rho - rho_c).abs();
        if d <= AT_RHO_C {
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
    panel.series = by_rho(data, rows, Fill::PerPoint);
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

/// One `gx.csv` ([`GxRow`], its columns by name): `(x, g, err)` rows where
/// g is defined.
fn read_gx(path: &Path) -> Result<Vec<(f64, f64, Option<f64>)>> {
    let text = crate::io::bounded::read_table_text(path)?;
    let rows: Vec<GxRow> = table::read_rows(&text, path)?;
    let out: Vec<(f64, f64, Option<f64>)> = rows
        .iter()
        .filter_map(|r| {
            let (x, g) = (r.x.0, r.g?.0);
            (x.is_finite() && g.is_finite())
                .then(|| (x, g, r.err.map(|e| e.0).filter(|e| e.is_finite())))
        })
        .collect();
    if out.is_empty() {
        bail!("no defined g(x)");
    }
    Ok(out)
}

/// One row of `fig4_gx.csv`: a point of a g(x) curve (`kind` = `curve`) or
/// the marked minimum xi (`xi`, no error), with its table identity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct GxPanelRow {
    index: usize,
    rho: Option<Sci>,
    sigma: Option<Sci>,
    n: usize,
    kind: String,
    x: Option<Sci>,
    g: Option<Sci>,
    g_err: Option<Sci>,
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
fn gx_panel(data: &Data, sweep_dir: &Path, notes: &mut Vec<String>) -> (Panel<Row>, String) {
    let (panel, rows) = gx_panel_rows(data, sweep_dir, notes);
    (panel, text(table::write_rows(&rows)))
}

/// [`gx_panel`] with the rows of its CSV.
fn gx_panel_rows(
    data: &Data,
    sweep_dir: &Path,
    notes: &mut Vec<String>,
) -> (Panel<Row>, Vec<GxPanelRow>) {
    let mut panel = Panel::new(
        "g(x)/g(0) along the flow".into(),
        Axis::lin("x"),
        Axis::lin("g(x)/g(0)"),
    );
    panel.legend = LegendAt::InsideTopRight;
    panel.hline = Some(0.0);
    let mut csv: Vec<GxPanelRow> = Vec::new();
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
    // The paper's inset (N = 1024, sigma = 1e-4) when the sweep has it; else
    // the group with most densities, then largest N, then smallest sigma.
    let paper_key = (PAPER_INSET.0, (PAPER_INSET.1.log10() * 1e6).round() as i64);
    let best = match groups.remove_entry(&paper_key) {
        Some(paper) => Some(paper),
        None => groups.into_iter().max_by(|(ka, a), (kb, b)| {
            a.len()
                .cmp(&b.len())
                .then(ka.0.cmp(&kb.0))
                .then(kb.1.cmp(&ka.1))
        }),
    };
    let Some((_, mut group)) = best else {
        panel.message = Some("no point with gx.csv and ξ".into());
        notes.push("fig4: no point has both gx.csv and xi: no g(x) panel".into());
        return (panel, csv);
    };
    group.sort_by(|a, b| a.rho.total_cmp(&b.rho));
    let paper: Vec<&Point> = PAPER_INSET
        .2
        .iter()
        .filter_map(|&rho| group.iter().copied().find(|p| same(p.rho, rho)))
        .collect();
    let chosen: Vec<&Point> = match group.len() {
        _ if paper.len() == PAPER_INSET.2.len() => paper,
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
        csv.extend(rows.iter().map(|r| GxPanelRow {
            index: r.index,
            rho: Sci::finite(r.rho),
            sigma: Sci::finite(r.sigma),
            n: r.n,
            kind: "curve".into(),
            x: Sci::finite(r.x),
            g: Sci::finite(r.y),
            g_err: r.y_err.and_then(Sci::finite),
        }));
        xmax = xmax.max(curve.last().map(|c| c.0).unwrap_or(0.0));
        panel.series.push(Series {
            label: data.rho_label(p.rho),
            style,
            fill: Fill::Always,
            mode: Mode::Curve,
            points: rows,
            in_legend: true,
            join: true,
        });
        let xi = p.xi.unwrap_or(0.0);
        if let Some(g) = interpolate(&curve, xi) {
            csv.push(GxPanelRow {
                index: p.index,
                rho: Sci::finite(p.rho),
                sigma: Sci::finite(p.sigma),
                n: p.n,
                kind: "xi".into(),
                x: Sci::finite(xi),
                g: Sci::finite(g),
                g_err: None,
            });
            panel.series.push(Series {
                label: "ξ".into(),
                style,
                fill: Fill::Always,
                mode: Mode::Points,
                points: vec![Row::new(p, data.fit, xi, g, None)],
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

/// The paper's g(x) inset (Fig. 4): N, sigma and the three densities.
const PAPER_INSET: (usize, f64, [f64; 3]) = (1024, 1e-4, [0.830, 0.834, 0.838]);

fn fig4(data: &Data, sweep_dir: &Path) -> Result<Figure<Row>, String> {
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
        .main_n_per_rho()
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
                if d <= AT_RHO_C {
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
            main.series = by_rho(data, rows, Fill::PerPoint);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimates_format_with_two_digit_errors() {
        let e = |value, err| Estimate { value, err };
        assert_eq!(fmt_estimate(e(0.84153, 0.00042)), "0.84153 ± 0.00042");
        assert_eq!(fmt_estimate(e(1.65, 0.08)), "1.650 ± 0.080");
        assert_eq!(fmt_estimate(e(1.2, 0.0)), "1.2");
    }

    fn pt(index: usize, rho: f64, sigma: f64) -> Point {
        let v = (0.85 - rho).abs().powf(1.6) + sigma;
        Point {
            index,
            dir: None,
            n: 256,
            rho,
            sigma,
            inv_eta: Some(v),
            inv_eta_err: Some(0.03 * v),
            xi: Some(3.0),
            xi_err: Some(0.1),
            jammed: false,
            stationary: Some(true),
            error_converged: Some(true),
            area: None,
        }
    }

    #[test]
    fn a_density_at_rho_c_up_to_rounding_is_not_drawn_against_rho_c_minus_rho() {
        // rho_c differs from the density 0.83 by rounding only: without the
        // guard, 0.83 would sit at rho_c - rho = 1e-13 and z = 1e10.
        let mut pts = Vec::new();
        for (i, rho) in [0.80, 0.81, 0.82, 0.83, 0.84, 0.85].iter().enumerate() {
            for (k, s) in [1e-4, 1e-3].iter().enumerate() {
                pts.push(pt(2 * i + k, *rho, *s));
            }
        }
        let e = |value| Estimate { value, err: 0.01 };
        let fit = CollapseFit {
            rho_c: e(0.83 + 1e-13),
            beta: e(1.6),
            delta: e(1.2),
            nu: Some(e(0.6)),
            quality: 1.0,
            used: Vec::new(),
            excluded: Vec::new(),
            n_bootstrap: 10,
            window: Vec::new(),
            undetermined: false,
        };
        let data = Data::new(&pts, Some(&fit));
        let f1b = fig1b(&data).unwrap();
        let xs: Vec<f64> = panel_rows(&f1b.panels[0].0).iter().map(|r| r.x).collect();
        assert_eq!(xs.len(), 3, "{xs:?}");
        assert!(xs.iter().all(|x| *x > 5e-3), "{xs:?}");
        let f3 = fig3(&data).unwrap();
        let rows = panel_rows(&f3.panels[0].0);
        assert_eq!(rows.len(), 10);
        assert!(rows
            .iter()
            .all(|r| r.x < 1e6 && (r.rho - 0.83).abs() > 1e-3));
        assert!(f3
            .notes
            .iter()
            .any(|n| n.contains("2 at rho = rho_c left out")));
    }

    /// Fig. 1a has the paper's linear axes, eta^-1 from zero to just above
    /// the largest point.
    #[test]
    fn fig1a_is_linear_from_zero() {
        let pts: Vec<Point> = [0.80, 0.82, 0.84]
            .iter()
            .enumerate()
            .map(|(i, rho)| pt(i, *rho, 1e-5))
            .collect();
        let data = Data::new(&pts, None);
        let f = fig1a(&data).unwrap();
        let panel = &f.panels[0].0;
        assert!(!panel.x.log && !panel.y.log);
        let (lo, hi) = panel.y.range.unwrap();
        let top = pts
            .iter()
            .map(|p| p.inv_eta.unwrap() + p.inv_eta_err.unwrap_or(0.0))
            .fold(0.0, f64::max);
        assert_eq!(lo, 0.0);
        assert!(hi > top && hi < 1.1 * top, "{hi} vs {top}");
    }

    #[test]
    fn amplitude_recovers_a_power_law() {
        let pts = (1..6).map(|i| {
            let x = 10f64.powi(-i);
            (x, 3.0 * x.powf(1.4))
        });
        assert!((amplitude(pts, 1.4).unwrap() - 3.0).abs() < 1e-12);
    }
}
