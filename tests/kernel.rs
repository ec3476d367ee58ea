//! The kernel's tests: its invariants and dynamics as properties over random
//! configurations for every scalar type, its errors, the soundness of its
//! unsafe loops, the fast paths and threads against the reference, the
//! integrators' orders, the fuzz target's body, and the firmware's numbers.
//!
//! One test binary for all of them (each file is a module): the kernel's
//! generic code is compiled and linked once, not once per file. One file's
//! tests: `cargo test -p shearjam-tests --test kernel kernel_invariants::`.

mod fast_paths;
mod firmware;
mod fuzz_corpus;
mod integrators;
mod kernel_dynamics;
mod kernel_errors;
mod kernel_invariants;
mod kernel_soundness;
mod threads;
