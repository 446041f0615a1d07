//! The run protocol's moving parts that every producer or consumer needs the same way
//! (ARCHITECTURE.md, "The run protocol"): split batching with sequence numbers, frame
//! acknowledgements, and the producer's wait for them on frame steps.

#[cfg(test)]
use crate::payload::FLAG_FRAME;
use crate::payload::{CONTRACT_VERSION, FLAG_END_OF_RUN, FrameAck, SplitBatchHeader, SplitEvent};
use crate::run::RunId;
use crate::stream::{
    FrameAckStream, Reader, SPLIT_BATCH_CAPACITY, SplitStream, Stream, StreamError, Writer,
};
use core::time::Duration;
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::prelude::{Node, ipc};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Sends split events in batches of at most [`SPLIT_BATCH_CAPACITY`], numbering them from 0 without
/// gaps, and counts (never hides) events no reader took. Every batch goes through
/// [`Stream::send_lossless`]: when no reader took it but one is attached (not yet connected), it
/// is retried for a bounded time (see there for what this does not cover).
#[derive(Debug)]
pub struct SplitSender {
    stream: Stream<SplitStream>,
    writer: Writer<SplitStream>,
    sent: u64,
    undelivered: u64,
    warned: bool,
}

impl SplitSender {
    /// Opens the split stream of `run` on `node` and a writer sized for [`SPLIT_BATCH_CAPACITY`].
    pub fn open(node: &Node<ipc::Service>, run: &RunId) -> Result<Self, StreamError> {
        let stream = Stream::<SplitStream>::open(node, run)?;
        let writer = stream.writer(SPLIT_BATCH_CAPACITY)?;
        Ok(Self {
            stream,
            writer,
            sent: 0,
            undelivered: 0,
            warned: false,
        })
    }

    /// Sends the events dated `step`; `flags` go on the last batch ([`FLAG_FRAME`](crate::payload::FLAG_FRAME)
    /// marks a frame step, [`FLAG_END_OF_RUN`] closes the stream; they are the only reasons to send
    /// an empty batch). Notifies readers once.
    pub fn send(
        &mut self,
        step: u64,
        events: &[SplitEvent],
        flags: u32,
    ) -> Result<(), StreamError> {
        if events.is_empty() {
            if flags != 0 {
                self.batch(self.header(step, 0, flags), |_| SplitEvent::default())?;
                self.writer.notify()?;
            }
            return Ok(());
        }
        let mut chunks = events.chunks(SPLIT_BATCH_CAPACITY).peekable();
        while let Some(chunk) = chunks.next() {
            let f = if chunks.peek().is_none() { flags } else { 0 };
            let first = self.sent;
            self.batch(self.header(step, chunk.len(), f), |i| {
                let mut e = chunk[i];
                e.sequence = first + i as u64;
                e
            })?;
        }
        self.writer.notify()?;
        Ok(())
    }

    /// Sends one batch as it was recorded (a replay): its header and events unchanged, numbering
    /// included (the header's `event_count` is `events.len()`); the next [`SplitSender::send`]
    /// numbers on from it. Notifies readers.
    pub fn send_recorded(
        &mut self,
        header: SplitBatchHeader,
        events: &[SplitEvent],
    ) -> Result<(), StreamError> {
        let header = SplitBatchHeader {
            event_count: events.len() as u32,
            ..header
        };
        self.sent = header.first_sequence;
        self.batch(header, |i| events[i])?;
        self.writer.notify()?;
        Ok(())
    }

    fn header(&self, step: u64, len: usize, flags: u32) -> SplitBatchHeader {
        SplitBatchHeader {
            contract_version: CONTRACT_VERSION,
            event_count: len as u32,
            first_sequence: self.sent,
            step,
            flags,
            reserved: 0,
        }
    }

    /// Sends `header.event_count` events made by `event(i)`, counting them undelivered if no
    /// reader took them.
    fn batch(
        &mut self,
        header: SplitBatchHeader,
        mut event: impl FnMut(usize) -> SplitEvent,
    ) -> Result<(), StreamError> {
        let len = header.event_count as usize;
        let writer = &self.writer;
        let delivered = match self
            .stream
            .send_lossless(|| writer.send_with(header, len, &mut event))
        {
            Ok(n) => n > 0,
            Err(StreamError::Undelivered { .. }) => false,
            Err(e) => return Err(e),
        };
        if !delivered && len > 0 {
            self.undelivered += len as u64;
            if !self.warned {
                self.warned = true;
                tracing::warn!(
                    step = header.step,
                    first_sequence = header.first_sequence,
                    "split events not taken by any reader; readers resynchronise from the unions snapshot (counted as undelivered)"
                );
            }
        }
        self.sent = header.first_sequence + len as u64;
        Ok(())
    }

