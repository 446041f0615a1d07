//! Replay modes and interrupted runs: `--loop` (one endless run, time moving forward, the split
//! stream sent once), SIGTERM ending a replay cleanly, and a recording cut short by SIGTERM
//! replaying with the end-of-run markers made up.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use common::RunId;
use common::payload::*;
use common::stream::*;
use launch::recording::Recording;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::process::Command;
use std::time::{Duration, Instant};
use testkit::harness::*;
use testkit::script::*;

#[test]
fn a_looped_replay_is_one_endless_run_until_sigterm() {
    let dir = temp_dir("loop");
    let script = Script::new(2, 2, 1, 20, 4, 9);
    let rec = dir.join("run.mcap");
    write_recording(&rec, &script);
    let total = script.total_events();
    let run = RunId::unique("loop");
    let node = run.node("consumer").unwrap();
    let evolution = Stream::<EvolutionStream>::open(&node, &run)
        .unwrap()
        .reader()
        .unwrap();
    let splits = Stream::<SplitStream>::open(&node, &run)
        .unwrap()
        .reader()
        .unwrap();
    let acks = Stream::<FrameAckStream>::open(&node, &run)
        .unwrap()
        .writer(1)
        .unwrap();
    let mut child = Command::new(bin("launch"))
        .args([
            "replay-node",
            "--run-id",
            run.as_str(),
            "--sync-frames",
            "1",
            "--max-speed",
            "--loop",
            "--summary",
        ])
        .arg(dir.join("replay.json"))
        .arg("--recording")
        .arg(&rec)
        .spawn()
        .unwrap();
    let frames_per_pass = 6u64; // steps 0, 4, …, 20
    let mut steps = Vec::new();
    let mut events = 0u64;
    let mut end_batch = false;
    let mut signalled = false;
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(
            Instant::now() < deadline,
            "looped replay stalled at {steps:?}"
        );
        while let Some(b) = splits.receive().unwrap() {
            events += b.payload().len() as u64;
            if b.user_header().flags & FLAG_END_OF_RUN != 0 {
                end_batch = true;
            }
        }
        if let Some(e) = evolution.latest().unwrap() {
            let h = *e.user_header();
            assert!(h.flags & FLAG_FRAME != 0);
            if steps.len() as u64 >= frames_per_pass {
                // Later passes: all events, no new split batch.
                assert_eq!(h.split_events, total, "step {}", h.step);
            }
            assert_eq!(h.sim_time, h.step as f64 * script.model.header.time_step);
            steps.push(h.step);
            let end = h.flags & FLAG_END_OF_RUN != 0;
            if steps.len() as u64 == 2 * frames_per_pass + 2 && !signalled {
                kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).unwrap();
                signalled = true;
            }
            acks.send_slice(
                FrameAck {
                    contract_version: CONTRACT_VERSION,
                    flags: 0,
                    step: h.step,
                },
                &[],
            )
            .unwrap();
            if end {
                assert!(signalled, "a looped replay ended by itself");
                break;
            }
            continue;
        }
        let _ = evolution.wait(Duration::from_millis(2));
    }
    let t0 = Instant::now();
    while !end_batch {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no end split batch after SIGTERM"
        );
        while let Some(b) = splits.receive().unwrap() {
            events += b.payload().len() as u64;
            end_batch |= b.user_header().flags & FLAG_END_OF_RUN != 0;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(child.wait().unwrap().success());
    drop((evolution, splits, acks, node));
    common::run::remove_leftovers(&run);
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "time must only move forward: {steps:?}"
    );
    assert_eq!(&steps[..7], &[0, 4, 8, 12, 16, 20, 24]);
    assert_eq!(events, total, "split events are sent once");
    let s = json(&dir.join("replay.json"));
    assert_eq!(s["interrupted"], true);
    assert!(s["passes"].as_u64().unwrap() >= 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_cut_short_by_sigterm_replays_with_end_markers_made_up() {
    let dir = temp_dir("cut");
    let script = Script::new(2, 2, 1, 40, 4, 2);
    let run = RunId::unique("cut");
    let mut rec = Command::new(bin("launch"))
        .args(["record-node", "--run-id", run.as_str(), "--out"])
        .arg(dir.join("run.mcap"))
        .spawn()
        .unwrap();
    // The producer dies after step 17: no end of run.
    let sent = produce_until(&run, &script, 1, 17);
    // Every frame was acknowledged, so written: stop the recorder as the launcher would.
    kill(Pid::from_raw(rec.id() as i32), Signal::SIGTERM).unwrap();
    assert!(rec.wait().unwrap().success());
    common::run::remove_leftovers(&run);
    let r = Recording::open(&dir.join("run.mcap")).unwrap();
    assert!(!r.manifest.complete && !r.ends_with_end_of_run && !r.has_end_split_batch);
    assert_eq!(r.step_range, (0, 16));
    let frames_sent = sent.iter().filter(|s| s.frame).count() as u64;
    assert_eq!(r.frames, frames_sent);

    let run2 = RunId::unique("cutreplay");
    let consumer = Consumer::new(&run2, "consumer", false);
    let replay = Command::new(bin("launch"))
        .args([
            "replay-node",
            "--run-id",
            run2.as_str(),
            "--sync-frames",
            "1",
            "--max-speed",
            "--summary",
        ])
        .arg(dir.join("cut-replay.json"))
        .arg("--recording")
        .arg(dir.join("run.mcap"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let seen = consumer.consume();
    let out = replay.wait_with_output().unwrap();
    assert!(out.status.success());
    common::run::remove_leftovers(&run2);
    // The replay says the recording is incomplete: in its log and in its summary.
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("the recording is incomplete"), "{log}");
    assert_eq!(
        json(&dir.join("cut-replay.json"))["recording_complete"],
        false
    );
    assert_eq!(seen.frames.len() as u64, frames_sent);
    // Identical bytes except the flags of the last frame (end of run added).
    let frames: Vec<&Sent> = sent.iter().filter(|s| s.frame).collect();
    for (i, (a, b)) in seen.frames.iter().zip(&frames).enumerate() {
        if i + 1 < frames.len() {
            assert_eq!(a, &b.bytes);
        } else {
            let h = launch::recording::decode::<EvolutionHeader, Position>(a)
                .unwrap()
                .header;
            assert_eq!(h.flags, FLAG_FRAME | FLAG_END_OF_RUN);
            assert_eq!(a[40..], b.bytes[40..]);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
