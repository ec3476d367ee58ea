//! Extended-XYZ snapshots of a shearjam configuration: a human-readable text file
//! that ASE (`ase.io.read`), OVITO and libAtoms' `extxyz` open directly, and that
//! round-trips every `f64` of a [`Snapshot`] bit-exactly, so it can seed a restart.
//!
//! # Format written
//!
//! ```text
//! N
//! Lattice="Lx 0 0 γLy Ly 0 0 0 1" Properties=species:S:1:pos:R:3:radius:R:1:type_id:I:1:reduced:R:2 pbc="T T F" Time=… strain=… gamma=… step=… Lx=… Ly=… type_names="A B" [log keys]
//! H  X Y 0 r 0 x y
//! He X Y 0 r 1 x y
//! ```
//!
//! * Lattice rows are the cell vectors `a1 = (Lx, 0, 0)`, `a2 = (γ Ly, Ly, 0)`,
//!   `a3 = (0, 0, 1)`; `pbc="T T F"`.
//! * `pos` is the lab position with the origin at the lower-left corner:
//!   `(x + γ y, y, 0)`.
//! * `species` is an element symbol, `H` for small (type `A`) and `He` for big
//!   (type `B`), because ASE rejects non-element species; the real class is the
//!   `type_id` column (not `type`, which OVITO maps onto its particle-type property),
//!   and `type_names="A B"` names it.
//! * `reduced` holds the exact reduced coordinates `(x, y)`.
//! * Every real is written with `{:e}` (shortest round-trip digits, always with an
//!   exponent), so ASE and OVITO read it as a float and it parses back to the same
//!   bits; integers (`step`, `type_id`) are written plainly.
//!
//! # Reading
//!
//! [`read_xyz`] accepts files from other writers too: `Properties` locates the
//! columns; without `radius` the radius comes from the species (`H`/`A` → 0.5,
//! `He`/`B` → 0.7) or `type_id` (0 → 0.5, 1 → 0.7); without `reduced` the reduced
//! coordinates are rebuilt from `pos` and the lattice. When several frames are
//! concatenated, [`read_xyz`] returns the **last** one (the one a restart wants);
//! [`read_xyz_frames`] returns them all. Malformed input gives an error naming the
//! line and the problem; the parser never panics and never allocates from a count
//! it has not checked against the input.
//!
//! Consistency checks on reading: `Lx=`/`Ly=`/`gamma=` must agree with `Lattice`
//! (relative 1e-7), and the `reduced` column with `pos` up to a lattice vector
//! (relative 1e-6), so a file whose positions were edited by another tool but whose
//! `reduced` column went stale is refused rather than silently restarted from the old
//! coordinates. Every other comment key with a numeric value becomes a
//! [`Snapshot::log`] entry, in file order.
//!
//! Log keys written must be plain identifiers and not reserved here. Avoid ASE's
//! calculator names (`energy`, `forces`, `stress`, …): ASE moves those out of
//! `atoms.info`.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use super::snapshot::{type_ids, validate_snapshot, Snapshot, TYPE_NAMES};
use shearjam_kernel::wrap_periodic;

/// Element symbols written as `species` for type ids 0 (small) and 1 (big).
pub const SPECIES: [&str; 2] = ["H", "He"];

/// Radius assumed for a small (`H`/`A`/type 0) particle when the file has no radius.
pub const DEFAULT_SMALL_RADIUS: f64 = 0.5;
/// Radius assumed for a big (`He`/`B`/type 1) particle when the file has no radius.
pub const DEFAULT_BIG_RADIUS: f64 = 0.7;

/// The `Properties` value this module writes.
pub const PROPERTIES: &str = "species:S:1:pos:R:3:radius:R:1:type_id:I:1:reduced:R:2";

/// Comment-line keys with a fixed meaning; they never become [`Snapshot::log`] entries
/// (compared case-insensitively).
const RESERVED_KEYS: [&str; 12] = [
    "lattice",
    "properties",
    "pbc",
    "time",
    "strain",
    "gamma",
    "step",
    "lx",
    "ly",
    "type_names",
    "origin",
    "comment",
];

