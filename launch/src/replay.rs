//! The replay node (`launch replay-node`, iceoryx2 node `replay`): publishes a recording's streams in
//! place of the physics, following the physics' side of the run protocol (ARCHITECTURE.md), so
//! topology and geometry nodes run unchanged.
//!
//! The recording is verified completely ([`Recording::open`]) before the node exists, so a corrupt
//! or truncated file publishes nothing. Then: the model (once; `update_connections` on every frame
//! step so late joiners get it), and in file order — steps ascending, a step's split batches before
//! its evolution sample — every split batch and every recorded evolution sample with the recorded
//! bytes. Each [`FLAG_FRAME`] sample is preceded by a split batch flagged [`FLAG_FRAME`] (the
//! recorded one; an empty one made up when there is none, as where a stop or a cut recording
//! turns a step into the last frame), notifies `evolution` and is followed by a `unions` snapshot
//! computed from the model's initial unions and the split events so far (every event lists the
//! union's masses and their parts; a part's new union is its smallest mass). A resumed recording
//! starts from its own snapshot instead, and its split sequence from the snapshot's count: a
//! topology node resynchronises from the first snapshot, as it would after a restart. With
//! `sync_frames = K` the node then waits, as the physics does, until K distinct frame consumers
//! (by publisher id) acknowledged a step ≥ the frame's, or fails after the timeout. The last sample
//! carries [`FLAG_END_OF_RUN`] and is followed by the end-of-run split batch (the recorded one, or
//! one made up if the recording was interrupted).
//!
//! Pacing: [`Pace::Rate`] publishes simulated time at `rate ×` wall time (1 = real time);
//! [`Pace::MaxSpeed`] as fast as the consumers allow.
//!
//! # `--loop`
//!
//! With `looped`, the run never ends by itself (SIGINT/SIGTERM end it, as for the physics: the next
//! sample carries [`FLAG_END_OF_RUN`], then the end split batch). Downstream sees **one endless
//! run**: pass 1 is the recording as is (without its end-of-run flags); every later pass republishes
//! the recorded evolution samples with steps (and `sim_time = step · time_step`) shifted by whole
//! passes, so time only moves forward, and with `split_events` = every event of the recording. No
//! split batch is sent again: the topology stays at the final, fully recorded fracture, and a frame
//! of a later pass is "the recorded positions on the final topology". Offline consumers still match
//! every frame (the topology they wait for, tagged with all events, is there), so `--loop` works
//! with `--sync-frames` too.

use crate::recording::{Manifest, Membership, Recording, RecordingError, Sample};
use common::payload::{
    CONTRACT_VERSION, EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, SplitBatchHeader, UnionsHeader,
};
use common::protocol::{FrameSync, SplitSender};
use common::run::{RunError, RunId};
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Stream, StreamError, UnionsStream, Writer,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How the replay is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// Simulated seconds per wall second (1 = real time).
    Rate(f64),
    /// As fast as possible.
    MaxSpeed,
}

/// The replay node's settings.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The run to publish on.
    pub run: RunId,
    /// Frame consumers to wait for on each frame step (0: never wait).
    pub sync_frames: usize,
    /// How long to wait for them on one frame step.
    pub frame_timeout: Duration,
    /// Pacing.
    pub pace: Pace,
    /// Replay forever (see the module docs).
    pub looped: bool,
}

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The run's iceoryx2 node could not be created.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// Frame consumers did not acknowledge a frame step in time.
    #[error(transparent)]
    FrameWait(#[from] common::protocol::FrameWaitError),
    /// A recorded split event does not fit the union membership.
    #[error("recording: split event {sequence}: {what}")]
    Inconsistent {
        /// The event.
        sequence: u64,
        /// What is wrong.
        what: String,
    },
}

