//! A synthetic recording, as the recorder would write one: a box model and its frames, every mass
//! moved by incompressible low-order bits (as real positions have), no split events. Shared by the
//! memory test and the replay bench (`#[path]`), so both measure the same kind of file.

use common::payload::*;
use launch::recording::{Manifest, RecordingWriter};
use std::path::Path;

/// What [`write`] wrote.
#[derive(Debug)]
pub struct Written {
    /// Masses of the model.
    pub masses: usize,
    /// Frames recorded.
    pub frames: u64,
    /// Message bytes (uncompressed).
    pub message_bytes: u64,
    /// The file's size.
    pub file_bytes: u64,
}

/// Writes a recording of an `nx × ny × nz` box with a frame every frame period over steps
/// `0..=steps`, the last one the end of run.
pub fn write(path: &Path, (nx, ny, nz): (u32, u32, u32), steps: u64) -> Written {
    let model = crate::fixtures::box_model(nx, ny, nz);
    let h = model.header;
    let n = model.masses.len();
    let spf = u64::from(h.steps_per_frame);
    let mut positions: Vec<Position> = model.masses.iter().map(|m| m.rest).collect();
    let mut rng = 0x1234_5678_9abc_def0u64;
    let mut w = RecordingWriter::create(path).expect("create the recording");
    w.model(&h, model.masses.iter().copied()).expect("model");
    let mut frames = 0u64;
    for s in (0..=steps).step_by(spf as usize) {
        for p in positions.iter_mut() {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            p.z += ((rng & 0xffff) as f32 - 32768.0) * 1e-9;
        }
        let eh = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: n as u32,
            step: s,
            sim_time: s as f64 * h.time_step,
            split_events: 0,
            flags: FLAG_FRAME | if s == steps { FLAG_END_OF_RUN } else { 0 },
            reserved: 0,
        };
        w.evolution(&eh, &positions, h.time_step)
            .expect("evolution");
        frames += 1;
    }
    let end = SplitBatchHeader {
        contract_version: CONTRACT_VERSION,
        first_sequence: 0,
        step: steps,
        flags: FLAG_END_OF_RUN,
        ..Default::default()
    };
    w.splits(&end, &[], h.time_step).expect("end batch");
    let message_bytes: u64 = w.message_bytes().iter().sum();
    let manifest = Manifest {
        contract_version: CONTRACT_VERSION,
        time_step: h.time_step,
        steps_per_frame: h.steps_per_frame,
        mass_count: h.mass_count,
        entity_count: h.entity_count,
        complete: true,
        frames,
        last_step: steps,
        ..Default::default()
    };
    let file_bytes = w.finish(&manifest).expect("finish");
    Written {
        masses: n,
        frames,
        message_bytes,
        file_bytes,
    }
}
