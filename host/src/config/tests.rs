//! Unit tests of the configuration: the fixtures and their messages, the
//! key table (defaults, help, ranges), `--set`, and the exact round trip of
//! the written `config.toml`.

use super::kinds::{Choice, KeyType};
use super::text::toml_string;
use super::*;
use std::path::PathBuf;

/// `tests/fixtures/config` of the workspace (beside this crate).
fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/config")
}

/// The init fixture as the good fixtures name it (relative to the
/// package directory, where cargo runs tests).
const INIT_FIXTURE: &str = "../tests/fixtures/config/init/tiny.extxyz";

fn sets(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| (*s).to_owned()).collect()
}

fn err(text: &str, args: &[&str]) -> String {
    match load_str(text, "test.toml", &sets(args)) {
        Ok(r) => panic!("{text:?} {args:?} loaded: {:?}", r.config),
        Err(e) => {
            let m = e.to_string();
            assert!(!m.contains('\n') && !m.contains('\r'), "two lines: {m:?}");
            m
        }
    }
}

fn ok(text: &str, args: &[&str]) -> Resolved {
    match load_str(text, "test.toml", &sets(args)) {
        Ok(r) => r,
        Err(e) => panic!("{text:?} {args:?}: {e}"),
    }
}

fn write_tmp(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, text).expect("write temp file");
    p
}

/// The bytes of a config in a checkpoint (postcard writes floats as their bits).
fn encoded(c: &RunConfig) -> Vec<u8> {
    postcard::to_allocvec(c).expect("postcard encodes a config")
}

fn assert_bit_identical(a: &RunConfig, b: &RunConfig) {
    assert_eq!(a, b);
    // PartialEq on f64 cannot see -0.0 vs 0.0; the bits can.
    assert_eq!(encoded(a), encoded(b));
}

fn init_str(c: &RunConfig) -> Option<&str> {
    c.init.as_ref().map(InitFile::as_str)
}

// -- fixtures ----------------------------------------------------------

#[test]
fn every_bad_fixture_gives_its_message_on_one_line() {
    let dir = fixtures().join("bad");
    let table = std::fs::read_to_string(dir.join("expected.tsv")).expect("bad/expected.tsv");
    let mut listed = BTreeSet::new();
    let mut count = 0;
    for (i, row) in table.lines().enumerate() {
        if row.trim().is_empty() || row.starts_with('#') {
            continue;
        }
        let (file, expected) = row
            .split_once('\t')
            .unwrap_or_else(|| panic!("expected.tsv line {}: no tab", i + 1));
        listed.insert(file.to_owned());
        let path = dir.join(file);
        let e = load(Some(&path), &[]).expect_err(file);
        let m = e.to_string();
        assert!(!m.contains('\n'), "{file}: message spans lines: {m:?}");
        assert!(
            m.contains(expected),
            "{file}: message {m:?} lacks {expected:?}"
        );
        count += 1;
    }
    assert!(count >= 15, "only {count} bad cases");
    for entry in std::fs::read_dir(&dir).expect("bad/") {
        let name = entry
            .expect("entry")
            .file_name()
            .to_string_lossy()
            .into_owned();
        if name.ends_with(".toml") {
            assert!(
                listed.contains(&name),
                "bad/{name} has no row in expected.tsv"
            );
        }
    }
}

#[test]
fn every_good_fixture_loads_and_round_trips() {
    let dir = fixtures().join("good");
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).expect("good/") {
        let path = entry.expect("entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let r = load(Some(&path), &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let written = write_tmp(&tmp, "config.toml", &r.config.to_toml());
        let back = load(Some(&written), &[]).unwrap_or_else(|e| panic!("reload: {e}"));
        assert_bit_identical(&back.config, &r.config);
        count += 1;
    }
    assert!(count >= 4, "only {count} good fixtures");
}

#[test]
fn good_fixtures_mean_what_they_say() {
    let good = fixtures().join("good");
    let empty = load(Some(&good.join("empty.toml")), &[]).expect("empty");
    assert_eq!(empty.config, RunConfig::default());
    assert!(empty.explicit.is_empty());

    let stress = load(Some(&good.join("stress_full.toml")), &[]).expect("stress_full");
    assert_eq!(stress.config.ensemble, EnsembleKind::Stress);
    assert_eq!(stress.config.n, 1024);
    assert_eq!(stress.config.sigma, 1e-4);
    assert!(stress.is_explicit("sigma") && !stress.is_explicit("rate"));

    let rate = load(Some(&good.join("rate.toml")), &[]).expect("rate");
    assert_eq!(rate.config.ensemble, EnsembleKind::Rate);
    assert_eq!(rate.config.rate, 1e-5);
    assert_eq!(rate.config.strain, Some(20.0));

    let all = load(Some(&good.join("all_keys.toml")), &[]).expect("all_keys");
    assert_eq!(init_str(&all.config), Some(INIT_FIXTURE));
    // every key but those that all_keys.toml cannot set (see the file)
    let missing: Vec<_> = key_names().filter(|k| !all.is_explicit(k)).collect();
    assert_eq!(missing, ["n", "rho", "sigma", "tolerance"]);
    // and stress_full.toml sets those three
    assert!(["n", "rho", "sigma"].iter().all(|k| stress.is_explicit(k)));

    let time = load(Some(&good.join("time_only.toml")), &[]).expect("time_only");
    assert_eq!(time.config.total_strain_target(), None);
    assert_eq!(time.config.time, Some(1000.0));
}

