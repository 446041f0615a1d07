//! The files a run writes into its output folder, and the figures of its summary.
//!
//! Per rendered frame of step `s`: `frame_<s:06>.glb`, `.ply`, `.obj` (+ `.mtl`) when asked, a PNG
//! every N rendered frames, and the frame's scene in the scene MCAP. The last frame always gets
//! a PNG, so a run leaves at least one picture. Every file is written to a temporary sibling and
//! renamed (the MCAP file when it is finalized), so nothing half-written looks valid.
//!
//! The files (`files`: meshes, pictures, the animation) and the scene (`scene`: its encoding,
//! the MCAP's compression, the live view) are two halves that share nothing but the frame's mesh:
//! [`Outputs`] writes both in the calling thread, [`OutputThread`] each on a thread of its own.

mod files;
mod options;
mod outputs;
mod scene;
mod thread;
mod worker;

pub use options::{OutputError, OutputFigures, OutputOptions};
pub use outputs::Outputs;
pub use thread::{OUTPUT_QUEUE, OutputThread};
