//! Service names, QoS and shared-memory budgets of every stream, and the helpers that open them.
//!
//! Each stream is a pair of iceoryx2 services with the same name: a publish-subscribe service that
//! carries `[Payload]` slices with a typed user header, and an event service that wakes readers
//! (iceoryx2 subscribers cannot be waited on directly). Nodes never touch iceoryx2 builders: they call
//! [`Stream::open`], then [`Stream::writer`] or [`Stream::reader`], so every process declares the exact
//! same service shape.
//!
//! | stream | payload / header | QoS |
//! |---|---|---|
//! | `model` | [`ModelMass`] / [`ModelHeader`] | latest value, history 1: a late or swapped-in node gets it |
//! | `evolution` | [`Position`] / [`EvolutionHeader`] | latest value (safe overflow, history 1): never slows the writer |
//! | `splits` | [`SplitEvent`] / [`SplitBatchHeader`] | lossless: no overflow, bounded back-pressure, history 32 |
//! | `unions` | [`UnionId`] / [`UnionsHeader`] | latest value, history 1: resynchronisation snapshot |
//! | `topology` | [`BoundaryFace`] / [`TopologyHeader`] | latest value, history 1 |
//! | `frame-acks` | `u8` (empty) / [`FrameAck`] | latest value per consumer, offline back-pressure |
//!
//! The contract version is a service attribute (`contract-version`): opening a stream created by a
//! build that speaks another version fails with [`StreamError::ContractVersion`], naming both.

use crate::ids::UnionId;
use crate::payload::{
    BoundaryFace, CONTRACT_VERSION, EvolutionHeader, FrameAck, ModelHeader, ModelMass, Position,
    SplitBatchHeader, SplitEvent, TopologyHeader, UnionsHeader, Versioned,
};
use crate::run::RunId;
use core::fmt::Debug;
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::mem::MaybeUninit;

/// Service attribute that carries [`CONTRACT_VERSION`].
pub const CONTRACT_ATTRIBUTE: &str = "contract-version";
/// Events per split-stream sample (16 KiB of [`SplitEvent`]s). A step with more splits sends several.
pub const SPLIT_BATCH_CAPACITY: usize = 256;
/// How long a split-event send may wait for a full, alive reader before it fails with
/// [`StreamError::Undelivered`] (the reader then resynchronises from the `unions` snapshot).
pub const SPLIT_SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// Quality of service of one stream (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Ring-buffer semantics (latest wins) instead of back-pressure.
    pub safe_overflow: bool,
    /// Samples a publisher keeps for late subscribers.
    pub history: usize,
    /// Receive queue per subscriber.
    pub buffer: usize,
    /// Samples a subscriber may hold at once.
    pub borrowed: usize,
    /// Publishers at once (a producer and one spare, e.g. physics restarted or replay).
    pub max_publishers: usize,
    /// Subscribers at once: this, more than anything, sizes shared memory.
    pub max_subscribers: usize,
    /// Loans a publisher may hold at once.
    pub loaned: usize,
}

impl Qos {
    /// Samples preallocated per publisher (iceoryx2's worst case, which guarantees a loan succeeds).
    pub const fn samples_per_publisher(&self) -> usize {
        self.max_subscribers * (self.buffer + self.borrowed) + self.history + self.loaned
    }
}

/// A stream of the contract: its name, payload, header and QoS.
pub trait StreamSpec: 'static {
    /// Element type of the payload slice.
    type Payload: Debug + ZeroCopySend + Copy + 'static;
    /// User header of every sample.
    type Header: Debug + ZeroCopySend + Default + Copy + Versioned + 'static;
    /// Stream name; the service name is `fracture/<run>/<NAME>`.
    const NAME: &'static str;
    /// QoS.
    const QOS: Qos;

    /// Bytes of shared memory one publisher of this stream reserves for slices of `max_len`
    /// elements (iceoryx2 maps them lazily: pages count only once written).
    fn shared_memory_bytes(max_len: usize) -> usize {
        let sample =
            core::mem::size_of::<Self::Header>() + max_len * core::mem::size_of::<Self::Payload>();
        Self::QOS.samples_per_publisher() * sample
    }
}

