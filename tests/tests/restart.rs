//! The restart policy: a stage with `restart = "on-failure"` that is killed mid-run is started
//! again and the run ends as an undisturbed one (the same last mesh); a restarted recorder writes
//! a resumed recording that replays to that mesh too; without the policy, or once its
//! `max_restarts` are spent, the kill fails the run.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use testkit::harness::*;
use testkit::script::*;

/// An offline tear run (3 s, 3150 steps) without recording, a `.glb` every 210 steps and a scene
/// MCAP; `topology` and `geometry` are extra lines for those sections.
fn launch_file(dir: &Path, topology: &str, geometry: &str) -> (PathBuf, PathBuf) {
    launch_file_with(dir, "", topology, geometry)
}

/// As [`launch_file`], with `run` extra lines in `[run]` (and `[recorder]` sections after it).
fn launch_file_with(dir: &Path, run: &str, topology: &str, geometry: &str) -> (PathBuf, PathBuf) {
    let (file, out) = (dir.join("tear.toml"), dir.join("out"));
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nmode = \"offline\"\nout = {:?}\n{run}\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n{topology}\n\n[geometry]\nbin = \"geometry-node\"\n{geometry}\nargs = [\"--every\", \"210\", \"--glb\", \"--mcap\", \"scene.mcap\"]\n",
            scenarios().join("tear.toml").canonicalize().unwrap(),
            out,
        ),
    )
    .unwrap();
    (file, out)
}

/// How a run ended: the launcher's exit code, its stderr, and summary.json.
struct Ended {
    code: Option<i32>,
    lines: Vec<String>,
    summary: serde_json::Value,
}

/// Runs `file`; each time `out` holds `kill_at[k]` `.glb` frames, SIGKILLs the `stage` child of
/// the launcher alive then (so a later kill hits the restarted process).
fn run(file: &Path, out: &Path, stage: &str, kill_at: &[usize]) -> Ended {
    let (mut launcher, lines, run) = spawn_run(file);
    // The run's shared memory; `out` stays for the test to read (its folder goes at its end).
    let _cleanup = Cleanup::of_run(run);
    let reader = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    for &frames in kill_at {
        wait_glb_frames(out, frames);
        let deadline = Instant::now() + Duration::from_secs(120);
        let pid = stage_pid(launcher.id(), stage, deadline);
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid as i32),
            nix::sys::signal::Signal::SIGKILL,
        )
        .unwrap();
        // Until the launcher has seen it: the next kill is for the process after it.
        while stage_pid(launcher.id(), stage, deadline) == pid {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let status = launcher.wait().unwrap();
    let lines = reader.join().unwrap();
    Ended {
        code: status.code(),
        summary: json(&out.join("summary.json")),
        lines,
    }
}

/// The pid of the launcher's live child running `<stage>-node` (a binary, or `launch
/// record-node`), waiting for one until `deadline` (a restart in progress has none for a moment);
/// 0 once the launcher has none and has exited.
fn stage_pid(launcher: u32, stage: &str, deadline: Instant) -> u32 {
    let bin = format!("{stage}-node");
    loop {
        for pid in children_of(launcher) {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let mut words = cmdline.split(|&b| b == 0).take(2);
            if words.any(|w| String::from_utf8_lossy(w).ends_with(&bin)) {
                return pid;
            }
        }
        if !alive(launcher) {
            return 0;
        }
        assert!(Instant::now() < deadline, "no {bin} under the launcher");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The scene MCAP's `fracture-scene` metadata.
fn scene_metadata(path: &Path) -> std::collections::BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "fracture-scene")
        .unwrap();
    mcap::read::metadata(&bytes, index).unwrap().metadata
}

fn digest(e: &Ended) -> &serde_json::Value {
    &e.summary["nodes"]["geometry"]["summary"]["mesh_digest_last"]
}

const ON_FAILURE: &str = "restart = \"on-failure\"";

