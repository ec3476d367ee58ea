//! The plan on disk: what `shearjam sweep plan` writes and every later
//! command reads.
//!
//! This module owns the copy `DIR/sweep.toml` (which marks the folder as
//! this plan's), `DIR/points/<id>/config.toml` and `value.json`, and
//! `DIR/manifest.csv` (`index,id,<keys>`, written last: a plan is complete
//! when it exists); re-planning the same file writes nothing, and a folder
//! that holds anything else is refused.

use super::language::{expand, parse, Plan};
use crate::checkpoint::write_atomic;
use crate::error::input;
use crate::io::table;
use crate::run::files;
use anyhow::{Context, Result};
use std::fs;
use std::path::{Path, PathBuf};

/// File and folder names of a plan.
pub mod names {
    /// The copy of the sweep file.
    pub const SWEEP: &str = "sweep.toml";
    /// One row per point.
    pub const MANIFEST: &str = "manifest.csv";
    /// The point folders.
    pub const POINTS: &str = "points";
    /// The SHA-256 of every point's `config.toml` as planned.
    pub const SUMS: &str = "plan.sha256";
    /// A point's grid values.
    pub const VALUE: &str = "value.json";
    /// The error of a point's failed attempt.
    pub const FAILED: &str = "failed";
    /// Held while a process runs the point.
    pub const LOCK: &str = crate::folder::LOCK_FILE;
    /// The collected table.
    pub const TABLE: &str = "summary.csv";
    /// Slurm output files.
    pub const LOGS: &str = "logs";
}

/// A TOML value as a table cell: floats with `{:e}` (the writer quotes).
fn cell(v: &toml::Value) -> String {
    match v {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => format!("{x:e}"),
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A TOML value as JSON: a non-finite float, or anything but a number or a
/// string, is null.
fn json_value(v: &toml::Value) -> serde_json::Value {
    match v {
        toml::Value::Integer(i) => (*i).into(),
        toml::Value::Float(x) => {
            serde_json::Number::from_f64(*x).map_or(serde_json::Value::Null, Into::into)
        }
        toml::Value::String(s) => s.clone().into(),
        _ => serde_json::Value::Null,
    }
}

/// `value.json`: the point's values, in key order.
fn value_json(values: &[(String, toml::Value)]) -> String {
    let map: serde_json::Map<String, serde_json::Value> = values
        .iter()
        .map(|(k, v)| (k.clone(), json_value(v)))
        .collect();
    serde_json::to_string_pretty(&map).expect("JSON of plain values") + "\n"
}

/// `manifest.csv`: `index,id,<keys>`, one row per point.
fn manifest_csv(plan: &Plan) -> Result<Vec<u8>> {
    let mut w = table::csv_writer(Vec::new());
    let header = ["index", "id"]
        .into_iter()
        .map(str::to_owned)
        .chain(plan.keys.iter().cloned());
    w.write_record(header)?;
    for p in &plan.points {
        let mut row = vec![p.index.to_string(), p.id.clone()];
        for k in &plan.keys {
            row.push(
                p.values
                    .iter()
                    .find(|(key, _)| key == k)
                    .map_or(String::new(), |(_, v)| cell(v)),
            );
        }
        w.write_record(&row)?;
    }
    w.into_inner().context("the manifest")
}

/// `plan.sha256`: one line per point, `<sha256>  points/<id>/config.toml`
/// (the format of `sha256sum`, so `sha256sum -c plan.sha256` checks it).
fn sums_text(plan: &Plan) -> String {
    plan.points
        .iter()
        .map(|p| {
            format!(
                "{}  {}/{}/{}\n",
                crate::run::text_hash(&p.config.to_toml()),
                names::POINTS,
                p.id,
                files::CONFIG
            )
        })
        .collect()
}

/// The plan's record of its points' configurations ([`names::SUMS`]): a
/// point runs, and counts as complete, only as the plan made it.
pub(super) struct PlanSums(std::collections::BTreeMap<String, String>);

impl PlanSums {
    /// Reads `DIR/plan.sha256`.
    pub(super) fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(names::SUMS);
        let text = crate::io::bounded::read_table_text(&path).map_err(|e| {
            input(format!(
                "cannot read {} ({e}): plan the sweep again with the same sweep file (`shearjam sweep plan SWEEP.toml --out {}`) to write it",
                path.display(),
                dir.display()
            ))
        })?;
        let mut sums = std::collections::BTreeMap::new();
        for (k, line) in text.lines().enumerate() {
            let parsed = line.split_once("  ").and_then(|(h, p)| {
                let id = p
                    .strip_prefix(names::POINTS)?
                    .strip_prefix('/')?
                    .strip_suffix(files::CONFIG)?
                    .strip_suffix('/')?;
                (h.len() == 64 && !id.is_empty()).then(|| (id.to_owned(), h.to_owned()))
            });
            let Some((id, h)) = parsed else {
                return Err(input(format!(
                    "{} line {}: expected \"<sha256>  points/<id>/config.toml\"",
                    path.display(),
                    k + 1
                )));
            };
            sums.insert(id, h);
        }
        Ok(Self(sums))
    }

    /// Refuses the point `e` of the plan in `dir` when its folder is a link
    /// or its `config.toml` is not the one the plan wrote (edited, or put
    /// there by hand).
    pub(super) fn check(&self, dir: &Path, e: &Entry) -> Result<()> {
        let pdir = point_dir(dir, e);
        if !fs::symlink_metadata(&pdir).is_ok_and(|m| m.is_dir()) {
            return Err(input(format!(
                "{}: not a folder of the plan (a link, or missing): restore it, or plan the sweep into a new folder",
                pdir.display()
            )));
        }
        let path = pdir.join(files::CONFIG);
        let text = crate::io::bounded::read_regular_text(&path, crate::io::bounded::MAX_TEXT_BYTES)
            .map_err(|err| input(format!("cannot read {}: {err}", path.display())))?;
        let now = crate::run::text_hash(&text);
        match self.0.get(&e.id) {
            Some(want) if *want == now => Ok(()),
            Some(_) => Err(input(format!(
                "{} is not the plan's (its SHA-256 differs from {}'s: edited since `sweep plan`?): restore it, or plan the changed sweep into a new folder",
                path.display(),
                dir.join(names::SUMS).display()
            ))),
            None => Err(input(format!(
                "{}: point {} is not listed there: plan the sweep again with the same sweep file",
                dir.join(names::SUMS).display(),
                e.id
            ))),
        }
    }
}

/// What `plan` did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlanReport {
    /// Points in the plan.
    pub points: usize,
    /// Files written (0 when the same plan was there already).
    pub written: usize,
}

