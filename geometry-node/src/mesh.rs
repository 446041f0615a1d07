//! Affectation: the mesh of one frame from the topology's boundary faces and the evolution functions.
//!
//! [`Affectation::build`] welds the faces' corners by topological vertex ([`VertexId`]), so volumes
//! sewn together share vertices and render as one connected body, while fragments (which share no
//! topological vertex) get disjoint vertex ranges. Every quad `(a, b, c, d)` (counter-clockwise seen
//! from outside, [`common::lattice::FACE_CORNERS`] order) becomes the triangles `(a, b, c)` and
//! `(a, c, d)`, so the triangles' winding, and hence their normals, point outwards.

use common::ids::{FragmentId, MassId, VertexId};
use common::payload::{BoundaryFace, Position, face_kind};

/// What a triangle shows; drives its colour in every exporter and in the renderer.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FaceClass {
    /// An original exterior face of the model.
    Exterior = 0,
    /// A crack surface: a face that had a neighbour and has been unsewn.
    Crack = 1,
    /// A face still sewn to its neighbour (topology view only).
    Sewn = 2,
    /// A mass marker (masses view only).
    Mass = 3,
}

impl FaceClass {
    /// Every class, in numbering order.
    pub const ALL: [FaceClass; 4] = [Self::Exterior, Self::Crack, Self::Sewn, Self::Mass];

    /// The class of a byte written by [`FaceClass::as_u8`].
    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.get(v as usize).copied()
    }

    /// The class number.
    pub const fn as_u8(self) -> u8 {
        self as u8
    }

    /// Lower-case name (material names, PLY comments, OBJ groups).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Exterior => "exterior",
            Self::Crack => "crack",
            Self::Sewn => "sewn",
            Self::Mass => "mass",
        }
    }

    /// Base colour, sRGB 8-bit: exterior light grey, crack surfaces warm orange, sewn faces steel
    /// blue, masses dark blue.
    pub const fn srgb(self) -> [u8; 3] {
        match self {
            Self::Exterior => [200, 200, 204],
            Self::Crack => [232, 118, 36],
            Self::Sewn => [96, 150, 210],
            Self::Mass => [52, 84, 168],
        }
    }

    /// Base colour as linear RGB in `0..=1` (glTF material factors are linear).
    pub fn linear(self) -> [f32; 3] {
        self.srgb().map(srgb_to_linear)
    }
}

/// sRGB 8-bit component to linear `0..=1`.
pub fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The vertex and triangle ranges of one fragment inside a [`Mesh`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FragmentRange {
    /// The fragment (smallest entity id in it), or [`INTERIOR`].
    pub fragment: FragmentId,
    /// First vertex.
    pub vertex_start: u32,
    /// Number of vertices.
    pub vertex_count: u32,
    /// First triangle.
    pub triangle_start: u32,
    /// Number of triangles.
    pub triangle_count: u32,
}

impl FragmentRange {
    /// The vertex indices of the fragment.
    pub fn vertices(&self) -> core::ops::Range<usize> {
        self.vertex_start as usize..(self.vertex_start + self.vertex_count) as usize
    }

    /// The triangle indices of the fragment.
    pub fn triangles(&self) -> core::ops::Range<usize> {
        self.triangle_start as usize..(self.triangle_start + self.triangle_count) as usize
    }
}

/// A triangle mesh grouped by fragment: vertices and triangles of a fragment are contiguous, and a
/// fragment's triangles index only its own vertices.
#[derive(Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres.
    pub positions: Vec<[f32; 3]>,
    /// Triangles as global vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// The [`FaceClass`] of every triangle (as `u8`).
    pub classes: Vec<u8>,
    /// Fragment ranges, ascending fragment id.
    pub fragments: Vec<FragmentRange>,
    /// Number of source faces (quads) the triangles came from.
    pub face_count: usize,
}

/// The group of the topology and masses views that holds the entities without a boundary face
/// (they are inside some fragment, but the topology frame does not say which). Exporters name it
/// `interior`.
pub const INTERIOR: FragmentId = FragmentId(u32::MAX);

/// The name exporters give a group: `fragment-<id>`, or `interior` for [`INTERIOR`].
pub fn group_name(fragment: FragmentId) -> String {
    if fragment == INTERIOR {
        "interior".to_owned()
    } else {
        format!("fragment-{}", fragment.0)
    }
}

impl Clone for Mesh {
    fn clone(&self) -> Self {
        Self {
            positions: self.positions.clone(),
            triangles: self.triangles.clone(),
            classes: self.classes.clone(),
            fragments: self.fragments.clone(),
            face_count: self.face_count,
        }
    }

    /// Copies `source` into this mesh's buffers (no allocation once they are large enough). The
    /// pattern names every field, so a field added later cannot be left out.
    fn clone_from(&mut self, source: &Self) {
        let Self {
            positions,
            triangles,
            classes,
            fragments,
            face_count,
        } = self;
        positions.clone_from(&source.positions);
        triangles.clone_from(&source.triangles);
        classes.clone_from(&source.classes);
        fragments.clone_from(&source.fragments);
        *face_count = source.face_count;
    }
}

impl Mesh {
    /// Empties the mesh, keeping its buffers.
    pub fn clear(&mut self) {
        self.positions.clear();
        self.triangles.clear();
        self.classes.clear();
        self.fragments.clear();
        self.face_count = 0;
    }

