//! The scene encoder against prost: the bytes it writes are prost's encoding of the same
//! `foxglove.SceneUpdate`.

use super::encoder::{class_color, for_each_gone, fragment_metadata, identity_pose, timestamp};
use super::*;
use crate::mesh::{FaceClass, Mesh};
use crate::views::{EntityTable, FrameBuilder, View};
use common::ids::FragmentId;
use foxglove::messages as fg;
use prost::Message as _;
use testkit::fixtures::BoxModel;

/// Meshes of a small block: split in two and fully split, in the geometry and topology views.
fn meshes() -> Vec<Mesh> {
    let block = BoxModel::new(6, 5, 4, 0.01);
    let entities = EntityTable::from_model(&block.model_masses(), block.entity_count()).unwrap();
    let mut out = Vec::new();
    for faces in [block.split_plane_faces(3), block.fully_split_faces()] {
        for view in [View::Geometry, View::Topology] {
            let mut b = FrameBuilder::new(view, block.edge);
            out.push(
                b.build(&faces, &block.rest_positions(), &entities)
                    .unwrap()
                    .clone(),
            );
        }
    }
    out
}

#[test]
fn the_scene_bytes_are_prosts_for_the_same_message() {
    let mut encoder = SceneEncoder::default();
    let mut previous: Vec<u32> = Vec::new();
    let mut time_ns = 1_234_567_890;
    for mut mesh in meshes() {
        // Coordinates prost leaves out (zeros of both signs) and one it must keep (NaN).
        for (i, p) in mesh.positions.iter_mut().enumerate() {
            match i % 7 {
                0 => p[0] = 0.0,
                1 => p[1] = -0.0,
                2 => *p = [0.0; 3],
                _ => {}
            }
        }
        mesh.positions[3][2] = f32::NAN;
        // Every frame twice: with every fragment, then without every third one (deletions).
        for keep_all in [true, false] {
            let mut frame = mesh.clone();
            if !keep_all {
                frame.fragments = frame.fragments.iter().step_by(3).copied().collect();
            }
            let expected = scene_update(&frame, time_ns, &previous);
            let bytes = encoder.encode(&frame, time_ns).unwrap().to_vec();
            assert!(
                bytes == expected.encode_to_vec(),
                "{} fragments: the bytes differ from prost's",
                frame.fragments.len()
            );
            assert!(!expected.entities.is_empty());
            // And they decode to the message.
            let decoded = fg::SceneUpdate::decode(bytes.as_slice()).unwrap();
            assert_eq!(decoded.entities.len(), frame.fragments.len());
            previous = frame.fragments.iter().map(|f| f.fragment.0).collect();
            time_ns += 20_000_000;
        }
    }
    // An empty mesh deletes every fragment of the frame before.
    let empty = Mesh::default();
    let expected = scene_update(&empty, time_ns, &previous);
    assert_eq!(expected.deletions.len(), previous.len());
    assert!(encoder.encode(&empty, time_ns).unwrap() == expected.encode_to_vec());
}
fn scene_update(mesh: &Mesh, time_ns: u64, previous: &[u32]) -> fg::SceneUpdate {
    let timestamp = timestamp(time_ns);
    let identity = identity_pose();
    let mut remap = vec![u32::MAX; mesh.positions.len()];
    let mut entities = Vec::with_capacity(mesh.fragments.len());
    for (g, f) in mesh.fragments.iter().enumerate() {
        let mut triangles = Vec::new();
        for class in FaceClass::ALL {
            let mut points = Vec::new();
            let mut indices = Vec::new();
            for t in f.triangles() {
                if mesh.classes[t] != class.as_u8() {
                    continue;
                }
                for v in mesh.triangles[t] {
                    let slot = &mut remap[v as usize];
                    if *slot == u32::MAX {
                        *slot = points.len() as u32;
                        let p = mesh.positions[v as usize];
                        points.push(fg::Point3 {
                            x: f64::from(p[0]),
                            y: f64::from(p[1]),
                            z: f64::from(p[2]),
                        });
                    }
                    indices.push(*slot);
                }
            }
            for t in f.triangles() {
                for v in mesh.triangles[t] {
                    remap[v as usize] = u32::MAX;
                }
            }
            if indices.is_empty() {
                continue;
            }
            triangles.push(fg::TriangleListPrimitive {
                pose: Some(identity),
                points,
                color: Some(class_color(class)),
                colors: Vec::new(),
                indices,
            });
        }
        entities.push(fg::SceneEntity {
            timestamp: Some(timestamp),
            frame_id: "world".to_owned(),
            id: mesh.group_name(g),
            lifetime: None,
            frame_locked: false,
            metadata: fragment_metadata(f).to_vec(),
            triangles,
            ..Default::default()
        });
    }
    let next: Vec<u32> = mesh.fragments.iter().map(|f| f.fragment.0).collect();
    let mut deletions = Vec::new();
    for_each_gone(previous, &next, |id| {
        deletions.push(fg::SceneEntityDeletion {
            timestamp: Some(timestamp),
            r#type: fg::scene_entity_deletion::Type::MatchingId as i32,
            id: crate::mesh::group_name(FragmentId(id)),
        });
    });
    fg::SceneUpdate {
        deletions,
        entities,
    }
}
