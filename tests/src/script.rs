//! Fixture nodes in process: a scripted producer that plays the physics' side of the run protocol
//! (ARCHITECTURE.md), a frame consumer that plays the geometry's, recordings written from a script,
//! and the `launch run` processes the launcher's tests start.

use crate::fixtures::{Model, UnionTracker, box_model};
use common::payload::*;
use common::random::SplitMix64;
use common::stream::*;
use common::{RunId, UnionId};
use launch::recording::{Kind, encode};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

#[derive(Debug)]
/// A scripted run: a box model, the split events of every step and the positions of every step.
pub struct Script {
    pub model: Model,
    pub steps: u64,
    pub events: Vec<Vec<SplitEvent>>,
}

impl Script {
    /// `nx × ny × nz` entities, steps `0..=steps`, a frame every `spf` steps, random splits.
    pub fn new(nx: u32, ny: u32, nz: u32, steps: u64, spf: u32, seed: u64) -> Self {
        let mut model = box_model(nx, ny, nz);
        model.header.steps_per_frame = spf;
        model.header.seed = seed;
        model.header.scenario_digest = *blake3::hash(SCENARIO.as_bytes()).as_bytes();
        let mut tracker = UnionTracker::new(&model.masses);
        let mut rng = SplitMix64::new(seed);
        let mut events = Vec::new();
        for s in 0..=steps {
            let mut step_events = Vec::new();
            if s > 0 && s % 3 == 0 {
                for _ in 0..(rng.next() % 4) {
                    let candidates = tracker.splittable();
                    if candidates.is_empty() {
                        break;
                    }
                    let u = candidates[(rng.next() % candidates.len() as u64) as usize];
                    let bits = rng.next();
                    if let Some(e) = tracker.split(u, s, |i| ((bits >> i) & 1) as u32) {
                        step_events.push(e);
                    }
                }
            }
            events.push(step_events);
        }
        Self {
            model,
            steps,
            events,
        }
    }

    /// Positions of step `s`: rest positions plus a deterministic wobble.
    pub fn positions(&self, s: u64) -> Vec<Position> {
        self.model
            .masses
            .iter()
            .enumerate()
            .map(|(m, mm)| {
                let t = (s as f32) * 0.01 + m as f32 * 0.001;
                Position::new(mm.rest.x + t.sin() * 0.01, mm.rest.y, mm.rest.z - t * 0.001)
            })
            .collect()
    }

    pub fn total_events(&self) -> u64 {
        self.events.iter().map(|e| e.len() as u64).sum()
    }
}

/// The scenario text the scripted runs claim.
pub const SCENARIO: &str = "# a scripted test run\n[model]\nsize = [3, 2, 2]\n";

/// One published sample, in the recording's wire form.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sent {
    pub kind: Kind,
    pub step: u64,
    pub frame: bool,
    pub bytes: Vec<u8>,
}

struct Acks {
    reader: Reader<FrameAckStream>,
    consumers: Vec<(iceoryx2::identifiers::UniquePublisherId, u64, bool)>,
}

/// Plays the physics: publishes `script` on `run`, waiting for `sync` frame consumers on frame
/// steps. Returns everything sent, in order.
pub fn produce(run: &RunId, script: &Script, sync: usize) -> Vec<Sent> {
    produce_until(run, script, sync, script.steps)
}

