//! [`RecordingWriter`]: writes a recording's messages and manifest to MCAP with pinned settings,
//! so the same messages give the same bytes.

use super::channel::{KINDS, Kind, SCHEMA_ENCODING, log_time, schema_text};
use super::codec::{Wire, encode};
use super::error::RecordingError;
use super::manifest::{MANIFEST, Manifest};
use super::membership::Membership;
use super::message::mcap_messages;
use super::temporary::Temporary;
use common::UnionId;
use common::payload::{
    EvolutionHeader, ModelHeader, ModelMass, Position, SplitBatchHeader, SplitEvent, UnionsHeader,
};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// zstd level of the chunks (pinned: the bytes must not depend on the crate's default).
pub const ZSTD_LEVEL: u32 = 1;
/// Target uncompressed chunk size, bytes.
pub const CHUNK_SIZE: u64 = 4 << 20;
/// The MCAP library string (pinned, no build details).
pub const LIBRARY: &str = concat!("fracture-launch ", env!("CARGO_PKG_VERSION"));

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
    /// The union of every mass so far, from the model, a snapshot and the split events written;
    /// `None` once something did not fit it (then every sample is written per mass).
    membership: Option<Membership>,
    /// The per-union form of the sample being written.
    per_union: Vec<Position>,
    /// Evolution samples written in per-union form.
    per_union_samples: u64,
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
            membership: None,
            per_union: Vec::new(),
            per_union_samples: 0,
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
                .add_channel(
                    schema,
                    kind.topic(),
                    kind.message_encoding(),
                    &BTreeMap::new(),
                )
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
        let mut initial = Vec::with_capacity(masses.len());
        for m in masses {
            m.put(&mut self.buf);
            initial.push(m.initial_union);
        }
        self.membership = Membership::new(initial).ok();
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
        let fits = self.membership.as_ref().map(Membership::masses) == Some(unions.len());
        self.membership = if fits {
            Membership::new(unions.to_vec()).ok()
        } else {
            None
        };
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
            .add_channel(
                schema,
                kind.topic(),
                kind.message_encoding(),
                &BTreeMap::new(),
            )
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
        for e in events {
            match self.membership.as_mut() {
                Some(m) if m.fits(e) => m.apply(e),
                _ => self.membership = None,
            }
        }
        self.write(Kind::Splits, log_time(header.step, time_step))
    }

    /// Records an evolution sample (one position per mass, as sent): in per-union form where
    /// every mass is at its union's position, else as it is ([`super::membership`]).
    pub fn evolution(
        &mut self,
        header: &EvolutionHeader,
        positions: &[Position],
        time_step: f64,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        match &self.membership {
            Some(m) if m.unions() < m.masses() && m.compact(positions, &mut self.per_union) => {
                encode(header, &self.per_union, &mut self.buf);
                self.per_union_samples += 1;
            }
            _ => encode(header, positions, &mut self.buf),
        }
        self.write(Kind::Evolution, log_time(header.step, time_step))
    }

    /// Writes one recorded message again, unchanged.
    pub(super) fn raw(
        &mut self,
        kind: Kind,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        self.buf.extend_from_slice(data);
        self.write(kind, log_time)
    }

    /// Copies every channel and message of another MCAP file (the geometry's scene) into this
    /// recording, unchanged. Returns the number of messages copied.
    pub(super) fn append_foreign(&mut self, source: &Path) -> Result<u64, RecordingError> {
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

    /// Evolution samples written in per-union form.
    pub fn per_union_samples(&self) -> u64 {
        self.per_union_samples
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
