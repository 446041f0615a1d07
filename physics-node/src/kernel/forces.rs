//! The step's pass: per slab, interaction and ground forces into the unions' force rows, the
//! published positions, the sensors, and the integration (see the [module docs](super)).

use super::{
    DUP_SLOTS, EMPTY, GUARD, Grid, Ground, Isa, LANES, MIXED, Material, PLANES, Shared, dispatch,
};
use crate::lanes::{F8, pair_force};
use crate::model::{FACE_PLUS, NONE};
use common::lattice::{BODY_DIAGONALS, CORNER_OFFSETS, CORNERS, EDGES};
use common::payload::Position;
use std::mem::MaybeUninit;
use std::ops::Range;

/// No plane (a carry that is not there).
const NO_PLANE: usize = usize::MAX;

/// Corner × coordinate rows of one entity block.
pub(crate) type Rows = [F8; CORNERS * 3];

/// What the pass reads, and where it writes.
#[derive(Debug)]
pub(crate) struct Forces<'a> {
    pub g: &'a Grid,
    /// Displacements from rest `u` and last-step displacements `v` of every union at step n
    /// ([`Grid::state`]), read only.
    pub u: &'a [f32],
    pub v: &'a [f32],
    /// The same at step n + 1, written: each part writes its own node slabs.
    pub u_next: Shared<f32>,
    pub v_next: Shared<f32>,
    /// `1/M` of each plane's union per node ([`Grid::inv_at`]), 0 where the plane is not in use.
    pub inv_mass: &'a [f32],
    /// Per node ([`Grid::node_row`]): its clamp, or NONE.
    pub clamp: &'a [u32],
    /// Per pencil: some node of it is clamped.
    pub pencil_clamped: &'a [bool],
    /// Per clamp: the displacement from rest at step n+1.
    pub clamp_disp: &'a [[f32; 3]],
    pub gravity: [f32; 3],
    pub dt2: f32,
    /// Plane of every slot's union, or [`EMPTY`] ([`Grid::slot_row`]).
    pub planes: &'a [u8],
    /// Per row of 8 slots the pass reads, the one plane of its unions, or [`MIXED`]
    /// ([`Grid::row_plane`]).
    pub row_planes: &'a [u8],
    /// Per pencil: the planes in use at some node of it (bit mask).
    pub pencil_planes: &'a [u8],
    /// Per node ([`Grid::node_row`]): the planes in use there (bit mask; 1 for an intact node, 0
    /// for none).
    pub node_planes: &'a [u8],
    /// Per node group (`pencil · groups + group`): the planes in use there.
    pub group_planes: &'a [u8],
    /// Per node and duplet slot: the sensor's trip level, `d² − (2·edge)²` with `d` the distance
    /// it trips past (+∞ when there is no duplet or it is inactive).
    pub thr: &'a [f32],
    /// Per node group and duplet slot (`(pencil · groups + group) · 12 + slot`): the smallest of
    /// its 8 thresholds (+∞ when none is active).
    pub thr_min: &'a [f32],
    /// Per cell: the mass id of its corner 0 (`8·entity`), or NONE for a ghost.
    pub cell_mass: &'a [u32],
    /// Per entity block (per-cell index / 8): bit `l` set where lane `l` is an entity, not a
    /// ghost.
    pub block_real: &'a [u8],
    /// Rest x of node `i` at `GUARD + i`.
    pub rest_x: &'a [f32],
    /// Per pencil: rest coordinates (its y and z; x unused).
    pub rest_pencil: &'a [[f32; 3]],
    /// Per pencil: ground height minus the rest z.
    pub ground_gap: &'a [f32],
    pub material: Material,
    pub ground: Option<Ground>,
    /// Where the positions of step n go (every mass's), if anywhere.
    pub out: Option<Shared<MaybeUninit<Position>>>,
    /// Read every row by the general path (by its lanes' planes), for tests: the same bits.
    pub lane_by_lane: bool,
}

