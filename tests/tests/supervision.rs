//! The launcher's own lifetime and live runs: nodes never outlive it (PR_SET_PDEATHSIG), a second
//! interrupt kills them at once and still writes the summary, topology and geometry run at a lower
//! priority than the physics, and `geometry-csv` runs live.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use std::process::Command;
use std::time::{Duration, Instant};
use testkit::harness::*;
use testkit::script::*;

/// A live launch file in `dir` for `steps` steps of the small scenario with `geometry` as the
/// geometry stage; returns it and its output folder.
fn live_launch_file(
    dir: &std::path::Path,
    steps: u64,
    geometry: &str,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let (file, out) = (dir.join("live.toml"), dir.join("out"));
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nsteps = {steps}\nmode = \"live\"\nout = {:?}\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"{geometry}\"\n",
            scenarios().join("small.toml").canonicalize().unwrap(),
            out,
        ),
    )
    .unwrap();
    (file, out)
}

/// A live run of a minute and more (it is stopped long before), started by the launcher, with
/// its three nodes up; the launcher's stderr is read on a thread (its nodes' lines too).
struct LiveRun {
    launcher: std::process::Child,
    nodes: Vec<u32>,
    reader: Option<std::thread::JoinHandle<Vec<String>>>,
    out: std::path::PathBuf,
    cleanup: Cleanup,
}

impl LiveRun {
    fn start(tag: &str) -> Self {
        stage_bins();
        let dir = temp_dir(tag);
        let mut cleanup = Cleanup::folder(dir.clone());
        let (file, out) = live_launch_file(&dir, 100_000, "geometry-node");
        // Its first line names the run.
        let (launcher, lines, run) = spawn_run(&file);
        cleanup.run = Some(run.clone());
        // Keep reading what it says, so no pipe fills up.
        let reader = std::thread::spawn(move || lines.map_while(Result::ok).collect());
        for name in ["physics", "topology", "geometry"] {
            wait_alive(&run, name);
        }
        let nodes = children_of(launcher.id());
        cleanup.pids.clone_from(&nodes);
        assert_eq!(nodes.len(), 3, "{nodes:?}");
        Self {
            launcher,
            nodes,
            reader: Some(reader),
            out,
            cleanup,
        }
    }

    fn signal(&self, signal: nix::sys::signal::Signal) {
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.launcher.id() as i32),
            signal,
        )
        .unwrap();
    }

    /// Waits until no node of the run is left.
    fn wait_nodes_gone(&self, within: Duration) {
        let deadline = Instant::now() + within;
        while self.nodes.iter().any(|&p| alive(p)) {
            assert!(
                Instant::now() < deadline,
                "nodes outlived the launcher: {:?}",
                self.nodes.iter().filter(|&&p| alive(p)).collect::<Vec<_>>()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

#[test]
fn nodes_stop_when_the_launcher_is_killed() {
    let mut r = LiveRun::start("orphans");
    r.launcher.kill().unwrap();
    r.launcher.wait().unwrap();
    r.wait_nodes_gone(Duration::from_secs(30));
    let _ = r.reader.take().map(std::thread::JoinHandle::join);
    assert!(r.cleanup.dir.is_dir());
}

#[test]
fn in_a_live_run_topology_and_geometry_give_way_to_the_physics() {
    let mut r = LiveRun::start("nice");
    let (launcher, _) = nice_and_name(r.launcher.id()).unwrap();
    let mut seen: Vec<(String, i32)> = r
        .nodes
        .iter()
        .filter_map(|&p| nice_and_name(p))
        .map(|(n, name)| (name, n - launcher))
        .collect();
    seen.sort();
    let lowered = launch::file::LIVE_NICE.min(19 - launcher);
    assert_eq!(
        seen,
        [
            ("geometry-node".to_owned(), lowered),
            ("physics-node".to_owned(), 0),
            ("topology-node".to_owned(), lowered)
        ]
    );
    r.signal(nix::sys::signal::Signal::SIGINT);
    r.launcher.wait().unwrap();
    let _ = r.reader.take().map(std::thread::JoinHandle::join);
    let s = json(&r.out.join("summary.json"));
    for (stage, nice) in [("physics", 0), ("topology", 10), ("geometry", 10)] {
        assert_eq!(s["nodes"][stage]["nice"], nice, "{s:#}");
    }
}

#[test]
fn a_second_interrupt_kills_the_nodes_at_once_and_still_writes_the_summary() {
    let mut r = LiveRun::start("second-int");
    r.signal(nix::sys::signal::Signal::SIGINT);
    std::thread::sleep(Duration::from_millis(30));
    r.signal(nix::sys::signal::Signal::SIGINT);
    let started = Instant::now();
    let status = r.launcher.wait().unwrap();
    let lines = r.reader.take().unwrap().join().unwrap();
    // Interrupted: exit 130, without waiting for the nodes' stop timeout (5 s).
    assert_eq!(status.code(), Some(130), "{}", lines.join("\n"));
    assert!(
        started.elapsed() < Duration::from_secs(4),
        "{:?}",
        started.elapsed()
    );
    r.wait_nodes_gone(Duration::from_secs(5));
    let s = json(&r.out.join("summary.json"));
    assert_eq!(s["status"], "interrupted", "{s:#}");
}

#[test]
fn geometry_csv_runs_live_with_a_line_per_frame_period_at_most() {
    stage_bins();
    let dir = temp_dir("csv-live");
    let cleanup = Cleanup::folder(dir.clone());
    // 420 steps: 21 frame periods, 0.4 s of wall time at the paced rate.
    let (file, out) = live_launch_file(&dir, 420, "geometry-csv");
    let o = Command::new(bin("launch"))
        .arg("run")
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json(&out.join("summary.json"));
    let g = &s["nodes"]["geometry"]["summary"];
    assert_eq!(g["live"], true, "{g:#}");
    assert_eq!(g["ending"], "end_of_run", "{g:#}");
    let (built, skipped) = (
        g["frames_built"].as_u64().unwrap(),
        g["frame_steps_skipped"].as_u64().unwrap(),
    );
    // 21 frame periods (steps 0, 21, …, 420): each built or skipped, the last sample may add one.
    assert!((21..=22).contains(&(built + skipped)), "{g:#}");
    assert!(built >= 2, "{g:#}");
    let text = std::fs::read_to_string(out.join("fragments.csv")).unwrap();
    assert_eq!(text.lines().count() as u64, built + 1, "{text}");
    assert!(text.lines().last().unwrap().starts_with("420,"), "{text}");
    drop(cleanup);
}
