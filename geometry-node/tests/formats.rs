//! Every output format read back by an independent reader gives the mesh that was written.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use geometry_node::affectation::Affectation;
use geometry_node::export;
use geometry_node::mesh::{FaceClass, Mesh};
use geometry_node::render::{RenderOptions, Renderer, encode_png};
use geometry_node::scene::{FRAME_TOPIC, FrameInfo, SCENE_TOPIC, SceneCompression, SceneRecorder};
use geometry_node::views::{EntityTable, FrameBuilder, View};
use prost::Message as _;
use std::io::Cursor;
use std::path::PathBuf;
use testkit::fixtures::BoxModel;

fn split_mesh() -> Mesh {
    let b = BoxModel::new(5, 3, 2, 0.01);
    let positions = b.positions_with(|e, [x, y, z]| {
        if b.cell(e)[0] >= 2 {
            [x + 0.004, y, z + 0.001]
        } else {
            [x, y, z]
        }
    });
    Affectation::new()
        .build(&b.split_plane_faces(2), &positions)
        .unwrap()
        .clone()
}

fn out_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("geometry-node")
        .join(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn glb_passes_a_strict_reader_and_round_trips() {
    let mesh = split_mesh();
    let bytes = export::glb_bytes(&mesh, "test").unwrap();
    // Container: header length, chunk alignment, BIN chunk = buffer length.
    assert_eq!(&bytes[0..4], b"glTF");
    assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
    assert_eq!(
        u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
        bytes.len()
    );
    let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    assert_eq!(json_len % 4, 0);
    assert_eq!(&bytes[16..20], b"JSON");
    let bin_at = 20 + json_len;
    let bin_len = u32::from_le_bytes(bytes[bin_at..bin_at + 4].try_into().unwrap()) as usize;
    assert_eq!(&bytes[bin_at + 4..bin_at + 8], b"BIN\0");
    assert_eq!(bin_at + 8 + bin_len, bytes.len());

    // gltf validates the document (indices, required fields, enums) while loading.
    let gltf = gltf::Gltf::from_slice(&bytes).expect("strict glTF load");
    let blob = gltf.blob.as_deref().expect("BIN chunk");
    let buffer = gltf.buffers().next().unwrap();
    assert_eq!(buffer.length(), blob.len());
    for view in gltf.views() {
        assert_eq!(view.offset() % 4, 0);
        assert!(view.offset() + view.length() <= blob.len());
    }
    assert_eq!(gltf.meshes().count(), mesh.fragments.len());
    assert_eq!(gltf.nodes().count(), mesh.fragments.len() + 1);
    let scene = gltf.default_scene().unwrap();
    let world: Vec<_> = scene.nodes().collect();
    assert_eq!(world.len(), 1);
    // +z up turned into glTF's +y up.
    let [x, y, z, w] = world[0].transform().decomposed().1;
    let h = std::f32::consts::FRAC_1_SQRT_2;
    assert!((x + h).abs() < 1e-6 && y == 0.0 && z == 0.0 && (w - h).abs() < 1e-6);
    let materials: Vec<_> = gltf
        .materials()
        .filter_map(|m| m.name().map(str::to_owned))
        .collect();
    assert_eq!(materials, ["exterior", "crack"]);
    for (node, f) in world[0].children().zip(&mesh.fragments) {
        assert_eq!(
            node.name(),
            Some(format!("fragment-{}", f.fragment.0).as_str())
        );
        let gmesh = node.mesh().unwrap();
        let mut triangles = Vec::new();
        for p in gmesh.primitives() {
            assert_eq!(p.mode(), gltf::mesh::Mode::Triangles);
            let acc = p.get(&gltf::Semantic::Positions).unwrap();
            let reader = p.reader(|_| Some(blob));
            let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
            assert_eq!(pos, mesh.positions[f.vertices()]);
            // min / max must be exact.
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for q in &pos {
                for a in 0..3 {
                    lo[a] = lo[a].min(q[a]);
                    hi[a] = hi[a].max(q[a]);
                }
            }
            let as_f32 = |v: &serde_json::Value| -> Vec<f32> {
                v.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect()
            };
            assert_eq!(as_f32(&acc.min().unwrap()), lo);
            assert_eq!(as_f32(&acc.max().unwrap()), hi);
            let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
            let iacc = p.indices().unwrap();
            assert_eq!(
                iacc.min().unwrap()[0].as_u64().unwrap(),
                *idx.iter().min().unwrap() as u64
            );
            assert_eq!(
                iacc.max().unwrap()[0].as_u64().unwrap(),
                *idx.iter().max().unwrap() as u64
            );
            let class = p.material().name().unwrap().to_owned();
            for t in idx.chunks(3) {
                triangles.push((
                    [t[0], t[1], t[2]].map(|i| i + f.vertex_start),
                    class.clone(),
                ));
            }
        }
        let mut expected: Vec<([u32; 3], String)> = f
            .triangles()
            .map(|t| (mesh.triangles[t], mesh.class(t).name().to_owned()))
            .collect();
        expected.sort();
        triangles.sort();
        assert_eq!(triangles, expected);
    }
    std::fs::write(out_dir("formats").join("split.glb"), &bytes).unwrap();
}

#[test]
fn ply_round_trips() {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};
    let mesh = split_mesh();
    let bytes = export::ply_bytes(&mesh, "test").unwrap();
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut Cursor::new(&bytes))
        .expect("PLY parses");
    let verts = &ply.payload["vertex"];
    assert_eq!(verts.len(), mesh.positions.len());
    for (v, p) in verts.iter().zip(&mesh.positions) {
        let c = |k: &str| match v[k] {
            Property::Float(f) => f,
            ref other => panic!("{k}: {other:?}"),
        };
        assert_eq!([c("x"), c("y"), c("z")], *p);
    }
    let faces = &ply.payload["face"];
    assert_eq!(faces.len(), mesh.triangles.len());
    for (t, f) in faces.iter().enumerate() {
        match &f["vertex_indices"] {
            Property::ListUInt(l) => assert_eq!(l.as_slice(), mesh.triangles[t]),
            other => panic!("{other:?}"),
        }
        assert_eq!(f["class"], Property::UChar(mesh.classes[t]));
        let rgb = mesh.class(t).srgb();
        assert_eq!(f["red"], Property::UChar(rgb[0]));
    }
}