/// A part's share of the pass, its force rings, and what it found.
///
/// A part owns node slabs `a..b`: it reads their sensors and integrates them. It computes entity
/// slabs `a − 1..b` (the first again, without publishing it: the part before computes it too),
/// since node slab `j` needs the forces of entity slabs `j − 1` and `j`. Entity slab `j` adds into
/// the `lo` ring rows of node slab `j` and the `hi` rows of node slab `j + 1` (ring slot = slab
/// mod 2), and a union's force is `lo + hi`: summed in one order whatever the thread count, and
/// kept in cache between the slab that makes it and the slab that uses it.
#[derive(Debug, Default)]
pub(crate) struct Part {
    /// Node slabs it owns.
    pub node_slabs: Range<usize>,
    /// Force rings ([`Grid::ring`]).
    pub lo: Vec<f32>,
    pub hi: Vec<f32>,
    /// Node keys whose sensors tripped, with the tripped duplet slots, in node-key order.
    pub trips: Vec<(u32, u16)>,
    /// Rows read as one vector, and by the general path (for tests and profiling).
    pub paths: [u64; 2],
}

/// How the 8 lanes of a block's corner (or a node group's slot) find their union: all in one plane,
/// or each its own (`EMPTY` for none).
#[derive(Clone, Copy)]
enum Lanes {
    One(usize),
    Each([u8; LANES]),
}

impl Forces<'_> {
    /// The lanes' planes for the slot row of `slot` along `pencil` from node `LANES · grp +
    /// shift`, by its summary ([`super::one_plane`]). Empty slots (ghost cells, guards) do not count:
    /// their lanes are read from any plane and their results dropped by the caller.
    #[inline(always)]
    fn lanes(
        &self,
        pencil: usize,
        slot: usize,
        grp: usize,
        shift: isize,
        paths: &mut [u64; 2],
    ) -> Lanes {
        let g = self.g;
        let at = (g.slot_row(pencil, slot) + grp * LANES).wrapping_add_signed(shift);
        self.lanes_at(g.row_plane(pencil, slot, grp, shift), at, paths)
    }

    /// [`Forces::lanes`] of the row whose summary is at `summary` and whose plane bytes start at
    /// `at`.
    #[inline(always)]
    fn lanes_at(&self, summary: usize, at: usize, paths: &mut [u64; 2]) -> Lanes {
        let one = self.row_planes[summary];
        if one != MIXED && !self.lane_by_lane {
            paths[0] += 1;
            return Lanes::One(usize::from(one));
        }
        let mut b = [0u8; LANES];
        b.copy_from_slice(&self.planes[at..at + LANES]);
        paths[1] += 1;
        Lanes::Each(b)
    }

    /// Whether the 8 nodes from node key `at` hold one union each (in plane 0) or none: then every
    /// slot there is in plane 0 or empty.
    #[inline(always)]
    fn intact(&self, at: usize) -> bool {
        let mut b = [0u8; LANES];
        b.copy_from_slice(&self.node_planes[at..at + LANES]);
        !self.lane_by_lane && u64::from_le_bytes(b) & !0x0101_0101_0101_0101 == 0
    }

    /// The 3 rows of each of the state arrays `s` ([`Forces::u`], [`Forces::v`]) for the unions of
    /// 8 consecutive nodes from `i0` along `pencil` (`i0` may be −1: the guards), found by `lanes`
    /// (zero for an empty slot).
    #[inline(always)]
    fn rows<const N: usize>(
        &self,
        s: [&[f32]; N],
        lanes: Lanes,
        pencil: usize,
        i0: isize,
    ) -> [[F8; 3]; N] {
        let g = self.g;
        let mut out = [[F8::default(); 3]; N];
        match lanes {
            Lanes::One(p) => {
                let at = g.state(p, pencil, 0).wrapping_add_signed(i0);
                for n in 0..N {
                    out[n] = F8::load3(s[n], at, g.row);
                }
            }
            Lanes::Each(b) => {
                // A crack through the row: one vector from each plane its lanes use (rarely more
                // than two), each kept in its own lanes; +0 in empty lanes.
                let mut todo = real_lanes(&b);
                while todo != 0 {
                    let p = b[todo.trailing_zeros() as usize];
                    let (mine, lanes) = lanes_in(&b, p);
                    todo &= !lanes;
                    let at = g.state(usize::from(p), pencil, 0).wrapping_add_signed(i0);
                    for n in 0..N {
                        let r = F8::load3(s[n], at, g.row);
                        for a in 0..3 {
                            out[n][a] = F8::select_pos(mine, r[a], out[n][a]);
                        }
                    }
                }
            }
        }
        out
    }
}

