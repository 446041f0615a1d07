//! A topology frame recomputed from the membership: which face pairs are still sewn, and by
//! union-find the topological vertices and the fragments. O(faces), no allocation after
//! construction.

use super::structure::{NONE, Oracle};
use common::lattice::{CORNERS, FACE_CORNERS, FACES};
use common::payload::{BoundaryFace, CONTRACT_VERSION, FLAG_END_OF_RUN, TopologyHeader, face_kind};
use common::{EntityId, FragmentId, VertexId};

fn find(p: &mut [u32], mut x: u32) -> u32 {
    while p[x as usize] != x {
        let up = p[p[x as usize] as usize];
        p[x as usize] = up;
        x = up;
    }
    x
}

/// Links the sets of `a` and `b`, keeping the smaller root (so a root is its set's minimum).
fn link(p: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(p, a), find(p, b));
    if ra < rb {
        p[rb as usize] = ra;
    } else if rb < ra {
        p[ra as usize] = rb;
    }
}

impl Oracle {
    /// The topology frame of the current membership: header and faces sorted by `(entity, face)`.
    pub fn frame(&mut self, end_of_run: bool) -> (TopologyHeader, &[BoundaryFace]) {
        for (i, v) in self.vertex.iter_mut().enumerate() {
            *v = i as u32;
        }
        for (i, f) in self.fragment.iter_mut().enumerate() {
            *f = i as u32;
        }
        for s in 0..self.partner.len() {
            let p = self.partner[s];
            if p == NONE {
                self.sewn[s] = false;
                continue;
            }
            let (e, f) = (s / FACES, s % FACES);
            let own = FACE_CORNERS[f].map(|c| self.mass_at[e * CORNERS + c as usize]);
            let other = self.partner_masses[s];
            let sewn = (0..4).all(|i| self.unions[own[i].index()] == self.unions[other[i].index()]);
            self.sewn[s] = sewn;
            if sewn && (p as usize) > s {
                for i in 0..4 {
                    link(&mut self.vertex, own[i].0, other[i].0);
                }
                link(&mut self.fragment, e as u32, p / FACES as u32);
            }
        }
        let mut fragments = 0u32;
        for e in 0..self.entity_count {
            if find(&mut self.fragment, e as u32) == e as u32 {
                fragments += 1;
            }
        }
        self.faces.clear();
        for s in 0..self.partner.len() {
            if self.sewn[s] {
                continue;
            }
            let (e, f) = (s / FACES, s % FACES);
            let masses = FACE_CORNERS[f].map(|c| self.mass_at[e * CORNERS + c as usize]);
            let vertices = masses.map(|m| VertexId(find(&mut self.vertex, m.0)));
            let fragment = FragmentId(find(&mut self.fragment, e as u32));
            self.faces.push(BoundaryFace {
                masses,
                vertices,
                entity: EntityId(e as u32),
                fragment,
                face: f as u8,
                kind: if self.partner[s] == NONE {
                    face_kind::EXTERIOR
                } else {
                    face_kind::CRACK
                },
                reserved: [0; 2],
            });
        }
        let header = TopologyHeader {
            contract_version: CONTRACT_VERSION,
            face_count: self.faces.len() as u32,
            split_events: self.applied,
            step: self.last_step,
            fragment_count: fragments,
            flags: if end_of_run { FLAG_END_OF_RUN } else { 0 },
        };
        (header, &self.faces)
    }
}
