//! Benchmark: one evolution frame of 392,000 masses (4.7 MB of f32 positions) from a publisher process
//! to a subscriber process, through `common`'s stream helpers.
//!
//! The subscriber (`stream-probe bench-read`) takes each frame, times `receive()` (zero copy: a view into
//! shared memory) and a full read of every position, then acknowledges the frame; the publisher times
//! its loan + write + send and waits for the acknowledgement, so every frame is measured alone.
//! Prints one JSON line. Run: `cargo bench -p tests --bench evolution_ipc`.

use common::RunId;
use common::payload::{CONTRACT_VERSION, EvolutionHeader, FLAG_FRAME, Position};
use common::stream::{EvolutionStream, FrameAckStream, Stream, StreamSpec};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const MASSES: usize = 392_000;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run a short smoke then.
    let full = std::env::args().any(|a| a == "--bench");
    let frames: u64 = if full { 400 } else { 5 };
    let run = RunId::unique("bench-evo");
    let node = run.node("bench-writer")?;
    let evolution = Stream::<EvolutionStream>::open(&node, &run)?;
    let writer = evolution.writer(MASSES)?;
    let acks = Stream::<FrameAckStream>::open(&node, &run)?;
    let ack_reader = acks.reader()?;
    let child = Command::new(env!("CARGO_BIN_EXE_stream-probe"))
        .args([
            "bench-read",
            "--run",
            run.as_str(),
            "--count",
            &frames.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()?;
    let deadline = Instant::now() + Duration::from_secs(20);
    while evolution.reader_count() == 0 {
        assert!(Instant::now() < deadline, "bench reader did not connect");
        std::thread::sleep(Duration::from_millis(5));
    }
    // The engine's state is per union, in f64: the realistic write gathers and converts.
    let engine: Vec<[f64; 3]> = (0..MASSES)
        .map(|i| [i as f64 * 1e-3, (i % 70) as f64 * 1e-2, 0.5])
        .collect();
    let (mut write_us, mut round_us) = (Vec::new(), Vec::new());
    for step in 0..frames {
        let header = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: MASSES as u32,
            step,
            flags: FLAG_FRAME,
            ..Default::default()
        };
        let t0 = Instant::now();
        writer.send_with(header, MASSES, |i| {
            let p = engine[i];
            Position::new(p[0] as f32, p[1] as f32 + step as f32, p[2] as f32)
        })?;
        let t1 = Instant::now();
        writer.notify()?;
        loop {
            if let Some(a) = ack_reader.receive()? {
                if a.user_header().step == step {
                    break;
                }
            } else {
                ack_reader.wait(Duration::from_millis(100))?;
            }
            assert!(
                Instant::now() < t0 + Duration::from_secs(10),
                "no ack for frame {step}"
            );
        }
        let t2 = Instant::now();
        write_us.push((t1 - t0).as_secs_f64() * 1e6);
        round_us.push((t2 - t0).as_secs_f64() * 1e6);
    }
    let out = child.wait_with_output()?;
    assert!(
        out.status.success(),
        "bench reader failed: {:?}",
        out.status
    );
    let reader: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    drop((writer, ack_reader, evolution, acks, node));
    common::run::remove_leftovers(&run);
    println!(
        "{}",
        serde_json::json!({
            "bench": "evolution_ipc",
            "masses": MASSES,
            "frame_bytes": MASSES * std::mem::size_of::<Position>(),
            "frames": frames,
            "writer_loan_write_send_us_median": median(&mut write_us),
            "round_trip_us_median": median(&mut round_us),
            "reader_receive_us_median": reader["reader_receive_us_median"],
            "reader_full_read_us_median": reader["reader_full_read_us_median"],
            "shared_memory_bytes_per_writer": EvolutionStream::shared_memory_bytes(MASSES),
        })
    );
    Ok(())
}
