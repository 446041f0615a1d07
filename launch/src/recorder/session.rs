//! The recording in progress ([`Session`]): split batches kept until the evolution sample of
//! their step, the start (whole, or resumed from a `unions` snapshot), the frame accounting; and
//! [`record`], the loop that feeds it until the end of run, a signal, or the producer's
//! departure, then finishes the file.

use super::background::Background;
use super::error::RecordError;
use super::streams::Streams;
use super::summary::RecordSummary;
use crate::recording::{Manifest, RecordingWriter, hex};
use common::UnionId;
use common::payload::{
    EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, ModelHeader, SplitBatchHeader, SplitEvent,
    UnionsHeader,
};
use common::protocol::send_frame_ack;
use common::stream::{UPSTREAM_GRACE, WriterWatch};
use std::collections::VecDeque;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long the recorder waits for split events an evolution sample counts, or for the end-of-run
/// split batch after the last sample.
pub const SPLIT_WAIT: Duration = Duration::from_secs(10);
const POLL: Duration = Duration::from_millis(20);

/// The recording in progress: what is pending, what was received and written, and where it
/// started.
struct Session<'a> {
    /// The streams it reads, and the acknowledgements it sends.
    streams: &'a Streams,
    /// The writer thread.
    writer: Background,
    /// The run's model header.
    model: ModelHeader,
    /// Split batches received and not yet written, in order.
    pending: VecDeque<(SplitBatchHeader, Vec<SplitEvent>)>,
    /// Events received (written or pending): the sequence the next batch must start at, once
    /// the recording has started.
    received: u64,
    /// The step the recording starts at, once its first frame step is written (0, or later for
    /// a resumed recording).
    first_step: Option<u64>,
    /// The end-of-run split batch is received.
    end_batch: bool,
    /// Frame steps written.
    frames: u64,
    /// Frame steps not seen.
    frames_missed: u64,
    /// The last frame step written (or the one before the first).
    last_frame: Option<u64>,
    /// Step of the last evolution sample written.
    last_step: u64,
}

impl Session<'_> {
    fn drain_splits(&mut self) -> Result<(), RecordError> {
        while let Some(sample) = self.streams.split_reader.receive()? {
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
            if let Some(sample) = self.streams.unions_reader.latest()? {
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
            self.streams.unions_reader.wait(Duration::from_millis(5))?;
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
            self.streams.split_reader.wait(Duration::from_millis(5))?;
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
            send_frame_ack(&self.streams.acks, h.step, 0)?;
        }
        Ok(end)
    }
}

/// Records from `streams` to `out` until the end of run, `stop`, or the producer's departure;
/// finishes `manifest` with the figures and the file with it. Returns the summary.
pub(super) fn record(
    out: &Path,
    every_step: bool,
    streams: &Streams,
    mut manifest: Manifest,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    let started = Instant::now();
    let mut writer = RecordingWriter::create(out)?;
    // The model, from history.
    let model = loop {
        if let Some(sample) = streams.model_reader.receive()? {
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
        streams.model_reader.wait(POLL)?;
    };
    let Some(model) = model else {
        // Stopped before the run began: nothing worth keeping.
        drop(writer);
        return Err(RecordError::BadSample {
            stream: "model",
            what: "stopped before the model arrived: nothing recorded".into(),
        });
    };
    let mut session = Session {
        streams,
        writer: Background::start(writer, model.time_step, out.display().to_string())?,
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
    let poll = if every_step {
        Duration::from_millis(1)
    } else {
        POLL
    };
    loop {
        session.drain_splits()?;
        if streams.evolution_reader.has_samples() {
            if let Some(sample) = streams.evolution_reader.latest()? {
                let h = *sample.user_header();
                if session.evolution(h, sample.payload(), every_step)? {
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
        if let Err(gone) = upstream.check(&streams.evolution, || "the next step".to_owned()) {
            tracing::warn!("{gone}: finishing the recording as incomplete");
            break;
        }
        streams.evolution_reader.wait(poll)?;
    }
    if complete {
        // The producer sends the end-of-run split batch right after its last sample.
        let t0 = Instant::now();
        while !session.end_batch && t0.elapsed() < SPLIT_WAIT && !stop.load(Ordering::Relaxed) {
            session.drain_splits()?;
            if !session.end_batch {
                streams.split_reader.wait(Duration::from_millis(5))?;
            }
        }
        if !session.end_batch {
            tracing::warn!("no end-of-run split batch arrived; the replay will add one");
        }
    } else {
        session.drain_splits()?;
    }
    session.flush(None)?;
    // A stopped physics still sends an end of run, at the step it stopped at. When the recorder
    // was told to stop too (the launcher stops every node on Ctrl-C), that run was cut short: the
    // recording must not say it is complete.
    if complete && stop.load(Ordering::Relaxed) {
        tracing::warn!(
            last_step = session.last_step,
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
    manifest.frames = session.frames;
    manifest.split_events = session.received;
    manifest.last_step = session.last_step;
    manifest.frames_missed = session.frames_missed;
    manifest.first_step = session.first_step.unwrap_or(0);
    if !manifest.scenario_text.is_empty()
        && blake3::hash(manifest.scenario_text.as_bytes()).as_bytes() != &model.scenario_digest
    {
        tracing::warn!(
            scenario = manifest.scenario_path,
            "the scenario file's digest differs from the model's: was it edited during the run?"
        );
    }
    if session.frames_missed > 0 {
        tracing::warn!(
            missed = session.frames_missed,
            "frame steps were not recorded (was the physics run with --sync-frames counting the recorder?)"
        );
    }
    let (file_bytes, messages, message_bytes, evolution_per_union) =
        session.writer.finish(manifest)?;
    let summary = RecordSummary {
        path: out.to_path_buf(),
        file_bytes,
        messages,
        message_bytes,
        evolution_per_union,
        frames: session.frames,
        frames_missed: session.frames_missed,
        split_events: session.received,
        complete,
        interrupted,
        first_step: session.first_step.unwrap_or(0),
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
