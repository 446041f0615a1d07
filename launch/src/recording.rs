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
//! Every message is encoded [`MESSAGE_ENCODING`] (`fracture-raw-v1`): the little-endian bytes of the
//! stream's `#[repr(C)]` header ([`common::payload`]) immediately followed by the little-endian bytes
//! of its payload slice, exactly as the sample sits in shared memory (none of these types has
//! padding, so "field by field, little-endian" and "the raw bytes" are the same thing). The header
//! tells the element count; a reader checks `len = size_of(header) + count · size_of(element)`.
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
//! uses it. It streams the file (a chunk at a time, plus the summary section), so `launch info`
//! and [`add_scene`] need the same memory whatever the recording's length (`tests/memory.rs`: about
//! 10 MB for a 30 × 30 × 10 box, 80 MB for the 70 × 70 × 10 block). A replay keeps the decoded samples
//! in memory when they fit [`PRELOAD_BUDGET`], so it publishes each with a single copy.
//!
//! The recorder itself does not write the scene: the geometry node writes it to its own MCAP
//! (`geometry-node --mcap`, ids from [`common::SCENE_MCAP_ID_BASE`]), the launcher joins it to the
//! recording when the run ends well ([`add_scene`], record by record: [`crate::splice`]), and a
//! replay regenerates it bit for bit.

use common::payload::{
    CONTRACT_VERSION, EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, ModelHeader, ModelMass,
    Position, SplitBatchHeader, SplitEvent, UnionsHeader,
};
use common::{EntityId, MassId, UnionId};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "fracture-raw-v1";
/// Schema encoding: the schema data is a text description of the header and element layouts.
pub const SCHEMA_ENCODING: &str = "fracture-layout-v1";
/// The model channel.
pub const TOPIC_MODEL: &str = "/fracture/model";
/// The split-events channel.
pub const TOPIC_SPLITS: &str = "/fracture/splits";
/// The evolution-functions channel.
pub const TOPIC_EVOLUTION: &str = "/fracture/evolution";
/// The union-membership snapshot a resumed recording starts from.
pub const TOPIC_UNIONS: &str = "/fracture/unions";
/// Name of the manifest metadata record.
pub const MANIFEST: &str = "fracture-run-manifest";
/// `format` value of the manifest.
pub const FORMAT: &str = "fracture-recording-v1";
/// zstd level of the chunks (pinned: the bytes must not depend on the crate's default).
pub const ZSTD_LEVEL: u32 = 1;
/// Target uncompressed chunk size, bytes.
pub const CHUNK_SIZE: u64 = 4 << 20;
/// The MCAP library string (pinned, no build details).
pub const LIBRARY: &str = concat!("fracture-launch ", env!("CARGO_PKG_VERSION"));

/// A `#[repr(C)]` contract type with its little-endian wire form.
pub trait Wire: Sized + Copy {
    /// Bytes of one value (its `size_of`).
    const SIZE: usize;
    /// Appends the value's bytes.
    fn put(&self, out: &mut Vec<u8>);
    /// Reads a value from the first [`Wire::SIZE`] bytes of `b` (`b` must be at least that long).
    fn get(b: &[u8]) -> Self;
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[o..o + 4]);
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_bits(u32_at(b, o))
}

fn f64_at(b: &[u8], o: usize) -> f64 {
    f64::from_bits(u64_at(b, o))
}

impl Wire for ModelHeader {
    const SIZE: usize = 80;
    fn put(&self, out: &mut Vec<u8>) {
        for v in [
            self.contract_version,
            self.mass_count,
            self.entity_count,
            self.union_count,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.time_step.to_le_bytes());
        out.extend_from_slice(&self.steps_per_frame.to_le_bytes());
        out.extend_from_slice(&self.edge_length.to_le_bytes());
        out.extend_from_slice(&self.seed.to_le_bytes());
        out.extend_from_slice(&self.scenario_digest);
        out.extend_from_slice(&self.flags.to_le_bytes());
        out.extend_from_slice(&self.reserved.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        let mut scenario_digest = [0u8; 32];
        scenario_digest.copy_from_slice(&b[40..72]);
        Self {
            contract_version: u32_at(b, 0),
            mass_count: u32_at(b, 4),
            entity_count: u32_at(b, 8),
            union_count: u32_at(b, 12),
            time_step: f64_at(b, 16),
            steps_per_frame: u32_at(b, 24),
            edge_length: f32_at(b, 28),
            seed: u64_at(b, 32),
            scenario_digest,
            flags: u32_at(b, 72),
            reserved: u32_at(b, 76),
        }
    }
}

impl Wire for ModelMass {
    const SIZE: usize = 24;
    fn put(&self, out: &mut Vec<u8>) {
        self.rest.put(out);
        out.extend_from_slice(&self.entity.0.to_le_bytes());
        out.extend_from_slice(&self.corner.to_le_bytes());
        out.extend_from_slice(&self.initial_union.0.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        Self {
            rest: Position::get(b),
            entity: EntityId(u32_at(b, 12)),
            corner: u32_at(b, 16),
            initial_union: UnionId(u32_at(b, 20)),
        }
    }
}

impl Wire for Position {
    const SIZE: usize = 12;
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.x.to_le_bytes());
        out.extend_from_slice(&self.y.to_le_bytes());
        out.extend_from_slice(&self.z.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        Self::new(f32_at(b, 0), f32_at(b, 4), f32_at(b, 8))
    }
}

impl Wire for EvolutionHeader {
    const SIZE: usize = 40;
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.contract_version.to_le_bytes());
        out.extend_from_slice(&self.mass_count.to_le_bytes());
        out.extend_from_slice(&self.step.to_le_bytes());
        out.extend_from_slice(&self.sim_time.to_le_bytes());
        out.extend_from_slice(&self.split_events.to_le_bytes());
        out.extend_from_slice(&self.flags.to_le_bytes());
        out.extend_from_slice(&self.reserved.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        Self {
            contract_version: u32_at(b, 0),
            mass_count: u32_at(b, 4),
            step: u64_at(b, 8),
            sim_time: f64_at(b, 16),
            split_events: u64_at(b, 24),
            flags: u32_at(b, 32),
            reserved: u32_at(b, 36),
        }
    }
}

impl Wire for SplitBatchHeader {
    const SIZE: usize = 32;
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.contract_version.to_le_bytes());
        out.extend_from_slice(&self.event_count.to_le_bytes());
        out.extend_from_slice(&self.first_sequence.to_le_bytes());
        out.extend_from_slice(&self.step.to_le_bytes());
        out.extend_from_slice(&self.flags.to_le_bytes());
        out.extend_from_slice(&self.reserved.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        Self {
            contract_version: u32_at(b, 0),
            event_count: u32_at(b, 4),
            first_sequence: u64_at(b, 8),
            step: u64_at(b, 16),
            flags: u32_at(b, 24),
            reserved: u32_at(b, 28),
        }
    }
}

impl Wire for UnionsHeader {
    const SIZE: usize = 32;
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.contract_version.to_le_bytes());
        out.extend_from_slice(&self.mass_count.to_le_bytes());
        out.extend_from_slice(&self.step.to_le_bytes());
        out.extend_from_slice(&self.split_events.to_le_bytes());
        out.extend_from_slice(&self.flags.to_le_bytes());
        out.extend_from_slice(&self.reserved.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        Self {
            contract_version: u32_at(b, 0),
            mass_count: u32_at(b, 4),
            step: u64_at(b, 8),
            split_events: u64_at(b, 16),
            flags: u32_at(b, 24),
            reserved: u32_at(b, 28),
        }
    }
}

impl Wire for UnionId {
    const SIZE: usize = 4;
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.0.to_le_bytes());
    }
    fn get(b: &[u8]) -> Self {
        UnionId(u32_at(b, 0))
    }
}

