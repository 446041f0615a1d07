//! What a geometry-view fragment promises (`geometry_node::check::surface_fault`: closed and
//! consistently oriented by topological vertex, a positive volume), checked by the geometry node
//! itself (`--check`) on every frame of the quick start's scenario and of crack-a, the paper's
//! 70 × 70 × 10 block of Fig. 6a (about 1,500 fragments at its end, most of them debris along its
//! supports and its fold): a fault fails the run with the step, the fragment and the edge.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use testkit::harness::*;
use testkit::script::*;

/// Runs `scenario` offline with a geometry frame on every frame step, each one checked; returns
/// the geometry's summary.
fn checked_run(tag: &str, scenario: &str) -> serde_json::Value {
    stage_bins();
    let dir = temp_dir(tag);
    let mut cleanup = Cleanup::folder(dir.clone());
    let (file, out) = (dir.join("check.toml"), dir.join("out"));
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nmode = \"offline\"\nout = {:?}\nready_timeout_s = 120.0\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [\"--check\"]\n",
            scenarios().join(scenario).canonicalize().unwrap(),
            out,
        ),
    )
    .unwrap();
    let (mut launcher, lines, run) = spawn_run(&file);
    cleanup.run = Some(run);
    let said: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(launcher.wait().unwrap().success(), "{said:?}");
    json(&out.join("summary.json"))["nodes"]["geometry"]["summary"].clone()
}

#[test]
fn every_frame_of_the_quick_start_keeps_the_surface_promise() {
    let g = checked_run("check-small", "small.toml");
    assert_eq!(g["frames_checked"], 51, "{g}");
    assert_eq!(g["frames"], 51, "{g}");
    assert!(g["fragments_last"].as_u64().unwrap() > 100, "{g}");
}

#[test]
fn every_frame_of_crack_a_keeps_the_surface_promise() {
    let g = checked_run("check-crack-a", "crack-a.toml");
    assert_eq!(g["frames_checked"], 151, "{g}");
    assert_eq!(g["frames"], 151, "{g}");
    assert!(g["fragments_last"].as_u64().unwrap() > 1000, "{g}");
}
