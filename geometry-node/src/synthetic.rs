//! Synthetic inputs for tests and benchmarks: a box of `nx × ny × nz` entities and the topology
//! frames the topology node produces for it, without running the other nodes.
//!
//! The numbering follows the contract exactly: entities in x-fastest order
//! (`e = i + nx·(j + ny·k)`), masses `8·e + corner` ([`common::lattice`] corner order), a face between
//! two entities stays sewn unless the caller's predicate unsews it, a topological vertex's id is the
//! smallest mass id of its orbit ⟨α1, α2, α3⟩ (the entity corners at one lattice node connected
//! through sewn faces), a fragment's id is its smallest entity id, and faces are listed by
//! `(entity, face)`. An unsewn face with a neighbour is a crack face, a face without one exterior.

use common::ids::{EntityId, FragmentId, MassId, UnionId, VertexId};
use common::lattice::{CORNER_OFFSETS, CORNERS, FACE_CORNERS, FACES, face_axis};
use common::payload::{BoundaryFace, ModelMass, Position, face_kind};

/// A box of hexahedral entities at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxModel {
    /// Entities along x.
    pub nx: usize,
    /// Entities along y.
    pub ny: usize,
    /// Entities along z.
    pub nz: usize,
    /// Edge length of an entity, metres.
    pub edge: f32,
}

impl BoxModel {
    /// A box of `nx × ny × nz` entities of edge `edge` metres, its minimum corner at the origin.
    pub const fn new(nx: usize, ny: usize, nz: usize, edge: f32) -> Self {
        Self { nx, ny, nz, edge }
    }

    /// The paper's block: 70 × 70 × 10 entities of 1 cm.
    pub const fn paper_block() -> Self {
        Self::new(70, 70, 10, 0.01)
    }

