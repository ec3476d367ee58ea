//! Checkpoints: a versioned, checksummed container for a run's whole state,
//! written so that a kill at any instant leaves a usable file behind.
//!
//! This module owns:
//!
//! - the on-disk layout of `DIR/checkpoint` (see below) and its
//!   encoder/decoder [`encode`] / [`decode`];
//! - [`save`], which rotates `checkpoint` to `checkpoint.prev` and writes the
//!   new one atomically (the GROMACS `_prev` and LAMMPS two-file habits);
//! - [`load`], which verifies everything before it returns anything and falls
//!   back to `checkpoint.prev`, loudly, when the newest file is bad;
//! - the re-export of [`write_atomic`] (`io/atomic.rs`), whose steps [`save`]
//!   follows with a rotation in between.
//!
//! Why: runs last hours to days and are stopped by Slurm, by `--max-walltime`,
//! by Ctrl-C or by a node crash. A restart must continue from a state that is
//! bit-for-bit what was saved, or refuse; it must never resume from a torn
//! or foreign file.
//!
//! # File layout (format version 4, all integers little-endian)
//!
//! | bytes | content |
//! |---|---|
//! | 20 | magic `b"SHEARJAM-CHECKPOINT\n"` |
//! | 4 | `u32` format version ([`FORMAT_VERSION`]) |
//! | 2 + n | `u16` length, then the UTF-8 program version ([`PROGRAM_VERSION`]) |
//! | 2 + n | `u16` length, then the UTF-8 `kind` (e.g. `"run/f64"`) |
//! | 8 | `u64` payload length |
//! | n | the payload, serialised with `postcard` |
//! | 4 | `u32` CRC32 (`crc32fast`) of every byte before it |
//!
//! `postcard` writes `f32`/`f64` as their raw little-endian bits, so floats
//! (NaN payloads, `-0.0`, subnormals included) round-trip exactly.
//!
//! # Order of the checks in [`decode`]
//!
//! Magic, then format version (a different version may lay the rest out
//! differently, so nothing after it can be trusted), then the lengths (a file
//! shorter than its header says is [`CheckpointError::Truncated`]), then the
//! CRC, and only then the `kind` and the payload. The kind is compared after
//! the CRC so that a flipped byte inside the kind string is reported as
//! corruption, not as a checkpoint of another run.

pub use crate::io::atomic::write_atomic;
use crate::io::atomic::{sync_dir, write_synced};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

/// Version of the container layout described in the module docs and of the
/// run payload inside it. Bump it whenever either changes; files of another
/// version are refused with one line that says so. Version 2: the run's
/// identity (the SHA-256 of its configuration) and, per output file, its
/// checkpointed length and CRC32 (and the GSD file's header mark).
/// Version 3: the image counts. Version 4: the configuration's
/// `max_strain`. Version 5: the statistics' clock (equal-time bins, the
/// rows' and g(x)'s time grids, the tick) and the window's dt range.
pub const FORMAT_VERSION: u32 = 5;

/// First bytes of every checkpoint file.
pub const MAGIC: &[u8; 20] = b"SHEARJAM-CHECKPOINT\n";

/// Version of the program that writes checkpoints, recorded in every file
/// (the version of the crate this module is compiled into).
pub const PROGRAM_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Name of the newest checkpoint inside a run directory.
pub const FILE_NAME: &str = "checkpoint";
/// Name of the previous checkpoint, kept as a fallback.
pub const PREV_FILE_NAME: &str = "checkpoint.prev";
/// Name of the temporary file a save writes before renaming it into place.
/// A stray one (left by a kill in mid-write) is ignored by [`load`] and
/// overwritten by the next [`save`].
pub const TMP_FILE_NAME: &str = "checkpoint.tmp";

/// Bytes before the program-version string: magic + format version.
const FIXED_PREFIX: usize = MAGIC.len() + 4;

/// A checkpoint that passed every check.
#[derive(Debug, Clone, PartialEq)]
pub struct Loaded<T> {
    /// The decoded state.
    pub payload: T,
    /// `true` if `checkpoint` was missing or bad and `checkpoint.prev` was used.
    pub from_previous: bool,
    /// A loud one-line message saying which file was bad and why; set exactly
    /// when `from_previous` is `true`. Print it where the user will see it.
    pub warning: Option<String>,
    /// The program version recorded in the file that was used.
    pub program_version: String,
    /// The kind recorded in its header (one of those asked for).
    pub kind: String,
}

