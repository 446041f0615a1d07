//! Telling when a stream's producer is gone ([`WriterWatch`]), and the one error every consumer
//! reports then ([`UpstreamGone`]).

use super::service::Stream;
use super::spec::StreamSpec;
use core::fmt::Debug;
use core::time::Duration;

/// How long the consumers wait without a writer on the stream they read before they take the
/// producer for gone (it exited without an end of run, failed, or was killed).
pub const UPSTREAM_GRACE: Duration = Duration::from_secs(10);

/// How often a [`WriterWatch`] has dead processes' ports removed from its stream.
pub const DEAD_NODE_CHECK: Duration = Duration::from_secs(1);

/// Tells when a stream's writer is gone for good: it has had no writer for a grace period. A writer
/// whose process died (killed, say) counts as gone: about once every [`DEAD_NODE_CHECK`] the watch
/// first has iceoryx2 remove dead processes' ports from the stream ([`Stream::forget_dead_nodes`]),
/// rather than count on another process of the run to trigger that clean-up. A consumer calls
/// [`WriterWatch::gone`] from its wait loop.
#[derive(Debug, Clone)]
pub struct WriterWatch {
    grace: Duration,
    none_since: Option<std::time::Instant>,
    checked: Option<std::time::Instant>,
    seen: bool,
    once_seen: bool,
}

impl WriterWatch {
    /// A watch that reports a writer gone after `grace` without one.
    pub fn new(grace: Duration) -> Self {
        Self {
            grace,
            none_since: None,
            checked: None,
            seen: false,
            once_seen: false,
        }
    }

    /// A watch whose [`WriterWatch::check`] fails only once a writer was seen and then gone for
    /// `grace` (an upstream that may start after its consumer).
    pub fn once_seen(grace: Duration) -> Self {
        Self {
            once_seen: true,
            ..Self::new(grace)
        }
    }

    /// Whether `stream` has had no (live) writer for the grace period, counted from the first call
    /// that found none.
    pub fn gone<S: StreamSpec>(&mut self, stream: &Stream<S>) -> bool {
        let now = std::time::Instant::now();
        if self
            .checked
            .is_none_or(|t| now.duration_since(t) >= DEAD_NODE_CHECK)
        {
            stream.forget_dead_nodes();
            self.checked = Some(now);
        }
        if stream.writer_count() > 0 {
            self.seen = true;
            self.none_since = None;
            return false;
        }
        now.duration_since(*self.none_since.get_or_insert(now)) > self.grace
    }

    /// Whether a writer was seen by some call of [`WriterWatch::gone`].
    pub fn seen_a_writer(&self) -> bool {
        self.seen
    }

    /// [`WriterWatch::gone`] as the one error every consumer reports: `Err` once `stream` has had
    /// no live writer for the grace period (after one was seen, for a [`WriterWatch::once_seen`]
    /// watch); `waiting_for` says what the consumer waited for (made only then).
    pub fn check<S: StreamSpec>(
        &mut self,
        stream: &Stream<S>,
        waiting_for: impl FnOnce() -> String,
    ) -> Result<(), UpstreamGone> {
        if self.gone(stream) && (!self.once_seen || self.seen) {
            Err(UpstreamGone {
                stream: S::NAME,
                service: stream.service_name().to_owned(),
                grace: self.grace,
                waiting_for: waiting_for(),
            })
        } else {
            Ok(())
        }
    }
}

/// A stream's producer is gone before the end of the run: the stream has had no live writer for
/// the grace period (the producer exited without an end of run, failed, or was killed). Every
/// consumer reports it in these words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the {stream} stream {service} has had no writer for {grace:?} while waiting for {waiting_for} (did the upstream node exit?)"
)]
pub struct UpstreamGone {
    /// The stream's name ([`StreamSpec::NAME`]).
    pub stream: &'static str,
    /// Its iceoryx2 service name.
    pub service: String,
    /// How long it had no writer.
    pub grace: Duration,
    /// What the consumer was waiting for, e.g. `the frame of step 42`.
    pub waiting_for: String,
}
