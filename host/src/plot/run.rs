//! `shearjam plot run DIR`: one run's time series and the blocking curve of
//! its error bar, on the chart toolkit (SVG, PNG and the CSVs of the plotted
//! numbers).
//!
//! Four panels side by side: the driven quantity against strain (gamma-dot
//! under stress control, p_xy under rate control), the energy per particle
//! and the contact number, each with the transient marked by a vertical line
//! at the strain where averaging begins and its y axis scaled to the
//! averaging window (the transient is drawn, clipped, but its start-up
//! spike does not set the scale); and the Flyvbjerg–Petersen blocking
//! error of the mean against the block level (error bars: the error's own
//! Gaussian uncertainty), with the level the run chose marked, so a user sees
//! whether the error reached a plateau. Every axis names its unit, in the
//! model's units (docs/model.md): lengths in the small diameter d, energies
//! in eps, time in d^2/(D eps).

use super::chart::{
    register_font, write_figure, Axis, Csv, Figure, Fill, Mode, Panel, Point, Series, Style, BASE,
};
use crate::error::RunError;
use crate::io::table::{self, Sci};
use crate::run::TimeseriesRow;
use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What `plot_run` drew.
#[derive(Clone, Debug, PartialEq)]
pub struct RunPlotReport {
    /// The files written (SVG, PNG, CSVs).
    pub files: Vec<PathBuf>,
    /// Time-series rows plotted.
    pub rows: usize,
    /// Blocking levels plotted.
    pub levels: usize,
    /// Whether the run's blocking reached a plateau.
    pub converged: Option<bool>,
}

fn input(msg: String) -> anyhow::Error {
    RunError::Input(msg).into()
}

/// The rows of `timeseries.csv` ([`TimeseriesRow`], its columns by name);
/// an input error in one line naming the file (and the missing column, or
/// the line and column of a cell that is not a number) for anything else.
fn read_timeseries(path: &Path) -> Result<Vec<TimeseriesRow>> {
    let text = crate::io::bounded::read_regular_text(path, 4 << 30)
        .map_err(|e| input(format!("{}: {e}", path.display())))?;
    let rows: Vec<TimeseriesRow> = table::read_rows(&text, path).map_err(|e| {
        input(format!(
            "{}: not a shearjam time series",
            crate::error::one_line(&e)
        ))
    })?;
    if rows.is_empty() {
        return Err(input(format!("{}: no rows yet", path.display())));
    }
    Ok(rows)
}

/// The most points a time-series curve is drawn with: a long run's
/// millions of rows become this many, bucket by bucket in order, keeping
/// each bucket's lowest and highest value (every spike stays visible).
/// `run_timeseries.csv` keeps every row.
const MAX_CURVE_POINTS: usize = 8000;

/// `pts` (in drawing order) cut to at most `max` points: the lowest and the
/// highest `y` of each of `max / 2` equal buckets, in their order.
fn thin_curve(pts: Vec<Point>, max: usize) -> Vec<Point> {
    if pts.len() <= max {
        return pts;
    }
    let per = pts.len().div_ceil((max / 2).max(1));
    let mut out = Vec::with_capacity(max);
    for bucket in pts.chunks(per) {
        let by_y = |a: &&Point, b: &&Point| a.y.total_cmp(&b.y);
        let lo = bucket.iter().enumerate().min_by(|a, b| by_y(&a.1, &b.1));
        let hi = bucket.iter().enumerate().max_by(|a, b| by_y(&a.1, &b.1));
        if let (Some((i, l)), Some((j, h))) = (lo, hi) {
            let (first, second) = if i <= j { (l, h) } else { (h, l) };
            let copy = |p: &Point| Point {
                x: p.x,
                y: p.y,
                err: p.err,
            };
            out.push(copy(first));
            if i != j {
                out.push(copy(second));
            }
        }
    }
    out
}

/// The strain axis's label: strain is dimensionless.
const STRAIN_AXIS: &str = "strain γ (dimensionless)";