impl Wire for SplitEvent {
    const SIZE: usize = 64;
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.sequence.to_le_bytes());
        out.extend_from_slice(&self.step.to_le_bytes());
        out.extend_from_slice(&self.union.0.to_le_bytes());
        out.extend_from_slice(&self.mass_count.to_le_bytes());
        for m in &self.masses {
            out.extend_from_slice(&m.0.to_le_bytes());
        }
        out.extend_from_slice(&self.parts);
    }
    fn get(b: &[u8]) -> Self {
        let mut masses = [MassId(0); 8];
        for (i, m) in masses.iter_mut().enumerate() {
            *m = MassId(u32_at(b, 24 + 4 * i));
        }
        let mut parts = [0u8; 8];
        parts.copy_from_slice(&b[56..64]);
        Self {
            sequence: u64_at(b, 0),
            step: u64_at(b, 8),
            union: UnionId(u32_at(b, 16)),
            mass_count: u32_at(b, 20),
            masses,
            parts,
        }
    }
}

/// Appends `header` then `payload` in the wire form.
pub fn encode<H: Wire, P: Wire>(header: &H, payload: &[P], out: &mut Vec<u8>) {
    out.reserve(H::SIZE + payload.len() * P::SIZE);
    header.put(out);
    for p in payload {
        p.put(out);
    }
}

/// A decoded message: its header and the bytes of its payload elements.
#[derive(Debug, Clone, Copy)]
pub struct Decoded<'a, H, P> {
    /// The header.
    pub header: H,
    payload: &'a [u8],
    _p: core::marker::PhantomData<P>,
}

impl<H: Wire, P: Wire> Decoded<'_, H, P> {
    /// Number of payload elements.
    pub fn len(&self) -> usize {
        self.payload.len() / P::SIZE
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.payload.is_empty()
    }

    /// Element `i` (`i < len()`).
    #[inline]
    pub fn get(&self, i: usize) -> P {
        P::get(&self.payload[i * P::SIZE..])
    }

    /// Every element.
    pub fn to_vec(&self) -> Vec<P> {
        // Whole elements, in fixed-size pieces: no bounds check per element (a replay decodes
        // 710 MB of positions this way for crack-a).
        self.payload.chunks_exact(P::SIZE).map(P::get).collect()
    }
}

/// Splits a message into header and payload; checks that the payload is whole elements.
pub fn decode<H: Wire, P: Wire>(data: &[u8]) -> Result<Decoded<'_, H, P>, String> {
    if data.len() < H::SIZE {
        return Err(format!(
            "{} bytes, shorter than its {}-byte header",
            data.len(),
            H::SIZE
        ));
    }
    let payload = &data[H::SIZE..];
    if !payload.len().is_multiple_of(P::SIZE) {
        return Err(format!(
            "payload of {} bytes is not a whole number of {}-byte elements",
            payload.len(),
            P::SIZE
        ));
    }
    Ok(Decoded {
        header: H::get(data),
        payload,
        _p: core::marker::PhantomData,
    })
}

/// A recording's channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    /// [`TOPIC_MODEL`].
    Model,
    /// [`TOPIC_SPLITS`].
    Splits,
    /// [`TOPIC_EVOLUTION`].
    Evolution,
    /// [`TOPIC_UNIONS`] (resumed recordings only).
    Unions,
}

/// Channels of a recording ([`Kind`] order).
pub const KINDS: usize = 4;

impl Kind {
    /// All channels, in the order they are declared in a file ([`Kind::Unions`] only when used).
    pub const ALL: [Kind; KINDS] = [Kind::Model, Kind::Splits, Kind::Evolution, Kind::Unions];

    /// The MCAP topic.
    pub const fn topic(self) -> &'static str {
        match self {
            Kind::Model => TOPIC_MODEL,
            Kind::Splits => TOPIC_SPLITS,
            Kind::Evolution => TOPIC_EVOLUTION,
            Kind::Unions => TOPIC_UNIONS,
        }
    }

    /// The schema name.
    pub const fn schema_name(self) -> &'static str {
        match self {
            Kind::Model => "fracture.Model",
            Kind::Splits => "fracture.SplitBatch",
            Kind::Evolution => "fracture.Evolution",
            Kind::Unions => "fracture.Unions",
        }
    }

    /// The channel of a topic.
    pub fn from_topic(topic: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.topic() == topic)
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// The schema data of a channel: the layouts, in words.
pub fn schema_text(kind: Kind) -> String {
    let (header, element) = match kind {
        Kind::Model => (
            "fracture::ModelHeader, 80 bytes: contract_version u32, mass_count u32, entity_count u32, \
             union_count u32, time_step f64 (s), steps_per_frame u32, edge_length f32 (m), seed u64, \
             scenario_digest [u8; 32] (BLAKE3), flags u32, reserved u32",
            "mass_count × fracture::ModelMass, 24 bytes: rest x, y, z f32 (m), entity u32, corner u32 \
             (x + 2y + 4z), initial_union u32 (smallest mass id of the union)",
        ),
        Kind::Splits => (
            "fracture::SplitBatchHeader, 32 bytes: contract_version u32, event_count u32, \
             first_sequence u64, step u64, flags u32 (1 = end of run), reserved u32",
            "event_count × fracture::SplitEvent, 64 bytes: sequence u64, step u64, union u32, \
             mass_count u32, masses [u32; 8] (ascending), parts [u8; 8] (part of each mass; a part's \
             new union is its smallest mass)",
        ),
        Kind::Evolution => (
            "fracture::EvolutionHeader, 40 bytes: contract_version u32, mass_count u32, step u64, \
             sim_time f64 (s), split_events u64 (events dated <= step), flags u32 (1 = end of run, \
             2 = frame), reserved u32",
            "mass_count × fracture::Position, 12 bytes: x, y, z f32 (m), indexed by mass id",
        ),
        Kind::Unions => (
            "fracture::UnionsHeader, 32 bytes: contract_version u32, mass_count u32, step u64, \
             split_events u64 (events the snapshot reflects), flags u32, reserved u32",
            "mass_count × u32: the union of each mass (its smallest mass id), indexed by mass id",
        ),
    };
    format!(
        "{}: message encoding {MESSAGE_ENCODING}: the header's bytes then the payload's, \
         little-endian, no padding (contract version {CONTRACT_VERSION}).\nheader: {header}\n\
         payload: {element}\n",
        kind.schema_name()
    )
}

/// Simulated time in nanoseconds (the MCAP log time) of a step.
pub fn log_time(step: u64, time_step: f64) -> u64 {
    let ns = (step as f64 * time_step * 1e9).round();
    if ns.is_finite() && ns >= 0.0 {
        ns as u64
    } else {
        0
    }
}

/// The run manifest stored in the recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Manifest {
    /// The run id of the recorded run.
    pub run_id: String,
    /// The scenario file as given to the recorder.
    pub scenario_path: String,
    /// The scenario file's text (empty if the recorder was not told the file).
    pub scenario_text: String,
    /// The model header's scenario digest (hex).
    pub scenario_digest: String,
    /// The scenario's seed (from the model header).
    pub seed: u64,
    /// The launch file as given to the recorder.
    pub launch_file_path: String,
    /// The launch file's text (empty if none).
    pub launch_file_text: String,
    /// Version of the `launch` crate that recorded.
    pub recorder_version: String,
    /// Stream contract version.
    pub contract_version: u32,
    /// Physics step, seconds.
    pub time_step: f64,
    /// Frame period, steps.
    pub steps_per_frame: u32,
    /// Masses of the model.
    pub mass_count: u32,
    /// Entities of the model.
    pub entity_count: u32,
    /// Evolution functions recorded at every step the recorder saw (else frame steps only).
    pub every_step: bool,
    /// The producer's end-of-run sample was recorded.
    pub complete: bool,
    /// Frame steps recorded.
    pub frames: u64,
    /// Split events recorded.
    pub split_events: u64,
    /// Step of the last evolution sample recorded.
    pub last_step: u64,
    /// Frame steps the recorder did not see (it was not waited for).
    pub frames_missed: u64,
    /// The first frame step recorded: 0, or later when the recorder joined the run late (a
    /// resumed recording, or one whose split events all came from the splits stream's history).
    pub first_step: u64,
}

