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
    num, register_font, write_figure, Axis, Csv, Figure, Fill, Mode, Panel, Point, Series, Style,
    BASE,
};
use crate::error::RunError;
use anyhow::Result;
use std::fmt::Write as _;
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

/// The columns of `timeseries.csv` (`time,strain,gamma_dot,...`) as rows of
/// numbers; an input error naming the file and line for anything else.
fn read_timeseries(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text = crate::io::bounded::read_regular_text(path, 4 << 30)
        .map_err(|e| input(format!("{}: {e}", path.display())))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_owned)
        .collect();
    for need in [
        "strain",
        "gamma_dot",
        "energy_per_particle",
        "p_xy",
        "contact_number",
    ] {
        if !header.iter().any(|h| h == need) {
            return Err(input(format!(
                "{}: no {need} column: not a shearjam time series",
                path.display()
            )));
        }
    }
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let row: Option<Vec<f64>> = line.split(',').map(|c| c.parse().ok()).collect();
        match row {
            Some(r) if r.len() == header.len() => rows.push(r),
            _ => {
                return Err(input(format!(
                    "{} line {}: not {} numbers",
                    path.display(),
                    k + 2,
                    header.len()
                )))
            }
        }
    }
    if rows.is_empty() {
        return Err(input(format!("{}: no rows yet", path.display())));
    }
    Ok((header, rows))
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

/// The y range of column `c` over the averaging window (the rows at or past
/// `transient` in strain), padded by a tenth of its span on each side;
/// `None` when the window has no finite value (a run still in its
/// transient: then the data set the range, the transient included).
fn window_range(rows: &[Vec<f64>], strain: usize, c: usize, transient: f64) -> Option<(f64, f64)> {
    let (lo, hi) = rows
        .iter()
        .filter(|r| r[strain] >= transient && r[c].is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
            (a.min(r[c]), b.max(r[c]))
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
    let (header, rows) = read_timeseries(&ts)?;
    let blocking = crate::run::run_blocking(dir)?;
    let col = |name: &str| header.iter().position(|h| h == name).unwrap_or(0);
    let strain = col("strain");
    // (column, panel title, y axis with its unit)
    let driven = if blocking.stress {
        ("gamma_dot", "strain rate", RATE_AXIS)
    } else {
        ("p_xy", "shear stress", "p_{xy} (ε/d^{2})")
    };
    register_font()?;
    std::fs::create_dir_all(out)
        .map_err(|e| input(format!("cannot create {}: {e}", out.display())))?;

    let mut panels = Vec::new();
    for (k, (name, title, y_label)) in [
        driven,
        ("energy_per_particle", "energy per particle", "U/N (ε)"),
        ("contact_number", "contact number", "contacts per particle"),
    ]
    .into_iter()
    .enumerate()
    {
        let c = col(name);
        let window = window_range(&rows, strain, c, blocking.transient);
        let pts: Vec<Point> = thin_curve(
            rows.iter()
                .map(|r| Point {
                    x: r[strain],
                    y: r[c],
                    err: None,
                })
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
        format!("error bar of the mean {}", driven.1),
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
    let mut ts_csv = format!(
        "strain,{},energy_per_particle,contact_number,averaged\n",
        driven.0
    );
    for r in &rows {
        let _ = writeln!(
            ts_csv,
            "{},{},{},{},{}",
            num(r[strain]),
            num(r[col(driven.0)]),
            num(r[col("energy_per_particle")]),
            num(r[col("contact_number")]),
            r[strain] >= blocking.transient
        );
    }
    let mut b_csv = String::from("level,block_size,n_blocks,error,error_of_error,chosen\n");
    for l in &blocking.levels {
        let chosen = blocking.estimate.is_some_and(|e| e.level == l.level);
        let _ = writeln!(
            b_csv,
            "{},{},{},{},{},{}",
            l.level,
            l.block_size,
            l.n_blocks,
            num(l.error),
            num(l.error_of_error),
            chosen
        );
    }
    let fig = Figure {
        name: "run",
        size: (BASE.0 * 2.0, BASE.1 * 0.75),
        panels,
        csvs: vec![
            Csv {
                name: "run_timeseries.csv".into(),
                text: ts_csv,
            },
            Csv {
                name: "run_blocking.csv".into(),
                text: b_csv,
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
        let rows: Vec<Vec<f64>> = (0..100)
            .map(|i| {
                let s = f64::from(i) * 0.1;
                vec![s, if i < 5 { 100.0 } else { 1.0 + f64::from(i % 2) }]
            })
            .collect();
        let (lo, hi) = window_range(&rows, 0, 1, 1.0).unwrap();
        assert!(
            (lo - 0.9).abs() < 1e-12 && (hi - 2.1).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(window_range(&rows, 0, 1, 1e9), None);
    }
}
