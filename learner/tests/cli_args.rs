//! The `mantm` CLI parses its flags and documents each subcommand.

use std::process::Command;

fn mantm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mantm")).args(args).output().expect("runs")
}

#[test]
fn every_subcommand_has_help() {
    for sub in ["report", "render", "plans", "bench", "eval", "fmm", "export"] {
        let o = mantm(&[sub, "--help"]);
        assert!(o.status.success(), "{sub}");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains("Usage: mantm"), "{sub}: {text}");
    }
}

#[test]
fn unknown_flag_is_rejected() {
    let o = mantm(&["render", "--no-such-flag"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--no-such-flag"));
}

#[test]
fn plans_lists_the_bundled_set() {
    let o = mantm(&["plans"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(text.lines().count(), 9, "{text}");
    assert!(text.contains("4e7034e3b1d9ca9ea7abec588c4efffb"));
}
