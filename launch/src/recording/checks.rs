//! The full verification of a recording's messages, in one pass over them ([`walk`]): each
//! channel's checks are one step ([`Walk::model`], [`Walk::unions`], [`Walk::splits`] with
//! [`Walk::split_event`], [`Walk::evolution`]), then the contract version and the file order.

use super::channel::KINDS;
use super::codec::Decoded;
use super::error::RecordingError;
use super::membership::Membership;
use super::message::{Item, Preloaded, RawItem};
use common::UnionId;
use common::payload::{
    CONTRACT_VERSION, EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, ModelHeader, ModelMass,
    Position, SplitBatchHeader, SplitEvent, UnionsHeader,
};
use std::path::Path;

/// What the walk over a recording's messages found: the figures a [`super::Recording`] keeps.
#[derive(Debug, Default)]
pub(super) struct Findings {
    /// The model header.
    pub(super) model: ModelHeader,
    /// The model's masses.
    pub(super) masses: Vec<ModelMass>,
    /// A resumed recording's starting union membership.
    pub(super) unions_snapshot: Option<(UnionsHeader, Vec<UnionId>)>,
    /// Split events, counted from the snapshot's for a resumed recording.
    pub(super) split_events: u64,
    /// The end-of-run split batch is recorded.
    pub(super) has_end_split_batch: bool,
    /// Evolution samples flagged as frames.
    pub(super) frames: u64,
    /// The last evolution sample carries [`FLAG_END_OF_RUN`].
    pub(super) ends_with_end_of_run: bool,
    /// Every split batch and evolution sample, decoded, when asked to preload.
    pub(super) preloaded: Option<Vec<Preloaded>>,
    /// Log time of the first and last message, ns.
    pub(super) time_range: (u64, u64),
    /// Step of the first and last evolution sample.
    pub(super) step_range: (u64, u64),
    /// Messages per channel ([`super::Kind::ALL`] order).
    pub(super) messages: [u64; KINDS],
    /// Message bytes per channel ([`super::Kind::ALL`] order).
    pub(super) message_bytes: [u64; KINDS],
}

