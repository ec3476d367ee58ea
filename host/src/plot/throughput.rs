//! The throughput figure of `shearjam bench --plot`: particle-steps per
//! second against N, one curve per code, drawn with the chart toolkit.

use super::chart::{
    plain_label, register_font, write_figure, Axis, Csv, Figure, Fill, Mode, Panel, Point, Series,
    Style, BASE,
};
use crate::io::table::{self, Sci};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One row of `throughput.csv`: a code's timing at one N.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThroughputRow {
    /// The code (the curve's label).
    pub code: String,
    /// Particles.
    pub n: u64,
    /// The median of the timed runs.
    pub particle_steps_per_s: Option<Sci>,
    /// The slowest.
    pub min: Option<Sci>,
    /// The fastest.
    pub max: Option<Sci>,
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
        let timings = points
            .iter()
            .map(|&(n, median, lo, hi)| Point {
                x: n,
                y: median,
                // Symmetric bars in the log plot would misstate a skewed
                // spread: the larger side is drawn.
                err: Some((hi - median).max(median - lo)).filter(|e| e.is_finite()),
            })
            .collect();
        panel.series.push(Series {
            label: label.clone(),
            style: Style::nth(k),
            fill: Fill::Always,
            mode: Mode::Points,
            points: timings,
            in_legend: true,
            join: true,
        });
    }
    let rows: Vec<ThroughputRow> = curves
        .iter()
        .flat_map(|(label, points)| {
            points.iter().map(|&(n, m, lo, hi)| ThroughputRow {
                code: plain_label(label),
                n: n as u64,
                particle_steps_per_s: Sci::finite(m),
                min: Sci::finite(lo),
                max: Sci::finite(hi),
            })
        })
        .collect();
    let text = String::from_utf8(table::write_rows(&rows)?)?;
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
