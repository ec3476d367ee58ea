//! Output folders: the one rule for what `--out` may name, shared by
//! `shearjam run --out`, `sweep plan --out` and `reproduce --out`, and the
//! lock of a folder a process is writing a run into.
//!
//! A command writes only into a folder that does not exist yet (it is
//! created) or is empty: never into one that holds files it did not write
//! (the user's own `config.toml`, or the start file of the run itself), and
//! never into `/`. A folder that holds a run or a plan is the resume's and
//! the re-plan's business, and the message says so.

use crate::error::input;
use anyhow::Result;
use std::fs::{self, File};
use std::io;
use std::path::Path;

/// The lock file of a folder that cannot be locked itself ([`Lock`]).
pub const LOCK_FILE: &str = "lock";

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
        Some(Holds::Run) if is_locked(dir) => Err(input(format!(
            "{flag} {shown}: the folder holds a run that another process is running now; name a new or empty folder"
        ))),
        Some(Holds::Run) => Err(input(format!(
            "{flag} {shown}: the folder already holds a run (continue it with `shearjam run --resume {shown}`, or name a new or empty folder)"
        ))),
        Some(Holds::Other(name)) => Err(input(format!(
            "{flag} {shown}: the folder exists and holds files shearjam did not write ({name}, ...); name a new or empty folder"
        ))),
    }
}

/// Whether another process holds `dir`'s [`Lock`] now.
pub fn is_locked(dir: &Path) -> bool {
    matches!(Lock::try_acquire(dir), Ok(None))
}

/// Takes `dir`'s [`Lock`] for a process that writes into the run in it:
/// `Ok(None)` where the file system cannot lock (said once on stderr, and
/// the run goes on without), an input error naming the folder when another
/// process holds it.
pub fn lock_run(dir: &Path) -> Result<Option<Lock>> {
    lock_or_refuse(
        dir,
        "running this run now (it holds the folder's lock); wait for it to end or stop it, then resume",
    )
}

/// Takes `dir`'s [`Lock`] for a command that writes into the sweep or
/// reproduction folder `dir` (`sweep plan`, `sweep collect`, `reproduce`):
/// as [`lock_run`], with the refusal saying that another process is
/// `doing` (e.g. "planning or collecting this sweep") now.
pub fn lock_folder(dir: &Path, doing: &str) -> Result<Option<Lock>> {
    lock_or_refuse(
        dir,
        &format!("{doing} now (it holds the folder's lock); wait for it to end or stop it"),
    )
}

/// The lock, `Ok(None)` with a warning where the file system cannot lock,
/// or "DIR: another process is {why}" when another process holds it.
fn lock_or_refuse(dir: &Path, why: &str) -> Result<Option<Lock>> {
    match Lock::try_acquire(dir) {
        Ok(Some(l)) => Ok(Some(l)),
        Ok(None) => Err(input(format!(
            "{}: another process is {why}",
            dir.display()
        ))),
        Err(e) => {
            eprintln!(
                "warning: cannot lock {} ({e}); going on without a lock",
                dir.display()
            );
            Ok(None)
        }
    }
}

/// An exclusive advisory lock (`flock`) held while a process writes into a
/// run's folder (`run`, `run --resume`, a sweep's point), released by the
/// kernel when it dies, so two processes never write one run at once.
///
/// The lock is on the point's folder itself, which cannot be unlinked from
/// under the holder while it holds files: a `lock` file could be (deleting it
/// let a second runner lock a new file of that name and run the point at
/// the same time, corrupting its files). Where a folder cannot be locked
/// (NFS emulates flock with fcntl locks, which need a file open for
/// writing), the lock falls back to the file `lock` in the folder, checked after
/// locking to be the file that the name still names (same device and
/// inode), so a runner never holds a lock on a deleted file.
pub struct Lock {
    _file: File,
}

impl Lock {
    /// `Ok(None)` when another process holds it; `Err` when the filesystem
    /// cannot lock (the caller goes on without).
    pub fn try_acquire(pdir: &Path) -> io::Result<Option<Lock>> {
        let dir = File::open(pdir)?;
        match lock_nonblocking(&dir) {
            Ok(true) => return Ok(Some(Lock { _file: dir })),
            Ok(false) => return Ok(None),
            Err(_) => {}
        }
        // The fallback: the lock file, verified by identity.
        let path = pdir.join(LOCK_FILE);
        for _ in 0..8 {
            let file = fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)?;
            if !lock_nonblocking(&file)? {
                return Ok(None);
            }
            if same_file(&file, &path) {
                return Ok(Some(Lock { _file: file }));
            }
            // Deleted or replaced between open and lock: try the new one.
        }
        Err(io::Error::other(format!(
            "{} keeps being replaced",
            path.display()
        )))
    }
}

/// Whether the open `file` is the one `path` names now.
#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_file: &File, path: &Path) -> bool {
    path.exists()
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
