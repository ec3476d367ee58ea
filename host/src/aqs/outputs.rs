//! What `shearjam aqs` writes: the stress-strain curve (`aqs.csv`, a row
//! per minimised state), the stress and energy drops between consecutive
//! states (`drops.csv`: the avalanches), the packing at the end (extended
//! XYZ and GSD), and `summary.json` with the yield stress (the steady
//! state's mean shear stress with a blocking error bar), the shear modulus
//! of the first loading branch and the drops' statistics.
//!
//! Everything here is a function of the rows and the final state, so a
//! resumed run writes the same bytes as an uninterrupted one (but for
//! `wall_s`).

use super::protocol::{Protocol, Row, Shear};
use crate::io::atomic::write_atomic;
use crate::io::gsd::GsdWriter;
use crate::io::table::{self, Sci};
use crate::io::Snapshot;
use crate::stats::{blocking_error, BlockingEstimate};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File names in an aqs folder.
pub mod files {
    /// The stress-strain curve.
    pub const TABLE: &str = "aqs.csv";
    /// The drops.
    pub const DROPS: &str = "drops.csv";
    /// The statistics (written last: its presence marks the folder done).
    pub const SUMMARY: &str = "summary.json";
    /// The final packing, extended XYZ.
    pub const FINAL_XYZ: &str = "final.xyz";
    /// The final packing, GSD (f64 positions).
    pub const FINAL_GSD: &str = "final.gsd";
}

/// A drop of `p_xy` counts when it exceeds this many times FIRE's force
/// tolerance: the stress of a state converged to `max |F_i| <= f` is known
/// to about `f` (a residual force `f` moves a particle by `f / k`, which
/// changes its contacts' stress by about `f`).
pub const STRESS_DROP_FACTOR: f64 = 1e3;

/// A drop of `U/N` counts when it exceeds this fraction of `U/N` before it
/// (the energy is known to rounding, about 1e-15 of itself).
pub const ENERGY_DROP_FRACTION: f64 = 1e-9;

/// Steps of the first loading branch fitted for the shear modulus, at most.
pub const MODULUS_STEPS: usize = 100;

/// One row of `aqs.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AqsRow {
    /// Strain steps made.
    pub step: u64,
    /// The total strain.
    pub strain: Sci,
    /// The shear stress `p_xy`.
    pub p_xy: Sci,
    /// The pressure.
    pub pressure: Sci,
    /// `U/N` at the minimum.
    pub energy_per_particle: Sci,
    /// `U/N` after the affine step, before the minimisation.
    pub energy_affine: Sci,
    /// Overlapping pairs.
    pub contacts: u32,
    /// FIRE iterations.
    pub fire_steps: u64,
    /// Why FIRE stopped.
    pub fire_stop: String,
    /// The largest force left.
    pub max_force: Sci,
}

impl From<&Row> for AqsRow {
    fn from(r: &Row) -> Self {
        Self {
            step: r.step,
            strain: Sci(r.strain),
            p_xy: Sci(r.p_xy),
            pressure: Sci(r.pressure),
            energy_per_particle: Sci(r.energy),
            energy_affine: Sci(r.energy_affine),
            contacts: r.contacts,
            fire_steps: r.fire_steps,
            fire_stop: r.fire_stop.clone(),
            max_force: Sci(r.max_force),
        }
    }
}

/// One row of `drops.csv`: a step whose stress or energy fell by more than
/// its threshold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DropRow {
    /// The step after the drop.
    pub step: u64,
    /// Its strain.
    pub strain: Sci,
    /// `p_xy` before minus after (positive: a drop).
    pub stress_drop: Sci,
    /// `U/N` before minus after (positive: a drop).
    pub energy_drop: Sci,
    /// `p_xy` before.
    pub p_xy_before: Sci,
    /// The stress fell by more than its threshold.
    pub stress_event: bool,
    /// After the transient.
    pub steady: bool,
}

/// The thresholds of a drop for `p`: `(stress, energy fraction)`.
pub fn thresholds(p: &Protocol) -> (f64, f64) {
    (STRESS_DROP_FACTOR * p.max_force, ENERGY_DROP_FRACTION)
}

