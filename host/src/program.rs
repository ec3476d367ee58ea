//! The program a job script runs to get this command line again (`sweep
//! slurm`'s `exec` line): this executable, or the one an embedding names
//! (the Python package's `shearjam` command runs in the Python
//! interpreter, whose executable is not the command).

use std::path::PathBuf;

static PROGRAM: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

/// This executable, or the one [`set_program`] named.
pub fn program() -> std::io::Result<PathBuf> {
    match PROGRAM.get() {
        Some(p) => Ok(p.clone()),
        None => std::env::current_exe(),
    }
}

/// Names the program for [`program`], where this process's executable is
/// not it. The first call wins.
pub fn set_program(path: PathBuf) {
    let _ = PROGRAM.set(path);
}
