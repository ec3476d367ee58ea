//! A run's files while it runs: the time series and the trajectory, opened
//! fresh or cut back to a checkpoint's cursor on resume, and the final
//! products (last frame, `final.xyz`, `gx.csv`, `summary.json`, `run.log`).

use super::files;
use super::state::RunState;
use super::summary::Summary;
use super::RunError;
use crate::checkpoint;
use crate::config::GsdPrecision;
use crate::io::gsd::{FrameExtras, GsdWriter};
use crate::io::table::{self, Sci};
use crate::io::{self, xyz};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shearjam_kernel::{Scalar, StepReport};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::io::own_files;

/// One row of `timeseries.csv`: the state after a step, every value in
/// Rust `{:e}` ([`Sci`]). Its fields are the file's columns
/// ([`files::TIMESERIES_HEADER`] is their header line; a test checks).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeseriesRow {
    /// Time at the start of the step (of this run).
    pub time: Sci,
    /// Strain at the start of the step (of this run).
    pub strain: Sci,
    /// The strain rate of the step.
    pub gamma_dot: Sci,
    /// Energy per particle.
    pub energy_per_particle: Sci,
    /// Pressure.
    pub pressure: Sci,
    /// Interaction shear stress.
    pub p_xy: Sci,
    /// Contacts per particle, `2 contacts / N`.
    pub contact_number: Sci,
    /// The largest particle speed.
    pub max_speed: Sci,
    /// The step's dt.
    pub dt: Sci,
    /// The integrator's error estimate of the step.
    pub step_error: Sci,
}

/// The open outputs of a running run.
pub(super) struct Outputs {
    timeseries: BufWriter<File>,
    gsd: GsdWriter,
}

impl Outputs {
    /// Creates the outputs of a new run, or reopens those of a resumed one
    /// cut back to the checkpoint's cursor (see [`Outputs::reopen`]).
    pub fn open(out: &Path, st: &RunState, resumed: bool) -> Result<Self> {
        if resumed {
            return Self::reopen(out, st);
        }
        let ts_path = out.join(files::TIMESERIES);
        let gsd_path = out.join(files::TRAJECTORY);
        let mut f = own_files::open(
            &ts_path,
            OpenOptions::new().write(true).create(true).truncate(true),
        )
        .with_context(|| format!("cannot create {}", ts_path.display()))?;
        let header = st.timeseries_header();
        f.write_all(header.as_bytes())?;
        debug_assert_eq!(st.cursor.timeseries_bytes, header.len() as u64);
        let mut gsd =
            GsdWriter::create(&gsd_path, concat!("shearjam ", env!("CARGO_PKG_VERSION")))?;
        gsd.set_f64(st.config.gsd_precision == GsdPrecision::F64);
        Ok(Self {
            timeseries: BufWriter::new(f),
            gsd,
        })
    }

