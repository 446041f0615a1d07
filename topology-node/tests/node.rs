//! The `topology-node` binary against an in-process stand-in for the physics: a thread that
//! publishes a model, split batches and unions snapshots with `common`'s writers, while the test
//! reads the topology frames the binary publishes and compares them with the library's own result.

use common::ids::UnionId;
use common::payload::{
    BoundaryFace, CONTRACT_VERSION, FLAG_END_OF_RUN, FLAG_FRAME, SplitBatchHeader, SplitEvent,
    TopologyHeader, UnionsHeader,
};
use common::run::RunId;
use common::stream::{
    ModelStream, Reader, SPLIT_BATCH_CAPACITY, SplitStream, Stream, TopologyStream, UnionsStream,
};
use iceoryx2::prelude::{Node, ipc};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use testkit::fixtures::{Model, UnionTracker, box_model};
use testkit::harness::{Cleanup, Stage};
use topology_node::Topology;

/// A guard against a hung test, not a speed bound.
const PATIENCE: Duration = Duration::from_secs(60);

enum Cmd {
    Batch {
        events: Vec<SplitEvent>,
        first: u64,
        step: u64,
        flags: u32,
    },
    Unions {
        unions: Vec<UnionId>,
        split_events: u64,
        step: u64,
    },
}

/// The physics side on its own thread (iceoryx2 ports are not `Send`).
struct Physics {
    tx: Option<Sender<Cmd>>,
    thread: Option<JoinHandle<Result<(), String>>>,
}

impl Physics {
    fn start(run: &RunId, model: &Model) -> Self {
        let (tx, rx) = channel();
        let (ready_tx, ready_rx) = channel();
        let (run, model) = (run.clone(), model.clone());
        let thread = std::thread::spawn(move || physics_thread(&run, &model, &rx, &ready_tx));
        ready_rx
            .recv_timeout(PATIENCE)
            .expect("the physics thread publishes the model");
        Self {
            tx: Some(tx),
            thread: Some(thread),
        }
    }

    fn batch(&self, events: &[SplitEvent], first: u64, step: u64, flags: u32) {
        self.send(Cmd::Batch {
            events: events.to_vec(),
            first,
            step,
            flags,
        });
    }

    fn unions(&self, tracker: &UnionTracker, step: u64) {
        self.send(Cmd::Unions {
            unions: tracker.unions().to_vec(),
            split_events: tracker.split_events(),
            step,
        });
    }

    fn send(&self, cmd: Cmd) {
        self.tx
            .as_ref()
            .expect("running")
            .send(cmd)
            .expect("physics thread alive");
    }

    fn finish(mut self) {
        drop(self.tx.take());
        let result = self.thread.take().expect("once").join().expect("no panic");
        result.expect("physics thread");
    }
}

