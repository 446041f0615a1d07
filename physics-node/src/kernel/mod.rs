//! The step's data layout and its vectorised pass.
//!
//! # State: one per Mass-union, in planes
//!
//! A Mass-union moves as one mass, so the state is stored once per union, not once per mass. Every
//! lattice node of the model's bounding box has 8 *planes*; a union lives in one plane of its node:
//! plane 0 for the union that holds the node's smallest corner slot, and for every other union the
//! plane numbered by its smallest slot (slot `s = dx + 2dy + 4dz` is the entity at cell
//! `node − 1 + (dx, dy, dz)`, which touches the node with its corner `7 − s`). Unions only ever
//! split, so a new union's plane is always free, and an intact model uses plane 0 alone: its step
//! reads and writes one state per node, a fully split one eight.
//!
//! A union's state is its displacement from the node's rest position `u = x − rest` and its last
//! step's displacement `v = x[n] − x[n−1]` (velocity · Δt), both f32; see [`crate::world`] for what
//! that costs in accuracy. Per plane, pencil (a line of nodes along x at one (slow, mid)
//! coordinate; slow and mid are y and z, the longer one slow) and coordinate, a row over x:
//! [`Grid::state`]. Per node and slot, the plane of the slot's union is a byte ([`Grid::slot_row`]),
//! so that the planes of a block's 8 lanes' corner `c` are 8 contiguous bytes; and per such row of
//! 8 slots that the pass reads (from a node group's first node, shifted by −1, 0 or +1), one byte
//! says the plane they all use, or that they use several ([`Grid::row_plane`], refreshed where a
//! node's unions split). Where the lanes agree (almost everywhere, since cracks are thin) the block
//! loads each coordinate as one vector; elsewhere one vector from each plane the lanes use, each
//! lane keeping its own plane's value.
//!
//! # The step
//!
//! One pass ([`forces::run`]), parallel over *slabs* (all pencils of one slow coordinate): each
//! part owns a range of node slabs and walks the slabs in order. For entity slab `j`: per block
//! of 8 entities along x, the 16 interactions and ground contacts, added into the force rows of
//! the corners' unions in a small per-part ring (entity slab `j` adds into the `lo` rows of node
//! slab `j` and the `hi` rows of node slab `j + 1`, so a union's force `lo + hi` is summed in one
//! order whatever the thread count; corners `c` and `c + 1`, which add into the same rows one node
//! apart, are added in one pass where they share a plane, the last lane carried to the next
//! block, in the same order), and the positions of step `n` written on the way into the
//! published sample (three 8 × 8 transposes per block). Then for node slab `j`: its sensors, read
//! from the step `n` state, and its integration, `a = F/M + g`, `v += a·Δt²`, `u += v`, into the
//! step `n + 1` arrays (the state is double-buffered, so the sensors of the next slab still see step
//! `n`); clamped nodes go to the clamp's position. A part computes the entity slab before its first
//! node slab too (it needs its `hi` rows; the part before computes and publishes it), so no part
//! waits for another, and the force rows never leave the cache.
//!
//! Then, serially in node order, the tripped duplets are inactivated and their unions split: every
//! new part takes the union's `u` and `v` (exact continuity), and the node's unions are moved
//! again from step `n`, each with its own masses' forces (computed for the node's 8 entities as
//! the 8 lanes of one block, with the pass's arithmetic).
//!
//! Cells of the bounding box without an entity are *ghosts*: their slots are empty, their lanes
//! are read from their neighbours' plane and their forces dropped. The cost of a step follows the
//! state: node groups (8 nodes along x) record the planes in use, so one plane is read, written
//! and integrated where the model is intact, up to eight where it has shattered (the paper's
//! "fully stable" bound); where a crack runs through a block, its corners read one vector per
//! plane their lanes use; the sensors of a node group whose neighbours are intact compute one distance
//! per axis for its four duplets, and groups of inactive duplets (threshold +∞) are skipped.

pub(crate) mod forces;

use common::lattice::CORNER_OFFSETS;
use std::ops::Range;

