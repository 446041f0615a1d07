//! The run's MCAP recording: a Foxglove scene channel and a frame-statistics channel.
//!
//! - `/fracture/scene`: `foxglove.SceneUpdate` (protobuf, schema from the `foxglove` crate), one
//!   message per rendered frame. One `SceneEntity` per fragment, id `fragment-<id>` (stable while
//!   the fragment lives), `frame_id` `world`, timestamp = simulated time, one
//!   `TriangleListPrimitive` per face class (points, indices, a single colour) so crack surfaces keep
//!   their colour even where they share vertices with exterior faces. Entities of fragments that
//!   disappeared since the previous frame are deleted by id.
//! - `/fracture/frame`: JSON (`jsonschema`) with step, simulated time, the split events so far,
//!   face, fragment and triangle counts and the mesh digest. The live view's copy of it also carries
//!   the physics' steps/s and real-time factor as the geometry saw them (wall-clock figures, so they
//!   stay out of the file: the same run gives the same bytes).
//!
//! [`SceneEncoder`] makes the messages; [`SceneRecorder`] writes them; the live view
//! ([`crate::ws`]) sends the very same bytes.
//! Log time = publish time = simulated time in nanoseconds. Chunks are zstd-compressed at a pinned
//! level, single-threaded, with a pinned chunk size, and the writer identifies itself with a pinned
//! library string: identical runs give identical bytes.

use crate::mesh::{FaceClass, Mesh};
use common::SCENE_MCAP_ID_BASE;
use common::ids::FragmentId;
pub use common::protocol::Pace;
use foxglove::Encode as _;
use foxglove::messages as fg;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// Topic of the scene channel.
pub const SCENE_TOPIC: &str = "/fracture/scene";
/// Topic of the frame-statistics channel.
pub const FRAME_TOPIC: &str = "/fracture/frame";
/// Name of the metadata record that says whether the scene is complete (a run that was stopped
/// or failed upstream still finalizes its scene, marked `complete = false`).
pub const SCENE_METADATA: &str = "fracture-scene";
/// zstd level of the chunks: 1, as the recording's. Against level 3, on crack-a live (150 frames of
/// the geometry view, 8 runs): the node's CPU 3.9–4.4 s instead of 5.6–6.1 s, for 85 MB of scene
/// instead of 77 (the bench: 295 KB a frame instead of 195 for the block split in two, 4.9 MB
/// instead of 5.3 fully split).
pub const ZSTD_LEVEL: u32 = 1;
/// Uncompressed chunk size target, bytes.
pub const CHUNK_SIZE: u64 = 4 << 20;

/// JSON schema of the `/fracture/frame` messages (`steps_per_s` and `realtime_factor` only live).
pub const FRAME_SCHEMA: &str = r#"{"type":"object","title":"fracture.Frame","properties":{"step":{"type":"integer"},"sim_time":{"type":"number"},"split_events":{"type":"integer"},"faces":{"type":"integer"},"fragments":{"type":"integer"},"triangles":{"type":"integer"},"view":{"type":"string"},"mesh_digest":{"type":"string"},"steps_per_s":{"type":"number"},"realtime_factor":{"type":"number"}},"required":["step","sim_time","split_events","faces","fragments","triangles","view","mesh_digest"]}"#;
/// Name of the frame-statistics schema.
pub const FRAME_SCHEMA_NAME: &str = "fracture.Frame";

/// An MCAP error, or a protobuf encoding error.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The MCAP writer failed.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A message could not be encoded.
    #[error("encoding a scene update: {0}")]
    Encode(String),
    /// A frame's simulated time went backwards (log times must not decrease).
    #[error("frame at {time_ns} ns is earlier than the previous one at {previous_ns} ns")]
    TimeWentBack {
        /// This frame's time.
        time_ns: u64,
        /// The previous frame's time.
        previous_ns: u64,
    },
}

/// Simulated time in seconds to nanoseconds (rounded; negative times clamp to 0).
pub fn sim_time_ns(seconds: f64) -> u64 {
    if seconds.is_finite() && seconds > 0.0 {
        (seconds * 1e9).round() as u64
    } else {
        0
    }
}

