//! Steps per second of the engine for 10×10×10, 35×35×10 and 70×70×10 boxes in four states:
//! *intact*; *fully split* (every duplet inactivated before timing: eight unions per node, the
//! paper's "fully stable" bound); *mixed* (every other duplet inactivated: nearly every node mixes
//! several unions, the worst case for the vector reads); and *realistic*
//! (`scenarios/line-load.toml`, the block bent by a line load, which was crack-a until the Fig. 6
//! pair replaced it; scaled to the size, run to 2 s of simulated time before timing, with its
//! clamps, and cracking on while timed). Each step includes the publish write (every mass's position as f32 into a
//! 64-byte aligned buffer the size of an evolution sample: 4.7 MB at 70×70×10).
//!
//! `cargo bench -p physics-node --bench steps` prints one JSON line per case. Options after `--`:
//! `--quick` (a short run), `--steps=N` (exactly N timed steps per case), `--sizes=70x70x10,…`
//! (any boxes), `--states=intact,fully-split,mixed,realistic`, `--threads=1,2`, and
//! `--no-shortcuts` (every row read by the general path: the same bits), and `--ground` (the boxed
//! states on a ground plane 2 mm above their bottom, in contact; without the yardstick, whose
//! plain loop has no ground). Figures: wall-clock
//! `steps_per_second`, process `cpu_ms_per_step`, `bytes_per_step` (the engine's arrays each
//! counted once, `World::bytes_per_step`) and the GB/s that makes, as a fraction of a memory triad
//! measured first in the same run on the same threads (`triad_gb_per_s`: `a[i] = b[i] + s·c[i]`
//! over 3 × 64 MB, 24 bytes per element, the best of 5), how split the layout is at the end
//! (`pencils_split`, `groups_split`: the fractions of node pencils and node groups using more than
//! one plane; `planes_per_group`), and the step-cost ratios to intact.
//!
//! Then, per state, size and thread count, the yardstick: the engine and
//! [`physics_node::yardstick::PlainLoop`] (a plain single-threaded loop over the same work, built
//! from a box of the same size with the same duplets inactivated; for the realistic state it
//! lacks the clamps, which cost it next to nothing) timed in alternating rounds, so both see the
//! same machine load; it prints the medians of the rounds' steps/s and of their ratio
//! `engine_over_plain`. `--no-plain` skips it, `--rounds=N` sets the rounds (default 7). In a
//! round each side first steps untimed for [`WARM_UP`], then is timed for at least [`ROUND`]
//! (and at least the round's step count): after the other side's round, a side's first steps run
//! slower for some 10–20 ms (measured on the 2-core machine: up to 1.8× on the step just after,
//! on 1 thread as on 2), which rounds of 20 engine steps, 20–40 ms, used to count as the engine's.
//! `--short-rounds` times the old way (20 steps each, no warm-up), for comparison.

use common::payload::Position;
use physics_node::yardstick::PlainLoop;
use physics_node::{PhysicsParameters, World};
use std::mem::MaybeUninit;
use std::time::Instant;

/// Which duplets to inactivate, by id.
type Cut = fn(usize) -> bool;

/// The states timed: name, and which duplets are inactivated before timing (the realistic state
/// is reached by running the line-load block instead).
const STATES: [(&str, Cut); 4] = [
    ("intact", |_| false),
    ("fully-split", |_| true),
    ("mixed", |d| d % 2 == 0),
    ("realistic", |_| false),
];

/// Untimed stepping of each side at the start of each yardstick round.
const WARM_UP: std::time::Duration = std::time::Duration::from_millis(30);
/// The least timed stepping of each side in each yardstick round.
const ROUND: std::time::Duration = std::time::Duration::from_millis(150);

/// Steps `step` untimed for `warm` (at least once), then timed for at least `round` and `steps`
/// steps; returns steps per second of the timed part.
fn timed(
    mut step: impl FnMut(),
    warm: std::time::Duration,
    round: std::time::Duration,
    steps: usize,
) -> f64 {
    let started = Instant::now();
    loop {
        step();
        if started.elapsed() >= warm {
            break;
        }
    }
    let started = Instant::now();
    let mut n = 0usize;
    while n < steps || started.elapsed() < round {
        step();
        n += 1;
    }
    n as f64 / started.elapsed().as_secs_f64()
}

/// Simulated time the realistic state is run to before timing, seconds.
const REALISTIC_SECONDS: f64 = 2.0;

fn boxed(size: [u32; 3], cut: impl FnMut(usize) -> bool, threads: usize) -> World {
    let mut p = PhysicsParameters::boxed(size);
    // Sensors never trip by themselves: the split state is the one forced below.
    p.thresholds.strain = 1e6;
    // `--ground`: a ground plane 2 mm above the block's bottom (small.toml's contact constants),
    // so that the bottom masses are in contact and every block computes the contact.
    if std::env::args().any(|a| a == "--ground") {
        p.ground = Some(physics_node::GroundParameters {
            height: 0.002,
            stiffness: 100.0,
            damping: 0.005,
            friction: 0.002,
        });
    }
    let mut w = World::new(&p).expect("benchmark parameters are valid");
    w.inactivate_duplets(cut);
    // `--no-shortcuts`: every row read by the general path (same bits).
    w.set_union_shortcuts(!std::env::args().any(|a| a == "--no-shortcuts"));
    w.set_threads(threads);
    w
}

