//! File formats: GSD trajectories, extended XYZ snapshots, the snapshot type
//! they share, the small CSV products of a run, and the one CSV dialect of
//! every table (`table`).

pub mod atomic;
pub mod bounded;
pub mod gsd;
pub mod own_files;
pub mod snapshot;
pub mod stdout;
pub mod table;
pub mod xyz;

pub use snapshot::Snapshot;

use crate::stats::Gx;
use atomic::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::Path;
use table::Sci;

/// Writes `gx.csv` ([`gx_csv`]) atomically.
pub fn write_gx(path: &Path, gx: &Gx) -> std::io::Result<()> {
    write_atomic(path, gx_csv(gx).as_bytes())
}

/// One row of `gx.csv`: a bin centre `x`, `g = g(x)/g(0)` there and its
/// jackknife error, each empty where undefined.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GxRow {
    /// The bin centre.
    pub x: Sci,
    /// `g(x)/g(0)`.
    pub g: Option<Sci>,
    /// Its jackknife error.
    pub err: Option<Sci>,
}

/// `gx.csv`: `x,g,err` with `g = g(x)/g(0)` at bin centres and its
/// jackknife error (empty values where undefined).
pub fn gx_csv(gx: &Gx) -> String {
    let rows: Vec<GxRow> = gx
        .result()
        .iter()
        .map(|p| GxRow {
            x: Sci(p.x),
            g: Sci::finite(p.g),
            err: Sci::finite(p.err),
        })
        .collect();
    // Rows of numbers into a Vec: nothing can fail, nothing needs quotes.
    String::from_utf8(table::write_rows(&rows).unwrap_or_default()).unwrap_or_default()
}
