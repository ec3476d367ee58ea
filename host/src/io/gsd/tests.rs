//! The GSD tests: round trips, static chunks written again when they change,
//! growth on append, the log-name rule, truncation, and bad files that are
//! errors, not panics.

use super::*;

/// A small bidisperse snapshot with awkward coordinates.
fn snap(n: usize, gamma: f64, step: u64) -> Snapshot {
    let (lx, ly) = (7.25, 5.5);
    let mut x = Vec::new();
    let mut y = Vec::new();
    let mut radius = Vec::new();
    for i in 0..n {
        let t = i as f64 * 0.618_033_988_749_895;
        x.push((t * lx).rem_euclid(lx));
        y.push(((t * 1.7 + 0.1) * ly).rem_euclid(ly));
        radius.push(if i % 3 == 0 { 0.7 } else { 0.5 });
    }
    x[0] = 0.0;
    y[0] = ly - 1e-12; // next to the top edge
    Snapshot {
        lx,
        ly,
        gamma,
        strain: gamma + 3.0 + 0.1,
        time: step as f64 * 0.01,
        step,
        x,
        y,
        radius,
        log: vec![
            ("sigma".into(), 1e-4),
            ("energy_per_particle".into(), 1e-20),
        ],
    }
}

/// Periodic distance along one axis.
fn pdist(a: f64, b: f64, l: f64) -> f64 {
    let d = (a - b).rem_euclid(l);
    d.min(l - d)
}

fn assert_close(orig: &Snapshot, back: &Snapshot) {
    assert_eq!(back.lx, orig.lx as f32 as f64);
    assert_eq!(back.ly, orig.ly as f32 as f64);
    assert_eq!(back.gamma, orig.gamma);
    assert_eq!(back.strain, orig.strain);
    assert_eq!(back.time, orig.time);
    assert_eq!(back.step, orig.step);
    assert_eq!(back.log, orig.log);
    assert_eq!(back.x.len(), orig.x.len());
    let tol = 4.0 * f64::from(f32::EPSILON) * (orig.lx + orig.ly);
    for i in 0..orig.x.len() {
        // The lab y and the sheared x differ only by f32 rounding, modulo the box.
        let dy = pdist(back.y[i], orig.y[i], orig.ly);
        assert!(dy < tol, "y[{i}]: {} vs {}", back.y[i], orig.y[i]);
        let shift = orig.gamma * (back.y[i] - orig.y[i]);
        let dx = pdist(back.x[i] + shift, orig.x[i], orig.lx);
        assert!(dx < tol, "x[{i}]: {} vs {}", back.x[i], orig.x[i]);
        assert!((0.0..back.lx).contains(&back.x[i]));
        assert!((0.0..back.ly).contains(&back.y[i]));
        assert_eq!(back.radius[i], orig.radius[i] as f32 as f64);
    }
}

#[test]
fn round_trip_three_frames() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    let frames = [snap(40, 0.0, 0), snap(40, 0.37, 100), snap(40, -0.49, 200)];
    let mut w = GsdWriter::create(&p, "shearjam test").unwrap();
    for f in &frames {
        w.write_frame(f).unwrap();
    }
    assert_eq!(w.path(), p.as_path());
    let mut r = GsdReader::open(&p).unwrap();
    assert_eq!(r.frames(), 3);
    assert!(r.chunk_names().iter().any(|n| n == "particles/position"));
    assert_eq!(r.application(), "shearjam test");
    assert_eq!(r.schema(), "hoomd");
    for (i, f) in frames.iter().enumerate() {
        assert_close(f, &r.read_snapshot(i as u64).unwrap());
    }
    // Static chunks only in frame 0.
    assert!(r.entry(0, "particles/diameter").is_some());
    assert!(r.entry(1, "particles/diameter").is_none());
    assert!(r.entry(2, "particles/typeid").is_none());
    assert!(r.read_snapshot(3).is_err());
}

#[test]
fn changed_radii_and_n_are_rewritten() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    let mut w = GsdWriter::create(&p, "t").unwrap();
    let a = snap(10, 0.1, 0);
    let mut b = snap(10, 0.2, 1);
    b.radius[1] = 0.6;
    let c = snap(12, 0.3, 2);
    for s in [&a, &b, &c] {
        w.write_frame(s).unwrap();
    }
    let mut r = GsdReader::open(&p).unwrap();
    assert!(r.entry(1, "particles/diameter").is_some());
    assert!(r.entry(1, "particles/typeid").is_some());
    assert!(r.entry(2, "particles/diameter").is_some());
    assert_close(&b, &r.read_snapshot(1).unwrap());
    assert_close(&c, &r.read_snapshot(2).unwrap());
}

