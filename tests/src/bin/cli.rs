//! The `shearjam` command line for the integration tests (see Cargo.toml).
fn main() -> std::process::ExitCode {
    shearjam::cli::main()
}
