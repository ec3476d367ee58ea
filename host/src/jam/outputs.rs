//! What `shearjam jam` writes: the per-packing table (`jam.csv`), the
//! compressions above phi_J (`above.csv`), the packings (one GSD and one
//! extended XYZ file per N, a frame per seed), and `summary.json` with the
//! distribution of phi_J per N, its finite-size extrapolation and the fitted
//! exponents above phi_J.

use super::protocol::{Packing, Protocol, State};
use crate::io::atomic::write_atomic;
use crate::io::gsd::GsdWriter;
use crate::io::table::{self, Sci};
use crate::io::Snapshot;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File names in a jam folder.
pub mod files {
    /// One row per packing.
    pub const TABLE: &str = "jam.csv";
    /// One row per packing and compression above its phi_J.
    pub const ABOVE: &str = "above.csv";
    /// The statistics and fits.
    pub const SUMMARY: &str = "summary.json";
}

/// The isostatic contact number of frictionless disks, `2d`.
pub const Z_ISO: f64 = 4.0;

/// The large-N jamming packing fraction of this mixture that O'Hern et al.
/// (2003) report.
pub const PHI_J_LITERATURE: f64 = 0.842;

/// Mean, sample standard deviation and standard error of some values.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Moments {
    /// How many.
    pub count: usize,
    /// The mean.
    pub mean: f64,
    /// The sample standard deviation (n - 1); 0 for one value.
    pub std: f64,
    /// `std / sqrt(count)`.
    pub stderr: f64,
    /// The smallest.
    pub min: f64,
    /// The largest.
    pub max: f64,
}

/// The [`Moments`] of `v` (`None` when empty).
pub fn moments(v: &[f64]) -> Option<Moments> {
    if v.is_empty() {
        return None;
    }
    let k = v.len() as f64;
    let mean = v.iter().sum::<f64>() / k;
    let var = if v.len() > 1 {
        v.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / (k - 1.0)
    } else {
        0.0
    };
    let std = var.sqrt();
    Some(Moments {
        count: v.len(),
        mean,
        std,
        stderr: std / k.sqrt(),
        min: v.iter().copied().fold(f64::INFINITY, f64::min),
        max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// A straight-line fit `y = a + b x` by least squares, with the standard
/// errors from the residuals (zero with two points).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Line {
    /// The intercept `a`.
    pub intercept: f64,
    /// Its standard error.
    pub intercept_err: f64,
    /// The slope `b`.
    pub slope: f64,
    /// Its standard error.
    pub slope_err: f64,
    /// Points fitted.
    pub points: usize,
}

/// The least-squares [`Line`] through `(x, y)`; `None` with fewer than two
/// points or all `x` equal.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<Line> {
    let k = x.len().min(y.len());
    if k < 2 {
        return None;
    }
    let kf = k as f64;
    let mx = x[..k].iter().sum::<f64>() / kf;
    let my = y[..k].iter().sum::<f64>() / kf;
    let sxx: f64 = x[..k].iter().map(|a| (a - mx) * (a - mx)).sum();
    if sxx.is_nan() || sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = x[..k]
        .iter()
        .zip(&y[..k])
        .map(|(a, b)| (a - mx) * (b - my))
        .sum();
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let (slope_err, intercept_err) = if k > 2 {
        let rss: f64 = x[..k]
            .iter()
            .zip(&y[..k])
            .map(|(a, b)| (b - intercept - slope * a).powi(2))
            .sum();
        let s2 = rss / (kf - 2.0);
        ((s2 / sxx).sqrt(), (s2 * (1.0 / kf + mx * mx / sxx)).sqrt())
    } else {
        (0.0, 0.0)
    };
    Some(Line {
        intercept,
        intercept_err,
        slope,
        slope_err,
        points: k,
    })
}

/// A power law `y = A x^b` fitted as a line in log-log.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct PowerLaw {
    /// The exponent `b`.
    pub exponent: f64,
    /// Its standard error.
    pub exponent_err: f64,
    /// The prefactor `A`.
    pub prefactor: f64,
    /// Points fitted (those with `y > 0`).
    pub points: usize,
}

