//! The recording format: one MCAP file that `launch record` writes and `launch replay` / `launch info`
//! read.
//!
//! # Channels
//!
//! | topic | schema name | one message per | log time |
//! |---|---|---|---|
//! | [`TOPIC_MODEL`] | `fracture.Model` | the model (exactly one, first) | 0 |
//! | [`TOPIC_SPLITS`] | `fracture.SplitBatch` | split batch (every one, lossless, the end-of-run batch too) | its step |
//! | [`TOPIC_EVOLUTION`] | `fracture.Evolution` | frame step (every step with `--every-step`) | its step |
//! | [`TOPIC_UNIONS`] | `fracture.Unions` | only in a *resumed* recording: one, second, the union of every mass where it starts | its step |
//!
//! A recording made by a recorder that joined the run late (it was restarted) is *resumed*: it
//! cannot hold the split events it never received, so after the model it holds the physics'
//! `unions` snapshot of its first frame step, and its split events go on from that snapshot's
//! count. The manifest's `first_step` says where it starts (0 for a whole run).
//!
//! The model, split and unions channels are encoded [`MESSAGE_ENCODING`] (`fracture-raw-v1`): the
//! little-endian bytes of the stream's `#[repr(C)]` header ([`common::payload`]) immediately followed
//! by the little-endian bytes of its payload slice, exactly as the sample sits in shared memory (none
//! of these types has padding, so "field by field, little-endian" and "the raw bytes" are the same
//! thing). The header tells the element count; a reader checks `len = size_of(header) + count ·
//! size_of(element)`. The evolution channel is encoded [`EVOLUTION_ENCODING`]
//! (`fracture-evolution-v2`): the same header, then either every mass's position, as sent, or, where
//! every mass is bit for bit at its union's position (as the physics publishes: it keeps one state
//! per union), one position per union in ascending union id, which a reader expands with the union
//! membership that the model and the split events before the sample give (`membership`). On the
//! paper's block that is 55,000–66,000 positions instead of 392,000: crack-a's 151 frames hold
//! 111 MB of positions instead of 710 MB, so the recorder compresses, and a replay decompresses,
//! a sixth of it. Readers expand every sample to one position per mass ([`Recording::samples`]);
//! recordings of format `fracture-recording-v1`, whose samples are all per mass, are still read.
//! Schemas use the encoding [`SCHEMA_ENCODING`]: their data is a plain-text description of the two
//! layouts (see [`schema_text`]), so a person or another tool can decode the file without this crate.
//!
//! Log time = publish time = simulated time in nanoseconds (`step · time_step`). The MCAP `sequence`
//! of a message is its index on its channel. Messages are in file order `(step, split batches before
//! the evolution sample of the same step)`; the end-of-run split batch, sent by the producer after
//! its last evolution sample, is the file's last message.
//!
//! Other channels (*foreign* ones) may follow: [`add_scene`] copies the geometry node's Foxglove
//! scene (`/fracture/scene`, `foxglove.SceneUpdate`, and `/fracture/frame`) into a finished
//! recording, after the recording's own messages. Readers list and count them, and replay ignores
//! them.
//!
//! # Manifest
//!
//! One MCAP metadata record named [`MANIFEST`] holds the run's manifest ([`Manifest`]): scenario
//! text, path and digests, seed, contract and crate versions, the launch file text and path, the
//! model's figures, and how complete the recording is. It is written when the recording is
//! finished, so its counts are final.
//!
//! # Bytes on disk
//!
//! zstd chunks at level [`ZSTD_LEVEL`] in the writing thread (no zstd workers), [`CHUNK_SIZE`]
//! bytes per chunk, every index, CRC and summary record, a pinned library string: the same messages
//! give the same bytes. The file is written under a temporary name and renamed only once finished,
//! so a recording that failed or was killed never looks valid. [`Recording::open`] verifies a file
//! completely (magic, data and summary CRCs, chunk CRCs, every message's layout, contract version,
//! order, sequence numbers, and that every split event fits the union membership) before anyone
//! uses it. It streams the file (a chunk at a time, plus the summary section) up to the end of the
//! last chunk holding a message of its own channels: the scene's chunks joined after them are
//! covered by the data CRC and never decompressed, since nothing replays them (crack-a's
//! `launch info`: 1.36 → 0.42 s, with the 13 frames of the topology view's scene). So `launch info`
//! and [`add_scene`] need the same memory whatever the recording's length (`tests/memory.rs`: about
//! 10 MB for a 30 × 30 × 10 box, 80 MB for the 70 × 70 × 10 block). A replay keeps the decoded samples
//! in memory, as stored, when they fit [`PRELOAD_BUDGET`].
//!
//! The recorder itself does not write the scene: the geometry node writes it to its own MCAP
//! (`geometry-node --mcap`, ids from [`common::SCENE_MCAP_ID_BASE`]), the launcher joins it to the
//! recording when the run ends well ([`add_scene`], record by record: [`splice`]), and a
//! replay regenerates it bit for bit.
//!
//! # Modules
//!
//! - `channel`: the topics, [`Kind`], the schema text and the log time of a step;
//! - `codec`: the wire form of the contract types ([`Wire`], [`encode`], [`decode`]);
//! - `membership`: the union of every mass as the messages go, and the per-union form of an
//!   evolution sample;
//! - `manifest`: the run manifest ([`Manifest`]) as MCAP metadata;
//! - `error`: [`RecordingError`];
//! - `temporary`: a file written under a temporary name and renamed into place;
//! - `writer`: [`RecordingWriter`];
//! - `sections`: a finished MCAP file's sections, read and CRC-checked without decoding;
//! - `head`: what the bytes say before any chunk is decoded, and [`Checked`];
//! - `message`: one message as it streams from the file ([`RawItem`], [`Item`], [`Sample`]);
//! - `checks`: the full verification of the messages, one step per channel;
//! - `reader`: [`Recording`], opened, verified and read back;
//! - `splice` and `scene`: [`add_scene`], the scene joined to a finished recording.

mod channel;
mod checks;
mod codec;
mod error;
mod head;
mod manifest;
mod membership;
mod message;
mod reader;
mod scene;
mod sections;
mod splice;
mod temporary;
mod writer;

pub use channel::{
    EVOLUTION_ENCODING, KINDS, Kind, MESSAGE_ENCODING, SCHEMA_ENCODING, TOPIC_EVOLUTION,
    TOPIC_MODEL, TOPIC_SPLITS, TOPIC_UNIONS, log_time, schema_text,
};
pub use codec::{Decoded, Wire, decode, encode};
pub use error::RecordingError;
pub use head::Checked;
pub use manifest::{FORMAT, MANIFEST, Manifest, hex};
pub(crate) use membership::Membership;
pub use message::{Item, RawItem, Sample};
pub use reader::{ChannelInfo, PRELOAD_BUDGET, Recording};
pub use scene::add_scene;
pub use writer::{CHUNK_SIZE, LIBRARY, RecordingWriter, ZSTD_LEVEL};

#[cfg(test)]
mod tests;
