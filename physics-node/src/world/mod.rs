//! The simulation state and the step: [`World`] (its data in `state`), built from parameters
//! (`build`, with [`BuildError`] and the [`stability`] bound), advanced (`step`: the kernel's pass,
//! then the splits of `split`), and read (`read`).

mod build;
mod read;
mod split;
mod stability;
mod state;
mod step;

pub use build::BuildError;
pub use stability::{StabilityReport, stability};
pub use state::{PARTS_PER_THREAD, PhysicsCounters, World};
