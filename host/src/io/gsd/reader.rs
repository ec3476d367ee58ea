//! The reader: random access to the frames of a HOOMD-schema GSD file.

use super::*;

/// Random-access reader of HOOMD-schema GSD files.
#[derive(Debug)]
pub struct GsdReader {
    file: Box<dyn ReadSeek>,
    path: PathBuf,
    application: String,
    schema: String,
    names: Vec<String>,
    name_ids: HashMap<String, u16>,
    chunks: HashMap<(u64, u16), Entry>,
    frames: u64,
}

/// What a [`GsdReader`] reads from: a file, or bytes in memory.
pub(super) trait ReadSeek: Read + Seek + Send + std::fmt::Debug {}
impl<T: Read + Seek + Send + std::fmt::Debug> ReadSeek for T {}

/// Decoded numeric chunk data.
pub(super) enum Values {
    Float(Vec<f64>),
    Int(Vec<i128>),
}

impl GsdReader {
    /// Opens and validates `path`. Fails with [`GsdError::NotGsd`] on a file that is not
    /// GSD and [`GsdError::Corrupt`] on an inconsistent one; never panics.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        // A FIFO or a device would block or never end: only a regular file.
        crate::io::bounded::check_regular(path, u64::MAX).map_err(io_err(path))?;
        let file = File::open(path).map_err(io_err(path))?;
        Self::from_source(Box::new(file), path)
    }

    /// [`GsdReader::open`] on a file image held in memory; `name` stands for
    /// its path in messages (the fuzz target of the reader uses this).
    pub fn from_bytes(bytes: Vec<u8>, name: impl AsRef<Path>) -> Result<Self> {
        Self::from_source(Box::new(io::Cursor::new(bytes)), name.as_ref())
    }

    fn from_source(mut file: Box<dyn ReadSeek>, path: &Path) -> Result<Self> {
        let layout = read_layout(&mut file, path)?;
        let name_ids = layout
            .names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i as u16))
            .collect();
        let chunks = layout
            .entries
            .iter()
            .map(|e| ((e.frame, e.id), *e))
            .collect();
        Ok(GsdReader {
            file,
            path: path.to_path_buf(),
            application: c_str(&layout.header.application),
            schema: c_str(&layout.header.schema),
            frames: frames_in(&layout.entries),
            names: layout.names,
            name_ids,
            chunks,
        })
    }

    /// Number of frames in the file.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Application string from the header.
    pub fn application(&self) -> &str {
        &self.application
    }

    /// Schema name from the header (`"hoomd"` for files this module writes).
    pub fn schema(&self) -> &str {
        &self.schema
    }

    /// All chunk names in the file's name list, in id order.
    pub fn chunk_names(&self) -> &[String] {
        &self.names
    }

    pub(super) fn entry(&self, frame: u64, name: &str) -> Option<Entry> {
        let id = self.name_ids.get(name)?;
        self.chunks.get(&(frame, *id)).copied()
    }

    fn bad(&self, frame: u64, name: &str, reason: impl Into<String>) -> GsdError {
        GsdError::BadChunk {
            path: self.path.clone(),
            frame,
            name: name.to_string(),
            reason: reason.into(),
        }
    }

    /// Reads a numeric chunk as `(N, M, values)`.
    fn values(&mut self, frame: u64, name: &str, e: Entry) -> Result<(u64, u32, Values)> {
        let len = e.byte_len().unwrap_or(0);
        let b = read_at(&mut self.file, &self.path, e.location, len)?;
        let vals = match e.ty {
            ty::F32 => Values::Float(
                b.chunks_exact(4)
                    .map(|c| f64::from(f32::from_bits(le_u32(c, 0))))
                    .collect(),
            ),
            ty::F64 => Values::Float(
                b.chunks_exact(8)
                    .map(|c| f64::from_bits(le_u64(c, 0)))
                    .collect(),
            ),
            ty::U8 => Values::Int(b.iter().map(|&v| i128::from(v)).collect()),
            ty::I8 => Values::Int(b.iter().map(|&v| i128::from(v as i8)).collect()),
            ty::U16 | ty::I16 => Values::Int(
                b.chunks_exact(2)
                    .map(|c| {
                        let u = le_u16(c, 0);
                        if e.ty == ty::I16 {
                            i128::from(u as i16)
                        } else {
                            i128::from(u)
                        }
                    })
                    .collect(),
            ),
            ty::U32 | ty::I32 => Values::Int(
                b.chunks_exact(4)
                    .map(|c| {
                        let u = le_u32(c, 0);
                        if e.ty == ty::I32 {
                            i128::from(u as i32)
                        } else {
                            i128::from(u)
                        }
                    })
                    .collect(),
            ),
            ty::U64 | ty::I64 => Values::Int(
                b.chunks_exact(8)
                    .map(|c| {
                        let u = le_u64(c, 0);
                        if e.ty == ty::I64 {
                            i128::from(u as i64)
                        } else {
                            i128::from(u)
                        }
                    })
                    .collect(),
            ),
            _ => return Err(self.bad(frame, name, format!("non-numeric type code {}", e.ty))),
        };
        Ok((e.n, e.m, vals))
    }

    /// Floating-point chunk of shape `n x m` (any numeric type), `None` if absent.
    fn floats(
        &mut self,
        frame: u64,
        name: &str,
        e: Option<Entry>,
        shape: (u64, u32),
    ) -> Result<Option<Vec<f64>>> {
        let Some(e) = e else { return Ok(None) };
        let (n, m, v) = self.values(frame, name, e)?;
        if (n, m) != shape {
            return Err(self.bad(
                frame,
                name,
                format!("shape {n} x {m}, expected {} x {}", shape.0, shape.1),
            ));
        }
        Ok(Some(match v {
            Values::Float(f) => f,
            Values::Int(i) => i.into_iter().map(|v| v as f64).collect(),
        }))
    }

    /// Scalar unsigned integer chunk, `None` if absent.
    fn uint(&mut self, frame: u64, name: &str, e: Option<Entry>) -> Result<Option<u64>> {
        let Some(e) = e else { return Ok(None) };
        match self.values(frame, name, e)? {
            (1, 1, Values::Int(v)) => match v.first().map(|&v| u64::try_from(v)) {
                Some(Ok(v)) => Ok(Some(v)),
                _ => Err(self.bad(frame, name, "negative value")),
            },
            _ => Err(self.bad(frame, name, "expected one unsigned integer")),
        }
    }

    /// Chunk `name` in `frame`, else in frame 0 when `fallback` (the schema rule).
    fn find(&self, frame: u64, name: &str, fallback: bool) -> Option<Entry> {
        self.entry(frame, name)
            .or_else(|| if fallback { self.entry(0, name) } else { None })
    }

    /// The `configuration/step` of `frame` (0 if absent).
    pub fn step(&mut self, frame: u64) -> Result<u64> {
        self.check_frame(frame)?;
        let name = "configuration/step";
        let e = self.find(frame, name, true);
        Ok(self.uint(frame, name, e)?.unwrap_or(0))
    }

    fn check_frame(&self, frame: u64) -> Result<()> {
        if frame >= self.frames {
            return Err(GsdError::FrameOutOfRange {
                path: self.path.clone(),
                frame,
                frames: self.frames,
            });
        }
        Ok(())
    }

    /// The arrays of `frame` as stored: the box, positions, and velocities,
    /// image counts, total strain and time where the file has them (chunks
    /// missing in `frame` come from frame 0 when `N` is unchanged).
    pub fn read_arrays(&mut self, frame: u64) -> Result<FrameArrays> {
        self.check_frame(frame)?;
        let step = self.step(frame)?;
        let nn = "particles/N";
        let e0 = self.entry(0, nn);
        let n0 = self.uint(0, nn, e0)?.unwrap_or(0);
        let e = self.find(frame, nn, true);
        let n = self.uint(frame, nn, e)?.unwrap_or(0);
        let same_n = n == n0;
        let bn = "configuration/box";
        let e = self.find(frame, bn, true);
        let bx = self
            .floats(frame, bn, e, (6, 1))?
            .ok_or_else(|| self.bad(frame, bn, "missing"))?;
        let mut box_ = [0.0; 6];
        box_.copy_from_slice(&bx);
        let rows3 = |v: Vec<f64>| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let mut position = Vec::new();
        let (mut velocity, mut image) = (None, None);
        if n > 0 {
            let pn = "particles/position";
            let e = self.find(frame, pn, same_n);
            position = rows3(
                self.floats(frame, pn, e, (n, 3))?
                    .ok_or_else(|| self.bad(frame, pn, "missing"))?,
            );
            let vn = "particles/velocity";
            let e = self.find(frame, vn, same_n);
            velocity = self.floats(frame, vn, e, (n, 3))?.map(rows3);
            let iname = "particles/image";
            if let Some(e) = self.find(frame, iname, same_n) {
                match self.values(frame, iname, e)? {
                    (nn, 3, Values::Int(v)) if nn == n => {
                        image = Some(
                            v.chunks_exact(3)
                                .map(|c| {
                                    let f =
                                        |a: i128| a.clamp(i64::MIN.into(), i64::MAX.into()) as i64;
                                    [f(c[0]), f(c[1]), f(c[2])]
                                })
                                .collect(),
                        )
                    }
                    _ => return Err(self.bad(frame, iname, "expected N x 3 integers")),
                }
            }
        }
        let scalar = |this: &mut Self, name: &str| -> Result<Option<f64>> {
            let e = this.find(frame, name, true);
            Ok(this
                .floats(frame, name, e, (1, 1))?
                .and_then(|v| v.first().copied()))
        };
        let strain_total = scalar(self, LOG_STRAIN_TOTAL)?;
        let time = scalar(self, LOG_TIME)?;
        Ok(FrameArrays {
            box_,
            position,
            velocity,
            image,
            strain_total,
            time,
            step,
        })
    }

    /// Reconstructs the [`Snapshot`] of `frame`: reduced coordinates from the f32 lab
    /// positions and box (`y = Y + Ly/2`, `x = X + Lx/2 − γ Y`, each wrapped into the
    /// box), radii from `particles/diameter`, `gamma` from `log/shear/strain_working`
    /// when it agrees with the box tilt to f32 precision (else the tilt), `strain` from
    /// `log/shear/strain_total` (else `gamma`), `time` from `log/time` (else 0), and the
    /// remaining scalar `log/` chunks into `log`. Chunks missing in `frame` come from
    /// frame 0 (particle chunks only when `N` is unchanged), as in `gsd.hoomd`.
    pub fn read_snapshot(&mut self, frame: u64) -> Result<Snapshot> {
        self.check_frame(frame)?;
        let step = self.step(frame)?;

        let nn = "particles/N";
        let e0 = self.entry(0, nn);
        let n0 = self.uint(0, nn, e0)?.unwrap_or(0);
        let e = self.find(frame, nn, true);
        let n = self.uint(frame, nn, e)?.unwrap_or(0);
        let same_n = n == n0;

        let dn = "configuration/dimensions";
        let e = self.find(frame, dn, true);
        if let Some(d) = self.uint(frame, dn, e)? {
            if d != 2 {
                return Err(self.bad(frame, dn, format!("{d} dimensions; shearjam files are 2D")));
            }
        }

        let bn = "configuration/box";
        let e = self.find(frame, bn, true);
        let bx = self
            .floats(frame, bn, e, (6, 1))?
            .ok_or_else(|| self.bad(frame, bn, "missing"))?;
        let (lx, ly, tilt) = (bx[0], bx[1], bx[3]);
        if !(lx.is_finite() && lx > 0.0 && ly.is_finite() && ly > 0.0 && tilt.is_finite()) {
            return Err(self.bad(frame, bn, format!("invalid box {bx:?}")));
        }

        let scalar = |this: &mut Self, name: &str| -> Result<Option<f64>> {
            let e = this.find(frame, name, true);
            Ok(this
                .floats(frame, name, e, (1, 1))?
                .and_then(|v| v.first().copied()))
        };
        let working = scalar(self, LOG_STRAIN_WORKING)?;
        let gamma = match working {
            Some(w) if w.is_finite() && (w as f32) == (tilt as f32) => w,
            _ => tilt,
        };
        let strain = scalar(self, LOG_STRAIN_TOTAL)?.unwrap_or(gamma);
        let time = scalar(self, LOG_TIME)?.unwrap_or(0.0);

        // No allocation is sized from `n` before the position chunk (bounded by the
        // file size) has confirmed it.
        let (mut x, mut y, mut radius) = (Vec::new(), Vec::new(), Vec::new());
        if n > 0 {
            let pn = "particles/position";
            let e = self.find(frame, pn, same_n);
            let pos = self
                .floats(frame, pn, e, (n, 3))?
                .ok_or_else(|| self.bad(frame, pn, "missing"))?;
            // The file's frame moves with the total strain (see `frame_shift`).
            let probe = Snapshot {
                lx,
                ly,
                gamma,
                strain,
                time,
                step,
                x: Vec::new(),
                y: Vec::new(),
                radius: Vec::new(),
                log: Vec::new(),
            };
            let (half, _) = frame_shift(&probe);
            let shift = if half { 0.5 * lx } else { 0.0 };
            for p in pos.chunks_exact(3) {
                let (px, py) = (p[0], p[1]);
                if !(px.is_finite() && py.is_finite()) {
                    return Err(self.bad(frame, pn, "non-finite position"));
                }
                y.push(wrap_periodic(py + 0.5 * ly, ly));
                x.push(wrap_periodic(px + 0.5 * lx - gamma * py + shift, lx));
            }
            // HOOMD's default diameter is 1.
            radius = vec![0.5; x.len()];
            let dn = "particles/diameter";
            let e = self.find(frame, dn, same_n);
            if let Some(d) = self.floats(frame, dn, e, (n, 1))? {
                if let Some(bad) = d.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
                    return Err(self.bad(frame, dn, format!("invalid diameter {bad}")));
                }
                radius = d.into_iter().map(|d| 0.5 * d).collect();
            }
        }

        let mut log = Vec::new();
        let names: Vec<String> = self
            .names
            .iter()
            .filter(|n| {
                n.starts_with("log/")
                    && ![LOG_STRAIN_TOTAL, LOG_STRAIN_WORKING, LOG_TIME].contains(&n.as_str())
            })
            .cloned()
            .collect();
        for name in names {
            let Some(e) = self.find(frame, &name, true) else {
                continue;
            };
            if e.n == 1 && e.m == 1 && e.ty != ty::CHAR {
                if let Some(v) = self.floats(frame, &name, Some(e), (1, 1))? {
                    if let Some(&v) = v.first() {
                        log.push((name["log/".len()..].to_string(), v));
                    }
                }
            }
        }

        Ok(Snapshot {
            lx,
            ly,
            gamma,
            strain,
            time,
            step,
            x,
            y,
            radius,
            log,
        })
    }
}