// -- messages ------------------------------------------------------------

#[test]
fn message_shapes() {
    assert_eq!(
        err("sigma = -0.001", &[]),
        "sigma = -0.001 is out of range: accepted (0, 10]"
    );
    assert_eq!(
        err("n = \"abc\"", &[]),
        "n = \"abc\" has the wrong type: expected a positive integer"
    );
    assert!(err("sigmaa = 1", &[])
        .starts_with("unknown key \"sigmaa\" (accepted keys: n, rho, ensemble, sigma, rate,"));
    assert_eq!(
        err("ensemble = \"foo\"", &[]),
        "ensemble = \"foo\" is not accepted: expected \"stress\" or \"rate\""
    );
    assert_eq!(
        err("gsd_precision = \"f16\"", &[]),
        "gsd_precision = \"f16\" is not accepted: expected \"f32\" or \"f64\""
    );
    assert_eq!(
        err("alpha = 3", &[]),
        "alpha = 3 is not accepted: expected 2 or 2.5"
    );
    assert_eq!(
        err("strain = 5\ntransient = 6", &[]),
        "transient = 6 must be below strain = 5"
    );
    assert_eq!(
        err("init = \"x.xyz\"", &[]),
        "init = \"x.xyz\": file not found"
    );
    assert_eq!(
        err("init = \"x.txt\"", &[]),
        "init = \"x.txt\": expected an extended XYZ (.xyz, .extxyz) or GSD (.gsd) file"
    );
    assert_eq!(
        err("rho = = 1", &[]),
        "test.toml: TOML syntax error at line 1, column 7: extra `=`, expected nothing"
    );
    let m = err("rate = 1e-3", &[]);
    assert!(
        m.starts_with("rate = 0.001 is set, but ensemble = \"stress\""),
        "{m}"
    );
    assert!(m.contains("rate") && m.contains("ensemble"));
    let m = err("ensemble = \"rate\"\nsigma = 1e-3", &[]);
    assert!(
        m.starts_with("sigma = 0.001 is set, but ensemble = \"rate\""),
        "{m}"
    );
    let m = err(&format!("init = \"{INIT_FIXTURE}\"\nn = 64"), &[]);
    assert!(m.starts_with("n = 64 conflicts with init"), "{m}");
    assert!(m.ends_with("n is taken from init; remove one"), "{m}");
    let m = err(&format!("init = \"{INIT_FIXTURE}\"\nrho = 0.8"), &[]);
    assert!(m.ends_with("rho is taken from init; remove one"), "{m}");
}

#[test]
fn non_finite_and_odd_numbers_are_refused_by_name() {
    assert_eq!(
        err("sigma = nan", &[]),
        "sigma = nan is out of range: accepted (0, 10]"
    );
    assert_eq!(
        err("rho = inf", &[]),
        "rho = inf is out of range: accepted (0, 1.5]"
    );
    assert_eq!(
        err("strain = -inf", &[]),
        "strain = -inf is out of range: accepted (0, 1e7]"
    );
    assert_eq!(
        err("alpha = nan", &[]),
        "alpha = nan is not accepted: expected 2 or 2.5"
    );
    assert_eq!(
        err("dt = 0", &[]),
        "dt = 0 is out of range: accepted (0, 1]"
    );
    assert_eq!(
        err("dt = -0.0", &[]),
        "dt = -0 is out of range: accepted (0, 1]"
    );
    assert_eq!(
        err("dt = 2", &[]),
        "dt = 2 is out of range: accepted (0, 1]"
    );
    assert_eq!(
        err("n = -5", &[]),
        "n = -5 is out of range: accepted [4, 10000000]"
    );
    assert_eq!(
        err("n = 1.5", &[]),
        "n = 1.5 has the wrong type: expected a positive integer"
    );
    assert_eq!(
        err("n = 256.0", &[]),
        "n = 256.0 has the wrong type: expected a positive integer"
    );
    assert_eq!(
        err("seed = -1", &[]),
        "seed = -1 is out of range: accepted [0, 9223372036854775807]"
    );
    assert_eq!(
        err("time = 1e300", &[]),
        "time = 1e300 is out of range: accepted (0, 1e12]"
    );
    assert_eq!(
        err("sigma = [1e-3, 1e-4]", &[]),
        "sigma = [0.001, 1e-4] has the wrong type: expected a number"
    );
    assert_eq!(
        err("sigma = 1979-05-27", &[]),
        "sigma = 1979-05-27 has the wrong type: expected a number"
    );
    assert_eq!(
        err("rho = { a = 1 }", &[]),
        "rho = { a = 1 } has the wrong type: expected a number"
    );
    assert_eq!(
        err("transient = 10", &[]),
        "transient = 10 must be below strain = 10 (the default when neither strain nor time is set)"
    );
    // only time set: transient is bounded by its own range alone
    ok("time = 10\ntransient = 100", &[]);
    // a long value is cut, and a string with a line break stays on one line
    let m = err(&format!("sigma = [{}]", vec!["1"; 200].join(", ")), &[]);
    assert!(
        m.contains("...] has the wrong type") || m.contains("... has the wrong type"),
        "{m}"
    );
    let m = err("init = \"a\\nb.txt\"", &[]);
    assert_eq!(
        m,
        "init = \"a\\nb.txt\": expected an extended XYZ (.xyz, .extxyz) or GSD (.gsd) file"
    );
    let m = err("\"bad\nkey\" = 1", &[]);
    assert!(
        m.starts_with("test.toml: TOML syntax error at line 1"),
        "{m}"
    );
    let m = err("\"odd\\tkey\" = 1", &[]);
    assert!(m.starts_with("unknown key \"odd\\tkey\""), "{m}");
}

