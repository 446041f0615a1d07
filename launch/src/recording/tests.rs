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