/// The line-load block, scaled to `size`, run to [`REALISTIC_SECONDS`].
fn realistic(size: [u32; 3], threads: usize) -> World {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/line-load.toml");
    let s = physics_node::scenario::Scenario::load(&path).expect("line-load.toml loads");
    let mut w = World::new(&s.parameters.scaled_to(size)).expect("line-load builds");
    w.set_union_shortcuts(!std::env::args().any(|a| a == "--no-shortcuts"));
    w.set_threads(threads);
    let steps = (REALISTIC_SECONDS / w.time_step()).round() as usize;
    for _ in 0..steps {
        w.step();
    }
    w
}

/// The world of state `i` at `size` on `threads` threads.
fn world(i: usize, size: [u32; 3], threads: usize) -> World {
    if STATES[i].0 == "realistic" {
        realistic(size, threads)
    } else {
        boxed(size, STATES[i].1, threads)
    }
}

/// A memory triad on `threads` threads: GB/s of `a[i] = b[i] + s·c[i]` (24 bytes per element),
/// the best of 5.
fn triad(threads: usize) -> f64 {
    let n = 8 << 20;
    let mut a = vec![0.0f64; n];
    let b = vec![1.0f64; n];
    let c = vec![2.0f64; n];
    let chunk = n.div_ceil(threads.max(1));
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let started = Instant::now();
        std::thread::scope(|scope| {
            for ((a, b), c) in a
                .chunks_mut(chunk)
                .zip(b.chunks(chunk))
                .zip(c.chunks(chunk))
            {
                scope.spawn(move || {
                    for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                        *a = b + 3.0 * c;
                    }
                });
            }
        });
        best = best.min(started.elapsed().as_secs_f64());
        std::hint::black_box(&a);
    }
    24.0 * n as f64 / best / 1e9
}

/// CPU time of this process so far (user + system), seconds (0 where the platform does not say).
/// With a loaded machine, wall-clock steps/s understate the engine; CPU time per step does not (for
/// one thread).
fn cpu_seconds() -> f64 {
    common::summary::cpu_seconds().unwrap_or(0.0)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    // `--sizes=70x70x10,10x10x10` picks the sizes (any box).
    let sizes: Vec<[u32; 3]> =
        match std::env::args().find_map(|a| a.strip_prefix("--sizes=").map(str::to_owned)) {
            Some(list) => list
                .split(',')
                .map(|n| {
                    let v: Vec<Option<u32>> = n.split('x').map(|c| c.parse().ok()).collect();
                    match v[..] {
                        [Some(a), Some(b), Some(c)] if a > 0 && b > 0 && c > 0 => [a, b, c],
                        _ => panic!("--sizes: expected boxes like 70x70x10, found {n:?}"),
                    }
                })
                .collect(),
            None => vec![[10, 10, 10], [35, 35, 10], [70, 70, 10]],
        };
    let threads: Vec<usize> = std::env::args()
        .find_map(|a| a.strip_prefix("--threads=").map(str::to_owned))
        .map(|t| t.split(',').filter_map(|n| n.parse().ok()).collect())
        .unwrap_or_else(|| vec![1, 2]);
    // `--states=intact,mixed` picks some of the states.
    let chosen: Vec<String> = std::env::args()
        .find_map(|a| a.strip_prefix("--states=").map(str::to_owned))
        .map(|t| t.split(',').map(str::to_owned).collect())
        .unwrap_or_else(|| STATES.iter().map(|s| s.0.to_owned()).collect());
    for &t in &threads {
        let triad_gbs = triad(t);
        println!("{{\"threads\":{t},\"triad_gb_per_s\":{triad_gbs:.1}}}");
        for &size in &sizes {
            let mut per_state = [0.0f64; STATES.len()];
            for (i, (state, _)) in STATES.into_iter().enumerate() {
                if !chosen.iter().any(|c| c == state) {
                    continue;
                }
                let mut w = world(i, size, t);
                let mut buf = sample_buffer(w.mass_count());
                let out = aligned(&mut buf, w.mass_count());
                let masses = w.mass_count();
                let fixed: Option<usize> = std::env::args()
                    .find_map(|a| a.strip_prefix("--steps=").and_then(|n| n.parse().ok()));
                let steps = if let Some(n) = fixed {
                    n
                } else if quick {
                    50
                } else {
                    (20_000_000 / masses).clamp(200, 5000)
                };
                for _ in 0..steps / 10 {
                    w.step_publishing(out);
                }
                let cpu = cpu_seconds();
                let started = Instant::now();
                for _ in 0..steps {
                    w.step_publishing(out);
                }
                let secs = started.elapsed().as_secs_f64();
                let cpu = cpu_seconds() - cpu;
                std::hint::black_box(&*out);
                per_state[i] = secs / steps as f64;
                let bytes = w.bytes_per_step();
                let [vector_rows, lane_rows] = w.read_paths();
                let spread = w.layout_spread();
                let gbs = bytes as f64 * steps as f64 / secs / 1e9;
                println!(
                    "{{\"size\":\"{}x{}x{}\",\"threads\":{},\"state\":\"{}\",\"masses\":{},\"steps\":{},\"steps_per_second\":{:.1},\"cpu_ms_per_step\":{:.2},\"bytes_per_step\":{},\"gb_per_s\":{:.2},\"of_triad\":{:.3},\"rows_lane_by_lane\":{:.4},\"pencils_split\":{:.3},\"groups_split\":{:.3},\"planes_per_group\":{:.3}}}",
                    size[0],
                    size[1],
                    size[2],
                    t,
                    state,
                    masses,
                    steps,
                    steps as f64 / secs,
                    1000.0 * cpu / steps as f64,
                    bytes,
                    gbs,
                    gbs / triad_gbs,
                    lane_rows as f64 / (vector_rows + lane_rows).max(1) as f64,
                    spread[0],
                    spread[1],
                    spread[2],
                );
                // (The plain loop has no ground: no yardstick with `--ground`.)
                if !std::env::args().any(|a| a == "--no-plain" || a == "--ground") {
                    yardstick(state, &mut w, size, t, quick);
                }
            }
            // The step-cost ratios of the states measured (null for one that was not).
            let ratio = |i: usize| {
                if per_state[0] > 0.0 && per_state[i] > 0.0 {
                    format!("{:.3}", per_state[i] / per_state[0])
                } else {
                    "null".to_owned()
                }
            };
            if per_state[0] > 0.0 && per_state[1..].iter().any(|&c| c > 0.0) {
                println!(
                    "{{\"size\":\"{}x{}x{}\",\"threads\":{},\"split_over_intact_step_cost\":{},\"mixed_over_intact_step_cost\":{},\"realistic_over_intact_step_cost\":{}}}",
                    size[0],
                    size[1],
                    size[2],
                    t,
                    ratio(1),
                    ratio(2),
                    ratio(3)
                );
            }
        }
    }
}