impl Manifest {
    /// The manifest as MCAP metadata.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_owned(), v);
        };
        put("format", FORMAT.to_owned());
        put("run_id", self.run_id.clone());
        put("scenario_path", self.scenario_path.clone());
        put("scenario_text", self.scenario_text.clone());
        put("scenario_digest", self.scenario_digest.clone());
        put("seed", self.seed.to_string());
        put("launch_file_path", self.launch_file_path.clone());
        put("launch_file_text", self.launch_file_text.clone());
        put("recorder_version", self.recorder_version.clone());
        put("iceoryx2_version", "0.10.0".to_owned());
        put("contract_version", self.contract_version.to_string());
        put("time_step", format!("{:e}", self.time_step));
        put("steps_per_frame", self.steps_per_frame.to_string());
        put("mass_count", self.mass_count.to_string());
        put("entity_count", self.entity_count.to_string());
        put("every_step", self.every_step.to_string());
        put("complete", self.complete.to_string());
        put("frames", self.frames.to_string());
        put("split_events", self.split_events.to_string());
        put("last_step", self.last_step.to_string());
        put("frames_missed", self.frames_missed.to_string());
        // Only in resumed recordings: a whole one's manifest (and bytes) stay as they were.
        if self.first_step > 0 {
            put("first_step", self.first_step.to_string());
        }
        m
    }

    /// Reads a manifest back; names the first missing or malformed key.
    pub fn from_map(m: &BTreeMap<String, String>) -> Result<Self, String> {
        let get = |k: &str| {
            m.get(k)
                .cloned()
                .ok_or_else(|| format!("the manifest has no `{k}`"))
        };
        fn parse<T: std::str::FromStr>(k: &str, v: String) -> Result<T, String> {
            v.parse()
                .map_err(|_| format!("manifest `{k}` = {v:?} is not a valid value"))
        }
        let format = get("format")?;
        if format != FORMAT {
            return Err(format!(
                "manifest format {format:?}: expected {FORMAT:?} (a recording written by another tool?)"
            ));
        }
        Ok(Self {
            run_id: get("run_id")?,
            scenario_path: get("scenario_path")?,
            scenario_text: get("scenario_text")?,
            scenario_digest: get("scenario_digest")?,
            seed: parse("seed", get("seed")?)?,
            launch_file_path: get("launch_file_path")?,
            launch_file_text: get("launch_file_text")?,
            recorder_version: get("recorder_version")?,
            contract_version: parse("contract_version", get("contract_version")?)?,
            time_step: parse("time_step", get("time_step")?)?,
            steps_per_frame: parse("steps_per_frame", get("steps_per_frame")?)?,
            mass_count: parse("mass_count", get("mass_count")?)?,
            entity_count: parse("entity_count", get("entity_count")?)?,
            every_step: parse("every_step", get("every_step")?)?,
            complete: parse("complete", get("complete")?)?,
            frames: parse("frames", get("frames")?)?,
            split_events: parse("split_events", get("split_events")?)?,
            last_step: parse("last_step", get("last_step")?)?,
            frames_missed: parse("frames_missed", get("frames_missed")?)?,
            // Absent from recordings made before resumed ones existed: they start at 0.
            first_step: m
                .get("first_step")
                .map_or(Ok(0), |v| parse("first_step", v.clone()))?,
        })
    }
}

/// Hex of a byte string.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Why a recording cannot be written or used. The message names the file.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {problem}")]
pub struct RecordingError {
    /// The file.
    pub path: String,
    /// What is wrong, and what was expected.
    pub problem: String,
}

impl RecordingError {
    pub(crate) fn new(path: &Path, problem: impl Into<String>) -> Self {
        Self {
            path: path.display().to_string(),
            problem: problem.into(),
        }
    }
}

/// Writes a recording under a temporary name; [`RecordingWriter::finish`] renames it into place.
/// Dropped unfinished, it removes the temporary file.
pub struct RecordingWriter {
    path: PathBuf,
    tmp: Temporary,
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    /// Channel ids ([`Kind::Unions`]: 0 until the first snapshot declares it).
    channels: [u16; KINDS],
    counts: [u64; KINDS],
    bytes: [u64; KINDS],
    buf: Vec<u8>,
}

impl core::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("counts", &self.counts)
            .finish()
    }
}

impl RecordingWriter {
    /// Starts a recording that will be `path` once finished.
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let tmp = Temporary::beside(path, "partial")?;
        let file = std::fs::File::create(tmp.path()).map_err(|e| {
            RecordingError::new(path, format!("cannot create {}: {e}", tmp.path().display()))
        })?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE))
            .library(LIBRARY)
            .profile("");
        let mut this = Self {
            path: path.to_path_buf(),
            tmp,
            writer: None,
            channels: [0; KINDS],
            counts: [0; KINDS],
            bytes: [0; KINDS],
            buf: Vec::new(),
        };
        let mut writer = options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| this.err("cannot start the MCAP file", e))?;
        for kind in [Kind::Model, Kind::Splits, Kind::Evolution] {
            let schema = writer
                .add_schema(
                    kind.schema_name(),
                    SCHEMA_ENCODING,
                    schema_text(kind).as_bytes(),
                )
                .map_err(|e| this.err("cannot add a schema", e))?;
            let channel = writer
                .add_channel(schema, kind.topic(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(|e| this.err("cannot add a channel", e))?;
            this.channels[kind.index()] = channel;
        }
        this.writer = Some(writer);
        Ok(this)
    }

    fn err(&self, what: &str, e: impl core::fmt::Display) -> RecordingError {
        RecordingError::new(&self.path, format!("{what}: {e}"))
    }

    fn write(&mut self, kind: Kind, log_time: u64) -> Result<(), RecordingError> {
        let i = kind.index();
        if kind == Kind::Unions && self.counts[i] == 0 {
            self.declare_unions()?;
        }
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[i],
            sequence: self.counts[i] as u32,
            log_time,
            publish_time: log_time,
        };
        let Some(writer) = self.writer.as_mut() else {
            return Err(RecordingError::new(&self.path, "already finished"));
        };
        writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| RecordingError::new(&self.path, format!("cannot write a message: {e}")))?;
        self.counts[i] += 1;
        self.bytes[i] += self.buf.len() as u64;
        Ok(())
    }

    /// Records the model message.
    pub fn model(
        &mut self,
        header: &ModelHeader,
        masses: impl ExactSizeIterator<Item = ModelMass>,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        header.put(&mut self.buf);
        for m in masses {
            m.put(&mut self.buf);
        }
        self.write(Kind::Model, 0)
    }

    /// Records the union-membership snapshot a resumed recording starts from (right after the
    /// model; declares its channel).
    pub fn unions(
        &mut self,
        header: &UnionsHeader,
        unions: &[UnionId],
        time_step: f64,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        encode(header, unions, &mut self.buf);
        self.write(Kind::Unions, log_time(header.step, time_step))
    }

    /// Declares the [`Kind::Unions`] channel, which only resumed recordings have.
    fn declare_unions(&mut self) -> Result<(), RecordingError> {
        let kind = Kind::Unions;
        let Some(writer) = self.writer.as_mut() else {
            return Err(RecordingError::new(&self.path, "already finished"));
        };
        let schema = writer
            .add_schema(
                kind.schema_name(),
                SCHEMA_ENCODING,
                schema_text(kind).as_bytes(),
            )
            .map_err(|e| RecordingError::new(&self.path, format!("cannot add a schema: {e}")))?;
        self.channels[kind.index()] = writer
            .add_channel(schema, kind.topic(), MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(|e| RecordingError::new(&self.path, format!("cannot add a channel: {e}")))?;
        Ok(())
    }

    /// Records a split batch.
    pub fn splits(
        &mut self,
        header: &SplitBatchHeader,
        events: &[SplitEvent],
        time_step: f64,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        encode(header, events, &mut self.buf);
        self.write(Kind::Splits, log_time(header.step, time_step))
    }

    /// Records an evolution sample.
    pub fn evolution(
        &mut self,
        header: &EvolutionHeader,
        positions: &[Position],
        time_step: f64,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        encode(header, positions, &mut self.buf);
        self.write(Kind::Evolution, log_time(header.step, time_step))
    }

    /// Writes one recorded message again, unchanged.
    fn raw(&mut self, kind: Kind, log_time: u64, data: &[u8]) -> Result<(), RecordingError> {
        self.buf.clear();
        self.buf.extend_from_slice(data);
        self.write(kind, log_time)
    }

    /// Copies every channel and message of another MCAP file (the geometry's scene) into this
    /// recording, unchanged. Returns the number of messages copied.
    fn append_foreign(&mut self, source: &Path) -> Result<u64, RecordingError> {
        let bad = |what: String| RecordingError::new(source, what);
        let file = std::fs::File::open(source).map_err(|e| bad(format!("cannot read: {e}")))?;
        let Some(writer) = self.writer.as_mut() else {
            return Err(RecordingError::new(&self.path, "already finished"));
        };
        // Streamed: a chunk at a time, whatever the scene's length.
        let stream = mcap_messages(std::io::BufReader::with_capacity(1 << 20, file));
        let mut ids: BTreeMap<u16, u16> = BTreeMap::new();
        let mut copied = 0u64;
        for m in stream {
            let m = m.map_err(|e| bad(format!("corrupt: {e}")))?;
            if Kind::from_topic(&m.channel.topic).is_some() {
                return Err(bad(format!(
                    "channel {} would shadow the recording's own",
                    m.channel.topic
                )));
            }
            let channel_id = match ids.get(&m.channel.id) {
                Some(&id) => id,
                None => {
                    let schema = match &m.channel.schema {
                        Some(sc) => writer
                            .add_schema(&sc.name, &sc.encoding, &sc.data)
                            .map_err(|e| bad(format!("cannot copy a schema: {e}")))?,
                        None => 0,
                    };
                    let id = writer
                        .add_channel(
                            schema,
                            &m.channel.topic,
                            &m.channel.message_encoding,
                            &m.channel.metadata,
                        )
                        .map_err(|e| bad(format!("cannot copy a channel: {e}")))?;
                    ids.insert(m.channel.id, id);
                    id
                }
            };
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            };
            writer
                .write_to_known_channel(&header, &m.data)
                .map_err(|e| bad(format!("cannot copy a message: {e}")))?;
            copied += 1;
        }
        Ok(copied)
    }

    /// Messages written per channel.
    pub fn counts(&self) -> [u64; KINDS] {
        self.counts
    }

    /// Message bytes written per channel (uncompressed).
    pub fn message_bytes(&self) -> [u64; KINDS] {
        self.bytes
    }

    /// Writes the manifest and the summary, syncs, and renames the file into place. Returns the
    /// file's size.
    pub fn finish(mut self, manifest: &Manifest) -> Result<u64, RecordingError> {
        let Some(mut writer) = self.writer.take() else {
            return Err(RecordingError::new(&self.path, "already finished"));
        };
        writer
            .write_metadata(&mcap::records::Metadata {
                name: MANIFEST.to_owned(),
                metadata: manifest.to_map(),
            })
            .map_err(|e| self.err("cannot write the manifest", e))?;
        writer
            .finish()
            .map_err(|e| self.err("cannot finish the MCAP file", e))?;
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| self.err("cannot flush", e.error()))?;
        file.sync_all().map_err(|e| self.err("cannot sync", e))?;
        let size = file
            .metadata()
            .map_err(|e| self.err("cannot stat", e))?
            .len();
        drop(file);
        self.tmp.place(&self.path)?;
        Ok(size)
    }
}

