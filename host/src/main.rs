//! The `shearjam` command line; everything lives in the library.
fn main() -> std::process::ExitCode {
    shearjam::cli::main()
}
