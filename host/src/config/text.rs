//! How configuration values are spelled: TOML 1.0 literals that read back to
//! the same bits (for [`RunConfig::to_toml`](super::RunConfig::to_toml) and the
//! help text) and the one-line renderings of a user's value in an error
//! message.

use std::borrow::Cow;
use std::fmt::Write as _;

/// A number in an error message: Rust's `{}` (shortest round-trip, no
/// exponent), `nan`/`inf`/`-inf` as TOML spells them, and `{:e}` only where
/// `{}` would be longer than 24 characters (beyond about 1e24 or below 1e-22).
pub(crate) fn num(x: f64) -> String {
    if x.is_nan() {
        return "nan".to_owned();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf" } else { "-inf" }.to_owned();
    }
    let s = format!("{x}");
    if s.len() > 24 {
        format!("{x:e}")
    } else {
        s
    }
}

/// A float as a TOML 1.0 literal that parses back to the same bits: plain
/// decimals for magnitudes in [1e-3, 1e15), exponent form otherwise.
pub(super) fn toml_float(x: f64) -> String {
    if x.is_nan() {
        return "nan".to_owned();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf" } else { "-inf" }.to_owned();
    }
    let a = x.abs();
    let mut s = if a == 0.0 || (1e-3..1e15).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    };
    if !s.contains(['.', 'e']) {
        s.push_str(".0");
    }
    s
}

/// A TOML 1.0 basic string (quoted, escaped; never spans lines).
pub(super) fn toml_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\u{8}' => out.push_str("\\b"),
            '\t' => out.push_str("\\t"),
            '\n' => out.push_str("\\n"),
            '\u{c}' => out.push_str("\\f"),
            '\r' => out.push_str("\\r"),
            c if c <= '\u{1f}' || c == '\u{7f}' => {
                let _ = write!(out, "\\u{:04X}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A TOML key: bare where TOML allows it, quoted otherwise.
fn toml_key(k: &str) -> String {
    if !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        k.to_owned()
    } else {
        toml_string(k)
    }
}

/// Longest value shown in a message before it is cut with `...`.
const SHOW_MAX: usize = 60;

/// A user's value as an inline TOML literal for a message: one line, cut
/// after [`SHOW_MAX`] characters.
pub(super) fn show_value(v: &toml::Value) -> String {
    let mut out = String::new();
    show_into(v, &mut out, 0);
    if out.chars().count() > SHOW_MAX {
        let cut: String = out.chars().take(SHOW_MAX - 3).collect();
        format!("{cut}...")
    } else {
        out
    }
}

fn show_into(v: &toml::Value, out: &mut String, depth: usize) {
    if out.len() > SHOW_MAX || depth > 8 {
        out.push_str("...");
        return;
    }
    match v {
        toml::Value::String(s) => out.push_str(&toml_string(s)),
        toml::Value::Integer(i) => {
            let _ = write!(out, "{i}");
        }
        toml::Value::Float(x) => out.push_str(&toml_float(*x)),
        toml::Value::Boolean(b) => {
            let _ = write!(out, "{b}");
        }
        toml::Value::Datetime(d) => {
            let _ = write!(out, "{d}");
        }
        toml::Value::Array(a) => {
            out.push('[');
            for (i, item) in a.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                show_into(item, out, depth + 1);
                if out.len() > SHOW_MAX {
                    break;
                }
            }
            out.push(']');
        }
        toml::Value::Table(t) => {
            out.push('{');
            for (i, (k, item)) in t.iter().enumerate() {
                out.push_str(if i > 0 { ", " } else { " " });
                out.push_str(&toml_key(k));
                out.push_str(" = ");
                show_into(item, out, depth + 1);
                if out.len() > SHOW_MAX {
                    break;
                }
            }
            out.push_str(" }");
        }
    }
}

/// Escapes control characters (line breaks above all) so a message stays on one line.
pub(super) fn one_line(s: &str) -> Cow<'_, str> {
    if s.chars().any(char::is_control) {
        Cow::Owned(
            s.chars()
                .map(|c| {
                    if c.is_control() {
                        c.escape_default().to_string()
                    } else {
                        c.to_string()
                    }
                })
                .collect(),
        )
    } else {
        Cow::Borrowed(s)
    }
}

/// ` at line L, column C` where the position is known.
pub(super) fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(" at line {l}, column {c}"),
        (Some(l), None) => format!(" at line {l}"),
        _ => String::new(),
    }
}

/// 1-based line and column (in characters) of byte `index` of `text`.
pub(super) fn line_column(text: &str, index: usize) -> (usize, usize) {
    let bytes = text.as_bytes();
    let index = index.min(bytes.len());
    let before = &bytes[..index];
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let column = match text.get(line_start..index) {
        Some(s) => s.chars().count() + 1,
        None => index - line_start + 1,
    };
    (line, column)
}
