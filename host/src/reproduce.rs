//! `shearjam reproduce`: the paper's result from one command.
//!
//! A built-in sweep (a quick one sized for a laptop, or the default one that
//! takes hours) is planned, run in parallel and resumably, collected, fitted
//! for the scaling collapse, and drawn; `DIR/report.md` puts the figures, the
//! fitted exponents beside the paper's, how long it took and on what machine,
//! and what differs and why, on one page. Running the command again continues
//! an interrupted reproduction where it stopped.

use crate::collapse::{self, FitOptions};
use crate::error::RunError;
use crate::io::atomic::write_atomic;
use crate::plot;
use crate::run::Status;
use crate::signals::StopFlag;
use crate::sweep::{self, Selection};
use crate::table::{self, CollapseFit, Estimate};
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `shearjam reproduce` is asked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Reproduction<'a> {
    /// Where the sweep, the table, the fit, the figures and report.md go.
    pub out: &'a Path,
    /// The preset by name: quick, full or tiny (`None`: full).
    pub preset: Option<&'a str>,
    /// Worker threads (`None`: all cores).
    pub jobs: Option<usize>,
    /// The seed of every state point's random start (`None`: 1, the
    /// presets').
    pub seed: Option<u64>,
}

/// The quick preset: N = 256 (a size whose flow stays disordered at these
/// stresses, docs/model.md section 7), ten densities on both sides of
/// rho_c, stresses over 1.5 decades (the fit needs each density's points to
/// overlap its neighbours' in the scaling variable) and below the stresses
/// at which N = 256 orders under long shear and its strain runs away
/// (measured on 2026-12-19: at sigma = 8e-3, and 4.2e-3 at rho <= 0.82,
/// inv_eta at strain 60 was up to 2.2 times that at strain 20, the contact
/// number lower, and the drift test failed), with the default integrator (ROS2, whose step does not shrink with N). Each
/// point runs to strain 10 and then on until its error bar has converged,
/// to strain 60 at most (`max_strain`): the correlation time of gamma-dot
/// in strain is shortest where a unit of strain costs most (near rho_c at
/// small stress, 0.02-0.04, converged by strain 10) and longest where it is
/// cheap (large stress, far from rho_c: 0.2-0.6). Fig. 1a's N = 64, 128
/// and 512 at the smallest stress only, strain 4 (the fit and Figs. 2-4 use
/// N = 256, the N with the most stresses at each density, so these do not
/// move the fit; N = 512 at rho = 0.84 alone is a seventh of the preset's
/// CPU time at strain 6).
pub const QUICK: &str = r#"# shearjam reproduce --quick: the paper's model at N = 256, and N = 64 ... 512 for Fig. 1a
[run]
strain = 10
max_strain = 60
transient = 1
jam_tol = 1e-4
checkpoint_every = 30

[grid]
# The largest N first: the longest points start first.
n = [512, 256, 128, 64]
rho = [0.80, 0.81, 0.82, 0.83, 0.835, 0.84, 0.845, 0.85, 0.86, 0.87]
sigma = { geomspace = [1.58e-4, 5e-3, 7] }
seed = 1

# Fig. 1a: the other sizes at the smallest stress only, and shorter (strain
# 4, 1 discarded: these are not in the fit).
[[rule]]
when = "n != 256 and sigma > 1.6e-4"
skip = true

[[rule]]
when = "n != 256"
set = { strain = 4, max_strain = 4 }

# Above rho_c N = 512 (the paper doubles N there too: N = 256 jams at the
# smaller stresses within strain 20), strain 10 and on to 30 at most.
[[rule]]
when = "n == 512 and rho > 0.842"
skip = true

[[rule]]
when = "n == 256 and rho > 0.842"
set = { n = 512, strain = 10, max_strain = 30 }
"#;