/// The forces of a block's entities' 16 interactions (and the ground) on their 8 masses each, from
/// displacements `u`, last-step displacements `v`, and per corner the ground gap.
#[inline(always)]
pub(crate) fn block_forces(
    u: &Rows,
    v: &Rows,
    m: &Material,
    ground: Option<&Ground>,
    gap: &[F8; CORNERS],
) -> Rows {
    let mut acc = [F8::default(); CORNERS * 3];
    // Unrolled, so that every row index and rest vector is a constant.
    macro_rules! pairs {
        ($table:ident, $k:ident, $z:ident, $l0:ident; $($i:literal)*) => {
            $({
                let (a, b) = ($table[$i][0] as usize, $table[$i][1] as usize);
                let (oa, ob) = (CORNER_OFFSETS[a], CORNER_OFFSETS[b]);
                let mut d = [F8::default(); 3];
                let mut dd = [F8::default(); 3];
                for x in 0..3 {
                    d[x] = u[a * 3 + x] - u[b * 3 + x];
                    // The rest vector x_a − x_b: ± one edge along the axes where the corners differ.
                    if oa[x] != ob[x] {
                        let r = if oa[x] > ob[x] { m.edge } else { -m.edge };
                        d[x] = d[x] + F8::splat(r);
                    }
                    dd[x] = v[a * 3 + x] - v[b * 3 + x];
                }
                let f = pair_force(d, dd, F8::splat(m.$k), F8::splat(m.$z), F8::splat(m.$l0));
                for x in 0..3 {
                    acc[a * 3 + x] = acc[a * 3 + x] + f[x];
                    acc[b * 3 + x] = acc[b * 3 + x] - f[x];
                }
            })*
        };
    }
    const _: () = assert!(EDGES.len() == 12 && BODY_DIAGONALS.len() == 4);
    pairs!(EDGES, k_e, zdt_e, l0_e; 0 1 2 3 4 5 6 7 8 9 10 11);
    pairs!(BODY_DIAGONALS, k_d, zdt_d, l0_d; 0 1 2 3);
    if let Some(gr) = ground {
        for c in 0..CORNERS {
            let r = c * 3;
            let pen = gap[c] - u[r + 2];
            let fz = acc[r + 2] + (F8::splat(gr.k) * pen - F8::splat(gr.zdt) * v[r + 2]);
            let fx = acc[r] - F8::splat(gr.fdt) * v[r];
            let fy = acc[r + 1] - F8::splat(gr.fdt) * v[r + 1];
            acc[r + 2] = F8::select_pos(pen, fz, acc[r + 2]);
            acc[r] = F8::select_pos(pen, fx, acc[r]);
            acc[r + 1] = F8::select_pos(pen, fy, acc[r + 1]);
        }
    }
    acc
}