#[test]
fn unknown_tables_and_dotted_keys_are_unknown_keys() {
    assert!(err("[run]\nn = 64", &[]).starts_with("unknown key \"run\""));
    assert!(err("run.n = 64", &[]).starts_with("unknown key \"run\""));
    assert!(err("", &["run.n=64"]).starts_with("unknown key \"run.n\""));
}

#[test]
fn read_errors() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let missing = tmp.path().join("nope.toml");
    let e = load(Some(&missing), &[]).expect_err("missing");
    let m = e.to_string();
    assert!(
        m.starts_with(&format!("cannot read {}: ", missing.display())),
        "{m}"
    );
    assert!(matches!(
        e,
        ConfigError::Read {
            kind: std::io::ErrorKind::NotFound,
            ..
        }
    ));
    let dir_as_file = load(Some(tmp.path()), &[]).expect_err("a directory");
    assert!(dir_as_file.to_string().starts_with("cannot read "));
    let p = tmp.path().join("bin.toml");
    std::fs::write(&p, [0xff_u8, 0xfe, b'\n']).expect("write");
    assert!(load(Some(&p), &[])
        .expect_err("binary")
        .to_string()
        .starts_with("cannot read "));
}

#[test]
fn init_checks() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("dir.xyz");
    std::fs::create_dir(&dir).expect("mkdir");
    let d = dir.display().to_string();
    let m = err("", &[&format!("init={d}")]);
    assert_eq!(m, format!("init = {}: not a regular file", toml_string(&d)));
    for name in ["a.xyz", "b.EXTXYZ", "c.gsd"] {
        let p = write_tmp(&tmp, name, "");
        let r = ok("", &[&format!("init={}", p.display())]);
        assert_eq!(init_str(&r.config), Some(p.to_str().expect("utf-8")));
    }
    assert!(err("init = \"noext\"", &[]).contains("expected an extended XYZ"));
    assert!(err("init = 3", &[]).starts_with("init = 3 has the wrong type"));
}

#[test]
fn key_of_errors() {
    let e = load_str("sigma = 0", "x", &[]).expect_err("range");
    assert_eq!(e.key(), Some("sigma"));
    let e = load_str("", "x", &sets(&["init=a.txt"])).expect_err("ext");
    assert_eq!(e.key(), Some("init"));
    let e = load_str("x = = 1", "x", &[]).expect_err("syntax");
    assert_eq!(e.key(), None);
}

// -- --set -------------------------------------------------------------

#[test]
fn set_values_are_toml_or_strings() {
    let r = ok(
        "",
        &[
            "sigma=1e-4",
            "strain=20",
            "dt=0.01",
            "scalar=f32",
            "seed=42",
            "transient = 2.5",
        ],
    );
    let c = &r.config;
    assert_eq!(c.sigma, 1e-4);
    assert_eq!(c.strain, Some(20.0));
    assert_eq!(c.dt, Some(0.01));
    assert_eq!(c.scalar, ScalarKind::F32);
    assert_eq!(c.seed, 42);
    assert_eq!(c.transient, 2.5);
    let expect: BTreeSet<String> = ["sigma", "strain", "dt", "scalar", "seed", "transient"]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
    assert_eq!(r.explicit, expect);

    let r = ok("", &["ensemble=rate", "rate=1e-3"]);
    assert_eq!(r.config.ensemble, EnsembleKind::Rate);
    assert_eq!(r.config.rate, 1e-3);
    let r = ok("", &["ensemble=\"rate\""]);
    assert_eq!(r.config.ensemble, EnsembleKind::Rate);

    // init: a bare path, then one that would parse as a TOML number
    let tmp = tempfile::tempdir().expect("tempdir");
    let p = write_tmp(&tmp, "final.xyz", "");
    let r = ok("", &[&format!("init={}", p.display())]);
    assert_eq!(init_str(&r.config), Some(p.display().to_string().as_str()));
    assert_eq!(
        parse_set("init=inf").expect("set").1,
        toml::Value::String("inf".into())
    );
    assert_eq!(
        parse_set("init=2024").expect("set").1,
        toml::Value::String("2024".into())
    );
    assert_eq!(
        parse_set("scalar=f32").expect("set").1,
        toml::Value::String("f32".into())
    );
    assert_eq!(
        parse_set("n=abc").expect("set").1,
        toml::Value::String("abc".into())
    );
    assert_eq!(
        parse_set("n = 64").expect("set").1,
        toml::Value::Integer(64)
    );
    assert_eq!(
        parse_set("sigma=").expect("set").1,
        toml::Value::String(String::new())
    );
    assert_eq!(
        err("", &["n=abc"]),
        "n = \"abc\" has the wrong type: expected a positive integer"
    );
    assert_eq!(
        err("", &["sigma=-1e-3"]),
        "sigma = -0.001 is out of range: accepted (0, 10]"
    );
    assert_eq!(
        err("", &["ensemble=foo"]),
        "ensemble = \"foo\" is not accepted: expected \"stress\" or \"rate\""
    );
}