fn physics_thread(
    run: &RunId,
    model: &Model,
    rx: &Receiver<Cmd>,
    ready: &Sender<()>,
) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let node = run.node("physics").map_err(|x| e(&x))?;
    let models = Stream::<ModelStream>::open(&node, run).map_err(|x| e(&x))?;
    let splits = Stream::<SplitStream>::open(&node, run).map_err(|x| e(&x))?;
    let unions = Stream::<UnionsStream>::open(&node, run).map_err(|x| e(&x))?;
    let model_writer = models.writer(model.masses.len()).map_err(|x| e(&x))?;
    let split_writer = splits.writer(SPLIT_BATCH_CAPACITY).map_err(|x| e(&x))?;
    let unions_writer = unions.writer(model.masses.len()).map_err(|x| e(&x))?;
    model_writer
        .send_slice(model.header, &model.masses)
        .map_err(|x| e(&x))?;
    model_writer.notify().map_err(|x| e(&x))?;
    let _ = ready.send(());
    loop {
        match rx.recv_timeout(Duration::from_millis(10)) {
            Ok(Cmd::Batch {
                events,
                first,
                step,
                flags,
            }) => {
                let header = SplitBatchHeader {
                    contract_version: CONTRACT_VERSION,
                    event_count: events.len() as u32,
                    first_sequence: first,
                    step,
                    flags,
                    reserved: 0,
                };
                split_writer
                    .send_slice(header, &events)
                    .map_err(|x| e(&x))?;
                split_writer.notify().map_err(|x| e(&x))?;
            }
            Ok(Cmd::Unions {
                unions,
                split_events,
                step,
            }) => {
                let header = UnionsHeader {
                    contract_version: CONTRACT_VERSION,
                    mass_count: unions.len() as u32,
                    step,
                    split_events,
                    ..Default::default()
                };
                unions_writer
                    .send_slice(header, &unions)
                    .map_err(|x| e(&x))?;
                unions_writer.notify().map_err(|x| e(&x))?;
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
        // Late readers get the history only from here.
        model_writer.update_connections().map_err(|x| e(&x))?;
        split_writer.update_connections().map_err(|x| e(&x))?;
        unions_writer.update_connections().map_err(|x| e(&x))?;
    }
}

/// The topology node of `run`, killed if the test fails while it runs.
fn spawn_node(run: &RunId, summary: &PathBuf) -> Stage {
    let mut command = Command::new(env!("CARGO_BIN_EXE_topology-node"));
    command
        .args(["--run-id", run.as_str(), "--summary"])
        .arg(summary)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stderr(Stdio::piped());
    Stage::spawn("topology-node", command)
}

/// The newest frame that satisfies `pred`.
fn wait_frame(
    reader: &Reader<TopologyStream>,
    child: &mut Stage,
    pred: impl Fn(&TopologyHeader) -> bool,
) -> (TopologyHeader, Vec<BoundaryFace>) {
    let start = Instant::now();
    let mut last = None;
    loop {
        if let Some(s) = reader.latest().expect("receive") {
            let h = *s.user_header();
            if pred(&h) {
                return (h, s.payload().to_vec());
            }
            last = Some(h);
        }
        if let Some(status) = child.try_wait().expect("try_wait") {
            let (_, err) = child.wait_exit(PATIENCE);
            panic!("topology-node exited ({status}) before the frame; last {last:?}\n{err}");
        }
        assert!(
            start.elapsed() < PATIENCE,
            "no matching frame; last {last:?}"
        );
        let _ = reader.wait(Duration::from_millis(20));
    }
}

fn expected(model: &Model, events: &[SplitEvent]) -> Topology {
    let mut topo = Topology::from_model(&model.header, &model.masses).expect("model");
    for ev in events {
        topo.apply(ev).expect("event");
    }
    topo.refresh();
    topo
}

fn check_frame(h: &TopologyHeader, faces: &[BoundaryFace], topo: &Topology) {
    let want: Vec<BoundaryFace> = topo.boundary_faces().collect();
    assert_eq!(h.contract_version, CONTRACT_VERSION);
    assert_eq!(h.split_events, topo.split_events());
    assert_eq!(h.face_count as usize, want.len());
    assert_eq!(h.fragment_count as usize, topo.fragment_count());
    assert!(faces == want, "faces differ from the library's");
}

fn read_summary(path: &PathBuf) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("summary written")).expect("json")
}

/// Events of `steps` physics steps: at each, a few unions split in two.
fn make_events(tracker: &mut UnionTracker, steps: std::ops::Range<u64>) -> Vec<Vec<SplitEvent>> {
    let mut out = Vec::new();
    for step in steps {
        let us = tracker.splittable();
        let mut batch = Vec::new();
        for (n, &u) in us.iter().enumerate() {
            if (n as u64 + step).is_multiple_of(5)
                && let Some(ev) = tracker.split(u, step, |i| (i % 2) as u32)
            {
                batch.push(ev);
            }
        }
        out.push(batch);
    }
    out
}

