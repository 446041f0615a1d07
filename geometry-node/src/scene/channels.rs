//! The scene MCAP's two channels: their topics and schemas, the `/fracture/frame` statistics
//! message, and the error of making or writing either.

use crate::mesh::Mesh;
pub use common::protocol::Pace;
use foxglove::Encode as _;
use foxglove::messages as fg;

/// Topic of the scene channel.
pub const SCENE_TOPIC: &str = "/fracture/scene";
/// Topic of the frame-statistics channel.
pub const FRAME_TOPIC: &str = "/fracture/frame";
/// Name of the metadata record that says whether the scene is complete (a run that was stopped
/// or failed upstream still finalizes its scene, marked `complete = false`).
pub const SCENE_METADATA: &str = "fracture-scene";
/// How the scene MCAP's chunks are compressed (both are MCAP's standard codecs, which Foxglove,
/// the `mcap` CLI and the `mcap` libraries read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SceneCompression {
    /// LZ4 frames, at LZ4's fast level: the default, at frame cost. On crack-a's 151 frames of
    /// the geometry view (267 MB of messages), 1.9 times smaller and about twice as fast to write
    /// as zstd (`zstd -b1` and `lz4 -b1` on them: 290–410 against 740–780 MB/s); the replayed
    /// pipeline, whose pace the scene's compression set, from 1.46–1.63 s to 1.17–1.31 s.
    #[default]
    Lz4,
    /// zstd at level 1 (its fastest positive level), as the recording's positions: 2.8 times
    /// smaller, for files to keep.
    Zstd,
}

impl SceneCompression {
    /// The codec and the level given to it.
    pub fn codec(self) -> (mcap::Compression, u32) {
        match self {
            Self::Lz4 => (mcap::Compression::Lz4, LZ4_LEVEL),
            Self::Zstd => (mcap::Compression::Zstd, ZSTD_LEVEL),
        }
    }
}

/// zstd level of the chunks with [`SceneCompression::Zstd`]: 1, as the recording's. Against level
/// 3, on crack-a live (150 frames of the geometry view, 8 runs): the node's CPU 3.9–4.4 s instead
/// of 5.6–6.1 s, for 85 MB of scene instead of 77 (the bench: 295 KB a frame instead of 195 for
/// the block split in two, 4.9 MB instead of 5.3 fully split).
pub const ZSTD_LEVEL: u32 = 1;
/// LZ4 level of the chunks with [`SceneCompression::Lz4`]: 1, LZ4's fast (not high-compression)
/// mode.
pub const LZ4_LEVEL: u32 = 1;
/// Uncompressed chunk size target, bytes.
pub const CHUNK_SIZE: u64 = 4 << 20;

/// JSON schema of the `/fracture/frame` messages (`steps_per_s` and `realtime_factor` only live).
pub const FRAME_SCHEMA: &str = r#"{"type":"object","title":"fracture.Frame","properties":{"step":{"type":"integer"},"sim_time":{"type":"number"},"split_events":{"type":"integer"},"faces":{"type":"integer"},"fragments":{"type":"integer"},"triangles":{"type":"integer"},"view":{"type":"string"},"mesh_digest":{"type":"string"},"steps_per_s":{"type":"number"},"realtime_factor":{"type":"number"}},"required":["step","sim_time","split_events","faces","fragments","triangles","view","mesh_digest"]}"#;
/// Name of the frame-statistics schema.
pub const FRAME_SCHEMA_NAME: &str = "fracture.Frame";

/// An MCAP error, or a protobuf encoding error.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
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
) -> Result<Vec<u8>, SceneError> {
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
    serde_json::to_vec(&stats).map_err(|e| SceneError::Encode(e.to_string()))
}

/// The `foxglove.SceneUpdate` schema (from the `foxglove` crate).
pub fn scene_schema() -> Result<foxglove::Schema, SceneError> {
    fg::SceneUpdate::get_schema()
        .ok_or_else(|| SceneError::Encode("foxglove.SceneUpdate has no schema".into()))
}
