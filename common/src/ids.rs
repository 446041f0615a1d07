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

/// Checks the [`UnionId`] contract on the union of every mass (indexed by mass): each union's id is
/// a mass at or below the mass, and that mass is in the union itself. The error is the first mass
/// where it fails, with its union.
pub fn check_union_ids(union_of: &[UnionId]) -> Result<(), (MassId, UnionId)> {
    for (m, &u) in union_of.iter().enumerate() {
        if u.index() > m || union_of[u.index()] != u {
            return Err((MassId(m as u32), u));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn union_ids_are_checked_against_their_contract() {
        let u = |v: &[u32]| v.iter().map(|&i| UnionId(i)).collect::<Vec<_>>();
        assert_eq!(check_union_ids(&u(&[0, 0, 2, 0])), Ok(()));
        // A union named by a larger mass, and one named by a mass of another union.
        assert_eq!(check_union_ids(&u(&[1, 1])), Err((MassId(0), UnionId(1))));
        assert_eq!(
            check_union_ids(&u(&[0, 0, 1])),
            Err((MassId(2), UnionId(1)))
        );
    }
}