/// The drops along `rows`.
pub fn drops(rows: &[Row], p: &Protocol) -> Vec<DropRow> {
    let (ds, de) = thresholds(p);
    rows.windows(2)
        .filter_map(|w| {
            let (a, b) = (&w[0], &w[1]);
            let stress = a.p_xy - b.p_xy;
            let energy = a.energy - b.energy;
            let stress_event = stress > ds;
            (stress_event || energy > de * a.energy).then_some(DropRow {
                step: b.step,
                strain: Sci(b.strain),
                stress_drop: Sci(stress),
                energy_drop: Sci(energy),
                p_xy_before: Sci(a.p_xy),
                stress_event,
                steady: a.strain >= p.transient,
            })
        })
        .collect()
}

/// A steady-state mean with its blocking error bar.
#[derive(Clone, Debug, Serialize)]
pub struct Mean {
    /// States averaged.
    pub samples: usize,
    /// The mean.
    pub mean: f64,
    /// Its blocking error (`None` with too few states).
    pub error: Option<f64>,
    /// The blocking analysis (steps between independent states: `2 tau_int`).
    pub blocking: Option<BlockingEstimate>,
}

/// The mean of `v` with its blocking error; `None` when empty.
fn mean_of(v: &[f64]) -> Option<Mean> {
    if v.is_empty() {
        return None;
    }
    let blocking = blocking_error(v);
    Some(Mean {
        samples: v.len(),
        mean: v.iter().sum::<f64>() / v.len() as f64,
        error: blocking.map(|b| b.error),
        blocking,
    })
}

/// The shear modulus: `p_xy = p_0 + G strain` fitted on the first loading
/// branch (the states before the first stress drop, at most
/// [`MODULUS_STEPS`] steps).
#[derive(Clone, Debug, Serialize)]
pub struct Modulus {
    /// `G`.
    pub g: f64,
    /// Its standard error.
    pub g_err: f64,
    /// `p_0`.
    pub p_xy_0: f64,
    /// States fitted.
    pub points: usize,
    /// The largest strain fitted.
    pub up_to_strain: f64,
}

/// The drops' statistics.
#[derive(Clone, Debug, Serialize)]
pub struct Drops {
    /// A stress drop counts above this (`1000 x` FIRE's force tolerance).
    pub stress_threshold: f64,
    /// An energy drop counts above this fraction of `U/N` before it.
    pub energy_threshold_fraction: f64,
    /// Stress drops over the whole shear.
    pub stress_drops: usize,
    /// Stress drops after the transient.
    pub steady_stress_drops: usize,
    /// Steady stress drops per unit strain.
    pub steady_per_strain: Option<f64>,
    /// The steady stress drops' mean size.
    pub steady_mean_stress_drop: Option<f64>,
    /// The largest steady stress drop.
    pub steady_max_stress_drop: Option<f64>,
    /// The steady stress drops' mean energy drop (`U/N`).
    pub steady_mean_energy_drop: Option<f64>,
    /// Energy drops with no stress drop (the elastic unloading of a packing
    /// under negative stress).
    pub energy_only_drops: usize,
}

/// The whole `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// What made it.
    pub command: &'static str,
    /// The program's version.
    pub version: &'static str,
    /// The commit it was built from.
    pub commit: &'static str,
    /// The protocol.
    pub protocol: Protocol,
    /// The box.
    pub lx: f64,
    /// The box side along the gradient.
    pub ly: f64,
    /// Strain steps made.
    pub steps: u64,
    /// The strain reached.
    pub strain: f64,
    /// The yield stress: the mean `p_xy` of the states at strain at least
    /// `transient`.
    pub yield_stress: Option<Mean>,
    /// The steady state's mean pressure.
    pub pressure: Option<Mean>,
    /// The steady state's mean `U/N`.
    pub energy_per_particle: Option<Mean>,
    /// The steady state's mean contact number `2 N_c / N`.
    pub z: Option<Mean>,
    /// The first loading branch's slope.
    pub shear_modulus: Option<Modulus>,
    /// The avalanches.
    pub drops: Drops,
    /// FIRE iterations over every minimisation.
    pub fire_steps: u64,
    /// Minimisations that did not converge (step cap or stuck).
    pub unconverged: usize,
    /// Seconds of this process (the one field a resumed run does not
    /// reproduce).
    pub wall_s: f64,
}

