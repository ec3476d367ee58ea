//! A new user's first hour: the default run passes its own checks and gives
//! the figures the README quotes; the provenance every result records; the
//! shell completions and the man page; the small sweep's messages and
//! status; `plot run`'s panels and its CSV.

use serde_json::Value;
use shearjam_tests::{cli, stderr};
use std::path::Path;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The text between every `<!-- NAME -->` and its `<!-- /NAME -->` in `doc`.
fn marked(doc: &str, name: &str) -> Vec<String> {
    let (open, close) = (format!("<!-- {name} -->"), format!("<!-- /{name} -->"));
    let mut out = Vec::new();
    let mut rest = doc;
    while let Some(i) = rest.find(&open) {
        let after = &rest[i + open.len()..];
        let j = after.find(&close).expect("a marker is closed");
        out.push(after[..j].split_whitespace().collect::<Vec<_>>().join(" "));
        rest = &after[j..];
    }
    out
}

/// `shearjam run --out DIR` on its defaults, as the README's first run.
#[test]
fn the_default_run_passes_its_own_checks_with_the_readme_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("first");
    let o = cli!()
        .args(["run", "--quiet", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("checks failed"), "the default run: {err}");
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["error_converged"], Value::Bool(true), "{s}");
    assert_eq!(s["stationary"], Value::Bool(true), "{s}");
    let f = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k} in {s}"));

    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let quoted = marked(&readme, "first-run").join(" | ");
    assert!(
        !quoted.is_empty(),
        "README.md has no <!-- first-run --> marker"
    );
    for figure in [
        format!("strain {:.1}", f("strain")),
        format!("inv_eta = {:.3} ± {:.3}", f("inv_eta"), f("inv_eta_err")),
        format!("{} steps", s["steps"]),
        format!("{:.1e}", f("power_balance_rel")),
        "its own checks passed".to_string(),
    ] {
        assert!(
            quoted.contains(&figure),
            "README.md's first run says {quoted:?}, the run gives {figure:?}"
        );
    }
}

