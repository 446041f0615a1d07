//! A producer that dies: the physics is killed (SIGKILL, so it neither sends an end of run nor
//! removes its ports) under hand-started consumers. Each must notice once the grace period is over,
//! exit non-zero with one error line naming the stream, and leave no output that looks complete.
//!
//! iceoryx2's dead-node clean-up, run by any process of the run, removes the dead writer from
//! every service it used: so the topology node is tested alone with the physics (its own watch
//! must clean up), and `geometry-csv` with both.

#![allow(clippy::unwrap_used)] // tests: panics are failures

use common::RunId;
use common::stream::UPSTREAM_GRACE;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use testkit::harness::*;

fn spawn(name: &'static str, path: &Path, args: &[&str]) -> Stage {
    let mut command = Command::new(path);
    command
        .args(args)
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    Stage::spawn(name, command)
}

fn physics(run: &RunId, sync_frames: &str) -> Stage {
    let small = scenarios().join("small.toml");
    spawn(
        "physics-node",
        &bin("physics-node"),
        &[
            "--scenario",
            small.to_str().unwrap(),
            "--run-id",
            run.as_str(),
            "--seconds",
            "600",
            "--realtime",
            "--sync-frames",
            sync_frames,
        ],
    )
}

/// Waits until `ready` holds (at most 30 s), checking that the physics still runs.
fn wait_until(physics: &mut Stage, what: &str, mut ready: impl FnMut() -> bool) {
    let started = Instant::now();
    while !ready() {
        assert!(
            physics.try_wait().unwrap().is_none(),
            "the physics ended early"
        );
        assert!(started.elapsed() < Duration::from_secs(30), "{what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Kills the physics; then each consumer must exit 1, once the grace period is over and before
/// `deadline` after the kill, with a last error line naming one of its `streams` as without a
/// writer.
fn kill_and_expect(
    physics: &mut Stage,
    consumers: &mut [(&mut Stage, &[&str])],
    deadline: Duration,
) {
    physics.kill().unwrap();
    physics.wait().unwrap();
    let killed = Instant::now();
    for (p, streams) in consumers.iter_mut() {
        let (status, err) = p.wait_exit(deadline.saturating_sub(killed.elapsed()));
        let name = p.name().to_owned();
        assert!(
            killed.elapsed() >= UPSTREAM_GRACE,
            "{name} gave up after {:?}, before the grace period ({UPSTREAM_GRACE:?})",
            killed.elapsed()
        );
        assert_eq!(status.code(), Some(1), "{name}: {status}\n{err}");
        let last = err.lines().last().unwrap_or_default();
        assert!(
            last.starts_with(&format!("{name}: error: "))
                && streams
                    .iter()
                    .any(|s| last.contains(&format!("the {s} stream")))
                && last.contains("no writer for"),
            "{name}: {err}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("stack backtrace"),
            "{err}"
        );
    }
}

/// What the run left in shared memory besides the domain's 16-byte `global_mgmt` file, once a node
/// of the run was created and dropped (iceoryx2's dead-node clean-up).
fn leftovers(run: &RunId) -> Vec<PathBuf> {
    drop(run.node("cleanup").unwrap());
    common::run::leftovers(run)
        .into_iter()
        .filter(|p| !p.to_string_lossy().ends_with("global_mgmt"))
        .collect()
}

#[test]
fn a_topology_node_under_a_killed_physics_fails_with_one_clear_error() {
    stage_bins();
    let run = RunId::unique("killed-t");
    let _cleanup = Cleanup::folder(temp_dir("killed-t")).with_run(run.clone());
    let mut physics = physics(&run, "0");
    let mut topology = spawn(
        "topology-node",
        &bin("topology-node"),
        &["--run-id", run.as_str()],
    );
    wait_until(&mut physics, "the topology node did not start", || {
        let alive = run.alive_nodes().unwrap();
        ["physics", "topology"]
            .iter()
            .all(|n| alive.iter().any(|a| a == n))
    });
    std::thread::sleep(Duration::from_millis(500));
    kill_and_expect(
        &mut physics,
        &mut [(&mut topology, &["splits"])],
        UPSTREAM_GRACE + Duration::from_secs(10),
    );
    assert_eq!(leftovers(&run), Vec::<PathBuf>::new());
}

#[test]
fn geometry_csv_under_a_killed_physics_fails_and_leaves_no_csv() {
    stage_bins();
    let dir = temp_dir("killed-g");
    let run = RunId::unique("killed-g");
    let _cleanup = Cleanup::folder(dir.clone()).with_run(run.clone());
    let out = dir.join("csv");
    // A CSV of an earlier run must not survive a run that fails.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("fragments.csv"), "step\n0\n").unwrap();
    let mut physics = physics(&run, "1");
    let mut topology = spawn(
        "topology-node",
        &bin("topology-node"),
        &["--run-id", run.as_str()],
    );
    let mut csv = spawn(
        "geometry-csv",
        &bin("geometry-csv"),
        &["--run-id", run.as_str(), "--out", out.to_str().unwrap()],
    );
    // Frames flowing: a header and at least one frame's line written.
    let partial = out.join("fragments.csv.partial");
    wait_until(&mut physics, "no frame reached geometry-csv", || {
        std::fs::read_to_string(&partial).is_ok_and(|t| t.lines().count() >= 2)
    });
    assert!(
        !out.join("fragments.csv").exists(),
        "the earlier CSV is gone"
    );
    // geometry-csv waits on the evolution stream, or (rarely) on a topology frame that the topology
    // node, gone itself after the grace period, never sends.
    kill_and_expect(
        &mut physics,
        &mut [
            (&mut topology, &["splits"]),
            (&mut csv, &["evolution", "topology"]),
        ],
        2 * UPSTREAM_GRACE + Duration::from_secs(10),
    );
    let left: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().collect();
    assert!(left.is_empty(), "a CSV of a run that failed: {left:?}");
    assert_eq!(leftovers(&run), Vec::<PathBuf>::new());
}
