//! The model's bounding box as the pass lays it out: the rows of the state, force, plane-byte,
//! threshold and per-cell arrays and how to index them ([`Grid`]), and the constants the pass
//! reads with them (see the [kernel docs](super)).

use common::lattice::CORNER_OFFSETS;

use crate::lanes::LANES;

/// Guard elements before a row's node 0 (and at least as many after its last node).
pub(crate) const GUARD: usize = LANES;
/// Duplet slots per node: 3 axes × the 4 corners of a face.
pub(crate) const DUP_SLOTS: usize = 12;
/// Planes (and corner slots) per node.
pub(crate) const PLANES: usize = 8;
/// The plane byte of an empty slot (no entity there).
pub(crate) const EMPTY: u8 = 0xFF;

/// The model's bounding box, in rows along x.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    /// Cells per physical axis.
    pub cells: [usize; 3],
    /// Physical axis of the pencils' slow coordinate.
    pub slow_axis: usize,
    /// Physical axis of the pencils' mid coordinate.
    pub mid_axis: usize,
    /// Elements per row: guards, then the nodes along x padded to whole groups, then guards.
    pub row_len: usize,
    /// Nodes along the mid axis.
    pub mid_nodes: usize,
    /// Nodes along the slow axis (node slabs).
    pub slow_nodes: usize,
    /// Node groups of [`LANES`] along x.
    pub groups: usize,
    /// Entity blocks of [`LANES`] along x.
    pub blocks: usize,
    /// Elements per plane of a state array (`pencils · 3 · row`).
    pub plane_len: usize,
}

impl Grid {
    pub(crate) fn new(size: [u32; 3]) -> Self {
        let cells = size.map(|s| s as usize);
        let (slow, mid) = if cells[1] >= cells[2] { (1, 2) } else { (2, 1) };
        let groups = (cells[0] + 1).div_ceil(LANES);
        Self {
            cells,
            slow_axis: slow,
            mid_axis: mid,
            row_len: GUARD + groups * LANES + GUARD,
            mid_nodes: cells[mid] + 1,
            slow_nodes: cells[slow] + 1,
            groups,
            blocks: cells[0].div_ceil(LANES),
            plane_len: (cells[slow] + 1) * (cells[mid] + 1) * 3 * (GUARD + groups * LANES + GUARD),
        }
    }

    /// Node pencils.
    pub(crate) fn pencils(&self) -> usize {
        self.slow_nodes * self.mid_nodes
    }

    /// Pencil of a node.
    #[inline]
    pub(crate) fn pencil_of(&self, node: [usize; 3]) -> usize {
        node[self.slow_axis] * self.mid_nodes + node[self.mid_axis]
    }

    /// Node pencil of corner `c` of the entities of cell pencil `(slow, mid)`.
    #[inline(always)]
    pub(crate) fn corner_pencil(&self, cslow: usize, cmid: usize, c: usize) -> usize {
        let o = CORNER_OFFSETS[c];
        (cslow + usize::from(o[self.slow_axis])) * self.mid_nodes
            + cmid
            + usize::from(o[self.mid_axis])
    }

    /// Index of node 0 of the state row `(plane, pencil, axis)`.
    #[inline(always)]
    pub(crate) fn state(&self, plane: usize, pencil: usize, axis: usize) -> usize {
        plane * self.plane_len + (pencil * 3 + axis) * self.row_len + GUARD
    }

    /// Length of a state (or force) array.
    pub(crate) fn state_len(&self) -> usize {
        PLANES * self.pencils() * 3 * self.row_len
    }

    /// Index of node 0 of a force row in a part's ring ([`Part`](super::pass::Part)): ring slot `r` (0 or 1),
    /// `plane`, mid coordinate `km` (a slab's pencil), `axis`.
    #[inline(always)]
    pub(crate) fn ring(&self, r: usize, plane: usize, km: usize, axis: usize) -> usize {
        (((r * PLANES + plane) * self.mid_nodes + km) * 3 + axis) * self.row_len + GUARD
    }

