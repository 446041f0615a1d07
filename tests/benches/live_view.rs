//! Does a viewer that never reads slow the run? (A bench binary printing JSON lines; `harness =
//! false`.)
//!
//! Runs the tear (`scenarios/tear.toml`, offline, 3,150 steps, 151 frames of about 300 KB of scene
//! each) through the real launcher with the live view on, in alternating rounds: without a viewer,
//! and with one that connects with a 4 KiB receive buffer, subscribes to both channels and never
//! reads. Per run: the physics' steps/s and the geometry's CPU from their summaries; at the end the
//! medians and the median of the rounds' ratios (with / without), with their spread.
//!
//!     cargo build --release --workspace && cargo bench -p tests --bench live_view [-- --rounds=N]

use testkit::harness::{Cleanup, json, stage_bins, temp_dir};
use testkit::viewer::{connect_with, launch, scenario_launch_file, subscribe};

fn main() {
    let rounds = std::env::args()
        .find_map(|a| a.strip_prefix("--rounds=").and_then(|n| n.parse().ok()))
        .unwrap_or(5usize);
    stage_bins();
    let (mut without, mut with, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for round in 0..rounds {
        // Alternate which side goes first, so both see the same drift of the machine's load.
        let order = if round % 2 == 0 {
            [false, true]
        } else {
            [true, false]
        };
        let mut pair = [0.0; 2];
        for stalled in order {
            let (steps_per_s, geometry_cpu) = run(stalled);
            println!(
                "{{\"bench\":\"live_view\",\"round\":{round},\"viewer\":\"{}\",\"physics_steps_per_s\":{steps_per_s:.1},\"geometry_cpu_s\":{geometry_cpu:.2}}}",
                if stalled { "never_reads" } else { "none" }
            );
            pair[usize::from(stalled)] = steps_per_s;
        }
        without.push(pair[0]);
        with.push(pair[1]);
        ratios.push(pair[1] / pair[0]);
    }
    let (m0, m1, r) = (median(&without), median(&with), median(&ratios));
    println!(
        "{{\"bench\":\"live_view_summary\",\"rounds\":{rounds},\"physics_steps_per_s_without\":{:.0},\"physics_steps_per_s_with_stalled_viewer\":{:.0},\"ratio_median\":{:.3},\"ratio_min\":{:.3},\"ratio_max\":{:.3}}}",
        m0.0, m1.0, r.0, r.1, r.2
    );
}

/// One run; the physics' steps/s and the geometry's CPU seconds.
fn run(stalled: bool) -> (f64, f64) {
    let dir = temp_dir("bench-view");
    let mut cleanup = Cleanup::folder(dir.clone());
    let (file, out) = scenario_launch_file(&dir, "tear.toml", 3150, "offline");
    let mut launched = launch(&file, &mut cleanup);
    let viewer = stalled.then(|| {
        let (mut ws, channels) = connect_with(launched.port, Some(4096));
        subscribe(&mut ws, &channels);
        ws
    });
    let (code, lines) = launched.wait();
    assert_eq!(code, Some(0), "{}", lines.join("\n"));
    drop(viewer);
    let s = json(&out.join("summary.json"));
    let n = &s["nodes"];
    if stalled {
        assert_eq!(n["geometry"]["summary"]["ws_clients_max"], 1, "{s:#}");
    }
    (
        n["physics"]["summary"]["steps_per_second"]
            .as_f64()
            .unwrap_or(0.0),
        n["geometry"]["summary"]["cpu_seconds"]
            .as_f64()
            .unwrap_or(0.0),
    )
}

/// Median, minimum and maximum.
fn median(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    (s[s.len() / 2], s[0], s[s.len() - 1])
}
