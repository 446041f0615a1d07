//! [`Shared`]: a slice that the parts of one pass write in disjoint pieces.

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
