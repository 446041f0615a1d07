//! The builder's grouping, its errors, and its weld stamps.

use super::*;
use common::ids::EntityId;

fn quad_faces() -> (Vec<BoundaryFace>, Vec<Position>) {
    // Two faces of two fragments listed out of fragment order.
    let positions: Vec<Position> = (0..8).map(|i| Position::new(i as f32, 0.0, 0.0)).collect();
    let face = |m: [u32; 4], fragment: u32| BoundaryFace {
        masses: m.map(MassId),
        vertices: m.map(VertexId),
        entity: EntityId(fragment),
        fragment: FragmentId(fragment),
        face: 0,
        kind: face_kind::EXTERIOR,
        reserved: [0; 2],
    };
    (
        vec![face([4, 5, 6, 7], 1), face([0, 1, 2, 3], 0)],
        positions,
    )
}

#[test]
fn ungrouped_input_is_grouped_by_ascending_fragment() {
    let (faces, positions) = quad_faces();
    let mut a = Affectation::new();
    let mesh = a.build(&faces, &positions).unwrap();
    assert_eq!(mesh.fragments.len(), 2);
    assert_eq!(mesh.fragments[0].fragment, FragmentId(0));
    assert_eq!(mesh.positions[0], [0.0, 0.0, 0.0]);
    assert_eq!(
        mesh.triangles,
        vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]
    );
}

#[test]
fn bad_ids_are_reported_with_the_face() {
    let (mut faces, positions) = quad_faces();
    faces[1].masses[2] = MassId(99);
    let e = Affectation::new().build(&faces, &positions).unwrap_err();
    assert!(
        e.to_string().contains("face 1") && e.to_string().contains("99"),
        "{e}"
    );
    let (mut faces, positions) = quad_faces();
    faces[0].kind = 7;
    let e = Affectation::new().build(&faces, &positions).unwrap_err();
    assert!(e.to_string().contains("kind 7"), "{e}");
}

#[test]
fn non_finite_positions_are_refused() {
    let (faces, mut positions) = quad_faces();
    positions[5].y = f32::NAN;
    let e = Affectation::new().build(&faces, &positions).unwrap_err();
    assert!(
        e.to_string().contains("mass 5") && e.to_string().contains("non-finite"),
        "{e}"
    );
}

#[test]
fn stamps_survive_wrapping() {
    let (faces, positions) = quad_faces();
    let mut a = Affectation::new();
    let first = a.build(&faces, &positions).unwrap().clone();
    a.stamp = u32::MAX - 1;
    assert_eq!(a.build(&faces, &positions).unwrap(), &first);
    assert_eq!(a.build(&faces, &positions).unwrap(), &first);
}
