//! [`Shared`]: a slice that the parts of one pass write in disjoint pieces, and read where
//! nobody writes during the pass.

use crate::kernel::isa::Isa;
use crate::lanes::{F8, LANES};
use std::ops::Range;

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

    /// Element `at`.
    ///
    /// # Safety
    /// Nobody writes it during the pass, or only this part did, before.
    #[inline(always)]
    pub(crate) unsafe fn get(&self, at: usize) -> T
    where
        T: Copy,
    {
        assert!(at < self.len);
        // SAFETY: in bounds (checked); not written meanwhile (the caller's contract).
        unsafe { self.ptr.add(at).read() }
    }

    /// Copies the elements from `start` into `dst`.
    ///
    /// # Safety
    /// Nobody writes them during the pass.
    #[inline(always)]
    pub(crate) unsafe fn read_into(&self, start: usize, dst: &mut [T])
    where
        T: Copy,
    {
        assert!(start <= self.len && dst.len() <= self.len - start);
        // SAFETY: in bounds (checked); `dst` is another allocation (a `&mut` of the caller's);
        // not written meanwhile (the caller's contract).
        unsafe { std::ptr::copy_nonoverlapping(self.ptr.add(start), dst.as_mut_ptr(), dst.len()) }
    }

    /// Writes element `at`.
    ///
    /// # Safety
    /// No other part reads or writes it during the pass.
    #[inline(always)]
    pub(crate) unsafe fn set(&self, at: usize, value: T) {
        assert!(at < self.len);
        // SAFETY: in bounds (checked); exclusive per the caller's contract.
        unsafe { self.ptr.add(at).write(value) }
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

/// Reads of a `Shared<f32>` (the state, updated in place by the pass): raw reads, so that no
/// reference covers the elements that other parts write meanwhile.
///
/// # Safety (of every method)
/// No part writes the elements read while the pass runs, or they were written by this part
/// before and are read by it alone (see the kernel docs: a part reads node slabs `a − 1..=b` at
/// step n, writes its interior slabs in place after their last read, and its edge slabs aside).
impl Shared<f32> {
    /// The rows `base`, `base + stride` and `base + 2·stride`, 8 lanes each, with one bounds
    /// check.
    #[inline(always)]
    pub(crate) unsafe fn load3(&self, base: usize, stride: usize) -> [F8; 3] {
        assert!(base <= self.len && 2 * stride + LANES <= self.len - base);
        // SAFETY: the three rows are in bounds (checked above); not written meanwhile.
        unsafe { F8::read3(self.ptr.add(base), stride) }
    }

    /// The rows `base`, `base + stride` and `base + 2·stride`, lane `l` from plane
    /// `planes[l] & 7` (`plane_len` elements apart) where bit `l` of `mask` is set, else +0: one
    /// gather per row, and one bounds check for every plane a lane can name.
    #[inline(always)]
    pub(crate) unsafe fn gather3_planes(
        &self,
        isa: impl Isa,
        base: usize,
        stride: usize,
        plane_len: usize,
        planes: &[u8; LANES],
        mask: u8,
    ) -> [F8; 3] {
        assert!(base <= self.len && 7 * plane_len + 2 * stride + LANES <= self.len - base);
        assert!(7 * plane_len + LANES <= i32::MAX as usize);
        let mut idx = [0i32; LANES];
        for l in 0..LANES {
            idx[l] = (i32::from(planes[l]) & 7) * plane_len as i32 + l as i32;
        }
        // SAFETY: every lane's element is below `base + 7·plane_len + 2·stride + LANES` (checked
        // above); not written meanwhile.
        unsafe {
            let p = self.ptr.add(base);
            [
                isa.gather8(p, &idx, mask),
                isa.gather8(p.add(stride), &idx, mask),
                isa.gather8(p.add(2 * stride), &idx, mask),
            ]
        }
    }

    /// [`Shared::load3`] at each of 8 bases into `o` (base `c`'s rows are elements `3c..3c + 3`),
    /// with one bounds check for the 24 rows.
    #[inline(always)]
    pub(crate) unsafe fn load3x8(&self, o: &mut [F8; 24], base: &[usize; 8], stride: usize) {
        let mut top = 0;
        for &b in base {
            top = top.max(b);
        }
        assert!(top <= self.len && 2 * stride + LANES <= self.len - top);
        for (c, &b) in base.iter().enumerate() {
            for a in 0..3 {
                // SAFETY: every row is in bounds (each base is at most `top`, checked above);
                // not written meanwhile.
                o[c * 3 + a] =
                    unsafe { self.ptr.add(b + a * stride).cast::<F8>().read_unaligned() };
            }
        }
    }

    /// Hints the cache to load `len` elements from `start` (no effect beyond the slice).
    #[inline(always)]
    pub(crate) fn prefetch(&self, start: usize, len: usize) {
        hint_read(self.ptr, self.len, start, len);
    }
}

/// Hints the cache to load elements `start..start + len` of the `size` elements at `ptr`, a line
/// at a time (no effect where unsupported, or beyond them).
#[inline(always)]
pub(crate) fn hint_read(ptr: *const f32, size: usize, start: usize, len: usize) {
    #[cfg(target_arch = "x86_64")]
    if start <= size && len <= size - start {
        for off in (0..len).step_by(16) {
            // SAFETY: a prefetch is only a hint, of an address inside the elements; SSE is part
            // of x86_64.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    ptr.add(start + off).cast::<i8>(),
                )
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (ptr, size, start, len);
}

/// Hints the cache to load bytes `start..start + len` of `s`, a line at a time (no effect where
/// unsupported, or beyond `s`): every line from the first byte's to the last's. (Not the shape of
/// [`hint_read`], which steps a line's worth of elements from `start` and may leave a last partial
/// line out; giving the state's hints this shape too took 1.03 of the time intact, 1.01–1.03
/// realistic, 0.99–1.06 mixed, measured in one process.)
#[inline(always)]
pub(crate) fn hint_bytes(s: &[u8], start: usize, len: usize) {
    #[cfg(target_arch = "x86_64")]
    if start <= s.len() && len <= s.len() - start && len > 0 {
        let first = (s.as_ptr() as usize + start) & !63;
        let last = s.as_ptr() as usize + start + len - 1;
        for line in (first..=last).step_by(64) {
            // SAFETY: a prefetch is only a hint; SSE is part of x86_64.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    line as *const i8,
                )
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, start, len);
}