#[test]
fn set_overrides_file_and_last_set_wins() {
    let r = ok("sigma = 1e-3\nn = 64", &["sigma=2e-3", "n=128", "n=512"]);
    assert_eq!(r.config.sigma, 2e-3);
    assert_eq!(r.config.n, 512);
    // an override can repair a bad file value
    ok("sigma = -1", &["sigma=1e-3"]);
    // and switch the ensemble of a stress file (sigma then conflicts)
    let m = err("sigma = 1e-3", &["ensemble=rate"]);
    assert!(
        m.starts_with("sigma = 0.001 is set, but ensemble = \"rate\""),
        "{m}"
    );
}

#[test]
fn set_syntax_errors_name_the_argument() {
    assert_eq!(
        err("", &["sigma"]),
        "--set \"sigma\": expected KEY=VALUE, e.g. --set sigma=1e-4"
    );
    assert!(err("", &["=3"]).starts_with("--set \"=3\": expected KEY=VALUE"));
    assert!(err("", &["sigmaa=1"]).starts_with("unknown key \"sigmaa\" (accepted keys: n, "));
    assert!(!err("", &["a\nb"]).contains('\n'));
    assert!(!err("", &["n=\"a\nb\""]).contains('\n'));
}

// -- writing -----------------------------------------------------------

/// A config with every field away from its default, bits chosen to be hard.
fn unusual(ensemble: EnsembleKind, init: Option<String>) -> RunConfig {
    let d = RunConfig::default();
    RunConfig {
        n: if init.is_some() { d.n } else { 9_999_999 },
        rho: if init.is_some() {
            d.rho
        } else {
            0.841_500_000_000_000_1
        },
        ensemble,
        sigma: if ensemble == EnsembleKind::Stress {
            1.234_567_890_123_456_7e-5
        } else {
            d.sigma
        },
        rate: if ensemble == EnsembleKind::Rate {
            5e-324
        } else {
            d.rate
        },
        strain: Some(1e7),
        time: Some(0.1 + 0.2),
        max_strain: Some(1e7),
        dt: Some(f64::MIN_POSITIVE),
        seed: 9_223_372_036_854_775_807,
        init: init.map(InitFile),
        alpha: Potential::Hertzian,
        d: 1e3,
        d_gamma: 0.001,
        aspect: 0.25,
        scalar: ScalarKind::F32,
        integrator: IntegratorKind::Heun,
        // Only with ros2-implicit, which refuses dt.
        tolerance: None,
        transient: 9_999_999.999_999_998,
        sample_every: 1_000_000_000,
        frame_every: 0.0,
        gsd_precision: super::GsdPrecision::F64,
        gx_every: 1,
        gx_bin: 1.0 / 3.0,
        gx_slab: 9.999_999_999_999_998,
        dt_safety: 0.9,
        jam_tol: 1e-2,
        checkpoint_every: 1e6,
    }
}

fn round_trip(c: &RunConfig) -> RunConfig {
    c.validate()
        .unwrap_or_else(|e| panic!("fixture config invalid: {e}"));
    let tmp = tempfile::tempdir().expect("tempdir");
    let p = write_tmp(&tmp, "config.toml", &c.to_toml());
    let back = load(Some(&p), &[]).unwrap_or_else(|e| panic!("{e}\n{}", c.to_toml()));
    // the serde path reads the same file to the same config
    let serde: RunConfig = toml::from_str(&c.to_toml()).expect("serde reads to_toml");
    assert_bit_identical(&serde, c);
    back.config
}

#[test]
fn to_toml_round_trip_is_exact() {
    let defaults = RunConfig::default();
    assert_bit_identical(&round_trip(&defaults), &defaults);
    for c in [
        unusual(EnsembleKind::Stress, None),
        unusual(EnsembleKind::Rate, None),
        unusual(EnsembleKind::Rate, Some(INIT_FIXTURE.to_owned())),
    ] {
        assert_bit_identical(&round_trip(&c), &c);
    }
    // pseudo-random values spread over each range
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut tried = 0;
    for _ in 0..200 {
        let mut c = defaults.clone();
        let mut u = || (next() >> 11) as f64 / (1u64 << 53) as f64; // [0, 1)
        let log = |u: f64, lo: f64, hi: f64| (lo.ln() + u * (hi.ln() - lo.ln())).exp();
        c.n = 4 + (u() * 1e7) as usize % 9_999_996;
        c.rho = log(u(), 1e-9, 1.5);
        c.sigma = log(u(), 1e-300, 10.0);
        c.strain = Some(log(u(), 1e-3, 1e7));
        c.time = if u() < 0.5 {
            None
        } else {
            Some(log(u(), 1e-200, 1e12))
        };
        c.dt = if u() < 0.5 {
            None
        } else {
            Some(log(u(), 1e-300, 1.0))
        };
        c.d = log(u(), 1e-300, 1e3);
        c.aspect = 0.25 + u() * 3.75;
        c.transient = u() * c.strain.unwrap_or(5.0) * 0.99;
        c.gx_bin = log(u(), 1e-12, 10.0);
        c.jam_tol = log(u(), 1e-320, 1e-2);
        c.seed = next() >> 1;
        if c.validate().is_ok() {
            assert_bit_identical(&round_trip(&c), &c);
            tried += 1;
        }
    }
    assert!(tried >= 190, "only {tried} random configs were valid");
}

