//! The step's data layout and its fused, vectorised pass.
//!
//! # Layout: node pencils
//!
//! Every mass is addressed by its lattice node and its *corner slot* `q` there: the entity whose
//! corner `q` sits at node `N` is the cell `N − offset(q)`, so `(node, q)` ↔ `(entity, corner)` is a
//! bijection over the model's bounding box. Positions are stored per **pencil** (a line of nodes
//! along x, at one (slow, mid) coordinate; slow and mid are y and z, the longer one slow), then per
//! slot `q`, per coordinate, as a contiguous row over x: `x[((pencil·8 + q)·3 + a)·stride + 4 + i]`.
//! Rows are padded to a multiple of [`LANES`] (8) nodes plus 4 guard elements on each side.
//!
//! Then both halves of the step read whole rows:
//! * an entity block (8 entities along x) reads its corner `q` as the 8-element row of node pencil
//!   `entity pencil + offset(q)`, starting at `i + q_x` (an unaligned load);
//! * a node group (8 nodes along x) reads its slot `q` as an aligned row, and every sensor as rows of
//!   the neighbouring pencils (or elements `i ± 1`).
//!
//! Cells of the bounding box without an entity are *ghosts*: their corner slots stay at rest (they
//! are integrated with an acceleration of exactly 0) and are never published; their forces land in
//! ghost slots only. A step's cost is proportional to the bounding box and bounded whatever has
//! split (see the union-sum shortcuts below).
//!
//! # The fused pass
//!
//! Pencils are visited in order (slow, then mid). For each: the entity blocks of that pencil compute
//! their 16 interactions (and ground contact) at the current state and write the forces into a
//! small ring of node pencils, and publish their positions; then the node pencil with the same index,
//! whose 4 surrounding entity pencils are now done, reads its sensors, splits, sums the forces per
//! union and integrates `x[n+1] = 2x[n] − x[n−1] + a·Δt²` into the `x[n−1]` array. The ring and the
//! state of the pencils in flight stay in cache: every mass's state crosses the memory bus once per
//! step. With several threads each part takes a range of slow rows (and recomputes the forces of
//! the entity row just before it, so no part waits for another; the `x[n+1]` of the rows two parts
//! share are written after the pass).
//!
//! # Arithmetic
//!
//! All in f64 except `1/|d|`: an f32 estimate refined by two f64 Newton steps
//! ([`crate::world::inv_sqrt`]), which avoids the f64 square root and division (the slowest
//! instructions of the step). The interaction force is `m·d` with `m` from fused multiply-adds
//! ([`crate::world::interaction_force`]), and the integrator's last product and sum is one too.
//! Union sums add every slot of the union in descending corner order (ascending mass id), as
//! masked adds (AVX2: fused multiply-adds with weights 1 and 0, the same bits); union labels stay
//! integers. A node group whose nodes hold one union each (intact) sums once per coordinate
//! instead of once per slot, one whose unions are all single masses (shattered) adds nothing, and
//! one whose nodes hold at most two unions (a crack) sums once per union label: the same bits,
//! and any other group pays the general sums, so no step costs more than that.
//!
//! The pass is generic over [`Lanes`] and compiled for AVX-512F, AVX2 (+ FMA) and portable code;
//! all three do the same correctly rounded IEEE operations in the same order, so they give the
//! same bits (CI runs the golden digests on AVX2 and portable; AVX-512 wherever
//! the machine has it). Under AVX2 the entity pass computes each block as two 4-lane halves
//! ([`Lanes::Force`]): the 16 interactions of a whole 8-lane block do not fit the 16 registers.

use crate::model::{FACE_PLUS, NONE, Structure, node_components};
use common::lattice::{BODY_DIAGONALS, CORNERS, EDGES};
use common::payload::Position;
use std::mem::MaybeUninit;
use std::ops::{Add, Mul, Neg, Range, Sub};

/// Guard elements before a row's first node.
pub(crate) const ORIGIN: usize = 4;
/// Duplet slots per node: 3 axes × the 4 corners of a face.
pub(crate) const DUP_SLOTS: usize = 12;
/// The code of an empty corner slot (see [`code`]).
pub(crate) const EMPTY: u8 = 8;

/// A slot's union code: the union's label at the node (low nibble; [`EMPTY`] for no mass) and the
/// union's mass count (high nibble).
#[inline(always)]
pub(crate) const fn code(label: u8, count: u8) -> u8 {
    label | (count << 4)
}

/// The model's bounding box in pencils.
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    /// Cells per physical axis.
    pub cells: [usize; 3],
    /// Physical axis of the pencils' slow coordinate.
    pub slow: usize,
    /// Physical axis of the pencils' mid coordinate.
    pub mid: usize,
    /// Nodes along x, padded to a multiple of [`LANES`].
    pub lp: usize,
    /// Elements per row: `lp` plus the guards.
    pub stride: usize,
    /// Nodes along the mid axis.
    pub nmid: usize,
    /// Nodes along the slow axis.
    pub nslow: usize,
}

impl Layout {
    pub(crate) fn new(size: [u32; 3]) -> Self {
        let cells = size.map(|s| s as usize);
        let (slow, mid) = if cells[1] >= cells[2] { (1, 2) } else { (2, 1) };
        let lp = (cells[0] + 1).next_multiple_of(LANES);
        Self {
            cells,
            slow,
            mid,
            lp,
            stride: lp + 2 * ORIGIN,
            nmid: cells[mid] + 1,
            nslow: cells[slow] + 1,
        }
    }

    /// Node pencils.
    pub(crate) fn pencils(&self) -> usize {
        self.nslow * self.nmid
    }

    /// Pencil of a node (or of a cell, in node-pencil numbering).
    #[inline]
    pub(crate) fn pencil_of(&self, node: [usize; 3]) -> usize {
        node[self.slow] * self.nmid + node[self.mid]
    }

    /// Start (node 0) of row `(pencil, q, a)`.
    #[inline(always)]
    pub(crate) fn row(&self, pencil: usize, q: usize, a: usize) -> usize {
        ((pencil * CORNERS + q) * 3 + a) * self.stride + ORIGIN
    }

    /// Index of the x coordinate of slot `q` at `node` (y at `+stride`, z at `+2·stride`).
    #[inline]
    pub(crate) fn slot(&self, node: [usize; 3], q: usize) -> usize {
        self.row(self.pencil_of(node), q, 0) + node[0]
    }

    /// Length of a position array.
    pub(crate) fn len(&self) -> usize {
        self.pencils() * CORNERS * 3 * self.stride
    }

    /// Dense node index (`pencil·lp + i`).
    #[inline]
    pub(crate) fn dense_node(&self, node: [usize; 3]) -> usize {
        self.pencil_of(node) * self.lp + node[0]
    }

    /// Dense nodes.
    pub(crate) fn dense_nodes(&self) -> usize {
        self.pencils() * self.lp
    }

    /// Dense cell index (`entity pencil · lp + i`, entity pencils numbered over the cells).
    #[inline]
    pub(crate) fn dense_cell(&self, cell: [usize; 3]) -> usize {
        (cell[self.slow] * self.cells[self.mid] + cell[self.mid]) * self.lp + cell[0]
    }

    /// Dense cells.
    pub(crate) fn dense_cells(&self) -> usize {
        self.cells[self.slow] * self.cells[self.mid] * self.lp
    }

    /// Start of the threshold row of duplet slot `ds` of `pencil`.
    #[inline(always)]
    pub(crate) fn thr_row(&self, pencil: usize, ds: usize) -> usize {
        (pencil * DUP_SLOTS + ds) * self.stride + ORIGIN
    }

    /// Length of the threshold array.
    pub(crate) fn thr_len(&self) -> usize {
        self.pencils() * DUP_SLOTS * self.stride
    }

    /// Node-pencil offset of corner `q` from its entity's pencil.
    #[inline(always)]
    fn corner_pencil(&self, q: usize) -> usize {
        ((q >> self.slow) & 1) * self.nmid + ((q >> self.mid) & 1)
    }

    /// Pencils in a part's force ring: the node pencils that receive forces before they are read.
    pub(crate) fn ring_pencils(&self) -> usize {
        self.nmid + 3
    }
}

/// Lanes per vector: entities (or nodes) along x handled together.
pub(crate) const LANES: usize = 8;

