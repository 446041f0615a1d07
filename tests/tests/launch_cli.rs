//! Bad input to the `launch` binary: one clear error line naming the file or argument, exit
//! status 1 (2 for a bad command line: clap's message), and no half-written output that looks valid.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;
use testkit::harness::*;
use testkit::script::*;

const GOOD: &str = "[run]\nscenario = \"scenario.toml\"\nsteps = 10\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\n";

fn launch(args: &[&str], file: &Path) -> (Option<i32>, String) {
    let out = Command::new(bin("launch"))
        .args(args)
        .arg(file)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn error_line(stderr: &str) -> &str {
    let errors: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("launch: error:"))
        .collect();
    assert_eq!(errors.len(), 1, "expected one error line in:\n{stderr}");
    errors[0]
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    std::fs::write(dir.join("scenario.toml"), "[model]\n").unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn malformed_launch_files_name_file_line_and_expectation() {
    let dir = temp_dir("cli-malformed");
    for (name, text, needles) in [
        (
            "syntax.toml",
            GOOD.replace("steps = 10", "steps = = 10"),
            vec!["syntax.toml:3:"],
        ),
        (
            "unknown.toml",
            GOOD.replace("steps = 10", "stepz = 10"),
            vec!["unknown.toml:3:", "stepz"],
        ),
        (
            "type.toml",
            GOOD.replace("steps = 10", "steps = \"ten\""),
            vec!["type.toml:3:"],
        ),
        (
            "nostage.toml",
            GOOD.replace("[geometry]\nbin = \"geometry-node\"\n", ""),
            vec!["nostage.toml", "geometry"],
        ),
        (
            "noscenario.toml",
            GOOD.replace("scenario.toml", "missing.toml"),
            vec!["missing.toml", "no such file"],
        ),
    ] {
        let p = write(&dir, name, &text);
        for cmd in ["run", "record"] {
            let (code, err) = launch(&[cmd], &p);
            assert_eq!(code, Some(1), "{cmd} {name}: {err}");
            let line = error_line(&err);
            for n in &needles {
                assert!(line.contains(n), "{cmd} {name}: expected {n:?} in {line:?}");
            }
        }
    }
    let (code, err) = launch(&["run"], &dir.join("absent.toml"));
    assert_eq!(code, Some(1));
    assert!(error_line(&err).contains("absent.toml"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_binaries_are_named() {
    let dir = temp_dir("cli-bin");
    let p = write(
        &dir,
        "l.toml",
        &GOOD.replace("bin = \"topology-node\"", "bin = \"no-such-topology\""),
    );
    let (code, err) = launch(&["run"], &p);
    assert_eq!(code, Some(1), "{err}");
    let line = error_line(&err);
    assert!(
        line.contains("[topology]")
            && line.contains("no such binary")
            && line.contains("no-such-topology"),
        "{line}"
    );
    let p = write(
        &dir,
        "p.toml",
        &GOOD.replace("bin = \"geometry-node\"", "bin = \"./bin/geo\""),
    );
    let (code, err) = launch(&["run"], &p);
    assert_eq!(code, Some(1));
    assert!(error_line(&err).contains("./bin/geo"), "{err}");
    // Nothing ran, so no summary claims a result.
    assert!(!dir.join("out/summary.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn replay_arguments_and_recordings_are_checked() {
    let dir = temp_dir("cli-replay");
    let rec = dir.join("run.mcap");
    write_recording(&rec, &Script::new(1, 1, 1, 4, 2, 1));
    // A value out of its range is a command-line error: clap's message, exit status 2.
    let (code, err) = launch(&["replay", "--rate", "0"], &rec);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("invalid value '0' for '--rate <RATE>': expected simulated seconds per wall second between 1e-6 and 1e6"),
        "{err}"
    );
    let out = Command::new(bin("launch"))
        .args(["replay", "--rate", "2", "--max-speed"])
        .arg(&rec)
        .output()
        .unwrap();
    assert_ne!(out.status.code(), Some(0));
    // The scripted recording stores no launch file: `--with` is asked for.
    let (code, err) = launch(&["replay"], &rec);
    assert_eq!(code, Some(1));
    assert!(error_line(&err).contains("--with LAUNCH_FILE"), "{err}");
    // Replaying into the recording's own folder would overwrite the live run's outputs.
    let out = Command::new(bin("launch"))
        .arg("replay")
        .arg(&rec)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(error_line(&String::from_utf8_lossy(&out.stderr)).contains("own folder"));
    std::fs::write(dir.join("junk.mcap"), b"not a recording").unwrap();
    let (code, err) = launch(&["replay"], &dir.join("junk.mcap"));
    assert_eq!(code, Some(1));
    assert!(error_line(&err).contains("junk.mcap"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_stored_launch_file_is_made_usable_from_the_output_folder() {
    let dir = temp_dir("cli-stored");
    let rec = dir.join("run.mcap");
    let text = "# recorded\n[run]\nscenario = \"../scenarios/x.toml\"\nout = \"../out\"\nrecord = true\nsteps = 42\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"./bins/my-topology\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [\"--glb\"]\n";
    write_recording_with(
        &rec,
        &Script::new(1, 1, 1, 4, 2, 1),
        text,
        "/somewhere/launch/l.toml",
    );
    let r = launch::recording::Recording::open(&rec).unwrap();
    let out = dir.join("replay");
    let path = launch::replay::stored_launch_file(&rec, &r.manifest, &out).unwrap();
    let written: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let run = written["run"].as_table().unwrap();
    let scenario = std::path::PathBuf::from(run["scenario"].as_str().unwrap());
    assert_eq!(std::fs::read_to_string(&scenario).unwrap(), SCENARIO);
    assert!(scenario.is_absolute() && scenario.starts_with(out.canonicalize().unwrap()));
    assert!(run.get("out").is_none() && run.get("record").is_none());
    assert_eq!(run["steps"].as_integer(), Some(42));
    assert_eq!(
        written["topology"]["bin"].as_str(),
        Some("/somewhere/launch/./bins/my-topology")
    );
    assert_eq!(written["geometry"]["bin"].as_str(), Some("geometry-node"));
    // It loads as a launch file (the binaries are resolved only when a plan is made).
    let f = launch::file::LaunchFile::load(&path).unwrap();
    assert_eq!(f.geometry.args, vec!["--glb".to_owned()]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn geometry_csv_refuses_arguments_it_does_not_know() {
    let csv = bin("geometry-csv");
    let out = Command::new(csv)
        .args(["--bogus", "--run-id", "x"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--bogus"));
}

#[test]
fn stage_binaries_on_the_shared_flags_refuse_a_bad_run_id_as_a_command_line_error() {
    stage_bins();
    // `--run-id` comes from `common::cli::StageArgs`: clap's value parser checks it, and a bad
    // command line exits 2 with clap's message (common/src/cli.rs), never a backtrace, even with
    // `RUST_BACKTRACE=1` (set on many machines, CI's included).
    for name in [
        "topology-node",
        "topology-oracle",
        "geometry-node",
        "geometry-csv",
    ] {
        let out = Command::new(bin(name))
            .args(["--run-id", "not/a/run"])
            .env("RUST_BACKTRACE", "1")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert_eq!(
            stderr.trim_end(),
            "error: invalid value 'not/a/run' for '--run-id <ID>': invalid run id \"not/a/run\": expected 1 to 48 characters from [A-Za-z0-9_-]\n\nFor more information, try '--help'.",
            "{name}"
        );
    }
}
