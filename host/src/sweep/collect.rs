//! The collected table: `shearjam sweep collect`.
//!
//! This module owns `DIR/summary.csv`: `index,id,dir` ([`TABLE_COLUMNS`]),
//! then the keys of the complete points' `summary.json` in the fixed order
//! of their one declaration, [`crate::run::summary::COLUMNS`] (each with its
//! type, unit and meaning), one row per complete point in index order, each
//! cell of its column's type: integers as integers, floats with Rust `{:e}`,
//! booleans `true`/`false`, a missing value (JSON null) empty in every type.
//! [`crate::table`] reads it back.

use super::manifest::{names, point_dir, read_manifest};
use crate::checkpoint::write_atomic;
use crate::io::table::{self, Column, ColumnType};
use crate::run::files;
use crate::run::summary::COLUMNS as SUMMARY_COLUMNS;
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

/// The columns `summary.csv` has before the summary's own
/// ([`crate::run::summary::COLUMNS`]).
pub const TABLE_COLUMNS: [Column; 3] = [
    Column {
        name: "index",
        ty: ColumnType::Int,
        unit: "",
        meaning: " The point's index in the sweep (its row in `manifest.csv`).",
    },
    Column {
        name: "id",
        ty: ColumnType::Text,
        unit: "",
        meaning: " The point's id: its folder's name under `points/`.",
    },
    Column {
        name: "dir",
        ty: ColumnType::Text,
        unit: "",
        meaning: " The point's folder, relative to the sweep.",
    },
];

/// Every column of `summary.csv`, in order: [`TABLE_COLUMNS`], then the
/// summary's (keys a summary has beyond these, from another shearjam
/// version, follow them in the table, alphabetically, as text).
pub fn columns() -> impl Iterator<Item = &'static Column> {
    TABLE_COLUMNS.iter().chain(SUMMARY_COLUMNS)
}

/// The type of column `name` (`None` for a column not in [`columns`]).
pub fn column_type(name: &str) -> Option<ColumnType> {
    columns().find(|c| c.name == name).map(|c| c.ty)
}

/// A JSON value as a cell of a column of type `ty`: null (and anything that
/// is not of the type: a number where a boolean belongs) empty; floats always
/// in `{:e}` form, integers as integers.
fn typed_cell(v: &serde_json::Value, ty: ColumnType) -> String {
    use serde_json::Value as J;
    let cell = match (ty, v) {
        (_, J::Null) => String::new(),
        (ColumnType::Float, J::Number(n)) => n
            .as_f64()
            .filter(|x| x.is_finite())
            .map_or(String::new(), |x| format!("{x:e}")),
        (ColumnType::Int, J::Number(n)) => n
            .as_u64()
            .map(|u| u.to_string())
            .or_else(|| n.as_i64().map(|i| i.to_string()))
            .unwrap_or_default(),
        (ColumnType::Bool, J::Bool(b)) => b.to_string(),
        (ColumnType::Text, J::String(s)) => s.clone(),
        (ColumnType::Text, other) => json_cell(other),
        _ => String::new(),
    };
    if ty.accepts(&cell) {
        cell
    } else {
        String::new()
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

/// Writes `DIR/summary.csv` atomically: the columns of [`columns`] in their
/// order (then keys of another version's summaries, alphabetically, as
/// text), one row per complete point in index order.
pub fn collect(dir: &Path) -> Result<CollectReport> {
    let entries = read_manifest(dir)?;
    let _lock = crate::folder::lock_folder(dir, "planning or collecting this sweep")?;
    let mut rows = Vec::new();
    let mut columns: Vec<String> = Vec::new();
    let mut missing = 0;
    for e in &entries {
        let path = point_dir(dir, e).join(files::SUMMARY);
        // A summary that is not one (garbage, cut short), or that no
        // finished checkpoint of this point stands behind, is an incomplete
        // point, as `sweep run` and `sweep status` see it.
        if crate::run::finished_in(&point_dir(dir, e)).is_none() {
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
            if column_type(k).is_none() && !columns.contains(k) {
                columns.push(k.clone());
            }
        }
        rows.push((e, fields));
    }
    // The documented columns in their order, then any others alphabetically.
    columns.sort();
    let columns: Vec<(String, ColumnType)> = SUMMARY_COLUMNS
        .iter()
        .map(|c| (c.name.to_string(), c.ty))
        .chain(columns.into_iter().map(|c| (c, ColumnType::Text)))
        .collect();
    let mut w = table::csv_writer(Vec::new());
    let header = TABLE_COLUMNS
        .iter()
        .map(|c| c.name.to_owned())
        .chain(columns.iter().map(|c| c.0.clone()));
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
                .map(|(c, ty)| fields.get(c).map_or(String::new(), |v| typed_cell(v, *ty))),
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
    fn typed_cells() {
        let v: serde_json::Value =
            serde_json::from_str(r#"[null, true, 3, 0.25, 1.0, "x"]"#).unwrap();
        let a = v.as_array().unwrap();
        assert_eq!(typed_cell(&a[0], ColumnType::Float), "");
        assert_eq!(typed_cell(&a[0], ColumnType::Bool), "");
        assert_eq!(typed_cell(&a[1], ColumnType::Bool), "true");
        assert_eq!(typed_cell(&a[2], ColumnType::Float), "3e0");
        assert_eq!(typed_cell(&a[2], ColumnType::Int), "3");
        assert_eq!(typed_cell(&a[4], ColumnType::Float), "1e0");
        assert_eq!(typed_cell(&a[3], ColumnType::Int), "");
        assert_eq!(typed_cell(&a[5], ColumnType::Bool), "");
        assert!(!ColumnType::Float.accepts("NaN") && !ColumnType::Float.accepts("null"));
        assert!(!ColumnType::Bool.accepts("True") && ColumnType::Bool.accepts(""));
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