/// f64 lanes and the arithmetic of the interactions ([`Lanes`] and the parts the entity pass
/// computes with).
pub(crate) trait Arith:
    Copy + Default + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self>
{
    /// f64 lanes.
    const WIDTH: usize;
    fn splat(v: f64) -> Self;
    /// `f64(1 / √f32(v))` per lane, in f32 arithmetic (the seed of [`Arith::inv_sqrt`]).
    fn rsqrt_seed(self) -> Self;
    /// `self·b + c` with one rounding (fused multiply-add).
    fn mul_add(self, b: Self, c: Self) -> Self;
    /// `self·b − c` with one rounding.
    fn mul_sub(self, b: Self, c: Self) -> Self;
    /// `c − self·b` with one rounding.
    fn neg_mul_add(self, b: Self, c: Self) -> Self;
    /// [`crate::world::inv_sqrt`] per lane, with the same operations in the same order.
    #[inline(always)]
    fn inv_sqrt(q: Self) -> Self {
        let three_halves = Self::splat(1.5);
        let h = Self::splat(0.5) * q;
        let y0 = q.rsqrt_seed();
        let y1 = y0 * (h * y0).neg_mul_add(y0, three_halves);
        y1 * (h * y1).neg_mul_add(y1, three_halves)
    }
    /// `if v > c { v } else { c }` per lane.
    fn max_c(self, c: f64) -> Self;
    /// `a` where `cond > 0`, else `b`, per lane.
    fn select_pos(cond: Self, a: Self, b: Self) -> Self;
    /// Elements `p..p + WIDTH`.
    ///
    /// # Safety
    /// `p..p + WIDTH` is readable.
    unsafe fn load_ptr(p: *const f64) -> Self;
    /// Into elements `p..p + WIDTH`.
    ///
    /// # Safety
    /// `p..p + WIDTH` is writable and nobody else accesses it meanwhile.
    unsafe fn store_ptr(self, p: *mut f64);
}

/// [`LANES`] f64 lanes and the few operations the pass needs. Three implementations: [`Portable`]
/// (plain arrays), and on x86_64 [`Avx2`] (two 256-bit registers) and [`Avx512`] (one 512-bit
/// register), chosen at run time. All do the same IEEE operations in the same order, so they give
/// bit-identical results (see [`Lanes::add_masked`] for the one place where they do it with
/// different instructions).
pub(crate) trait Lanes: Arith {
    /// What the entity pass computes forces with: `Self`, or a part of it where the 16
    /// interactions of a whole one do not fit the registers (AVX2: one 256-bit register of the
    /// two). `LANES / Force::WIDTH` (1 or 2) parts make a whole.
    type Force: Arith;
    /// A whole from its parts (the second unused where `Force` is `Self`).
    fn join(parts: [Self::Force; 2]) -> Self;
    /// Bit `l` set where lane `l` of `self` > `o`.
    fn gt_mask(self, o: Self) -> u32;
    fn to_array(self) -> [f64; LANES];
    /// Elements `p..p + LANES` of f32s, widened (exactly).
    ///
    /// # Safety
    /// `p..p + LANES` is readable.
    unsafe fn load_f32_ptr(p: *const f32) -> Self;
    /// The lanes' union labels of one slot.
    type Label: Copy;
    /// Label `v` in every lane.
    fn label_splat(v: u8) -> Self::Label;
    /// Per slot `q`: the lanes' union labels, and `inv_count[union size]` (0 for an empty slot),
    /// from the lanes' union codes.
    fn decode(
        codes: &[[u8; CORNERS]; LANES],
        inv_count: &[f64; 16],
    ) -> ([Self::Label; CORNERS], [Self; CORNERS]);
    /// Publishes a block's positions (`parts`, as [`Lanes::Force`] parts): lane `l`'s 8 corners
    /// (x, y, z each, as f32, in corner order) to `dst[l]`, skipped where null (a ghost). The
    /// SIMD levels use streaming stores when all 8 `dst[l]` are there and 32-byte aligned (every
    /// block but a row's last, in an aligned sample): the sample is written once and read by other
    /// processes, so it need not be read into the cache first; [`Lanes::fence`] orders them.
    ///
    /// # Safety
    /// Every non-null `dst[l]` is valid for 8 positions that nobody else accesses meanwhile.
    #[inline(always)]
    unsafe fn publish_block(parts: &[Rows<Self::Force>; 2], dst: &[*mut Position; LANES]) {
        let mut v = [[0.0f32; CORNERS * 3]; LANES];
        for r in 0..CORNERS * 3 {
            let row = Self::join([parts[0][r], parts[1][r]]).to_array();
            for l in 0..LANES {
                v[l][r] = row[l] as f32;
            }
        }
        for l in 0..LANES {
            if dst[l].is_null() {
                continue;
            }
            for q in 0..CORNERS {
                let c = &v[l][q * 3..q * 3 + 3];
                // SAFETY: valid and exclusive (the caller's contract).
                unsafe { dst[l].add(q).write(Position::new(c[0], c[1], c[2])) };
            }
        }
    }
    /// Makes the pass's streaming stores visible before it returns.
    #[inline(always)]
    fn fence() {}
    /// Per lane, whether two labels are equal.
    type Mask: Copy;
    fn same(a: Self::Label, b: Self::Label) -> Self::Mask;
    /// `sum + v` where `mask`, `sum` elsewhere, for finite `v`. AVX2 computes it as one fused
    /// multiply-add `sum + w·v` with a weight `w` of 1 or 0: the product is exact, so this is
    /// the same single rounding of `sum + v` (or `sum + 0`, which is `sum`: the pass's sums
    /// start at `+0.0` and so are never `−0.0`). For an infinite or NaN `v` (a run that has
    /// already blown up) AVX2 gives NaN where the others keep `sum`: bit-identity across SIMD
    /// levels holds for finite states.
    fn add_masked(sum: Self, mask: Self::Mask, v: Self) -> Self;
}

/// [`Lanes::decode`] one lane at a time: labels (low nibble) and `inv_count[count]` (high).
#[inline(always)]
fn decode_lanes(
    codes: &[[u8; CORNERS]; LANES],
    inv_count: &[f64; 16],
) -> ([[u8; LANES]; CORNERS], [[f64; LANES]; CORNERS]) {
    let mut lab = [[0u8; LANES]; CORNERS];
    let mut inv = [[0.0; LANES]; CORNERS];
    for q in 0..CORNERS {
        for l in 0..LANES {
            let c = codes[l][q];
            lab[q][l] = c & 15;
            inv[q][l] = inv_count[usize::from(c >> 4)];
        }
    }
    (lab, inv)
}

/// Portable lanes: plain arrays.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Portable(pub [f64; LANES]);

impl Portable {
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = f(self.0[l], o.0[l]);
        }
        Self(r)
    }
}

impl Arith for Portable {
    const WIDTH: usize = LANES;
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = self.0[l].mul_add(b.0[l], c.0[l]);
        }
        Self(r)
    }
    #[inline(always)]
    fn mul_sub(self, b: Self, c: Self) -> Self {
        self.mul_add(b, -c)
    }
    #[inline(always)]
    fn neg_mul_add(self, b: Self, c: Self) -> Self {
        (-self).mul_add(b, c)
    }
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Self([v; LANES])
    }
    #[inline(always)]
    fn rsqrt_seed(self) -> Self {
        Self(self.0.map(crate::world::rsqrt_seed))
    }
    #[inline(always)]
    fn max_c(self, c: f64) -> Self {
        Self(self.0.map(|v| if v > c { v } else { c }))
    }
    #[inline(always)]
    fn select_pos(cond: Self, a: Self, b: Self) -> Self {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = if cond.0[l] > 0.0 { a.0[l] } else { b.0[l] };
        }
        Self(r)
    }
    #[inline(always)]
    unsafe fn load_ptr(p: *const f64) -> Self {
        // SAFETY: readable (the caller's contract); the array has no alignment beyond f64's.
        Self(unsafe { p.cast::<[f64; LANES]>().read() })
    }
    #[inline(always)]
    unsafe fn store_ptr(self, p: *mut f64) {
        // SAFETY: writable and exclusive (the caller's contract).
        unsafe { p.cast::<[f64; LANES]>().write(self.0) }
    }
}

impl Lanes for Portable {
    type Force = Self;
    #[inline(always)]
    fn join(parts: [Self; 2]) -> Self {
        parts[0]
    }
    #[inline(always)]
    fn gt_mask(self, o: Self) -> u32 {
        let mut m = 0;
        for l in 0..LANES {
            m |= u32::from(self.0[l] > o.0[l]) << l;
        }
        m
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        self.0
    }
    #[inline(always)]
    unsafe fn load_f32_ptr(p: *const f32) -> Self {
        // SAFETY: readable (the caller's contract).
        Self(unsafe { p.cast::<[f32; LANES]>().read() }.map(f64::from))
    }
    type Label = [u8; LANES];
    #[inline(always)]
    fn label_splat(v: u8) -> [u8; LANES] {
        [v; LANES]
    }
    #[inline(always)]
    fn decode(
        codes: &[[u8; CORNERS]; LANES],
        inv_count: &[f64; 16],
    ) -> ([[u8; LANES]; CORNERS], [Self; CORNERS]) {
        let (lab, inv) = decode_lanes(codes, inv_count);
        (lab, inv.map(Self))
    }
    type Mask = [bool; LANES];
    #[inline(always)]
    fn same(a: [u8; LANES], b: [u8; LANES]) -> [bool; LANES] {
        let mut m = [false; LANES];
        for l in 0..LANES {
            m[l] = a[l] == b[l];
        }
        m
    }
    #[inline(always)]
    fn add_masked(sum: Self, mask: [bool; LANES], v: Self) -> Self {
        let mut r = sum.0;
        for l in 0..LANES {
            if mask[l] {
                r[l] += v.0[l];
            }
        }
        Self(r)
    }
}

