//! docs/outputs.md's table of the keys of `summary.json` and the columns of
//! `summary.csv` against their one declaration (`summary_columns!` in
//! `host/src/run/summary.rs`, with `index,id,dir` from
//! `host/src/sweep/collect.rs`; `shearjam::sweep::columns()`): every column
//! in the declared order, none the declaration lacks, each with the declared
//! type, unit and meaning.

use std::path::Path;

/// A row of the table: column, type, unit, meaning.
type Row = [String; 4];

/// The table's header line in docs/outputs.md.
const HEADER: &str = "| column | type | unit | meaning |";

/// The declaration's rows, as the docs write them (no unit: `—`; a `|`
/// inside a cell escaped as `\|`).
fn declared() -> Vec<Row> {
    shearjam::sweep::columns()
        .map(|c| {
            [
                format!("`{}`", c.name),
                c.ty.name().to_owned(),
                if c.unit.is_empty() { "—" } else { c.unit }.to_owned(),
                c.meaning().replace('|', "\\|"),
            ]
        })
        .collect()
}

/// The docs' rows: the lines after the header and its rule, up to the first
/// line that is not a table row; cells split on `|` not escaped.
fn documented() -> Vec<Row> {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/outputs.md"));
    let text = std::fs::read_to_string(path).unwrap();
    let start = text
        .find(HEADER)
        .unwrap_or_else(|| panic!("docs/outputs.md has no line {HEADER:?}"));
    text[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|line| {
            let inner = line.trim().trim_start_matches('|').trim_end_matches('|');
            let mut cells = Vec::new();
            let mut cell = String::new();
            let mut chars = inner.chars().peekable();
            while let Some(c) = chars.next() {
                match c {
                    '\\' if chars.peek() == Some(&'|') => {
                        cell.push_str("\\|");
                        chars.next();
                    }
                    '|' => cells.push(std::mem::take(&mut cell).trim().to_owned()),
                    _ => cell.push(c),
                }
            }
            cells.push(cell.trim().to_owned());
            cells
                .try_into()
                .unwrap_or_else(|c| panic!("docs/outputs.md: row {line:?} has not 4 cells: {c:?}"))
        })
        .collect()
}

fn render(rows: &[Row]) -> String {
    let mut s = format!("{HEADER}\n|---|---|---|---|\n");
    for r in rows {
        s.push_str(&format!("| {} | {} | {} | {} |\n", r[0], r[1], r[2], r[3]));
    }
    s
}

#[test]
fn the_docs_column_table_is_the_declaration() {
    let want = declared();
    let got = documented();
    assert!(want.len() > 60, "only {} declared columns", want.len());
    for (i, (w, g)) in want.iter().zip(&got).enumerate() {
        assert_eq!(
            w,
            g,
            "docs/outputs.md's column table, row {}, is not the declaration's; \
             the declaration's table is:\n{}",
            i + 1,
            render(&want)
        );
    }
    assert_eq!(
        got.len(),
        want.len(),
        "docs/outputs.md's column table has {} rows, the declaration {} columns; \
         the declaration's table is:\n{}",
        got.len(),
        want.len(),
        render(&want)
    );
}

/// The declaration is the summary's keys: a summary serialises to exactly
/// its columns after `index,id,dir`, in order (the sweep's table is written
/// by the same list).
#[test]
fn the_declaration_starts_with_the_table_s_own_columns() {
    let names: Vec<&str> = shearjam::sweep::columns().map(|c| c.name).collect();
    assert_eq!(names[..3], ["index", "id", "dir"]);
    let summary: Vec<&str> = shearjam::run::summary::COLUMNS
        .iter()
        .map(|c| c.name)
        .collect();
    assert_eq!(names[3..], summary[..]);
    assert!(
        shearjam::run::summary::COLUMNS
            .iter()
            .all(|c| c.meaning().ends_with('.') && !c.meaning().contains('\n')),
        "every meaning is one sentence-ended line"
    );
}
