//! Joins a finished MCAP file onto a recording record by record, for [`super::add_scene`].
//!
//! The recording's data section is copied as it is; the other file's data section follows it,
//! without its magic and header; a new data-end record and a new summary section (schemas,
//! channels, statistics, chunk, attachment and metadata indexes, summary offsets, footer) index
//! both. No chunk is decompressed or compressed again, so joining costs a copy of the bytes: for
//! crack-a's 174 MiB recording and 89 MiB scene, a fraction of a second against 5–7 s when every
//! message was decoded and encoded again.
//!
//! The records keep their bytes, so the two files' schema and channel ids must not overlap. The
//! geometry node numbers its own from [`common::SCENE_MCAP_ID_BASE`] for that reason. When they
//! do overlap (another geometry stage), or a file holds messages outside chunks (which an indexed
//! reader of the joined file would not find), [`splice`] says so and the caller re-encodes the
//! messages instead. Both files' data-section and summary CRCs are checked on the way, over the
//! bytes being copied; the chunks' own CRCs travel inside the copied chunks for any reader to
//! check.

use super::channel::Kind;
use super::error::RecordingError;
use super::manifest::MANIFEST;
use super::sections::{MAGIC, Sections, read_at, read_summary};
use super::temporary::Temporary;
use binrw::BinWrite as _;
use mcap::records::{self, op};
use std::collections::BTreeMap;
use std::io::{BufWriter, Write as _};
use std::path::Path;

/// One input: its file, its sections and its summary.
struct Source<'a> {
    path: &'a Path,
    file: std::fs::File,
    sections: Sections,
    /// Where the records after the header start.
    header_end: u64,
    summary: mcap::Summary,
}

impl<'a> Source<'a> {
    fn open(path: &'a Path) -> Result<Self, RecordingError> {
        let bad = |what: String| RecordingError::new(path, what);
        let (mut file, len, sections) = Sections::open(path)?;
        let magic = MAGIC.len() as u64;
        let head =
            read_at(&mut file, magic, 9).map_err(|e| bad(format!("cannot read the file: {e}")))?;
        let header_end = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"))
            .checked_add(magic + 9)
            .filter(|&end| head[0] == op::HEADER && end <= sections.data_end)
            .ok_or_else(|| bad(format!("corrupt: no header record at byte {magic}")))?;
        let summary = read_summary(&mut file, len)
            .map_err(|e| bad(format!("corrupt summary section: {e}")))?
            .ok_or_else(|| bad("no summary section".to_owned()))?;
        Ok(Self {
            path,
            file,
            sections,
            header_end,
            summary,
        })
    }

    /// Copies bytes `from..data_end` of the data section to `out`, checking the data section's
    /// CRC over the whole of it on the way.
    fn copy_data(&mut self, from: u64, out: &mut Out) -> Result<(), RecordingError> {
        self.sections
            .read_data(&mut self.file, self.path, |at, block| {
                let skip = from.saturating_sub(at).min(block.len() as u64) as usize;
                out.put(&block[skip..])
            })
    }
}

/// The output: written through a buffer, with its position and a running CRC.
struct Out<'a> {
    /// The file being written (for messages).
    path: &'a Path,
    /// Its buffered writer.
    writer: BufWriter<std::fs::File>,
    /// Bytes written so far: the offset of the next record.
    at: u64,
    /// CRC of the bytes written so far.
    crc: crc32fast::Hasher,
}

impl Out<'_> {
    fn put(&mut self, bytes: &[u8]) -> Result<(), RecordingError> {
        self.writer
            .write_all(bytes)
            .map_err(|e| RecordingError::new(self.path, format!("cannot write: {e}")))?;
        self.crc.update(bytes);
        self.at += bytes.len() as u64;
        Ok(())
    }

    /// One record: its opcode, its length and `body`.
    fn record(&mut self, opcode: u8, body: &[u8]) -> Result<(), RecordingError> {
        self.put(&[opcode])?;
        self.put(&(body.len() as u64).to_le_bytes())?;
        self.put(body)
    }

    /// One record whose body is `value` in the MCAP layout (the `mcap` crate's own serialisation).
    fn typed<T>(&mut self, opcode: u8, value: &T) -> Result<(), RecordingError>
    where
        T: for<'b> binrw::BinWrite<Args<'b> = ()>,
    {
        let mut body = std::io::Cursor::new(Vec::new());
        value
            .write_le(&mut body)
            .map_err(|e| RecordingError::new(self.path, format!("cannot encode a record: {e}")))?;
        self.record(opcode, &body.into_inner())
    }
}