/// The summary of `s` under `p`.
pub fn summarise(p: &Protocol, s: &Shear, drops_: &[DropRow], wall_s: f64) -> Summary {
    let steady: Vec<&Row> = s
        .rows
        .iter()
        .filter(|r| r.step > 0 && r.strain >= p.transient)
        .collect();
    let col = |f: &dyn Fn(&Row) -> f64| mean_of(&steady.iter().map(|r| f(r)).collect::<Vec<_>>());
    let n = p.n as f64;
    let first_drop = drops_
        .iter()
        .find(|d| d.stress_event)
        .map_or(u64::MAX, |d| d.step);
    let branch: Vec<&Row> = s
        .rows
        .iter()
        .take_while(|r| r.step < first_drop)
        .take(MODULUS_STEPS + 1)
        .collect();
    let shear_modulus = (branch.len() >= 3)
        .then(|| {
            let x: Vec<f64> = branch.iter().map(|r| r.strain).collect();
            let y: Vec<f64> = branch.iter().map(|r| r.p_xy).collect();
            crate::jam::outputs::fit_line(&x, &y).map(|l| Modulus {
                g: l.slope,
                g_err: l.slope_err,
                p_xy_0: l.intercept,
                points: l.points,
                up_to_strain: x[x.len() - 1],
            })
        })
        .flatten();
    let stress: Vec<&DropRow> = drops_.iter().filter(|d| d.stress_event).collect();
    let steady_drops: Vec<&DropRow> = stress.iter().copied().filter(|d| d.steady).collect();
    let of = |f: &dyn Fn(&DropRow) -> f64| {
        (!steady_drops.is_empty())
            .then(|| steady_drops.iter().map(|d| f(d)).sum::<f64>() / steady_drops.len() as f64)
    };
    let strain = s.rows.last().map_or(0.0, |r| r.strain);
    let steady_strain = strain - p.transient;
    let (ds, de) = thresholds(p);
    Summary {
        command: "aqs",
        version: crate::checkpoint::PROGRAM_VERSION,
        commit: crate::provenance::COMMIT,
        protocol: p.clone(),
        lx: s.lx,
        ly: s.ly,
        steps: s.step(),
        strain,
        yield_stress: col(&|r| r.p_xy),
        pressure: col(&|r| r.pressure),
        energy_per_particle: col(&|r| r.energy),
        z: col(&|r| 2.0 * f64::from(r.contacts) / n),
        shear_modulus,
        drops: Drops {
            stress_threshold: ds,
            energy_threshold_fraction: de,
            stress_drops: stress.len(),
            steady_stress_drops: steady_drops.len(),
            steady_per_strain: (steady_strain > 0.0)
                .then(|| steady_drops.len() as f64 / steady_strain),
            steady_mean_stress_drop: of(&|d| d.stress_drop.0),
            steady_max_stress_drop: steady_drops
                .iter()
                .map(|d| d.stress_drop.0)
                .reduce(f64::max),
            steady_mean_energy_drop: of(&|d| d.energy_drop.0),
            energy_only_drops: drops_.len() - stress.len(),
        },
        fire_steps: s.rows.iter().map(|r| r.fire_steps).sum(),
        unconverged: s.rows.iter().filter(|r| r.fire_stop != "forces").count(),
        wall_s,
    }
}

/// The final packing as a snapshot, with its last row as log entries.
pub fn snapshot(p: &Protocol, s: &Shear) -> Snapshot {
    let last = s.rows.last();
    let get = |f: fn(&Row) -> f64| last.map_or(f64::NAN, f);
    Snapshot {
        lx: s.lx,
        ly: s.ly,
        gamma: s.gamma,
        strain: get(|r| r.strain),
        time: 0.0,
        step: s.step(),
        x: s.x.clone(),
        y: s.y.clone(),
        radius: s.radius.clone(),
        log: vec![
            ("seed".into(), p.seed as f64),
            ("phi".into(), p.phi),
            ("p_xy".into(), get(|r| r.p_xy)),
            ("pressure".into(), get(|r| r.pressure)),
            ("energy_per_particle".into(), get(|r| r.energy)),
            ("remaps".into(), s.remaps as f64),
            // The GSD box is f32 (the HOOMD schema): the exact one.
            ("box_lx".into(), s.lx),
            ("box_ly".into(), s.ly),
        ],
    }
}