/// Writes the plan of `file` into `out` (see the module docs). Re-planning
/// the same file into the same folder writes nothing; a folder that holds
/// another plan, or something else, is refused.
pub fn plan(file: &Path, out: &Path) -> Result<PlanReport> {
    let bytes = crate::io::bounded::read_regular(file, crate::io::bounded::MAX_TEXT_BYTES)
        .map_err(|e| input(format!("cannot read {}: {e}", file.display())))?;
    let text = String::from_utf8(bytes.clone())
        .map_err(|_| input(format!("{}: not UTF-8 text", file.display())))?;
    let sweep = parse(&text, &file.display().to_string()).map_err(input)?;
    let base = std::env::current_dir().context("the working directory")?;
    let plan = expand(&sweep, &base).map_err(|e| input(format!("{}: {e}", file.display())))?;
    // What `sweep run` would refuse (it runs no point with --allow-long),
    // refused now, before the folder is made.
    for p in &plan.points {
        crate::run::check_request(&p.config).map_err(|e| {
            let msg = crate::error::one_line(&e);
            let msg = msg
                .strip_suffix(" (or pass --allow-long to run it anyway)")
                .or_else(|| msg.strip_suffix(" (or pass --allow-long)"))
                .unwrap_or(&msg);
            input(format!(
                "{}: point {} ({}): {msg}; sweep run would refuse it: change the point, or run it alone with `shearjam run --allow-long`",
                file.display(),
                p.index,
                p.id
            ))
        })?;
    }

    let copy = out.join(names::SWEEP);
    match crate::io::bounded::read_regular(&copy, crate::io::bounded::MAX_TEXT_BYTES) {
        Ok(old) if old == bytes => {}
        Ok(_) => {
            return Err(input(format!(
                "--out {}: it holds the plan of another sweep file ({} differs from {}); plan into another folder",
                out.display(),
                copy.display(),
                file.display()
            )))
        }
        // No plan there: the rule of every --out.
        Err(_) => crate::folder::require_new_or_empty(out, "--out")?,
    }
    fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let _lock = crate::folder::lock_folder(out, "planning or collecting this sweep")?;
    let mut written = 0;
    // The copy first, durable: it marks the folder as this plan's.
    if crate::io::bounded::read_regular(&copy, crate::io::bounded::MAX_TEXT_BYTES)
        .ok()
        .as_deref()
        != Some(&bytes[..])
    {
        write_atomic(&copy, &bytes).with_context(|| format!("cannot write {}", copy.display()))?;
        written += 1;
    }
    // A plan without its manifest is this program's unfinished work (the
    // copy of the sweep file is the same): a file that differs there was
    // cut by a crash before the batch was synced, and is written again.
    let finished = out.join(names::MANIFEST).exists();
    let mut put = |path: &Path, content: &[u8]| -> Result<()> {
        match crate::io::bounded::read_regular(path, crate::io::bounded::MAX_TABLE_BYTES) {
            Ok(old) if old == content => Ok(()),
            Ok(_) if finished => Err(input(format!(
                "{} differs from what this plan gives (was it edited, or written by another shearjam version?); plan into another folder",
                path.display()
            ))),
            _ => {
                // One sync for the whole batch, before the manifest.
                crate::io::atomic::write_batched(path, content)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                written += 1;
                Ok(())
            }
        }
    };
    for p in &plan.points {
        let dir = out.join(names::POINTS).join(&p.id);
        fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        // A start file's fingerprint before the configuration that names
        // it: the point reads that file, with that content, when it runs.
        if let Some(init) = &p.config.init {
            let fp = crate::run::start_file::Fingerprint::take(init.path())?;
            put(&dir.join(crate::run::start_file::FILE), &fp.bytes())?;
        }
        put(&dir.join(files::CONFIG), p.config.to_toml().as_bytes())?;
        put(&dir.join(names::VALUE), value_json(&p.values).as_bytes())?;
    }
    put(&out.join(names::SUMS), sums_text(&plan).as_bytes())?;
    let manifest = out.join(names::MANIFEST);
    let rows = manifest_csv(&plan)?;
    match crate::io::bounded::read_regular(&manifest, crate::io::bounded::MAX_TABLE_BYTES) {
        Ok(old) if old == rows => {}
        Ok(_) => {
            return Err(input(format!(
                "{} differs from what this plan gives (was it edited, or written by another shearjam version?); plan into another folder",
                manifest.display()
            )))
        }
        // The manifest last and durable, after the batch is: a plan is
        // complete when it exists.
        Err(_) => {
            crate::io::atomic::sync_batch(out)
                .with_context(|| format!("cannot sync {}", out.display()))?;
            write_atomic(&manifest, &rows)
                .with_context(|| format!("cannot write {}", manifest.display()))?;
            written += 1;
        }
    }
    Ok(PlanReport {
        points: plan.points.len(),
        written,
    })
}

