//! Affectation: the mesh of one frame from the topology's boundary faces and the evolution
//! functions ([`Affectation`]), and the geometry's one check of the positions it is given
//! ([`is_finite`]).
//!
//! The builder welds the faces' corners by topological vertex ([`VertexId`]), so volumes sewn
//! together share vertices, while fragments get disjoint vertex ranges; every quad becomes two
//! triangles that keep its outward winding (see [`crate::mesh`]).

use crate::mesh::{FaceClass, FragmentRange, Mesh};
use common::ids::{FragmentId, MassId, VertexId};
use common::payload::{BoundaryFace, Position, face_kind};

#[cfg(test)]
mod tests;

/// Whether every coordinate of `p` is finite. The geometry's one check of the positions it is
/// given, made where they become vertices ([`Affectation::build`], and the topology and masses
/// views' [`crate::views::FrameBuilder::build`]): a mesh's positions are finite, so the renderer
/// and the exporters do not look again.
#[inline]
pub fn is_finite(p: &Position) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Why a frame could not be built. Messages name the face and the offending id.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AffectationError {
    /// A face names a mass beyond the evolution sample.
    #[error(
        "boundary face {face}: mass {mass} is out of range (the evolution sample has {positions} positions)"
    )]
    MassOutOfRange {
        /// Index of the face in the topology frame.
        face: usize,
        /// The mass.
        mass: MassId,
        /// Number of positions.
        positions: usize,
    },
    /// A face names a vertex that is not a mass id (the contract: a vertex's id is a mass id).
    #[error(
        "boundary face {face}: vertex {vertex} is out of range (expected a mass id below {positions})"
    )]
    VertexOutOfRange {
        /// Index of the face.
        face: usize,
        /// The vertex.
        vertex: VertexId,
        /// Number of positions.
        positions: usize,
    },
    /// A face names a fragment that cannot be an entity id.
    #[error(
        "boundary face {face}: fragment {fragment} is out of range (expected an entity id below {limit})"
    )]
    FragmentOutOfRange {
        /// Index of the face.
        face: usize,
        /// The fragment.
        fragment: FragmentId,
        /// Bound.
        limit: usize,
    },
    /// A face's corner has a non-finite position (the physics diverged).
    #[error("boundary face {face}: mass {mass} has a non-finite position {position:?}")]
    NonFinite {
        /// Index of the face.
        face: usize,
        /// The mass.
        mass: MassId,
        /// Its position.
        position: [f32; 3],
    },
    /// A face's kind is neither exterior nor crack.
    #[error("boundary face {face}: unknown kind {kind} (expected 0 = exterior or 1 = crack)")]
    UnknownKind {
        /// Index of the face.
        face: usize,
        /// The kind byte.
        kind: u8,
    },
}

/// Builds frame meshes, reusing every buffer: after the first frames of a run (warm-up) a build
/// allocates nothing. Vertex welding uses a dense table indexed by [`VertexId`].
#[derive(Debug, Default)]
pub struct Affectation {
    mesh: Mesh,
    /// Per vertex id: `(stamp << 32) | output index`. A slot is valid for the current fragment only
    /// when its stamp equals `stamp`, so the table is never cleared between fragments or frames.
    weld: Vec<u64>,
    stamp: u32,
    /// Faces per fragment id, then the start of each fragment in `order`.
    counts: Vec<u32>,
    /// Face indices grouped by fragment (only when the input is not already grouped).
    order: Vec<u32>,
    /// The first non-finite position met while building.
    bad: Option<AffectationError>,
}

impl Affectation {
    /// A builder with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The last mesh built.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// Builds the mesh of a frame: `faces` from a topology frame, `positions` from the evolution
    /// sample (indexed by [`MassId`]). Fragments come out in ascending id order; within a fragment,
    /// faces keep their input order and vertices are numbered by first use.
    pub fn build(
        &mut self,
        faces: &[BoundaryFace],
        positions: &[Position],
    ) -> Result<&Mesh, AffectationError> {
        let n = positions.len();
        if self.weld.len() < n {
            self.weld.resize(n, 0);
        }
        self.mesh.clear();
        self.mesh.triangles.reserve(2 * faces.len());
        self.mesh.classes.reserve(2 * faces.len());
        self.mesh.positions.reserve((4 * faces.len()).min(n));
        // The common cases (one fragment; every entity its own fragment) arrive grouped by
        // fragment already: one pass validates and builds. Otherwise group first.
        self.bad = None;
        if self.build_grouped(faces, positions)? {
            return match self.bad.take() {
                Some(e) => Err(e),
                None => Ok(&self.mesh),
            };
        }
        let mut max_fragment = 0;
        for (i, f) in faces.iter().enumerate() {
            validate(i, f, positions)?;
            max_fragment = max_fragment.max(f.fragment.index());
        }
        self.mesh.clear();
        self.bad = None;
        // Counting sort by fragment id: stable, so faces keep their order within a fragment.
        self.counts.clear();
        self.counts.resize(max_fragment + 2, 0);
        for f in faces {
            self.counts[f.fragment.index() + 1] += 1;
        }
        for i in 1..self.counts.len() {
            self.counts[i] += self.counts[i - 1];
        }
        self.order.clear();
        self.order.resize(faces.len(), 0);
        for (i, f) in faces.iter().enumerate() {
            let slot = &mut self.counts[f.fragment.index()];
            self.order[*slot as usize] = i as u32;
            *slot += 1;
        }
        // counts[g] is now the end of fragment g's run in `order`.
        let order = core::mem::take(&mut self.order);
        let mut start = 0usize;
        while start < order.len() {
            let fragment = faces[order[start] as usize].fragment;
            let end = self.counts[fragment.index()] as usize;
            let stamp = self.next_stamp();
            let range = self.open_fragment(fragment);
            for &i in &order[start..end] {
                self.push_face(i as usize, &faces[i as usize], positions, stamp);
            }
            self.close_fragment(range);
            start = end;
        }
        self.order = order;
        match self.bad.take() {
            Some(e) => Err(e),
            None => Ok(&self.mesh),
        }
    }

