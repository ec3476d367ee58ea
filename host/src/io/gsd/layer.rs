//! The raw file layer: the header, the index entries and the name list,
//! read and written at their offsets.

use super::*;

pub(super) fn le_u64(b: &[u8], off: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[off..off + 8]);
    u64::from_le_bytes(a)
}

pub(super) fn le_u32(b: &[u8], off: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[off..off + 4]);
    u32::from_le_bytes(a)
}

pub(super) fn le_u16(b: &[u8], off: usize) -> u16 {
    u16::from_le_bytes([b[off], b[off + 1]])
}

/// The 256-byte file header (magic implied).
#[derive(Clone, Debug)]
pub(super) struct Header {
    pub(super) index_location: u64,
    pub(super) index_allocated: u64,
    pub(super) namelist_location: u64,
    /// In 64-byte units.
    pub(super) namelist_allocated: u64,
    pub(super) schema_version: u32,
    pub(super) gsd_version: u32,
    pub(super) application: [u8; 64],
    pub(super) schema: [u8; 64],
}

impl Header {
    pub(super) fn to_bytes(&self) -> [u8; HEADER_SIZE as usize] {
        let mut b = [0u8; HEADER_SIZE as usize];
        b[0..8].copy_from_slice(&GSD_MAGIC.to_le_bytes());
        b[8..16].copy_from_slice(&self.index_location.to_le_bytes());
        b[16..24].copy_from_slice(&self.index_allocated.to_le_bytes());
        b[24..32].copy_from_slice(&self.namelist_location.to_le_bytes());
        b[32..40].copy_from_slice(&self.namelist_allocated.to_le_bytes());
        b[40..44].copy_from_slice(&self.schema_version.to_le_bytes());
        b[44..48].copy_from_slice(&self.gsd_version.to_le_bytes());
        b[48..112].copy_from_slice(&self.application);
        b[112..176].copy_from_slice(&self.schema);
        b
    }

    pub(super) fn from_bytes(b: &[u8; HEADER_SIZE as usize]) -> (u64, Header) {
        let mut application = [0u8; 64];
        application.copy_from_slice(&b[48..112]);
        let mut schema = [0u8; 64];
        schema.copy_from_slice(&b[112..176]);
        (
            le_u64(b, 0),
            Header {
                index_location: le_u64(b, 8),
                index_allocated: le_u64(b, 16),
                namelist_location: le_u64(b, 24),
                namelist_allocated: le_u64(b, 32),
                schema_version: le_u32(b, 40),
                gsd_version: le_u32(b, 44),
                application,
                schema,
            },
        )
    }
}

/// Text of a fixed NUL-padded header field.
pub(super) fn c_str(field: &[u8]) -> String {
    let end = field.iter().position(|&c| c == 0).unwrap_or(field.len());
    String::from_utf8_lossy(&field[..end]).into_owned()
}

/// One 32-byte index entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Entry {
    pub(super) frame: u64,
    pub(super) n: u64,
    pub(super) location: u64,
    pub(super) m: u32,
    pub(super) id: u16,
    pub(super) ty: u8,
    pub(super) flags: u8,
}

impl Entry {
    pub(super) fn to_bytes(self) -> [u8; ENTRY_SIZE as usize] {
        let mut b = [0u8; ENTRY_SIZE as usize];
        b[0..8].copy_from_slice(&self.frame.to_le_bytes());
        b[8..16].copy_from_slice(&self.n.to_le_bytes());
        b[16..24].copy_from_slice(&self.location.to_le_bytes());
        b[24..28].copy_from_slice(&self.m.to_le_bytes());
        b[28..30].copy_from_slice(&self.id.to_le_bytes());
        b[30] = self.ty;
        b[31] = self.flags;
        b
    }

    pub(super) fn from_bytes(b: &[u8]) -> Entry {
        Entry {
            frame: le_u64(b, 0),
            n: le_u64(b, 8),
            location: le_u64(b, 16),
            m: le_u32(b, 24),
            id: le_u16(b, 28),
            ty: b[30],
            flags: b[31],
        }
    }

    /// Byte size of the chunk, `None` on an unknown type or overflow.
    pub(super) fn byte_len(&self) -> Option<u64> {
        self.n
            .checked_mul(u64::from(self.m))?
            .checked_mul(ty::size(self.ty)?)
    }
}

/// Everything needed to locate chunks: header, names and committed index entries.
pub(super) struct Layout {
    pub(super) header: Header,
    pub(super) file_size: u64,
    pub(super) names: Vec<String>,
    /// Bytes of the name list in use (names and their NULs, without the final empty name).
    pub(super) names_used: u64,
    pub(super) entries: Vec<Entry>,
}

pub(super) fn io_err(path: &Path) -> impl Fn(io::Error) -> GsdError + '_ {
    move |source| GsdError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(super) fn read_at<F: Read + Seek>(
    file: &mut F,
    path: &Path,
    offset: u64,
    len: u64,
) -> Result<Vec<u8>> {
    let len = usize::try_from(len).map_err(|_| GsdError::Corrupt {
        path: path.to_path_buf(),
        reason: format!("block of {len} bytes does not fit in memory"),
    })?;
    let mut buf = vec![0u8; len];
    file.seek(SeekFrom::Start(offset)).map_err(io_err(path))?;
    file.read_exact(&mut buf).map_err(io_err(path))?;
    Ok(buf)
}

