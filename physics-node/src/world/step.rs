//! Advancing a [`World`]: the threads and parts of the pass, and one step (the pass, then the
//! splits of the unions whose duplets tripped, in node order).

use super::state::{PARTS_PER_THREAD, World};
use crate::kernel::pass::{self, Part, Pass};
use crate::kernel::{DUP_SLOTS, PLANES, Shared};
use crate::lanes::LANES;
use crate::pool::Pool;
use common::payload::{Position, SplitEvent};
use std::mem::MaybeUninit;
use std::sync::Mutex;

impl World {
    /// Whether the kernel reads a block's corner (or a node group's sensor slot) as one vector
    /// where its 8 lanes' unions sit in one plane (default: yes). Off, every row takes the general
    /// path (by its lanes' planes), as where a crack runs through the block: the same bits, for
    /// tests and for benchmarking that worst case.
    #[doc(hidden)]
    pub fn set_union_shortcuts(&mut self, on: bool) {
        self.lane_by_lane = !on;
    }

    /// How split the layout is, for profiling: the fractions of node pencils and of node groups
    /// that use more than plane 0, and the planes in use per node group (1 intact, 8 shattered).
    #[doc(hidden)]
    pub fn layout_spread(&self) -> [f64; 3] {
        let many = |m: &[u8]| m.iter().filter(|&&p| p > 1).count() as f64 / m.len().max(1) as f64;
        let used: u64 = self
            .group_planes
            .iter()
            .map(|p| u64::from(p.count_ones()))
            .sum();
        let groups = self.group_planes.iter().filter(|&&p| p != 0).count().max(1);
        [
            many(&self.pencil_planes),
            many(&self.group_planes),
            used as f64 / groups as f64,
        ]
    }

    /// Rows of 8 lanes read, since the last [`World::set_threads`], as one vector and by the
    /// general path (by their lanes' planes). For tests and profiling.
    #[doc(hidden)]
    pub fn read_paths(&self) -> [u64; 2] {
        let mut total = [0u64; 2];
        for part in &self.parts {
            let part = part.lock().unwrap_or_else(|p| p.into_inner());
            for (t, p) in total.iter_mut().zip(part.paths) {
                *t += p;
            }
        }
        total
    }

    /// Runs the step on `threads` threads (≥ 1; default 1). Results are bit-identical whatever the
    /// count: each part takes a fixed range of slabs and computes exactly what one thread would for
    /// them (every union's force rows are written by one entity slab each, in a fixed order);
    /// tripped sensors are merged in node order. With several threads the step is cut into
    /// [`PARTS_PER_THREAD`] parts per thread, handed to whichever thread is free: a thread that
    /// loses its core to another process then holds up one part, not half the step.
    pub fn set_threads(&mut self, threads: usize) {
        // No more parts than slabs: a part without work is only a thread that waits.
        let threads = threads.max(1).min(self.grid.slow_nodes);
        self.pool = Pool::new(threads);
        let parts = if self.pool.threads() > 1 {
            (self.pool.threads() * PARTS_PER_THREAD).min(self.grid.slow_nodes)
        } else {
            1
        };
        let split = |n: usize, p: usize| p * n / parts..(p + 1) * n / parts;
        self.edge_slab.fill(false);
        self.parts = (0..parts)
            .map(|p| {
                let node_slabs = split(self.grid.slow_nodes, p);
                let nodes = node_slabs.len() * self.grid.mid_nodes * self.grid.groups * LANES;
                let edges = [p > 0, p + 1 < parts];
                for (s, e) in [
                    (node_slabs.start, edges[0]),
                    (node_slabs.end.wrapping_sub(1), edges[1]),
                ] {
                    if e && s < self.grid.slow_nodes {
                        self.edge_slab[s] = true;
                    }
                }
                Mutex::new(Part {
                    node_slabs,
                    edges,
                    ring_lo: vec![0.0; self.grid.ring_len()],
                    ring_hi: vec![0.0; self.grid.ring_len()],
                    edge_u: if edges == [false; 2] {
                        Vec::new()
                    } else {
                        vec![0.0; self.grid.ring_len()]
                    },
                    edge_v: if edges == [false; 2] {
                        Vec::new()
                    } else {
                        vec![0.0; self.grid.ring_len()]
                    },
                    trips: Vec::with_capacity(nodes),
                    paths: [0; 2],
                })
            })
            .collect();
    }