/// Writes `recording` followed by `other` to a new file and renames it over `recording`. Returns
/// the number of messages `other` added, or `None` (nothing written) when the two files cannot be
/// joined record by record: their schema or channel ids overlap, one has no statistics, or one
/// holds messages outside chunks.
pub fn splice(recording: &Path, other: &Path) -> Result<Option<u64>, RecordingError> {
    let mut a = Source::open(recording)?;
    let mut b = Source::open(other)?;
    if let Some(c) = b
        .summary
        .channels
        .values()
        .find(|c| Kind::from_topic(&c.topic).is_some())
    {
        return Err(RecordingError::new(
            other,
            format!("channel {} would shadow the recording's own", c.topic),
        ));
    }
    if !a
        .summary
        .metadata_indexes
        .iter()
        .any(|m| m.name == MANIFEST)
    {
        return Err(RecordingError::new(
            recording,
            format!("no `{MANIFEST}` metadata: not a recording made by `launch record`"),
        ));
    }
    let overlap = b
        .summary
        .schemas
        .keys()
        .any(|id| a.summary.schemas.contains_key(id))
        || b.summary
            .channels
            .keys()
            .any(|id| a.summary.channels.contains_key(id));
    let (Some(stats_a), Some(stats_b)) = (a.summary.stats.clone(), b.summary.stats.clone()) else {
        return Ok(None);
    };
    // Messages outside chunks would be invisible to an indexed reader of the joined file: such a
    // file is re-encoded (into chunks) instead.
    let unindexed = |stats: &records::Statistics, summary: &mcap::Summary| {
        stats.message_count > 0 && summary.chunk_indexes.is_empty()
    };
    if overlap || unindexed(&stats_a, &a.summary) || unindexed(&stats_b, &b.summary) {
        return Ok(None);
    }
    // Every offset of `b` moves by where its records land.
    let (from, to) = (b.header_end, a.sections.data_end);
    let moved = |offset: u64| -> Result<u64, RecordingError> {
        offset
            .checked_sub(from)
            .and_then(|o| o.checked_add(to))
            .ok_or_else(|| {
                RecordingError::new(other, format!("corrupt: an index points at byte {offset}"))
            })
    };

    // Named as the recording writer's partial files are, so a run started later removes it
    // if this process is killed before it is renamed.
    let mut tmp = Temporary::beside(recording, "splice.partial")?;
    let file = std::fs::File::create(tmp.path()).map_err(|e| {
        RecordingError::new(
            recording,
            format!("cannot create {}: {e}", tmp.path().display()),
        )
    })?;
    let mut out = Out {
        path: recording,
        writer: BufWriter::with_capacity(1 << 20, file),
        at: 0,
        crc: crc32fast::Hasher::new(),
    };
    a.copy_data(0, &mut out)?;
    b.copy_data(from, &mut out)?;
    let data_crc = core::mem::take(&mut out.crc).finalize();
    out.typed(
        op::DATA_END,
        &records::DataEnd {
            data_section_crc: data_crc,
        },
    )?;
    // The summary section's CRC starts after the data-end record.
    out.crc = crc32fast::Hasher::new();

    // The summary section, in the order the `mcap` writer uses; ids ascending (the summaries
    // are hash maps), so the same inputs give the same bytes.
    let summary_start = out.at;
    let mut groups: Vec<records::SummaryOffset> = Vec::new();
    let mut group = |out: &mut Out, opcode: u8, start: u64| {
        if out.at > start {
            groups.push(records::SummaryOffset {
                group_opcode: opcode,
                group_start: start,
                group_length: out.at - start,
            });
        }
    };
    let schemas: BTreeMap<u16, _> = (a.summary.schemas.iter().chain(&b.summary.schemas))
        .map(|(&id, s)| (id, s))
        .collect();
    let start = out.at;
    for (&id, s) in &schemas {
        let mut body = std::io::Cursor::new(Vec::new());
        records::SchemaHeader {
            id,
            name: s.name.clone(),
            encoding: s.encoding.clone(),
        }
        .write_le(&mut body)
        .map_err(|e| RecordingError::new(recording, format!("cannot encode a schema: {e}")))?;
        let mut body = body.into_inner();
        body.extend_from_slice(&(s.data.len() as u32).to_le_bytes());
        body.extend_from_slice(&s.data);
        out.record(op::SCHEMA, &body)?;
    }
    group(&mut out, op::SCHEMA, start);
    let channels: BTreeMap<u16, _> = (a.summary.channels.iter().chain(&b.summary.channels))
        .map(|(&id, c)| (id, c))
        .collect();
    let start = out.at;
    for (&id, c) in &channels {
        let channel = records::Channel {
            id,
            schema_id: c.schema.as_ref().map_or(0, |s| s.id),
            topic: c.topic.clone(),
            message_encoding: c.message_encoding.clone(),
            metadata: c.metadata.clone(),
        };
        out.typed(op::CHANNEL, &channel)?;
    }
    group(&mut out, op::CHANNEL, start);
    let start = out.at;
    out.typed(
        op::STATISTICS,
        &joined(&stats_a, &stats_b, schemas.len(), channels.len()),
    )?;
    group(&mut out, op::STATISTICS, start);
    let start = out.at;
    indexes(
        &mut out,
        op::CHUNK_INDEX,
        &a.summary.chunk_indexes,
        &b.summary.chunk_indexes,
        |c| {
            let mut c = c.clone();
            c.chunk_start_offset = moved(c.chunk_start_offset)?;
            for offset in c.message_index_offsets.values_mut() {
                *offset = moved(*offset)?;
            }
            Ok(c)
        },
    )?;
    group(&mut out, op::CHUNK_INDEX, start);
    let start = out.at;
    indexes(
        &mut out,
        op::ATTACHMENT_INDEX,
        &a.summary.attachment_indexes,
        &b.summary.attachment_indexes,
        |i| {
            Ok(records::AttachmentIndex {
                offset: moved(i.offset)?,
                ..i.clone()
            })
        },
    )?;
    group(&mut out, op::ATTACHMENT_INDEX, start);
    let start = out.at;
    indexes(
        &mut out,
        op::METADATA_INDEX,
        &a.summary.metadata_indexes,
        &b.summary.metadata_indexes,
        |i| {
            Ok(records::MetadataIndex {
                offset: moved(i.offset)?,
                ..i.clone()
            })
        },
    )?;
    group(&mut out, op::METADATA_INDEX, start);
    let summary_offset_start = out.at;
    for g in &groups {
        out.typed(op::SUMMARY_OFFSET, g)?;
    }
    // The footer's CRC covers the summary section up to its own field.
    out.put(&[op::FOOTER])?;
    out.put(&20u64.to_le_bytes())?;
    out.put(&summary_start.to_le_bytes())?;
    out.put(&summary_offset_start.to_le_bytes())?;
    let summary_crc = core::mem::take(&mut out.crc).finalize();
    out.put(&summary_crc.to_le_bytes())?;
    out.put(MAGIC)?;
    let file = out
        .writer
        .into_inner()
        .map_err(|e| RecordingError::new(recording, format!("cannot write: {}", e.error())))?;
    file.sync_all()
        .map_err(|e| RecordingError::new(recording, format!("cannot sync: {e}")))?;
    drop(file);
    tmp.place(recording)?;
    Ok(Some(stats_b.message_count))
}

