//! A 3-dimensional generalized map with a fixed number of darts (CGAL's `Generalized_map<3>`
//! vocabulary).
//!
//! Darts are indices; α0..α3 live in four flat `u32` arrays, one per involution (16 bytes a dart, no
//! per-dart heap; one array per αi so that a 3-unsew touches only α3's cache lines). A dart `d` is
//! *i-free* when `αi(d) = d`. Marks are bit sets allocated when first reserved.
//!
//! Split by operation, each an `impl GMap3` block on the type of [`map`]:
//!
//! - [`dart`] — [`DartId`];
//! - [`map`] — the [`GMap3`] type, its accessors and single-dart links, [`Mark`];
//! - [`sew`] — `is_sewable`, `sew::<I>`, `unsew::<I>`;
//! - [`orbit`] — [`Orbit`], orbits by name, orbits counted;
//! - [`mark`] — reserving, freeing and setting marks;
//! - [`valid`] — the G-map conditions and [`ValidityError`];
//! - [`error`] — [`GMapError`];
//! - `walk` — the orbit walk sew and unsew share (a leaf below them).

pub mod dart;
pub mod error;
pub mod map;
pub mod mark;
pub mod orbit;
pub mod sew;
pub mod valid;
mod walk;

#[cfg(test)]
mod tests;

pub use dart::DartId;
pub use error::GMapError;
pub use map::{GMap3, MAX_MARKS, Mark};
pub use orbit::Orbit;
pub use valid::ValidityError;
