//! The [`Oracle`] type: the model's face pairing at rest and the current union membership, with
//! its read-only queries. Construction, application and frames live beside: [`super::build`],
//! [`super::apply`], [`super::frame`].

use common::payload::BoundaryFace;
use common::{MassId, UnionId};

/// No mass, no face: an unset slot.
pub(super) const NONE: u32 = u32::MAX;

/// The oracle's state: the model's face pairing and the current union membership.
#[derive(Debug, Clone)]
pub struct Oracle {
    pub(super) entity_count: usize,
    /// Volume corner `8·e + c` → mass.
    pub(super) mass_at: Vec<MassId>,
    /// Face `6·e + f` → the neighbour's face at rest, or [`NONE`].
    pub(super) partner: Vec<u32>,
    /// Face `6·e + f` → the neighbour's masses, aligned with this face's corners.
    pub(super) partner_masses: Vec<[MassId; 4]>,
    pub(super) unions: Vec<UnionId>,
    pub(super) applied: u64,
    pub(super) last_step: u64,
    pub(super) vertex: Vec<u32>,
    pub(super) fragment: Vec<u32>,
    pub(super) sewn: Vec<bool>,
    pub(super) faces: Vec<BoundaryFace>,
}

impl Oracle {
    /// Split events applied.
    pub fn split_events(&self) -> u64 {
        self.applied
    }

    /// The union of every mass.
    pub fn unions(&self) -> &[UnionId] {
        &self.unions
    }

    /// Entities of the model.
    pub fn entity_count(&self) -> usize {
        self.entity_count
    }
}
