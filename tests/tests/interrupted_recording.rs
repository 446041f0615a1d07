//! A recorded run stopped by Ctrl-C keeps a recording that verifies and says it is incomplete:
//! the end-of-run split batch is its last message even when it arrived before the final evolution
//! sample was read (it used to be written before that sample, and `launch info` refused the file),
//! and the physics' end of run at the step it stopped at does not make it complete.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use testkit::harness::*;
use testkit::script::*;

#[test]
fn a_recorded_run_stopped_by_an_interrupt_leaves_a_recording_that_verifies() {
    stage_bins();
    let dir = temp_dir("interrupted-recording");
    let mut cleanup = Cleanup::folder(dir.clone());
    let (file, out) = (dir.join("tear.toml"), dir.join("out"));
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nmode = \"offline\"\nout = {:?}\nrecord = true\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [\"--every\", \"210\", \"--glb\"]\n",
            scenarios().join("tear.toml").canonicalize().unwrap(),
            out,
        ),
    )
    .unwrap();
    let (mut launcher, lines, run) = spawn_run(&file);
    cleanup.run = Some(run);
    let said = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    // Stopped mid-run: once the geometry has drawn a few frames (the tear has 16).
    wait_glb_frames(&out, 5);
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(launcher.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let status = launcher.wait().unwrap();
    let said = said.join().unwrap();
    assert_eq!(status.code(), Some(130), "{said:?}");
    assert_eq!(json(&out.join("summary.json"))["status"], "interrupted");
    let r = launch::recording::Recording::open(&out.join("run.mcap"))
        .unwrap_or_else(|e| panic!("{e}; the launcher said {said:?}"));
    assert!(r.step_range.1 < 3150, "{:?}", r.step_range);
    assert!(r.frames >= 5, "{}", r.frames);
    // Cut short: it says so, whether or not the physics' end of run (sent when it stops) was
    // recorded.
    assert!(!r.manifest.complete, "{:?}", r.manifest);
}
