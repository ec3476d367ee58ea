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

/// A host fuzz target's body.
type Body = fn(&[u8]);

/// Every input kept under `fuzz/regressions/<target>/` for the host's
/// readers (a crash the fuzzer found, fixed since) through the same target
/// body the fuzzer runs: each must now give a value or a one-line error.
#[test]
fn host_fuzz_regressions_replay() {
    use shearjam_tests::host_fuzz;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/regressions");
    let targets: [(&str, Body); 4] = [
        ("config", host_fuzz::config),
        ("checkpoint", host_fuzz::checkpoint),
        ("xyz", host_fuzz::xyz),
        ("gsd", host_fuzz::gsd),
    ];
    let mut replayed = 0;
    for (name, body) in targets {
        let Ok(dir) = std::fs::read_dir(root.join(name)) else {
            continue;
        };
        for e in dir {
            let p = e.unwrap().path();
            body(&std::fs::read(&p).unwrap());
            replayed += 1;
        }
    }
    assert!(
        replayed >= 1,
        "no host regression inputs under {}",
        root.display()
    );
}

/// The host targets' bodies on the inputs they were seeded with (the test
/// fixtures and a real run's files), cut and with bytes flipped, so that a
/// change that breaks them fails here on stable, not only under the fuzzer.
#[test]
fn host_fuzz_bodies_hold_on_real_files_cut_and_flipped() {
    use shearjam_tests::host_fuzz;
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/config");
    let mut configs = Vec::new();
    for sub in ["good", "bad"] {
        for e in std::fs::read_dir(fixtures.join(sub)).unwrap() {
            configs.push(std::fs::read(e.unwrap().path()).unwrap());
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let o = shearjam_tests::cli!()
        .args(["run", "--quiet", "--out", dir.to_str().unwrap()])
        .args([
            "--set",
            "n=16",
            "--set",
            "strain=0.05",
            "--set",
            "transient=0.01",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |f: &str| std::fs::read(dir.join(f)).unwrap();
    let mut whole_checkpoint = vec![1u8];
    whole_checkpoint.extend(read("checkpoint"));
    let cases: [(Body, Vec<Vec<u8>>); 4] = [
        (host_fuzz::config, configs),
        (host_fuzz::checkpoint, vec![whole_checkpoint]),
        (host_fuzz::xyz, vec![read("final.xyz")]),
        (host_fuzz::gsd, vec![read("trajectory.gsd")]),
    ];
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for (body, inputs) in cases {
        for input in inputs {
            body(&input);
            for _ in 0..64 {
                let mut b = input.clone();
                let cut = (next() as usize) % (b.len() + 1);
                b.truncate(cut.max(b.len() / 2));
                for _ in 0..1 + next() % 4 {
                    if !b.is_empty() {
                        let i = (next() as usize) % b.len();
                        b[i] ^= 1 << (next() % 8);
                    }
                }
                body(&b);
            }
        }
    }
}