/// The default preset: the paper's sizes and window. Figs. 2-4: N = 1024
/// below rho = 0.844 and 2048 above (the paper's rule), twelve densities
/// (0.830, 0.834 and 0.838 are the g(x) inset's), stresses 1e-4 .. 4e-3,
/// strain 10 and on until the error bar converges, to 30 at most (as the
/// quick preset: the correlation time in strain is longest where a unit of
/// strain is cheapest). Fig. 1: sigma = 1e-5 at N = 64 ... 1024 below rho_c
/// (strain 3: each of these points costs as much as a decade of the
/// others). Sized to be kept: only the first and last trajectory frames, and
/// time-series rows every 500 to 100000 ticks by stress (a few thousand rows
/// a point, where every 100 ticks would be millions at sigma = 1e-5).
pub const FULL: &str = r#"# shearjam reproduce: the paper's sizes (N = 1024 below rho = 0.844, 2048 above)
[run]
strain = 10
max_strain = 30
transient = 2
jam_tol = 1e-5
checkpoint_every = 120
frame_every = 0
sample_every = 500

[grid]
# The largest N first: the longest points start first.
n = [1024, 512, 256, 128, 64]
rho = [0.80, 0.81, 0.82, 0.83, 0.834, 0.838, 0.84, 0.845, 0.85, 0.86, 0.87, 0.88]
sigma = [1e-5, 1e-4, 1.9e-4, 3.6e-4, 6.9e-4, 1.3e-3, 2.3e-3, 4e-3]
seed = 1

# Fig. 1: the smaller systems at sigma = 1e-5 only, and sigma = 1e-5 only
# below rho_c (rho <= 0.838: N = 1024 at 0.838 is the longest point, about
# 3 hours; at 0.84 the flow is too slow to average at this stress).
[[rule]]
when = "n != 1024 and sigma > 2e-5"
skip = true

[[rule]]
when = "sigma < 2e-5 and rho > 0.839"
skip = true

[[rule]]
when = "sigma < 2e-5"
set = { strain = 3, max_strain = 3, transient = 1, sample_every = 100000 }

[[rule]]
when = "sigma > 2e-5 and sigma < 5e-4"
set = { sample_every = 10000 }

# Above rho_c the flow slows down as sigma falls (Fig. 2's concave branch):
# the smallest stresses there are left out where a point would take days.
[[rule]]
when = "rho > 0.844 and sigma < 1.5e-4"
skip = true

[[rule]]
when = "rho > 0.855 and sigma < 3e-4"
skip = true

[[rule]]
when = "rho > 0.865 and sigma < 6e-4"
skip = true

[[rule]]
when = "rho >= 0.844"
set = { n = 2048 }
"#;

/// A preset that finishes in seconds, for tests of the pipeline.
pub const TINY: &str = r#"# shearjam reproduce --preset tiny: a pipeline check, not physics
[run]
strain = 0.6
transient = 0.2
jam_tol = 1e-4

[grid]
n = 32
rho = [0.70, 0.76, 0.82, 0.88, 0.92]
sigma = [2e-3, 4e-3, 8e-3]
seed = 1
"#;

/// The paper's values (Olsson & Teitel 2007, fixed shear stress): name,
/// value, as quoted, and the same authors' later work on this model, each
/// with its source (all at fixed strain rate, with larger systems, smaller
/// rates and corrections to scaling). Checked against the sources' own text
/// where it could be read: nu = 1 is in the abstract of PRE 102, 042906
/// (2020); that the pressure rises superlinearly above phi_J is in the
/// abstract of PRE 83, 030302(R) (2011), whose numbers (phi_J, beta, y) are
/// quoted from it unconfirmed ("not checked" in the report).
const PAPER: [(&str, f64, &str, &str); 4] = [
    (
        "rho_c",
        0.8415,
        "0.8415",
        "rho_J ≈ 0.8434 [a] (not checked)",
    ),
    (
        "beta",
        1.65,
        "1.65 (1.7 ± 0.2)",
        "larger: ≈ 2.77 [a], ≈ 2.58 [b] (not checked)",
    ),
    (
        "Delta",
        1.2,
        "1.2 ± 0.2",
        "(not quoted; from beta and the stress exponent)",
    ),
    ("nu", 0.6, "0.6 ± 0.1", "nu ≈ 1 [c] (checked)"),
];

