//! What a pass reads and where it writes ([`Pass`]), a part's share of it ([`Part`]), and how the
//! 8 lanes of a row find their unions' planes and load their state.

use crate::kernel::grid::{EMPTY, GUARD, Grid, Ground, MIXED, Material};
use crate::kernel::shared::Shared;
use crate::lanes::{F8, LANES};
use common::payload::Position;
use std::mem::MaybeUninit;
use std::ops::Range;

/// What the pass reads, and where it writes.
#[derive(Debug)]
pub(crate) struct Pass<'a> {
    /// The bounding box and how its arrays are indexed.
    pub grid: &'a Grid,
    /// Displacement from rest `u` of every union at step n ([`Grid::state`]), metres; read only.
    pub u_now: &'a [f32],
    /// Last-step displacement `v = x[n] − x[n−1]` of every union at step n, metres; read only.
    pub v_now: &'a [f32],
    /// `u` at step n + 1, written: each part writes its own node slabs.
    pub u_next: Shared<f32>,
    /// `v` at step n + 1, written likewise.
    pub v_next: Shared<f32>,
    /// `1/M` of each plane's union per node ([`Grid::inv_at`]), 0 where the plane is not in use.
    pub inv_mass: &'a [f32],
    /// Per node ([`Grid::node_row`]): its clamp, or NONE.
    pub node_clamp: &'a [u32],
    /// Per pencil: some node of it is clamped.
    pub pencil_clamped: &'a [bool],
    /// Per clamp: the displacement from rest at step n+1.
    pub clamp_disp: &'a [[f32; 3]],
    /// Gravity, m/s².
    pub gravity: [f32; 3],
    /// Δt², s².
    pub time_step_squared: f32,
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
    pub trip_level: &'a [f32],
    /// Per node group and duplet slot (`(pencil · groups + group) · 12 + slot`): the smallest of
    /// its 8 thresholds (+∞ when none is active).
    pub group_trip_min: &'a [f32],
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
    /// The interactions' constants.
    pub material: Material,
    /// The ground contact's constants, if there is a ground plane.
    pub ground: Option<Ground>,
    /// Where the positions of step n go (every mass's), if anywhere.
    pub published: Option<Shared<MaybeUninit<Position>>>,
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
    /// The `lo` force ring ([`Grid::ring`]): what entity slab `j` adds into node slab `j`.
    pub ring_lo: Vec<f32>,
    /// The `hi` force ring: what entity slab `j` adds into node slab `j + 1`.
    pub ring_hi: Vec<f32>,
    /// Node keys whose sensors tripped, with the tripped duplet slots, in node-key order.
    pub trips: Vec<(u32, u16)>,
    /// Rows read as one vector, and by the general path (for tests and profiling).
    pub paths: [u64; 2],
}

/// How the 8 lanes of a block's corner (or a node group's slot) find their union: all in one plane,
/// or each its own (`EMPTY` for none).
#[derive(Clone, Copy)]
pub(super) enum Lanes {
    One(usize),
    Each([u8; LANES]),
}

impl Pass<'_> {
    /// The lanes' planes for the slot row of `slot` along `pencil` from node `LANES · grp +
    /// shift`, by its summary ([`super::one_plane`]). Empty slots (ghost cells, guards) do not count:
    /// their lanes are read from any plane and their results dropped by the caller.
    #[inline(always)]
    pub(super) fn lanes(
        &self,
        pencil: usize,
        slot: usize,
        grp: usize,
        shift: isize,
        paths: &mut [u64; 2],
    ) -> Lanes {
        let g = self.grid;
        let at = (g.slot_row(pencil, slot) + grp * LANES).wrapping_add_signed(shift);
        self.lanes_at(g.row_plane(pencil, slot, grp, shift), at, paths)
    }

    /// [`Pass::lanes`] of the row whose summary is at `summary` and whose plane bytes start at
    /// `at`.
    #[inline(always)]
    pub(super) fn lanes_at(&self, summary: usize, at: usize, paths: &mut [u64; 2]) -> Lanes {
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
    pub(super) fn intact(&self, at: usize) -> bool {
        let mut b = [0u8; LANES];
        b.copy_from_slice(&self.node_planes[at..at + LANES]);
        !self.lane_by_lane && u64::from_le_bytes(b) & !0x0101_0101_0101_0101 == 0
    }

    /// The 3 rows of each of the state arrays `s` ([`Pass::u`], [`Pass::v`]) for the unions of
    /// 8 consecutive nodes from `i0` along `pencil` (`i0` may be −1: the guards), found by `lanes`
    /// (zero for an empty slot).
    #[inline(always)]
    pub(super) fn rows<const N: usize>(
        &self,
        s: [&[f32]; N],
        lanes: Lanes,
        pencil: usize,
        i0: isize,
    ) -> [[F8; 3]; N] {
        let g = self.grid;
        let mut out = [[F8::default(); 3]; N];
        match lanes {
            Lanes::One(p) => {
                let at = g.state(p, pencil, 0).wrapping_add_signed(i0);
                for n in 0..N {
                    out[n] = F8::load3(s[n], at, g.row_len);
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
                        let r = F8::load3(s[n], at, g.row_len);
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

/// Zeroes ring slot `r` of `ring` for the planes node slab `slab` uses: each pencil's 3 rows of
/// each plane in use somewhere along it, guards included.
#[inline(always)]
pub(super) fn zero_ring(f: &Pass<'_>, ring: &mut [f32], r: usize, slab: usize) {
    let g = f.grid;
    for km in 0..g.mid_nodes {
        let mut planes = f.pencil_planes[slab * g.mid_nodes + km];
        while planes != 0 {
            let p = planes.trailing_zeros() as usize;
            planes &= planes - 1;
            let s = g.ring(r, p, km, 0) - GUARD;
            ring[s..s + 3 * g.row_len].fill(0.0);
        }
    }
}

/// Bit `l` set where lane `l` has a union (its plane byte is not [`EMPTY`]).
#[inline(always)]
pub(super) fn real_lanes(planes: &[u8; LANES]) -> u8 {
    let mut m = 0u8;
    for (l, &p) in planes.iter().enumerate() {
        m |= u8::from(p != EMPTY) << l;
    }
    m
}

/// The lanes whose union is in plane `p`: as a selector (1 there, 0 elsewhere) and as bits.
#[inline(always)]
pub(super) fn lanes_in(planes: &[u8; LANES], p: u8) -> (F8, u8) {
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

/// Hints the cache to load `len` elements of `s` from `start` (no effect where unsupported, or
/// beyond `s`).
#[inline(always)]
pub(super) fn prefetch(s: &[f32], start: usize, len: usize) {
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