use crate::lanes::F8;
pub(crate) use crate::lanes::LANES;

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
    pub slow: usize,
    /// Physical axis of the pencils' mid coordinate.
    pub mid: usize,
    /// Elements per row: guards, then the nodes along x padded to whole groups, then guards.
    pub row: usize,
    /// Nodes along the mid axis.
    pub nmid: usize,
    /// Nodes along the slow axis (node slabs).
    pub nslow: usize,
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
            slow,
            mid,
            row: GUARD + groups * LANES + GUARD,
            nmid: cells[mid] + 1,
            nslow: cells[slow] + 1,
            groups,
            blocks: cells[0].div_ceil(LANES),
            plane_len: (cells[slow] + 1) * (cells[mid] + 1) * 3 * (GUARD + groups * LANES + GUARD),
        }
    }

    /// Node pencils.
    pub(crate) fn pencils(&self) -> usize {
        self.nslow * self.nmid
    }

    /// Pencil of a node.
    #[inline]
    pub(crate) fn pencil_of(&self, node: [usize; 3]) -> usize {
        node[self.slow] * self.nmid + node[self.mid]
    }

    /// Node pencil of corner `c` of the entities of cell pencil `(slow, mid)`.
    #[inline(always)]
    pub(crate) fn corner_pencil(&self, cslow: usize, cmid: usize, c: usize) -> usize {
        let o = CORNER_OFFSETS[c];
        (cslow + usize::from(o[self.slow])) * self.nmid + cmid + usize::from(o[self.mid])
    }

    /// Index of node 0 of the state row `(plane, pencil, axis)`.
    #[inline(always)]
    pub(crate) fn state(&self, plane: usize, pencil: usize, axis: usize) -> usize {
        plane * self.plane_len + (pencil * 3 + axis) * self.row + GUARD
    }

    /// Length of a state (or force) array.
    pub(crate) fn state_len(&self) -> usize {
        PLANES * self.pencils() * 3 * self.row
    }

    /// Index of node 0 of a force row in a part's ring ([`forces::Part`]): ring slot `r` (0 or 1),
    /// `plane`, mid coordinate `km` (a slab's pencil), `axis`.
    #[inline(always)]
    pub(crate) fn ring(&self, r: usize, plane: usize, km: usize, axis: usize) -> usize {
        (((r * PLANES + plane) * self.nmid + km) * 3 + axis) * self.row + GUARD
    }

    /// Length of a force ring: two slabs of every plane.
    pub(crate) fn ring_len(&self) -> usize {
        2 * PLANES * self.nmid * 3 * self.row
    }

    /// Index of node 0 of the plane bytes of `slot` along `pencil`.
    #[inline(always)]
    pub(crate) fn slot_row(&self, pencil: usize, slot: usize) -> usize {
        (pencil * PLANES + slot) * self.row + GUARD
    }

    /// Length of the plane-byte array.
    pub(crate) fn slot_len(&self) -> usize {
        self.pencils() * PLANES * self.row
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
        pencil * self.row + GUARD
    }

    /// Length of a per-node array.
    pub(crate) fn node_len(&self) -> usize {
        self.pencils() * self.row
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
    pub(crate) fn thr_row(&self, pencil: usize, ds: usize) -> usize {
        (pencil * DUP_SLOTS + ds) * self.row + GUARD
    }

    /// Length of the threshold array.
    pub(crate) fn thr_len(&self) -> usize {
        self.pencils() * DUP_SLOTS * self.row
    }

    /// Index of entity lane 0 of cell pencil `(slow, mid)` in per-cell arrays.
    #[inline(always)]
    pub(crate) fn cell_row(&self, cslow: usize, cmid: usize) -> usize {
        (cslow * self.cells[self.mid] + cmid) * self.blocks * LANES
    }

    /// Length of a per-cell array.
    pub(crate) fn cell_len(&self) -> usize {
        self.cells[self.slow] * self.cells[self.mid] * self.blocks * LANES
    }

    /// The node key (see [`Grid::node_row`]) of a node.
    #[inline]
    pub(crate) fn node_key(&self, node: [usize; 3]) -> usize {
        self.node_row(self.pencil_of(node)) + node[0]
    }

    /// Pencil and x index of a node key.
    #[inline]
    pub(crate) fn key_node(&self, key: usize) -> (usize, usize) {
        (key / self.row, key % self.row - GUARD)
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
    pub k_e: f32,
    pub zdt_e: f32,
    pub l0_e: f32,
    pub k_d: f32,
    pub zdt_d: f32,
    pub l0_d: f32,
    /// Edge length (the rest vectors of the interactions), metres.
    pub edge: f32,
}

/// Unilateral ground contact: stiffness, damping / Δt, tangential friction / Δt (its height is in
/// the per-pencil gaps of [`forces::Forces::ground_gap`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ground {
    pub k: f32,
    pub zdt: f32,
    pub fdt: f32,
}