#[test]
fn to_toml_lists_keys_in_order_and_comments_inapplicable_ones() {
    let text = RunConfig::default().to_toml();
    let keys: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| l.split(" = ").next())
        .collect();
    let expected: Vec<&str> = key_names()
        .filter(|k| {
            ![
                "rate",
                "strain",
                "time",
                "max_strain",
                "dt",
                "init",
                "tolerance",
            ]
            .contains(k)
        })
        .collect();
    assert_eq!(keys, expected);
    assert!(text.contains("# rate: not used when ensemble = \"stress\"\n"));
    assert!(text.contains(
        "# strain: not set (runs to strain 10, then on until the error bar converges, at most 60)\n"
    ));
    assert!(text.contains("jam_tol = 1e-6\n") && text.contains("sigma = 0.001\n"));
    assert!(text.contains("d = 1.0\n") && text.contains("checkpoint_every = 60.0\n"));
    let c = unusual(EnsembleKind::Rate, Some("a\"b\\c\td\u{7f}é.xyz".to_owned()));
    let text = c.to_toml();
    assert!(
        text.contains("# n: taken from init\n# rho: taken from init\n"),
        "{text}"
    );
    assert!(text.contains("# sigma: not used when ensemble = \"rate\"\n"));
    assert!(
        text.contains("init = \"a\\\"b\\\\c\\td\\u007Fé.xyz\"\n"),
        "{text}"
    );
    assert!(text.contains("rate = 5e-324\n"));
}