/// The sources of [`PAPER`]'s last column, as the report lists them.
const LATER_WORK: &str = "[a] P. Olsson and S. Teitel, Phys. Rev. E 83, 030302(R) (2011), \
     arXiv:1010.5885 (fixed strain rate; also the pressure exponent y ≈ 1.1, superlinear: \
     checked in its abstract, the number not). [b] P. Olsson and S. Teitel, Phys. Rev. Lett. \
     109, 108001 (2012) (fixed strain rate; the value as quoted by others, not checked). [c] \
     P. Olsson and S. Teitel, Phys. Rev. E 102, 042906 (2020), arXiv:2004.09311 (fixed strain \
     rate; checked in its abstract). \"checked\": read in the source; \"not checked\": \
     quoted from memory of the source or from others, not confirmed against its text.";

fn preset(name: Option<&str>) -> Result<(&'static str, &'static str)> {
    match name.unwrap_or("full") {
        "quick" => Ok(("quick", QUICK)),
        "full" => Ok(("full", FULL)),
        "tiny" => Ok(("tiny", TINY)),
        other => Err(RunError::Input(format!(
            "--preset {other:?} is not accepted: expected \"quick\", \"full\" or \"tiny\""
        ))
        .into()),
    }
}

/// The preset with its grid's `seed = 1` replaced by `seed` (if given).
fn with_seed(text: &str, seed: Option<u64>) -> String {
    match seed {
        None => text.to_owned(),
        Some(seed) => {
            text.lines()
                .map(|l| {
                    if l.trim_start().starts_with("seed = ") {
                        format!("seed = {seed}")
                    } else {
                        l.to_owned()
                    }
                })
                .collect::<Vec<_>>()
                .join("\n")
                + "\n"
        }
    }
}

/// The largest `--seed` (the `seed` key's upper end).
const MAX_SEED: u64 = i64::MAX as u64;