/// [`PowerLaw`] through the points with positive `x` and `y`.
pub fn fit_power(x: &[f64], y: &[f64]) -> Option<PowerLaw> {
    let (lx, ly): (Vec<f64>, Vec<f64>) = x
        .iter()
        .zip(y)
        .filter(|(a, b)| **a > 0.0 && **b > 0.0)
        .map(|(a, b)| (a.ln(), b.ln()))
        .unzip();
    let l = fit_line(&lx, &ly)?;
    Some(PowerLaw {
        exponent: l.slope,
        exponent_err: l.slope_err,
        prefactor: l.intercept.exp(),
        points: l.points,
    })
}

/// One size's results in `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SizeSummary {
    /// Particles.
    pub n: usize,
    /// Packings tried.
    pub packings: usize,
    /// Packings whose energy reached the window.
    pub found: usize,
    /// phi_J over the found packings.
    pub phi_j: Option<Moments>,
    /// The contact number (all particles) at phi_J.
    pub z: Option<Moments>,
    /// The backbone's contact number at phi_J.
    pub z_backbone: Option<Moments>,
    /// The fraction of rattlers at phi_J.
    pub rattler_fraction: Option<Moments>,
    /// The pressure at phi_J.
    pub pressure: Option<Moments>,
    /// Per `phi - phi_J`: the mean pressure and the mean of `z_backbone(phi)
    /// - z_backbone(phi_J)` over the packings.
    pub above: Vec<AboveMean>,
    /// `p = A (phi - phi_J)^b` through the means.
    pub pressure_fit: Option<PowerLaw>,
    /// `z_backbone - z_backbone(phi_J) = A (phi - phi_J)^b` through the means.
    pub dz_fit: Option<PowerLaw>,
    /// `z_backbone - 4 = A (phi - phi_J)^b` through the means (positive ones).
    pub dz_iso_fit: Option<PowerLaw>,
}

/// The means at one `phi - phi_J`.
#[derive(Clone, Debug, Serialize)]
pub struct AboveMean {
    /// `phi - phi_J`.
    pub dphi: f64,
    /// Packings whose minimum at this `phi` is unjammed (`U/N <= u_low`:
    /// the compression made a marginal packing rearrange); left out of the
    /// means.
    pub unjammed: usize,
    /// The pressure.
    pub pressure: Moments,
    /// `z_backbone(phi) - z_backbone(phi_J)`.
    pub dz_backbone: Moments,
    /// `z_backbone(phi)`.
    pub z_backbone: Moments,
}

/// The whole `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// What made it.
    pub command: String,
    /// The protocol's parameters.
    pub protocol: ProtocolRecord,
    /// Per N.
    pub sizes: Vec<SizeSummary>,
    /// `mean phi_J(N) = phi_inf + c std(N)` across sizes (O'Hern et al.'s
    /// extrapolation: shift and width scale alike): the intercept is the
    /// large-N phi_J.
    pub phi_inf_from_width: Option<Line>,
    /// `std phi_J(N) = A N^-Omega`.
    pub width_fit: Option<PowerLaw>,
    /// The literature's large-N phi_J.
    pub phi_j_literature: f64,
    /// Its source.
    pub literature: &'static str,
}

/// The protocol as recorded.
#[derive(Clone, Debug, Serialize)]
pub struct ProtocolRecord {
    /// Starting packing fraction.
    pub phi_start: f64,
    /// First compression step.
    pub dphi: f64,
    /// The energy window's lower end (U/N).
    pub u_low: f64,
    /// Its upper end.
    pub u_high: f64,
    /// FIRE's max-force bound.
    pub max_force: f64,
    /// FIRE's rms-force bound.
    pub rms_force: f64,
    /// FIRE's step cap.
    pub max_steps: u64,
    /// The cap on minimisations per packing.
    pub max_trials: u32,
    /// Compressions above phi_J.
    pub above: Vec<f64>,
    /// The seeds.
    pub seeds: Vec<u64>,
    /// The sizes.
    pub n: Vec<usize>,
}

impl ProtocolRecord {
    /// The record of `p` over `n` and `seeds`.
    pub fn of(p: &Protocol, n: &[usize], seeds: &[u64]) -> Self {
        Self {
            phi_start: p.phi_start,
            dphi: p.dphi,
            u_low: p.u_low,
            u_high: p.u_high,
            max_force: p.max_force,
            rms_force: p.rms_force,
            max_steps: p.max_steps,
            max_trials: p.max_trials,
            above: p.above.clone(),
            seeds: seeds.to_vec(),
            n: n.to_vec(),
        }
    }
}

