//! `shearjam plot` end to end on a small synthetic sweep: all five figures as
//! SVG and PNG with their CSVs, what the CSVs hold (jammed points left out,
//! the collapse's scaled numbers), the figures a missing fit skips, the
//! one-line refusals of missing inputs, and no system font libraries linked.

use shearjam::plot::{plot_all, FIGURES};
use shearjam::table::read_table;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output, Stdio};

const RHO_C: f64 = 0.84;
const BETA: f64 = 1.6;
const DELTA: f64 = 1.2;
const NU: f64 = 0.6;

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shearjam-test-cli"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("the binary runs")
}

/// A point of the synthetic sweep.
struct P {
    n: usize,
    rho: f64,
    sigma: f64,
    jammed: bool,
    /// The run gave no inv_eta (but did not jam).
    empty: bool,
}

/// The scaling form with a simple crossover function on each branch.
fn inv_eta(rho: f64, sigma: f64) -> f64 {
    let d = (rho - RHO_C).abs();
    let z = sigma / d.powf(DELTA);
    let f = if rho < RHO_C {
        (1.0 + z).powf(BETA / DELTA)
    } else {
        z.powf(BETA / DELTA) / (1.0 + 1.0 / z)
    };
    d.powf(BETA) * f
}

fn xi(rho: f64, sigma: f64) -> f64 {
    let d = (rho - RHO_C).abs();
    let z = sigma / d.powf(DELTA);
    0.2 / (d.powf(NU) * (1.0 + z).powf(NU / DELTA))
}

fn points() -> Vec<P> {
    let mut v = Vec::new();
    for &n in &[64usize, 256] {
        for &rho in &[0.80, 0.82, 0.83, 0.85, 0.86] {
            for &sigma in &[1e-5, 1e-4, 1e-3] {
                // Above rho_c the smallest stress jams; one small-N point
                // below rho_c jams too; one point has no inv_eta.
                let jammed =
                    (rho > RHO_C && sigma < 1e-4) || (n == 64 && rho == 0.83 && sigma == 1e-5);
                let empty = n == 256 && rho == 0.82 && sigma == 1e-3;
                v.push(P {
                    n,
                    rho,
                    sigma,
                    jammed,
                    empty,
                });
            }
        }
    }
    v
}

/// Writes the sweep (summary.csv, points/<id>/gx.csv) and a fit JSON.
fn write_sweep(dir: &Path, with_nu: bool) {
    write_sweep_of(dir, with_nu, &points());
}

/// [`write_sweep`] with the given points.
fn write_sweep_of(dir: &Path, with_nu: bool, points: &[P]) {
    let mut csv = String::from(
        "index,id,dir,n,rho,sigma,inv_eta,inv_eta_err,xi,xi_err,jammed,stationary,lx,ly\n",
    );
    for (i, p) in points.iter().enumerate() {
        let id = format!("p{i:03}");
        let rel = format!("points/{id}");
        std::fs::create_dir_all(dir.join(&rel)).unwrap();
        let (ie, iee, x, xe) = if p.jammed || p.empty {
            (String::new(), String::new(), String::new(), String::new())
        } else {
            let v = inv_eta(p.rho, p.sigma);
            let l = xi(p.rho, p.sigma);
            (
                format!("{v:e}"),
                format!("{:e}", 0.05 * v),
                format!("{l:e}"),
                format!("{:e}", 0.05 * l),
            )
        };
        csv.push_str(&format!(
            "{i},{id},{rel},{},{},{:e},{ie},{iee},{x},{xe},{},true,10,10\n",
            p.n, p.rho, p.sigma, p.jammed
        ));
        if !(p.jammed || p.empty) {
            // g(x)/g(0) with its minimum at x = xi; the last bin undefined.
            let l = xi(p.rho, p.sigma);
            let mut g = String::from("x,g,err\n");
            for k in 0..20 {
                let x = 0.25 + 0.5 * k as f64;
                let v = (1.0 - 2.0 * x / l) * (-2.0 * x / l).exp();
                g.push_str(&format!("{x:e},{v:e},{:e}\n", 0.01));
            }
            g.push_str("1.025e1,,\n");
            std::fs::write(dir.join(&rel).join("gx.csv"), g).unwrap();
        }
    }
    std::fs::write(dir.join("summary.csv"), csv).unwrap();
    let used: Vec<usize> = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.n == 256 && !p.jammed && !p.empty && p.sigma > 1e-5)
        .map(|(i, _)| i)
        .collect();
    let nu = if with_nu {
        format!(r#"{{"value": {NU}, "err": 0.05}}"#)
    } else {
        "null".into()
    };
    let fit = format!(
        r#"{{"rho_c": {{"value": {RHO_C}, "err": 0.001}},
            "beta": {{"value": {BETA}, "err": 0.08}},
            "delta": {{"value": {DELTA}, "err": 0.05}},
            "nu": {nu},
            "quality": 0.5, "used": {used:?},
            "excluded": [[0, "finite size"]], "n_bootstrap": 100}}"#
    );
    std::fs::write(dir.join("fit.json"), fit).unwrap();
}