    /// One pass over faces grouped by fragment (non-decreasing ids). Returns `false`, with a
    /// partial mesh, at the first face out of order.
    fn build_grouped(
        &mut self,
        faces: &[BoundaryFace],
        positions: &[Position],
    ) -> Result<bool, AffectationError> {
        let mut current: Option<(FragmentRange, u64)> = None;
        for (i, f) in faces.iter().enumerate() {
            validate(i, f, positions)?;
            let stamp = match current {
                Some((range, stamp)) if range.fragment == f.fragment => stamp,
                Some((range, _)) if range.fragment > f.fragment => return Ok(false),
                _ => {
                    if let Some((range, _)) = current {
                        self.close_fragment(range);
                    }
                    let stamp = self.next_stamp();
                    current = Some((self.open_fragment(f.fragment), stamp));
                    stamp
                }
            };
            self.push_face(i, f, positions, stamp);
        }
        if let Some((range, _)) = current {
            self.close_fragment(range);
        }
        Ok(true)
    }

    fn next_stamp(&mut self) -> u64 {
        if self.stamp == u32::MAX {
            self.weld.iter_mut().for_each(|w| *w = 0);
            self.stamp = 0;
        }
        self.stamp += 1;
        u64::from(self.stamp) << 32
    }

    fn open_fragment(&self, fragment: FragmentId) -> FragmentRange {
        FragmentRange {
            fragment,
            vertex_start: self.mesh.positions.len() as u32,
            vertex_count: 0,
            triangle_start: self.mesh.triangles.len() as u32,
            triangle_count: 0,
        }
    }

    fn close_fragment(&mut self, mut range: FragmentRange) {
        range.vertex_count = self.mesh.positions.len() as u32 - range.vertex_start;
        range.triangle_count = self.mesh.triangles.len() as u32 - range.triangle_start;
        self.mesh.fragments.push(range);
    }

    #[inline]
    fn push_face(&mut self, i: usize, f: &BoundaryFace, positions: &[Position], stamp: u64) {
        let mut q = [0u32; 4];
        for k in 0..4 {
            let slot = &mut self.weld[f.vertices[k].index()];
            if *slot & !0xffff_ffff == stamp {
                q[k] = *slot as u32;
            } else {
                let index = self.mesh.positions.len() as u32;
                *slot = stamp | u64::from(index);
                let p = positions[f.masses[k].index()];
                if !is_finite(&p) && self.bad.is_none() {
                    self.bad = Some(AffectationError::NonFinite {
                        face: i,
                        mass: f.masses[k],
                        position: p.to_array(),
                    });
                }
                self.mesh.positions.push(p.to_array());
                q[k] = index;
            }
        }
        let class = if f.kind == face_kind::CRACK {
            FaceClass::Crack
        } else {
            FaceClass::Exterior
        };
        self.mesh.push_quad(q, class);
    }
}

/// Checks one face's ids against an evolution sample (positions are checked as vertices are made).
#[inline]
fn validate(i: usize, f: &BoundaryFace, positions: &[Position]) -> Result<(), AffectationError> {
    let n = positions.len();
    for k in 0..4 {
        if f.masses[k].index() >= n {
            return Err(AffectationError::MassOutOfRange {
                face: i,
                mass: f.masses[k],
                positions: n,
            });
        }
        if f.vertices[k].index() >= n {
            return Err(AffectationError::VertexOutOfRange {
                face: i,
                vertex: f.vertices[k],
                positions: n,
            });
        }
    }
    if f.kind > face_kind::CRACK {
        return Err(AffectationError::UnknownKind {
            face: i,
            kind: f.kind,
        });
    }
    // Entities own 8 masses each, so an entity id is below the mass count.
    if f.fragment.index() >= n.max(1) {
        return Err(AffectationError::FragmentOutOfRange {
            face: i,
            fragment: f.fragment,
            limit: n,
        });
    }
    Ok(())
}