dispatch! {
    /// The pass over `part`'s slabs (see [`Part`]).
    fn run(f: &Forces<'_>, part: &mut Part) => run_body
}

#[inline(always)]
fn run_body(isa: impl Isa, f: &Forces<'_>, part: &mut Part) {
    part.trips.clear();
    let Part {
        node_slabs,
        lo,
        hi,
        trips,
        paths,
    } = part;
    let (a, b) = (node_slabs.start, node_slabs.end);
    if a == b {
        return;
    }
    let cells = f.g.cells[f.g.slow];
    if a == 0 {
        // Node slab 0 has no entity slab below it.
        zero_ring(f, hi, 0, 0);
    }
    for j in a.saturating_sub(1)..b {
        if j < cells {
            entity_slab(isa, f, j, j >= a, lo, hi, paths);
        } else {
            // The last node slab has no entity slab above it.
            zero_ring(f, lo, j % 2, j);
        }
        if j >= a {
            sensors(f, j, trips, paths);
            integrate(f, j, lo, hi);
        }
    }
}

/// Zeroes ring slot `r` of `ring` for the planes node slab `slab` uses: each pencil's 3 rows of
/// each plane in use somewhere along it, guards included.
#[inline(always)]
fn zero_ring(f: &Forces<'_>, ring: &mut [f32], r: usize, slab: usize) {
    let g = f.g;
    for km in 0..g.nmid {
        let mut planes = f.pencil_planes[slab * g.nmid + km];
        while planes != 0 {
            let p = planes.trailing_zeros() as usize;
            planes &= planes - 1;
            let s = g.ring(r, p, km, 0) - GUARD;
            ring[s..s + 3 * g.row].fill(0.0);
        }
    }
}

/// Moves every union of node slab `ns` in use: `a = F/M + g`, `v += a·Δt²`, `u += v`, from step n
/// into the step n + 1 arrays; clamped nodes go to the clamp's position. By pencil, then plane in
/// use along it, then node group using it.
#[inline(always)]
fn integrate(f: &Forces<'_>, ns: usize, lo: &[f32], hi: &[f32]) {
    let g = f.g;
    let dt2 = F8::splat(f.dt2);
    let zero = F8::default();
    let gravity = [
        F8::splat(f.gravity[0]),
        F8::splat(f.gravity[1]),
        F8::splat(f.gravity[2]),
    ];
    let r = ns % 2;
    // A plane's 3 rows along a pencil, from node 0 of the first to the last group of the third.
    let len = 2 * g.row + g.groups * LANES;
    for km in 0..g.nmid {
        let pencil = ns * g.nmid + km;
        // The next pencil's step n + 1 rows, to be written: fetched while this one is moved.
        if km + 1 < g.nmid {
            let mut planes = f.pencil_planes[pencil + 1];
            while planes != 0 {
                let pl = planes.trailing_zeros() as usize;
                planes &= planes - 1;
                let s0 = g.state(pl, pencil + 1, 0);
                f.u_next.prefetch_write(s0..s0 + len);
                f.v_next.prefetch_write(s0..s0 + len);
            }
        }
        let clamped = f.pencil_clamped[pencil];
        let groups = &f.group_planes[pencil * g.groups..(pencil + 1) * g.groups];
        let mut planes = f.pencil_planes[pencil];
        while planes != 0 {
            let pl = planes.trailing_zeros() as usize;
            planes &= planes - 1;
            let s0 = g.state(pl, pencil, 0);
            let fr = g.ring(r, pl, km, 0);
            let (u_rows, v_rows) = (&f.u[s0..s0 + len], &f.v[s0..s0 + len]);
            let (lo_rows, hi_rows) = (&lo[fr..fr + len], &hi[fr..fr + len]);
            // SAFETY: rows of node slab `ns`, which only this part integrates, and which nobody
            // reads during the pass (the step n arrays are separate).
            let (un_rows, vn_rows) =
                unsafe { (f.u_next.slice(s0..s0 + len), f.v_next.slice(s0..s0 + len)) };
            for (grp, &used) in groups.iter().enumerate() {
                if used & (1 << pl) == 0 {
                    continue;
                }
                let i0 = grp * LANES;
                let inv = F8::load(f.inv_mass, g.inv_at(pl, pencil, i0));
                let u = F8::load3(u_rows, i0, g.row);
                let v = F8::load3(v_rows, i0, g.row);
                let flo = F8::load3(lo_rows, i0, g.row);
                let fhi = F8::load3(hi_rows, i0, g.row);
                let mut un = [F8::default(); 3];
                let mut vn = [F8::default(); 3];
                for a in 0..3 {
                    let force = flo[a] + fhi[a];
                    let acc = F8::select_pos(inv, force.mul_add(inv, gravity[a]), zero);
                    vn[a] = acc.mul_add(dt2, v[a]);
                    un[a] = u[a] + vn[a];
                }
                if clamped {
                    let node = g.node_row(pencil) + i0;
                    for l in 0..LANES {
                        let c = f.clamp[node + l];
                        if c == NONE || inv.0[l] <= 0.0 {
                            continue;
                        }
                        let d = f.clamp_disp[c as usize];
                        for a in 0..3 {
                            vn[a].0[l] = d[a] - u[a].0[l];
                            un[a].0[l] = d[a];
                        }
                    }
                }
                for a in 0..3 {
                    un[a].store(un_rows, i0 + a * g.row);
                    vn[a].store(vn_rows, i0 + a * g.row);
                }
            }
        }
    }
}

/// Zeroes the ring rows entity slab `js` adds into (`lo` of node slab `js`, `hi` of node slab
/// `js + 1`), then adds its entities' forces into them, and publishes their positions if
/// `publish`.
#[inline(always)]
fn entity_slab(
    isa: impl Isa,
    f: &Forces<'_>,
    js: usize,
    publish_slab: bool,
    lo: &mut [f32],
    hi: &mut [f32],
    paths: &mut [u64; 2],
) {
    let g = f.g;
    zero_ring(f, lo, js % 2, js);
    zero_ring(f, hi, (js + 1) % 2, js + 1);
    let gr = f.ground.as_ref();
    for km in 0..g.cells[g.mid] {
        let mut cp = [0usize; CORNERS];
        let mut gap = [F8::default(); CORNERS];
        for c in 0..CORNERS {
            cp[c] = g.corner_pencil(js, km, c);
            gap[c] = F8::splat(f.ground_gap[cp[c]]);
        }
        let cells = g.cell_row(js, km);
        // The state rows of the two node pencils the next entity pencil is the first to read
        // (mid + 2), all planes in use there: the hardware prefetchers do not follow the dozens
        // of rows a block reads.
        if km + 1 < g.cells[g.mid] {
            for os in 0..2 {
                let pencil = (js + os) * g.nmid + km + 2;
                let mut planes = f.pencil_planes[pencil];
                while planes != 0 {
                    let p = planes.trailing_zeros() as usize;
                    planes &= planes - 1;
                    let s = g.state(p, pencil, 0) - GUARD;
                    prefetch(f.u, s, 3 * g.row);
                    prefetch(f.v, s, 3 * g.row);
                }
            }
            // And the published positions of the next entity pencil, to be written (the model
            // numbers entities x-fastest, so a pencil's masses are one range).
            if let (true, Some(out)) = (publish_slab, f.out.as_ref()) {
                let next = &f.cell_mass[cells + g.blocks * LANES..cells + 2 * g.blocks * LANES];
                let (mut first, mut last) = (NONE, NONE);
                for &m in next {
                    if m != NONE {
                        first = first.min(m);
                        last = if last == NONE { m } else { last.max(m) };
                    }
                }
                if first != NONE {
                    out.prefetch_write(first as usize..last as usize + CORNERS);
                }
            }
        }
        // Per corner, what does not change along the pencil: whether it adds into the `lo` or
        // the `hi` ring, and its force row in plane 0 there (node 0); a plane is `ring_plane`
        // further.
        let ring_plane = g.nmid * 3 * g.row;
        let mut upper = [false; CORNERS];
        let mut ring_slot = [0usize; CORNERS];
        let mut ring0 = [0usize; CORNERS];
        // And where its row summaries (block 0's; a block is 3 further) and plane bytes are.
        let mut summary = [0usize; CORNERS];
        let mut slots = [0usize; CORNERS];
        for c in 0..CORNERS {
            summary[c] = g.row_plane(cp[c], 7 - c, 0, isize::from(CORNER_OFFSETS[c][0] != 0));
            slots[c] = g.slot_row(cp[c], 7 - c);
            upper[c] = CORNER_OFFSETS[c][g.slow] != 0;
            ring_slot[c] = if upper[c] { (js + 1) % 2 } else { js % 2 };
            ring0[c] =
                g.ring(ring_slot[c], 0, cp[c] % g.nmid, 0) + usize::from(CORNER_OFFSETS[c][0]);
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
            F8::load3x8(&mut u, f.u, &base, g.row);
            F8::load3x8(&mut v, f.v, &base, g.row);
            if mixed != 0 {
                gather(f, &mut u, &mut v, &each, mixed, &cp, i0);
            }
            let mut force = block_forces(&u, &v, &f.material, gr, &gap);
            // Ghost lanes were read from the plane of their real neighbours: drop their forces.
            let real = f.block_real[cells / LANES + b];
            if real != 0xFF {
                let mut keep = F8::default();
                for l in 0..LANES {
                    if real & (1 << l) != 0 {
                        keep.0[l] = 1.0;
                    }
                }
                for r in &mut force {
                    *r = F8::select_pos(keep, *r, F8::default());
                }
            }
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
                    add_carry(ring, at, g.row, &carry[pair]);
                    carried[pair] = NO_PLANE;
                }
                if joint {
                    let at = ring0[c0] + plane[c0] * ring_plane + i0;
                    let rows = &mut ring[at..at + 2 * g.row + LANES];
                    for a in 0..3 {
                        let mut r = F8::load(rows, a * g.row);
                        if carried[pair] != NO_PLANE {
                            let mut first = F8::default();
                            first.0[0] = carry[pair][a];
                            r = r + first;
                        }
                        let (up, last) = force[c1 * 3 + a].shift_up();
                        ((r + force[c0 * 3 + a]) + up).store(rows, a * g.row);
                        carry[pair][a] = last;
                    }
                    carried[pair] = plane[c0];
                    continue;
                }
                for c in [c0, c1] {
                    if mixed & (1 << c) == 0 {
                        let at = ring0[c] + plane[c] * ring_plane + i0;
                        let rows = &mut ring[at..at + 2 * g.row + LANES];
                        for a in 0..3 {
                            force[c * 3 + a].add_to(rows, a * g.row);
                        }
                    } else {
                        let x = i0 + usize::from(CORNER_OFFSETS[c][0]);
                        scatter(
                            ring,
                            g,
                            ring_slot[c],
                            cp[c] % g.nmid,
                            &force,
                            &each[c],
                            c,
                            x,
                        );
                    }
                }
            }
            if let (true, Some(out)) = (publish_slab, f.out.as_ref()) {
                publish(isa, f, out, &u, &cp, cells + i0, i0);
            }
        }
        // The last block's carries, into the node after it.
        for pair in 0..CORNERS / 2 {
            if carried[pair] != NO_PLANE {
                let ring = if upper[2 * pair] { &mut *hi } else { &mut *lo };
                let at = ring0[2 * pair] + carried[pair] * ring_plane + g.blocks * LANES;
                add_carry(ring, at, g.row, &carry[pair]);
            }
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
fn gather(
    f: &Forces<'_>,
    u: &mut Rows,
    v: &mut Rows,
    each: &[[u8; LANES]; CORNERS],
    mixed: u8,
    cp: &[usize; CORNERS],
    i0: usize,
) {
    for c in (0..CORNERS).filter(|c| mixed & (1 << c) != 0) {
        let x = (i0 + usize::from(CORNER_OFFSETS[c][0])) as isize;
        let [uc, vc] = f.rows([f.u, f.v], Lanes::Each(each[c]), cp[c], x);
        for a in 0..3 {
            u[c * 3 + a] = uc[a];
            v[c * 3 + a] = vc[a];
        }
    }
}

/// Bit `l` set where lane `l` has a union (its plane byte is not [`EMPTY`]).
#[inline(always)]
fn real_lanes(planes: &[u8; LANES]) -> u8 {
    let mut m = 0u8;
    for (l, &p) in planes.iter().enumerate() {
        m |= u8::from(p != EMPTY) << l;
    }
    m
}

/// The lanes whose union is in plane `p`: as a selector (1 there, 0 elsewhere) and as bits.
#[inline(always)]
fn lanes_in(planes: &[u8; LANES], p: u8) -> (F8, u8) {
    let mut mine = F8::default();
    let mut m = 0u8;
    for (l, &q) in planes.iter().enumerate() {
        if q == p {
            mine.0[l] = 1.0;
            m |= 1 << l;
        }
    }
    (mine, m)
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
        let (mine, lanes) = lanes_in(each, p);
        todo &= !lanes;
        let at = g.ring(r, usize::from(p), km, 0) + x;
        for a in 0..3 {
            F8::select_pos(mine, force[c * 3 + a], F8::default()).add_to(ring, at + a * g.row);
        }
    }
}

/// Writes the positions (rest + u, f32) of a block's real entities' masses into `out`: per lane,
/// the 24 rows (corner, axis) in order are its entity's 8 positions, so three 8 × 8 transposes
/// give each entity's 96 bytes as three vectors.
#[inline(always)]
fn publish(
    isa: impl Isa,
    f: &Forces<'_>,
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
        let p = dst.as_mut_ptr();
        const _: () = assert!(std::mem::size_of::<Position>() * CORNERS == 3 * 32);
        for (k, tk) in t.iter().enumerate() {
            // SAFETY: `dst` is 8 `Position`s, `#[repr(C)]` triples of f32: 96 bytes, written as
            // three unaligned 32-byte vectors.
            unsafe {
                p.cast::<f32>()
                    .add(k * LANES)
                    .cast::<F8>()
                    .write_unaligned(tk[l])
            };
        }
    }
}

