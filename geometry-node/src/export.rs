//! Mesh files: glTF binary (`.glb`), PLY and OBJ (+ MTL).
//!
//! - **glb**: one node and one mesh per fragment (named `fragment-<id>`), children of a root node
//!   `world (z up)` whose rotation turns the pipeline's +z-up frame into glTF's +y-up one; one
//!   primitive per face
//!   class present in the fragment (all of a fragment's primitives share its `POSITION` accessor),
//!   one material per class (exterior, crack, …); `u32` indices; no normals, so viewers shade flat
//!   from the outward winding, as glTF prescribes. The JSON is built with `gltf-json` and packed
//!   with `gltf`'s GLB writer; every accessor has exact `min`/`max`, every buffer view is 4-byte
//!   aligned and the buffer's length is the BIN chunk's.
//! - **ply**: binary little-endian; `vertex` (x, y, z float), `face` (vertex_indices uchar/uint
//!   list, red/green/blue uchar, fragment uint, class uchar), written with `ply-rs-bw`.
//! - **obj**: one object per fragment (`o fragment-<id>`), `usemtl <class>` groups, 1-based indices,
//!   with a sibling `.mtl` naming the class colours.

use crate::mesh::{FaceClass, Mesh, extend_u32_le};
use gltf_json as json;
use json::validation::Checked::Valid;
use json::validation::USize64;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// An exporter failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// glTF serialisation failed.
    #[error("gltf: {0}")]
    Gltf(String),
    /// PLY serialisation failed.
    #[error("ply: {0}")]
    Ply(#[source] std::io::Error),
    /// The mesh is larger than a format allows.
    #[error("the mesh is too large for {0}")]
    TooLarge(&'static str),
}

fn align4(v: &mut Vec<u8>) {
    while !v.len().is_multiple_of(4) {
        v.push(0);
    }
}

/// The mesh as a glTF binary file. `generator` goes into `asset.generator`.
pub fn glb_bytes(mesh: &Mesh, generator: &str) -> Result<Vec<u8>, ExportError> {
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some(generator.to_owned()),
            ..Default::default()
        },
        ..Default::default()
    };
    // Every position and every corner index once.
    let mut bin: Vec<u8> =
        Vec::with_capacity(12 * (mesh.positions.len() + mesh.triangles.len()) + 16);
    let mut views = Vec::new();
    let mut materials: BTreeMap<u8, json::Index<json::Material>> = BTreeMap::new();
    // Materials first, in class order, so their indices do not depend on fragment order.
    let mut present = [false; FaceClass::ALL.len()];
    for &c in &mesh.classes {
        if let Some(p) = present.get_mut(c as usize) {
            *p = true;
        }
    }
    for class in FaceClass::ALL {
        if !present[class as usize] {
            continue;
        }
        let [r, g, b] = class.linear();
        let index = root.push(json::Material {
            name: Some(class.name().to_owned()),
            pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                base_color_factor: json::material::PbrBaseColorFactor([r, g, b, 1.0]),
                metallic_factor: json::material::StrengthFactor(0.0),
                roughness_factor: json::material::StrengthFactor(0.8),
                ..Default::default()
            },
            ..Default::default()
        });
        materials.insert(class.as_u8(), index);
    }
    let mut local = Vec::new();
    for (g, f) in mesh.fragments.iter().enumerate() {
        if f.triangle_count == 0 || f.vertex_count == 0 {
            continue;
        }
        let verts = &mesh.positions[f.vertices()];
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        let offset = bin.len();
        bin.resize(offset + 12 * verts.len(), 0);
        for (out, p) in bin[offset..].chunks_exact_mut(12).zip(verts) {
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
                out[4 * a..4 * a + 4].copy_from_slice(&p[a].to_le_bytes());
            }
        }
        let length = bin.len() - offset;
        let view = root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(length),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            target: Some(Valid(json::buffer::Target::ArrayBuffer)),
            name: None,
            extensions: Default::default(),
            extras: Default::default(),
        });
        views.push(view);
        let position = root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(verts.len()),
            component_type: Valid(json::accessor::GenericComponentType(
                json::accessor::ComponentType::F32,
            )),
            type_: Valid(json::accessor::Type::Vec3),
            min: Some(json::Value::from(min.to_vec())),
            max: Some(json::Value::from(max.to_vec())),
            name: None,
            normalized: false,
            sparse: None,
            extensions: Default::default(),
            extras: Default::default(),
        });
        let mut primitives = Vec::new();
        for (&class, &material) in &materials {
            local.clear();
            for t in f.triangles() {
                if mesh.classes[t] == class {
                    local.extend(mesh.triangles[t].map(|i| i - f.vertex_start));
                }
            }
            if local.is_empty() {
                continue;
            }
            let offset = bin.len();
            extend_u32_le(&mut bin, &local);
            let (lo, hi) = local
                .iter()
                .fold((u32::MAX, 0), |(lo, hi), &i| (lo.min(i), hi.max(i)));
            let view = root.push(json::buffer::View {
                buffer: json::Index::new(0),
                byte_length: USize64::from(bin.len() - offset),
                byte_offset: Some(USize64::from(offset)),
                byte_stride: None,
                target: Some(Valid(json::buffer::Target::ElementArrayBuffer)),
                name: None,
                extensions: Default::default(),
                extras: Default::default(),
            });
            let indices = root.push(json::Accessor {
                buffer_view: Some(view),
                byte_offset: None,
                count: USize64::from(local.len()),
                component_type: Valid(json::accessor::GenericComponentType(
                    json::accessor::ComponentType::U32,
                )),
                type_: Valid(json::accessor::Type::Scalar),
                min: Some(json::Value::from(vec![lo])),
                max: Some(json::Value::from(vec![hi])),
                name: None,
                normalized: false,
                sparse: None,
                extensions: Default::default(),
                extras: Default::default(),
            });
            primitives.push(json::mesh::Primitive {
                attributes: BTreeMap::from([(Valid(json::mesh::Semantic::Positions), position)]),
                indices: Some(indices),
                material: Some(material),
                mode: Valid(json::mesh::Mode::Triangles),
                targets: None,
                extensions: Default::default(),
                extras: Default::default(),
            });
        }
        let name = mesh.group_name(g);
        let m = root.push(json::Mesh {
            name: Some(name.clone()),
            primitives,
            weights: None,
            extensions: Default::default(),
            extras: Default::default(),
        });
        root.push(json::Node {
            mesh: Some(m),
            name: Some(name),
            ..Default::default()
        });
    }
    align4(&mut bin);
    let children: Vec<json::Index<json::Node>> =
        (0..root.nodes.len() as u32).map(json::Index::new).collect();
    let mut nodes = Vec::new();
    if !children.is_empty() {
        // glTF is +y up; the pipeline is +z up. One root rotation (−90° about x) makes viewers
        // show the model upright and keeps the vertex data as the pipeline wrote it.
        let h = core::f32::consts::FRAC_1_SQRT_2;
        nodes.push(root.push(json::Node {
            name: Some("world (z up)".to_owned()),
            rotation: Some(json::scene::UnitQuaternion([-h, 0.0, 0.0, h])),
            children: Some(children),
            ..Default::default()
        }));
    }
    if !bin.is_empty() {
        root.push(json::Buffer {
            byte_length: USize64::from(bin.len()),
            uri: None,
            name: None,
            extensions: Default::default(),
            extras: Default::default(),
        });
    }
    // An empty frame has no scene: glTF allows none, but not a scene without nodes.
    if !nodes.is_empty() {
        let scene = root.push(json::Scene {
            nodes,
            name: None,
            extensions: Default::default(),
            extras: Default::default(),
        });
        root.scene = Some(scene);
    }
    let text = json::serialize::to_string(&root).map_err(|e| ExportError::Gltf(e.to_string()))?;
    let total =
        12 + 8 + text.len().div_ceil(4) * 4 + if bin.is_empty() { 0 } else { 8 + bin.len() };
    let length = u32::try_from(total).map_err(|_| ExportError::TooLarge("glTF binary"))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length,
        },
        json: Cow::Owned(text.into_bytes()),
        bin: (!bin.is_empty()).then_some(Cow::Owned(bin)),
    };
    glb.to_vec().map_err(|e| ExportError::Gltf(e.to_string()))
}