    /// The bytes one step reads or writes in the engine's arrays, each counted once (what crosses
    /// the memory bus when nothing stays in cache): per node group and plane in use, `u`, `v` of
    /// step n read and those of step n + 1 written back (in place), and `1/M` read; per pencil the
    /// plane bytes and node masks; per node group the 12 × 8 trip-level filters (bf16) and the
    /// live-slot mask; the cells; and the published positions. (The force rings stay in cache; an
    /// exact trip level is read only where a distance passes its filter, and is not counted.) For
    /// the benchmark's GB/s.
    #[doc(hidden)]
    pub fn bytes_per_step(&self) -> u64 {
        let g = &self.grid;
        let row = g.row_len as u64;
        let f = std::mem::size_of::<f32>() as u64;
        let planes: u64 = self
            .group_planes
            .iter()
            .map(|p| u64::from(p.count_ones()))
            .sum();
        let per_plane = (2 * 3 + 2 * 3 + 1) * LANES as u64 * f;
        let filters =
            (DUP_SLOTS * LANES * std::mem::size_of::<u16>() + std::mem::size_of::<u16>()) as u64;
        let per_pencil = (PLANES as u64 + 1) * row + g.groups as u64 * filters;
        let cells = (g.cell_len() * std::mem::size_of::<u32>()) as u64;
        let published = (self.masses * std::mem::size_of::<Position>()) as u64;
        planes * per_plane + g.pencils() as u64 * per_pencil + cells + published
    }

    /// Threads the step runs on.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Advances one step: reads every sensor at the current state (step `s`) and splits the unions
    /// whose duplets tripped, then moves every union with its summed force to step `s + 1`.
    /// Returns the split events, dated `s` (sequence numbers assigned).
    pub fn step(&mut self) -> &[SplitEvent] {
        self.advance(None)
    }

    /// [`World::step`], writing on the way the positions of step `s` (f32, every mass, by mass id)
    /// into `out`, e.g. a loaned shared-memory sample: the positions that the returned events are
    /// dated with. Every element of `out` is written.
    ///
    /// # Panics
    /// If `out.len()` is not the mass count.
    pub fn step_publishing(&mut self, out: &mut [MaybeUninit<Position>]) -> &[SplitEvent] {
        assert_eq!(out.len(), self.masses, "one position per mass");
        self.advance(Some(Shared::new(out)))
    }

    fn advance(&mut self, out: Option<Shared<MaybeUninit<Position>>>) -> &[SplitEvent] {
        self.events.clear();
        let t_next = (self.counters.step + 1) as f64 * self.time_step;
        for (d, c) in self.clamp_disp.iter_mut().zip(&self.clamps) {
            *d = c.displacement(t_next).map(|v| v as f32);
        }
        {
            let pass = Pass {
                grid: &self.grid,
                u: Shared::new(&mut self.u),
                v: Shared::new(&mut self.v),
                u_prev: Shared::new(&mut self.u_prev),
                v_prev: Shared::new(&mut self.v_prev),
                inv_mass: &self.inv_mass,
                node_clamp: &self.node_clamp,
                pencil_clamped: &self.pencil_clamped,
                clamp_disp: &self.clamp_disp,
                gravity: self.gravity.map(|g| g as f32),
                time_step_squared: self.time_step_squared,
                planes: &self.planes,
                row_planes: &self.row_planes,
                pencil_planes: &self.pencil_planes,
                node_planes: &self.node_planes,
                group_planes: &self.group_planes,
                trip_level: &self.trip_level,
                trip_filter: &self.trip_filter,
                group_live: &self.group_live,
                cell_mass: &self.cell_mass,
                block_real: &self.block_real,
                rest_x: &self.rest_x,
                rest_pencil: &self.rest_pencil,
                ground_gap: &self.ground_gap,
                material: self.material,
                ground: self.ground,
                published: out,
                lane_by_lane: self.lane_by_lane,
            };
            let parts = &self.parts;
            self.pool.run(parts.len(), &|part| {
                let mut part = parts[part].lock().unwrap_or_else(|p| p.into_inner());
                pass::run(&pass, &mut part);
            });
        }
        // The step-n state around the tripped nodes in the parts' edge slabs (which the pass left
        // at step n), then those slabs' step n + 1 state from the parts' edge buffers.
        self.trips.clear();
        for part in &self.parts {
            let part = part.lock().unwrap_or_else(|p| p.into_inner());
            for &(key, mask) in &part.trips {
                self.trips.push((self.key_struct[key as usize], key, mask));
                let edge = &self.edge_slab;
                self.grid.around(
                    &self.node_planes,
                    key as usize,
                    |s| edge[s],
                    |at| {
                        self.u_prev[at] = self.u[at];
                        self.v_prev[at] = self.v[at];
                    },
                );
            }
        }
        for part in &self.parts {
            let part = part.lock().unwrap_or_else(|p| p.into_inner());
            part.copy_edges(
                &self.grid,
                &self.pencil_planes,
                &self.group_planes,
                &mut self.u,
                &mut self.v,
            );
        }
        // Splits in node order, whatever the thread count (no allocation: sorts in place). Each
        // split node's unions are moved again from step n, each with its own force.
        self.trips.sort_unstable();
        for i in 0..self.trips.len() {
            let (n, key, mask) = self.trips[i];
            for ds in 0..DUP_SLOTS {
                if mask & (1 << ds) != 0 {
                    self.inactivate(self.key_dup[key as usize * DUP_SLOTS + ds] as usize);
                }
            }
            self.split_node(n as usize, true);
        }
        self.counters.step += 1;
        &self.events
    }
}
