//! A recording's own channels: their topics, [`Kind`], the schema text that describes each
//! message layout, and the log time of a step.

use common::payload::CONTRACT_VERSION;

/// Message encoding of the model, split and unions channels: the stream's header and payload as
/// they sit in shared memory.
pub const MESSAGE_ENCODING: &str = "fracture-raw-v1";
/// Message encoding of the evolution channel: [`MESSAGE_ENCODING`]'s, or the per-union form of
/// the payload (one position per union; see [`super::membership`]), told apart by its length.
pub const EVOLUTION_ENCODING: &str = "fracture-evolution-v2";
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

    /// The message encoding the channel is written with.
    pub const fn message_encoding(self) -> &'static str {
        match self {
            Kind::Evolution => EVOLUTION_ENCODING,
            _ => MESSAGE_ENCODING,
        }
    }

    /// Whether a channel of this kind written with `encoding` can be read (the evolution channel
    /// of a recording made before the per-union form says [`MESSAGE_ENCODING`]).
    pub fn reads(self, encoding: &str) -> bool {
        encoding == self.message_encoding()
            || (self == Kind::Evolution && encoding == MESSAGE_ENCODING)
    }

    /// The channel of a topic.
    pub fn from_topic(topic: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.topic() == topic)
    }

    pub(super) fn index(self) -> usize {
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
            "mass_count × fracture::Position, 12 bytes: x, y, z f32 (m), indexed by mass id; or, \
             where every mass is bit for bit at its union's position, one Position per union, in \
             ascending union id (the payload is shorter than mass_count positions). A mass's union \
             follows from the model's initial_union (or a resumed recording's unions snapshot) and \
             every split event before the sample",
        ),
        Kind::Unions => (
            "fracture::UnionsHeader, 32 bytes: contract_version u32, mass_count u32, step u64, \
             split_events u64 (events the snapshot reflects), flags u32, reserved u32",
            "mass_count × u32: the union of each mass (its smallest mass id), indexed by mass id",
        ),
    };
    format!(
        "{}: message encoding {}: the header's bytes then the payload's, \
         little-endian, no padding (contract version {CONTRACT_VERSION}).\nheader: {header}\n\
         payload: {element}\n",
        kind.schema_name(),
        kind.message_encoding()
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
