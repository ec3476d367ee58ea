//! The one CSV dialect of every table shearjam writes or reads
//! (`summary.csv`, `manifest.csv`, a run's `timeseries.csv` and `gx.csv`,
//! the figures' CSVs, `bench --csv`, `jam.csv` and `above.csv`), written with
//! [`csv_writer`] and read with [`csv_reader`] (the `csv` crate):
//! comma-separated, `\n` line ends, a field quoted with `"` only when it
//! holds a comma, a quote or a line break (a quote inside doubled), so any
//! field round-trips. Readers trim the space around fields and skip blank
//! lines, as hand-edited tables have them (so a field's own leading or
//! trailing space does not survive a read).
//!
//! A table of fixed columns is a row type (serde: its fields are the
//! columns, in their order), written with [`write_rows`] (or [`header`] and
//! [`row_bytes`] for a file that grows) and read with [`read_rows`], which
//! looks the columns up by name. Floats are [`Sci`] cells (Rust `{:e}`). A
//! table whose columns are declared with their types and units (the
//! summary's) lists them as [`Column`]s.

use anyhow::{bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::Path;

/// The type of a typed table's column (`summary.csv`), as a typed reader
/// (pandas with `dtype`, polars) should read it; an empty cell is a missing value in every
/// type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColumnType {
    /// A decimal integer (`u64` range; `seed` up to `2^63 - 1`).
    Int,
    /// A float in Rust `{:e}` form (`2.5e-1`), never `NaN` or `inf`.
    Float,
    /// `true` or `false`.
    Bool,
    /// Text (CSV-quoted where needed).
    Text,
}

impl ColumnType {
    /// Its name in the README's table.
    pub fn name(self) -> &'static str {
        match self {
            ColumnType::Int => "int",
            ColumnType::Float => "float",
            ColumnType::Bool => "bool",
            ColumnType::Text => "string",
        }
    }

    /// Whether `cell` is a value of this type or empty (missing).
    pub fn accepts(self, cell: &str) -> bool {
        if cell.is_empty() {
            return true;
        }
        match self {
            ColumnType::Int => cell.parse::<u64>().is_ok() || cell.parse::<i64>().is_ok(),
            ColumnType::Float => cell.parse::<f64>().is_ok_and(f64::is_finite),
            ColumnType::Bool => cell == "true" || cell == "false",
            ColumnType::Text => true,
        }
    }
}

/// A column of a typed table: its name, cell type, unit (simulation units:
/// lengths in small-particle diameters `d`, energies in `eps`, time in
/// `d^2/(D eps)`; `1` dimensionless, empty for none) and meaning.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    /// The name (the header's cell, the JSON key).
    pub name: &'static str,
    /// The type of its cells.
    pub ty: ColumnType,
    /// Its unit.
    pub unit: &'static str,
    /// What it is, in a sentence (as declared: see [`Column::meaning`]).
    pub meaning: &'static str,
}

impl Column {
    /// What the column is, in a sentence (the declaration's doc text).
    pub fn meaning(&self) -> &'static str {
        self.meaning.trim()
    }
}

/// A writer of the tables' dialect (see the module docs). Fields are written
/// as given; the writer quotes those that need it.
pub fn csv_writer<W: std::io::Write>(w: W) -> csv::Writer<W> {
    writer_builder().from_writer(w)
}

/// The dialect's writer options.
fn writer_builder() -> csv::WriterBuilder {
    let mut b = csv::WriterBuilder::new();
    b.delimiter(b',')
        .quote(b'"')
        .double_quote(true)
        .quote_style(csv::QuoteStyle::Necessary)
        .terminator(csv::Terminator::Any(b'\n'));
    b
}

/// A reader of the tables' dialect (see the module docs). It yields every
/// row, the header too (`has_headers(false)`), with fields trimmed and rows
/// of any length; [`records`] skips the blank ones.
pub fn csv_reader<R: std::io::Read>(r: R) -> csv::Reader<R> {
    csv::ReaderBuilder::new()
        .delimiter(b',')
        .quote(b'"')
        .double_quote(true)
        .terminator(csv::Terminator::CRLF)
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(r)
}

/// A float cell in Rust `{:e}` form (`2.5e-1`; `NaN` and `inf` as Rust
/// writes them); it reads any float. `Option<Sci>` is empty for `None`:
/// [`Sci::finite`] makes a value that is not finite an empty cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sci(pub f64);

impl Sci {
    /// `Some(Sci(v))` when `v` is finite, else `None` (an empty cell).
    pub fn finite(v: f64) -> Option<Sci> {
        v.is_finite().then_some(Sci(v))
    }
}

impl Serialize for Sci {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:e}", self.0))
    }
}