/// Errors from reading or writing extended-XYZ files.
#[derive(Debug, thiserror::Error)]
pub enum XyzError {
    /// Opening, reading, writing or renaming a file failed.
    #[error("{}: I/O error: {source}", path.display())]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        source: io::Error,
    },
    /// Writing to a caller-supplied writer failed.
    #[error("write error: {0}")]
    Write(#[source] io::Error),
    /// Malformed text (from [`parse_xyz`] and friends, which know no file name).
    #[error("line {line}: {msg}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// Malformed text in a file.
    #[error("{}: line {line}: {msg}", path.display())]
    ParseFile {
        /// File concerned.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// The snapshot cannot be written (inconsistent lengths, bad values or log keys).
    #[error("invalid snapshot: {0}")]
    InvalidSnapshot(String),
}

/// Result alias for this module.
pub type Result<T> = std::result::Result<T, XyzError>;

fn parse_err(line: usize, msg: impl Into<String>) -> XyzError {
    XyzError::Parse {
        line,
        msg: msg.into(),
    }
}

fn with_path(path: &Path, e: XyzError) -> XyzError {
    match e {
        XyzError::Parse { line, msg } => XyzError::ParseFile {
            path: path.to_path_buf(),
            line,
            msg,
        },
        other => other,
    }
}

fn is_reserved(key: &str) -> bool {
    RESERVED_KEYS.iter().any(|r| r.eq_ignore_ascii_case(key))
}

/// A log key is written bare, so it must be a plain identifier: a letter or `_`,
/// then letters, digits or `_ - . /`; and not one of the reserved keys.
fn check_log_key(key: &str) -> std::result::Result<(), String> {
    let mut chars = key.chars();
    let ok_first = chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_');
    let ok_rest = chars.all(|c| c.is_ascii_alphanumeric() || "_-./".contains(c));
    if !(ok_first && ok_rest) {
        return Err(format!(
            "log key {key:?} is not a plain identifier ([A-Za-z_][A-Za-z0-9_./-]*)"
        ));
    }
    if is_reserved(key) {
        return Err(format!(
            "log key {key:?} is reserved in extended XYZ output"
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------

/// Writes `s` as one extended-XYZ frame to `w` (see the module docs for the layout).
pub fn write_xyz<W: Write>(w: W, s: &Snapshot) -> Result<()> {
    validate_snapshot(s).map_err(XyzError::InvalidSnapshot)?;
    for (key, _) in &s.log {
        check_log_key(key).map_err(XyzError::InvalidSnapshot)?;
    }
    let mut w = BufWriter::new(w);
    write_frame(&mut w, s)
        .and_then(|()| w.flush())
        .map_err(XyzError::Write)
}

fn write_frame<W: Write>(w: &mut W, s: &Snapshot) -> io::Result<()> {
    let tilt = s.gamma * s.ly;
    writeln!(w, "{}", s.x.len())?;
    write!(
        w,
        "Lattice=\"{:e} 0e0 0e0 {:e} {:e} 0e0 0e0 0e0 1e0\" Properties={PROPERTIES} \
         pbc=\"T T F\" Time={:e} strain={:e} gamma={:e} step={} Lx={:e} Ly={:e} \
         type_names=\"{}\"",
        s.lx,
        tilt,
        s.ly,
        s.time,
        s.strain,
        s.gamma,
        s.step,
        s.lx,
        s.ly,
        TYPE_NAMES.join(" ")
    )?;
    for (key, v) in &s.log {
        write!(w, " {key}={v:e}")?;
    }
    writeln!(w)?;
    for ((&x, &y), (&r, t)) in
        s.x.iter()
            .zip(&s.y)
            .zip(s.radius.iter().zip(type_ids(&s.radius)))
    {
        let species = SPECIES[usize::from(t != 0)];
        writeln!(
            w,
            "{species} {:e} {y:e} 0e0 {r:e} {t} {x:e} {y:e}",
            x + s.gamma * y
        )?;
    }
    Ok(())
}

/// Writes `s` to `path` atomically: a temporary file in the same directory is
/// written and synced, renamed over `path`, and the directory is synced, so `path`
/// holds either the old or the new snapshot, never a partial one.
pub fn save_xyz(path: impl AsRef<Path>, s: &Snapshot) -> Result<()> {
    let path = path.as_ref();
    let io_err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| XyzError::Io { path: p, source }
    };
    let mut tmp_name = path.as_os_str().to_os_string();
    tmp_name.push(".tmp");
    let tmp = PathBuf::from(tmp_name);
    let file = crate::io::own_files::create_fresh(&tmp).map_err(io_err(&tmp))?;
    match write_xyz(&file, s) {
        Ok(()) => {}
        Err(XyzError::Write(source)) => return Err(XyzError::Io { path: tmp, source }),
        Err(e) => return Err(e),
    }
    file.sync_all().map_err(io_err(&tmp))?;
    drop(file);
    std::fs::rename(&tmp, path).map_err(io_err(path))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // Directory fsync makes the rename durable; not every platform can open a directory.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------

/// Reads the **last** frame of the extended-XYZ file at `path`.
pub fn read_xyz(path: impl AsRef<Path>) -> Result<Snapshot> {
    let path = path.as_ref();
    let text = read_text(path)?;
    parse_xyz(&text).map_err(|e| with_path(path, e))
}

/// Reads every frame of the extended-XYZ file at `path`.
pub fn read_xyz_frames(path: impl AsRef<Path>) -> Result<Vec<Snapshot>> {
    let path = path.as_ref();
    let text = read_text(path)?;
    parse_xyz_frames(&text).map_err(|e| with_path(path, e))
}

fn read_text(path: &Path) -> Result<String> {
    let bytes =
        super::bounded::read_regular(path, super::bounded::MAX_STATE_BYTES).map_err(|source| {
            XyzError::Io {
                path: path.to_path_buf(),
                source,
            }
        })?;
    String::from_utf8(bytes).map_err(|e| {
        let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = 1 + good.iter().filter(|&&b| b == b'\n').count();
        XyzError::ParseFile {
            path: path.to_path_buf(),
            line,
            msg: "invalid UTF-8".into(),
        }
    })
}

/// Parses extended-XYZ text and returns its **last** frame.
pub fn parse_xyz(text: &str) -> Result<Snapshot> {
    parse_xyz_frames(text)?
        .pop()
        .ok_or_else(|| parse_err(1, "no frame found (empty input)"))
}

/// Parses every frame of extended-XYZ text. Blank lines between frames and at the
/// end are skipped; anything else that is not a well-formed frame is an error.
pub fn parse_xyz_frames(text: &str) -> Result<Vec<Snapshot>> {
    let mut lines = text
        .split('\n')
        .map(|l| l.strip_suffix('\r').unwrap_or(l))
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .peekable();
    let mut frames = Vec::new();
    loop {
        while lines.peek().is_some_and(|(_, l)| l.trim().is_empty()) {
            lines.next();
        }
        let Some((count_line, count)) = lines.next() else {
            break;
        };
        let n: usize = count.trim().parse().map_err(|_| {
            parse_err(
                count_line,
                format!("expected the particle count, found {:?}", clip(count)),
            )
        })?;
        let (comment_line, comment) = lines
            .next()
            .ok_or_else(|| parse_err(count_line + 1, "missing comment line after the count"))?;
        let header = parse_header(comment_line, comment)?;
        let mut atoms = Atoms::default();
        for i in 0..n {
            let (line_no, line) = lines.next().ok_or_else(|| {
                parse_err(
                    comment_line + 1 + i,
                    format!("file ends after {i} of {n} particle lines"),
                )
            })?;
            atoms.push(&header, line_no, line)?;
        }
        frames.push(finish(header, atoms, comment_line)?);
    }
    Ok(frames)
}

/// At most 60 characters of `s`, for error messages.
fn clip(s: &str) -> String {
    let mut out: String = s.chars().take(60).collect();
    if s.chars().nth(60).is_some() {
        out.push('…');
    }
    out
}

/// Splits a comment line into `key[=value]` pairs (values quoted with `"…"`, braced
/// `{…}` or bracketed `[…]`, or bare up to whitespace; `\"` and `\\` escapes inside
/// quotes).
fn split_pairs(line_no: usize, line: &str) -> Result<Vec<(String, Option<String>)>> {
    let err = |msg: String| parse_err(line_no, msg);
    let chars: Vec<char> = line.chars().collect();
    let mut i = 0;
    let mut pairs: Vec<(String, Option<String>)> = Vec::new();
    let skip_ws = |i: &mut usize| {
        while *i < chars.len() && chars[*i].is_whitespace() {
            *i += 1;
        }
    };
    // Reads a quoted, braced or bare token starting at `i`.
    let read_token = |i: &mut usize, stop_at_eq: bool| -> std::result::Result<String, String> {
        let open = chars[*i];
        let close = match open {
            '"' => Some('"'),
            '{' => Some('}'),
            '[' => Some(']'),
            _ => None,
        };
        let mut out = String::new();
        if let Some(close) = close {
            let start = *i;
            *i += 1;
            loop {
                let Some(&c) = chars.get(*i) else {
                    return Err(format!(
                        "unterminated {open} starting at column {}",
                        start + 1
                    ));
                };
                *i += 1;
                if c == close {
                    break;
                }
                if c == '\\' && open == '"' {
                    match chars.get(*i) {
                        Some('n') => out.push('\n'),
                        Some(&e) => out.push(e),
                        None => return Err("backslash at end of line".into()),
                    }
                    *i += 1;
                } else {
                    out.push(c);
                }
            }
        } else {
            while *i < chars.len()
                && !chars[*i].is_whitespace()
                && !(stop_at_eq && chars[*i] == '=')
            {
                out.push(chars[*i]);
                *i += 1;
            }
        }
        Ok(out)
    };
    loop {
        skip_ws(&mut i);
        if i >= chars.len() {
            break;
        }
        let col = i + 1;
        if chars[i] == '=' {
            return Err(err(format!("'=' without a key at column {col}")));
        }
        let key = read_token(&mut i, true).map_err(&err)?;
        if key.is_empty() {
            return Err(err(format!("empty key at column {col}")));
        }
        skip_ws(&mut i);
        let value = if chars.get(i) == Some(&'=') {
            i += 1;
            skip_ws(&mut i);
            if i >= chars.len() {
                return Err(err(format!("key {key:?} has '=' but no value")));
            }
            Some(read_token(&mut i, false).map_err(&err)?)
        } else {
            None
        };
        if pairs.iter().any(|(k, _)| k == &key) {
            return Err(err(format!("duplicate key {key:?}")));
        }
        pairs.push((key, value));
    }
    Ok(pairs)
}

/// Column kinds in `Properties`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Str,
    Real,
    Int,
    Logical,
}

/// One `Properties` entry: name, kind, number of columns, first column.
#[derive(Clone, Debug)]
struct Property {
    name: String,
    kind: Kind,
    count: usize,
    start: usize,
}

/// What the comment line says, with column positions resolved.
#[derive(Debug)]
struct Header {
    lx: f64,
    ly: f64,
    gamma: f64,
    strain: Option<f64>,
    time: f64,
    step: u64,
    origin: [f64; 2],
    columns: usize,
    species: Option<usize>,
    pos: (usize, usize),
    radius: Option<usize>,
    type_id: Option<usize>,
    reduced: Option<usize>,
    log: Vec<(String, f64)>,
}

fn parse_f64(line_no: usize, what: &str, s: &str) -> Result<f64> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| parse_err(line_no, format!("{what}: {:?} is not a number", clip(s))))
}

fn parse_finite(line_no: usize, what: &str, s: &str) -> Result<f64> {
    let v = parse_f64(line_no, what, s)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(parse_err(line_no, format!("{what} is not finite ({s})")))
    }
}

fn parse_properties(line_no: usize, value: &str) -> Result<Vec<Property>> {
    let parts: Vec<&str> = value.split(':').collect();
    if parts.len() % 3 != 0 {
        return Err(parse_err(
            line_no,
            format!(
                "Properties {:?} is not a list of name:type:count",
                clip(value)
            ),
        ));
    }
    let mut props = Vec::new();
    let mut start = 0usize;
    for t in parts.chunks_exact(3) {
        let kind = match t[1] {
            "S" | "s" => Kind::Str,
            "R" | "r" => Kind::Real,
            "I" | "i" => Kind::Int,
            "L" | "l" => Kind::Logical,
            other => {
                return Err(parse_err(
                    line_no,
                    format!("Properties: column {:?} has unknown type {other:?}", t[0]),
                ))
            }
        };
        let count: usize = t[2].parse().ok().filter(|&c| c >= 1).ok_or_else(|| {
            parse_err(
                line_no,
                format!("Properties: column {:?} has bad count {:?}", t[0], t[2]),
            )
        })?;
        if t[0].is_empty() || props.iter().any(|p: &Property| p.name == t[0]) {
            return Err(parse_err(
                line_no,
                format!("Properties: empty or duplicate column name {:?}", t[0]),
            ));
        }
        props.push(Property {
            name: t[0].to_string(),
            kind,
            count,
            start,
        });
        start = start
            .checked_add(count)
            .filter(|&s| s <= 1 << 20)
            .ok_or_else(|| parse_err(line_no, "Properties: too many columns"))?;
    }
    Ok(props)
}

/// Finds column `name`; if present it must have `kind` and a count in `counts`.
fn column(
    line_no: usize,
    props: &[Property],
    name: &str,
    kind: Kind,
    counts: &[usize],
) -> Result<Option<Property>> {
    let Some(p) = props.iter().find(|p| p.name == name) else {
        return Ok(None);
    };
    if p.kind != kind || !counts.contains(&p.count) {
        return Err(parse_err(
            line_no,
            format!(
                "Properties: column {name:?} is {:?}:{}, expected {kind:?} with count {counts:?}",
                p.kind, p.count
            ),
        ));
    }
    Ok(Some(p.clone()))
}

fn parse_header(line_no: usize, line: &str) -> Result<Header> {
    let pairs = split_pairs(line_no, line)?;
    let get = |key: &str| {
        pairs
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .and_then(|(_, v)| v.as_deref())
    };

    let lattice = match get("Lattice") {
        Some(v) => {
            let nums: Vec<&str> = v
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|t| !t.is_empty())
                .collect();
            if nums.len() != 9 {
                return Err(parse_err(
                    line_no,
                    format!("Lattice has {} numbers, expected 9", nums.len()),
                ));
            }
            let mut l = [0.0; 9];
            for (slot, t) in l.iter_mut().zip(&nums) {
                *slot = parse_finite(line_no, "Lattice", t)?;
            }
            if l[1] != 0.0 || l[2] != 0.0 || l[5] != 0.0 {
                return Err(parse_err(
                    line_no,
                    "Lattice is not of the form \"Lx 0 0 t Ly 0 ...\" (a1 along x, a2 in the xy plane)",
                ));
            }
            Some(l)
        }
        None => None,
    };

    let key_f64 = |key: &str| -> Result<Option<f64>> {
        get(key).map(|v| parse_finite(line_no, key, v)).transpose()
    };
    let lx = key_f64("Lx")?;
    let ly = key_f64("Ly")?;
    let (lx, ly) = match (lx, ly, lattice) {
        (Some(lx), Some(ly), _) => (lx, ly),
        (lx, ly, Some(l)) => (lx.unwrap_or(l[0]), ly.unwrap_or(l[4])),
        _ => {
            return Err(parse_err(
                line_no,
                "no box: neither Lattice nor both Lx= and Ly= are given",
            ))
        }
    };
    if !(lx > 0.0 && ly > 0.0) {
        return Err(parse_err(
            line_no,
            format!("box {lx} x {ly} is not positive"),
        ));
    }
    let gamma = match (key_f64("gamma")?, lattice) {
        (Some(g), _) => g,
        (None, Some(l)) => l[3] / ly,
        (None, None) => 0.0,
    };
    if let Some(l) = lattice {
        // Loose enough for a Lattice printed with ~8 digits by another tool, tight
        // enough to catch a hand-edited gamma or box.
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-7 * scale;
        let scale = lx + ly;
        if !(close(l[0], lx, scale) && close(l[4], ly, scale) && close(l[3], gamma * ly, scale)) {
            return Err(parse_err(
                line_no,
                format!(
                    "Lattice {:?} disagrees with Lx={lx:e} Ly={ly:e} gamma={gamma:e}",
                    [l[0], l[3], l[4]]
                ),
            ));
        }
    }
    let strain = key_f64("strain")?;
    let time = key_f64("Time")?.unwrap_or(0.0);
    let step = match get("step") {
        Some(v) => v.trim().parse::<u64>().map_err(|_| {
            parse_err(
                line_no,
                format!("step={:?} is not a non-negative integer", clip(v)),
            )
        })?,
        None => 0,
    };
    let origin = match get("Origin") {
        Some(v) => {
            let o: Vec<&str> = v.split_whitespace().collect();
            if o.len() != 3 {
                return Err(parse_err(line_no, "Origin must have 3 numbers"));
            }
            [
                parse_finite(line_no, "Origin", o[0])?,
                parse_finite(line_no, "Origin", o[1])?,
            ]
        }
        None => [0.0, 0.0],
    };

    let props = match get("Properties") {
        Some(v) => parse_properties(line_no, v)?,
        None => parse_properties(line_no, "species:S:1:pos:R:3")?,
    };
    let columns = props.last().map_or(0, |p| p.start + p.count);
    let pos = column(line_no, &props, "pos", Kind::Real, &[2, 3])?
        .ok_or_else(|| parse_err(line_no, "Properties has no pos column"))?;
    let species = column(line_no, &props, "species", Kind::Str, &[1])?;
    let radius = column(line_no, &props, "radius", Kind::Real, &[1])?;
    let type_id = column(line_no, &props, "type_id", Kind::Int, &[1])?;
    let reduced = column(line_no, &props, "reduced", Kind::Real, &[2])?;
    if radius.is_none() && species.is_none() && type_id.is_none() {
        return Err(parse_err(
            line_no,
            "Properties has none of radius, species, type_id: radii unknown",
        ));
    }

    let mut log = Vec::new();
    for (key, value) in &pairs {
        // Only keys the writer can write back (plain identifiers, not
        // reserved) are kept: `1.5ain=0` is ignored like a text value.
        if check_log_key(key).is_err() {
            continue;
        }
        if let Some(v) = value.as_deref().and_then(|v| v.trim().parse::<f64>().ok()) {
            log.push((key.clone(), v));
        }
    }

    Ok(Header {
        lx,
        ly,
        gamma,
        strain,
        time,
        step,
        origin,
        columns,
        species: species.map(|p| p.start),
        pos: (pos.start, pos.start + 1),
        radius: radius.map(|p| p.start),
        type_id: type_id.map(|p| p.start),
        reduced: reduced.map(|p| p.start),
        log,
    })
}