impl Add for Portable {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
}
impl Sub for Portable {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
}
impl Mul for Portable {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
}
impl Neg for Portable {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self(self.0.map(|v| -v))
    }
}

/// AVX2 lanes: two 256-bit registers. Only ever constructed inside [`run_avx2`], i.e. after AVX2
/// was detected; its methods are inlined there, so the intrinsics compile to single instructions.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2(std::arch::x86_64::__m256d, std::arch::x86_64::__m256d);

/// AVX-512 lanes: one 512-bit register. Only ever constructed inside [`run_avx512`], i.e. after
/// AVX-512F was detected.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx512(std::arch::x86_64::__m512d);

#[cfg(target_arch = "x86_64")]
mod simd {
    // SAFETY (every `unsafe` block of this module): `Avx2` values exist only inside `run_avx2`
    // and `Avx512` values only inside `run_avx512`, which run only where those features were
    // detected at run time, so their intrinsics are available; loads and stores go through
    // pointers whose ranges the callers checked (`Lanes::load_ptr`'s contract).
    #![allow(clippy::undocumented_unsafe_blocks)]
    use super::{Arith, Avx2, Avx512, CORNERS, LANES, Lanes, Rows};
    use common::payload::Position;
    use std::arch::x86_64::*;
    use std::ops::{Add, Mul, Neg, Sub};

    // `publish_rows` writes each entity's 8 positions as 24 consecutive f32s.
    const _: () = assert!(std::mem::size_of::<Position>() == 12);

    /// [`Lanes::publish_block`] from the block's 24 rows of 8 f32 lanes: three 8 × 8 transposes,
    /// each lane's 8 floats then stored (streamed where aligned) straight to its entity.
    ///
    /// # Safety
    /// AVX is available; as [`Lanes::publish_block`].
    #[inline(always)]
    unsafe fn publish_rows(f: &[__m256; CORNERS * 3], dst: &[*mut Position; LANES]) {
        // The usual case, checked once: 8 entities, in an aligned sample.
        let streaming = dst
            .iter()
            .all(|&d| !d.is_null() && (d as usize).is_multiple_of(32));
        // Lane l's 24 floats, 8g..8g + 8 from transpose g: streamed in address order afterwards,
        // so that each cache line of the sample is completed before the next is begun (stores
        // in transpose order leave a dozen partial lines open, more than the write-combining
        // buffers hold).
        let mut by_lane = [[unsafe { _mm256_setzero_ps() }; 3]; LANES];
        for g in 0..3 {
            let r = &f[g * 8..g * 8 + 8];
            unsafe {
                let t0 = _mm256_unpacklo_ps(r[0], r[1]);
                let t1 = _mm256_unpackhi_ps(r[0], r[1]);
                let t2 = _mm256_unpacklo_ps(r[2], r[3]);
                let t3 = _mm256_unpackhi_ps(r[2], r[3]);
                let t4 = _mm256_unpacklo_ps(r[4], r[5]);
                let t5 = _mm256_unpackhi_ps(r[4], r[5]);
                let t6 = _mm256_unpacklo_ps(r[6], r[7]);
                let t7 = _mm256_unpackhi_ps(r[6], r[7]);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let lanes = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                for (l, v) in lanes.into_iter().enumerate() {
                    by_lane[l][g] = v;
                }
            }
        }
        // Position is three f32s: lane l's floats 8g..8g + 8 go to its entity's 24 floats.
        for (l, v) in by_lane.iter().enumerate() {
            for (g, v) in v.iter().enumerate() {
                unsafe {
                    if streaming {
                        _mm256_stream_ps(dst[l].cast::<f32>().add(8 * g), *v);
                    } else if !dst[l].is_null() {
                        _mm256_storeu_ps(dst[l].cast::<f32>().add(8 * g), *v);
                    }
                }
            }
        }
    }

    /// [`Lanes::fence`] for the impls with AVX (their [`Lanes::publish_block`] streams).
    macro_rules! streaming_fence {
        () => {
            #[inline(always)]
            fn fence() {
                unsafe { _mm_sfence() }
            }
        };
    }

    macro_rules! avx2_op {
        ($tr:ident, $f:ident, $i:ident) => {
            impl $tr for Avx2 {
                type Output = Avx2;
                #[inline(always)]
                fn $f(self, o: Avx2) -> Avx2 {
                    unsafe { Avx2($i(self.0, o.0), $i(self.1, o.1)) }
                }
            }
        };
    }
    avx2_op!(Add, add, _mm256_add_pd);
    avx2_op!(Sub, sub, _mm256_sub_pd);
    avx2_op!(Mul, mul, _mm256_mul_pd);