impl Drop for RecordingWriter {
    fn drop(&mut self) {
        // Unfinished: never leave a file that could pass for a recording (the temporary file
        // goes once the writer has closed it).
        drop(self.writer.take());
    }
}

/// A file being written beside its final path under a temporary name, `.{name}.{pid}.{what}`,
/// and removed when dropped unless [`Temporary::place`] renamed it into place.
#[derive(Debug)]
pub(crate) struct Temporary {
    path: PathBuf,
    placed: bool,
}

impl Temporary {
    /// The temporary name for `path` (its folder created if need be).
    pub(crate) fn beside(path: &Path, what: &str) -> Result<Self, RecordingError> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|e| {
            RecordingError::new(path, format!("cannot create {}: {e}", dir.display()))
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run.mcap".to_owned());
        Ok(Self {
            path: dir.join(format!(".{name}.{}.{what}", std::process::id())),
            placed: false,
        })
    }

    /// The temporary file's path.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the (finished) file to `to`.
    pub(crate) fn place(&mut self, to: &Path) -> Result<(), RecordingError> {
        std::fs::rename(&self.path, to).map_err(|e| {
            RecordingError::new(
                to,
                format!("cannot rename {} into place: {e}", self.path.display()),
            )
        })?;
        self.placed = true;
        Ok(())
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        if !self.placed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// One channel of an opened recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Messages.
    pub messages: u64,
    /// Message bytes (uncompressed).
    pub bytes: u64,
}

/// A verified recording, in memory.
#[derive(Debug)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes.
    size: u64,
    /// The manifest.
    pub manifest: Manifest,
    /// The model header.
    pub model: ModelHeader,
    /// Channels, in [`Kind::ALL`] order.
    pub channels: Vec<ChannelInfo>,
    /// Chunks in the file.
    pub chunks: u64,
    /// Chunk compression (e.g. `zstd`).
    pub compression: String,
    /// Log time of the first and last message, ns.
    pub time_range: (u64, u64),
    /// Step of the first and last evolution sample.
    pub step_range: (u64, u64),
    /// Evolution samples flagged as frames.
    pub frames: u64,
    /// Split events.
    pub split_events: u64,
    /// The last evolution sample carries [`FLAG_END_OF_RUN`].
    pub ends_with_end_of_run: bool,
    /// The end-of-run split batch is recorded.
    pub has_end_split_batch: bool,
    /// The model's masses.
    masses: Vec<ModelMass>,
    /// A resumed recording's starting union membership ([`Kind::Unions`]).
    unions_snapshot: Option<(UnionsHeader, Vec<UnionId>)>,
    /// Every split batch and evolution sample, decoded at verification (when they fit
    /// [`PRELOAD_BUDGET`]), so a replay publishes them with one copy each.
    preloaded: Option<Vec<Preloaded>>,
}

/// Recordings whose messages (uncompressed) fit this many bytes are decoded into memory once, at
/// verification; larger ones are decompressed again while replaying (slower, constant memory).
pub const PRELOAD_BUDGET: u64 = 4 << 30;

#[derive(Debug)]
enum Preloaded {
    Splits(SplitBatchHeader, Vec<SplitEvent>),
    Evolution(EvolutionHeader, Vec<Position>),
}

