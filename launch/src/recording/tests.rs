//! The wire forms, the manifest and the log times, against their layouts.

use super::*;
use common::payload::{
    CONTRACT_VERSION, EvolutionHeader, FLAG_FRAME, ModelHeader, ModelMass, Position,
    SplitBatchHeader, SplitEvent,
};
use common::{EntityId, MassId, UnionId};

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

/// A recording file under the system's temporary folder, removed when dropped (also when the test
/// fails).
struct TempFile(std::path::PathBuf);

impl TempFile {
    fn new(name: &str) -> Self {
        Self(std::env::temp_dir().join(format!("launch-{}-{name}.mcap", std::process::id())))
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Two entities side by side along x: 16 masses, the 4 pairs across the shared face in one
/// union each (entity 1's corner `c` with entity 0's corner `c + 1`), so 12 unions.
fn two_entities() -> (ModelHeader, Vec<ModelMass>) {
    let masses: Vec<ModelMass> = (0..16u32)
        .map(|m| {
            let (e, c) = (m / 8, m % 8);
            let joined = e == 1 && c % 2 == 0;
            ModelMass {
                rest: Position::new((e + c % 2) as f32, ((c / 2) % 2) as f32, (c / 4) as f32),
                entity: EntityId(e),
                corner: c,
                initial_union: UnionId(if joined { c + 1 } else { m }),
            }
        })
        .collect();
    let h = ModelHeader {
        contract_version: CONTRACT_VERSION,
        mass_count: 16,
        entity_count: 2,
        union_count: 12,
        time_step: 1.0 / 1050.0,
        steps_per_frame: 1,
        edge_length: 1.0,
        ..Default::default()
    };
    (h, masses)
}

fn evolution_header(step: u64, split_events: u64) -> EvolutionHeader {
    EvolutionHeader {
        contract_version: CONTRACT_VERSION,
        mass_count: 16,
        step,
        sim_time: step as f64 / 1050.0,
        split_events,
        flags: FLAG_FRAME,
        reserved: 0,
    }
}

/// Every mass at a position of its union's own (bit for bit the same within a union).
fn at_unions(union_of: &[u32], step: u64) -> Vec<Position> {
    union_of
        .iter()
        .map(|&u| Position::new(u as f32 * 0.5, step as f32, -(u as f32)))
        .collect()
}

#[test]
fn samples_at_their_unions_positions_are_stored_per_union_and_read_back_per_mass() {
    let file = TempFile::new("per-union");
    let (model, masses) = two_entities();
    let dt = model.time_step;
    let mut union_of: Vec<u32> = masses.iter().map(|m| m.initial_union.0).collect();
    let mut w = RecordingWriter::create(&file.0).unwrap();
    w.model(&model, masses.iter().copied()).unwrap();
    let mut sent = Vec::new();
    let first = at_unions(&union_of, 0);
    w.evolution(&evolution_header(0, 0), &first, dt).unwrap();
    sent.push(first);
    // Step 1: the union {1, 8} splits.
    let mut e = SplitEvent {
        sequence: 0,
        step: 1,
        union: UnionId(1),
        mass_count: 2,
        ..Default::default()
    };
    e.masses[0] = MassId(1);
    e.masses[1] = MassId(8);
    e.parts[1] = 1;
    let batch = SplitBatchHeader {
        contract_version: CONTRACT_VERSION,
        event_count: 1,
        first_sequence: 0,
        step: 1,
        flags: FLAG_FRAME,
        reserved: 0,
    };
    w.splits(&batch, &[e], dt).unwrap();
    union_of[8] = 8;
    let second = at_unions(&union_of, 1);
    w.evolution(&evolution_header(1, 1), &second, dt).unwrap();
    sent.push(second);
    // Step 2: one mass (10, in union 3) off its union's position by one ulp: stored as sent.
    let mut third = at_unions(&union_of, 2);
    third[10].x = f32::from_bits(third[10].x.to_bits() + 1);
    w.evolution(&evolution_header(2, 1), &third, dt).unwrap();
    sent.push(third);
    assert_eq!(w.per_union_samples(), 2);
    // 12 and 13 positions for the first two, 16 for the third.
    assert_eq!(
        w.message_bytes()[Kind::Evolution.index()],
        3 * 40 + (12 + 13 + 16) * 12
    );
    let manifest = Manifest {
        complete: true,
        contract_version: CONTRACT_VERSION,
        time_step: dt,
        steps_per_frame: 1,
        mass_count: 16,
        entity_count: 2,
        ..Default::default()
    };
    w.finish(&manifest).unwrap();
    // Read back, from memory and from the file again: every mass's position, bit for bit.
    for budget in [PRELOAD_BUDGET, 0] {
        let r = Recording::open_with_budget(&file.0, budget).unwrap();
        assert_eq!(r.is_preloaded(), budget > 0);
        assert_eq!(
            r.channels[Kind::Evolution.index()].message_encoding,
            EVOLUTION_ENCODING
        );
        let read: Vec<Vec<Position>> = r
            .samples()
            .filter_map(|s| match s.unwrap() {
                Sample::Evolution(_, x) => Some(x.into_owned()),
                Sample::Splits(..) => None,
            })
            .collect();
        let bits = |v: &[Vec<Position>]| -> Vec<Vec<[u32; 3]>> {
            v.iter()
                .map(|x| {
                    x.iter()
                        .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
                        .collect()
                })
                .collect()
        };
        assert_eq!(bits(&read), bits(&sent));
    }
}

#[test]
fn a_per_union_sample_of_the_wrong_length_is_refused() {
    // One position short of the 12 unions, and one more than them.
    for positions in [11, 13] {
        let file = TempFile::new(&format!("short-{positions}"));
        let (model, masses) = two_entities();
        let mut w = RecordingWriter::create(&file.0).unwrap();
        w.model(&model, masses.iter().copied()).unwrap();
        let mut b = Vec::new();
        encode(
            &evolution_header(0, 0),
            &vec![Position::default(); positions],
            &mut b,
        );
        w.raw(Kind::Evolution, 0, &b).unwrap();
        w.finish(&Manifest {
            contract_version: CONTRACT_VERSION,
            ..Default::default()
        })
        .unwrap();
        let e = Recording::open(&file.0).unwrap_err().to_string();
        assert!(
            e.contains(&format!("payload has {positions} positions"))
                && e.contains("16 masses in 12 unions"),
            "{e}"
        );
    }
}