/// One PLY element record (vertex or face).
#[derive(Debug, Clone)]
enum PlyRecord {
    Vertex([f32; 3]),
    Face {
        indices: [u32; 3],
        rgb: [u8; 3],
        fragment: u32,
        class: u8,
    },
}

impl ply_rs_bw::ply::PropertyAccess for PlyRecord {
    fn new() -> Self {
        Self::Vertex([0.0; 3])
    }
    fn get_float(&self, name: &str) -> Option<f32> {
        match (self, name) {
            (Self::Vertex(p), "x") => Some(p[0]),
            (Self::Vertex(p), "y") => Some(p[1]),
            (Self::Vertex(p), "z") => Some(p[2]),
            _ => None,
        }
    }
    fn get_uchar(&self, name: &str) -> Option<u8> {
        match (self, name) {
            (Self::Face { rgb, .. }, "red") => Some(rgb[0]),
            (Self::Face { rgb, .. }, "green") => Some(rgb[1]),
            (Self::Face { rgb, .. }, "blue") => Some(rgb[2]),
            (Self::Face { class, .. }, "class") => Some(*class),
            _ => None,
        }
    }
    fn get_uint(&self, name: &str) -> Option<u32> {
        match (self, name) {
            (Self::Face { fragment, .. }, "fragment") => Some(*fragment),
            _ => None,
        }
    }
    fn get_list_uint(&self, name: &str) -> Option<&[u32]> {
        match (self, name) {
            (Self::Face { indices, .. }, "vertex_indices") => Some(indices),
            _ => None,
        }
    }
}

