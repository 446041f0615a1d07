//! The recorder node (`launch record-node`, iceoryx2 node `recorder`): writes a run's streams to one
//! MCAP file ([`crate::recording`]).
//!
//! It subscribes to `splits` (first, so no event is missed), `evolution` and `model`, and is a frame
//! consumer: it acknowledges every [`FLAG_FRAME`] evolution step on `frame-acks` once the sample is
//! copied out of shared memory, so with `--sync-frames 2` the physics waits for it as for the
//! geometry, and no frame is lost, but not for the compression: a writer thread compresses and
//! writes, fed through a queue of at most [`QUEUE_FRAMES`] frames (their buffers are reused), so
//! the recorder holds at most that many frames' positions and the physics waits only when the
//! writer is that far behind. Split batches are kept until the evolution sample of their step arrives and are written
//! before it, so the file is in `(step, splits first)` order whatever the order the two streams were
//! read in. An evolution sample is written only once every split event it counts has been received.
//!
//! With `every_step`, every evolution sample the recorder sees is written; the physics waits only on
//! frame steps, so steps in between that the recorder could not keep up with are missing (the
//! recording stays consistent: each sample still comes with exactly the events dated before it).
//!
//! A recorder that joins a run late (restarted by the launcher after a crash) cannot have the split
//! events sent before it came: it records a *resumed* recording ([`crate::recording`]). At the
//! first frame step it sees, it takes the physics' `unions` snapshot of that step, writes it after
//! the model, and records from there; the manifest's `first_step` says where it starts.
//!
//! The file is finished (manifest, summary, rename into place) on the producer's end of run and on
//! SIGINT/SIGTERM; the manifest's `complete` tells which. On any error the temporary file is
//! removed, so a failed recording never looks valid.

use crate::recording::{KINDS, Kind, Manifest, RecordingError, RecordingWriter, hex};
use common::UnionId;
use common::payload::{
    CONTRACT_VERSION, EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, ModelHeader, SplitBatchHeader,
    SplitEvent, UnionsHeader,
};
use common::protocol::send_frame_ack;
use common::run::{RunError, RunId};
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Reader, SplitStream, Stream, StreamError,
    UPSTREAM_GRACE, UnionsStream, Writer, WriterWatch,
};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Evolution samples copied and not yet written, at most (4.7 MB each on the paper's block).
pub const QUEUE_FRAMES: usize = 4;

/// How long the recorder waits for split events an evolution sample counts, or for the end-of-run
/// split batch after the last sample.
pub const SPLIT_WAIT: Duration = Duration::from_secs(10);
const POLL: Duration = Duration::from_millis(20);

/// The recorder's settings (its command line).
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The run to record.
    pub run: RunId,
    /// The recording to write.
    pub out: PathBuf,
    /// The launch file of the run (its text goes into the manifest).
    pub launch_file: Option<PathBuf>,
    /// The scenario file of the run (its text goes into the manifest).
    pub scenario: Option<PathBuf>,
    /// Record the evolution functions at every step seen, not only at frame steps.
    pub every_step: bool,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The run's iceoryx2 node could not be created.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The file could not be written.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// An input file (scenario, launch file) cannot be read.
    #[error("cannot read {path}: {source}")]
    Input {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Split events are missing: the recording would not be lossless.
    #[error(
        "split events {expected}..{found} never reached the recorder (it joined too late?): the recording would not be lossless"
    )]
    Gap {
        /// The next sequence the recorder expected.
        expected: u64,
        /// The sequence it got.
        found: u64,
    },
    /// An evolution sample counts events that did not arrive in time.
    #[error(
        "evolution step {step} counts {needed} split events, only {received} arrived within {timeout:?}"
    )]
    MissingSplits {
        /// The step.
        step: u64,
        /// Events it counts.
        needed: u64,
        /// Events received.
        received: u64,
        /// The bound.
        timeout: Duration,
    },
    /// A sample disagrees with the model.
    #[error("{stream} sample: {what}")]
    BadSample {
        /// The stream.
        stream: &'static str,
        /// What is wrong.
        what: String,
    },
}

