//! The sweep-file language: a sweep TOML file parsed and expanded into its
//! state points.
//!
//! This module owns the file's `[run]` (keys every point shares), `[grid]`
//! (lists, scalars, and the ranges `linspace`, `geomspace`, `arange`) and
//! `[[rule]]` tables (`when = "KEY OP NUMBER and ..."`, `set = {...}`), their
//! one-line error messages, and the expansion: the cartesian product in key
//! order, the rules in order, each point resolved and checked like a
//! `shearjam run` configuration, and the point ids.

use crate::config::{self, RunConfig};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Largest number of points a sweep may expand to.
pub const MAX_POINTS: usize = 100_000;
/// Longest point id; longer ones are replaced by `p<index>-<crc32>`.
const MAX_ID_LEN: usize = 160;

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

/// One `[[rule]]`: when every condition holds, `set` the keys, or (with
/// `skip = true`) leave the point out of the sweep.
#[derive(Clone, Debug, PartialEq)]
struct Rule {
    when_text: String,
    when: Vec<Cond>,
    set: Vec<(String, toml::Value)>,
    skip: bool,
}

/// A parsed sweep file.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    run: toml::Table,
    /// Grid keys in product order, each with its values.
    grid: Vec<(String, Vec<toml::Value>)>,
    rules: Vec<Rule>,
}

impl Sweep {
    /// The number of points the sweep plans: the grid's cells less those a
    /// `skip` rule leaves out; `None` beyond [`MAX_POINTS`] cells or where a
    /// rule cannot be evaluated (planning says why).
    pub fn points(&self) -> Option<usize> {
        let cells = self
            .grid
            .iter()
            .try_fold(1usize, |acc, (_, v)| acc.checked_mul(v.len()))
            .filter(|&t| t <= MAX_POINTS)?;
        if self.rules.iter().all(|r| !r.skip) {
            return Some(cells);
        }
        let defaults = defaults();
        let mut kept = 0;
        for cell in 0..cells {
            kept += usize::from(self.cell(cell, &defaults).ok()?.is_some());
        }
        Some(kept)
    }

    /// The values of grid cell `cell` (mixed radix, the last key fastest)
    /// after the rules in order; `None` when a `skip` rule leaves it out.
    fn cell(
        &self,
        cell: usize,
        defaults: &toml::Table,
    ) -> Result<Option<Vec<(String, toml::Value)>>, String> {
        let mut rest = cell;
        let mut values: Vec<(String, toml::Value)> = Vec::new();
        for (key, list) in self.grid.iter().rev() {
            values.push((key.clone(), list[rest % list.len()].clone()));
            rest /= list.len();
        }
        values.reverse();
        for (r, rule) in self.rules.iter().enumerate() {
            let mut fires = true;
            for c in &rule.when {
                let v = values
                    .iter()
                    .find(|(k, _)| *k == c.key)
                    .map(|(_, v)| v)
                    .or_else(|| self.run.get(&c.key))
                    .or_else(|| defaults.get(&c.key));
                let x = v.and_then(number).ok_or_else(|| {
                    format!(
                        "rule {}: when = {:?}: {} has no numeric value at grid cell {cell} ({})",
                        r + 1,
                        rule.when_text,
                        c.key,
                        describe(&values)
                    )
                })?;
                fires &= c.op.holds(x, c.value);
            }
            if fires && rule.skip {
                return Ok(None);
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
        Ok(Some(values))
    }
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
    let t = item.as_table().ok_or_else(|| {
        format!("{here}: expected a [[rule]] table with `when` and `set` or `skip = true`")
    })?;
    if let Some(k) = t
        .keys()
        .find(|k| !matches!(k.as_str(), "when" | "set" | "skip"))
    {
        return Err(format!(
            "{here}: unknown key {k:?} (a rule has `when`, and `set` or `skip = true`)"
        ));
    }
    let skip = match t.get("skip") {
        None => false,
        Some(toml::Value::Boolean(true)) if t.get("set").is_none() => true,
        Some(toml::Value::Boolean(true)) => {
            return Err(format!(
                "{here}: both `set` and `skip = true`: a skipped point has nothing to set"
            ))
        }
        Some(other) => {
            return Err(format!(
                "{here}: skip = {}: expected true (leave the matching points out), or no `skip`",
                show(other)
            ))
        }
    };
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
        None if skip => Vec::new(),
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
        None => {
            return Err(format!(
                "{here}: no `set` (e.g. set = {{ n = 2048 }}) and no `skip = true`"
            ))
        }
    };
    Ok(Rule {
        when_text,
        when,
        set,
        skip,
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
    for cell in 0..total {
        let Some(mut values) = sweep.cell(cell, &defaults)? else {
            continue;
        };
        // Points are numbered as kept (skipped grid cells leave no gap).
        let index = points.len();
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
    if points.is_empty() {
        return Err(format!(
            "the rules skip every one of the grid's {total} points: nothing to run"
        ));
    }
    Ok(Plan {
        keys: all_keys.into_iter().map(|(_, k)| k).collect(),
        points,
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
    fn skip_rules_leave_points_out_and_number_the_rest() {
        let p = plan_of(
            "[run]\nstrain = 1\ntransient = 0.1\n[grid]\nn = [64, 256]\nsigma = [1e-4, 1e-3]\nrho = 0.8\n\
             [[rule]]\nwhen = \"n != 256 and sigma > 2e-4\"\nskip = true\n",
        )
        .unwrap();
        let ids: Vec<&str> = p.points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "n64_rho0.8_sigma1e-4",
                "n256_rho0.8_sigma1e-4",
                "n256_rho0.8_sigma1e-3"
            ]
        );
        let index: Vec<usize> = p.points.iter().map(|p| p.index).collect();
        assert_eq!(index, [0, 1, 2]);
        // A rule that skips everything, or mixes skip with set, is refused.
        let all = plan_of("[grid]\nrho = [0.8, 0.9]\n[[rule]]\nwhen = \"rho > 0\"\nskip = true\n");
        assert!(all.unwrap_err().contains("skip every one"));
        let both = plan_of(
            "[grid]\nrho = 0.8\n[[rule]]\nwhen = \"rho > 0\"\nskip = true\nset = { n = 64 }\n",
        );
        assert!(both.unwrap_err().contains("both `set` and `skip = true`"));
        let bad = plan_of("[grid]\nrho = 0.8\n[[rule]]\nwhen = \"rho > 0\"\nskip = 1\n");
        assert!(bad.unwrap_err().contains("skip = 1: expected true"));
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
}