    impl Default for Avx2 {
        #[inline(always)]
        fn default() -> Self {
            unsafe { Avx2(_mm256_setzero_pd(), _mm256_setzero_pd()) }
        }
    }
    impl Neg for Avx2 {
        type Output = Avx2;
        #[inline(always)]
        fn neg(self) -> Avx2 {
            unsafe {
                let s = _mm256_set1_pd(-0.0);
                Avx2(_mm256_xor_pd(self.0, s), _mm256_xor_pd(self.1, s))
            }
        }
    }
    /// A fused multiply-add method of [`Avx2`] by its intrinsic, on both registers.
    macro_rules! fused {
        ($f:ident, $i:ident) => {
            #[inline(always)]
            fn $f(self, b: Self, c: Self) -> Self {
                unsafe { Avx2($i(self.0, b.0, c.0), $i(self.1, b.1, c.1)) }
            }
        };
    }
    impl Arith for Avx2 {
        const WIDTH: usize = LANES;
        fused!(mul_add, _mm256_fmadd_pd);
        fused!(mul_sub, _mm256_fmsub_pd);
        fused!(neg_mul_add, _mm256_fnmadd_pd);
        #[inline(always)]
        fn splat(v: f64) -> Self {
            unsafe { Avx2(_mm256_set1_pd(v), _mm256_set1_pd(v)) }
        }
        #[inline(always)]
        fn rsqrt_seed(self) -> Self {
            unsafe {
                let f = _mm256_set_m128(_mm256_cvtpd_ps(self.1), _mm256_cvtpd_ps(self.0));
                let y = _mm256_div_ps(_mm256_set1_ps(1.0), _mm256_sqrt_ps(f));
                Avx2(
                    _mm256_cvtps_pd(_mm256_castps256_ps128(y)),
                    _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(y)),
                )
            }
        }
        #[inline(always)]
        fn max_c(self, c: f64) -> Self {
            // MAXPD(a, b) = a > b ? a : b.
            unsafe {
                let c = _mm256_set1_pd(c);
                Avx2(_mm256_max_pd(self.0, c), _mm256_max_pd(self.1, c))
            }
        }
        #[inline(always)]
        fn select_pos(cond: Self, a: Self, b: Self) -> Self {
            unsafe {
                let z = _mm256_setzero_pd();
                let m0 = _mm256_cmp_pd::<_CMP_GT_OQ>(cond.0, z);
                let m1 = _mm256_cmp_pd::<_CMP_GT_OQ>(cond.1, z);
                Avx2(
                    _mm256_blendv_pd(b.0, a.0, m0),
                    _mm256_blendv_pd(b.1, a.1, m1),
                )
            }
        }
        #[inline(always)]
        unsafe fn load_ptr(p: *const f64) -> Self {
            unsafe { Avx2(_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))) }
        }
        #[inline(always)]
        unsafe fn store_ptr(self, p: *mut f64) {
            unsafe {
                _mm256_storeu_pd(p, self.0);
                _mm256_storeu_pd(p.add(4), self.1);
            }
        }
    }

    /// The entity pass's part of [`Avx2`]: one 256-bit register (a pair of the 16 interactions
    /// then fits the 16 registers).
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Avx2Half(__m256d);

    /// `Add`, `Sub` or `Mul` of a one-register lanes type by its intrinsic.
    macro_rules! one_register_op {
        ($t:ident, $tr:ident, $f:ident, $i:ident) => {
            impl $tr for $t {
                type Output = $t;
                #[inline(always)]
                fn $f(self, o: $t) -> $t {
                    unsafe { $t($i(self.0, o.0)) }
                }
            }
        };
    }
    one_register_op!(Avx2Half, Add, add, _mm256_add_pd);
    one_register_op!(Avx2Half, Sub, sub, _mm256_sub_pd);
    one_register_op!(Avx2Half, Mul, mul, _mm256_mul_pd);

    impl Default for Avx2Half {
        #[inline(always)]
        fn default() -> Self {
            unsafe { Avx2Half(_mm256_setzero_pd()) }
        }
    }
    impl Neg for Avx2Half {
        type Output = Avx2Half;
        #[inline(always)]
        fn neg(self) -> Avx2Half {
            unsafe { Avx2Half(_mm256_xor_pd(self.0, _mm256_set1_pd(-0.0))) }
        }
    }
    impl Arith for Avx2Half {
        const WIDTH: usize = 4;
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            unsafe { Avx2Half(_mm256_fmadd_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        fn mul_sub(self, b: Self, c: Self) -> Self {
            unsafe { Avx2Half(_mm256_fmsub_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        fn neg_mul_add(self, b: Self, c: Self) -> Self {
            unsafe { Avx2Half(_mm256_fnmadd_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        fn splat(v: f64) -> Self {
            unsafe { Avx2Half(_mm256_set1_pd(v)) }
        }
        #[inline(always)]
        fn rsqrt_seed(self) -> Self {
            unsafe {
                let f = _mm256_cvtpd_ps(self.0);
                let y = _mm_div_ps(_mm_set1_ps(1.0), _mm_sqrt_ps(f));
                Avx2Half(_mm256_cvtps_pd(y))
            }
        }
        #[inline(always)]
        fn max_c(self, c: f64) -> Self {
            unsafe { Avx2Half(_mm256_max_pd(self.0, _mm256_set1_pd(c))) }
        }
        #[inline(always)]
        fn select_pos(cond: Self, a: Self, b: Self) -> Self {
            unsafe {
                let m = _mm256_cmp_pd::<_CMP_GT_OQ>(cond.0, _mm256_setzero_pd());
                Avx2Half(_mm256_blendv_pd(b.0, a.0, m))
            }
        }
        #[inline(always)]
        unsafe fn load_ptr(p: *const f64) -> Self {
            unsafe { Avx2Half(_mm256_loadu_pd(p)) }
        }
        #[inline(always)]
        unsafe fn store_ptr(self, p: *mut f64) {
            unsafe { _mm256_storeu_pd(p, self.0) }
        }
    }

    impl Lanes for Avx2 {
        type Force = Avx2Half;
        #[inline(always)]
        fn join(parts: [Avx2Half; 2]) -> Self {
            Avx2(parts[0].0, parts[1].0)
        }
        #[inline(always)]
        fn gt_mask(self, o: Self) -> u32 {
            unsafe {
                let lo = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0)) as u32;
                let hi = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(self.1, o.1)) as u32;
                lo | (hi << 4)
            }
        }
        #[inline(always)]
        fn to_array(self) -> [f64; LANES] {
            let mut v = [0.0; LANES];
            unsafe {
                _mm256_storeu_pd(v.as_mut_ptr(), self.0);
                _mm256_storeu_pd(v.as_mut_ptr().add(4), self.1);
            }
            v
        }
        #[inline(always)]
        unsafe fn load_f32_ptr(p: *const f32) -> Self {
            unsafe {
                Avx2(
                    _mm256_cvtps_pd(_mm_loadu_ps(p)),
                    _mm256_cvtps_pd(_mm_loadu_ps(p.add(4))),
                )
            }
        }
        #[inline(always)]
        unsafe fn publish_block(parts: &[Rows<Avx2Half>; 2], dst: &[*mut Position; LANES]) {
            unsafe {
                let mut f = [_mm256_setzero_ps(); CORNERS * 3];
                for r in 0..CORNERS * 3 {
                    f[r] = _mm256_set_m128(
                        _mm256_cvtpd_ps(parts[1][r].0),
                        _mm256_cvtpd_ps(parts[0][r].0),
                    );
                }
                publish_rows(&f, dst)
            }
        }
        streaming_fence!();
        type Label = (__m256i, __m256i);
        #[inline(always)]
        fn label_splat(v: u8) -> (__m256i, __m256i) {
            unsafe {
                let r = _mm256_set1_epi64x(i64::from(v));
                (r, r)
            }
        }
        #[inline(always)]
        fn decode(
            codes: &[[u8; CORNERS]; LANES],
            inv_count: &[f64; 16],
        ) -> ([(__m256i, __m256i); CORNERS], [Self; CORNERS]) {
            // Lane l's 8 codes are one u64 (byte q = slot q): labels stay integers, compared as
            // such; 1 / union mass is gathered from the 16-entry table (exact loads).
            unsafe {
                let v = (
                    _mm256_loadu_si256(codes.as_ptr().cast()),
                    _mm256_loadu_si256(codes.as_ptr().add(4).cast()),
                );
                let nib = _mm256_set1_epi64x(15);
                let mut lab = [(_mm256_setzero_si256(), _mm256_setzero_si256()); CORNERS];
                let mut inv = [Avx2::default(); CORNERS];
                for q in 0..CORNERS {
                    let sh = _mm256_set1_epi64x(8 * q as i64);
                    let (b0, b1) = (_mm256_srlv_epi64(v.0, sh), _mm256_srlv_epi64(v.1, sh));
                    lab[q] = (_mm256_and_si256(b0, nib), _mm256_and_si256(b1, nib));
                    let c0 = _mm256_and_si256(_mm256_srli_epi64::<4>(b0), nib);
                    let c1 = _mm256_and_si256(_mm256_srli_epi64::<4>(b1), nib);
                    inv[q] = Avx2(
                        _mm256_i64gather_pd::<8>(inv_count.as_ptr(), c0),
                        _mm256_i64gather_pd::<8>(inv_count.as_ptr(), c1),
                    );
                }
                (lab, inv)
            }
        }
        /// Weights 1.0 / 0.0 (see [`Lanes::add_masked`]).
        type Mask = (__m256d, __m256d);
        #[inline(always)]
        fn same(a: (__m256i, __m256i), b: (__m256i, __m256i)) -> (__m256d, __m256d) {
            unsafe {
                let one = _mm256_set1_pd(1.0);
                (
                    _mm256_and_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(a.0, b.0)), one),
                    _mm256_and_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(a.1, b.1)), one),
                )
            }
        }
        #[inline(always)]
        fn add_masked(sum: Self, w: (__m256d, __m256d), v: Self) -> Self {
            unsafe {
                Avx2(
                    _mm256_fmadd_pd(w.0, v.0, sum.0),
                    _mm256_fmadd_pd(w.1, v.1, sum.1),
                )
            }
        }
    }

    one_register_op!(Avx512, Add, add, _mm512_add_pd);
    one_register_op!(Avx512, Sub, sub, _mm512_sub_pd);
    one_register_op!(Avx512, Mul, mul, _mm512_mul_pd);

    impl Default for Avx512 {
        #[inline(always)]
        fn default() -> Self {
            unsafe { Avx512(_mm512_setzero_pd()) }
        }
    }
    impl Neg for Avx512 {
        type Output = Avx512;
        #[inline(always)]
        fn neg(self) -> Avx512 {
            unsafe {
                let s = _mm512_castpd_si512(_mm512_set1_pd(-0.0));
                Avx512(_mm512_castsi512_pd(_mm512_xor_si512(
                    _mm512_castpd_si512(self.0),
                    s,
                )))
            }
        }
    }
    impl Arith for Avx512 {
        const WIDTH: usize = LANES;
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            unsafe { Avx512(_mm512_fmadd_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        fn mul_sub(self, b: Self, c: Self) -> Self {
            unsafe { Avx512(_mm512_fmsub_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        fn neg_mul_add(self, b: Self, c: Self) -> Self {
            unsafe { Avx512(_mm512_fnmadd_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        fn splat(v: f64) -> Self {
            unsafe { Avx512(_mm512_set1_pd(v)) }
        }
        #[inline(always)]
        fn rsqrt_seed(self) -> Self {
            unsafe {
                let f = _mm512_cvtpd_ps(self.0);
                let y = _mm256_div_ps(_mm256_set1_ps(1.0), _mm256_sqrt_ps(f));
                Avx512(_mm512_cvtps_pd(y))
            }
        }
        #[inline(always)]
        fn max_c(self, c: f64) -> Self {
            // VMAXPD(a, b) = a > b ? a : b, as MAXPD.
            unsafe { Avx512(_mm512_max_pd(self.0, _mm512_set1_pd(c))) }
        }
        #[inline(always)]
        fn select_pos(cond: Self, a: Self, b: Self) -> Self {
            unsafe {
                let m = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(cond.0, _mm512_setzero_pd());
                Avx512(_mm512_mask_blend_pd(m, b.0, a.0))
            }
        }
        #[inline(always)]
        unsafe fn load_ptr(p: *const f64) -> Self {
            unsafe { Avx512(_mm512_loadu_pd(p)) }
        }
        #[inline(always)]
        unsafe fn store_ptr(self, p: *mut f64) {
            unsafe { _mm512_storeu_pd(p, self.0) }
        }
    }

    impl Lanes for Avx512 {
        type Force = Self;
        #[inline(always)]
        fn join(parts: [Self; 2]) -> Self {
            parts[0]
        }
        #[inline(always)]
        fn gt_mask(self, o: Self) -> u32 {
            unsafe { u32::from(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, o.0)) }
        }
        #[inline(always)]
        fn to_array(self) -> [f64; LANES] {
            let mut v = [0.0; LANES];
            unsafe { _mm512_storeu_pd(v.as_mut_ptr(), self.0) };
            v
        }
        #[inline(always)]
        unsafe fn load_f32_ptr(p: *const f32) -> Self {
            unsafe { Avx512(_mm512_cvtps_pd(_mm256_loadu_ps(p))) }
        }
        type Label = __m512i;
        #[inline(always)]
        fn label_splat(v: u8) -> __m512i {
            unsafe { _mm512_set1_epi64(i64::from(v)) }
        }
        #[inline(always)]
        fn decode(
            codes: &[[u8; CORNERS]; LANES],
            inv_count: &[f64; 16],
        ) -> ([__m512i; CORNERS], [Self; CORNERS]) {
            // Lane l's 8 codes are one u64 (byte q = slot q): labels stay integers; 1 / union
            // mass is a permutation of the 16-entry table, so the values are exact.
            unsafe {
                let v = _mm512_loadu_si512(codes.as_ptr().cast());
                let (i0, i1) = (
                    _mm512_loadu_pd(inv_count.as_ptr()),
                    _mm512_loadu_pd(inv_count.as_ptr().add(8)),
                );
                let nib = _mm512_set1_epi64(15);
                let mut lab = [_mm512_setzero_si512(); CORNERS];
                let mut inv = [Avx512(_mm512_setzero_pd()); CORNERS];
                for q in 0..CORNERS {
                    let b = _mm512_srlv_epi64(v, _mm512_set1_epi64(8 * q as i64));
                    lab[q] = _mm512_and_si512(b, nib);
                    let count = _mm512_and_si512(_mm512_srli_epi64::<4>(b), nib);
                    inv[q] = Avx512(_mm512_permutex2var_pd(i0, count, i1));
                }
                (lab, inv)
            }
        }
        #[inline(always)]
        unsafe fn publish_block(parts: &[Rows<Avx512>; 2], dst: &[*mut Position; LANES]) {
            unsafe {
                let mut f = [_mm256_setzero_ps(); CORNERS * 3];
                for r in 0..CORNERS * 3 {
                    f[r] = _mm512_cvtpd_ps(parts[0][r].0);
                }
                publish_rows(&f, dst)
            }
        }
        streaming_fence!();
        type Mask = __mmask8;
        #[inline(always)]
        fn same(a: __m512i, b: __m512i) -> __mmask8 {
            unsafe { _mm512_cmpeq_epi64_mask(a, b) }
        }

        #[inline(always)]
        fn add_masked(sum: Self, m: __mmask8, v: Self) -> Self {
            unsafe { Avx512(_mm512_mask_add_pd(sum.0, m, sum.0, v.0)) }
        }
    }
}

/// Interaction constants: stiffness, damping / Δt, rest length, for edges and body diagonals.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Material {
    pub k_e: f64,
    pub zdt_e: f64,
    pub l0_e: f64,
    pub k_d: f64,
    pub zdt_d: f64,
    pub l0_d: f64,
}

/// Unilateral ground contact: height, stiffness, damping / Δt, tangential friction / Δt.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ground {
    pub height: f64,
    pub k: f64,
    pub zdt: f64,
    pub fdt: f64,
}

/// Rows of one entity block (or node group): corner × coordinate.
type Rows<L> = [L; CORNERS * 3];

/// One interaction between corners `a` and `b` of the entities of a block, in exactly the
/// operation order of [`crate::world::interaction_force`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair<L: Arith>(
    acc: &mut Rows<L>,
    p: &Rows<L>,
    dv: &Rows<L>,
    a: usize,
    b: usize,
    k: f64,
    z_dt: f64,
    l0: f64,
) {
    let (a, b) = (a * 3, b * 3);
    let d = [p[a] - p[b], p[a + 1] - p[b + 1], p[a + 2] - p[b + 2]];
    let dd = [dv[a] - dv[b], dv[a + 1] - dv[b + 1], dv[a + 2] - dv[b + 2]];
    let l2 = d[2].mul_add(d[2], d[1].mul_add(d[1], d[0] * d[0]));
    let q = l2.max_c(crate::world::MIN_SQUARED_LENGTH);
    let inv = L::inv_sqrt(q);
    let l = q * inv;
    let dot = dd[2].mul_add(d[2], dd[1].mul_add(d[1], dd[0] * d[0]));
    let c = L::splat(k).mul_sub(L::splat(l0) - l, L::splat(z_dt) * inv * dot);
    let m = c * inv;
    for i in 0..3 {
        let f = d[i] * m;
        acc[a + i] = acc[a + i] + f;
        acc[b + i] = acc[b + i] - f;
    }
}

/// The forces of a block's entities' 16 interactions (and the ground) on their 8 masses each,
/// from positions `p` and last-step displacements `dv`.
#[inline(always)]
pub(crate) fn block_forces<L: Arith>(
    p: &Rows<L>,
    dv: &Rows<L>,
    m: &Material,
    ground: Option<&Ground>,
) -> Rows<L> {
    let mut acc = [L::default(); CORNERS * 3];
    // Unrolled, so that every row index is a constant (a loop over the tables is not unrolled
    // by the compiler, and pays for its index arithmetic and bounds checks on every pair).
    macro_rules! pairs {
        ($table:ident, $k:ident, $z:ident, $l0:ident; $($i:literal)*) => {
            $(pair(
                &mut acc,
                p,
                dv,
                $table[$i][0] as usize,
                $table[$i][1] as usize,
                m.$k,
                m.$z,
                m.$l0,
            );)*
        };
    }
    const _: () = assert!(EDGES.len() == 12 && BODY_DIAGONALS.len() == 4);
    pairs!(EDGES, k_e, zdt_e, l0_e; 0 1 2 3 4 5 6 7 8 9 10 11);
    pairs!(BODY_DIAGONALS, k_d, zdt_d, l0_d; 0 1 2 3);
    if let Some(g) = ground {
        for c in 0..CORNERS {
            let r = c * 3;
            let pen = L::splat(g.height) - p[r + 2];
            let fz = acc[r + 2] + (L::splat(g.k) * pen - L::splat(g.zdt) * dv[r + 2]);
            let fx = acc[r] - L::splat(g.fdt) * dv[r];
            let fy = acc[r + 1] - L::splat(g.fdt) * dv[r + 1];
            acc[r + 2] = L::select_pos(pen, fz, acc[r + 2]);
            acc[r] = L::select_pos(pen, fx, acc[r]);
            acc[r + 1] = L::select_pos(pen, fy, acc[r + 1]);
        }
    }
    acc
}

/// The start of `len` elements of `s` from `start`, checked once, for unchecked loads after.
#[inline(always)]
fn row_ptr(s: &[f64], start: usize, len: usize) -> *const f64 {
    s[start..start + len].as_ptr()
}

/// As [`row_ptr`], writable.
#[inline(always)]
fn row_ptr_mut(s: &mut [f64], start: usize, len: usize) -> *mut f64 {
    s[start..start + len].as_mut_ptr()
}

/// Hints the cache to load `s[range]` (no effect where unsupported).
#[inline(always)]
fn prefetch<T>(s: &[T], range: Range<usize>) {
    #[cfg(target_arch = "x86_64")]
    {
        let bytes = &s[range];
        let (p, n) = (bytes.as_ptr().cast::<u8>(), std::mem::size_of_val(bytes));
        for off in (0..n).step_by(64) {
            // SAFETY: a prefetch is only a hint; the address is inside `s`.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    p.add(off).cast::<i8>(),
                )
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, range);
}

/// A pointer shared by the parts of a pass; each part writes only its own elements.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Shared<T> {
    ptr: *mut T,
    len: usize,
}
// SAFETY: parts write disjoint elements (see each use) and the pass ends before the owner is used
// again.
unsafe impl<T> Send for Shared<T> {}
// SAFETY: as above.
unsafe impl<T> Sync for Shared<T> {}

impl<T> Shared<T> {
    pub(crate) fn new(s: &mut [T]) -> Self {
        Self {
            ptr: s.as_mut_ptr(),
            len: s.len(),
        }
    }

    /// A pointer to `len` elements from `start` (checked), to read without further checks.
    #[inline(always)]
    fn row_ptr(&self, start: usize, len: usize) -> *const T {
        assert!(start <= self.len && len <= self.len - start);
        // SAFETY: in bounds (checked).
        unsafe { self.ptr.add(start) }
    }

    /// The elements `range`, read only.
    ///
    /// # Safety
    /// Nobody writes `range` while the slice lives.
    #[inline(always)]
    unsafe fn get(&self, range: Range<usize>) -> &[T] {
        assert!(range.start <= range.end && range.end <= self.len);
        // SAFETY: in bounds (checked); not written per the caller's contract.
        unsafe { std::slice::from_raw_parts(self.ptr.add(range.start), range.len()) }
    }

    /// The elements `range` as a mutable slice.
    ///
    /// # Safety
    /// No other part touches `range` during the pass, and the slice is dropped before it ends.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self, range: Range<usize>) -> &mut [T] {
        assert!(range.start <= range.end && range.end <= self.len);
        // SAFETY: in bounds (checked); exclusive per the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(range.start), range.len()) }
    }
}

/// What a pass reads, and where it writes.
pub(crate) struct Pass<'a> {
    pub lay: &'a Layout,
    pub s: &'a Structure,
    /// Positions `x[n]`.
    pub x: &'a [f64],
    /// Positions `x[n−1]`, overwritten with `x[n+1]` node by node.
    pub xp: Shared<f64>,
    /// Squared trip distance per dense node and duplet slot (+∞: no duplet, or inactive).
    pub thr: &'a [f32],
    /// Union codes per dense node and slot.
    pub codes: &'a [u8],
    /// Per dense node: clamp index, or NONE.
    pub clamp: &'a [u32],
    /// Per pencil: some node of it is clamped.
    pub pencil_clamped: &'a [bool],
    /// Per clamp: the position offset from rest at step n+1.
    pub clamp_disp: &'a [[f64; 3]],
    pub origin: [f64; 3],
    pub edge: f64,
    /// Mass id base (`8·entity`) per dense cell, or NONE for a ghost.
    pub cell_mass: &'a [u32],
    /// Where the positions of step n go (every mass's), if anywhere.
    pub out: Option<Shared<MaybeUninit<Position>>>,
    pub material: Material,
    pub ground: Option<Ground>,
    pub gravity: [f64; 3],
    pub dt2: f64,
    /// `1 / (m + m + … + m)` for a union of `c` masses; 0 for `c = 0`.
    pub inv_count: [f64; 16],
    pub dup_active: &'a [bool],
    /// Per dense node: its structure node, or NONE.
    pub dense_struct: &'a [u32],
    /// Per dense node and duplet slot: the duplet, or NONE.
    pub dense_dup: &'a [u32],
    /// Union sums may take their shortcuts ([`crate::World::set_union_shortcuts`]).
    pub shortcuts: bool,
}

/// A part's own working memory.
#[derive(Debug)]
pub(crate) struct Scratch {
    /// Forces of the node pencils in flight.
    pub ring: Vec<f64>,
    /// `x[n+1]` of the part's first and last node rows (see [`Scratch::deferred`]).
    pub side: Vec<f64>,
    /// Dense nodes whose sensors tripped this step, with the tripped duplet slots, in pass order.
    pub trips: Vec<(u32, u16)>,
    /// Node groups summed so far by each way: one union per node, single masses, at most two
    /// unions per node, general ([`crate::World::union_sum_paths`]).
    pub paths: [u64; 4],
}

impl Scratch {
    pub(crate) fn new(lay: &Layout, nodes: usize) -> Self {
        Self {
            ring: vec![0.0; lay.ring_pencils() * pencil_block(lay)],
            side: vec![0.0; 2 * lay.nmid * pencil_block(lay)],
            trips: Vec::with_capacity(nodes),
            paths: [0; 4],
        }
    }

    /// Where the rows of `rows` whose `x[n+1]` went to [`Scratch::side`] are (`(row, side block)`):
    /// a part's first and last node rows are read by its neighbours' shared entity rows during the
    /// pass, so their `x[n−1]` may only be overwritten once every part is done.
    pub(crate) fn deferred(lay: &Layout, rows: &Range<usize>) -> [Option<(usize, usize)>; 2] {
        if rows.is_empty() {
            return [None, None];
        }
        let first = (rows.start > 0).then_some((rows.start, 0));
        let last = (rows.end < lay.nslow && (rows.end - 1 != rows.start || first.is_none()))
            .then_some((rows.end - 1, 1));
        [first, last]
    }
}

/// f64s per pencil in a position array (8 slots × 3 coordinates × one row).
#[inline(always)]
pub(crate) fn pencil_block(lay: &Layout) -> usize {
    CORNERS * 3 * lay.stride
}

/// Start of node pencil `pencil`'s block in a part's force ring.
#[inline(always)]
fn ring_base(lay: &Layout, pencil: usize) -> usize {
    (pencil % lay.ring_pencils()) * pencil_block(lay)
}

/// Runs the fused pass over node slow rows `rows` (see the module docs).
pub(crate) fn run(pass: &Pass<'_>, rows: Range<usize>, scratch: &mut Scratch) {
    #[cfg(target_arch = "x86_64")]
    match crate::world::simd_level() {
        crate::world::Simd::Avx512 => {
            // SAFETY: AVX-512F was detected at run time.
            unsafe { run_avx512(pass, rows, scratch) };
            return;
        }
        crate::world::Simd::Avx2 => {
            // SAFETY: AVX2 and FMA were detected at run time.
            unsafe { run_avx2(pass, rows, scratch) };
            return;
        }
        crate::world::Simd::Portable => {}
    }
    run_body::<Portable>(pass, rows, scratch);
}

/// The same code compiled with AVX-512F enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn run_avx512(pass: &Pass<'_>, rows: Range<usize>, scratch: &mut Scratch) {
    run_body::<Avx512>(pass, rows, scratch);
}

