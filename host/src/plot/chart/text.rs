//! Text: label markup (`^{..}` superscripts, `_{..}` subscripts), its width
//! in the embedded font, and drawing it.

use super::*;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Script {
    Normal,
    Sup,
    Sub,
}

/// Splits label markup into runs: `^{..}` is a superscript, `_{..}` a
/// subscript.
pub(super) fn parse_rich(s: &str) -> Vec<(String, Script)> {
    let mut out: Vec<(String, Script)> = Vec::new();
    let mut chars = s.chars().peekable();
    let mut cur = String::new();
    while let Some(c) = chars.next() {
        let script = match c {
            '^' => Script::Sup,
            '_' => Script::Sub,
            _ => {
                cur.push(c);
                continue;
            }
        };
        if chars.peek() != Some(&'{') {
            cur.push(c);
            continue;
        }
        chars.next();
        if !cur.is_empty() {
            out.push((std::mem::take(&mut cur), Script::Normal));
        }
        let mut inner = String::new();
        for c in chars.by_ref() {
            if c == '}' {
                break;
            }
            inner.push(c);
        }
        out.push((inner, script));
    }
    if !cur.is_empty() {
        out.push((cur, Script::Normal));
    }
    out
}

pub(super) fn run_size(size: f64, script: Script) -> f64 {
    match script {
        Script::Normal => size,
        _ => 0.72 * size,
    }
}

/// The embedded font's outlines and metrics (for text widths, and for
/// placing PNG glyphs one by one).
pub(super) fn face() -> Option<&'static FontRef<'static>> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
}

/// Advance width of `text` at font size `size` (plotters' scale: the font's
/// ascent-to-descent height is `size` pixels), with kerning.
pub(super) fn text_width(text: &str, size: f64) -> f64 {
    let Some(face) = face() else { return 0.0 };
    let font = face.as_scaled(size as f32);
    let mut w = 0.0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            w += font.kern(p, id);
        }
        w += font.h_advance(id);
        prev = Some(id);
    }
    f64::from(w)
}

/// `1.24 × em / height` of the embedded font (see [`draw_label`]).
pub(super) fn svg_em_fix() -> f64 {
    face()
        .and_then(|f| Some(f.units_per_em()? / f.height_unscaled()))
        .map(|r| 1.24 * f64::from(r))
        .unwrap_or(1.0)
}

pub(super) fn rich_width(s: &str, size: f64) -> i32 {
    parse_rich(s)
        .iter()
        .map(|(t, sc)| text_width(t, run_size(size, *sc)))
        .sum::<f64>()
        .round() as i32
}

/// A line of label markup to draw.
#[derive(Clone, Copy)]
pub(super) struct Label<'a> {
    text: &'a str,
    size: f64,
    h: HPos,
    /// Rotated a quarter turn, reading upwards.
    vertical: bool,
    colour: RGBColor,
}

impl<'a> Label<'a> {
    pub(super) fn new(text: &'a str, size: f64) -> Label<'a> {
        Label {
            text,
            size,
            h: HPos::Left,
            vertical: false,
            colour: BLACK,
        }
    }
    pub(super) fn align(self, h: HPos) -> Self {
        Label { h, ..self }
    }
    pub(super) fn vertical(self) -> Self {
        Label {
            vertical: true,
            ..self
        }
    }
    pub(super) fn colour(self, colour: RGBColor) -> Self {
        Label { colour, ..self }
    }
}

/// Draws `label` with its baseline through `(along, baseline)`: for
/// horizontal text `along` is x and `baseline` y; for vertical text
/// `along` is y and `baseline` the x of the baseline.
pub(super) fn draw_label<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: Label,
    along: i32,
    baseline: i32,
    s: Sz,
) -> Result<()> {
    let width = f64::from(rich_width(label.text, label.size));
    let mut u = match label.h {
        HPos::Left => 0.0,
        HPos::Center => -width / 2.0,
        HPos::Right => -width,
    };
    for (text, script) in parse_rich(label.text) {
        let sz = run_size(label.size, script);
        let shift = match script {
            Script::Normal => 0.0,
            Script::Sup => -0.40 * label.size,
            Script::Sub => 0.16 * label.size,
        };
        // With a bottom anchor both backends put the baseline about 0.29
        // of the size above the anchor.
        let v = (f64::from(baseline) + shift + 0.29 * sz).round() as i32;
        // The SVG backend writes font-size = size / 1.24, but our widths
        // (and plotters' own layout) take `size` as the font's ascent-to-
        // descent height: scale so that the viewer's em matches.
        let font_size = if s.per_glyph { sz } else { sz * svg_em_fix() };
        let mut style = font(font_size)
            .color(&label.colour)
            .pos(Pos::new(HPos::Left, VPos::Bottom));
        if label.vertical {
            style = style.transform(FontTransform::Rotate270);
        }
        let at = |u: f64| {
            let u = u.round() as i32;
            if label.vertical {
                (v, along - u)
            } else {
                (along + u, v)
            }
        };
        if s.per_glyph {
            // plotters' ab_glyph renderer drops each glyph's left side
            // bearing, which spaces letters unevenly: place them one by one.
            let Some(face) = face() else { continue };
            let font = face.as_scaled(sz as f32);
            let mut prev = None;
            let mut buf = [0u8; 4];
            for c in text.chars() {
                let id = font.glyph_id(c);
                if let Some(p) = prev {
                    u += f64::from(font.kern(p, id));
                }
                prev = Some(id);
                let glyph = id.with_scale(sz as f32);
                if let Some(outline) = face.outline_glyph(glyph) {
                    let lsb = f64::from(outline.px_bounds().min.x);
                    area.draw_text(c.encode_utf8(&mut buf), &style, at(u + lsb))
                        .map_err(draw_err)?;
                }
                u += f64::from(font.h_advance(id));
            }
        } else {
            // SVG viewers drop a text element's leading and trailing
            // spaces: step over them instead.
            let body = text.trim_matches(' ');
            let lead = text.len() - text.trim_start_matches(' ').len();
            u += text_width(&text[..lead], sz);
            area.draw_text(body, &style, at(u)).map_err(draw_err)?;
            u += text_width(&text[lead..], sz);
        }
    }
    Ok(())
}
