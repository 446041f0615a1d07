//! The fixed dart layout of a hexahedral volume.
//!
//! Volume `e` owns darts `48·e .. 48·e + 48`. Local dart `l = 8·f + 2·k + end`, with `f` the face
//! ([`common::lattice`] numbering), `k` the edge of that face (the edge from
//! `FACE_CORNERS[f][k]` to `FACE_CORNERS[f][(k + 1) % 4]`) and `end` 0 for the dart at the edge's first
//! corner, 1 for the dart at its second. So the face, edge and corner of a dart are arithmetic, which
//! makes the mass ↔ volume-corner association O(1) both ways without per-dart storage.
//!
//! Within a volume, α0, α1 and α2 follow from the layout ([`ALPHA0`], [`ALPHA1`], [`ALPHA2`]); only α3
//! links volumes.

use common::lattice::{CORNERS, FACE_CORNERS, FACES};

/// Darts of one hexahedron: 6 faces × 4 edges × 2 ends.
pub const DARTS_PER_VOLUME: usize = 48;
/// Darts of one face: 4 edges × 2 ends.
pub const DARTS_PER_FACE: usize = 8;

/// Local dart of `(face, edge, end)`.
#[inline]
pub const fn local_dart(face: usize, edge: usize, end: usize) -> usize {
    DARTS_PER_FACE * face + 2 * edge + end
}

/// Face of a local dart.
#[inline]
pub const fn dart_face(local: usize) -> usize {
    local / DARTS_PER_FACE
}

const fn corner_of(local: usize) -> usize {
    let f = local / DARTS_PER_FACE;
    let k = (local % DARTS_PER_FACE) / 2;
    let end = local % 2;
    FACE_CORNERS[f][(k + end) % 4] as usize
}

const fn build_corner() -> [u8; DARTS_PER_VOLUME] {
    let mut t = [0u8; DARTS_PER_VOLUME];
    let mut l = 0;
    while l < DARTS_PER_VOLUME {
        t[l] = corner_of(l) as u8;
        l += 1;
    }
    t
}

/// The corner (hence the mass, through the association) of each local dart.
pub const DART_CORNER: [u8; DARTS_PER_VOLUME] = build_corner();

const fn build_alpha0() -> [u8; DARTS_PER_VOLUME] {
    let mut t = [0u8; DARTS_PER_VOLUME];
    let mut l = 0;
    while l < DARTS_PER_VOLUME {
        t[l] = (l ^ 1) as u8;
        l += 1;
    }
    t
}

const fn build_alpha1() -> [u8; DARTS_PER_VOLUME] {
    let mut t = [0u8; DARTS_PER_VOLUME];
    let mut l = 0;
    while l < DARTS_PER_VOLUME {
        let f = l / DARTS_PER_FACE;
        let k = (l % DARTS_PER_FACE) / 2;
        t[l] = if l % 2 == 1 {
            local_dart(f, (k + 1) % 4, 0)
        } else {
            local_dart(f, (k + 3) % 4, 1)
        } as u8;
        l += 1;
    }
    t
}

const fn face_has(face: usize, corner: usize) -> bool {
    let mut i = 0;
    while i < 4 {
        if FACE_CORNERS[face][i] as usize == corner {
            return true;
        }
        i += 1;
    }
    false
}

const fn build_alpha2() -> [u8; DARTS_PER_VOLUME] {
    let mut t = [0u8; DARTS_PER_VOLUME];
    let mut l = 0;
    while l < DARTS_PER_VOLUME {
        let f = dart_face(l);
        let c = corner_of(l);
        let other = corner_of(l ^ 1);
        let mut g = 0;
        let mut found = usize::MAX;
        while g < FACES {
            if g != f && face_has(g, c) && face_has(g, other) {
                let mut m = g * DARTS_PER_FACE;
                while m < (g + 1) * DARTS_PER_FACE {
                    if corner_of(m) == c && corner_of(m ^ 1) == other {
                        found = m;
                    }
                    m += 1;
                }
            }
            g += 1;
        }
        // Every edge of a hexahedron lies on exactly two faces; a failure here is a compile error.
        assert!(found != usize::MAX);
        t[l] = found as u8;
        l += 1;
    }
    t
}