    /// The outputs of a resumed run, each cut back to exactly what it was
    /// at the checkpoint: `timeseries.csv` to its length (after checking
    /// that those bytes are this run's, by their CRC32), `trajectory.gsd` to
    /// its mark (length, header, index), so that the resumed files are the
    /// uninterrupted run's byte for byte. A file shorter than the checkpoint
    /// says, or not this run's, is refused: never padded, never mixed.
    /// The final products of an unfinished run are removed (a kill during
    /// the last writes can leave some): the run writes them again.
    fn reopen(out: &Path, st: &RunState) -> Result<Self> {
        let ts_path = out.join(files::TIMESERIES);
        let gsd_path = out.join(files::TRAJECTORY);
        // Links are refused before anything is read (the opens below refuse
        // them too, should one appear in between).
        for name in [files::TIMESERIES, files::TRAJECTORY, files::LOG] {
            let path = out.join(name);
            if std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_symlink()) {
                return Err(RunError::Input(format!(
                    "cannot resume: {} is a symbolic link: shearjam writes only files it made, never through a link",
                    path.display()
                ))
                .into());
            }
        }
        // Both files are checked before either is changed.
        check_prefix(
            &ts_path,
            st.cursor.timeseries_bytes,
            st.cursor.timeseries_crc,
        )?;
        if let Some(mark) = &st.cursor.gsd {
            GsdWriter::verify(&gsd_path, mark)
                .map_err(|e| RunError::Input(format!("cannot resume: {e}")))?;
        }
        let f = own_files::open(&ts_path, OpenOptions::new().write(true))
            .with_context(|| format!("cannot open {}", ts_path.display()))?;
        f.set_len(st.cursor.timeseries_bytes)?;
        drop(f);
        let mut gsd = match &st.cursor.gsd {
            Some(mark) => GsdWriter::restore(&gsd_path, mark)
                .map_err(|e| RunError::Input(format!("cannot resume: {e}")))?,
            None => GsdWriter::create(&gsd_path, concat!("shearjam ", env!("CARGO_PKG_VERSION")))?,
        };
        gsd.set_f64(st.config.gsd_precision == GsdPrecision::F64);
        if gsd.frames() != st.cursor.frames {
            return Err(RunError::Input(format!(
                "cannot resume: {} has {} frames at the checkpoint's length, the checkpoint says {}",
                gsd_path.display(),
                gsd.frames(),
                st.cursor.frames
            ))
            .into());
        }
        if !st.cursor.done {
            for name in [files::SUMMARY, files::FINAL, files::GX] {
                match std::fs::remove_file(out.join(name)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(e)
                            .with_context(|| format!("cannot remove {}", out.join(name).display()))
                    }
                    _ => {}
                }
            }
        }
        let f = own_files::open(&ts_path, OpenOptions::new().append(true))
            .with_context(|| format!("cannot open {}", ts_path.display()))?;
        Ok(Self {
            timeseries: BufWriter::new(f),
            gsd,
        })
    }

    /// Appends one time-series row for a step that started at `time` and
    /// `strain` (of this run).
    pub fn row<S: Scalar>(
        &mut self,
        st: &mut RunState,
        time: f64,
        strain: f64,
        rep: &StepReport<S>,
    ) -> Result<()> {
        let inv_n = 1.0 / st.kin.x.len() as f64;
        let line = table::row_bytes(&TimeseriesRow {
            time: Sci(time),
            strain: Sci(strain),
            gamma_dot: Sci(rep.gamma_dot.to_f64()),
            energy_per_particle: Sci(rep.energy.to_f64() * inv_n),
            pressure: Sci(rep.pressure.to_f64()),
            p_xy: Sci(rep.p_xy.to_f64()),
            contact_number: Sci(2.0 * rep.contacts as f64 * inv_n),
            max_speed: Sci(rep.max_speed.to_f64()),
            dt: Sci(st.kin.dt),
            step_error: Sci(rep.heun_error.to_f64()),
        })?;
        // The implicit integrator's two more columns (the header's).
        let line = match &st.implicit {
            Some(i) => {
                let mut line = line;
                if line.last() == Some(&b'\n') {
                    line.pop();
                }
                line.extend_from_slice(
                    format!(",{},{}\n", i.last_cg_iterations, i.last_rejected).as_bytes(),
                );
                line
            }
            None => line,
        };
        self.timeseries.write_all(&line)?;
        let mut crc = crc32fast::Hasher::new_with_initial(st.cursor.timeseries_crc);
        crc.update(&line);
        st.cursor.timeseries_crc = crc.finalize();
        st.cursor.timeseries_bytes += line.len() as u64;
        Ok(())
    }

    /// Appends the state as a trajectory frame, with the particles' velocities
    /// (non-affine, lab axes) and their image counts.
    pub fn frame(&mut self, st: &mut RunState, velocity: &[[f64; 2]]) -> Result<()> {
        let mut s = st.snapshot();
        // GSD stores the box in f32: keep the exact sides for restarts.
        s.log = vec![
            ("shear/remaps".to_string(), st.kin.remaps as f64),
            ("box/lx".to_string(), st.kin.lx),
            ("box/ly".to_string(), st.kin.ly),
        ];
        let image: Vec<[i32; 2]> = st
            .kin
            .image_x
            .iter()
            .zip(&st.kin.image_y)
            .map(|(&a, &b)| [a, b])
            .collect();
        let extras = FrameExtras {
            velocity: Some(velocity),
            image: Some(&image),
        };
        self.gsd.write_frame_with(&s, &extras)?;
        st.cursor.gsd = Some(self.gsd.mark());
        st.cursor.frames += 1;
        st.cursor.last_frame_step = Some(st.kin.step);
        Ok(())
    }

    /// Flushes the time series to the file (before a checkpoint records its
    /// length).
    pub fn flush(&mut self) -> Result<()> {
        self.timeseries.flush()?;
        Ok(())
    }

    /// Flushes and syncs the time series at the end of a session.
    pub fn close(&mut self) -> Result<()> {
        self.timeseries.flush()?;
        self.timeseries.get_ref().sync_data()?;
        Ok(())
    }

    /// The last frame of a finished run, unless its last step wrote one
    /// (before the checkpoint that marks the run done records the file).
    pub fn last_frame(&mut self, st: &mut RunState, velocity: &[[f64; 2]]) -> Result<()> {
        if st.cursor.last_frame_step != Some(st.kin.step) {
            self.frame(st, velocity)?;
        }
        Ok(())
    }
}

