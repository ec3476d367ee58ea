//! `shearjam analyze ...`: the command line of the collapse fit.

use super::{analyze_collapse, input_error, report, FitOptions, LocalFit};
use crate::table;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// `shearjam analyze ...`
#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    #[command(subcommand)]
    command: AnalyzeCommand,
}

#[derive(Subcommand, Debug)]
enum AnalyzeCommand {
    /// Fit rho_c, beta, Delta (and nu) to a sweep table by a collapse-quality
    /// measure, with bootstrap errors.
    Collapse(CollapseArgs),
}

fn parse_range(s: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected A,B"))?;
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|_| format!("{a:?} is not a number"))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|_| format!("{b:?} is not a number"))?;
    if !(a.is_finite() && b.is_finite() && a < b) {
        return Err(format!("{s:?}: needs A < B"));
    }
    Ok((a, b))
}

#[derive(Args, Debug)]
struct CollapseArgs {
    /// The sweep table (CSV, as `shearjam sweep collect` writes it).
    table: PathBuf,
    /// Write the fit as JSON here.
    #[arg(long, value_name = "FIT.json")]
    out: Option<PathBuf>,
    /// Search rho_c only in [A, B] (default: the range of the usable densities).
    #[arg(long, value_name = "A,B", value_parser = parse_range)]
    rho_c_range: Option<(f64, f64)>,
    /// Bootstrap replicates for the errors.
    #[arg(long, default_value_t = 100, value_name = "K")]
    bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Leave out points with sigma above this.
    #[arg(long, value_name = "SIGMA")]
    sigma_max: Option<f64>,
    /// Use only points with |rho - rho_c| below this.
    #[arg(long, value_name = "W")]
    rho_window: Option<f64>,
    /// Fewest fraction of points that must overlap another density.
    #[arg(long, default_value_t = 0.6, value_name = "F")]
    min_overlap: f64,
    /// Interpolation of the other densities' curves.
    #[arg(long, value_enum, default_value_t = LocalFit::Cubic)]
    local: LocalFit,
}

/// Runs `shearjam analyze ...`; input problems are [`RunError::Input`](crate::error::RunError::Input).
pub fn command(args: AnalyzeArgs) -> Result<()> {
    match args.command {
        AnalyzeCommand::Collapse(a) => collapse_command(a),
    }
}

/// The most bootstrap replicates `analyze collapse` takes (each is a whole
/// refit: 100 take seconds, this many hours).
pub const MAX_BOOTSTRAP: usize = 100_000;

/// The arguments' ranges, checked before the table is read: an input error
/// naming the bad value and what is accepted.
fn check_collapse_args(a: &CollapseArgs) -> Result<()> {
    let bad = |flag: &str, v: f64, accepted: &str| {
        Err(input_error(format!("{flag} {v}: accepted {accepted}")))
    };
    if a.bootstrap > MAX_BOOTSTRAP {
        return Err(input_error(format!(
            "--bootstrap {}: accepted 0 to {MAX_BOOTSTRAP}",
            a.bootstrap
        )));
    }
    if let Some(s) = a.sigma_max.filter(|s| !(s.is_finite() && *s > 0.0)) {
        return bad("--sigma-max", s, "a finite stress above 0");
    }
    if let Some(w) = a.rho_window.filter(|w| !(w.is_finite() && *w > 0.0)) {
        return bad("--rho-window", w, "a finite width above 0");
    }
    if !(0.0..=1.0).contains(&a.min_overlap) {
        return bad("--min-overlap", a.min_overlap, "[0, 1]");
    }
    Ok(())
}

fn collapse_command(a: CollapseArgs) -> Result<()> {
    check_collapse_args(&a)?;
    let points =
        table::read_table(&a.table).map_err(|e| input_error(crate::error::one_line(&e)))?;
    let opts = FitOptions {
        rho_c_range: a.rho_c_range,
        bootstrap: a.bootstrap,
        seed: a.seed,
        sigma_max: a.sigma_max,
        rho_window: a.rho_window,
        min_overlap: a.min_overlap,
        local: a.local,
        ..FitOptions::default()
    };
    let analysis = analyze_collapse(&points, &opts).map_err(|e| {
        if crate::error::is_input(&e) {
            input_error(format!("{}: {e}", a.table.display()))
        } else {
            e
        }
    })?;
    crate::io::stdout::text(&report(&analysis, &points))?;
    if let Some(out) = &a.out {
        let json = serde_json::to_string_pretty(&analysis.fit)?;
        crate::checkpoint::write_atomic(out, format!("{json}\n").as_bytes())
            .with_context(|| format!("cannot write {}", out.display()))?;
        crate::outln!("fit written to {}", out.display())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_range_accepts_a_comma_pair() {
        assert_eq!(parse_range("0.83,0.85"), Ok((0.83, 0.85)));
        assert!(parse_range("0.85,0.83").is_err());
        assert!(parse_range("0.85").is_err());
        assert!(parse_range("a,b").is_err());
    }
}
