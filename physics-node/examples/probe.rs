//! Runs a scenario without any IPC and prints its counters as JSON lines, to tune parameters:
//! `cargo run --release -p physics-node --example probe -- scenarios/small.toml [seconds] [every]`.

use physics_node::scenario::Scenario;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let file = PathBuf::from(args.next().ok_or("usage: probe FILE [seconds] [every]")?);
    let scenario = Scenario::load(&file)?;
    let seconds: f64 = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(scenario.duration);
    let every: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(105);
    let mut world = scenario.build()?;
    let steps = (seconds / world.time_step()).round() as u64;
    let started = std::time::Instant::now();
    println!(
        "{{\"entities\":{},\"masses\":{},\"duplets\":{},\"stability_ratio\":{:.3}}}",
        world.entity_count(),
        world.mass_count(),
        world.duplet_count(),
        physics_node::stability(&scenario.parameters).ratio()
    );
    for s in 1..=steps {
        world.step();
        if s % every == 0 || s == steps {
            let c = world.counters();
            let (mut zmin, mut zmax) = (f64::MAX, f64::MIN);
            for m in 0..world.mass_count() {
                let z = world.position(m)[2];
                zmin = zmin.min(z);
                zmax = zmax.max(z);
            }
            println!(
                "{{\"step\":{},\"t\":{:.3},\"splits\":{},\"inactive\":{},\"unions\":{},\"ke\":{:.4e},\"zmin\":{:.4},\"zmax\":{:.4}}}",
                s,
                world.time(),
                c.split_events,
                c.inactive_duplets,
                c.unions,
                world.kinetic_energy(),
                zmin,
                zmax
            );
        }
    }
    let frags = world.fragments();
    let mut sizes = std::collections::BTreeMap::<u32, usize>::new();
    for f in frags {
        *sizes.entry(f).or_default() += 1;
    }
    let mut by_size: Vec<usize> = sizes.values().copied().collect();
    by_size.sort_unstable_by(|a, b| b.cmp(a));
    let singles = by_size.iter().filter(|&&s| s == 1).count();
    println!(
        "{{\"fragments\":{},\"largest\":{:?},\"single_entity_fragments\":{}}}",
        by_size.len(),
        &by_size[..by_size.len().min(8)],
        singles
    );
    // Where the inactive duplets are: a histogram of their rest x over 12 bins.
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for d in 0..world.duplet_count() {
        let x = world.duplet_position(d)[0];
        lo = lo.min(x);
        hi = hi.max(x);
    }
    let mut bins = [0usize; 12];
    for d in (0..world.duplet_count()).filter(|&d| !world.duplet_active(d)) {
        let x = world.duplet_position(d)[0];
        let b = (((x - lo) / (hi - lo + 1e-12)) * 12.0) as usize;
        bins[b.min(11)] += 1;
    }
    println!("{{\"inactive_by_x\":{bins:?}}}");
    // A top view of the cracks: per (i, j) column, '#' if any x- or y-face through it is unsewn,
    // '.' otherwise (2×2 columns per character when wider than 80).
    if std::env::var_os("PROBE_MAP").is_some() {
        let mut nx = 0;
        let mut ny = 0;
        for e in 0..world.entity_count() {
            let c = world.entity_cell(e);
            nx = nx.max(c[0] as usize + 1);
            ny = ny.max(c[1] as usize + 1);
        }
        let step = if nx > 80 { 2 } else { 1 };
        let mut map = vec![vec![false; nx.div_ceil(step)]; ny.div_ceil(step)];
        for e in 0..world.entity_count() {
            let c = world.entity_cell(e);
            for axis in 0..2 {
                if world.face_sewn(e, axis) == Some(false) {
                    map[c[1] as usize / step][c[0] as usize / step] = true;
                }
            }
        }
        for row in map.iter().rev() {
            let line: String = row.iter().map(|&b| if b { '#' } else { '.' }).collect();
            println!("{line}");
        }
    }
    let wall = started.elapsed().as_secs_f64();
    println!(
        "{{\"wall_seconds\":{wall:.3},\"steps_per_second\":{:.1}}}",
        steps as f64 / wall
    );
    Ok(())
}
