//! Durable writes: a file holds its old contents or all of its new ones,
//! whatever kills the program, and the rename that replaced it survives a
//! crash (the tmp-file / `sync_all` / rename / directory-fsync recipe).
//! `summary.json` and the other final products, whose existence marks a
//! state point as done, are written so; the checkpoint's rotation
//! (`checkpoint::save`) is built on the same steps.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Write `bytes` to `path` so that `path` holds either its old contents or
/// all of `bytes`, whatever happens: write `PATH.tmp` in the same directory
/// (overwriting a stray one), `sync_all` it, rename it over `path`, then fsync
/// the directory so the rename itself is durable.
///
/// Assumes one writer per file at a time (one run per run directory): the
/// temporary name is fixed, not unique.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = tmp_path(path)?;
    write_synced(&tmp, bytes)?;
    if let Err(e) = fs::rename(&tmp, path) {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    sync_dir(parent_dir(path))
}

/// [`write_atomic`] without its two fsyncs, for many files at once: each
/// file is whole or absent when read (the rename), and [`sync_batch`] makes
/// them all durable with one call. What a crash before that call leaves
/// may be empty files: a batch must end with a durable marker written after
/// [`sync_batch`] (`sweep plan`'s manifest), so that an unmarked batch is
/// known to be the program's unfinished work.
pub fn write_batched(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = tmp_path(path)?;
    let result = (|| {
        let mut f = crate::io::own_files::create_fresh(&tmp)?;
        f.write_all(bytes)
    })();
    if let Err(e) = result.and_then(|()| fs::rename(&tmp, path)) {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(())
}

/// Makes every [`write_batched`] file on `dir`'s file system durable: one
/// `syncfs` (Linux), else one `sync`.
pub fn sync_batch(dir: &Path) -> io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::io::AsRawFd;
        let d = File::open(dir)?;
        // SAFETY: syncfs on a descriptor we own; no memory is involved.
        if unsafe { libc::syncfs(d.as_raw_fd()) } != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    #[cfg(all(unix, not(target_os = "linux")))]
    {
        let _ = dir;
        // SAFETY: sync takes no arguments and cannot fail.
        unsafe { libc::sync() };
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
    }
    Ok(())
}

/// `PATH.tmp`, next to `PATH`.
fn tmp_path(path: &Path) -> io::Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} has no file name", path.display()),
        )
    })?;
    let mut tmp = name.to_os_string();
    tmp.push(".tmp");
    Ok(path.with_file_name(tmp))
}

/// The directory holding `path` (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Create (or truncate) `path`, write `bytes`, `sync_all`. Removes the file
/// again if anything fails, so no partial file is left behind by an error.
pub(crate) fn write_synced(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let result = (|| {
        // A temporary name is the program's: made anew, never a link's target.
        let mut f = crate::io::own_files::create_fresh(path)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if result.is_err() {
        let _ = fs::remove_file(path);
    }
    result
}

/// fsync a directory so that renames inside it survive a crash. Filesystems
/// that cannot fsync a directory (EINVAL/ENOTSUP, some FUSE and network
/// mounts) are tolerated: there is nothing more we can do there.
pub(crate) fn sync_dir(dir: &Path) -> io::Result<()> {
    #[cfg(unix)]
    {
        match File::open(dir).and_then(|d| d.sync_all()) {
            Ok(()) => Ok(()),
            Err(e)
                if e.kind() == io::ErrorKind::Unsupported
                    || e.kind() == io::ErrorKind::InvalidInput =>
            {
                Ok(())
            }
            Err(e) => Err(e),
        }
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_and_cleans_up() {
        let d = tempfile::tempdir().expect("temp dir");
        let p = d.path().join("summary.json");
        fs::write(d.path().join("summary.json.tmp"), b"stale partial").unwrap();
        write_atomic(&p, b"{\"a\":1}").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"{\"a\":1}");
        write_atomic(&p, b"{\"a\":2}").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"{\"a\":2}");
        assert!(!d.path().join("summary.json.tmp").exists());
        let names: Vec<_> = fs::read_dir(d.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
        // A directory that does not exist is an error, not a panic.
        assert!(write_atomic(&d.path().join("nope/x.json"), b"x").is_err());
    }
}