/// Per-particle columns accumulated while reading a frame.
#[derive(Default)]
struct Atoms {
    x: Vec<f64>,
    y: Vec<f64>,
    radius: Vec<f64>,
}

impl Atoms {
    fn push(&mut self, h: &Header, line_no: usize, line: &str) -> Result<()> {
        let i = self.x.len();
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() != h.columns {
            return Err(parse_err(
                line_no,
                format!(
                    "particle {i}: {} columns, Properties declares {}",
                    tok.len(),
                    h.columns
                ),
            ));
        }
        let what = |c: &str| format!("particle {i}: {c}");
        let px = parse_finite(line_no, &what("pos x"), tok[h.pos.0])?;
        let py = parse_finite(line_no, &what("pos y"), tok[h.pos.1])?;
        let type_id = match h.type_id {
            Some(c) => Some(tok[c].parse::<i64>().map_err(|_| {
                parse_err(
                    line_no,
                    format!("particle {i}: type_id {:?} is not an integer", clip(tok[c])),
                )
            })?),
            None => None,
        };
        let radius = match h.radius {
            Some(c) => {
                let r = parse_finite(line_no, &what("radius"), tok[c])?;
                if r <= 0.0 {
                    return Err(parse_err(
                        line_no,
                        format!("particle {i}: radius {r} is not positive"),
                    ));
                }
                r
            }
            None => {
                let by_species = h.species.and_then(|c| match tok[c] {
                    "H" | "A" => Some(DEFAULT_SMALL_RADIUS),
                    "He" | "B" => Some(DEFAULT_BIG_RADIUS),
                    _ => None,
                });
                let by_type = match type_id {
                    Some(0) => Some(DEFAULT_SMALL_RADIUS),
                    Some(1) => Some(DEFAULT_BIG_RADIUS),
                    _ => None,
                };
                by_species.or(by_type).ok_or_else(|| {
                    parse_err(
                        line_no,
                        format!(
                            "particle {i}: no radius column, and species/type_id \
                             ({:?}/{type_id:?}) is not H/A/He/B or 0/1",
                            h.species.map(|c| clip(tok[c]))
                        ),
                    )
                })?
            }
        };
        let (lab_x, lab_y) = (px - h.origin[0], py - h.origin[1]);
        let (x, y) = match h.reduced {
            Some(c) => {
                let x = parse_finite(line_no, &what("reduced x"), tok[c])?;
                let y = parse_finite(line_no, &what("reduced y"), tok[c + 1])?;
                // The lab position must match the reduced one up to a lattice vector:
                // catches a file whose positions were edited but whose reduced column is stale.
                let dy = lab_y - y;
                let ky = (dy / h.ly).round();
                let dx = lab_x - (x + h.gamma * y) - ky * h.gamma * h.ly;
                let kx = (dx / h.lx).round();
                let tol = 1e-6 * (h.lx + h.ly);
                if (dy - ky * h.ly).abs() > tol || (dx - kx * h.lx).abs() > tol {
                    return Err(parse_err(
                        line_no,
                        format!(
                            "particle {i}: reduced ({x:e}, {y:e}) disagrees with pos \
                             ({px:e}, {py:e}); drop the reduced column to rebuild it from pos"
                        ),
                    ));
                }
                (x, y)
            }
            None => (
                wrap_periodic(lab_x - h.gamma * lab_y, h.lx),
                wrap_periodic(lab_y, h.ly),
            ),
        };
        self.x.push(x);
        self.y.push(y);
        self.radius.push(radius);
        Ok(())
    }
}

