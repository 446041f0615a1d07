//! The [`GMap3`] type: α0..α3 as four flat arrays, its mark storage, and the accessors and links
//! on single darts. The operations on orbits live beside: [`super::sew`], [`super::orbit`],
//! [`super::mark`], [`super::valid`].

use super::dart::DartId;
use std::fmt;

/// A reserved mark (see [`GMap3::reserve_mark`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mark(pub(super) u8);

/// Most marks reserved at once.
pub const MAX_MARKS: usize = 8;

/// A 3-G-map with a fixed number of darts.
#[derive(Clone)]
pub struct GMap3 {
    /// `alpha[i][d]` = αi(d).
    pub(super) alpha: [Vec<u32>; 4],
    /// Bit `m`: mark `m` is reserved.
    pub(super) reserved: u8,
    /// Per mark, its bit set over the darts (allocated when first reserved).
    pub(super) marks: Vec<Vec<u64>>,
}

impl fmt::Debug for GMap3 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GMap3")
            .field("darts", &self.dart_count())
            .field("reserved_marks", &self.reserved.count_ones())
            .finish()
    }
}

impl GMap3 {
    /// A map of `darts` darts, all free in every dimension.
    pub fn new(darts: usize) -> Self {
        let identity = || (0..darts as u32).collect::<Vec<u32>>();
        Self::from_arrays([identity(), identity(), identity(), identity()])
    }

    /// A map from its raw involution arrays (`alpha[i][d]` = αi(d), all of one length). Check it
    /// with [`GMap3::is_valid`].
    pub fn from_arrays(alpha: [Vec<u32>; 4]) -> Self {
        let n = alpha[0].len();
        let alpha = alpha.map(|mut a| {
            // Arrays of unequal lengths would index out of range: make them all free instead.
            a.resize(n, 0);
            a
        });
        Self {
            alpha,
            reserved: 0,
            marks: Vec::new(),
        }
    }

    /// Number of darts.
    #[inline]
    pub fn dart_count(&self) -> usize {
        self.alpha[0].len()
    }

    /// Every dart, ascending.
    pub fn darts(&self) -> impl Iterator<Item = DartId> + use<> {
        (0..self.dart_count() as u32).map(DartId)
    }

    /// Bytes of memory the map holds (involutions and allocated marks).
    pub fn memory_bytes(&self) -> usize {
        self.alpha.iter().map(|a| a.capacity() * 4).sum::<usize>()
            + self.marks.iter().map(|m| m.capacity() * 8).sum::<usize>()
    }

    /// αI(d).
    #[inline]
    pub fn alpha<const I: usize>(&self, d: DartId) -> DartId {
        DartId(self.alpha[I][d.index()])
    }

    /// αi(d) for a run-time `i`.
    #[inline]
    pub fn alpha_dyn(&self, i: usize, d: DartId) -> DartId {
        DartId(self.alpha[i][d.index()])
    }

    /// The raw array of αi (`alpha_array(i)[d]` = αi(d)).
    #[inline]
    pub fn alpha_array(&self, i: usize) -> &[u32] {
        &self.alpha[i]
    }

    /// Mutable αi, for the topology's whole-face fast paths (which keep the map valid).
    #[inline]
    pub(crate) fn alpha_array_mut(&mut self, i: usize) -> &mut [u32] {
        &mut self.alpha[i]
    }

    /// Whether `d` is I-free.
    #[inline]
    pub fn is_free<const I: usize>(&self, d: DartId) -> bool {
        self.alpha[I][d.index()] == d.0
    }

    /// Links `a` and `b` by αI only (no orbit): CGAL's `link_alpha`. The caller keeps the map valid.
    #[inline]
    pub fn link_alpha<const I: usize>(&mut self, a: DartId, b: DartId) {
        self.alpha[I][a.index()] = b.0;
        self.alpha[I][b.index()] = a.0;
    }

    /// Makes `d` and its αI image I-free: CGAL's `unlink_alpha`.
    #[inline]
    pub fn unlink_alpha<const I: usize>(&mut self, d: DartId) {
        let e = self.alpha[I][d.index()];
        self.alpha[I][e as usize] = e;
        self.alpha[I][d.index()] = d.0;
    }
}
