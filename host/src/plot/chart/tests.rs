//! The chart toolkit's tests: number formats, label markup, ticks, clipping
//! and the embedded font's coverage of every label.

use super::*;

#[test]
fn numbers_format_for_labels() {
    assert_eq!(superscript(-4), "⁻⁴");
    assert_eq!(superscript(12), "¹²");
    assert_eq!(fmt_sci(1e-5), "10⁻⁵");
    assert_eq!(fmt_sci(2.5e-4), "2.5×10⁻⁴");
    assert_eq!(fmt_sci(0.0012), "1.2×10⁻³");
    assert_eq!(fmt_sci(9.999e-3), "10⁻²");
    assert_eq!(sig(0.000123456, 3), "0.000123");
}

#[test]
fn markup_splits_into_runs() {
    let runs = parse_rich("|ρ − ρ_{c}|^{−β} η^{−1}");
    assert_eq!(
        runs,
        vec![
            ("|ρ − ρ".to_string(), Script::Normal),
            ("c".to_string(), Script::Sub),
            ("|".to_string(), Script::Normal),
            ("−β".to_string(), Script::Sup),
            (" η".to_string(), Script::Normal),
            ("−1".to_string(), Script::Sup),
        ]
    );
    assert_eq!(
        parse_rich("a^b_c"),
        vec![("a^b_c".to_string(), Script::Normal)]
    );
}

#[test]
fn log_ticks_label_decades_or_finer() {
    let ax = Axis::log("y");
    let (major, minor) = ticks(&ax, (-5.2, -1.9));
    assert_eq!(major, vec![-5.0, -4.0, -3.0, -2.0]);
    assert!(minor.len() > 20);
    assert_eq!(tick_label(&ax, -4.0, 1.0), "10⁻⁴");
    // Less than a decade: 1-2-5 multiples, labelled with a mantissa.
    let (major, _) = ticks(&ax, (-3.9, -3.1));
    assert!(major.len() >= 2, "{major:?}");
    let labels: Vec<String> = major.iter().map(|t| tick_label(&ax, *t, 0.3)).collect();
    assert!(labels.contains(&"2×10⁻⁴".to_string()), "{labels:?}");
    // Two decades near 1: 1-2-5 ticks as plain numbers.
    let (major, _) = ticks(&ax, (-0.5, 1.2));
    let labels: Vec<String> = major
        .iter()
        .map(|t| tick_label(&ax, *t, major[1] - major[0]))
        .collect();
    assert_eq!(labels, ["0.5", "1", "2", "5", "10"]);
    // Many decades: every other one.
    let (major, minor) = ticks(&ax, (-12.0, 2.0));
    assert!(major.len() <= 8 && major.len() >= 4, "{major:?}");
    assert!(minor.is_empty());
}

#[test]
fn linear_ticks_are_nice() {
    let ax = Axis::lin("x");
    let (major, _) = ticks(&ax, (0.78, 0.86));
    assert!(major.len() >= 4, "{major:?}");
    assert_eq!(tick_label(&ax, major[0], major[1] - major[0]), "0.78");
    assert_eq!(tick_label(&ax, -0.5, 0.5), "−0.5");
    assert_eq!(tick_label(&ax, -1e-17, 0.5), "0.0");
}

#[test]
fn segments_clip_to_the_box() {
    let c = clip_segment((-1.0, -1.0), (2.0, 2.0), (0.0, 1.0), (0.0, 1.0)).unwrap();
    assert!((c.0 .0).abs() < 1e-12 && (c.1 .1 - 1.0).abs() < 1e-12);
    assert!(clip_segment((-1.0, 5.0), (2.0, 5.0), (0.0, 1.0), (0.0, 1.0)).is_none());
}

#[test]
fn the_font_covers_every_label_character() {
    use ab_glyph::{Font, FontRef};
    let font = FontRef::try_from_slice(FONT_BYTES).unwrap();
    let labels = "σρηξβΔνgx()/|−^{}_ ⁰¹²³⁴⁵⁶⁷⁸⁹⁻×±=,.:<>0123456789NabcdefghijklmnopqrstuvwxyzI";
    for c in labels.chars() {
        assert_ne!(font.glyph_id(c).0, 0, "the font has no glyph for {c:?}");
    }
}
