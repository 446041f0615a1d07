//! Unit tests of the topology: construction, association, application, resync, derived state,
//! validity, and the golden digest of a random split sequence's boundary faces.

use super::{ApplyError, InvalidTopology, ModelBuildError, ResyncError, Topology};
use crate::gmap::DartId;
use crate::gmap::Orbit;
use common::ids::{EntityId, MassId, UnionId};
use common::lattice::{FACE_CORNERS, FACES};
use common::payload::{BoundaryFace, face_kind};
use testkit::fixtures::{UnionTracker, box_model, voxel_model};

fn build(model: &testkit::fixtures::Model) -> Topology {
    Topology::from_model(&model.header, &model.masses).unwrap()
}

#[test]
fn a_box_has_the_cells_of_its_lattice() {
    for (nx, ny, nz) in [(1, 1, 1), (2, 1, 1), (3, 2, 2), (4, 3, 2)] {
        let topo = build(&box_model(nx, ny, nz));
        topo.is_valid().unwrap();
        let mut g = topo.gmap().clone();
        let (x, y, z) = (nx as usize, ny as usize, nz as usize);
        let v = (x + 1) * (y + 1) * (z + 1);
        let e = x * (y + 1) * (z + 1) + (x + 1) * y * (z + 1) + (x + 1) * (y + 1) * z;
        let f = (x + 1) * y * z + x * (y + 1) * z + x * y * (z + 1);
        assert_eq!(g.count_orbits(Orbit::VERTEX), Ok(v), "{nx}x{ny}x{nz}");
        assert_eq!(g.count_orbits(Orbit::EDGE), Ok(e));
        assert_eq!(g.count_orbits(Orbit::CELL_FACE), Ok(f));
        assert_eq!(g.count_orbits(Orbit::VOLUME), Ok(x * y * z));
        assert_eq!(g.count_orbits(Orbit::CONNECTED_COMPONENT), Ok(1));
        let exterior = 2 * (x * y + y * z + x * z);
        assert_eq!(topo.boundary_face_count(), exterior);
        assert_eq!(topo.boundary_faces().count(), exterior);
        assert_eq!(topo.fragment_count(), 1);
    }
}

#[test]
fn a_lattice_numbering_is_found_and_anything_else_read_from_the_tables() {
    // A box numbered x-fastest, as the physics numbers it: neighbours at fixed offsets, mass
    // 8·e + c at corner c of entity e.
    let topo = build(&box_model(4, 3, 2));
    assert_eq!(topo.strides, Some([1, 4, 12]));
    assert!(topo.masses_by_corner);
    // A row of three with the middle cell first: entity 0 lies between 1 (−x) and 2 (+x).
    let topo = build(&voxel_model(&[[1, 0, 0], [0, 0, 0], [2, 0, 0]], 1.0));
    assert_eq!(topo.strides, None);
    assert_eq!([topo.neighbour(0, 0), topo.neighbour(0, 1)], [1, 2]);
    assert_eq!([topo.neighbour(1, 1), topo.neighbour(2, 0)], [0, 0]);
    // Two masses swapped, each union named again by its smallest mass id: read through the
    // model's table.
    let mut model = box_model(2, 1, 1);
    model.masses.swap(3, 12);
    let old: Vec<UnionId> = model.masses.iter().map(|m| m.initial_union).collect();
    for (i, m) in model.masses.iter_mut().enumerate() {
        let smallest = old.iter().position(|&u| u == old[i]).unwrap();
        m.initial_union = UnionId(smallest as u32);
    }
    let topo = build(&model);
    topo.is_valid().unwrap();
    assert!(!topo.masses_by_corner);
    assert_eq!([topo.corner_mass(3), topo.corner_mass(12)], [12, 3]);
    // The boundary faces name the masses the model puts at their corners.
    for face in topo.boundary_faces() {
        for (k, &c) in FACE_CORNERS[face.face as usize].iter().enumerate() {
            let m = &model.masses[face.masses[k].index()];
            assert_eq!((m.entity, m.corner), (face.entity, u32::from(c)));
        }
    }
}

