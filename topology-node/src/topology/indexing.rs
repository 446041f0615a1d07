//! The index arithmetic the topology's modules share: dart numbers, a face's corner unions as a
//! sorted key, and the union-id contract.

use crate::layout::DARTS_PER_VOLUME;
use common::ids::{MassId, UnionId};
use common::lattice::{CORNERS, FACE_CORNERS};

/// Dart `48·entity + local`.
#[inline]
pub(super) fn dart_of(entity: usize, local: usize) -> usize {
    DARTS_PER_VOLUME * entity + local
}

/// The 4 values ascending (a sorting network).
#[inline]
pub(super) fn sort4(mut k: [u32; 4]) -> [u32; 4] {
    if k[0] > k[1] {
        k.swap(0, 1);
    }
    if k[2] > k[3] {
        k.swap(2, 3);
    }
    if k[0] > k[2] {
        k.swap(0, 2);
    }
    if k[1] > k[3] {
        k.swap(1, 3);
    }
    if k[1] > k[2] {
        k.swap(1, 2);
    }
    k
}

/// The 4 corner unions of face `f` of entity `e`.
#[inline]
pub(super) fn face_unions(mass_at: &[MassId], unions: &[UnionId], e: usize, f: usize) -> [u32; 4] {
    let c = &FACE_CORNERS[f];
    let u = |k: usize| unions[mass_at[e * CORNERS + c[k] as usize].index()].0;
    [u(0), u(1), u(2), u(3)]
}