/// Why a checkpoint could not be written or read. Every `Display` is one line
/// and names the file (or directory) concerned.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Neither `checkpoint` nor `checkpoint.prev` exists.
    #[error("no checkpoint in {}", dir.display())]
    Missing {
        /// The run directory.
        dir: PathBuf,
    },
    /// The file does not start with [`MAGIC`].
    #[error("{} is not a shearjam checkpoint", path.display())]
    NotACheckpoint {
        /// The file.
        path: PathBuf,
    },
    /// The file has another container format version.
    #[error("{}", version_message(path, *found, *expected))]
    Version {
        /// The file.
        path: PathBuf,
        /// Version found in the file.
        found: u32,
        /// [`FORMAT_VERSION`].
        expected: u32,
    },
    /// The file belongs to a run of another kind (e.g. an `f32` run).
    #[error(
        "{} was written by a {found_kind} run; this is a {expected_kind} run",
        path.display()
    )]
    Foreign {
        /// The file.
        path: PathBuf,
        /// Kind recorded in the file.
        found_kind: String,
        /// Kind the caller asked for.
        expected_kind: String,
    },
    /// The file is shorter than its header says.
    #[error(
        "{} is truncated: {found} bytes, at least {expected} expected",
        path.display()
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes the header (or the part read so far) requires.
        expected: u64,
        /// Bytes in the file.
        found: u64,
    },
    /// The file is longer than its header says.
    #[error(
        "{} is corrupt: {found} bytes, but its header says {expected}",
        path.display()
    )]
    TrailingBytes {
        /// The file.
        path: PathBuf,
        /// Bytes the header requires.
        expected: u64,
        /// Bytes in the file.
        found: u64,
    },
    /// The stored CRC32 does not match the bytes.
    #[error(
        "{} is corrupt: CRC32 {computed:08x} of its contents does not match the stored {stored:08x}",
        path.display()
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// CRC32 stored in the trailer.
        stored: u32,
        /// CRC32 of the bytes read.
        computed: u32,
    },
    /// The checksum is right but the header strings are not UTF-8 or the
    /// payload does not decode as the requested type.
    #[error("{} is corrupt or incompatible: {reason}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What failed to decode.
        reason: String,
    },
    /// The payload (or kind, or program version) could not be encoded.
    #[error("cannot encode a checkpoint for {}: {reason}", path.display())]
    Encode {
        /// The file that was to be written.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// An I/O operation failed.
    #[error("cannot {op} {}: {source}", path.display())]
    Io {
        /// What was being done ("read", "write", "rename", …).
        op: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// Both `checkpoint` and `checkpoint.prev` are unusable.
    #[error("no usable checkpoint in {}: {newest}; {previous}", dir.display())]
    Unusable {
        /// The run directory.
        dir: PathBuf,
        /// Why `checkpoint` was refused.
        newest: Box<CheckpointError>,
        /// Why `checkpoint.prev` was refused.
        previous: Box<CheckpointError>,
    },
}

/// The one line of a [`CheckpointError::Version`].
fn version_message(path: &Path, found: u32, expected: u32) -> String {
    let who = if found < expected {
        "an older"
    } else {
        "a newer"
    };
    format!(
        "{} has checkpoint format version {found}, written by {who} shearjam; this program reads version {expected} only: finish the run with the shearjam that started it, or start it again",
        path.display()
    )
}

fn io_err<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> CheckpointError + 'a {
    move |source| CheckpointError::Io {
        op,
        path: path.to_path_buf(),
        source,
    }
}

/// Does `dir` hold anything [`load`] could resume from (`checkpoint` or
/// `checkpoint.prev`)? A stray `checkpoint.tmp` does not count. This only
/// checks existence, of anything by that name (a FIFO or a device too, so
/// that [`load`] refuses it by name instead of the run starting over);
/// [`load`] decides whether the files are good.
pub fn exists(dir: &Path) -> bool {
    let there = |name: &str| std::fs::symlink_metadata(dir.join(name)).is_ok();
    there(FILE_NAME) || there(PREV_FILE_NAME)
}