#[test]
fn association_is_constant_time_both_ways() {
    let model = box_model(3, 2, 2);
    let topo = build(&model);
    for (m, mm) in model.masses.iter().enumerate() {
        let m = MassId(m as u32);
        assert_eq!(topo.corner_of(m), (mm.entity, mm.corner));
        assert_eq!(topo.mass_at(mm.entity, mm.corner as usize), m);
        let darts = topo.volume_corner_of(m);
        let mut orbit = topo.gmap().volume_corner(darts[0]);
        orbit.sort_unstable();
        assert_eq!(orbit, darts);
        for d in darts {
            assert_eq!(topo.mass_of(d), m);
        }
    }
}

#[test]
fn fully_split_gives_six_faces_and_one_fragment_per_entity() {
    let model = box_model(3, 3, 2);
    let mut topo = build(&model);
    let mut tracker = UnionTracker::new(&model.masses);
    for ev in tracker.split_all(5) {
        topo.apply(&ev).unwrap();
    }
    topo.refresh();
    topo.is_valid().unwrap();
    assert_eq!(topo.boundary_face_count(), 18 * 6);
    assert_eq!(topo.fragment_count(), 18);
    assert_eq!(topo.faces_unsewn(), 2 * 3 * 2 + 3 * 2 * 2 + 3 * 3);
    for face in topo.boundary_faces() {
        assert_eq!(face.fragment.0, face.entity.0);
        let interior = topo.was_sewn(face.entity, face.face as usize);
        let kind = if interior {
            face_kind::CRACK
        } else {
            face_kind::EXTERIOR
        };
        assert_eq!(face.kind, kind);
        // Every corner is its own vertex now.
        assert_eq!(face.vertices.map(|v| v.0), face.masses.map(|m| m.0));
    }
    assert_eq!(topo.last_step(), 5);
}

#[test]
fn a_face_stays_sewn_until_its_first_corner_parts() {
    // Two entities side by side along x: the shared face has 4 nodes.
    let model = box_model(2, 1, 1);
    let mut topo = build(&model);
    let mut tracker = UnionTracker::new(&model.masses);
    let shared: Vec<UnionId> = FACE_CORNERS[1]
        .iter()
        .map(|&c| tracker.unions()[c as usize])
        .collect();
    // Splitting one node into two parts unsews the face at once.
    let ev = tracker.split(shared[2], 1, |i| i as u32).unwrap();
    let applied = topo.apply(&ev).unwrap();
    assert_eq!(applied.faces_unsewn, 1);
    topo.refresh();
    topo.is_valid().unwrap();
    assert_eq!((topo.boundary_face_count(), topo.fragment_count()), (12, 2));
    // Re-applying is a no-op; a later sequence is a gap.
    assert!(topo.apply(&ev).unwrap().skipped);
    let mut later = ev;
    later.sequence = 5;
    assert_eq!(
        topo.apply(&later),
        Err(ApplyError::Gap {
            expected: 1,
            found: 5
        })
    );
}

#[test]
fn vertex_ids_are_the_smallest_mass_of_the_vertex_orbit() {
    let model = box_model(3, 2, 2);
    let mut topo = build(&model);
    let mut tracker = UnionTracker::new(&model.masses);
    let targets = tracker.splittable();
    for (n, u) in targets.into_iter().enumerate().filter(|(n, _)| n % 3 == 0) {
        if let Some(ev) = tracker.split(u, n as u64, |i| (i % 2) as u32) {
            topo.apply(&ev).unwrap();
        }
    }
    topo.refresh();
    topo.is_valid().unwrap();
    for m in 0..topo.mass_count() as u32 {
        let d = topo.volume_corner_of(MassId(m))[0];
        let expected = topo
            .gmap()
            .vertex(d)
            .iter()
            .map(|&x| topo.mass_of(x).0)
            .min()
            .unwrap();
        assert_eq!(topo.vertex_of(MassId(m)).0, expected, "mass {m}");
    }
}

#[test]
fn voxel_shapes_sew_only_where_cells_touch() {
    // An L of three cells plus one cell touching only along an edge.
    let cells = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]];
    let topo = build(&voxel_model(&cells, 0.5));
    topo.is_valid().unwrap();
    assert_eq!(topo.boundary_face_count(), 4 * 6 - 2 * 2);
    assert_eq!(topo.fragment_count(), 2);
    assert!(!topo.is_face_free(EntityId(0), 1));
    assert!(!topo.is_face_free(EntityId(0), 3));
    assert!(topo.is_face_free(EntityId(3), 0));
}