#[test]
fn append_after_reopen_and_growth() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    // 40 long log names overflow the initial 1024-byte name list in frame 0;
    // 40 frames of ~50 chunks overflow the initial 128-entry index.
    let with_logs = |k: u64| {
        let mut s = snap(5, 0.01 * k as f64, k);
        for j in 0..40 {
            s.log
                .push((format!("a_rather_long_observable_name_{j}"), (k + j) as f64));
        }
        s
    };
    let mut w = GsdWriter::create(&p, "t").unwrap();
    w.write_frame(&with_logs(0)).unwrap();
    drop(w);
    let mut w = GsdWriter::open_append(&p).unwrap();
    assert_eq!(w.frames(), 1);
    for k in 1..40u64 {
        w.write_frame(&with_logs(k)).unwrap();
        if k == 20 {
            drop(w);
            w = GsdWriter::open_append(&p).unwrap();
            assert_eq!(w.frames(), 21);
        }
    }
    assert!(w.header.namelist_allocated * NAME_UNIT > INITIAL_NAMELIST_BYTES);
    assert!(w.header.index_allocated > INITIAL_INDEX_ENTRIES);
    let mut r = GsdReader::open(&p).unwrap();
    assert_eq!(r.frames(), 40);
    assert!(r.entry(39, "particles/diameter").is_none());
    for k in [0, 7, 39] {
        let s = r.read_snapshot(k).unwrap();
        assert_close(&with_logs(k), &s);
    }
}

#[test]
fn log_names_must_match_frame_0() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    let mut w = GsdWriter::create(&p, "t").unwrap();
    w.write_frame(&snap(5, 0.1, 0)).unwrap();
    let mut s = snap(5, 0.1, 1);
    s.log.push(("new_key".into(), 1.0));
    let e = w.write_frame(&s).unwrap_err().to_string();
    assert!(
        e.contains("same in every frame") && e.contains("new_key"),
        "{e}"
    );
    s.log.clear();
    assert!(w.write_frame(&s).is_err());
    drop(w);
    // The rule survives a reopen; order does not matter.
    let mut w = GsdWriter::open_append(&p).unwrap();
    let mut s = snap(5, 0.1, 1);
    s.log.reverse();
    w.write_frame(&s).unwrap();
    s.log.push(("new_key".into(), 1.0));
    assert!(w.write_frame(&s).is_err());
    assert_eq!(w.frames(), 2);
}

#[test]
fn empty_first_frame_then_particles() {
    // Particle chunk names first appear in frame 1: the in-place name-list append.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    let mut w = GsdWriter::create(&p, "t").unwrap();
    let mut empty = snap(1, 0.0, 0);
    empty.x.clear();
    empty.y.clear();
    empty.radius.clear();
    w.write_frame(&empty).unwrap();
    w.write_frame(&snap(9, 0.2, 1)).unwrap();
    w.write_frame(&snap(9, 0.3, 2)).unwrap();
    let mut r = GsdReader::open(&p).unwrap();
    assert_eq!(
        r.read_snapshot(0).unwrap(),
        Snapshot {
            lx: 7.25,
            ly: 5.5,
            ..empty
        }
    );
    assert_close(&snap(9, 0.2, 1), &r.read_snapshot(1).unwrap());
    assert_close(&snap(9, 0.3, 2), &r.read_snapshot(2).unwrap());
    assert!(r.entry(2, "particles/diameter").is_some());
}

