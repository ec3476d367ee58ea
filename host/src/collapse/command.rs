//! `shearjam analyze collapse`: a sweep table in, the report out (and the
//! fit as JSON where asked).

use super::pipeline::analyze_collapse;
use super::report::report;
use super::types::{input_error, FitOptions};
use crate::table;
use anyhow::{Context, Result};
use std::path::Path;

/// The most bootstrap replicates `analyze collapse` takes (each is a whole
/// refit: 100 take seconds, this many hours).
pub const MAX_BOOTSTRAP: usize = 100_000;

/// The options' ranges, checked before the table is read: an input error
/// naming the bad value (by its flag) and what is accepted.
fn check_options(a: &FitOptions) -> Result<()> {
    let bad = |flag: &str, v: f64, accepted: &str| {
        Err(input_error(format!("{flag} {v}: accepted {accepted}")))
    };
    if a.bootstrap > MAX_BOOTSTRAP {
        return Err(input_error(format!(
            "--bootstrap {}: accepted 0 to {MAX_BOOTSTRAP}",
            a.bootstrap
        )));
    }
    if let Some(s) = a.sigma_max.filter(|s| !(s.is_finite() && *s > 0.0)) {
        return bad("--sigma-max", s, "a finite stress above 0");
    }
    if let Some(w) = a.rho_window.filter(|w| !(w.is_finite() && *w > 0.0)) {
        return bad("--rho-window", w, "a finite width above 0");
    }
    if !(0.0..=1.0).contains(&a.min_overlap) {
        return bad("--min-overlap", a.min_overlap, "[0, 1]");
    }
    Ok(())
}

/// The `--out` rule for a file: a new file, or a fit this command wrote
/// (which it replaces). A FIFO, a device, a folder or a link, or a file
/// that is not a collapse fit, is refused before the fit runs.
fn check_out(out: &Path) -> Result<()> {
    let shown = out.display();
    let Ok(meta) = std::fs::symlink_metadata(out) else {
        return Ok(());
    };
    if !meta.is_file() {
        return Err(input_error(format!(
            "--out {shown}: exists and is not a regular file (a FIFO, a device, a folder or a link); name a new file"
        )));
    }
    let ours = crate::io::bounded::read_regular_text(out, crate::io::bounded::MAX_TEXT_BYTES)
        .ok()
        .is_some_and(|t| serde_json::from_str::<crate::table::CollapseFit>(&t).is_ok());
    if !ours {
        return Err(input_error(format!(
            "--out {shown}: exists and is not a collapse fit shearjam wrote; name a new file"
        )));
    }
    Ok(())
}

/// Fits the collapse to the sweep table at `table`, prints the report and
/// writes the fit as JSON to `out`; input problems are
/// [`RunError::Input`](crate::error::RunError::Input).
pub fn command(table: &Path, out: Option<&Path>, opts: &FitOptions) -> Result<()> {
    check_options(opts)?;
    if let Some(out) = out {
        check_out(out)?;
    }
    let points = table::read_table(table).map_err(|e| input_error(crate::error::one_line(&e)))?;
    let analysis = analyze_collapse(&points, opts).map_err(|e| {
        if crate::error::is_input(&e) {
            input_error(format!("{}: {e}", table.display()))
        } else {
            e
        }
    })?;
    crate::io::stdout::text(&report(&analysis, &points))?;
    if let Some(out) = out {
        let json = serde_json::to_string_pretty(&analysis.fit)?;
        crate::io::atomic::write_atomic(out, format!("{json}\n").as_bytes())
            .with_context(|| format!("cannot write {}", out.display()))?;
        crate::outln!("fit written to {}", out.display())?;
    }
    Ok(())
}
