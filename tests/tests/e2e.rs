//! End to end with the real stage binaries: `launch run`/`record`/`replay` on small launch files
//! (scenarios/small.toml, 105 steps), swapped geometry and topology stages, and the topology oracle
//! against the G-map node on the same recorded run.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use common::RunId;
use common::payload::face_kind;
use common::stream::{SplitStream, Stream};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use testkit::harness::*;
use testkit::script::*;

const STEPS: u64 = 105;

fn launch_file(
    dir: &Path,
    name: &str,
    topology: &str,
    geometry: &str,
    geometry_args: &str,
) -> PathBuf {
    let text = format!(
        "# end-to-end test run\n[run]\nscenario = {:?}\nsteps = {STEPS}\nrecord = true\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"{topology}\"\n\n[geometry]\nbin = \"{geometry}\"\nargs = [{geometry_args}]\n",
        scenarios()
            .join("small.toml")
            .canonicalize()
            .unwrap()
            .display()
            .to_string()
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const GEOMETRY_ARGS: &str = "\"--glb\", \"--png-every\", \"3\", \"--mcap\", \"scene.mcap\"";

fn launch(args: &[&str]) -> Output {
    let out = Command::new(bin("launch")).args(args).output().unwrap();
    if !out.status.success() {
        panic!(
            "launch {args:?} failed ({}):\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

fn files_with(dir: &Path, ext: &str) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == ext)
        })
        .count()
}

fn digest(summary: &serde_json::Value) -> String {
    summary["nodes"]["geometry"]["summary"]["mesh_digest_last"]
        .as_str()
        .expect("a mesh digest")
        .to_owned()
}

#[test]
fn record_run_then_replay_reproduces_the_meshes() {
    stage_bins();
    let dir = temp_dir("e2e-replay");
    let l = launch_file(
        &dir,
        "l.toml",
        "topology-node",
        "geometry-node",
        GEOMETRY_ARGS,
    );
    let live = dir.join("live");
    launch(&["run", l.to_str().unwrap(), "--out", live.to_str().unwrap()]);
    let s = json(&live.join("summary.json"));
    assert_eq!(s["status"], "ok", "{s:#}");
    assert_eq!(s["recorded"], true);
    assert!(live.join("run.mcap").is_file() && live.join("scene.mcap").is_file());
    assert!(files_with(&live, "glb") >= 1 && files_with(&live, "png") >= 1);
    assert_eq!(s["nodes"]["physics"]["summary"]["steps"], STEPS);
    assert_eq!(s["nodes"]["recorder"]["summary"]["complete"], true);
    assert_eq!(s["nodes"]["recorder"]["summary"]["frames"], STEPS / 21 + 1);
    // Offline, the stages after the physics run at the lowest priority; in a replay at the
    // launcher's, since they set its pace.
    for (stage, nice) in [
        ("physics", 0),
        ("recorder", launch::file::OFFLINE_NICE),
        ("topology", launch::file::OFFLINE_NICE),
        ("geometry", launch::file::OFFLINE_NICE),
    ] {
        assert_eq!(s["nodes"][stage]["nice"], nice, "{stage}");
    }
    // The physics keeps one state per union, so every frame is stored in per-union form; the
    // replay below gives back every mass's position bit for bit (`positions_digest`).
    assert_eq!(
        s["nodes"]["recorder"]["summary"]["evolution_per_union"],
        STEPS / 21 + 1
    );
    let live_digest = digest(&s);

    // `launch info` names the scenario and counts.
    let info = String::from_utf8(launch(&["info", live.join("run.mcap").to_str().unwrap()]).stdout)
        .unwrap();
    assert!(
        info.contains("small.toml") && info.contains("Complete:         yes"),
        "{info}"
    );
    // One file holds the run and its scene: the geometry's Foxglove channel was merged in.
    let scene_line = info
        .lines()
        .find(|l| l.contains("/fracture/scene"))
        .unwrap_or_else(|| panic!("no scene channel in run.mcap: {info}"));
    assert!(scene_line.contains("foxglove.SceneUpdate"), "{scene_line}");
    assert!(!scene_line.contains("Count:       0 "), "{scene_line}");

    // Replay with the stored launch file, and with --with: the same meshes bit for bit.
    let replayed = dir.join("replayed");
    launch(&[
        "replay",
        live.join("run.mcap").to_str().unwrap(),
        "--max-speed",
        "--out",
        replayed.to_str().unwrap(),
    ]);
    let r = json(&replayed.join("summary.json"));
    assert_eq!(r["status"], "ok", "{r:#}");
    assert_eq!(digest(&r), live_digest);
    assert_eq!(r["nodes"]["replay"]["summary"]["steps"], STEPS);
    for stage in ["replay", "topology", "geometry"] {
        assert_eq!(r["nodes"][stage]["nice"], 0, "{stage}");
    }
    assert_eq!(
        r["nodes"]["replay"]["summary"]["positions_digest"],
        s["nodes"]["physics"]["summary"]["positions_digest"]
    );
    assert!(replayed.join("replay-launch.toml").is_file());
    let with = dir.join("with");
    launch(&[
        "replay",
        live.join("run.mcap").to_str().unwrap(),
        "--with",
        l.to_str().unwrap(),
        "--rate",
        "20",
        "--out",
        with.to_str().unwrap(),
    ]);
    assert_eq!(digest(&json(&with.join("summary.json"))), live_digest);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn swapped_stages_run_by_changing_one_line() {
    stage_bins();
    let dir = temp_dir("e2e-swap");
    // Reference: the G-map topology and the mesh geometry.
    let reference = dir.join("reference");
    let l = launch_file(
        &dir,
        "ref.toml",
        "topology-node",
        "geometry-node",
        GEOMETRY_ARGS,
    );
    launch(&[
        "run",
        l.to_str().unwrap(),
        "--out",
        reference.to_str().unwrap(),
    ]);
    let reference = json(&reference.join("summary.json"));
    // The topology oracle in place of the G-map: identical frames, so identical meshes.
    let oracle = dir.join("oracle");
    let l = launch_file(
        &dir,
        "oracle.toml",
        "topology-oracle",
        "geometry-node",
        GEOMETRY_ARGS,
    );
    launch(&[
        "run",
        l.to_str().unwrap(),
        "--out",
        oracle.to_str().unwrap(),
    ]);
    let o = json(&oracle.join("summary.json"));
    assert_eq!(o["status"], "ok");
    assert!(
        o["nodes"]["topology"]["bin"]
            .as_str()
            .unwrap()
            .ends_with("topology-oracle")
    );
    assert_eq!(digest(&o), digest(&reference));
    for k in [
        "boundary_faces",
        "fragments",
        "split_events_applied",
        "faces_unsewn",
    ] {
        let (a, b) = (
            &o["nodes"]["topology"]["summary"][k],
            &reference["nodes"]["topology"]["summary"][k],
        );
        assert!(a.is_u64() && a == b, "topology {k}: oracle {a}, G-map {b}");
    }
    // The CSV geometry in place of the mesh geometry.
    let csv = dir.join("csv");
    let l = launch_file(&dir, "csv.toml", "topology-node", "geometry-csv", "");
    launch(&["run", l.to_str().unwrap(), "--out", csv.to_str().unwrap()]);
    let c = json(&csv.join("summary.json"));
    assert_eq!(c["status"], "ok", "{c:#}");
    let g = &c["nodes"]["geometry"]["summary"];
    assert_eq!(g["frames"], STEPS / 21 + 1);
    let rg = &reference["nodes"]["geometry"]["summary"];
    assert_eq!(g["fragments_last"], rg["fragments_last"]);
    assert_eq!(g["boundary_faces_last"], rg["boundary_faces_last"]);
    let text = std::fs::read_to_string(csv.join("fragments.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "step,sim_time,fragments,boundary_faces,crack_faces,largest_fragment_faces"
    );
    assert_eq!(lines.len() as u64, STEPS / 21 + 2);
    assert!(lines[1].starts_with("0,0,1,"), "{}", lines[1]);
    assert!(lines.last().unwrap().starts_with(&format!("{STEPS},")));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Replays `recording` through `topology` with the test as the frame consumer; returns every
/// topology frame matched to a frame step.
fn topology_frames(
    recording: &Path,
    topology: &str,
) -> Vec<(
    common::payload::TopologyHeader,
    Vec<common::payload::BoundaryFace>,
)> {
    let run = RunId::unique("topo");
    let consumer = Consumer::new(&run, "consumer", true);
    let mut topo = Command::new(bin(topology))
        .args(["--run-id", run.as_str()])
        .spawn()
        .unwrap();
    wait_alive(&run, "topology");
    // The topology node holds its split reader before anything is published (no resync).
    let node = run.node("probe").unwrap();
    let splits = Stream::<SplitStream>::open(&node, &run).unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while splits.reader_count() < 2 {
        assert!(std::time::Instant::now() < deadline);
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let mut replay = Command::new(bin("launch"))
        .args([
            "replay-node",
            "--run-id",
            run.as_str(),
            "--sync-frames",
            "1",
            "--max-speed",
            "--recording",
        ])
        .arg(recording)
        .spawn()
        .unwrap();
    let seen = consumer.consume();
    assert!(replay.wait().unwrap().success());
    assert!(topo.wait().unwrap().success());
    drop(splits);
    drop(node);
    common::run::remove_leftovers(&run);
    seen.topology
}

#[test]
fn the_oracle_and_the_gmap_publish_identical_topology_frames() {
    stage_bins();
    let dir = temp_dir("e2e-oracle");
    // Record a real physics run, the recorder being its only frame consumer.
    let run = RunId::unique("phys");
    let recording = dir.join("run.mcap");
    let mut rec = Command::new(bin("launch"))
        .args(["record-node", "--run-id", run.as_str(), "--out"])
        .arg(&recording)
        .spawn()
        .unwrap();
    wait_alive(&run, "recorder");
    let physics = Command::new(bin("physics-node"))
        .arg("--scenario")
        .arg(scenarios().join("small.toml"))
        .args([
            "--run-id",
            run.as_str(),
            "--steps",
            "210",
            "--sync-frames",
            "1",
        ])
        .output()
        .unwrap();
    assert!(
        physics.status.success(),
        "{}",
        String::from_utf8_lossy(&physics.stderr)
    );
    assert!(rec.wait().unwrap().success());
    common::run::remove_leftovers(&run);

    let gmap = topology_frames(&recording, "topology-node");
    let oracle = topology_frames(&recording, "topology-oracle");
    assert_eq!(gmap.len(), 11);
    assert_eq!(gmap.len(), oracle.len());
    for (i, (a, b)) in gmap.iter().zip(&oracle).enumerate() {
        assert_eq!(a.0, b.0, "frame {i}: headers differ");
        assert!(
            a.1 == b.1,
            "frame {i} (split events {}): faces differ",
            a.0.split_events
        );
    }
    let (last, faces) = gmap.last().unwrap();
    assert!(last.fragment_count > 1, "the run must fracture");
    assert!(faces.iter().any(|f| f.kind == face_kind::CRACK));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_launch_files_load() {
    let dir = repository().join("launch");
    for f in [
        "quickstart.toml",
        "crack-a.toml",
        "crack-b.toml",
        "tear.toml",
    ] {
        let file = launch::file::LaunchFile::load(&dir.join(f)).unwrap();
        assert_eq!(file.run.mode, launch::file::Mode::Offline, "{f}");
    }
    let q = launch::file::LaunchFile::load(&dir.join("quickstart.toml")).unwrap();
    assert!(q.run.record, "the quick start leaves a recording");
}

fn shm_entries(prefix: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn run_trio_sh_runs_the_three_binaries_and_cleans_up() {
    stage_bins();
    let dir = temp_dir("e2e-trio");
    let script = repository().join("launch/run-trio.sh");
    let launch = bin("launch");
    let bins = launch.parent().unwrap();
    let before = shm_entries("frac_trio-");
    let out = Command::new("bash")
        .arg(&script)
        .arg(scenarios().join("small.toml"))
        .arg(dir.join("out"))
        .env("BIN", bins)
        .env("STEPS", "42")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g = json(&dir.join("out/geometry.summary.json"));
    assert_eq!(g["frames"], 3);
    assert_eq!(json(&dir.join("out/physics.summary.json"))["steps"], 42);
    assert!(files_with(&dir.join("out"), "glb") >= 1 && files_with(&dir.join("out"), "png") >= 1);
    assert_eq!(
        shm_entries("frac_trio-"),
        before,
        "run-trio.sh left shared memory behind"
    );
    // A node that fails makes the script fail (and still clean up).
    let out = Command::new("bash")
        .arg(&script)
        .arg(dir.join("no-such-scenario.toml"))
        .arg(dir.join("bad"))
        .env("BIN", bins)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no such scenario"));
    std::fs::write(dir.join("broken.toml"), "[model]\nsize = [\n").unwrap();
    let out = Command::new("bash")
        .arg(&script)
        .arg(dir.join("broken.toml"))
        .arg(dir.join("broken"))
        .env("BIN", bins)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("physics failed"), "{err}");
    assert_eq!(
        shm_entries("frac_trio-"),
        before,
        "run-trio.sh left shared memory behind"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
