//! Arbitrary bytes through the host's gsd reader. The body lives in
//! `fuzz/src/host_check.rs`, which the normal test suite also compiles; a
//! crash found here is kept under `fuzz/regressions/gsd/` and replayed by
//! tests/fuzz_corpus.rs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    shearjam_fuzz::host_check::gsd(data);
});