#[test]
fn obj_round_trips() {
    let mesh = split_mesh();
    let dir = out_dir("obj");
    let obj = dir.join("split.obj");
    std::fs::write(&obj, export::obj_text(&mesh, "test", "split.mtl")).unwrap();
    std::fs::write(dir.join("split.mtl"), export::mtl_text()).unwrap();
    let (models, materials) = tobj::load_obj(
        &obj,
        &tobj::LoadOptions {
            single_index: true,
            triangulate: false,
            ..Default::default()
        },
    )
    .expect("OBJ loads");
    let materials = materials.expect("MTL loads");
    assert_eq!(materials.len(), FaceClass::ALL.len());
    // tobj splits objects further by material; gather them back per fragment.
    for f in &mesh.fragments {
        let name = format!("fragment-{}", f.fragment.0);
        let mut triangles = Vec::new();
        for m in models.iter().filter(|m| m.name == name) {
            let pos: Vec<[f32; 3]> = m
                .mesh
                .positions
                .chunks(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect();
            let material = materials[m.mesh.material_id.unwrap()].name.clone();
            for t in m.mesh.indices.chunks(3) {
                triangles.push((
                    [t[0], t[1], t[2]].map(|i| pos[i as usize]),
                    material.clone(),
                ));
            }
        }
        let mut expected: Vec<([[f32; 3]; 3], String)> = f
            .triangles()
            .map(|t| {
                (
                    mesh.triangles[t].map(|i| mesh.positions[i as usize]),
                    mesh.class(t).name().to_owned(),
                )
            })
            .collect();
        let key = |a: &([[f32; 3]; 3], String)| format!("{:?}", a);
        triangles.sort_by_key(key);
        expected.sort_by_key(key);
        assert_eq!(triangles, expected, "{name}");
    }
}

fn decode_png(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let mut reader = png::Decoder::new(Cursor::new(bytes)).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn warm_pixels(rgb: &[u8]) -> usize {
    rgb.chunks(3)
        .filter(|p| p[0] as i32 > p[2] as i32 + 60 && p[0] > 90)
        .count()
}

#[test]
fn pictures_show_cracks_and_are_deterministic() {
    let dir = out_dir("pictures");
    let b = BoxModel::new(8, 6, 3, 0.01);
    let mut renderer = Renderer::new(RenderOptions::default());
    let intact = Affectation::new()
        .build(&b.intact_faces(), &b.rest_positions())
        .unwrap()
        .clone();
    let png_intact = encode_png(&renderer.render(&intact)).unwrap();
    std::fs::write(dir.join("intact.png"), &png_intact).unwrap();
    let positions = b.positions_with(|e, [x, y, z]| {
        if b.cell(e)[0] >= 4 {
            [x + 0.006, y - 0.001, z]
        } else {
            [x, y, z]
        }
    });
    let cracked = Affectation::new()
        .build(&b.split_plane_faces(4), &positions)
        .unwrap()
        .clone();
    let png_cracked = encode_png(&renderer.render(&cracked)).unwrap();
    std::fs::write(dir.join("cracked.png"), &png_cracked).unwrap();

    // The other two views of the cracked block (Fig. 7 a, b).
    let entities = EntityTable::from_model(&b.model_masses(), b.entity_count()).unwrap();
    for view in [View::Topology, View::Masses] {
        let mut builder = FrameBuilder::new(view, b.edge);
        let mesh = builder
            .build(&b.split_plane_faces(4), &positions, &entities)
            .unwrap();
        let png = encode_png(&renderer.render(mesh)).unwrap();
        std::fs::write(dir.join(format!("cracked-{}.png", view.name())), &png).unwrap();
        let (_, _, rgb) = decode_png(&png);
        let near = |c: [u8; 3]| {
            rgb.chunks(3)
                .filter(|p| (0..3).all(|a| (p[a] as i32 - c[a] as i32).abs() < 90))
                .count()
        };
        if view == View::Topology {
            assert!(warm_pixels(&rgb) > 500, "crack faces visible");
            let blue = rgb
                .chunks(3)
                .filter(|p| p[2] as i32 > p[0] as i32 + 50)
                .count();
            assert!(blue > 2000, "sewn faces visible: {blue}");
        } else {
            assert!(near(FaceClass::Mass.srgb()) > 2000);
        }
    }

    let (w, h, rgb) = decode_png(&png_intact);
    assert_eq!((w, h), (800, 600));
    assert_eq!(warm_pixels(&rgb), 0);
    // The block fills a good part of the picture (auto-framing).
    let background = rgb[..3].to_vec();
    let covered = rgb
        .chunks(3)
        .filter(|p| *p != background.as_slice())
        .count();
    assert!(covered > (w * h) as usize / 8, "{covered}");
    let (_, _, rgb) = decode_png(&png_cracked);
    assert!(
        warm_pixels(&rgb) > 2000,
        "crack surface visible: {}",
        warm_pixels(&rgb)
    );
    // Same mesh, same bytes, whatever renderer instance.
    assert_eq!(
        encode_png(&Renderer::new(RenderOptions::default()).render(&cracked)).unwrap(),
        png_cracked
    );
}

fn record(meshes: &[Mesh], compression: SceneCompression) -> Vec<u8> {
    let mut rec = SceneRecorder::new(Cursor::new(Vec::new()), "test", compression).unwrap();
    for (i, m) in meshes.iter().enumerate() {
        let info = FrameInfo {
            step: 21 * i as u64,
            sim_time: i as f64 * 0.02,
            split_events: i as u64,
        };
        rec.record(m, &info, "geometry", &m.digest()).unwrap();
    }
    rec.finish(true).unwrap().into_inner()
}

#[test]
fn mcap_reads_back_with_foxglove_scene_updates() {
    assert_eq!(SceneCompression::default(), SceneCompression::Lz4);
    reads_back(SceneCompression::Lz4, "lz4");
    reads_back(SceneCompression::Zstd, "zstd");
}

/// A scene of three frames with its chunks in `compression` (`name` in the chunk index) reads
/// back, by the `mcap` crate's reader, as the messages written.
fn reads_back(compression: SceneCompression, name: &str) {
    let b = BoxModel::new(4, 2, 2, 0.01);
    let positions = b.rest_positions();
    let mut a = Affectation::new();
    let meshes = vec![
        a.build(&b.intact_faces(), &positions).unwrap().clone(),
        a.build(&b.split_plane_faces(2), &positions)
            .unwrap()
            .clone(),
        a.build(&b.intact_faces(), &positions).unwrap().clone(),
    ];
    let bytes = record(&meshes, compression);
    assert_eq!(
        bytes,
        record(&meshes, compression),
        "identical input, identical bytes"
    );

    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    assert!(!summary.chunk_indexes.is_empty());
    assert!(summary.chunk_indexes.iter().all(|c| c.compression == name));
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, 6);
    let mut topics: Vec<_> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                s.name.clone(),
                s.encoding.clone(),
            )
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            (
                FRAME_TOPIC.into(),
                "json".into(),
                "fracture.Frame".into(),
                "jsonschema".into()
            ),
            (
                SCENE_TOPIC.into(),
                "protobuf".into(),
                "foxglove.SceneUpdate".into(),
                "protobuf".into()
            ),
        ]
    );
    let mut last = 0;
    let mut scenes = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(m.log_time >= last);
        assert_eq!(m.log_time, m.publish_time);
        last = m.log_time;
        if m.channel.topic == SCENE_TOPIC {
            scenes.push((
                m.log_time,
                foxglove::messages::SceneUpdate::decode(&m.data[..]).unwrap(),
            ));
        } else {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert!(v["mesh_digest"].as_str().unwrap().len() == 64);
        }
    }
    assert_eq!(scenes.len(), 3);
    assert_eq!(scenes[1].0, 20_000_000);
    let ids = |u: &foxglove::messages::SceneUpdate| -> Vec<String> {
        u.entities.iter().map(|e| e.id.clone()).collect()
    };
    assert_eq!(ids(&scenes[0].1), ["fragment-0"]);
    assert_eq!(ids(&scenes[1].1), ["fragment-0", "fragment-2"]);
    assert_eq!(ids(&scenes[2].1), ["fragment-0"]);
    assert_eq!(scenes[2].1.deletions.len(), 1);
    assert_eq!(scenes[2].1.deletions[0].id, "fragment-2");
    let e = &scenes[1].1.entities[1];
    assert_eq!(e.frame_id, "world");
    assert_eq!(e.timestamp.unwrap().nsec(), 20_000_000);
    let tris: usize = e.triangles.iter().map(|t| t.indices.len() / 3).sum();
    assert_eq!(tris, meshes[1].fragments[1].triangle_count as usize);
    assert_eq!(e.triangles.len(), 2, "exterior and crack primitives");
    for t in &e.triangles {
        assert!(t.indices.iter().all(|&i| (i as usize) < t.points.len()));
        assert!(t.color.is_some());
    }
}