/// The test's own view of the topology stream (node, stream and reader kept alive together).
struct Observer {
    reader: Reader<TopologyStream>,
    _stream: Stream<TopologyStream>,
    _node: Node<ipc::Service>,
}

fn observer(run: &RunId) -> Observer {
    let node = run.node("observer").expect("node");
    let stream = Stream::<TopologyStream>::open(&node, run).expect("topology stream");
    let reader = stream.reader().expect("reader");
    Observer {
        reader,
        _stream: stream,
        _node: node,
    }
}

#[test]
fn follows_the_split_stream_and_ends_with_it() {
    let run = RunId::unique("topo-follow");
    let _guard = Cleanup::of_run(run.clone());
    let summary = std::env::temp_dir().join(format!("{run}.summary.json"));
    let model = box_model(3, 2, 2);
    let physics = Physics::start(&run, &model);
    let observer = observer(&run);
    let reader = &observer.reader;
    let mut child = spawn_node(&run, &summary);

    let (h, faces) = wait_frame(reader, &mut child, |h| h.split_events == 0);
    check_frame(&h, &faces, &expected(&model, &[]));
    assert_eq!((h.face_count, h.fragment_count, h.flags), (32, 1, 0));

    let mut tracker = UnionTracker::new(&model.masses);
    // Seven steps of events; only the last is a frame step (its batch flagged FLAG_FRAME), so the
    // node publishes one frame for all of them, not one per batch.
    let batches = make_events(&mut tracker, 1..8);
    let mut all = Vec::new();
    for (i, batch) in batches.iter().enumerate() {
        let flags = if i + 1 == batches.len() {
            FLAG_FRAME
        } else {
            0
        };
        physics.batch(batch, all.len() as u64, i as u64 + 1, flags);
        all.extend_from_slice(batch);
        physics.unions(&tracker, i as u64 + 1);
    }
    let total = all.len() as u64;
    assert!(total > 10, "the test splits enough: {total}");
    let topo = expected(&model, &all);
    let (h, faces) = wait_frame(reader, &mut child, |h| h.split_events == total);
    check_frame(&h, &faces, &topo);
    assert_eq!(h.step, all.last().map(|e| e.step).unwrap_or(0));

    physics.batch(&[], total, 8, FLAG_END_OF_RUN);
    let (h, faces) = wait_frame(reader, &mut child, |h| h.flags & FLAG_END_OF_RUN != 0);
    check_frame(&h, &faces, &topo);
    let (status, err) = child.wait_exit(PATIENCE);
    assert!(status.success(), "{status}\n{err}");
    let s = read_summary(&summary);
    assert_eq!(s["ending"], "end_of_run");
    assert_eq!(s["split_events_applied"], total);
    assert_eq!(s["events_applied_incrementally"], total);
    assert_eq!(s["faces_unsewn"], topo.faces_unsewn());
    assert_eq!(s["boundary_faces"], topo.boundary_face_count());
    assert_eq!(s["fragments"], topo.fragment_count());
    assert_eq!(s["darts"], 12 * 48);
    assert_eq!(s["resyncs"], 0);
    // The initial frame, the frame step's, and the end's.
    assert_eq!(s["frames"], 3);
    // Each one's figures, and where the crack faces are: the node's map agrees with a map of
    // the expected topology.
    let timeline = s["timeline"].as_array().expect("timeline");
    assert_eq!(timeline.len(), 3, "{timeline:?}");
    assert_eq!(timeline[0]["crack_faces"], 0);
    assert_eq!(timeline[0]["extent_m"], serde_json::Value::Null);
    assert_eq!(timeline[2]["crack_faces"], topo.faces_unsewn());
    assert_eq!(timeline[2]["fragments"], topo.fragment_count());
    assert_eq!(timeline[2]["step"], h.step);
    let mut map = topology_node::cracks::CrackMap::new(&model.header, &model.masses);
    map.update(&topo);
    assert_eq!(s["cracks"], map.to_json());
    assert_eq!(s["cracks"]["faces"], topo.faces_unsewn());
    assert!(s["bytes_per_dart"].as_f64().expect("number") > 16.0);
    assert!(s["max_apply_micros"].is_u64());
    physics.finish();
    drop(observer);
    let _ = std::fs::remove_file(&summary);
}

