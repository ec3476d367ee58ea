//! Sweeps: many state points from one file, run anywhere (`shearjam sweep`).
//!
//! This module owns the sweep file (its `[run]`, `[grid]` and `[[rule]]`
//! tables, the ranges `linspace`/`geomspace`/`arange`, the rule conditions),
//! its expansion into numbered state points with stable ids, the plan on disk
//! (`sweep.toml`, `manifest.csv`, `points/<id>/{config.toml,value.json}`),
//! running the points that are not complete (all of them, one `--index`, or
//! one `--shard I/K`) in parallel with rayon through the same code as
//! `shearjam run` ([`run::start`] / [`run::resume`]), the per-point lock and
//! `failed` record, the Slurm array script, the status counts and the
//! collected table (`summary.csv`, read by [`crate::table::read_table`]).
//!
//! A point is complete exactly when its `summary.json` exists (the run writes
//! it atomically, last). Nothing here ever removes or rewrites a run's
//! outputs: a complete point is skipped, a point with a checkpoint is resumed,
//! any other point is started afresh.
//!
//! # Layout of a plan
//!
//! ```text
//! DIR/sweep.toml              the sweep file, byte for byte (marks the plan's owner)
//! DIR/manifest.csv            index,id,<point keys>: one row per point (written last)
//! DIR/points/<id>/config.toml the point's fully resolved RunConfig
//! DIR/points/<id>/value.json  the point's grid values (glotzerlab `row` reads it)
//! DIR/points/<id>/...         the run's own outputs (summary.json, checkpoint, ...)
//! DIR/points/<id>/failed      the last error, if the point's last attempt failed
//! DIR/points/<id>/lock        held (flock) while a process runs the point
//! DIR/summary.csv             `shearjam sweep collect`
//! DIR/logs/                   Slurm output (`shearjam sweep slurm`)
//! ```

use crate::checkpoint::{self, write_atomic};
use crate::config::{self, RunConfig};
use crate::error::input;
use crate::run::{self, files, RunOptions, Status};
use crate::signals::StopFlag;
use anyhow::{Context, Result};
use serde::de::{Deserializer, MapAccess, Visitor};
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// File and folder names of a plan.
pub mod names {
    /// The copy of the sweep file.
    pub const SWEEP: &str = "sweep.toml";
    /// One row per point.
    pub const MANIFEST: &str = "manifest.csv";
    /// The point folders.
    pub const POINTS: &str = "points";
    /// A point's grid values.
    pub const VALUE: &str = "value.json";
    /// The error of a point's failed attempt.
    pub const FAILED: &str = "failed";
    /// Held while a process runs the point.
    pub const LOCK: &str = "lock";
    /// The collected table.
    pub const TABLE: &str = "summary.csv";
    /// Slurm output files.
    pub const LOGS: &str = "logs";
}

/// Largest number of points a sweep may expand to.
pub const MAX_POINTS: usize = 100_000;
/// Stack of each worker thread: runs allocate large cell lists.
pub const WORKER_STACK: usize = 256 << 20;
/// Longest point id; longer ones are replaced by `p<index>-<crc32>`.
const MAX_ID_LEN: usize = 160;

// ---------------------------------------------------------------------------
// The sweep file
// ---------------------------------------------------------------------------

/// Comparison operator of a rule condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

impl Op {
    fn parse(s: &str) -> Option<Op> {
        Some(match s {
            "<" => Op::Lt,
            "<=" => Op::Le,
            ">" => Op::Gt,
            ">=" => Op::Ge,
            "==" => Op::Eq,
            "!=" => Op::Ne,
            _ => return None,
        })
    }

    fn holds(self, a: f64, b: f64) -> bool {
        match self {
            Op::Lt => a < b,
            Op::Le => a <= b,
            Op::Gt => a > b,
            Op::Ge => a >= b,
            Op::Eq => a == b,
            Op::Ne => a != b,
        }
    }
}

/// `KEY OP NUMBER`.
#[derive(Clone, Debug, PartialEq)]
struct Cond {
    key: String,
    op: Op,
    value: f64,
}

/// One `[[rule]]`: when every condition holds, `set` the keys.
#[derive(Clone, Debug, PartialEq)]
struct Rule {
    when_text: String,
    when: Vec<Cond>,
    set: Vec<(String, toml::Value)>,
}

/// A parsed sweep file.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    run: toml::Table,
    /// Grid keys in product order, each with its values.
    grid: Vec<(String, Vec<toml::Value>)>,
    rules: Vec<Rule>,
}

/// One state point of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedPoint {
    /// Position in the plan (0-based), the `--index` of the point.
    pub index: usize,
    /// Folder name under `points/`.
    pub id: String,
    /// The grid values and the values set by rules, in key order.
    pub values: Vec<(String, toml::Value)>,
    /// The fully resolved configuration.
    pub config: RunConfig,
}

/// The expansion of a sweep file.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Manifest columns after `index,id`: every key any point has a value for.
    pub keys: Vec<String>,
    /// The points in index order.
    pub points: Vec<PlannedPoint>,
}

/// The order of keys in the product, the ids and the manifest: `n, rho,
/// sigma, rate, seed`, then the others alphabetically.
fn key_rank(key: &str) -> (usize, &str) {
    let rank = ["n", "rho", "sigma", "rate", "seed"]
        .iter()
        .position(|k| *k == key)
        .unwrap_or(5);
    (rank, if rank < 5 { "" } else { key })
}

fn is_config_key(key: &str) -> bool {
    config::key_names().any(|k| k == key)
}

/// The defaults as a table (unset options absent).
fn defaults() -> toml::Table {
    RunConfig::default()
        .to_toml()
        .parse::<toml::Table>()
        .expect("the default config is valid TOML")
}

/// Keys whose values are integers (their defaults are TOML integers).
fn integer_keys() -> BTreeSet<String> {
    defaults()
        .into_iter()
        .filter(|(_, v)| v.is_integer())
        .map(|(k, _)| k)
        .collect()
}

fn show(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        other => other.to_string().replace('\n', " "),
    }
}

fn accepted_keys() -> String {
    config::key_names().collect::<Vec<_>>().join(", ")
}

/// 1-based line and column of byte `index` of `text`.
fn line_column(text: &str, index: usize) -> (usize, usize) {
    let before = &text.as_bytes()[..index.min(text.len())];
    let start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let col = text
        .get(start..index)
        .map_or(index - start, |s| s.chars().count())
        + 1;
    (line, col)
}

