//! The README's table of configuration keys against the key table itself
//! (`shearjam run --help` prints every key's default from the one
//! declaration in `host/src/config/keys.rs`): every key is in the README's
//! table, the README names no key that does not exist, and every default
//! the README states as a value is the declaration's.

use shearjam_tests::cli;
use std::collections::BTreeMap;
use std::path::Path;

/// Each key and its default, as `shearjam run --help` prints them (the
/// columns KEY, DEFAULT, ACCEPTED, MEANING, padded to fixed widths).
fn help_defaults() -> BTreeMap<String, String> {
    let o = cli!().args(["run", "--help"]).output().unwrap();
    assert!(o.status.success());
    let help = String::from_utf8(o.stdout).unwrap();
    let (_, table) = help
        .split_once("Configuration keys")
        .expect("run --help lists the configuration keys");
    let mut keys = BTreeMap::new();
    for line in table.lines().skip(1) {
        let Some(row) = line.strip_prefix("  ") else {
            break;
        };
        if row.starts_with(' ') || row.len() < 31 {
            break;
        }
        let name = row[..16].trim().to_owned();
        let default = row[17..30].trim().to_owned();
        assert!(
            name.chars().all(|c| c.is_ascii_lowercase() || c == '_'),
            "cannot read the key of help line {line:?}"
        );
        keys.insert(name, default);
    }
    assert!(
        keys.len() > 20,
        "read only {} keys from run --help",
        keys.len()
    );
    keys
}

/// The README's key table: each row's keys (the backticked names of its
/// first cell) and its default cell.
fn readme_rows() -> Vec<(Vec<String>, String)> {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md"));
    let readme = std::fs::read_to_string(path).unwrap();
    let start = readme
        .find("| key | default | meaning |")
        .expect("README.md has the key table");
    let table = &readme[start..];
    let table = &table[..table.find("\n\n").unwrap_or(table.len())];
    table
        .lines()
        .skip(2)
        .map(|line| {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            assert!(cells.len() >= 4, "README key table row {line:?}");
            let keys = cells[1]
                .split('`')
                .skip(1)
                .step_by(2)
                .map(str::to_owned)
                .collect();
            (keys, cells[2].to_owned())
        })
        .collect()
}

/// A default as a value to compare: a number (so `1e-3` is `0.001` and `2`
/// is `2.0`) or a quoted string; `None` for the help's words for an unset
/// option ("not set", "automatic", "10 if no time").
fn value(text: &str) -> Option<Result<f64, String>> {
    let t = text.trim().trim_matches('`');
    if let Ok(x) = t.parse::<f64>() {
        return Some(Ok(x));
    }
    (t.len() >= 2 && t.starts_with('"') && t.ends_with('"')).then(|| Err(t.to_owned()))
}

#[test]
fn the_readme_key_table_agrees_with_the_declaration() {
    let help = help_defaults();
    let rows = readme_rows();
    let mut seen = BTreeMap::new();
    for (keys, default) in &rows {
        for key in keys {
            assert!(
                help.contains_key(key),
                "README.md's key table names `{key}`, which is not a key of run --help"
            );
            seen.insert(key.clone(), ());
        }
        // "a, b / c": one default per key when the counts agree.
        let parts: Vec<&str> = default.split([',', '/']).map(str::trim).collect();
        for (i, key) in keys.iter().enumerate() {
            let declared = &help[key];
            let Some(want) = value(declared) else {
                continue; // unset by default: the README says it in words
            };
            let stated = if parts.len() == keys.len() {
                parts[i]
            } else {
                default.as_str()
            };
            let got = value(stated).unwrap_or_else(|| {
                panic!("README.md gives `{key}` the default {stated:?}, the declaration {declared}")
            });
            let same = match (&got, &want) {
                (Ok(a), Ok(b)) => (a - b).abs() <= 1e-12 * b.abs().max(1e-300),
                (Err(a), Err(b)) => a == b,
                _ => false,
            };
            assert!(
                same,
                "README.md gives `{key}` the default {stated:?}, the declaration {declared}"
            );
        }
    }
    let missing: Vec<&String> = help.keys().filter(|k| !seen.contains_key(*k)).collect();
    assert!(
        missing.is_empty(),
        "README.md's key table leaves out {missing:?}"
    );
}

/// The comparison can fail: a changed default in the README is caught.
#[test]
fn a_drifted_default_is_told_apart() {
    assert_eq!(value("1e-3"), value("0.001"));
    assert_ne!(value("1e-6"), value("1e-5"));
    assert_eq!(value("`\"f64\"`"), Some(Err("\"f64\"".to_owned())));
    assert_eq!(value("not set"), None);
}