pub(super) fn write_at(file: &mut File, path: &Path, offset: u64, bytes: &[u8]) -> Result<()> {
    file.seek(SeekFrom::Start(offset)).map_err(io_err(path))?;
    file.write_all(bytes).map_err(io_err(path))
}

/// `location + len` inside a file of `file_size` bytes, with overflow checks.
pub(super) fn fits(location: u64, len: u64, file_size: u64) -> bool {
    location
        .checked_add(len)
        .is_some_and(|end| end <= file_size)
}

/// Reads and validates header, name list and index, bounds-checking every offset
/// against the file size (the checks of `gsd.c`, plus sort order).
pub(super) fn read_layout<F: Read + Seek>(file: &mut F, path: &Path) -> Result<Layout> {
    let corrupt = |reason: String| GsdError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    let file_size = file.seek(SeekFrom::End(0)).map_err(io_err(path))?;
    if file_size < HEADER_SIZE {
        return Err(GsdError::NotGsd {
            path: path.to_path_buf(),
            reason: format!("file is {file_size} bytes, shorter than the 256-byte header"),
        });
    }
    let raw = read_at(file, path, 0, HEADER_SIZE)?;
    let mut hb = [0u8; HEADER_SIZE as usize];
    hb.copy_from_slice(&raw);
    let (magic, header) = Header::from_bytes(&hb);
    if magic != GSD_MAGIC {
        return Err(GsdError::NotGsd {
            path: path.to_path_buf(),
            reason: format!("bad magic number {magic:#018x}"),
        });
    }
    let major = header.gsd_version >> 16;
    if !(1..=2).contains(&major) {
        return Err(GsdError::Unsupported {
            path: path.to_path_buf(),
            reason: format!(
                "GSD file layer version {}.{} (supported: 1.x, 2.x)",
                major,
                header.gsd_version & 0xffff
            ),
        });
    }

    // Name list.
    let nl_bytes = header
        .namelist_allocated
        .checked_mul(NAME_UNIT)
        .filter(|&b| b > 0 && fits(header.namelist_location, b, file_size))
        .ok_or_else(|| {
            corrupt(format!(
                "name list ({} x 64 bytes at offset {}) lies outside the {file_size}-byte file",
                header.namelist_allocated, header.namelist_location
            ))
        })?;
    let nl = read_at(file, path, header.namelist_location, nl_bytes)?;
    if nl.last() != Some(&0) {
        return Err(corrupt("name list does not end with NUL".into()));
    }
    let mut names = Vec::new();
    let mut pos = 0usize;
    while pos < nl.len() && nl[pos] != 0 {
        let len = nl[pos..]
            .iter()
            .position(|&c| c == 0)
            .unwrap_or(nl.len() - pos);
        names.push(String::from_utf8_lossy(&nl[pos..pos + len]).into_owned());
        pos += if major < 2 {
            NAME_UNIT as usize
        } else {
            len + 1
        };
    }
    if names.len() >= usize::from(u16::MAX) {
        return Err(corrupt(format!(
            "{} names, more than ids allow",
            names.len()
        )));
    }

    // Index.
    let idx_bytes = header
        .index_allocated
        .checked_mul(ENTRY_SIZE)
        .filter(|&b| b > 0 && fits(header.index_location, b, file_size))
        .ok_or_else(|| {
            corrupt(format!(
                "index ({} x 32 bytes at offset {}) lies outside the {file_size}-byte file",
                header.index_allocated, header.index_location
            ))
        })?;
    let idx = read_at(file, path, header.index_location, idx_bytes)?;
    let mut entries: Vec<Entry> = Vec::new();
    for (k, raw) in idx.chunks_exact(ENTRY_SIZE as usize).enumerate() {
        let e = Entry::from_bytes(raw);
        if e.location == 0 {
            break;
        }
        let bad = |why: &str| corrupt(format!("index entry {k}: {why}"));
        let len = e
            .byte_len()
            .ok_or_else(|| bad("unknown type or size overflow"))?;
        if e.location < HEADER_SIZE || !fits(e.location, len, file_size) {
            return Err(bad("data lies outside the file"));
        }
        if e.frame >= header.index_allocated {
            return Err(bad("frame number larger than the index"));
        }
        if usize::from(e.id) >= names.len() {
            return Err(bad("name id not in the name list"));
        }
        if e.flags != 0 {
            return Err(bad("non-zero flags"));
        }
        if let Some(prev) = entries.last() {
            if e.frame < prev.frame {
                return Err(bad("frames are not sorted"));
            }
            if e.frame == prev.frame && e.id == prev.id {
                return Err(bad("duplicate chunk in one frame"));
            }
        }
        entries.push(e);
    }
    Ok(Layout {
        header,
        file_size,
        names,
        names_used: pos as u64,
        entries,
    })
}

pub(super) fn frames_in(entries: &[Entry]) -> u64 {
    entries.last().map_or(0, |e| e.frame + 1)
}