/// Parses a sweep file; `origin` names it in the messages. Errors are one
/// line naming the table, the key and the value.
pub fn parse(text: &str, origin: &str) -> Result<Sweep, String> {
    let doc = text.parse::<toml::Table>().map_err(|e| {
        let at = e.span().map_or(String::new(), |s| {
            let (l, c) = line_column(text, s.start);
            format!(" at line {l}, column {c}")
        });
        let msg = e.message().lines().next().unwrap_or("").to_owned();
        format!("{origin}: TOML syntax error{at}: {msg}")
    })?;
    let err = |m: String| format!("{origin}: {m}");
    for (key, value) in &doc {
        if !matches!(key.as_str(), "run" | "grid" | "rule") {
            let what = if value.is_table() {
                format!("unknown table [{key}]")
            } else {
                format!("unknown top-level key {key} = {}", show(value))
            };
            return Err(err(format!(
                "{what} (a sweep file has [run], [grid] and [[rule]]; keys shared by all points go under [run])"
            )));
        }
    }
    let table = |name: &str| -> Result<toml::Table, String> {
        match doc.get(name) {
            None => Ok(toml::Table::new()),
            Some(toml::Value::Table(t)) => Ok(t.clone()),
            Some(other) => Err(err(format!(
                "{name} = {} must be a table ([{name}])",
                show(other)
            ))),
        }
    };
    let run = table("run")?;
    for (key, value) in &run {
        if !is_config_key(key) {
            return Err(err(format!(
                "run.{key}: unknown key (accepted keys: {})",
                accepted_keys()
            )));
        }
        if !(value.is_str() || value.is_integer() || value.is_float()) {
            return Err(err(format!(
                "run.{key} = {}: expected a number or a string (lists go in [grid])",
                show(value)
            )));
        }
    }
    let ints = integer_keys();
    let mut grid = Vec::new();
    for (key, value) in table("grid")? {
        if !is_config_key(&key) {
            return Err(err(format!(
                "grid.{key}: unknown key (accepted keys: {})",
                accepted_keys()
            )));
        }
        if run.contains_key(&key) {
            return Err(err(format!(
                "grid.{key}: {key} is also in [run]; give it in one place"
            )));
        }
        let values = grid_values(&key, &value, ints.contains(&key)).map_err(err)?;
        grid.push((key, values));
    }
    grid.sort_by(|a, b| key_rank(&a.0).cmp(&key_rank(&b.0)));
    let rules = match doc.get("rule") {
        None => Vec::new(),
        Some(toml::Value::Array(items)) => items
            .iter()
            .enumerate()
            .map(|(i, item)| parse_rule(i + 1, item).map_err(err))
            .collect::<Result<_, _>>()?,
        Some(other) => {
            return Err(err(format!(
                "rule = {}: rules are [[rule]] tables with `when` and `set`",
                show(other)
            )))
        }
    };
    Ok(Sweep { run, grid, rules })
}

/// Rounds a computed range value to 12 significant digits, so that
/// `0.8 + 0.02` is 0.82 and not 0.8200000000000001.
fn tidy(x: f64) -> f64 {
    format!("{x:.11e}").parse().unwrap_or(x)
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(x) => Some(*x),
        _ => None,
    }
}

/// The values of one `[grid]` entry: a list, a scalar, or a range.
fn grid_values(key: &str, value: &toml::Value, integer: bool) -> Result<Vec<toml::Value>, String> {
    let scalar_ok = |v: &toml::Value| v.is_str() || v.is_integer() || v.is_float();
    match value {
        toml::Value::Array(items) => {
            if items.is_empty() {
                return Err(format!("grid.{key} = []: the list is empty"));
            }
            if let Some(bad) = items.iter().find(|v| !scalar_ok(v)) {
                return Err(format!(
                    "grid.{key} = {}: element {} is not a number or a string",
                    show(value),
                    show(bad)
                ));
            }
            let mut seen = Vec::new();
            for v in items {
                if seen.contains(&v) {
                    return Err(format!(
                        "grid.{key} = {}: {} appears twice",
                        show(value),
                        show(v)
                    ));
                }
                seen.push(v);
            }
            Ok(items.clone())
        }
        toml::Value::Table(t) => {
            let usage = "expected a list, a scalar, or one of { linspace = [a, b, k] }, { geomspace = [a, b, k] }, { arange = [a, b, step] }";
            if t.len() != 1 {
                return Err(format!("grid.{key} = {}: {usage}", show(value)));
            }
            let (kind, args) = t.iter().next().expect("one entry");
            let shown = format!("grid.{key} = {{ {kind} = {} }}", show(args));
            let nums: Vec<f64> = match args {
                toml::Value::Array(a) if a.len() == 3 => a
                    .iter()
                    .map(number)
                    .collect::<Option<_>>()
                    .ok_or_else(|| format!("{shown}: expected three numbers"))?,
                _ => return Err(format!("{shown}: expected three numbers")),
            };
            if nums.iter().any(|x| !x.is_finite()) {
                return Err(format!("{shown}: the numbers must be finite"));
            }
            let (a, b, c) = (nums[0], nums[1], nums[2]);
            let count = |c: f64| -> Result<usize, String> {
                if c < 1.0 || c.fract() != 0.0 || c > MAX_POINTS as f64 {
                    Err(format!(
                        "{shown}: the count {c} must be an integer in [1, {MAX_POINTS}]"
                    ))
                } else {
                    Ok(c as usize)
                }
            };
            let raw: Vec<f64> = match kind.as_str() {
                "linspace" => {
                    let k = count(c)?;
                    if k == 1 {
                        vec![a]
                    } else {
                        let step = (b - a) / (k - 1) as f64;
                        (0..k)
                            .map(|i| {
                                if i + 1 == k {
                                    b
                                } else {
                                    tidy(a + i as f64 * step)
                                }
                            })
                            .collect()
                    }
                }
                "geomspace" => {
                    let k = count(c)?;
                    if a <= 0.0 || b <= 0.0 {
                        return Err(format!("{shown}: the ends must be positive"));
                    }
                    if k == 1 {
                        vec![a]
                    } else {
                        let (la, lb) = (a.log10(), b.log10());
                        let step = (lb - la) / (k - 1) as f64;
                        (0..k)
                            .map(|i| match i {
                                0 => a,
                                _ if i + 1 == k => b,
                                _ => tidy(10f64.powf(la + i as f64 * step)),
                            })
                            .collect()
                    }
                }
                "arange" => {
                    if c == 0.0 {
                        return Err(format!("{shown}: the step must not be 0"));
                    }
                    // Values a, a + step, ... strictly before b; the 1e-9
                    // keeps rounding from adding b itself.
                    let k = ((b - a) / c - 1e-9).ceil();
                    if k < 1.0 {
                        return Err(format!("{shown}: the range is empty"));
                    }
                    if k > MAX_POINTS as f64 {
                        return Err(format!("{shown}: {k} values, more than {MAX_POINTS}"));
                    }
                    (0..k as usize).map(|i| tidy(a + i as f64 * c)).collect()
                }
                other => {
                    return Err(format!(
                        "grid.{key} = {{ {other} = ... }}: unknown range {other:?}; {usage}"
                    ))
                }
            };
            let mut out = Vec::with_capacity(raw.len());
            for x in raw {
                if integer {
                    let r = x.round();
                    if (x - r).abs() > 1e-9 * r.abs().max(1.0) {
                        return Err(format!("{shown}: gives {x}, but {key} takes integers"));
                    }
                    out.push(toml::Value::Integer(r as i64));
                } else {
                    out.push(toml::Value::Float(x));
                }
            }
            let mut uniq = out.clone();
            uniq.dedup();
            if uniq.len() != out.len() {
                return Err(format!("{shown}: gives the same value twice"));
            }
            Ok(out)
        }
        v if scalar_ok(v) => Ok(vec![v.clone()]),
        other => Err(format!(
            "grid.{key} = {}: expected a list, a number, a string or a range",
            show(other)
        )),
    }
}