/// The summary of `packings` (any order), for the sizes `ns`.
pub fn summarise(packings: &[Packing], ns: &[usize], protocol: ProtocolRecord) -> Summary {
    let mut sizes = Vec::new();
    for &n in ns {
        let all: Vec<&Packing> = packings.iter().filter(|p| p.n == n).collect();
        let found: Vec<&Packing> = all.iter().copied().filter(|p| p.found).collect();
        let of =
            |f: &dyn Fn(&Packing) -> f64| moments(&found.iter().map(|p| f(p)).collect::<Vec<_>>());
        let mut above = Vec::new();
        for (k, &d) in protocol.above.iter().enumerate() {
            // A compression that found an unjammed minimum (a marginal
            // packing that rearranged) is counted, not averaged.
            let tried: Vec<(&State, &State)> = found
                .iter()
                .filter_map(|p| p.above.get(k).map(|s| (s, &p.jammed)))
                .collect();
            let states: Vec<(&State, &State)> = tried
                .iter()
                .copied()
                .filter(|(s, _)| s.u_per_particle > protocol.u_low)
                .collect();
            let unjammed = tried.len() - states.len();
            let pick = |f: &dyn Fn(&State, &State) -> f64| {
                moments(&states.iter().map(|(s, j)| f(s, j)).collect::<Vec<_>>())
            };
            if let (Some(pressure), Some(dz_backbone), Some(z_backbone)) = (
                pick(&|s, _| s.pressure),
                pick(&|s, j| s.z_backbone - j.z_backbone),
                pick(&|s, _| s.z_backbone),
            ) {
                above.push(AboveMean {
                    dphi: d,
                    unjammed,
                    pressure,
                    dz_backbone,
                    z_backbone,
                });
            }
        }
        let dphis: Vec<f64> = above.iter().map(|a| a.dphi).collect();
        let col = |f: &dyn Fn(&AboveMean) -> f64| above.iter().map(f).collect::<Vec<f64>>();
        sizes.push(SizeSummary {
            n,
            packings: all.len(),
            found: found.len(),
            phi_j: of(&|p| p.jammed.phi),
            z: of(&|p| p.jammed.z),
            z_backbone: of(&|p| p.jammed.z_backbone),
            rattler_fraction: of(&|p| p.jammed.rattlers as f64 / p.n as f64),
            pressure: of(&|p| p.jammed.pressure),
            pressure_fit: fit_power(&dphis, &col(&|a| a.pressure.mean)),
            dz_fit: fit_power(&dphis, &col(&|a| a.dz_backbone.mean)),
            dz_iso_fit: fit_power(&dphis, &col(&|a| a.z_backbone.mean - Z_ISO)),
            above,
        });
    }
    let with: Vec<(f64, f64, f64)> = sizes
        .iter()
        .filter_map(|s| {
            s.phi_j
                .filter(|m| m.count > 1)
                .map(|m| (s.n as f64, m.mean, m.std))
        })
        .collect();
    let widths: Vec<f64> = with.iter().map(|w| w.2).collect();
    let means: Vec<f64> = with.iter().map(|w| w.1).collect();
    let sizes_n: Vec<f64> = with.iter().map(|w| w.0).collect();
    let width_fit = fit_power(&sizes_n, &widths).map(|mut f| {
        f.exponent = -f.exponent;
        f
    });
    Summary {
        command: "jam".into(),
        protocol,
        sizes,
        phi_inf_from_width: fit_line(&widths, &means),
        width_fit,
        phi_j_literature: PHI_J_LITERATURE,
        literature: "O'Hern, Silbert, Liu and Nagel, PRE 68, 011306 (2003): 2D 50:50 disks, diameter ratio 1.4",
    }
}

/// One row of `jam.csv`: a packing at its phi_J.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JamRow {
    /// Particles.
    pub n: usize,
    /// The random start's seed.
    pub seed: u64,
    /// The bisection ended inside the energy window.
    pub found: bool,
    /// The jamming packing fraction.
    pub phi_j: Sci,
    /// U/N there.
    pub energy_per_particle: Sci,
    /// Pressure.
    pub pressure: Sci,
    /// Contacts.
    pub contacts: u32,
    /// Rattlers (fewer than 3 contacts, recursively).
    pub rattlers: usize,
    /// Contacts of the backbone (rattlers left out).
    pub backbone_contacts: u32,
    /// Contact number.
    pub z: Sci,
    /// Contact number of the backbone.
    pub z_backbone: Sci,
    /// The largest force left.
    pub max_force: Sci,
    /// Why FIRE stopped.
    pub fire_stop: String,
    /// Minimisations of the bisection.
    pub minimisations: u32,
    /// FIRE steps over them.
    pub fire_steps: u64,
}