    /// Number of entities.
    pub const fn entity_count(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// Number of masses.
    pub const fn mass_count(&self) -> usize {
        self.entity_count() * CORNERS
    }

    /// The block's volume, cubic metres.
    pub fn volume(&self) -> f64 {
        self.entity_count() as f64 * f64::from(self.edge).powi(3)
    }

    /// The entity at lattice cell `(i, j, k)`.
    pub const fn entity(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.nx * (j + self.ny * k)
    }

    /// The lattice cell of entity `e`.
    pub const fn cell(&self, e: usize) -> [usize; 3] {
        [
            e % self.nx,
            (e / self.nx) % self.ny,
            e / (self.nx * self.ny),
        ]
    }

    /// The mass at `corner` of entity `e`.
    pub const fn mass(e: usize, corner: usize) -> usize {
        CORNERS * e + corner
    }

    /// The neighbour of `e` across its local face `face`, if any.
    pub fn neighbour(&self, e: usize, face: usize) -> Option<usize> {
        let mut c = self.cell(e).map(|v| v as isize);
        let axis = face_axis(face);
        c[axis] += if face % 2 == 1 { 1 } else { -1 };
        let dims = [self.nx, self.ny, self.nz];
        (0..3)
            .all(|a| c[a] >= 0 && (c[a] as usize) < dims[a])
            .then(|| self.entity(c[0] as usize, c[1] as usize, c[2] as usize))
    }

    /// The lattice node of `corner` of entity `e`, as a flat index over `(nx+1) × (ny+1) × (nz+1)`.
    fn node(&self, e: usize, corner: usize) -> usize {
        let c = self.cell(e);
        let o = CORNER_OFFSETS[corner];
        let (i, j, k) = (
            c[0] + o[0] as usize,
            c[1] + o[1] as usize,
            c[2] + o[2] as usize,
        );
        i + (self.nx + 1) * (j + (self.ny + 1) * k)
    }

    /// Rest positions of every mass.
    pub fn rest_positions(&self) -> Vec<Position> {
        self.positions_with(|_, p| p)
    }

    /// Positions of every mass: `f(entity, rest position)`.
    pub fn positions_with(&self, mut f: impl FnMut(usize, [f32; 3]) -> [f32; 3]) -> Vec<Position> {
        let mut out = Vec::with_capacity(self.mass_count());
        for e in 0..self.entity_count() {
            let c = self.cell(e);
            for o in CORNER_OFFSETS {
                let rest = [0, 1, 2].map(|a| (c[a] + o[a] as usize) as f32 * self.edge);
                let [x, y, z] = f(e, rest);
                out.push(Position::new(x, y, z));
            }
        }
        out
    }

    /// The model message's masses: rest position, entity, corner and initial union (the smallest
    /// mass at the lattice node).
    pub fn model_masses(&self) -> Vec<ModelMass> {
        let rest = self.rest_positions();
        let nodes = (self.nx + 1) * (self.ny + 1) * (self.nz + 1);
        let mut smallest = vec![u32::MAX; nodes];
        for e in 0..self.entity_count() {
            for c in 0..CORNERS {
                let n = self.node(e, c);
                smallest[n] = smallest[n].min(Self::mass(e, c) as u32);
            }
        }
        let mut out = Vec::with_capacity(self.mass_count());
        for e in 0..self.entity_count() {
            for c in 0..CORNERS {
                out.push(ModelMass {
                    rest: rest[Self::mass(e, c)],
                    entity: EntityId(e as u32),
                    corner: c as u32,
                    initial_union: UnionId(smallest[self.node(e, c)]),
                });
            }
        }
        out
    }

    /// The boundary faces of the intact box: its exterior faces, one fragment, one vertex per
    /// lattice node.
    pub fn intact_faces(&self) -> Vec<BoundaryFace> {
        self.faces(|_, _, _| false)
    }

    /// The boundary faces when every face is unsewn: every entity its own fragment, every corner its
    /// own vertex, every face a boundary face.
    pub fn fully_split_faces(&self) -> Vec<BoundaryFace> {
        self.faces(|_, _, _| true)
    }

    /// The boundary faces when the faces between cells `i = x − 1` and `i = x` are unsewn: two
    /// fragments (for `0 < x < nx`).
    pub fn split_plane_faces(&self, x: usize) -> Vec<BoundaryFace> {
        self.faces(|a, b, axis| axis == 0 && self.cell(a)[0].max(self.cell(b)[0]) == x)
    }

    /// The boundary faces when `unsewn(a, b, axis)` says which faces between face-adjacent entities
    /// `a < b` (along `axis`) are unsewn.
    pub fn faces(&self, unsewn: impl Fn(usize, usize, usize) -> bool) -> Vec<BoundaryFace> {
        let entities = self.entity_count();
        // Per entity face: sewn to its neighbour?
        let mut sewn = vec![false; entities * FACES];
        for e in 0..entities {
            for f in 0..FACES {
                if let Some(n) = self.neighbour(e, f) {
                    let (a, b) = (e.min(n), e.max(n));
                    sewn[e * FACES + f] = !unsewn(a, b, face_axis(f));
                }
            }
        }
        // Vertices: union the corners that a sewn face joins (each shared corner pair).
        let mut vertex = UnionFind::new(self.mass_count());
        let mut fragment = UnionFind::new(entities);
        for e in 0..entities {
            for f in 0..FACES {
                if !sewn[e * FACES + f] {
                    continue;
                }
                let Some(n) = self.neighbour(e, f) else {
                    continue;
                };
                fragment.union(e, n);
                let axis = face_axis(f);
                for &c in &FACE_CORNERS[f] {
                    let c = c as usize;
                    vertex.union(Self::mass(e, c), Self::mass(n, c ^ (1 << axis)));
                }
            }
        }
        let mut out = Vec::new();
        for e in 0..entities {
            for f in 0..FACES {
                if sewn[e * FACES + f] {
                    continue;
                }
                let corners = FACE_CORNERS[f].map(|c| Self::mass(e, c as usize));
                out.push(BoundaryFace {
                    masses: corners.map(|m| MassId(m as u32)),
                    vertices: corners.map(|m| VertexId(vertex.smallest(m) as u32)),
                    entity: EntityId(e as u32),
                    fragment: FragmentId(fragment.smallest(e) as u32),
                    face: f as u8,
                    kind: if self.neighbour(e, f).is_some() {
                        face_kind::CRACK
                    } else {
                        face_kind::EXTERIOR
                    },
                    reserved: [0; 2],
                });
            }
        }
        out
    }
}

/// Union-find whose representative is always the smallest element (the contract's id rule).
#[derive(Debug)]
struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }

    fn smallest(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.smallest(a), self.smallest(b));
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        self.parent[hi] = lo;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_block_has_the_documented_face_counts() {
        let b = BoxModel::paper_block();
        assert_eq!(b.intact_faces().len(), 12_600);
        assert_eq!(b.fully_split_faces().len(), 294_000);
    }

    #[test]
    fn intact_vertices_are_the_smallest_mass_at_each_node() {
        let b = BoxModel::new(2, 2, 2, 1.0);
        let masses = b.model_masses();
        for f in b.intact_faces() {
            for k in 0..4 {
                let m = f.masses[k].index();
                assert_eq!(f.vertices[k].0, masses[m].initial_union.0);
                assert_eq!(f.fragment, FragmentId(0));
                assert_eq!(f.kind, face_kind::EXTERIOR);
            }
        }
    }

    #[test]
    fn a_split_plane_makes_two_fragments_with_crack_faces() {
        let b = BoxModel::new(4, 2, 2, 1.0);
        let faces = b.split_plane_faces(2);
        let mut fragments: Vec<u32> = faces.iter().map(|f| f.fragment.0).collect();
        fragments.dedup();
        fragments.sort_unstable();
        fragments.dedup();
        assert_eq!(fragments, vec![0, 2]);
        let cracks = faces.iter().filter(|f| f.kind == face_kind::CRACK).count();
        assert_eq!(cracks, 2 * 2 * 2);
    }
}
