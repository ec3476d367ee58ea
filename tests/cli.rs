//! The command line's tests, through the binary built for them
//! (`CARGO_BIN_EXE_shearjam-test-cli`, the [`shearjam_tests::cli!`] macro):
//! runs, sweeps, figures, the analysis, the reproduction, bad input, hostile
//! folders, kills and storms of kills, and the first hour of a new user.
//!
//! One test binary for all of them (each file is a module), linked once.
//! One file's tests: `cargo test -p shearjam-tests --test cli storms::`.

mod analysis;
mod aqs_cli;
mod bad_inputs;
mod disks;
mod first_hour;
mod folders_trusted;
mod hostile;
mod hostile_pass;
mod implicit;
mod jam_cli;
mod outputs_fail;
mod plot_cli;
mod readme_keys;
mod reproduce_cli;
mod run_cli;
mod storms;
mod summary_columns;
mod sweep_cli;
