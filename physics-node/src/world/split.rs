//! Splitting Mass-unions: a node's unions re-formed from its active duplets, each new union in
//! its own plane with the state of the union it came from, and one event per union that split.

use super::state::{World, slot_of};
use crate::kernel::{DUP_SLOTS, GUARD, PLANES, node_forces, one_plane};
use crate::lanes::LANES;
use crate::model::{NONE, node_components};
use common::ids::{MassId, UnionId};
use common::lattice::CORNERS;
use common::payload::SplitEvent;

impl World {
    /// Recomputes node `n`'s union labels from its active duplets and the union id of its masses,
    /// and gives each union its plane (see `kernel`), with its `1/M`. Returns the number of unions
    /// at the node. Planes only ever gain unions, so no state is moved here.
    pub(super) fn relabel(&mut self, n: usize) -> usize {
        let s0 = self.structure.node_start[n] as usize;
        let s1 = self.structure.node_start[n + 1] as usize;
        let d0 = self.structure.node_dup_start[n] as usize;
        let d1 = self.structure.node_dup_start[n + 1] as usize;
        let active = &self.dup_active[d0..d1];
        let (labels, count) =
            node_components(s1 - s0, &self.structure.dup_slots[d0..d1], |d| active[d]);
        let mut first = [NONE; 8];
        let mut plane = [0u8; 8];
        let mut size = [0usize; 8];
        for (i, si) in (s0..s1).enumerate() {
            let l = labels[i] as usize;
            self.slot_label[si] = labels[i];
            size[l] += 1;
            if first[l] == NONE {
                let m = self.structure.slot_mass[si];
                first[l] = m;
                // Label 0 holds the node's smallest slot: plane 0; any other union the plane of
                // its smallest slot.
                plane[l] = if l == 0 { 0 } else { slot_of(m) as u8 };
            }
        }
        let key = self.node_key[n] as usize;
        let (pencil, x) = self.grid.key_node(key);
        for pl in 0..PLANES {
            self.inv_mass[self.grid.inv_at(pl, pencil, x)] = 0.0;
        }
        self.node_planes[key] = 0;
        for (i, si) in (s0..s1).enumerate() {
            let m = self.structure.slot_mass[si];
            let l = labels[i] as usize;
            self.union_of[m as usize] = UnionId(first[l]);
            self.planes[self.grid.slot_row(pencil, slot_of(m)) + x] = plane[l];
            self.inv_mass[self.grid.inv_at(usize::from(plane[l]), pencil, x)] =
                self.inv_count[size[l]];
            self.pencil_planes[pencil] |= 1 << plane[l];
            self.node_planes[key] |= 1 << plane[l];
            self.group_planes[pencil * self.grid.groups + x / LANES] |= 1 << plane[l];
        }
        // The summaries of the rows through node x: per shift, the row from node
        // `LANES · gr + shift` holds x for one group `gr` at most.
        for shift in -1..=1isize {
            let Some(from) = x.checked_add_signed(-shift) else {
                continue;
            };
            let gr = from / LANES;
            if gr >= self.grid.groups {
                continue;
            }
            for slot in 0..PLANES {
                let at = (self.grid.slot_row(pencil, slot) + gr * LANES).wrapping_add_signed(shift);
                let mut b = [0u8; LANES];
                b.copy_from_slice(&self.planes[at..at + LANES]);
                self.row_planes[self.grid.row_plane(pencil, slot, gr, shift)] = one_plane(b);
            }
        }
        count
    }

    /// Inactivates duplet `d` for good.
    pub(super) fn inactivate(&mut self, d: usize) {
        if self.dup_active[d] {
            self.dup_active[d] = false;
            let ti = self.dup_trip_at[d] as usize;
            self.trip_level[ti] = f32::INFINITY;
            self.refresh_filter(ti);
            self.counters.active_duplets -= 1;
            self.counters.inactive_duplets += 1;
        }
    }

    /// Sets the filter of the threshold at index `ti` of `trip_level` (see `trip_filter`).
    pub(super) fn refresh_filter(&mut self, ti: usize) {
        let g = &self.grid;
        let (row, x) = (ti / g.row_len, ti % g.row_len - GUARD);
        let (pencil, ds) = (row / DUP_SLOTS, row % DUP_SLOTS);
        let at = g.filter_at(pencil, x / LANES, ds);
        self.trip_filter[at + x % LANES] = crate::lanes::bf16_at_most(self.trip_level[ti]);
        let inf = crate::lanes::bf16_at_most(f32::INFINITY);
        let live = self.trip_filter[at..at + LANES].iter().any(|&t| t != inf);
        let group = &mut self.group_live[pencil * g.groups + x / LANES];
        *group = (*group & !(1 << ds)) | (u16::from(live) << ds);
    }

    /// Splits the unions of the dirty nodes, in node order, emitting one event per union that split.
    fn split_dirty(&mut self) {
        self.dirty.sort_unstable();
        for i in 0..self.dirty.len() {
            let n = self.dirty[i] as usize;
            self.node_dirty[n] = false;
            self.split_node(n, false);
        }
        self.dirty.clear();
    }

