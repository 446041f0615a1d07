//! The G-map benchmark of issue 4: the same work as a reference CGAL 5.5 `Generalized_map<3>` run,
//! single-threaded, printed as JSON lines (one per grid and step, medians over the repetitions).
//!
//! `cargo bench -p topology-node` runs every grid with 5 repetitions;
//! `cargo bench -p topology-node -- --quick` runs the two small grids once;
//! `--reps N` and `--grid NXxNYxNZ` override.
//!
//! Protocol: cube `c = i + NX·(j + NY·k)`; internal face id `3·c + a` is the face between cube `c`
//! and `c + stride[a]` (kept when that neighbour exists), listed ascending; shuffled by Fisher–Yates
//! with splitmix64 seeded 42. Steps, each timed alone: `construct` (the topology from the model
//! message: hexahedra, association tables, sewing found from the unions), `is_valid`, `associate`
//! (every mass → its 6 volume-corner darts → back to the mass), `boundary@0`, `components@0`, then
//! cumulative unsews up to ⌊F/100⌋, ⌊F·10/100⌋ and F, each followed by `boundary@P` (vertex-id
//! refresh + extraction of every α3-free face as published), `fragments_searched@P` (the
//! fragments kept up to date from the faces just unsewn, as a frame does) and `components@P` (the
//! fragments recomputed by union-find over every entity). And `crack_row` / `crack_last_row`: a
//! crack across the middle, a row of faces a frame, the last row splitting the block in two.

use std::hint::black_box;
use std::time::Instant;
use testkit::fixtures::box_model;
use topology_node::Topology;

use common::ids::{EntityId, MassId};
use common::payload::BoundaryFace;
use common::random::SplitMix64;

/// Internal face ids of a grid, shuffled.
fn shuffled_faces(nx: u32, ny: u32, nz: u32) -> Vec<u32> {
    let mut ids = Vec::new();
    let n = nx * ny * nz;
    for c in 0..n {
        let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
        for (a, has) in [i + 1 < nx, j + 1 < ny, k + 1 < nz].into_iter().enumerate() {
            if has {
                ids.push(3 * c + a as u32);
            }
        }
    }
    let mut rng = SplitMix64::new(42);
    for i in (2..=ids.len()).rev() {
        let j = (rng.next() % i as u64) as usize;
        ids.swap(i - 1, j);
    }
    ids
}

fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// CGAL 5.5 reference medians from the issue (70×70×10 only), seconds or unsews/s.
fn cgal(step: &str) -> Option<f64> {
    Some(match step {
        "construct" => 0.108,
        "is_valid" => 0.062,
        "associate" => 0.028,
        "boundary@0" => 0.0151,
        "boundary@100" => 0.0179,
        "components@10" => 0.082,
        "components@100" => 0.037,
        "unsew@1" => 1.02e6,
        "unsew@10" => 1.20e6,
        "unsew@100" => 1.28e6,
        _ => return None,
    })
}

struct Args {
    reps: usize,
    grids: Vec<(u32, u32, u32)>,
}

fn parse_args() -> Result<Args, String> {
    let mut reps = 5;
    let mut grids = vec![(70, 70, 10), (35, 35, 10), (10, 10, 10)];
    let mut custom = Vec::new();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--bench" => {}
            "--quick" => {
                reps = 1;
                grids = vec![(35, 35, 10), (10, 10, 10)];
            }
            "--reps" => {
                reps = it
                    .next()
                    .and_then(|v| v.parse().ok())
                    .filter(|&r| r > 0)
                    .ok_or("--reps expects a positive integer")?;
            }
            "--grid" => {
                let v = it.next().ok_or("--grid expects NXxNYxNZ")?;
                let p: Vec<u32> = v.split('x').filter_map(|s| s.parse().ok()).collect();
                if p.len() != 3 || p.contains(&0) {
                    return Err(format!("--grid {v}: expected NXxNYxNZ, e.g. 70x70x10"));
                }
                custom.push((p[0], p[1], p[2]));
            }
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if !custom.is_empty() {
        grids = custom;
    }
    Ok(Args { reps, grids })
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("gmap bench: {e}");
            std::process::exit(2);
        }
    };
    let main_order = shuffled_faces(70, 70, 10);
    assert_eq!(main_order.len(), 140_700);
    assert_eq!(
        main_order[..8],
        [90332, 79739, 129947, 139981, 11152, 29932, 30502, 36512],
        "the shuffle must match the reference protocol"
    );
    for &(nx, ny, nz) in &args.grids {
        run_grid(nx, ny, nz, args.reps);
    }
}

/// `boundary@P` then `components@P`.
fn frame(
    topo: &mut Topology,
    p: u32,
    faces: &mut Vec<BoundaryFace>,
    record: &mut impl FnMut(String, f64, u64),
) {
    let t = Instant::now();
    topo.refresh_vertices();
    faces.clear();
    faces.extend(topo.boundary_faces());
    record(
        format!("boundary@{p}"),
        t.elapsed().as_secs_f64(),
        faces.len() as u64,
    );
    black_box(&faces);
    // The fragments kept up to date from the faces just unsewn (what a frame does), then all
    // recomputed by union-find: the same fragments.
    let t = Instant::now();
    topo.refresh_fragments_incrementally();
    record(
        format!("fragments_searched@{p}"),
        t.elapsed().as_secs_f64(),
        topo.fragment_count() as u64,
    );
    let searched = topo.fragment_count();
    let t = Instant::now();
    topo.refresh_fragments();
    record(
        format!("components@{p}"),
        t.elapsed().as_secs_f64(),
        topo.fragment_count() as u64,
    );
    assert_eq!(searched, topo.fragment_count());
}

