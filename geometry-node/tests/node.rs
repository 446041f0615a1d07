//! The geometry-node binary in a run whose physics and topology are played by this test, in
//! process, with common's writers: it behaves like `physics-node --sync-frames 1` (waits for the
//! geometry's acknowledgement on every frame step) plus a topology node that publishes a frame
//! after the split events of a frame step.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use common::payload::*;
use common::run::RunId;
use common::stream::*;
use geometry_node::affectation::Affectation;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use testkit::fixtures::BoxModel;
use testkit::harness::{Cleanup, Stage};

const SPF: u64 = 3;
const LAST: u64 = 10;
const SPLIT_STEP: u64 = 6;
const SPLIT_EVENTS: u64 = 5;
const TIMEOUT: Duration = Duration::from_secs(120);

fn block() -> BoxModel {
    BoxModel::new(3, 2, 2, 0.01)
}

fn positions(step: u64) -> Vec<Position> {
    let b = block();
    b.positions_with(|e, [x, y, z]| {
        let drift = if step > SPLIT_STEP && b.cell(e)[0] >= 1 {
            0.001 * (step - SPLIT_STEP) as f32
        } else {
            0.0
        };
        [x + drift, y, z - 1e-5 * step as f32]
    })
}

fn split_events(step: u64) -> u64 {
    if step >= SPLIT_STEP { SPLIT_EVENTS } else { 0 }
}

fn faces(events: u64) -> Vec<BoundaryFace> {
    if events == 0 {
        block().intact_faces()
    } else {
        block().split_plane_faces(1)
    }
}

/// The geometry node of `run`, killed if the test fails while it runs.
fn spawn(run: &RunId, out: &Path, extra: &[&str]) -> Stage {
    let mut command = Command::new(env!("CARGO_BIN_EXE_geometry-node"));
    command
        .args(["--run-id", run.as_str(), "--out"])
        .arg(out)
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env("RUST_LOG", "info");
    Stage::spawn("geometry-node", command)
}

struct Upstream {
    model: Writer<ModelStream>,
    evolution: Writer<EvolutionStream>,
    topology: Writer<TopologyStream>,
    acks: Reader<FrameAckStream>,
    _streams: (
        Stream<ModelStream>,
        Stream<EvolutionStream>,
        Stream<TopologyStream>,
        Stream<FrameAckStream>,
    ),
}

impl Upstream {
    fn open(node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>, run: &RunId) -> Self {
        let b = block();
        let m = Stream::<ModelStream>::open(node, run).unwrap();
        let e = Stream::<EvolutionStream>::open(node, run).unwrap();
        let t = Stream::<TopologyStream>::open(node, run).unwrap();
        let a = Stream::<FrameAckStream>::open(node, run).unwrap();
        Self {
            model: m.writer(b.mass_count()).unwrap(),
            evolution: e.writer(b.mass_count()).unwrap(),
            topology: t.writer(6 * b.entity_count()).unwrap(),
            acks: a.reader().unwrap(),
            _streams: (m, e, t, a),
        }
    }