fn parse_rule(number: usize, item: &toml::Value) -> Result<Rule, String> {
    let here = format!("rule {number}");
    let t = item
        .as_table()
        .ok_or_else(|| format!("{here}: expected a [[rule]] table with `when` and `set`"))?;
    if let Some(k) = t.keys().find(|k| !matches!(k.as_str(), "when" | "set")) {
        return Err(format!(
            "{here}: unknown key {k:?} (a rule has `when` and `set`)"
        ));
    }
    let when_text = match t.get("when") {
        Some(toml::Value::String(s)) => s.clone(),
        Some(other) => {
            return Err(format!(
                "{here}: when = {}: expected a string such as \"rho >= 0.844\"",
                show(other)
            ))
        }
        None => return Err(format!("{here}: no `when` (e.g. when = \"rho >= 0.844\")")),
    };
    let bad_when = || {
        format!(
            "{here}: when = {when_text:?}: expected KEY OP NUMBER (OP one of < <= > >= == !=), joined by `and`"
        )
    };
    let mut when = Vec::new();
    for clause in when_text.split(" and ") {
        let tokens = split_condition(clause.trim()).ok_or_else(bad_when)?;
        let (key, op, value) = tokens;
        if !is_config_key(key) {
            return Err(format!(
                "{here}: when = {when_text:?}: unknown key {key:?} (accepted keys: {})",
                accepted_keys()
            ));
        }
        let value: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(bad_when)?;
        when.push(Cond {
            key: key.to_owned(),
            op,
            value,
        });
    }
    let set = match t.get("set") {
        Some(toml::Value::Table(s)) if !s.is_empty() => {
            let mut out = Vec::new();
            for (k, v) in s {
                if !is_config_key(k) {
                    return Err(format!(
                        "{here}: set.{k}: unknown key (accepted keys: {})",
                        accepted_keys()
                    ));
                }
                if !(v.is_str() || v.is_integer() || v.is_float()) {
                    return Err(format!(
                        "{here}: set.{k} = {}: expected a number or a string",
                        show(v)
                    ));
                }
                out.push((k.clone(), v.clone()));
            }
            out
        }
        Some(other) => {
            return Err(format!(
                "{here}: set = {}: expected a table such as {{ n = 2048 }}",
                show(other)
            ))
        }
        None => return Err(format!("{here}: no `set` (e.g. set = {{ n = 2048 }})")),
    };
    Ok(Rule {
        when_text,
        when,
        set,
    })
}

/// `rho>=0.844` or `rho >= 0.844` into its three parts.
fn split_condition(s: &str) -> Option<(&str, Op, &str)> {
    let start = s.find(['<', '>', '=', '!'])?;
    let len = if s[start + 1..].starts_with('=') {
        2
    } else {
        1
    };
    let op = Op::parse(&s[start..start + len])?;
    let key = s[..start].trim();
    let value = s[start + len..].trim();
    let ok_key = !key.is_empty() && key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    (ok_key && !value.is_empty() && !value.contains(char::is_whitespace))
        .then_some((key, op, value))
}

/// The text of a value in an id: integers as they are, floats in the shorter
/// of their round-trip forms (`0.82`, `1e-4`), strings with anything but
/// `[A-Za-z0-9.+-]` replaced by `_`.
fn id_part(v: &toml::Value) -> String {
    match v {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => {
            let (plain, exp) = (format!("{x}"), format!("{x:e}"));
            if exp.len() <= plain.len() {
                exp
            } else {
                plain
            }
        }
        toml::Value::String(s) => s
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '.' | '+' | '-') {
                    c
                } else {
                    '_'
                }
            })
            .collect(),
        other => show(other),
    }
}

fn point_id(index: usize, values: &[(String, toml::Value)]) -> String {
    if values.is_empty() {
        return "point".into();
    }
    let id = values
        .iter()
        .map(|(k, v)| format!("{k}{}", id_part(v)))
        .collect::<Vec<_>>()
        .join("_");
    if id.len() <= MAX_ID_LEN {
        id
    } else {
        format!("p{index}-{:08x}", crc32fast::hash(id.as_bytes()))
    }
}