/// A split batch or an evolution sample of a recording, decoded.
#[derive(Debug)]
pub enum Sample<'a> {
    /// A split batch.
    Splits(SplitBatchHeader, Cow<'a, [SplitEvent]>),
    /// An evolution sample.
    Evolution(EvolutionHeader, Cow<'a, [Position]>),
}

/// One message of a recording, decoded by channel.
#[derive(Debug)]
pub enum Item<'a> {
    /// The model.
    Model(Decoded<'a, ModelHeader, ModelMass>),
    /// A split batch.
    Splits(Decoded<'a, SplitBatchHeader, SplitEvent>),
    /// An evolution sample.
    Evolution(Decoded<'a, EvolutionHeader, Position>),
    /// A resumed recording's starting union membership.
    Unions(Decoded<'a, UnionsHeader, UnionId>),
}

/// A raw message: its channel and bytes.
#[derive(Debug)]
pub struct RawItem<'a> {
    /// The channel.
    pub kind: Kind,
    /// Log time, ns.
    pub log_time: u64,
    /// The bytes (header + payload).
    pub data: Cow<'a, [u8]>,
}

impl RawItem<'_> {
    /// Decodes the message (already verified when it comes from [`Recording::messages`]).
    pub fn decode(&self) -> Result<Item<'_>, String> {
        Ok(match self.kind {
            Kind::Model => Item::Model(decode(&self.data)?),
            Kind::Splits => Item::Splits(decode(&self.data)?),
            Kind::Evolution => Item::Evolution(decode(&self.data)?),
            Kind::Unions => Item::Unions(decode(&self.data)?),
        })
    }
}

pub(crate) const MAGIC: &[u8] = &[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];
/// Footer record: opcode, length, summary start, summary offset start, summary CRC.
const FOOTER_RECORD: usize = 1 + 8 + 8 + 8 + 4;
/// Data end record: opcode, length, data section CRC.
const DATA_END_RECORD: usize = 1 + 8 + 4;
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0F;

impl Recording {
    /// Reads and fully verifies a recording. Any damage gives one error naming the file and what is
    /// wrong.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        Self::open_with_budget(path, PRELOAD_BUDGET)
    }

    /// As [`Recording::open`], decoding the messages into memory only if they fit `budget` bytes.
    pub fn open_with_budget(path: &Path, budget: u64) -> Result<Self, RecordingError> {
        Self::verify(path, budget, &mut |_| Ok(()))
    }

    /// Verifies as [`Recording::open`] does, handing every message it checks to `each` (in file
    /// order, once: [`add_scene`] copies them in the same pass). The file is streamed: memory
    /// holds a chunk or two and the summary section, whatever the recording's length.
    fn verify(
        path: &Path,
        budget: u64,
        each: &mut dyn FnMut(&RawItem<'_>) -> Result<(), RecordingError>,
    ) -> Result<Self, RecordingError> {
        let bad = |what: String| RecordingError::new(path, what);
        let Head {
            mut file,
            len,
            summary,
            manifest,
        } = Head::read(path)?;
        let compression = summary
            .chunk_indexes
            .first()
            .map(|c| c.compression.clone())
            .unwrap_or_default();
        let mut channels: Vec<ChannelInfo> = Kind::ALL
            .iter()
            .map(|k| ChannelInfo {
                topic: k.topic().to_owned(),
                schema: String::new(),
                schema_encoding: String::new(),
                message_encoding: String::new(),
                messages: 0,
                bytes: 0,
            })
            .collect();
        for c in summary.channels.values() {
            let Some(kind) = Kind::from_topic(&c.topic) else {
                // Another writer's channel, e.g. the geometry's scene merged in by
                // `launch record` ([`add_scene`]): listed, counted, never replayed.
                let messages = summary
                    .stats
                    .as_ref()
                    .and_then(|st| st.channel_message_counts.get(&c.id).copied())
                    .unwrap_or(0);
                channels.push(ChannelInfo {
                    topic: c.topic.clone(),
                    schema: c
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default(),
                    schema_encoding: c
                        .schema
                        .as_ref()
                        .map(|s| s.encoding.clone())
                        .unwrap_or_default(),
                    message_encoding: c.message_encoding.clone(),
                    messages,
                    bytes: 0,
                });
                continue;
            };
            if c.message_encoding != MESSAGE_ENCODING {
                return Err(bad(format!(
                    "channel {}: message encoding {:?}, expected {MESSAGE_ENCODING:?}",
                    c.topic, c.message_encoding
                )));
            }
            let info = &mut channels[kind.index()];
            if let Some(s) = &c.schema {
                info.schema = s.name.clone();
                info.schema_encoding = s.encoding.clone();
            }
            info.message_encoding = c.message_encoding.clone();
        }
        let mut this = Self {
            path: path.to_path_buf(),
            size: len,
            manifest,
            model: ModelHeader::default(),
            channels,
            chunks: summary.chunk_indexes.len() as u64,
            compression,
            time_range: (0, 0),
            step_range: (0, 0),
            frames: 0,
            split_events: 0,
            ends_with_end_of_run: false,
            has_end_split_batch: false,
            masses: Vec::new(),
            unions_snapshot: None,
            preloaded: None,
        };
        let uncompressed: u64 = summary
            .chunk_indexes
            .iter()
            .map(|c| c.uncompressed_size)
            .sum();
        std::io::Seek::rewind(&mut file).map_err(|e| bad(format!("cannot read the file: {e}")))?;
        let messages = raw_messages(std::io::BufReader::with_capacity(1 << 20, file));
        this.check_messages(messages, uncompressed <= budget, each)?;
        if let Some(stats) = &summary.stats {
            let counted: u64 = this.channels.iter().map(|c| c.messages).sum();
            if stats.message_count != counted {
                return Err(bad(format!(
                    "corrupt: the summary counts {} messages, the file holds {counted}",
                    stats.message_count
                )));
            }
        }
        Ok(this)
    }

    /// Walks every message once, checking layout, versions, order and sequences.
    fn check_messages(
        &mut self,
        messages: impl Iterator<Item = Result<RawItem<'static>, String>>,
        preload: bool,
        each: &mut dyn FnMut(&RawItem<'_>) -> Result<(), RecordingError>,
    ) -> Result<(), RecordingError> {
        let mut preloaded = Vec::new();
        let mut unions: Vec<UnionId> = Vec::new();
        let path = self.path.clone();
        let bad = |i: u64, topic: &str, what: String| {
            RecordingError::new(&path, format!("message {i} ({topic}): {what}"))
        };
        let mut model: Option<ModelHeader> = None;
        let mut next_sequence = 0u64;
        let mut last_key: (u64, u8) = (0, 0);
        let mut first_evolution: Option<u64> = None;
        let mut last_step = 0u64;
        let mut ended = false;
        let mut times: Option<(u64, u64)> = None;
        for (index, item) in (0u64..).zip(messages) {
            let item = item.map_err(|e| {
                RecordingError::new(&path, format!("corrupt after message {index}: {e}"))
            })?;
            each(&item)?;
            let topic = item.kind.topic();
            if ended {
                return Err(bad(
                    index,
                    topic,
                    "comes after the end-of-run split batch, which must be the last message".into(),
                ));
            }
            times = Some(match times {
                None => (item.log_time, item.log_time),
                Some((a, b)) => (a.min(item.log_time), b.max(item.log_time)),
            });
            let decoded = item.decode().map_err(|e| bad(index, topic, e))?;
            let (version, key) = match &decoded {
                Item::Model(d) => {
                    if model.is_some() || index != 0 {
                        return Err(bad(
                            index,
                            topic,
                            "a recording has exactly one model message, first".into(),
                        ));
                    }
                    let h = d.header;
                    if h.mass_count as usize != d.len() || h.entity_count as usize * 8 != d.len() {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "header says {} masses and {} entities, payload has {} masses",
                                h.mass_count,
                                h.entity_count,
                                d.len()
                            ),
                        ));
                    }
                    if !(h.time_step.is_finite() && h.time_step > 0.0) || h.steps_per_frame == 0 {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "time step {} s and {} steps per frame: expected positive values",
                                h.time_step, h.steps_per_frame
                            ),
                        ));
                    }
                    model = Some(h);
                    self.masses = d.to_vec();
                    unions = self.masses.iter().map(|m| m.initial_union).collect();
                    (h.contract_version, (0, 0))
                }
                Item::Unions(d) => {
                    let h = d.header;
                    let Some(m) = model else {
                        return Err(bad(index, topic, "comes before the model".into()));
                    };
                    if index != 1 {
                        return Err(bad(
                            index,
                            topic,
                            "a resumed recording has exactly one unions snapshot, right after the model".into(),
                        ));
                    }
                    if h.mass_count != m.mass_count || d.len() != m.mass_count as usize {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "header says {} masses, payload has {}, the model has {}",
                                h.mass_count,
                                d.len(),
                                m.mass_count
                            ),
                        ));
                    }
                    let snapshot = d.to_vec();
                    // Every union is named by its smallest mass, which is in it.
                    if let Some((i, u)) = snapshot
                        .iter()
                        .enumerate()
                        .find(|&(i, u)| u.0 as usize > i || snapshot[u.0 as usize] != *u)
                    {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "mass {i} is in union {u}, which is not a mass of itself at or below it"
                            ),
                        ));
                    }
                    unions.clone_from(&snapshot);
                    next_sequence = h.split_events;
                    self.split_events = next_sequence;
                    self.unions_snapshot = Some((h, snapshot));
                    (h.contract_version, (h.step, 0))
                }
                Item::Splits(d) => {
                    let h = d.header;
                    if model.is_none() {
                        return Err(bad(index, topic, "comes before the model".into()));
                    }
                    if h.event_count as usize != d.len() {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "header says {} events, payload has {}",
                                h.event_count,
                                d.len()
                            ),
                        ));
                    }
                    if h.first_sequence != next_sequence {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "first sequence {}, expected {next_sequence} (events missing)",
                                h.first_sequence
                            ),
                        ));
                    }
                    for i in 0..d.len() {
                        let e = d.get(i);
                        if e.sequence != next_sequence + i as u64 || e.step != h.step {
                            return Err(bad(
                                index,
                                topic,
                                format!(
                                    "event {i} has sequence {} and step {}, expected {} and {}",
                                    e.sequence,
                                    e.step,
                                    next_sequence + i as u64,
                                    h.step
                                ),
                            ));
                        }
                        if e.mass_count == 0 || e.mass_count > 8 {
                            return Err(bad(
                                index,
                                topic,
                                format!("event {} lists {} masses", e.sequence, e.mass_count),
                            ));
                        }
                        let masses = model.map_or(0, |m| m.mass_count);
                        if let Some(m) = e.masses().iter().find(|m| m.0 >= masses) {
                            return Err(bad(
                                index,
                                topic,
                                format!(
                                    "event {} names mass {m}, the model has {masses}",
                                    e.sequence
                                ),
                            ));
                        }
                        // The event must split a union that exists, as the membership so far says.
                        let ms = e.masses();
                        if ms[0].0 != e.union.0 || ms.windows(2).any(|w| w[0] >= w[1]) {
                            return Err(bad(
                                index,
                                topic,
                                format!(
                                    "event {}: masses must be ascending from the union's id {}",
                                    e.sequence, e.union
                                ),
                            ));
                        }
                        if let Some(m) = ms.iter().find(|m| unions[m.index()] != e.union) {
                            return Err(bad(
                                index,
                                topic,
                                format!(
                                    "event {} splits union {}, but mass {m} is in union {} by then",
                                    e.sequence,
                                    e.union,
                                    unions[m.index()]
                                ),
                            ));
                        }
                        for (i, m) in ms.iter().enumerate() {
                            unions[m.index()] = e.new_union_of(i);
                        }
                    }
                    next_sequence += d.len() as u64;
                    self.split_events = next_sequence;
                    if preload {
                        preloaded.push(Preloaded::Splits(h, d.to_vec()));
                    }
                    let end = h.flags & FLAG_END_OF_RUN != 0;
                    if end {
                        ended = true;
                        self.has_end_split_batch = true;
                    }
                    (h.contract_version, (h.step, if end { 2 } else { 0 }))
                }
                Item::Evolution(d) => {
                    let h = d.header;
                    let Some(m) = model else {
                        return Err(bad(index, topic, "comes before the model".into()));
                    };
                    if h.mass_count != m.mass_count || d.len() != m.mass_count as usize {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "header says {} masses, payload has {}, the model has {}",
                                h.mass_count,
                                d.len(),
                                m.mass_count
                            ),
                        ));
                    }
                    if h.split_events != next_sequence {
                        return Err(bad(
                            index,
                            topic,
                            format!(
                                "step {} says {} split events, the recording holds {next_sequence} by then",
                                h.step, h.split_events
                            ),
                        ));
                    }
                    if self.ends_with_end_of_run {
                        return Err(bad(
                            index,
                            topic,
                            "comes after the end-of-run evolution sample".into(),
                        ));
                    }
                    first_evolution.get_or_insert(h.step);
                    last_step = h.step;
                    if h.flags & FLAG_FRAME != 0 {
                        self.frames += 1;
                    }
                    self.ends_with_end_of_run = h.flags & FLAG_END_OF_RUN != 0;
                    if preload {
                        preloaded.push(Preloaded::Evolution(h, d.to_vec()));
                    }
                    (h.contract_version, (h.step, 1))
                }
            };
            if version != CONTRACT_VERSION {
                return Err(bad(
                    index,
                    topic,
                    format!("contract version {version}, this build speaks {CONTRACT_VERSION}"),
                ));
            }
            if key < last_key {
                return Err(bad(
                    index,
                    topic,
                    format!(
                        "out of order: step {} after step {} (expected steps ascending, split batches before the evolution sample of their step)",
                        key.0, last_key.0
                    ),
                ));
            }
            last_key = key;
            let c = &mut self.channels[item.kind.index()];
            c.messages += 1;
            c.bytes += item.data.len() as u64;
        }
        let Some(model) = model else {
            return Err(RecordingError::new(&path, "holds no model message"));
        };
        self.model = model;
        self.preloaded = preload.then_some(preloaded);
        self.time_range = times.unwrap_or((0, 0));
        self.step_range = (first_evolution.unwrap_or(0), last_step);
        Ok(())
    }

    /// Every message, in file order (already verified by [`Recording::open`]), read from the
    /// file again as it goes.
    pub fn messages(&self) -> impl Iterator<Item = Result<RawItem<'static>, RecordingError>> + '_ {
        let file = std::fs::File::open(&self.path)
            .map_err(|e| RecordingError::new(&self.path, format!("cannot read the file: {e}")));
        let (file, opened) = match file {
            Ok(f) => (Some(f), None),
            Err(e) => (None, Some(Err(e))),
        };
        opened.into_iter().chain(
            file.into_iter()
                .flat_map(|f| raw_messages(std::io::BufReader::with_capacity(1 << 20, f)))
                .map(|r| r.map_err(|e| RecordingError::new(&self.path, e))),
        )
    }

    /// Wall-clock-free duration of the recording: simulated seconds from first to last message.
    pub fn duration_seconds(&self) -> f64 {
        (self.time_range.1 - self.time_range.0) as f64 * 1e-9
    }

    /// Size of the file, bytes.
    pub fn size(&self) -> u64 {
        self.size
    }

    /// The model's masses (rest positions, entities, corners, initial unions).
    pub fn masses(&self) -> &[ModelMass] {
        &self.masses
    }

    /// A resumed recording's starting union membership (the physics' `unions` snapshot of its
    /// first frame step); `None` for a recording of the whole run.
    pub fn unions_snapshot(&self) -> Option<(&UnionsHeader, &[UnionId])> {
        self.unions_snapshot
            .as_ref()
            .map(|(h, u)| (h, u.as_slice()))
    }

    /// Whether the samples were decoded into memory at verification.
    pub fn is_preloaded(&self) -> bool {
        self.preloaded.is_some()
    }

    /// Every split batch and evolution sample in file order (the model is [`Recording::masses`]):
    /// from memory when preloaded, else decompressed and decoded again.
    pub fn samples(&self) -> Box<dyn Iterator<Item = Result<Sample<'_>, RecordingError>> + '_> {
        match &self.preloaded {
            Some(items) => Box::new(items.iter().map(|p| {
                Ok(match p {
                    Preloaded::Splits(h, e) => Sample::Splits(*h, Cow::Borrowed(e.as_slice())),
                    Preloaded::Evolution(h, x) => {
                        Sample::Evolution(*h, Cow::Borrowed(x.as_slice()))
                    }
                })
            })),
            None => Box::new(self.messages().filter_map(|m| {
                let m = match m {
                    Ok(m) => m,
                    Err(e) => return Some(Err(e)),
                };
                let bad = |e: String| RecordingError::new(&self.path, e);
                match m.decode() {
                    Ok(Item::Model(_) | Item::Unions(_)) => None,
                    Ok(Item::Splits(d)) => {
                        Some(Ok(Sample::Splits(d.header, Cow::Owned(d.to_vec()))))
                    }
                    Ok(Item::Evolution(d)) => {
                        Some(Ok(Sample::Evolution(d.header, Cow::Owned(d.to_vec()))))
                    }
                    Err(e) => Some(Err(bad(e))),
                }
            })),
        }
    }
}