/// One row of `above.csv`: a packing compressed by `dphi` above its phi_J.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AboveRow {
    /// Particles.
    pub n: usize,
    /// The random start's seed.
    pub seed: u64,
    /// `phi - phi_J`.
    pub dphi: Sci,
    /// The packing fraction.
    pub phi: Sci,
    /// U/N.
    pub energy_per_particle: Sci,
    /// Pressure.
    pub pressure: Sci,
    /// Contacts.
    pub contacts: u32,
    /// Rattlers.
    pub rattlers: usize,
    /// Contacts of the backbone.
    pub backbone_contacts: u32,
    /// Contact number.
    pub z: Sci,
    /// Contact number of the backbone.
    pub z_backbone: Sci,
    /// Its rise above phi_J's.
    pub dz_backbone: Sci,
    /// The largest force left.
    pub max_force: Sci,
    /// Why FIRE stopped.
    pub fire_stop: String,
}

/// `jam.csv`'s rows.
pub fn table_rows(packings: &[Packing]) -> Vec<JamRow> {
    packings
        .iter()
        .map(|p| {
            let j = &p.jammed;
            JamRow {
                n: p.n,
                seed: p.seed,
                found: p.found,
                phi_j: Sci(j.phi),
                energy_per_particle: Sci(j.u_per_particle),
                pressure: Sci(j.pressure),
                contacts: j.contacts,
                rattlers: j.rattlers,
                backbone_contacts: j.backbone_contacts,
                z: Sci(j.z),
                z_backbone: Sci(j.z_backbone),
                max_force: Sci(j.max_force),
                fire_stop: j.reason.name().to_string(),
                minimisations: p.trials,
                fire_steps: p.steps,
            }
        })
        .collect()
}

/// `above.csv`'s rows.
pub fn above_rows(packings: &[Packing], dphis: &[f64]) -> Vec<AboveRow> {
    let mut rows = Vec::new();
    for p in packings {
        for (s, d) in p.above.iter().zip(dphis) {
            rows.push(AboveRow {
                n: p.n,
                seed: p.seed,
                dphi: Sci(*d),
                phi: Sci(s.phi),
                energy_per_particle: Sci(s.u_per_particle),
                pressure: Sci(s.pressure),
                contacts: s.contacts,
                rattlers: s.rattlers,
                backbone_contacts: s.backbone_contacts,
                z: Sci(s.z),
                z_backbone: Sci(s.z_backbone),
                dz_backbone: Sci(s.z_backbone - p.jammed.z_backbone),
                max_force: Sci(s.max_force),
                fire_stop: s.reason.name().to_string(),
            });
        }
    }
    rows
}

/// The packing as a snapshot, with its results as log entries.
pub fn snapshot(p: &Packing, frame: u64) -> Snapshot {
    let j = &p.jammed;
    Snapshot {
        lx: p.lx,
        ly: p.ly,
        gamma: 0.0,
        strain: 0.0,
        time: 0.0,
        step: frame,
        x: p.x.clone(),
        y: p.y.clone(),
        radius: p.radius.clone(),
        log: vec![
            ("seed".into(), p.seed as f64),
            ("phi".into(), j.phi),
            ("energy_per_particle".into(), j.u_per_particle),
            ("pressure".into(), j.pressure),
            ("z".into(), j.z),
            ("z_backbone".into(), j.z_backbone),
            ("rattlers".into(), j.rattlers as f64),
            ("found".into(), f64::from(u8::from(p.found))),
            // The GSD box is f32 (the HOOMD schema): the exact one.
            ("box_lx".into(), p.lx),
            ("box_ly".into(), p.ly),
        ],
    }
}

/// The names of the packing files of size `n`.
pub fn packing_names(n: usize) -> (String, String) {
    (format!("packings_n{n}.gsd"), format!("packings_n{n}.xyz"))
}

