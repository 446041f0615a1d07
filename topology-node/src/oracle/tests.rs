//! Unit tests of the oracle: intact boxes, one parted corner, a ring, a full split, voxel shapes,
//! gaps and inconsistent events.

use super::{Oracle, OracleError};
use common::payload::{FLAG_END_OF_RUN, ModelMass, SplitEvent, face_kind};
use common::{EntityId, FragmentId, MassId, UnionId, VertexId};

/// A box of `nx × ny × nz` entities as the physics publishes it.
fn box_model(nx: u32, ny: u32, nz: u32) -> Vec<ModelMass> {
    testkit::fixtures::box_model(nx, ny, nz).masses
}

/// One entity per cell, edge 1 m.
fn voxels(cells: &[[u32; 3]]) -> Vec<ModelMass> {
    testkit::fixtures::voxel_model(cells, 1.0).masses
}

/// Splits `union` so that mass `m` goes to part `group(m)` (parts by first appearance).
fn split(o: &Oracle, union: u32, seq: u64, group: impl Fn(u32) -> u32) -> SplitEvent {
    let masses: Vec<u32> = (0..o.unions.len() as u32)
        .filter(|&m| o.unions[m as usize].0 == union)
        .collect();
    let mut e = SplitEvent {
        sequence: seq,
        step: 7,
        union: UnionId(union),
        mass_count: masses.len() as u32,
        ..Default::default()
    };
    let mut seen = Vec::new();
    for (i, &m) in masses.iter().enumerate() {
        let g = group(m);
        let p = seen.iter().position(|&x| x == g).unwrap_or_else(|| {
            seen.push(g);
            seen.len() - 1
        });
        e.masses[i] = MassId(m);
        e.parts[i] = p as u8;
    }
    e
}

#[test]
fn an_intact_box_has_its_exterior_faces_and_one_fragment() {
    for (nx, ny, nz) in [(1, 1, 1), (2, 1, 1), (3, 2, 2)] {
        let mut o = Oracle::from_model(&box_model(nx, ny, nz)).unwrap();
        let unions = o.unions.clone();
        let (h, faces) = o.frame(false);
        let exterior = 2 * (nx * ny + ny * nz + nx * nz);
        assert_eq!(h.face_count, exterior);
        assert_eq!(faces.len() as u32, exterior);
        assert_eq!(h.fragment_count, 1);
        assert!(faces.iter().all(|f| f.kind == face_kind::EXTERIOR));
        assert!(
            faces
                .windows(2)
                .all(|w| (w[0].entity, w[0].face) < (w[1].entity, w[1].face))
        );
        // One vertex per lattice node: the vertex id is the node's union.
        for f in faces {
            for i in 0..4 {
                assert_eq!(f.vertices[i].0, unions[f.masses[i].index()].0);
            }
        }
    }
}

#[test]
fn one_parted_corner_unsews_the_whole_face_and_separates_its_vertices() {
    // Two entities along x share face +x of entity 0 / −x of entity 1.
    let model = box_model(2, 1, 1);
    let mut o = Oracle::from_model(&model).unwrap();
    // Part the node at corner 1 of entity 0 (mass 1) from entity 1's corner 0 (mass 8).
    let e = split(&o, 1, 0, |m| u32::from(m >= 8));
    o.apply(&[e]).unwrap();
    let (h, faces) = o.frame(false);
    assert_eq!(
        (h.face_count, h.fragment_count, h.split_events, h.step),
        (12, 2, 1, 7)
    );
    let cracks: Vec<_> = faces
        .iter()
        .filter(|f| f.kind == face_kind::CRACK)
        .collect();
    assert_eq!(cracks.len(), 2);
    assert_eq!((cracks[0].entity, cracks[0].face), (EntityId(0), 1));
    assert_eq!((cracks[1].entity, cracks[1].face), (EntityId(1), 0));
    // At the other three corners the masses still share a union, but the face is unsewn:
    // entity 1's corners are vertices of their own (its own smallest masses).
    for f in faces.iter().filter(|f| f.entity == EntityId(1)) {
        for i in 0..4 {
            assert_eq!(f.vertices[i], VertexId(f.masses[i].0));
        }
    }
    assert_eq!(cracks[1].fragment, FragmentId(1));
}

#[test]
fn a_ring_stays_one_fragment_when_one_face_opens() {
    // 2×2×1: unsewing the face between entities 0 and 1 leaves them connected through 2 and 3.
    let model = box_model(2, 2, 1);
    let mut o = Oracle::from_model(&model).unwrap();
    let e = split(&o, 1, 0, |m| u32::from(m / 8 == 1 || m / 8 == 3));
    o.apply(&[e]).unwrap();
    let (h, faces) = o.frame(false);
    assert_eq!(h.fragment_count, 1);
    assert!(faces.iter().all(|f| f.fragment == FragmentId(0)));
    assert_eq!(
        faces.iter().filter(|f| f.kind == face_kind::CRACK).count(),
        2
    );
}

#[test]
fn fully_split_every_entity_is_a_fragment_of_six_faces() {
    let model = box_model(3, 2, 2);
    let mut o = Oracle::from_model(&model).unwrap();
    let mut seq = 0;
    let unions: std::collections::BTreeSet<u32> = o.unions.iter().map(|u| u.0).collect();
    for u in unions {
        let e = split(&o, u, seq, |m| m);
        if e.mass_count > 1 {
            o.apply(&[e]).unwrap();
            seq += 1;
        }
    }
    let (h, faces) = o.frame(true);
    assert_eq!(h.fragment_count, 12);
    assert_eq!(h.face_count, 72);
    assert_eq!(h.flags, FLAG_END_OF_RUN);
    for f in faces {
        assert_eq!(f.fragment.0, f.entity.0);
        assert_eq!(f.vertices.map(|v| v.0), f.masses.map(|m| m.0));
    }
}

#[test]
fn voxel_shapes_pair_faces_by_unions_not_by_lattice() {
    // An L of three cells plus one touching only along an edge: no face pairing across it.
    let model = voxels(&[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]]);
    let mut o = Oracle::from_model(&model).unwrap();
    let (h, _) = o.frame(false);
    // L: 3 cells, 2 shared faces → 18 − 4 = 14 faces; the edge-touching cell: 6 more.
    assert_eq!(h.face_count, 20);
    assert_eq!(h.fragment_count, 2);
}

#[test]
fn gaps_and_inconsistent_events_are_refused() {
    let model = box_model(2, 1, 1);
    let mut o = Oracle::from_model(&model).unwrap();
    let e = split(&o, 1, 3, |m| u32::from(m >= 8));
    assert_eq!(
        o.apply(&[e]),
        Err(OracleError::Gap {
            expected: 0,
            found: 3
        })
    );
    let mut e = split(&o, 1, 0, |m| u32::from(m >= 8));
    e.union = UnionId(2);
    assert!(matches!(
        o.apply(&[e]),
        Err(OracleError::Inconsistent { .. })
    ));
    // Resync reaches the same state as applying.
    let e = split(&o, 1, 0, |m| u32::from(m >= 8));
    let mut a = o.clone();
    a.apply(&[e]).unwrap();
    let unions = a.unions().to_vec();
    o.resync(&unions, 1, 7).unwrap();
    assert_eq!(o.frame(false).1, a.frame(false).1);
    assert!(o.resync(&unions, 0, 0).is_err());
}