/// A point as the manifest lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    /// Index.
    pub index: usize,
    /// Id, the folder under `points/`.
    pub id: String,
}

/// Reads `DIR/manifest.csv`.
pub fn read_manifest(dir: &Path) -> Result<Vec<Entry>> {
    let path = dir.join(names::MANIFEST);
    let text = crate::io::bounded::read_table_text(&path).map_err(|e| {
        if e.kind() != std::io::ErrorKind::NotFound {
            return input(format!("cannot read {}: {e}", path.display()));
        }
        input(format!(
            "{}: no {} (not a sweep plan; make one with `shearjam sweep plan SWEEP.toml --out {}`)",
            dir.display(),
            names::MANIFEST,
            dir.display()
        ))
    })?;
    let rows = table::records(&text).map_err(|e| input(format!("{}: {e}", path.display())))?;
    let mut rows = rows.into_iter();
    if !rows
        .next()
        .is_some_and(|(_, h)| h.get(0) == Some("index") && h.get(1) == Some("id"))
    {
        return Err(input(format!("{}: no index,id header", path.display())));
    }
    let cut = |why: String| {
        input(format!(
            "{}: {why}: the manifest is cut short (remove it and plan again with the same sweep file to rewrite it)",
            path.display()
        ))
    };
    if !text.ends_with('\n') {
        return Err(cut("the last row has no line end".into()));
    }
    let mut out = Vec::new();
    for (row, (line, cells)) in rows.enumerate() {
        let index = cells.get(0).and_then(|s| s.parse::<usize>().ok());
        let id = cells
            .get(1)
            .filter(|s| !s.is_empty() && !s.contains(['/', '\\']));
        match (index, id) {
            (Some(i), Some(id)) if i == row => out.push(Entry {
                index: i,
                id: id.to_owned(),
            }),
            _ => {
                return Err(input(format!(
                    "{} line {line}: expected index {row} and an id",
                    path.display()
                )))
            }
        }
    }
    // The plan's own count: the grid of the sweep file copied beside it.
    let planned = crate::io::bounded::read_regular_text(
        &dir.join(names::SWEEP),
        crate::io::bounded::MAX_TEXT_BYTES,
    )
    .ok()
    .and_then(|t| parse(&t, names::SWEEP).ok())
    .and_then(|s| s.points());
    if let Some(m) = planned.filter(|&m| m != out.len()) {
        return Err(cut(format!(
            "it lists {} points but {} plans {m}",
            out.len(),
            dir.join(names::SWEEP).display()
        )));
    }
    Ok(out)
}

/// The folder of a point.
pub(super) fn point_dir(dir: &Path, e: &Entry) -> PathBuf {
    dir.join(names::POINTS).join(&e.id)
}