/// What the recorder did (its `--summary` JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    /// The recording.
    pub path: PathBuf,
    /// Its size, bytes.
    pub file_bytes: u64,
    /// Messages per channel ([`Kind::ALL`] order).
    pub messages: [u64; KINDS],
    /// Uncompressed message bytes per channel.
    pub message_bytes: [u64; KINDS],
    /// Frame steps recorded.
    pub frames: u64,
    /// Frame steps not seen.
    pub frames_missed: u64,
    /// Split events recorded.
    pub split_events: u64,
    /// The producer's end of run was recorded.
    pub complete: bool,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Step the recording starts at (0, or later for a resumed recording: the recorder joined late).
    pub first_step: u64,
    /// Wall time, seconds.
    pub wall_seconds: f64,
}

impl RecordSummary {
    /// The summary as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let per = |v: [u64; KINDS]| {
            let mut m = serde_json::Map::new();
            for k in Kind::ALL {
                m.insert(k.topic().to_owned(), v[k as usize].into());
            }
            serde_json::Value::Object(m)
        };
        serde_json::json!({
            "node": "recorder",
            "cpu_seconds": common::summary::cpu_seconds(),
            "path": self.path.display().to_string(),
            "file_bytes": self.file_bytes,
            "messages": per(self.messages),
            "message_bytes": per(self.message_bytes),
            "frames": self.frames,
            "frames_missed": self.frames_missed,
            "split_events": self.split_events,
            "complete": self.complete,
            "interrupted": self.interrupted,
            "first_step": self.first_step,
            "wall_seconds": self.wall_seconds,
        })
    }
}

struct Streams {
    _model: Stream<ModelStream>,
    _splits: Stream<SplitStream>,
    evolution: Stream<EvolutionStream>,
    split_reader: Reader<SplitStream>,
    _unions: Stream<UnionsStream>,
    unions_reader: Reader<UnionsStream>,
    evolution_reader: Reader<EvolutionStream>,
    model_reader: Reader<ModelStream>,
    acks: Writer<FrameAckStream>,
}

fn read_text(path: &Option<PathBuf>) -> Result<(String, String), RecordError> {
    match path {
        None => Ok((String::new(), String::new())),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| RecordError::Input {
                path: p.display().to_string(),
                source,
            })?;
            let shown = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
            Ok((shown.display().to_string(), text))
        }
    }
}

/// Records `opts.run` until its end of run or `stop`. Returns the summary.
pub fn run(opts: &RecordOptions, stop: &AtomicBool) -> Result<RecordSummary, RecordError> {
    let (scenario_path, scenario_text) = read_text(&opts.scenario)?;
    let (launch_file_path, launch_file_text) = read_text(&opts.launch_file)?;
    let node = opts.run.node("recorder")?;
    // The splits reader first: a lossless writer holds events only for connected readers.
    let splits = Stream::<SplitStream>::open(&node, &opts.run)?;
    let split_reader = splits.reader()?;
    let unions = Stream::<UnionsStream>::open(&node, &opts.run)?;
    let unions_reader = unions.reader()?;
    let evolution = Stream::<EvolutionStream>::open(&node, &opts.run)?;
    let evolution_reader = evolution.reader()?;
    let model = Stream::<ModelStream>::open(&node, &opts.run)?;
    let model_reader = model.reader()?;
    let acks = Stream::<FrameAckStream>::open(&node, &opts.run)?.writer(1)?;
    let s = Streams {
        _model: model,
        _splits: splits,
        evolution,
        split_reader,
        _unions: unions,
        unions_reader,
        evolution_reader,
        model_reader,
        acks,
    };
    tracing::info!(run = %opts.run, out = %opts.out.display(), every_step = opts.every_step, "recorder ready");
    let manifest = Manifest {
        run_id: opts.run.to_string(),
        scenario_path,
        scenario_text,
        launch_file_path,
        launch_file_text,
        recorder_version: env!("CARGO_PKG_VERSION").to_owned(),
        contract_version: CONTRACT_VERSION,
        every_step: opts.every_step,
        ..Default::default()
    };
    let result = record(opts, &s, manifest, stop);
    // Whatever happened, the physics must not wait for us any more.
    let _ = send_frame_ack(&s.acks, u64::MAX, FLAG_END_OF_RUN);
    result
}

