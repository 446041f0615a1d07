//! The oracle (union membership, no G-map) and the G-map topology library agree face for face, on
//! random split sequences over boxes and voxel shapes: the same boundary faces (masses, vertices,
//! fragments, kinds, order), the same fragment counts and tags.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use testkit::fixtures::{Model, UnionTracker, box_model, voxel_model};
use topology_node::Topology;
use topology_node::oracle::Oracle;

fn compare(model: &Model, seed: u64, rounds: usize) {
    let mut topo = Topology::from_model(&model.header, &model.masses).unwrap();
    let mut oracle = Oracle::from_model(&model.masses).unwrap();
    let mut tracker = UnionTracker::new(&model.masses);
    let mut rng = common::random::SplitMix64::new(seed);
    for round in 0..rounds {
        topo.refresh();
        let faces: Vec<_> = topo.boundary_faces().collect();
        let (h, oracle_faces) = oracle.frame(false);
        assert_eq!(
            h.split_events,
            topo.split_events(),
            "seed {seed} round {round}"
        );
        assert_eq!(h.step, topo.last_step());
        assert_eq!(h.fragment_count as usize, topo.fragment_count());
        assert_eq!(h.face_count as usize, faces.len());
        assert!(
            oracle_faces == faces.as_slice(),
            "seed {seed} round {round}: faces differ"
        );
        let candidates = tracker.splittable();
        if candidates.is_empty() {
            break;
        }
        let mut batch = Vec::new();
        for _ in 0..=(rng.next() % 5) {
            let candidates = tracker.splittable();
            if candidates.is_empty() {
                break;
            }
            let u = candidates[(rng.next() % candidates.len() as u64) as usize];
            let bits = rng.next();
            let k = 1 + rng.next() % 3;
            if let Some(e) = tracker.split(u, round as u64 + 1, |i| {
                ((bits >> (2 * i)) % (k + 1)) as u32
            }) {
                batch.push(e);
            }
        }
        for e in &batch {
            topo.apply(e).unwrap();
        }
        oracle.apply(&batch).unwrap();
    }
    assert!(topo.is_valid().is_ok());
}

#[test]
fn boxes_agree_under_random_splits() {
    for (i, (nx, ny, nz)) in [(2, 1, 1), (3, 3, 2), (4, 2, 3)].into_iter().enumerate() {
        for seed in 0..4 {
            compare(&box_model(nx, ny, nz), seed * 31 + i as u64, 200);
        }
    }
}

#[test]
fn voxel_shapes_agree_under_random_splits() {
    // An L, a cell touching only along an edge, one touching only at a corner, a tower.
    let cells = [
        [0, 0, 0],
        [1, 0, 0],
        [2, 0, 0],
        [0, 1, 0],
        [0, 2, 0],
        [1, 1, 1],
        [3, 1, 1],
        [0, 0, 1],
        [0, 0, 2],
    ];
    for seed in 0..6 {
        compare(&voxel_model(&cells, 0.01), 1000 + seed, 200);
    }
}