/// Adds every channel of `scene` (the geometry node's Foxglove MCAP) to the finished recording
/// `recording`, so one file holds the run and its scene. The recording's own messages and manifest
/// stay unchanged, and the file is replaced only once the new one is complete. Returns the number
/// of scene messages added.
///
/// When the two files' schema and channel ids are apart (the geometry node's are), their records
/// are joined as they are ([`crate::splice`]: a copy of the bytes, both files' CRCs checked).
/// Otherwise every message is decoded, checked and encoded again.
pub fn add_scene(recording: &Path, scene: &Path) -> Result<u64, RecordingError> {
    if let Some(added) = crate::splice::splice(recording, scene)? {
        return Ok(added);
    }
    let mut writer = RecordingWriter::create(recording)?;
    // Verified in full and copied in the same pass (each chunk decompressed once), streamed, not
    // kept in memory. A check that fails drops the writer, which removes its file.
    let manifest = Recording::verify(recording, 0, &mut |item| {
        writer.raw(item.kind, item.log_time, &item.data)
    })?
    .manifest;
    let added = writer.append_foreign(scene)?;
    writer.finish(&manifest)?;
    Ok(added)
}

/// `n` bytes of `file` from `offset`.
pub(crate) fn read_at(file: &mut std::fs::File, offset: u64, n: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Read as _, Seek as _};
    file.seek(std::io::SeekFrom::Start(offset))?;
    let mut out = Vec::new();
    file.take(n).read_to_end(&mut out)?;
    if (out.len() as u64) < n {
        return Err(std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            format!("{} bytes at byte {offset}, expected {n}", out.len()),
        ));
    }
    Ok(out)
}