fn describe(values: &[(String, toml::Value)]) -> String {
    values
        .iter()
        .map(|(k, v)| format!("{k}={}", show(v)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Expands a sweep into its points: the product of the grid in key order
/// (the first key varies slowest), then the rules in order, then each point's
/// configuration resolved and checked like `shearjam run`'s. A relative
/// `init` is made absolute against `base` (the planning directory).
pub fn expand(sweep: &Sweep, base: &Path) -> Result<Plan, String> {
    let total = sweep
        .grid
        .iter()
        .try_fold(1usize, |acc, (_, v)| acc.checked_mul(v.len()))
        .filter(|&t| t <= MAX_POINTS)
        .ok_or_else(|| format!("the grid has more than {MAX_POINTS} points"))?;
    let defaults = defaults();
    let mut points = Vec::with_capacity(total);
    let mut ids: BTreeMap<String, usize> = BTreeMap::new();
    let mut all_keys: BTreeSet<(usize, String)> = BTreeSet::new();
    for index in 0..total {
        // Mixed radix, the last key fastest.
        let mut rest = index;
        let mut values: Vec<(String, toml::Value)> = Vec::new();
        for (key, list) in sweep.grid.iter().rev() {
            values.push((key.clone(), list[rest % list.len()].clone()));
            rest /= list.len();
        }
        values.reverse();
        for (r, rule) in sweep.rules.iter().enumerate() {
            let mut fires = true;
            for c in &rule.when {
                let v = values
                    .iter()
                    .find(|(k, _)| *k == c.key)
                    .map(|(_, v)| v)
                    .or_else(|| sweep.run.get(&c.key))
                    .or_else(|| defaults.get(&c.key));
                let x = v.and_then(number).ok_or_else(|| {
                    format!(
                        "rule {}: when = {:?}: {} has no numeric value at point {index} ({})",
                        r + 1,
                        rule.when_text,
                        c.key,
                        describe(&values)
                    )
                })?;
                fires &= c.op.holds(x, c.value);
            }
            if fires {
                for (k, v) in &rule.set {
                    match values.iter_mut().find(|(key, _)| key == k) {
                        Some(slot) => slot.1 = v.clone(),
                        None => values.push((k.clone(), v.clone())),
                    }
                }
            }
        }
        values.sort_by(|a, b| key_rank(&a.0).cmp(&key_rank(&b.0)));
        let mut table = sweep.run.clone();
        for (k, v) in &values {
            table.insert(k.clone(), v.clone());
        }
        if let Some(toml::Value::String(p)) = table.get("init") {
            if Path::new(p).is_relative() {
                let abs = base.join(p).to_string_lossy().into_owned();
                table.insert("init".into(), toml::Value::String(abs));
            }
        }
        let resolved = config::resolve(&table)
            .map_err(|e| format!("point {index} ({}): {e}", describe(&values)))?;
        let id = point_id(index, &values);
        if let Some(first) = ids.insert(id.clone(), index) {
            return Err(format!(
                "points {first} and {index} are the same point ({}): check the grid and the rules",
                describe(&values)
            ));
        }
        for (k, _) in &values {
            let (rank, _) = key_rank(k);
            all_keys.insert((rank, k.clone()));
        }
        points.push(PlannedPoint {
            index,
            id,
            values,
            config: resolved.config,
        });
    }
    Ok(Plan {
        keys: all_keys.into_iter().map(|(_, k)| k).collect(),
        points,
    })
}

// ---------------------------------------------------------------------------
// Writing and reading a plan
// ---------------------------------------------------------------------------

/// A CSV cell, quoted when it must be.
fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// A TOML value in a CSV cell: floats with `{:e}`.
fn csv_value(v: &toml::Value) -> String {
    match v {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => format!("{x:e}"),
        toml::Value::String(s) => csv_cell(s),
        other => csv_cell(&other.to_string()),
    }
}

fn json_value(v: &toml::Value) -> String {
    match v {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) if x.is_finite() => {
            serde_json::to_string(x).unwrap_or_else(|_| "null".into())
        }
        toml::Value::String(s) => serde_json::to_string(s).unwrap_or_else(|_| "null".into()),
        _ => "null".into(),
    }
}

/// `value.json`: the point's values, in key order.
fn value_json(values: &[(String, toml::Value)]) -> String {
    let body = values
        .iter()
        .map(|(k, v)| {
            format!(
                "  {}: {}",
                json_value(&toml::Value::String(k.clone())),
                json_value(v)
            )
        })
        .collect::<Vec<_>>()
        .join(",\n");
    if body.is_empty() {
        "{}\n".into()
    } else {
        format!("{{\n{body}\n}}\n")
    }
}

fn manifest_csv(plan: &Plan) -> String {
    let mut out = String::from("index,id");
    for k in &plan.keys {
        out.push(',');
        out.push_str(k);
    }
    out.push('\n');
    for p in &plan.points {
        let _ = write!(out, "{},{}", p.index, p.id);
        for k in &plan.keys {
            out.push(',');
            if let Some((_, v)) = p.values.iter().find(|(key, _)| key == k) {
                out.push_str(&csv_value(v));
            }
        }
        out.push('\n');
    }
    out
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
    let bytes =
        fs::read(file).map_err(|e| input(format!("cannot read {}: {e}", file.display())))?;
    let text = String::from_utf8(bytes.clone())
        .map_err(|_| input(format!("{}: not UTF-8 text", file.display())))?;
    let sweep = parse(&text, &file.display().to_string()).map_err(input)?;
    let base = std::env::current_dir().context("the working directory")?;
    let plan = expand(&sweep, &base).map_err(|e| input(format!("{}: {e}", file.display())))?;

    let copy = out.join(names::SWEEP);
    match fs::read(&copy) {
        Ok(old) if old == bytes => {}
        Ok(_) => {
            return Err(input(format!(
                "--out {}: it holds the plan of another sweep file ({} differs from {}); plan into another folder",
                out.display(),
                copy.display(),
                file.display()
            )))
        }
        Err(_) => {
            if let Ok(mut entries) = fs::read_dir(out) {
                if entries.next().is_some() {
                    return Err(input(format!(
                        "--out {}: the folder exists and holds no sweep plan ({} missing); use a new or empty folder",
                        out.display(),
                        names::SWEEP
                    )));
                }
            }
        }
    }
    fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut written = 0;
    let mut put = |path: &Path, content: &[u8]| -> Result<()> {
        match fs::read(path) {
            Ok(old) if old == content => Ok(()),
            Ok(_) => Err(input(format!(
                "{} differs from what this plan gives (was it edited, or written by another shearjam version?); plan into another folder",
                path.display()
            ))),
            Err(_) => {
                write_atomic(path, content)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                written += 1;
                Ok(())
            }
        }
    };
    // The copy first: it marks the folder as this plan's.
    put(&copy, &bytes)?;
    for p in &plan.points {
        let dir = out.join(names::POINTS).join(&p.id);
        fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        put(&dir.join(files::CONFIG), p.config.to_toml().as_bytes())?;
        put(&dir.join(names::VALUE), value_json(&p.values).as_bytes())?;
    }
    // The manifest last: a plan is complete when it exists.
    put(&out.join(names::MANIFEST), manifest_csv(&plan).as_bytes())?;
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
    let text = fs::read_to_string(&path).map_err(|_| {
        input(format!(
            "{}: no {} (not a sweep plan; make one with `shearjam sweep plan SWEEP.toml --out {}`)",
            dir.display(),
            names::MANIFEST,
            dir.display()
        ))
    })?;
    let mut lines = text.lines();
    if !lines.next().is_some_and(|h| h.starts_with("index,id")) {
        return Err(input(format!("{}: no index,id header", path.display())));
    }
    let mut out = Vec::new();
    for (row, line) in lines.enumerate() {
        let mut cells = line.splitn(3, ',');
        let index = cells.next().and_then(|s| s.parse::<usize>().ok());
        let id = cells
            .next()
            .filter(|s| !s.is_empty() && !s.contains(['/', '\\']));
        match (index, id) {
            (Some(i), Some(id)) if i == row => out.push(Entry {
                index: i,
                id: id.to_owned(),
            }),
            _ => {
                return Err(input(format!(
                    "{} line {}: expected index {row} and an id",
                    path.display(),
                    row + 2
                )))
            }
        }
    }
    Ok(out)
}

fn point_dir(dir: &Path, e: &Entry) -> PathBuf {
    dir.join(names::POINTS).join(&e.id)
}

// ---------------------------------------------------------------------------
// Point state and the lock
// ---------------------------------------------------------------------------

/// Where a point stands, judged from its files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PointState {
    /// `summary.json` exists with status `done`.
    Done,
    /// `summary.json` exists with status `jammed`.
    Jammed,
    /// Another process holds its lock now.
    Running,
    /// It has a checkpoint and nobody runs it: the next `sweep run` resumes it.
    Checkpointed,
    /// Its last attempt failed (the error is in `failed`).
    Failed(String),
    /// Nothing yet.
    NotStarted,
}

fn summary_status(pdir: &Path) -> Option<String> {
    let text = fs::read_to_string(pdir.join(files::SUMMARY)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v.get("status").and_then(|s| s.as_str()).map(str::to_owned)
}

/// The state of one point.
pub fn point_state(pdir: &Path) -> PointState {
    if pdir.join(files::SUMMARY).exists() {
        return match summary_status(pdir).as_deref() {
            Some("jammed") => PointState::Jammed,
            _ => PointState::Done,
        };
    }
    if pdir.join(names::LOCK).exists() {
        if let Ok(Some(_held)) = PointLock::try_acquire(pdir) {
            // We got it, so nobody runs the point; dropped at once.
        } else {
            return PointState::Running;
        }
    }
    if let Ok(text) = fs::read_to_string(pdir.join(names::FAILED)) {
        return PointState::Failed(text.lines().next().unwrap_or("").to_owned());
    }
    if checkpoint::exists(pdir) {
        PointState::Checkpointed
    } else {
        PointState::NotStarted
    }
}

/// An exclusive advisory lock (`flock`) on `points/<id>/lock`, held while a
/// process runs the point and released by the kernel when it dies, so two
/// `sweep run`s never run one point at once.
struct PointLock {
    _file: File,
}

impl PointLock {
    /// `Ok(None)` when another process holds it; `Err` when the filesystem
    /// cannot lock (the caller goes on without).
    fn try_acquire(pdir: &Path) -> io::Result<Option<PointLock>> {
        let file = fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(pdir.join(names::LOCK))?;
        if lock_nonblocking(&file)? {
            Ok(Some(PointLock { _file: file }))
        } else {
            Ok(None)
        }
    }
}

#[cfg(unix)]
fn lock_nonblocking(file: &File) -> io::Result<bool> {
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock on a file descriptor we own; no memory is involved.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

#[cfg(not(unix))]
fn lock_nonblocking(_file: &File) -> io::Result<bool> {
    Ok(true)
}

// ---------------------------------------------------------------------------
// Running
// ---------------------------------------------------------------------------

/// Which points a `sweep run` takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selection {
    /// Every point.
    All,
    /// One point.
    Index(usize),
    /// Points `i` with `i % k == shard` (`--shard SHARD/K`).
    Shard {
        /// This shard, `0 <= shard < k`.
        shard: usize,
        /// Number of shards.
        k: usize,
    },
}

impl Selection {
    /// The indices of a plan of `m` points this selection takes.
    pub fn indices(self, m: usize) -> Result<Vec<usize>> {
        match self {
            Selection::All => Ok((0..m).collect()),
            Selection::Index(i) if i < m => Ok(vec![i]),
            Selection::Index(i) => Err(input(format!(
                "--index {i}: the plan has {m} points (indices 0 to {})",
                m.saturating_sub(1)
            ))),
            Selection::Shard { shard, k } if k > 0 && shard < k => {
                Ok((0..m).filter(|i| i % k == shard).collect())
            }
            Selection::Shard { shard, k } => Err(input(format!(
                "--shard {shard}/{k}: expected I/K with 0 <= I < K"
            ))),
        }
    }
}

/// Parses `I/K`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("{s:?}: expected I/K, e.g. 0/4 (shard I of K, 0 <= I < K)");
    let (i, k) = s.split_once('/').ok_or_else(bad)?;
    let (i, k): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        k.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || i >= k {
        return Err(bad());
    }
    Ok((i, k))
}

/// How `sweep run` ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Points selected.
    pub selected: usize,
    /// Complete before this run started.
    pub already: usize,
    /// Finished by this run.
    pub finished: usize,
    /// Failed (recorded in their `failed` files).
    pub failed: usize,
    /// Checkpointed on the stop signal.
    pub interrupted: usize,
    /// Not started because of the stop signal.
    pub not_started: usize,
    /// Run by another process at the time (locked).
    pub busy: usize,
}

