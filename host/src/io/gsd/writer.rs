//! The writer: frames appended so that a kill at any instant leaves the
//! old frames or the old frames and the new one, marks and truncation.

use super::*;

/// What [`GsdWriter::mark`] records of a file: enough to cut it back to
/// exactly that state ([`GsdWriter::restore`]); a run's checkpoint holds one.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GsdMark {
    /// File length in bytes.
    pub len: u64,
    /// The 256-byte header.
    pub header: Vec<u8>,
    /// Index entries in use.
    pub entries: u64,
    /// Bytes of the name list in use.
    pub names_used: u64,
    /// CRC32 of the frames' chunk data, in index order: a file of another
    /// run with the same layout is told apart by it.
    pub data_crc: u32,
}

/// The header a mark holds, checked against the mark's own numbers (the
/// index and name list inside its length, the counts inside them).
pub(super) fn mark_header(path: &Path, mark: &GsdMark) -> Result<Header> {
    let mut hb = [0u8; HEADER_SIZE as usize];
    let sane_len = mark.header.len() == hb.len();
    if sane_len {
        hb.copy_from_slice(&mark.header);
    }
    let (magic, header) = Header::from_bytes(&hb);
    let end =
        |count: u64, unit: u64, at: u64| count.checked_mul(unit).and_then(|b| b.checked_add(at));
    let sane = sane_len
        && magic == GSD_MAGIC
        && end(header.index_allocated, ENTRY_SIZE, header.index_location)
            .is_some_and(|e| e <= mark.len)
        && end(
            header.namelist_allocated,
            NAME_UNIT,
            header.namelist_location,
        )
        .is_some_and(|e| e <= mark.len)
        && mark.entries < header.index_allocated
        && mark.names_used < header.namelist_allocated * NAME_UNIT;
    if sane {
        Ok(header)
    } else {
        Err(GsdError::Corrupt {
            path: path.to_path_buf(),
            reason: "the checkpoint's record of this file is inconsistent".into(),
        })
    }
}

/// Appends frames to a GSD file, committing each frame before returning.
#[derive(Debug)]
pub struct GsdWriter {
    file: File,
    path: PathBuf,
    pub(super) header: Header,
    file_size: u64,
    names: Vec<String>,
    name_ids: HashMap<String, u16>,
    names_used: u64,
    entries: Vec<Entry>,
    frames: u64,
    frame0: Option<StaticChunks>,
    poisoned: bool,
    /// CRC32 of every committed chunk's data, in index order.
    data_crc: u32,
    /// Positions and velocities as f64 (else f32).
    f64: bool,
}

impl GsdWriter {
    /// Creates (or truncates) `path` as an empty HOOMD-schema GSD file whose header
    /// names `application` (cut to 63 bytes).
    pub fn create(path: impl AsRef<Path>, application: &str) -> Result<Self> {
        let path = path.as_ref();
        let mut file = crate::io::own_files::open(
            path,
            OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(true),
        )
        .map_err(io_err(path))?;
        let mut app = [0u8; 64];
        let mut cut = application.len().min(63);
        while !application.is_char_boundary(cut) {
            cut -= 1;
        }
        app[..cut].copy_from_slice(&application.as_bytes()[..cut]);
        let mut schema = [0u8; 64];
        schema[..5].copy_from_slice(b"hoomd");
        let header = Header {
            index_location: HEADER_SIZE,
            index_allocated: INITIAL_INDEX_ENTRIES,
            namelist_location: HEADER_SIZE + INITIAL_INDEX_ENTRIES * ENTRY_SIZE,
            namelist_allocated: INITIAL_NAMELIST_BYTES / NAME_UNIT,
            schema_version: HOOMD_SCHEMA_VERSION,
            gsd_version: GSD_FILE_VERSION,
            application: app,
            schema,
        };
        let mut bytes = header.to_bytes().to_vec();
        bytes.resize(
            (HEADER_SIZE + INITIAL_INDEX_ENTRIES * ENTRY_SIZE + INITIAL_NAMELIST_BYTES) as usize,
            0,
        );
        write_at(&mut file, path, 0, &bytes)?;
        file.sync_all().map_err(io_err(path))?;
        Ok(GsdWriter {
            file,
            path: path.to_path_buf(),
            header,
            file_size: bytes.len() as u64,
            names: Vec::new(),
            name_ids: HashMap::new(),
            names_used: 0,
            entries: Vec::new(),
            frames: 0,
            frame0: None,
            poisoned: false,
            data_crc: 0,
            f64: false,
        })
    }