fn finish(h: Header, a: Atoms, comment_line: usize) -> Result<Snapshot> {
    let s = Snapshot {
        lx: h.lx,
        ly: h.ly,
        gamma: h.gamma,
        strain: h.strain.unwrap_or(h.gamma),
        time: h.time,
        step: h.step,
        x: a.x,
        y: a.y,
        radius: a.radius,
        log: h.log,
    };
    validate_snapshot(&s).map_err(|m| parse_err(comment_line, m))?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn awkward() -> Snapshot {
        Snapshot {
            lx: 0.1 + 0.2,
            ly: 1.0 / 3.0,
            gamma: -0.0,
            strain: 1e-20,
            time: 123456.789e10,
            step: u64::MAX,
            x: vec![-0.0, 0.1 + 0.2, 1e-20, 5e-324, 0.299_999_999_999_999_9],
            y: vec![0.0, 1.0 / 3.0 - 1e-17, 2.2250738585072014e-308, 0.3, 1e-5],
            radius: vec![0.5, 0.7, 0.5 + 1e-16, 0.7, 1e-3],
            log: vec![
                ("sigma".into(), 1e-4),
                ("p_xy".into(), -0.0),
                ("shear/eta_inv".into(), f64::MAX),
            ],
        }
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn assert_bit_exact(a: &Snapshot, b: &Snapshot) {
        for (what, u, v) in [
            ("lx", a.lx, b.lx),
            ("ly", a.ly, b.ly),
            ("gamma", a.gamma, b.gamma),
            ("strain", a.strain, b.strain),
            ("time", a.time, b.time),
        ] {
            assert_eq!(u.to_bits(), v.to_bits(), "{what}: {u:e} vs {v:e}");
        }
        assert_eq!(a.step, b.step);
        assert_eq!(bits(&a.x), bits(&b.x));
        assert_eq!(bits(&a.y), bits(&b.y));
        assert_eq!(bits(&a.radius), bits(&b.radius));
        assert_eq!(a.log.len(), b.log.len());
        for ((ka, va), (kb, vb)) in a.log.iter().zip(&b.log) {
            assert_eq!(ka, kb);
            assert_eq!(va.to_bits(), vb.to_bits());
        }
    }

    fn to_text(s: &Snapshot) -> String {
        let mut buf = Vec::new();
        write_xyz(&mut buf, s).unwrap();
        String::from_utf8(buf).unwrap()
    }

    #[test]
    fn bit_exact_round_trip() {
        let mut s = awkward();
        assert_bit_exact(&s, &parse_xyz(&to_text(&s)).unwrap());
        s.gamma = 0.49;
        s.x[0] = 0.1 + 0.2 - 1e-17;
        assert_bit_exact(&s, &parse_xyz(&to_text(&s)).unwrap());
        s.gamma = -1.0 / 3.0;
        assert_bit_exact(&s, &parse_xyz(&to_text(&s)).unwrap());
    }

    #[test]
    fn non_finite_log_values_survive() {
        let mut s = awkward();
        s.log = vec![
            ("a".into(), f64::NAN),
            ("b".into(), f64::INFINITY),
            ("c".into(), f64::NEG_INFINITY),
        ];
        let text = to_text(&s);
        assert!(text.contains(" a=NaN b=inf c=-inf\n"), "{text}");
        let back = parse_xyz(&text).unwrap();
        assert!(back.log[0].1.is_nan());
        assert_eq!(back.log[1].1, f64::INFINITY);
        assert_eq!(back.log[2].1, f64::NEG_INFINITY);
    }

    #[test]
    fn written_layout() {
        let s = Snapshot {
            lx: 2.0,
            ly: 4.0,
            gamma: 0.25,
            strain: 3.25,
            time: 2.0,
            step: 7,
            x: vec![0.5, 1.0],
            y: vec![2.0, 0.0],
            radius: vec![0.5, 0.7],
            log: vec![("sigma".into(), 1e-4)],
        };
        let t = to_text(&s);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[0], "2");
        assert_eq!(
            lines[1],
            "Lattice=\"2e0 0e0 0e0 1e0 4e0 0e0 0e0 0e0 1e0\" \
             Properties=species:S:1:pos:R:3:radius:R:1:type_id:I:1:reduced:R:2 \
             pbc=\"T T F\" Time=2e0 strain=3.25e0 gamma=2.5e-1 step=7 Lx=2e0 Ly=4e0 \
             type_names=\"A B\" sigma=1e-4"
        );
        assert_eq!(lines[2], "H 1e0 2e0 0e0 5e-1 0 5e-1 2e0");
        assert_eq!(lines[3], "He 1e0 0e0 0e0 7e-1 1 1e0 0e0");
        assert_eq!(lines.len(), 4);
    }

    #[test]
    fn last_of_several_frames() {
        let a = awkward();
        let mut b = awkward();
        b.step = 3;
        b.x.truncate(2);
        b.y.truncate(2);
        b.radius.truncate(2);
        let text = format!("{}\n{}\n", to_text(&a), to_text(&b));
        let frames = parse_xyz_frames(&text).unwrap();
        assert_eq!(frames.len(), 2);
        assert_bit_exact(&a, &frames[0]);
        assert_bit_exact(&b, &parse_xyz(&text).unwrap());
    }

    #[test]
    fn fallbacks_without_optional_columns() {
        // ASE-style minimal file: no radius, reduced, type_id, gamma, Lx/Ly keys; CRLF.
        let text = "3\r\nLattice=\"4.0 0.0 0.0 1.0 2.0 0.0 0.0 0.0 1.0\" \
                    Properties=species:S:1:pos:R:3 pbc=\"T T F\" energy=-1.5 flag\r\n\
                    H 0.5 0.5 0.0\r\nHe 5.5 1.0 0.0\r\nB -1.0 2.5 0.0\r\n";
        let s = parse_xyz(text).unwrap();
        assert_eq!((s.lx, s.ly, s.gamma, s.strain), (4.0, 2.0, 0.5, 0.5));
        assert_eq!(s.radius, vec![0.5, 0.7, 0.7]);
        assert_eq!(s.log, vec![("energy".to_string(), -1.5)]);
        // x = wrap(X − γ Y), y = wrap(Y).
        assert_eq!(s.x, vec![0.25, 1.0, 1.75]);
        assert_eq!(s.y, vec![0.5, 1.0, 0.5]);

        // type_id only; Origin shifts the positions.
        let text = "2\nLattice=\"4 0 0 0 2 0 0 0 1\" Properties=pos:R:2:type_id:I:1 \
                    Origin=\"-2 -1 0\"\n-1.5 -0.5 1\n1.5 0.5 0\n";
        let s = parse_xyz(text).unwrap();
        assert_eq!(s.radius, vec![0.7, 0.5]);
        assert_eq!(s.x, vec![0.5, 3.5]);
        assert_eq!(s.y, vec![0.5, 1.5]);

        // Without Properties the extxyz default species:S:1:pos:R:3 applies.
        let s = parse_xyz("1\nLx=3 Ly=3 gamma=0.1\nA 1 1 0\n").unwrap();
        assert_eq!(s.radius, vec![0.5]);
        assert_eq!(s.gamma, 0.1);
    }

    fn err_of(text: &str) -> String {
        match parse_xyz(text) {
            Ok(s) => panic!("accepted {text:?} as {s:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn malformed_input_names_line_and_problem() {
        let ok = to_text(&awkward());
        let lines: Vec<&str> = ok.lines().collect();
        let with = |k: usize, new: &str| {
            let mut l = lines.clone();
            l[k] = new;
            l.join("\n")
        };
        let e = err_of("x\n");
        assert!(e.contains("line 1") && e.contains("particle count"), "{e}");
        let e = err_of(&lines[..4].join("\n"));
        assert!(
            e.contains("line 5") && e.contains("ends after 2 of 5"),
            "{e}"
        );
        let e = err_of(&with(2, "H 1 2"));
        assert!(e.contains("line 3") && e.contains("columns"), "{e}");
        let e = err_of(&with(3, "H 1 2 0 zz 0 0.1 0.1"));
        assert!(e.contains("line 4") && e.contains("radius"), "{e}");
        let e = err_of(&with(1, "Lattice=\"1 2 3\" Properties=pos:R:3"));
        assert!(e.contains("line 2") && e.contains("9"), "{e}");
        let e = err_of(&with(1, "Lattice=\"1 0 0 0 1 0 0 0 1"));
        assert!(e.contains("line 2") && e.contains("unterminated"), "{e}");
        let e = err_of(&with(1, "Lx=1 Ly=1 Properties=pos:R"));
        assert!(e.contains("name:type:count"), "{e}");
        let e = err_of(&with(1, "Lx=1 Ly=1 Properties=pos:Q:3"));
        assert!(e.contains("unknown type"), "{e}");
        let e = err_of(&with(1, "Lx=1 Ly=1 Properties=species:S:1"));
        assert!(e.contains("no pos"), "{e}");
        let e = err_of(&with(1, "Properties=species:S:1:pos:R:3"));
        assert!(e.contains("no box"), "{e}");
        let e = err_of("1\nLx=1 Ly=1 step=-3\nH 0 0 0\n");
        assert!(e.contains("step"), "{e}");
        let e = err_of("1\nLx=1 Ly=1 a=1 a=2\nH 0 0 0\n");
        assert!(e.contains("duplicate"), "{e}");
        let e = err_of("1\nLx=1 Ly=1\nC 0 0 0\n");
        assert!(e.contains("no radius column"), "{e}");
        let e = err_of("1\nLx=1 Ly=1\nH nan 0 0\n");
        assert!(e.contains("not finite"), "{e}");
        let e = err_of(
            "1\nLattice=\"1 0 0 0.5 1 0 0 0 1\" gamma=0.2 Properties=species:S:1:pos:R:3\nH 0 0 0\n",
        );
        assert!(e.contains("disagrees"), "{e}");
        // A stale reduced column is caught.
        let e = err_of(&with(2, "H 1e-2 0e0 0e0 5e-1 0 -0e0 0e0"));
        assert!(
            e.contains("line 3") && e.contains("disagrees with pos"),
            "{e}"
        );
        let e = err_of("");
        assert!(e.contains("no frame"), "{e}");
    }

    #[test]
    fn fuzzed_input_never_panics() {
        let ok = to_text(&awkward());
        let bytes = ok.as_bytes();
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let alphabet = b" \t\n\"=:{}[]\\0123456789.eE+-xyzHRSIL";
        for round in 0..3000 {
            let mut b = bytes.to_vec();
            for _ in 0..1 + round % 6 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let at = (state >> 33) as usize % b.len();
                let c = alphabet[(state >> 12) as usize % alphabet.len()];
                match state % 3 {
                    0 => b[at] = c,
                    1 => b.insert(at, c),
                    _ => {
                        b.remove(at);
                    }
                }
            }
            if let Ok(t) = String::from_utf8(b) {
                let _ = parse_xyz(&t);
            }
        }
        // Every prefix.
        for cut in 0..ok.len() {
            if ok.is_char_boundary(cut) {
                let _ = parse_xyz(&ok[..cut]);
            }
        }
        // A huge count does not allocate.
        assert!(parse_xyz("18446744073709551615\nLx=1 Ly=1\n").is_err());
    }

    #[test]
    fn invalid_snapshots_and_keys_are_rejected() {
        let mut s = awkward();
        s.log.push(("gamma".into(), 1.0));
        assert!(matches!(
            write_xyz(Vec::new(), &s),
            Err(XyzError::InvalidSnapshot(_))
        ));
        let mut s = awkward();
        s.log.push(("two words".into(), 1.0));
        assert!(matches!(
            write_xyz(Vec::new(), &s),
            Err(XyzError::InvalidSnapshot(_))
        ));
        let mut s = awkward();
        s.radius[0] = 0.0;
        assert!(write_xyz(Vec::new(), &s).is_err());
    }

    #[test]
    fn save_and_read_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("final.xyz");
        let s = awkward();
        save_xyz(&p, &s).unwrap();
        assert!(!dir.path().join("final.xyz.tmp").exists());
        assert_bit_exact(&s, &read_xyz(&p).unwrap());
        assert_eq!(read_xyz_frames(&p).unwrap().len(), 1);
        std::fs::write(&p, b"1\nLx=1 Ly=1\n\xff 0 0 0\n").unwrap();
        let e = read_xyz(&p).unwrap_err().to_string();
        assert!(
            e.contains("final.xyz") && e.contains("line 3") && e.contains("UTF-8"),
            "{e}"
        );
        let e = read_xyz(dir.path().join("missing.xyz")).unwrap_err();
        assert!(matches!(e, XyzError::Io { .. }));
    }
}