    /// Length of a force ring: two slabs of every plane.
    pub(crate) fn ring_len(&self) -> usize {
        2 * PLANES * self.mid_nodes * 3 * self.row_len
    }

    /// Index of node 0 of the plane bytes of `slot` along `pencil`.
    #[inline(always)]
    pub(crate) fn slot_row(&self, pencil: usize, slot: usize) -> usize {
        (pencil * PLANES + slot) * self.row_len + GUARD
    }

    /// Length of the plane-byte array.
    pub(crate) fn slot_len(&self) -> usize {
        self.pencils() * PLANES * self.row_len
    }

    /// Index of the plane summary ([`one_plane`]) of the 8 plane bytes of `slot` along `pencil`
    /// from node `LANES · grp + shift` (`shift` −1, 0 or +1: the rows the pass reads).
    #[inline(always)]
    pub(crate) fn row_plane(&self, pencil: usize, slot: usize, grp: usize, shift: isize) -> usize {
        ((pencil * PLANES + slot) * self.groups + grp) * 3 + shift.wrapping_add(1) as usize
    }

    /// Length of the plane-summary array.
    pub(crate) fn row_plane_len(&self) -> usize {
        self.pencils() * PLANES * self.groups * 3
    }

    /// Index of node 0 of `pencil` in per-node arrays (the node key of node `i` is this `+ i`).
    #[inline(always)]
    pub(crate) fn node_row(&self, pencil: usize) -> usize {
        pencil * self.row_len + GUARD
    }

    /// Length of a per-node array.
    pub(crate) fn node_len(&self) -> usize {
        self.pencils() * self.row_len
    }

    /// Index of the inverse mass of `plane`'s union at node `x` of `pencil`: by node group, then
    /// plane, then lane, so that the integration of a group reads its planes' values at once.
    #[inline(always)]
    pub(crate) fn inv_at(&self, plane: usize, pencil: usize, x: usize) -> usize {
        ((pencil * self.groups + x / LANES) * PLANES + plane) * LANES + x % LANES
    }

    /// Length of the inverse-mass array.
    pub(crate) fn inv_len(&self) -> usize {
        self.pencils() * self.groups * PLANES * LANES
    }

    /// Index of node 0 of the threshold row of duplet slot `ds` along `pencil`.
    #[inline(always)]
    pub(crate) fn trip_row(&self, pencil: usize, ds: usize) -> usize {
        (pencil * DUP_SLOTS + ds) * self.row_len + GUARD
    }

    /// Index of lane 0 of the threshold filters ([`crate::lanes::bf16_at_most`] of the trip
    /// levels) of duplet slot `ds` at node group `grp` of `pencil`: by group, then slot, then lane,
    /// so that a group's 4 slots along one axis are one 64-byte run.
    #[inline(always)]
    pub(crate) fn filter_at(&self, pencil: usize, grp: usize, ds: usize) -> usize {
        ((pencil * self.groups + grp) * DUP_SLOTS + ds) * LANES
    }

    /// Length of the threshold-filter array.
    pub(crate) fn filter_len(&self) -> usize {
        self.pencils() * self.groups * DUP_SLOTS * LANES
    }

    /// Length of the threshold array.
    pub(crate) fn trip_len(&self) -> usize {
        self.pencils() * DUP_SLOTS * self.row_len
    }

    /// Index of entity lane 0 of cell pencil `(slow, mid)` in per-cell arrays.
    #[inline(always)]
    pub(crate) fn cell_row(&self, cslow: usize, cmid: usize) -> usize {
        (cslow * self.cells[self.mid_axis] + cmid) * self.blocks * LANES
    }

    /// Length of a per-cell array.
    pub(crate) fn cell_len(&self) -> usize {
        self.cells[self.slow_axis] * self.cells[self.mid_axis] * self.blocks * LANES
    }