impl<'de> Deserialize<'de> for Sci {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Sci, D::Error> {
        f64::deserialize(d).map(Sci)
    }
}

/// A float cell as Rust's `{}` writes it (`157.625`, `1`): for the columns
/// that have always been written so (`bench --csv`'s per-particle figures).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plain(pub f64);

impl Serialize for Plain {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&self.0)
    }
}

impl<'de> Deserialize<'de> for Plain {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Plain, D::Error> {
        f64::deserialize(d).map(Plain)
    }
}

/// The columns of row type `T`: its fields' names, in their order (read
/// from its serde declaration, so the struct is the one home of its
/// columns). Empty for a type that is not a struct.
pub fn columns<T: DeserializeOwned>() -> &'static [&'static str] {
    use serde::de::{self, Visitor};
    /// A deserializer that only notes the fields a struct asks for.
    struct Fields(&'static [&'static str]);
    impl<'de> Deserializer<'de> for &mut Fields {
        type Error = de::value::Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            Err(de::Error::custom("not a struct"))
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Self::Error> {
            self.0 = fields;
            Err(de::Error::custom("fields noted"))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
            bytes byte_buf option unit unit_struct newtype_struct seq tuple
            tuple_struct map enum identifier ignored_any
        }
    }
    let mut f = Fields(&[]);
    let _ = T::deserialize(&mut f);
    f.0
}

/// The header line of row type `T`'s table ([`columns`]), `\n`-ended.
pub fn header<T: DeserializeOwned>() -> String {
    let mut w = csv_writer(Vec::new());
    // Writing to a Vec cannot fail; column names need no quotes.
    let _ = w.write_record(columns::<T>());
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// One row of a table as its line (`\n`-ended), for a file that grows a
/// row at a time.
pub fn row_bytes<T: Serialize>(row: &T) -> Result<Vec<u8>> {
    let mut w = writer_builder()
        .has_headers(false)
        .buffer_capacity(256)
        .from_writer(Vec::new());
    w.serialize(row).context("a table row")?;
    w.into_inner().context("a table row")
}

/// A whole table of row type `T`: its header, then the rows.
pub fn write_rows<'a, T: Serialize + DeserializeOwned + 'a>(
    rows: impl IntoIterator<Item = &'a T>,
) -> Result<Vec<u8>> {
    let mut out = header::<T>().into_bytes();
    for r in rows {
        out.extend(row_bytes(r)?);
    }
    Ok(out)
}

/// The rows of the table `text` (the file `file`, for messages) as `T`,
/// its columns looked up by name in the header (extra columns are
/// harmless, a column twice is refused). Every column of `T` must be there:
/// a missing one is a one-line error naming it and the file; a cell not of
/// its column's type names the file, the line and the column.
pub fn read_rows<T: DeserializeOwned>(text: &str, file: &Path) -> Result<Vec<T>> {
    let f = file.display();
    let mut rows = records(text).with_context(|| format!("{f}"))?.into_iter();
    let Some((_, header)) = rows.next() else {
        bail!("{f}: the table is empty (no header line)");
    };
    let names: Vec<&str> = header.iter().collect();
    for (i, h) in names.iter().enumerate() {
        if let Some(j) = names[..i].iter().position(|g| g == h) {
            bail!(
                "{f}: the column {h:?} is there twice (columns {} and {})",
                j + 1,
                i + 1
            );
        }
    }
    for need in columns::<T>() {
        if !names.contains(need) {
            bail!(
                "{f}: no column {need:?} (the table needs {})",
                columns::<T>().join(",")
            );
        }
    }
    let mut out = Vec::new();
    for (line, record) in rows {
        let row = record.deserialize::<T>(Some(&header)).map_err(|e| {
            let column = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err
                    .field()
                    .and_then(|i| names.get(i as usize))
                    .map(|c| format!(" column {c:?}:"))
                    .unwrap_or_default(),
                _ => String::new(),
            };
            let why = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.kind().to_string(),
                _ => e.to_string(),
            };
            anyhow::anyhow!("{f} line {line}:{column} {why}")
        })?;
        out.push(row);
    }
    Ok(out)
}

/// The rows of a table in the dialect, blank rows left out, each with its
/// 1-based line number (the header is the first row).
pub fn records(text: &str) -> Result<Vec<(u64, csv::StringRecord)>> {
    let mut out = Vec::new();
    for record in csv_reader(text.as_bytes()).into_records() {
        let record = record.context("not a CSV table")?;
        if record.iter().all(str::is_empty) {
            continue;
        }
        let line = record.position().map_or(0, |p| p.line());
        out.push((line, record));
    }
    Ok(out)
}