/// What a replay did (the `--summary` JSON; field names as the physics' where they apply).
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySummary {
    /// Last step published (as the physics: steps after the initial state).
    pub steps: u64,
    /// Evolution samples published.
    pub samples: u64,
    /// Frame steps published.
    pub frames: u64,
    /// Split events of the run by the end of the replay: those published, plus, for a resumed
    /// recording, those its starting snapshot reflects.
    pub split_events: u64,
    /// Split events in batches no reader took.
    pub split_events_undelivered: u64,
    /// Passes over the recording started.
    pub passes: u64,
    /// Wall time of the publishing loop, seconds.
    pub wall_seconds: f64,
    /// Simulated time published, seconds.
    pub sim_seconds: f64,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// BLAKE3 (hex) of the last published positions (f32 x, y, z per mass, little-endian), as
    /// the physics' `positions_digest`.
    pub positions_digest: String,
}

impl ReplaySummary {
    /// The summary as JSON.
    pub fn to_json(&self, recording: &Recording) -> serde_json::Value {
        let per = |v: f64| {
            if self.wall_seconds > 0.0 {
                v / self.wall_seconds
            } else {
                0.0
            }
        };
        serde_json::json!({
            "node": "replay",
            "cpu_seconds": common::summary::cpu_seconds(),
            "recording": recording.path.display().to_string(),
            // The recorder saw no end of run (the recorded run failed or was stopped): the replay
            // ends where the recording does, which is not where the run would have.
            "recording_complete": recording.manifest.complete,
            "recording_first_step": recording.manifest.first_step,
            "steps": self.steps,
            "samples": self.samples,
            "frames": self.frames,
            "split_events": self.split_events,
            "split_events_undelivered": self.split_events_undelivered,
            "passes": self.passes,
            "wall_seconds": self.wall_seconds,
            "steps_per_second": per(self.steps as f64),
            "sim_seconds": self.sim_seconds,
            "realtime_factor": per(self.sim_seconds),
            "positions_digest": self.positions_digest,
            "interrupted": self.interrupted,
        })
    }
}

struct Writers {
    model: Writer<ModelStream>,
    evolution: Writer<EvolutionStream>,
    splits: SplitSender,
    unions: Writer<UnionsStream>,
}

fn positions_digest(positions: impl Iterator<Item = common::payload::Position>) -> String {
    let mut h = blake3::Hasher::new();
    for p in positions {
        for c in p.to_array() {
            h.update(&c.to_le_bytes());
        }
    }
    h.finalize().to_hex().to_string()
}

