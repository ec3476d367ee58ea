//! The kernel fuzz target's body on proptest-generated inputs, so that CI
//! exercises it without a nightly toolchain, plus regressions found by fuzzing.

use proptest::prelude::*;
use shearjam_tests::fuzz::{check, KernelInput};

fn finite_or_wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -50.0f64..50.0,
        1 => any::<f64>(),
        1 => prop_oneof![Just(0.0), Just(-0.0), Just(f64::NAN), Just(f64::INFINITY), Just(1e-300), Just(1e300)],
    ]
}

fn inputs() -> impl Strategy<Value = KernelInput> {
    (
        (
            0u8..3,
            0.5f64..40.0,
            0.5f64..40.0,
            finite_or_wild(),
            -1.0f64..1.0,
        ),
        (
            any::<bool>(),
            any::<bool>(),
            prop_oneof![0.0f64..0.5, finite_or_wild()],
            any::<bool>(),
        ),
        prop::collection::vec(
            (
                finite_or_wild(),
                finite_or_wild(),
                prop_oneof![0.3f64..0.8, finite_or_wild()],
            ),
            0..48,
        ),
    )
        .prop_map(
            |((scalar, lx, ly, gamma, drive), (rate, hertzian, dt, wrap), particles)| KernelInput {
                scalar,
                lx,
                ly,
                gamma,
                drive,
                rate,
                hertzian,
                dt,
                wrap,
                particles,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]
    #[test]
    fn fuzz_body_holds(input in inputs()) {
        check(&input);
    }
}

#[test]
fn arbitrary_bytes_do_not_panic() {
    use arbitrary::{Arbitrary, Unstructured};
    let mut state = 0x1234_5678_9abc_def0u64;
    for _ in 0..3000 {
        let bytes: Vec<u8> = (0..256)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            })
            .collect();
        if let Ok(input) = KernelInput::arbitrary(&mut Unstructured::new(&bytes)) {
            check(&input);
        }
    }
}

/// Crashes the fuzzer found, kept as normal tests.
#[test]
fn fuzz_regressions() {
    // A fixed-point box side of 2^-31: 1/L overflowed I32F32.
    check(&KernelInput {
        scalar: 161,
        lx: 0.0004767922797541488,
        ly: 4.65661397023897e-10,
        gamma: 0.0004768225473949956,
        drive: f64::NAN,
        rate: true,
        hertzian: true,
        dt: f64::NAN,
        wrap: true,
        particles: vec![],
    });
}