/// `--version`, `summary.json`, `run.log` and the sweep table name the
/// build (commit or "unknown", tree state, profile) and what ran (the
/// step's instruction set, the force loop, the threads).
#[test]
fn every_result_names_its_build_and_what_ran() {
    let o = cli!().arg("--version").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let version = String::from_utf8_lossy(&o.stdout).into_owned();
    let commit = shearjam::provenance::COMMIT;
    let short = &commit[..commit.len().min(12)];
    assert!(
        version.starts_with(&format!(
            "shearjam {} (commit {short}, ",
            env!("CARGO_PKG_VERSION")
        )),
        "{version}"
    );
    assert!(
        version.contains(" tree, debug build); step compiled for ")
            || version.contains(" tree, release build); step compiled for "),
        "{version}"
    );
    assert_eq!(version.lines().count(), 1, "{version}");

    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("plan.toml");
    std::fs::write(
        &plan,
        "[run]\nn = 24\nstrain = 0.3\ntransient = 0.1\n[grid]\nsigma = [2e-3]\n",
    )
    .unwrap();
    let dir = tmp.path().join("sweep");
    for args in [
        vec![
            "sweep",
            "plan",
            plan.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
        vec!["sweep", "run", dir.to_str().unwrap()],
        vec!["sweep", "collect", dir.to_str().unwrap()],
    ] {
        let o = cli!().args(&args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
    let point = shearjam_tests::point_dirs(&dir).remove(0);
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(point.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["commit"], commit, "{s}");
    assert_eq!(
        s["dirty"],
        serde_json::to_value(shearjam::provenance::dirty()).unwrap()
    );
    assert!(
        ["debug", "release"].contains(&s["build_profile"].as_str().unwrap()),
        "{s}"
    );
    assert!(
        ["baseline", "avx2", "avx512"].contains(&s["isa"].as_str().unwrap()),
        "{s}"
    );
    assert_eq!(s["forces"], "half", "{s}");
    assert_eq!(s["threads"], 1, "{s}");
    let log = std::fs::read_to_string(point.join("run.log")).unwrap();
    assert!(
        log.starts_with(&format!("shearjam {}", shearjam::provenance::build())),
        "{log}"
    );
    for line in [
        "threads 1",
        "forces half",
        &format!("isa {}", s["isa"].as_str().unwrap()),
    ] {
        assert!(
            log.lines().any(|l| l == line),
            "run.log has no {line:?}: {log}"
        );
    }
    let table = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
    let mut rows = table.lines().map(|l| l.split(',').collect::<Vec<_>>());
    let header = rows.next().unwrap();
    let row = rows.next().unwrap();
    for key in ["commit", "build_profile", "isa", "forces", "threads"] {
        let i = header
            .iter()
            .position(|h| *h == key)
            .unwrap_or_else(|| panic!("no {key} column"));
        let want = match &s[key] {
            Value::String(v) => v.clone(),
            v => v.to_string(),
        };
        assert_eq!(row[i], want, "{key}");
    }
}

/// A sweep point whose own checks fail says so once, on the sweep's line
/// that names it (with `--jobs 2` the run's own warning, without a name,
/// came in between too).
#[test]
fn a_failing_point_s_checks_are_said_once_with_its_id() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("plan.toml");
    // Far too short to converge: every point's checks fail.
    std::fs::write(
        &plan,
        "[run]\nn = 24\nstrain = 0.2\ntransient = 0.1\n[grid]\nsigma = [2e-3, 3e-3]\n",
    )
    .unwrap();
    let dir = tmp.path().join("sweep");
    let o = cli!()
        .args([
            "sweep",
            "plan",
            plan.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cli!()
        .args(["sweep", "run", dir.to_str().unwrap(), "--jobs", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let all = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(!all.contains("this run's own checks failed"), "{all}");
    let failed: Vec<&str> = all
        .lines()
        .filter(|l| l.contains("CHECKS FAILED"))
        .collect();
    assert_eq!(failed.len(), 2, "{all}");
    for p in shearjam_tests::point_dirs(&dir) {
        let id = p.file_name().unwrap().to_str().unwrap().to_string();
        assert_eq!(
            failed.iter().filter(|l| l.contains(&id)).count(),
            1,
            "{id}: {all}"
        );
    }
}

/// `shearjam completions bash|zsh|fish` prints a completion script that
/// knows the subcommands; `shearjam man` a roff page; a shell it does not
/// know is refused in one line with the accepted ones.
#[test]
fn completions_and_the_man_page() {
    for (shell, mark) in [
        ("bash", "_shearjam()"),
        ("zsh", "#compdef shearjam"),
        ("fish", "complete -c shearjam"),
    ] {
        let o = cli!().args(["completions", shell]).output().unwrap();
        assert!(o.status.success(), "{shell}: {}", stderr(&o));
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains(mark), "{shell}: {text}");
        for sub in ["run", "sweep", "reproduce", "plot"] {
            assert!(text.contains(sub), "{shell} completion lacks {sub}");
        }
    }
    let o = cli!().arg("man").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let page = String::from_utf8_lossy(&o.stdout);
    assert!(
        page.contains(".TH shearjam 1") || page.contains(".TH SHEARJAM 1"),
        "{page}"
    );
    assert!(page.contains("reproduce"), "{page}");
    let o = cli!().args(["completions", "tcsh"]).output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for w in ["tcsh", "bash", "zsh", "fish"] {
        assert!(err.contains(w), "completions tcsh: no {w:?} in {err:?}");
    }
}

/// CITATION.cff (CFF 1.2.0) cites the program and the paper; the
/// workspace names no placeholder repository; CHANGELOG.md is there.
#[test]
fn citation_changelog_and_no_placeholder_repository() {
    let cff = std::fs::read_to_string(root().join("CITATION.cff")).unwrap();
    for want in [
        "cff-version: 1.2.0",
        "preferred-citation:",
        "references:",
        "doi: 10.1103/PhysRevLett.99.178001",
        "start: 178001",
        "volume: 99",
        "year: 2007",
    ] {
        assert!(cff.contains(want), "CITATION.cff lacks {want:?}");
    }
    let changelog = std::fs::read_to_string(root().join("CHANGELOG.md")).unwrap();
    assert!(changelog.contains("## [Unreleased]") && changelog.contains("keepachangelog.com"));
    for toml in [
        "Cargo.toml",
        "host/Cargo.toml",
        "kernel/Cargo.toml",
        "python/Cargo.toml",
    ] {
        let text = std::fs::read_to_string(root().join(toml)).unwrap();
        assert!(
            !text.contains("example.invalid"),
            "{toml} names a placeholder repository"
        );
    }
}

/// A running point's strain and inverse viscosity show in `sweep status`
/// within seconds, long before its first periodic checkpoint (60 s): its
/// `progress.json` is written every 2 s of wall time.
#[test]
fn a_running_point_shows_its_strain_progress() {
    use std::time::{Duration, Instant};
    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("plan.toml");
    std::fs::write(
        &plan,
        "[run]\nn = 64\nstrain = 1000\ntransient = 0.01\n[grid]\nsigma = [2e-3]\n",
    )
    .unwrap();
    let dir = tmp.path().join("sweep");
    let o = cli!()
        .args([
            "sweep",
            "plan",
            plan.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mut child = cli!()
        .args(["sweep", "run", dir.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let line = loop {
        let o = cli!()
            .args(["sweep", "status", dir.to_str().unwrap()])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        let shown = text
            .lines()
            .find(|l| l.split_whitespace().nth(2) == Some("running"))
            .map(|l| l.split_whitespace().map(str::to_owned).collect::<Vec<_>>())
            .filter(|c| {
                let done = c[3].split('/').next().and_then(|d| d.parse::<f64>().ok());
                done.is_some_and(|d| d > 0.0) && c[5].parse::<f64>().is_ok()
            });
        if let Some(c) = shown {
            break c;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended: {text}"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "no strain progress shown for the running point after 40 s:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(250));
    };
    assert!(line[3].ends_with("/1000"), "{line:?}");
    assert!(line[6] != "?" && line[6] != "-", "an ETA: {line:?}");
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    child.wait().unwrap();
}
