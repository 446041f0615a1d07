//! The reading end of a stream ([`Reader`]) and the samples it receives ([`Received`]).

use super::error::StreamError;
use super::spec::StreamSpec;
use crate::payload::{CONTRACT_VERSION, Versioned};
use core::fmt::Debug;
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

/// A received sample: a zero-copy view into the writer's shared memory, released on drop.
pub type Received<S> =
    Sample<ipc::Service, [<S as StreamSpec>::Payload], <S as StreamSpec>::Header>;

/// The reading end of a stream.
pub struct Reader<S: StreamSpec> {
    pub(super) service: String,
    pub(super) subscriber: Subscriber<ipc::Service, [S::Payload], S::Header>,
    pub(super) listener: Listener<ipc::Service>,
}

impl<S: StreamSpec> Debug for Reader<S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Reader")
            .field("service", &self.service)
            .finish()
    }
}

impl<S: StreamSpec> Reader<S> {
    /// The next sample, if any, after checking its contract version.
    pub fn receive(&self) -> Result<Option<Received<S>>, StreamError> {
        let sample = self.subscriber.receive().map_err(|e| StreamError::Io {
            service: self.service.clone(),
            op: "receive",
            reason: format!("{e:?}"),
        })?;
        if let Some(s) = &sample {
            let found = s.user_header().contract_version();
            if found != CONTRACT_VERSION {
                return Err(StreamError::SampleVersion {
                    service: self.service.clone(),
                    found,
                    expected: CONTRACT_VERSION,
                });
            }
        }
        Ok(sample)
    }

    /// The newest queued sample, dropping older ones.
    pub fn latest(&self) -> Result<Option<Received<S>>, StreamError> {
        let mut latest = None;
        while self.has_samples() {
            // Release the older sample before taking the next: a reader may hold only
            // `QOS.borrowed` samples at once.
            drop(latest.take());
            latest = self.receive()?;
        }
        Ok(latest)
    }

    /// Waits up to `timeout` for a wake-up from a writer. Returns whether one arrived. Wake-ups are
    /// coalesced: after one, drain with [`Reader::receive`] until it returns `None`.
    ///
    /// A signal that interrupts the wait counts as a wake-up: the caller's loop checks its
    /// termination flag next.
    pub fn wait(&self, timeout: Duration) -> Result<bool, StreamError> {
        use iceoryx2::port::listener::ListenerWaitError;
        let mut woke = false;
        match self.listener.timed_wait(|_| woke = true, timeout) {
            Ok(_) => {}
            Err(ListenerWaitError::InterruptSignal) => return Ok(true),
            Err(e) => {
                return Err(StreamError::Io {
                    service: self.service.clone(),
                    op: "wait",
                    reason: format!("{e:?}"),
                });
            }
        }
        // Swallow the other coalesced activations so the next wait blocks again.
        let _ = self.listener.try_wait(|_| woke = true);
        Ok(woke)
    }

    /// The event listener, to attach to a `WaitSet` with other streams.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Whether samples are queued.
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }
}