/// What a `sweep run` came to, most serious first (the command line maps it
/// to an exit code).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepOutcome {
    /// Some point failed (its error is in its `failed` file); the others ran.
    Failed,
    /// The stop signal left points checkpointed or not started: run the same
    /// command again to continue.
    Interrupted,
    /// Nothing failed or stopped, but some points were skipped because
    /// another process was running them (that process finishes them).
    BusyElsewhere,
    /// Every selected point is complete.
    Complete,
}

impl RunReport {
    /// The outcome: failed if a point failed, else interrupted if the stop
    /// signal left points unfinished, else busy elsewhere if another process
    /// held some, else complete.
    pub fn outcome(&self) -> SweepOutcome {
        if self.failed > 0 {
            SweepOutcome::Failed
        } else if self.interrupted + self.not_started > 0 {
            SweepOutcome::Interrupted
        } else if self.busy > 0 {
            SweepOutcome::BusyElsewhere
        } else {
            SweepOutcome::Complete
        }
    }
}

enum Outcome {
    Finished(Status),
    Interrupted,
    Failed(String),
    AlreadyComplete,
    Busy,
}

fn one_line_error(e: &anyhow::Error) -> String {
    e.chain()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(": ")
        .replace(['\n', '\r'], " ")
}

fn run_point(pdir: &Path, stop: &StopFlag, resume_line: &dyn Fn(bool)) -> Outcome {
    let _lock = match PointLock::try_acquire(pdir) {
        Ok(Some(l)) => Some(l),
        Ok(None) => return Outcome::Busy,
        Err(e) => {
            eprintln!(
                "warning: cannot lock {} ({e}); running it without a lock",
                pdir.join(names::LOCK).display()
            );
            None
        }
    };
    // Another process may have finished it since we looked.
    if pdir.join(files::SUMMARY).exists() {
        return Outcome::AlreadyComplete;
    }
    let _ = fs::remove_file(pdir.join(names::FAILED));
    let opts = RunOptions {
        allow_unstable: false,
        quiet: true,
    };
    let resume = checkpoint::exists(pdir);
    resume_line(resume);
    let attempt = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        if resume {
            run::resume(pdir, &opts, stop)
        } else {
            let cfg = config::load(Some(&pdir.join(files::CONFIG)), &[])
                .map_err(|e| input(e.to_string()))?
                .config;
            run::start(&cfg, pdir, &opts, stop)
        }
    }));
    let result = match attempt {
        Ok(r) => r,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(anyhow::anyhow!("the run panicked: {msg}"))
        }
    };
    match result {
        Ok(Status::Interrupted) => Outcome::Interrupted,
        Ok(s) => Outcome::Finished(s),
        Err(e) => {
            let msg = one_line_error(&e);
            let _ = write_atomic(&pdir.join(names::FAILED), format!("{msg}\n").as_bytes());
            Outcome::Failed(msg)
        }
    }
}