    /// Events sent so far: the sequence number of the next one.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Events no reader took (each counted once).
    pub fn undelivered(&self) -> u64 {
        self.undelivered
    }

    /// The writer, e.g. to update its connections while idle.
    pub fn writer(&self) -> &Writer<SplitStream> {
        &self.writer
    }
}

/// Acknowledges frame step `step` (with [`FLAG_END_OF_RUN`]: this consumer leaves) and notifies.
pub fn send_frame_ack(
    writer: &Writer<FrameAckStream>,
    step: u64,
    flags: u32,
) -> Result<(), StreamError> {
    let header = FrameAck {
        contract_version: CONTRACT_VERSION,
        flags,
        step,
    };
    writer.send_slice(header, &[])?;
    writer.notify()?;
    Ok(())
}

/// A live frame consumer's sampling rule: at most one frame per frame period of *simulated* time
/// (or per longer period, a multiple of it, such as the geometry's `--every`).
///
/// A live consumer polls the latest positions at most every [`LIVE_PERIOD`] of wall time; of what
/// it finds, it builds a frame only for a step in a period (`step / period`) later than its last
/// frame's, or for the run's last sample. So when the physics falls behind the
/// clock the consumer builds fewer frames, never more, and never takes CPU from the physics for
/// positions that belong to a frame it already has; when the physics keeps the clock, the wall
/// period sets the pace.
#[derive(Debug, Clone)]
pub struct LiveSampler {
    period: u64,
    /// The last frame's step.
    last: Option<u64>,
    built: u64,
    skipped: u64,
}

/// The wall-clock period of live frames (50 Hz).
pub const LIVE_PERIOD: Duration = Duration::from_millis(20);

impl LiveSampler {
    /// A sampler of one frame per `period` steps (the model's steps per frame, or a multiple of
    /// it; 0 counts as 1).
    pub fn new(period: u64) -> Self {
        Self {
            period: period.max(1),
            last: None,
            built: 0,
            skipped: 0,
        }
    }

    /// Whether the sample of `step` (`end`: it ends the run) gets a frame. Counts it built if so,
    /// and counts the frame steps passed over since the last frame as skipped.
    pub fn take(&mut self, step: u64, end: bool) -> bool {
        let period = step / self.period;
        let take = match self.last {
            None => true,
            Some(last) => period > last / self.period || (end && step > last),
        };
        if take {
            let since = self.last.map_or(0, |l| l / self.period + 1);
            self.skipped += period.saturating_sub(since);
            self.built += 1;
            self.last = Some(step);
        }
        take
    }

    /// Frames built.
    pub fn built(&self) -> u64 {
        self.built
    }

    /// Periods' first steps (`k · period`) passed over without a frame.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

/// The physics' pace as a consumer sees it (wall clock).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pace {
    /// Physics steps per wall second.
    pub steps_per_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
}

/// Measures the physics' [`Pace`] from the (step, simulated time) pairs a consumer sees, smoothed
/// exponentially with a time constant of [`PACE_SMOOTHING`].
#[derive(Debug, Default, Clone)]
pub struct PaceMeter {
    last: Option<(u64, f64, Instant)>,
    pace: Option<Pace>,
}

/// Time constant of [`PaceMeter`]'s smoothing.
pub const PACE_SMOOTHING: Duration = Duration::from_millis(500);

impl PaceMeter {
    /// Takes the sample of `step` at simulated time `sim_time`, seen at `now`; returns the pace so
    /// far (`None` until two samples are apart in wall time).
    pub fn sample(&mut self, step: u64, sim_time: f64, now: Instant) -> Option<Pace> {
        if let Some((s0, t0, w0)) = self.last {
            let wall = now.duration_since(w0).as_secs_f64();
            if wall <= 0.0 || step < s0 {
                return self.pace;
            }
            let sample = Pace {
                steps_per_s: (step - s0) as f64 / wall,
                realtime_factor: (sim_time - t0) / wall,
            };
            let a = 1.0 - (-wall / PACE_SMOOTHING.as_secs_f64()).exp();
            self.pace = Some(match self.pace {
                None => sample,
                Some(p) => Pace {
                    steps_per_s: p.steps_per_s + a * (sample.steps_per_s - p.steps_per_s),
                    realtime_factor: p.realtime_factor
                        + a * (sample.realtime_factor - p.realtime_factor),
                },
            });
        }
        self.last = Some((step, sim_time, now));
        self.pace
    }

