//! File formats: GSD trajectories, extended XYZ snapshots, the snapshot type
//! they share, and the small CSV products of a run.

pub mod atomic;
pub mod bounded;
pub mod gsd;
pub mod own_files;
pub mod snapshot;
pub mod stdout;
pub mod xyz;

pub use snapshot::Snapshot;

use crate::stats::Gx;
use atomic::write_atomic;
use std::path::Path;

/// Writes `gx.csv` ([`gx_csv`]) atomically.
pub fn write_gx(path: &Path, gx: &Gx) -> std::io::Result<()> {
    write_atomic(path, gx_csv(gx).as_bytes())
}

/// `gx.csv`: `x,g,err` with `g = g(x)/g(0)` at bin centres and its
/// jackknife error (empty values where undefined).
pub fn gx_csv(gx: &Gx) -> String {
    let mut text = String::from("x,g,err\n");
    for p in gx.result() {
        let num = |v: f64| {
            if v.is_finite() {
                format!("{v:e}")
            } else {
                String::new()
            }
        };
        text.push_str(&format!("{:e},{},{}\n", p.x, num(p.g), num(p.err)));
    }
    text
}
