//! Affectation on synthetic box models: closed, outward, welded, grouped, deterministic.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use common::payload::face_kind;
use geometry_node::affectation::Affectation;
use geometry_node::check;
use geometry_node::mesh::{FaceClass, Mesh};
use geometry_node::views::{EntityTable, FrameBuilder, View};
use testkit::fixtures::BoxModel;

fn assert_closed_and_positive(mesh: &Mesh) -> f64 {
    let mut total = 0.0;
    for f in &mesh.fragments {
        assert!(
            check::open_edge(mesh, f).is_none(),
            "fragment {} has an open edge {:?}",
            f.fragment,
            check::open_edge(mesh, f)
        );
        assert!(check::fragment_is_self_contained(mesh, f));
        let v = check::volume(mesh, f);
        assert!(v > 0.0, "fragment {} encloses {v}", f.fragment);
        total += v;
    }
    total
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-5 * b.abs().max(1e-12)
}

#[test]
fn intact_block_is_one_closed_welded_body() {
    let b = BoxModel::new(5, 4, 3, 0.01);
    let faces = b.intact_faces();
    let mut a = Affectation::new();
    let mesh = a.build(&faces, &b.rest_positions()).unwrap();
    assert_eq!(mesh.fragments.len(), 1);
    assert_eq!(mesh.face_count, faces.len());
    assert_eq!(mesh.triangles.len(), 2 * faces.len());
    // One vertex per lattice node on the surface.
    let surface_nodes = 6 * 5 * 4 - 4 * 3 * 2;
    assert_eq!(mesh.positions.len(), surface_nodes);
    let v = assert_closed_and_positive(mesh);
    assert!(close(v, b.volume()), "{v} vs {}", b.volume());
    assert!(
        mesh.classes
            .iter()
            .all(|&c| c == FaceClass::Exterior.as_u8())
    );
}

#[test]
fn a_split_plane_gives_two_disjoint_closed_fragments() {
    let b = BoxModel::new(6, 3, 2, 0.01);
    let faces = b.split_plane_faces(2);
    let mut a = Affectation::new();
    let mesh = a.build(&faces, &b.rest_positions()).unwrap();
    assert_eq!(mesh.fragments.len(), 2);
    assert_eq!(mesh.fragments[0].fragment.0, 0);
    assert_eq!(mesh.fragments[1].fragment.0, 2);
    let v = assert_closed_and_positive(mesh);
    assert!(close(v, b.volume()));
    let left = check::volume(mesh, &mesh.fragments[0]);
    assert!(close(left, b.volume() / 3.0));
    let cracks = mesh
        .classes
        .iter()
        .filter(|&&c| c == FaceClass::Crack.as_u8())
        .count();
    assert_eq!(cracks, 2 * 2 * (3 * 2));
    // Vertex ranges are disjoint: the two fragments share no vertex.
    let (f0, f1) = (mesh.fragments[0], mesh.fragments[1]);
    assert_eq!(f0.vertex_start + f0.vertex_count, f1.vertex_start);
}

#[test]
fn fully_split_block_is_one_closed_cube_per_entity() {
    let b = BoxModel::new(4, 3, 2, 0.5);
    let faces = b.fully_split_faces();
    assert!(faces.iter().any(|f| f.kind == face_kind::CRACK));
    let mut a = Affectation::new();
    let mesh = a.build(&faces, &b.rest_positions()).unwrap();
    assert_eq!(mesh.fragments.len(), b.entity_count());
    assert_eq!(mesh.positions.len(), 8 * b.entity_count());
    for f in &mesh.fragments {
        assert_eq!(f.vertex_count, 8);
        assert_eq!(f.triangle_count, 12);
        assert!(close(check::volume(mesh, f), 0.125));
    }
    let v = assert_closed_and_positive(mesh);
    assert!(close(v, b.volume()));
}

#[test]
fn moved_fragments_stay_closed_and_keep_their_volume() {
    let b = BoxModel::new(6, 3, 2, 0.01);
    let faces = b.split_plane_faces(3);
    let positions = b.positions_with(|e, [x, y, z]| {
        if b.cell(e)[0] >= 3 {
            // Rigidly move the right part: shift and rotate by 20° about z.
            let (s, c) = 20f32.to_radians().sin_cos();
            [c * x - s * y + 0.02, s * x + c * y, z + 0.005]
        } else {
            [x, y, z]
        }
    });
    let mut a = Affectation::new();
    let mesh = a.build(&faces, &positions).unwrap();
    let v = assert_closed_and_positive(mesh);
    assert!((v - b.volume()).abs() < 1e-4 * b.volume());
}