    /// Opens an existing GSD file written by this module (or any HOOMD-schema GSD 2.x
    /// writer) to append frames after its last committed frame. Bytes after the last
    /// committed frame (for instance a frame cut short by a kill) are left unused.
    pub fn open_append(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mut file = crate::io::own_files::open(path, OpenOptions::new().read(true).write(true))
            .map_err(io_err(path))?;
        let layout = read_layout(&mut file, path)?;
        if layout.header.gsd_version >> 16 != 2 {
            return Err(GsdError::Unsupported {
                path: path.to_path_buf(),
                reason: "appending needs GSD file layer 2.x".into(),
            });
        }
        let schema = c_str(&layout.header.schema);
        if schema != "hoomd" {
            return Err(GsdError::Unsupported {
                path: path.to_path_buf(),
                reason: format!("schema is {schema:?}, not \"hoomd\""),
            });
        }
        let name_ids = layout
            .names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i as u16))
            .collect();
        let mut w = GsdWriter {
            file,
            path: path.to_path_buf(),
            header: layout.header,
            file_size: layout.file_size,
            names: layout.names,
            name_ids,
            names_used: layout.names_used,
            frames: frames_in(&layout.entries),
            entries: layout.entries,
            frame0: None,
            poisoned: false,
            data_crc: 0,
            f64: false,
        };
        w.frame0 = w.load_frame0()?;
        w.data_crc = w.crc_of_data()?;
        Ok(w)
    }

    /// CRC32 of the committed chunks' data, in index order, read from the file.
    fn crc_of_data(&mut self) -> Result<u32> {
        let mut crc = crc32fast::Hasher::new();
        for e in self.entries.clone() {
            let len = e.byte_len().unwrap_or(0);
            crc.update(&read_at(&mut self.file, &self.path, e.location, len)?);
        }
        Ok(crc.finalize())
    }

    /// Writes positions and velocities of later frames as f64 (`true`) or
    /// f32 (`false`, the default and the HOOMD schema's type).
    pub fn set_f64(&mut self, f64: bool) {
        self.f64 = f64;
    }

    /// Path of the file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of committed frames.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn chunk_bytes(&mut self, frame: u64, name: &str) -> Result<Option<Vec<u8>>> {
        let Some(&id) = self.name_ids.get(name) else {
            return Ok(None);
        };
        let Some(e) = self
            .entries
            .iter()
            .find(|e| e.frame == frame && e.id == id)
            .copied()
        else {
            return Ok(None);
        };
        let len = e.byte_len().unwrap_or(0);
        read_at(&mut self.file, &self.path, e.location, len).map(Some)
    }

    /// Reads back frame 0's static chunks so later frames can omit them.
    fn load_frame0(&mut self) -> Result<Option<StaticChunks>> {
        if self.frames == 0 {
            return Ok(None);
        }
        let n = match self.chunk_bytes(0, "particles/N")? {
            Some(b) if b.len() == 4 => le_u32(&b, 0),
            _ => 0,
        };
        let mut log_names: Vec<String> = self
            .entries
            .iter()
            .take_while(|e| e.frame == 0)
            .filter_map(|e| self.names.get(usize::from(e.id)))
            .filter(|n| n.starts_with("log/"))
            .cloned()
            .collect();
        log_names.sort();
        Ok(Some(StaticChunks {
            n,
            types: self.chunk_bytes(0, "particles/types")?,
            typeid: self.chunk_bytes(0, "particles/typeid")?,
            diameter: self.chunk_bytes(0, "particles/diameter")?,
            log_names,
        }))
    }

    fn build_chunks(
        &self,
        s: &Snapshot,
        extras: &FrameExtras<'_>,
    ) -> Result<(Vec<Chunk>, StaticChunks)> {
        let n = u32::try_from(s.x.len()).map_err(|_| {
            GsdError::InvalidSnapshot(format!("{} particles do not fit in u32", s.x.len()))
        })?;
        for (name, _) in &s.log {
            let full = format!("log/{name}");
            if [LOG_STRAIN_TOTAL, LOG_STRAIN_WORKING, LOG_TIME].contains(&full.as_str()) {
                return Err(GsdError::InvalidSnapshot(format!(
                    "log name {name:?} collides with a chunk filled from Snapshot fields"
                )));
            }
        }
        let mut chunks = vec![
            Chunk {
                name: "configuration/step".into(),
                ty: ty::U64,
                n: 1,
                m: 1,
                data: s.step.to_le_bytes().to_vec(),
            },
            Chunk {
                name: "configuration/dimensions".into(),
                ty: ty::U8,
                n: 1,
                m: 1,
                data: vec![2],
            },
            Chunk {
                name: "configuration/box".into(),
                ty: ty::F32,
                n: 6,
                m: 1,
                data: f32_bytes([s.lx as f32, s.ly as f32, 0.0, s.gamma as f32, 0.0, 0.0]),
            },
            Chunk {
                name: "particles/N".into(),
                ty: ty::U32,
                n: 1,
                m: 1,
                data: n.to_le_bytes().to_vec(),
            },
        ];
        let (half, boxes) = frame_shift(s);
        if n > 0 {
            let data = if self.f64 {
                s.x.iter()
                    .zip(&s.y)
                    .flat_map(|(&x, &y)| centred_position(s, x, y, half))
                    .flat_map(f64::to_le_bytes)
                    .collect()
            } else {
                f32_bytes(
                    s.x.iter()
                        .zip(&s.y)
                        .flat_map(|(&x, &y)| centred_position_f32(s, x, y, half)),
                )
            };
            chunks.push(Chunk {
                name: "particles/position".into(),
                ty: if self.f64 { ty::F64 } else { ty::F32 },
                n: u64::from(n),
                m: 3,
                data,
            });
            if let Some(v) = extras.velocity {
                if v.len() != s.x.len() {
                    return Err(GsdError::InvalidSnapshot(format!(
                        "{} velocities for {} particles",
                        v.len(),
                        s.x.len()
                    )));
                }
                if v.iter().flatten().any(|c| !c.is_finite()) {
                    return Err(GsdError::InvalidSnapshot("a velocity is not finite".into()));
                }
                let rows = v.iter().map(|&[a, b]| [a, b, 0.0]);
                let data = if self.f64 {
                    rows.flatten().flat_map(f64::to_le_bytes).collect()
                } else {
                    f32_bytes(rows.flatten().map(|c| c as f32))
                };
                chunks.push(Chunk {
                    name: "particles/velocity".into(),
                    ty: if self.f64 { ty::F64 } else { ty::F32 },
                    n: u64::from(n),
                    m: 3,
                    data,
                });
            }
            if let Some(img) = extras.image {
                if img.len() != s.x.len() {
                    return Err(GsdError::InvalidSnapshot(format!(
                        "{} image counts for {} particles",
                        img.len(),
                        s.x.len()
                    )));
                }
                // Reduced images to the file's frame: x_u - (remaps Lx/2)
                // = frame x + (image_x - wrap - boxes) Lx.
                let data =
                    s.x.iter()
                        .zip(img)
                        .flat_map(|(&x, &[ix, iy])| {
                            let (_, w) = frame_x(s.lx, x, half);
                            let gx = i64::from(ix) - i64::from(w) - boxes;
                            let gx = gx.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
                            [gx, iy, 0]
                        })
                        .flat_map(i32::to_le_bytes)
                        .collect();
                chunks.push(Chunk {
                    name: "particles/image".into(),
                    ty: ty::I32,
                    n: u64::from(n),
                    m: 3,
                    data,
                });
            }
        }
        let now = StaticChunks {
            n,
            types: Some(types_chunk().data),
            typeid: Some(
                type_ids(&s.radius)
                    .into_iter()
                    .flat_map(u32::to_le_bytes)
                    .collect(),
            ),
            diameter: Some(f32_bytes(s.radius.iter().map(|&r| (2.0 * r) as f32))),
            log_names: {
                let mut v: Vec<String> = [LOG_STRAIN_TOTAL, LOG_STRAIN_WORKING, LOG_TIME]
                    .iter()
                    .map(|n| n.to_string())
                    .chain(s.log.iter().map(|(n, _)| format!("log/{n}")))
                    .collect();
                v.sort();
                v
            },
        };
        let f0 = self.frame0.as_ref();
        if let Some(f) = f0 {
            if f.log_names != now.log_names {
                let strip = |v: &[String]| {
                    v.iter()
                        .map(|n| n.trim_start_matches("log/"))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                return Err(GsdError::InvalidSnapshot(format!(
                    "log names must be the same in every frame (gsd.hoomd raises KeyError \
                     on a log chunk absent from frame 0): frame 0 has [{}], this frame has [{}]",
                    strip(&f.log_names),
                    strip(&now.log_names)
                )));
            }
        }
        let same_n = f0.is_some_and(|f| f.n == n);
        let changed = |pick: fn(&StaticChunks) -> &Option<Vec<u8>>| match f0 {
            Some(f) if same_n => pick(f) != pick(&now),
            _ => true,
        };
        if changed(|c| &c.types) {
            chunks.push(types_chunk());
        }
        if n > 0 {
            if changed(|c| &c.typeid) {
                chunks.push(Chunk {
                    name: "particles/typeid".into(),
                    ty: ty::U32,
                    n: u64::from(n),
                    m: 1,
                    data: now.typeid.clone().unwrap_or_default(),
                });
            }
            if changed(|c| &c.diameter) {
                chunks.push(Chunk {
                    name: "particles/diameter".into(),
                    ty: ty::F32,
                    n: u64::from(n),
                    m: 1,
                    data: now.diameter.clone().unwrap_or_default(),
                });
            }
        }
        chunks.push(scalar_f64(LOG_STRAIN_TOTAL, s.strain));
        chunks.push(scalar_f64(LOG_STRAIN_WORKING, s.gamma));
        chunks.push(scalar_f64(LOG_TIME, s.time));
        for (name, v) in &s.log {
            chunks.push(scalar_f64(&format!("log/{name}"), *v));
        }
        Ok((chunks, now))
    }

    /// Appends `s` as a new frame and commits it (data, name list, header, index,
    /// each made durable with `sync_data` before the next step).
    ///
    /// Log names in `s.log` are written as `log/<name>`; `shear/strain_total`,
    /// `shear/strain_working` and `time` are reserved for the snapshot's own fields.
    pub fn write_frame(&mut self, s: &Snapshot) -> Result<()> {
        self.write_frame_with(s, &FrameExtras::default())
    }

    /// [`Self::write_frame`] with `particles/velocity` and `particles/image`
    /// from `extras` (each of the snapshot's length, or refused).
    pub fn write_frame_with(&mut self, s: &Snapshot, extras: &FrameExtras<'_>) -> Result<()> {
        if self.poisoned {
            return Err(GsdError::Poisoned {
                path: self.path.clone(),
            });
        }
        validate_snapshot(s).map_err(GsdError::InvalidSnapshot)?;
        let (chunks, now) = self.build_chunks(s, extras)?;
        self.poisoned = true; // cleared once the commit succeeds
        self.commit(chunks)?;
        if self.frames == 0 {
            self.frame0 = Some(now);
        }
        self.frames += 1;
        self.poisoned = false;
        Ok(())
    }

    fn commit(&mut self, chunks: Vec<Chunk>) -> Result<()> {
        let frame = self.frames;
        // Name ids, adding new names.
        let mut new_names: Vec<String> = Vec::new();
        let mut ids = Vec::with_capacity(chunks.len());
        for c in &chunks {
            let id = match self.name_ids.get(&c.name) {
                Some(&id) => id,
                None => {
                    let next = self.names.len() + new_names.len();
                    let id = u16::try_from(next)
                        .ok()
                        .filter(|&i| i < u16::MAX)
                        .ok_or_else(|| GsdError::InvalidSnapshot("GSD name list is full".into()))?;
                    new_names.push(c.name.clone());
                    id
                }
            };
            ids.push(id);
        }

        // Chunk data at EOF.
        let mut tail: Vec<u8> = Vec::new();
        let mut new_entries = Vec::with_capacity(chunks.len());
        for (c, &id) in chunks.iter().zip(&ids) {
            new_entries.push(Entry {
                frame,
                n: c.n,
                location: self.file_size + tail.len() as u64,
                m: c.m,
                id,
                ty: c.ty,
                flags: 0,
            });
            tail.extend_from_slice(&c.data);
        }
        new_entries.sort_by_key(|e| e.id);
        let mut crc = crc32fast::Hasher::new_with_initial(self.data_crc);
        for e in &new_entries {
            if let Some((c, _)) = chunks.iter().zip(&ids).find(|(_, &id)| id == e.id) {
                crc.update(&c.data);
            }
        }
        let data_crc = crc.finalize();

        let mut header = self.header.clone();
        let mut header_dirty = false;

        // Name list: in place if it fits (keeping a final empty name), else a larger copy at EOF.
        let new_name_bytes: Vec<u8> = new_names
            .iter()
            .flat_map(|n| n.bytes().chain(std::iter::once(0)))
            .collect();
        let names_used = self.names_used + new_name_bytes.len() as u64;
        let mut names_in_place = None;
        if !new_name_bytes.is_empty() {
            let allocated = header.namelist_allocated * NAME_UNIT;
            if names_used < allocated {
                names_in_place = Some((header.namelist_location + self.names_used, new_name_bytes));
            } else {
                let mut bytes = allocated.max(NAME_UNIT) * 2;
                while bytes <= names_used {
                    bytes *= 2;
                }
                let mut block: Vec<u8> = self
                    .names
                    .iter()
                    .chain(&new_names)
                    .flat_map(|n| n.bytes().chain(std::iter::once(0)))
                    .collect();
                block.resize(bytes as usize, 0);
                header.namelist_location = self.file_size + tail.len() as u64;
                header.namelist_allocated = bytes / NAME_UNIT;
                header_dirty = true;
                tail.extend(block);
            }
        }

        // Index: in place if it fits (keeping a final zero entry), else a larger copy at EOF.
        let needed = (self.entries.len() + new_entries.len()) as u64;
        let mut index_in_place = None;
        let new_entry_bytes: Vec<u8> = new_entries.iter().flat_map(|e| e.to_bytes()).collect();
        if needed < header.index_allocated {
            index_in_place = Some((
                header.index_location + self.entries.len() as u64 * ENTRY_SIZE,
                new_entry_bytes,
            ));
        } else {
            let mut alloc = header.index_allocated.max(1) * 2;
            while alloc <= needed {
                alloc *= 2;
            }
            let mut block: Vec<u8> = self.entries.iter().flat_map(|e| e.to_bytes()).collect();
            block.extend(new_entry_bytes);
            block.resize((alloc * ENTRY_SIZE) as usize, 0);
            header.index_location = self.file_size + tail.len() as u64;
            header.index_allocated = alloc;
            header_dirty = true;
            tail.extend(block);
        }

        let path = self.path.clone();
        write_at(&mut self.file, &path, self.file_size, &tail)?;
        if let Some((loc, bytes)) = &names_in_place {
            write_at(&mut self.file, &path, *loc, bytes)?;
        }
        self.file.sync_data().map_err(io_err(&path))?;
        if header_dirty {
            write_at(&mut self.file, &path, 0, &header.to_bytes())?;
            self.file.sync_data().map_err(io_err(&path))?;
        }
        if let Some((loc, bytes)) = &index_in_place {
            write_at(&mut self.file, &path, *loc, bytes)?;
            self.file.sync_data().map_err(io_err(&path))?;
        }

        // Committed: update the in-memory mirror.
        self.file_size += tail.len() as u64;
        self.header = header;
        for (k, n) in new_names.iter().enumerate() {
            self.name_ids
                .insert(n.clone(), (self.names.len() + k) as u16);
        }
        self.names.extend(new_names);
        self.names_used = names_used;
        self.entries.extend(new_entries);
        self.data_crc = data_crc;
        Ok(())
    }

    /// Where the file stands now: its length and the parts of it that later
    /// frames rewrite in place (the header, the index and name-list fill).
    /// [`GsdWriter::restore`] makes the file exactly this again.
    pub fn mark(&self) -> GsdMark {
        GsdMark {
            len: self.file_size,
            header: self.header.to_bytes().to_vec(),
            entries: self.entries.len() as u64,
            names_used: self.names_used,
            data_crc: self.data_crc,
        }
    }

    /// Checks, without changing it, that `path` can be cut back to `mark`:
    /// it is at least as long, and the frames the mark counts are there with
    /// the data the mark's CRC32 says (so it is the file of the run that
    /// took the mark, not another run's).
    pub fn verify(path: impl AsRef<Path>, mark: &GsdMark) -> Result<()> {
        let path = path.as_ref();
        let corrupt = |reason: String| GsdError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let header = mark_header(path, mark)?;
        let mut file = File::open(path).map_err(io_err(path))?;
        let len = file.metadata().map_err(io_err(path))?.len();
        if len < mark.len {
            return Err(corrupt(format!(
                "{len} bytes, shorter than the {} of the checkpoint (cut or replaced)",
                mark.len
            )));
        }
        let raw = read_at(
            &mut file,
            path,
            header.index_location,
            mark.entries * ENTRY_SIZE,
        )?;
        let mut crc = crc32fast::Hasher::new();
        for raw in raw.chunks_exact(ENTRY_SIZE as usize) {
            let e = Entry::from_bytes(raw);
            let n = e
                .byte_len()
                .filter(|&n| e.location >= HEADER_SIZE && fits(e.location, n, mark.len));
            let Some(n) = n else {
                return Err(corrupt("an index entry the checkpoint counts lies outside it (the file belongs to another run)".into()));
            };
            crc.update(&read_at(&mut file, path, e.location, n)?);
        }
        let got = crc.finalize();
        if got != mark.data_crc {
            return Err(corrupt(format!(
                "its frames are not the ones this run's checkpoint recorded (CRC32 {got:08x}, checkpoint {:08x}): the file belongs to another run",
                mark.data_crc
            )));
        }
        Ok(())
    }

    /// Cuts `path` back to `mark` byte for byte and opens it to append: the
    /// file is then exactly what it was when the mark was taken, so the frames
    /// appended after it make the same file as an uninterrupted writer's.
    /// Refuses (and leaves alone) a file that [`GsdWriter::verify`] refuses.
    pub fn restore(path: impl AsRef<Path>, mark: &GsdMark) -> Result<Self> {
        let path = path.as_ref();
        Self::verify(path, mark)?;
        let header = mark_header(path, mark)?;
        let mut file = crate::io::own_files::open(path, OpenOptions::new().read(true).write(true))
            .map_err(io_err(path))?;
        file.set_len(mark.len).map_err(io_err(path))?;
        write_at(&mut file, path, 0, &mark.header)?;
        let index_fill = header.index_location + mark.entries * ENTRY_SIZE;
        let zeros = vec![0u8; ((header.index_allocated - mark.entries) * ENTRY_SIZE) as usize];
        write_at(&mut file, path, index_fill, &zeros)?;
        let names_fill = header.namelist_location + mark.names_used;
        let zeros = vec![0u8; (header.namelist_allocated * NAME_UNIT - mark.names_used) as usize];
        write_at(&mut file, path, names_fill, &zeros)?;
        file.sync_data().map_err(io_err(path))?;
        drop(file);
        let w = Self::open_append(path)?;
        if w.entries.len() as u64 != mark.entries
            || w.names_used != mark.names_used
            || w.data_crc != mark.data_crc
        {
            return Err(GsdError::Corrupt {
                path: path.to_path_buf(),
                reason: format!(
                    "cut back to the checkpoint it has {} index entries and {} name bytes, the checkpoint says {} and {}",
                    w.entries.len(),
                    w.names_used,
                    mark.entries,
                    mark.names_used
                ),
            });
        }
        Ok(w)
    }

    /// Drops every frame with index `>= keep`, so the trajectory matches a checkpoint
    /// taken after frame `keep - 1`. Atomic: the kept entries are copied to a fresh
    /// index block at end of file and the header is then repointed. Chunk bytes of the
    /// dropped frames stay in the file, unused. Keeping at least [`frames`](Self::frames)
    /// frames does nothing.
    pub fn truncate_frames(&mut self, keep: u64) -> Result<()> {
        if self.poisoned {
            return Err(GsdError::Poisoned {
                path: self.path.clone(),
            });
        }
        if keep >= self.frames {
            return Ok(());
        }
        let kept = self
            .entries
            .iter()
            .position(|e| e.frame >= keep)
            .unwrap_or(self.entries.len());
        let mut block: Vec<u8> = self.entries[..kept]
            .iter()
            .flat_map(|e| e.to_bytes())
            .collect();
        block.resize((self.header.index_allocated * ENTRY_SIZE) as usize, 0);
        let mut header = self.header.clone();
        header.index_location = self.file_size;
        let path = self.path.clone();
        self.poisoned = true;
        write_at(&mut self.file, &path, self.file_size, &block)?;
        self.file.sync_data().map_err(io_err(&path))?;
        write_at(&mut self.file, &path, 0, &header.to_bytes())?;
        self.file.sync_data().map_err(io_err(&path))?;
        self.header = header;
        self.file_size += block.len() as u64;
        self.entries.truncate(kept);
        self.data_crc = self.crc_of_data()?;
        self.frames = keep;
        if keep == 0 {
            self.frame0 = None;
        }
        self.poisoned = false;
        Ok(())
    }

    /// Drops every frame whose `configuration/step` is greater than `step` (and all
    /// frames after the first such frame). Returns the number of frames kept.
    pub fn truncate_to_step(&mut self, step: u64) -> Result<u64> {
        let mut keep = 0;
        while keep < self.frames {
            let s = match self.chunk_bytes(keep, "configuration/step")? {
                Some(b) if b.len() == 8 => le_u64(&b, 0),
                _ => 0,
            };
            if s > step {
                break;
            }
            keep += 1;
        }
        self.truncate_frames(keep)?;
        Ok(keep)
    }
}

/// Opens `path` and drops all frames with index `>= keep` (see
/// [`GsdWriter::truncate_frames`]).
pub fn truncate_frames(path: impl AsRef<Path>, keep: u64) -> Result<()> {
    GsdWriter::open_append(path)?.truncate_frames(keep)
}