/// The mesh as a binary little-endian PLY file. `comment` goes into the header.
pub fn ply_bytes(mesh: &Mesh, comment: &str) -> Result<Vec<u8>, ExportError> {
    use ply_rs_bw::ply::{
        Addable, ElementDef, Encoding, Ply, PropertyDef, PropertyType, ScalarType,
    };
    let mut ply = Ply::<PlyRecord>::new();
    ply.header.encoding = Encoding::BinaryLittleEndian;
    ply.header.comments.push(comment.to_owned());
    ply.header.comments.push(
        "face class: 0 exterior, 1 crack, 2 sewn, 3 mass; fragment: smallest entity id".to_owned(),
    );
    let mut vertex = ElementDef::new("vertex".to_owned());
    for a in ["x", "y", "z"] {
        vertex.properties.add(PropertyDef::new(
            a.to_owned(),
            PropertyType::Scalar(ScalarType::Float),
        ));
    }
    ply.header.elements.add(vertex);
    let mut face = ElementDef::new("face".to_owned());
    face.properties.add(PropertyDef::new(
        "vertex_indices".to_owned(),
        PropertyType::List(ScalarType::UChar, ScalarType::UInt),
    ));
    for c in ["red", "green", "blue"] {
        face.properties.add(PropertyDef::new(
            c.to_owned(),
            PropertyType::Scalar(ScalarType::UChar),
        ));
    }
    face.properties.add(PropertyDef::new(
        "fragment".to_owned(),
        PropertyType::Scalar(ScalarType::UInt),
    ));
    face.properties.add(PropertyDef::new(
        "class".to_owned(),
        PropertyType::Scalar(ScalarType::UChar),
    ));
    ply.header.elements.add(face);
    ply.payload.insert(
        "vertex".to_owned(),
        mesh.positions
            .iter()
            .map(|&p| PlyRecord::Vertex(p))
            .collect(),
    );
    let mut faces = Vec::with_capacity(mesh.triangles.len());
    for f in &mesh.fragments {
        for t in f.triangles() {
            let class = mesh.class(t);
            faces.push(PlyRecord::Face {
                indices: mesh.triangles[t],
                rgb: class.srgb(),
                fragment: f.fragment.0,
                class: class.as_u8(),
            });
        }
    }
    ply.payload.insert("face".to_owned(), faces);
    let mut out = Vec::new();
    ply_rs_bw::writer::Writer::new()
        .write_ply(&mut out, &mut ply)
        .map_err(ExportError::Ply)?;
    Ok(out)
}

/// The mesh as OBJ text referencing `mtl_name` (the sibling file written from [`mtl_text`]).
pub fn obj_text(mesh: &Mesh, comment: &str, mtl_name: &str) -> String {
    let mut s = String::with_capacity(mesh.positions.len() * 32 + mesh.triangles.len() * 24);
    let _ = writeln!(s, "# {comment}");
    let _ = writeln!(s, "mtllib {mtl_name}");
    for (g, f) in mesh.fragments.iter().enumerate() {
        let _ = writeln!(s, "o {}", mesh.group_name(g));
        for p in &mesh.positions[f.vertices()] {
            let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
        }
        let mut current = None;
        for t in f.triangles() {
            let class = mesh.class(t);
            if current != Some(class) {
                let _ = writeln!(s, "usemtl {}", class.name());
                current = Some(class);
            }
            let [a, b, c] = mesh.triangles[t].map(|i| i + 1);
            let _ = writeln!(s, "f {a} {b} {c}");
        }
    }
    s
}

/// The MTL file of [`obj_text`]: one diffuse material per face class.
pub fn mtl_text() -> String {
    let mut s = String::from("# face classes of the fracture pipeline\n");
    for class in FaceClass::ALL {
        let [r, g, b] = class.linear();
        let _ = writeln!(
            s,
            "newmtl {}\nKd {r:.6} {g:.6} {b:.6}\nKa 0 0 0\nd 1\nillum 1",
            class.name()
        );
    }
    s
}
