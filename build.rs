//! Stamps psdem with the git commit it was built from (`PSDEM_GIT_HASH`, `git rev-parse --short
//! HEAD`, or `unknown` without git or outside a repository), for the provenance that every run
//! writes into its summary.
//!
//! The script reruns only when the commit can have changed: when the repository's `HEAD` file
//! or the file of the branch it points to (or `packed-refs`) changes. In a copy without `.git`
//! it reruns only when this file changes.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?;
    let s = s.trim();
    (!s.is_empty()).then(|| s.to_owned())
}

fn watch(path: &Path) {
    if path.exists() {
        println!("cargo:rerun-if-changed={}", path.display());
    }
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    // Only psdem's own repository counts (not one that a copy without `.git` sits inside).
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    let own = git(&["rev-parse", "--show-toplevel"]).is_some_and(|top| {
        let canon = |p: &Path| std::fs::canonicalize(p).ok();
        manifest.as_deref().and_then(canon) == canon(Path::new(&top))
    });
    let hash = own
        .then(|| git(&["rev-parse", "--short", "HEAD"]))
        .flatten();
    if hash.is_some() {
        // A linked worktree keeps its HEAD in its own git dir and its branches in the common one.
        if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
            watch(&PathBuf::from(dir).join("HEAD"));
        }
        if let Some(common) = git(&["rev-parse", "--git-common-dir"]) {
            let common = PathBuf::from(common);
            if let Some(reference) = git(&["rev-parse", "--symbolic-full-name", "HEAD"])
                .filter(|r| r.starts_with("refs/"))
            {
                watch(&common.join(reference));
            }
            watch(&common.join("packed-refs"));
        }
    }
    println!(
        "cargo:rustc-env=PSDEM_GIT_HASH={}",
        hash.as_deref().unwrap_or("unknown")
    );
}
