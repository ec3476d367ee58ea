//! # shearjam (host)
//!
//! The std side of shearjam: configuration, runs, sweeps, I/O, checkpoints
//! and analysis around the `no_std` kernel (`shearjam-kernel`). The `shearjam`
//! binary is a thin wrapper around [`cli::main`].

/// `eprintln!` that never panics. The standard library's panics when
/// standard error cannot be written (`2>/dev/full`), and then the panic's
/// own message cannot be written either: the process died with exit code
/// 101 and nothing said, a finished run among them. Defined before the
/// modules, so that every `eprintln!` of the crate is this one (textual
/// scope comes before the prelude's); a message to a standard error that
/// cannot take it is dropped.
macro_rules! eprintln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

pub mod aqs;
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