/// What the writer thread is given to write, in file order.
enum Write {
    Unions(UnionsHeader, Vec<UnionId>),
    Splits(SplitBatchHeader, Vec<SplitEvent>),
    Evolution(EvolutionHeader, Vec<common::payload::Position>),
    Finish(Box<Manifest>),
}

/// What the writer thread hands back: the file's bytes and the per-channel counts and bytes.
type Written = (u64, [u64; KINDS], [u64; KINDS]);

/// A [`RecordingWriter`] on its own thread: writes are queued (bounded), position buffers come
/// back for reuse, and the first error ends the thread and is returned by [`Background::finish`]
/// (or by the next write).
struct Background {
    queue: Option<std::sync::mpsc::SyncSender<Write>>,
    free: std::sync::mpsc::Receiver<Vec<common::payload::Position>>,
    thread: Option<std::thread::JoinHandle<Result<Written, RecordingError>>>,
    /// The recording, for messages.
    path: String,
}

impl Background {
    fn start(
        mut writer: RecordingWriter,
        time_step: f64,
        path: String,
    ) -> Result<Self, RecordError> {
        let (queue, jobs) = std::sync::mpsc::sync_channel::<Write>(QUEUE_FRAMES);
        let (give_back, free) = std::sync::mpsc::sync_channel(QUEUE_FRAMES + 1);
        let thread_path = path.clone();
        let thread = std::thread::Builder::new()
            .name("recorder-writer".into())
            .spawn(move || -> Result<Written, RecordingError> {
                for job in jobs {
                    match job {
                        Write::Unions(h, unions) => writer.unions(&h, &unions, time_step)?,
                        Write::Splits(h, events) => writer.splits(&h, &events, time_step)?,
                        Write::Evolution(h, positions) => {
                            writer.evolution(&h, &positions, time_step)?;
                            let _ = give_back.try_send(positions);
                        }
                        Write::Finish(manifest) => {
                            let (counts, bytes) = (writer.counts(), writer.message_bytes());
                            let file = writer.finish(&manifest)?;
                            return Ok((file, counts, bytes));
                        }
                    }
                }
                // The recorder went away without finishing: the writer's drop removes the file.
                Err(RecordingError {
                    path: thread_path,
                    problem: "the recording was abandoned".into(),
                })
            });
        let mut this = Self {
            queue: Some(queue),
            free,
            thread: None,
            path,
        };
        match thread {
            Ok(t) => this.thread = Some(t),
            Err(e) => return Err(this.error(&format!("cannot start the writer thread: {e}"))),
        }
        Ok(this)
    }

    /// Queues `job`; if the thread has stopped, its error.
    fn send(&mut self, job: Write) -> Result<(), RecordError> {
        let sent = self.queue.as_ref().is_some_and(|q| q.send(job).is_ok());
        if sent {
            return Ok(());
        }
        Err(self
            .join()
            .err()
            .unwrap_or_else(|| self.error("the writer thread stopped")))
    }

    fn unions(&mut self, h: UnionsHeader, unions: Vec<UnionId>) -> Result<(), RecordError> {
        self.send(Write::Unions(h, unions))
    }

    fn splits(&mut self, h: SplitBatchHeader, events: Vec<SplitEvent>) -> Result<(), RecordError> {
        self.send(Write::Splits(h, events))
    }

    /// Copies `positions` (into a reused buffer) and queues them.
    fn evolution(
        &mut self,
        h: EvolutionHeader,
        positions: &[common::payload::Position],
    ) -> Result<(), RecordError> {
        let mut buf = self.free.try_recv().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(positions);
        self.send(Write::Evolution(h, buf))
    }

    fn finish(mut self, manifest: Manifest) -> Result<Written, RecordError> {
        self.send(Write::Finish(Box::new(manifest)))?;
        self.join()
    }

    fn join(&mut self) -> Result<Written, RecordError> {
        drop(self.queue.take());
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r.map_err(RecordError::from),
            Some(Err(_)) => Err(self.error("the writer thread panicked")),
            None => Err(self.error("the writer thread already ended")),
        }
    }

    fn error(&self, problem: &str) -> RecordError {
        RecordError::from(RecordingError {
            path: self.path.clone(),
            problem: problem.into(),
        })
    }
}

