//! What each stream is: its payload and header types, its name and its QoS ([`StreamSpec`]),
//! and the constants of the contract every stream shares.

use crate::ids::UnionId;
use crate::payload::{
    BoundaryFace, EvolutionHeader, FrameAck, ModelHeader, ModelMass, Position, SplitBatchHeader,
    SplitEvent, TopologyHeader, UnionsHeader, Versioned,
};
use core::fmt::Debug;
use core::time::Duration;
use iceoryx2::prelude::*;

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
