//! What a pass reads and where it writes ([`Pass`]), a part's share of it ([`Part`]), and how the
//! 8 lanes of a row find their unions' planes and load their state.

use crate::kernel::grid::{EMPTY, GUARD, Grid, Ground, MIXED, Material};
use crate::kernel::isa::Isa;
use crate::kernel::shared::{Shared, hint_read};
use crate::lanes::{F8, LANES};
use common::payload::Position;
use std::mem::MaybeUninit;
use std::ops::Range;

/// What the pass reads, and where it writes.
#[derive(Debug)]
pub(crate) struct Pass<'a> {
    /// The bounding box and how its arrays are indexed.
    pub grid: &'a Grid,
    /// Displacement from rest `u` of every union ([`Grid::state`]), metres: step n, and step
    /// n + 1 where a part has integrated a node slab in place (see [`Part`]).
    pub u: Shared<f32>,
    /// Last-step displacement `v = x[n] − x[n−1]` of every union, metres, likewise.
    pub v: Shared<f32>,
    /// Where a part copies the step-n `u` around the nodes whose sensors tripped, in its interior
    /// slabs: the splits after the pass move those nodes' unions again from step n.
    pub u_prev: Shared<f32>,
    /// The same for `v`.
    pub v_prev: Shared<f32>,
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
    /// Per node group, duplet slot and lane ([`Grid::filter_at`]): the trip level rounded down
    /// to bf16 (+∞ when there is no duplet or it is inactive).
    pub trip_filter: &'a [u16],
    /// Per node group (`pencil · groups + group`): bit `ds` set where duplet slot `ds` has an
    /// active duplet in some lane.
    pub group_live: &'a [u16],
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
///
/// The state is updated in place. Node slab `j` is last read at step n by entity slab `j` and by
/// the sensors of node slab `j + 1`, which the part reads just before it integrates node slab `j`;
/// so its interior slabs are written where they are. Its *edge* slabs (`a` if `a > 0`, `b − 1` if
/// `b` is not the last) are also read by the parts beside it, at any time during the pass: they
/// are integrated into [`Part::edge_u`] and [`Part::edge_v`], and copied into the state after
/// the pass.
#[derive(Debug, Default)]
pub(crate) struct Part {
    /// Node slabs it owns.
    pub node_slabs: Range<usize>,
    /// Whether it has a part before it (node slab `a` is an edge slab) and after it (`b − 1`).
    pub edges: [bool; 2],
    /// The `lo` force ring ([`Grid::ring`]): what entity slab `j` adds into node slab `j`.
    pub ring_lo: Vec<f32>,
    /// The `hi` force ring: what entity slab `j` adds into node slab `j + 1`.
    pub ring_hi: Vec<f32>,
    /// Step n + 1 `u` of its edge slabs, laid out as a force ring: slot 0 node slab `a`, slot 1
    /// node slab `b − 1`.
    pub edge_u: Vec<f32>,
    /// The same for `v`.
    pub edge_v: Vec<f32>,
    /// Node keys whose sensors tripped, with the tripped duplet slots, in node-key order.
    pub trips: Vec<(u32, u16)>,
    /// Rows read as one vector, and by the general path (for tests and profiling).
    pub paths: [u64; 2],
}

impl Part {
    /// The edge-buffer slot of node slab `j` of a part owning `slabs` with `edges` (see
    /// [`Part::edges`]), or `None` for an interior slab (moved in place).
    pub(crate) fn edge_slot(slabs: Range<usize>, edges: [bool; 2], j: usize) -> Option<usize> {
        if edges[0] && j == slabs.start {
            Some(0)
        } else if edges[1] && j + 1 == slabs.end {
            Some(1)
        } else {
            None
        }
    }

    /// Copies the step n + 1 state of its edge slabs into `u` and `v` (after the pass): the runs
    /// of the planes in use ([`planes_in_use`], [`plane_runs`]) that the integration took.
    pub(crate) fn copy_edges(
        &self,
        g: &Grid,
        pencil_planes: &[u8],
        group_planes: &[u8],
        u: &mut [f32],
        v: &mut [f32],
    ) {
        for j in self.node_slabs.clone() {
            let Some(slot) = Self::edge_slot(self.node_slabs.clone(), self.edges, j) else {
                continue;
            };
            for km in 0..g.mid_nodes {
                let pencil = j * g.mid_nodes + km;
                for (pl, grp) in planes_in_use(g, pencil_planes, group_planes, pencil) {
                    let (s, e) = (
                        g.state(pl, pencil, 0) - GUARD,
                        g.ring(slot, pl, km, 0) - GUARD,
                    );
                    plane_runs(g, grp, |at, len| {
                        u[s + at..s + at + len].copy_from_slice(&self.edge_u[e + at..e + at + len]);
                        v[s + at..s + at + len].copy_from_slice(&self.edge_v[e + at..e + at + len]);
                    });
                }
            }
        }
    }
}