/// Walks every message once, checking layout, versions, order and sequences, and that every split
/// event fits the union membership so far; hands each message to `each` first (in file order).
/// With `preload`, the split batches and evolution samples are decoded into memory on the way.
pub(super) fn walk(
    path: &Path,
    messages: impl Iterator<Item = Result<RawItem<'static>, String>>,
    preload: bool,
    each: &mut dyn FnMut(&RawItem<'_>) -> Result<(), RecordingError>,
) -> Result<Findings, RecordingError> {
    let mut walk = Walk {
        preload,
        ..Walk::default()
    };
    for (index, item) in (0u64..).zip(messages) {
        let item = item.map_err(|e| {
            RecordingError::new(path, format!("corrupt after message {index}: {e}"))
        })?;
        each(&item)?;
        walk.message(index, &item).map_err(|what| {
            RecordingError::new(
                path,
                format!("message {index} ({}): {what}", item.kind.topic()),
            )
        })?;
    }
    walk.finish(path)
}

/// The state of the walk between two messages.
#[derive(Debug, Default)]
struct Walk {
    /// Decode the samples into memory on the way.
    preload: bool,
    /// The model header, once its message is read.
    model: Option<ModelHeader>,
    /// The union of every mass so far.
    unions: Membership,
    /// The sequence number the next split event must have.
    next_sequence: u64,
    /// The order key `(step, rank)` of the last message (rank: 0 split batch, 1 evolution
    /// sample, 2 the end-of-run split batch).
    last_key: (u64, u8),
    /// Step of the first evolution sample.
    first_evolution: Option<u64>,
    /// Step of the last evolution sample.
    last_step: u64,
    /// The end-of-run split batch is read: nothing may follow it.
    ended: bool,
    /// Log time of the first and last message, ns.
    times: Option<(u64, u64)>,
    /// The decoded samples, when preloading.
    preloaded: Vec<Preloaded>,
    /// What is found so far.
    found: Findings,
}

impl Walk {
    /// Checks message `index`; the error says what is wrong with it.
    fn message(&mut self, index: u64, item: &RawItem<'_>) -> Result<(), String> {
        if self.ended {
            return Err(
                "comes after the end-of-run split batch, which must be the last message".into(),
            );
        }
        self.times = Some(match self.times {
            None => (item.log_time, item.log_time),
            Some((a, b)) => (a.min(item.log_time), b.max(item.log_time)),
        });
        let (version, key) = match item.decode()? {
            Item::Model(d) => self.model(index, &d)?,
            Item::Unions(d) => self.unions(index, &d)?,
            Item::Splits(d) => self.splits(&d)?,
            Item::Evolution(d) => self.evolution(&d)?,
        };
        if version != CONTRACT_VERSION {
            return Err(format!(
                "contract version {version}, this build speaks {CONTRACT_VERSION}"
            ));
        }
        self.order(key)?;
        self.found.messages[item.kind.index()] += 1;
        self.found.message_bytes[item.kind.index()] += item.data.len() as u64;
        Ok(())
    }

    /// The model: exactly one, first, its counts and time step consistent. Returns its contract
    /// version and order key.
    fn model(
        &mut self,
        index: u64,
        d: &Decoded<'_, ModelHeader, ModelMass>,
    ) -> Result<(u32, (u64, u8)), String> {
        if self.model.is_some() || index != 0 {
            return Err("a recording has exactly one model message, first".into());
        }
        let h = d.header;
        if h.mass_count as usize != d.len() || h.entity_count as usize * 8 != d.len() {
            return Err(format!(
                "header says {} masses and {} entities, payload has {} masses",
                h.mass_count,
                h.entity_count,
                d.len()
            ));
        }
        if !(h.time_step.is_finite() && h.time_step > 0.0) || h.steps_per_frame == 0 {
            return Err(format!(
                "time step {} s and {} steps per frame: expected positive values",
                h.time_step, h.steps_per_frame
            ));
        }
        let masses = d.to_vec();
        self.unions = Membership::new(masses.iter().map(|m| m.initial_union).collect()).map_err(
            |(m, u)| {
                format!(
                    "mass {m} is in union {u} at rest, which is not a mass of itself at or below it"
                )
            },
        )?;
        self.model = Some(h);
        self.found.masses = masses;
        Ok((h.contract_version, (0, 0)))
    }

    /// A resumed recording's unions snapshot: one, right after the model, every union named by
    /// its smallest mass. The split events go on from its count.
    fn unions(
        &mut self,
        index: u64,
        d: &Decoded<'_, UnionsHeader, UnionId>,
    ) -> Result<(u32, (u64, u8)), String> {
        let h = d.header;
        let Some(m) = self.model else {
            return Err("comes before the model".into());
        };
        if index != 1 {
            return Err(
                "a resumed recording has exactly one unions snapshot, right after the model".into(),
            );
        }
        if h.mass_count != m.mass_count || d.len() != m.mass_count as usize {
            return Err(format!(
                "header says {} masses, payload has {}, the model has {}",
                h.mass_count,
                d.len(),
                m.mass_count
            ));
        }
        let snapshot = d.to_vec();
        // Every union is named by its smallest mass, which is in it.
        self.unions = Membership::new(snapshot.clone()).map_err(|(i, u)| {
            format!("mass {i} is in union {u}, which is not a mass of itself at or below it")
        })?;
        self.next_sequence = h.split_events;
        self.found.split_events = self.next_sequence;
        self.found.unions_snapshot = Some((h, snapshot));
        Ok((h.contract_version, (h.step, 0)))
    }

    /// A split batch: after the model, its count whole, its sequence following on, every event
    /// fitting the membership so far ([`Walk::split_event`]).
    fn splits(
        &mut self,
        d: &Decoded<'_, SplitBatchHeader, SplitEvent>,
    ) -> Result<(u32, (u64, u8)), String> {
        let h = d.header;
        let Some(model) = self.model else {
            return Err("comes before the model".into());
        };
        if h.event_count as usize != d.len() {
            return Err(format!(
                "header says {} events, payload has {}",
                h.event_count,
                d.len()
            ));
        }
        if h.first_sequence != self.next_sequence {
            return Err(format!(
                "first sequence {}, expected {} (events missing)",
                h.first_sequence, self.next_sequence
            ));
        }
        for i in 0..d.len() {
            self.split_event(&h, i, &d.get(i), model.mass_count)?;
        }
        self.next_sequence += d.len() as u64;
        self.found.split_events = self.next_sequence;
        if self.preload {
            self.preloaded.push(Preloaded::Splits(h, d.to_vec()));
        }
        let end = h.flags & FLAG_END_OF_RUN != 0;
        if end {
            self.ended = true;
            self.found.has_end_split_batch = true;
        }
        Ok((h.contract_version, (h.step, if end { 2 } else { 0 })))
    }

    /// Event `i` of batch `h`: its sequence and step, its masses (ascending from the union's id,
    /// of a model of `masses` masses), and a union that exists as the membership so far says;
    /// then applies it.
    fn split_event(
        &mut self,
        h: &SplitBatchHeader,
        i: usize,
        e: &SplitEvent,
        masses: u32,
    ) -> Result<(), String> {
        let expected = self.next_sequence + i as u64;
        if e.sequence != expected || e.step != h.step {
            return Err(format!(
                "event {i} has sequence {} and step {}, expected {expected} and {}",
                e.sequence, e.step, h.step
            ));
        }
        if e.mass_count == 0 || e.mass_count > 8 {
            return Err(format!(
                "event {} lists {} masses",
                e.sequence, e.mass_count
            ));
        }
        if let Some(m) = e.masses().iter().find(|m| m.0 >= masses) {
            return Err(format!(
                "event {} names mass {m}, the model has {masses}",
                e.sequence
            ));
        }
        // The event must split a union that exists, as the membership so far says.
        let ms = e.masses();
        if ms[0].0 != e.union.0 || ms.windows(2).any(|w| w[0] >= w[1]) {
            return Err(format!(
                "event {}: masses must be ascending from the union's id {}",
                e.sequence, e.union
            ));
        }
        let unions = self.unions.union_of();
        if let Some(m) = ms.iter().find(|m| unions[m.index()] != e.union) {
            return Err(format!(
                "event {} splits union {}, but mass {m} is in union {} by then",
                e.sequence,
                e.union,
                unions[m.index()]
            ));
        }
        if let Some(p) = e.parts().iter().find(|&&p| p >= 8) {
            return Err(format!(
                "event {} names part {p}, expected 0..8",
                e.sequence
            ));
        }
        self.unions.apply(e);
        Ok(())
    }

    /// An evolution sample: after the model, of its mass count (one position per mass, or per
    /// union as the membership so far says), counting the split events recorded so far, and not
    /// after the end-of-run sample.
    fn evolution(
        &mut self,
        d: &Decoded<'_, EvolutionHeader, Position>,
    ) -> Result<(u32, (u64, u8)), String> {
        let h = d.header;
        let Some(m) = self.model else {
            return Err("comes before the model".into());
        };
        let per_union = d.len() == self.unions.unions() && d.len() != m.mass_count as usize;
        if h.mass_count != m.mass_count || !(d.len() == m.mass_count as usize || per_union) {
            return Err(format!(
                "header says {} masses, payload has {} positions, the model has {} masses in {} unions by then",
                h.mass_count,
                d.len(),
                m.mass_count,
                self.unions.unions()
            ));
        }
        if h.split_events != self.next_sequence {
            return Err(format!(
                "step {} says {} split events, the recording holds {} by then",
                h.step, h.split_events, self.next_sequence
            ));
        }
        if self.found.ends_with_end_of_run {
            return Err("comes after the end-of-run evolution sample".into());
        }
        self.first_evolution.get_or_insert(h.step);
        self.last_step = h.step;
        if h.flags & FLAG_FRAME != 0 {
            self.found.frames += 1;
        }
        self.found.ends_with_end_of_run = h.flags & FLAG_END_OF_RUN != 0;
        if self.preload {
            // As stored: a per-union sample is expanded when it is replayed.
            self.preloaded.push(Preloaded::Evolution(h, d.to_vec()));
        }
        Ok((h.contract_version, (h.step, 1)))
    }

    /// File order: steps ascending, split batches before the evolution sample of their step.
    fn order(&mut self, key: (u64, u8)) -> Result<(), String> {
        if key < self.last_key {
            return Err(format!(
                "out of order: step {} after step {} (expected steps ascending, split batches before the evolution sample of their step)",
                key.0, self.last_key.0
            ));
        }
        self.last_key = key;
        Ok(())
    }

    /// What the walk found; a recording without a model is refused.
    fn finish(self, path: &Path) -> Result<Findings, RecordingError> {
        let Some(model) = self.model else {
            return Err(RecordingError::new(path, "holds no model message"));
        };
        Ok(Findings {
            model,
            preloaded: self.preload.then_some(self.preloaded),
            time_range: self.times.unwrap_or((0, 0)),
            step_range: (self.first_evolution.unwrap_or(0), self.last_step),
            ..self.found
        })
    }
}
