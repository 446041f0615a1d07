//! The wire form of the stream contract's `#[repr(C)]` types: [`Wire`] for each header and
//! element, and [`encode`] / [`decode`] for a whole message (header, then payload elements).

use common::payload::{
    EvolutionHeader, ModelHeader, ModelMass, Position, SplitBatchHeader, SplitEvent, UnionsHeader,
};
use common::{EntityId, MassId, UnionId};

/// A `#[repr(C)]` contract type with its little-endian wire form.
pub trait Wire: Sized + Copy {
    /// Bytes of one value (its `size_of`).
    const SIZE: usize;
    /// Appends the value's bytes.
    fn put(&self, out: &mut Vec<u8>);
    /// Reads a value from the first [`Wire::SIZE`] bytes of `b` (`b` must be at least that long).
    fn get(b: &[u8]) -> Self;
}

pub(super) fn u32_at(b: &[u8], o: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[o..o + 4]);
    u32::from_le_bytes(a)
}

pub(super) fn u64_at(b: &[u8], o: usize) -> u64 {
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