/// Reads the sensors of node slab `ns`, appending the tripped nodes to `trips`.
#[inline(always)]
fn sensors(f: &Forces<'_>, ns: usize, trips: &mut Vec<(u32, u16)>, paths: &mut [u64; 2]) {
    let g = f.g;
    let four_e = F8::splat(4.0 * f.material.edge);
    for km in 0..g.nmid {
        let pencil = ns * g.nmid + km;
        // Duplets along slow / mid exist only between two entity rows.
        let mut along = [true; 3];
        along[g.slow] = ns >= 1 && ns + 1 < g.nslow;
        along[g.mid] = km >= 1 && km + 1 < g.nmid;
        // Intact neighbourhoods (this pencil and those around it along the sensors' axes):
        // every node group is.
        let mut around = !f.lane_by_lane && f.pencil_planes[pencil] <= 1;
        if along[g.slow] {
            around &=
                f.pencil_planes[pencil - g.nmid] <= 1 && f.pencil_planes[pencil + g.nmid] <= 1;
        }
        if along[g.mid] {
            around &= f.pencil_planes[pencil - 1] <= 1 && f.pencil_planes[pencil + 1] <= 1;
        }
        for grp in 0..g.groups {
            let i0 = grp * LANES;
            let mut tripped = [0u16; LANES];
            for axis in 0..3 {
                if !along[axis] {
                    continue;
                }
                // The duplet slots with an active duplet, and their smallest thresholds: a
                // distance below those trips nothing, and the thresholds stay unread.
                let mins = (pencil * g.groups + grp) * DUP_SLOTS + axis * 4;
                let mut tmin = [0.0f32; 4];
                tmin.copy_from_slice(&f.thr_min[mins..mins + 4]);
                let mut live = 0u8;
                for k in 0..4 {
                    if tmin[k] != f32::INFINITY {
                        live |= 1 << k;
                    }
                }
                if live == 0 {
                    continue;
                }

                // The neighbour nodes N − e_axis and N + e_axis: pencil and x offset.
                let i = i0 as isize;
                let (pa, ia, pb, ib) = if axis == 0 {
                    (pencil, i - 1, pencil, i + 1)
                } else if axis == g.slow {
                    (pencil - g.nmid, i, pencil + g.nmid, i)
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
                    let q = excess(f.u, at_a, at_b, g.row, axis, four_e);
                    for k in 0..4 {
                        if live & (1 << k) != 0 && q.any_gt(F8::splat(tmin[k])) {
                            let t = F8::load(f.thr, g.thr_row(pencil, axis * 4 + k) + i0);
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
                            f.u,
                            at_a + a * g.plane_len,
                            at_b + b * g.plane_len,
                            g.row,
                            axis,
                            four_e,
                        ),
                        _ => {
                            let [ua] = f.rows([f.u], la, pa, ia);
                            let [ub] = f.rows([f.u], lb, pb, ib);
                            excess_of(ua, ub, axis, four_e)
                        }
                    };
                    // As above: below the group's smallest threshold, the row stays unread.
                    if !q.any_gt(F8::splat(tmin[k])) {
                        continue;
                    }
                    let t = F8::load(f.thr, g.thr_row(pencil, axis * 4 + k) + i0);
                    if q.any_gt(t) {
                        tripped_lanes(&mut tripped, q.gt_mask(t), axis * 4 + k);
                    }
                }
            }
            for (l, &t) in tripped.iter().enumerate() {
                if t != 0 {
                    trips.push(((g.node_row(pencil) + i0 + l) as u32, t));
                }
            }
        }
    }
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

/// Hints the cache to load `len` elements of `s` from `start` (no effect where unsupported, or
/// beyond `s`).
#[inline(always)]
fn prefetch(s: &[f32], start: usize, len: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(r) = s.get(start..start + len) {
        for off in (0..r.len()).step_by(16) {
            // SAFETY: a prefetch is only a hint, of an address inside `s`; SSE is part of x86_64.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    r.as_ptr().add(off).cast::<i8>(),
                )
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, start, len);
}

/// A sensor's `|x_B − x_A|² − (2·edge)²` from the displacements of its far masses A and B (rows
/// `at_a`, `at_b` of `u`, `stride` apart).
#[inline(always)]
fn excess(u: &[f32], at_a: usize, at_b: usize, stride: usize, axis: usize, four_e: F8) -> F8 {
    excess_of(
        F8::load3(u, at_a, stride),
        F8::load3(u, at_b, stride),
        axis,
        four_e,
    )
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

/// What [`node_forces`] reads: the state, and what the ground needs.
#[derive(Debug)]
pub(crate) struct State<'a> {
    pub g: &'a Grid,
    pub u: &'a [f32],
    pub v: &'a [f32],
    pub planes: &'a [u8],
    pub ground_gap: &'a [f32],
    pub material: Material,
    pub ground: Option<Ground>,
}

dispatch! {
    /// The force (interactions and ground) on each mass of `node`, by slot (zero for an empty
    /// slot), with the lane arithmetic of the pass: the node's 8 entities are the 8 lanes of one
    /// block. For the unions of a node that just split.
    fn node_forces(st: &State<'_>, node: [usize; 3], out: &mut [[f32; 3]; CORNERS]) => node_forces_body
}

#[inline(always)]
fn node_forces_body(_: impl Isa, st: &State<'_>, node: [usize; 3], out: &mut [[f32; 3]; CORNERS]) {
    let g = st.g;
    let mut u = [F8::default(); CORNERS * 3];
    let mut v = [F8::default(); CORNERS * 3];
    let mut gap = [F8::default(); CORNERS];
    let at = g.pencil_of(node);
    for slot in 0..CORNERS {
        if st.planes[g.slot_row(at, slot) + node[0]] == EMPTY {
            continue;
        }
        // The entity at cell node − 1 + offset(slot), present since its slot is not empty.
        let off = CORNER_OFFSETS[slot];
        let cell = [0, 1, 2].map(|a| node[a] + usize::from(off[a]) - 1);
        for c in 0..CORNERS {
            let pencil = g.corner_pencil(cell[g.slow], cell[g.mid], c);
            let i = cell[0] + usize::from(CORNER_OFFSETS[c][0]);
            gap[c].0[slot] = st.ground_gap[pencil];
            let p = st.planes[g.slot_row(pencil, 7 - c) + i];
            debug_assert!(p != EMPTY && usize::from(p) < PLANES);
            for a in 0..3 {
                let s = g.state(usize::from(p), pencil, a) + i;
                u[c * 3 + a].0[slot] = st.u[s];
                v[c * 3 + a].0[slot] = st.v[s];
            }
        }
    }
    let force = block_forces(&u, &v, &st.material, st.ground.as_ref(), &gap);
    for (slot, o) in out.iter_mut().enumerate() {
        for a in 0..3 {
            o[a] = force[(7 - slot) * 3 + a].0[slot];
        }
    }
}

const _: () = assert!(DUP_SLOTS <= 16);
