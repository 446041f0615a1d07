//! A frame's mesh: triangles grouped by fragment ([`Mesh`], [`FragmentRange`]), each knowing what
//! it shows ([`FaceClass`], which sets its colour everywhere), and the mesh digest.
//!
//! [`crate::affectation::Affectation::build`] makes the mesh of the geometry view: it welds the
//! faces' corners by topological vertex, so volumes sewn together share vertices and render as one
//! connected body, while fragments (which share no topological vertex) get disjoint vertex ranges. Every quad `(a, b, c, d)` (counter-clockwise seen
//! from outside, [`common::lattice::FACE_CORNERS`] order) becomes the triangles `(a, b, c)` and
//! `(a, c, d)`, so the triangles' winding, and hence their normals, point outwards.

use common::ids::FragmentId;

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

/// Appends `values` to `buf` as little-endian `u32`s, written in place (the exporters' index
/// buffers: a push per value was a capacity check each).
pub(crate) fn extend_u32_le(buf: &mut Vec<u8>, values: &[u32]) {
    let start = buf.len();
    buf.resize(start + 4 * values.len(), 0);
    for (out, v) in buf[start..].chunks_exact_mut(4).zip(values) {
        out.copy_from_slice(&v.to_le_bytes());
    }
}

/// Feeds `items` to `h` as the little-endian bytes of the `K` words `words` gives each, through
/// `buf` a buffer-full at a time (the same stream as item by item: the hasher does not see where
/// one update ends).
fn hash_le<T, const K: usize>(
    h: &mut blake3::Hasher,
    buf: &mut [u8],
    items: &[T],
    words: impl Fn(&T) -> [u32; K],
) {
    for chunk in items.chunks(buf.len() / (4 * K)) {
        for (out, item) in buf.chunks_exact_mut(4 * K).zip(chunk) {
            for (b, w) in out.chunks_exact_mut(4).zip(words(item)) {
                b.copy_from_slice(&w.to_le_bytes());
            }
        }
        h.update(&buf[..chunk.len() * 4 * K]);
    }
}

/// A triangle mesh grouped by fragment: vertices and triangles of a fragment are contiguous, and a
/// fragment's triangles index only its own vertices.
#[derive(Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres; finite (the builders refuse a non-finite position:
    /// [`crate::affectation::is_finite`]), which the renderer relies on.
    pub positions: Vec<[f32; 3]>,
    /// Triangles as global vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// The [`FaceClass`] of every triangle (as `u8`).
    pub classes: Vec<u8>,
    /// Fragment ranges, ascending fragment id.
    pub fragments: Vec<FragmentRange>,
    /// Number of source faces (quads) the triangles came from.
    pub face_count: usize,
    /// Every triangle lies on a closed surface of its own cell (the topology and masses views'
    /// volumes, each wound counter-clockwise from outside), so a triangle seen from behind is
    /// never the first one a ray meets, even on a cell the physics turned inside out (a ray
    /// crosses a closed surface as often inwards as outwards), and the renderer passes over back
    /// faces. False for the geometry view: its fragments' surfaces are closed too, but a surface
    /// turned inside out there would show a hole into the body.
    pub closed_cells: bool,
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
            closed_cells: self.closed_cells,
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
            closed_cells,
        } = self;
        positions.clone_from(&source.positions);
        triangles.clone_from(&source.triangles);
        classes.clone_from(&source.classes);
        fragments.clone_from(&source.fragments);
        *face_count = source.face_count;
        *closed_cells = source.closed_cells;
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
        self.closed_cells = false;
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
        // An f32's little-endian bytes are those of its bits.
        hash_le(&mut h, &mut buf, &self.positions, |p| p.map(f32::to_bits));
        hash_le(&mut h, &mut buf, &self.triangles, |t| *t);
        h.update(&self.classes);
        hash_le(&mut h, &mut buf, &self.fragments, |f| {
            [
                f.fragment.0,
                f.vertex_start,
                f.vertex_count,
                f.triangle_start,
                f.triangle_count,
            ]
        });
        h.finalize().to_hex().to_string()
    }

    /// Axis-aligned bounds of the positions, or `None` if there are none.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.positions {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        (!self.positions.is_empty()).then_some((lo, hi))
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
