//! The bodies of the host's fuzz targets: the readers of what a user hands
//! shearjam (a configuration or sweep file, a start file in XYZ or GSD, a
//! checkpoint). Each takes arbitrary bytes and must return an error or a
//! value, never panic, hang or allocate without bound; every error is one
//! line; whatever is accepted reads back the same after it is written.
//!
//! The fuzz targets in `fuzz/fuzz_targets/` call these, and the normal test
//! suite compiles this file too (tests/src/lib.rs) and replays every input
//! kept under `fuzz/regressions/<target>/` (tests/fuzz_corpus.rs).

use std::path::Path;

use shearjam::checkpoint;
use shearjam::io::gsd::GsdReader;
use shearjam::io::snapshot::validate_snapshot;
use shearjam::io::xyz;
use shearjam::run::RunState;

/// At most this many frames of a GSD file are decoded per input.
const MAX_FRAMES: u64 = 16;
/// Sweeps of more points than this are parsed but not expanded (a plan of
/// the full 100000 points is valid and slow, not a finding).
const MAX_EXPANDED_POINTS: usize = 512;

fn one_line(what: &str, e: &dyn std::fmt::Display) {
    let m = e.to_string();
    assert!(
        !m.contains('\n'),
        "{what}: a message of more than one line: {m:?}"
    );
    assert!(!m.is_empty(), "{what}: an empty message");
}

/// The configuration parser: TOML text to a resolved, validated `RunConfig`
/// (and the sweep language on the same text). An accepted configuration
/// written as `config.toml` must load again to the same configuration.
pub fn config(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    match shearjam::config::load_str(text, "fuzz.toml", &[]) {
        Ok(r) => {
            let toml = r.config.to_toml();
            let again = shearjam::config::load_str(&toml, "config.toml", &[]).unwrap_or_else(|e| {
                panic!("an accepted configuration does not load again: {e}\n{toml}")
            });
            assert_eq!(
                again.config.to_toml(),
                toml,
                "config.toml does not read back the same"
            );
        }
        Err(e) => one_line("config", &e),
    }
    match shearjam::sweep::parse(text, "fuzz-sweep.toml") {
        Ok(s) => {
            if s.points().is_some_and(|p| p <= MAX_EXPANDED_POINTS) {
                if let Err(e) = shearjam::sweep::expand(&s, Path::new("/nonexistent/fuzz")) {
                    one_line("sweep expand", &e);
                }
            }
        }
        Err(e) => one_line("sweep", &e),
    }
}

/// The checkpoint reader: bytes to a run's state or an error. The first
/// byte picks how the rest is used: as a whole file (odd), or as a payload
/// framed with a valid header and CRC (even), so that the payload's decoder
/// is reached too.
pub fn checkpoint(bytes: &[u8]) {
    let Some((&mode, rest)) = bytes.split_first() else {
        return;
    };
    let path = Path::new("fuzz/checkpoint");
    let image = if mode & 1 == 1 {
        rest.to_vec()
    } else {
        let kind = if mode & 2 == 0 { "run/f64" } else { "run/f32" };
        checkpoint::frame(path, kind, rest).expect("a short kind frames")
    };
    match checkpoint::decode_any::<RunState>(path, &["run/f64", "run/f32"], &image) {
        Ok((state, _, kind)) => {
            // What decodes encodes back to the same bytes (the payload
            // consumed every byte, and postcard is canonical for what it
            // writes).
            let again = checkpoint::encode(path, &kind, &state).expect("a decoded state encodes");
            let (back, _, _) =
                checkpoint::decode_any::<RunState>(path, &["run/f64", "run/f32"], &again)
                    .expect("an encoded state decodes");
            let again2 = checkpoint::encode(path, &kind, &back).expect("a decoded state encodes");
            assert_eq!(again, again2, "a checkpoint does not read back the same");
        }
        Err(e) => one_line("checkpoint", &e),
    }
}

/// The extended-XYZ reader (start files): every frame parses or the text is
/// refused in one line; a valid snapshot written back reads back exactly.
pub fn xyz(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    match xyz::parse_xyz_frames(text) {
        Ok(frames) => {
            for s in frames {
                if validate_snapshot(&s).is_err() {
                    continue;
                }
                let mut out = Vec::new();
                xyz::write_xyz(&mut out, &s).expect("a valid snapshot writes");
                let text = String::from_utf8(out).expect("written XYZ is UTF-8");
                let back = xyz::parse_xyz(&text)
                    .unwrap_or_else(|e| panic!("written XYZ does not read back: {e}\n{text}"));
                assert_eq!(back.x.len(), s.x.len());
                let same =
                    |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits());
                assert!(
                    same(&back.x, &s.x) && same(&back.y, &s.y) && same(&back.radius, &s.radius),
                    "written XYZ does not read back exactly\n{text}"
                );
                assert_eq!(back.lx.to_bits(), s.lx.to_bits());
                assert_eq!(back.ly.to_bits(), s.ly.to_bits());
            }
        }
        Err(e) => one_line("xyz", &e),
    }
}

/// The GSD reader (start files; the run's own trajectory on resume): the
/// layout is validated or refused, and each frame decodes to a snapshot or
/// is refused, in one line.
pub fn gsd(bytes: &[u8]) {
    let mut r = match GsdReader::from_bytes(bytes.to_vec(), "fuzz.gsd") {
        Ok(r) => r,
        Err(e) => return one_line("gsd open", &e),
    };
    let _ = (
        r.application().len(),
        r.schema().len(),
        r.chunk_names().len(),
    );
    let frames = r.frames();
    for f in (0..frames.min(MAX_FRAMES)).chain(frames.checked_sub(1)) {
        if let Err(e) = r.step(f) {
            one_line("gsd step", &e);
        }
        match r.read_snapshot(f) {
            Ok(s) => {
                let _ = validate_snapshot(&s);
            }
            Err(e) => one_line("gsd frame", &e),
        }
    }
    if let Err(e) = r.read_snapshot(frames) {
        one_line("gsd frame past the end", &e);
    } else {
        panic!("frame {frames} of {frames} read");
    }
}
