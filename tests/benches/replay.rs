//! Recording and replay throughput (a bench binary printing JSON lines; `harness = false`).
//!
//! For a box of entities (default the paper's 70 × 70 × 10 = 392,000 masses, and 12 × 12 × 3), it
//! writes one simulated second of frames (51 frames of every mass's position, with incompressible
//! low-order bits as real positions have) to a recording, then verifies it ([`Recording::open`]) and
//! replays it at maximum speed on a fresh run with no consumer waited for. Figures: recording
//! MB/s, verification time, replay frames/s and the real-time factor (simulated seconds per wall
//! second; ≥ 10 is the bar, ≥ 50 the goal).
//!
//!     cargo bench -p tests --bench replay             (add `-- 12x12x3` for one size only)

use common::RunId;
use launch::recording::Recording;

use launch::replay::{Pace, ReplayOptions};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use testkit::synthetic;

fn main() {
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    for (nx, ny, nz) in [(12u32, 12u32, 3u32), (70, 70, 10)] {
        let name = format!("{nx}x{ny}x{nz}");
        if filter.as_ref().is_some_and(|f| *f != name) {
            continue;
        }
        bench(&name, nx, ny, nz);
    }
}

fn bench(name: &str, nx: u32, ny: u32, nz: u32) {
    let dir = std::env::temp_dir().join(format!("launch-bench-{}", RunId::unique("b")));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("run.mcap");
    let t0 = Instant::now();
    let written = synthetic::write(&path, (nx, ny, nz), 1050);
    let (n, frames, raw, size) = (
        written.masses,
        written.frames,
        written.message_bytes,
        written.file_bytes,
    );
    let record_s = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let recording = Recording::open(&path).expect("verify");
    let verify_s = t1.elapsed().as_secs_f64();

    let run = RunId::unique("bench");
    let opts = ReplayOptions {
        run: run.clone(),
        sync_frames: 0,
        frame_timeout: Duration::from_secs(30),
        pace: Pace::MaxSpeed,
        looped: false,
    };
    let summary = launch::replay::run(&recording, &opts, &AtomicBool::new(false)).expect("replay");
    common::run::remove_leftovers(&run);
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{}",
        serde_json::json!({
            "bench": "replay",
            "model": name,
            "masses": n,
            "frames": frames,
            "message_mb": raw as f64 / 1e6,
            "file_mb": size as f64 / 1e6,
            "record_mb_per_s": raw as f64 / 1e6 / record_s,
            "verify_seconds": verify_s,
            "replay_wall_seconds": summary.wall_seconds,
            "replay_frames_per_second": summary.frames as f64 / summary.wall_seconds,
            "realtime_factor": summary.sim_seconds / summary.wall_seconds,
        })
    );
}