/// A crack across the middle of the block (the faces between x = nx/2 − 1 and nx/2), unsewn a
/// row of `ny` faces a frame from the bottom up, each frame's fragments kept up to date:
/// `crack_row` (a row that leaves the block whole) and `crack_last_row` (the row that splits it
/// in two halves, a large part: the union-find's cost and the searches' before it).
fn crack(
    model_nx: u32,
    ny: u32,
    nz: u32,
    topo: &mut Topology,
    record: &mut impl FnMut(String, f64, u64),
) {
    let x = model_nx / 2 - 1;
    for k in 0..nz {
        for j in 0..ny {
            let c = x + model_nx * (j + ny * k);
            topo.unsew_face(EntityId(c), 1);
        }
        let t = Instant::now();
        topo.refresh_fragments_incrementally();
        let name = if k + 1 == nz {
            "crack_last_row"
        } else {
            "crack_row"
        };
        record(
            name.into(),
            t.elapsed().as_secs_f64(),
            topo.fragment_count() as u64,
        );
    }
    assert_eq!(topo.fragment_count(), 2);
}

fn run_grid(nx: u32, ny: u32, nz: u32, reps: usize) {
    let grid = format!("{nx}x{ny}x{nz}");
    let model = box_model(nx, ny, nz);
    let order = shuffled_faces(nx, ny, nz);
    let f = order.len();
    let levels = [(1, f / 100), (10, f * 10 / 100), (100, f)];
    let mut steps: Vec<(String, Vec<f64>, u64)> = Vec::new();
    let mut record =
        |name: String, secs: f64, count: u64| match steps.iter_mut().find(|s| s.0 == name) {
            Some(s) => s.1.push(secs),
            None => steps.push((name, vec![secs], count)),
        };
    let mut faces: Vec<BoundaryFace> = Vec::with_capacity(6 * model.header.entity_count as usize);
    let mut memory = None;
    for rep in 0..reps {
        let rss0 = rss_bytes();
        let t = Instant::now();
        let mut topo = Topology::from_model(&model.header, &model.masses).expect("box model");
        record("construct".into(), t.elapsed().as_secs_f64(), 0);
        if rep == 0 {
            let rss1 = rss_bytes();
            memory = Some((
                topo.dart_count(),
                topo.memory_bytes(),
                topo.gmap().memory_bytes(),
                rss1,
                rss0.zip(rss1).map(|(a, b)| b.saturating_sub(a)),
            ));
        }

        let t = Instant::now();
        let valid = topo.is_valid();
        record("is_valid".into(), t.elapsed().as_secs_f64(), 0);
        assert!(valid.is_ok(), "{valid:?}");

        let t = Instant::now();
        let mut n = 0u64;
        for m in 0..topo.mass_count() as u32 {
            for d in topo.volume_corner_of(MassId(m)) {
                n += u64::from(topo.mass_of(d).0 == m);
            }
        }
        record("associate".into(), t.elapsed().as_secs_f64(), 0);
        assert_eq!(black_box(n), 6 * topo.mass_count() as u64);

        frame(&mut topo, 0, &mut faces, &mut record);
        if nx >= 2 {
            let mut cracked =
                Topology::from_model(&model.header, &model.masses).expect("box model");
            crack(nx, ny, nz, &mut cracked, &mut record);
        }
        let mut done = 0;
        for (p, upto) in levels {
            let t = Instant::now();
            let mut unsewn = 0u64;
            for &id in &order[done..upto] {
                let (c, a) = (id / 3, (id % 3) as usize);
                unsewn += u64::from(topo.unsew_face(EntityId(c), 2 * a + 1));
            }
            let secs = t.elapsed().as_secs_f64();
            assert_eq!(unsewn as usize, upto - done);
            record(format!("unsew@{p}"), secs, (upto - done) as u64);
            done = upto;
            frame(&mut topo, p, &mut faces, &mut record);
        }
    }
    if let Some((darts, bytes, gmap_bytes, rss, rss_delta)) = memory {
        println!(
            "{}",
            serde_json::json!({
                "bench": "gmap", "grid": grid, "step": "memory", "darts": darts,
                "bytes": bytes, "bytes_per_dart": bytes as f64 / darts as f64,
                "gmap_bytes_per_dart": gmap_bytes as f64 / darts as f64,
                "rss_bytes_after_construction": rss,
                "rss_growth_bytes_during_construction": rss_delta,
                "cgal_bytes_per_dart": if grid == "70x70x10" { Some(48.0) } else { None },
            })
        );
    }
    for (name, mut secs, count) in steps {
        let reps = secs.len();
        let min = secs.iter().copied().fold(f64::INFINITY, f64::min);
        let med = median(&mut secs);
        let reference = if grid == "70x70x10" {
            cgal(&name)
        } else {
            None
        };
        let mut line = serde_json::json!({
            "bench": "gmap", "grid": grid, "step": name, "median_seconds": med,
            "min_seconds": min, "reps": reps,
        });
        if name.starts_with("unsew") {
            line["unsews"] = count.into();
            line["unsews_per_second"] = (count as f64 / med).into();
            line["cgal_unsews_per_second"] = reference.into();
        } else {
            if name.starts_with("boundary") {
                line["faces"] = count.into();
            } else if name.starts_with("components")
                || name.starts_with("fragments")
                || name.starts_with("crack")
            {
                line["fragments"] = count.into();
            }
            line["cgal_seconds"] = reference.into();
        }
        println!("{line}");
    }
}
