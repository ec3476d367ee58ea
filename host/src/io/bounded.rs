//! Reading an input file whole, safely: only a regular file, and only up to
//! a stated size.
//!
//! Why: `std::fs::read` of a FIFO blocks until a writer comes (forever, and
//! SIGTERM does not end it), and of `/dev/zero` reads until memory runs
//! out. Every file the user names (a configuration, a start file, a
//! checkpoint, a run folder's `config.toml` and `summary.json`) is read
//! through [`read_regular`]: anything but a regular file is refused without
//! blocking (it is opened non-blocking, then checked on the open file), and
//! a file over the cap is refused with the figure.

use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

/// 1 MiB: the most a TOML configuration (or a `summary.json`) may hold.
pub const MAX_TEXT_BYTES: u64 = 1 << 20;
/// 256 MiB: the most a table may hold (`manifest.csv`, `summary.csv`, a
/// `gx.csv`, a `timeseries.csv` read back for a figure): a plan of the
/// most points, 100000, lists them in under 10 MiB.
pub const MAX_TABLE_BYTES: u64 = 256 << 20;
/// 4 GiB: the most a start file or a checkpoint may hold (2^24 particles,
/// the most a run takes, need well under that).
pub const MAX_STATE_BYTES: u64 = 4 << 30;

/// What a file that is not a regular file is, for messages.
fn kind_of(t: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
    }
    if t.is_dir() {
        "a folder"
    } else {
        "not a regular file"
    }
}

/// `12 MiB`, `4 GiB`, `512 bytes`.
fn size(bytes: u64) -> String {
    if bytes >= 1 << 30 && bytes % (1 << 30) == 0 {
        format!("{} GiB", bytes >> 30)
    } else if bytes >= 1 << 20 {
        format!("{:.0} MiB", (bytes as f64 / (1u64 << 20) as f64).ceil())
    } else {
        format!("{bytes} bytes")
    }
}

fn open_nonblocking(path: &Path) -> io::Result<File> {
    let mut o = std::fs::OpenOptions::new();
    o.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // Opening a FIFO for reading waits for a writer; O_NONBLOCK does
        // not (and means nothing for a regular file).
        o.custom_flags(libc::O_NONBLOCK);
    }
    o.open(path)
}

/// [`read_regular_text`] with a [`MAX_TABLE_BYTES`] cap.
pub fn read_table_text(path: &Path) -> io::Result<String> {
    read_regular_text(path, MAX_TABLE_BYTES)
}

/// Checks that `path` is a regular file of at most `max` bytes, without
/// reading it or blocking; an [`io::ErrorKind::InvalidInput`] error that
/// says what it is otherwise.
pub fn check_regular(path: &Path, max: u64) -> io::Result<()> {
    let m = std::fs::metadata(path)?;
    check_meta(&m, max)
}

fn check_meta(m: &std::fs::Metadata, max: u64) -> io::Result<()> {
    if !m.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} (only a regular file is read)", kind_of(m.file_type())),
        ));
    }
    if m.len() > max {
        return Err(too_large(m.len(), max));
    }
    Ok(())
}

fn too_large(len: u64, max: u64) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!(
            "{} bytes, more than the {} such a file may hold",
            len,
            size(max)
        ),
    )
}

/// The bytes of the regular file `path`, at most `max` of them: a FIFO, a
/// device, a socket or a folder is refused without blocking, and so is a
/// file longer than `max` (also one that grows past it while read).
pub fn read_regular(path: &Path, max: u64) -> io::Result<Vec<u8>> {
    let file = open_nonblocking(path)?;
    let m = file.metadata()?;
    check_meta(&m, max)?;
    let mut bytes = Vec::with_capacity(m.len() as usize);
    file.take(max + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(too_large(bytes.len() as u64, max));
    }
    Ok(bytes)
}

/// [`read_regular`] as UTF-8 text (an [`io::ErrorKind::InvalidData`]
/// error where it is not).
pub fn read_regular_text(path: &Path, max: u64) -> io::Result<String> {
    String::from_utf8(read_regular(path, max)?).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_regular_file_is_read_and_a_long_one_refused_with_the_figure() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.toml");
        std::fs::write(&p, b"n = 4\n").unwrap();
        assert_eq!(read_regular(&p, 6).unwrap(), b"n = 4\n");
        let e = read_regular(&p, 5).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("more than the 5 bytes"), "{e}");
        let e = read_regular(d.path(), 5).unwrap_err();
        assert!(e.to_string().contains("a folder"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_and_dev_zero_are_refused_at_once() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("fifo.toml");
        let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_regular(&p, MAX_TEXT_BYTES).unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
        assert!(check_regular(&p, 1).is_err());
        let e = read_regular(Path::new("/dev/zero"), MAX_TEXT_BYTES).unwrap_err();
        assert!(e.to_string().contains("character device"), "{e}");
    }
}
