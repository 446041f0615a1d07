//! Scenario files: parsing errors, the shipped scenarios' behaviour, and the determinism digest.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // tests: panics are failures; index loops mirror the maths

use physics_node::node::{SplitsDigest, positions_digest};
use physics_node::scenario::{Scenario, ScenarioError};
use physics_node::*;
use std::path::{Path, PathBuf};

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name)
}

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse(Path::new("test.toml"), text)
}

#[test]
fn unknown_keys_are_refused_with_file_line_and_column() {
    let e = parse("[model]\nsize = [2, 2, 2]\n\n[material]\nmass = 1e-3\nstifness = 3.0\n")
        .unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("test.toml:6:1: "), "{msg}");
    assert!(msg.contains("unknown field `stifness`"), "{msg}");
    assert!(
        msg.contains("edge_stiffness"),
        "names what was expected: {msg}"
    );
    assert_eq!(e.line(), Some(6));
}

#[test]
fn type_errors_name_the_line() {
    let e = parse("[model]\nsize = [2, 2]\n").unwrap_err();
    assert_eq!(e.line(), Some(2), "{e}");
    let e = parse("[model]\nsize = [2, 2, 2]\n[thresholds]\nseed = \"x\"\n").unwrap_err();
    assert_eq!(e.line(), Some(4), "{e}");
    let e = parse("[model\nsize = [2, 2, 2]\n").unwrap_err();
    assert_eq!(e.line(), Some(1), "{e}");
    let e = parse("[material]\nmass = 1.0\n").unwrap_err();
    assert!(
        e.to_string().contains("model"),
        "missing section named: {e}"
    );
}

#[test]
fn invalid_values_name_the_line_and_the_expectation() {
    let e = parse("[model]\nsize = [2, 2, 2]\n\n[material]\nmass = -1.0\n").unwrap_err();
    let msg = e.to_string();
    assert_eq!(e.line(), Some(5), "{msg}");
    assert!(
        msg.contains("material.mass: expected a finite number > 0"),
        "{msg}"
    );
    let e = parse("[model]\nsize = [2, 0, 2]\n").unwrap_err();
    assert_eq!(e.line(), Some(2), "{e}");
    let e = parse("[model]\nsize = [2, 2, 2]\n[[impact]]\ncentre = [0.0, 0.0, 0.0]\nvelocity = [1.0, 0.0, 0.0]\n[[impact]]\ncentre = [0.0, 0.0, 0.0]\nradius = -2.0\nvelocity = [1.0, 0.0, 0.0]\n").unwrap_err();
    assert_eq!(e.line(), Some(8), "{e}");
    assert!(e.to_string().contains("impact[1].radius"), "{e}");
    let e = parse("[model]\nsize = [2, 2, 2]\n[thresholds]\njitter = 1.5\n").unwrap_err();
    assert_eq!(e.line(), Some(4), "{e}");
}

#[test]
fn a_model_the_machine_cannot_hold_is_refused_before_it_is_allocated() {
    let text = "[model]\nsize = [70, 70, 10]\n";
    // 49,000 cells need about 180 MB: refused with 100 MB available, taken with 1 GB.
    let e = Scenario::parse_with_memory(Path::new("test.toml"), text, Some(100 << 20))
        .err()
        .unwrap();
    let msg = e.to_string();
    assert!(msg.starts_with("test.toml:2:"), "{msg}");
    assert!(
        msg.contains("GB of memory") && msg.contains("0.1 GB available"),
        "{msg}"
    );
    assert!(Scenario::parse_with_memory(Path::new("test.toml"), text, Some(1 << 30)).is_ok());
    assert_eq!(
        scenario::memory_estimate([70, 70, 10]),
        49_000 * scenario::BYTES_PER_CELL + (32 << 20)
    );
    // The measured peak of the 70×70×10 block (109 MB) is under the estimate.
    assert!(scenario::memory_estimate([70, 70, 10]) > 109 << 20);
}

#[test]
fn unstable_scenarios_are_refused_with_the_bound() {
    let e =
        parse("[model]\nsize = [2, 2, 2]\n\n[material]\nedge_stiffness = 5000.0\n").unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("test.toml:4:"), "{msg}");
    assert!(msg.contains("k·Δt² + 2·z·Δt < 4·m"), "{msg}");
}

