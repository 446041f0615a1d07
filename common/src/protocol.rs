//! The run protocol's moving parts that every producer or consumer needs the same way
//! (ARCHITECTURE.md, "The run protocol"): split batching with sequence numbers, frame
//! acknowledgements, and the producer's wait for them on frame steps.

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

    /// Sends the events dated `step`; `flags` go on the last batch ([`FLAG_END_OF_RUN`] closes the
    /// stream, and is the only reason to send an empty batch). Notifies readers once.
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
    fn split_sender_numbers_batches_without_gaps() {
        let run = RunId::unique("split");
        {
            let node = run.node("t").unwrap();
            let splits = Stream::<SplitStream>::open(&node, &run).unwrap();
            let reader = splits.reader().unwrap();
            let mut sender = SplitSender::open(&node, &run).unwrap();
            let events = vec![SplitEvent::default(); SPLIT_BATCH_CAPACITY + 10];
            sender.send(5, &events, 0).unwrap();
            sender.send(6, &[], 0).unwrap();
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
                    (n, 10, 5, 0),
                    (n + 10, 0, 7, FLAG_END_OF_RUN)
                ]
            );
            assert_eq!((sender.sent(), sender.undelivered()), (n + 10, 0));
        }
        remove_leftovers(&run);
    }
}
