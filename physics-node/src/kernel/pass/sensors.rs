//! The sensors of a node slab: every active duplet's distance against its trip level, at step n.

use super::rows::{Lanes, Pass, prefetch_pencil};
use crate::kernel::grid::{GUARD, PLANES};
use crate::kernel::isa::Isa;
use crate::kernel::shared::hint_bytes;
use crate::lanes::{F8, LANES};
use crate::model::FACE_PLUS;
use std::ops::Range;

/// Reads the sensors of node slab `ns` at step n, appending the tripped nodes to `trips`, and
/// copies the step-n state around each into [`Pass::u_prev`] and [`Pass::v_prev`] where it lies
/// in the node slabs `interior` (the rest is copied after the pass).
#[inline(always)]
pub(super) fn sensors(
    isa: impl Isa,
    f: &Pass<'_>,
    ns: usize,
    interior: Range<usize>,
    trips: &mut Vec<(u32, u16)>,
    paths: &mut [u64; 2],
) {
    let g = f.grid;
    let four_e = F8::splat(4.0 * f.material.edge_length);
    for km in 0..g.mid_nodes {
        let pencil = ns * g.mid_nodes + km;
        // The pencils of the node slab after this one, which these sensors are the first to read
        // (its entity slab comes after them), two ahead: where a sensor along the slow axis is
        // still active. Their state, and where they are split the plane bytes and row summaries
        // the crack path looks up (without these, the realistic step took 1.06 of the time and
        // the mixed one 1.11, measured in one process).
        if ns + 2 < g.slow_nodes {
            for ahead in if km == 0 { 1..3 } else { 2..3 } {
                if km + ahead < g.mid_nodes && slow_sensors_live(f, pencil + ahead) {
                    prefetch_pencil(f, pencil + g.mid_nodes + ahead, false);
                    prefetch_planes(f, pencil + g.mid_nodes + ahead);
                }
            }
        }
        // Duplets along slow / mid exist only between two entity rows.
        let mut along = [true; 3];
        along[g.slow_axis] = ns >= 1 && ns + 1 < g.slow_nodes;
        along[g.mid_axis] = km >= 1 && km + 1 < g.mid_nodes;
        // Intact neighbourhoods (this pencil and those around it along the sensors' axes):
        // every node group is.
        let mut around = !f.lane_by_lane && f.pencil_planes[pencil] <= 1;
        if along[g.slow_axis] {
            around &= f.pencil_planes[pencil - g.mid_nodes] <= 1
                && f.pencil_planes[pencil + g.mid_nodes] <= 1;
        }
        if along[g.mid_axis] {
            around &= f.pencil_planes[pencil - 1] <= 1 && f.pencil_planes[pencil + 1] <= 1;
        }
        for grp in 0..g.groups {
            let i0 = grp * LANES;
            let mut tripped = [0u16; LANES];
            for axis in 0..3 {
                if !along[axis] {
                    continue;
                }
                // The duplet slots with an active duplet, and their lanes' trip levels rounded
                // down to bf16 (one 64-byte run): a lane whose distance is not above its filter
                // trips nothing, and where no lane's is, the exact levels stay unread.
                let live = ((f.group_live[pencil * g.groups + grp] >> (axis * 4)) & 0xF) as u8;
                if live == 0 {
                    continue;
                }
                let at = g.filter_at(pencil, grp, axis * 4);
                // (A plain loop: a closure would be compiled without the pass's vector
                // instructions where it is not inlined; see `crate::lanes`.)
                let mut filter = [F8::default(); 4];
                for (k, t) in filter.iter_mut().enumerate() {
                    *t = F8::load_bf16(f.trip_filter, at + k * LANES);
                }

                // The neighbour nodes N − e_axis and N + e_axis: pencil and x offset.
                let i = i0 as isize;
                let (pa, ia, pb, ib) = if axis == 0 {
                    (pencil, i - 1, pencil, i + 1)
                } else if axis == g.slow_axis {
                    (pencil - g.mid_nodes, i, pencil + g.mid_nodes, i)
                } else {
                    (pencil - 1, i, pencil + 1, i)
                };
                let at_a = g.state(0, pa, 0).wrapping_add_signed(ia);
                let at_b = g.state(0, pb, 0).wrapping_add_signed(ib);
                let intact = around
                    || (f.intact(g.node_row(pa).wrapping_add_signed(ia))
                        && f.intact(g.node_row(pb).wrapping_add_signed(ib)));
                if intact {
                    // A's and B's far masses are the unions of N − e_axis and N + e_axis for all
                    // four duplets of the axis: one distance for the four.
                    paths[0] += 2 * u64::from(live.count_ones());
                    let q = excess(f, at_a, at_b, axis, four_e);
                    // One compare against the lowest of the four filters first: a distance not
                    // above it is above none of them (the common case).
                    let lowest = filter[0].min(filter[1]).min(filter[2].min(filter[3]));
                    if !q.any_gt(lowest) {
                        continue;
                    }
                    for k in 0..4 {
                        if live & (1 << k) != 0 && q.any_gt(filter[k]) {
                            let t = F8::load(f.trip_level, g.trip_row(pencil, axis * 4 + k) + i0);
                            if q.any_gt(t) {
                                tripped_lanes(&mut tripped, q.gt_mask(t), axis * 4 + k);
                            }
                        }
                    }
                    continue;
                }
                let bit = 1usize << axis;
                for (k, &c) in FACE_PLUS[axis].iter().enumerate() {
                    if live & (1 << k) == 0 {
                        continue;
                    }
                    // A (slot s, on the negative side) has its far mass at N − e_axis in slot
                    // s | bit; B's is at N + e_axis in slot s.
                    let s = 7 - c;
                    let la = f.lanes(pa, s | bit, grp, ia - i, paths);
                    let lb = f.lanes(pb, s, grp, ib - i, paths);
                    let q = match (la, lb) {
                        (Lanes::One(a), Lanes::One(b)) => excess(
                            f,
                            at_a + a * g.plane_len,
                            at_b + b * g.plane_len,
                            axis,
                            four_e,
                        ),
                        _ => {
                            let [ua] = f.rows(isa, [f.u], la, pa, ia);
                            let [ub] = f.rows(isa, [f.u], lb, pb, ib);
                            excess_of(ua, ub, axis, four_e)
                        }
                    };
                    // As above: not above the filter, the exact levels stay unread.
                    if !q.any_gt(filter[k]) {
                        continue;
                    }
                    let t = F8::load(f.trip_level, g.trip_row(pencil, axis * 4 + k) + i0);
                    if q.any_gt(t) {
                        tripped_lanes(&mut tripped, q.gt_mask(t), axis * 4 + k);
                    }
                }
            }
            for (l, &t) in tripped.iter().enumerate() {
                if t != 0 {
                    let key = g.node_row(pencil) + i0 + l;
                    trips.push((key as u32, t));
                    g.around(
                        f.node_planes,
                        key,
                        |s| interior.contains(&s),
                        // SAFETY: node slabs `ns − 1..=ns + 1` are at step n until this part
                        // integrates node slab `ns − 1`, just after these sensors; only this part
                        // writes its interior slabs, and their copies.
                        |at| unsafe {
                            f.u_prev.set(at, f.u.get(at));
                            f.v_prev.set(at, f.v.get(at));
                        },
                    );
                }
            }
        }
    }
}

