//! [`SceneEncoder`]: a frame's `foxglove.SceneUpdate`, written as protobuf straight into one
//! reused buffer (the same bytes as prost's encoding of the message, which the tests compare).

use super::channels::SceneError;
use crate::mesh::{FaceClass, FragmentRange, Mesh, extend_u32_le, group_name};
use common::ids::FragmentId;
use foxglove::messages as fg;

/// Makes the `/fracture/scene` messages: one `foxglove.SceneUpdate` per frame, with deletions of the
/// fragments gone since the previous frame it encoded (so every frame must go through one encoder).
#[derive(Debug, Default)]
pub struct SceneEncoder {
    live: Vec<u32>,
    next_live: Vec<u32>,
    buf: Vec<u8>,
    remap: Vec<u32>,
    primitives: Vec<Primitive>,
}

/// One face class's primitive of the fragment being encoded: its vertices (global ids, in order
/// of first use) and its triangles' corners as indices into them.
#[derive(Debug, Default)]
struct Primitive {
    vertices: Vec<u32>,
    indices: Vec<u32>,
    /// Bytes of the `points` field (every `Point3` with its key and length).
    points_len: usize,
}

/// Protobuf key bytes of the fields written by hand (`(tag << 3) | wire type`).
mod key {
    /// `Point3.x`, `.y`, `.z`: doubles (wire type 1), tags 1–3.
    pub const POINT: [u8; 3] = [0x09, 0x11, 0x19];
    /// `TriangleListPrimitive.points` (tag 2, length-delimited).
    pub const POINTS: u8 = 0x12;
    /// `TriangleListPrimitive.indices` (tag 5, packed fixed32).
    pub const INDICES: u8 = 0x2a;
}

/// Field tags of the messages framed by hand.
const ENTITY_TAG: u32 = 2;
const ENTITY_FRAME_ID_TAG: u32 = 2;
const ENTITY_ID_TAG: u32 = 3;
const ENTITY_METADATA_TAG: u32 = 6;
const ENTITY_TRIANGLES_TAG: u32 = 12;
const DELETION_TAG: u32 = 1;
const PRIMITIVE_POSE_TAG: u32 = 1;
const PRIMITIVE_COLOR_TAG: u32 = 3;
const ENTITY_TIMESTAMP_TAG: u32 = 1;

/// Bytes of a length-delimited field of `len` bytes with tag `tag`.
fn delimited_len(tag: u32, len: usize) -> usize {
    prost::encoding::key_len(tag) + prost::encoding::encoded_len_varint(len as u64) + len
}

/// Writes the key and length of a length-delimited field.
fn delimited_header(tag: u32, len: usize, buf: &mut Vec<u8>) {
    prost::encoding::encode_key(tag, prost::encoding::WireType::LengthDelimited, buf);
    prost::encoding::encode_varint(len as u64, buf);
}

/// A string field, as prost writes it (omitted when empty: proto3).
fn string_len(tag: u32, s: &str) -> usize {
    if s.is_empty() {
        0
    } else {
        delimited_len(tag, s.len())
    }
}

fn put_string(tag: u32, s: &str, buf: &mut Vec<u8>) {
    if !s.is_empty() {
        delimited_header(tag, s.len(), buf);
        buf.extend_from_slice(s.as_bytes());
    }
}

/// Bytes of one `Point3` entry of `points` (key, length, the coordinates that are not zero:
/// proto3 leaves a zero double out, as prost does).
fn point_len(p: [f32; 3]) -> usize {
    2 + 9 * p.iter().filter(|&&c| c != 0.0).count()
}

/// Writes one `Point3` entry of `points` ([`point_len`] bytes): put together on the stack, then
/// appended at once (a push per byte group was a capacity check each).
fn put_point(p: [f32; 3], buf: &mut Vec<u8>) {
    let mut entry = [0u8; 29];
    entry[0] = key::POINTS;
    let mut n = 2;
    for (k, c) in key::POINT.iter().zip(p) {
        if c != 0.0 {
            entry[n] = *k;
            entry[n + 1..n + 9].copy_from_slice(&f64::from(c).to_le_bytes());
            n += 9;
        }
    }
    // At most 27 bytes: one byte of varint.
    entry[1] = (n - 2) as u8;
    buf.extend_from_slice(&entry[..n]);
}

impl Primitive {
    fn clear(&mut self) {
        self.vertices.clear();
        self.indices.clear();
        self.points_len = 0;
    }

    /// Bytes of the indices field (omitted when empty, as prost leaves out an empty packed field).
    fn indices_len(&self) -> usize {
        if self.indices.is_empty() {
            0
        } else {
            let n = 4 * self.indices.len();
            1 + prost::encoding::encoded_len_varint(n as u64) + n
        }
    }
}