/// The same code compiled with AVX2 and FMA enabled: results are bit-identical to the portable
/// build.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2(pass: &Pass<'_>, rows: Range<usize>, scratch: &mut Scratch) {
    run_body::<Avx2>(pass, rows, scratch);
}

#[inline(always)]
fn run_body<L: Lanes>(pass: &Pass<'_>, rows: Range<usize>, scratch: &mut Scratch) {
    let lay = pass.lay;
    scratch.trips.clear();
    if rows.is_empty() {
        return;
    }
    let deferred = Scratch::deferred(lay, &rows);
    let ecells_slow = lay.cells[lay.slow];
    let ecells_mid = lay.cells[lay.mid];
    let blk = pencil_block(lay);
    let thr_blk = DUP_SLOTS * lay.stride;
    for js in rows.start.saturating_sub(1)..rows.end {
        for km in 0..lay.nmid {
            // Ask for what the next pencil reads first (the hardware prefetchers do not follow 48
            // interleaved rows): the positions of the node pencil only the next entity pencil
            // touches, and the thresholds and codes of the next node pencil. (Only arrays nobody
            // writes during the pass: `x[n−1]` may be another part's, mutably borrowed.)
            let next = js * lay.nmid + km + 1;
            let fresh = next + lay.nmid + 1;
            if fresh < lay.pencils() {
                prefetch(pass.x, fresh * blk..(fresh + 1) * blk);
            }
            if next < lay.pencils() {
                prefetch(pass.thr, next * thr_blk..(next + 1) * thr_blk);
                prefetch(
                    pass.codes,
                    next * lay.lp * CORNERS..(next + 1) * lay.lp * CORNERS,
                );
            }
            if js < ecells_slow && km < ecells_mid {
                entity_pencil::<L>(pass, js, km, js >= rows.start, &mut scratch.ring);
            }
            if js < rows.start {
                continue;
            }
            let pencil = js * lay.nmid + km;
            let side = deferred.iter().flatten().find(|d| d.0 == js).map(|d| d.1);
            match side {
                Some(b) => {
                    let o = (b * lay.nmid + km) * blk;
                    // SAFETY: read only; nobody writes a deferred row during the pass.
                    let old = unsafe { pass.xp.get(pencil * blk..(pencil + 1) * blk) };
                    let dst = &mut scratch.side[o..o + blk];
                    node_pencil::<L>(
                        pass,
                        pencil,
                        Some(old),
                        dst,
                        &scratch.ring,
                        &mut scratch.trips,
                        &mut scratch.paths,
                    );
                }
                None => {
                    // SAFETY: a pencil of this part's own rows, not read by any other part (only
                    // deferred rows are), and every entity of this part around it is done.
                    let dst = unsafe { pass.xp.slice(pencil * blk..(pencil + 1) * blk) };
                    node_pencil::<L>(
                        pass,
                        pencil,
                        None,
                        dst,
                        &scratch.ring,
                        &mut scratch.trips,
                        &mut scratch.paths,
                    );
                }
            }
        }
    }
    L::fence();
}

