//! Newtype ids that cross process boundaries.
//!
//! Every id is a `#[repr(C)]` wrapper around a `u32` with a pinned iceoryx2 type name, so the same id
//! type compiled into two different binaries still connects. Ids index flat arrays: `MassId(m)` is the
//! `m`-th mass of the model message, `EntityId(e)` the `e`-th hexahedral entity, and so on.

use iceoryx2::prelude::ZeroCopySend;

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident, $tn:literal) => {
        $(#[$doc])*
        #[repr(C)]
        #[derive(
            Debug, Default, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, ZeroCopySend,
        )]
        #[type_name($tn)]
        pub struct $name(pub u32);

        impl $name {
            /// The id as an array index.
            #[inline]
            pub const fn index(self) -> usize {
                self.0 as usize
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                write!(f, "{}", self.0)
            }
        }
    };
}

id_type!(
    /// One mass of the physical model (one evolution function). Index into the model's mass table and
    /// into every evolution-function sample.
    MassId,
    "fracture::MassId"
);
id_type!(
    /// A Mass-union. By contract a union's id is the smallest [`MassId`] among its masses, so ids are
    /// stable across splits (the part holding the smallest mass keeps the id) and need no allocator.
    UnionId,
    "fracture::UnionId"
);
id_type!(
    /// One hexahedral elementary entity (8 masses, 16 interactions; one G-map volume).
    EntityId,
    "fracture::EntityId"
);
id_type!(
    /// A fragment: a connected component of volumes through sewn faces. By contract its id is the
    /// smallest [`EntityId`] in the fragment.
    FragmentId,
    "fracture::FragmentId"
);
id_type!(
    /// A topological vertex (orbit ⟨α1, α2, α3⟩ of the G-map). By contract its id is the smallest
    /// [`MassId`] associated with one of the vertex's volume corners.
    VertexId,
    "fracture::VertexId"
);