/// What a recording's bytes say without decoding a chunk: the file, its length, the summary
/// section and the manifest, with the magic, footer, data-end record, both CRCs (every byte of the
/// file) and the contract version checked.
struct Head {
    file: std::fs::File,
    len: u64,
    summary: mcap::Summary,
    manifest: Manifest,
}

impl Head {
    fn read(path: &Path) -> Result<Self, RecordingError> {
        let bad = |what: String| RecordingError::new(path, what);
        let (mut file, len, sections) = Sections::open(path)?;
        sections.check_data_crc(&mut file, path)?;
        let summary = read_summary(&mut file, len)
            .map_err(|e| bad(format!("corrupt summary section: {e}")))?
            .ok_or_else(|| bad("no summary section: expected a finished recording".to_owned()))?;
        let manifest = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == MANIFEST)
            .ok_or_else(|| {
                bad(format!(
                    "no `{MANIFEST}` metadata: not a recording made by `launch record`"
                ))
            })
            .and_then(|index| {
                read_metadata(&mut file, len, index)
                    .map_err(|e| bad(format!("corrupt manifest: {e}")))
            })?;
        let manifest = Manifest::from_map(&manifest.metadata).map_err(bad)?;
        if manifest.contract_version != CONTRACT_VERSION {
            return Err(bad(format!(
                "recorded with stream contract version {}, this build speaks {CONTRACT_VERSION}",
                manifest.contract_version
            )));
        }
        Ok(Self {
            file,
            len,
            summary,
            manifest,
        })
    }
}

/// A recording checked byte for byte but not decoded ([`Checked::open`]): what `launch replay`
/// needs before it starts the nodes. The replay node then verifies it in full as it loads it, so
/// the chunks are decompressed once.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The file.
    pub path: PathBuf,
    /// The manifest.
    pub manifest: Manifest,
    /// Log time of the first and last message, ns (from the summary's statistics).
    pub time_range: (u64, u64),
}

impl Checked {
    /// Checks the magic, footer and summary, the data and summary CRCs over every byte, and the
    /// manifest and contract version, as [`Recording::open`] does, without decompressing a chunk
    /// (a CRC pass over the file). What only decoding shows (a file whose bytes are intact but
    /// whose messages break the format) the full verification reports.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let head = Head::read(path)?;
        let time_range = head
            .summary
            .stats
            .as_ref()
            .filter(|s| s.message_count > 0)
            .map_or((0, 0), |s| (s.message_start_time, s.message_end_time));
        Ok(Self {
            path: path.to_path_buf(),
            manifest: head.manifest,
            time_range,
        })
    }

    /// Simulated seconds from the first message to the last.
    pub fn duration_seconds(&self) -> f64 {
        (self.time_range.1 - self.time_range.0) as f64 * 1e-9
    }
}

/// Where the sections of a finished MCAP file are, read from its footer and data-end record.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sections {
    /// The data section's length: the offset of the data-end record.
    pub(crate) data_end: u64,
    /// The data section's CRC as the file states it (0: none).
    pub(crate) data_crc: u32,
}

impl Sections {
    /// Opens a finished MCAP file and [`Sections::locate`]s its sections: the file, its length
    /// and where they are.
    pub(crate) fn open(path: &Path) -> Result<(std::fs::File, u64, Self), RecordingError> {
        let bad =
            |e: std::io::Error| RecordingError::new(path, format!("cannot read the file: {e}"));
        let mut file = std::fs::File::open(path).map_err(bad)?;
        let len = file.metadata().map_err(bad)?.len();
        let sections = Self::locate(&mut file, len, path)?;
        Ok((file, len, sections))
    }

    /// Checks the magic at both ends, the footer, the data-end record and the summary section's
    /// CRC (the summary is small beside the data), and says where the sections are.
    pub(crate) fn locate(
        file: &mut std::fs::File,
        len: u64,
        path: &Path,
    ) -> Result<Self, RecordingError> {
        let bad = |what: String| RecordingError::new(path, what);
        let at = |file: &mut std::fs::File, offset: u64, n: u64| {
            read_at(file, offset, n).map_err(|e| bad(format!("cannot read the file: {e}")))
        };
        let head = at(file, 0, len.min(MAGIC.len() as u64))?;
        if !head.starts_with(MAGIC) {
            return Err(bad(if head.len() < MAGIC.len() {
                format!("truncated: {len} bytes, not even the MCAP magic")
            } else {
                "not an MCAP file (no MCAP magic at the start)".to_owned()
            }));
        }
        let tail_len = (MAGIC.len() + FOOTER_RECORD) as u64;
        let tail_at = len.saturating_sub(tail_len);
        let tail = if len >= (2 * MAGIC.len() + FOOTER_RECORD) as u64 {
            at(file, tail_at, tail_len)?
        } else {
            Vec::new()
        };
        if tail.is_empty() || !tail.ends_with(MAGIC) || tail[0] != OP_FOOTER {
            return Err(bad(format!(
                "truncated: {len} bytes and no MCAP footer and end magic at the end (the file was cut \
                 short or its writer never finished)"
            )));
        }
        let footer = &tail[9..tail.len() - MAGIC.len()];
        let summary_start = u64_at(footer, 0);
        let summary_crc = u32_at(footer, 16);
        if summary_start < (MAGIC.len() + DATA_END_RECORD) as u64 || summary_start > tail_at {
            return Err(bad(format!(
                "corrupt: the footer's summary offset {summary_start} is outside the file (expected a recording with a summary section)"
            )));
        }
        let data_end = summary_start - DATA_END_RECORD as u64;
        let data_end_record = at(file, data_end, DATA_END_RECORD as u64)?;
        if data_end_record[0] != OP_DATA_END {
            return Err(bad(format!(
                "corrupt: no data-end record before the summary at byte {summary_start}"
            )));
        }
        if summary_crc != 0 {
            // The summary section and the footer: a few records per chunk.
            let summary_bytes = at(file, summary_start, len - summary_start)?;
            let found = crc32fast::hash(&summary_bytes[..summary_bytes.len() - MAGIC.len() - 4]);
            if found != summary_crc {
                return Err(bad(format!(
                    "corrupt: summary section CRC is {found:08x}, the file says {summary_crc:08x}"
                )));
            }
        }
        Ok(Self {
            data_end,
            data_crc: u32_at(&data_end_record, 9),
        })
    }