    fn publish_model(&self, steps_per_frame: u32) {
        let b = block();
        let header = ModelHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: b.mass_count() as u32,
            entity_count: b.entity_count() as u32,
            union_count: 0,
            time_step: 1.0 / 1050.0,
            steps_per_frame,
            edge_length: b.edge,
            ..Default::default()
        };
        self.model.send_slice(header, &b.model_masses()).unwrap();
        self.model.notify().unwrap();
    }

    fn publish_topology(&self, events: u64) {
        let f = faces(events);
        let header = TopologyHeader {
            contract_version: CONTRACT_VERSION,
            face_count: f.len() as u32,
            split_events: events,
            step: if events > 0 { SPLIT_STEP } else { 0 },
            fragment_count: if events > 0 { 2 } else { 1 },
            flags: 0,
        };
        self.topology.send_slice(header, &f).unwrap();
        self.topology.notify().unwrap();
    }

    fn publish_step(&self, step: u64) -> bool {
        self.publish_step_of(step, LAST)
    }

    /// Publishes step `step` of a run whose last step is `last`; returns whether it is a frame step.
    fn publish_step_of(&self, step: u64, last: u64) -> bool {
        let frame = step.is_multiple_of(SPF) || step == last;
        let mut flags = if frame { FLAG_FRAME } else { 0 };
        if step == last {
            flags |= FLAG_END_OF_RUN;
        }
        let p = positions(step);
        let header = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: p.len() as u32,
            step,
            sim_time: step as f64 / 1050.0,
            split_events: split_events(step),
            flags,
            reserved: 0,
        };
        self.evolution.send_slice(header, &p).unwrap();
        if frame {
            self.evolution.notify().unwrap();
        }
        frame
    }

    /// Acks received within `within`, delivering history to late readers meanwhile.
    fn acks_within(&self, within: Duration, until: impl Fn(&FrameAck) -> bool) -> Vec<FrameAck> {
        let start = Instant::now();
        let mut got = Vec::new();
        while start.elapsed() < within {
            // Late readers get a writer's history only on its next send or update_connections.
            let _ = self.model.update_connections();
            let _ = self.evolution.update_connections();
            let _ = self.topology.update_connections();
            self.acks.wait(Duration::from_millis(20)).unwrap();
            while let Some(a) = self.acks.receive().unwrap() {
                let a = *a.user_header();
                let done = until(&a);
                got.push(a);
                if done {
                    return got;
                }
            }
        }
        got
    }
}

/// Plays one run against a spawned geometry-node (with `--summary <out>/summary.json`); returns
/// its output folder and the acks seen.
fn play(tag: &str, extra: &[&str]) -> (PathBuf, Vec<FrameAck>) {
    let t = TestRun::start(tag);
    let up = &t.up;
    let mut child = t.spawn(extra);
    let mut acks = Vec::new();
    for step in 0..=LAST {
        let frame = up.publish_step(step);
        if step == SPLIT_STEP {
            // The topology after the split comes after the positions: the geometry must hold the
            // frame and wait for it, so it may not acknowledge before.
            let early = up.acks_within(Duration::from_millis(300), |_| false);
            assert!(
                early.iter().all(|a| a.step != step),
                "acknowledged step {step} before its topology: {early:?}"
            );
            acks.extend(early);
            up.publish_topology(SPLIT_EVENTS);
        }
        if !frame {
            continue;
        }
        let got = up.acks_within(TIMEOUT, |a| a.step == step && a.flags == 0);
        if !got.iter().any(|a| a.step == step && a.flags == 0) {
            let _ = child.kill();
            let (_, err) = child.wait_exit(TIMEOUT);
            panic!("no ack for frame step {step}: {got:?}\n{err}");
        }
        acks.extend(got);
    }
    let end = up.acks_within(TIMEOUT, |a| a.flags & FLAG_END_OF_RUN != 0);
    assert!(
        end.iter().any(|a| a.flags & FLAG_END_OF_RUN != 0),
        "{end:?}"
    );
    acks.extend(end);
    let (status, stderr) = child.wait_exit(TIMEOUT);
    assert!(status.success(), "geometry-node failed: {stderr}");
    (t.out.clone(), acks)
}

fn expected_digest(step: u64) -> String {
    Affectation::new()
        .build(&faces(split_events(step)), &positions(step))
        .unwrap()
        .digest()
}