fn csv_rows(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("").to_string();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

fn svg_size(svg: &str) -> (f64, f64) {
    let attr = |name: &str| -> f64 {
        let key = format!("{name}=\"");
        let at = svg.find(&key).expect("svg size") + key.len();
        svg[at..].split('"').next().unwrap().parse().unwrap()
    };
    (attr("width"), attr("height"))
}

#[test]
fn plot_writes_all_figures_with_their_data() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep(&sweep, true);
    let figs = tmp.path().join("figs");
    let o = run(&[
        "plot",
        sweep.to_str().unwrap(),
        "--fit",
        sweep.join("fit.json").to_str().unwrap(),
        "--out",
        figs.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "plot failed: {}{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The note counts what was left out: the jammed points (two densities
    // above rho_c at sigma = 1e-5 at each N, plus one) and one without
    // inv_eta.
    let n_jammed = points().iter().filter(|p| p.jammed).count();
    assert!(
        stdout.contains(&format!("{n_jammed} jammed and 1 without")),
        "{stdout}"
    );

    let labels: [(&str, &[&str]); 5] = [
        ("fig1a", &["ρ", "η", "N = 64", "N = 256", "σ = 10⁻⁵"]),
        ("fig1b", &["ρ", "η", "slope β"]),
        ("fig2", &["σ", "η", "ρ = 0.800", "β/Δ"]),
        ("fig3", &["σ / |ρ − ρ", "Δ", "−β", "filled: ρ &gt; ρ"]),
        ("fig4", &["ξ", "−ν", "g(x)/g(0)", "ν/Δ"]),
    ];
    for (name, want) in labels {
        let svg_path = figs.join(format!("{name}.svg"));
        let svg = std::fs::read_to_string(&svg_path).unwrap();
        assert!(svg.len() > 1000, "{name}.svg is nearly empty");
        assert!(svg.contains("DejaVu Sans"), "{name}.svg names no font");
        for w in want {
            assert!(svg.contains(w), "{name}.svg has no {w:?}");
        }
        let png_path = figs.join(format!("{name}.png"));
        let png = std::fs::read(&png_path).unwrap();
        assert!(png.len() > 1024, "{name}.png is {} bytes", png.len());
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}.png signature");
        let img = image::load_from_memory_with_format(&png, image::ImageFormat::Png)
            .unwrap_or_else(|e| panic!("{name}.png does not decode: {e}"));
        let (w, h) = svg_size(&svg);
        assert_eq!(
            (img.width() as f64, img.height() as f64),
            ((w * 1.5).round(), (h * 1.5).round()),
            "{name}.png is not 1.5 times the SVG"
        );
        // Not a blank canvas: some pixels are dark (text, markers).
        let dark = img
            .to_rgb8()
            .pixels()
            .filter(|p| p.0.iter().all(|c| *c < 100))
            .count();
        assert!(dark > 2000, "{name}.png has only {dark} dark pixels");
    }
    for csv in [
        "fig1a.csv",
        "fig1b.csv",
        "fig1b_lines.csv",
        "fig2.csv",
        "fig2_lines.csv",
        "fig3.csv",
        "fig3_lines.csv",
        "fig4.csv",
        "fig4_lines.csv",
        "fig4_gx.csv",
    ] {
        assert!(figs.join(csv).is_file(), "no {csv}");
    }

    // The table as the plot saw it.
    let table = read_table(&sweep.join("summary.csv")).unwrap();
    let jammed: BTreeSet<usize> = table
        .iter()
        .filter(|p| p.jammed || p.inv_eta.is_none())
        .map(|p| p.index)
        .collect();

    // fig1a: the smallest sigma, both N, drawable points only.
    let (header, rows) = csv_rows(&figs.join("fig1a.csv"));
    assert_eq!(header, "index,rho,sigma,n,branch,x,y,y_err");
    let expect = points()
        .iter()
        .filter(|p| p.sigma == 1e-5 && !p.jammed && !p.empty)
        .count();
    assert_eq!(rows.len(), expect);

    // fig1b: only below rho_c, x = rho_c - rho.
    let (_, rows) = csv_rows(&figs.join("fig1b.csv"));
    for r in &rows {
        let (rho, x): (f64, f64) = (r[1].parse().unwrap(), r[5].parse().unwrap());
        assert!(rho < RHO_C && (x - (RHO_C - rho)).abs() < 1e-12);
    }

    // fig3: the largest N (256) at every density, no jammed point, the
    // scaled numbers, branches and the fit's use of each point.
    let (header, rows) = csv_rows(&figs.join("fig3.csv"));
    assert_eq!(header, "index,rho,sigma,n,branch,x,y,y_err,used");
    let expect = points()
        .iter()
        .filter(|p| p.n == 256 && !p.jammed && !p.empty)
        .count();
    assert_eq!(rows.len(), expect, "fig3 rows");
    for r in &rows {
        let index: usize = r[0].parse().unwrap();
        assert!(!jammed.contains(&index), "fig3 draws jammed point {index}");
        let (rho, sigma): (f64, f64) = (r[1].parse().unwrap(), r[2].parse().unwrap());
        assert_eq!(r[3], "256");
        assert_eq!(r[4], if rho > RHO_C { "above" } else { "below" });
        let d = (rho - RHO_C).abs();
        let (x, y): (f64, f64) = (r[5].parse().unwrap(), r[6].parse().unwrap());
        assert!((x / (sigma / d.powf(DELTA)) - 1.0).abs() < 1e-9);
        assert!((y / (inv_eta(rho, sigma) * d.powf(-BETA)) - 1.0).abs() < 1e-9);
        let y_err: f64 = r[7].parse().unwrap();
        assert!((y_err / (0.05 * y) - 1.0).abs() < 1e-9);
        assert_eq!(r[8], (sigma > 1e-5).to_string(), "used flag of {index}");
    }

    // fig4: 1/xi scaled with nu; the g(x) panel's curves and xi markers.
    let (_, rows) = csv_rows(&figs.join("fig4.csv"));
    assert_eq!(rows.len(), expect);
    for r in &rows {
        let (rho, sigma): (f64, f64) = (r[1].parse().unwrap(), r[2].parse().unwrap());
        let y: f64 = r[6].parse().unwrap();
        let d = (rho - RHO_C).abs();
        assert!((y / (d.powf(-NU) / xi(rho, sigma)) - 1.0).abs() < 1e-9);
    }
    let (header, rows) = csv_rows(&figs.join("fig4_gx.csv"));
    assert_eq!(header, "index,rho,sigma,n,kind,x,g,g_err");
    let curves: BTreeSet<&str> = rows
        .iter()
        .filter(|r| r[4] == "curve")
        .map(|r| r[0].as_str())
        .collect();
    let markers: Vec<&Vec<String>> = rows.iter().filter(|r| r[4] == "xi").collect();
    assert!((1..=3).contains(&curves.len()), "{curves:?}");
    assert_eq!(markers.len(), curves.len());
    for m in markers {
        // The marker sits at xi, at the curve's minimum (about -1/e^2).
        let (rho, sigma): (f64, f64) = (m[1].parse().unwrap(), m[2].parse().unwrap());
        let (x, g): (f64, f64) = (m[5].parse().unwrap(), m[6].parse().unwrap());
        assert!(rho < RHO_C, "the g(x) curves are taken below rho_c");
        assert!((x - xi(rho, sigma)).abs() < 1e-9);
        assert!((g + (-2f64).exp()).abs() < 0.02, "g(xi) = {g}");
    }
    // Curves hold only defined bins.
    assert!(rows.iter().all(|r| !r[6].is_empty()));

    // The lines CSVs: two end points per line, on the fitted slope.
    let (header, rows) = csv_rows(&figs.join("fig2_lines.csv"));
    assert_eq!(header, "line,x,y");
    assert_eq!(rows.len(), 2);
    let pt = |r: &Vec<String>| -> (f64, f64) {
        let n = r.len();
        (r[n - 2].parse().unwrap(), r[n - 1].parse().unwrap())
    };
    let ((x0, y0), (x1, y1)) = (pt(&rows[0]), pt(&rows[1]));
    let slope = (y1 / y0).ln() / (x1 / x0).ln();
    assert!((slope - BETA / DELTA).abs() < 1e-6, "slope {slope}");
}

#[test]
fn the_g_of_x_inset_is_the_papers_when_the_sweep_has_it() {
    // N = 256 at sigma = 1e-3 has more densities, but N = 1024 at sigma =
    // 1e-4 with rho = 0.830/0.834/0.838 is the paper's inset: it is drawn,
    // and 0.80 (same group) is not.
    let mut pts = points();
    for &rho in &[0.80, 0.83, 0.834, 0.838] {
        pts.push(P {
            n: 1024,
            rho,
            sigma: 1e-4,
            jammed: false,
            empty: false,
        });
    }
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep_of(&sweep, true, &pts);
    let figs = tmp.path().join("figs");
    let fit = sweep.join("fit.json");
    let o = run(&[
        "plot",
        sweep.to_str().unwrap(),
        "--fit",
        fit.to_str().unwrap(),
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, rows) = csv_rows(&figs.join("fig4_gx.csv"));
    let curves: BTreeSet<(String, String, String)> = rows
        .iter()
        .filter(|r| r[4] == "curve")
        .map(|r| (r[1].clone(), r[2].clone(), r[3].clone()))
        .collect();
    let mut rhos: Vec<f64> = curves.iter().map(|c| c.0.parse().unwrap()).collect();
    rhos.sort_by(f64::total_cmp);
    assert_eq!(rhos, [0.83, 0.834, 0.838], "{curves:?}");
    assert!(curves
        .iter()
        .all(|c| c.2 == "1024" && c.1.parse::<f64>().unwrap() == 1e-4));
}

#[test]
fn plot_all_returns_the_files_it_wrote() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep(&sweep, false);
    let table = read_table(&sweep.join("summary.csv")).unwrap();
    let text = std::fs::read_to_string(sweep.join("fit.json")).unwrap();
    let fit: shearjam::table::CollapseFit = serde_json::from_str(&text).unwrap();
    let out = tmp.path().join("figs");
    let files = plot_all(&sweep, &table, Some(&fit), &out).unwrap();
    for f in &files {
        assert!(f.is_file() && f.metadata().unwrap().len() > 0, "{f:?}");
    }
    let on_disk = std::fs::read_dir(&out).unwrap().count();
    assert_eq!(files.len(), on_disk);
    for name in FIGURES {
        for ext in ["svg", "png"] {
            assert!(files.contains(&out.join(format!("{name}.{ext}"))));
        }
    }
    // Without nu, fig4 still has its g(x) panel but no collapse data.
    assert!(!out.join("fig4.csv").exists());
    assert!(out.join("fig4_gx.csv").is_file());
    let svg = std::fs::read_to_string(out.join("fig4.svg")).unwrap();
    assert!(svg.contains("was not fitted"));
}

#[test]
fn without_a_fit_the_fitted_figures_are_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep(&sweep, true);
    let figs = tmp.path().join("figs");
    let o = run(&[
        "plot",
        sweep.to_str().unwrap(),
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    for name in ["fig1a", "fig2"] {
        assert!(figs.join(format!("{name}.png")).is_file());
    }
    for name in ["fig1b", "fig3", "fig4"] {
        assert!(!figs.join(format!("{name}.png")).exists());
        assert!(stdout.contains(&format!("{name} skipped")), "{stdout}");
    }
    // fig2 without rho_c has no branches.
    let (_, rows) = csv_rows(&figs.join("fig2.csv"));
    assert!(rows.iter().all(|r| r[4].is_empty()));
}

#[test]
fn missing_inputs_are_refused_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep(&sweep, true);
    let out = tmp.path().join("figs");
    let (s, o) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    let bad_fit = tmp.path().join("bad.json");
    std::fs::write(&bad_fit, "{\"rho_c\": 1}").unwrap();
    let nowhere = tmp.path().join("nowhere");
    let header_only = tmp.path().join("empty.csv");
    std::fs::write(&header_only, "index,id,dir,n,rho,sigma,inv_eta,jammed\n").unwrap();
    let all_jammed = tmp.path().join("jammed.csv");
    std::fs::write(
        &all_jammed,
        "index,id,dir,n,rho,sigma,inv_eta,jammed\n0,a,points/a,64,0.9,1e-5,,true\n",
    )
    .unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["plot", nowhere.to_str().unwrap(), "--out", o],
            "no such sweep directory",
        ),
        (
            vec!["plot", s, "--table", "nope.csv", "--out", o],
            "--table",
        ),
        (vec!["plot", s, "--fit", "nope.json", "--out", o], "--fit"),
        (
            vec![
                "plot",
                s,
                "--table",
                header_only.to_str().unwrap(),
                "--out",
                o,
            ],
            "no rows",
        ),
        (
            vec![
                "plot",
                s,
                "--table",
                all_jammed.to_str().unwrap(),
                "--out",
                o,
            ],
            "nothing to plot",
        ),
        (
            vec!["plot", s, "--fit", bad_fit.to_str().unwrap(), "--out", o],
            "not a collapse fit",
        ),
    ];
    for (args, want) in cases {
        let r = run(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(want),
            "{args:?}: {err}"
        );
    }
    // Nothing drawn (the all-jammed table leaves an empty folder at most).
    let written = std::fs::read_dir(&out).map(|d| d.count()).unwrap_or(0);
    assert_eq!(written, 0, "a refused plot wrote figures");
}