/// α0 within a volume: the other end of the same edge of the same face.
pub const ALPHA0: [u8; DARTS_PER_VOLUME] = build_alpha0();
/// α1 within a volume: the other edge of the same face at the same corner.
pub const ALPHA1: [u8; DARTS_PER_VOLUME] = build_alpha1();
/// α2 within a volume: the same edge and corner on the other face that holds that edge.
pub const ALPHA2: [u8; DARTS_PER_VOLUME] = build_alpha2();

const fn build_template() -> [[u32; 4]; DARTS_PER_VOLUME] {
    let mut t = [[0u32; 4]; DARTS_PER_VOLUME];
    let mut l = 0;
    while l < DARTS_PER_VOLUME {
        t[l] = [
            ALPHA0[l] as u32,
            ALPHA1[l] as u32,
            ALPHA2[l] as u32,
            l as u32,
        ];
        l += 1;
    }
    t
}

/// The involutions of volume 0, α3-free: volume `e` is this table plus `48·e` everywhere.
pub const VOLUME_TEMPLATE: [[u32; 4]; DARTS_PER_VOLUME] = build_template();

const fn build_corner_darts() -> [[u8; 6]; CORNERS] {
    let mut t = [[0u8; 6]; CORNERS];
    let mut n = [0usize; CORNERS];
    let mut l = 0;
    while l < DARTS_PER_VOLUME {
        let c = corner_of(l);
        t[c][n[c]] = l as u8;
        n[c] += 1;
        l += 1;
    }
    t
}

/// The 6 local darts of each volume corner (orbit ⟨α1, α2⟩), ascending: two per face at the corner.
pub const CORNER_DARTS: [[u8; 6]; CORNERS] = build_corner_darts();

const fn build_corner_face_darts() -> [[u8; 3]; CORNERS] {
    let mut t = [[0u8; 3]; CORNERS];
    let mut c = 0;
    while c < CORNERS {
        // Darts come ascending, two per face: take the first of each pair.
        let mut i = 0;
        while i < 3 {
            t[c][i] = CORNER_DARTS[c][2 * i];
            i += 1;
        }
        c += 1;
    }
    t
}

/// For each corner, one local dart at that corner on each of the 3 faces that hold it (faces
/// ascending). Its α3 image is the neighbour's dart at the coincident corner.
pub const CORNER_FACE_DARTS: [[u8; 3]; CORNERS] = build_corner_face_darts();

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alphas_are_involutions_without_fixed_points() {
        for t in [ALPHA0, ALPHA1, ALPHA2] {
            for l in 0..DARTS_PER_VOLUME {
                let m = t[l] as usize;
                assert_ne!(m, l);
                assert_eq!(t[m] as usize, l);
            }
        }
    }

    #[test]
    fn alpha1_and_alpha2_keep_the_corner_alpha0_changes_it() {
        for l in 0..DARTS_PER_VOLUME {
            assert_eq!(DART_CORNER[ALPHA1[l] as usize], DART_CORNER[l]);
            assert_eq!(DART_CORNER[ALPHA2[l] as usize], DART_CORNER[l]);
            assert_ne!(DART_CORNER[ALPHA0[l] as usize], DART_CORNER[l]);
            assert_eq!(dart_face(ALPHA1[l] as usize), dart_face(l));
            assert_ne!(dart_face(ALPHA2[l] as usize), dart_face(l));
        }
    }

    #[test]
    fn alpha0_alpha2_commute() {
        for l in 0..DARTS_PER_VOLUME {
            let a = ALPHA0[ALPHA2[l] as usize] as usize;
            let b = ALPHA2[ALPHA0[l] as usize] as usize;
            assert_eq!(a, b);
        }
    }

    #[test]
    fn corner_darts_are_the_corner_orbits() {
        for (c, darts) in CORNER_DARTS.iter().enumerate() {
            for &l in darts {
                assert_eq!(DART_CORNER[l as usize] as usize, c);
            }
            let faces: Vec<usize> = CORNER_FACE_DARTS[c]
                .iter()
                .map(|&l| dart_face(l as usize))
                .collect();
            assert!(faces[0] < faces[1] && faces[1] < faces[2]);
            for f in faces {
                assert!(FACE_CORNERS[f].contains(&(c as u8)));
            }
        }
    }
}