    /// The node key (see [`Grid::node_row`]) of a node.
    #[inline]
    pub(crate) fn node_key(&self, node: [usize; 3]) -> usize {
        self.node_row(self.pencil_of(node)) + node[0]
    }

    /// Calls `each` with the state index ([`Grid::state`]) of every row element of the unions in
    /// use (`node_planes`, per node key) at node key `key` and the 26 nodes around it, in the node
    /// slabs that `keep` accepts: what the forces on `key`'s unions read.
    pub(crate) fn around(
        &self,
        node_planes: &[u8],
        key: usize,
        keep: impl Fn(usize) -> bool,
        mut each: impl FnMut(usize),
    ) {
        let (pencil, x) = self.key_node(key);
        let (slab, km) = (pencil / self.mid_nodes, pencil % self.mid_nodes);
        for s in slab.saturating_sub(1)..(slab + 2).min(self.slow_nodes) {
            if !keep(s) {
                continue;
            }
            for m in km.saturating_sub(1)..(km + 2).min(self.mid_nodes) {
                let p = s * self.mid_nodes + m;
                // Nodes x − 1 and x + 1 may be guards: no planes in use there.
                for i in x as isize - 1..=x as isize + 1 {
                    let mut planes = node_planes[self.node_row(p).wrapping_add_signed(i)];
                    while planes != 0 {
                        let pl = planes.trailing_zeros() as usize;
                        planes &= planes - 1;
                        for a in 0..3 {
                            each(self.state(pl, p, a).wrapping_add_signed(i));
                        }
                    }
                }
            }
        }
    }

    /// Pencil and x index of a node key.
    #[inline]
    pub(crate) fn key_node(&self, key: usize) -> (usize, usize) {
        (key / self.row_len, key % self.row_len - GUARD)
    }
}

/// A row summary ([`Grid::row_plane`]) whose lanes' unions are not all in one plane.
pub(crate) const MIXED: u8 = 0xFE;

/// The one plane of 8 lanes' plane bytes, ignoring empty slots (ghost cells, guards: their lanes
/// are read from any plane and their results dropped), 0 if all are empty, or [`MIXED`].
#[inline(always)]
pub(crate) fn one_plane(b: [u8; LANES]) -> u8 {
    // Plane bytes are 0..8, or EMPTY (0xFF): a byte's high bit says whether it is empty.
    const HIGH: u64 = 0x8080_8080_8080_8080;
    let w = u64::from_le_bytes(b);
    let real = !w & HIGH;
    if real == 0 {
        return 0;
    }
    // The first real lane's plane, compared with every real lane.
    let p = (w >> (real.trailing_zeros() - 7)) as u8 & 7;
    let empty = (w & HIGH) >> 7;
    let keep = !(empty * 0xFF);
    if w & keep == (u64::from(p) * 0x0101_0101_0101_0101) & keep {
        p
    } else {
        MIXED
    }
}

/// Interaction constants (f32): stiffness, damping / Δt, rest length, for edges and diagonals.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Material {
    /// Edge stiffness, N/m.
    pub edge_stiffness: f32,
    /// Edge damping over Δt, N/m.
    pub edge_damping_dt: f32,
    /// Edge rest length, metres.
    pub edge_rest: f32,
    /// Body-diagonal stiffness, N/m.
    pub diagonal_stiffness: f32,
    /// Body-diagonal damping over Δt, N/m.
    pub diagonal_damping_dt: f32,
    /// Body-diagonal rest length, metres.
    pub diagonal_rest: f32,
    /// Edge length (the rest vectors of the interactions), metres.
    pub edge_length: f32,
}

/// Unilateral ground contact: stiffness, damping / Δt, tangential friction / Δt (its height is in
/// the per-pencil gaps of [`Pass::ground_gap`](super::pass::Pass::ground_gap)).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ground {
    /// Stiffness, N/m.
    pub stiffness: f32,
    /// Damping over Δt, N/m.
    pub damping_dt: f32,
    /// Tangential friction over Δt, N/m.
    pub friction_dt: f32,
}