    /// The pace so far.
    pub fn pace(&self) -> Option<Pace> {
        self.pace
    }
}

/// Frame consumers did not acknowledge a frame step in time.
#[derive(Debug, thiserror::Error)]
pub enum FrameWaitError {
    /// The deadline passed.
    #[error(
        "frame step {step}: {acked} of {needed} frame consumers acknowledged within {timeout:?} (--sync-frames)"
    )]
    Timeout {
        /// The frame step.
        step: u64,
        /// Consumers that acknowledged it.
        acked: usize,
        /// Consumers waited for.
        needed: usize,
        /// The deadline.
        timeout: Duration,
    },
    /// The acknowledgement stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
}

#[derive(Debug)]
struct Consumer {
    id: UniquePublisherId,
    acked: u64,
    left: bool,
}

/// The producer's side of offline back-pressure: on a frame step, wait until `needed` distinct
/// consumers (told apart by their publisher id) acknowledged a step ≥ it. A consumer that sent
/// [`FLAG_END_OF_RUN`] is no longer waited for.
#[derive(Debug)]
pub struct FrameSync {
    reader: Reader<FrameAckStream>,
    needed: usize,
    consumers: Vec<Consumer>,
}

impl FrameSync {
    /// Opens the acknowledgement reader; `needed` consumers are waited for on each frame step.
    pub fn new(acks: &Stream<FrameAckStream>, needed: usize) -> Result<Self, StreamError> {
        Ok(Self {
            reader: acks.reader()?,
            needed,
            consumers: Vec::with_capacity(needed + 2),
        })
    }

    fn drain(&mut self) -> Result<(), StreamError> {
        while let Some(sample) = self.reader.receive()? {
            let id = sample.header().publisher_id();
            let ack = *sample.user_header();
            let i = match self.consumers.iter().position(|c| c.id == id) {
                Some(i) => i,
                None => {
                    self.consumers.push(Consumer {
                        id,
                        acked: 0,
                        left: false,
                    });
                    self.consumers.len() - 1
                }
            };
            let c = &mut self.consumers[i];
            c.acked = c.acked.max(ack.step);
            c.left |= ack.flags & FLAG_END_OF_RUN != 0;
        }
        Ok(())
    }

    /// (acknowledged, needed) for `step`.
    pub fn status(&self, step: u64) -> (usize, usize) {
        let left = self.consumers.iter().filter(|c| c.left).count();
        let acked = self
            .consumers
            .iter()
            .filter(|c| !c.left && c.acked >= step)
            .count();
        (acked, self.needed.saturating_sub(left))
    }