/// Serialise `payload` into a complete checkpoint file image (layout in the
/// module docs). `path` is used only in error messages.
pub fn encode<T: Serialize>(
    path: &Path,
    kind: &str,
    payload: &T,
) -> Result<Vec<u8>, CheckpointError> {
    let encode_err = |reason: String| CheckpointError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    let body = postcard::to_stdvec(payload).map_err(|e| encode_err(format!("payload: {e}")))?;
    frame(path, kind, &body)
}

/// The file image around an already serialised payload `body`: the header,
/// `body`, the CRC32 ([`encode`] is this after `postcard`; the fuzz target
/// of the reader uses it to reach the payload decoder past the CRC).
pub fn frame(path: &Path, kind: &str, body: &[u8]) -> Result<Vec<u8>, CheckpointError> {
    let encode_err = |reason: String| CheckpointError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    let mut out = Vec::with_capacity(FIXED_PREFIX + 4 + PROGRAM_VERSION.len() + kind.len() + 12);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    for (what, s) in [("program version", PROGRAM_VERSION), ("kind", kind)] {
        let n = u16::try_from(s.len())
            .map_err(|_| encode_err(format!("{what} is {} bytes long (max 65535)", s.len())))?;
        out.extend_from_slice(&n.to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    }
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// A cursor over the file image that reports truncation with the file name.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len());
        match end {
            Some(end) => {
                let s = &self.bytes[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(CheckpointError::Truncated {
                path: self.path.to_path_buf(),
                expected: (self.pos as u64).saturating_add(n as u64),
                found: self.bytes.len() as u64,
            }),
        }
    }

    fn u16(&mut self) -> Result<u16, CheckpointError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u64(&mut self) -> Result<u64, CheckpointError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// A `u16`-length-prefixed string; UTF-8 is checked later, after the CRC.
    fn short_bytes(&mut self) -> Result<&'a [u8], CheckpointError> {
        let n = self.u16()?;
        self.take(usize::from(n))
    }
}

/// Verify and decode a complete checkpoint file image (checks in the order
/// given in the module docs). `path` is used only in error messages. Returns
/// the payload and the recorded program version. Nothing is returned unless
/// the CRC matches and the payload decodes, consuming every byte.
pub fn decode<T: DeserializeOwned>(
    path: &Path,
    kind: &str,
    bytes: &[u8],
) -> Result<(T, String), CheckpointError> {
    decode_any(path, &[kind], bytes).map(|(t, program, _)| (t, program))
}

/// As [`decode`], for a file of any of the `kinds`; also returns the kind
/// found in the header.
pub fn decode_any<T: DeserializeOwned>(
    path: &Path,
    kinds: &[&str],
    bytes: &[u8],
) -> Result<(T, String, String), CheckpointError> {
    let p = || path.to_path_buf();
    if bytes.len() < MAGIC.len() {
        return Err(if MAGIC.starts_with(bytes) {
            CheckpointError::Truncated {
                path: p(),
                expected: MAGIC.len() as u64,
                found: bytes.len() as u64,
            }
        } else {
            CheckpointError::NotACheckpoint { path: p() }
        });
    }
    if &bytes[..MAGIC.len()] != MAGIC {
        return Err(CheckpointError::NotACheckpoint { path: p() });
    }
    let mut r = Reader {
        bytes,
        pos: MAGIC.len(),
        path,
    };
    let v = r.take(4)?;
    let version = u32::from_le_bytes([v[0], v[1], v[2], v[3]]);
    if version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            path: p(),
            found: version,
            expected: FORMAT_VERSION,
        });
    }
    let program = r.short_bytes()?;
    let found_kind = r.short_bytes()?;
    let payload_len = r.u64()?;
    let header_end = r.pos as u64;
    let expected_len = header_end
        .checked_add(payload_len)
        .and_then(|n| n.checked_add(4));
    let found = bytes.len() as u64;
    match expected_len {
        Some(e) if e == found => {}
        Some(e) if e < found => {
            return Err(CheckpointError::TrailingBytes {
                path: p(),
                expected: e,
                found,
            })
        }
        _ => {
            return Err(CheckpointError::Truncated {
                path: p(),
                expected: expected_len.unwrap_or(u64::MAX),
                found,
            })
        }
    }
    // The length now matches the file exactly, so these slices are in range.
    let crc_at = bytes.len() - 4;
    let stored = u32::from_le_bytes([
        bytes[crc_at],
        bytes[crc_at + 1],
        bytes[crc_at + 2],
        bytes[crc_at + 3],
    ]);
    let computed = crc32fast::hash(&bytes[..crc_at]);
    if stored != computed {
        return Err(CheckpointError::Checksum {
            path: p(),
            stored,
            computed,
        });
    }
    let utf8 = |what: &str, b: &[u8]| {
        std::str::from_utf8(b)
            .map(str::to_owned)
            .map_err(|e| CheckpointError::Decode {
                path: p(),
                reason: format!("{what} is not UTF-8: {e}"),
            })
    };
    let program = utf8("program version", program)?;
    let found_kind = utf8("kind", found_kind)?;
    if !kinds.contains(&found_kind.as_str()) {
        return Err(CheckpointError::Foreign {
            path: p(),
            found_kind,
            expected_kind: kinds.join(" or "),
        });
    }
    let body = &bytes[r.pos..crc_at];
    let (payload, rest) =
        postcard::take_from_bytes::<T>(body).map_err(|e| CheckpointError::Decode {
            path: p(),
            reason: format!("payload does not decode: {e}"),
        })?;
    if !rest.is_empty() {
        return Err(CheckpointError::Decode {
            path: p(),
            reason: format!(
                "payload decoded with {} of {} bytes left over",
                rest.len(),
                body.len()
            ),
        });
    }
    Ok((payload, program, found_kind))
}