/// Runs the whole pipeline; returns `Interrupted` when a signal stopped it
/// (run the same command again to continue).
pub fn command(args: &Reproduction, stop: &StopFlag) -> Result<Status> {
    let started = Instant::now();
    let (name, text) = preset(args.preset)?;
    // Every argument is checked before anything is written.
    if let Some(j) = args
        .jobs
        .filter(|j| !(1..=crate::run::MAX_THREADS).contains(j))
    {
        return Err(RunError::Input(format!(
            "--jobs {j}: accepted 1 to {} (points run at once)",
            crate::run::MAX_THREADS
        ))
        .into());
    }
    if let Some(seed) = args.seed.filter(|&s| s > MAX_SEED) {
        return Err(RunError::Input(format!("--seed {seed}: accepted 0 to {MAX_SEED}")).into());
    }
    let text = with_seed(text, args.seed);
    let text = text.as_str();
    let out = args.out;
    let sweep_file = out.join("reproduce.toml");
    // The one `--out` rule: a new or empty folder, or one that holds a
    // reproduction (its `reproduce.toml`, as this command writes it), which
    // the same command continues.
    let ours = std::fs::symlink_metadata(&sweep_file).is_ok_and(|m| m.is_file());
    if !ours {
        crate::folder::require_new_or_empty(out, "--out")?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    // One reproduction writes into its folder at a time (its report and
    // figures, reproduce.seconds); the points have their own locks.
    let _lock = crate::folder::lock_folder(out, "reproducing into this folder")?;
    match crate::io::bounded::read_regular_text(&sweep_file, crate::io::bounded::MAX_TEXT_BYTES) {
        Ok(old) if old != text => {
            return Err(RunError::Input(format!(
                "--out {}: holds a reproduction with another preset or seed; use another --out",
                out.display()
            ))
            .into())
        }
        Ok(_) => {}
        Err(_) if ours => {
            return Err(RunError::Input(format!(
                "--out {}: its reproduce.toml cannot be read; use another --out",
                out.display()
            ))
            .into())
        }
        Err(_) => write_atomic(&sweep_file, text.as_bytes())?,
    }
    let sweep_dir = out.join("sweep");
    let planned = sweep::plan(&sweep_file, &sweep_dir)?;
    eprintln!(
        "reproduce ({name}): {} state points in {}",
        planned.points,
        sweep_dir.display()
    );
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let ran = sweep::run(&sweep_dir, Selection::All, jobs, stop)?;
    let seconds = add_elapsed(out, started.elapsed().as_secs_f64())?;
    if ran.interrupted > 0 || stop.requested() {
        eprintln!(
            "reproduce: interrupted; run the same command again to continue ({} points checkpointed)",
            ran.interrupted
        );
        return Ok(Status::Interrupted);
    }
    let collected = sweep::collect(&sweep_dir)?;
    let points = table::read_table(&collected.path)?;
    let strains = flowing_strains(&collected.path)?;

    let opts = FitOptions {
        bootstrap: if name == "tiny" { 8 } else { 100 },
        ..FitOptions::default()
    };
    let analysis = collapse::analyze_collapse(&points, &opts);
    let fit = analysis.as_ref().ok().map(|a| a.fit.clone());
    if let Some(f) = &fit {
        let json = serde_json::to_string_pretty(f)? + "\n";
        write_atomic(&out.join("fit.json"), json.as_bytes())?;
    }
    let figures = out.join("figures");
    let plots = plot::plot_figures(&sweep_dir, &points, fit.as_ref(), &figures);

    let report = render_report(&ReportInput {
        name,
        out,
        points: &points,
        failed: ran.failed,
        analysis: &analysis,
        plots: &plots,
        strains: &strains,
        seconds,
        jobs,
    });
    write_atomic(&out.join("report.md"), report.as_bytes())?;
    eprintln!("reproduce: report in {}", out.join("report.md").display());
    Ok(Status::Done)
}

/// Adds this session's wall time to `DIR/reproduce.seconds`; returns the total.
fn add_elapsed(out: &Path, seconds: f64) -> Result<f64> {
    let path = out.join("reproduce.seconds");
    let before: f64 = std::fs::read_to_string(&path)
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0.0);
    let total = before + seconds;
    write_atomic(&path, format!("{total}\n").as_bytes())?;
    Ok(total)
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "{cpu}, {cores} cores, {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

struct ReportInput<'a> {
    name: &'a str,
    out: &'a Path,
    points: &'a [table::Point],
    failed: usize,
    analysis: &'a Result<collapse::CollapseAnalysis>,
    plots: &'a Result<plot::PlotReport>,
    /// The total strain each flowing point ran to, sorted.
    strains: &'a [f64],
    seconds: f64,
    jobs: usize,
}

fn fmt_est(e: &Estimate) -> String {
    format!("{:.4} ± {:.4}", e.value, e.err)
}