/// Writes every output into `dir`: the packings of each size (GSD with
/// f64 positions, extended XYZ; a frame per packing in seed order), the two
/// tables and the summary (last: its presence marks the folder complete).
pub fn write_all(dir: &Path, packings: &[Packing], ns: &[usize], summary: &Summary) -> Result<()> {
    for &n in ns {
        let of_n: Vec<&Packing> = packings.iter().filter(|p| p.n == n).collect();
        let (gsd, xyz) = packing_names(n);
        let path = dir.join(&gsd);
        let mut w = GsdWriter::create(&path, "shearjam jam")
            .with_context(|| format!("cannot write {}", path.display()))?;
        w.set_f64(true);
        let mut text = Vec::new();
        for (k, p) in of_n.iter().enumerate() {
            let s = snapshot(p, k as u64);
            w.write_frame(&s)
                .with_context(|| format!("cannot write {}", path.display()))?;
            crate::io::xyz::write_xyz(&mut text, &s)
                .with_context(|| format!("cannot write {xyz}"))?;
        }
        let path = dir.join(&xyz);
        write_atomic(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    for (name, bytes) in [
        (files::TABLE, table::write_rows(&table_rows(packings))?),
        (
            files::ABOVE,
            table::write_rows(&above_rows(packings, &summary.protocol.above))?,
        ),
        (
            files::SUMMARY,
            (serde_json::to_string_pretty(summary).expect("the summary serialises") + "\n")
                .into_bytes(),
        ),
    ] {
        let path = dir.join(name);
        write_atomic(&path, &bytes).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_and_fits() {
        let m = moments(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((m.count, m.mean, m.std), (3, 2.0, 1.0));
        assert!((m.stderr - 1.0 / 3f64.sqrt()).abs() < 1e-15);
        assert!(moments(&[]).is_none());
        let l = fit_line(&[0.0, 1.0, 2.0], &[1.0, 3.0, 5.0]).unwrap();
        assert!((l.slope - 2.0).abs() < 1e-12 && (l.intercept - 1.0).abs() < 1e-12);
        let x = [1e-4, 1e-3, 1e-2];
        let y: Vec<f64> = x.iter().map(|a: &f64| 3.0 * a.sqrt()).collect();
        let p = fit_power(&x, &y).unwrap();
        assert!((p.exponent - 0.5).abs() < 1e-12 && (p.prefactor - 3.0).abs() < 1e-10);
        assert!(fit_power(&[1.0], &[1.0]).is_none());
    }

    /// The two tables' headers, and their rows read back as written.
    #[test]
    fn jam_tables_round_trip() {
        assert_eq!(
            table::header::<JamRow>(),
            "n,seed,found,phi_j,energy_per_particle,pressure,contacts,rattlers,backbone_contacts,z,z_backbone,max_force,fire_stop,minimisations,fire_steps\n"
        );
        assert_eq!(
            table::header::<AboveRow>(),
            "n,seed,dphi,phi,energy_per_particle,pressure,contacts,rattlers,backbone_contacts,z,z_backbone,dz_backbone,max_force,fire_stop\n"
        );
        let jam = [JamRow {
            n: 64,
            seed: 3,
            found: true,
            phi_j: Sci(0.8412),
            energy_per_particle: Sci(1.5e-16),
            pressure: Sci(2e-8),
            contacts: 120,
            rattlers: 5,
            backbone_contacts: 118,
            z: Sci(3.75),
            z_backbone: Sci(4.0),
            max_force: Sci(1e-14),
            fire_stop: "force".into(),
            minimisations: 40,
            fire_steps: 123_456,
        }];
        let text = String::from_utf8(table::write_rows(&jam).unwrap()).unwrap();
        assert!(
            text.ends_with(
                "\n64,3,true,8.412e-1,1.5e-16,2e-8,120,5,118,3.75e0,4e0,1e-14,force,40,123456\n"
            ),
            "{text}"
        );
        let back: Vec<JamRow> = table::read_rows(&text, Path::new("jam.csv")).unwrap();
        assert_eq!(back, jam);
        let above = [AboveRow {
            n: 64,
            seed: 3,
            dphi: Sci(1e-4),
            phi: Sci(0.8413),
            energy_per_particle: Sci(1e-9),
            pressure: Sci(1e-4),
            contacts: 130,
            rattlers: 2,
            backbone_contacts: 129,
            z: Sci(4.0625),
            z_backbone: Sci(4.1),
            dz_backbone: Sci(0.1),
            max_force: Sci(1e-14),
            fire_stop: "force".into(),
        }];
        let text = String::from_utf8(table::write_rows(&above).unwrap()).unwrap();
        let back: Vec<AboveRow> = table::read_rows(&text, Path::new("above.csv")).unwrap();
        assert_eq!(back, above);
    }
}