/// Replays a verified recording on `opts.run` until its end (or forever with `looped`) or `stop`.
pub fn run(
    recording: &Recording,
    opts: &ReplayOptions,
    stop: &AtomicBool,
) -> Result<ReplaySummary, ReplayError> {
    let model = recording.model;
    let n = model.mass_count as usize;
    let masses = recording.masses();
    let node = opts.run.node("replay")?;
    let model_stream = Stream::<ModelStream>::open(&node, &opts.run)?;
    let evolution = Stream::<EvolutionStream>::open(&node, &opts.run)?;
    let unions_stream = Stream::<UnionsStream>::open(&node, &opts.run)?;
    let mut w = Writers {
        model: model_stream.writer(n)?,
        evolution: evolution.writer(n)?,
        splits: SplitSender::open(&node, &opts.run)?,
        unions: unions_stream.writer(n)?,
    };
    let mut sync = if opts.sync_frames > 0 {
        let acks = Stream::<FrameAckStream>::open(&node, &opts.run)?;
        Some(FrameSync::new(&acks, opts.sync_frames)?)
    } else {
        None
    };
    w.model.send_slice(model, masses)?;
    w.model.update_connections()?;
    tracing::info!(
        run = %opts.run,
        recording = %recording.path.display(),
        masses = n,
        frames = recording.frames,
        ?opts.pace,
        looped = opts.looped,
        "replay ready"
    );
    if !recording.manifest.complete {
        tracing::warn!(
            last_step = recording.manifest.last_step,
            "the recording is incomplete (its run ended without an end of run): the replay ends at its last step"
        );
    }
    let dt = model.time_step;
    let spf = u64::from(model.steps_per_frame.max(1));
    let span = (recording.step_range.1 / spf + 1) * spf;
    let total_events = recording.split_events;
    let evolution_messages =
        recording.channels[crate::recording::Kind::Evolution as usize].messages;
    let first_step = recording.step_range.0;
    // A resumed recording starts from its snapshot: its split events go on from the snapshot's
    // count, so a topology node downstream resynchronises from the first `unions` snapshot sent.
    let (start, first_sequence) = match recording.unions_snapshot() {
        Some((h, snapshot)) => (snapshot.to_vec(), h.split_events),
        None => (masses.iter().map(|m| m.initial_union).collect(), 0),
    };
    // Verified when the recording was opened (and every event below fits it, or is an error).
    let mut unions = Membership::new(start).unwrap_or_default();
    // Per mass, its position's index in a per-union sample: recomputed at the first such sample
    // after a split, so at the end it is the last sample's.
    let mut ranks: Vec<u32> = Vec::new();
    let mut ranks_stale;
    let mut last_positions = None;
    let mut summary = ReplaySummary {
        steps: 0,
        samples: 0,
        frames: 0,
        split_events: first_sequence,
        split_events_undelivered: 0,
        passes: 0,
        wall_seconds: 0.0,
        sim_seconds: 0.0,
        interrupted: false,
        positions_digest: String::new(),
    };
    let started = Instant::now();
    let mut ended = false;
    // The event count of the last split batch flagged FLAG_FRAME sent: a frame sample whose count
    // differs gets an empty one first (a recording cut short, or stopped between frame steps), so
    // the topology publishes that frame.
    let mut marked: Option<u64> = None;
    'passes: for pass in 0u64.. {
        summary.passes = pass + 1;
        let offset = pass * span;
        let mut evolution_index = 0u64;
        // A later pass sends no split batch (`unions` stays final, for its snapshots), but its
        // samples stored per union follow the membership of their time: this one, from the start.
        let mut layout = (pass > 0).then(|| recording.starting_membership());
        ranks_stale = true;
        for sample in recording.stored_samples() {
            match sample? {
                Sample::Splits(header, events) => {
                    let end = header.flags & FLAG_END_OF_RUN != 0;
                    if let Some(l) = layout.as_mut() {
                        // Verified at opening, and sent in the first pass.
                        events.iter().for_each(|e| l.apply(e));
                    }
                    ranks_stale |= !events.is_empty();
                    if pass > 0 || (end && opts.looped) {
                        continue;
                    }
                    for e in events.iter() {
                        if !unions.fits(e) {
                            return Err(ReplayError::Inconsistent {
                                sequence: e.sequence,
                                what: format!(
                                    "its masses are not all in union {} by then",
                                    e.union
                                ),
                            });
                        }
                        unions.apply(e);
                    }
                    w.splits.send_recorded(header, &events)?;
                    summary.split_events += events.len() as u64;
                    if header.flags & FLAG_FRAME != 0 {
                        marked = Some(summary.split_events);
                    }
                    if end {
                        ended = true;
                        break 'passes;
                    }
                }
                Sample::Evolution(header, positions) => {
                    evolution_index += 1;
                    let mut h: EvolutionHeader = header;
                    let stopping = stop.load(Ordering::Relaxed);
                    let last_of_file = evolution_index == evolution_messages;
                    if pass > 0 {
                        h.step += offset;
                        h.sim_time = h.step as f64 * dt;
                        h.split_events = total_events;
                    }
                    if opts.looped {
                        h.flags &= !FLAG_END_OF_RUN;
                    } else if last_of_file {
                        h.flags |= FLAG_END_OF_RUN | FLAG_FRAME;
                    }
                    if stopping {
                        summary.interrupted = true;
                        h.flags |= FLAG_END_OF_RUN | FLAG_FRAME;
                    }
                    if let Pace::Rate(rate) = opts.pace {
                        let due = h.step.saturating_sub(first_step) as f64 * dt / rate;
                        // In short slices: a stop request or a late joiner is served
                        // within 20 ms, however slow the rate.
                        while !stop.load(Ordering::Relaxed) {
                            let now = started.elapsed().as_secs_f64();
                            if due <= now {
                                break;
                            }
                            std::thread::sleep(Duration::from_secs_f64((due - now).min(0.02)));
                            w.model.update_connections()?;
                            w.evolution.update_connections()?;
                        }
                    }
                    let end = h.flags & FLAG_END_OF_RUN != 0;
                    let frame = h.flags & FLAG_FRAME != 0;
                    if frame && marked != Some(h.split_events) {
                        let header = SplitBatchHeader {
                            contract_version: CONTRACT_VERSION,
                            event_count: 0,
                            first_sequence: summary.split_events,
                            step: h.step,
                            flags: FLAG_FRAME,
                            reserved: 0,
                        };
                        w.splits.send_recorded(header, &[])?;
                        marked = Some(h.split_events);
                    }
                    let lay = layout.as_ref().unwrap_or(&unions);
                    let per_union = lay
                        .is_per_union(header.step, n, positions.len())
                        .map_err(|e| RecordingError::new(&recording.path, e))?;
                    if !per_union {
                        w.evolution.send_slice(h, &positions)?;
                    } else {
                        // Stored per union: each mass's position written straight into the
                        // sample, from its union's.
                        if ranks_stale {
                            lay.ranks(&mut ranks);
                            ranks_stale = false;
                        }
                        w.evolution
                            .send_with(h, n, |m| positions[ranks[m] as usize])?;
                    }
                    last_positions = Some(positions);
                    summary.samples += 1;
                    summary.steps = h.step;
                    if frame {
                        summary.frames += 1;
                        w.evolution.notify()?;
                        w.model.update_connections()?;
                        let uh = UnionsHeader {
                            contract_version: CONTRACT_VERSION,
                            mass_count: n as u32,
                            step: h.step,
                            split_events: h.split_events,
                            flags: 0,
                            reserved: 0,
                        };
                        w.unions.send_slice(uh, unions.union_of())?;
                        w.unions.notify()?;
                        if let Some(sync) = sync.as_mut() {
                            let mut keep_alive = || -> Result<(), StreamError> {
                                w.model.update_connections()?;
                                w.evolution.update_connections()?;
                                w.unions.update_connections()?;
                                w.splits.writer().update_connections()
                            };
                            sync.wait(h.step, opts.frame_timeout, stop, &mut keep_alive)?;
                        }
                    }
                    // A complete recording's own end batch follows; otherwise close the split
                    // stream here, as the physics does.
                    if end && (stopping || !recording.has_end_split_batch || opts.looped) {
                        let header = SplitBatchHeader {
                            contract_version: CONTRACT_VERSION,
                            event_count: 0,
                            first_sequence: summary.split_events,
                            step: h.step,
                            flags: FLAG_END_OF_RUN,
                            reserved: 0,
                        };
                        w.splits.send_recorded(header, &[])?;
                        ended = true;
                        break 'passes;
                    }
                }
            }
        }
        if !opts.looped {
            break;
        }
    }
    if !ended {
        // Defensive: a recording without a final sample still closes the split stream.
        let header = SplitBatchHeader {
            contract_version: CONTRACT_VERSION,
            event_count: 0,
            first_sequence: summary.split_events,
            step: summary.steps,
            flags: FLAG_END_OF_RUN,
            reserved: 0,
        };
        w.splits.send_recorded(header, &[])?;
    }
    summary.wall_seconds = started.elapsed().as_secs_f64();
    summary.sim_seconds = summary.steps.saturating_sub(first_step) as f64 * dt;
    summary.split_events_undelivered = w.splits.undelivered();
    summary.positions_digest = match last_positions.as_deref() {
        Some(x) if x.len() != n => positions_digest(ranks.iter().map(|&k| x[k as usize])),
        x => positions_digest(x.unwrap_or(&[]).iter().copied()),
    };
    tracing::info!(
        steps = summary.steps,
        frames = summary.frames,
        split_events = summary.split_events,
        wall_seconds = summary.wall_seconds,
        "replay done"
    );
    Ok(summary)
}

