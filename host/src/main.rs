//! The `shearjam` command line (grows in later issues).
fn main() {
    println!("shearjam {}", env!("CARGO_PKG_VERSION"));
}
