//! Producer gone: a watch on an upstream stream's writer that fails the wait it guards once the
//! writer has been gone for [`UPSTREAM_GRACE`], with one error, [`UpstreamGone`], for every stage
//! of this crate (`geometry-node` and `geometry-csv`).

use common::stream::{Stream, StreamSpec, UPSTREAM_GRACE, WriterWatch};
use std::time::Duration;

/// An upstream stream lost its writer while a stage waited on it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the {stream} stream {service} has had no writer for {grace:?} while waiting for {waiting_for} (did the upstream node exit?)"
)]
pub struct UpstreamGone {
    /// The stream's name ([`StreamSpec::NAME`]: `evolution`, `topology`, …).
    pub stream: &'static str,
    /// Its iceoryx2 service name.
    pub service: String,
    /// What the stage waited for.
    pub waiting_for: String,
    /// How long the stream had no writer.
    pub grace: Duration,
}

/// A stream's [`WriterWatch`] with the [`UPSTREAM_GRACE`] period, called from a wait loop.
#[derive(Debug, Clone)]
pub struct UpstreamWatch {
    watch: WriterWatch,
    /// Fail only once a writer has been seen (an upstream that may start after this stage).
    once_seen: bool,
}

impl Default for UpstreamWatch {
    fn default() -> Self {
        Self::new()
    }
}

impl UpstreamWatch {
    /// A watch that fails once the stream has had no writer for the grace period.
    pub fn new() -> Self {
        Self {
            watch: WriterWatch::new(UPSTREAM_GRACE),
            once_seen: false,
        }
    }

    /// A watch that fails only once a writer was seen and then gone for the grace period.
    pub fn once_seen() -> Self {
        Self {
            once_seen: true,
            ..Self::new()
        }
    }

    /// Whether the stream has had no writer for the grace period ([`WriterWatch::gone`]).
    pub fn gone<S: StreamSpec>(&mut self, stream: &Stream<S>) -> bool {
        self.watch.gone(stream) && (!self.once_seen || self.watch.seen_a_writer())
    }

    /// Fails with [`UpstreamGone`] once [`UpstreamWatch::gone`]; `waiting_for` says what the
    /// stage waited for (made only then).
    pub fn check<S: StreamSpec>(
        &mut self,
        stream: &Stream<S>,
        waiting_for: impl FnOnce() -> String,
    ) -> Result<(), UpstreamGone> {
        if self.gone(stream) {
            return Err(UpstreamGone {
                stream: S::NAME,
                service: stream.service_name().to_owned(),
                waiting_for: waiting_for(),
                grace: UPSTREAM_GRACE,
            });
        }
        Ok(())
    }
}
