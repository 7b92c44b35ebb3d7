//! Helpers for the workspace integration tests: locate the real binaries cargo built and run them.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Path of a workspace binary (`mantm`, `mantm-actor`) in the target folder this test runs from.
/// `cargo test --workspace` builds them first, since their packages have integration tests.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("current_exe: {e}"));
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .unwrap_or_else(|| panic!("unexpected test path {}", exe.display()));
    let path = dir.join(name);
    assert!(path.is_file(), "{} not built; run `cargo test --workspace`", path.display());
    path
}

/// Runs a workspace binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(binary(name))
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap_or_else(|e| panic!("running {name}: {e}"))
}

/// `../shared/floorplans` next to the repository, when present.
pub fn shared_floorplans() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/floorplans");
    p.is_dir().then_some(p)
}

/// A process's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