/// Whether some duplet along the slow axis is active at `pencil` (its sensor reads the pencils
/// beside it along that axis).
#[inline(always)]
fn slow_sensors_live(f: &Pass<'_>, pencil: usize) -> bool {
    let g = f.grid;
    let mut live = 0u16;
    for &l in &f.group_live[pencil * g.groups..(pencil + 1) * g.groups] {
        live |= l;
    }
    live & (0xF << (g.slow_axis * 4)) != 0
}

/// Sets duplet slot `ds` in the lanes of `mask`.
#[inline(always)]
fn tripped_lanes(tripped: &mut [u16; LANES], mut mask: u8, ds: usize) {
    while mask != 0 {
        let l = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        tripped[l] |= 1 << ds;
    }
}

/// A sensor's `|x_B − x_A|² − (2·edge)²` from the step-n displacements of its far masses A and B
/// (rows `at_a`, `at_b` of `u`).
#[inline(always)]
fn excess(f: &Pass<'_>, at_a: usize, at_b: usize, axis: usize, four_e: F8) -> F8 {
    // SAFETY: node slabs `ns − 1..=ns + 1` at step n: the part integrates node slab `ns − 1` just
    // after these sensors, the others later, and no other part writes them during the pass.
    let (a, b) = unsafe {
        (
            f.u.load3(at_a, f.grid.row_len),
            f.u.load3(at_b, f.grid.row_len),
        )
    };
    excess_of(a, b, axis, four_e)
}

/// [`excess`] of loaded displacements, without cancellation.
#[inline(always)]
fn excess_of(ua: [F8; 3], ub: [F8; 3], axis: usize, four_e: F8) -> F8 {
    let (o1, o2) = match axis {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let d = [ub[0] - ua[0], ub[1] - ua[1], ub[2] - ua[2]];
    let lead = (four_e + d[axis]) * d[axis];
    d[o2].mul_add(d[o2], d[o1].mul_add(d[o1], lead))
}

/// Hints the cache to load the plane bytes ([`Grid::slot_row`]) and row summaries
/// ([`Grid::row_plane`]) of every slot along `pencil`, where some node of it has split: what
/// [`Pass::lanes`] reads. (Hinting its node-plane bytes too made no difference measured.)
///
/// [`Grid::slot_row`]: crate::kernel::Grid::slot_row
/// [`Grid::row_plane`]: crate::kernel::Grid::row_plane
#[inline(always)]
fn prefetch_planes(f: &Pass<'_>, pencil: usize) {
    let g = f.grid;
    if f.pencil_planes[pencil] > 1 {
        let summaries = g.row_plane(pencil, 0, 0, -1);
        hint_bytes(f.row_planes, summaries, PLANES * g.groups * 3);
        hint_bytes(f.planes, g.slot_row(pencil, 0) - GUARD, PLANES * g.row_len);
    }
}
