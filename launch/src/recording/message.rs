//! One message of a recording as it streams from the file ([`RawItem`]), decoded by channel
//! ([`Item`]) or as a replayed sample ([`Sample`]).

use super::channel::Kind;
use super::codec::{Decoded, decode};
use common::UnionId;
use common::payload::{
    EvolutionHeader, ModelHeader, ModelMass, Position, SplitBatchHeader, SplitEvent, UnionsHeader,
};
use std::borrow::Cow;

/// A split batch or an evolution sample decoded at verification and kept in memory.
#[derive(Debug)]
pub(super) enum Preloaded {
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

/// Largest record the readers accept: a corrupt length field gives an error, not an allocation
/// of its size. Far above any chunk the writers make ([`super::CHUNK_SIZE`], or one evolution message).
const RECORD_LENGTH_LIMIT: usize = 1 << 30;

/// Streams the messages of an MCAP file with their channels; chunk CRCs checked.
pub(super) fn mcap_messages<R: std::io::Read>(source: R) -> mcap::io::MessageReader<R> {
    mcap_messages_with(source, false)
}

/// [`mcap_messages`]; with `cut`, `source` may end at any record boundary of the data section
/// (no footer or end magic expected).
fn mcap_messages_with<R: std::io::Read>(source: R, cut: bool) -> mcap::io::MessageReader<R> {
    mcap::io::MessageReader::new_with_options(
        source,
        mcap::sans_io::LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_skip_end_magic(cut)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    )
}

/// Where the records a reader of the recording's own channels needs end: after the last chunk
/// that holds one of its messages. The chunks after it hold only foreign channels (the scene that
/// [`super::add_scene`] appends), which a replay never reads, so they are not decompressed (their
/// bytes are covered by the data section's CRC, which [`super::Recording::open`] checks). `None`
/// (read the whole file) when no chunk index names one of its channels.
pub(super) fn own_records_end(summary: &mcap::Summary) -> Option<u64> {
    let own: Vec<u16> = summary
        .channels
        .iter()
        .filter(|(_, c)| Kind::from_topic(&c.topic).is_some())
        .map(|(&id, _)| id)
        .collect();
    // No chunk of its own (its messages outside chunks, say): the whole file.
    summary
        .chunk_indexes
        .iter()
        .filter(|c| c.message_index_offsets.keys().any(|id| own.contains(id)))
        .map(|c| c.chunk_start_offset + c.chunk_length)
        .max()
}

/// Every message of the recording `source` streams, with its channel; with `end`, only the
/// records before that byte ([`own_records_end`]).
pub(super) fn raw_messages<R: std::io::Read>(
    source: R,
    end: Option<u64>,
) -> impl Iterator<Item = Result<RawItem<'static>, String>> {
    let reader = match end {
        Some(end) => mcap_messages_with(std::io::Read::take(source, end), true),
        None => mcap_messages_with(std::io::Read::take(source, u64::MAX), false),
    };
    reader.filter_map(|m| {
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
