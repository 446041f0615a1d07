//! The launcher's progress when its output is not a terminal: plain lines every few seconds, and
//! log files without terminal escapes.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use std::process::Command;
use testkit::harness::*;

#[test]
fn progress_is_plain_lines_off_a_terminal_and_logs_are_plain_text() {
    stage_bins();
    let dir = temp_dir("progress");
    let mut cleanup = Cleanup::folder(dir.clone());
    let out = dir.join("out");
    let file = dir.join("p.toml");
    // Live: 3,780 steps take 3.6 s of wall time, past the first plain line at 3 s.
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nsteps = 3780\nmode = \"live\"\nout = {out:?}\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [\"--png-every\", \"0\"]\n",
            scenarios().join("small.toml").canonicalize().unwrap(),
        ),
    )
    .unwrap();
    let o = Command::new(bin("launch"))
        .arg("run")
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stderr);
    if let Some(run) = text
        .lines()
        .next()
        .and_then(|l| l.strip_prefix("launch: run "))
        .and_then(|r| r.split(' ').next())
    {
        cleanup.run = common::RunId::new(run).ok();
    }
    assert!(o.status.success(), "{text}");
    let progress: Vec<_> = text
        .lines()
        .filter(|l| l.starts_with("launch: t = "))
        .collect();
    assert!(!progress.is_empty(), "no progress line in\n{text}");
    for line in &progress {
        // e.g. "launch: t = 3.00 s of 3.60 (83 %), 1049 steps/s, real-time factor 1.00, 1 fragment, ETA 1 s"
        assert!(line.contains(" s of 3.60 ("), "{line}");
        assert!(line.contains("steps/s, real-time factor "), "{line}");
        assert!(line.contains("fragment") && line.contains("ETA "), "{line}");
    }
    assert!(!o.stderr.contains(&0x1b), "escape bytes on a pipe:\n{text}");
    let logs: Vec<_> = std::fs::read_dir(out.join("logs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(logs.len(), 3, "{logs:?}");
    for log in logs {
        let bytes = std::fs::read(&log).unwrap();
        assert!(!bytes.is_empty(), "{}", log.display());
        assert!(!bytes.contains(&0x1b), "escape bytes in {}", log.display());
    }
    drop(cleanup);
}
