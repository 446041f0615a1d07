//! The errors of the stream helpers ([`StreamError`]); every message names the stream's service.

use core::fmt::Debug;
use core::time::Duration;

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
