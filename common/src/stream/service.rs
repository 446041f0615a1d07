//! Opening a stream ([`Stream::open`]): the publish-subscribe and event services of one stream of
//! a run, created or opened with the same shape by every process, and the contract-version check.

use super::error::StreamError;
use super::reader::Reader;
use super::spec::{CONTRACT_ATTRIBUTE, SPLIT_SEND_TIMEOUT, StreamSpec};
use super::writer::{PAYLOAD_ALIGNMENT, Writer};
use crate::payload::CONTRACT_VERSION;
use crate::run::RunId;
use core::fmt::Debug;
use core::time::Duration;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};

/// An opened stream: its publish-subscribe and event services.
pub struct Stream<S: StreamSpec> {
    service: String,
    pubsub: publish_subscribe::PortFactory<ipc::Service, [S::Payload], S::Header>,
    event: event::PortFactory<ipc::Service>,
}

impl<S: StreamSpec> Debug for Stream<S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Stream")
            .field("service", &self.service)
            .finish()
    }
}

fn contract_attribute(version: u32) -> Result<(AttributeKey, AttributeValue), String> {
    let key = AttributeKey::try_from(CONTRACT_ATTRIBUTE).map_err(|e| format!("{e:?}"))?;
    let value =
        AttributeValue::try_from(version.to_string().as_str()).map_err(|e| format!("{e:?}"))?;
    Ok((key, value))
}

impl<S: StreamSpec> Stream<S> {
    /// Opens (or creates) the stream of `run` on `node`.
    pub fn open(node: &Node<ipc::Service>, run: &RunId) -> Result<Self, StreamError> {
        Self::open_as_version(node, run, CONTRACT_VERSION)
    }

