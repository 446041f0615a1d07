//! The state derived from the map and kept up to date on demand: the topological vertex of every
//! boundary corner (from the faces unsewn since the last refresh) and the fragments (a union-find
//! over the entities through sewn faces, which [`super::fragments`] spares most frames).

use super::structure::Topology;
use crate::layout::{CORNER_FACE_DARTS, DARTS_PER_FACE};
use common::ids::{FragmentId, MassId, VertexId};
use common::lattice::{CORNERS, FACE_CORNERS, FACES, corner_across, opposite_face};

impl Topology {
    /// The volume corners of a topological vertex, from one of them: ≤ 8 corners linked through sewn
    /// faces (the vertex orbit ⟨α1, α2, α3⟩ read corner by corner). A sewn face is sewn to its
    /// construction partner (faces are only unsewn), whose coincident corner is the lattice's
    /// corner across ([`corner_across`]): so the walk reads the entity-level neighbour table, not
    /// α3, whose darts lie far apart in memory (`is_valid` ties the two together).
    fn vertex_corners(&self, vc: usize, out: &mut [u32; 8]) -> usize {
        out[0] = vc as u32;
        // Per queued corner, the faces not to follow: the one it was reached through leads back.
        let mut skip = [0u8; 8];
        let mut len = 1;
        let mut head = 0;
        while head < len {
            let x = out[head] as usize;
            let (e, c) = (x / CORNERS, x % CORNERS);
            let open = !self.free_faces[e] & !skip[head] & CORNER_FACE_MASK[c];
            head += 1;
            if open == 0 {
                continue;
            }
            for axis in 0..3 {
                // The face of `axis` that holds corner `c`: its − face, or its + face.
                let f = 2 * axis + ((c >> axis) & 1);
                if open & (1 << f) == 0 {
                    continue;
                }
                let n = self.neighbour(e, f) as usize;
                let yc = (n * CORNERS + corner_across(c, axis)) as u32;
                if !out[..len].contains(&yc) && len < out.len() {
                    out[len] = yc;
                    skip[len] = 1 << opposite_face(f);
                    len += 1;
                }
            }
        }
        len
    }

    fn refresh_vertex_of(&mut self, vc: usize) {
        let (e, c) = (vc / CORNERS, vc % CORNERS);
        let mask = CORNER_FACE_MASK[c];
        if self.free_faces[e] & mask == mask {
            // All 3 faces at the corner are free: the corner is a vertex on its own.
            self.vertex[vc] = VertexId(self.corner_mass(vc));
            return;
        }
        let mut corners = [0u32; 8];
        let len = self.vertex_corners(vc, &mut corners);
        let id = corners[..len]
            .iter()
            .map(|&c| self.corner_mass(c as usize))
            .min()
            .unwrap_or(u32::MAX);
        for &c in &corners[..len] {
            self.vertex[c as usize] = VertexId(id);
        }
    }

    /// Brings the vertex ids and fragments up to date (after unsews). Cost: O(changed corners) for
    /// vertices; for fragments, the searches from the faces unsewn since (about twice the smaller
    /// part of each split), or O(entities) when they would see too many ([`super::fragments`]).
    pub fn refresh(&mut self) {
        self.refresh_vertices();
        if self.fragments_all_dirty || self.fragments_refreshed < self.unsewn.len() {
            self.refresh_fragments_incrementally();
        }
    }

