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
    // f32 at gamma = -5.6e8: the remap's shift left a coordinate at L after
    // wrapping (the floor had no precision left).
    check(&KernelInput {
        scalar: 7,
        lx: 0.04540441176470721,
        ly: 0.04639246329281676,
        gamma: -562135937.5019301,
        drive: -8579.931633085127,
        rate: true,
        hertzian: false,
        dt: 0.00047679236900310604,
        wrap: true,
        particles: vec![
            (
                0.030514705882438205,
                0.030880678401274026,
                0.0004768147188060796,
            ),
            (
                8795265154629439.0,
                -2.3031414779125224e-156,
                0.00047683116190459806,
            ),
        ],
    });
}