/// Latest-value streams: room for the stage downstream, the recorder, the launcher's progress
/// display and one spare (a restarted or swapped-in reader).
const LATEST: Qos = Qos {
    safe_overflow: true,
    history: 1,
    buffer: 1,
    borrowed: 1,
    max_publishers: 2,
    max_subscribers: 4,
    loaned: 1,
};

/// The model: every mass's rest position, entity, corner and initial union. Published once.
#[derive(Debug)]
pub enum ModelStream {}
impl StreamSpec for ModelStream {
    type Payload = ModelMass;
    type Header = ModelHeader;
    const NAME: &'static str = "model";
    const QOS: Qos = LATEST;
}

/// The evolution functions: the position of every mass, every step.
#[derive(Debug)]
pub enum EvolutionStream {}
impl StreamSpec for EvolutionStream {
    type Payload = Position;
    type Header = EvolutionHeader;
    const NAME: &'static str = "evolution";
    const QOS: Qos = LATEST;
}

/// Mass-union split events, lossless and ordered.
#[derive(Debug)]
pub enum SplitStream {}
impl StreamSpec for SplitStream {
    type Payload = SplitEvent;
    type Header = SplitBatchHeader;
    const NAME: &'static str = "splits";
    const QOS: Qos = Qos {
        safe_overflow: false,
        history: 32,
        buffer: 64,
        borrowed: 2,
        max_publishers: 2,
        max_subscribers: 3,
        loaned: 1,
    };
}

// iceoryx2 refuses a non-overflowing service whose history exceeds the subscriber buffer.
const _: () = assert!(SplitStream::QOS.history <= SplitStream::QOS.buffer);

/// Union-membership snapshots, for resynchronisation.
#[derive(Debug)]
pub enum UnionsStream {}
impl StreamSpec for UnionsStream {
    type Payload = UnionId;
    type Header = UnionsHeader;
    const NAME: &'static str = "unions";
    const QOS: Qos = LATEST;
}

/// Topology frames: the boundary faces.
#[derive(Debug)]
pub enum TopologyStream {}
impl StreamSpec for TopologyStream {
    type Payload = BoundaryFace;
    type Header = TopologyHeader;
    const NAME: &'static str = "topology";
    const QOS: Qos = LATEST;
}

/// Frame acknowledgements from offline frame consumers to the producer of positions.
/// The payload slice is empty; everything is in the header.
#[derive(Debug)]
pub enum FrameAckStream {}
impl StreamSpec for FrameAckStream {
    type Payload = u8;
    type Header = FrameAck;
    const NAME: &'static str = "frame-acks";
    const QOS: Qos = Qos {
        safe_overflow: true,
        history: 0,
        buffer: 8,
        borrowed: 2,
        max_publishers: 4,
        max_subscribers: 2,
        loaned: 1,
    };
}

