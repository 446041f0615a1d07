//! Deterministic, verifiable content for every stream of
//! the contract, so a reader in another process can check every byte it receives.
//!
//! Sample `k` of a stream carries `k` in its header (step, seed or sequence) and its element `i` is a
//! pure function of `(k, i)`; [`Probe`] implements this for each stream.

use common::ids::{EntityId, FragmentId, MassId, UnionId, VertexId};
use common::payload::*;
use common::stream::*;

/// A stream whose samples can be generated and checked from `(k, i)`.
pub trait Probe: StreamSpec {
    /// The header of sample `k` with `len` elements.
    fn header(k: u64, len: usize, end: bool) -> Self::Header;
    /// The `k` a header carries.
    fn key(h: &Self::Header) -> u64;
    /// Whether a header ends the stream.
    fn is_end(h: &Self::Header) -> bool;
    /// Element `i` of sample `k`.
    fn element(k: u64, i: usize) -> Self::Payload;
    /// Whether two elements are equal byte for byte.
    fn same(a: &Self::Payload, b: &Self::Payload) -> bool;
}

/// A 32-bit mix of `(k, i)` (splitmix64's finaliser).
pub fn mix(k: u64, i: usize) -> u32 {
    let z = k.wrapping_mul(common::random::GAMMA) ^ (i as u64).wrapping_add(0x632b_e59b);
    common::random::finalise(z) as u32
}

fn end_flag(end: bool) -> u32 {
    if end { FLAG_END_OF_RUN } else { 0 }
}

impl Probe for EvolutionStream {
    fn header(k: u64, len: usize, end: bool) -> EvolutionHeader {
        EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: len as u32,
            step: k,
            sim_time: k as f64 / 1050.0,
            split_events: k * 3,
            flags: FLAG_FRAME | end_flag(end),
            reserved: 0,
        }
    }
    fn key(h: &EvolutionHeader) -> u64 {
        h.step
    }
    fn is_end(h: &EvolutionHeader) -> bool {
        h.flags & FLAG_END_OF_RUN != 0
    }
    fn element(k: u64, i: usize) -> Position {
        let m = mix(k, i);
        Position::new(i as f32, k as f32, f32::from_bits(m & 0x3fff_ffff))
    }
    fn same(a: &Position, b: &Position) -> bool {
        a.x.to_bits() == b.x.to_bits()
            && a.y.to_bits() == b.y.to_bits()
            && a.z.to_bits() == b.z.to_bits()
    }
}

impl Probe for ModelStream {
    fn header(k: u64, len: usize, end: bool) -> ModelHeader {
        ModelHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: len as u32,
            entity_count: len.div_ceil(8) as u32,
            union_count: len as u32,
            time_step: 1.0 / 1050.0,
            steps_per_frame: 21,
            edge_length: 0.01,
            seed: k,
            scenario_digest: [k as u8; 32],
            flags: end_flag(end),
            reserved: 0,
        }
    }
    fn key(h: &ModelHeader) -> u64 {
        h.seed
    }
    fn is_end(h: &ModelHeader) -> bool {
        h.flags & FLAG_END_OF_RUN != 0
    }
    fn element(k: u64, i: usize) -> ModelMass {
        let m = mix(k, i);
        ModelMass {
            rest: Position::new(i as f32 * 0.01, m as f32, -(k as f32)),
            entity: EntityId((i / 8) as u32),
            corner: (i % 8) as u32,
            initial_union: UnionId(m),
        }
    }
    fn same(a: &ModelMass, b: &ModelMass) -> bool {
        EvolutionStream::same(&a.rest, &b.rest)
            && (a.entity, a.corner, a.initial_union) == (b.entity, b.corner, b.initial_union)
    }
}

impl Probe for SplitStream {
    fn header(k: u64, len: usize, end: bool) -> SplitBatchHeader {
        SplitBatchHeader {
            contract_version: CONTRACT_VERSION,
            event_count: len as u32,
            first_sequence: k * len as u64,
            step: k,
            flags: end_flag(end),
            reserved: 0,
        }
    }
    fn key(h: &SplitBatchHeader) -> u64 {
        h.step
    }
    fn is_end(h: &SplitBatchHeader) -> bool {
        h.flags & FLAG_END_OF_RUN != 0
    }
    fn element(k: u64, i: usize) -> SplitEvent {
        let m = mix(k, i);
        let count = 2 + (m % 7);
        let mut e = SplitEvent {
            sequence: 0,
            step: k,
            union: UnionId(m),
            mass_count: count,
            masses: [MassId(0); 8],
            parts: [0; 8],
        };
        for j in 0..count as usize {
            e.masses[j] = MassId(m.wrapping_add(j as u32));
            e.parts[j] = ((m >> j) & 1) as u8;
        }
        e
    }
    fn same(a: &SplitEvent, b: &SplitEvent) -> bool {
        // The writer stamps `sequence`; the rest is content.
        (a.step, a.union, a.mass_count, a.masses, a.parts)
            == (b.step, b.union, b.mass_count, b.masses, b.parts)
    }
}

impl Probe for UnionsStream {
    fn header(k: u64, len: usize, end: bool) -> UnionsHeader {
        UnionsHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: len as u32,
            step: k,
            split_events: k,
            flags: end_flag(end),
            reserved: 0,
        }
    }
    fn key(h: &UnionsHeader) -> u64 {
        h.step
    }
    fn is_end(h: &UnionsHeader) -> bool {
        h.flags & FLAG_END_OF_RUN != 0
    }
    fn element(k: u64, i: usize) -> UnionId {
        UnionId(mix(k, i))
    }
    fn same(a: &UnionId, b: &UnionId) -> bool {
        a == b
    }
}

impl Probe for TopologyStream {
    fn header(k: u64, len: usize, end: bool) -> TopologyHeader {
        TopologyHeader {
            contract_version: CONTRACT_VERSION,
            face_count: len as u32,
            split_events: k,
            step: k,
            fragment_count: 1,
            flags: end_flag(end),
        }
    }
    fn key(h: &TopologyHeader) -> u64 {
        h.step
    }
    fn is_end(h: &TopologyHeader) -> bool {
        h.flags & FLAG_END_OF_RUN != 0
    }
    fn element(k: u64, i: usize) -> BoundaryFace {
        let m = mix(k, i);
        BoundaryFace {
            masses: [MassId(m), MassId(m ^ 1), MassId(m ^ 2), MassId(m ^ 3)],
            vertices: [
                VertexId(m >> 1),
                VertexId(m >> 2),
                VertexId(m >> 3),
                VertexId(m >> 4),
            ],
            entity: EntityId(i as u32),
            fragment: FragmentId(k as u32),
            face: (m % 6) as u8,
            kind: (m & 1) as u8,
            reserved: [0; 2],
        }
    }
    fn same(a: &BoundaryFace, b: &BoundaryFace) -> bool {
        a == b
    }
}

impl Probe for FrameAckStream {
    fn header(k: u64, _len: usize, end: bool) -> FrameAck {
        FrameAck {
            contract_version: CONTRACT_VERSION,
            flags: end_flag(end),
            step: k,
        }
    }
    fn key(h: &FrameAck) -> u64 {
        h.step
    }
    fn is_end(h: &FrameAck) -> bool {
        h.flags & FLAG_END_OF_RUN != 0
    }
    fn element(k: u64, i: usize) -> u8 {
        mix(k, i) as u8
    }
    fn same(a: &u8, b: &u8) -> bool {
        a == b
    }
}
