//! `shearjam reproduce` end to end on its tiny preset (seconds): the sweep is
//! planned, run, collected, fitted and drawn, and report.md ties them
//! together; a second invocation redoes nothing.

use shearjam_tests::cli;

#[test]
fn reproduce_tiny_writes_the_report_and_resumes_without_redoing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("repro");
    let o = cli!()
        .args([
            "reproduce",
            "--preset",
            "tiny",
            "--jobs",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## Fitted exponents",
        "## Figures",
        "## What differs from the paper",
        "wall time",
        "0.8415",
        // The later literature beside the paper's values and ours.
        "later work (2011-2020, fixed strain rate)",
        "rho_J ≈ 0.8434 [a]",
        "nu ≈ 1 [c] (checked)",
        "2004.09311",
        "1010.5885",
        "not checked",
        "window error",
    ] {
        assert!(
            report.contains(needle),
            "report.md lacks {needle:?}:\n{report}"
        );
    }
    let table = std::fs::read_to_string(out.join("sweep/summary.csv")).unwrap();
    assert_eq!(
        table.lines().count(),
        1 + 15,
        "15 points and a header:\n{table}"
    );
    for fig in ["fig1a.png", "fig1a.svg", "fig2.png", "fig2.csv"] {
        let len = std::fs::metadata(out.join("figures").join(fig))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(len > 0, "figures/{fig} missing or empty");
    }
    // Running it again finds every point done and rewrites only the report.
    let before = std::fs::read(out.join("sweep/summary.csv")).unwrap();
    let o = cli!()
        .args([
            "reproduce",
            "--preset",
            "tiny",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(out.join("sweep/summary.csv")).unwrap(),
        before
    );
    // Another preset into the same directory is refused.
    let o = cli!()
        .args(["reproduce", "--quick", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// `reproduce --out` follows the one `--out` rule (a new or empty folder,
/// or its own reproduction), and every argument is checked before anything
/// is written: `/`, a folder of the user's files, `--jobs 0` and a seed out
/// of range are refused in one line, exit 2, with nothing written.
#[test]
fn reproduce_refuses_folders_not_its_own_and_bad_arguments_before_writing() {
    let tmp = tempfile::tempdir().unwrap();
    let refused = |args: &[&str], words: &[&str]| {
        let o = cli!().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: expected {w:?} in {err}");
        }
    };
    let root_before: Vec<_> = std::fs::read_dir("/")
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    refused(
        &["reproduce", "--preset", "tiny", "--out", "/"],
        &["root folder"],
    );
    let root_after: Vec<_> = std::fs::read_dir("/")
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(root_before, root_after, "reproduce wrote into /");

    let mine = tmp.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "my notes").unwrap();
    refused(
        &[
            "reproduce",
            "--preset",
            "tiny",
            "--out",
            mine.to_str().unwrap(),
        ],
        &["notes.txt", "did not write"],
    );
    let names: Vec<_> = std::fs::read_dir(&mine)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("notes.txt")]);

    let fresh = tmp.path().join("fresh");
    let f = fresh.to_str().unwrap();
    refused(
        &["reproduce", "--preset", "tiny", "--jobs", "0", "--out", f],
        &["--jobs 0"],
    );
    refused(
        &[
            "reproduce",
            "--preset",
            "tiny",
            "--seed",
            "18446744073709551615",
            "--out",
            f,
        ],
        &["--seed", "9223372036854775807"],
    );
    assert!(!fresh.exists(), "a refused reproduce made its folder");
}