/// Calls `each(at, len)` for the runs of a plane's 3 rows along a pencil (`at` from its first
/// row's first guard, in the state as in a ring) that [`planes_in_use`] names with `grp`: the 3
/// rows whole, guards included, for `None`; the 8 nodes of group `grp` in each row for `Some`.
/// What the integration reads (and zero_ring zeroes) and writes, and an edge slab's copies move.
#[inline(always)]
pub(crate) fn plane_runs(g: &Grid, grp: Option<usize>, mut each: impl FnMut(usize, usize)) {
    match grp {
        None => each(0, 3 * g.row_len),
        Some(grp) => {
            for a in 0..3 {
                each(GUARD + a * g.row_len + grp * LANES, LANES);
            }
        }
    }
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

    /// The 3 rows of each of the state arrays `s` ([`Pass::u`], [`Pass::v`]) at step n for the
    /// unions of 8 consecutive nodes from `i0` along `pencil` (`i0` may be −1: the guards), found
    /// by `lanes` (zero for an empty slot). `pencil` is in a node slab not yet integrated.
    #[inline(always)]
    pub(super) fn rows<const N: usize>(
        &self,
        isa: impl Isa,
        s: [Shared<f32>; N],
        lanes: Lanes,
        pencil: usize,
        i0: isize,
    ) -> [[F8; 3]; N] {
        let g = self.grid;
        let mut out = [[F8::default(); 3]; N];
        let at = g.state(0, pencil, 0).wrapping_add_signed(i0);
        match lanes {
            Lanes::One(p) => {
                for n in 0..N {
                    // SAFETY: step n rows, which nobody writes during the pass (see above).
                    out[n] = unsafe { s[n].load3(at + p * g.plane_len, g.row_len) };
                }
            }
            Lanes::Each(b) => {
                // A crack through the row: lane `l` from its own plane `b[l]` (a gather); +0 in
                // empty lanes.
                let real = real_lanes(&b);
                for n in 0..N {
                    // SAFETY: as above.
                    out[n] =
                        unsafe { s[n].gather3_planes(isa, at, g.row_len, g.plane_len, &b, real) };
                }
            }
        }
        out
    }
}

/// Zeroes ring slot `r` of `ring` for the planes node slab `slab` uses: along each pencil, the 3
/// rows of a plane whole (guards included) where every node group uses it, else those of the
/// groups that use it. The integration reads only those; elsewhere a row only ever has +0 added
/// to it (the lanes of other unions, and of empty slots, are masked), so what it holds there is
/// never read and never grows.
#[inline(always)]
pub(super) fn zero_ring(f: &Pass<'_>, ring: &mut [f32], r: usize, slab: usize) {
    let g = f.grid;
    for km in 0..g.mid_nodes {
        let pencil = slab * g.mid_nodes + km;
        for (p, grp) in planes_in_use(g, f.pencil_planes, f.group_planes, pencil) {
            let s = g.ring(r, p, km, 0) - GUARD;
            plane_runs(g, grp, |at, len| ring[s + at..s + at + len].fill(0.0));
        }
    }
}

/// Hints the cache to load the step-n `u` rows (and `v` rows if `v`) of `pencil`, every plane in
/// use there: a plane that every node group uses whole, one that only some use only there (with
/// the node after each, which a block's corners read too), since the rest is never read.
#[inline(always)]
pub(super) fn prefetch_pencil(f: &Pass<'_>, pencil: usize, v: bool) {
    let g = f.grid;
    for (p, grp) in planes_in_use(g, f.pencil_planes, f.group_planes, pencil) {
        match grp {
            None => {
                let s = g.state(p, pencil, 0) - GUARD;
                f.u.prefetch(s, 3 * g.row_len);
                if v {
                    f.v.prefetch(s, 3 * g.row_len);
                }
            }
            Some(grp) => {
                for a in 0..3 {
                    let s = g.state(p, pencil, a) + grp * LANES;
                    f.u.prefetch(s, LANES + 1);
                    if v {
                        f.v.prefetch(s, LANES + 1);
                    }
                }
            }
        }
    }
}