    /// Re-forms node `n`'s unions from its active duplets: every new part takes the union's `u` and
    /// `v`, and one event per union that split is emitted. With `forces`, inside a step (after its
    /// pass), the node's unions are moved to step n + 1 again, each with its own force.
    pub(super) fn split_node(&mut self, n: usize, forces: bool) {
        let s0 = self.structure.node_start[n] as usize;
        let s1 = self.structure.node_start[n + 1] as usize;
        let k = s1 - s0;
        let key = self.node_key[n] as usize;
        let (pencil, x) = self.grid.key_node(key);
        let mut old = [0u8; 8];
        let mut old_plane = [0u8; 8];
        old[..k].copy_from_slice(&self.slot_label[s0..s1]);
        for i in 0..k {
            let slot = slot_of(self.structure.slot_mass[s0 + i]);
            old_plane[i] = self.planes[self.grid.slot_row(pencil, slot) + x];
        }
        let old_count = old[..k].iter().map(|&l| l as usize + 1).max().unwrap_or(0);
        let new_count = self.relabel(n);
        if new_count == old_count {
            return;
        }
        // Every new union takes the state of the union it came from (its plane is free: see
        // `relabel`): inside a step, the state of step n, which its `forces` move from.
        let (u, v) = if forces {
            (&mut self.u_prev, &mut self.v_prev)
        } else {
            (&mut self.u, &mut self.v)
        };
        for i in 0..k {
            let slot = slot_of(self.structure.slot_mass[s0 + i]);
            let now = self.planes[self.grid.slot_row(pencil, slot) + x];
            if now != old_plane[i] {
                for a in 0..3 {
                    let from = self.grid.state(usize::from(old_plane[i]), pencil, a) + x;
                    let to = self.grid.state(usize::from(now), pencil, a) + x;
                    u[to] = u[from];
                    v[to] = v[from];
                }
            }
        }
        if forces {
            self.reintegrate(n);
        }
        self.counters.unions += (new_count - old_count) as u64;
        // Events are dated with the state the sensors read.
        let step = self.counters.step;
        for ol in 0..old_count as u8 {
            let mut ev = SplitEvent {
                step,
                ..Default::default()
            };
            let mut part_of_new = [u8::MAX; 8];
            let mut parts = 0u8;
            for i in 0..k {
                if old[i] != ol {
                    continue;
                }
                let nl = self.slot_label[s0 + i] as usize;
                if part_of_new[nl] == u8::MAX {
                    part_of_new[nl] = parts;
                    parts += 1;
                }
                let j = ev.mass_count as usize;
                ev.masses[j] = MassId(self.structure.slot_mass[s0 + i]);
                ev.parts[j] = part_of_new[nl];
                ev.mass_count += 1;
            }
            if parts > 1 {
                ev.union = UnionId(ev.masses[0].0);
                ev.sequence = self.counters.split_events;
                self.counters.split_events += 1;
                // Capacity is reserved for the worst case; never reallocates.
                self.events.push(ev);
            }
        }
    }

    /// Moves node `n`'s unions from step n (`u_prev`, `v_prev`) to step n + 1 (`u`, `v`), each with
    /// the force of its own masses at step n (summed in ascending slot order), with the pass's
    /// arithmetic: after a split, the pass moved the unions as they were before it.
    fn reintegrate(&mut self, n: usize) {
        let s0 = self.structure.node_start[n] as usize;
        let s1 = self.structure.node_start[n + 1] as usize;
        let key = self.node_key[n] as usize;
        let (pencil, x) = self.grid.key_node(key);
        let node = self.structure.node_coords[n].map(|c| c as usize);
        let mut mass_force = [[0.0f32; 3]; CORNERS];
        node_forces::node_forces(
            &node_forces::State {
                grid: &self.grid,
                u: &self.u_prev,
                v: &self.v_prev,
                planes: &self.planes,
                ground_gap: &self.ground_gap,
                material: self.material,
                ground: self.ground,
            },
            node,
            &mut mass_force,
        );
        let mut sum = [[0.0f32; 3]; PLANES];
        for si in s0..s1 {
            let slot = slot_of(self.structure.slot_mass[si]);
            let pl = usize::from(self.planes[self.grid.slot_row(pencil, slot) + x]);
            for a in 0..3 {
                sum[pl][a] += mass_force[slot][a];
            }
        }
        let clamp = self.node_clamp[key];
        for (pl, f) in sum.iter().enumerate() {
            let inv = self.inv_mass[self.grid.inv_at(pl, pencil, x)];
            if inv <= 0.0 {
                continue;
            }
            for a in 0..3 {
                let s = self.grid.state(pl, pencil, a) + x;
                let (u, v) = (self.u_prev[s], self.v_prev[s]);
                let acc = f[a].mul_add(inv, self.gravity[a] as f32);
                let (mut u1, mut v1) = crate::lanes::verlet(u, v, acc, self.time_step_squared);
                if clamp != NONE {
                    let d = self.clamp_disp[clamp as usize][a];
                    (u1, v1) = (d, d - u);
                }
                self.u[s] = u1;
                self.v[s] = v1;
            }
        }
    }

    /// Inactivates every duplet for which `cut(duplet_index)` holds (as if its sensor tripped at
    /// the current state) and splits the unions. Returns the events, dated with the current step;
    /// the next [`World::step`] moves the new unions. Positions are untouched.
    pub fn inactivate_duplets(&mut self, mut cut: impl FnMut(usize) -> bool) -> &[SplitEvent] {
        self.events.clear();
        for n in 0..self.structure.node_count() {
            let mut tripped = false;
            for d in self.structure.node_dup_start[n] as usize
                ..self.structure.node_dup_start[n + 1] as usize
            {
                if self.dup_active[d] && cut(d) {
                    self.inactivate(d);
                    tripped = true;
                }
            }
            if tripped && !self.node_dirty[n] {
                self.dirty.push(n as u32);
                self.node_dirty[n] = true;
            }
        }
        self.split_dirty();
        &self.events
    }
}
