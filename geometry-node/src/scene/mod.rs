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
//! Log time = publish time = simulated time in nanoseconds. Chunks are compressed with LZ4 (the
//! default) or zstd ([`SceneCompression`]) at a pinned level, single-threaded, with a pinned chunk
//! size, and the writer identifies itself with a pinned
//! library string: identical runs give identical bytes.
//!
//! Modules: [`channels`] (topics, schemas, the frame message, [`SceneError`]), [`encoder`]
//! ([`SceneEncoder`]), [`recorder`] ([`SceneRecorder`]).

pub mod channels;
pub mod encoder;
pub mod recorder;
#[cfg(test)]
mod tests;

pub use channels::{
    CHUNK_SIZE, FRAME_SCHEMA, FRAME_SCHEMA_NAME, FRAME_TOPIC, FrameInfo, LZ4_LEVEL, Pace,
    SCENE_METADATA, SCENE_TOPIC, SceneCompression, SceneError, ZSTD_LEVEL, frame_message,
    scene_schema, sim_time_ns,
};
pub use encoder::SceneEncoder;
pub use recorder::SceneRecorder;