/// A pointer shared by the parts of a pass, each of which writes only its own elements.
#[derive(Debug)]
pub(crate) struct Shared<T> {
    ptr: *mut T,
    len: usize,
}

impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Shared<T> {}

// SAFETY: a `Shared` is only a way for the parts of one pass to write disjoint elements of a slice
// they all borrow (see each use); sending it sends `&mut` access to `T`s, so `T: Send`.
unsafe impl<T: Send> Send for Shared<T> {}
// SAFETY: as above; parts touch disjoint elements, so sharing needs no more than `T: Send`.
unsafe impl<T: Send> Sync for Shared<T> {}

impl<T> Shared<T> {
    pub(crate) fn new(s: &mut [T]) -> Self {
        Self {
            ptr: s.as_mut_ptr(),
            len: s.len(),
        }
    }

    /// Hints the cache to fetch the elements `range` for writing (no effect where unsupported, or
    /// beyond the slice).
    #[inline(always)]
    pub(crate) fn prefetch_write(&self, range: Range<usize>) {
        #[cfg(target_arch = "x86_64")]
        if range.start <= range.end && range.end <= self.len {
            let line = 64 / std::mem::size_of::<T>().max(1);
            for i in range.step_by(line.max(1)) {
                // SAFETY: a prefetch is only a hint, of an address inside the slice.
                unsafe {
                    std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_ET0 }>(
                        self.ptr.add(i).cast::<i8>(),
                    )
                };
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = range;
    }

    /// The elements `range` as a mutable slice.
    ///
    /// # Safety
    /// No other part reads or writes `range` while the slice lives, and it is dropped before the
    /// pass ends.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn slice(&self, range: Range<usize>) -> &mut [T] {
        assert!(range.start <= range.end && range.end <= self.len);
        // SAFETY: in bounds (checked); exclusive per the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(range.start), range.len()) }
    }
}

/// The vector instructions the step uses (detected once; results are bit-identical whichever).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Simd {
    /// No vector extension beyond the target's baseline.
    Portable,
    /// x86_64 AVX2 (with FMA).
    Avx2,
    /// x86_64 AVX-512F and VL (8-lane f32 vectors with AVX-512's encoding).
    Avx512,
}

/// The vector instructions of this machine. `PHYSICS_NODE_SIMD=portable|avx2` caps them, to
/// compare (results are identical).
pub(crate) fn simd_level() -> Simd {
    static LEVEL: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        let cap = std::env::var("PHYSICS_NODE_SIMD").unwrap_or_default();
        #[cfg(target_arch = "x86_64")]
        {
            let fma = std::arch::is_x86_feature_detected!("fma");
            if cap != "portable"
                && cap != "avx2"
                && fma
                && std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
            {
                return Simd::Avx512;
            }
            if cap != "portable" && fma && std::arch::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        let _ = cap;
        Simd::Portable
    })
}

/// The vector instructions a pass was compiled for, as a type: the few operations that have no
/// portable formulation the compiler turns into single instructions (a transpose) go through it.
/// Every implementation moves the same bits.
pub(crate) trait Isa: Copy {
    /// Transposes 8 rows of 8 lanes: lane `l` of row `j` becomes lane `j` of row `l`.
    fn transpose8(self, r: &[F8; LANES]) -> [F8; LANES];
}

/// Any machine: element by element.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Portable;

impl Isa for Portable {
    #[inline(always)]
    fn transpose8(self, r: &[F8; LANES]) -> [F8; LANES] {
        let mut o = [F8::default(); LANES];
        for l in 0..LANES {
            for j in 0..LANES {
                o[l].0[j] = r[j].0[l];
            }
        }
        o
    }
}

