//! Arbitrary positions, radii, strains, box sizes and parameters through
//! validation, the cell list and a few Heun steps, in all three scalar types.
//! The checks live in `fuzz/src/kernel_check.rs`, which the normal test
//! suite also compiles and runs (tests/fuzz_corpus.rs); a crash found here becomes a case
//! there.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shearjam_fuzz::kernel_check::{check, KernelInput};

fuzz_target!(|input: KernelInput| {
    check(&input);
});
