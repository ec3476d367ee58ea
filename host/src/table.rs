//! The sweep table: one row per state point, as `shearjam sweep collect`
//! writes it (`summary.csv`), and the types the analysis and the plots share.
//!
//! Columns are `index,id,dir` followed by the keys of each point's
//! `summary.json` in their order; a JSON null is an empty cell. Readers look
//! columns up by name, so extra columns are harmless.
//!
//! It is written and read in the tables' one CSV dialect
//! ([`crate::io::table`]).

use crate::io::table::records;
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
    /// The requested packing fraction (the table's `rho`).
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
    /// The blocking error of inv_eta reached its plateau (`None`: unknown).
    pub error_converged: Option<bool>,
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
    /// The fits with the window changed (a density nearest rho_c or the
    /// largest stress left out): how far the parameters move is the window
    /// error, [`CollapseFit::window_error`]. Empty in fits written before it.
    #[serde(default)]
    pub window: Vec<WindowFit>,
    /// The data do not determine the parameters (the analysis says why).
    #[serde(default)]
    pub undetermined: bool,
}

/// The largest exponent a fit read from a file may give (`beta`, `Delta`,
/// `nu`): far above any measured value, small enough that the figures'
/// powers of the scaling variables stay finite.
pub const MAX_EXPONENT: f64 = 100.0;

impl CollapseFit {
    /// Checks a fit that came from a file (`plot --fit`): `0 < rho_c < 1`,
    /// exponents in `(0, MAX_EXPONENT]`, finite non-negative errors; the
    /// message names the first bad value and the accepted range.
    pub fn check(&self) -> Result<(), String> {
        use crate::config::num;
        let err_ok = |e: f64| e.is_finite() && e >= 0.0;
        let rho_c = self.rho_c.value;
        if !(rho_c > 0.0 && rho_c < 1.0 && err_ok(self.rho_c.err)) {
            return Err(format!(
                "rho_c = {} ± {} is out of range: accepted 0 < rho_c < 1 with a finite error",
                num(rho_c),
                num(self.rho_c.err)
            ));
        }
        let exponents = [
            ("beta", Some(&self.beta)),
            ("Delta", Some(&self.delta)),
            ("nu", self.nu.as_ref()),
        ];
        for (name, e) in exponents {
            let Some(e) = e else { continue };
            if !(e.value > 0.0 && e.value <= MAX_EXPONENT && err_ok(e.err)) {
                return Err(format!(
                    "{name} = {} ± {} is out of range: accepted 0 < {name} <= {MAX_EXPONENT} with a finite error",
                    num(e.value),
                    num(e.err)
                ));
            }
        }
        Ok(())
    }
}

/// A refit with part of the data left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowFit {
    /// What was left out, in words.
    pub left_out: String,
    /// Points in the refit.
    pub points: usize,
    /// The refit's `rho_c`, `beta`, `Delta`.
    pub rho_c: f64,
    /// See `rho_c`.
    pub beta: f64,
    /// See `rho_c`.
    pub delta: f64,
    /// The refit's `nu` (with its own `rho_c` and `Delta`), if fitted.
    pub nu: Option<f64>,
    /// Its collapse measure S.
    pub quality: f64,
}

/// The largest shifts of the parameters over the window refits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowError {
    /// Largest `|rho_c' - rho_c|`.
    pub rho_c: f64,
    /// Largest `|beta' - beta|`.
    pub beta: f64,
    /// Largest `|Delta' - Delta|`.
    pub delta: f64,
    /// Largest `|nu' - nu|` over the refits with a `nu`.
    pub nu: Option<f64>,
}

impl CollapseFit {
    /// The window error: the largest shift of each parameter over the
    /// window refits; `None` without refits.
    pub fn window_error(&self) -> Option<WindowError> {
        if self.window.is_empty() {
            return None;
        }
        let max =
            |f: &dyn Fn(&WindowFit) -> f64| self.window.iter().map(f).fold(0.0f64, |a, b| a.max(b));
        let nu = self.nu.and_then(|nu| {
            let d: Vec<f64> = self
                .window
                .iter()
                .filter_map(|w| w.nu.map(|v| (v - nu.value).abs()))
                .collect();
            (!d.is_empty()).then(|| d.iter().fold(0.0f64, |a, b| a.max(*b)))
        });
        Some(WindowError {
            rho_c: max(&|w| (w.rho_c - self.rho_c.value).abs()),
            beta: max(&|w| (w.beta - self.beta.value).abs()),
            delta: max(&|w| (w.delta - self.delta.value).abs()),
            nu,
        })
    }
}

/// The largest magnitude a number of the table may have: the fit takes
/// squares and powers of the values, and 1e308 made them infinite (the fit
/// then failed with a message about the densities, not the cell).
pub const MAX_CELL: f64 = 1e150;

/// A numeric cell: empty is a missing value (a JSON null in the point's
/// `summary.json`); anything else must be a finite number of magnitude at
/// most [`MAX_CELL`]. A `nan` or a word used to read as missing, silently.
fn cell(line: u64, name: &str, v: &str) -> Result<Option<f64>> {
    let v = v.trim();
    if v.is_empty() {
        return Ok(None);
    }
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x.abs() <= MAX_CELL => Ok(Some(x)),
        _ => bail!(
            "line {line}: {name} = {v:?} is not a number of the table: accepted a finite number \
             of magnitude at most {MAX_CELL:e}, or an empty cell for a missing value"
        ),
    }
}

