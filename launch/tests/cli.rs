//! The `launch` binary on its own, before it starts any stage: its help, and a launch file that is
//! not there. (Every test that starts stages is in the `tests` crate, on its harness; these start
//! only this crate's binary and make nothing, so they need none. Being here, they also make
//! `cargo test --workspace` build the `launch` binary the `tests` crate starts.)

#![allow(clippy::unwrap_used)] // tests: panics are failures

use std::process::Command;

fn launch(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_launch"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_help_names_every_subcommand() {
    let (code, out, err) = launch(&["--help"]);
    assert_eq!(code, Some(0), "{err}");
    for sub in ["run", "record", "replay", "info"] {
        assert!(
            out.lines().any(|l| l.trim_start().starts_with(sub)),
            "{sub} missing from:\n{out}"
        );
    }
    // The stages the launcher starts itself stay out of the help.
    assert!(
        !out.contains("record-node") && !out.contains("replay-node"),
        "{out}"
    );
}

#[test]
fn a_missing_launch_file_is_named_once_with_its_cause_once() {
    // A folder that does not exist, so the file cannot either; nothing is created.
    let file = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("launch-missing-{}", std::process::id()))
        .join("nope.toml");
    let (code, _, err) = launch(&["run", file.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    let errors: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("launch: error:"))
        .collect();
    assert_eq!(errors.len(), 1, "one error line in:\n{err}");
    assert!(
        errors[0].contains("nope.toml: cannot read the launch file"),
        "{}",
        errors[0]
    );
    assert_eq!(errors[0].matches("os error 2").count(), 1, "{}", errors[0]);
    assert!(!err.contains("backtrace"), "{err}");
}
