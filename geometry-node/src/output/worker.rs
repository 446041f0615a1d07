//! [`Worker`]: one output thread, fed through a bounded queue, whose first error ends it.

use super::options::OutputError;

/// One output thread: its queue and its handle. Jobs of type `J` go in; the thread's result `T`
/// (or its first error) comes back from [`Worker::join`], or from the next [`Worker::send`] once
/// it has stopped. Dropped, it closes the queue and waits for the thread.
pub(super) struct Worker<J, T> {
    queue: Option<std::sync::mpsc::SyncSender<J>>,
    thread: Option<std::thread::JoinHandle<Result<T, OutputError>>>,
}

impl<J: Send + 'static, T: Send + 'static> Worker<J, T> {
    /// Starts thread `name`, which hands every job to `work` until `work` returns a result or
    /// the queue closes (at most `queue` jobs wait).
    pub(super) fn start(
        name: &str,
        queue: usize,
        mut work: impl FnMut(J) -> Result<Option<T>, OutputError> + Send + 'static,
    ) -> Result<Self, OutputError> {
        let (sender, jobs) = std::sync::mpsc::sync_channel::<J>(queue);
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || -> Result<T, OutputError> {
                for job in jobs {
                    if let Some(done) = work(job)? {
                        return Ok(done);
                    }
                }
                // Abandoned (an error elsewhere): dropping what `work` holds removes a partial
                // MCAP.
                Err(OutputError::Thread("was abandoned".into()))
            })
            .map_err(|e| OutputError::Thread(format!("cannot start: {e}")))?;
        Ok(Self {
            queue: Some(sender),
            thread: Some(thread),
        })
    }

    /// Queues `job`; `Err` with the thread's error if it has stopped.
    pub(super) fn send(&mut self, job: J) -> Result<(), OutputError> {
        if self.queue.as_ref().is_some_and(|q| q.send(job).is_ok()) {
            return Ok(());
        }
        match self.join() {
            Err(e) => Err(e),
            Ok(_) => Err(OutputError::Thread("already finished".into())),
        }
    }

    /// Closes the queue and waits for the thread's result.
    pub(super) fn join(&mut self) -> Result<T, OutputError> {
        drop(self.queue.take());
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(OutputError::Thread("panicked".into())),
            None => Err(OutputError::Thread("already finished".into())),
        }
    }
}

impl<J, T> Drop for Worker<J, T> {
    fn drop(&mut self) {
        drop(self.queue.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
