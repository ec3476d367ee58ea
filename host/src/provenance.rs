//! Where a result came from: the program's version, the git commit it was
//! built from and whether its tracked files differed from it (`build.rs`;
//! "unknown" outside git), the build profile, and what ran at run time: the
//! instruction set the step was compiled for ([`crate::dispatch`]), the
//! force loop's layout and the threads of the force evaluations. `--version`
//! says the build's part; `summary.json` (and so `sweep collect`'s table)
//! and `run.log` say all of it.

/// The commit the program was built from (40 hex digits), or "unknown".
pub const COMMIT: &str = env!("SHEARJAM_COMMIT");

/// "clean", "dirty" (tracked files differed from [`COMMIT`]) or "unknown".
pub const TREE: &str = env!("SHEARJAM_TREE");

/// The cargo profile of the build: "release" or "debug".
pub const PROFILE: &str = env!("SHEARJAM_PROFILE");

/// Whether the build's tracked files differed from [`COMMIT`] (`None`:
/// unknown).
pub fn dirty() -> Option<bool> {
    match TREE {
        "clean" => Some(false),
        "dirty" => Some(true),
        _ => None,
    }
}

/// The instruction set the step runs compiled for on this CPU:
/// "baseline", "avx2" or "avx512".
pub fn isa() -> &'static str {
    crate::dispatch::level().name()
}

/// The force loop a run of `n` particles takes: "half" (the half list) or
/// "rows".
pub fn forces(n: usize) -> &'static str {
    crate::neighbours::layout_for(n).name()
}

/// The build in words: `0.1.0 (commit 0123456789ab, clean tree, release
/// build)`.
pub fn build() -> String {
    let commit = if COMMIT == "unknown" {
        "commit unknown".to_string()
    } else {
        format!("commit {}", &COMMIT[..COMMIT.len().min(12)])
    };
    format!(
        "{} ({commit}, {TREE} tree, {PROFILE} build)",
        env!("CARGO_PKG_VERSION")
    )
}

/// What `--version` prints after the name: [`build`], then this machine's
/// run-time choice of the step's instruction set and its cores.
pub fn version() -> &'static str {
    static V: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    V.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        format!(
            "{}; step compiled for {} on this CPU, {cores} core{} available",
            build(),
            isa(),
            if cores == 1 { "" } else { "s" }
        )
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_build_is_named() {
        assert!(super::COMMIT == "unknown" || super::COMMIT.len() >= 7);
        assert!(["clean", "dirty", "unknown"].contains(&super::TREE));
        assert!(["release", "debug"].contains(&super::PROFILE));
        let v = super::version();
        assert!(v.starts_with(env!("CARGO_PKG_VERSION")), "{v}");
        assert!(
            v.contains(" tree, ") && v.contains(" build); step compiled for "),
            "{v}"
        );
    }
}
