//! The documented corner and face order of a hexahedral entity.
//!
//! An entity's 8 corners are numbered `c = x + 2·y + 4·z` with `x, y, z ∈ {0, 1}` the corner's offset
//! along the entity's local axes (right-handed, +z up). At rest, corner `c` of the entity at lattice cell
//! `(i, j, k)` lies at `origin + (i + x, j + y, k + z) · edge_length`.
//!
//! Faces are numbered `f = 2·axis + side` (axis 0 = x, 1 = y, 2 = z; side 0 = the negative side,
//! 1 = the positive side). [`FACE_CORNERS`] lists each face's 4 corners counter-clockwise seen from
//! outside the entity, so `(p1 − p0) × (p2 − p0)` points outwards at rest.

/// Number of corners (masses) of an entity.
pub const CORNERS: usize = 8;
/// Number of faces of an entity.
pub const FACES: usize = 6;
/// Largest number of masses in one Mass-union: at most 8 hexahedra meet at a lattice node.
pub const MAX_UNION_MASSES: usize = 8;

/// `(x, y, z)` offset of each corner.
pub const CORNER_OFFSETS: [[u8; 3]; CORNERS] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// The 4 corners of each face, counter-clockwise seen from outside.
pub const FACE_CORNERS: [[u8; 4]; FACES] = [
    [0, 4, 6, 2], // −x
    [1, 3, 7, 5], // +x
    [0, 1, 5, 4], // −y
    [2, 6, 7, 3], // +y
    [0, 2, 3, 1], // −z
    [4, 5, 7, 6], // +z
];

/// The axis (0 = x, 1 = y, 2 = z) a face is normal to.
#[inline]
pub const fn face_axis(face: usize) -> usize {
    face / 2
}

/// The face of the neighbouring entity that touches `face`.
#[inline]
pub const fn opposite_face(face: usize) -> usize {
    face ^ 1
}

/// The corner of the neighbour across face-axis `axis` that coincides with `corner` at rest.
#[inline]
pub const fn corner_across(corner: usize, axis: usize) -> usize {
    corner ^ (1 << axis)
}

/// The 12 edges of a hexahedron as corner pairs (4 along x, 4 along y, 4 along z).
pub const EDGES: [[u8; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7],
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// The 4 body diagonals of a hexahedron as corner pairs.
pub const BODY_DIAGONALS: [[u8; 2]; 4] = [[0, 7], [1, 6], [2, 5], [3, 4]];

#[cfg(test)]
mod tests {
    use super::*;

    fn p(c: u8) -> [i32; 3] {
        let o = CORNER_OFFSETS[c as usize];
        [o[0] as i32, o[1] as i32, o[2] as i32]
    }

    #[test]
    fn corner_numbering_is_x_plus_2y_plus_4z() {
        for (c, o) in CORNER_OFFSETS.iter().enumerate() {
            assert_eq!(c, (o[0] + 2 * o[1] + 4 * o[2]) as usize);
        }
    }

    #[test]
    fn faces_are_counter_clockwise_seen_from_outside() {
        for (f, corners) in FACE_CORNERS.iter().enumerate() {
            let axis = face_axis(f);
            let side = (f % 2) as u8;
            for &c in corners {
                assert_eq!(
                    CORNER_OFFSETS[c as usize][axis], side,
                    "face {f} corner {c}"
                );
            }
            let [a, b, c, d] = corners.map(p);
            for (v0, v1, v2) in [(a, b, c), (b, c, d), (c, d, a), (d, a, b)] {
                let u = [v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]];
                let w = [v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]];
                let n = [
                    u[1] * w[2] - u[2] * w[1],
                    u[2] * w[0] - u[0] * w[2],
                    u[0] * w[1] - u[1] * w[0],
                ];
                let mut expected = [0; 3];
                expected[axis] = if side == 1 { 1 } else { -1 };
                assert_eq!(n, expected, "face {f}");
            }
        }
    }

    #[test]
    fn opposite_faces_share_corners_across_the_axis() {
        for (f, corners) in FACE_CORNERS.iter().enumerate() {
            let g = opposite_face(f);
            assert_eq!(face_axis(f), face_axis(g));
            let mut across: Vec<usize> = corners
                .iter()
                .map(|&c| corner_across(c as usize, face_axis(f)))
                .collect();
            let mut other: Vec<usize> = FACE_CORNERS[g].iter().map(|&c| c as usize).collect();
            across.sort_unstable();
            other.sort_unstable();
            assert_eq!(across, other);
        }
    }

    #[test]
    fn edges_and_diagonals_have_the_right_lengths() {
        for e in EDGES {
            let d: i32 = (0..3).map(|i| (p(e[0])[i] - p(e[1])[i]).abs()).sum();
            assert_eq!(d, 1);
        }
        for e in BODY_DIAGONALS {
            let d: i32 = (0..3).map(|i| (p(e[0])[i] - p(e[1])[i]).abs()).sum();
            assert_eq!(d, 3);
        }
    }
}