impl Drop for Background {
    /// An unfinished recording: the thread ends, and its writer removes the temporary file, before
    /// the recorder goes on (or the process exits).
    fn drop(&mut self) {
        let _ = self.join();
    }
}

struct Recorder<'a> {
    s: &'a Streams,
    writer: Background,
    model: ModelHeader,
    pending: VecDeque<(SplitBatchHeader, Vec<SplitEvent>)>,
    /// Events received (written or pending): the sequence the next batch must start at, once
    /// the recording has started.
    received: u64,
    /// The step the recording starts at, once its first frame step is written (0, or later for
    /// a resumed recording).
    first_step: Option<u64>,
    end_batch: bool,
    frames: u64,
    frames_missed: u64,
    last_frame: Option<u64>,
    last_step: u64,
}

impl Recorder<'_> {
    fn drain_splits(&mut self) -> Result<(), RecordError> {
        while let Some(sample) = self.s.split_reader.receive()? {
            if self.first_step.is_none() {
                // Which events the recording keeps is decided at its first frame step.
                let h = *sample.user_header();
                self.pending.push_back((h, sample.payload().to_vec()));
                continue;
            }
            let h = *sample.user_header();
            let events = sample.payload();
            if h.event_count as usize != events.len() {
                return Err(RecordError::BadSample {
                    stream: "splits",
                    what: format!(
                        "batch at step {} says {} events, holds {}",
                        h.step,
                        h.event_count,
                        events.len()
                    ),
                });
            }
            if h.first_sequence > self.received {
                return Err(RecordError::Gap {
                    expected: self.received,
                    found: h.first_sequence,
                });
            }
            if h.first_sequence < self.received {
                // Already have it (history delivered twice): skip.
                continue;
            }
            self.received += events.len() as u64;
            if h.flags & FLAG_END_OF_RUN != 0 {
                self.end_batch = true;
            }
            self.pending.push_back((h, events.to_vec()));
        }
        Ok(())
    }

    /// Starts the recording at the frame step `h`. When every split event from the run's first
    /// is at hand, the recording is whole; else (the recorder joined late) it starts from the
    /// `unions` snapshot of that step. Returns `false` when this frame cannot start it (the newest
    /// snapshot is of a later step; a later frame will).
    fn start(&mut self, h: &EvolutionHeader) -> Result<bool, RecordError> {
        let whole = match self.pending.front() {
            Some((b, _)) => b.first_sequence == 0,
            None => h.split_events == 0,
        };
        let snapshot = if whole { None } else { self.snapshot(h)? };
        if !whole && snapshot.is_none() {
            return Ok(false);
        }
        // Events a snapshot reflects are in it; the rest must follow on without a gap.
        let (base, after) = snapshot
            .as_ref()
            .map_or((0, None), |(u, _)| (u.split_events, Some(u.step)));
        self.pending
            .retain(|(b, _)| after.is_none_or(|step| b.step > step));
        self.received = base;
        for (b, events) in &self.pending {
            if b.first_sequence != self.received {
                return Err(RecordError::Gap {
                    expected: self.received,
                    found: b.first_sequence,
                });
            }
            self.received += events.len() as u64;
            self.end_batch |= b.flags & FLAG_END_OF_RUN != 0;
        }
        if let Some((u, unions)) = snapshot {
            tracing::warn!(
                step = u.step,
                split_events = u.split_events,
                "joined the run late (restarted?): this recording starts at step {} from the physics' unions snapshot; the steps before are not in it",
                u.step
            );
            self.writer.unions(u, unions)?;
        }
        // Frames before the start are not missed ones: the manifest's first_step says it.
        self.first_step = Some(h.step);
        self.last_frame = h
            .step
            .checked_sub(u64::from(self.model.steps_per_frame.max(1)));
        Ok(true)
    }

    /// The physics' `unions` snapshot of frame step `h`, which it sends right after the frame's
    /// evolution sample; `None` if the newest one is of another step.
    fn snapshot(
        &mut self,
        h: &EvolutionHeader,
    ) -> Result<Option<(UnionsHeader, Vec<UnionId>)>, RecordError> {
        let started = Instant::now();
        loop {
            if let Some(sample) = self.s.unions_reader.latest()? {
                let u = *sample.user_header();
                if u.step >= h.step {
                    if u.step != h.step || u.split_events != h.split_events {
                        return Ok(None);
                    }
                    if sample.payload().len() != self.model.mass_count as usize {
                        return Err(RecordError::BadSample {
                            stream: "unions",
                            what: format!(
                                "snapshot of step {} holds {} masses, the model has {}",
                                u.step,
                                sample.payload().len(),
                                self.model.mass_count
                            ),
                        });
                    }
                    return Ok(Some((u, sample.payload().to_vec())));
                }
            }
            if started.elapsed() > SPLIT_WAIT {
                return Err(RecordError::BadSample {
                    stream: "unions",
                    what: format!(
                        "joined the run late, and no unions snapshot of step {} came within {SPLIT_WAIT:?} to start the recording from",
                        h.step
                    ),
                });
            }
            self.s.unions_reader.wait(Duration::from_millis(5))?;
        }
    }

    /// Writes the pending batches dated ≤ `step` (all with `None`). The end-of-run batch waits
    /// for `None`: it is the file's last message, after the final evolution sample of its step,
    /// even when it arrived before that sample was read.
    fn flush(&mut self, step: Option<u64>) -> Result<(), RecordError> {
        while let Some((h, _)) = self.pending.front() {
            if step.is_some_and(|s| h.step > s || h.flags & FLAG_END_OF_RUN != 0) {
                break;
            }
            if let Some((h, events)) = self.pending.pop_front() {
                self.writer.splits(h, events)?;
            }
        }
        Ok(())
    }

    fn wait_for_events(&mut self, step: u64, needed: u64) -> Result<(), RecordError> {
        let started = Instant::now();
        loop {
            self.drain_splits()?;
            if self.received >= needed {
                return Ok(());
            }
            if started.elapsed() > SPLIT_WAIT {
                return Err(RecordError::MissingSplits {
                    step,
                    needed,
                    received: self.received,
                    timeout: SPLIT_WAIT,
                });
            }
            self.s.split_reader.wait(Duration::from_millis(5))?;
        }
    }

    /// Writes one evolution sample; returns whether it ends the run.
    fn evolution(
        &mut self,
        h: EvolutionHeader,
        positions: &[common::payload::Position],
        every_step: bool,
    ) -> Result<bool, RecordError> {
        let frame = h.flags & FLAG_FRAME != 0;
        let end = h.flags & FLAG_END_OF_RUN != 0;
        if !frame && !end && !every_step {
            return Ok(false);
        }
        if h.mass_count != self.model.mass_count || positions.len() != h.mass_count as usize {
            return Err(RecordError::BadSample {
                stream: "evolution",
                what: format!(
                    "step {} says {} masses, holds {}, the model has {}",
                    h.step,
                    h.mass_count,
                    positions.len(),
                    self.model.mass_count
                ),
            });
        }
        if self.first_step.is_none() && (!frame || !self.start(&h)?) {
            return Ok(false);
        }
        self.wait_for_events(h.step, h.split_events)?;
        self.flush(Some(h.step))?;
        self.writer.evolution(h, positions)?;
        self.last_step = h.step;
        if frame {
            let spf = u64::from(self.model.steps_per_frame.max(1));
            let expected = self.last_frame.map_or(0, |l| l + spf);
            if h.step > expected {
                self.frames_missed += (h.step - expected).div_ceil(spf);
            }
            self.last_frame = Some(h.step);
            self.frames += 1;
            send_frame_ack(&self.s.acks, h.step, 0)?;
        }
        Ok(end)
    }
}

