//! [`Recording`]: a recording opened, verified in full as it is streamed once
//! ([`super::checks`]), and read back: its channels, figures, and samples in file order.

use super::channel::Kind;
use super::checks::{self, Findings};
use super::error::RecordingError;
use super::head::Head;
use super::manifest::Manifest;
use super::membership::Membership;
use super::message::{Item, Preloaded, RawItem, Sample, own_records_end, raw_messages};
use common::UnionId;
use common::payload::{ModelHeader, ModelMass, UnionsHeader};
use std::borrow::Cow;
use std::path::{Path, PathBuf};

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
    /// Where the records of its own channels end ([`own_records_end`]).
    own_end: Option<u64>,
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
    /// The last evolution sample carries [`common::payload::FLAG_END_OF_RUN`].
    pub ends_with_end_of_run: bool,
    /// The end-of-run split batch is recorded.
    pub has_end_split_batch: bool,
    /// The model's masses.
    masses: Vec<ModelMass>,
    /// A resumed recording's starting union membership ([`Kind::Unions`]).
    unions_snapshot: Option<(UnionsHeader, Vec<UnionId>)>,
    /// Every split batch and evolution sample, decoded at verification (when they fit
    /// [`PRELOAD_BUDGET`]), as stored: per-union samples are expanded as they are read.
    preloaded: Option<Vec<Preloaded>>,
}

/// Recordings whose messages (uncompressed) fit this many bytes are decoded into memory once, at
/// verification; larger ones are decompressed again while replaying (slower, constant memory).
pub const PRELOAD_BUDGET: u64 = 4 << 30;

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
    /// order, once: [`super::add_scene`] copies them in the same pass). The file is streamed: memory
    /// holds a chunk or two and the summary section, whatever the recording's length.
    pub(super) fn verify(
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
                // `launch record` ([`super::add_scene`]): listed, counted, never replayed.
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
            if !kind.reads(&c.message_encoding) {
                return Err(bad(format!(
                    "channel {}: message encoding {:?}, expected {:?}",
                    c.topic,
                    c.message_encoding,
                    kind.message_encoding()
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
            own_end: own_records_end(&summary),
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
        let messages = raw_messages(
            std::io::BufReader::with_capacity(1 << 20, file),
            this.own_end,
        );
        let found = checks::walk(path, messages, uncompressed <= budget, each)?;
        this.take(found);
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
    /// Keeps what the walk over the messages found.
    fn take(&mut self, found: Findings) {
        for (channel, kind) in self.channels.iter_mut().zip(Kind::ALL) {
            channel.messages += found.messages[kind.index()];
            channel.bytes += found.message_bytes[kind.index()];
        }
        self.model = found.model;
        self.masses = found.masses;
        self.unions_snapshot = found.unions_snapshot;
        self.split_events = found.split_events;
        self.has_end_split_batch = found.has_end_split_batch;
        self.frames = found.frames;
        self.ends_with_end_of_run = found.ends_with_end_of_run;
        self.preloaded = found.preloaded;
        self.time_range = found.time_range;
        self.step_range = found.step_range;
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
                .flat_map(|f| {
                    raw_messages(std::io::BufReader::with_capacity(1 << 20, f), self.own_end)
                })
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
    /// from memory when preloaded, else decompressed and decoded again. Evolution samples come
    /// with one position per mass, those stored per union expanded.
    pub fn samples(&self) -> Box<dyn Iterator<Item = Result<Sample<'_>, RecordingError>> + '_> {
        let mut unions = self.starting_membership();
        Box::new(self.stored_samples().map(move |s| {
            s.and_then(|s| expand(&mut unions, s).map_err(|e| RecordingError::new(&self.path, e)))
        }))
    }

    /// The union membership before the first sample: the model's initial unions, or a resumed
    /// recording's snapshot (verified at opening, as every split event that follows).
    pub(crate) fn starting_membership(&self) -> Membership {
        let start = match &self.unions_snapshot {
            Some((_, u)) => u.clone(),
            None => self.masses.iter().map(|m| m.initial_union).collect(),
        };
        Membership::new(start).unwrap_or_default()
    }

    /// [`Recording::samples`] as stored: an evolution sample stored per union (fewer positions
    /// than masses) comes in that form, for a reader that follows the membership itself (the
    /// replay writes each mass's position straight into the shared-memory sample).
    pub fn stored_samples(
        &self,
    ) -> Box<dyn Iterator<Item = Result<Sample<'_>, RecordingError>> + '_> {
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
                match m.decode() {
                    Ok(Item::Model(_) | Item::Unions(_)) => None,
                    Ok(Item::Splits(d)) => {
                        Some(Ok(Sample::Splits(d.header, Cow::Owned(d.to_vec()))))
                    }
                    Ok(Item::Evolution(d)) => {
                        Some(Ok(Sample::Evolution(d.header, Cow::Owned(d.to_vec()))))
                    }
                    Err(e) => Some(Err(RecordingError::new(&self.path, e))),
                }
            })),
        }
    }
}

/// `sample` with every mass's position: a split batch is applied to `unions`, a sample stored per
/// union is expanded with them. The messages were verified when the file was opened; one that no
/// longer fits (the file was replaced since) is an error, not a panic.
fn expand<'a>(unions: &mut Membership, sample: Sample<'a>) -> Result<Sample<'a>, String> {
    match sample {
        Sample::Splits(h, events) => {
            for e in events.iter() {
                if !unions.fits(e) {
                    return Err(format!(
                        "split event {} does not fit the union membership (the file changed since it was opened?)",
                        e.sequence
                    ));
                }
                unions.apply(e);
            }
            Ok(Sample::Splits(h, events))
        }
        Sample::Evolution(h, x) => {
            if !unions.is_per_union(h.step, h.mass_count as usize, x.len())? {
                return Ok(Sample::Evolution(h, x));
            }
            let mut all = Vec::new();
            unions.expand(|k| x[k], &mut all);
            Ok(Sample::Evolution(h, Cow::Owned(all)))
        }
    }
}