/// As [`produce`], but stops after step `until` without any end-of-run marker when `until` is
/// before the script's end (a producer that died).
pub fn produce_until(run: &RunId, script: &Script, sync: usize, until: u64) -> Vec<Sent> {
    let node = run.node("physics").unwrap();
    let h = script.model.header;
    let n = h.mass_count as usize;
    let model = Stream::<ModelStream>::open(&node, run)
        .unwrap()
        .writer(n)
        .unwrap();
    let evolution = Stream::<EvolutionStream>::open(&node, run)
        .unwrap()
        .writer(n)
        .unwrap();
    let splits = Stream::<SplitStream>::open(&node, run)
        .unwrap()
        .writer(SPLIT_BATCH_CAPACITY)
        .unwrap();
    let unions_w = Stream::<UnionsStream>::open(&node, run)
        .unwrap()
        .writer(n)
        .unwrap();
    let mut acks = Acks {
        reader: Stream::<FrameAckStream>::open(&node, run)
            .unwrap()
            .reader()
            .unwrap(),
        consumers: Vec::new(),
    };
    let mut sent = Vec::new();
    model.send_slice(h, &script.model.masses).unwrap();
    let mut b = Vec::new();
    encode(&h, &script.model.masses, &mut b);
    sent.push(Sent {
        kind: Kind::Model,
        step: 0,
        frame: false,
        bytes: b,
    });
    let mut unions: Vec<UnionId> = script
        .model
        .masses
        .iter()
        .map(|m| m.initial_union)
        .collect();
    let mut seq = 0u64;
    let spf = u64::from(h.steps_per_frame);
    let batch =
        |step: u64, events: &[SplitEvent], flags: u32, seq: &mut u64, sent: &mut Vec<Sent>| {
            let bh = SplitBatchHeader {
                contract_version: CONTRACT_VERSION,
                event_count: events.len() as u32,
                first_sequence: *seq,
                step,
                flags,
                reserved: 0,
            };
            splits.send_slice(bh, events).unwrap();
            splits.notify().unwrap();
            *seq += events.len() as u64;
            let mut b = Vec::new();
            encode(&bh, events, &mut b);
            sent.push(Sent {
                kind: Kind::Splits,
                step,
                frame: false,
                bytes: b,
            });
        };
    for s in 0..=until.min(script.steps) {
        let events = &script.events[s as usize];
        let last = s == script.steps;
        let frame = s % spf == 0 || last;
        for (chunk, flags) in step_batches(events, frame) {
            batch(s, chunk, flags, &mut seq, &mut sent);
        }
        for e in events {
            for (i, m) in e.masses().iter().enumerate() {
                unions[m.index()] = e.new_union_of(i);
            }
        }
        let eh = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: n as u32,
            step: s,
            sim_time: s as f64 * h.time_step,
            split_events: seq,
            flags: if frame { FLAG_FRAME } else { 0 } | if last { FLAG_END_OF_RUN } else { 0 },
            reserved: 0,
        };
        let p = script.positions(s);
        evolution.send_slice(eh, &p).unwrap();
        let mut b = Vec::new();
        encode(&eh, &p, &mut b);
        sent.push(Sent {
            kind: Kind::Evolution,
            step: s,
            frame,
            bytes: b,
        });
        if frame {
            evolution.notify().unwrap();
            let uh = UnionsHeader {
                contract_version: CONTRACT_VERSION,
                mass_count: n as u32,
                step: s,
                split_events: seq,
                flags: 0,
                reserved: 0,
            };
            unions_w.send_slice(uh, &unions).unwrap();
            unions_w.notify().unwrap();
            let started = Instant::now();
            loop {
                while let Some(a) = acks.reader.receive().unwrap() {
                    let id = a.header().publisher_id();
                    let ack = *a.user_header();
                    let i = match acks.consumers.iter().position(|c| c.0 == id) {
                        Some(i) => i,
                        None => {
                            acks.consumers.push((id, 0, false));
                            acks.consumers.len() - 1
                        }
                    };
                    acks.consumers[i].1 = acks.consumers[i].1.max(ack.step);
                    acks.consumers[i].2 |= ack.flags & FLAG_END_OF_RUN != 0;
                }
                let ended = acks.consumers.iter().filter(|c| c.2).count();
                let acked = acks.consumers.iter().filter(|c| !c.2 && c.1 >= s).count();
                if acked >= sync.saturating_sub(ended) {
                    break;
                }
                assert!(
                    started.elapsed() < Duration::from_secs(30),
                    "no ack for step {s}"
                );
                model.update_connections().unwrap();
                evolution.update_connections().unwrap();
                unions_w.update_connections().unwrap();
                splits.update_connections().unwrap();
                let _ = acks.reader.wait(Duration::from_millis(5));
            }
        }
        if last {
            batch(s, &[], FLAG_END_OF_RUN, &mut seq, &mut sent);
        }
    }
    sent
}