#[test]
fn truncate_then_append() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    let mut w = GsdWriter::create(&p, "t").unwrap();
    for k in 0..5 {
        w.write_frame(&snap(6, 0.1 * k as f64, 10 * k)).unwrap();
    }
    drop(w);
    truncate_frames(&p, 3).unwrap();
    assert_eq!(GsdReader::open(&p).unwrap().frames(), 3);
    let mut w = GsdWriter::open_append(&p).unwrap();
    assert_eq!(w.truncate_to_step(15).unwrap(), 2);
    w.write_frame(&snap(6, 0.25, 99)).unwrap();
    let mut r = GsdReader::open(&p).unwrap();
    assert_eq!(r.frames(), 3);
    assert_eq!(r.read_snapshot(2).unwrap().step, 99);
    assert_eq!(r.read_snapshot(1).unwrap().step, 10);
    // Truncating everything leaves an empty, appendable file.
    truncate_frames(&p, 0).unwrap();
    let mut w = GsdWriter::open_append(&p).unwrap();
    assert_eq!(w.frames(), 0);
    w.write_frame(&snap(6, 0.0, 7)).unwrap();
    let mut r = GsdReader::open(&p).unwrap();
    assert_eq!(r.frames(), 1);
    assert_close(&snap(6, 0.0, 7), &r.read_snapshot(0).unwrap());
}

#[test]
fn garbage_after_last_frame_is_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    let mut w = GsdWriter::create(&p, "t").unwrap();
    for k in 0..3 {
        w.write_frame(&snap(8, 0.1, k)).unwrap();
    }
    drop(w);
    let mut f = OpenOptions::new().append(true).open(&p).unwrap();
    f.write_all(&[0xAB; 5000]).unwrap();
    drop(f);
    let mut r = GsdReader::open(&p).unwrap();
    assert_eq!(r.frames(), 3);
    r.read_snapshot(2).unwrap();
    // Appending after the garbage works too.
    let mut w = GsdWriter::open_append(&p).unwrap();
    w.write_frame(&snap(8, 0.2, 3)).unwrap();
    assert_eq!(GsdReader::open(&p).unwrap().frames(), 4);
}

#[test]
fn bad_files_are_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.gsd");
    std::fs::write(&p, b"hello, not a gsd file").unwrap();
    assert!(matches!(GsdReader::open(&p), Err(GsdError::NotGsd { .. })));
    std::fs::write(&p, vec![0u8; 4096]).unwrap();
    assert!(matches!(GsdReader::open(&p), Err(GsdError::NotGsd { .. })));

    let mut w = GsdWriter::create(&p, "t").unwrap();
    w.write_frame(&snap(8, 0.1, 0)).unwrap();
    drop(w);
    let good = std::fs::read(&p).unwrap();
    // Every prefix of the file is an error or a valid read, never a panic.
    for cut in (0..good.len()).step_by(7) {
        std::fs::write(&p, &good[..cut]).unwrap();
        if let Ok(mut r) = GsdReader::open(&p) {
            for f in 0..r.frames() {
                let _ = r.read_snapshot(f);
            }
        }
    }
    // Flipping header and index bytes.
    let mut state = 0x1234_5678_u64;
    for _ in 0..500 {
        let mut bad = good.clone();
        for _ in 0..4 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let at = (state >> 33) as usize % (HEADER_SIZE as usize + 24 * 32);
            bad[at] = (state >> 20) as u8;
        }
        std::fs::write(&p, &bad).unwrap();
        if let Ok(mut r) = GsdReader::open(&p) {
            for f in 0..r.frames().min(4) {
                let _ = r.read_snapshot(f);
            }
        }
    }
    // A huge index claim is an error.
    let mut bad = good.clone();
    bad[16..24].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&p, &bad).unwrap();
    let err = GsdReader::open(&p).unwrap_err();
    assert!(matches!(err, GsdError::Corrupt { .. }), "{err}");
    assert!(err.to_string().contains("index"), "{err}");
}

#[test]
fn invalid_snapshots_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = GsdWriter::create(dir.path().join("t.gsd"), "t").unwrap();
    let mut s = snap(4, 0.0, 0);
    s.radius.pop();
    assert!(matches!(
        w.write_frame(&s),
        Err(GsdError::InvalidSnapshot(_))
    ));
    let mut s = snap(4, 0.0, 0);
    s.log.push(("time".into(), 1.0));
    assert!(matches!(
        w.write_frame(&s),
        Err(GsdError::InvalidSnapshot(_))
    ));
    let mut s = snap(4, 0.0, 0);
    s.x[1] = f64::NAN;
    assert!(w.write_frame(&s).is_err());
    assert_eq!(w.frames(), 0);
    w.write_frame(&snap(4, 0.0, 0)).unwrap();
    assert_eq!(w.frames(), 1);
}