/// Save `payload` as the newest checkpoint of `dir` (which must exist).
///
/// Steps: encode; write `checkpoint.tmp` and `sync_all` it; rename the current
/// `checkpoint`, if any, to `checkpoint.prev` (replacing the older one);
/// rename `checkpoint.tmp` to `checkpoint`; fsync `dir`. A kill at any point
/// leaves at least one complete checkpoint: between the two renames only
/// `checkpoint.prev` exists, and [`load`] falls back to it.
///
/// `kind` names what the payload is (e.g. `"run/f64"`); [`load`] refuses a
/// file of another kind.
pub fn save<T: Serialize>(dir: &Path, kind: &str, payload: &T) -> Result<(), CheckpointError> {
    let path = dir.join(FILE_NAME);
    let tmp = dir.join(TMP_FILE_NAME);
    let prev = dir.join(PREV_FILE_NAME);
    let bytes = encode(&path, kind, payload)?;
    write_synced(&tmp, &bytes).map_err(io_err("write", &tmp))?;
    match fs::rename(&path, &prev) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            return Err(io_err("rename to checkpoint.prev", &path)(e));
        }
    }
    fs::rename(&tmp, &path).map_err(io_err("rename into place", &tmp))?;
    sync_dir(dir).map_err(io_err("fsync directory", dir))
}

/// Read and verify one file; `Ok(None)` if it does not exist.
fn load_file<T: DeserializeOwned>(
    path: &Path,
    kinds: &[&str],
) -> Result<Option<(T, String, String)>, CheckpointError> {
    let bytes = match crate::io::bounded::read_regular(path, crate::io::bounded::MAX_STATE_BYTES) {
        Ok(b) => b,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err("read", path)(e)),
    };
    decode_any(path, kinds, &bytes).map(Some)
}

/// Load the newest good checkpoint of `kind` from `dir`.
///
/// `checkpoint` is verified completely (magic, format version, lengths, CRC,
/// kind, payload decoding). If it is missing or any check fails,
/// `checkpoint.prev` is tried; if that is good it is returned with
/// `from_previous = true` and a `warning` naming the bad file and the reason.
/// If neither is usable the error names both files and both reasons
/// ([`CheckpointError::Unusable`]), or is [`CheckpointError::Missing`] when
/// neither exists. `checkpoint.tmp` is never read.
pub fn load<T: DeserializeOwned>(dir: &Path, kind: &str) -> Result<Loaded<T>, CheckpointError> {
    load_any(dir, &[kind])
}