#[test]
fn offline_run_acknowledges_every_frame_and_writes_consistent_outputs() {
    let args = [
        "--glb",
        "--ply",
        "--obj",
        "--png-every",
        "2",
        "--mcap",
        "run.mcap",
    ];
    let (out, acks) = play("geom-a", &args);
    let frame_steps: Vec<u64> = (0..=LAST)
        .filter(|s| s.is_multiple_of(SPF) || *s == LAST)
        .collect();
    let acked: Vec<u64> = acks
        .iter()
        .filter(|a| a.flags == 0)
        .map(|a| a.step)
        .collect();
    assert_eq!(acked, frame_steps);
    assert!(acks.iter().all(|a| a.contract_version == CONTRACT_VERSION));

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"], frame_steps.len());
    assert_eq!(summary["frames_acked"], frame_steps.len());
    assert_eq!(summary["fragments_last"], 2);
    assert_eq!(summary["boundary_faces_last"], faces(SPLIT_EVENTS).len());
    assert_eq!(summary["mesh_digest_last"], expected_digest(LAST));
    assert_eq!(summary["ending"], "end_of_run");
    assert!(summary["frame_build_ms_max"].as_f64().unwrap() >= 0.0);
    let mcap = std::fs::read(out.join("run.mcap")).unwrap();
    assert_eq!(summary["mcap_bytes"], mcap.len());

    for s in &frame_steps {
        for ext in ["glb", "ply", "obj", "mtl"] {
            assert!(
                out.join(format!("frame_{s:06}.{ext}")).is_file(),
                "{s} {ext}"
            );
        }
    }
    // PNG every 2 rendered frames (steps 0, 6) plus the last (10).
    let mut pngs: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    pngs.sort();
    assert_eq!(
        pngs,
        ["frame_000000.png", "frame_000006.png", "frame_000010.png"]
    );
    // No temporary file is left behind.
    assert!(
        std::fs::read_dir(&out)
            .unwrap()
            .flatten()
            .all(|e| !e.file_name().to_string_lossy().ends_with(".tmp"))
    );
    // The frame of step 9 used the split topology (held since step 6, not re-sent).
    let glb = std::fs::read(out.join("frame_000009.glb")).unwrap();
    let gltf = gltf::Gltf::from_slice(&glb).unwrap();
    assert_eq!(gltf.meshes().count(), 2);

    // MCAP: one scene and one statistics message per rendered frame, log time = simulated time.
    let mut scene_times = Vec::new();
    for m in mcap::MessageStream::new(&mcap).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == geometry_node::scene::SCENE_TOPIC {
            scene_times.push(m.log_time);
        } else {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let step = v["step"].as_u64().unwrap();
            assert_eq!(v["mesh_digest"], expected_digest(step), "step {step}");
        }
    }
    let expected: Vec<u64> = frame_steps
        .iter()
        .map(|&s| geometry_node::scene::sim_time_ns(s as f64 / 1050.0))
        .collect();
    assert_eq!(scene_times, expected);

    // An identical run gives identical bytes.
    let (again, _) = play("geom-b", &args);
    assert_eq!(std::fs::read(again.join("run.mcap")).unwrap(), mcap);
    for s in &frame_steps {
        for ext in ["glb", "ply", "obj"] {
            let name = format!("frame_{s:06}.{ext}");
            assert_eq!(
                std::fs::read(out.join(&name)).unwrap(),
                std::fs::read(again.join(&name)).unwrap(),
                "{name}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&again);
}

#[test]
fn every_must_be_a_multiple_of_the_frame_period() {
    let run = RunId::unique("geom-every");
    let _cleanup = Cleanup::of_run(run.clone());
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("geometry-node-runs")
        .join(run.as_str());
    let node = run.node("physics").unwrap();
    let up = Upstream::open(&node, &run);
    up.publish_model(SPF as u32);
    let mut child = spawn(&run, &out, &["--every", "4"]);
    // Keep delivering the model's history until the node has read it and exited.
    let start = Instant::now();
    let mut acks = Vec::new();
    while child.try_wait().unwrap().is_none() && start.elapsed() < TIMEOUT {
        acks.extend(up.acks_within(Duration::from_millis(20), |_| false));
    }
    acks.extend(up.acks_within(Duration::from_millis(100), |_| false));
    let (status, stderr) = child.wait_exit(TIMEOUT);
    assert!(!status.success());
    assert!(
        stderr.contains("--every 4") && stderr.contains("3 steps"),
        "{stderr}"
    );
    // It said goodbye, so a physics with --sync-frames is not left waiting.
    assert!(acks.iter().any(|a| a.flags & FLAG_END_OF_RUN != 0));
    drop(up);
    drop(node);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sigterm_finalizes_the_recording_and_the_summary() {
    let t = TestRun::start("geom-term");
    let (up, out) = (&t.up, &t.out);
    let mut child = t.spawn(&["--mcap", "run.mcap", "--png-every", "0"]);
    up.publish_step(0);
    let got = up.acks_within(TIMEOUT, |a| a.step == 0 && a.flags == 0);
    assert!(got.iter().any(|a| a.step == 0), "{got:?}");
    // The node now waits for the next frame step; the physics is "slow". Stop it.
    child.terminate();
    let start = Instant::now();
    let mut acks = Vec::new();
    while child.try_wait().unwrap().is_none() && start.elapsed() < TIMEOUT {
        acks.extend(up.acks_within(Duration::from_millis(20), |_| false));
    }
    let (status, stderr) = child.wait_exit(TIMEOUT);
    assert!(status.success(), "{stderr}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&t.summary).unwrap()).unwrap();
    assert_eq!(s["ending"], "stopped");
    assert_eq!(s["frames"], 1);
    // The recording was finalized: it has its summary section and the one frame.
    let mcap = std::fs::read(out.join("run.mcap")).unwrap();
    assert_eq!(s["mcap_bytes"], mcap.len());
    let summary = mcap::Summary::read(&mcap).unwrap().expect("finalized MCAP");
    assert_eq!(summary.stats.unwrap().message_count, 2);
    // The last (only) frame got its picture even with --png-every 0.
    assert!(out.join("frame_000000.png").is_file());
    let _ = std::fs::remove_dir_all(out);
}

/// A run's upstream (model and initial topology published) and the node's paths. Fields drop in
/// order: the ports before the leftovers are removed.
struct TestRun {
    up: Upstream,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    out: PathBuf,
    summary: PathBuf,
    run: RunId,
    _cleanup: Cleanup,
}

impl TestRun {
    fn start(tag: &str) -> Self {
        let run = RunId::unique(tag);
        let cleanup = Cleanup::of_run(run.clone());
        let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join("geometry-node-runs")
            .join(run.as_str());
        let _ = std::fs::remove_dir_all(&out);
        let node = run.node("physics").unwrap();
        let up = Upstream::open(&node, &run);
        up.publish_model(SPF as u32);
        up.publish_topology(0);
        Self {
            up,
            _node: node,
            summary: out.join("summary.json"),
            out,
            run,
            _cleanup: cleanup,
        }
    }

    /// The geometry node with `extra` and its summary.
    fn spawn(&self, extra: &[&str]) -> Stage {
        let summary = self.summary.to_string_lossy().into_owned();
        let mut args = extra.to_vec();
        args.extend(["--summary", &summary]);
        spawn(&self.run, &self.out, &args)
    }
}

/// Frame periods of a run whose last step is `last` (frame steps `k · SPF` up to it).
fn frame_periods(last: u64) -> u64 {
    last / SPF + 1
}

/// The live summary's sampling figures: every frame period got a frame or was skipped, the last
/// sample may add one; returns the frames built.
fn check_live_sampling(s: &serde_json::Value, last: u64) -> u64 {
    let built = s["frames_built"].as_u64().unwrap();
    let skipped = s["frame_steps_skipped"].as_u64().unwrap();
    let periods = frame_periods(last);
    assert!(
        built + skipped == periods || built + skipped == periods + 1,
        "built {built} + skipped {skipped} vs {periods} frame periods: {s}"
    );
    assert_eq!(s["frames"], built, "every frame built is written: {s}");
    built
}

#[test]
fn live_mode_takes_the_latest_frame_and_never_acknowledges() {
    let live = TestRun::start("geom-live");
    let (up, summary, out) = (&live.up, &live.summary, &live.out);
    let mut child = live.spawn(&["--live"]);
    let mut acks = Vec::new();
    for step in 0..=LAST {
        up.publish_step(step);
        if step == SPLIT_STEP {
            up.publish_topology(SPLIT_EVENTS);
        }
        // Nobody waits: the physics just goes on (slowly enough that the node sees a few steps).
        acks.extend(up.acks_within(Duration::from_millis(40), |_| false));
    }
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() && start.elapsed() < TIMEOUT {
        acks.extend(up.acks_within(Duration::from_millis(20), |_| false));
    }
    let (status, stderr) = child.wait_exit(TIMEOUT);
    assert!(status.success(), "{stderr}");
    assert!(acks.is_empty(), "live mode acknowledged: {acks:?}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(summary).unwrap()).unwrap();
    assert_eq!(s["ending"], "end_of_run");
    assert_eq!(s["step_last"], LAST);
    // A physics slower than the clock (a step every 40 ms, the node polls every 20 ms): the node
    // sees about every step, and builds a frame for one step per frame period only (and the
    // last one), never one per step.
    let built = check_live_sampling(&s, LAST);
    assert!(
        (2..=frame_periods(LAST) + 1).contains(&built),
        "{built} frames for {} frame periods: {s}",
        frame_periods(LAST)
    );
    assert_eq!(s["mesh_digest_last"], expected_digest(LAST));
    assert!(out.join(format!("frame_{LAST:06}.png")).is_file());
    let _ = std::fs::remove_dir_all(out);
    drop(live);
}

#[test]
fn live_frames_follow_the_wall_clock_when_the_physics_is_ahead_of_it() {
    const STEPS: u64 = 900;
    let live = TestRun::start("geom-live-fast");
    let (run, up, summary, out) = (&live.run, &live.up, &live.summary, &live.out);
    let mut child = live.spawn(&["--live"]);
    // The node is ready once it has read the model (it then polls at 50 Hz): deliver the
    // history for a while first.
    let ready = Instant::now();
    while run.alive_nodes().unwrap().iter().all(|n| n != "geometry") {
        assert!(ready.elapsed() < TIMEOUT, "geometry node never ready");
        let _ = up.model.update_connections();
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut acks = up.acks_within(Duration::from_millis(500), |_| false);
    // 300 frame periods in about 0.9 s: ten times more than 50 Hz of wall time can show.
    let started = Instant::now();
    for step in 0..=STEPS {
        up.publish_step_of(step, STEPS);
        if step == SPLIT_STEP {
            up.publish_topology(SPLIT_EVENTS);
        }
        let _ = up.topology.update_connections();
        std::thread::sleep(Duration::from_millis(1));
    }
    let wall = started.elapsed().as_secs_f64();
    while child.try_wait().unwrap().is_none() && started.elapsed() < TIMEOUT {
        acks.extend(up.acks_within(Duration::from_millis(20), |_| false));
    }
    assert!(acks.is_empty(), "live mode acknowledged: {acks:?}");
    let (status, stderr) = child.wait_exit(TIMEOUT);
    assert!(status.success(), "{stderr}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(summary).unwrap()).unwrap();
    assert_eq!(s["ending"], "end_of_run");
    let built = check_live_sampling(&s, STEPS);
    // At most one frame per 20 ms of wall time (plus the first and the last), so most frame
    // periods are skipped.
    let bound = (wall / 0.020).ceil() as u64 + 2;
    assert!(
        built <= bound,
        "{built} frames in {wall:.2} s: more than 50 Hz ({bound}): {s}"
    );
    assert!(built >= 5, "the node polled while the steps came: {s}");
    assert!(
        s["frame_steps_skipped"].as_u64().unwrap() >= frame_periods(STEPS) / 2,
        "{s}"
    );
    assert_eq!(s["step_last"], STEPS);
    let _ = std::fs::remove_dir_all(out);
    drop(live);
}

#[test]
fn bad_command_lines_fail_with_a_clear_message() {
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_geometry-node"))
            .args(args)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        (o.status, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (status, err) = run(&["--run-id", "no spaces allowed"]);
    assert!(!status.success());
    assert!(
        err.contains("--run-id") && err.contains("[A-Za-z0-9_-]"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let (status, err) = run(&["--view", "wireframe"]);
    assert!(!status.success());
    assert!(
        err.contains("wireframe") && err.contains("geometry"),
        "{err}"
    );
    // Refused at once, not once the model arrives (no run exists here: it would wait).
    let (status, err) = run(&["--every", "0", "--run-id", "every-zero"]);
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("--every") && err.contains("1.."), "{err}");
    // The surface check is of the geometry view; refused at once with another.
    let (status, err) = run(&["--check", "--view", "topology", "--run-id", "check-view"]);
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains("--check") && err.contains("--view geometry"),
        "{err}"
    );
}