    /// Opens the stream claiming another contract version. Only for tests of the version check.
    #[doc(hidden)]
    pub fn open_as_version(
        node: &Node<ipc::Service>,
        run: &RunId,
        version: u32,
    ) -> Result<Self, StreamError> {
        let service = run.service_name(S::NAME);
        let open_err = |reason: String| StreamError::Open {
            service: service.clone(),
            reason,
        };
        let name = ServiceName::new(&service).map_err(|e| open_err(format!("{e:?}")))?;
        let (key, value) = contract_attribute(version).map_err(open_err)?;
        let verifier = AttributeVerifier::new()
            .require(&key, &value)
            .map_err(|e| open_err(format!("{e:?}")))?;
        let q = S::QOS;
        // Cache-line aligned payloads: writers may fill them with streaming stores, and no element
        // row straddles a line needlessly.
        let alignment = Alignment::new(PAYLOAD_ALIGNMENT)
            .ok_or_else(|| open_err("payload alignment is not a power of two".to_owned()))?;
        let pubsub = node
            .service_builder(&name)
            .publish_subscribe::<[S::Payload]>()
            .payload_alignment(alignment)
            .user_header::<S::Header>()
            .enable_safe_overflow(q.safe_overflow)
            .history_size(q.history)
            .subscriber_max_buffer_size(q.buffer)
            .subscriber_max_borrowed_samples(q.borrowed)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_publishers + q.max_subscribers + 4)
            .open_or_create_with_attributes(&verifier)
            .map_err(|e| match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleAttributes,
                ) => StreamError::ContractVersion {
                    service: service.clone(),
                    found: existing_version(node, &name),
                    expected: version,
                },
                other => open_err(format!("{other:?}")),
            })?;
        let event = node
            .service_builder(&name)
            .event()
            .max_notifiers(q.max_publishers + 2)
            .max_listeners(q.max_subscribers + 2)
            .max_nodes(q.max_publishers + q.max_subscribers + 4)
            .open_or_create_with_attributes(&verifier)
            .map_err(|e| open_err(format!("event service: {e:?}")))?;
        Ok(Self {
            service,
            pubsub,
            event,
        })
    }

    /// The full service name.
    pub fn service_name(&self) -> &str {
        &self.service
    }

    /// A writer for slices of up to `max_len` elements (allocated once, statically).
    pub fn writer(&self, max_len: usize) -> Result<Writer<S>, StreamError> {
        let port_err = |port, e: String| StreamError::Port {
            service: self.service.clone(),
            port,
            reason: e,
        };
        let mut builder = self
            .pubsub
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(S::QOS.loaned);
        if !S::QOS.safe_overflow {
            builder = builder
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(|info: &BackpressureInfo| {
                    if info.elapsed_time > SPLIT_SEND_TIMEOUT {
                        BackpressureAction::DiscardDataAndFail
                    } else {
                        BackpressureAction::Retry
                    }
                });
        }
        let publisher = builder
            .create()
            .map_err(|e| port_err("publisher", format!("{e:?}")))?;
        let notifier = self
            .event
            .notifier_builder()
            .create()
            .map_err(|e| port_err("notifier", format!("{e:?}")))?;
        Ok(Writer {
            service: self.service.clone(),
            capacity: max_len.max(1),
            publisher,
            notifier,
        })
    }

    /// A reader. It is connected at once, so a lossless writer starts holding samples for it.
    pub fn reader(&self) -> Result<Reader<S>, StreamError> {
        let port_err = |port, e: String| StreamError::Port {
            service: self.service.clone(),
            port,
            reason: e,
        };
        let listener = self
            .event
            .listener_builder()
            .create()
            .map_err(|e| port_err("listener", format!("{e:?}")))?;
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .buffer_size(S::QOS.buffer)
            .history_request(S::QOS.history)
            .create()
            .map_err(|e| port_err("subscriber", format!("{e:?}")))?;
        let _ = subscriber.update_connections();
        Ok(Reader {
            service: self.service.clone(),
            subscriber,
            listener,
        })
    }

    /// Sends one sample of a lossless stream with `send` (a [`Writer`] send of this stream),
    /// closing a race that [`Writer`]'s back-pressure alone leaves open.
    ///
    /// A reader that has attached but not yet *connected* (it connects at its next `receive`, so
    /// a reader that is waiting for a wake-up is in this state for up to its wait period) is
    /// given samples until its queue is full; after that, iceoryx2 drops the sample for it
    /// without back-pressure, and `send` returns `Ok(0)`: no reader took it. With a reader
    /// attached, that `Ok(0)` is retried, with doubling pauses (200 µs, 400 µs, …: about 16
    /// attempts in all), until [`SPLIT_SEND_TIMEOUT`]; then `Ok(0)` is returned, and the caller
    /// counts the sample undelivered as when no reader exists. Returns the readers that took it.
    ///
    /// What this does not cover: iceoryx2 puts every attempt into the writer's history, so a
    /// reader that joins later may get copies of a retried sample (readers drop repeated sequence
    /// numbers) and fewer older ones; and when one reader takes a sample while another is still
    /// unconnected, the latter misses it and sees a gap in the sequence numbers (topology readers
    /// repair it from the `unions` snapshot).
    pub fn send_lossless(
        &self,
        mut send: impl FnMut() -> Result<usize, StreamError>,
    ) -> Result<usize, StreamError> {
        let started = std::time::Instant::now();
        let mut pause = Duration::from_micros(200);
        loop {
            let taken = send()?;
            if taken > 0 || self.reader_count() == 0 || started.elapsed() > SPLIT_SEND_TIMEOUT {
                return Ok(taken);
            }
            std::thread::sleep(pause.min(SPLIT_SEND_TIMEOUT.saturating_sub(started.elapsed())));
            pause *= 2;
        }
    }

    /// Number of subscribers currently attached to the stream.
    pub fn reader_count(&self) -> usize {
        self.pubsub.dynamic_config().number_of_subscribers()
    }

    /// Number of publishers currently attached to the stream. A writer whose process was killed
    /// counts until iceoryx2 removes dead processes' ports: it does when a process of the run
    /// creates or drops a node or opens a service, or on request ([`Stream::forget_dead_nodes`]).
    pub fn writer_count(&self) -> usize {
        self.pubsub.dynamic_config().number_of_publishers()
    }

    /// Has iceoryx2 clean up after the dead processes (a killed writer or reader) among this
    /// stream's: they are removed from every service they used, with their resources, so their
    /// ports stop counting.
    pub fn forget_dead_nodes(&self) {
        use iceoryx2::service::port_factory::PortFactory;
        let _ = self.pubsub.try_cleanup_dead_nodes();
    }
}

fn existing_version(node: &Node<ipc::Service>, name: &ServiceName) -> String {
    let Ok(Some(details)) =
        ipc::Service::details(name, node.config(), MessagingPattern::PublishSubscribe)
    else {
        return "unknown".to_owned();
    };
    let Ok((key, _)) = contract_attribute(CONTRACT_VERSION) else {
        return "unknown".to_owned();
    };
    details
        .static_details
        .attributes()
        .key_value(&key, 0)
        .map(|v| v.to_string())
        .unwrap_or_else(|| "none".to_owned())
}
