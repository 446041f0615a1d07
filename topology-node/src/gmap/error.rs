//! Why a map operation (sew, unsew, reserve a mark) is refused.

use super::map::MAX_MARKS;

/// Errors of map operations. Messages name the darts involved.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GMapError {
    /// A dart index beyond the map.
    #[error("dart {dart} does not exist (the map has {darts} darts)")]
    NoSuchDart {
        /// The dart.
        dart: u32,
        /// Number of darts.
        darts: usize,
    },
    /// `sew::<i>(a, b)` on darts whose orbits cannot be sewn.
    #[error("darts {first} and {second} are not {dimension}-sewable")]
    NotSewable {
        /// The dimension.
        dimension: usize,
        /// First dart.
        first: u32,
        /// Second dart.
        second: u32,
    },
    /// `unsew::<i>(d)` on an i-free dart.
    #[error("dart {dart} is {dimension}-free: nothing to unsew")]
    AlreadyFree {
        /// The dimension.
        dimension: usize,
        /// The dart.
        dart: u32,
    },
    /// Every mark is reserved.
    #[error("all {MAX_MARKS} marks are reserved")]
    NoFreeMark,
}