    /// The name exporters give group `g` ([`group_name`]).
    pub fn group_name(&self, g: usize) -> String {
        group_name(self.fragments[g].fragment)
    }

    /// The class of triangle `t`.
    pub fn class(&self, t: usize) -> FaceClass {
        FaceClass::from_u8(self.classes[t]).unwrap_or(FaceClass::Exterior)
    }

    /// The mesh digest: BLAKE3 over, in order, every position as 3 × f32 LE, every triangle as
    /// 3 × u32 LE (global indices), every triangle class as one byte, and for every fragment its
    /// id, vertex start, vertex count, triangle start and triangle count as 5 × u32 LE. Hex.
    pub fn digest(&self) -> String {
        let mut h = blake3::Hasher::new();
        let mut buf = vec![0u8; 1 << 16];
        let mut fill = 0;
        let mut put = |h: &mut blake3::Hasher, bytes: &[u8]| {
            if fill + bytes.len() > buf.len() {
                h.update(&buf[..fill]);
                fill = 0;
            }
            buf[fill..fill + bytes.len()].copy_from_slice(bytes);
            fill += bytes.len();
        };
        for p in &self.positions {
            for c in p {
                put(&mut h, &c.to_le_bytes());
            }
        }
        for t in &self.triangles {
            for i in t {
                put(&mut h, &i.to_le_bytes());
            }
        }
        for c in &self.classes {
            put(&mut h, &[*c]);
        }
        for f in &self.fragments {
            for v in [
                f.fragment.0,
                f.vertex_start,
                f.vertex_count,
                f.triangle_start,
                f.triangle_count,
            ] {
                put(&mut h, &v.to_le_bytes());
            }
        }
        h.update(&buf[..fill]);
        h.finalize().to_hex().to_string()
    }

    /// Axis-aligned bounds of the finite positions, or `None` if there are none.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut any = false;
        for p in &self.positions {
            if p.iter().all(|c| c.is_finite()) {
                any = true;
                for i in 0..3 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
        }
        any.then_some((lo, hi))
    }

    /// Appends one convex quad (counter-clockwise seen from outside) as two triangles.
    #[inline]
    pub(crate) fn push_quad(&mut self, q: [u32; 4], class: FaceClass) {
        self.triangles
            .extend_from_slice(&[[q[0], q[1], q[2]], [q[0], q[2], q[3]]]);
        self.classes
            .extend_from_slice(&[class.as_u8(), class.as_u8()]);
        self.face_count += 1;
    }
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
                if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) && self.bad.is_none() {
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

#[cfg(test)]
mod tests {
    use super::*;
    use common::ids::EntityId;

    fn quad_faces() -> (Vec<BoundaryFace>, Vec<Position>) {
        // Two faces of two fragments listed out of fragment order.
        let positions: Vec<Position> = (0..8).map(|i| Position::new(i as f32, 0.0, 0.0)).collect();
        let face = |m: [u32; 4], fragment: u32| BoundaryFace {
            masses: m.map(MassId),
            vertices: m.map(VertexId),
            entity: EntityId(fragment),
            fragment: FragmentId(fragment),
            face: 0,
            kind: face_kind::EXTERIOR,
            reserved: [0; 2],
        };
        (
            vec![face([4, 5, 6, 7], 1), face([0, 1, 2, 3], 0)],
            positions,
        )
    }

    #[test]
    fn ungrouped_input_is_grouped_by_ascending_fragment() {
        let (faces, positions) = quad_faces();
        let mut a = Affectation::new();
        let mesh = a.build(&faces, &positions).unwrap();
        assert_eq!(mesh.fragments.len(), 2);
        assert_eq!(mesh.fragments[0].fragment, FragmentId(0));
        assert_eq!(mesh.positions[0], [0.0, 0.0, 0.0]);
        assert_eq!(
            mesh.triangles,
            vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]
        );
    }

    #[test]
    fn bad_ids_are_reported_with_the_face() {
        let (mut faces, positions) = quad_faces();
        faces[1].masses[2] = MassId(99);
        let e = Affectation::new().build(&faces, &positions).unwrap_err();
        assert!(
            e.to_string().contains("face 1") && e.to_string().contains("99"),
            "{e}"
        );
        let (mut faces, positions) = quad_faces();
        faces[0].kind = 7;
        let e = Affectation::new().build(&faces, &positions).unwrap_err();
        assert!(e.to_string().contains("kind 7"), "{e}");
    }

    #[test]
    fn non_finite_positions_are_refused() {
        let (faces, mut positions) = quad_faces();
        positions[5].y = f32::NAN;
        let e = Affectation::new().build(&faces, &positions).unwrap_err();
        assert!(
            e.to_string().contains("mass 5") && e.to_string().contains("non-finite"),
            "{e}"
        );
    }

    #[test]
    fn stamps_survive_wrapping() {
        let (faces, positions) = quad_faces();
        let mut a = Affectation::new();
        let first = a.build(&faces, &positions).unwrap().clone();
        a.stamp = u32::MAX - 1;
        assert_eq!(a.build(&faces, &positions).unwrap(), &first);
        assert_eq!(a.build(&faces, &positions).unwrap(), &first);
    }
}