#[test]
fn resync_reaches_the_state_of_incremental_application() {
    let model = box_model(4, 3, 2);
    let mut incremental = build(&model);
    let mut late = build(&model);
    let mut tracker = UnionTracker::new(&model.masses);
    for (n, u) in tracker.splittable().into_iter().enumerate() {
        if n % 2 == 0
            && let Some(ev) = tracker.split(u, n as u64, |i| (i / 2) as u32)
        {
            incremental.apply(&ev).unwrap();
        }
    }
    let events = tracker.split_events();
    late.resync(tracker.unions(), events, 99).unwrap();
    incremental.refresh();
    late.refresh();
    late.is_valid().unwrap();
    assert_eq!(late.split_events(), events);
    let a: Vec<BoundaryFace> = incremental.boundary_faces().collect();
    let b: Vec<BoundaryFace> = late.boundary_faces().collect();
    assert_eq!(a, b);
    assert_eq!(
        late.resync(tracker.unions(), 0, 0),
        Err(ResyncError::Older {
            snapshot: 0,
            applied: events
        })
    );
    assert!(matches!(
        late.resync(&tracker.unions()[1..], events, 0),
        Err(ResyncError::Length { .. })
    ));
}

#[test]
fn bad_models_are_refused_with_the_ids_involved() {
    let model = box_model(2, 1, 1);
    let mut bad = model.masses.clone();
    bad[3].corner = 2;
    assert_eq!(
        Topology::from_model(&model.header, &bad).unwrap_err(),
        ModelBuildError::DuplicateCorner {
            entity: 0,
            corner: 2,
            first: 2,
            second: 3
        }
    );
    let mut bad = model.masses.clone();
    bad[9].initial_union = UnionId(10);
    assert!(matches!(
        Topology::from_model(&model.header, &bad),
        Err(ModelBuildError::BadUnion { mass: 9, union: 10 })
    ));
    let mut bad = model.masses.clone();
    bad[5].entity = EntityId(7);
    assert!(matches!(
        Topology::from_model(&model.header, &bad),
        Err(ModelBuildError::OutOfRange { mass: 5, .. })
    ));
    let mut header = model.header;
    header.entity_count = 3;
    assert!(matches!(
        Topology::from_model(&header, &model.masses),
        Err(ModelBuildError::Counts { .. })
    ));
    // All corners of entity 0 in one union: its faces collapse.
    let mut bad = model.masses.clone();
    for m in bad.iter_mut().take(8) {
        m.initial_union = UnionId(0);
    }
    for m in bad.iter_mut().skip(8) {
        if m.initial_union.0 < 8 {
            m.initial_union = UnionId(0);
        }
    }
    assert!(matches!(
        Topology::from_model(&model.header, &bad),
        Err(ModelBuildError::CollapsedFace { entity: 0, .. })
    ));
}

#[test]
fn malformed_and_inconsistent_events_are_refused_before_any_change() {
    let model = box_model(2, 1, 1);
    let mut topo = build(&model);
    let mut tracker = UnionTracker::new(&model.masses);
    let u = tracker.unions()[1];
    let ev = tracker.split(u, 1, |i| i as u32).unwrap();
    let mut bad = ev;
    bad.parts[0] = 1;
    assert!(matches!(
        topo.apply(&bad),
        Err(ApplyError::Malformed { .. })
    ));
    let mut bad = ev;
    bad.union = UnionId(0);
    assert!(matches!(
        topo.apply(&bad),
        Err(ApplyError::Malformed { .. })
    ));
    let mut bad = ev;
    bad.masses[1] = MassId(1_000);
    assert!(matches!(
        topo.apply(&bad),
        Err(ApplyError::Malformed { .. })
    ));
    // Masses of another union.
    let mut bad = ev;
    bad.masses[0] = MassId(0);
    bad.union = UnionId(0);
    assert!(matches!(
        topo.apply(&bad),
        Err(ApplyError::Inconsistent { .. })
    ));
    topo.is_valid().unwrap();
    assert_eq!(topo.split_events(), 0);
    topo.apply(&ev).unwrap();
    assert_eq!(topo.split_events(), 1);
}