/// One kind of index record: the recording's as they are, then the other file's `moved` to where
/// its records now are.
fn indexes<T>(
    out: &mut Out,
    opcode: u8,
    first: &[T],
    second: &[T],
    moved: impl Fn(&T) -> Result<T, RecordingError>,
) -> Result<(), RecordingError>
where
    T: for<'b> binrw::BinWrite<Args<'b> = ()>,
{
    for i in first {
        out.typed(opcode, i)?;
    }
    for i in second {
        out.typed(opcode, &moved(i)?)?;
    }
    Ok(())
}

/// The statistics of two joined files (their schemas and channels distinct).
fn joined(
    a: &records::Statistics,
    b: &records::Statistics,
    schemas: usize,
    channels: usize,
) -> records::Statistics {
    let times = |s: &records::Statistics| {
        (s.message_count > 0).then_some((s.message_start_time, s.message_end_time))
    };
    let (start, end) = match (times(a), times(b)) {
        (Some(x), Some(y)) => (x.0.min(y.0), x.1.max(y.1)),
        (Some(t), None) | (None, Some(t)) => t,
        (None, None) => (0, 0),
    };
    records::Statistics {
        message_count: a.message_count + b.message_count,
        schema_count: schemas as u16,
        channel_count: channels as u32,
        attachment_count: a.attachment_count + b.attachment_count,
        metadata_count: a.metadata_count + b.metadata_count,
        chunk_count: a.chunk_count + b.chunk_count,
        message_start_time: start,
        message_end_time: end,
        channel_message_counts: a
            .channel_message_counts
            .iter()
            .chain(&b.channel_message_counts)
            .map(|(&k, &v)| (k, v))
            .collect(),
    }
}
