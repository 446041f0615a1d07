//! `launch info RUN.mcap`: what a recording holds, as `ros2 bag info` prints it. The file is verified
//! completely first ([`Recording::open`]); a damaged one gives one error and exit status 1.

use crate::recording::Recording;
use std::fmt::Write as _;

fn human_bytes(n: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {} ({n} bytes)", UNITS[u])
    }
}

fn seconds(ns: u64) -> String {
    format!("{}.{:09} s", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// The report for a verified recording.
pub fn report(r: &Recording) -> String {
    let m = &r.manifest;
    let mut s = String::new();
    let mut line = |k: &str, v: String| {
        let _ = writeln!(s, "{:<18}{v}", format!("{k}:"));
    };
    line("Files", r.path.display().to_string());
    line("Bytes", human_bytes(r.size()));
    line("Duration", seconds(r.time_range.1 - r.time_range.0));
    line("Start", format!("{} (simulated)", seconds(r.time_range.0)));
    line("End", format!("{} (simulated)", seconds(r.time_range.1)));
    let total: u64 = r.channels.iter().map(|c| c.messages).sum();
    line("Messages", total.to_string());
    line(
        "Chunks",
        format!(
            "{} ({})",
            r.chunks,
            if r.compression.is_empty() {
                "none"
            } else {
                &r.compression
            }
        ),
    );
    line(
        "Steps",
        format!(
            "{}..={} ({} frames, {})",
            r.step_range.0,
            r.step_range.1,
            r.frames,
            if m.every_step {
                "every step seen"
            } else {
                "frame steps"
            }
        ),
    );
    line("Split events", r.split_events.to_string());
    line(
        "Complete",
        if m.complete && r.ends_with_end_of_run {
            "yes (the producer's end of run is recorded)".to_owned()
        } else {
            "no (the recording was stopped before the end of the run)".to_owned()
        },
    );
    if r.unions_snapshot().is_some() {
        line(
            "Resumed",
            format!(
                "at step {} (the recorder joined the run late, so the steps before are not recorded; it starts from the physics' unions snapshot)",
                m.first_step
            ),
        );
    } else if m.first_step > 0 {
        line(
            "Starts",
            format!(
                "at step {} (the recorder joined the run late; every split event from the run's start is recorded)",
                m.first_step
            ),
        );
    }
    if m.frames_missed > 0 {
        line("Frames missed", m.frames_missed.to_string());
    }
    let scenario = if m.scenario_path.is_empty() {
        "(not given to the recorder)".to_owned()
    } else {
        m.scenario_path.clone()
    };
    line("Scenario", scenario);
    line("Scenario digest", format!("{} (BLAKE3)", m.scenario_digest));
    line("Seed", m.seed.to_string());
    line(
        "Model",
        format!(
            "{} masses, {} entities, time step {:.6e} s ({:.1} Hz), {} steps per frame",
            m.mass_count,
            m.entity_count,
            m.time_step,
            1.0 / m.time_step,
            m.steps_per_frame
        ),
    );
    if !m.launch_file_path.is_empty() {
        line(
            "Launch file",
            format!("{} (text stored)", m.launch_file_path),
        );
    }
    line("Run id", m.run_id.clone());
    line(
        "Versions",
        format!(
            "stream contract {}, recorder launch {}, iceoryx2 0.10.0",
            m.contract_version, m.recorder_version
        ),
    );
    let _ = writeln!(s, "Channels:");
    // The unions channel exists only in resumed recordings.
    for c in r.channels.iter().filter(|c| {
        c.messages > 0 || !c.schema.is_empty() || c.topic != crate::recording::TOPIC_UNIONS
    }) {
        let _ = writeln!(
            s,
            "  Topic: {:<22} | Type: {:<20} | Count: {:>7} | Bytes: {:>12} | Serialization: {} (schema {})",
            c.topic, c.schema, c.messages, c.bytes, c.message_encoding, c.schema_encoding
        );
    }
    s
}
