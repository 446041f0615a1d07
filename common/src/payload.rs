//! Payload and header types of the streams (ARCHITECTURE.md, "Streams").
//!
//! All are `#[repr(C)]`, [`ZeroCopySend`] and carry a pinned type name. Every header starts with
//! `contract_version`, which a reader checks with [`check_version`] before trusting the payload.
//! Layouts are pinned by tests (size and alignment), so a change is a deliberate contract change that
//! must bump [`CONTRACT_VERSION`].

use crate::ids::{EntityId, FragmentId, MassId, UnionId, VertexId};
use crate::lattice::MAX_UNION_MASSES;
use iceoryx2::prelude::ZeroCopySend;

/// Version of the stream contract. Bump on any change of a type, a name or a QoS setting below.
pub const CONTRACT_VERSION: u32 = 2;

/// Header flag: this is the last sample of the run on this stream (the producer is finishing).
pub const FLAG_END_OF_RUN: u32 = 1 << 0;
/// Frame-step flag. On an evolution sample: the step is a frame step (`step % steps_per_frame == 0`,
/// or the last step); producers notify the stream's event service on frame steps only. On a split
/// batch: the last batch of a frame step (an empty one if the step had no events), so every event
/// dated ≤ that step has been sent; topology producers publish a frame once they have applied
/// that far (version 2 of the contract).
pub const FLAG_FRAME: u32 = 1 << 1;

/// A position or vector in metres, single precision (the physics integrates in f64 and publishes f32).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::Position")]
pub struct Position {
    /// x, metres.
    pub x: f32,
    /// y, metres.
    pub y: f32,
    /// z (up), metres.
    pub z: f32,
}

impl Position {
    /// A position from its coordinates.
    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        Self { x, y, z }
    }

    /// The coordinates as an array.
    pub const fn to_array(self) -> [f32; 3] {
        [self.x, self.y, self.z]
    }
}

/// Header of the model message (published once per run, kept in history).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::ModelHeader")]
pub struct ModelHeader {
    /// Must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// Number of masses (length of the payload slice).
    pub mass_count: u32,
    /// Number of entities; every entity owns exactly 8 masses.
    pub entity_count: u32,
    /// Number of Mass-unions at rest.
    pub union_count: u32,
    /// Physics step, seconds (default 1/1050).
    pub time_step: f64,
    /// Frame period in physics steps (default 21: 1050 Hz / 50 Hz).
    pub steps_per_frame: u32,
    /// Edge length of an entity at rest, metres.
    pub edge_length: f32,
    /// Seed of the scenario's random threshold jitter.
    pub seed: u64,
    /// BLAKE3 digest of the scenario file's bytes, so recordings and outputs can name their input.
    pub scenario_digest: [u8; 32],
    /// Flags (none defined yet).
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// One mass of the model message. The slice is indexed by [`MassId`].
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::ModelMass")]
pub struct ModelMass {
    /// Rest position, metres.
    pub rest: Position,
    /// The entity that owns this mass.
    pub entity: EntityId,
    /// The mass's corner in its entity (see [`crate::lattice`]), 0..8.
    pub corner: u32,
    /// The union the mass belongs to at rest (the smallest mass id of that union).
    pub initial_union: UnionId,
}

/// Header of an evolution-functions sample: the positions of every mass after one physics step.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::EvolutionHeader")]
pub struct EvolutionHeader {
    /// Must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// Number of masses (length of the payload slice).
    pub mass_count: u32,
    /// Step index; step 0 is the initial state.
    pub step: u64,
    /// Simulated time of the step, seconds (`step · time_step`).
    pub sim_time: f64,
    /// Split events emitted with a date ≤ `step`: the sequence number of the next event. A frame is
    /// consistent when it uses the topology tagged with this same count.
    pub split_events: u64,
    /// [`FLAG_FRAME`], [`FLAG_END_OF_RUN`].
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// One Mass-union split: the old union's masses and the part each now belongs to.
///
/// Masses are listed ascending; part `p` of the split is the set of masses with `parts[i] == p`; parts
/// are numbered in order of first appearance, so part 0 holds the smallest mass and keeps the old
/// union's id. Every part's new id is its smallest mass id ([`UnionId`] contract).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("fracture::SplitEvent")]
pub struct SplitEvent {
    /// Sequence number, from 0, without gaps over a run.
    pub sequence: u64,
    /// The step the split happened at (the event's date).
    pub step: u64,
    /// The union that split.
    pub union: UnionId,
    /// Number of valid entries in `masses` and `parts`.
    pub mass_count: u32,
    /// The old union's masses, ascending.
    pub masses: [MassId; MAX_UNION_MASSES],
    /// The part of each mass.
    pub parts: [u8; MAX_UNION_MASSES],
}

impl SplitEvent {
    /// The valid masses.
    pub fn masses(&self) -> &[MassId] {
        &self.masses[..(self.mass_count as usize).min(MAX_UNION_MASSES)]
    }

