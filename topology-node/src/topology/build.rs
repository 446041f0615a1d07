//! Construction: one hexahedron per entity from the model message, α3-sewn where two entities'
//! faces share their 4 corner unions (faces matched by a counting sort on their smallest union).

use super::error::ModelBuildError;
use super::indexing::{dart_of, face_unions, sort4};
use super::structure::{MAX_ENTITIES, Topology};
use crate::gmap::GMap3;
use crate::layout::{DARTS_PER_FACE, DARTS_PER_VOLUME, VOLUME_TEMPLATE, local_dart};
use common::ids::check_union_ids;
use common::ids::{MassId, UnionId, VertexId};
use common::lattice::{CORNERS, FACES};
use common::payload::{ModelHeader, ModelMass};

impl Topology {
    /// Builds the topology of a model: one hexahedron per entity, α3-sewn along every face whose 4
    /// corner masses share unions, pairwise, with the 4 corner masses of another entity's face.
    pub fn from_model(header: &ModelHeader, masses: &[ModelMass]) -> Result<Self, ModelBuildError> {
        let entity_count = header.entity_count as usize;
        if header.mass_count as usize != masses.len() || entity_count * CORNERS != masses.len() {
            return Err(ModelBuildError::Counts {
                mass_count: header.mass_count,
                entity_count: header.entity_count,
                found: masses.len(),
            });
        }
        if header.entity_count > MAX_ENTITIES {
            return Err(ModelBuildError::TooLarge {
                entity_count: header.entity_count,
                max_entities: MAX_ENTITIES,
            });
        }
        let n = masses.len();
        // Association tables.
        let mut mass_at = vec![MassId(u32::MAX); n];
        let mut corner_of = vec![0u32; n];
        let mut unions = vec![UnionId(0); n];
        for (m, mm) in masses.iter().enumerate() {
            if mm.entity.index() >= entity_count || mm.corner >= CORNERS as u32 {
                return Err(ModelBuildError::OutOfRange {
                    mass: m as u32,
                    entity: mm.entity.0,
                    corner: mm.corner,
                    entity_count: header.entity_count,
                });
            }
            let vc = mm.entity.index() * CORNERS + mm.corner as usize;
            if mass_at[vc].0 != u32::MAX {
                return Err(ModelBuildError::DuplicateCorner {
                    entity: mm.entity.0,
                    corner: mm.corner,
                    first: mass_at[vc].0,
                    second: m as u32,
                });
            }
            mass_at[vc] = MassId(m as u32);
            corner_of[m] = vc as u32;
            unions[m] = mm.initial_union;
        }
        // n masses, n distinct corners out of n: every corner is claimed.
        check_union_ids(&unions).map_err(|(mass, union)| ModelBuildError::BadUnion {
            mass: mass.0,
            union: union.0,
        })?;

        let partner = match_faces(entity_count, &mass_at, &unions)?;
        // Every volume is the same 48-dart template shifted by 48·e, and α3 links each matched
        // face to its partner: each array is written once, sequentially, into memory hinted for
        // huge pages (37.6 MB for 70×70×10: first-touch page faults would dominate otherwise).
        let darts = n * 6;
        let alpha: [Vec<u32>; 4] = core::array::from_fn(|i| {
            let mut a = common::memory::huge_page_vec(darts);
            if i < 3 {
                let column: [u32; DARTS_PER_VOLUME] = VOLUME_TEMPLATE.map(|t| t[i]);
                for e in 0..entity_count {
                    let base = (e * DARTS_PER_VOLUME) as u32;
                    a.extend(column.iter().map(|&x| x + base));
                }
            } else {
                let mut face = [0u32; DARTS_PER_FACE];
                for (i, &code) in partner.iter().enumerate() {
                    link_face(&mut face, (i * DARTS_PER_FACE) as u32, code);
                    a.extend_from_slice(&face);
                }
            }
            a
        });
        let mut free_faces = vec![0b11_1111u8; entity_count];
        let mut original = vec![0u8; entity_count];
        let mut boundary_count = entity_count * FACES;
        for (i, &p) in partner.iter().enumerate() {
            if p != NO_PARTNER {
                free_faces[i / FACES] &= !(1 << (i % FACES));
                original[i / FACES] |= 1 << (i % FACES);
                boundary_count -= 1;
            }
        }
        let (mut plus, mut minus) = (
            vec![[u32::MAX; 3]; entity_count],
            vec![[u32::MAX; 3]; entity_count],
        );
        for (i, &p) in partner.iter().enumerate() {
            if p != NO_PARTNER {
                let (e, f) = (i / FACES, i % FACES);
                let side = if f & 1 == 1 { &mut plus } else { &mut minus };
                side[e][f / 2] = (p >> 3) / FACES as u32;
            }
        }
        drop(partner);
        let strides = lattice_strides(&plus, &minus);
        let masses_by_corner = mass_at.iter().enumerate().all(|(vc, m)| m.index() == vc);
        let mut topo = Self {
            gmap: GMap3::from_arrays(alpha),
            entity_count,
            mass_at,
            corner_of,
            unions,
            free_faces,
            original,
            boundary_count,
            next_sequence: 0,
            last_step: 0,
            faces_unsewn: 0,
            unsewn: Vec::new(),
            vertex: vec![VertexId(0); n],
            refreshed: 0,
            all_dirty: true,
            plus,
            minus,
            strides,
            masses_by_corner,
            fragment: vec![0; entity_count],
            fragment_count: 0,
            fragments_all_dirty: true,
            fragments_refreshed: 0,
            search: Default::default(),
        };
        topo.refresh();
        Ok(topo)
    }
}

