//! The `mantm-actor` CLI parses its flags.

use std::process::Command;

#[test]
fn help_and_bad_flags() {
    let ok = Command::new(env!("CARGO_BIN_EXE_mantm-actor")).arg("--help").output().expect("runs");
    assert!(ok.status.success());
    assert!(String::from_utf8_lossy(&ok.stdout).contains("--envs"));
    let bad = Command::new(env!("CARGO_BIN_EXE_mantm-actor")).args(["--envs", "0"]).output().expect("runs");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--envs must be at least 1"));
}