/// What a frame consumer saw.
#[derive(Debug, Default)]
pub struct Seen {
    pub model: Vec<u8>,
    pub splits: Vec<Vec<u8>>,
    pub frames: Vec<Vec<u8>>,
    /// (step, split_events, unions) of each snapshot matched to a frame.
    pub unions: Vec<(u64, u64, Vec<UnionId>)>,
    /// Topology frames matched to frame steps: the header's and faces' bytes.
    pub topology: Vec<(TopologyHeader, Vec<BoundaryFace>)>,
}

/// Ready consumer ports (created before the producer starts).
#[allow(missing_debug_implementations)] // iceoryx2 ports
pub struct Consumer {
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    model: Reader<ModelStream>,
    splits: Reader<SplitStream>,
    evolution: Reader<EvolutionStream>,
    unions: Reader<UnionsStream>,
    topology: Option<Reader<TopologyStream>>,
    acks: Writer<FrameAckStream>,
}

impl Consumer {
    /// A frame consumer on `run`; with `topology`, it also waits for and keeps the topology frame
    /// of every frame step (as the geometry does).
    pub fn new(run: &RunId, name: &str, topology: bool) -> Self {
        let node = run.node(name).unwrap();
        let splits = Stream::<SplitStream>::open(&node, run)
            .unwrap()
            .reader()
            .unwrap();
        Self {
            model: Stream::<ModelStream>::open(&node, run)
                .unwrap()
                .reader()
                .unwrap(),
            evolution: Stream::<EvolutionStream>::open(&node, run)
                .unwrap()
                .reader()
                .unwrap(),
            unions: Stream::<UnionsStream>::open(&node, run)
                .unwrap()
                .reader()
                .unwrap(),
            topology: topology.then(|| {
                Stream::<TopologyStream>::open(&node, run)
                    .unwrap()
                    .reader()
                    .unwrap()
            }),
            acks: Stream::<FrameAckStream>::open(&node, run)
                .unwrap()
                .writer(1)
                .unwrap(),
            splits,
            _node: node,
        }
    }

    /// Consumes until the end-of-run frame and the end split batch.
    pub fn consume(self) -> Seen {
        let mut seen = Seen::default();
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut events = 0u64;
        let mut end_batch = false;
        let mut end_frame = false;
        let mut held_topology = None;
        let mut held_unions: Option<(u64, u64, Vec<UnionId>)> = None;
        while !(end_batch && end_frame) {
            assert!(Instant::now() < deadline, "consumer timed out: {seen:?}");
            if seen.model.is_empty()
                && let Some(m) = self.model.receive().unwrap()
            {
                encode(m.user_header(), m.payload(), &mut seen.model);
            }
            while let Some(b) = self.splits.receive().unwrap() {
                let mut v = Vec::new();
                encode(b.user_header(), b.payload(), &mut v);
                events += b.payload().len() as u64;
                end_batch |= b.user_header().flags & FLAG_END_OF_RUN != 0;
                seen.splits.push(v);
            }
            if let Some(e) = self.evolution.latest().unwrap() {
                let h = *e.user_header();
                if h.flags & FLAG_FRAME != 0 {
                    let mut v = Vec::new();
                    encode(&h, e.payload(), &mut v);
                    seen.frames.push(v);
                    // Every event the frame counts has arrived (they are sent first).
                    while events < h.split_events {
                        while let Some(b) = self.splits.receive().unwrap() {
                            let mut v = Vec::new();
                            encode(b.user_header(), b.payload(), &mut v);
                            events += b.payload().len() as u64;
                            end_batch |= b.user_header().flags & FLAG_END_OF_RUN != 0;
                            seen.splits.push(v);
                        }
                        assert!(
                            Instant::now() < deadline,
                            "missing split events at step {}",
                            h.step
                        );
                    }
                    assert_eq!(events, h.split_events, "step {}", h.step);
                    loop {
                        if let Some(u) = self.unions.latest().unwrap() {
                            let uh = *u.user_header();
                            held_unions = Some((uh.step, uh.split_events, u.payload().to_vec()));
                        }
                        if held_unions.as_ref().is_some_and(|u| u.0 == h.step) {
                            break;
                        }
                        assert!(
                            Instant::now() < deadline,
                            "no unions snapshot for step {}",
                            h.step
                        );
                        let _ = self.unions.wait(Duration::from_millis(2));
                    }
                    seen.unions.extend(held_unions.clone());
                    if let Some(t) = &self.topology {
                        loop {
                            if t.has_samples() {
                                drop(held_topology.take());
                                held_topology = t.latest().unwrap();
                            }
                            if let Some(s) = &held_topology
                                && s.user_header().split_events == h.split_events
                            {
                                seen.topology.push((*s.user_header(), s.payload().to_vec()));
                                break;
                            }
                            assert!(Instant::now() < deadline, "no topology for step {}", h.step);
                            let _ = t.wait(Duration::from_millis(2));
                        }
                    }
                    self.acks
                        .send_slice(
                            FrameAck {
                                contract_version: CONTRACT_VERSION,
                                flags: 0,
                                step: h.step,
                            },
                            &[],
                        )
                        .unwrap();
                    self.acks.notify().unwrap();
                    end_frame |= h.flags & FLAG_END_OF_RUN != 0;
                }
                continue;
            }
            let _ = self.evolution.wait(Duration::from_millis(2));
        }
        seen
    }
}

