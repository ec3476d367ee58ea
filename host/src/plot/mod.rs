//! Figures: `shearjam plot` (the paper's figures from a sweep) and the
//! throughput figure of `shearjam bench`.
//!
//! Two layers: `figures` decides what the paper's Figs. 1a, 1b, 2, 3 and 4
//! show (which points, plotted against what, the fitted lines, the CSV of
//! the plotted numbers), and `chart` is the small toolkit on plotters that
//! draws any such description as SVG and PNG. `throughput` is the bench's
//! one figure on the same toolkit. Every figure is written as SVG and PNG
//! with, beside it, the CSV of exactly the numbers it plots.

mod chart;
mod figures;
mod run;
mod throughput;

pub use chart::FONT_FAMILY;
pub use figures::{plot_all, plot_figures, PlotReport, FIGURES};
pub use run::{plot_run, RunPlotReport};
pub use throughput::{plot_throughput, Curve};
