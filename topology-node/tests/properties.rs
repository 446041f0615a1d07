//! Property tests: random split sequences on small voxel models keep the G-map valid and follow the
//! sewing rule, checked against a reference computed from the union membership alone.

use common::ids::{EntityId, UnionId};
use common::lattice::{FACE_CORNERS, FACES, corner_across, face_axis, opposite_face};
use common::payload::face_kind;
use proptest::prelude::*;
use testkit::fixtures::{Model, UnionTracker, box_model, voxel_model};
use topology_node::{Orbit, Topology};

/// Reference sewing state: for a voxel model, the neighbour of cell `e` across face `f`, and whether
/// the face should be sewn given the unions (all 4 corner pairs in the same union).
fn reference(cells: &[[u32; 3]], unions: &[UnionId]) -> (Vec<[bool; FACES]>, Vec<u32>) {
    let find = |p: [i64; 3]| {
        cells
            .iter()
            .position(|c| c.iter().zip(p).all(|(&a, b)| a as i64 == b))
    };
    let mut sewn = vec![[false; FACES]; cells.len()];
    let mut neighbours = vec![Vec::new(); cells.len()];
    for (e, c) in cells.iter().enumerate() {
        for f in 0..FACES {
            let a = face_axis(f);
            let mut p = c.map(|x| x as i64);
            p[a] += if f % 2 == 1 { 1 } else { -1 };
            if let Some(b) = find(p) {
                let g = opposite_face(f);
                let together = FACE_CORNERS[f].iter().all(|&k| {
                    let other = corner_across(k as usize, a);
                    debug_assert!(FACE_CORNERS[g].contains(&(other as u8)));
                    unions[8 * e + k as usize] == unions[8 * b + other]
                });
                sewn[e][f] = together;
                if together {
                    neighbours[e].push(b);
                }
            }
        }
    }
    // Fragments by flood fill, named by their smallest entity.
    let mut fragment = vec![u32::MAX; cells.len()];
    for s in 0..cells.len() {
        if fragment[s] != u32::MAX {
            continue;
        }
        let mut stack = vec![s];
        fragment[s] = s as u32;
        while let Some(x) = stack.pop() {
            for &y in &neighbours[x] {
                if fragment[y] == u32::MAX {
                    fragment[y] = s as u32;
                    stack.push(y);
                }
            }
        }
    }
    (sewn, fragment)
}

fn check_against_reference(topo: &mut Topology, cells: &[[u32; 3]], tracker: &UnionTracker) {
    topo.refresh();
    topo.is_valid().expect("valid after splits");
    topo.gmap()
        .is_valid()
        .expect("the generic G-map check agrees");
    assert_eq!(topo.unions(), tracker.unions());
    let (sewn, fragment) = reference(cells, tracker.unions());
    let mut free = 0;
    for (e, row) in sewn.iter().enumerate() {
        for (f, &s) in row.iter().enumerate() {
            assert_eq!(
                !topo.is_face_free(EntityId(e as u32), f),
                s,
                "entity {e} face {f}"
            );
            free += usize::from(!s);
        }
    }
    assert_eq!(topo.boundary_face_count(), free);
    let faces: Vec<_> = topo.boundary_faces().collect();
    assert_eq!(faces.len(), free);
    for face in &faces {
        assert_eq!(face.fragment.0, fragment[face.entity.index()]);
        for (k, &m) in face.masses.iter().enumerate() {
            // The cached vertex id is the smallest mass over the G-map's vertex orbit.
            let orbit = topo.gmap().vertex(topo.volume_corner_of(m)[0]);
            let smallest = orbit.iter().map(|&d| topo.mass_of(d).0).min();
            assert_eq!(Some(face.vertices[k].0), smallest, "{face:?}");
        }
        let was = topo.was_sewn(face.entity, face.face as usize);
        assert_eq!(face.kind == face_kind::CRACK, was);
    }
    let mut roots: Vec<u32> = fragment.clone();
    roots.sort_unstable();
    roots.dedup();
    assert_eq!(topo.fragment_count(), roots.len());
}