fn summary_number(pdir: &Path, key: &str) -> Option<f64> {
    let text = fs::read_to_string(pdir.join(files::SUMMARY)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v.get(key)?.as_f64()
}

/// Runs the selected points of the plan in `dir` that are not complete, on
/// `jobs` worker threads, printing one line per point started and finished.
/// A stop request makes every running point checkpoint and starts no more.
pub fn run(dir: &Path, selection: Selection, jobs: usize, stop: &StopFlag) -> Result<RunReport> {
    let entries = read_manifest(dir)?;
    let selected = selection.indices(entries.len())?;
    if jobs == 0 {
        return Err(input("--jobs 0: expected at least 1"));
    }
    let mut report = RunReport {
        selected: selected.len(),
        ..RunReport::default()
    };
    let mut queue = Vec::new();
    for &i in &selected {
        let e = &entries[i];
        let pdir = point_dir(dir, e);
        if !pdir.join(files::CONFIG).exists() {
            return Err(input(format!(
                "{}: no {} (the plan is incomplete: plan it again)",
                pdir.display(),
                files::CONFIG
            )));
        }
        if pdir.join(files::SUMMARY).exists() {
            report.already += 1;
        } else {
            queue.push(e.clone());
        }
    }
    let m = entries.len();
    let which = match selection {
        Selection::All => "all".to_owned(),
        Selection::Index(i) => format!("index {i}"),
        Selection::Shard { shard, k } => format!("shard {shard}/{k}"),
    };
    let threads = jobs.min(queue.len());
    println!(
        "[sweep] {}: {which}: {} of {m} points, {} complete, {} to run{}",
        dir.display(),
        selected.len(),
        report.already,
        queue.len(),
        if threads > 0 {
            format!(" on {threads} thread(s)")
        } else {
            String::new()
        }
    );
    if queue.is_empty() {
        return Ok(report);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .stack_size(WORKER_STACK)
        .thread_name(|i| format!("shearjam-sweep-{i}"))
        .build()
        .context("cannot start the worker threads")?;
    let next = AtomicUsize::new(0);
    let shared = Mutex::new(report);
    pool.scope(|s| {
        for _ in 0..threads {
            s.spawn(|_| loop {
                if stop.requested() {
                    return;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(e) = queue.get(k) else { return };
                let pdir = point_dir(dir, e);
                let t0 = Instant::now();
                let tag = format!("{:>width$} {}", e.index, e.id, width = digits(m));
                let outcome = run_point(&pdir, stop, &|resume| {
                    println!(
                        "[sweep] start   {tag}{}",
                        if resume {
                            " (resuming its checkpoint)"
                        } else {
                            ""
                        }
                    );
                });
                let secs = t0.elapsed().as_secs_f64();
                let mut r = shared.lock().unwrap_or_else(|p| p.into_inner());
                match outcome {
                    Outcome::Finished(status) => {
                        r.finished += 1;
                        let inv = summary_number(&pdir, "inv_eta")
                            .map_or("n/a".into(), |v| format!("{v:.4e}"));
                        let word = if status == Status::Jammed {
                            "jammed "
                        } else {
                            "done   "
                        };
                        println!("[sweep] {word} {tag} inv_eta={inv} ({secs:.1} s)");
                    }
                    Outcome::Interrupted => {
                        r.interrupted += 1;
                        println!(
                            "[sweep] stopped {tag}: checkpointed by {} ({secs:.1} s)",
                            stop.signal_name().unwrap_or("a stop request")
                        );
                    }
                    Outcome::Failed(msg) => {
                        r.failed += 1;
                        println!("[sweep] failed  {tag}: {msg}");
                    }
                    Outcome::AlreadyComplete => {
                        r.already += 1;
                        println!("[sweep] skip    {tag}: completed by another process");
                    }
                    Outcome::Busy => {
                        r.busy += 1;
                        println!("[sweep] skip    {tag}: another process is running it");
                    }
                }
            });
        }
    });
    let mut report = shared.into_inner().unwrap_or_else(|p| p.into_inner());
    let taken = next.load(Ordering::SeqCst).min(queue.len());
    report.not_started = queue.len() - taken;
    println!(
        "[sweep] finished {}, failed {}, checkpointed on stop {}, not started {}, already complete {}, busy elsewhere {}",
        report.finished,
        report.failed,
        report.interrupted,
        report.not_started,
        report.already,
        report.busy
    );
    Ok(report)
}

fn digits(m: usize) -> usize {
    m.saturating_sub(1).max(1).to_string().len()
}

// ---------------------------------------------------------------------------
// Slurm
// ---------------------------------------------------------------------------

/// Options of `shearjam sweep slurm`.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// `--time` of each array task.
    pub time: String,
    /// Most array tasks running at once.
    pub throttle: usize,
    /// Points per array task (run in parallel on that many cores).
    pub points_per_task: usize,
    /// Partition, if any.
    pub partition: Option<String>,
}

/// Seconds before the time limit at which Slurm sends SIGUSR1.
pub const SIGNAL_LEAD_S: u32 = 300;

/// The sbatch script that runs the plan in `dir` as a job array. Creates
/// `dir/logs` (Slurm does not create the output folder, and a job whose
/// output folder is missing fails without a word).
pub fn slurm_script(dir: &Path, opts: &SlurmOptions) -> Result<String> {
    let entries = read_manifest(dir)?;
    let m = entries.len();
    if m == 0 {
        return Err(input(format!("{}: the plan has no points", dir.display())));
    }
    if opts.throttle == 0 {
        return Err(input("--throttle 0: expected at least 1"));
    }
    if opts.points_per_task == 0 {
        return Err(input("--points-per-task 0: expected at least 1"));
    }
    if opts.time.is_empty()
        || !opts
            .time
            .chars()
            .all(|c| c.is_ascii_digit() || c == ':' || c == '-')
    {
        return Err(input(format!(
            "--time {:?}: expected a Slurm time such as 24:00:00, 1-00:00:00 or 90",
            opts.time
        )));
    }
    if let Some(p) = &opts.partition {
        if p.is_empty()
            || !p
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "_-.,".contains(c))
        {
            return Err(input(format!("--partition {p:?}: not a partition name")));
        }
    }
    let abs = fs::canonicalize(dir).with_context(|| format!("{}", dir.display()))?;
    let d = abs.to_string_lossy().into_owned();
    if d.contains(|c: char| c.is_whitespace() || c == '\'' || c == '"' || c == '%' || c == '\\') {
        return Err(input(format!(
            "{d}: the path has whitespace, quotes, % or backslashes, which #SBATCH lines cannot carry; move the sweep"
        )));
    }
    let exe = std::env::current_exe().context("the path of this program")?;
    let exe = fs::canonicalize(&exe).unwrap_or(exe);
    let exe = exe.to_string_lossy().into_owned();
    fs::create_dir_all(abs.join(names::LOGS))
        .with_context(|| format!("cannot create {}/{}", d, names::LOGS))?;
    let ppt = opts.points_per_task;
    let tasks = m.div_ceil(ppt);
    let name: String = abs
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# shearjam sweep of {m} points in {d}: {tasks} array task(s) of up to {ppt} point(s)."
    );
    let _ = writeln!(
        s,
        "# Submit: sbatch THIS_FILE. Resubmit it to continue: complete points are skipped,"
    );
    let _ = writeln!(
        s,
        "# checkpointed ones resume. SIGUSR1 {SIGNAL_LEAD_S} s before the limit makes the points checkpoint."
    );
    if tasks > 1001 {
        let _ = writeln!(
            s,
            "# NOTE: {tasks} tasks exceed Slurm's default MaxArraySize (1001): raise --points-per-task."
        );
    }
    let _ = writeln!(s, "#SBATCH --job-name=shearjam-{name}");
    let _ = writeln!(s, "#SBATCH --array=0-{}%{}", tasks - 1, opts.throttle);
    let _ = writeln!(s, "#SBATCH --time={}", opts.time);
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --cpus-per-task={ppt}");
    let _ = writeln!(s, "#SBATCH --signal=B:USR1@{SIGNAL_LEAD_S}");
    let _ = writeln!(s, "#SBATCH --output={d}/{}/%A_%a.out", names::LOGS);
    if let Some(p) = &opts.partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    let _ = writeln!(s, "cd '{d}' || exit 1");
    let _ = writeln!(
        s,
        "# exec: the program itself must be the batch step's process to get SIGUSR1."
    );
    if ppt == 1 {
        let _ = writeln!(
            s,
            "exec '{exe}' sweep run '{d}' --index \"$SLURM_ARRAY_TASK_ID\" --jobs 1"
        );
    } else {
        let _ = writeln!(
            s,
            "exec '{exe}' sweep run '{d}' --shard \"$SLURM_ARRAY_TASK_ID/{tasks}\" --jobs {ppt}"
        );
    }
    Ok(s)
}

