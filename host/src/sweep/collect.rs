//! The collected table: `shearjam sweep collect`.
//!
//! This module owns `DIR/summary.csv`: `index,id,dir`, then every key of the
//! complete points' `summary.json`, one row per complete point in index
//! order, with JSON values written as table cells (null empty, integers as
//! integers, other numbers with Rust `{:e}`). [`crate::table`] reads it back.

use super::manifest::{names, point_dir, read_manifest};
use crate::checkpoint::write_atomic;
use crate::run::files;
use crate::table;
use anyhow::{Context, Result};
use std::io;
use std::path::{Path, PathBuf};

/// A JSON value as a table cell: null empty, integers as integers, other
/// numbers with Rust `{:e}`, booleans `true`/`false`, strings as they are
/// (the writer quotes), arrays and objects as JSON.
fn json_cell(v: &serde_json::Value) -> String {
    use serde_json::Value as J;
    match v {
        J::Null => String::new(),
        J::Bool(b) => b.to_string(),
        J::Number(n) => {
            if let Some(u) = n.as_u64() {
                u.to_string()
            } else if let Some(i) = n.as_i64() {
                i.to_string()
            } else {
                n.as_f64().map_or(String::new(), |x| format!("{x:e}"))
            }
        }
        J::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// What `collect` wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CollectReport {
    /// The table.
    pub path: PathBuf,
    /// Rows (complete points).
    pub rows: usize,
    /// Points not complete, left out.
    pub missing: usize,
}

/// Writes `DIR/summary.csv` atomically: `index,id,dir`, then every key of
/// the points' `summary.json` (in their order; keys only some points have
/// come after, in order of first appearance), one row per complete point in
/// index order.
pub fn collect(dir: &Path) -> Result<CollectReport> {
    let entries = read_manifest(dir)?;
    let mut rows = Vec::new();
    let mut columns: Vec<String> = Vec::new();
    let mut missing = 0;
    for e in &entries {
        let path = point_dir(dir, e).join(files::SUMMARY);
        // A summary that is not one (garbage, cut short) is an incomplete
        // point, as `sweep run` and `sweep status` see it.
        if crate::run::status_in(&point_dir(dir, e)).is_none() {
            missing += 1;
            continue;
        }
        let text = match crate::io::bounded::read_regular_text(
            &path,
            crate::io::bounded::MAX_TEXT_BYTES,
        ) {
            Ok(t) => t,
            Err(err) if err.kind() == io::ErrorKind::NotFound => {
                missing += 1;
                continue;
            }
            Err(err) => return Err(err).with_context(|| format!("cannot read {}", path.display())),
        };
        // serde_json's `preserve_order`: the keys in the file's order.
        let fields: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a JSON object", path.display()))?;
        for k in fields.keys() {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
        rows.push((e, fields));
    }
    let mut w = table::csv_writer(Vec::new());
    let header = ["index", "id", "dir"]
        .into_iter()
        .map(str::to_owned)
        .chain(columns.iter().cloned());
    w.write_record(header)?;
    for (e, fields) in &rows {
        let mut row = vec![
            e.index.to_string(),
            e.id.clone(),
            format!("{}/{}", names::POINTS, e.id),
        ];
        row.extend(
            columns
                .iter()
                .map(|c| fields.get(c).map_or(String::new(), json_cell)),
        );
        w.write_record(&row)?;
    }
    let out = w.into_inner().context("the table")?;
    let path = dir.join(names::TABLE);
    write_atomic(&path, &out).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(CollectReport {
        path,
        rows: rows.len(),
        missing,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_cells() {
        let v: serde_json::Value =
            serde_json::from_str(r#"[null, true, 3, -2, 0.25, 1.0, "a,b", 1e-300]"#).unwrap();
        let cells: Vec<String> = v.as_array().unwrap().iter().map(json_cell).collect();
        assert_eq!(
            cells,
            ["", "true", "3", "-2", "2.5e-1", "1e0", "a,b", "1e-300"]
        );
        let mut w = table::csv_writer(Vec::new());
        w.write_record(&cells).unwrap();
        let line = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(line, ",true,3,-2,2.5e-1,1e0,\"a,b\",1e-300\n");
    }

    #[test]
    fn summary_keys_keep_their_file_order() {
        // The columns follow summary.json, which is not alphabetical.
        let m: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(r#"{"n": 1, "rho": 0.8, "ensemble": "stress", "alpha": 2}"#)
                .unwrap();
        assert_eq!(
            m.keys().collect::<Vec<_>>(),
            ["n", "rho", "ensemble", "alpha"]
        );
    }
}
