//! Memory that does not grow with the recording: `launch info` and the scene merge of
//! `launch record` ([`launch::recording::add_scene`], record by record and re-encoded) stream the
//! file, so their peak resident memory is the same for a recording ten times longer, and stays
//! under 100 MB.
//!
//! A test binary without libtest's harness: each measurement runs in a child process (this binary
//! again, `--helper`), which reports its own peak (`VmHWM`), so nothing else the tests do counts.
//!
//!     cargo test --release -p tests --test memory

#![allow(clippy::unwrap_used, clippy::print_stdout)] // a test: panics are failures
#![cfg(target_os = "linux")]

use launch::recording::Recording;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// Frames of the short recording and of the long one (ten times as many).
const SHORT: u64 = 12;
const LONG: u64 = 120;
/// The bar for `launch info` and the merge, whatever the length.
const LIMIT_MB: f64 = 100.0;
/// What the long recording may add to the short one's peak (holding the file would add ~35 MB).
const GROWTH_MB: f64 = 12.0;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--helper") {
        helper(&args[i + 1..]);
        return;
    }
    // `cargo test -- --list` and filters: this binary has one test.
    if args.iter().any(|a| a == "--list") {
        println!("memory: test");
        return;
    }
    let dir = testkit::harness::temp_dir("memory");
    let _cleanup = testkit::harness::Cleanup::folder(dir.clone());
    let mut peaks = BTreeMap::new();
    for (name, frames) in [("short", SHORT), ("long", LONG)] {
        let recording = dir.join(format!("{name}.mcap"));
        let copy = dir.join(format!("{name}-copy.mcap"));
        let scene = dir.join(format!("{name}-scene.mcap"));
        let numbered = dir.join(format!("{name}-numbered.mcap"));
        write_recording(&recording, frames);
        std::fs::copy(&recording, &copy).unwrap();
        // As the geometry writes it (ids apart: joined record by record), and numbered from 0
        // as the recording is (joined by re-encoding every message).
        testkit::scene::write(&scene, frames, Some(common::SCENE_MCAP_ID_BASE), 1 << 19);
        testkit::scene::write(&numbered, frames, None, 1 << 19);
        let size = std::fs::metadata(&recording).unwrap().len() as f64 / 1e6;
        let info = measure(&["info", recording.to_str().unwrap()]);
        let splice = measure(&[
            "merge",
            recording.to_str().unwrap(),
            scene.to_str().unwrap(),
        ]);
        let reencode = measure(&["merge", copy.to_str().unwrap(), numbered.to_str().unwrap()]);
        let merged = std::fs::metadata(&recording).unwrap().len() as f64 / 1e6;
        println!(
            "memory: {name}: {frames} frames, {size:.0} MB recording ({merged:.0} MB with its scene): info peak {info:.1} MB, merge peak {splice:.1} MB record by record, {reencode:.1} MB re-encoded"
        );
        peaks.insert(name, ([info, splice, reencode], merged));
    }
    let (short, long) = (peaks["short"], peaks["long"]);
    assert!(
        long.1 > 8.0 * short.1,
        "the long recording is not much longer: {long:?} {short:?}"
    );
    for (i, what) in ["info", "merge record by record", "merge re-encoded"]
        .into_iter()
        .enumerate()
    {
        let (s, l) = (short.0[i], long.0[i]);
        assert!(l < LIMIT_MB, "{what}: {l:.1} MB for the long recording");
        assert!(
            l < s + GROWTH_MB,
            "{what}: {l:.1} MB for the long recording, {s:.1} MB for the short one: memory grows with the length"
        );
    }
    println!("test memory ... ok");
}

/// Runs this binary as a helper and returns the peak resident memory it reports, MB.
fn measure(args: &[&str]) -> f64 {
    let out = Command::new(std::env::current_exe().unwrap())
        .arg("--helper")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "helper {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let kb: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("peak_kb "))
        .unwrap_or_else(|| panic!("helper {args:?} said {text:?}"))
        .parse()
        .unwrap();
    kb / 1024.0
}

/// In the child: what `launch info` does, or the merge; then the peak.
fn helper(args: &[String]) {
    match args.first().map(String::as_str) {
        Some("info") => {
            let r = Recording::open_with_budget(Path::new(&args[1]), 0).unwrap();
            let report = launch::info::report(&r);
            assert!(report.contains("/fracture/evolution"), "{report}");
        }
        Some("merge") => {
            let added =
                launch::recording::add_scene(Path::new(&args[1]), Path::new(&args[2])).unwrap();
            assert!(added > 0);
        }
        other => panic!("unknown helper {other:?}"),
    }
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let hwm = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .unwrap()
        .trim()
        .trim_end_matches(" kB")
        .to_owned();
    println!("peak_kb {hwm}");
}

/// A recording of a 30 × 30 × 10 box (72,000 masses, 0.86 MB a frame), `frames` frames.
fn write_recording(path: &Path, frames: u64) {
    let spf = 21;
    let written = testkit::synthetic::write(path, (30, 30, 10), (frames - 1) * spf);
    assert_eq!(written.frames, frames);
}
