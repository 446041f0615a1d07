//! One entity slab: its blocks' forces added into the force rings of the unions at their
//! corners, and the positions of step n published on the way.

use super::rows::{Lanes, Pass, bytes_equal, prefetch_pencil, real_lanes, zero_ring};
use crate::kernel::block::{Rows, block_forces};
use crate::kernel::grid::{EMPTY, GUARD, Grid};
use crate::kernel::isa::Isa;
use crate::kernel::shared::Shared;
use crate::lanes::{F8, LANES};
use crate::model::NONE;
use common::lattice::{CORNER_OFFSETS, CORNERS};
use common::payload::Position;
use std::mem::MaybeUninit;

/// No plane (a carry that is not there).
const NO_PLANE: usize = usize::MAX;

/// Zeroes the ring rows entity slab `js` adds into (`lo` of node slab `js`, `hi` of node slab
/// `js + 1`), then adds its entities' forces into them, and publishes their positions if
/// `publish`.
#[inline(always)]
pub(super) fn entity_slab(
    isa: impl Isa,
    f: &Pass<'_>,
    js: usize,
    publish_slab: bool,
    lo: &mut [f32],
    hi: &mut [f32],
    paths: &mut [u64; 2],
) {
    let g = f.grid;
    zero_ring(f, lo, js % 2, js);
    zero_ring(f, hi, (js + 1) % 2, js + 1);
    let gr = f.ground.as_ref();
    for km in 0..g.cells[g.mid_axis] {
        let mut cp = [0usize; CORNERS];
        let mut gap = [F8::default(); CORNERS];
        for c in 0..CORNERS {
            cp[c] = g.corner_pencil(js, km, c);
            gap[c] = F8::splat(f.ground_gap[cp[c]]);
        }
        let cells = g.cell_row(js, km);
        prefetch_next_pencil(f, js, km);
        // Per corner, what does not change along the pencil: whether it adds into the `lo` or
        // the `hi` ring, and its force row in plane 0 there (node 0); a plane is `ring_plane`
        // further.
        let ring_plane = g.mid_nodes * 3 * g.row_len;
        let mut upper = [false; CORNERS];
        let mut ring_slot = [0usize; CORNERS];
        let mut ring0 = [0usize; CORNERS];
        // And where its row summaries (block 0's; a block is 3 further) and plane bytes are.
        let mut summary = [0usize; CORNERS];
        let mut slots = [0usize; CORNERS];
        for c in 0..CORNERS {
            summary[c] = g.row_plane(cp[c], 7 - c, 0, isize::from(CORNER_OFFSETS[c][0] != 0));
            slots[c] = g.slot_row(cp[c], 7 - c);
            upper[c] = CORNER_OFFSETS[c][g.slow_axis] != 0;
            ring_slot[c] = if upper[c] { (js + 1) % 2 } else { js % 2 };
            ring0[c] =
                g.ring(ring_slot[c], 0, cp[c] % g.mid_nodes, 0) + usize::from(CORNER_OFFSETS[c][0]);
        }
        // Where the 4 node pencils around are intact, every corner is in plane 0 (or a ghost's).
        let mut intact = !f.lane_by_lane;
        for c in 0..CORNERS {
            intact &= f.pencil_planes[cp[c]] <= 1;
        }
        // A block's rows, overwritten for every block.
        let mut u = [F8::default(); CORNERS * 3];
        let mut v = [F8::default(); CORNERS * 3];
        // Per corner pair: the last lane of its `c + 1` rows' forces, still to be added to the
        // next block's first node, in the rows of plane `carried` (or none).
        let mut carry = [[0.0f32; 3]; CORNERS / 2];
        let mut carried = [NO_PLANE; CORNERS / 2];
        for b in 0..g.blocks {
            let i0 = b * LANES;
            // Per corner: the index of its x row where its 8 lanes are in one plane; else (bit c
            // of `mixed`) its lanes' plane bytes, read one vector per plane they use.
            let mut base = [0usize; CORNERS];
            let mut plane = [0usize; CORNERS];
            let mut each = [[EMPTY; LANES]; CORNERS];
            let mut mixed = 0u8;
            for c in 0..CORNERS {
                let x = i0 + usize::from(CORNER_OFFSETS[c][0]);
                let lanes = if intact {
                    paths[0] += 1;
                    Lanes::One(0)
                } else {
                    f.lanes_at(summary[c] + 3 * b, slots[c] + x, paths)
                };
                match lanes {
                    Lanes::One(p) => plane[c] = p,
                    Lanes::Each(bytes) => {
                        each[c] = bytes;
                        mixed |= 1 << c;
                    }
                }
                // A mixed corner is read from plane 0 here, and again by its lanes' planes below.
                base[c] = g.state(plane[c], cp[c], 0) + x;
            }
            // Every corner as one vector per row (`u` and `v` are written whole).
            // SAFETY: node slabs `js` and `js + 1` at step n: the part integrates node slab `js`
            // only after this entity slab, and no other part writes them during the pass.
            unsafe {
                f.u.load3x8(&mut u, &base, g.row_len);
                f.v.load3x8(&mut v, &base, g.row_len);
            }
            if mixed != 0 {
                gather(isa, f, &mut u, &mut v, &each, mixed, &cp, i0);
            }
            let mut force = block_forces(&u, &v, &f.material, gr, &gap);
            // Ghost lanes were read from the plane of their real neighbours: drop their forces.
            drop_ghost_forces(&mut force, f.block_real[cells / LANES + b]);
            // In corner order, whichever way each is added: the same sums, in the same order,
            // either way. Corners `c` (x offset 0) and `c + 1` (offset 1) add into the same rows,
            // one node apart: where both are in one plane, their rows are added in one pass
            // (`c`'s, then `c + 1`'s moved up one lane, its last lane carried to the next block's
            // first node), so that no row is read back while a store to it is in flight.
            for pair in 0..CORNERS / 2 {
                let (c0, c1) = (2 * pair, 2 * pair + 1);
                let ring = if upper[c0] { &mut *hi } else { &mut *lo };
                let joint = mixed & (3 << c0) == 0 && plane[c0] == plane[c1];
                if carried[pair] != NO_PLANE && !(joint && plane[c0] == carried[pair]) {
                    let at = ring0[c0] + carried[pair] * ring_plane + i0;
                    add_carry(ring, at, g.row_len, &carry[pair]);
                    carried[pair] = NO_PLANE;
                }
                if joint {
                    let at = ring0[c0] + plane[c0] * ring_plane + i0;
                    let rows = &mut ring[at..at + 2 * g.row_len + LANES];
                    for a in 0..3 {
                        let mut r = F8::load(rows, a * g.row_len);
                        if carried[pair] != NO_PLANE {
                            let mut first = F8::default();
                            first.0[0] = carry[pair][a];
                            r = r + first;
                        }
                        let (up, last) = force[c1 * 3 + a].shift_up();
                        ((r + force[c0 * 3 + a]) + up).store(rows, a * g.row_len);
                        carry[pair][a] = last;
                    }
                    carried[pair] = plane[c0];
                    continue;
                }
                for c in [c0, c1] {
                    if mixed & (1 << c) == 0 {
                        let at = ring0[c] + plane[c] * ring_plane + i0;
                        let rows = &mut ring[at..at + 2 * g.row_len + LANES];
                        for a in 0..3 {
                            force[c * 3 + a].add_to(rows, a * g.row_len);
                        }
                    } else {
                        let x = i0 + usize::from(CORNER_OFFSETS[c][0]);
                        scatter(
                            ring,
                            g,
                            ring_slot[c],
                            cp[c] % g.mid_nodes,
                            &force,
                            &each[c],
                            c,
                            x,
                        );
                    }
                }
            }
            if let (true, Some(out)) = (publish_slab, f.published.as_ref()) {
                publish(isa, f, out, &u, &cp, cells + i0, i0);
            }
        }
        // The last block's carries, into the node after it.
        for pair in 0..CORNERS / 2 {
            if carried[pair] != NO_PLANE {
                let ring = if upper[2 * pair] { &mut *hi } else { &mut *lo };
                let at = ring0[2 * pair] + carried[pair] * ring_plane + g.blocks * LANES;
                add_carry(ring, at, g.row_len, &carry[pair]);
            }
        }
    }
}