/// Writes `aqs.csv` (at every checkpoint, so a stopped run shows its curve).
pub fn write_table(dir: &Path, s: &Shear) -> Result<()> {
    let rows: Vec<AqsRow> = s.rows.iter().map(AqsRow::from).collect();
    let path = dir.join(files::TABLE);
    write_atomic(&path, &table::write_rows(&rows)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Writes every output of a finished shear into `dir`: the curve, the
/// drops, the final packing, and the summary last.
pub fn write_all(dir: &Path, p: &Protocol, s: &Shear, wall_s: f64) -> Result<Summary> {
    write_table(dir, s)?;
    let d = drops(&s.rows, p);
    let path = dir.join(files::DROPS);
    write_atomic(&path, &table::write_rows(&d)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let snap = snapshot(p, s);
    let path = dir.join(files::FINAL_XYZ);
    let mut text = Vec::new();
    crate::io::xyz::write_xyz(&mut text, &snap)
        .with_context(|| format!("cannot write {}", path.display()))?;
    write_atomic(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
    let path = dir.join(files::FINAL_GSD);
    let mut w = GsdWriter::create(&path, "shearjam aqs")
        .with_context(|| format!("cannot write {}", path.display()))?;
    w.set_f64(true);
    w.write_frame(&snap)
        .with_context(|| format!("cannot write {}", path.display()))?;
    drop(w);
    let summary = summarise(p, s, &d, wall_s);
    let path = dir.join(files::SUMMARY);
    let json = serde_json::to_string_pretty(&summary).expect("the summary serialises") + "\n";
    write_atomic(&path, json.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(step: u64, p_xy: f64, energy: f64) -> Row {
        Row {
            step,
            strain: step as f64 * 0.01,
            p_xy,
            pressure: 1e-2,
            energy,
            energy_affine: energy,
            contacts: 100,
            fire_steps: 10,
            fire_stop: "forces".into(),
            max_force: 1e-14,
        }
    }

    /// A loading branch, a drop, another: the drops found, the modulus
    /// from the first branch only, the steady mean after the transient.
    #[test]
    fn drops_modulus_and_yield_stress() {
        let p = Protocol {
            n: 64,
            phi: 0.86,
            seed: 1,
            dgamma: 0.01,
            strain: 0.1,
            transient: 0.045,
            max_force: 1e-13,
            rms_force: 5e-14,
            max_steps: 1000,
            checkpoint_every: 10,
        };
        let stress = [
            0.0, 1e-3, 2e-3, 3e-3, 1e-3, 2e-3, 3e-3, 1e-3, 2e-3, 3e-3, 4e-3,
        ];
        let energy = [1.0, 1.1, 1.2, 1.3, 1.0, 1.1, 1.2, 1.2, 1.3, 1.4, 1.5];
        let rows: Vec<Row> = (0..11)
            .map(|k| row(k, stress[k as usize], energy[k as usize] * 1e-5))
            .collect();
        let d = drops(&rows, &p);
        assert_eq!(d.iter().map(|d| d.step).collect::<Vec<_>>(), vec![4, 7]);
        assert!((d[0].stress_drop.0 - 2e-3).abs() < 1e-15 && d[0].stress_event);
        assert!(!d[0].steady && d[1].steady);
        let s = Shear {
            lx: 1.0,
            ly: 1.0,
            x: vec![],
            y: vec![],
            radius: vec![],
            gamma: 0.0,
            remaps: 0,
            rows,
        };
        let sum = summarise(&p, &s, &d, 0.0);
        let g = sum.shear_modulus.unwrap();
        assert_eq!(g.points, 4);
        assert!((g.g - 0.1).abs() < 1e-12, "G = {}", g.g);
        let y = sum.yield_stress.unwrap();
        assert_eq!(y.samples, 6);
        assert!((y.mean - 15e-3 / 6.0).abs() < 1e-15);
        assert_eq!(sum.drops.stress_drops, 2);
        assert_eq!(sum.drops.steady_stress_drops, 1);
        assert_eq!(sum.drops.energy_only_drops, 0);
    }

    #[test]
    fn aqs_table_header() {
        assert_eq!(
            table::header::<AqsRow>(),
            "step,strain,p_xy,pressure,energy_per_particle,energy_affine,contacts,fire_steps,fire_stop,max_force\n"
        );
    }
}