#[test]
fn is_valid_catches_a_face_sewn_across_parted_unions() {
    let model = box_model(2, 1, 1);
    let mut topo = build(&model);
    // Change the membership behind the map's back.
    let m = topo.mass_at(EntityId(1), 0);
    topo.unions[m.index()] = UnionId(m.0);
    assert!(matches!(
        topo.is_valid(),
        Err(InvalidTopology::SewnApart { .. }) | Err(InvalidTopology::Union { .. })
    ));
}

#[test]
fn construction_links_exactly_what_sew3_links() {
    // Rebuild the 3×2×2 box's α3 with the G-map vocabulary: free every face, then `sew::<3>`
    // each originally sewn pair from one dart pair; the arrays must be identical.
    let model = box_model(3, 2, 2);
    let topo = build(&model);
    let mut g = topo.gmap().clone();
    for d in 0..g.dart_count() as u32 {
        let d = DartId(d);
        if !g.is_free::<3>(d) {
            g.unsew::<3>(d).unwrap();
        }
    }
    for e in 0..topo.entity_count() {
        for f in 0..FACES {
            let d = topo.face_dart(EntityId(e as u32), f);
            let other = topo.gmap().alpha::<3>(d);
            if other != d && g.is_free::<3>(d) {
                assert!(g.is_sewable::<3>(d, other));
                g.sew::<3>(d, other).unwrap();
            }
        }
    }
    assert_eq!(g.alpha_array(3), topo.gmap().alpha_array(3));
    assert!(g.is_valid().is_ok());
}

#[test]
fn is_valid_catches_broken_involutions_like_the_generic_check() {
    let model = box_model(2, 1, 1);
    let mut topo = build(&model);
    assert!(topo.gmap().is_valid().is_ok());
    // One α3 link between two exterior faces: α0∘α3 breaks.
    let (a, b) = (
        topo.face_dart(EntityId(0), 2),
        topo.face_dart(EntityId(1), 2),
    );
    topo.gmap.link_alpha::<3>(a, b);
    let generic = topo.gmap().is_valid().unwrap_err();
    assert_eq!(topo.is_valid(), Err(InvalidTopology::GMap(generic)));
    topo.gmap.unlink_alpha::<3>(a);
    topo.is_valid().unwrap();
    // An α1 that differs from the layout.
    let d = DartId(5);
    let (x, y) = (topo.gmap().alpha::<1>(d), topo.gmap().alpha::<1>(DartId(9)));
    topo.gmap.link_alpha::<1>(d, DartId(9));
    topo.gmap.link_alpha::<1>(x, y);
    assert!(matches!(
        topo.is_valid(),
        Err(InvalidTopology::Layout { involution: 1, .. })
    ));
}

fn digest(faces: impl Iterator<Item = BoundaryFace>) -> String {
    let mut h = blake3::Hasher::new();
    for f in faces {
        for m in f.masses {
            h.update(&m.0.to_le_bytes());
        }
        for v in f.vertices {
            h.update(&v.0.to_le_bytes());
        }
        h.update(&f.entity.0.to_le_bytes());
        h.update(&f.fragment.0.to_le_bytes());
        h.update(&[f.face, f.kind]);
    }
    h.finalize().to_hex()[..16].to_owned()
}

#[test]
fn boundary_faces_are_pinned_by_a_golden_digest() {
    let model = box_model(4, 3, 2);
    let mut topo = build(&model);
    let mut tracker = UnionTracker::new(&model.masses);
    let mut s = 0x2545_f491_4f6c_dd1d_u64;
    let mut rng = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    for step in 0..40 {
        let us = tracker.splittable();
        if us.is_empty() {
            break;
        }
        let u = us[(rng() % us.len() as u64) as usize];
        let bits = rng();
        if let Some(ev) = tracker.split(u, step, |i| ((bits >> i) & 1) as u32) {
            topo.apply(&ev).unwrap();
        }
    }
    topo.refresh();
    topo.is_valid().unwrap();
    let faces: Vec<BoundaryFace> = topo.boundary_faces().collect();
    assert_eq!(faces.len(), topo.boundary_face_count());
    assert!(
        faces
            .windows(2)
            .all(|w| (w[0].entity, w[0].face) < (w[1].entity, w[1].face))
    );
    assert_eq!(
        (
            faces.len(),
            topo.fragment_count(),
            digest(faces.into_iter())
        ),
        (130, 18, "85c15645db55ea85".to_owned())
    );
}
