//! The collected table: `shearjam sweep collect`.
//!
//! This module owns `DIR/summary.csv`: `index,id,dir`, then every key of the
//! complete points' `summary.json`, one row per complete point in index
//! order, with JSON values written as table cells (null empty, integers as
//! integers, other numbers with Rust `{:e}`). [`crate::table`] reads it back.

use super::manifest::{csv_cell, names, point_dir, read_manifest};
use crate::checkpoint::write_atomic;
use crate::run::files;
use anyhow::{Context, Result};
use serde::de::{Deserializer, MapAccess, Visitor};
use serde::Deserialize;
use std::fmt::Write as _;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// A JSON object with its keys in file order.
struct Ordered(Vec<(String, serde_json::Value)>);

impl<'de> Deserialize<'de> for Ordered {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Ordered;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Ordered, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = m.next_entry::<String, serde_json::Value>()? {
                    out.push(entry);
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(V)
    }
}

/// A JSON value in a CSV cell: null empty, integers as integers, other
/// numbers with Rust `{:e}`, booleans `true`/`false`, strings as they are.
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
        J::String(s) => csv_cell(s),
        other => csv_cell(&other.to_string()),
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
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(err) if err.kind() == io::ErrorKind::NotFound => {
                missing += 1;
                continue;
            }
            Err(err) => return Err(err).with_context(|| format!("cannot read {}", path.display())),
        };
        let Ordered(fields) = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a JSON object", path.display()))?;
        for (k, _) in &fields {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
        rows.push((e, fields));
    }
    let mut out = String::from("index,id,dir");
    for c in &columns {
        out.push(',');
        out.push_str(&csv_cell(c));
    }
    out.push('\n');
    for (e, fields) in &rows {
        let _ = write!(out, "{},{},{}/{}", e.index, e.id, names::POINTS, e.id);
        for c in &columns {
            out.push(',');
            if let Some((_, v)) = fields.iter().find(|(k, _)| k == c) {
                out.push_str(&json_cell(v));
            }
        }
        out.push('\n');
    }
    let path = dir.join(names::TABLE);
    write_atomic(&path, out.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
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
            ["", "true", "3", "-2", "2.5e-1", "1e0", "\"a,b\"", "1e-300"]
        );
    }
}