/// Writes the final products of a finished run, `final.xyz`, `gx.csv` and
/// `summary.json` (last), each atomically. It comes after the checkpoint
/// that marks the run done, so a `summary.json` on disk always has that
/// checkpoint behind it; a kill in between leaves a run whose resume
/// writes them again from the checkpoint.
pub(super) fn write_products(out: &Path, st: &RunState, summary: &Summary) -> Result<()> {
    for (name, bytes) in final_products(st, summary)? {
        let path = out.join(name);
        checkpoint::write_atomic(&path, &bytes)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// The bytes of the final products of a finished run, `summary.json` last
/// (its presence marks the run complete).
pub(super) fn final_products(
    st: &RunState,
    summary: &Summary,
) -> Result<[(&'static str, Vec<u8>); 3]> {
    let mut xyz_bytes = Vec::new();
    xyz::write_xyz(&mut xyz_bytes, &st.snapshot())?;
    let json = serde_json::to_string_pretty(summary)? + "\n";
    Ok([
        (files::FINAL, xyz_bytes),
        (files::GX, io::gx_csv(&st.avg.gx).into_bytes()),
        (files::SUMMARY, json.into_bytes()),
    ])
}

/// Checks that `path` is at least `len` bytes long and that its first `len`
/// bytes have CRC32 `crc` (they are what this run wrote up to its
/// checkpoint); an input error naming the file otherwise.
fn check_prefix(path: &Path, len: u64, crc: u32) -> Result<()> {
    use std::io::Read;
    let bad = |why: String| -> anyhow::Error {
        RunError::Input(format!("cannot resume: {}: {why}", path.display())).into()
    };
    let f = File::open(path).map_err(|e| bad(format!("{e}")))?;
    let found = f.metadata()?.len();
    if found < len {
        return Err(bad(format!(
            "{found} bytes, shorter than the {len} of the checkpoint (cut or replaced); it is never padded"
        )));
    }
    let mut h = crc32fast::Hasher::new();
    let mut r = std::io::BufReader::new(f).take(len);
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let k = r.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
    }
    let got = h.finalize();
    if got != crc {
        return Err(bad(format!(
            "its first {len} bytes are not the ones this run's checkpoint recorded (CRC32 {got:08x}, checkpoint {crc:08x}): the file belongs to another run"
        )));
    }
    Ok(())
}

/// Appends the session's wall-clock facts to `run.log` (not deterministic,
/// so not in the summary); a failure to write it is not an error.
pub(super) fn log_session(
    out: &Path,
    wall_seconds: f64,
    st: &RunState,
    status: super::Status,
    threads: usize,
) {
    let log = format!(
        "shearjam {}\nwall_seconds {:.3}\nsteps_this_session {}\nscalar {}\nthreads {}\nisa {}\nforces {}\nstatus {:?}\n",
        crate::provenance::build(),
        wall_seconds,
        st.kin.step,
        st.scalar_name(),
        threads,
        crate::provenance::isa(),
        crate::provenance::forces(st.kin.x.len()),
        status
    );
    // The implicit integrator's cost (the other integrators' logs as they were).
    let log = match &st.implicit {
        Some(i) => format!(
            "{log}integrator {} tolerance {:e} accepted_steps {} rejected_steps {} cg_iterations {}\n",
            st.config.integrator.name(),
            st.config
                .tolerance
                .unwrap_or(crate::config::DEFAULT_TOLERANCE),
            i.accepted,
            i.rejected,
            i.cg_iterations
        ),
        None => log,
    };
    let _ = own_files::open(
        &out.join(files::LOG),
        OpenOptions::new().create(true).append(true),
    )
    .and_then(|mut f| f.write_all(log.as_bytes()));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header the run writes first is the row type's columns, and a row
    /// reads back as it was written.
    #[test]
    fn timeseries_rows_round_trip() {
        use super::files::{TIMESERIES_HEADER, TIMESERIES_HEADER_IMPLICIT};
        assert_eq!(table::header::<TimeseriesRow>(), TIMESERIES_HEADER);
        // The implicit integrator's rows: the same, then its two columns.
        assert_eq!(
            TIMESERIES_HEADER_IMPLICIT,
            format!(
                "{},cg_iterations,rejected_steps\n",
                TIMESERIES_HEADER.trim_end()
            )
        );
        let row = |k: f64| TimeseriesRow {
            time: Sci(k),
            strain: Sci(1e-3 * k),
            gamma_dot: Sci(-2.5e-7),
            energy_per_particle: Sci(1.0 / 3.0),
            pressure: Sci(0.0),
            p_xy: Sci(f64::NAN),
            contact_number: Sci(4.25),
            max_speed: Sci(1e300),
            dt: Sci(0.1),
            step_error: Sci(f64::INFINITY),
        };
        let rows = [row(0.0), row(7.0)];
        let text = String::from_utf8(table::write_rows(&rows).unwrap()).unwrap();
        assert!(
            text.ends_with(
                "\n7e0,7e-3,-2.5e-7,3.333333333333333e-1,0e0,NaN,4.25e0,1e300,1e-1,inf\n"
            ),
            "{text}"
        );
        let back: Vec<TimeseriesRow> =
            table::read_rows(&text, Path::new("timeseries.csv")).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].time, rows[1].time);
        assert!(back[1].p_xy.0.is_nan() && back[1].step_error.0 == f64::INFINITY);
        assert_eq!(
            table::row_bytes(&back[1]).unwrap(),
            table::row_bytes(&rows[1]).unwrap()
        );
    }
}