fn render_report(r: &ReportInput) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# shearjam reproduce ({} preset)\n", r.name);
    let _ = writeln!(
        s,
        "Olsson & Teitel, \"Critical Scaling of Shear Viscosity at the Jamming Transition\", \
         PRL 99, 178001 (2007), reproduced with shearjam {}.\n",
        env!("CARGO_PKG_VERSION")
    );
    let jammed = r.points.iter().filter(|p| p.jammed).count();
    let _ = writeln!(
        s,
        "- state points: {} complete ({} jammed), {} failed; the sweep is in `sweep/`, its table in `sweep/summary.csv`",
        r.points.len(),
        jammed,
        r.failed
    );
    let _ = writeln!(
        s,
        "- wall time: {} over all sessions, {} worker thread{}, on {}",
        wall_time(r.seconds),
        r.jobs,
        if r.jobs == 1 { "" } else { "s" },
        machine()
    );
    let _ = writeln!(s, "- the sweep file: `reproduce.toml`");
    let flowing: Vec<&table::Point> = r.points.iter().filter(|p| !p.jammed).collect();
    let conv = flowing
        .iter()
        .filter(|p| p.error_converged == Some(true))
        .count();
    let stat = flowing
        .iter()
        .filter(|p| p.stationary == Some(true))
        .count();
    let _ = writeln!(
        s,
        "- the runs' own checks: of the {} flowing points, {conv} have a converged error bar \
         (the blocking error reached its plateau; the others' error bars are lower bounds) and \
         {stat} passed the stationarity test (the others are left out of the fit)\n",
        flowing.len()
    );

    let _ = writeln!(s, "## Fitted exponents\n");
    let fit: Option<&CollapseFit> = r.analysis.as_ref().ok().map(|a| &a.fit);
    let undetermined = r.analysis.as_ref().is_ok_and(|a| a.undetermined);
    if undetermined {
        let _ = writeln!(
            s,
            "**The fit is undetermined**: most bootstrap replicates stayed exactly at the best fit, \
             so the measure is flat there and the numbers below are not results (see the notes \
             of the fit). Add stresses or run longer.\n"
        );
    }
    let ours = match fit {
        Some(f) => [Some(f.rho_c), Some(f.beta), Some(f.delta), f.nu],
        None => [None; 4],
    };
    let werr = fit.and_then(|f| f.window_error());
    let wins = werr.map(|w| [Some(w.rho_c), Some(w.beta), Some(w.delta), w.nu]);
    let _ = writeln!(
        s,
        "| quantity | paper (2007) | shearjam ± bootstrap ± window | (shearjam - paper) / our error | later work (2011-2020, fixed strain rate) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    for (k, ((label, paper, paper_text, later), est)) in PAPER.iter().zip(ours).enumerate() {
        let w = wins.and_then(|w| w[k]);
        match est {
            Some(e) if undetermined && *label != "nu" => {
                let _ = writeln!(
                    s,
                    "| {label} | {paper_text} | {:.4} (undetermined) | n/a | {later} |",
                    e.value
                );
            }
            Some(e) => {
                // Bootstrap and window errors combined in quadrature.
                let tot = e.err.hypot(w.unwrap_or(0.0));
                let z = if tot > 0.0 {
                    format!("{:+.1}", (e.value - paper) / tot)
                } else {
                    "n/a".into()
                };
                let ours = match w {
                    Some(w) => format!("{} ± {w:.4}", fmt_est(&e)),
                    None => fmt_est(&e),
                };
                let _ = writeln!(s, "| {label} | {paper_text} | {ours} | {z} | {later} |");
            }
            None => {
                let _ = writeln!(s, "| {label} | {paper_text} | not fitted | | {later} |");
            }
        }
    }
    s.push('\n');
    let _ = writeln!(
        s,
        "The bootstrap error is the spread of refits of the data with noise of their error bars \
         added; the window error is the largest shift of the parameter when the density nearest \
         rho_c on either side, or the largest stress, is left out (the paper judged the window \
         \"by comparing the goodness of the collapse\"). The fourth column divides the \
         difference from the paper by our error alone (the two in quadrature), not by the paper's \
         error bar: whether ours lies within the paper's error bars is the section \"Against the \
         paper's error bars\" below. The last column is the same authors' later \
         work on this model, at fixed strain rate (the 2007 paper fixed the stress), with larger \
         systems, smaller strain rates and corrections to scaling: rho_J about 0.8434, a larger \
         beta, nu ≈ 1; the 2007 values are effective exponents of the window they fitted. \
         Sources: {LATER_WORK}\n"
    );
    match r.analysis {
        Ok(a) => {
            let f = &a.fit;
            let _ = writeln!(
                s,
                "Collapse quality S = {:.3} (about 1 for a collapse within errors), {} points used, {} excluded, {} bootstrap resamples.\n",
                f.quality,
                f.used.len(),
                f.excluded.len(),
                f.n_bootstrap
            );
            let _ = writeln!(s, "```\n{}```\n", collapse::report(a, r.points));
        }
        Err(e) => {
            let _ = writeln!(s, "The collapse fit failed: {e:#}\n");
        }
    }

    if let Some(f) = fit.filter(|_| !undetermined) {
        s.push_str(&against_targets(f, r.points));
    }

    let _ = writeln!(s, "## Figures\n");
    match r.plots {
        Ok(p) => {
            for (fig, caption) in [
                ("fig1a", "Fig. 1a: inverse viscosity against rho at the smallest sigma, per N"),
                ("fig1b", "Fig. 1b: the same against rho_c - rho, log-log, with the fitted slope beta"),
                ("fig2", "Fig. 2: inverse viscosity against sigma per rho, with the critical power law sigma^(beta/Delta)"),
                ("fig3", "Fig. 3: the scaling collapse, both branches"),
                ("fig4", "Fig. 4: the collapse of 1/xi, and g(x)/g(0) with xi at its minimum"),
            ] {
                let png = PathBuf::from("figures").join(format!("{fig}.png"));
                if r.out.join(&png).exists() {
                    let _ = writeln!(s, "![{caption}]({})\n\n{caption} (data: `figures/{fig}.csv`).\n", png.display());
                } else {
                    let _ = writeln!(s, "{caption}: not drawn (see the notes).\n");
                }
            }
            if !p.notes.is_empty() {
                let _ = writeln!(s, "Notes from the plots:\n");
                for n in &p.notes {
                    let _ = writeln!(s, "- {n}");
                }
                s.push('\n');
            }
        }
        Err(e) => {
            let _ = writeln!(s, "The figures failed: {e:#}\n");
        }
    }

    let _ = writeln!(s, "## What differs from the paper, and why\n");
    if let Some(f) = fit {
        let _ = writeln!(
            s,
            "- Our fit against the 2007 values: rho_c {:+.4}, beta {:+.3}, Delta {:+.3}{}. \
             Against the later work: rho_c {:+.4} from 0.8434.{}",
            f.rho_c.value - PAPER[0].1,
            f.beta.value - PAPER[1].1,
            f.delta.value - PAPER[2].1,
            f.nu.map_or(String::new(), |n| format!(
                ", nu {:+.3}",
                n.value - PAPER[3].1
            )),
            f.rho_c.value - 0.8434,
            if undetermined {
                " The fit is undetermined (see its notes): these differences are not results."
            } else {
                ""
            }
        );
        let _ = writeln!(
            s,
            "- Why the 2007 values and the later ones differ: a collapse without corrections to \
             scaling, over a window of densities and stresses a finite distance from the \
             transition, fits effective exponents; the later work, at fixed strain rate with \
             larger N, smaller strain rates and a correction-to-scaling term, found rho_J higher \
             by 0.002, beta larger and nu ≈ 1. Our collapse has no correction term either, so with a window like the \
             paper's it should land near the 2007 values, and move towards the later ones as the \
             window shrinks towards rho_c (the window refits above show in which direction)."
        );
    }
    let nmax = r.points.iter().map(|p| p.n).max().unwrap_or(0);
    let smin = r
        .points
        .iter()
        .map(|p| p.sigma)
        .fold(f64::INFINITY, f64::min);
    let _ = writeln!(
        s,
        "- System size: at most N = {nmax} here against the paper's 1024-2048 (their Fig. 1a shows \
         the N dependence). Finite systems jam below rho_c under stress control (docs/model.md in the repository, section 7); \
         jammed points are excluded from the fit, and they cut the rho > rho_c branch at small sigma."
    );
    let _ = writeln!(
        s,
        "- Stress range: sigma down to {smin:e} here against the paper's 1e-5; the collapse is fitted \
         over a narrower window, so the exponents are less constrained and correction-to-scaling \
         terms weigh more. Expect rho_c, beta and Delta within a few error bars, not the paper's precision."
    );
    let _ = writeln!(s, "{}", run_length_line(r.strains));
    let _ = writeln!(
        s,
        "- Time step: chosen from the measured stability limit of each state (docs/model.md in the repository, section 6) rather \
         than the paper's dt ~ 1/N; runs with an unstable step are refused, not reported."
    );
    s
}