#[test]
fn python_tomllib_reads_to_toml_bit_exactly() {
    let Ok(status) = std::process::Command::new("python3")
        .args(["-c", "import tomllib"])
        .output()
    else {
        eprintln!("SKIPPED: python3 not found; tomllib check not run");
        return;
    };
    if !status.status.success() {
        eprintln!("SKIPPED: python3 has no tomllib (needs 3.11+); check not run");
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let init = "tricky \"quote\" \\back\\ tab\tdel\u{7f} ünï.xyz".to_owned();
    for c in [
        RunConfig::default(),
        unusual(EnsembleKind::Stress, None),
        unusual(EnsembleKind::Rate, Some(init.clone())),
    ] {
        let p = write_tmp(&tmp, "config.toml", &c.to_toml());
        // the plain check of the brief
        let plain = std::process::Command::new("python3")
            .args([
                "-c",
                "import tomllib,sys; tomllib.load(open(sys.argv[1],\"rb\"))",
            ])
            .arg(&p)
            .output()
            .expect("python3 runs");
        assert!(
            plain.status.success(),
            "{}",
            String::from_utf8_lossy(&plain.stderr)
        );
        // and the values: floats as their bit patterns, strings as code points
        let script = "import tomllib,sys,struct\n\
            d = tomllib.load(open(sys.argv[1], 'rb'))\n\
            for k, v in d.items():\n\
            \x20   if isinstance(v, float): v = 'f%d' % struct.unpack('<Q', struct.pack('<d', v))[0]\n\
            \x20   elif isinstance(v, int): v = 'i%d' % v\n\
            \x20   else: v = 's' + ','.join(str(ord(ch)) for ch in v)\n\
            \x20   print(k, v)\n";
        let out = std::process::Command::new("python3")
            .args(["-c", script])
            .arg(&p)
            .output()
            .expect("python3 runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(str::to_owned)
            .collect();
        let text = c.to_toml();
        let written: BTreeSet<&str> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| l.split(" = ").next())
            .collect();
        // what serde makes of the config (the checkpoint's view of it)
        let serde = toml::Value::try_from(&c).expect("serialize");
        let want: Vec<String> = key_names()
            .filter(|k| written.contains(k))
            .map(|k| {
                let v = match &serde[k] {
                    toml::Value::Float(x) => format!("f{}", x.to_bits()),
                    toml::Value::Integer(i) => format!("i{i}"),
                    toml::Value::String(s) => {
                        let codes: Vec<String> =
                            s.chars().map(|ch| u32::from(ch).to_string()).collect();
                        format!("s{}", codes.join(","))
                    }
                    other => panic!("{k} = {other}: not a scalar"),
                };
                format!("{k} {v}")
            })
            .collect();
        assert_eq!(got, want);
    }
}

// -- the key table -----------------------------------------------------

#[test]
fn key_table_matches_struct_and_serde() {
    let names: Vec<&str> = key_names().collect();
    assert_eq!(names.len(), keys::COUNT);
    let literal_names: Vec<&str> = RunConfig::default()
        .literals()
        .iter()
        .map(|e| e.0)
        .collect();
    assert_eq!(names, literal_names);
    let doc_names: Vec<&str> = keys::docs().iter().map(|d| d.name).collect();
    assert_eq!(names, doc_names);
    // no key twice
    assert_eq!(names.iter().collect::<BTreeSet<_>>().len(), names.len());
    // serde field names (every option set, so none is skipped), but
    // `tolerance`, which serde skips (the checkpoint keeps its layout and
    // holds the value with the implicit integrator's state)
    let mut c = unusual(EnsembleKind::Stress, None);
    c.init = Some(InitFile("x.xyz".into()));
    c.tolerance = Some(3e-5);
    let v = toml::Value::try_from(&c).expect("serialize");
    let serde_names: BTreeSet<&str> = v
        .as_table()
        .expect("table")
        .keys()
        .map(String::as_str)
        .collect();
    let serialised: BTreeSet<&str> = names
        .iter()
        .copied()
        .filter(|k| *k != "tolerance")
        .collect();
    assert_eq!(serde_names, serialised);
    // and serde writes what to_toml writes, value for value
    for (key, literal) in c.literals() {
        let literal = literal.expect("every option set");
        if key == "tolerance" {
            continue;
        }
        let back: toml::Table = format!("{key} = {literal}").parse().expect("a literal");
        assert_eq!(back[key], v[key], "{key}");
    }
}

/// A table that sets `key` to `literal`, plus what it takes for the other
/// keys not to object (the ensemble of `rate`, a transient below a tiny strain).
fn setting(key: &str, literal: &str) -> String {
    let extra = match key {
        "rate" => "ensemble = \"rate\"\n",
        "strain" => "transient = 0\n",
        "tolerance" => "integrator = \"ros2-implicit\"\n",
        _ => "",
    };
    format!("{extra}{key} = {literal}")
}

#[test]
fn every_default_passes_its_own_check_and_reads_back() {
    let d = RunConfig::default();
    d.validate().expect("defaults valid");
    for (key, literal) in d.literals() {
        let Some(literal) = literal else {
            continue; // an unset option
        };
        let r = ok(&setting(key, &literal), &[]);
        let mut expected = d.clone();
        if key == "rate" {
            expected.ensemble = EnsembleKind::Rate;
        }
        assert_bit_identical(&r.config, &expected);
        assert!(r.is_explicit(key), "{key}");
    }
}

#[test]
fn printed_ranges_are_what_is_checked() {
    let mut ranges = 0;
    for doc in keys::docs() {
        let a = doc.accepted;
        let (Some(open), Some(close)) = (a.chars().next(), a.chars().last()) else {
            panic!("{}: empty accepted text", doc.name);
        };
        if !matches!(open, '(' | '[') {
            continue; // choices, the init file
        }
        let (lo, hi) = a[1..a.len() - 1].split_once(", ").expect("two ends");
        let accepts = |literal: &str| match load_str(&setting(doc.name, literal), "t", &[]) {
            Ok(_) => true,
            Err(ConfigError::OutOfRange { key, accepted, .. }) => {
                assert_eq!((key, accepted), (doc.name, a));
                false
            }
            Err(ConfigError::TransientNotBelowStrain { .. }) if doc.name == "transient" => false,
            Err(ConfigError::MaxStrainBelowStrain { .. }) if doc.name == "max_strain" => false,
            Err(e) => panic!("{} = {literal}: {e}", doc.name),
        };
        if doc.name == "max_strain" {
            assert_eq!(a, "[strain, 1e7]");
            assert!(
                !accepts("9.9")
                    && accepts("10")
                    && accepts("1e7")
                    && !accepts("1.0000000000000002e7")
            );
            ranges += 1;
            continue;
        }
        if doc.name == "transient" {
            assert_eq!(a, "[0, strain)");
            assert!(accepts("0") && !accepts("-5e-324") && accepts("9.9") && !accepts("10"));
            ranges += 1;
            continue;
        }
        let integer = RunConfig::default()
            .literals()
            .iter()
            .any(|(k, v)| *k == doc.name && v.as_deref().is_some_and(|v| !v.contains(['.', 'e'])));
        if integer {
            let (lo, hi): (i64, i64) = (lo.parse().expect("lo"), hi.parse().expect("hi"));
            assert!(open == '[' && close == ']', "{a}");
            assert!(accepts(&lo.to_string()) && accepts(&hi.to_string()), "{a}");
            assert!(!accepts(&(lo - 1).to_string()), "{a}");
            if let Some(beyond) = hi.checked_add(1) {
                assert!(!accepts(&beyond.to_string()), "{a}");
            }
        } else {
            let (lo, hi): (f64, f64) = (lo.parse().expect("lo"), hi.parse().expect("hi"));
            assert!(lo >= 0.0 && hi > lo, "{a}");
            let below = if lo == 0.0 {
                -5e-324
            } else {
                f64::from_bits(lo.to_bits() - 1)
            };
            let above_lo = if lo == 0.0 {
                5e-324
            } else {
                f64::from_bits(lo.to_bits() + 1)
            };
            let below_hi = f64::from_bits(hi.to_bits() - 1);
            let above = f64::from_bits(hi.to_bits() + 1);
            let t = |x: f64| accepts(&text::toml_float(x));
            assert_eq!(t(lo), open == '[', "{a}");
            assert_eq!(t(hi), close == ']', "{a}");
            assert!(t(above_lo) && t(below_hi), "{a}");
            assert!(
                !t(below) && !t(above) && !t(f64::NAN) && !t(f64::INFINITY),
                "{a}"
            );
        }
        ranges += 1;
    }
    assert_eq!(ranges, 22);
}

#[test]
fn text_keys_are_the_string_valued_ones() {
    let text: Vec<&str> = key_names().filter(|k| keys::is_text(k)).collect();
    assert_eq!(
        text,
        ["ensemble", "init", "scalar", "integrator", "gsd_precision"]
    );
    assert!(!keys::is_text("nope"));
    const { assert!(<Option<InitFile> as KeyType>::TEXT && !<Option<f64> as KeyType>::TEXT) };
}

#[test]
fn choice_enums_spell_themselves_once() {
    assert_eq!(EnsembleKind::ACCEPTED, "\"stress\" | \"rate\"");
    assert_eq!(EnsembleKind::EXPECTED, "\"stress\" or \"rate\"");
    assert_eq!(ScalarKind::ACCEPTED, "\"f64\" | \"f32\"");
    assert_eq!(ScalarKind::EXPECTED, "\"f64\" or \"f32\"");
    for (v, s) in EnsembleKind::ALL {
        assert_eq!(v.as_str(), *s);
        assert_eq!(serde_json::to_string(v).expect("json"), format!("\"{s}\""));
    }
    for (v, s) in ScalarKind::ALL {
        assert_eq!(v.as_str(), *s);
        assert_eq!(serde_json::to_string(v).expect("json"), format!("\"{s}\""));
    }
    // the default first, and the enum's Default is the table's
    assert_eq!(EnsembleKind::ALL[0].0, EnsembleKind::default());
    assert_eq!(ScalarKind::ALL[0].0, ScalarKind::default());
    assert_eq!(RunConfig::default().ensemble, EnsembleKind::default());
    assert_eq!(RunConfig::default().scalar, ScalarKind::default());
}

#[test]
fn every_key_set_in_a_file_round_trips() {
    // No valid file sets every key (rate or sigma, init or n and rho): two
    // files together do, each with every key that applies written out.
    let tmp = tempfile::tempdir().expect("tempdir");
    let init = write_tmp(&tmp, "start.xyz", "");
    let mut covered = BTreeSet::new();
    // The third: tolerance, which only ros2-implicit takes (without dt).
    let mut implicit = unusual(EnsembleKind::Stress, None);
    implicit.integrator = IntegratorKind::Ros2Implicit;
    implicit.dt = None;
    implicit.tolerance = Some(0.1 - 1e-17);
    for c in [
        unusual(EnsembleKind::Stress, None),
        unusual(EnsembleKind::Rate, Some(init.display().to_string())),
        implicit,
    ] {
        let text = c.to_toml();
        let written: BTreeSet<String> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| l.split(" = ").next())
            .map(str::to_owned)
            .collect();
        let r = ok(&text, &[]);
        assert_bit_identical(&r.config, &c);
        assert_eq!(r.explicit, written);
        covered.extend(written);
    }
    assert_eq!(covered, key_names().map(str::to_owned).collect());
}