/// Hints the cache to fetch what the entity pencil after `km` of entity slab `js` reads first: the
/// state rows of the two node pencils it is the first to read (mid + 2), all planes in use there,
/// since the hardware prefetchers do not follow the dozens of rows a block reads. A plane that only
/// some node groups use, only there (with the node after each, which a block's corners read too):
/// the rest of its rows is never read. (Not the published positions it writes: they are streamed
/// past the caches, and fetching their lines first cost 2–4 % of the step, measured in one process.)
#[inline(always)]
fn prefetch_next_pencil(f: &Pass<'_>, js: usize, km: usize) {
    let g = f.grid;
    if km + 1 < g.cells[g.mid_axis] {
        for os in 0..2 {
            prefetch_pencil(f, (js + os) * g.mid_nodes + km + 2, true);
        }
    }
}

/// Sets to +0 the forces of the lanes of a block that are ghosts (bit `l` of `real` clear).
#[inline(always)]
fn drop_ghost_forces(force: &mut Rows, real: u8) {
    if real != 0xFF {
        for r in force.iter_mut() {
            *r = F8::select_bits(real, *r, F8::default());
        }
    }
}

/// Adds a corner pair's carried last lane (one value per coordinate) into the node at `at` of the
/// 3 rows `row` apart.
#[inline(always)]
fn add_carry(ring: &mut [f32], at: usize, row: usize, carry: &[f32; 3]) {
    for (a, &c) in carry.iter().enumerate() {
        ring[at + a * row] += c;
    }
}