    /// The valid part indices.
    pub fn parts(&self) -> &[u8] {
        &self.parts[..(self.mass_count as usize).min(MAX_UNION_MASSES)]
    }

    /// The new union id of the `i`-th mass: the smallest mass of its part.
    pub fn new_union_of(&self, i: usize) -> UnionId {
        let part = self.parts[i];
        let first = self.parts().iter().position(|&p| p == part).unwrap_or(i);
        UnionId(self.masses[first].0)
    }
}

/// Header of a batch of split events (one sample carries up to
/// [`crate::stream::SPLIT_BATCH_CAPACITY`] events, all of one step).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::SplitBatchHeader")]
pub struct SplitBatchHeader {
    /// Must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// Number of events in the payload.
    pub event_count: u32,
    /// Sequence number of the first event (equal to the number of events sent before this batch).
    pub first_sequence: u64,
    /// The step of the events.
    pub step: u64,
    /// [`FLAG_FRAME`]: the last batch of a frame step (may be empty). [`FLAG_END_OF_RUN`]: no event
    /// follows (the batch may be empty).
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Header of a union-membership snapshot: the union of every mass after the first `split_events`
/// events. Latest-value; a late or restarted consumer resynchronises from it.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::UnionsHeader")]
pub struct UnionsHeader {
    /// Must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// Number of masses (length of the payload slice of [`UnionId`]).
    pub mass_count: u32,
    /// The step the snapshot was taken after.
    pub step: u64,
    /// Number of split events the snapshot reflects.
    pub split_events: u64,
    /// Flags (none defined yet).
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Kind of a boundary face.
pub mod face_kind {
    /// The face was on the model's exterior at rest (no neighbour).
    pub const EXTERIOR: u8 = 0;
    /// The face was shared with a neighbour and has been unsewn: a crack surface.
    pub const CRACK: u8 = 1;
}

/// One α3-free face of the G-map.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("fracture::BoundaryFace")]
pub struct BoundaryFace {
    /// The masses at the face's corners, counter-clockwise seen from outside the entity
    /// ([`crate::lattice::FACE_CORNERS`] order).
    pub masses: [MassId; 4],
    /// The topological vertex of each corner, same order; geometry welds by these ids.
    pub vertices: [VertexId; 4],
    /// The entity (volume) the face belongs to.
    pub entity: EntityId,
    /// The fragment the entity belongs to.
    pub fragment: FragmentId,
    /// Local face index 0..6.
    pub face: u8,
    /// [`face_kind::EXTERIOR`] or [`face_kind::CRACK`].
    pub kind: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
}

/// Header of a topology frame. Faces are sorted by `(entity, face)`, ascending.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fracture::TopologyHeader")]
pub struct TopologyHeader {
    /// Must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// Number of faces (length of the payload slice).
    pub face_count: u32,
    /// Number of split events applied: the topology after events `0..split_events`.
    pub split_events: u64,
    /// The date (step) of the last event applied, 0 if none.
    pub step: u64,
    /// Number of fragments.
    pub fragment_count: u32,
    /// [`FLAG_END_OF_RUN`]: the producer has applied the end of the split stream.
    pub flags: u32,
}

/// A frame consumer's acknowledgement: it holds the positions and topology of `step` and the producer
/// may go on. Used offline only, for deterministic frames (ARCHITECTURE.md, "The run protocol").
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("fracture::FrameAck")]
pub struct FrameAck {
    /// Must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// [`FLAG_END_OF_RUN`]: the consumer leaves and must not be waited for any more.
    pub flags: u32,
    /// The frame step acknowledged.
    pub step: u64,
}

/// A header whose contract version can be checked.
pub trait Versioned {
    /// The version the producer wrote.
    fn contract_version(&self) -> u32;
}

macro_rules! versioned {
    ($($t:ty),*) => {$(
        impl Versioned for $t {
            fn contract_version(&self) -> u32 {
                self.contract_version
            }
        }
    )*};
}
versioned!(
    ModelHeader,
    EvolutionHeader,
    SplitBatchHeader,
    UnionsHeader,
    TopologyHeader,
    FrameAck
);

/// A sample's contract version differs from this build's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "contract version mismatch on {what}: the sample says {found}, this build speaks {expected}"
)]
pub struct VersionMismatch {
    /// Which stream or file.
    pub what: String,
    /// The version found.
    pub found: u32,
    /// [`CONTRACT_VERSION`].
    pub expected: u32,
}

/// Checks a header's contract version.
pub fn check_version<H: Versioned>(what: &str, header: &H) -> Result<(), VersionMismatch> {
    let found = header.contract_version();
    if found == CONTRACT_VERSION {
        Ok(())
    } else {
        Err(VersionMismatch {
            what: what.to_owned(),
            found,
            expected: CONTRACT_VERSION,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    #[test]
    fn layouts_are_pinned() {
        assert_eq!((size_of::<Position>(), align_of::<Position>()), (12, 4));
        assert_eq!(
            (size_of::<ModelHeader>(), align_of::<ModelHeader>()),
            (80, 8)
        );
        assert_eq!((size_of::<ModelMass>(), align_of::<ModelMass>()), (24, 4));
        assert_eq!(
            (size_of::<EvolutionHeader>(), align_of::<EvolutionHeader>()),
            (40, 8)
        );
        assert_eq!((size_of::<SplitEvent>(), align_of::<SplitEvent>()), (64, 8));
        assert_eq!(
            (
                size_of::<SplitBatchHeader>(),
                align_of::<SplitBatchHeader>()
            ),
            (32, 8)
        );
        assert_eq!(
            (size_of::<UnionsHeader>(), align_of::<UnionsHeader>()),
            (32, 8)
        );
        assert_eq!(
            (size_of::<BoundaryFace>(), align_of::<BoundaryFace>()),
            (44, 4)
        );
        assert_eq!(
            (size_of::<TopologyHeader>(), align_of::<TopologyHeader>()),
            (32, 8)
        );
        assert_eq!((size_of::<FrameAck>(), align_of::<FrameAck>()), (16, 8));
        assert_eq!((size_of::<MassId>(), align_of::<MassId>()), (4, 4));
    }

    #[test]
    fn type_names_are_pinned() {
        use iceoryx2::prelude::ZeroCopySend as _;
        // SAFETY: `type_name` is only unsafe to implement, calling it has no precondition.
        let names = unsafe {
            [
                Position::type_name(),
                ModelHeader::type_name(),
                ModelMass::type_name(),
                EvolutionHeader::type_name(),
                SplitEvent::type_name(),
                SplitBatchHeader::type_name(),
                UnionsHeader::type_name(),
                BoundaryFace::type_name(),
                TopologyHeader::type_name(),
                FrameAck::type_name(),
                MassId::type_name(),
            ]
        };
        for n in names {
            assert!(n.starts_with("fracture::"), "{n}");
        }
    }

    #[test]
    fn split_event_parts_name_new_unions() {
        let mut e = SplitEvent {
            mass_count: 4,
            union: UnionId(3),
            ..Default::default()
        };
        e.masses[..4].copy_from_slice(&[MassId(3), MassId(9), MassId(20), MassId(41)]);
        e.parts[..4].copy_from_slice(&[0, 1, 0, 1]);
        assert_eq!(e.new_union_of(0), UnionId(3));
        assert_eq!(e.new_union_of(1), UnionId(9));
        assert_eq!(e.new_union_of(2), UnionId(3));
        assert_eq!(e.new_union_of(3), UnionId(9));
    }

    #[test]
    fn versions_are_checked() {
        let h = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            ..Default::default()
        };
        assert!(check_version("evolution", &h).is_ok());
        let h = EvolutionHeader {
            contract_version: 99,
            ..Default::default()
        };
        let e = check_version("evolution", &h).unwrap_err();
        assert!(
            e.to_string().contains("99") && e.to_string().contains(&CONTRACT_VERSION.to_string())
        );
    }
}
