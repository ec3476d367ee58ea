//! GSD trajectory files (HOOMD schema 1.4 on GSD file layer 2.1), written and read
//! without any external crate.
//!
//! This module owns shearjam's primary trajectory format: it writes and reads
//! [`Snapshot`]s (the interchange struct of `snapshot.rs`, re-exported here).
//! GSD was chosen because it carries what a sheared 2D packing needs natively: a 2D
//! box whose tilt `xy` is the dimensionless working strain, per-particle diameters,
//! type names and free-form per-frame `log/` scalars. It is append-only and survives
//! a kill in the middle of a frame, and HOOMD, `gsd` (C and pure Python), freud and
//! OVITO all read it. No Rust crate writes it, so the file layer is implemented here
//! from the `glotzerlab/gsd` specification and its C reader (`gsd.c` 5.0.1).
//!
//! # Geometry
//!
//! A [`Snapshot`] stores particles in reduced coordinates `(x, y)` with
//! `x ∈ [0, Lx)`, `y ∈ [0, Ly)`; the lab position is `(x + γ y, y)`. GSD boxes are
//! centred on the origin, so the file holds `configuration/box = [Lx, Ly, 0, γ, 0, 0]`
//! (f32; `Lz = 0` marks 2D) and positions
//! `((x' − Lx/2) + γ (y − Ly/2), y − Ly/2, 0)` (f32, or f64 with
//! [`GsdWriter::set_f64`]), where `x' = x` after an even number of remaps and
//! `x' = x − Lx/2` (wrapped) after an odd number: the frame is centred on the box
//! centre moving with the total strain, so that positions unwrapped with
//! `particles/image` are continuous across remaps (see [`FrameExtras`]).
//!
//! # File layer, in brief
//!
//! Little-endian throughout. A 256-byte header points at an index of 32-byte entries
//! (`frame, N, location, M, name id, type, flags`, sorted by frame then name id; the
//! first entry with `location == 0` ends the list) and at a name list (NUL-terminated
//! names back to back, allocated in 64-byte units, ending with an empty name).
//!
//! A frame is committed as: chunk bytes (and any grown name list or grown index) at
//! end of file, `sync_data`; then the header if a block moved, `sync_data`; then the
//! new index entries in place, `sync_data`. Whatever the kill point, a reader sees
//! either the old frames or the old frames plus the new one.
//!
//! Chunks that do not change (`particles/types`, `particles/typeid`,
//! `particles/diameter`) are written only in frame 0 (or again when they differ from
//! frame 0); readers fall back to frame 0 for chunks missing in a later frame when `N`
//! is unchanged (the HOOMD schema rule), and so does [`GsdReader`].
//!
//! # Rules for callers
//!
//! * Every frame must carry the same set of [`Snapshot::log`] names as frame 0
//!   ([`GsdWriter::write_frame`] refuses otherwise). `gsd.hoomd` 5.0.1 raises
//!   `KeyError` when it reads a frame lacking a `log/` chunk that frame 0 lacks too,
//!   and silently repeats frame 0's value for one that only frame 0 has. Log a NaN
//!   rather than leaving a quantity out.
//! * On restart, reopen with [`GsdWriter::open_append`] and cut back to the
//!   checkpoint with [`GsdWriter::truncate_frames`] or
//!   [`GsdWriter::truncate_to_step`] before appending.
//! * Positions are f32: a trajectory frame is for analysis and viewing. Bit-exact
//!   state belongs in the checkpoint (or the extended-XYZ `reduced` column).

pub use super::snapshot::{type_ids, validate_snapshot, Snapshot, TYPE_NAMES};
use shearjam_kernel::wrap_periodic;
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

mod chunks;
mod layer;
mod reader;
#[cfg(test)]
mod tests;
mod writer;

use chunks::*;
pub use chunks::{FrameArrays, FrameExtras};
use layer::*;
pub use reader::GsdReader;
pub use writer::{truncate_frames, GsdMark, GsdWriter};

/// GSD magic number (first 8 bytes of every GSD file).
pub const GSD_MAGIC: u64 = 0x65DF_65DF_65DF_65DF;
/// HOOMD schema version written (1.4).
pub const HOOMD_SCHEMA_VERSION: u32 = 0x0001_0004;
/// GSD file-layer version written (2.1).
pub const GSD_FILE_VERSION: u32 = 0x0002_0001;

const HEADER_SIZE: u64 = 256;
const ENTRY_SIZE: u64 = 32;
const NAME_UNIT: u64 = 64;
const INITIAL_INDEX_ENTRIES: u64 = 128;
const INITIAL_NAMELIST_BYTES: u64 = 1024;

/// Names of the log chunks this module fills from [`Snapshot`] fields.
const LOG_STRAIN_TOTAL: &str = "log/shear/strain_total";
const LOG_STRAIN_WORKING: &str = "log/shear/strain_working";
const LOG_TIME: &str = "log/time";

/// GSD chunk element types (`enum gsd_type`, numbered from 1).
mod ty {
    pub const U8: u8 = 1;
    pub const U16: u8 = 2;
    pub const U32: u8 = 3;
    pub const U64: u8 = 4;
    pub const I8: u8 = 5;
    pub const I16: u8 = 6;
    pub const I32: u8 = 7;
    pub const I64: u8 = 8;
    pub const F32: u8 = 9;
    pub const F64: u8 = 10;
    pub const CHAR: u8 = 11;

    /// Size in bytes of one element, `None` for an unknown code.
    pub fn size(code: u8) -> Option<u64> {
        match code {
            U8 | I8 | CHAR => Some(1),
            U16 | I16 => Some(2),
            U32 | I32 | F32 => Some(4),
            U64 | I64 | F64 => Some(8),
            _ => None,
        }
    }
}

/// Errors from reading or writing GSD files.
#[derive(Debug, thiserror::Error)]
pub enum GsdError {
    /// An operating-system I/O error.
    #[error("{}: I/O error: {source}", path.display())]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        source: io::Error,
    },
    /// The file does not start with a GSD header.
    #[error("{}: not a GSD file: {reason}", path.display())]
    NotGsd {
        /// File concerned.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// The file has a GSD header but its structure is inconsistent.
    #[error("{}: corrupt GSD file: {reason}", path.display())]
    Corrupt {
        /// File concerned.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// The file is a valid GSD file that this module cannot handle.
    #[error("{}: unsupported GSD file: {reason}", path.display())]
    Unsupported {
        /// File concerned.
        path: PathBuf,
        /// What is unsupported.
        reason: String,
    },
    /// A requested frame does not exist.
    #[error("{}: frame {frame} requested but the file has {frames} frame(s)", path.display())]
    FrameOutOfRange {
        /// File concerned.
        path: PathBuf,
        /// Frame asked for.
        frame: u64,
        /// Frames in the file.
        frames: u64,
    },
    /// A chunk is missing or has the wrong type, shape or value.
    #[error("{}: frame {frame}: chunk `{name}`: {reason}", path.display())]
    BadChunk {
        /// File concerned.
        path: PathBuf,
        /// Frame read.
        frame: u64,
        /// Chunk name.
        name: String,
        /// What was wrong.
        reason: String,
    },
    /// The snapshot given to the writer is inconsistent.
    #[error("invalid snapshot: {0}")]
    InvalidSnapshot(String),
    /// An earlier write failed part-way; the in-memory state may not match the file.
    #[error("{}: an earlier write failed; reopen the file with GsdWriter::open_append", path.display())]
    Poisoned {
        /// File concerned.
        path: PathBuf,
    },
}

/// Result alias for this module.
pub type Result<T> = std::result::Result<T, GsdError>;
