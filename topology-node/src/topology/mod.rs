//! The topology of a fracturing model: a [`GMap3`](crate::gmap::GMap3) of hexahedra built from the
//! model message, associated with its masses, and unsewn as Mass-unions split.
//!
//! Split by operation, each module an `impl Topology` block on the type of [`structure`]:
//!
//! - [`structure`] — the [`Topology`] type, its fields and its read-only queries;
//! - [`build`] — construction from the model message ([`Topology::from_model`]);
//! - [`apply`] — unsewing, split-event application and resynchronisation ([`Topology::apply`],
//!   [`Topology::resync`]);
//! - [`derived`] — vertex ids and fragments, refreshed on demand ([`Topology::refresh`]);
//! - [`fragments`] — the fragments kept up to date from the faces unsewn since the last refresh
//!   ([`Topology::refresh_fragments_incrementally`]);
//! - [`boundary`] — the α3-free faces as published ([`Topology::boundary_faces`]);
//! - [`valid`] — every invariant checked from scratch ([`Topology::is_valid`]);
//! - [`error`] — why a model, an event or a snapshot is refused, and what `is_valid` finds;
//! - `indexing`: the index arithmetic they share (a leaf below all of them).

pub mod apply;
pub mod boundary;
pub mod build;
pub mod derived;
pub mod error;
pub mod fragments;
mod indexing;
pub mod structure;
pub mod valid;

#[cfg(test)]
mod tests;

pub use apply::Applied;
pub use boundary::BoundaryFaces;
pub use error::{ApplyError, InvalidTopology, ModelBuildError, ResyncError};
pub use structure::{MAX_ENTITIES, Topology};