/// `u` and `v` of the `mixed` corners of a block (where a crack runs through it).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather(
    isa: impl Isa,
    f: &Pass<'_>,
    u: &mut Rows,
    v: &mut Rows,
    each: &[[u8; LANES]; CORNERS],
    mixed: u8,
    cp: &[usize; CORNERS],
    i0: usize,
) {
    for c in (0..CORNERS).filter(|c| mixed & (1 << c) != 0) {
        let x = (i0 + usize::from(CORNER_OFFSETS[c][0])) as isize;
        let [uc, vc] = f.rows(isa, [f.u, f.v], Lanes::Each(each[c]), cp[c], x);
        for a in 0..3 {
            u[c * 3 + a] = uc[a];
            v[c * 3 + a] = vc[a];
        }
    }
}

/// Adds the forces of corner `c` of a block into its lanes' unions' rows (planes `each`) of ring
/// slot `r`, mid coordinate `km`, from node `x`: one vector into each plane the lanes use, with
/// the other lanes' forces masked to +0 (an accumulator that starts at +0 is never −0, so adding
/// +0 changes no bit).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn scatter(
    ring: &mut [f32],
    g: &Grid,
    r: usize,
    km: usize,
    force: &Rows,
    each: &[u8; LANES],
    c: usize,
    x: usize,
) {
    let mut todo = real_lanes(each);
    while todo != 0 {
        let p = each[todo.trailing_zeros() as usize];
        let lanes = bytes_equal(each, p);
        todo &= !lanes;
        let at = g.ring(r, usize::from(p), km, 0) + x;
        for a in 0..3 {
            F8::select_bits(lanes, force[c * 3 + a], F8::default())
                .add_to(ring, at + a * g.row_len);
        }
    }
}

/// Writes the positions (rest + u, f32) of a block's real entities' masses into `out`: per lane,
/// the 24 rows (corner, axis) in order are its entity's 8 positions, so three 8 × 8 transposes
/// give each entity's 96 bytes as three vectors.
#[inline(always)]
fn publish(
    isa: impl Isa,
    f: &Pass<'_>,
    out: &Shared<MaybeUninit<Position>>,
    u: &Rows,
    cp: &[usize; CORNERS],
    cells: usize,
    i0: usize,
) {
    let mut pos = [F8::default(); CORNERS * 3];
    for c in 0..CORNERS {
        let ox = usize::from(CORNER_OFFSETS[c][0]);
        let rest = f.rest_pencil[cp[c]];
        pos[c * 3] = F8::load(f.rest_x, GUARD + i0 + ox) + u[c * 3];
        pos[c * 3 + 1] = F8::splat(rest[1]) + u[c * 3 + 1];
        pos[c * 3 + 2] = F8::splat(rest[2]) + u[c * 3 + 2];
    }
    let mut t = [[F8::default(); LANES]; 3];
    for (k, tk) in t.iter_mut().enumerate() {
        let mut rows = [F8::default(); LANES];
        rows.copy_from_slice(&pos[k * LANES..(k + 1) * LANES]);
        *tk = isa.transpose8(&rows);
    }
    for l in 0..LANES {
        let m0 = f.cell_mass[cells + l];
        if m0 == NONE {
            continue;
        }
        let m0 = m0 as usize;
        // SAFETY: the masses of one entity of this part's own entity slab.
        let dst = unsafe { out.slice(m0..m0 + CORNERS) };
        let p = dst.as_mut_ptr().cast::<f32>();
        const _: () = assert!(std::mem::size_of::<Position>() * CORNERS == 3 * 32);
        // An entity's 96 bytes are 32-byte aligned where the sample is (it is, as loaned and in
        // the bench: 64 bytes): then streamed past the caches (the pass ends with a fence).
        let stream = (p as usize).is_multiple_of(32);
        for (k, tk) in t.iter().enumerate() {
            // SAFETY: `dst` is 8 `Position`s, `#[repr(C)]` triples of f32: 96 bytes, written as
            // three 32-byte vectors, streamed where aligned (checked), else unaligned.
            unsafe {
                if stream {
                    isa.stream8(p.add(k * LANES), tk[l]);
                } else {
                    p.add(k * LANES).cast::<F8>().write_unaligned(tk[l]);
                }
            }
        }
    }
}
