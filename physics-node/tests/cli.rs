//! The `physics-node` binary: exit codes, messages, summary, signals.

#![allow(clippy::unwrap_used)] // tests: panics are failures

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use testkit::harness::{Cleanup, temp_dir};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_physics-node"))
}

/// A file `name` in a fresh folder of its own, removed when the guard drops (also on failure).
fn tmp(name: &str) -> (std::path::PathBuf, Cleanup) {
    let dir = temp_dir("physics-cli");
    (dir.join(name), Cleanup::folder(dir))
}

fn small() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small.toml")
}

/// The one line a failed run prints: `physics-node: error: …`.
fn one_error_line(err: &str) -> &str {
    assert_eq!(
        err.trim().lines().count(),
        1,
        "one line, no backtrace: {err}"
    );
    let line = err.trim();
    assert!(line.starts_with("physics-node: error: "), "{err}");
    line
}

#[test]
fn a_bad_scenario_gives_one_clear_error_and_exit_1() {
    let (file, _file_dir) = tmp("bad.toml");
    std::fs::write(
        &file,
        "[model]\nsize = [2, 2, 2]\n[material]\nmass = \"heavy\"\n",
    )
    .unwrap();
    let out = bin().arg("--scenario").arg(&file).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = one_error_line(&err);
    assert!(line.contains(&format!("{}:4:", file.display())), "{err}");
    let out = bin()
        .args(["--scenario", "/nonexistent.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = one_error_line(&err);
    assert!(
        line.contains("/nonexistent.toml: cannot read the scenario"),
        "{err}"
    );
}

#[test]
fn bad_flag_values_are_refused_at_parse_time_with_exit_2() {
    for (flag, bad, expected) in [
        ("--run-id", "bad id", "--run-id"),
        ("--seconds", "-1", "expected a finite number ≥ 0, found -1"),
        (
            "--seconds",
            "inf",
            "expected a finite number ≥ 0, found inf",
        ),
        (
            "--seconds",
            "soon",
            "expected a finite number ≥ 0, found soon",
        ),
        (
            "--frame-timeout",
            "0",
            "expected a number of seconds > 0, found 0",
        ),
        (
            "--frame-timeout",
            "NaN",
            "expected a number of seconds > 0, found NaN",
        ),
        (
            "--rate",
            "0",
            "expected simulated seconds per wall second, a finite number > 0, found 0",
        ),
        (
            "--rate",
            "-2",
            "expected simulated seconds per wall second, a finite number > 0, found -2",
        ),
    ] {
        let out = bin()
            .arg("--scenario")
            .arg(small())
            .args([flag, bad])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {bad}: {err}");
        assert!(err.contains(flag), "{flag} {bad}: names the flag: {err}");
        assert!(err.contains(expected), "{flag} {bad}: says what: {err}");
        assert!(
            !err.contains("physics ready"),
            "{flag} {bad}: started anyway: {err}"
        );
    }
}

#[test]
fn a_model_too_large_for_the_machine_is_one_clear_error_not_an_abort() {
    // 46.7 M cells: about 140 GB, more than any machine this runs on has available (it used to
    // abort in an allocation, exit 134).
    let (file, _file_dir) = tmp("huge.toml");
    std::fs::write(&file, "[model]\nsize = [360, 360, 360]\n").unwrap();
    let out = bin().arg("--scenario").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let line = one_error_line(&err);
    assert!(line.contains(&format!("{}:2:", file.display())), "{err}");
    assert!(
        line.contains("GB of memory") && line.contains("available"),
        "{err}"
    );
}

#[test]
fn a_thread_count_out_of_range_is_refused_at_parse_time() {
    for bad in ["0", "100000", "many"] {
        let out = bin()
            .arg("--scenario")
            .arg(small())
            .args(["--threads", bad])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {err}");
        assert!(err.contains("--threads"), "{bad}: {err}");
        assert!(
            !err.contains("physics ready"),
            "{bad}: started anyway: {err}"
        );
    }
}

#[test]
fn a_run_writes_its_summary() {
    let (summary, _summary_dir) = tmp("summary.json");
    let run_id = common::RunId::unique("pn-cli");
    let out = bin()
        .arg("--scenario")
        .arg(small())
        .args(["--steps", "50", "--run-id", run_id.as_str(), "--summary"])
        .arg(&summary)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    for key in [
        "steps",
        "wall_seconds",
        "steps_per_second",
        "split_events",
        "split_events_undelivered",
        "unions_final",
        "active_duplets_final",
        "kinetic_energy_final",
        "positions_digest",
        "splits_digest",
        "realtime_factor",
        "clock_seconds",
        "max_lag_seconds",
        "frame_wait_seconds",
    ] {
        assert!(v.get(key).is_some(), "{key} in {v}");
    }
    assert_eq!(v["steps"], 50);
    assert!(
        !out.stderr.contains(&0x1b),
        "a log that is not a terminal has no escape codes: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sim = 50.0 / 1050.0;
    let factor = v["realtime_factor"].as_f64().unwrap();
    let clock = v["clock_seconds"].as_f64().unwrap();
    assert!(
        (factor * clock - sim).abs() < 1e-9,
        "simulated s per wall s: {v}"
    );
    // From state 0 to the last: within the run's wall time.
    assert!(
        clock > 0.0 && clock <= v["wall_seconds"].as_f64().unwrap(),
        "{v}"
    );
    assert_eq!(v["positions_digest"].as_str().unwrap().len(), 64);
    assert!(
        common::run::leftovers(&run_id).is_empty(),
        "nothing left in shared memory"
    );
}

#[test]
fn a_realtime_run_keeps_to_the_clock_and_says_how_well() {
    // With --realtime the node never runs ahead of the wall clock: its real-time factor is at
    // most 1, exactly 1 when no state was late, and it reports how far it fell behind (0 when it
    // kept up).
    let (summary, _summary_dir) = tmp("realtime.json");
    let run_id = common::RunId::unique("pn-rt");
    let out = bin()
        .arg("--scenario")
        .arg(small())
        .args(["--steps", "105", "--realtime", "--run-id", run_id.as_str()])
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let factor = v["realtime_factor"].as_f64().unwrap();
    assert!(
        factor > 0.0 && factor <= 1.0,
        "never ahead of the clock: {v}"
    );
    let lag = v["max_lag_seconds"].as_f64().unwrap();
    assert!(lag >= 0.0, "{v}");
    if lag == 0.0 {
        assert_eq!(factor, 1.0, "never late, so on the clock: {v}");
    }
    // The clock is kept by waiting, not by running fast: 105 steps at 1050 Hz take 0.1 s.
    assert!(v["wall_seconds"].as_f64().unwrap() >= 0.099, "{v}");
    // Behind by more than 0.1 s means one warning, never more.
    let warnings = err.matches("falls behind the wall clock").count();
    assert!(warnings <= 1, "{err}");
    assert_eq!(
        warnings == 1,
        lag > 0.1,
        "warned exactly when behind: {v} {err}"
    );
}

#[test]
fn a_diverging_run_stops_with_one_clear_error() {
    // The tear sheet with its stiffness at 0.99 of the per-mass bound: accepted (with a warning
    // about the coupled bound), and it blows up within a simulated second.
    let tear = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/tear.toml");
    let text = std::fs::read_to_string(&tear).unwrap();
    let stiff = text
        .replace("edge_stiffness = 20.0", "edge_stiffness = 265.0")
        .replace("diagonal_stiffness = 20.0", "diagonal_stiffness = 265.0");
    assert_ne!(stiff, text);
    let (file, _file_dir) = tmp("stiff-tear.toml");
    std::fs::write(&file, stiff).unwrap();
    let (summary, _summary_dir) = tmp("stiff-tear.json");
    let run_id = common::RunId::unique("pn-diverge");
    let out = bin()
        .arg("--scenario")
        .arg(&file)
        .args(["--steps", "3000", "--run-id", run_id.as_str(), "--summary"])
        .arg(&summary)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not the coupled one"),
        "warned at start: {err}"
    );
    let last = err.trim().lines().last().unwrap();
    assert!(
        last.starts_with(&format!("physics-node: error: run {run_id}: "))
            && last.contains("diverged at step")
            && last.contains("mass"),
        "{err}"
    );
    assert!(
        !summary.exists(),
        "no summary that looks like a finished run"
    );
    assert!(
        common::run::leftovers(&run_id).is_empty(),
        "nothing left in shared memory"
    );
}

#[test]
fn sigterm_stops_at_a_step_boundary_and_still_writes_the_summary() {
    stops_cleanly_on(nix::sys::signal::Signal::SIGTERM, "term");
}

#[test]
fn sighup_stops_like_sigterm() {
    // The terminal that started it closed.
    stops_cleanly_on(nix::sys::signal::Signal::SIGHUP, "hup");
}

fn stops_cleanly_on(signal: nix::sys::signal::Signal, tag: &str) {
    let (summary, _summary_dir) = tmp(&format!("summary-{tag}.json"));
    let run_id = common::RunId::unique(&format!("pn-{tag}"));
    let mut child = bin()
        .arg("--scenario")
        .arg(small())
        .args([
            "--steps",
            "100000000",
            "--run-id",
            run_id.as_str(),
            "--summary",
        ])
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the node is up (its iceoryx2 node appears in the run's domain).
    let deadline = Instant::now() + Duration::from_secs(30);
    while !run_id.alive_nodes().unwrap().iter().any(|n| n == "physics") {
        assert!(Instant::now() < deadline, "physics node never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), signal)
        .expect("a signal to the node");
    let code = child.wait().unwrap();
    assert_eq!(code.code(), Some(0));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(v["interrupted"], true);
    assert!(v["steps"].as_u64().unwrap() > 0);
    assert!(
        common::run::leftovers(&run_id).is_empty(),
        "nothing left in shared memory"
    );
}

#[test]
fn closed_output_pipes_end_the_run_normally_without_a_panic() {
    // `physics-node … 2>&1 | true`: whoever read the output is gone before the first line.
    let mut child = bin()
        .arg("--scenario")
        .arg(small())
        .args(["--steps", "300"])
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "no exit");
        std::thread::sleep(Duration::from_millis(20));
    };
    // 101 would be a panic ("failed printing to stderr").
    assert_eq!(status.code(), Some(0), "{status}");
}

#[test]
fn more_threads_than_cores_is_allowed_with_a_warning() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let out = bin()
        .arg("--scenario")
        .arg(small())
        .args(["--steps", "5", "--threads", &(cores + 1).to_string()])
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(
        err.matches("more threads than cores").count(),
        1,
        "warned once: {err}"
    );
}
