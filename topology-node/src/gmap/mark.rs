//! Marks: bit sets over the darts, reserved and freed (CGAL's `reserve_mark`, `free_mark`).

use super::dart::DartId;
use super::error::GMapError;
use super::map::{GMap3, MAX_MARKS, Mark};

impl GMap3 {
    /// Reserves a mark; every dart starts unmarked. Give it back with [`GMap3::free_mark`].
    pub fn reserve_mark(&mut self) -> Result<Mark, GMapError> {
        let slot = (0..MAX_MARKS)
            .find(|&m| self.reserved & (1 << m) == 0)
            .ok_or(GMapError::NoFreeMark)?;
        self.reserved |= 1 << slot;
        let words = self.dart_count().div_ceil(64);
        while self.marks.len() <= slot {
            self.marks.push(Vec::new());
        }
        if self.marks[slot].len() != words {
            self.marks[slot] = vec![0; words];
        }
        Ok(Mark(slot as u8))
    }

    /// Frees a mark, unmarking every dart. Its bit set is kept for the next reservation.
    pub fn free_mark(&mut self, mark: Mark) {
        self.marks[mark.0 as usize].fill(0);
        self.reserved &= !(1 << mark.0);
    }

    /// Marks `d`.
    #[inline]
    pub fn mark(&mut self, d: DartId, mark: Mark) {
        self.marks[mark.0 as usize][d.index() / 64] |= 1 << (d.index() % 64);
    }

    /// Unmarks `d`.
    #[inline]
    pub fn unmark(&mut self, d: DartId, mark: Mark) {
        self.marks[mark.0 as usize][d.index() / 64] &= !(1 << (d.index() % 64));
    }

    /// Whether `d` is marked.
    #[inline]
    pub fn is_marked(&self, d: DartId, mark: Mark) -> bool {
        self.marks[mark.0 as usize][d.index() / 64] & (1 << (d.index() % 64)) != 0
    }
}