/// How far from the paper's value (in [`PAPER`]'s order: rho_c, beta,
/// Delta, nu) each fitted value may be and still reproduce it: the paper's
/// own error bars (rho_c: the later work's shift of 0.002 plus margin).
const TOLERANCE: [f64; 4] = [0.003, 0.2, 0.2, 0.1];

/// The total strain (the table's `strain`) of each flowing point of the
/// collected table, sorted.
fn flowing_strains(table_path: &Path) -> Result<Vec<f64>> {
    let text = crate::io::bounded::read_table_text(table_path)
        .with_context(|| format!("cannot read {}", table_path.display()))?;
    /// The two columns of the table this needs.
    #[derive(serde::Deserialize)]
    struct Row {
        strain: Option<f64>,
        jammed: Option<bool>,
    }
    let rows: Vec<Row> = crate::io::table::read_rows(&text, table_path)?;
    let mut strains: Vec<f64> = rows
        .iter()
        .filter(|r| r.jammed == Some(false))
        .filter_map(|r| r.strain)
        .filter(|x| x.is_finite())
        .collect();
    strains.sort_by(f64::total_cmp);
    Ok(strains)
}

/// The report's line on run lengths: the strains the flowing points reached,
/// against the paper's.
fn run_length_line(strains: &[f64]) -> String {
    let paper = "the paper's runs reached strain 1-200, typically about 10";
    let what = "each point's error bar is a blocking error of one run (see each point's \
                `summary.json`: `error_converged`, `stationary`)";
    let max_strain =
        "a point with `max_strain` goes on past its `strain` until its error bar converges";
    match (strains.first(), strains.last()) {
        (Some(lo), Some(hi)) if short_strain(*lo) == short_strain(*hi) => format!(
            "- Run length: {} ran to strain {} ({max_strain}); {paper}; {what}.",
            if strains.len() == 1 {
                "the one flowing point".to_string()
            } else {
                format!("the {} flowing points", strains.len())
            },
            short_strain(*lo)
        ),
        (Some(lo), Some(hi)) => format!(
            "- Run length: the {} flowing points ran to strain {}-{} (median {}; {max_strain}); {paper}; {what}.",
            strains.len(),
            short_strain(*lo),
            short_strain(*hi),
            short_strain(strains[strains.len() / 2])
        ),
        _ => format!("- Run length: no flowing point; {paper}; {what}."),
    }
}