#[test]
fn missing_files_are_named() {
    let e = Scenario::load(Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
}

#[test]
fn shipped_scenarios_parse_and_pass_the_stability_bound_with_margin() {
    for name in ["small.toml", "crack-a.toml", "crack-b.toml", "tear.toml"] {
        let s = Scenario::load(&scenario_path(name)).unwrap();
        let report = stability(&s.parameters);
        // The per-mass bound is necessary, not sufficient, for coupled masses: the shipped
        // scenarios meet the sufficient (coupled) one too, so the node never warns about them.
        assert!(report.ratio() < 0.6, "{name}: {}", report.ratio());
        assert!(
            report.coupled_ratio() < 1.0,
            "{name}: {}",
            report.coupled_ratio()
        );
    }
}

#[test]
fn carving_removes_cells() {
    let s = parse(
        "[model]\nsize = [4, 4, 1]\n[[model.carve]]\nmin = [0.0, 0.0, 0.0]\nmax = [0.02, 0.02, 1.0]\n[[model.carve]]\ncentre = [0.035, 0.035, 0.005]\nradius = 0.001\n",
    )
    .unwrap();
    assert_eq!(s.parameters.mask.count(), 16 - 4 - 1);
    let e =
        parse("[model]\nsize = [4, 4, 1]\n[[model.carve]]\nmin = [0.0, 0.0, 0.0]\n").unwrap_err();
    assert_eq!(e.line(), Some(3), "{e}");
}

/// Runs `world` for `steps` steps; returns (positions digest, splits digest).
fn digests(world: &mut World, steps: usize) -> (String, String) {
    let mut d = SplitsDigest::default();
    for _ in 0..steps {
        d.update(world.step());
    }
    (positions_digest(world), d.hex())
}

#[test]
fn small_cracks_within_one_simulated_second() {
    let s = Scenario::load(&scenario_path("small.toml")).unwrap();
    let mut w = s.build().unwrap();
    assert!(
        (100..=1000).contains(&w.entity_count()),
        "a few hundred entities"
    );
    let steps = (1.0 / w.time_step()).round() as usize;
    for _ in 0..steps {
        w.step();
    }
    let frags = w.fragments();
    let mut sizes = std::collections::BTreeMap::<u32, usize>::new();
    for f in frags {
        *sizes.entry(f).or_default() += 1;
    }
    let big = sizes.values().filter(|&&n| n >= 20).count();
    assert!(big >= 2, "cracked into several large pieces: {sizes:?}");
}

#[test]
fn golden_digest_pins_determinism() {
    let s = Scenario::load(&scenario_path("small.toml")).unwrap();
    let mut a = s.build().unwrap();
    let mut b = s.build().unwrap();
    let da = digests(&mut a, 300);
    let db = digests(&mut b, 300);
    assert_eq!(da, db, "same scenario, same bits");
    assert!(a.counters().split_events > 0);
    assert_eq!(
        da,
        (GOLDEN_POSITIONS.to_owned(), GOLDEN_SPLITS.to_owned()),
        "the engine's results changed: if on purpose, update the golden digests"
    );
}

/// The state itself (every mass's union's f32 displacements `u` and `v`, little-endian), which
/// the f32 published positions can hide: pins the arithmetic of every SIMD level to the last bit.
#[test]
fn golden_state_digest_pins_the_arithmetic() {
    let s = Scenario::load(&scenario_path("small.toml")).unwrap();
    let mut w = s.build().unwrap();
    for _ in 0..300 {
        w.step();
    }
    assert_eq!(
        state_digest(&w),
        GOLDEN_STATE,
        "the engine's results changed: if on purpose, update the golden digest"
    );
}

/// BLAKE3 (hex) of every mass's union's displacements.
fn state_digest(w: &World) -> String {
    let mut h = blake3::Hasher::new();
    for m in 0..w.mass_count() {
        let (u, v) = w.displacements(m);
        for c in u.into_iter().chain(v) {
            h.update(&c.to_le_bytes());
        }
    }
    h.finalize().to_hex().to_string()
}

const GOLDEN_STATE: &str = "1bc342f8f41df7d0fb6c2ff016eb697c8182b38e0189a340ff7c2c97f1a389a1";

const GOLDEN_POSITIONS: &str = "9ad8f271da576e0a99b658b18e9901078778eed782a3562e1fbc72ce24a6efc0";
const GOLDEN_SPLITS: &str = "dfc41dd4f9b054c40919fa146ab9333404f77a32e361fd2ff214d76078998cb6";

/// Statistics of a crack run: inactive duplets per axis, and the centroid of the inactive duplets.
fn crack_stats(name: &str, size: [u32; 3], seconds: f64) -> (u64, [f64; 3], usize) {
    let s = Scenario::load(&scenario_path(name)).unwrap();
    let p = s.parameters.scaled_to(size);
    let mut w = World::new(&p).unwrap();
    let steps = (seconds / w.time_step()).round() as usize;
    for _ in 0..steps {
        w.step();
    }
    let mut c = [0.0; 3];
    let mut n = 0u64;
    let width = f64::from(size[0]) * p.edge_length;
    for d in (0..w.duplet_count()).filter(|&d| !w.duplet_active(d)) {
        let p = w.duplet_position(d);
        // Away from the two supported edges (which crack in both): where the load cracked it.
        if p[0] < 0.03 || p[0] > width - 0.03 {
            continue;
        }
        for a in 0..3 {
            c[a] += p[a];
        }
        n += 1;
    }
    let frags = {
        let mut f = w.fragments();
        f.sort_unstable();
        f.dedup();
        f.len()
    };
    (n, c.map(|v| v / n.max(1) as f64), frags)
}

#[test]
fn crack_a_and_crack_b_crack_differently() {
    let (na, ca, fa) = crack_stats("crack-a.toml", [24, 24, 4], 0.4);
    let (nb, cb, fb) = crack_stats("crack-b.toml", [24, 24, 4], 0.4);
    eprintln!("crack-a: {na} inactive, centroid {ca:?}, {fa} fragments");
    eprintln!("crack-b: {nb} inactive, centroid {cb:?}, {fb} fragments");
    assert!(na > 50 && nb > 50, "both crack: {na} {nb}");
    let shift = ((ca[0] - cb[0]).powi(2) + (ca[1] - cb[1]).powi(2)).sqrt();
    assert!(
        shift > 0.025,
        "cracks at different places: centroids {ca:?} vs {cb:?}, counts {na} vs {nb}, fragments {fa} vs {fb}"
    );
}

#[test]
fn tear_tears_along_the_weak_line() {
    let s = Scenario::load(&scenario_path("tear.toml")).unwrap();
    let mut w = s.build().unwrap();
    // Torn through by 0.6 s (the clamps ramp up over 0.3 s).
    let steps = (0.7 / w.time_step()).round() as usize;
    for _ in 0..steps {
        w.step();
    }
    let line_x = 0.30;
    let inactive: Vec<usize> = (0..w.duplet_count())
        .filter(|&d| !w.duplet_active(d))
        .collect();
    assert!(inactive.len() > 50, "it tore: {}", inactive.len());
    let near = inactive
        .iter()
        .filter(|&&d| (w.duplet_position(d)[0] - line_x).abs() <= 0.03 + 1e-9)
        .count();
    assert!(
        near as f64 >= 0.95 * inactive.len() as f64,
        "{near} of {} inactive duplets within 3 entities of the line",
        inactive.len()
    );
    // Two pieces, one each side of the line.
    let frags = w.fragments();
    let mut ids = frags.clone();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 2, "two halves");
    for (e, &f) in frags.iter().enumerate() {
        let left = w.entity_cell(e)[0] < 30;
        assert_eq!(f == frags[0], left, "entity {e}");
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let s = Scenario::load(&scenario_path("small.toml")).unwrap();
    let mut reference = None;
    for threads in [1, 2, 3] {
        let mut w = s.build().unwrap();
        w.set_threads(threads);
        assert_eq!(w.threads(), threads);
        let d = (digests(&mut w, 200), state_digest(&w));
        assert!(w.counters().split_events > 0);
        match &reference {
            None => reference = Some(d),
            Some(r) => assert_eq!(&d, r, "{threads} threads"),
        }
    }
}