    /// Waits for the acknowledgements of `step`, or until `stop` is set. `keep_alive` runs on every
    /// round: the producer updates its writers' connections there, so a consumer that joins while
    /// we wait gets the model and the frame from history.
    pub fn wait(
        &mut self,
        step: u64,
        timeout: Duration,
        stop: &AtomicBool,
        keep_alive: &mut dyn FnMut() -> Result<(), StreamError>,
    ) -> Result<(), FrameWaitError> {
        let started = Instant::now();
        loop {
            keep_alive()?;
            self.drain()?;
            let (acked, needed) = self.status(step);
            if acked >= needed || stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            let elapsed = started.elapsed();
            if elapsed >= timeout {
                return Err(FrameWaitError::Timeout {
                    step,
                    acked,
                    needed,
                    timeout,
                });
            }
            self.reader
                .wait((timeout - elapsed).min(Duration::from_millis(20)))?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::remove_leftovers;
    use crate::stream::{SplitStream, Stream};

    #[test]
    fn the_pace_meter_follows_the_samples_and_smooths_them() {
        let mut m = PaceMeter::default();
        let t0 = Instant::now();
        assert_eq!(m.sample(0, 0.0, t0), None);
        // 1050 steps (1 simulated second) in one wall second.
        let p = m.sample(1050, 1.0, t0 + Duration::from_secs(1)).unwrap();
        assert!((p.steps_per_s - 1050.0).abs() < 1e-9 && (p.realtime_factor - 1.0).abs() < 1e-9);
        // Then twice as fast for 10 ms: the smoothed figure moves only part of the way.
        let p = m
            .sample(1071, 1.02, t0 + Duration::from_millis(1010))
            .unwrap();
        assert!(p.steps_per_s > 1050.0 && p.steps_per_s < 1100.0, "{p:?}");
        // A sample from the past (a restarted producer) changes nothing.
        assert_eq!(m.sample(5, 0.0, t0 + Duration::from_millis(1020)), Some(p));
        assert_eq!(m.pace(), Some(p));
    }

    #[test]
    fn frame_sync_counts_distinct_consumers_and_lets_leavers_go() {
        let run = RunId::unique("sync");
        {
            let node = run.node("t").unwrap();
            let acks = Stream::<FrameAckStream>::open(&node, &run).unwrap();
            let mut sync = FrameSync::new(&acks, 2).unwrap();
            let a = acks.writer(0).unwrap();
            let b = acks.writer(0).unwrap();
            let stop = AtomicBool::new(false);
            let mut rounds = 0;
            let mut keep = || {
                rounds += 1;
                Ok(())
            };
            send_frame_ack(&a, 21, 0).unwrap();
            // One of two consumers: the wait must time out and say so.
            let e = sync
                .wait(21, Duration::from_millis(60), &stop, &mut keep)
                .unwrap_err();
            assert!(e.to_string().contains("1 of 2"), "{e}");
            send_frame_ack(&b, 42, 0).unwrap();
            sync.wait(21, Duration::from_secs(5), &stop, &mut keep)
                .unwrap();
            assert_eq!(sync.status(42), (1, 2));
            // `a` leaves: only `b` is waited for from now on.
            send_frame_ack(&a, 21, FLAG_END_OF_RUN).unwrap();
            sync.wait(42, Duration::from_secs(5), &stop, &mut keep)
                .unwrap();
            assert_eq!(sync.status(42), (1, 1));
            assert!(rounds >= 3);
        }
        remove_leftovers(&run);
    }

    #[test]
    fn live_sampler_takes_one_frame_per_frame_period_at_most() {
        // A physics slower than the clock: five polls land in frame period 0 or 1, steps 3 to 40
        // (spf 21); only the first sample of each period gets a frame.
        let mut s = LiveSampler::new(21);
        let taken: Vec<u64> = [0, 3, 9, 20, 21, 22, 40, 41]
            .into_iter()
            .filter(|&step| s.take(step, false))
            .collect();
        assert_eq!(taken, vec![0, 21]);
        assert_eq!((s.built(), s.skipped()), (2, 0));
        // A jump over three periods (a slow frame): one frame, two frame steps skipped.
        assert!(s.take(90, false));
        assert_eq!((s.built(), s.skipped()), (3, 2));
        // Repeated or older samples never give a frame; the last sample always does, once.
        assert!(!s.take(90, false));
        assert!(!s.take(95, false));
        assert!(s.take(100, true));
        assert!(!s.take(100, true));
        assert_eq!((s.built(), s.skipped()), (4, 2));
    }

    #[test]
    fn live_sampler_keeps_every_frame_of_a_physics_on_time() {
        // Polled every 21 steps or so, with jitter: every frame period gets exactly one frame.
        let mut s = LiveSampler::new(21);
        let mut step = 0u64;
        for i in 0..150u64 {
            assert!(s.take(step, false), "step {step}");
            step = (i + 1) * 21 + (i * 7) % 20;
        }
        assert_eq!((s.built(), s.skipped()), (150, 0));
    }

    #[test]
    fn split_sender_numbers_batches_without_gaps() {
        let run = RunId::unique("split");
        {
            let node = run.node("t").unwrap();
            let splits = Stream::<SplitStream>::open(&node, &run).unwrap();
            let reader = splits.reader().unwrap();
            let mut sender = SplitSender::open(&node, &run).unwrap();
            let events = vec![SplitEvent::default(); SPLIT_BATCH_CAPACITY + 10];
            sender.send(5, &events, FLAG_FRAME).unwrap();
            sender.send(6, &[], 0).unwrap();
            sender.send(7, &[], FLAG_FRAME).unwrap();
            sender.send(7, &[], FLAG_END_OF_RUN).unwrap();
            let mut seen = Vec::new();
            while let Some(b) = reader.receive().unwrap() {
                let h = *b.user_header();
                seen.push((h.first_sequence, h.event_count, h.step, h.flags));
                for (i, e) in b.payload().iter().enumerate() {
                    assert_eq!(e.sequence, h.first_sequence + i as u64);
                }
            }
            let n = SPLIT_BATCH_CAPACITY as u64;
            assert_eq!(
                seen,
                vec![
                    (0, n as u32, 5, 0),
                    (n, 10, 5, FLAG_FRAME),
                    (n + 10, 0, 7, FLAG_FRAME),
                    (n + 10, 0, 7, FLAG_END_OF_RUN)
                ]
            );
            assert_eq!((sender.sent(), sender.undelivered()), (n + 10, 0));
        }
        remove_leftovers(&run);
    }
}
