//! Arbitrary positions, radii, strains, box sizes and parameters through
//! validation, the cell list and a few Heun steps, in all three scalar types.
//! The checks live in `shearjam_tests::fuzz::check`, which the normal test
//! suite also runs (tests/fuzz_corpus.rs); a crash found here becomes a case
//! there.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shearjam_tests::fuzz::{check, KernelInput};

fuzz_target!(|input: KernelInput| {
    check(&input);
});
