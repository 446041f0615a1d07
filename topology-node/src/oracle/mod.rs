//! The topology oracle: boundary faces and fragments computed straight from the Mass-union
//! membership, without a G-map. It is the independent check of the G-map topology node (the
//! `topology-oracle` binary plays the topology stage with it) and must publish bit-identical
//! topology frames, per the contract of [`common::payload::BoundaryFace`]:
//!
//! - two entities' faces are *neighbours at rest* when their 4 corners' initial unions are the same
//!   4 unions (found from the model's unions, never from a lattice assumption, so voxel shapes work);
//!   a face without one is original exterior;
//! - a neighbour face pair is *sewn* while, at all 4 corners, the two coincident masses are in the
//!   same union; the first corner where they part unsews it for good (unions only ever split);
//! - boundary faces are the faces without a sewn neighbour: `masses` in
//!   [`common::lattice::FACE_CORNERS`] order, kind [`face_kind::EXTERIOR`](common::payload::face_kind::EXTERIOR) without a neighbour at
//!   rest, else [`face_kind::CRACK`](common::payload::face_kind::CRACK); sorted by `(entity, face)`;
//! - the topological vertex of a corner is the set of volume corners (masses) at one lattice point
//!   connected through sewn faces; its id is the smallest mass of the set (so it is *not* the union:
//!   two masses of one union whose shared face is unsewn elsewhere are two vertices);
//! - a fragment is a connected component of entities through sewn faces; its id is its smallest
//!   entity.
//!
//! Everything is recomputed per frame by union-find: O(faces), no allocation after construction.
//!
//! Split by operation, each an `impl Oracle` block on the type of [`structure`]:
//!
//! - [`structure`] — the [`Oracle`] type and its queries;
//! - [`build`] — the face pairing at rest ([`Oracle::from_model`]);
//! - [`apply`] — split events and resynchronisation ([`Oracle::apply`], [`Oracle::resync`]);
//! - [`frame`] — a topology frame from the membership ([`Oracle::frame`]);
//! - [`node`] — the `topology-oracle` stage's run loop ([`node::run`], [`node::OracleNodeError`]);
//! - [`error`] — [`OracleError`].

pub mod apply;
pub mod build;
pub mod error;
pub mod frame;
pub mod node;
pub mod structure;

#[cfg(test)]
mod tests;

pub use error::OracleError;
pub use structure::Oracle;