#[test]
fn checkpoint_encoding_of_the_config_is_unchanged() {
    // postcard bytes of the defaults, as the config.rs before the key table
    // wrote them into a checkpoint (alpha as the f64 2.0, init as a string),
    // with the integrator key after scalar (variant 1, ros2, the default)
    // and gsd_precision after frame_every (variant 0, f32, the default),
    // and max_strain after time (None; checkpoint format 4)
    let hex: String = encoded(&RunConfig::default())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(hex, DEFAULTS_POSTCARD);
    let mut c = unusual(EnsembleKind::Rate, Some("a.xyz".into()));
    c.scalar = ScalarKind::F32;
    let back: RunConfig = postcard::from_bytes(&encoded(&c)).expect("decode");
    assert_bit_identical(&back, &c);
}

/// See [`checkpoint_encoding_of_the_config_is_unchanged`].
const DEFAULTS_POSTCARD: &str = "80028fc2f5285c8fea3f00fca9f1d24d62503f2d431cebe2361a3f0000000001000000000000000040000000000000f03f000000000000f03f000000000000f03f0001000000000000f03f64000000000000e03f00c801000000000000d03f000000000000f03f000000000000e03f8dedb5a0f7c6b03e0000000000004e40";

#[test]
fn defaults_are_valid_and_strain_target() {
    let d = RunConfig::default();
    d.validate().expect("defaults valid");
    assert_eq!(d.total_strain_target(), Some(DEFAULT_STRAIN));
    // The default run goes on until its error bar converges; a run that sets
    // its length keeps it (the presets set strain: their points are unchanged).
    assert_eq!(d.max_strain_target(), Some(DEFAULT_MAX_STRAIN));
    for set in [
        RunConfig {
            strain: Some(0.6),
            ..d.clone()
        },
        RunConfig {
            time: Some(3.0),
            ..d.clone()
        },
    ] {
        assert_eq!(set.max_strain_target(), None);
    }
    let own = RunConfig {
        max_strain: Some(30.0),
        ..d.clone()
    };
    assert_eq!(own.max_strain_target(), Some(30.0));
    let c = RunConfig {
        time: Some(3.0),
        ..d.clone()
    };
    assert_eq!(c.total_strain_target(), None);
    let c = RunConfig {
        time: Some(3.0),
        strain: Some(7.0),
        ..d
    };
    assert_eq!(c.total_strain_target(), Some(7.0));
}