#[test]
fn the_binary_links_no_system_font_library() {
    let bin = env!("CARGO_BIN_EXE_shearjam-test-cli");
    let Ok(o) = Command::new("ldd").arg(bin).output() else {
        shearjam_tests::skip_or_fail(
            "the_binary_links_no_system_font_library",
            "no ldd on this machine",
        );
        return;
    };
    let libs = String::from_utf8_lossy(&o.stdout).to_lowercase();
    // A static binary links nothing; any other failure of ldd is no answer.
    assert!(
        o.status.success() || String::from_utf8_lossy(&o.stderr).contains("not a dynamic"),
        "ldd {bin} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        !o.status.success() || libs.contains("libc") || libs.contains("statically linked"),
        "ldd listed no libc, so it did not list the libraries:\n{libs}"
    );
    for lib in ["fontconfig", "freetype"] {
        assert!(!libs.contains(lib), "the binary links {lib}:\n{libs}");
    }
}

/// Runs the command line; `None` when it is still running after a minute
/// (it blocked: it is killed).
fn run_or_hang(args: &[&str]) -> Option<Output> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_shearjam-test-cli"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Some(child.wait_with_output().unwrap())
}

/// `plot`'s table and fit, and a sweep's `manifest.csv`, are read through
/// the capped reader: a FIFO is refused at once (it used to block until a
/// writer came), and so is a file over the cap (256 MiB for a table, 1 MiB
/// for the fit; sparse files here, so the test writes nothing big).
#[test]
fn a_fifo_or_an_oversize_table_fit_or_manifest_is_refused_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep(&sweep, true);
    let out = tmp.path().join("figs");
    let (s, o) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    let fifo = tmp.path().join("fifo.csv");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let sparse = |name: &str, len: u64| {
        let p = tmp.path().join(name);
        std::fs::File::create(&p).unwrap().set_len(len).unwrap();
        p
    };
    let huge_table = sparse("huge.csv", (256 << 20) + 1);
    let huge_fit = sparse("huge.json", (1 << 20) + 1);
    let fake = tmp.path().join("fake-sweep");
    std::fs::create_dir(&fake).unwrap();
    assert!(Command::new("mkfifo")
        .arg(fake.join("manifest.csv"))
        .status()
        .unwrap()
        .success());
    let big = tmp.path().join("big-sweep");
    std::fs::create_dir(&big).unwrap();
    std::fs::File::create(big.join("manifest.csv"))
        .unwrap()
        .set_len((256 << 20) + 1)
        .unwrap();
    let f = |p: &Path| p.to_str().unwrap().to_owned();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "plot".into(),
                s.into(),
                "--table".into(),
                f(&fifo),
                "--out".into(),
                o.into(),
            ],
            "a FIFO",
        ),
        (
            vec![
                "plot".into(),
                s.into(),
                "--table".into(),
                f(&huge_table),
                "--out".into(),
                o.into(),
            ],
            "more than the 256 MiB",
        ),
        (
            vec![
                "plot".into(),
                s.into(),
                "--fit".into(),
                f(&fifo),
                "--out".into(),
                o.into(),
            ],
            "a FIFO",
        ),
        (
            vec![
                "plot".into(),
                s.into(),
                "--fit".into(),
                f(&huge_fit),
                "--out".into(),
                o.into(),
            ],
            "more than the 1 MiB",
        ),
        (vec!["sweep".into(), "status".into(), f(&fake)], "a FIFO"),
        (vec!["sweep".into(), "run".into(), f(&fake)], "a FIFO"),
        (
            vec!["sweep".into(), "status".into(), f(&big)],
            "more than the 256 MiB",
        ),
    ];
    for (args, want) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let r = run_or_hang(&args).unwrap_or_else(|| panic!("{args:?} blocked"));
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(want),
            "{args:?}: {err}"
        );
    }
    let written = std::fs::read_dir(&out).map(|d| d.count()).unwrap_or(0);
    assert_eq!(written, 0, "a refused plot wrote figures");
}

