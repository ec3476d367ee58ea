//! The `shearjam` command line for the integration tests (see Cargo.toml).
//!
//! With `SHEARJAM_TEST_CLI=PATH` set it becomes that program instead
//! (`exec`, so the pid, the signals and the exit code are the program's):
//! `.ci/run` runs the kill tests again against the release build of
//! `shearjam` this way, without building the tests in the release profile.
fn main() -> std::process::ExitCode {
    #[cfg(unix)]
    if let Some(program) = std::env::var_os("SHEARJAM_TEST_CLI") {
        use std::os::unix::process::CommandExt;
        let err = std::process::Command::new(&program)
            .args(std::env::args_os().skip(1))
            .env_remove("SHEARJAM_TEST_CLI")
            .exec();
        eprintln!(
            "error: SHEARJAM_TEST_CLI={}: cannot run it: {err}",
            std::path::Path::new(&program).display()
        );
        return std::process::ExitCode::from(127);
    }
    shearjam::cli::main()
}