#[test]
fn validate_catches_programmatic_configs() {
    let c = RunConfig {
        n: 3,
        ..RunConfig::default()
    };
    assert_eq!(
        c.validate().expect_err("n").to_string(),
        "n = 3 is out of range: accepted [4, 10000000]"
    );
    let c = RunConfig {
        seed: u64::MAX,
        ..RunConfig::default()
    };
    assert!(c
        .validate()
        .expect_err("seed")
        .to_string()
        .starts_with("seed = 18446744073709551615 is out of range"));
    let c = RunConfig {
        gx_slab: f64::NAN,
        ..RunConfig::default()
    };
    assert_eq!(
        c.validate().expect_err("nan").to_string(),
        "gx_slab = nan is out of range: accepted (0, 10]"
    );
}

#[test]
fn help_text_has_one_line_per_key() {
    let h = help_text();
    let lines: Vec<&str> = h.lines().skip(1).collect();
    let docs = keys::docs();
    assert_eq!(lines.len(), docs.len());
    for (line, k) in lines.iter().zip(docs.iter()) {
        assert!(line.trim_start().starts_with(k.name), "{line}");
        assert!(
            line.contains(k.accepted) && line.contains(k.meaning),
            "{line}"
        );
    }
    assert!(h.contains("  n                256 "));
    assert!(h.contains("  ensemble         \"stress\" "));
    assert!(h.contains("  dt               automatic "));
}

#[test]
fn no_panic_on_odd_input() {
    let odd = [
        "",
        "\u{feff}",
        "n = 99999999999999999999",
        "n = 0x7fffffffffffffff",
        "n = 10000001",
        "seed = 9223372036854775807",
        "sigma = 1e999",
        "sigma = -0.0",
        "a.b.c = 1",
        "[[n]]",
        "n = [[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]",
        "init = \"\"",
        "init = \"/\"",
        "init = \".xyz\"",
        "\"\" = 1",
        "n = 1979-05-27T07:32:00Z",
        "x = \"\\u00e9\"\n\"é\" = 2",
    ];
    for text in odd {
        if let Err(e) = load_str(text, "odd", &[]) {
            assert!(!e.to_string().contains('\n'));
        }
    }
    let deep = format!("n = {}{}", "[".repeat(100_000), "]".repeat(100_000));
    assert!(load_str(&deep, "deep", &[]).is_err());
    for arg in [
        "",
        "=",
        "==",
        "n==",
        "init==",
        "\u{0}=1",
        "n=\u{0}",
        "sigma=[[[[1]]]]",
    ] {
        let _ = load_str("", "odd", &sets(&[arg]));
    }
    let m = err("n = [[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]", &[]);
    assert!(m.len() < 200, "{m}");
}

/// A second, small table through the same macros: a key with string values
/// (like the `integrator = "heun" | "ros2"` to come) is one enum and one row.
mod one_row {
    use super::super::error::ConfigError;
    use super::super::kinds::{choice_enum, key_table};

    choice_enum! {
        /// Time integrator.
        pub enum Integrator {
            /// Heun's method (the default).
            #[default]
            Heun = "heun",
            /// Two-stage Rosenbrock.
            Ros2 = "ros2",
        }
    }

    key_table! {
        /// time integrator
        integrator: Integrator = Integrator::Heun;
        /// steps between rows
        every: u64 = 100, where 1 <= x <= 1000;
    }

    impl RunConfig {
        fn rules_after(&self, _: &str) -> Result<(), ConfigError> {
            Ok(())
        }
    }

    fn read(text: &str) -> Result<RunConfig, String> {
        let table: toml::Table = text.parse().expect("TOML");
        let mut given = Given::default();
        for (k, v) in &table {
            given.read(k, v).map_err(|e| e.to_string())?;
        }
        RunConfig::build(given).map_err(|e| e.to_string())
    }

    #[test]
    fn a_choice_key_is_one_row() {
        assert_eq!(NAMES, ["integrator", "every"]);
        assert_eq!(COUNT, 2);
        let d = RunConfig::default();
        assert_eq!(d.integrator, Integrator::Heun);
        d.check_keys().expect("defaults valid");
        assert_eq!(
            d.literals(),
            [
                ("integrator", Some("\"heun\"".to_owned())),
                ("every", Some("100".to_owned()))
            ]
        );
        let docs = docs();
        assert_eq!(docs[0].accepted, "\"heun\" | \"ros2\"");
        assert_eq!(docs[0].meaning, "time integrator");
        assert_eq!(docs[1].accepted, "[1, 1000]");
        assert!(is_text("integrator") && !is_text("every"));

        assert_eq!(
            read("integrator = \"ros2\"").map(|c| c.integrator),
            Ok(Integrator::Ros2)
        );
        assert_eq!(
            read("integrator = \"rk4\""),
            Err("integrator = \"rk4\" is not accepted: expected \"heun\" or \"ros2\"".to_owned())
        );
        assert_eq!(
            read("integrator = 2"),
            Err("integrator = 2 has the wrong type: expected \"heun\" or \"ros2\"".to_owned())
        );
        assert_eq!(
            read("every = 0"),
            Err("every = 0 is out of range: accepted [1, 1000]".to_owned())
        );
        assert_eq!(
            read("every = 1.0"),
            Err("every = 1.0 has the wrong type: expected a positive integer".to_owned())
        );
        assert!(read("other = 1").is_err_and(|m| m.starts_with("unknown key \"other\"")));
        // serde spells the enum the same way
        let c: RunConfig = toml::from_str("integrator = \"ros2\"").expect("serde");
        assert_eq!(c.integrator, Integrator::Ros2);
        assert_eq!(Integrator::Ros2.as_str(), "ros2");
    }
}
