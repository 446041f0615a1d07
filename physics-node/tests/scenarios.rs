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
    for name in [
        "small.toml",
        "crack-a.toml",
        "crack-b.toml",
        "line-load.toml",
        "tear.toml",
    ] {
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

/// Inactive duplets of a run of `name` (full size, 2 threads) to `seconds`, away from the two
/// supported edges (which let go in both): their count, the centroid of their rest positions, and
/// how many lie in each tenth of the span along x.
fn crack_stats(name: &str, seconds: f64) -> (u64, [f64; 3], [u64; 10]) {
    let s = Scenario::load(&scenario_path(name)).unwrap();
    let mut w = s.build().unwrap();
    w.set_threads(2);
    let steps = (seconds / w.time_step()).round() as usize;
    for _ in 0..steps {
        w.step();
    }
    let span = f64::from(s.parameters.mask.size()[0]) * s.parameters.edge_length;
    let (mut c, mut n, mut bands) = ([0.0; 3], 0u64, [0u64; 10]);
    for d in (0..w.duplet_count()).filter(|&d| !w.duplet_active(d)) {
        let p = w.duplet_position(d);
        if p[0] < 0.05 || p[0] > span - 0.05 {
            continue;
        }
        for a in 0..3 {
            c[a] += p[a];
        }
        n += 1;
        bands[((p[0] / span * 10.0) as usize).min(9)] += 1;
    }
    (n, c.map(|v| v / n.max(1) as f64), bands)
}

/// The sections of a scenario file other than its initial state (`[initial]`, `[[impact]]`).
fn all_but_the_initial_state(name: &str) -> (toml::Table, toml::Table) {
    let text = std::fs::read_to_string(scenario_path(name)).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    let mut initial = toml::Table::new();
    for key in ["initial", "impact"] {
        if let Some(v) = table.remove(key) {
            initial.insert(key.into(), v);
        }
    }
    (table, initial)
}

#[test]
fn crack_a_and_crack_b_differ_only_in_their_initial_state() {
    // The paper's Fig. 6: "the same exact physical, topological and geometrical models"; only the
    // initial state differs.
    let (a, initial_a) = all_but_the_initial_state("crack-a.toml");
    let (b, initial_b) = all_but_the_initial_state("crack-b.toml");
    assert_eq!(
        a, b,
        "crack-a and crack-b differ beyond their initial state"
    );
    for key in ["model", "material", "thresholds", "simulation", "clamp"] {
        assert!(a.contains_key(key), "both have [{key}]");
    }
    assert!(
        !initial_a.is_empty() && !initial_b.is_empty(),
        "both set an initial state"
    );
    assert_ne!(initial_a, initial_b, "their initial states differ");
    // No load: nothing in the model moves the clamps.
    for c in a["clamp"].as_array().unwrap() {
        assert!(
            c.get("velocity").is_none(),
            "a fixed support, not a load: {c}"
        );
    }
}

#[test]
fn crack_a_and_crack_b_crack_at_different_places() {
    // 0.6 s: both have started cracking (about 0.5 s in), at their own places.
    let (na, ca, ba) = crack_stats("crack-a.toml", 0.6);
    let (nb, cb, bb) = crack_stats("crack-b.toml", 0.6);
    eprintln!("crack-a: {na} inactive, centroid {ca:?}, along x {ba:?}");
    eprintln!("crack-b: {nb} inactive, centroid {cb:?}, along x {bb:?}");
    assert!(na > 100 && nb > 100, "both crack: {na} {nb}");
    let middle = |b: &[u64; 10], n: u64| (b[4] + b[5]) as f64 / n as f64;
    let densest = |b: &[u64; 10]| (0..10).max_by_key(|&i| b[i]).unwrap();
    // a: the falling block cracks across the middle of the span, symmetric about it.
    assert!(
        (ca[0] - 0.35).abs() < 0.03,
        "crack-a about the middle: {ca:?}"
    );
    assert!(
        middle(&ba, na) > 0.6,
        "crack-a mostly in the middle fifth: {ba:?}"
    );
    // b: the seesaw cracks off the middle: its densest tenth is not a middle one, and little of it
    // lies in the middle fifth.
    assert!(middle(&bb, nb) < 0.3, "crack-b not in the middle: {bb:?}");
    assert!(
        !(4..=5).contains(&densest(&bb)),
        "crack-b densest off the middle: {bb:?}"
    );
}

#[test]
fn the_initial_state_is_a_rigid_motion() {
    // [initial]: every mass starts at velocity + spin × (p − centre); [[impact]] then replaces it
    // within its radius. No gravity, no damping and no spring force at rest, so the first step
    // moves every mass by exactly its initial velocity · Δt (to f32).
    let s = parse(
        "[model]\nsize = [4, 2, 2]\n[material]\nedge_damping = 0.0\ndiagonal_damping = 0.0\n[simulation]\ngravity = [0.0, 0.0, 0.0]\n[initial]\nvelocity = [0.0, 0.0, -0.1]\nspin = [0.0, 2.0, 0.0]\n[[impact]]\ncentre = [0.04, 0.02, 0.02]\nradius = 0.001\nvelocity = [0.3, 0.0, 0.0]\n",
    )
    .unwrap();
    let mut w = s.build().unwrap();
    let dt = w.time_step();
    w.step();
    // The default centre is the model's: (0.02, 0.01, 0.01).
    let centre = [0.02, 0.01, 0.01];
    for m in 0..w.mass_count() {
        let r = w.rest_position(m);
        let d = [r[0] - centre[0], r[1] - centre[1], r[2] - centre[2]];
        let mut v = [2.0 * d[2], 0.0, -0.1 - 2.0 * d[0]];
        if r == [0.04, 0.02, 0.02] {
            v = [0.3, 0.0, 0.0];
        }
        let x = w.position(m);
        for a in 0..3 {
            assert!(
                (x[a] - r[a] - v[a] * dt).abs() < 1e-8,
                "mass {m} at {r:?}, axis {a}: moved {} for {}",
                x[a] - r[a],
                v[a] * dt
            );
        }
    }
    let e = parse("[model]\nsize = [2, 2, 2]\n[initial]\nspin = [0.0, 1.0]\n").unwrap_err();
    assert_eq!(e.line(), Some(4), "{e}");
    let e = parse("[model]\nsize = [2, 2, 2]\n[initial]\nturn = [0.0, 1.0, 0.0]\n").unwrap_err();
    assert!(e.to_string().contains("unknown field `turn`"), "{e}");
    let e = parse("[model]\nsize = [2, 2, 2]\n[initial]\nspin = [0.0, nan, 0.0]\n").unwrap_err();
    assert!(e.to_string().contains("spin"), "{e}");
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
