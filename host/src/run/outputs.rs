//! A run's files while it runs: the time series and the trajectory, opened
//! fresh or cut back to a checkpoint's cursor on resume, and the final
//! products (last frame, `final.xyz`, `gx.csv`, `summary.json`, `run.log`).

use super::files;
use super::state::RunState;
use super::summary::Summary;
use crate::checkpoint;
use crate::io::gsd::GsdWriter;
use crate::io::{self, xyz};
use anyhow::{Context, Result};
use shearjam_kernel::{Scalar, StepReport};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use super::files::TIMESERIES_HEADER;

/// The open outputs of a running run.
pub(super) struct Outputs {
    timeseries: BufWriter<File>,
    gsd: GsdWriter,
}

impl Outputs {
    /// Creates the outputs of a new run, or reopens those of a resumed one
    /// cut back to the checkpoint's cursor.
    pub fn open(out: &Path, st: &RunState, resumed: bool) -> Result<Self> {
        let ts_path = out.join(files::TIMESERIES);
        let gsd_path = out.join(files::TRAJECTORY);
        if resumed {
            // Cut both back to the checkpoint, then append.
            let f = OpenOptions::new()
                .write(true)
                .open(&ts_path)
                .with_context(|| format!("cannot open {}", ts_path.display()))?;
            f.set_len(st.cursor.timeseries_bytes)?;
            drop(f);
            let mut gsd = GsdWriter::open_append(&gsd_path)
                .with_context(|| format!("cannot reopen {}", gsd_path.display()))?;
            gsd.truncate_frames(st.cursor.frames)?;
            let f = OpenOptions::new().append(true).open(&ts_path)?;
            Ok(Self {
                timeseries: BufWriter::new(f),
                gsd,
            })
        } else {
            let mut f = File::create(&ts_path)
                .with_context(|| format!("cannot create {}", ts_path.display()))?;
            f.write_all(TIMESERIES_HEADER.as_bytes())?;
            debug_assert_eq!(st.cursor.timeseries_bytes, TIMESERIES_HEADER.len() as u64);
            let gsd =
                GsdWriter::create(&gsd_path, concat!("shearjam ", env!("CARGO_PKG_VERSION")))?;
            Ok(Self {
                timeseries: BufWriter::new(f),
                gsd,
            })
        }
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
        let line = format!(
            "{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
            time,
            strain,
            rep.gamma_dot.to_f64(),
            rep.energy.to_f64() * inv_n,
            rep.pressure.to_f64(),
            rep.p_xy.to_f64(),
            2.0 * rep.contacts as f64 * inv_n,
            rep.max_speed.to_f64()
        );
        self.timeseries.write_all(line.as_bytes())?;
        st.cursor.timeseries_bytes += line.len() as u64;
        Ok(())
    }

    /// Appends the state as a trajectory frame.
    pub fn frame(&mut self, st: &mut RunState) -> Result<()> {
        let mut s = st.snapshot();
        // GSD stores the box in f32: keep the exact sides for restarts.
        s.log = vec![
            ("shear/remaps".to_string(), st.kin.remaps as f64),
            ("box/lx".to_string(), st.kin.lx),
            ("box/ly".to_string(), st.kin.ly),
        ];
        self.gsd.write_frame(&s)?;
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

    /// The final products of a finished run: the last frame (unless the
    /// last step wrote one), `final.xyz`, `gx.csv` and `summary.json`.
    pub fn finish(&mut self, out: &Path, st: &mut RunState, summary: &Summary) -> Result<()> {
        if st.cursor.last_frame_step != Some(st.kin.step) {
            self.frame(st)?;
        }
        xyz::save_xyz(out.join(files::FINAL), &st.snapshot())?;
        io::write_gx(&out.join(files::GX), &st.avg.gx)?;
        let json = serde_json::to_string_pretty(summary)? + "\n";
        checkpoint::write_atomic(&out.join(files::SUMMARY), json.as_bytes())?;
        Ok(())
    }
}

/// Appends the session's wall-clock facts to `run.log` (not deterministic,
/// so not in the summary); a failure to write it is not an error.
pub(super) fn log_session(out: &Path, wall_seconds: f64, st: &RunState, status: super::Status) {
    let log = format!(
        "shearjam {}\nwall_seconds {:.3}\nsteps_this_session {}\nscalar {}\nstatus {:?}\n",
        env!("CARGO_PKG_VERSION"),
        wall_seconds,
        st.kin.step,
        st.scalar_name(),
        status
    );
    let _ = OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join(files::LOG))
        .and_then(|mut f| f.write_all(log.as_bytes()));
}