/// `shearjam plot run DIR`: a run's time series with the transient marked and
/// the blocking curve of its error bar, as SVG and PNG with the CSVs of the
/// plotted numbers: one plotted row per time-series row, one blocking row per
/// level with the chosen one marked, the transient's legend entry and
/// vertical line at its strain in the SVG. A bad DIR gives one line, exit 2,
/// and writes nothing.
#[test]
fn plot_run_draws_the_time_series_and_the_blocking_curve() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "n=32",
        "--set",
        "rho=0.8",
        "--set",
        "strain=0.6",
        "--set",
        "transient=0.25",
        "--set",
        "sample_every=25",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let figs = tmp.path().join("figs");
    let o = run(&[
        "plot",
        "run",
        dir.to_str().unwrap(),
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ts = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let rows = ts.lines().count() - 1;
    assert!(rows > 10);
    let plotted = std::fs::read_to_string(figs.join("run_timeseries.csv")).unwrap();
    let data: Vec<&str> = plotted
        .lines()
        .skip(1)
        .filter(|l| !l.starts_with('#'))
        .collect();
    assert_eq!(data.len(), rows);
    // The plotted gamma-dot is the time series' column (stress control).
    let first_ts: Vec<&str> = ts.lines().nth(1).unwrap().split(',').collect();
    let first: Vec<&str> = data[0].split(',').collect();
    assert_eq!(
        first[0].parse::<f64>().unwrap(),
        first_ts[1].parse::<f64>().unwrap()
    );
    assert_eq!(
        first[1].parse::<f64>().unwrap(),
        first_ts[2].parse::<f64>().unwrap()
    );
    // Clean CSV: no comment lines; the transient is the `averaged` column.
    assert!(!plotted.lines().any(|l| l.starts_with('#')), "{plotted}");
    assert_eq!(
        plotted.lines().next().unwrap(),
        "strain,gamma_dot,energy_per_particle,contact_number,averaged"
    );
    for row in &data {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), 5, "{row}");
        let strain: f64 = cells[0].parse().unwrap();
        assert_eq!(cells[4], (strain >= 0.25).to_string(), "{row}");
    }
    assert!(
        data.iter().any(|r| r.ends_with(",false")) && data.iter().any(|r| r.ends_with(",true"))
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!("plotted {rows} time-series rows")),
        "{stdout}"
    );
    let blocking = std::fs::read_to_string(figs.join("run_blocking.csv")).unwrap();
    let levels: Vec<&str> = blocking.lines().skip(1).collect();
    assert!(levels.len() >= 4, "{blocking}");
    assert_eq!(
        levels.iter().filter(|l| l.ends_with(",true")).count(),
        1,
        "{blocking}"
    );
    for (k, l) in levels.iter().enumerate() {
        assert!(l.starts_with(&format!("{k},{},", 1u64 << k)), "{l}");
    }
    let svg = std::fs::read_to_string(figs.join("run.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    for want in [
        "end of the transient",
        "error bar of the mean strain rate",
        "chosen: k = ",
        "energy per particle",
        "contact number",
        // Units on every axis (the model's: d, eps, time d^2/(D eps)).
        "strain γ (dimensionless)",
        "U/N (ε)",
        "contacts per particle",
        "error of the mean γ̇ (D ε/d",
    ] {
        assert!(svg.contains(want), "run.svg has no {want:?}");
    }
    let png = std::fs::read(figs.join("run.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    // Bad folders: one line, exit 2, nothing written.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for bad in [tmp.path().join("missing"), empty.clone()] {
        let out = tmp.path().join("nothing");
        let o = run(&[
            "plot",
            "run",
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(bad.to_str().unwrap()), "{err}");
        assert!(!out.exists());
    }
    assert_eq!(std::fs::read_dir(&empty).unwrap().count(), 0);
}

/// A g(x) row with an error of 1e308 made `plot` panic ("capacity
/// overflow": billions of ticks on the stretched axis), and a fit with
/// Delta = 0 or beta = 1e308 drew "beta/Delta = inf" and empty cells. The
/// huge error bar now widens the axis by at most the values' own spread
/// (the figures are written), and such a fit is refused in one line naming
/// the value and the accepted range, before anything is written.
#[test]
fn a_huge_error_bar_plots_and_a_meaningless_fit_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep");
    write_sweep(&sweep, true);
    // Every point's third bin, so the inset's curves have one whichever it draws.
    for e in std::fs::read_dir(sweep.join("points")).unwrap() {
        let gx = e.unwrap().path().join("gx.csv");
        let Ok(text) = std::fs::read_to_string(&gx) else {
            continue;
        };
        let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
        let cells: Vec<&str> = lines[3].split(',').collect();
        lines[3] = format!("{},{},1e308", cells[0], cells[1]);
        std::fs::write(&gx, lines.join("\n") + "\n").unwrap();
    }
    let fit = sweep.join("fit.json");
    let figs = tmp.path().join("figs");
    let o = run(&[
        "plot",
        sweep.to_str().unwrap(),
        "--fit",
        fit.to_str().unwrap(),
        "--out",
        figs.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && !err.contains("panicked"), "{err}");
    assert!(figs.join("fig4.svg").exists());
    let good = std::fs::read_to_string(&fit).unwrap();
    for (name, from, to, words) in [
        (
            "delta0",
            r#""delta": {"value": 1.2"#,
            r#""delta": {"value": 0"#,
            ["Delta = 0", "0 < Delta <= 100"],
        ),
        (
            "beta-huge",
            r#""beta": {"value": 1.6"#,
            r#""beta": {"value": 1e308"#,
            ["beta = 1e308", "0 < beta <= 100"],
        ),
        (
            "rho-c",
            r#""rho_c": {"value": 0.84"#,
            r#""rho_c": {"value": 1.5"#,
            ["rho_c = 1.5", "0 < rho_c < 1"],
        ),
    ] {
        let bad = tmp.path().join(format!("{name}.json"));
        let edited = good.replace(from, to);
        assert_ne!(edited, good, "{name}: the fixture changed");
        std::fs::write(&bad, edited).unwrap();
        let out = tmp.path().join(format!("figs-{name}"));
        let o = run(&[
            "plot",
            sweep.to_str().unwrap(),
            "--fit",
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
        for w in words {
            assert!(err.contains(w), "{name}: expected {w:?} in {err}");
        }
        assert!(!out.exists(), "{name}: the refused plot wrote its folder");
    }
}

/// A long run's time series (here 300,000 rows appended to a real run's)
/// was drawn point by point: a figure of tens of megabytes and minutes to
/// draw. Each curve is now drawn with at most 8,000 points (each bucket's
/// lowest and highest value, so a spike still shows: the unit test
/// `a_thinned_curve_keeps_every_bucket_s_extremes` in plot/run.rs), while
/// `run_timeseries.csv` keeps every row.
#[test]
fn plot_run_draws_a_long_time_series_with_a_bounded_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "n=32",
        "--set",
        "rho=0.8",
        "--set",
        "strain=0.6",
        "--set",
        "transient=0.25",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let path = dir.join("timeseries.csv");
    let mut ts = std::fs::read_to_string(&path).unwrap();
    let last: Vec<f64> = ts
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    let rows = 300_000;
    for k in 1..=rows {
        let mut r = last.clone();
        r[0] += k as f64;
        r[1] += 1e-5 * k as f64;
        let line: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
        ts.push_str(&line.join(","));
        ts.push('\n');
    }
    std::fs::write(&path, ts).unwrap();
    let figs = tmp.path().join("figs");
    let o = run(&[
        "plot",
        "run",
        dir.to_str().unwrap(),
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::metadata(figs.join("run.svg")).unwrap().len();
    assert!(svg < 4 << 20, "run.svg is {svg} bytes");
    let plotted = std::fs::read_to_string(figs.join("run_timeseries.csv")).unwrap();
    let data = plotted
        .lines()
        .skip(1)
        .filter(|l| !l.starts_with('#'))
        .count();
    assert!(data > rows, "the CSV keeps every row: {data}");
}

/// `plot run` looks the time series' columns up by name: a file without
/// one of them (here each in turn, the others kept) is refused in one line
/// that names the column and the file, exit 2, nothing drawn. It used to
/// plot column 0 (time) in place of a missing column, silently.
#[test]
fn plot_run_refuses_a_time_series_without_a_column_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let o = shearjam_tests::cli!()
        .args(["run", "--quiet", "--out", dir.to_str().unwrap()])
        .args([
            "--set",
            "n=16",
            "--set",
            "strain=0.2",
            "--set",
            "transient=0.05",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ts = dir.join("timeseries.csv");
    let whole = std::fs::read_to_string(&ts).unwrap();
    let header: Vec<String> = whole
        .lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    assert_eq!(header.len(), 10, "{header:?}");
    for (k, column) in header.iter().enumerate() {
        // The file with column k cut out of every line.
        let cut: String = whole
            .lines()
            .map(|l| {
                let cells: Vec<&str> = l.split(',').collect();
                let kept: Vec<&str> = [&cells[..k], &cells[k + 1..]].concat();
                kept.join(",") + "\n"
            })
            .collect();
        std::fs::write(&ts, cut).unwrap();
        let figs = tmp.path().join(format!("figs{k}"));
        let o = shearjam_tests::cli!()
            .args(["plot", "run", dir.to_str().unwrap()])
            .args(["--out", figs.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "without {column}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(
            err.contains(&format!("no column \"{column}\"")) && err.contains(ts.to_str().unwrap()),
            "without {column}: {err}"
        );
        assert!(
            !figs.exists(),
            "without {column}, {} was made",
            figs.display()
        );
    }
    // The whole file again: it plots.
    std::fs::write(&ts, &whole).unwrap();
    let figs = tmp.path().join("figs");
    let o = shearjam_tests::cli!()
        .args(["plot", "run", dir.to_str().unwrap()])
        .args(["--out", figs.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
