//! Frame build time of the affectation on the paper's 70×70×10 block: intact (12,600 boundary
//! faces), split in two along a mid plane (faces of two fragments interleaved, so the
//! counting-sort path runs), fully split (294,000 faces, 49,000 fragments), and crack-a's last
//! frame: `scenarios/crack-a.toml` run by the engine to its end (3,150 steps, tens of seconds),
//! its faces those the topology node publishes (a face unsewn where its corners' unions differ)
//! and its positions the physics' last (its `mesh_digest` is the crack-a run's, geometry view).
//!
//! Then, for the block split in two (the size of a cracked block's frame) and the fully split
//! one, the other per-frame costs (the topology and masses views, the digest, a glb, a PNG
//! picture, an MCAP scene update, with its compressed bytes), a few samples each.
//!
//! Prints one JSON line per case: median / min / max milliseconds over the samples, and the heap
//! allocations counted during the measured builds (0 = allocation-free after warm-up).
//!
//! `cargo bench -p geometry-node --bench frame_build [-- --samples N] [--no-crack-a]`

use common::payload::{BoundaryFace, Position};
use geometry_node::affectation::Affectation;
use geometry_node::export;
use geometry_node::mesh::Mesh;
use geometry_node::render::{RenderOptions, Renderer, encode_png};
use geometry_node::scene::{FrameInfo, SceneCompression, SceneRecorder};
use geometry_node::views::{EntityTable, FrameBuilder, View};
use physics_node::scenario::Scenario;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;
use testkit::fixtures::BoxModel;

/// Counts allocations, to show the build is allocation-free after warm-up.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every method forwards to the system allocator with the caller's arguments unchanged;
// the counter has no effect on the memory handed out.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    // `cargo bench` passes `--bench`; accept and ignore it.
    let samples = args
        .iter()
        .position(|a| a == "--samples")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(51usize)
        .max(1);
    let block = BoxModel::paper_block();
    let rest = block.rest_positions();
    let mut cases = vec![
        ("intact_70x70x10", block.intact_faces(), rest.clone()),
        (
            "split_plane_70x70x10",
            block.split_plane_faces(35),
            rest.clone(),
        ),
        ("fully_split_70x70x10", block.fully_split_faces(), rest),
    ];
    if !args.iter().any(|a| a == "--no-crack-a") {
        let (faces, positions) = crack_a_last_frame(&block);
        cases.push(("crack_a_last_frame", faces, positions));
    }
    for (name, faces, positions) in &cases {
        let mut a = Affectation::new();
        for _ in 0..3 {
            if let Err(e) = a.build(faces, positions) {
                eprintln!("{name}: {e}");
                std::process::exit(1);
            }
        }
        let mut times = Vec::with_capacity(samples);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let mut triangles = 0;
        let mut fragments = 0;
        for _ in 0..samples {
            let t0 = Instant::now();
            let mesh = a.build(faces, positions).ok();
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            if let Some(m) = mesh {
                triangles = m.triangles.len();
                fragments = m.fragments.len();
            }
            times.push(dt);
        }
        let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
        times.sort_by(f64::total_cmp);
        if *name != "intact_70x70x10" {
            let mesh = a.mesh().clone();
            outputs(name, &mesh, faces, positions, &block);
        }
        println!(
            "{{\"bench\":\"frame_build\",\"case\":\"{name}\",\"faces\":{},\"triangles\":{triangles},\"fragments\":{fragments},\"samples\":{samples},\"median_ms\":{:.3},\"min_ms\":{:.3},\"max_ms\":{:.3},\"allocations\":{allocations},\"mesh_digest\":\"{}\"}}",
            faces.len(),
            times[samples / 2],
            times[0],
            times[samples - 1],
            a.mesh().digest(),
        );
    }
}