/// The strain rate's axis: 1/time, time in d^2/(D eps).
const RATE_AXIS: &str = "γ̇ (D ε/d^{2})";

/// The y range of the values `(strain, y)` over the averaging window (those
/// at or past `transient` in strain), padded by a tenth of its span on each
/// side; `None` when the window has no finite value (a run still in its
/// transient: then the data set the range, the transient included).
fn window_range(pts: &[(f64, f64)], transient: f64) -> Option<(f64, f64)> {
    let (lo, hi) = pts
        .iter()
        .filter(|(s, y)| *s >= transient && y.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, y)| {
            (a.min(*y), b.max(*y))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return None;
    }
    let pad = if hi > lo {
        0.1 * (hi - lo)
    } else {
        0.05 * lo.abs().max(1e-12)
    };
    Some((lo - pad, hi + pad))
}

/// One row of `run_timeseries.csv`: the plotted numbers of a time-series
/// row. Its second column is named after the driven quantity
/// (`gamma_dot` or `p_xy`), so the header is [`run_series_header`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunSeriesRow {
    strain: Option<Sci>,
    driven: Option<Sci>,
    energy_per_particle: Option<Sci>,
    contact_number: Option<Sci>,
    /// False before averaging began (the transient).
    averaged: bool,
}

/// `run_timeseries.csv`'s header: [`RunSeriesRow`]'s columns with
/// `driven` named.
fn run_series_header(driven: &str) -> String {
    let names: Vec<&str> = table::columns::<RunSeriesRow>()
        .iter()
        .map(|c| if *c == "driven" { driven } else { c })
        .collect();
    names.join(",") + "\n"
}

/// One row of `run_blocking.csv`: a block level of the error analysis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct BlockingRow {
    level: u32,
    block_size: u64,
    n_blocks: u64,
    error: Option<Sci>,
    error_of_error: Option<Sci>,
    /// The level the run chose.
    chosen: bool,
}

