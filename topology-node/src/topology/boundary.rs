//! The boundary: the α3-free faces as the topology frame publishes them, in `(entity, face)`
//! order.

use super::structure::Topology;
use common::ids::{EntityId, FragmentId, MassId};
use common::lattice::{CORNERS, FACE_CORNERS};
use common::payload::{BoundaryFace, face_kind};

impl Topology {
    /// The α3-free faces sorted by `(entity, face)`, as of the last [`Topology::refresh`]. Yields
    /// exactly [`Topology::boundary_face_count`] faces.
    pub fn boundary_faces(&self) -> BoundaryFaces<'_> {
        BoundaryFaces {
            topo: self,
            entity: 0,
            pending: if self.entity_count > 0 {
                self.free_faces[0]
            } else {
                0
            },
        }
    }

    fn boundary_face(&self, e: usize, f: usize) -> BoundaryFace {
        let c = &FACE_CORNERS[f];
        let base = e * CORNERS;
        let masses = c.map(|c| MassId(self.corner_mass(base + c as usize)));
        let vertices = c.map(|c| self.vertex[base + c as usize]);
        BoundaryFace {
            masses,
            vertices,
            entity: EntityId(e as u32),
            fragment: FragmentId(self.fragment[e]),
            face: f as u8,
            kind: if self.original[e] & (1 << f) != 0 {
                face_kind::CRACK
            } else {
                face_kind::EXTERIOR
            },
            reserved: [0; 2],
        }
    }
}

/// Iterator over the boundary faces (see [`Topology::boundary_faces`]).
#[derive(Debug, Clone)]
pub struct BoundaryFaces<'a> {
    topo: &'a Topology,
    entity: usize,
    pending: u8,
}

impl Iterator for BoundaryFaces<'_> {
    type Item = BoundaryFace;

    #[inline]
    fn next(&mut self) -> Option<BoundaryFace> {
        while self.pending == 0 {
            self.entity += 1;
            if self.entity >= self.topo.entity_count {
                return None;
            }
            self.pending = self.topo.free_faces[self.entity];
        }
        let f = self.pending.trailing_zeros() as usize;
        self.pending &= self.pending - 1;
        Some(self.topo.boundary_face(self.entity, f))
    }
}