/// Every plane in use along `pencil` (`pencil_planes`, `group_planes`: see [`Pass`]), in order:
/// `(plane, None)` for one that every node group uses, else `(plane, Some(group))` for each node
/// group using it, in order.
#[inline(always)]
pub(crate) fn planes_in_use<'a>(
    g: &Grid,
    pencil_planes: &[u8],
    group_planes: &'a [u8],
    pencil: usize,
) -> PlanesInUse<'a> {
    let used = &group_planes[pencil * g.groups..(pencil + 1) * g.groups];
    let mut every = 0xFF;
    for &u in used {
        every &= u;
    }
    PlanesInUse {
        used,
        every,
        planes: pencil_planes[pencil],
        plane: 0,
        next: usize::MAX,
    }
}

/// [`planes_in_use`]: a plain iterator, not adaptors over closures (see [`crate::lanes`]).
pub(crate) struct PlanesInUse<'a> {
    used: &'a [u8],
    every: u8,
    /// The planes not yet begun.
    planes: u8,
    /// The plane whose groups are being walked.
    plane: usize,
    /// Its next group to look at (`usize::MAX`: none).
    next: usize,
}

impl Iterator for PlanesInUse<'_> {
    type Item = (usize, Option<usize>);

    #[inline(always)]
    fn next(&mut self) -> Option<(usize, Option<usize>)> {
        loop {
            while let Some(&used) = self.used.get(self.next) {
                self.next += 1;
                if used & (1 << self.plane) != 0 {
                    return Some((self.plane, Some(self.next - 1)));
                }
            }
            if self.planes == 0 {
                return None;
            }
            self.plane = self.planes.trailing_zeros() as usize;
            self.planes &= self.planes - 1;
            if self.every & (1 << self.plane) != 0 {
                self.next = usize::MAX;
                return Some((self.plane, None));
            }
            self.next = 0;
        }
    }
}

/// Bit `l` set where lane `l` has a union (its plane byte is not [`EMPTY`]).
#[inline(always)]
pub(super) fn real_lanes(planes: &[u8; LANES]) -> u8 {
    !bytes_equal(planes, EMPTY)
}

/// Bit `l` set where byte `l` of `bytes` is `p`: in a few integer operations on the 8 bytes as
/// one word, not a compare and branch per byte.
#[inline(always)]
pub(super) fn bytes_equal(bytes: &[u8; LANES], p: u8) -> u8 {
    const LOW7: u64 = 0x7F7F_7F7F_7F7F_7F7F;
    let x = u64::from_le_bytes(*bytes) ^ (u64::from(p) * 0x0101_0101_0101_0101);
    // Bit 7 of each byte set exactly where that byte of `x` is 0 (no carry crosses a byte: the
    // low 7 bits plus 0x7F is at most 0xFE).
    let zero = !((x & LOW7).wrapping_add(LOW7) | x | LOW7);
    // Bit 8·l (byte l's flag) moved to bit 56 + l: the products' bits never collide.
    ((zero >> 7).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8
}

/// Hints the cache to load `len` elements of `s` from `start` (no effect where unsupported, or
/// beyond `s`).
#[inline(always)]
pub(super) fn prefetch(s: &[f32], start: usize, len: usize) {
    hint_read(s.as_ptr(), s.len(), start, len);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The word formulation against a compare per byte, for every byte value in every lane
    /// beside neighbours that differ by one bit or by the carry edge (0x7F, 0x80, 0xFF).
    #[test]
    fn bytes_equal_is_a_compare_per_byte() {
        let scalar =
            |b: &[u8; LANES], p: u8| (0..LANES).fold(0u8, |m, l| m | (u8::from(b[l] == p) << l));
        let fillers = [0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF];
        for lane in 0..LANES {
            for v in 0..=255u8 {
                for &fill in &fillers {
                    let mut b = [fill; LANES];
                    b[lane] = v;
                    for p in [v, v ^ 1, v ^ 0x80, fill, fill.wrapping_add(1), EMPTY, 0] {
                        assert_eq!(bytes_equal(&b, p), scalar(&b, p), "{b:?} {p}");
                    }
                }
            }
        }
        assert_eq!(bytes_equal(&[3, 0, 3, EMPTY, 1, 3, 3, 0], 3), 0b0110_0101);
        assert_eq!(real_lanes(&[3, 0, 3, EMPTY, 1, 3, 3, EMPTY]), 0b0111_0111);
    }
}