/// The median of `v` (sorted in place).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The engine `w` (state `state`) against the plain loop over a box of the same size with the
/// same duplets inactivated, in alternating rounds of the same step count; prints the medians of
/// both speeds and of their per-round ratio.
fn yardstick(state: &str, w: &mut World, size: [u32; 3], threads: usize, quick: bool) {
    let same = boxed(size, |d| !w.duplet_active(d), 1);
    let mut plain = PlainLoop::new(&same).expect("the benchmark's boxes have no ground or clamps");
    let masses = w.mass_count();
    let mut buf = sample_buffer(masses);
    let out = aligned(&mut buf, masses);
    let mut plain_out = vec![Position::default(); masses];
    let rounds: usize = std::env::args()
        .find_map(|a| a.strip_prefix("--rounds=").and_then(|n| n.parse().ok()))
        .unwrap_or(if quick { 3 } else { 7 })
        .max(1);
    let steps = if quick {
        10
    } else {
        (4_000_000 / masses).clamp(20, 1000)
    };
    // Warm both up (page faults, caches) before the first round.
    for _ in 0..steps.div_ceil(4) {
        w.step_publishing(out);
        plain.step_publishing(&mut plain_out);
    }
    let (warm, round) = if quick || std::env::args().any(|a| a == "--short-rounds") {
        (std::time::Duration::ZERO, std::time::Duration::ZERO)
    } else {
        (WARM_UP, ROUND)
    };
    let (mut engine, mut yard, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let e = timed(
            || {
                w.step_publishing(out);
            },
            warm,
            round,
            steps,
        );
        let p = timed(
            || {
                plain.step_publishing(&mut plain_out);
            },
            warm,
            round,
            steps,
        );
        std::hint::black_box((&*out, &plain_out));
        engine.push(e);
        yard.push(p);
        ratio.push(e / p);
    }
    println!(
        "{{\"size\":\"{}x{}x{}\",\"threads\":{},\"state\":\"{}\",\"rounds\":{},\"steps_per_round\":{},\"engine_steps_per_second\":{:.1},\"plain_steps_per_second\":{:.1},\"engine_over_plain\":{:.2}}}",
        size[0],
        size[1],
        size[2],
        threads,
        state,
        rounds,
        steps,
        median(&mut engine),
        median(&mut yard),
        median(&mut ratio)
    );
}

/// A buffer for one step's published positions, to be used through [`aligned`].
fn sample_buffer(masses: usize) -> Vec<MaybeUninit<Position>> {
    vec![MaybeUninit::uninit(); masses + 16]
}

/// `masses` positions of `buf` aligned like a loaned sample (64 bytes, see
/// `common::stream::PAYLOAD_ALIGNMENT`): the engine streams positions into 32-byte aligned memory,
/// and stores them one by one elsewhere.
fn aligned(buf: &mut [MaybeUninit<Position>], masses: usize) -> &mut [MaybeUninit<Position>] {
    let skip = buf.as_ptr().align_offset(64);
    &mut buf[skip..skip + masses]
}
