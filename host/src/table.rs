//! The sweep table: one row per state point, as `shearjam sweep collect`
//! writes it (`summary.csv`), and the types the analysis and the plots share.
//!
//! Columns are `index,id,dir` followed by the keys of each point's
//! `summary.json` in their order; a JSON null is an empty cell. Readers look
//! columns up by name, so extra columns are harmless.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One state point of a sweep, as the analysis needs it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Row index in the table.
    pub index: usize,
    /// The point's directory (relative to the sweep), if known.
    pub dir: Option<PathBuf>,
    /// Particles.
    pub n: usize,
    /// Packing fraction.
    pub rho: f64,
    /// Applied shear stress (stress ensemble).
    pub sigma: f64,
    /// Inverse viscosity; `None` when the run gave none.
    pub inv_eta: Option<f64>,
    /// Its error.
    pub inv_eta_err: Option<f64>,
    /// Velocity correlation length.
    pub xi: Option<f64>,
    /// Its error.
    pub xi_err: Option<f64>,
    /// The run jammed.
    pub jammed: bool,
    /// The gamma-dot series passed the stationarity test (`None`: unknown).
    pub stationary: Option<bool>,
    /// Box area `Lx Ly` (for the dilute limit `inv_eta = D_gamma A`).
    pub area: Option<f64>,
}

/// A value with its one-sigma uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Central value.
    pub value: f64,
    /// One-sigma uncertainty.
    pub err: f64,
}

/// The result of a scaling-collapse fit
/// `inv_eta = |rho - rho_c|^beta f(sigma / |rho - rho_c|^Delta)` and
/// `1/xi = |rho - rho_c|^nu g(sigma / |rho - rho_c|^Delta)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CollapseFit {
    /// Critical packing fraction.
    pub rho_c: Estimate,
    /// Viscosity exponent.
    pub beta: Estimate,
    /// Stress exponent.
    pub delta: Estimate,
    /// Correlation-length exponent (from the 1/xi collapse), if fitted.
    pub nu: Option<Estimate>,
    /// The collapse-quality measure at the minimum (documented in the
    /// analysis module).
    pub quality: f64,
    /// Table indices of the points the inv_eta fit used.
    pub used: Vec<usize>,
    /// Table indices left out, each with the reason.
    pub excluded: Vec<(usize, String)>,
    /// Bootstrap resamples behind the uncertainties.
    pub n_bootstrap: usize,
}

fn parse_opt(v: &str) -> Option<f64> {
    let v = v.trim();
    if v.is_empty() {
        None
    } else {
        v.parse::<f64>().ok().filter(|x| x.is_finite())
    }
}

/// Reads a sweep table (CSV with a header row).
pub fn read_table(path: &Path) -> Result<Vec<Point>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_table(&text).with_context(|| format!("{}", path.display()))
}

/// Parses a sweep table from CSV text (no quoted fields with commas).
pub fn parse_table(text: &str) -> Result<Vec<Point>> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = match lines.next() {
        Some(h) => h.split(',').map(str::trim).collect(),
        None => bail!("the table is empty"),
    };
    let col = |name: &str| header.iter().position(|h| *h == name);
    let need = |name: &str| col(name).with_context(|| format!("the table has no column {name:?}"));
    let (c_n, c_rho, c_sigma, c_inv) = (need("n")?, need("rho")?, need("sigma")?, need("inv_eta")?);
    let (c_inv_err, c_xi, c_xi_err) = (col("inv_eta_err"), col("xi"), col("xi_err"));
    let (c_jam, c_stat, c_dir, c_idx) =
        (col("jammed"), col("stationary"), col("dir"), col("index"));
    let (c_lx, c_ly) = (col("lx"), col("ly"));
    let mut points = Vec::new();
    for (row, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let get = |c: Option<usize>| c.and_then(|i| cells.get(i)).map(|s| s.trim()).unwrap_or("");
        let line_no = row + 2;
        let n = get(Some(c_n)).parse::<usize>().with_context(|| {
            format!("line {line_no}: n = {:?} is not an integer", get(Some(c_n)))
        })?;
        let num = |c: usize, name: &str| {
            parse_opt(get(Some(c))).with_context(|| format!("line {line_no}: {name} is missing"))
        };
        let flag = |c: Option<usize>| match get(c) {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        };
        let area = match (c_lx, c_ly) {
            (Some(a), Some(b)) => parse_opt(get(Some(a)))
                .zip(parse_opt(get(Some(b))))
                .map(|(x, y)| x * y),
            _ => None,
        };
        points.push(Point {
            index: get(c_idx).parse().unwrap_or(row),
            dir: Some(get(c_dir))
                .filter(|s| !s.is_empty())
                .map(PathBuf::from),
            n,
            rho: num(c_rho, "rho")?,
            sigma: num(c_sigma, "sigma")?,
            inv_eta: parse_opt(get(Some(c_inv))),
            inv_eta_err: parse_opt(get(c_inv_err)),
            xi: parse_opt(get(c_xi)),
            xi_err: parse_opt(get(c_xi_err)),
            jammed: flag(c_jam).unwrap_or(false),
            stationary: flag(c_stat),
            area,
        });
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_columns_by_name_with_empty_cells() {
        let t = "index,id,dir,n,rho,sigma,inv_eta,inv_eta_err,xi,xi_err,jammed,stationary,lx,ly\n\
                 0,a,points/a,64,0.8,1e-3,1.5,0.1,,,false,true,10,10\n\
                 1,b,points/b,64,0.9,1e-5,0,0,,,true,,10,10\n";
        let p = parse_table(t).unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].inv_eta, Some(1.5));
        assert_eq!(p[0].xi, None);
        assert_eq!(p[0].area, Some(100.0));
        assert!(p[1].jammed);
        assert_eq!(p[1].stationary, None);
        assert!(parse_table("n,rho\n1,2\n").is_err());
    }
}
