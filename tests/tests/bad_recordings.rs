//! Damaged recordings — truncated, corrupted, reordered, incomplete streams — are refused by
//! `launch info` and the replay node with one clear error naming the file, exit status 1, and the
//! replay node publishes nothing (its run never gets a single iceoryx2 resource).

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use common::RunId;
use common::payload::*;
use launch::recording::{Manifest, Recording, RecordingWriter};
use std::path::{Path, PathBuf};
use std::process::Command;
use testkit::harness::*;
use testkit::script::*;

fn good(dir: &Path) -> PathBuf {
    let path = dir.join("good.mcap");
    write_recording(&path, &Script::new(2, 2, 1, 24, 4, 5));
    path
}

fn variant(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// `launch info` and `launch replay-node` both refuse `path` with a message containing `needle`.
fn refused(path: &Path, needle: &str) {
    let out = Command::new(bin("launch"))
        .arg("info")
        .arg(path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "info accepted {}: {err}",
        path.display()
    );
    assert!(out.stdout.is_empty());
    let line = err
        .lines()
        .find(|l| l.contains("error"))
        .unwrap_or_default();
    assert!(line.contains(&path.display().to_string()), "{err}");
    assert!(line.contains(needle), "expected {needle:?} in: {err}");

    let run = RunId::unique("bad");
    let out = Command::new(bin("launch"))
        .args([
            "replay-node",
            "--run-id",
            run.as_str(),
            "--max-speed",
            "--recording",
        ])
        .arg(path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "replay accepted {}: {err}",
        path.display()
    );
    assert!(err.contains(needle), "expected {needle:?} in: {err}");
    // Nothing was published: the run has no iceoryx2 resource at all.
    let left = common::run::leftovers(&run);
    common::run::remove_leftovers(&run);
    assert!(left.is_empty(), "the refused replay created {left:?}");
}

#[test]
fn truncated_recordings_are_refused() {
    let dir = temp_dir("trunc");
    let path = good(&dir);
    let bytes = std::fs::read(&path).unwrap();
    assert!(Recording::open(&path).is_ok());
    for cut in [1, 30, bytes.len() / 2, bytes.len() - 200, bytes.len() - 1] {
        let p = variant(&dir, &format!("cut{cut}.mcap"), &bytes[..cut]);
        refused(&p, "truncated");
    }
    refused(&variant(&dir, "empty.mcap", &[]), "truncated");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn corrupted_recordings_are_refused() {
    let dir = temp_dir("corrupt");
    let path = good(&dir);
    let bytes = std::fs::read(&path).unwrap();
    // A flipped byte anywhere in the data section (chunks, schemas, the manifest) or the summary.
    for (i, at) in [40, bytes.len() / 3, bytes.len() / 2, bytes.len() - 60]
        .into_iter()
        .enumerate()
    {
        let mut b = bytes.clone();
        b[at] ^= 0x5a;
        refused(&variant(&dir, &format!("flip{i}.mcap"), &b), "corrupt");
    }
    let mut b = bytes.clone();
    b[0] = b'X';
    refused(&variant(&dir, "magic.mcap", &b), "not an MCAP file");
    refused(
        &variant(&dir, "text.mcap", b"[run]\nscenario = 1\n"),
        "MCAP",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_file_is_named() {
    let dir = temp_dir("missing");
    let p = dir.join("nope.mcap");
    let out = Command::new(bin("launch"))
        .arg("info")
        .arg(&p)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nope.mcap") && err.contains("cannot read"),
        "{err}"
    );
}

#[test]
fn a_replay_of_intact_bytes_that_break_the_format_stops_before_publishing() {
    // Every CRC of this file holds, so `launch replay`'s check before it starts the nodes (every
    // byte's CRC and the manifest, no decoding) passes it; the replay node's full verification
    // refuses it before it publishes anything, and the launcher fails with that error.
    stage_bins();
    let dir = temp_dir("replay-bad");
    let _cleanup = Cleanup::folder(dir.clone());
    let p = dir.join("order.mcap");
    write_bad(&p, |w, s| {
        let n = s.model.masses.len();
        for step in [4, 0] {
            let (h, x) = evo(step, 0, n);
            w.evolution(&h, &x, 1.0 / 1050.0).unwrap();
        }
    });
    launch::recording::Checked::open(&p).unwrap();
    let file = dir.join("l.toml");
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [\"--glb\"]\n",
            scenarios().join("small.toml").canonicalize().unwrap()
        ),
    )
    .unwrap();
    let replayed = dir.join("replayed");
    let out = Command::new(bin("launch"))
        .arg("replay")
        .arg(&p)
        .args(["--max-speed", "--with"])
        .arg(&file)
        .arg("--out")
        .arg(&replayed)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("out of order") && err.contains("order.mcap"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // No figures of a run that never ran.
    assert!(
        err.contains("before the run produced anything") && !err.contains("null"),
        "{err}"
    );
    // Nothing was published: no frame was made.
    let meshes = std::fs::read_dir(&replayed)
        .map(|d| {
            d.filter(|e| {
                e.as_ref()
                    .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "glb"))
            })
            .count()
        })
        .unwrap_or(0);
    assert_eq!(meshes, 0, "{err}");
}

/// A well-formed MCAP whose streams break the protocol is refused by name.
fn write_bad(path: &Path, mut f: impl FnMut(&mut RecordingWriter, &Script)) {
    let script = Script::new(2, 1, 1, 8, 4, 1);
    let h = script.model.header;
    let mut w = RecordingWriter::create(path).unwrap();
    w.model(&h, script.model.masses.iter().copied()).unwrap();
    f(&mut w, &script);
    let m = Manifest {
        contract_version: CONTRACT_VERSION,
        time_step: h.time_step,
        steps_per_frame: 4,
        ..Default::default()
    };
    w.finish(&m).unwrap();
}

fn evo(step: u64, split_events: u64, n: usize) -> (EvolutionHeader, Vec<Position>) {
    (
        EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: n as u32,
            step,
            sim_time: step as f64 / 1050.0,
            split_events,
            flags: FLAG_FRAME,
            reserved: 0,
        },
        vec![Position::default(); n],
    )
}