    /// Reads the whole data section, checks its CRC (when the file states one), and hands every
    /// block read to `each` with its offset on the way (the splice copies them).
    pub(crate) fn read_data<F>(
        &self,
        file: &mut std::fs::File,
        path: &Path,
        mut each: F,
    ) -> Result<(), RecordingError>
    where
        F: FnMut(u64, &[u8]) -> Result<(), RecordingError>,
    {
        use std::io::{Read as _, Seek as _};
        let bad =
            |e: std::io::Error| RecordingError::new(path, format!("cannot read the file: {e}"));
        file.rewind().map_err(bad)?;
        let mut crc = crc32fast::Hasher::new();
        let mut left = file.take(self.data_end);
        let mut block = vec![0u8; 1 << 20];
        let mut at = 0u64;
        loop {
            let got = left.read(&mut block).map_err(bad)?;
            if got == 0 {
                break;
            }
            crc.update(&block[..got]);
            each(at, &block[..got])?;
            at += got as u64;
        }
        if at != self.data_end {
            return Err(RecordingError::new(
                path,
                format!(
                    "cannot read the file: {at} bytes of a data section of {}",
                    self.data_end
                ),
            ));
        }
        let found = crc.finalize();
        if self.data_crc != 0 && found != self.data_crc {
            return Err(RecordingError::new(
                path,
                format!(
                    "corrupt: data section CRC is {found:08x}, the file says {:08x} (damaged bytes in the first {})",
                    self.data_crc, self.data_end
                ),
            ));
        }
        Ok(())
    }

    /// Checks the data section's CRC, when the file states one ([`Sections::read_data`]).
    fn check_data_crc(&self, file: &mut std::fs::File, path: &Path) -> Result<(), RecordingError> {
        if self.data_crc == 0 {
            return Ok(());
        }
        self.read_data(file, path, |_, _| Ok(()))
    }
}

/// The summary section of an MCAP file of `len` bytes, read with seeks (not the whole file).
pub(crate) fn read_summary(
    file: &mut std::fs::File,
    len: u64,
) -> mcap::McapResult<Option<mcap::Summary>> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read as _, Seek as _};
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len));
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let got = file.read(reader.insert(need))?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                reader.notify_seeked(file.seek(to)?);
            }
        }
    }
    Ok(reader.finish())
}

/// The metadata record `index` points at, in an MCAP file of `len` bytes.
fn read_metadata(
    file: &mut std::fs::File,
    len: u64,
    index: &mcap::records::MetadataIndex,
) -> mcap::McapResult<mcap::records::Metadata> {
    if index
        .offset
        .checked_add(index.length)
        .is_none_or(|end| end > len)
    {
        return Err(mcap::McapError::BadIndex);
    }
    let record = read_at(file, index.offset, index.length)?;
    let local = mcap::records::MetadataIndex {
        offset: 0,
        ..index.clone()
    };
    mcap::read::metadata(&record, &local)
}

/// Largest record the readers accept: a corrupt length field gives an error, not an allocation
/// of its size. Far above any chunk the writers make ([`CHUNK_SIZE`], or one evolution message).
const RECORD_LENGTH_LIMIT: usize = 1 << 30;

/// Streams the messages of an MCAP file with their channels; chunk CRCs checked.
fn mcap_messages<R: std::io::Read>(source: R) -> mcap::io::MessageReader<R> {
    mcap::io::MessageReader::new_with_options(
        source,
        mcap::sans_io::LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    )
}

/// Every message of the recording `source` streams, with its channel.
fn raw_messages<R: std::io::Read>(
    source: R,
) -> impl Iterator<Item = Result<RawItem<'static>, String>> {
    mcap_messages(source).filter_map(|m| {
        let m = match m {
            Ok(m) => m,
            Err(e) => return Some(Err(e.to_string())),
        };
        // Foreign channels (the merged scene) are not part of the replayed streams.
        let kind = Kind::from_topic(&m.channel.topic)?;
        Some(Ok(RawItem {
            kind,
            log_time: m.log_time,
            data: m.data,
        }))
    })
}

/// Writes `text` to `path` (for `launch replay` without `--with`).
pub fn write_text(path: &Path, text: &str) -> std::io::Result<()> {
    let mut f = std::fs::File::create(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_forms_have_the_layout_sizes() {
        use core::mem::size_of;
        assert_eq!(ModelHeader::SIZE, size_of::<ModelHeader>());
        assert_eq!(ModelMass::SIZE, size_of::<ModelMass>());
        assert_eq!(Position::SIZE, size_of::<Position>());
        assert_eq!(EvolutionHeader::SIZE, size_of::<EvolutionHeader>());
        assert_eq!(SplitBatchHeader::SIZE, size_of::<SplitBatchHeader>());
        assert_eq!(SplitEvent::SIZE, size_of::<SplitEvent>());
    }

    /// The wire form is the in-memory `#[repr(C)]` bytes on a little-endian machine.
    #[cfg(target_endian = "little")]
    #[test]
    fn wire_form_equals_the_raw_bytes() {
        fn raw<T>(v: &T) -> Vec<u8> {
            // SAFETY: the contract types are `#[repr(C)]` without padding (layouts pinned in
            // `common`), so every byte is initialised; we only read `size_of::<T>()` bytes.
            unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
                .to_vec()
        }
        use core::mem::size_of;
        let h = ModelHeader {
            contract_version: 1,
            mass_count: 2,
            entity_count: 3,
            union_count: 4,
            time_step: 1.0 / 1050.0,
            steps_per_frame: 21,
            edge_length: 0.01,
            seed: 0xdead_beef_1234,
            scenario_digest: core::array::from_fn(|i| i as u8),
            flags: 7,
            reserved: 9,
        };
        let mut b = Vec::new();
        h.put(&mut b);
        assert_eq!(b, raw(&h));
        assert_eq!(ModelHeader::get(&b), h);
        let mut e = SplitEvent {
            sequence: 5,
            step: 6,
            union: UnionId(3),
            mass_count: 2,
            ..Default::default()
        };
        e.masses[0] = MassId(3);
        e.masses[1] = MassId(11);
        e.parts[1] = 1;
        let mut b = Vec::new();
        e.put(&mut b);
        assert_eq!(b, raw(&e));
        assert_eq!(SplitEvent::get(&b), e);
        let m = ModelMass {
            rest: Position::new(1.0, -2.0, 3.5),
            entity: EntityId(4),
            corner: 5,
            initial_union: UnionId(6),
        };
        let mut b = Vec::new();
        m.put(&mut b);
        assert_eq!(b, raw(&m));
        assert_eq!(ModelMass::get(&b), m);
        let h = EvolutionHeader {
            contract_version: 1,
            mass_count: 8,
            step: 42,
            sim_time: 0.04,
            split_events: 3,
            flags: FLAG_FRAME,
            reserved: 0,
        };
        let mut b = Vec::new();
        h.put(&mut b);
        assert_eq!(b, raw(&h));
        assert_eq!(EvolutionHeader::get(&b), h);
        let h = SplitBatchHeader {
            contract_version: 1,
            event_count: 2,
            first_sequence: 10,
            step: 11,
            flags: 1,
            reserved: 0,
        };
        let mut b = Vec::new();
        h.put(&mut b);
        assert_eq!(b, raw(&h));
        assert_eq!(SplitBatchHeader::get(&b), h);
    }

    #[test]
    fn decode_checks_whole_elements() {
        let mut b = Vec::new();
        encode(
            &EvolutionHeader::default(),
            &[Position::new(1.0, 2.0, 3.0)],
            &mut b,
        );
        let d = decode::<EvolutionHeader, Position>(&b).unwrap();
        assert_eq!(d.len(), 1);
        assert_eq!(d.get(0), Position::new(1.0, 2.0, 3.0));
        assert!(decode::<EvolutionHeader, Position>(&b[..b.len() - 1]).is_err());
        assert!(decode::<EvolutionHeader, Position>(&b[..10]).is_err());
    }

    #[test]
    fn manifests_round_trip() {
        let m = Manifest {
            run_id: "r".into(),
            scenario_text: "x = 1\n".into(),
            seed: 7,
            time_step: 1.0 / 1050.0,
            steps_per_frame: 21,
            complete: true,
            contract_version: CONTRACT_VERSION,
            ..Default::default()
        };
        assert_eq!(Manifest::from_map(&m.to_map()).unwrap(), m);
        let mut map = m.to_map();
        map.remove("seed");
        assert!(Manifest::from_map(&map).unwrap_err().contains("seed"));
    }

    #[test]
    fn log_times_are_simulated_nanoseconds() {
        assert_eq!(log_time(0, 1.0 / 1050.0), 0);
        assert_eq!(log_time(1050, 1.0 / 1050.0), 1_000_000_000);
        assert_eq!(log_time(21, 1.0 / 1050.0), 20_000_000);
    }
}
