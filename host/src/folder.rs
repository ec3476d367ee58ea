//! Output folders: the one rule for what `--out` may name, shared by
//! `shearjam run --out` and `shearjam sweep plan --out`.
//!
//! A command writes only into a folder that does not exist yet (it is
//! created) or is empty: never into one that holds files it did not write
//! (the user's own `config.toml`, or the start file of the run itself), and
//! never into `/`. A folder that holds a run or a plan is the resume's and
//! the re-plan's business, and the message says so.

use crate::error::input;
use anyhow::Result;
use std::path::Path;

/// What a non-empty folder holds, as far as the message is concerned.
pub enum Holds {
    /// A run of `shearjam run` (a `config.toml` as shearjam writes it, a
    /// `checkpoint` or a `summary.json`): continue it with `--resume`.
    Run,
    /// Anything else.
    Other(String),
}

/// What the non-empty folder `dir` holds; `None` when it is empty or does
/// not exist.
pub fn holds(dir: &Path) -> Option<Holds> {
    let entries = std::fs::read_dir(dir).ok()?;
    let mut first = None;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let run_file = match name.as_str() {
            "checkpoint" | "checkpoint.prev" | "summary.json" => true,
            "config.toml" => is_own_config(&e.path()),
            _ => false,
        };
        if run_file {
            return Some(Holds::Run);
        }
        first.get_or_insert(name);
    }
    first.map(Holds::Other)
}

/// Whether `path` is a `config.toml` as shearjam writes it: it loads, and
/// writing it back gives the same bytes.
pub fn is_own_config(path: &Path) -> bool {
    let Ok(text) = crate::io::bounded::read_regular_text(path, crate::io::bounded::MAX_TEXT_BYTES)
    else {
        return false;
    };
    crate::config::load_str(&text, "", &[]).is_ok_and(|r| r.config.to_toml() == text)
}

/// Checks that `dir` (given as `flag`, e.g. `--out`) may be created and
/// written: it does not exist, or is an empty folder; `/` never. An input
/// error naming the folder and one of the files in it otherwise.
pub fn require_new_or_empty(dir: &Path, flag: &str) -> Result<()> {
    let shown = dir.display();
    let is_root = dir.has_root() && dir.parent().is_none()
        || std::fs::canonicalize(dir).is_ok_and(|c| c.parent().is_none());
    if is_root {
        return Err(input(format!(
            "{flag} {shown}: the root folder is never an output folder; name a new or empty folder"
        )));
    }
    match std::fs::symlink_metadata(dir) {
        Err(_) => return Ok(()),
        Ok(m) if m.is_dir() => {}
        Ok(m) if m.file_type().is_symlink() && dir.is_dir() => {}
        Ok(_) => {
            return Err(input(format!(
                "{flag} {shown}: exists and is not a folder; name a new or empty folder"
            )))
        }
    }
    match holds(dir) {
        None => Ok(()),
        Some(Holds::Run) => Err(input(format!(
            "{flag} {shown}: the folder already holds a run (continue it with `shearjam run --resume {shown}`, or name a new or empty folder)"
        ))),
        Some(Holds::Other(name)) => Err(input(format!(
            "{flag} {shown}: the folder exists and holds files shearjam did not write ({name}, ...); name a new or empty folder"
        ))),
    }
}