#[test]
fn protocol_violations_are_refused_by_name() {
    let dir = temp_dir("protocol");
    let dt = 1.0 / 1050.0;
    // Out of order.
    let p = dir.join("order.mcap");
    write_bad(&p, |w, s| {
        let n = s.model.masses.len();
        let (h, x) = evo(4, 0, n);
        w.evolution(&h, &x, dt).unwrap();
        let (h, x) = evo(0, 0, n);
        w.evolution(&h, &x, dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(
        e.contains("out of order") && e.contains("order.mcap"),
        "{e}"
    );
    // Missing split events.
    let p = dir.join("gap.mcap");
    write_bad(&p, |w, _| {
        let b = SplitBatchHeader {
            contract_version: CONTRACT_VERSION,
            event_count: 0,
            first_sequence: 5,
            step: 1,
            flags: 0,
            reserved: 0,
        };
        w.splits(&b, &[], dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("expected 0 (events missing)"), "{e}");
    // An event that does not fit the union membership.
    let p = dir.join("membership.mcap");
    write_bad(&p, |w, _| {
        let mut e = SplitEvent {
            sequence: 0,
            step: 1,
            union: common::UnionId(1),
            mass_count: 2,
            ..Default::default()
        };
        e.masses[0] = common::MassId(1);
        e.masses[1] = common::MassId(9);
        e.parts[1] = 1;
        let b = SplitBatchHeader {
            contract_version: CONTRACT_VERSION,
            event_count: 1,
            first_sequence: 0,
            step: 1,
            flags: 0,
            reserved: 0,
        };
        w.splits(&b, &[e], dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("mass 9 is in union 9"), "{e}");
    // An evolution sample counting events that are not in the file.
    let p = dir.join("count.mcap");
    write_bad(&p, |w, s| {
        let (h, x) = evo(0, 3, s.model.masses.len());
        w.evolution(&h, &x, dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("says 3 split events"), "{e}");
    // Another contract version.
    let p = dir.join("version.mcap");
    write_bad(&p, |w, s| {
        let (mut h, x) = evo(0, 0, s.model.masses.len());
        h.contract_version = 99;
        w.evolution(&h, &x, dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("contract version 99"), "{e}");
    // Wrong mass count.
    let p = dir.join("masses.mcap");
    write_bad(&p, |w, s| {
        let (h, x) = evo(0, 0, s.model.masses.len() - 1);
        w.evolution(&h, &x, dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("the model has 16"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resumed_recordings_open_and_bad_snapshots_are_refused_by_name() {
    let dir = temp_dir("resumed");
    let dt = 1.0 / 1050.0;
    let snapshot = |s: &Script, step: u64, split_events: u64| {
        let unions: Vec<common::UnionId> = s.model.masses.iter().map(|m| m.initial_union).collect();
        let h = common::payload::UnionsHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: unions.len() as u32,
            step,
            split_events,
            flags: 0,
            reserved: 0,
        };
        (h, unions)
    };
    // A recording that starts at step 4, after 7 events it does not hold.
    let p = dir.join("resumed.mcap");
    write_bad(&p, |w, s| {
        let (u, unions) = snapshot(s, 4, 7);
        w.unions(&u, &unions, dt).unwrap();
        let (h, x) = evo(4, 7, s.model.masses.len());
        w.evolution(&h, &x, dt).unwrap();
    });
    let r = Recording::open(&p).unwrap();
    assert_eq!(r.unions_snapshot().map(|(h, _)| h.step), Some(4));
    assert_eq!((r.split_events, r.step_range), (7, (4, 4)));
    // Its events must go on from the snapshot's count.
    let p = dir.join("resumed-gap.mcap");
    write_bad(&p, |w, s| {
        let (u, unions) = snapshot(s, 4, 7);
        w.unions(&u, &unions, dt).unwrap();
        let b = SplitBatchHeader {
            contract_version: CONTRACT_VERSION,
            event_count: 0,
            first_sequence: 0,
            step: 5,
            flags: 0,
            reserved: 0,
        };
        w.splits(&b, &[], dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("first sequence 0, expected 7"), "{e}");
    // A snapshot anywhere but right after the model.
    let p = dir.join("late-snapshot.mcap");
    write_bad(&p, |w, s| {
        let (h, x) = evo(0, 0, s.model.masses.len());
        w.evolution(&h, &x, dt).unwrap();
        let (u, unions) = snapshot(s, 4, 0);
        w.unions(&u, &unions, dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains("right after the model"), "{e}");
    // A union named by a mass that is not in it.
    let p = dir.join("bad-union.mcap");
    write_bad(&p, |w, s| {
        let (u, mut unions) = snapshot(s, 4, 0);
        unions[3] = common::UnionId(5);
        w.unions(&u, &unions, dt).unwrap();
    });
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(
        e.contains("mass 3 is in union 5") && e.contains("/fracture/unions"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unfinished_writer_leaves_nothing() {
    let dir = temp_dir("unfinished");
    let path = dir.join("run.mcap");
    {
        let script = Script::new(1, 1, 1, 2, 1, 1);
        let mut w = RecordingWriter::create(&path).unwrap();
        w.model(&script.model.header, script.model.masses.iter().copied())
            .unwrap();
        // Dropped without finish (a failed recording).
    }
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

const GOLDEN: &str = "a2844ffd91423bbe73e3435ce77c29eede26a3f5255a760aeb69798a39e7975d";

/// The same messages and manifest give the same bytes, pinned by a golden digest (a change of the
/// recording format, the compression settings or the MCAP writer shows up here).
#[test]
fn recordings_are_byte_identical_and_pinned() {
    let dir = temp_dir("golden");
    let script = Script::new(3, 2, 2, 40, 4, 11);
    let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
    write_recording(&a, &script);
    write_recording(&b, &script);
    let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(a == b, "two writes of the same run differ");
    assert_eq!(blake3::hash(&a).to_hex().as_str(), GOLDEN);
    let _ = std::fs::remove_dir_all(&dir);
}