/// Why a recording's stored launch file cannot be used for `launch replay` without `--with`.
#[derive(Debug, thiserror::Error)]
#[error("{recording}: {problem}")]
pub struct StoredLaunchFileError {
    /// The recording.
    pub recording: String,
    /// What is wrong and what to do.
    pub problem: String,
}

/// Writes the launch file stored in a recording's manifest, made usable from `dir`:
/// `dir/replay-scenario.toml` holds the recorded scenario text and `dir/replay-launch.toml` the
/// recorded launch file with `[run] scenario` pointing at it, `out` and `record` removed (the
/// replay passes its own), and every stage `bin` given as a path made absolute against the
/// original launch file's folder (names are looked up as usual). Returns the launch file's path.
/// Both files stay in `dir` as a record of what was replayed.
pub fn stored_launch_file(
    recording: &std::path::Path,
    m: &Manifest,
    dir: &std::path::Path,
) -> Result<std::path::PathBuf, StoredLaunchFileError> {
    let err = |problem: String| StoredLaunchFileError {
        recording: recording.display().to_string(),
        problem,
    };
    if m.launch_file_text.is_empty() {
        return Err(err(
            "the recording stores no launch file: pass one with --with LAUNCH_FILE".into(),
        ));
    }
    if m.scenario_text.is_empty() {
        return Err(err(
            "the recording stores no scenario text: pass a launch file with --with LAUNCH_FILE"
                .into(),
        ));
    }
    let mut table: toml::Table = toml::from_str(&m.launch_file_text).map_err(|e| {
        err(format!(
            "the stored launch file ({}) does not parse: {}",
            m.launch_file_path,
            e.message()
        ))
    })?;
    std::fs::create_dir_all(dir)
        .map_err(|e| err(format!("cannot create {}: {e}", dir.display())))?;
    let dir = std::fs::canonicalize(dir)
        .map_err(|e| err(format!("cannot resolve {}: {e}", dir.display())))?;
    let scenario = dir.join("replay-scenario.toml");
    write_text(&scenario, &m.scenario_text)
        .map_err(|e| err(format!("cannot write {}: {e}", scenario.display())))?;
    let original_dir = std::path::Path::new(&m.launch_file_path)
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let Some(run) = table.get_mut("run").and_then(|r| r.as_table_mut()) else {
        return Err(err("the stored launch file has no [run] table".into()));
    };
    run.insert(
        "scenario".into(),
        toml::Value::String(scenario.display().to_string()),
    );
    run.remove("out");
    run.remove("record");
    run.remove("record_every_step");
    for stage in ["physics", "topology", "geometry"] {
        if let Some(bin) = table
            .get_mut(stage)
            .and_then(|s| s.as_table_mut())
            .and_then(|s| s.get_mut("bin"))
            && let Some(b) = bin.as_str()
            && b.contains('/')
            && !b.starts_with('/')
        {
            *bin = toml::Value::String(original_dir.join(b).display().to_string());
        }
    }
    let text = format!(
        "# The launch file stored in {} (from {}), made usable from here by `launch replay`.\n{}",
        recording.display(),
        m.launch_file_path,
        toml::to_string(&table).map_err(|e| err(format!("cannot write the launch file: {e}")))?
    );
    let path = dir.join("replay-launch.toml");
    write_text(&path, &text).map_err(|e| err(format!("cannot write {}: {e}", path.display())))?;
    Ok(path)
}

/// Writes `text` to `path` (for `launch replay` without `--with`).
fn write_text(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut f = std::fs::File::create(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}
