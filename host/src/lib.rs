//! # shearjam (host)
//!
//! The std side of shearjam: configuration, runs, sweeps, I/O, checkpoints
//! and analysis around the `no_std` kernel (`shearjam-kernel`). The `shearjam`
//! binary is a thin wrapper around [`cli::main`].

pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod collapse;
pub mod config;
pub mod dispatch;
pub mod error;
pub mod folder;
pub mod io;
pub mod jam;
pub mod manual;
pub mod neighbours;
pub mod plot;
pub mod program;
pub mod progress;
pub mod provenance;
pub mod reproduce;
pub mod run;
pub mod signals;
pub mod stats;
pub mod sweep;
pub mod table;