/// One frame's identity: what the physics said of it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameInfo {
    /// The physics step.
    pub step: u64,
    /// Its simulated time, seconds.
    pub sim_time: f64,
    /// Split events emitted up to this step (the evolution header's count).
    pub split_events: u64,
}

/// The `/fracture/frame` message of a frame, as JSON bytes; with `pace`, the live view's copy.
pub fn frame_message(
    mesh: &Mesh,
    info: &FrameInfo,
    view: &str,
    digest: &str,
    pace: Option<&Pace>,
) -> Result<Vec<u8>, RecordingError> {
    let mut stats = serde_json::json!({
        "step": info.step,
        "sim_time": info.sim_time,
        "split_events": info.split_events,
        "faces": mesh.face_count,
        "fragments": mesh.fragments.len(),
        "triangles": mesh.triangles.len(),
        "view": view,
        "mesh_digest": digest,
    });
    if let (Some(p), Some(map)) = (pace, stats.as_object_mut()) {
        map.insert("steps_per_s".into(), p.steps_per_s.into());
        map.insert("realtime_factor".into(), p.realtime_factor.into());
    }
    serde_json::to_vec(&stats).map_err(|e| RecordingError::Encode(e.to_string()))
}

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

/// The MCAP recording of a run.
pub struct SceneRecorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    scene: u16,
    frame: u16,
    sequence: u32,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
    encoder: SceneEncoder,
}