/// No α3 partner: the face is on the exterior.
const NO_PARTNER: u32 = u32::MAX;

/// The offset per axis at which every entity's construction partners lie (`e + s` across its +
/// face, `e − s` across its − face), if there is one for every axis; an axis along which no
/// face is sewn takes any (no neighbour is ever asked across it).
fn lattice_strides(plus: &[[u32; 3]], minus: &[[u32; 3]]) -> Option<[u32; 3]> {
    let mut strides = [0u32; 3];
    for a in 0..3 {
        let first = plus.iter().enumerate().find(|(_, p)| p[a] != NO_PARTNER);
        if let Some((e, p)) = first {
            strides[a] = p[a].wrapping_sub(e as u32);
        }
    }
    let regular = plus.iter().zip(minus).enumerate().all(|(e, (p, m))| {
        let e = e as u32;
        (0..3).all(|a| {
            (p[a] == NO_PARTNER || p[a] == e.wrapping_add(strides[a]))
                && (m[a] == NO_PARTNER || m[a] == e.wrapping_sub(strides[a]))
        })
    });
    regular.then_some(strides)
}

/// Finds, for every face `6·e + f`, the other entity's face that shares its 4 corner unions, if
/// any: `NO_PARTNER`, or `(6·b + g) << 3 | p0 << 1 | forward` where `p0` is the position in the
/// partner's face of this face's corner 0 and `forward` whether the partner's corners run the same
/// way. Faces are bucketed by their smallest corner union (a counting sort), then matched within
/// each small bucket.
fn match_faces(
    entity_count: usize,
    mass_at: &[MassId],
    unions: &[UnionId],
) -> Result<Vec<u32>, ModelBuildError> {
    let faces = entity_count * FACES;
    let n = unions.len();
    let mut keys: Vec<[u32; 4]> = Vec::with_capacity(faces);
    let mut start = vec![0u32; n + 1];
    for e in 0..entity_count {
        for f in 0..FACES {
            let k = sort4(face_unions(mass_at, unions, e, f));
            if k[0] == k[1] || k[1] == k[2] || k[2] == k[3] {
                return Err(ModelBuildError::CollapsedFace {
                    entity: e as u32,
                    face: f as u32,
                });
            }
            start[k[0] as usize + 1] += 1;
            keys.push(k);
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; faces];
    for (i, k) in keys.iter().enumerate() {
        let slot = &mut fill[k[0] as usize];
        order[*slot as usize] = i as u32;
        *slot += 1;
    }
    drop(fill);
    let mut partner = vec![NO_PARTNER; faces];
    for b in 0..n {
        let bucket = &order[start[b] as usize..start[b + 1] as usize];
        for (x, &i) in bucket.iter().enumerate() {
            let non_manifold = ModelBuildError::NonManifold {
                entity: i / FACES as u32,
                face: i % FACES as u32,
            };
            let mut found = None;
            for &j in &bucket[x + 1..] {
                if keys[i as usize] == keys[j as usize] {
                    if found.is_some() {
                        return Err(non_manifold);
                    }
                    found = Some(j as usize);
                }
            }
            if let Some(j) = found {
                // Faces before `i` that match it were paired with it already: a third face.
                if partner[i as usize] != NO_PARTNER {
                    return Err(non_manifold);
                }
                let i = i as usize;
                partner[i] = orient(mass_at, unions, i, j)?;
                partner[j] = orient(mass_at, unions, j, i)?;
            }
        }
    }
    Ok(partner)
}

/// The match code of face `i = 6·A + f` against face `j = 6·B + g` (see [`match_faces`]).
fn orient(
    mass_at: &[MassId],
    unions: &[UnionId],
    i: usize,
    j: usize,
) -> Result<u32, ModelBuildError> {
    let (a, f) = (i / FACES, i % FACES);
    let (b, g) = (j / FACES, j % FACES);
    let mismatch = ModelBuildError::Mismatch {
        a_entity: a as u32,
        a_face: f as u32,
        b_entity: b as u32,
        b_face: g as u32,
    };
    if a == b {
        return Err(mismatch);
    }
    let ua = face_unions(mass_at, unions, a, f);
    let ub = face_unions(mass_at, unions, b, g);
    let pos = |u: u32| ub.iter().position(|&x| x == u);
    let (Some(p0), Some(p1)) = (pos(ua[0]), pos(ua[1])) else {
        return Err(mismatch);
    };
    // B's face runs the other way round seen from A (or the same way if the model mirrors an
    // entity); anything else is a twisted match.
    let forward = p1 == (p0 + 1) % 4;
    if !(forward || p0 == (p1 + 1) % 4) || ub[(p0 + 2) % 4] != ua[2] {
        return Err(mismatch);
    }
    Ok(((j as u32) << 3) | ((p0 as u32) << 1) | u32::from(forward))
}

/// Writes α3 of one face's 8 darts (`first` = the face's first dart): to the partner's darts at the
/// same nodes and edges, or to themselves (3-free). This is what `sew::<3>` does after its walk,
/// done arithmetically from the layout.
#[inline]
fn link_face(face: &mut [u32], first: u32, code: u32) {
    if code == NO_PARTNER {
        for (k, x) in face.iter_mut().enumerate() {
            *x = first + k as u32;
        }
        return;
    }
    let j = (code >> 3) as usize;
    let (b, g) = (j / FACES, j % FACES);
    let p0 = ((code >> 1) & 3) as usize;
    let forward = code & 1 == 1;
    let position = |q: usize| {
        if forward {
            (p0 + q) % 4
        } else {
            (p0 + 4 - q) % 4
        }
    };
    for k in 0..4 {
        for end in 0..2 {
            let (q, q_other) = ((k + end) % 4, (k + 1 - end) % 4);
            let (pb, pb_other) = (position(q), position(q_other));
            let lb = if pb_other == (pb + 1) % 4 {
                local_dart(g, pb, 0)
            } else {
                local_dart(g, pb_other, 1)
            };
            face[2 * k + end] = dart_of(b, lb) as u32;
        }
    }
}
