//! Record → info → replay round trip with an in-process producer and consumer: the recorder and the
//! replay node run as the real `launch` binary; every replayed sample must equal the recorded one
//! byte for byte, and the replay's union snapshots must match the membership the events imply.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use common::RunId;
use launch::recording::{Kind, Recording};
use std::process::{Command, Stdio};
use testkit::harness::*;
use testkit::script::*;

fn recorder(run: &RunId, dir: &std::path::Path, extra: &[&str]) -> std::process::Child {
    std::fs::write(dir.join("scenario.toml"), SCENARIO).unwrap();
    std::fs::write(
        dir.join("l.toml"),
        "# the launch file of the scripted run\n",
    )
    .unwrap();
    Command::new(bin("launch"))
        .args(["record-node", "--run-id", run.as_str(), "--out"])
        .arg(dir.join("run.mcap"))
        .arg("--scenario")
        .arg(dir.join("scenario.toml"))
        .arg("--launch-file")
        .arg(dir.join("l.toml"))
        .arg("--summary")
        .arg(dir.join("recorder.json"))
        .args(extra)
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

#[test]
fn record_info_replay_round_trip_is_byte_exact() {
    let dir = temp_dir("roundtrip");
    let script = Script::new(3, 2, 2, 40, 4, 11);
    assert!(script.total_events() > 5, "the script must split");

    // Record a scripted run (the recorder is the only frame consumer).
    let run = RunId::unique("rec");
    let mut rec = recorder(&run, &dir, &[]);
    let sent = produce(&run, &script, 1);
    assert!(rec.wait().unwrap().success());
    common::run::remove_leftovers(&run);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("recorder.json")).unwrap()).unwrap();
    let frames_sent = sent.iter().filter(|s| s.frame).count() as u64;
    let batches_sent = sent.iter().filter(|s| s.kind == Kind::Splits).count() as u64;
    assert_eq!(summary["complete"], true);
    assert_eq!(summary["frames"], frames_sent);
    assert_eq!(summary["frames_missed"], 0);
    assert_eq!(summary["messages"]["/fracture/splits"], batches_sent);
    assert_eq!(summary["split_events"], script.total_events());
    // Nothing half-written is left beside it.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".partial")), "{names:?}");

    // The file holds exactly what was sent (frames only), in order.
    let recording = Recording::open(&dir.join("run.mcap")).unwrap();
    let recorded: Vec<(Kind, Vec<u8>)> = recording
        .messages()
        .map(|m| {
            let m = m.unwrap();
            (m.kind, m.data.into_owned())
        })
        .collect();
    let expected: Vec<(Kind, Vec<u8>)> = sent
        .iter()
        .filter(|s| s.kind != Kind::Evolution || s.frame)
        .map(|s| (s.kind, s.bytes.clone()))
        .collect();
    assert_eq!(recorded.len(), expected.len());
    assert!(
        recorded == expected,
        "recorded messages differ from the sent ones"
    );
    assert_eq!(recording.manifest.scenario_text, SCENARIO);
    assert_eq!(recording.manifest.seed, 11);
    assert!(recording.manifest.complete);
    assert_eq!(
        recording.manifest.launch_file_text,
        "# the launch file of the scripted run\n"
    );

    // `launch info`.
    let out = Command::new(bin("launch"))
        .arg("info")
        .arg(dir.join("run.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "/fracture/model".to_owned(),
        "fracture.Evolution".to_owned(),
        format!("Count: {frames_sent:>7}"),
        format!("Count: {batches_sent:>7}"),
        "Seed:             11".to_owned(),
        recording.manifest.scenario_digest.clone(),
        "Complete:         yes".to_owned(),
        "Duration:         0.038095238 s".to_owned(),
        format!("stream contract {}", common::CONTRACT_VERSION),
    ] {
        assert!(
            text.contains(&needle),
            "`launch info` lacks {needle:?}:\n{text}"
        );
    }

    // Replay into a fresh run, with the test as the frame consumer.
    let run2 = RunId::unique("replay");
    let consumer = Consumer::new(&run2, "consumer", false);
    let mut replay = Command::new(bin("launch"))
        .args(["replay-node", "--run-id", run2.as_str(), "--recording"])
        .arg(dir.join("run.mcap"))
        .args(["--sync-frames", "1", "--max-speed", "--summary"])
        .arg(dir.join("replay.json"))
        .spawn()
        .unwrap();
    let seen = consumer.consume();
    assert!(replay.wait().unwrap().success());
    common::run::remove_leftovers(&run2);

    let model: Vec<u8> = sent[0].bytes.clone();
    assert!(seen.model == model, "model bytes differ");
    let splits: Vec<Vec<u8>> = sent
        .iter()
        .filter(|s| s.kind == Kind::Splits)
        .map(|s| s.bytes.clone())
        .collect();
    assert_eq!(seen.splits.len(), splits.len());
    assert!(seen.splits == splits, "split batch bytes differ");
    let frames: Vec<Vec<u8>> = sent
        .iter()
        .filter(|s| s.frame)
        .map(|s| s.bytes.clone())
        .collect();
    assert_eq!(seen.frames.len(), frames.len());
    assert!(seen.frames == frames, "evolution frame bytes differ");
    assert_eq!(seen.unions, expected_unions(&script));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("replay.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 40);
    assert_eq!(summary["frames"], frames_sent);
    assert_eq!(summary["split_events"], script.total_events());
    assert!(summary["steps_per_second"].as_f64().unwrap() > 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_step_records_each_sample_it_sees_with_its_events() {
    let dir = temp_dir("every");
    let script = Script::new(2, 2, 1, 30, 5, 3);
    let run = RunId::unique("every");
    let mut rec = recorder(&run, &dir, &["--every-step"]);
    let sent = produce(&run, &script, 1);
    assert!(rec.wait().unwrap().success());
    common::run::remove_leftovers(&run);
    let recording = Recording::open(&dir.join("run.mcap")).unwrap();
    assert!(recording.manifest.every_step);
    // Every frame is there (the producer waited for them); other steps as far as seen, each
    // byte-identical to what was sent and in step order (verified by `open`).
    let sent_evolution: std::collections::BTreeMap<u64, &Sent> = sent
        .iter()
        .filter(|s| s.kind == Kind::Evolution)
        .map(|s| (s.step, s))
        .collect();
    let mut frames = 0;
    for m in recording.messages() {
        let m = m.unwrap();
        if m.kind == Kind::Evolution {
            let d = launch::recording::decode::<
                common::payload::EvolutionHeader,
                common::payload::Position,
            >(&m.data)
            .unwrap();
            assert_eq!(&m.data[..], &sent_evolution[&d.header.step].bytes[..]);
            frames += usize::from(sent_evolution[&d.header.step].frame);
        }
    }
    assert_eq!(frames, sent.iter().filter(|s| s.frame).count());
    let _ = std::fs::remove_dir_all(&dir);
}