#[test]
fn a_killed_geometry_is_restarted_and_the_run_ends_with_the_undisturbed_mesh() {
    stage_bins();
    let dir = temp_dir("restart-geometry");
    let _cleanup = Cleanup::folder(dir.clone());
    let (file, out) = launch_file(&dir, "", ON_FAILURE);
    let calm = run(&file, &out, "geometry", &[]);
    assert_eq!(calm.code, Some(0), "{:?}", calm.lines);
    assert_eq!(scene_metadata(&out.join("scene.mcap"))["complete"], "true");
    let hit = run(&file, &out, "geometry", &[4]);
    assert_eq!(hit.code, Some(0), "{:?}", hit.lines);
    assert_eq!(hit.summary["status"], "ok");
    assert_eq!(digest(&hit), digest(&calm));
    assert!(digest(&calm).is_string());
    let geometry = &hit.summary["nodes"]["geometry"];
    let restarts = geometry["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{geometry}");
    assert_eq!(restarts[0]["after"], "killed by signal 9");
    assert_eq!(geometry["summary"]["restart"], 1);
    // The new process drew from where the run was, not from step 0: its scene lacks the start
    // and says so; the launcher says it too.
    let first = geometry["summary"]["step_first"].as_u64().unwrap();
    assert!(first >= 630, "{first}");
    let meta = scene_metadata(&out.join("scene.mcap"));
    assert_eq!(meta["complete"], "false", "{meta:?}");
    let first_ns: u64 = meta["first_time_ns"].parse().unwrap();
    assert!(
        first_ns.abs_diff(first * 1_000_000_000 / 1050) < 1_000,
        "{meta:?}"
    );
    assert!(
        hit.lines.iter().any(|l| l
            .contains("launch: geometry restarted 1 time(s) (after killed by signal 9")
            && l.contains(&format!("drew from step {first} on"))),
        "{:?}",
        hit.lines
    );
    // The killed process's half-written scene is gone.
    let left = temporaries(&out);
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_killed_topology_is_restarted_resynchronises_and_loses_no_frame() {
    stage_bins();
    let dir = temp_dir("restart-topology");
    let _cleanup = Cleanup::folder(dir.clone());
    let (file, out) = launch_file(&dir, ON_FAILURE, "");
    let calm = run(&file, &out, "topology", &[]);
    assert_eq!(calm.code, Some(0), "{:?}", calm.lines);
    let hit = run(&file, &out, "topology", &[4]);
    assert_eq!(hit.code, Some(0), "{:?}", hit.lines);
    assert_eq!(digest(&hit), digest(&calm));
    let topology = &hit.summary["nodes"]["topology"];
    assert_eq!(
        topology["restarts"].as_array().unwrap().len(),
        1,
        "{topology}"
    );
    assert_eq!(
        topology["summary"]["fragments"],
        calm.summary["nodes"]["topology"]["summary"]["fragments"]
    );
    // The geometry waited for the new topology: every frame is there and the scene is whole.
    let frames = |e: &Ended| e.summary["nodes"]["geometry"]["summary"]["frames"].clone();
    assert_eq!(frames(&hit), frames(&calm));
    assert_eq!(scene_metadata(&out.join("scene.mcap"))["complete"], "true");
}

#[test]
fn a_killed_recorder_is_restarted_and_its_resumed_recording_replays_to_the_same_mesh() {
    stage_bins();
    let dir = temp_dir("restart-recorder");
    let _cleanup = Cleanup::folder(dir.clone());
    let (file, out) = launch_file_with(
        &dir,
        "record = true\n\n[recorder]\nrestart = \"on-failure\"",
        "",
        "",
    );
    let calm = run(&file, &out, "record", &[]);
    assert_eq!(calm.code, Some(0), "{:?}", calm.lines);
    let hit = run(&file, &out, "record", &[4]);
    assert_eq!(hit.code, Some(0), "{:?}", hit.lines);
    assert_eq!(digest(&hit), digest(&calm));
    let recorder = &hit.summary["nodes"]["recorder"];
    assert_eq!(
        recorder["restarts"].as_array().unwrap().len(),
        1,
        "{recorder}"
    );
    let first = recorder["summary"]["first_step"].as_u64().unwrap();
    assert!(first >= 630 && first.is_multiple_of(21), "{first}");
    // The recording says where it starts, and holds the snapshot it starts from.
    let recording = out.join("run.mcap");
    // The killed recorder's unfinished file is gone.
    let left = temporaries(&out);
    assert!(left.is_empty(), "{left:?}");
    let r = launch::recording::Recording::open(&recording).unwrap();
    assert_eq!(r.manifest.first_step, first);
    assert!(r.manifest.complete);
    let (h, unions) = r.unions_snapshot().unwrap();
    assert_eq!((h.step, unions.len()), (first, r.masses().len()));
    assert_eq!(r.step_range.0, first);
    let info = std::process::Command::new(bin("launch"))
        .arg("info")
        .arg(&recording)
        .output()
        .unwrap();
    let info = String::from_utf8(info.stdout).unwrap();
    assert!(
        info.contains(&format!("Resumed:          at step {first}")),
        "{info}"
    );
    // Replayed, it ends with the live run's last mesh: the topology resynchronises from the
    // snapshot, the geometry draws from the recording's start.
    let replayed = dir.join("replayed");
    let (mut child, lines, run) = {
        let mut c = std::process::Command::new(bin("launch"));
        c.arg("replay")
            .arg(&recording)
            .arg("--max-speed")
            .arg("--out")
            .arg(&replayed)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        spawn_command(c)
    };
    let _replay_cleanup = Cleanup::of_run(run);
    let said: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(child.wait().unwrap().success(), "{said:?}");
    let summary = json(&replayed.join("summary.json"));
    assert_eq!(
        summary["nodes"]["geometry"]["summary"]["mesh_digest_last"],
        *digest(&calm),
        "{said:?}"
    );
    assert!(
        said.iter()
            .any(|l| l.contains(&format!("it starts at step {first}"))),
        "{said:?}"
    );
}

#[test]
fn without_a_policy_or_past_max_restarts_a_killed_stage_fails_the_run() {
    stage_bins();
    let dir = temp_dir("restart-spent");
    let _cleanup = Cleanup::folder(dir.clone());
    let (file, out) = launch_file(&dir, "", "");
    let never = run(&file, &out, "geometry", &[3]);
    assert_eq!(never.code, Some(1), "{:?}", never.lines);
    assert_eq!(never.summary["status"], "failed");
    assert!(
        never.summary["failure"]
            .as_str()
            .unwrap()
            .contains("`geometry`"),
        "{}",
        never.summary
    );
    let (file, out) = launch_file(&dir, "", &format!("{ON_FAILURE}\nmax_restarts = 1"));
    let spent = run(&file, &out, "geometry", &[3, 6]);
    assert_eq!(spent.code, Some(1), "{:?}", spent.lines);
    assert_eq!(spent.summary["status"], "failed");
    let geometry = &spent.summary["nodes"]["geometry"];
    assert_eq!(
        geometry["restarts"].as_array().unwrap().len(),
        1,
        "{geometry}"
    );
    assert_eq!(geometry["exit"], "killed by signal 9");
}

/// The temporary files (`.NAME.PID.*`, what a killed writer leaves) in `dir`.
fn temporaries(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}