fn record(
    opts: &RecordOptions,
    s: &Streams,
    mut manifest: Manifest,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    let started = Instant::now();
    let mut writer = RecordingWriter::create(&opts.out)?;
    // The model, from history.
    let model = loop {
        if let Some(sample) = s.model_reader.receive()? {
            let h = *sample.user_header();
            let masses = sample.payload();
            if h.mass_count as usize != masses.len() || h.entity_count as usize * 8 != masses.len()
            {
                return Err(RecordError::BadSample {
                    stream: "model",
                    what: format!(
                        "header says {} masses and {} entities (8 masses each), payload has {}",
                        h.mass_count,
                        h.entity_count,
                        masses.len()
                    ),
                });
            }
            writer.model(&h, masses.iter().copied())?;
            break Some(h);
        }
        if stop.load(Ordering::Relaxed) {
            break None;
        }
        s.model_reader.wait(POLL)?;
    };
    let Some(model) = model else {
        // Stopped before the run began: nothing worth keeping.
        drop(writer);
        return Err(RecordError::BadSample {
            stream: "model",
            what: "stopped before the model arrived: nothing recorded".into(),
        });
    };
    let mut r = Recorder {
        s,
        writer: Background::start(writer, model.time_step, opts.out.display().to_string())?,
        model,
        pending: VecDeque::new(),
        received: 0,
        first_step: None,
        end_batch: false,
        frames: 0,
        frames_missed: 0,
        last_frame: None,
        last_step: 0,
    };
    let mut complete = false;
    let mut interrupted = false;
    let mut upstream = WriterWatch::new(UPSTREAM_GRACE);
    let poll = if opts.every_step {
        Duration::from_millis(1)
    } else {
        POLL
    };
    loop {
        r.drain_splits()?;
        if s.evolution_reader.has_samples() {
            if let Some(sample) = s.evolution_reader.latest()? {
                let h = *sample.user_header();
                if r.evolution(h, sample.payload(), opts.every_step)? {
                    complete = true;
                    break;
                }
            }
            continue;
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        if upstream.gone(&s.evolution) {
            tracing::warn!(
                "the evolution stream has had no writer for {UPSTREAM_GRACE:?}: finishing the recording as incomplete"
            );
            break;
        }
        s.evolution_reader.wait(poll)?;
    }
    if complete {
        // The producer sends the end-of-run split batch right after its last sample.
        let t0 = Instant::now();
        while !r.end_batch && t0.elapsed() < SPLIT_WAIT && !stop.load(Ordering::Relaxed) {
            r.drain_splits()?;
            if !r.end_batch {
                s.split_reader.wait(Duration::from_millis(5))?;
            }
        }
        if !r.end_batch {
            tracing::warn!("no end-of-run split batch arrived; the replay will add one");
        }
    } else {
        r.drain_splits()?;
    }
    r.flush(None)?;
    // A stopped physics still sends an end of run, at the step it stopped at. When the recorder
    // was told to stop too (the launcher stops every node on Ctrl-C), that run was cut short: the
    // recording must not say it is complete.
    if complete && stop.load(Ordering::Relaxed) {
        tracing::warn!(
            last_step = r.last_step,
            "stopped by a signal: the recording holds the producer's end of run, but the run was cut short, so it is marked incomplete"
        );
        complete = false;
        interrupted = true;
    }
    manifest.scenario_digest = hex(&model.scenario_digest);
    manifest.seed = model.seed;
    manifest.time_step = model.time_step;
    manifest.steps_per_frame = model.steps_per_frame;
    manifest.mass_count = model.mass_count;
    manifest.entity_count = model.entity_count;
    manifest.complete = complete;
    manifest.frames = r.frames;
    manifest.split_events = r.received;
    manifest.last_step = r.last_step;
    manifest.frames_missed = r.frames_missed;
    manifest.first_step = r.first_step.unwrap_or(0);
    if !manifest.scenario_text.is_empty()
        && blake3::hash(manifest.scenario_text.as_bytes()).as_bytes() != &model.scenario_digest
    {
        tracing::warn!(
            scenario = manifest.scenario_path,
            "the scenario file's digest differs from the model's: was it edited during the run?"
        );
    }
    if r.frames_missed > 0 {
        tracing::warn!(
            missed = r.frames_missed,
            "frame steps were not recorded (was the physics run with --sync-frames counting the recorder?)"
        );
    }
    let (file_bytes, messages, message_bytes) = r.writer.finish(manifest)?;
    let summary = RecordSummary {
        path: opts.out.clone(),
        file_bytes,
        messages,
        message_bytes,
        frames: r.frames,
        frames_missed: r.frames_missed,
        split_events: r.received,
        complete,
        interrupted,
        first_step: r.first_step.unwrap_or(0),
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    tracing::info!(
        frames = summary.frames,
        split_events = summary.split_events,
        bytes = summary.file_bytes,
        complete,
        "recording finished"
    );
    Ok(summary)
}