#[test]
fn builds_are_deterministic_and_reuse_buffers() {
    let b = BoxModel::new(6, 5, 2, 0.01);
    let faces = b.split_plane_faces(3);
    let positions = b.rest_positions();
    let mut a = Affectation::new();
    let first = a.build(&faces, &positions).unwrap().clone();
    // Interleave another topology: the builder's tables must not leak between frames.
    a.build(&b.fully_split_faces(), &positions).unwrap();
    let again = a.build(&faces, &positions).unwrap();
    assert_eq!(&first, again);
    assert_eq!(
        first.digest(),
        Affectation::new()
            .build(&faces, &positions)
            .unwrap()
            .digest()
    );
}

#[test]
fn golden_mesh_digest() {
    // Pins the whole chain: box numbering, welding order, triangulation, classes, grouping.
    let b = BoxModel::new(4, 3, 2, 0.25);
    let faces = b.split_plane_faces(2);
    let mesh = Affectation::new()
        .build(&faces, &b.rest_positions())
        .unwrap()
        .clone();
    assert_eq!(
        mesh.digest(),
        "94890f26ba0836e598eff6fb8796af9646452e2845b21bc02a6a8ad0dc33e2e8",
        "the mesh definition changed; update the golden digest only on purpose"
    );
}

#[test]
fn topology_and_masses_views_are_closed_volumes() {
    let b = BoxModel::new(3, 2, 2, 1.0);
    let entities = EntityTable::from_model(&b.model_masses(), b.entity_count()).unwrap();
    let faces = b.split_plane_faces(1);
    let positions = b.rest_positions();

    let mut topo = FrameBuilder::new(View::Topology, 1.0);
    let mesh = topo.build(&faces, &positions, &entities).unwrap();
    assert_eq!(mesh.face_count, 6 * b.entity_count());
    let v = assert_closed_and_positive(mesh);
    assert!(close(v, b.entity_count() as f64 * 0.8f64.powi(3)));
    let count = |c: FaceClass| mesh.classes.iter().filter(|&&k| k == c.as_u8()).count() / 2;
    assert_eq!(count(FaceClass::Crack), 2 * 2 * 2);
    assert_eq!(count(FaceClass::Exterior), b.intact_faces().len());
    assert_eq!(
        count(FaceClass::Sewn),
        6 * b.entity_count() - b.intact_faces().len() - 8
    );

    // Grouped by fragment: the entities left of the plane, then the others.
    let groups: Vec<String> = (0..mesh.fragments.len())
        .map(|g| mesh.group_name(g))
        .collect();
    assert_eq!(groups, ["fragment-0", "fragment-1"]);

    // Entities without a boundary face form the last group.
    let cube = BoxModel::new(4, 4, 4, 1.0);
    let cube_entities = EntityTable::from_model(&cube.model_masses(), cube.entity_count()).unwrap();
    let mesh = FrameBuilder::new(View::Topology, 1.0)
        .build(&cube.intact_faces(), &cube.rest_positions(), &cube_entities)
        .unwrap()
        .clone();
    let groups: Vec<(String, u32)> = (0..mesh.fragments.len())
        .map(|g| (mesh.group_name(g), mesh.fragments[g].triangle_count / 12))
        .collect();
    assert_eq!(
        groups,
        [("fragment-0".into(), 64 - 8), ("interior".into(), 8)]
    );
    assert_closed_and_positive(&mesh);

    let mut masses = FrameBuilder::new(View::Masses, 1.0);
    let mesh = masses.build(&faces, &positions, &entities).unwrap();
    assert_eq!(mesh.face_count, b.mass_count());
    assert_closed_and_positive(mesh);
}

#[test]
fn bad_models_are_refused_with_a_reason() {
    let b = BoxModel::new(2, 1, 1, 1.0);
    let mut masses = b.model_masses();
    masses[3].corner = 2;
    let e = EntityTable::from_model(&masses, 2).unwrap_err();
    assert!(e.to_string().contains("corner 2 of entity 0"), "{e}");
    let e = EntityTable::from_model(&b.model_masses(), 1).unwrap_err();
    assert!(e.to_string().contains("entity 1"), "{e}");
}