/// Writes `script`'s run straight to a recording (frame steps only), as the recorder would.
pub fn write_recording(path: &Path, script: &Script) -> Vec<Sent> {
    write_recording_with(path, script, "", "")
}

/// As [`write_recording`], storing a launch file (text and original path) in the manifest.
pub fn write_recording_with(
    path: &Path,
    script: &Script,
    launch_text: &str,
    launch_path: &str,
) -> Vec<Sent> {
    use launch::recording::{Manifest, RecordingWriter};
    let sent = simulate(script);
    let h = script.model.header;
    let mut w = RecordingWriter::create(path).unwrap();
    let mut frames = 0;
    for s in &sent {
        match s.kind {
            Kind::Model => w.model(&h, script.model.masses.iter().copied()).unwrap(),
            Kind::Splits => {
                let d =
                    launch::recording::decode::<SplitBatchHeader, SplitEvent>(&s.bytes).unwrap();
                w.splits(&d.header, &d.to_vec(), h.time_step).unwrap();
            }
            Kind::Evolution if s.frame => {
                let d = launch::recording::decode::<EvolutionHeader, Position>(&s.bytes).unwrap();
                w.evolution(&d.header, &d.to_vec(), h.time_step).unwrap();
                frames += 1;
            }
            Kind::Evolution => {}
            Kind::Unions => unreachable!("a scripted run from its start has no snapshot"),
        }
    }
    let manifest = Manifest {
        run_id: "scripted".into(),
        scenario_path: "/nowhere/scripted.toml".into(),
        scenario_text: SCENARIO.into(),
        scenario_digest: launch::recording::hex(&h.scenario_digest),
        seed: h.seed,
        recorder_version: "test".into(),
        contract_version: CONTRACT_VERSION,
        time_step: h.time_step,
        steps_per_frame: h.steps_per_frame,
        mass_count: h.mass_count,
        entity_count: h.entity_count,
        complete: true,
        frames,
        split_events: script.total_events(),
        last_step: script.steps,
        launch_file_text: launch_text.into(),
        launch_file_path: launch_path.into(),
        ..Default::default()
    };
    w.finish(&manifest).unwrap();
    sent
}

/// A step's split batches as the physics sends them: at most [`SPLIT_BATCH_CAPACITY`] events each,
/// the last one of a frame step flagged [`FLAG_FRAME`] (an empty one if the step had no event).
fn step_batches(events: &[SplitEvent], frame: bool) -> Vec<(&[SplitEvent], u32)> {
    let mut out: Vec<(&[SplitEvent], u32)> = events
        .chunks(SPLIT_BATCH_CAPACITY)
        .map(|c| (c, 0))
        .collect();
    if frame {
        match out.last_mut() {
            Some(last) => last.1 = FLAG_FRAME,
            None => out.push((&[], FLAG_FRAME)),
        }
    }
    out
}

