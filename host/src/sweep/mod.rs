//! Sweeps: many state points from one file, run anywhere (`shearjam sweep`).
//!
//! Every point runs through exactly the code of `shearjam run`
//! ([`crate::run::start`] / [`crate::run::resume`]) in its own folder, and can
//! be started, killed, resumed and collected independently: on one machine,
//! as a Slurm job array, or with GNU parallel. The submodules, one concern
//! each:
//!
//! - [`language`]: the sweep file (its `[run]`, `[grid]` and `[[rule]]`
//!   tables, the ranges `linspace`/`geomspace`/`arange`, the rule
//!   conditions) and its expansion into numbered points with stable ids.
//! - [`manifest`]: the plan on disk (`sweep.toml`, `manifest.csv`,
//!   `points/<id>/{config.toml,value.json}`), written by `sweep plan` and
//!   read by everything after it.
//! - [`executor`]: `sweep run`, the points that are not complete (all, one
//!   `--index`, or one `--shard I/K`) in parallel with rayon, the per-point
//!   lock and `failed` record, each point's state and the `sweep status`
//!   counts; it returns a [`RunReport`] whose [`SweepOutcome`] the command
//!   line turns into an exit code.
//! - [`slurm`]: the sbatch script of a job array over the points.
//! - [`collect`]: the collected table `summary.csv` (read back by
//!   [`crate::table::read_table`]).
//!
//! A point is complete exactly when its own checkpoint says the run is done
//! for the `config.toml` in its folder and its `summary.json` (written
//! atomically, last) reads and agrees ([`crate::run::finished_in`]). Nothing here ever removes or rewrites a run's
//! outputs: a complete point is skipped, a point with a checkpoint is resumed,
//! any other point is started afresh (by the resume, from its `config.toml`).
//!
//! # Layout of a plan
//!
//! ```text
//! DIR/sweep.toml              the sweep file, byte for byte (marks the plan's owner)
//! DIR/manifest.csv            index,id,<point keys>: one row per point (written last)
//! DIR/plan.sha256             <sha256>  points/<id>/config.toml: each point as planned
//! DIR/                        flock-ed while `sweep plan` or `sweep collect` writes it
//! DIR/points/<id>/config.toml the point's fully resolved RunConfig
//! DIR/points/<id>/value.json  the point's grid values (glotzerlab `row` reads it)
//! DIR/points/<id>/init.sha256 with `init`: the start file's absolute path and SHA-256
//! DIR/points/<id>/...         the run's own outputs (summary.json, checkpoint, ...)
//! DIR/points/<id>/failed      the last error, if the point's last attempt failed
//! DIR/points/<id>/            flock-ed while a process runs the point
//! DIR/points/<id>/lock        the lock's fallback where a folder cannot be locked
//! DIR/points/<id>/progress.json  strain done, wall seconds, inv_eta (`sweep status`)
//! DIR/summary.csv             `shearjam sweep collect`
//! DIR/sweep.sbatch            the script `shearjam sweep slurm` printed
//! DIR/continue.sh             the commands that continue tasks stopped at their time limit
//! DIR/logs/                   Slurm output (`shearjam sweep slurm`)
//! ```

pub mod collect;
pub mod executor;
pub mod language;
pub mod manifest;
pub mod slurm;
pub mod status;

pub use crate::io::table::{Column, ColumnType};
pub use collect::{collect, column_type, columns, CollectReport, TABLE_COLUMNS};
pub use executor::{
    parse_shard, point_state, run, status, PointState, RunReport, Selection, StatusCounts,
    SweepOutcome,
};
pub use language::{expand, parse, Plan, PlannedPoint, Sweep, MAX_POINTS};
pub use manifest::{names, plan, read_manifest, Entry, PlanReport};
pub use slurm::{slurm_script, SlurmOptions, SIGNAL_LEAD_S};
pub use status::{sweep_status, PointStatus, SweepStatus};
