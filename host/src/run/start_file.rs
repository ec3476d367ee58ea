//! The start file's fingerprint in a run folder: `init.sha256`.
//!
//! A run that starts from a file (`init`) reads it once; its first
//! checkpoint, written before the first step, holds the state from then
//! on. A folder with no checkpoint (a planned sweep point, or a run killed
//! in the moment between its `config.toml` and that checkpoint) starts over
//! from the file, and must read the same file: the one named when the run
//! was made, resolved once to an absolute path (not again against whatever
//! the working directory is now), with the same content. The fingerprint is
//! one line in `sha256sum`'s format, `<hex>  <absolute path>`, so that
//! `sha256sum -c init.sha256` checks it too.

use super::RunError;
use anyhow::{Context, Result};
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The fingerprint's file name in a run folder.
pub const FILE: &str = "init.sha256";

/// A start file, resolved and hashed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fingerprint {
    /// The absolute path it was read from.
    pub path: PathBuf,
    /// SHA-256 of its bytes, lowercase hex.
    pub sha256: String,
}

impl Fingerprint {
    /// Resolves `init` (against the working directory, as the run reads it)
    /// and hashes its content.
    pub fn take(init: &Path) -> Result<Self> {
        let bad =
            |e: std::io::Error| RunError::Input(format!("init = \"{}\": {e}", init.display()));
        let path = std::fs::canonicalize(init).map_err(bad)?;
        let sha256 = hash_file(&path).map_err(bad)?;
        Ok(Self { path, sha256 })
    }

    /// The line written to [`FILE`].
    fn line(&self) -> String {
        format!("{}  {}\n", self.sha256, self.path.display())
    }

    /// Writes the fingerprint into the run folder `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(FILE);
        crate::checkpoint::write_atomic(&path, self.line().as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// The fingerprint as [`Self::write`] writes it: the bytes of the file.
    pub fn bytes(&self) -> Vec<u8> {
        self.line().into_bytes()
    }
}

/// SHA-256 of the file at `path`, read through once (a regular file only).
fn hash_file(path: &Path) -> std::io::Result<String> {
    crate::io::bounded::check_regular(path, crate::io::bounded::MAX_STATE_BYTES)?;
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let k = f.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// The start file a run folder `dir` with no checkpoint must read again:
/// the path its fingerprint names, after checking that the file there has
/// the fingerprint's content. An input error, naming both, when the
/// fingerprint is missing or does not read, or the file has changed or gone.
pub fn recorded(dir: &Path, init: &str) -> Result<PathBuf> {
    let fp_path = dir.join(FILE);
    let shown = dir.display();
    let text = crate::io::bounded::read_regular_text(&fp_path, crate::io::bounded::MAX_TEXT_BYTES)
        .map_err(|e| {
            RunError::Input(format!(
                "--resume {shown}: init = \"{init}\" but {} does not read ({e}): the start file cannot be checked; start a new run",
                fp_path.display()
            ))
        })?;
    let parsed = text
        .strip_suffix('\n')
        .and_then(|l| l.split_once("  "))
        .filter(|(h, p)| {
            h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()) && !p.is_empty()
        });
    let Some((want, path)) = parsed else {
        return Err(RunError::Input(format!(
            "--resume {shown}: {} is not one line \"<sha256>  <path>\" as shearjam writes it",
            fp_path.display()
        ))
        .into());
    };
    let path = PathBuf::from(path);
    let now = hash_file(&path).map_err(|e| {
        RunError::Input(format!(
            "--resume {shown}: the start file {} that the run was made from: {e}",
            path.display()
        ))
    })?;
    if now != want {
        return Err(RunError::Input(format!(
            "--resume {shown}: the start file {} has changed since the run was made (sha256 {want} then, {now} now): restore it, or start a new run",
            path.display()
        ))
        .into());
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fingerprint_reads_back_and_refuses_a_changed_file() {
        let d = tempfile::tempdir().unwrap();
        let start = d.path().join("start.xyz");
        std::fs::write(&start, "first\n").unwrap();
        let run = d.path().join("run");
        std::fs::create_dir(&run).unwrap();
        let fp = Fingerprint::take(&start).unwrap();
        fp.write(&run).unwrap();
        assert_eq!(recorded(&run, "start.xyz").unwrap(), fp.path);
        std::fs::write(&start, "second\n").unwrap();
        let e = recorded(&run, "start.xyz").unwrap_err().to_string();
        assert!(e.contains("has changed since the run was made"), "{e}");
        std::fs::remove_file(&start).unwrap();
        let e = recorded(&run, "start.xyz").unwrap_err().to_string();
        assert!(e.contains("that the run was made from"), "{e}");
    }
}