/// Errors of the stream helpers. Messages name the stream's service.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The service exists with another contract version.
    #[error(
        "stream {service}: contract version mismatch: the running service speaks version {found}, this build speaks {expected}"
    )]
    ContractVersion {
        /// Service name.
        service: String,
        /// The service's version.
        found: String,
        /// Ours.
        expected: u32,
    },
    /// A received sample carries another contract version.
    #[error(
        "stream {service}: a sample carries contract version {found}, this build speaks {expected}"
    )]
    SampleVersion {
        /// Service name.
        service: String,
        /// The sample's version.
        found: u32,
        /// Ours.
        expected: u32,
    },
    /// iceoryx2 could not open or create the service.
    #[error("stream {service}: cannot open: {reason}")]
    Open {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// iceoryx2 could not create a port.
    #[error("stream {service}: cannot create {port}: {reason}")]
    Port {
        /// Service name.
        service: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A slice longer than the writer was sized for.
    #[error(
        "stream {service}: sample of {len} elements exceeds the writer's capacity of {capacity}"
    )]
    TooLong {
        /// Service name.
        service: String,
        /// Requested length.
        len: usize,
        /// Capacity.
        capacity: usize,
    },
    /// A lossless send could not be delivered to a reader within [`SPLIT_SEND_TIMEOUT`].
    #[error("stream {service}: a reader did not take the sample within {timeout:?}: {reason}")]
    Undelivered {
        /// Service name.
        service: String,
        /// The bound.
        timeout: Duration,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Any other iceoryx2 failure while sending, receiving or waiting.
    #[error("stream {service}: {op} failed: {reason}")]
    Io {
        /// Service name.
        service: String,
        /// The operation.
        op: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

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
}

impl WriterWatch {
    /// A watch that reports a writer gone after `grace` without one.
    pub fn new(grace: Duration) -> Self {
        Self {
            grace,
            none_since: None,
            checked: None,
            seen: false,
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
    /// no live writer for the grace period, with what the consumer was `waiting_for`.
    pub fn check<S: StreamSpec>(
        &mut self,
        stream: &Stream<S>,
        waiting_for: impl FnOnce() -> String,
    ) -> Result<(), UpstreamGone> {
        if self.gone(stream) {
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
    "the {stream} stream {service} has had no writer for {grace:?} while {waiting_for} (did the upstream node exit?)"
)]
pub struct UpstreamGone {
    /// The stream's name ([`StreamSpec::NAME`]).
    pub stream: &'static str,
    /// Its iceoryx2 service name.
    pub service: String,
    /// How long it had no writer.
    pub grace: Duration,
    /// What the consumer was waiting for, e.g. `waiting for step 42`.
    pub waiting_for: String,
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

/// Alignment (bytes) of every stream's payload in shared memory.
pub const PAYLOAD_ALIGNMENT: usize = 64;

/// The writing end of a stream.
pub struct Writer<S: StreamSpec> {
    service: String,
    capacity: usize,
    publisher: Publisher<ipc::Service, [S::Payload], S::Header>,
    notifier: Notifier<ipc::Service>,
}

impl<S: StreamSpec> Debug for Writer<S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Writer")
            .field("service", &self.service)
            .finish()
    }
}

impl<S: StreamSpec> Writer<S> {
    /// Sends a sample of `len` elements written in place by `fill(i)` (no intermediate buffer).
    /// Returns the number of readers that received it. Does not notify: call [`Writer::notify`].
    pub fn send_with(
        &self,
        header: S::Header,
        len: usize,
        fill: impl FnMut(usize) -> S::Payload,
    ) -> Result<usize, StreamError> {
        if len > self.capacity {
            return Err(StreamError::TooLong {
                service: self.service.clone(),
                len,
                capacity: self.capacity,
            });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.io("loan", e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_fn(fill);
        sample.send().map_err(|e| self.send_err(e))
    }

    /// Loans a sample of `len` elements to be written in place (e.g. by a computation that
    /// produces them on the way), then sent with [`Loan::send`]. Dropping the loan sends nothing.
    pub fn loan(&self, len: usize) -> Result<Loan<'_, S>, StreamError> {
        if len > self.capacity {
            return Err(StreamError::TooLong {
                service: self.service.clone(),
                len,
                capacity: self.capacity,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.io("loan", e))?;
        Ok(Loan {
            writer: self,
            sample,
        })
    }

    /// Sends a copy of `data`.
    pub fn send_slice(&self, header: S::Header, data: &[S::Payload]) -> Result<usize, StreamError> {
        if data.len() > self.capacity {
            return Err(StreamError::TooLong {
                service: self.service.clone(),
                len: data.len(),
                capacity: self.capacity,
            });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(data.len())
            .map_err(|e| self.io("loan", e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(data);
        sample.send().map_err(|e| self.send_err(e))
    }

    /// Wakes the stream's readers.
    pub fn notify(&self) -> Result<usize, StreamError> {
        self.notifier.notify().map_err(|e| self.io("notify", e))
    }

    /// Delivers history to readers that joined since the last send. iceoryx2 delivers history only
    /// inside the writer's `send` or `update_connections`: a writer that sends rarely (the model, a
    /// topology frame while no split happens, positions while the producer waits for frame
    /// acknowledgements) must call this in every wait loop, or a reader that joins meanwhile waits
    /// forever for a sample that is already in history.
    pub fn update_connections(&self) -> Result<(), StreamError> {
        self.publisher
            .update_connections()
            .map_err(|e| self.io("update_connections", e))
    }

    /// Largest slice this writer accepts.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn io(&self, op: &'static str, e: impl Debug) -> StreamError {
        StreamError::Io {
            service: self.service.clone(),
            op,
            reason: format!("{e:?}"),
        }
    }

    fn send_err(&self, e: impl Debug) -> StreamError {
        let reason = format!("{e:?}");
        if reason.contains("UnableToDeliver") {
            StreamError::Undelivered {
                service: self.service.clone(),
                timeout: SPLIT_SEND_TIMEOUT,
                reason,
            }
        } else {
            StreamError::Io {
                service: self.service.clone(),
                op: "send",
                reason,
            }
        }
    }
}

/// A sample loaned from a [`Writer`], written in place, then sent.
pub struct Loan<'w, S: StreamSpec> {
    writer: &'w Writer<S>,
    sample: SampleMutUninit<ipc::Service, [MaybeUninit<S::Payload>], S::Header>,
}

impl<S: StreamSpec> Debug for Loan<'_, S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Loan")
            .field("service", &self.writer.service)
            .field("len", &self.sample.payload().len())
            .finish()
    }
}

impl<S: StreamSpec> Loan<'_, S> {
    /// The sample's elements, uninitialised, in shared memory.
    pub fn payload_mut(&mut self) -> &mut [MaybeUninit<S::Payload>] {
        self.sample.payload_mut()
    }

    /// Sends the sample with `header`. Returns the number of readers that received it. Does not
    /// notify: call [`Writer::notify`].
    ///
    /// # Safety
    /// Every element of [`Loan::payload_mut`] has been written.
    pub unsafe fn send(mut self, header: S::Header) -> Result<usize, StreamError> {
        *self.sample.user_header_mut() = header;
        // SAFETY: every element is initialised (the caller's contract).
        let sample = unsafe { self.sample.assume_init() };
        sample.send().map_err(|e| self.writer.send_err(e))
    }
}

/// A received sample: a zero-copy view into the writer's shared memory, released on drop.
pub type Received<S> =
    Sample<ipc::Service, [<S as StreamSpec>::Payload], <S as StreamSpec>::Header>;

/// The reading end of a stream.
pub struct Reader<S: StreamSpec> {
    service: String,
    subscriber: Subscriber<ipc::Service, [S::Payload], S::Header>,
    listener: Listener<ipc::Service>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budgets_match_the_documented_figures() {
        // 70×70×10 block: 392,000 masses, 49,000 entities, at most 294,000 boundary faces.
        assert_eq!(EvolutionStream::QOS.samples_per_publisher(), 10);
        assert_eq!(
            EvolutionStream::shared_memory_bytes(392_000),
            10 * (40 + 392_000 * 12)
        );
        assert_eq!(SplitStream::QOS.samples_per_publisher(), 3 * 66 + 32 + 1);
        assert_eq!(
            TopologyStream::shared_memory_bytes(294_000),
            10 * (32 + 294_000 * 44)
        );
    }

    #[test]
    fn loaned_payloads_are_cache_line_aligned() {
        let run = RunId::unique("stream-align");
        {
            let node = run.node("physics").unwrap();
            let stream = Stream::<EvolutionStream>::open(&node, &run).unwrap();
            let writer = stream.writer(1000).unwrap();
            for len in [1, 7, 1000] {
                let mut loan = writer.loan(len).unwrap();
                let p = loan.payload_mut().as_ptr() as usize;
                assert!(p.is_multiple_of(PAYLOAD_ALIGNMENT), "len {len}: {p:#x}");
            }
        }
        crate::run::remove_leftovers(&run);
    }
}