/// Crack-a's last frame: the scenario run to its end by the engine (on every core; the result is
/// the same bits on any count), then the boundary faces of its unions and its positions.
fn crack_a_last_frame(block: &BoxModel) -> (Vec<BoundaryFace>, Vec<Position>) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/crack-a.toml");
    let fail = |e: String| -> ! {
        eprintln!("{}: {e}", path.display());
        std::process::exit(1)
    };
    let scenario = Scenario::load(&path).unwrap_or_else(|e| fail(e.to_string()));
    let mut world = scenario.build().unwrap_or_else(|e| fail(e.to_string()));
    world.set_threads(std::thread::available_parallelism().map_or(1, |n| n.get()));
    let rest = block.rest_positions();
    if world.mass_count() != rest.len()
        || rest.iter().enumerate().any(|(m, b)| {
            let r = world.rest_position(m);
            (0..3).any(|k| (r[k] as f32 - [b.x, b.y, b.z][k]).abs() > 1e-6)
        })
    {
        fail(format!(
            "not the {}x{}x{} block of {} m entities the fixture numbers",
            block.nx, block.ny, block.nz, block.edge
        ));
    }
    // The node publishes states 0..=steps: the last frame's positions are those of state
    // `steps`, and its topology has the split events dated `steps` applied (read at that state,
    // by the step after it).
    let t0 = Instant::now();
    let steps = scenario.default_steps();
    for _ in 0..steps {
        world.step();
    }
    let mut positions = vec![Position::default(); world.mass_count()];
    world.write_positions(&mut positions);
    world.step();
    eprintln!(
        "crack-a: states 0..={steps} in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    let faces = block.faces(|a, _, axis| world.face_sewn(a, axis) == Some(false));
    (faces, positions)
}

/// Median milliseconds of `samples` runs of `f`.
fn median_ms(samples: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..samples)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[samples / 2]
}

fn report(what: &str, case: &str, samples: usize, ms: f64) {
    println!(
        "{{\"bench\":\"{what}\",\"case\":\"{case}\",\"samples\":{samples},\"median_ms\":{ms:.3}}}"
    );
}

fn outputs(
    case: &str,
    mesh: &Mesh,
    faces: &[BoundaryFace],
    positions: &[Position],
    block: &BoxModel,
) {
    let report = |what: &str, samples: usize, ms: f64| report(what, case, samples, ms);
    let Ok(entities) = EntityTable::from_model(&block.model_masses(), block.entity_count()) else {
        return;
    };
    for view in [View::Topology, View::Masses] {
        let mut b = FrameBuilder::new(view, block.edge);
        let _ = b.build(faces, positions, &entities);
        let ms = median_ms(5, || {
            let _ = b.build(faces, positions, &entities);
        });
        report(&format!("view_{}", view.name()), 5, ms);
        if view == View::Topology {
            // Every entity as a shrunk volume: the picture with the most hidden triangles.
            let mut r = Renderer::new(RenderOptions::default());
            let mesh = b.mesh().clone();
            report(
                "render_png_800x600_topology_view",
                3,
                median_ms(3, || drop(encode_png(&r.render(&mesh)))),
            );
        }
    }
    report("mesh_digest", 5, median_ms(5, || drop(mesh.digest())));
    report(
        "glb_bytes",
        3,
        median_ms(3, || drop(export::glb_bytes(mesh, "bench"))),
    );
    let mut r = Renderer::new(RenderOptions::default());
    report(
        "render_png_800x600",
        3,
        median_ms(3, || drop(encode_png(&r.render(mesh)))),
    );
    for (compression, codec) in [
        (SceneCompression::Lz4, "lz4"),
        (SceneCompression::Zstd, "zstd"),
    ] {
        scene_update(case, mesh, compression, codec);
    }
}

/// One frame's scene update into the scene MCAP, its chunks compressed by `compression`: the
/// time and the bytes a frame.
fn scene_update(case: &str, mesh: &Mesh, compression: SceneCompression, codec: &str) {
    // Into a file, as the node writes it (a growing `Vec` would add its reallocations).
    let path = std::env::temp_dir().join(format!(
        "frame_build-{}-{case}-{codec}.mcap",
        std::process::id()
    ));
    let Ok(file) = std::fs::File::create(&path) else {
        eprintln!("cannot create {}", path.display());
        return;
    };
    let Ok(mut rec) = SceneRecorder::new(std::io::BufWriter::new(file), "bench", compression)
    else {
        return;
    };
    let mut step = 0;
    let samples = 9;
    // A soft body moves every vertex every frame: a little deterministic noise on the positions,
    // so the compression sees what a real run gives it.
    let mut moving = mesh.clone();
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let ms = median_ms(samples, || {
        step += 21;
        for (p, rest) in moving.positions.iter_mut().zip(&mesh.positions) {
            for a in 0..3 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                p[a] = rest[a] + ((rng >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 1e-3;
            }
        }
        let info = FrameInfo {
            step,
            sim_time: step as f64 / 1050.0,
            split_events: 0,
        };
        let _ = rec.record(&moving, &info, "geometry", "");
    });
    let finished = rec.finish(true).is_ok();
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    let _ = std::fs::remove_file(&path);
    if finished {
        println!(
            "{{\"bench\":\"mcap_scene_update\",\"case\":\"{case}\",\"compression\":\"{codec}\",\"samples\":{samples},\"median_ms\":{ms:.3},\"bytes_per_frame\":{}}}",
            bytes / samples as u64
        );
    }
}
