//! Why a model, a split event or a snapshot is refused, and what [`super::Topology::is_valid`]
//! finds broken. Messages name the masses, entities and darts involved.

use crate::gmap::ValidityError;

/// A model message that cannot be built into a topology. Messages name the masses and entities.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ModelBuildError {
    /// The header's counts disagree with the payload.
    #[error(
        "model header says {mass_count} masses and {entity_count} entities, the payload has {found} masses; expected 8 masses per entity"
    )]
    Counts {
        /// Header mass count.
        mass_count: u32,
        /// Header entity count.
        entity_count: u32,
        /// Payload length.
        found: usize,
    },
    /// The model has more darts than 32-bit indices address.
    #[error("model of {entity_count} entities is too large: at most {max_entities} entities")]
    TooLarge {
        /// Entities.
        entity_count: u32,
        /// Limit.
        max_entities: u32,
    },
    /// A mass names an entity or corner outside the model.
    #[error(
        "mass {mass}: entity {entity} corner {corner} is out of range (expected entity < {entity_count}, corner < 8)"
    )]
    OutOfRange {
        /// The mass.
        mass: u32,
        /// Its entity.
        entity: u32,
        /// Its corner.
        corner: u32,
        /// Entities.
        entity_count: u32,
    },
    /// Two masses claim the same corner of an entity.
    #[error("masses {first} and {second} both claim corner {corner} of entity {entity}")]
    DuplicateCorner {
        /// Entity.
        entity: u32,
        /// Corner.
        corner: u32,
        /// First mass.
        first: u32,
        /// Second mass.
        second: u32,
    },
    /// A mass's union breaks the union-id contract (the smallest mass of the union).
    #[error(
        "mass {mass}: union {union} is not a union id (expected the smallest mass of the union, itself in that union)"
    )]
    BadUnion {
        /// The mass.
        mass: u32,
        /// Its union.
        union: u32,
    },
    /// A face whose corners do not lie in 4 distinct unions.
    #[error("entity {entity} face {face}: two of its corners are in the same union")]
    CollapsedFace {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
    },
    /// More than two faces meet on the same 4 unions.
    #[error(
        "entity {entity} face {face}: more than one other face has its 4 corner unions (non-manifold)"
    )]
    NonManifold {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
    },
    /// Two faces share their 4 unions but not as a quadrilateral of the same edges.
    #[error(
        "faces (entity {a_entity}, face {a_face}) and (entity {b_entity}, face {b_face}) share 4 unions but not the same edges"
    )]
    Mismatch {
        /// First entity.
        a_entity: u32,
        /// Its face.
        a_face: u32,
        /// Second entity.
        b_entity: u32,
        /// Its face.
        b_face: u32,
    },
}

/// A split event that cannot be applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ApplyError {
    /// Events before this one are missing: resynchronise.
    #[error("split event gap: expected sequence {expected}, got {found}")]
    Gap {
        /// The next sequence expected.
        expected: u64,
        /// The sequence received.
        found: u64,
    },
    /// The event is malformed.
    #[error("split event {sequence}: {reason}")]
    Malformed {
        /// Its sequence.
        sequence: u64,
        /// What is wrong.
        reason: String,
    },
    /// The event disagrees with the current union membership: resynchronise.
    #[error(
        "split event {sequence}: mass {mass} is in union {found}, the event says union {union}"
    )]
    Inconsistent {
        /// Its sequence.
        sequence: u64,
        /// The mass.
        mass: u32,
        /// Its current union.
        found: u32,
        /// The event's union.
        union: u32,
    },
}

/// A union-membership snapshot that cannot be resynchronised from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResyncError {
    /// Wrong number of masses.
    #[error("unions snapshot has {found} masses, the model has {expected}")]
    Length {
        /// Snapshot length.
        found: usize,
        /// Model masses.
        expected: usize,
    },
    /// A union id that breaks the contract.
    #[error("unions snapshot: mass {mass} is in union {union}, which is not a union id")]
    BadUnion {
        /// The mass.
        mass: u32,
        /// Its union.
        union: u32,
    },
    /// The snapshot is older than the state.
    #[error("unions snapshot reflects {snapshot} split events, {applied} are already applied")]
    Older {
        /// The snapshot's count.
        snapshot: u64,
        /// Events applied.
        applied: u64,
    },
}

/// A broken invariant found by [`Topology::is_valid`](super::Topology::is_valid).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidTopology {
    /// A G-map condition.
    #[error(transparent)]
    GMap(#[from] ValidityError),
    /// α0..α2 differ from the hexahedron layout.
    #[error("dart {dart}: alpha{involution} differs from the hexahedron layout")]
    Layout {
        /// The dart.
        dart: u32,
        /// The involution (0, 1 or 2).
        involution: usize,
    },
    /// α3 links darts of different corners or of faces that are not opposite.
    #[error("dart {dart}: alpha3 links it to dart {image} at another node or face")]
    Alpha3 {
        /// The dart.
        dart: u32,
        /// Its image.
        image: u32,
    },
    /// The mass ↔ volume-corner association is broken.
    #[error("association broken at mass {mass}")]
    Association {
        /// The mass.
        mass: u32,
    },
    /// A union id breaks the contract.
    #[error("mass {mass} is in union {union}, which is not a union id")]
    Union {
        /// The mass.
        mass: u32,
        /// The union.
        union: u32,
    },
    /// A sewn face whose corners are no longer all in shared unions.
    #[error("entity {entity} face {face} is sewn but its masses parted at corner {corner}")]
    SewnApart {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
        /// Corner.
        corner: u32,
    },
    /// An unsewn face whose 4 corner unions are still shared with another entity's face.
    #[error("entity {entity} face {face} is unsewn but entity {other} still shares all 4 unions")]
    UnsewnTogether {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
        /// The other entity.
        other: u32,
    },
    /// The bookkeeping (free faces, counts) disagrees with α3.
    #[error("bookkeeping: {0}")]
    Bookkeeping(String),
}