/// Draws `run.svg` and `run.png` (with `run_timeseries.csv` and
/// `run_blocking.csv`) for the run in `dir` into `out`. A folder that is not
/// a run (no `timeseries.csv`, no checkpoint) is an input error, and nothing
/// is written.
pub fn plot_run(dir: &Path, out: &Path) -> Result<RunPlotReport> {
    if !dir.is_dir() {
        return Err(input(format!("{}: no such run folder", dir.display())));
    }
    let ts = dir.join(crate::run::files::TIMESERIES);
    if !ts.is_file() {
        return Err(input(format!(
            "{}: no {} (not a run folder)",
            dir.display(),
            crate::run::files::TIMESERIES
        )));
    }
    let rows = read_timeseries(&ts)?;
    let blocking = crate::run::run_blocking(dir)?;
    type Column = fn(&TimeseriesRow) -> f64;
    // (column, its value, panel title, y axis with its unit)
    let driven: (&str, Column, &str, &str) = if blocking.stress {
        ("gamma_dot", |r| r.gamma_dot.0, "strain rate", RATE_AXIS)
    } else {
        ("p_xy", |r| r.p_xy.0, "shear stress", "p_{xy} (ε/d^{2})")
    };
    register_font()?;
    std::fs::create_dir_all(out)
        .map_err(|e| input(format!("cannot create {}: {e}", out.display())))?;

    let mut panels = Vec::new();
    let energy: Column = |r| r.energy_per_particle.0;
    let contacts: Column = |r| r.contact_number.0;
    for (k, (name, value, title, y_label)) in [
        driven,
        (
            "energy_per_particle",
            energy,
            "energy per particle",
            "U/N (ε)",
        ),
        (
            "contact_number",
            contacts,
            "contact number",
            "contacts per particle",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let values: Vec<(f64, f64)> = rows.iter().map(|r| (r.strain.0, value(r))).collect();
        let window = window_range(&values, blocking.transient);
        let pts: Vec<Point> = thin_curve(
            values
                .iter()
                .map(|&(x, y)| Point { x, y, err: None })
                .collect(),
            MAX_CURVE_POINTS,
        );
        let (lo, hi) = window.unwrap_or((f64::NAN, f64::NAN));
        let mut y = Axis::lin(y_label);
        y.range = window;
        let mut panel = Panel::new(title.to_string(), Axis::lin(STRAIN_AXIS), y);
        panel.series.push(Series {
            label: name.to_string(),
            style: Style::nth(k),
            fill: Fill::Always,
            mode: Mode::Curve,
            points: pts,
            in_legend: false,
            join: true,
        });
        if lo.is_finite() && hi.is_finite() {
            panel.series.push(Series {
                label: "end of the transient".to_string(),
                style: Style::nth(6),
                fill: Fill::Always,
                mode: Mode::Curve,
                points: vec![
                    Point {
                        x: blocking.transient,
                        y: lo,
                        err: None,
                    },
                    Point {
                        x: blocking.transient,
                        y: hi,
                        err: None,
                    },
                ],
                in_legend: true,
                join: true,
            });
        }
        panel.legend = super::chart::LegendAt::InsideTopRight;
        panels.push((panel, 0.25));
    }

    let mut bpanel = Panel::new(
        format!("error bar of the mean {}", driven.2),
        Axis::lin("block level k (blocks of 2^{k} ticks of time)"),
        Axis::log(if blocking.stress {
            "error of the mean γ̇ (D ε/d^{2})"
        } else {
            "error of the mean p_{xy} (ε/d^{2})"
        }),
    );
    let levels: Vec<&crate::stats::BlockLevel> = blocking
        .levels
        .iter()
        .filter(|l| l.error.is_finite() && l.error > 0.0)
        .collect();
    bpanel.series.push(Series {
        label: "blocking".into(),
        style: Style::nth(0),
        fill: Fill::Always,
        mode: Mode::Points,
        points: levels
            .iter()
            .map(|l| Point {
                x: f64::from(l.level),
                y: l.error,
                err: Some(l.error_of_error).filter(|e| e.is_finite() && *e < l.error),
            })
            .collect(),
        in_legend: true,
        join: true,
    });
    let converged = blocking.estimate.map(|e| e.converged);
    if let Some(e) = blocking.estimate {
        if e.error.is_finite() && e.error > 0.0 {
            bpanel.series.push(Series {
                label: format!(
                    "chosen: k = {} ({})",
                    e.level,
                    if e.converged {
                        "plateau"
                    } else {
                        "no plateau: a lower bound"
                    }
                ),
                style: Style::nth(1),
                fill: Fill::Always,
                mode: Mode::Points,
                points: vec![Point {
                    x: f64::from(e.level),
                    y: e.error,
                    err: None,
                }],
                in_legend: true,
                join: false,
            });
        }
    }
    if levels.is_empty() {
        bpanel.message = Some("no blocks yet (the run is in its transient)".into());
    }
    bpanel.legend = super::chart::LegendAt::InsideTopRight;
    panels.push((bpanel, 0.25));

    // Plain CSV: a header, then one row of numbers per time-series row; the
    // transient is the `averaged` column (false before averaging began).
    let mut ts_csv = run_series_header(driven.0).into_bytes();
    for r in &rows {
        ts_csv.extend(table::row_bytes(&RunSeriesRow {
            strain: Sci::finite(r.strain.0),
            driven: Sci::finite((driven.1)(r)),
            energy_per_particle: Sci::finite(r.energy_per_particle.0),
            contact_number: Sci::finite(r.contact_number.0),
            averaged: r.strain.0 >= blocking.transient,
        })?);
    }
    let b_rows: Vec<BlockingRow> = blocking
        .levels
        .iter()
        .map(|l| BlockingRow {
            level: l.level,
            block_size: l.block_size,
            n_blocks: l.n_blocks,
            error: Sci::finite(l.error),
            error_of_error: Sci::finite(l.error_of_error),
            chosen: blocking.estimate.is_some_and(|e| e.level == l.level),
        })
        .collect();
    let b_csv = table::write_rows(&b_rows)?;
    let fig = Figure {
        name: "run",
        size: (BASE.0 * 2.0, BASE.1 * 0.75),
        panels,
        csvs: vec![
            Csv {
                name: "run_timeseries.csv".into(),
                text: String::from_utf8(ts_csv)?,
            },
            Csv {
                name: "run_blocking.csv".into(),
                text: String::from_utf8(b_csv)?,
            },
        ],
        notes: Vec::new(),
    };
    let files = write_figure(&fig, out)?;
    Ok(RunPlotReport {
        files,
        rows: rows.len(),
        levels: blocking.levels.len(),
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thinned_curve_keeps_every_bucket_s_extremes() {
        let point = |x: f64, y: f64| Point { x, y, err: None };
        let pts: Vec<Point> = (0..1_000_003)
            .map(|i| match i {
                654_321 => point(i as f64, 9.0),
                12 => point(i as f64, -9.0),
                _ => point(i as f64, (i as f64 * 0.001).sin()),
            })
            .collect();
        let thin = thin_curve(pts, 8000);
        assert!(thin.len() <= 8000, "{}", thin.len());
        assert!(thin.windows(2).all(|w| w[0].x < w[1].x), "not in order");
        assert!(thin.iter().any(|p| p.y == 9.0 && p.x == 654_321.0));
        assert!(thin.iter().any(|p| p.y == -9.0 && p.x == 12.0));
        let short: Vec<Point> = (0..10).map(|i| point(f64::from(i), 0.0)).collect();
        assert_eq!(thin_curve(short, 8000).len(), 10);
    }

    #[test]
    fn the_y_range_is_the_averaging_window_s() {
        // A start-up spike of 100 in the transient, then values in [1, 2].
        let pts: Vec<(f64, f64)> = (0..100)
            .map(|i| {
                let s = f64::from(i) * 0.1;
                (s, if i < 5 { 100.0 } else { 1.0 + f64::from(i % 2) })
            })
            .collect();
        let (lo, hi) = window_range(&pts, 1.0).unwrap();
        assert!(
            (lo - 0.9).abs() < 1e-12 && (hi - 2.1).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(window_range(&pts, 1e9), None);
    }

    /// The plot's own CSVs read back as they were written.
    #[test]
    fn the_plot_s_tables_round_trip() {
        let rows = [
            RunSeriesRow {
                strain: Some(Sci(0.5)),
                driven: Some(Sci(1e-4)),
                energy_per_particle: None,
                contact_number: Some(Sci(4.0)),
                averaged: false,
            },
            RunSeriesRow {
                strain: Some(Sci(2.0)),
                driven: None,
                energy_per_particle: Some(Sci(3e-7)),
                contact_number: Some(Sci(4.5)),
                averaged: true,
            },
        ];
        let mut text = run_series_header("p_xy").into_bytes();
        for r in &rows {
            text.extend(table::row_bytes(r).unwrap());
        }
        let text = String::from_utf8(text).unwrap();
        assert_eq!(
            text,
            "strain,p_xy,energy_per_particle,contact_number,averaged\n\
             5e-1,1e-4,,4e0,false\n2e0,,3e-7,4.5e0,true\n"
        );
        let back: Vec<RunSeriesRow> =
            table::read_rows(&text.replace("p_xy", "driven"), Path::new("t.csv")).unwrap();
        assert_eq!(back, rows);
        let levels = [BlockingRow {
            level: 3,
            block_size: 8,
            n_blocks: 12,
            error: Some(Sci(2.5e-3)),
            error_of_error: None,
            chosen: true,
        }];
        let text = String::from_utf8(table::write_rows(&levels).unwrap()).unwrap();
        assert_eq!(
            text,
            "level,block_size,n_blocks,error,error_of_error,chosen\n3,8,12,2.5e-3,,true\n"
        );
        let back: Vec<BlockingRow> = table::read_rows(&text, Path::new("b.csv")).unwrap();
        assert_eq!(back, levels);
    }
}