/// Forces (and published positions) of the entity blocks of cell pencil `(js, km)`.
#[inline(always)]
fn entity_pencil<L: Lanes>(pass: &Pass<'_>, js: usize, km: usize, publish: bool, ring: &mut [f64]) {
    let lay = pass.lay;
    let base = js * lay.nmid + km;
    let cell_row = (js * lay.cells[lay.mid] + km) * lay.lp;
    let x = pass.x;
    // Every row read or written below, checked once: blocks start at i0 ≤ lp − LANES.
    let (n, st) = (lay.lp, lay.stride);
    let mut xr = [std::ptr::null::<f64>(); CORNERS * 3];
    let mut xpr = [std::ptr::null::<f64>(); CORNERS * 3];
    let mut fr = [std::ptr::null_mut::<f64>(); CORNERS * 3];
    for q in 0..CORNERS {
        let pq = base + lay.corner_pencil(q);
        let rb = ring_base(lay, pq);
        for a in 0..3 {
            let i = lay.row(pq, q, a) + (q & 1);
            xr[q * 3 + a] = row_ptr(x, i, n);
            xpr[q * 3 + a] = pass.xp.row_ptr(i, n);
            fr[q * 3 + a] = row_ptr_mut(ring, rb + (q * 3 + a) * st + ORIGIN + (q & 1), n);
        }
    }
    let w = <L::Force as Arith>::WIDTH;
    // One or two parts make a block (`parts` holds two).
    const {
        assert!(
            LANES.is_multiple_of(<L::Force as Arith>::WIDTH)
                && LANES / <L::Force as Arith>::WIDTH <= 2
        )
    };
    for i0 in (0..lay.cells[0]).step_by(LANES) {
        let mut parts = [[L::Force::default(); CORNERS * 3]; 2];
        for (h, p) in parts.iter_mut().enumerate().take(LANES / w) {
            let o = i0 + h * w;
            let mut dv = [L::Force::default(); CORNERS * 3];
            for r in 0..CORNERS * 3 {
                // SAFETY: o + w ≤ i0 + LANES ≤ lp, the checked length of every row. x[n−1] is
                // read only: a slot's x[n−1] is overwritten only after every entity of the part
                // around its node has read it (pass order), and never during the pass in the
                // rows that neighbouring parts share (deferred rows).
                unsafe {
                    p[r] = L::Force::load_ptr(xr[r].add(o));
                    dv[r] = p[r] - L::Force::load_ptr(xpr[r].add(o));
                }
            }
            let f = block_forces(p, &dv, &pass.material, pass.ground.as_ref());
            for r in 0..CORNERS * 3 {
                // SAFETY: see above; the ring is this part's own.
                unsafe { f[r].store_ptr(fr[r].add(o)) };
            }
        }
        if let (true, Some(out)) = (publish, pass.out.as_ref()) {
            let ids = &pass.cell_mass[cell_row + i0..cell_row + i0 + LANES];
            let mut dst = [std::ptr::null_mut::<Position>(); LANES];
            for l in 0..LANES {
                let m0 = ids[l];
                if m0 != NONE {
                    // SAFETY: the masses of this part's own entity rows (only the part that owns
                    // a row publishes it).
                    let d = unsafe { out.slice(m0 as usize..m0 as usize + CORNERS) };
                    dst[l] = d.as_mut_ptr().cast();
                }
            }
            // SAFETY: 8 positions each (the slices above), ours alone during the pass.
            unsafe { L::publish_block(&parts, &dst) };
        }
    }
}