#[test]
fn a_late_start_resynchronises_from_the_unions_snapshot() {
    let run = RunId::unique("topo-late");
    let _guard = Cleanup::of_run(run.clone());
    let summary = std::env::temp_dir().join(format!("{run}.summary.json"));
    let model = box_model(4, 3, 2);
    let physics = Physics::start(&run, &model);
    let observer = observer(&run);
    let reader = &observer.reader;

    // 40 one-event batches before the node exists: more than the stream's history of 32.
    let mut tracker = UnionTracker::new(&model.masses);
    let mut all = Vec::new();
    for step in 1..=40u64 {
        let us = tracker.splittable();
        let u = us[(step as usize * 7) % us.len()];
        let ev = tracker.split(u, step, |i| (i % 2) as u32).expect("splits");
        let flags = if step == 40 { FLAG_FRAME } else { 0 };
        physics.batch(&[ev], all.len() as u64, step, flags);
        all.push(ev);
    }
    physics.unions(&tracker, 40);
    let mut child = spawn_node(&run, &summary);
    let (h, faces) = wait_frame(reader, &mut child, |h| h.split_events == 40);
    check_frame(&h, &faces, &expected(&model, &all));
    assert_eq!(h.step, 40);

    // Then live events, and the end.
    let more = make_events(&mut tracker, 41..43).concat();
    assert!(!more.is_empty());
    physics.batch(&more, 40, 42, FLAG_FRAME);
    all.extend_from_slice(&more);
    let total = all.len() as u64;
    physics.unions(&tracker, 42);
    physics.batch(&[], total, 43, FLAG_END_OF_RUN);
    let topo = expected(&model, &all);
    let (h, faces) = wait_frame(reader, &mut child, |h| h.flags & FLAG_END_OF_RUN != 0);
    check_frame(&h, &faces, &topo);
    let (status, err) = child.wait_exit(PATIENCE);
    assert!(status.success(), "{status}\n{err}");
    assert!(err.contains("resynchronised"), "{err}");
    let s = read_summary(&summary);
    assert_eq!(s["split_events_applied"], total);
    assert_eq!(s["events_applied_incrementally"], more.len());
    assert_eq!(s["resyncs"], 1);
    assert_eq!(s["faces_unsewn"], topo.faces_unsewn());
    physics.finish();
    drop(observer);
    let _ = std::fs::remove_file(&summary);
}