/// x86_64 with AVX2 and FMA. The field is private and only [`dispatch!`] builds one, after
/// detecting the features ([`simd_level`]): holding an `Avx2` proves the machine has them.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// # Safety
    /// The machine has AVX2 and FMA.
    #[inline(always)]
    pub(crate) unsafe fn new() -> Self {
        Avx2(())
    }
}

#[cfg(target_arch = "x86_64")]
impl Isa for Avx2 {
    #[inline(always)]
    fn transpose8(self, r: &[F8; LANES]) -> [F8; LANES] {
        use std::arch::x86_64::*;
        // SAFETY: `self` proves AVX2 (see `Avx2`); the loads and stores are of whole `F8`s.
        unsafe {
            let v: [__m256; LANES] = [
                _mm256_loadu_ps(r[0].0.as_ptr()),
                _mm256_loadu_ps(r[1].0.as_ptr()),
                _mm256_loadu_ps(r[2].0.as_ptr()),
                _mm256_loadu_ps(r[3].0.as_ptr()),
                _mm256_loadu_ps(r[4].0.as_ptr()),
                _mm256_loadu_ps(r[5].0.as_ptr()),
                _mm256_loadu_ps(r[6].0.as_ptr()),
                _mm256_loadu_ps(r[7].0.as_ptr()),
            ];
            let t = [
                _mm256_unpacklo_ps(v[0], v[1]),
                _mm256_unpackhi_ps(v[0], v[1]),
                _mm256_unpacklo_ps(v[2], v[3]),
                _mm256_unpackhi_ps(v[2], v[3]),
                _mm256_unpacklo_ps(v[4], v[5]),
                _mm256_unpackhi_ps(v[4], v[5]),
                _mm256_unpacklo_ps(v[6], v[7]),
                _mm256_unpackhi_ps(v[6], v[7]),
            ];
            let q = [
                _mm256_shuffle_ps::<0x44>(t[0], t[2]),
                _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
                _mm256_shuffle_ps::<0x44>(t[1], t[3]),
                _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
                _mm256_shuffle_ps::<0x44>(t[4], t[6]),
                _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
                _mm256_shuffle_ps::<0x44>(t[5], t[7]),
                _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
            ];
            let o = [
                _mm256_permute2f128_ps::<0x20>(q[0], q[4]),
                _mm256_permute2f128_ps::<0x20>(q[1], q[5]),
                _mm256_permute2f128_ps::<0x20>(q[2], q[6]),
                _mm256_permute2f128_ps::<0x20>(q[3], q[7]),
                _mm256_permute2f128_ps::<0x31>(q[0], q[4]),
                _mm256_permute2f128_ps::<0x31>(q[1], q[5]),
                _mm256_permute2f128_ps::<0x31>(q[2], q[6]),
                _mm256_permute2f128_ps::<0x31>(q[3], q[7]),
            ];
            let mut out = [F8::default(); LANES];
            for l in 0..LANES {
                _mm256_storeu_ps(out[l].0.as_mut_ptr(), o[l]);
            }
            out
        }
    }
}

/// Defines `$name(args…)`, which runs `$body(isa, args…)` compiled for the detected vector
/// instructions ([`simd_level`]): the same source and IEEE operations, so the same bits.
macro_rules! dispatch {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) => $body:path) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                use $crate::kernel::Avx2;
                #[target_feature(enable = "avx2,fma")]
                fn avx2(isa: Avx2, $($arg: $ty),*) {
                    $body(isa, $($arg),*)
                }
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                fn avx512(isa: Avx2, $($arg: $ty),*) {
                    $body(isa, $($arg),*)
                }
                match $crate::kernel::simd_level() {
                    // SAFETY: AVX-512F/VL, AVX2 and FMA were detected at run time.
                    $crate::kernel::Simd::Avx512 => return unsafe { avx512(Avx2::new(), $($arg),*) },
                    // SAFETY: AVX2 and FMA were detected at run time.
                    $crate::kernel::Simd::Avx2 => return unsafe { avx2(Avx2::new(), $($arg),*) },
                    $crate::kernel::Simd::Portable => {}
                }
            }
            $body($crate::kernel::Portable, $($arg),*)
        }
    };
}
pub(crate) use dispatch;