/// Reads a sweep table (CSV with a header row).
pub fn read_table(path: &Path) -> Result<Vec<Point>> {
    let text = crate::io::bounded::read_table_text(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    parse_table(&text).with_context(|| format!("{}", path.display()))
}

/// Parses a sweep table from CSV text in the tables' dialect.
pub fn parse_table(text: &str) -> Result<Vec<Point>> {
    let mut rows = records(text)?.into_iter();
    let header: Vec<String> = match rows.next() {
        Some((_, h)) => h.iter().map(str::to_owned).collect(),
        None => bail!("the table is empty"),
    };
    for (i, h) in header.iter().enumerate() {
        if let Some(j) = header[..i].iter().position(|g| g == h) {
            bail!(
                "the table has the column {h:?} twice (columns {} and {}): which one is meant?",
                j + 1,
                i + 1
            );
        }
    }
    let col = |name: &str| header.iter().position(|h| *h == name);
    let need = |name: &str| col(name).with_context(|| format!("the table has no column {name:?}"));
    let (c_n, c_rho, c_sigma, c_inv) = (need("n")?, need("rho")?, need("sigma")?, need("inv_eta")?);
    let (c_inv_err, c_xi, c_xi_err) = (col("inv_eta_err"), col("xi"), col("xi_err"));
    let (c_jam, c_stat, c_dir, c_idx) =
        (col("jammed"), col("stationary"), col("dir"), col("index"));
    let (c_lx, c_ly, c_conv) = (col("lx"), col("ly"), col("error_converged"));
    let mut points = Vec::new();
    for (row, (line_no, cells)) in rows.enumerate() {
        let get = |c: Option<usize>| c.and_then(|i| cells.get(i)).unwrap_or("");
        let n = get(Some(c_n)).parse::<usize>().with_context(|| {
            format!("line {line_no}: n = {:?} is not an integer", get(Some(c_n)))
        })?;
        let num = |c: usize, name: &str| {
            cell(line_no, name, get(Some(c)))?
                .with_context(|| format!("line {line_no}: {name} is missing"))
        };
        let opt = |c: Option<usize>, name: &str| match c {
            Some(i) => cell(line_no, name, get(Some(i))),
            None => Ok(None),
        };
        let flag = |c: Option<usize>| match get(c) {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        };
        let area = opt(c_lx, "lx")?.zip(opt(c_ly, "ly")?).map(|(x, y)| x * y);
        points.push(Point {
            index: get(c_idx).parse().unwrap_or(row),
            dir: Some(get(c_dir))
                .filter(|s| !s.is_empty())
                .map(PathBuf::from),
            n,
            rho: num(c_rho, "rho")?,
            sigma: num(c_sigma, "sigma")?,
            inv_eta: opt(Some(c_inv), "inv_eta")?,
            inv_eta_err: opt(c_inv_err, "inv_eta_err")?,
            xi: opt(c_xi, "xi")?,
            xi_err: opt(c_xi_err, "xi_err")?,
            jammed: flag(c_jam).unwrap_or(false),
            stationary: flag(c_stat),
            error_converged: flag(c_conv),
            area,
        });
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::table::csv_writer;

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

    #[test]
    fn quoted_fields_round_trip() {
        let rows = [
            vec!["index", "id", "dir", "n", "rho", "sigma", "inv_eta", "note"],
            vec![
                "0",
                "a",
                "points/a,b",
                "64",
                "8e-1",
                "1e-3",
                "1.5",
                "say \"hi\"\nthere",
            ],
            vec!["1", "b", "points/b", "64", "9e-1", "1e-3", "", ""],
        ];
        let mut w = csv_writer(Vec::new());
        for r in &rows {
            w.write_record(r).unwrap();
        }
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        // Plain fields as they are, a field that needs quotes quoted.
        assert!(text.starts_with("index,id,dir,n,rho,sigma,inv_eta,note\n0,a,\"points/a,b\",64,"));
        assert!(text.ends_with("\n1,b,points/b,64,9e-1,1e-3,,\n"));
        let back: Vec<Vec<String>> = records(&text)
            .unwrap()
            .into_iter()
            .map(|(_, r)| r.iter().map(str::to_owned).collect())
            .collect();
        let want: Vec<Vec<String>> = rows
            .iter()
            .map(|r| r.iter().map(|s| s.to_string()).collect())
            .collect();
        assert_eq!(back, want);
        let p = parse_table(&text).unwrap();
        assert_eq!(p[0].dir, Some(PathBuf::from("points/a,b")));
        assert_eq!(p[0].rho, 0.8);
        assert_eq!(p[1].inv_eta, None);
        // Blank lines are skipped and errors name the file's own line.
        let e = parse_table("n,rho,sigma,inv_eta\n\n  \nx,0.8,1e-3,1\n").unwrap_err();
        assert!(e.to_string().starts_with("line 4: n = \"x\""), "{e}");
    }
}