/// Sensors, splits, union sums and integration of node pencil `pencil`. `dst` is the pencil's block
/// of `x[n+1]`; it holds `x[n−1]` on entry unless `old` (then `x[n−1]`) is given.
#[inline(always)]
fn node_pencil<L: Lanes>(
    pass: &Pass<'_>,
    pencil: usize,
    old: Option<&[f64]>,
    dst: &mut [f64],
    ring: &[f64],
    trips: &mut Vec<(u32, u16)>,
    paths: &mut [u64; 4],
) {
    let lay = pass.lay;
    let (ns, nm) = (pencil / lay.nmid, pencil % lay.nmid);
    // Duplets along slow / mid exist only between two entity rows (and x guards are at +∞).
    let along = [
        true,
        ns >= 1 && ns + 1 < lay.nslow,
        nm >= 1 && nm + 1 < lay.nmid,
    ];
    let mut axes = [(0usize, 0isize, 0usize, 0isize); 3];
    for a in 0..3 {
        axes[a] = if a == 0 {
            (pencil, -1, pencil, 1)
        } else if !along[a] {
            (pencil, 0, pencil, 0)
        } else if a == lay.slow {
            (pencil - lay.nmid, 0, pencil + lay.nmid, 0)
        } else {
            (pencil - 1, 0, pencil + 1, 0)
        };
    }
    let x = pass.x;
    let dt2 = L::splat(pass.dt2);
    let two = L::splat(2.0);
    let (n, st) = (lay.lp, lay.stride);
    // Every row read or written below, checked once: groups start at i0 ≤ lp − LANES.
    let mut sensors = [(
        0usize,
        std::ptr::null::<f32>(),
        std::ptr::null::<f64>(),
        std::ptr::null::<f64>(),
    ); DUP_SLOTS];
    let mut ns_count = 0;
    for (axis, &(pa, oa, pb, ob)) in axes.iter().enumerate() {
        if !along[axis] {
            continue;
        }
        let bit = 1usize << axis;
        for (k, &c) in FACE_PLUS[axis].iter().enumerate() {
            let ds = axis * 4 + k;
            let ia = (lay.row(pa, c ^ bit, 0) as isize + oa) as usize;
            let ib = (lay.row(pb, c, 0) as isize + ob) as usize;
            sensors[ns_count] = (
                ds,
                pass.thr[lay.thr_row(pencil, ds)..lay.thr_row(pencil, ds) + n].as_ptr(),
                row_ptr(x, ia, 2 * st + n),
                row_ptr(x, ib, 2 * st + n),
            );
            ns_count += 1;
        }
    }
    assert_eq!(dst.len(), pencil_block(lay));
    assert!(old.is_none_or(|o| o.len() == dst.len()));
    let dptr = dst.as_mut_ptr();
    let optr = old.map_or(dptr.cast_const(), |o| o.as_ptr());
    let xr = row_ptr(x, pencil * pencil_block(lay), pencil_block(lay));
    let fr = row_ptr(ring, ring_base(lay, pencil), pencil_block(lay));
    let [ncx, _, _] = lay.cells;
    for i0 in (0..=ncx).step_by(LANES) {
        let dn0 = pencil * lay.lp + i0;
        // 1. Sensors at x[n].
        let mut tripped = [0u16; LANES];
        let mut any = 0u32;
        for &(ds, tp, pa, pb) in &sensors[..ns_count] {
            // SAFETY: i0 + LANES ≤ lp and the rows were checked for lp (+ 2 strides).
            let (thr, d0, d1, d2) = unsafe {
                (
                    L::load_f32_ptr(tp.add(i0)),
                    L::load_ptr(pa.add(i0)) - L::load_ptr(pb.add(i0)),
                    L::load_ptr(pa.add(i0 + st)) - L::load_ptr(pb.add(i0 + st)),
                    L::load_ptr(pa.add(i0 + 2 * st)) - L::load_ptr(pb.add(i0 + 2 * st)),
                )
            };
            let l2 = d0 * d0 + d1 * d1 + d2 * d2;
            let m = l2.gt_mask(thr);
            if m != 0 {
                any |= m;
                for l in 0..LANES {
                    if m & (1 << l) != 0 {
                        tripped[l] |= 1 << ds;
                    }
                }
            }
        }
        // 2. Union codes, after this step's splits.
        let mut codes = [[0u8; CORNERS]; LANES];
        codes
            .as_flattened_mut()
            .copy_from_slice(&pass.codes[dn0 * CORNERS..(dn0 + LANES) * CORNERS]);
        if any != 0 {
            for l in 0..LANES {
                if tripped[l] != 0 {
                    let dn = dn0 + l;
                    codes[l] = split_codes(pass, dn, tripped[l]);
                    trips.push((dn as u32, tripped[l]));
                }
            }
        }
        // 3. Summed force per union → acceleration per slot. Every slot sums the forces of its
        // union's slots in descending corner order (= ascending mass id), adding exact zeros for
        // the others, so all the masses of a union get bit-identical accelerations.
        // Labels and 1 / union mass (0 for an empty slot) per slot.
        let (lab, inv) = L::decode(&codes, &pass.inv_count);
        // Written out, not zeroed then loaded: the compiler keeps the zeroing (a 1.5 KB memset
        // per group).
        macro_rules! ring_rows {
            ($($r:literal)*) => {
                // SAFETY: i0 + LANES ≤ lp within every row of the checked ring block.
                [$(unsafe { L::load_ptr(fr.add($r * st + ORIGIN + i0)) }),*]
            };
        }
        const { assert!(CORNERS * 3 == 24) };
        let f: Rows<L> = ring_rows!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23);
        // 4. x[n+1] = 2·x[n] − x[n−1] + a·Δt² for coordinate `a` of slot `q`, with `acc` the
        // union's acceleration; nothing for an empty slot (inv 0): exactly +0, whatever its ghost
        // forces.
        macro_rules! advance {
            ($q:expr, $a:expr, $acc:expr) => {{
                let (q, a): (usize, usize) = ($q, $a);
                let acc = L::select_pos(inv[q], $acc, L::default());
                let j = (q * 3 + a) * st + ORIGIN + i0;
                // SAFETY: i0 + LANES ≤ lp within every row of the checked pencil blocks; `dst` is
                // this part's own (or its side buffer), `old` is not written by anyone during the
                // pass.
                unsafe {
                    let two_x_minus_old = two * L::load_ptr(xr.add(j)) - L::load_ptr(optr.add(j));
                    acc.mul_add(dt2, two_x_minus_old).store_ptr(dptr.add(j));
                }
            }};
        }
        // Slot `q`'s acceleration from its union's summed force, and its x[n+1].
        macro_rules! integrate {
            ($q:expr, $sum:expr) => {{
                let (q, sum): (usize, [L; 3]) = ($q, $sum);
                for a in 0..3 {
                    advance!(q, a, sum[a] * inv[q] + L::splat(pass.gravity[a]));
                }
            }};
        }
        // The summed force of the slots labelled `$label` (a `Label`: the same in every lane, so
        // empty slots never match), in descending corner order from +0: what the general sum of
        // each of those slots is.
        macro_rules! label_sum {
            ($label:expr) => {{
                let label = $label;
                let mut sum = [L::default(); 3];
                for q2 in (0..CORNERS).rev() {
                    let m = L::same(lab[q2], label);
                    for a in 0..3 {
                        sum[a] = L::add_masked(sum[a], m, f[q2 * 3 + a]);
                    }
                }
                sum
            }};
        }
        // Three shapes of a group take shortcuts with the same bits as the general sums below:
        // every node holds at most one union (an intact region: labels 0 or EMPTY), only unions
        // of at most one mass (a shattered one), or at most two unions (a crack). Other groups
        // cost the general 8 × 24 masked adds; so no step costs more than that whatever has split.
        let mut or = if pass.shortcuts { 0 } else { u64::MAX };
        for c in &codes {
            or |= u64::from_le_bytes(*c);
        }
        const ONE_UNION: u64 = u64::from_le_bytes([7; CORNERS]);
        const ONE_MASS: u64 = u64::from_le_bytes([0xE0; CORNERS]);
        const TWO_UNIONS: u64 = u64::from_le_bytes([6; CORNERS]);
        const {
            assert!(
                EMPTY & 7 == 0
                    && code(0, 15) & 7 == 0
                    && code(7, 1) & 0xE0 == 0
                    && code(1, 15) & 6 == 0
                    && EMPTY & 6 == 0
            )
        };
        if or & ONE_UNION == 0 {
            paths[0] += 1;
            // One sum per coordinate over the present slots (label 0); an empty slot's own term
            // is dropped with it, by inv 0.
            let sum = label_sum!(L::label_splat(0));
            // And one acceleration: every present slot's inv is the union's (empty slots: 0).
            let mut inv_u = inv[0];
            for q in 1..CORNERS {
                inv_u = L::select_pos(inv[q], inv[q], inv_u);
            }
            let acc = [
                sum[0] * inv_u + L::splat(pass.gravity[0]),
                sum[1] * inv_u + L::splat(pass.gravity[1]),
                sum[2] * inv_u + L::splat(pass.gravity[2]),
            ];
            for q in 0..CORNERS {
                for a in 0..3 {
                    advance!(q, a, acc[a]);
                }
            }
        } else if or & ONE_MASS == 0 {
            paths[1] += 1;
            // Every union is its slot alone: `+0 + f` (the general sum adds only exact zeros
            // besides, which leave a sum that is never −0 unchanged).
            for q in 0..CORNERS {
                let z = L::default();
                // (Not `array::map`: it is not inlined into the SIMD builds.)
                integrate!(q, [z + f[q * 3], z + f[q * 3 + 1], z + f[q * 3 + 2]]);
            }
        } else if or & TWO_UNIONS == 0 {
            paths[2] += 1;
            // At most two unions per node (labels 0, 1: a crack through it): one sum per label
            // and coordinate, in descending order as each member's own sum, and each slot takes
            // its label's as `+0 + 1·S + 0·S'` (masked adds: the same bits, see `add_masked`).
            let (zero, one) = (L::label_splat(0), L::label_splat(1));
            let (s0, s1) = (label_sum!(zero), label_sum!(one));
            for q in 0..CORNERS {
                let (m0, m1) = (L::same(lab[q], zero), L::same(lab[q], one));
                let z = L::default();
                macro_rules! pick {
                    ($a:literal) => {
                        L::add_masked(L::add_masked(z, m0, s0[$a]), m1, s1[$a])
                    };
                }
                integrate!(q, [pick!(0), pick!(1), pick!(2)]);
            }
        } else {
            paths[3] += 1;
            // The 28 distinct pairs q < q2, computed once (the relation is symmetric; a slot is
            // always in its own union).
            let mut same = [L::same(lab[0], lab[0]); PAIRS];
            for q in 0..CORNERS {
                for q2 in q + 1..CORNERS {
                    same[pair_index(q, q2)] = L::same(lab[q], lab[q2]);
                }
            }
            // One slot (a constant, so that the pair indices are too) at a time.
            macro_rules! slots {
                ($($q:literal)*) => {$({
                    let mut sum = [L::default(); 3];
                    for q2 in (0..CORNERS).rev() {
                        for a in 0..3 {
                            sum[a] = if q2 == $q {
                                sum[a] + f[q2 * 3 + a]
                            } else {
                                L::add_masked(sum[a], same[pair_index($q, q2)], f[q2 * 3 + a])
                            };
                        }
                    }
                    integrate!($q, sum);
                })*};
            }
            const { assert!(CORNERS == 8) };
            slots!(0 1 2 3 4 5 6 7);
        }
        if pass.pencil_clamped[pencil] {
            // SAFETY: `dptr` is `dst`, a whole pencil block (checked), exclusively ours.
            let dst = unsafe { std::slice::from_raw_parts_mut(dptr, pencil_block(lay)) };
            clamp_group(pass, pencil, i0, &codes, dst);
        }
    }
}