    /// Brings the vertex ids of the boundary faces' corners up to date: O(corners of the faces
    /// unsewn since the last refresh), or O(boundary faces) after a resync or a long drain.
    pub fn refresh_vertices(&mut self) {
        const NONE: VertexId = VertexId(u32::MAX);
        // Beyond this many dirty faces, recomputing every free corner costs less.
        if (self.unsewn.len() - self.refreshed) * 2 > dirty_capacity(self.vertex.len()) {
            self.all_dirty = true;
        }
        if self.all_dirty {
            // Only the corners of α3-free faces are published: compute those (and their orbits).
            self.vertex.fill(NONE);
            for e in 0..self.entity_count {
                let mut free = self.free_faces[e];
                while free != 0 {
                    let f = free.trailing_zeros() as usize;
                    free &= free - 1;
                    for &c in &FACE_CORNERS[f] {
                        let vc = e * CORNERS + c as usize;
                        if self.vertex[vc] == NONE {
                            self.refresh_vertex_of(vc);
                        }
                    }
                }
            }
            self.all_dirty = false;
        } else {
            // Every corner whose orbit changed is in the new orbit of a corner of a dirty face:
            // clear those corners, then recompute each orbit once.
            let unsewn = core::mem::take(&mut self.unsewn);
            let corners = |i: &u32| {
                let (e, f) = (*i as usize / FACES, *i as usize % FACES);
                FACE_CORNERS[f].map(move |c| e * CORNERS + c as usize)
            };
            let dirty = || unsewn[self.refreshed..].iter().flatten().flat_map(corners);
            for vc in dirty() {
                self.vertex[vc] = NONE;
            }
            for vc in dirty() {
                if self.vertex[vc] == NONE {
                    self.refresh_vertex_of(vc);
                }
            }
            self.unsewn = unsewn;
        }
        self.refreshed = self.unsewn.len();
    }

    /// Recomputes the fragments: connected components of volumes through sewn faces, by union-find
    /// over the entities (every root is the smallest entity of its component). O(entities).
    pub fn refresh_fragments(&mut self) {
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                let up = p[p[x as usize] as usize];
                p[x as usize] = up;
                x = up;
            }
            x
        }
        let p = &mut self.fragment;
        for (e, slot) in p.iter_mut().enumerate() {
            *slot = e as u32;
        }
        for (e, (&free, plus)) in self.free_faces.iter().zip(&self.plus).enumerate() {
            // Every sewn face once, from its + side (the face of its partner is the − face of the
            // same axis), and the entity's own root found once for its three.
            let sewn = !free & PLUS_FACES;
            if sewn == 0 {
                continue;
            }
            let mut root = find(p, e as u32);
            for f in [1, 3, 5] {
                if sewn & (1 << f) == 0 {
                    continue;
                }
                // A sewn face is sewn to its construction partner (faces are only unsewn).
                let other = find(p, plus[f / 2]);
                if root < other {
                    p[other as usize] = root;
                } else if other < root {
                    p[root as usize] = other;
                    root = other;
                }
            }
        }
        let mut count = 0;
        for e in 0..self.entity_count {
            let r = find(p, e as u32);
            p[e] = r;
            if r as usize == e {
                count += 1;
            }
        }
        self.fragment_count = count;
        self.fragments_all_dirty = false;
        self.fragments_refreshed = self.unsewn.len();
        self.search.counts[1] += 1;
    }

    /// Number of fragments (as of the last [`Topology::refresh`]).
    pub fn fragment_count(&self) -> usize {
        self.fragment_count
    }

    /// The fragment of every entity (as of the last [`Topology::refresh`]).
    pub fn fragments(&self) -> impl ExactSizeIterator<Item = FragmentId> + '_ {
        self.fragment.iter().map(|&f| FragmentId(f))
    }

    /// The topological vertex of a mass's corner: the smallest mass over the corners of its vertex
    /// orbit ⟨α1, α2, α3⟩. O(orbit) = O(1) (at most 8 corners); always current.
    pub fn vertex_of(&self, m: MassId) -> VertexId {
        let mut corners = [0u32; 8];
        let len = self.vertex_corners(self.corner_of[m.index()] as usize, &mut corners);
        VertexId(
            corners[..len]
                .iter()
                .map(|&c| self.corner_mass(c as usize))
                .min()
                .unwrap_or(m.0),
        )
    }
}

/// The bits of the +x, +y and +z faces ([`common::lattice::FACE_CORNERS`] order).
const PLUS_FACES: u8 = 0b10_1010;

/// Per corner, the bits of the 3 faces that hold it.
const CORNER_FACE_MASK: [u8; CORNERS] = {
    let mut t = [0u8; CORNERS];
    let mut c = 0;
    while c < CORNERS {
        let mut i = 0;
        while i < 3 {
            t[c] |= 1 << (CORNER_FACE_DARTS[c][i] as usize / DARTS_PER_FACE);
            i += 1;
        }
        c += 1;
    }
    t
};

/// Faces queued for a vertex-id refresh before a refresh of every boundary corner is cheaper.
fn dirty_capacity(masses: usize) -> usize {
    (masses / 8).max(64)
}
