//! Records where the program was built from, for `--version`, `summary.json`
//! and `run.log` (`src/provenance.rs`): the git commit, whether the tracked
//! files differed from it, and the build profile. Outside git (a tarball, a
//! crate from a registry) or without a `git` on PATH, the commit is
//! "unknown"; the build never fails for it.

use std::path::Path;
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    // No optional locks: `git status` must not refresh and rewrite the
    // index, which this script watches (a rewrite would rerun it, and
    // rebuild the crate, on every later cargo command).
    let out = Command::new("git")
        .env("GIT_OPTIONAL_LOCKS", "0")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let dir = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let dir = Path::new(&dir);
    let commit = git(dir, &["rev-parse", "HEAD"]).filter(|c| c.len() >= 7);
    let tree = match &commit {
        None => "unknown",
        // Tracked files only: the build's own outputs and a run's folders
        // are not the program.
        Some(_) => match git(dir, &["status", "--porcelain", "--untracked-files=no"]) {
            Some(s) if s.is_empty() => "clean",
            Some(_) => "dirty",
            None => "unknown",
        },
    };
    if let Some(git_dir) = git(dir, &["rev-parse", "--absolute-git-dir"]) {
        let git_dir = Path::new(&git_dir);
        let mut watch = vec![git_dir.join("HEAD"), git_dir.join("index")];
        if let Some(head_ref) = git(dir, &["symbolic-ref", "-q", "HEAD"]) {
            watch.push(git_dir.join(head_ref));
        }
        watch.push(git_dir.join("packed-refs"));
        for f in watch.iter().filter(|f| f.exists()) {
            println!("cargo:rerun-if-changed={}", f.display());
        }
    }
    println!(
        "cargo:rustc-env=SHEARJAM_COMMIT={}",
        commit.as_deref().unwrap_or("unknown")
    );
    println!("cargo:rustc-env=SHEARJAM_TREE={tree}");
    let profile = std::env::var("PROFILE").unwrap_or_else(|_| "unknown".into());
    println!("cargo:rustc-env=SHEARJAM_PROFILE={profile}");
}