#[test]
fn a_restarted_node_reaches_the_same_state() {
    let run = RunId::unique("topo-restart");
    let _guard = Cleanup::of_run(run.clone());
    let summary = std::env::temp_dir().join(format!("{run}.summary.json"));
    let model = box_model(4, 3, 2);
    let physics = Physics::start(&run, &model);
    let observer = observer(&run);
    let reader = &observer.reader;
    let mut tracker = UnionTracker::new(&model.masses);
    let mut all = Vec::new();

    // The first node applies a few batches, then dies without a word (SIGKILL).
    let mut first = spawn_node(&run, &summary);
    let _ = wait_frame(reader, &mut first, |h| h.split_events == 0);
    for batch in make_events(&mut tracker, 1..4) {
        physics.batch(
            &batch,
            all.len() as u64,
            batch.first().map_or(0, |e| e.step),
            FLAG_FRAME,
        );
        all.extend_from_slice(&batch);
    }
    let applied = all.len() as u64;
    let _ = wait_frame(reader, &mut first, |h| h.split_events == applied);
    first.kill().expect("kill");
    let _ = first.wait();

    // Meanwhile the physics goes on: more batches than the stream's history, then a snapshot.
    for step in 4..44u64 {
        let us = tracker.splittable();
        let u = us[(step as usize * 5) % us.len()];
        if let Some(ev) = tracker.split(u, step, |i| (i % 2) as u32) {
            physics.batch(&[ev], all.len() as u64, step, 0);
            all.push(ev);
        }
    }
    physics.unions(&tracker, 43);
    let total = all.len() as u64;
    // Step 43 is a frame step (an empty batch says so when it had no event).
    physics.batch(&[], total, 43, FLAG_FRAME);
    let mut second = spawn_node(&run, &summary);
    let (h, faces) = wait_frame(reader, &mut second, |h| h.split_events == total);
    check_frame(&h, &faces, &expected(&model, &all));
    physics.batch(&[], total, 44, FLAG_END_OF_RUN);
    let _ = wait_frame(reader, &mut second, |h| h.flags & FLAG_END_OF_RUN != 0);
    let (status, err) = second.wait_exit(PATIENCE);
    assert!(status.success(), "{status}\n{err}");
    let s = read_summary(&summary);
    assert_eq!(s["split_events_applied"], total);
    assert_eq!(s["resyncs"], 1);
    physics.finish();
    drop(observer);
    let _ = std::fs::remove_file(&summary);
}

#[test]
fn sigterm_stops_cleanly_with_a_summary() {
    let run = RunId::unique("topo-term");
    let _guard = Cleanup::of_run(run.clone());
    let summary = std::env::temp_dir().join(format!("{run}.summary.json"));
    let model = box_model(2, 2, 1);
    let physics = Physics::start(&run, &model);
    let observer = observer(&run);
    let reader = &observer.reader;
    let mut child = spawn_node(&run, &summary);
    let _ = wait_frame(reader, &mut child, |h| h.split_events == 0);
    child.terminate();
    let (status, err) = child.wait_exit(PATIENCE);
    assert!(status.success(), "{status}\n{err}");
    let s = read_summary(&summary);
    assert_eq!(s["ending"], "stopped");
    assert_eq!(s["split_events_applied"], 0);
    physics.finish();
    drop(observer);
    let _ = std::fs::remove_file(&summary);
}

#[test]
fn a_bad_model_is_refused_with_a_clear_error() {
    let run = RunId::unique("topo-bad");
    let _guard = Cleanup::of_run(run.clone());
    let summary = std::env::temp_dir().join(format!("{run}.summary.json"));
    let mut model = box_model(2, 1, 1);
    model.masses[3].corner = 2;
    let physics = Physics::start(&run, &model);
    let mut child = spawn_node(&run, &summary);
    let (status, err) = child.wait_exit(PATIENCE);
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("model stream") && err.contains("both claim corner 2 of entity 0"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    physics.finish();
}

#[test]
fn a_node_started_alone_says_what_it_waits_for_and_leaves_nothing() {
    let run = RunId::unique("topo-alone");
    let _guard = Cleanup::of_run(run.clone());
    let summary = std::env::temp_dir().join(format!("{run}.summary.json"));
    let mut child = spawn_node(&run, &summary);
    let start = Instant::now();
    while !run.alive_nodes().unwrap().iter().any(|n| n == "topology") {
        assert!(start.elapsed() < PATIENCE, "never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    // It says so after 2 s of waiting.
    std::thread::sleep(Duration::from_millis(2500));
    child.terminate();
    let (status, err) = child.wait_exit(PATIENCE);
    assert!(status.success(), "{status}\n{err}");
    assert!(
        err.contains("waiting for the model") && err.contains(run.as_str()),
        "{err}"
    );
    assert!(
        common::run::leftovers(&run).is_empty(),
        "{:?}",
        common::run::leftovers(&run)
    );
    let _ = std::fs::remove_file(&summary);
}