impl SceneEncoder {
    /// Encodes the scene update of `mesh` at log time `time_ns`; the bytes live until the next
    /// call.
    ///
    /// The bytes are those prost writes for the `foxglove.SceneUpdate` of the frame (the tests
    /// build that message and compare), written straight into the buffer: building the message
    /// first allocated every primitive's points and indices anew, and prost measured each nested
    /// message again at every level it was framed in.
    pub fn encode(&mut self, mesh: &Mesh, time_ns: u64) -> Result<&[u8], SceneError> {
        let timestamp = timestamp(time_ns);
        let identity = identity_pose();
        let colors = FaceClass::ALL.map(class_color);
        if self.remap.len() < mesh.positions.len() {
            self.remap.resize(mesh.positions.len(), u32::MAX);
        }
        self.buf.clear();
        // Fields in tag order: the deletions, then the entities.
        self.next_live.clear();
        self.next_live
            .extend(mesh.fragments.iter().map(|f| f.fragment.0));
        for_each_gone(&self.live, &self.next_live, |id| {
            let deletion = fg::SceneEntityDeletion {
                timestamp: Some(timestamp),
                r#type: fg::scene_entity_deletion::Type::MatchingId as i32,
                id: group_name(FragmentId(id)),
            };
            prost::encoding::message::encode(DELETION_TAG, &deletion, &mut self.buf);
        });
        core::mem::swap(&mut self.live, &mut self.next_live);
        let timestamp_len = prost::encoding::message::encoded_len(ENTITY_TIMESTAMP_TAG, &timestamp);
        let pose_len = prost::encoding::message::encoded_len(PRIMITIVE_POSE_TAG, &identity);
        if self.primitives.is_empty() {
            self.primitives
                .resize_with(FaceClass::ALL.len(), Primitive::default);
        }
        for (g, f) in mesh.fragments.iter().enumerate() {
            // Each class's vertices in order of first use, and its corners as local indices.
            for (class, prim) in FaceClass::ALL.iter().zip(self.primitives.iter_mut()) {
                prim.clear();
                for t in f.triangles() {
                    if mesh.classes[t] != class.as_u8() {
                        continue;
                    }
                    for v in mesh.triangles[t] {
                        let slot = &mut self.remap[v as usize];
                        if *slot == u32::MAX {
                            *slot = prim.vertices.len() as u32;
                            prim.vertices.push(v);
                            prim.points_len += point_len(mesh.positions[v as usize]);
                        }
                        prim.indices.push(*slot);
                    }
                }
                for &v in &prim.vertices {
                    self.remap[v as usize] = u32::MAX;
                }
            }
            let name = mesh.group_name(g);
            let metadata = fragment_metadata(f);
            let primitive_len = |prim: &Primitive, color: &fg::Color| {
                pose_len
                    + prim.points_len
                    + prost::encoding::message::encoded_len(PRIMITIVE_COLOR_TAG, color)
                    + prim.indices_len()
            };
            let mut entity_len = timestamp_len
                + string_len(ENTITY_FRAME_ID_TAG, "world")
                + string_len(ENTITY_ID_TAG, &name)
                + metadata
                    .iter()
                    .map(|m| prost::encoding::message::encoded_len(ENTITY_METADATA_TAG, m))
                    .sum::<usize>();
            for (prim, color) in self.primitives.iter().zip(&colors) {
                if !prim.indices.is_empty() {
                    entity_len += delimited_len(ENTITY_TRIANGLES_TAG, primitive_len(prim, color));
                }
            }
            let buf = &mut self.buf;
            buf.reserve(delimited_len(ENTITY_TAG, entity_len));
            delimited_header(ENTITY_TAG, entity_len, buf);
            prost::encoding::message::encode(ENTITY_TIMESTAMP_TAG, &timestamp, buf);
            put_string(ENTITY_FRAME_ID_TAG, "world", buf);
            put_string(ENTITY_ID_TAG, &name, buf);
            for m in &metadata {
                prost::encoding::message::encode(ENTITY_METADATA_TAG, m, buf);
            }
            for (prim, color) in self.primitives.iter().zip(&colors) {
                if prim.indices.is_empty() {
                    continue;
                }
                delimited_header(ENTITY_TRIANGLES_TAG, primitive_len(prim, color), buf);
                prost::encoding::message::encode(PRIMITIVE_POSE_TAG, &identity, buf);
                for &v in &prim.vertices {
                    put_point(mesh.positions[v as usize], buf);
                }
                prost::encoding::message::encode(PRIMITIVE_COLOR_TAG, color, buf);
                buf.push(key::INDICES);
                prost::encoding::encode_varint(4 * prim.indices.len() as u64, buf);
                extend_u32_le(buf, &prim.indices);
            }
        }
        Ok(&self.buf)
    }
}

/// Calls `gone(id)` for every id of `live` that is not in `next` (both ascending).
pub(super) fn for_each_gone(live: &[u32], next: &[u32], mut gone: impl FnMut(u32)) {
    let mut j = 0;
    for &id in live {
        while j < next.len() && next[j] < id {
            j += 1;
        }
        if j >= next.len() || next[j] != id {
            gone(id);
        }
    }
}

/// A fragment entity's metadata: its id and its triangle count.
pub(super) fn fragment_metadata(f: &FragmentRange) -> [fg::KeyValuePair; 2] {
    [
        fg::KeyValuePair {
            key: "fragment".to_owned(),
            value: f.fragment.0.to_string(),
        },
        fg::KeyValuePair {
            key: "triangles".to_owned(),
            value: f.triangle_count.to_string(),
        },
    ]
}

pub(super) fn timestamp(time_ns: u64) -> fg::Timestamp {
    fg::Timestamp::new(
        (time_ns / 1_000_000_000) as u32,
        (time_ns % 1_000_000_000) as u32,
    )
}

pub(super) fn identity_pose() -> fg::Pose {
    fg::Pose {
        position: Some(fg::Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(fg::Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

/// A face class's colour in the scene (opaque, its sRGB over 255).
pub(super) fn class_color(class: FaceClass) -> fg::Color {
    let [r, g, b] = class.srgb().map(|c| f64::from(c) / 255.0);
    fg::Color { r, g, b, a: 1.0 }
}
