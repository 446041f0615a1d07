//! A producer that dies: the physics is killed (SIGKILL, so it neither sends an end of run nor
//! removes its ports) under a hand-started topology node and a `geometry-csv`. Both must notice
//! within the grace period, exit non-zero with one error line naming the stream, and leave no
//! output that looks complete.

#![allow(clippy::unwrap_used)] // tests: panics are failures

mod support;

use common::RunId;
use common::stream::UPSTREAM_GRACE;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use support::*;

/// A spawned binary, killed if the test fails while it runs.
struct Proc(Child, &'static str);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(name: &'static str, path: &std::path::Path, args: &[&str]) -> Proc {
    let child = Command::new(path)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", path.display()));
    Proc(child, name)
}

/// Waits for `p` to exit (at most `deadline`); its status and standard error.
fn wait_exit(p: &mut Proc, deadline: Instant) -> (std::process::ExitStatus, String) {
    loop {
        if let Some(status) = p.0.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            p.0.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            return (status, err);
        }
        assert!(
            Instant::now() < deadline,
            "{} still runs {UPSTREAM_GRACE:?} after the physics was killed",
            p.1
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn consumers_of_a_killed_physics_fail_with_one_clear_error() {
    stage_bins();
    let dir = temp_dir("killed");
    let run = RunId::unique("killed");
    let id = run.as_str();
    let small = scenarios().join("small.toml");
    let out = dir.join("csv");
    let mut physics = spawn(
        "physics-node",
        &bin("physics-node"),
        &[
            "--scenario",
            small.to_str().unwrap(),
            "--run-id",
            id,
            "--seconds",
            "600",
            "--realtime",
            "--sync-frames",
            "1",
        ],
    );
    let mut topology = spawn("topology-node", &bin("topology-node"), &["--run-id", id]);
    let mut csv = spawn(
        "geometry-csv",
        std::path::Path::new(env!("CARGO_BIN_EXE_geometry-csv")),
        &["--run-id", id, "--out", out.to_str().unwrap()],
    );
    // All three up, and frames flowing (the CSV's folder is made once the model arrived).
    let started = Instant::now();
    loop {
        let alive = run.alive_nodes().unwrap();
        if ["physics", "topology", "geometry"]
            .iter()
            .all(|n| alive.iter().any(|a| a == n))
            && out.is_dir()
        {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the trio did not start: {alive:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        physics.0.try_wait().unwrap().is_none(),
        "the physics ended early"
    );
    physics.0.kill().unwrap();
    physics.0.wait().unwrap();
    let killed = Instant::now();
    let deadline = killed + UPSTREAM_GRACE + Duration::from_secs(10);
    for (p, stream) in [(&mut topology, "split"), (&mut csv, "evolution")] {
        let (status, err) = wait_exit(p, deadline);
        assert_eq!(status.code(), Some(1), "{}: {status}\n{err}", p.1);
        let last = err.lines().last().unwrap_or_default();
        assert!(
            last.starts_with(&format!("{}: error: ", p.1))
                && last.contains(&format!("the {stream} stream"))
                && last.contains("no writer for"),
            "{}: {err}",
            p.1
        );
        assert!(
            !err.contains("panicked") && !err.contains("stack backtrace"),
            "{err}"
        );
    }
    assert!(
        killed.elapsed() >= UPSTREAM_GRACE,
        "gave up before the grace period"
    );
    // A CSV of a run that did not end is not left looking complete.
    let left: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().collect();
    assert!(left.is_empty(), "{left:?}");
    // The killed physics' shared memory goes with the next node of the run (iceoryx2's dead-node
    // clean-up); what may remain is the domain's 16-byte `global_mgmt` file, which we remove.
    drop(run.node("cleanup").unwrap());
    let left: Vec<_> = common::run::leftovers(&run)
        .into_iter()
        .filter(|p| !p.to_string_lossy().ends_with("global_mgmt"))
        .collect();
    common::run::remove_leftovers(&run);
    assert!(left.is_empty(), "left in shared memory: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
