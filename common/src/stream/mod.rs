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
//!
//! Modules: [`spec`] (what each stream is), [`service`] (opening one), [`writer`] and [`reader`]
//! (its two ends), [`watch`] (a producer gone), [`error`].

mod error;
mod reader;
mod service;
mod spec;
mod watch;
mod writer;

#[cfg(test)]
mod tests;

pub use error::StreamError;
pub use reader::*;
pub use service::*;
pub use spec::*;
pub use watch::*;
pub use writer::*;