/// Distinct slot pairs `q < q2` of a node.
const PAIRS: usize = CORNERS * (CORNERS - 1) / 2;

/// Index of the slot pair `{q, q2}` (`q ≠ q2`) among the [`PAIRS`].
#[inline(always)]
const fn pair_index(q: usize, q2: usize) -> usize {
    let (lo, hi) = if q < q2 { (q, q2) } else { (q2, q) };
    lo * (2 * CORNERS - lo - 1) / 2 + (hi - lo - 1)
}

/// Clamped nodes of a group: every mass at the clamp's position.
#[cold]
fn clamp_group(
    pass: &Pass<'_>,
    pencil: usize,
    i0: usize,
    codes: &[[u8; CORNERS]; LANES],
    dst: &mut [f64],
) {
    let lay = pass.lay;
    let (ns, nm) = (pencil / lay.nmid, pencil % lay.nmid);
    let base = pencil * pencil_block(lay);
    for l in 0..LANES {
        let c = pass.clamp[pencil * lay.lp + i0 + l];
        if c == NONE {
            continue;
        }
        let mut node = [0usize; 3];
        node[0] = i0 + l;
        node[lay.slow] = ns;
        node[lay.mid] = nm;
        let d = pass.clamp_disp[c as usize];
        for q in 0..CORNERS {
            if codes[l][q] & 15 == EMPTY {
                continue;
            }
            for a in 0..3 {
                let rest = pass.origin[a] + node[a] as f64 * pass.edge;
                dst[lay.row(pencil, q, a) + i0 + l - base] = rest + d[a];
            }
        }
    }
}

/// The union codes of dense node `dn` once the duplets of `tripped` (duplet slots) are cut.
#[cold]
fn split_codes(pass: &Pass<'_>, dn: usize, tripped: u16) -> [u8; CORNERS] {
    let s = pass.s;
    let n = pass.dense_struct[dn] as usize;
    let (s0, s1) = (s.node_start[n] as usize, s.node_start[n + 1] as usize);
    let (d0, d1) = (
        s.node_dup_start[n] as usize,
        s.node_dup_start[n + 1] as usize,
    );
    let mut cut = [NONE; DUP_SLOTS];
    for (ds, c) in cut.iter_mut().enumerate() {
        if tripped & (1 << ds) != 0 {
            *c = pass.dense_dup[dn * DUP_SLOTS + ds];
        }
    }
    let (labels, count) = node_components(s1 - s0, &s.dup_slots[d0..d1], |i| {
        pass.dup_active[d0 + i] && !cut.contains(&((d0 + i) as u32))
    });
    node_codes(s, n, &labels, count)
}

/// The codes of structure node `n`'s corner slots from its slots' union labels.
pub(crate) fn node_codes(s: &Structure, n: usize, labels: &[u8; 8], count: usize) -> [u8; CORNERS] {
    let (s0, s1) = (s.node_start[n] as usize, s.node_start[n + 1] as usize);
    let mut members = [0u8; 8];
    for &l in &labels[..s1 - s0] {
        members[usize::from(l)] += 1;
    }
    debug_assert!(count <= 8);
    let mut codes = [EMPTY; CORNERS];
    for (i, si) in (s0..s1).enumerate() {
        let q = s.slot_mass[si] as usize % CORNERS;
        codes[q] = code(labels[i], members[usize::from(labels[i])]);
    }
    codes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_index_numbers_the_slot_pairs_from_0_to_27() {
        let mut seen = [false; PAIRS];
        for q in 0..CORNERS {
            for q2 in 0..CORNERS {
                if q == q2 {
                    continue;
                }
                let i = pair_index(q, q2);
                assert_eq!(i, pair_index(q2, q), "symmetric");
                if q < q2 {
                    assert!(!seen[i], "pair ({q}, {q2}) shares index {i}");
                    seen[i] = true;
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
    }
}
