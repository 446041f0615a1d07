//! [`Background`]: the recording's writer on its own thread, fed through a bounded queue.

use super::error::RecordError;
use crate::recording::{KINDS, Manifest, RecordingError, RecordingWriter};
use common::UnionId;
use common::payload::{EvolutionHeader, SplitBatchHeader, SplitEvent, UnionsHeader};

/// Evolution samples copied and not yet written, at most (4.7 MB each on the paper's block).
pub const QUEUE_FRAMES: usize = 4;

/// What the writer thread is given to write, in file order.
enum Write {
    Unions(UnionsHeader, Vec<UnionId>),
    Splits(SplitBatchHeader, Vec<SplitEvent>),
    Evolution(EvolutionHeader, Vec<common::payload::Position>),
    Finish(Box<Manifest>),
}

/// What the writer thread hands back: the file's bytes, the per-channel counts and bytes, and the
/// evolution samples stored in per-union form.
type Written = (u64, [u64; KINDS], [u64; KINDS], u64);

/// A [`RecordingWriter`] on its own thread: writes are queued (bounded), position buffers come
/// back for reuse, and the first error ends the thread and is returned by [`Background::finish`]
/// (or by the next write).
pub(super) struct Background {
    queue: Option<std::sync::mpsc::SyncSender<Write>>,
    free: std::sync::mpsc::Receiver<Vec<common::payload::Position>>,
    thread: Option<std::thread::JoinHandle<Result<Written, RecordingError>>>,
    /// The recording, for messages.
    path: String,
}

impl Background {
    pub(super) fn start(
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
                            let per_union = writer.per_union_samples();
                            let file = writer.finish(&manifest)?;
                            return Ok((file, counts, bytes, per_union));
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

    pub(super) fn unions(
        &mut self,
        h: UnionsHeader,
        unions: Vec<UnionId>,
    ) -> Result<(), RecordError> {
        self.send(Write::Unions(h, unions))
    }

    pub(super) fn splits(
        &mut self,
        h: SplitBatchHeader,
        events: Vec<SplitEvent>,
    ) -> Result<(), RecordError> {
        self.send(Write::Splits(h, events))
    }

    /// Copies `positions` (into a reused buffer) and queues them.
    pub(super) fn evolution(
        &mut self,
        h: EvolutionHeader,
        positions: &[common::payload::Position],
    ) -> Result<(), RecordError> {
        let mut buf = self.free.try_recv().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(positions);
        self.send(Write::Evolution(h, buf))
    }

    pub(super) fn finish(mut self, manifest: Manifest) -> Result<Written, RecordError> {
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