/// As [`load`], for a checkpoint of any of the `kinds` (a run's kind names
/// its scalar type, so a resume learns it from the header);
/// [`Loaded::kind`] says which.
pub fn load_any<T: DeserializeOwned>(
    dir: &Path,
    kinds: &[&str],
) -> Result<Loaded<T>, CheckpointError> {
    let path = dir.join(FILE_NAME);
    let prev = dir.join(PREV_FILE_NAME);
    // A `checkpoint` that is a folder, a FIFO or a device can never be
    // replaced by the next save (the rename onto it fails): falling back to
    // `checkpoint.prev` cut the outputs back to it and then failed at the
    // first save, a changed folder and exit 1. Refused before anything.
    if let Ok(m) = std::fs::symlink_metadata(&path) {
        if !m.is_file() && !m.file_type().is_symlink() {
            use std::os::unix::fs::FileTypeExt;
            let t = m.file_type();
            let what = if t.is_dir() {
                "a folder"
            } else if t.is_fifo() {
                "a FIFO"
            } else if t.is_char_device() || t.is_block_device() {
                "a device"
            } else {
                "not a regular file"
            };
            return Err(CheckpointError::Io {
                op: "use",
                path,
                source: io::Error::other(format!(
                    "{what}, and the next checkpoint is written in its place: move it away to resume"
                )),
            });
        }
    }
    let newest_err = match load_file::<T>(&path, kinds) {
        Ok(Some((payload, program_version, kind))) => {
            return Ok(Loaded {
                payload,
                from_previous: false,
                warning: None,
                program_version,
                kind,
            })
        }
        Ok(None) => None,
        Err(e) => Some(e),
    };
    match load_file::<T>(&prev, kinds) {
        Ok(Some((payload, program_version, kind))) => {
            let why = match &newest_err {
                Some(e) => e.to_string(),
                None => format!("{} is missing (a save was interrupted?)", path.display()),
            };
            Ok(Loaded {
                payload,
                from_previous: true,
                warning: Some(format!(
                    "WARNING: falling back to the previous checkpoint {}: {why}",
                    prev.display()
                )),
                program_version,
                kind,
            })
        }
        Ok(None) => Err(match newest_err {
            Some(newest @ CheckpointError::Version { .. }) => newest,
            Some(newest) => CheckpointError::Unusable {
                dir: dir.to_path_buf(),
                newest: Box::new(newest),
                previous: Box::new(CheckpointError::Io {
                    op: "read",
                    path: prev,
                    source: io::Error::from(io::ErrorKind::NotFound),
                }),
            },
            None => CheckpointError::Missing {
                dir: dir.to_path_buf(),
            },
        }),
        Err(previous @ CheckpointError::Version { .. })
            if matches!(newest_err, None | Some(CheckpointError::Version { .. })) =>
        {
            Err(newest_err.unwrap_or(previous))
        }
        Err(previous) => Err(CheckpointError::Unusable {
            dir: dir.to_path_buf(),
            newest: Box::new(newest_err.unwrap_or_else(|| CheckpointError::Io {
                op: "read",
                path,
                source: io::Error::from(io::ErrorKind::NotFound),
            })),
            previous: Box::new(previous),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct State {
        step: u64,
        strain: f64,
        pos: Vec<[f64; 2]>,
        pos32: Vec<f32>,
        hist: Vec<u32>,
        note: String,
        flag: Option<i64>,
    }

    fn state(step: u64) -> State {
        State {
            step,
            strain: 0.125 * step as f64,
            pos: vec![[0.1, 0.2], [f64::MAX, -0.0], [1e-300, step as f64]],
            pos32: vec![0.5, -1.5, f32::MIN_POSITIVE],
            hist: vec![1, 2, 3, step as u32],
            note: format!("step {step}"),
            flag: Some(-(step as i64)),
        }
    }

    const KIND: &str = "run/f64";

    fn tmpdir() -> tempfile::TempDir {
        tempfile::tempdir().expect("temp dir")
    }

    #[test]
    fn round_trip() {
        let d = tmpdir();
        assert!(!exists(d.path()));
        save(d.path(), KIND, &state(7)).unwrap();
        assert!(exists(d.path()));
        let l: Loaded<State> = load(d.path(), KIND).unwrap();
        assert_eq!(l.payload, state(7));
        assert!(!l.from_previous);
        assert!(l.warning.is_none());
        assert_eq!(l.program_version, PROGRAM_VERSION);
        assert!(!d.path().join(TMP_FILE_NAME).exists());
        assert!(!d.path().join(PREV_FILE_NAME).exists());
        // Second save rotates.
        save(d.path(), KIND, &state(8)).unwrap();
        let l: Loaded<State> = load(d.path(), KIND).unwrap();
        assert_eq!(l.payload, state(8));
        let prev = fs::read(d.path().join(PREV_FILE_NAME)).unwrap();
        let (p, _): (State, String) = decode(Path::new("x"), KIND, &prev).unwrap();
        assert_eq!(p, state(7));
    }

    #[test]
    fn layout_is_as_documented() {
        let bytes = encode(Path::new("x"), "run/f64", &(1u8, 2.0f64)).unwrap();
        assert_eq!(&bytes[..20], b"SHEARJAM-CHECKPOINT\n");
        assert_eq!(&bytes[20..24], &FORMAT_VERSION.to_le_bytes());
        let n = PROGRAM_VERSION.len();
        assert_eq!(&bytes[24..26], &(n as u16).to_le_bytes());
        assert_eq!(&bytes[26..26 + n], PROGRAM_VERSION.as_bytes());
        let k = 26 + n;
        assert_eq!(&bytes[k..k + 2], &7u16.to_le_bytes());
        assert_eq!(&bytes[k + 2..k + 9], b"run/f64");
        let l = k + 9;
        assert_eq!(&bytes[l..l + 8], &9u64.to_le_bytes()); // 1 byte u8 + 8 bytes f64
        assert_eq!(bytes[l + 8], 1);
        assert_eq!(&bytes[l + 9..l + 17], &2.0f64.to_le_bytes());
        let crc = crc32fast::hash(&bytes[..l + 17]);
        assert_eq!(&bytes[l + 17..], &crc.to_le_bytes());
    }

    #[test]
    fn floats_round_trip_bit_exactly() {
        let f64s: Vec<f64> = [
            0x7ff8_0000_0000_0000u64, // canonical quiet NaN
            0x7ff8_dead_beef_0001,    // quiet NaN with payload
            0x7ff0_0000_0000_0001,    // signalling NaN
            0xfff4_0000_0000_0abc,    // negative signalling NaN with payload
            0x8000_0000_0000_0000,    // -0.0
            0x0000_0000_0000_0001,    // smallest subnormal
            0x000f_ffff_ffff_ffff,    // largest subnormal
            0x800f_ffff_ffff_ffff,    // negative subnormal
            0x7ff0_0000_0000_0000,    // +inf
            0xfff0_0000_0000_0000,    // -inf
            0x3fb9_9999_9999_999a,    // 0.1
        ]
        .iter()
        .map(|&b| f64::from_bits(b))
        .collect();
        let f32s: Vec<f32> = [
            0x7fc0_0000u32,
            0x7fa0_1234, // signalling NaN with payload
            0xffc0_0001,
            0x8000_0000,
            0x0000_0001,
            0x807f_ffff,
            0x7f80_0000,
        ]
        .iter()
        .map(|&b| f32::from_bits(b))
        .collect();
        let d = tmpdir();
        save(d.path(), KIND, &(f64s.clone(), f32s.clone())).unwrap();
        let l: Loaded<(Vec<f64>, Vec<f32>)> = load(d.path(), KIND).unwrap();
        let bits64 = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let bits32 = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits64(&l.payload.0), bits64(&f64s));
        assert_eq!(bits32(&l.payload.1), bits32(&f32s));
    }

    /// Every single-byte corruption of a checkpoint is detected: without a
    /// previous checkpoint it is an error; with one, the previous payload is
    /// returned. Never a wrong payload.
    #[test]
    fn every_byte_flip_is_caught() {
        let d = tmpdir();
        let only = d.path().join("only");
        let both = d.path().join("both");
        fs::create_dir(&only).unwrap();
        fs::create_dir(&both).unwrap();
        save(&only, KIND, &state(1)).unwrap();
        save(&both, KIND, &state(1)).unwrap();
        save(&both, KIND, &state(2)).unwrap();
        let good_only = fs::read(only.join(FILE_NAME)).unwrap();
        let good_both = fs::read(both.join(FILE_NAME)).unwrap();
        assert_eq!(good_only.len(), good_both.len());
        let mut checked = 0;
        for i in 0..good_only.len() {
            for x in [0x01u8, 0x80, 0xff] {
                let mut b = good_only.clone();
                b[i] ^= x;
                fs::write(only.join(FILE_NAME), &b).unwrap();
                match load::<State>(&only, KIND) {
                    Err(CheckpointError::Unusable { .. }) => {}
                    // A flip in the version field reads as another version,
                    // reported alone (as an old checkpoint is).
                    Err(CheckpointError::Version { .. }) if (20..24).contains(&i) => {}
                    other => panic!("byte {i} ^ {x:#x}: expected Unusable, got {other:?}"),
                }
                let mut b = good_both.clone();
                b[i] ^= x;
                fs::write(both.join(FILE_NAME), &b).unwrap();
                let l = load::<State>(&both, KIND)
                    .unwrap_or_else(|e| panic!("byte {i} ^ {x:#x}: no fallback: {e}"));
                assert!(l.from_previous, "byte {i} ^ {x:#x}");
                assert_eq!(l.payload, state(1), "byte {i} ^ {x:#x}");
                let w = l.warning.unwrap();
                assert!(
                    w.contains("checkpoint.prev") && w.contains(FILE_NAME),
                    "{w}"
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 3 * good_only.len());
    }

    #[test]
    fn truncated_file() {
        let d = tmpdir();
        save(d.path(), KIND, &state(3)).unwrap();
        let good = fs::read(d.path().join(FILE_NAME)).unwrap();
        for n in 0..good.len() {
            match decode::<State>(Path::new("ck"), KIND, &good[..n]) {
                Err(CheckpointError::Truncated {
                    expected, found, ..
                }) => {
                    assert_eq!(found, n as u64);
                    assert!(expected > found);
                }
                other => panic!("cut at {n}: {other:?}"),
            }
        }
        fs::write(d.path().join(FILE_NAME), &good[..good.len() / 2]).unwrap();
        let e = load::<State>(d.path(), KIND).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("is truncated") && msg.contains("checkpoint"),
            "{msg}"
        );
        let mut longer = good.clone();
        longer.push(0);
        assert!(matches!(
            decode::<State>(Path::new("ck"), KIND, &longer),
            Err(CheckpointError::TrailingBytes { .. })
        ));
    }

    #[test]
    fn foreign_kind_is_refused() {
        let d = tmpdir();
        save(d.path(), "run/f32", &state(3)).unwrap();
        let e = load::<State>(d.path(), KIND).unwrap_err();
        let CheckpointError::Unusable { newest, .. } = &e else {
            panic!("{e:?}");
        };
        assert!(matches!(**newest, CheckpointError::Foreign { .. }));
        let msg = newest.to_string();
        assert!(
            msg.ends_with("was written by a run/f32 run; this is a run/f64 run"),
            "{msg}"
        );
        assert!(!msg.contains('\n'));
    }

    #[test]
    fn wrong_version_is_refused() {
        let mut b = encode(Path::new("x"), KIND, &state(1)).unwrap();
        b[20..24].copy_from_slice(&2u32.to_le_bytes());
        // Even with a recomputed CRC, version 2 (before the image counts) is refused.
        let n = b.len();
        let crc = crc32fast::hash(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&crc.to_le_bytes());
        let e = decode::<State>(Path::new("run/checkpoint"), KIND, &b).unwrap_err();
        assert!(matches!(
            e,
            CheckpointError::Version {
                found: 2,
                expected: 5,
                ..
            }
        ));
        assert_eq!(
            e.to_string(),
            "run/checkpoint has checkpoint format version 2, written by an older shearjam; this program reads version 5 only: finish the run with the shearjam that started it, or start it again"
        );
    }

    #[test]
    fn garbage_is_not_a_checkpoint() {
        let d = tmpdir();
        fs::write(d.path().join(FILE_NAME), b"step,strain\n0,0.0\n1,0.1\n").unwrap();
        let e = load::<State>(d.path(), KIND).unwrap_err();
        let CheckpointError::Unusable { newest, .. } = &e else {
            panic!("{e:?}");
        };
        assert!(newest.to_string().ends_with("is not a shearjam checkpoint"));
        assert!(matches!(
            decode::<State>(Path::new("x"), KIND, b"hello"),
            Err(CheckpointError::NotACheckpoint { .. })
        ));
        assert!(matches!(
            decode::<State>(Path::new("x"), KIND, b""),
            Err(CheckpointError::Truncated { .. })
        ));
    }

    #[test]
    fn payload_of_wrong_type_is_decode_error() {
        let b = encode(Path::new("x"), KIND, &(1u8, 2u8)).unwrap();
        let e = decode::<State>(Path::new("x"), KIND, &b).unwrap_err();
        assert!(matches!(e, CheckpointError::Decode { .. }), "{e:?}");
        // Decodes, but with bytes left over: also refused.
        let e = decode::<u8>(Path::new("x"), KIND, &b).unwrap_err();
        assert!(e.to_string().contains("left over"), "{e}");
    }

    #[test]
    fn falls_back_to_prev_and_says_why() {
        let d = tmpdir();
        save(d.path(), KIND, &state(1)).unwrap();
        save(d.path(), KIND, &state(2)).unwrap();
        let path = d.path().join(FILE_NAME);
        let mut b = fs::read(&path).unwrap();
        let mid = b.len() / 2;
        b[mid] ^= 0x10;
        fs::write(&path, &b).unwrap();
        let l: Loaded<State> = load(d.path(), KIND).unwrap();
        assert!(l.from_previous);
        assert_eq!(l.payload, state(1));
        let w = l.warning.unwrap();
        assert!(w.starts_with("WARNING: falling back"), "{w}");
        assert!(w.contains("CRC32") && w.contains("checkpoint.prev"), "{w}");
        assert!(!w.contains('\n'));
        // Interrupted between the two renames: only checkpoint.prev is there.
        fs::remove_file(&path).unwrap();
        let l: Loaded<State> = load(d.path(), KIND).unwrap();
        assert!(l.from_previous);
        assert!(l.warning.unwrap().contains("missing"));
        assert!(exists(d.path()));
    }

    #[test]
    fn both_bad_names_both() {
        let d = tmpdir();
        save(d.path(), "run/f32", &state(1)).unwrap();
        save(d.path(), KIND, &state(2)).unwrap();
        let path = d.path().join(FILE_NAME);
        let b = fs::read(&path).unwrap();
        fs::write(&path, &b[..b.len() - 1]).unwrap();
        let e = load::<State>(d.path(), KIND).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("no usable checkpoint in "), "{msg}");
        assert!(msg.contains("checkpoint is truncated"), "{msg}");
        assert!(
            msg.contains("checkpoint.prev was written by a run/f32 run"),
            "{msg}"
        );
        assert!(!msg.contains('\n'));
    }

    #[test]
    fn missing_is_missing() {
        let d = tmpdir();
        let e = load::<State>(d.path(), KIND).unwrap_err();
        assert!(matches!(e, CheckpointError::Missing { .. }));
        assert!(e.to_string().starts_with("no checkpoint in "));
    }

    #[test]
    fn stray_tmp_is_ignored_and_overwritten() {
        let d = tmpdir();
        save(d.path(), KIND, &state(1)).unwrap();
        // A kill in mid-write leaves a partial tmp file behind.
        let tmp = d.path().join(TMP_FILE_NAME);
        fs::write(&tmp, b"SHEARJAM-CHECKPOINT\n\x01\x00").unwrap();
        let l: Loaded<State> = load(d.path(), KIND).unwrap();
        assert_eq!(l.payload, state(1));
        assert!(!l.from_previous);
        // Alone, a tmp file is not something to resume from.
        let e = tmpdir();
        fs::write(e.path().join(TMP_FILE_NAME), b"junk").unwrap();
        assert!(!exists(e.path()));
        // The next save overwrites it and removes it.
        save(d.path(), KIND, &state(2)).unwrap();
        assert!(!tmp.exists());
        let l: Loaded<State> = load(d.path(), KIND).unwrap();
        assert_eq!(l.payload, state(2));
    }

    #[test]
    fn save_into_missing_dir_is_io_error_naming_it() {
        let d = tmpdir();
        let e = save(&d.path().join("nope"), KIND, &1u8).unwrap_err();
        assert!(matches!(e, CheckpointError::Io { .. }));
        assert!(e.to_string().contains("checkpoint.tmp"), "{e}");
    }
}