/// What [`produce`] would send, without IPC.
pub fn simulate(script: &Script) -> Vec<Sent> {
    let h = script.model.header;
    let n = h.mass_count;
    let spf = u64::from(h.steps_per_frame);
    let mut sent = Vec::new();
    let mut b = Vec::new();
    encode(&h, &script.model.masses, &mut b);
    sent.push(Sent {
        kind: Kind::Model,
        step: 0,
        frame: false,
        bytes: b,
    });
    let mut seq = 0u64;
    for s in 0..=script.steps {
        let last = s == script.steps;
        let frame = s % spf == 0 || last;
        for (chunk, flags) in step_batches(&script.events[s as usize], frame) {
            let bh = SplitBatchHeader {
                contract_version: CONTRACT_VERSION,
                event_count: chunk.len() as u32,
                first_sequence: seq,
                step: s,
                flags,
                reserved: 0,
            };
            seq += chunk.len() as u64;
            let mut b = Vec::new();
            encode(&bh, chunk, &mut b);
            sent.push(Sent {
                kind: Kind::Splits,
                step: s,
                frame: false,
                bytes: b,
            });
        }
        let eh = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: n,
            step: s,
            sim_time: s as f64 * h.time_step,
            split_events: seq,
            flags: if frame { FLAG_FRAME } else { 0 } | if last { FLAG_END_OF_RUN } else { 0 },
            reserved: 0,
        };
        let mut b = Vec::new();
        encode(&eh, &script.positions(s), &mut b);
        sent.push(Sent {
            kind: Kind::Evolution,
            step: s,
            frame,
            bytes: b,
        });
        if last {
            let bh = SplitBatchHeader {
                contract_version: CONTRACT_VERSION,
                event_count: 0,
                first_sequence: seq,
                step: s,
                flags: FLAG_END_OF_RUN,
                reserved: 0,
            };
            let mut b = Vec::new();
            encode(&bh, &[] as &[SplitEvent], &mut b);
            sent.push(Sent {
                kind: Kind::Splits,
                step: s,
                frame: false,
                bytes: b,
            });
        }
    }
    sent
}

/// The union membership after each frame step of `script`.
pub fn expected_unions(script: &Script) -> Vec<(u64, u64, Vec<UnionId>)> {
    let spf = u64::from(script.model.header.steps_per_frame);
    let mut unions: Vec<UnionId> = script
        .model
        .masses
        .iter()
        .map(|m| m.initial_union)
        .collect();
    let mut seq = 0;
    let mut out = Vec::new();
    for s in 0..=script.steps {
        for e in &script.events[s as usize] {
            for (i, m) in e.masses().iter().enumerate() {
                unions[m.index()] = e.new_union_of(i);
            }
            seq += 1;
        }
        if s % spf == 0 || s == script.steps {
            out.push((s, seq, unions.clone()));
        }
    }
    out
}

/// Frame files (`.glb`) in `out`.
pub fn glb_frames(out: &Path) -> usize {
    std::fs::read_dir(out).map_or(0, |d| {
        d.flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".glb"))
            .count()
    })
}

/// Waits until the geometry has written `n` frame files to `out` (a run's progress, for a test
/// that disturbs it mid-way), failing after two minutes.
pub fn wait_glb_frames(out: &Path, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while glb_frames(out) < n {
        assert!(
            Instant::now() < deadline,
            "never {n} frames in {}",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Starts `launch run FILE` with stderr piped; returns it, the rest of its stderr lines, and the
/// run id its `launch: run` line names.
pub fn spawn_run(
    file: &Path,
) -> (
    std::process::Child,
    std::io::Lines<std::io::BufReader<std::process::ChildStderr>>,
    RunId,
) {
    let mut c = Command::new(crate::harness::bin("launch"));
    c.arg("run")
        .arg(file)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    spawn_command(c)
}

/// Starts a `launch run|record|replay` command whose stderr is piped; returns it, the rest of its
/// stderr lines, and the run id its `launch: run` line names.
pub fn spawn_command(
    mut command: Command,
) -> (
    std::process::Child,
    std::io::Lines<std::io::BufReader<std::process::ChildStderr>>,
    RunId,
) {
    use std::io::BufRead as _;
    let mut child = command.spawn().unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    // Its first line names the run (after the stale outputs it removed, if any).
    let mut first = lines.next().unwrap().unwrap();
    while first.starts_with("launch: removed ") {
        first = lines.next().unwrap().unwrap();
    }
    let run = first
        .strip_prefix("launch: run ")
        .and_then(|r| r.split(' ').next())
        .unwrap_or_else(|| panic!("{first}"));
    let run = RunId::new(run).unwrap();
    (child, lines, run)
}