impl<W: Write + Seek> std::fmt::Debug for SceneRecorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneRecorder")
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl<W: Write + Seek> SceneRecorder<W> {
    /// Starts a recording on `w`. `library` is written into the header (pin it for identical bytes).
    pub fn new(w: W, library: &str) -> Result<Self, RecordingError> {
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE))
            .profile("")
            .library(library)
            .create(w)?;
        let schema = scene_schema()?;
        // Ids apart from a recording's, so `launch` joins this file to run.mcap as it is.
        let (first, second) = (SCENE_MCAP_ID_BASE, SCENE_MCAP_ID_BASE + 1);
        let scene_schema =
            writer.add_schema_with_id(first, &schema.name, &schema.encoding, &schema.data)?;
        let scene = writer.add_channel_with_id(
            first,
            scene_schema,
            SCENE_TOPIC,
            "protobuf",
            &BTreeMap::new(),
        )?;
        let frame_schema = writer.add_schema_with_id(
            second,
            FRAME_SCHEMA_NAME,
            "jsonschema",
            FRAME_SCHEMA.as_bytes(),
        )?;
        let frame = writer.add_channel_with_id(
            second,
            frame_schema,
            FRAME_TOPIC,
            "json",
            &BTreeMap::new(),
        )?;
        Ok(Self {
            writer,
            scene,
            frame,
            sequence: 0,
            first_ns: None,
            last_ns: None,
            encoder: SceneEncoder::default(),
        })
    }

    /// Number of frames recorded.
    pub fn frames(&self) -> u32 {
        self.sequence
    }

    /// Encodes and records one frame: its scene update and its statistics.
    pub fn record(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        view: &str,
        digest: &str,
    ) -> Result<(), RecordingError> {
        let time_ns = sim_time_ns(info.sim_time);
        let frame = frame_message(mesh, info, view, digest, None)?;
        let mut encoder = core::mem::take(&mut self.encoder);
        let written = encoder
            .encode(mesh, time_ns)
            .and_then(|scene| self.write(time_ns, scene, &frame));
        self.encoder = encoder;
        written
    }

    /// Records one frame's messages, made by a [`SceneEncoder`] and [`frame_message`] (without
    /// pace); log time `time_ns`.
    pub fn write(
        &mut self,
        time_ns: u64,
        scene: &[u8],
        frame: &[u8],
    ) -> Result<(), RecordingError> {
        if let Some(previous_ns) = self.last_ns
            && time_ns < previous_ns
        {
            return Err(RecordingError::TimeWentBack {
                time_ns,
                previous_ns,
            });
        }
        let header = mcap::records::MessageHeader {
            channel_id: self.scene,
            sequence: self.sequence,
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.writer.write_to_known_channel(&header, scene)?;
        let header = mcap::records::MessageHeader {
            channel_id: self.frame,
            ..header
        };
        self.writer.write_to_known_channel(&header, frame)?;
        self.sequence += 1;
        self.first_ns.get_or_insert(time_ns);
        self.last_ns = Some(time_ns);
        Ok(())
    }

    /// Writes the [`SCENE_METADATA`] record (`complete`: the run reached its end of run, so the
    /// scene holds every frame it was to have; `frames`; `first_time_ns` and `last_time_ns`), the summary and indexes,
    /// and returns the underlying writer.
    pub fn finish(mut self, complete: bool) -> Result<W, RecordingError> {
        let metadata = BTreeMap::from([
            ("complete".to_owned(), complete.to_string()),
            ("frames".to_owned(), self.sequence.to_string()),
            (
                "first_time_ns".to_owned(),
                self.first_ns
                    .map_or_else(|| "none".to_owned(), |t| t.to_string()),
            ),
            (
                "last_time_ns".to_owned(),
                self.last_ns
                    .map_or_else(|| "none".to_owned(), |t| t.to_string()),
            ),
        ]);
        self.writer.write_metadata(&mcap::records::Metadata {
            name: SCENE_METADATA.to_owned(),
            metadata,
        })?;
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

/// The `foxglove.SceneUpdate` schema (from the `foxglove` crate).
pub fn scene_schema() -> Result<foxglove::Schema, RecordingError> {
    fg::SceneUpdate::get_schema()
        .ok_or_else(|| RecordingError::Encode("foxglove.SceneUpdate has no schema".into()))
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

/// Writes one `Point3` entry of `points` ([`point_len`] bytes), its length byte filled in after
/// the coordinates.
fn put_point(p: [f32; 3], buf: &mut Vec<u8>) {
    buf.push(key::POINTS);
    let len_at = buf.len();
    buf.push(0);
    for (k, c) in key::POINT.iter().zip(p) {
        if c != 0.0 {
            buf.push(*k);
            buf.extend_from_slice(&f64::from(c).to_le_bytes());
        }
    }
    // At most 27 bytes: one byte of varint.
    buf[len_at] = (buf.len() - len_at - 1) as u8;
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
    pub fn encode(&mut self, mesh: &Mesh, time_ns: u64) -> Result<&[u8], RecordingError> {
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
                id: crate::mesh::group_name(FragmentId(id)),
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
                for &i in &prim.indices {
                    buf.extend_from_slice(&i.to_le_bytes());
                }
            }
        }
        Ok(&self.buf)
    }

    /// The `foxglove.SceneUpdate` of `mesh` as a message (what [`SceneEncoder::encode`] writes;
    /// its deletions are against `previous`, the fragments of the frame before).
    #[cfg(test)]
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
}

/// Calls `gone(id)` for every id of `live` that is not in `next` (both ascending).
fn for_each_gone(live: &[u32], next: &[u32], mut gone: impl FnMut(u32)) {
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
fn fragment_metadata(f: &crate::mesh::FragmentRange) -> [fg::KeyValuePair; 2] {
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

fn timestamp(time_ns: u64) -> fg::Timestamp {
    fg::Timestamp::new(
        (time_ns / 1_000_000_000) as u32,
        (time_ns % 1_000_000_000) as u32,
    )
}

fn identity_pose() -> fg::Pose {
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
fn class_color(class: FaceClass) -> fg::Color {
    let [r, g, b] = class.srgb().map(|c| f64::from(c) / 255.0);
    fg::Color { r, g, b, a: 1.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::BoxModel;
    use crate::views::{EntityTable, FrameBuilder, View};
    use prost::Message as _;

    /// Meshes of a small block: split in two and fully split, in the geometry and topology views.
    fn meshes() -> Vec<Mesh> {
        let block = BoxModel::new(6, 5, 4, 0.01);
        let entities =
            EntityTable::from_model(&block.model_masses(), block.entity_count()).unwrap();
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
                let expected = SceneEncoder::scene_update(&frame, time_ns, &previous);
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
        let expected = SceneEncoder::scene_update(&empty, time_ns, &previous);
        assert_eq!(expected.deletions.len(), previous.len());
        assert!(encoder.encode(&empty, time_ns).unwrap() == expected.encode_to_vec());
    }
}