/// A connected-or-not random voxel set inside a 3×3×2 box, in x-fastest order.
fn cells_strategy() -> impl Strategy<Value = Vec<[u32; 3]>> {
    proptest::collection::vec(any::<bool>(), 18).prop_filter_map("at least one cell", |keep| {
        let mut cells = Vec::new();
        for k in 0..2u32 {
            for j in 0..3u32 {
                for i in 0..3u32 {
                    if keep[(i + 3 * (j + 3 * k)) as usize] {
                        cells.push([i, j, k]);
                    }
                }
            }
        }
        (!cells.is_empty()).then_some(cells)
    })
}

fn run_splits(model: &Model, cells: &[[u32; 3]], choices: &[(u16, u8)], check_every: usize) {
    let mut topo = Topology::from_model(&model.header, &model.masses).expect("model builds");
    // The same, its fragments only ever refreshed by the searches (never the union-find).
    let mut searched = Topology::from_model(&model.header, &model.masses).expect("model builds");
    searched.set_fragment_search_budget(usize::MAX);
    let mut tracker = UnionTracker::new(&model.masses);
    check_against_reference(&mut topo, cells, &tracker);
    check_against_reference(&mut searched, cells, &tracker);
    for (n, &(pick, bits)) in choices.iter().enumerate() {
        let us = tracker.splittable();
        if us.is_empty() {
            break;
        }
        let u = us[pick as usize % us.len()];
        if let Some(ev) = tracker.split(u, n as u64, |i| u32::from((bits >> i) & 1)) {
            topo.apply(&ev).expect("event applies");
            // Idempotent: a second application changes nothing.
            assert!(topo.apply(&ev).expect("re-apply").skipped);
            searched.apply(&ev).expect("event applies");
        }
        if n % check_every == 0 {
            check_against_reference(&mut topo, cells, &tracker);
            check_against_reference(&mut searched, cells, &tracker);
        }
    }
    check_against_reference(&mut topo, cells, &tracker);
    check_against_reference(&mut searched, cells, &tracker);
    // After construction, every refresh of the second was the searches'.
    assert_eq!(searched.fragment_refreshes()[1], 1);
    // A fresh topology resynchronised from the final membership reaches the same faces.
    let mut late = Topology::from_model(&model.header, &model.masses).expect("model builds");
    late.resync(tracker.unions(), tracker.split_events(), 0)
        .expect("resync");
    late.refresh();
    late.is_valid().expect("valid after resync");
    assert!(topo.boundary_faces().eq(late.boundary_faces()));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_splits_on_voxel_shapes_keep_the_sewing_rule(
        // Entities numbered in any order: the fragments' labelling takes them in id order, and
        // must not rely on a neighbour across a − face being numbered lower.
        cells in cells_strategy().prop_shuffle(),
        choices in proptest::collection::vec((any::<u16>(), any::<u8>()), 1..60),
    ) {
        let model = voxel_model(&cells, 1.0);
        run_splits(&model, &cells, &choices, 1);
    }

    #[test]
    fn random_splits_on_a_box_keep_the_sewing_rule(
        choices in proptest::collection::vec((any::<u16>(), any::<u8>()), 1..200),
    ) {
        let model = box_model(4, 3, 3);
        let mut cells = Vec::new();
        for k in 0..3 { for j in 0..3 { for i in 0..4 { cells.push([i, j, k]); } } }
        run_splits(&model, &cells, &choices, 7);
    }

    #[test]
    fn splitting_everything_gives_six_faces_and_one_fragment_per_entity(
        cells in cells_strategy(),
    ) {
        let model = voxel_model(&cells, 1.0);
        let mut topo = Topology::from_model(&model.header, &model.masses).expect("model builds");
        let mut tracker = UnionTracker::new(&model.masses);
        for ev in tracker.split_all(3) {
            topo.apply(&ev).expect("event applies");
        }
        topo.refresh();
        topo.is_valid().expect("valid");
        prop_assert_eq!(topo.boundary_face_count(), 6 * cells.len());
        prop_assert_eq!(topo.fragment_count(), cells.len());
    }

    #[test]
    fn a_box_has_the_cells_of_its_lattice(nx in 1u32..6, ny in 1u32..5, nz in 1u32..4) {
        let model = box_model(nx, ny, nz);
        let topo = Topology::from_model(&model.header, &model.masses).expect("model builds");
        prop_assert!(topo.is_valid().is_ok());
        let mut g = topo.gmap().clone();
        let (x, y, z) = (nx as usize, ny as usize, nz as usize);
        let v = (x + 1) * (y + 1) * (z + 1);
        let e = x * (y + 1) * (z + 1) + (x + 1) * y * (z + 1) + (x + 1) * (y + 1) * z;
        let f = (x + 1) * y * z + x * (y + 1) * z + x * y * (z + 1);
        prop_assert_eq!(g.count_orbits(Orbit::VERTEX), Ok(v));
        prop_assert_eq!(g.count_orbits(Orbit::EDGE), Ok(e));
        prop_assert_eq!(g.count_orbits(Orbit::CELL_FACE), Ok(f));
        prop_assert_eq!(g.count_orbits(Orbit::VOLUME), Ok(x * y * z));
        prop_assert_eq!(topo.boundary_face_count(), 2 * (x * y + y * z + x * z));
    }

    #[test]
    fn a_gap_repaired_mid_stream_reaches_the_incremental_state(
        choices in proptest::collection::vec((any::<u16>(), any::<u8>()), 2..120),
        cut in any::<proptest::sample::Index>(),
        resume in any::<proptest::sample::Index>(),
    ) {
        let model = box_model(4, 3, 2);
        let mut tracker = UnionTracker::new(&model.masses);
        let mut events = Vec::new();
        let mut snapshots = Vec::new();
        for (n, &(pick, bits)) in choices.iter().enumerate() {
            let us = tracker.splittable();
            if us.is_empty() {
                break;
            }
            let u = us[pick as usize % us.len()];
            if let Some(ev) = tracker.split(u, n as u64, |i| u32::from((bits >> i) & 1)) {
                events.push(ev);
            }
            snapshots.push((tracker.split_events(), tracker.unions().to_vec()));
        }
        prop_assume!(!events.is_empty());
        let mut full = Topology::from_model(&model.header, &model.masses).expect("model");
        for ev in &events {
            full.apply(ev).expect("applies");
        }
        // Apply a prefix, miss some events, resync from a snapshot taken later, then go on.
        let mut gappy = Topology::from_model(&model.header, &model.masses).expect("model");
        let a = cut.index(events.len());
        for ev in &events[..a] {
            gappy.apply(ev).expect("applies");
        }
        let later: Vec<_> = snapshots.iter().filter(|s| s.0 as usize > a).collect();
        prop_assume!(!later.is_empty());
        let (k, unions) = later[resume.index(later.len())];
        // The first event after the missed ones is refused as a gap.
        if (*k as usize) - 1 > a {
            let gap = gappy.apply(&events[*k as usize - 1]);
            prop_assert!(
                matches!(gap, Err(topology_node::topology::ApplyError::Gap { .. })),
                "{:?}",
                gap
            );
        }
        gappy.resync(unions, *k, 0).expect("resync");
        for ev in &events {
            let r = gappy.apply(ev).expect("skips or applies");
            prop_assert_eq!(r.skipped, ev.sequence < *k);
        }
        full.refresh();
        gappy.refresh();
        prop_assert!(gappy.is_valid().is_ok());
        prop_assert!(full.boundary_faces().eq(gappy.boundary_faces()));
        prop_assert_eq!(full.split_events(), gappy.split_events());
    }
}
