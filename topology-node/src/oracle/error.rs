//! Why the oracle refuses a model, an event or a snapshot.

/// A model the oracle cannot use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OracleError {
    /// The model's tables are inconsistent.
    #[error("model: {0}")]
    Model(String),
    /// More than two faces share the same 4 corner unions.
    #[error("model: {count} entity faces share the corner unions {unions:?} (expected at most 2)")]
    NonManifold {
        /// The unions.
        unions: [u32; 4],
        /// How many faces.
        count: usize,
    },
    /// An event beyond the next expected sequence.
    #[error("split events {expected}..{found} are missing")]
    Gap {
        /// Next expected sequence.
        expected: u64,
        /// Sequence found.
        found: u64,
    },
    /// An event that does not fit the membership.
    #[error(
        "split event {sequence}: mass {mass} is in union {found}, the event splits union {union}"
    )]
    Inconsistent {
        /// The event.
        sequence: u64,
        /// The mass.
        mass: u32,
        /// Its union.
        found: u32,
        /// The event's union.
        union: u32,
    },
    /// A snapshot that cannot be used.
    #[error("unions snapshot: {0}")]
    Snapshot(String),
}