#[test]
fn an_empty_frame_still_gives_valid_files() {
    let mesh = Mesh::default();
    let glb = export::glb_bytes(&mesh, "test").unwrap();
    let gltf = gltf::Gltf::from_slice(&glb).expect("valid empty glTF");
    assert_eq!(gltf.nodes().count(), 0);
    assert_eq!(gltf.scenes().count(), 0);
    let ply = export::ply_bytes(&mesh, "test").unwrap();
    let back = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new()
        .read_ply(&mut Cursor::new(&ply))
        .unwrap();
    assert_eq!(back.header.elements["vertex"].count, 0);
    let image = Renderer::new(RenderOptions::default()).render(&mesh);
    assert_eq!(image.rgb.len(), 800 * 600 * 3);
}

/// The shipped Foxglove layout shows what the node sends: its 3D panel follows the scene's frame
/// and shows the scene topic, and every plotted path is a field of the `/fracture/frame` schema.
#[test]
fn the_foxglove_layout_plots_fields_the_frame_messages_have() {
    use geometry_node::scene::FRAME_SCHEMA;
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let schema: serde_json::Value = serde_json::from_str(FRAME_SCHEMA).unwrap();
    let fields = schema["properties"].as_object().unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let mut plotted = Vec::new();
    let mut three_d = 0;
    for (id, config) in panels {
        if id.starts_with("3D!") {
            three_d += 1;
            assert_eq!(config["followTf"], "world", "{id}");
            assert_eq!(config["topics"][SCENE_TOPIC]["visible"], true, "{id}");
        }
        if id.starts_with("Plot!") {
            for p in config["paths"].as_array().unwrap() {
                let value = p["value"].as_str().unwrap();
                let field = value
                    .strip_prefix(&format!("{FRAME_TOPIC}."))
                    .unwrap_or_else(|| panic!("{id}: {value} is not on {FRAME_TOPIC}"));
                assert!(
                    fields.contains_key(field),
                    "{id}: no field {field} in the frame schema"
                );
                plotted.push(field.to_owned());
            }
        }
    }
    assert_eq!(three_d, 1);
    for f in ["fragments", "faces", "split_events", "realtime_factor"] {
        assert!(
            plotted.iter().any(|p| p == f),
            "{f} not plotted: {plotted:?}"
        );
    }
    // Every panel of the tree is configured, and every configured panel is in the tree.
    fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(s) => out.push(s.clone()),
            n => {
                leaves(&n["first"], out);
                leaves(&n["second"], out);
            }
        }
    }
    let mut tree = Vec::new();
    leaves(&layout["layout"], &mut tree);
    tree.sort();
    let mut ids: Vec<_> = panels.keys().cloned().collect();
    ids.sort();
    assert_eq!(tree, ids);
}

/// A scene finalized by a run that did not reach its end says so inside the file.
#[test]
fn a_scene_says_whether_its_run_reached_the_end() {
    use geometry_node::scene::SCENE_METADATA;
    let b = BoxModel::new(2, 2, 1, 0.01);
    let mut a = Affectation::new();
    let mesh = a
        .build(&b.intact_faces(), &b.rest_positions())
        .unwrap()
        .clone();
    for complete in [true, false] {
        let mut rec =
            SceneRecorder::new(Cursor::new(Vec::new()), "test", SceneCompression::Lz4).unwrap();
        let info = FrameInfo {
            step: 21,
            sim_time: 0.02,
            split_events: 0,
        };
        rec.record(&mesh, &info, "geometry", &mesh.digest())
            .unwrap();
        let bytes = rec.finish(complete).unwrap().into_inner();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let index = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == SCENE_METADATA)
            .expect("scene metadata");
        let m = mcap::read::metadata(&bytes, index).unwrap();
        assert_eq!(m.metadata["complete"], complete.to_string());
        assert_eq!(m.metadata["frames"], "1");
        assert_eq!(m.metadata["first_time_ns"], "20000000");
        assert_eq!(m.metadata["last_time_ns"], "20000000");
    }
}