// ---------------------------------------------------------------------------
// Status and collect
// ---------------------------------------------------------------------------

/// Counts of `shearjam sweep status`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StatusCounts {
    /// Points in the plan.
    pub total: usize,
    /// Complete, status done.
    pub done: usize,
    /// Complete, status jammed.
    pub jammed: usize,
    /// Being run now.
    pub running: usize,
    /// Checkpointed, waiting to be resumed.
    pub checkpointed: usize,
    /// Last attempt failed: `(index, id, error)`.
    pub failed: Vec<(usize, String, String)>,
    /// Not started.
    pub not_started: usize,
}

/// The state of every point of the plan in `dir`.
pub fn status(dir: &Path) -> Result<StatusCounts> {
    let entries = read_manifest(dir)?;
    let mut c = StatusCounts {
        total: entries.len(),
        ..StatusCounts::default()
    };
    for e in &entries {
        match point_state(&point_dir(dir, e)) {
            PointState::Done => c.done += 1,
            PointState::Jammed => c.jammed += 1,
            PointState::Running => c.running += 1,
            PointState::Checkpointed => c.checkpointed += 1,
            PointState::Failed(m) => c.failed.push((e.index, e.id.clone(), m)),
            PointState::NotStarted => c.not_started += 1,
        }
    }
    Ok(c)
}