/// A strain as the report gives it: whole above 10, else two significant
/// digits (0.6, 4.1), so that a short run is not "strain 1-1".
fn short_strain(x: f64) -> String {
    if x.abs() >= 9.5 {
        format!("{x:.0}")
    } else {
        let s = format!("{:.2}", x);
        let s = if x.abs() >= 0.995 {
            format!("{x:.1}")
        } else {
            s
        };
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Wall time in the unit that shows it: seconds below a minute, minutes
/// below three hours, hours above.
fn wall_time(seconds: f64) -> String {
    if seconds < 60.0 {
        format!("{seconds:.1} s")
    } else if seconds < 3.0 * 3600.0 {
        format!("{:.1} min", seconds / 60.0)
    } else {
        format!("{:.2} h", seconds / 3600.0)
    }
}

/// The section that says which of the paper's values the fit reproduces
/// within [`TOLERANCE`], and for those it does not, the measured reason.
fn against_targets(f: &CollapseFit, points: &[table::Point]) -> String {
    let mut s = String::from("## Against the paper's error bars\n\n");
    let _ = writeln!(
        s,
        "| quantity | paper | reproduced if within | ours | reached |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    let ours = [Some(f.rho_c), Some(f.beta), Some(f.delta), f.nu];
    let mut missed = Vec::new();
    for (((label, paper, _, _), tol), est) in PAPER.iter().zip(TOLERANCE).zip(ours) {
        let (text, reached) = match est {
            Some(e) => {
                let ok = (e.value - paper).abs() <= tol;
                (fmt_est(&e), if ok { "yes" } else { "no" })
            }
            None => ("not fitted".to_string(), "no"),
        };
        if reached == "no" {
            missed.push(*label);
        }
        let _ = writeln!(s, "| {label} | {paper} | ± {tol} | {text} | {reached} |");
    }
    s.push('\n');
    if missed.contains(&"nu") {
        // The g(x) minimum cannot lie beyond half the box: where xi comes
        // near L/2 the 1/xi collapse saturates and nu is biased.
        let used: Vec<&table::Point> = points
            .iter()
            .filter(|p| f.used.contains(&p.index) && p.xi.is_some())
            .collect();
        let ratio = |p: &table::Point| {
            let half = p.area.map_or(f64::NAN, |a| 0.5 * a.sqrt());
            p.xi.unwrap_or(f64::NAN) / half
        };
        let near = used.iter().filter(|p| ratio(p) > 0.5).count();
        let worst = used
            .iter()
            .map(|p| ratio(p))
            .filter(|r| r.is_finite())
            .fold(0.0, f64::max);
        let nmin = used.iter().map(|p| p.n).min().unwrap_or(0);
        let _ = writeln!(
            s,
            "nu is not reproduced. Of the {} fitted points with a xi, {near} have xi beyond a \
             quarter of the box (xi > L/4), and the largest reaches {worst:.2} of L/2, the \
             farthest a minimum of g(x) can lie. At N = {nmin} xi is a few particle diameters, \
             found as the minimum of a noisy g(x) on bins of a box of at most L/2 (see the \
             g(x) panel of Fig. 4): each xi is uncertain by a good fraction of a particle \
             diameter (its bootstrap error), and the 1/xi collapse constrains nu less than the \
             inv_eta collapse constrains beta. The paper's N = 1024 box is twice as wide (the \
             default preset).\n",
            used.len()
        );
    }
    for label in missed.iter().filter(|l| **l != "nu") {
        let _ = writeln!(
            s,
            "{label} is outside the paper's error bar: see the window refits above (how it moves \
             with the densities nearest rho_c and the largest stresses) and the notes of the fit.\n"
        );
    }
    if missed.is_empty() {
        let _ = writeln!(s, "All four are within the paper's error bars.\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_runs_read_sensibly_in_the_report() {
        assert_eq!(wall_time(2.04), "2.0 s");
        assert_eq!(wall_time(90.0), "1.5 min");
        assert_eq!(wall_time(6.0 * 3600.0), "6.00 h");
        let one = run_length_line(&[0.6000001, 0.6000002]);
        assert!(
            one.contains("the 2 flowing points ran to strain 0.6 ("),
            "{one}"
        );
        assert!(!one.contains("1-1"), "{one}");
        let single = run_length_line(&[4.0]);
        assert!(
            single.contains("the one flowing point ran to strain 4 ("),
            "{single}"
        );
        assert!(run_length_line(&[10.2, 60.0]).contains("strain 10-60 (median 60;"));
    }

    #[test]
    fn the_run_length_line_reads_the_flowing_points_strains() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.csv");
        std::fs::write(
            &path,
            "n,strain,jammed\n256,10.2,false\n256,60.0,false\n256,3.5,true\n512,17.4,false\n",
        )
        .unwrap();
        let strains = flowing_strains(&path).unwrap();
        assert_eq!(
            strains,
            vec![10.2, 17.4, 60.0],
            "the jammed row is left out, sorted"
        );
        let line = run_length_line(&strains);
        assert!(
            line.contains("the 3 flowing points ran to strain 10-60 (median 17;"),
            "{line}"
        );
        assert!(run_length_line(&[]).contains("no flowing point"));
    }

    #[test]
    fn another_seed_changes_only_the_grid_seed() {
        assert_eq!(with_seed(QUICK, None), QUICK);
        let seeded = with_seed(QUICK, Some(7));
        assert!(seeded.contains("\nseed = 7\n") && !seeded.contains("seed = 1"));
        let changed: Vec<(&str, &str)> = QUICK
            .lines()
            .zip(seeded.lines())
            .filter(|(a, b)| a != b)
            .collect();
        assert_eq!(changed, [("seed = 1", "seed = 7")]);
        assert_eq!(QUICK.lines().count(), seeded.lines().count());
    }
}