impl StatusCounts {
    /// The report `shearjam sweep status` prints.
    pub fn render(&self, dir: &Path) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{}: {} points", dir.display(), self.total);
        for (label, n) in [
            ("done", self.done),
            ("jammed", self.jammed),
            ("running", self.running),
            ("checkpointed", self.checkpointed),
            ("failed", self.failed.len()),
            ("not started", self.not_started),
        ] {
            let _ = writeln!(s, "  {label:<13}{n}");
        }
        for (i, id, m) in &self.failed {
            let _ = writeln!(s, "failed {i} {id}: {m}");
        }
        s
    }
}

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

    fn plan_of(text: &str) -> Result<Plan, String> {
        expand(&parse(text, "t.toml")?, Path::new("/"))
    }

    fn values(p: &PlannedPoint, key: &str) -> toml::Value {
        p.values.iter().find(|(k, _)| k == key).unwrap().1.clone()
    }

    #[test]
    fn product_order_and_ids() {
        let p = plan_of(
            "[run]\nstrain = 1\ntransient = 0.1\n[grid]\nseed = [1, 2]\nsigma = [1e-4, 1e-3]\nrho = 0.8\n",
        )
        .unwrap();
        assert_eq!(p.keys, ["rho", "sigma", "seed"]);
        let ids: Vec<&str> = p.points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "rho0.8_sigma1e-4_seed1",
                "rho0.8_sigma1e-4_seed2",
                "rho0.8_sigma1e-3_seed1",
                "rho0.8_sigma1e-3_seed2"
            ]
        );
        assert_eq!(p.points[3].config.seed, 2);
        assert_eq!(p.points[3].config.sigma, 1e-3);
        assert_eq!(p.points[3].config.strain, Some(1.0));
    }

    #[test]
    fn ranges() {
        let p = plan_of(
            "[grid]\nsigma = { geomspace = [1e-4, 1e-2, 5] }\nrho = { linspace = [0.80, 0.86, 4] }\nseed = { arange = [1, 4, 1] }\n",
        )
        .unwrap();
        let col = |key: &str| -> Vec<toml::Value> {
            let mut v: Vec<toml::Value> = Vec::new();
            for pt in &p.points {
                let x = values(pt, key);
                if !v.contains(&x) {
                    v.push(x);
                }
            }
            v
        };
        let f = |xs: &[f64]| {
            xs.iter()
                .map(|&x| toml::Value::Float(x))
                .collect::<Vec<_>>()
        };
        assert_eq!(col("rho"), f(&[0.8, 0.82, 0.84, 0.86]));
        assert_eq!(
            col("sigma"),
            f(&[1e-4, 3.16227766017e-4, 1e-3, 3.16227766017e-3, 1e-2])
        );
        assert_eq!(
            col("seed"),
            (1..4).map(toml::Value::Integer).collect::<Vec<_>>()
        );
        assert_eq!(p.points.len(), 4 * 5 * 3);
        let p = plan_of("[grid]\nrho = { arange = [0.80, 0.86, 0.02] }\n").unwrap();
        assert_eq!(p.points.len(), 3, "arange excludes its end");
        let p = plan_of("[grid]\nn = { geomspace = [64, 1024, 5] }\n").unwrap();
        assert_eq!(
            p.points.iter().map(|p| p.config.n).collect::<Vec<_>>(),
            [64, 128, 256, 512, 1024]
        );
    }

    #[test]
    fn the_papers_n_rule() {
        let p = plan_of(
            "[grid]\nn = 1024\nrho = [0.83, 0.844, 0.85]\n[[rule]]\nwhen = \"rho >= 0.844\"\nset = { n = 2048 }\n",
        )
        .unwrap();
        let n: Vec<usize> = p.points.iter().map(|p| p.config.n).collect();
        assert_eq!(n, [1024, 2048, 2048]);
        assert_eq!(p.points[1].id, "n2048_rho0.844");
        // Conditions joined by `and`, on keys from [run] too; later rules see earlier sets.
        let p = plan_of(
            "[run]\nsigma = 1e-3\n[grid]\nrho = [0.8, 0.9]\nseed = [1, 2]\n[[rule]]\nwhen = \"rho>0.85 and seed == 2\"\nset = { sigma = 2e-3 }\n[[rule]]\nwhen = \"sigma > 1.5e-3\"\nset = { transient = 0.5 }\n",
        )
        .unwrap();
        let s: Vec<(f64, f64)> = p
            .points
            .iter()
            .map(|p| (p.config.sigma, p.config.transient))
            .collect();
        assert_eq!(s, [(1e-3, 1.0), (1e-3, 1.0), (1e-3, 1.0), (2e-3, 0.5)]);
        assert_eq!(p.keys, ["rho", "sigma", "seed", "transient"]);
        assert_eq!(p.points[3].id, "rho0.9_sigma2e-3_seed2_transient0.5");
    }

    #[test]
    fn bad_files_give_one_line_naming_the_key() {
        let cases = [
            ("[grid]\nrh = [1]\n", "grid.rh: unknown key"),
            ("[grid]\nrho = []\n", "grid.rho = []: the list is empty"),
            ("[grid]\nrho = [0.8, 0.8]\n", "0.8 appears twice"),
            (
                "[grid]\nsigma = { logspace = [1, 2, 3] }\n",
                "unknown range \"logspace\"",
            ),
            (
                "[grid]\nsigma = { geomspace = [0, 1, 3] }\n",
                "ends must be positive",
            ),
            ("[grid]\nsigma = { linspace = [1, 2, 2.5] }\n", "count 2.5"),
            (
                "[grid]\nsigma = { arange = [1, 2, 0] }\n",
                "step must not be 0",
            ),
            (
                "[grid]\nn = { linspace = [16, 17, 3] }\n",
                "n takes integers",
            ),
            (
                "[grid]\nsigma = [-1]\n",
                "point 0 (sigma=-1): sigma = -1 is out of range",
            ),
            (
                "[run]\nrho = [1]\n",
                "run.rho = [1]: expected a number or a string",
            ),
            (
                "[run]\nrho = 0.8\n[grid]\nrho = [0.8]\n",
                "grid.rho: rho is also in [run]",
            ),
            ("[sweep]\nrho = 1\n", "unknown table [sweep]"),
            (
                "[[rule]]\nwhen = \"rho >> 1\"\nset = { n = 2 }\n",
                "rule 1: when = \"rho >> 1\": expected KEY OP NUMBER",
            ),
            (
                "[[rule]]\nwhen = \"rhoo > 1\"\nset = { n = 2 }\n",
                "unknown key \"rhoo\"",
            ),
            (
                "[[rule]]\nwhen = \"dt > 1\"\nset = { n = 2 }\n",
                "dt has no numeric value",
            ),
            ("[[rule]]\nwhen = \"rho > 1\"\n", "rule 1: no `set`"),
            (
                "[grid]\nn = [16, 32]\n[[rule]]\nwhen = \"n > 1\"\nset = { n = 64 }\n",
                "points 0 and 1 are the same point",
            ),
            ("[grid\n", "TOML syntax error at line 1"),
        ];
        for (text, want) in cases {
            let e = plan_of(text).expect_err(text);
            assert!(e.contains(want), "{text:?}: {e:?} lacks {want:?}");
            assert!(!e.contains('\n'), "{e:?}");
        }
    }

    #[test]
    fn shards_partition() {
        for k in 1..=5 {
            let mut seen = vec![0; 7];
            for s in 0..k {
                for i in (Selection::Shard { shard: s, k }).indices(7).unwrap() {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "k = {k}: {seen:?}");
        }
        assert!(Selection::Index(7).indices(7).is_err());
        assert_eq!(parse_shard("2/5"), Ok((2, 5)));
        assert!(parse_shard("5/5").is_err() && parse_shard("1").is_err());
    }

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
