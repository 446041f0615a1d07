//! [`NodeError`]: why the geometry node stopped with an error.

use crate::check::SurfaceFault;
use crate::output::OutputError;
use crate::views::{EntityTableError, FrameError};
use crate::ws::LiveViewError;
use common::ids::FragmentId;
use common::run::RunError;
use common::stream::StreamError;
use common::stream::UpstreamGone;
use std::path::PathBuf;

/// Why the node stopped with an error. Messages say what was expected.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The run's iceoryx2 node could not be created.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The model message is not usable.
    #[error(transparent)]
    Model(#[from] EntityTableError),
    /// A frame could not be built.
    #[error("step {step}: {source}")]
    Frame {
        /// The step.
        step: u64,
        /// The cause.
        #[source]
        source: FrameError,
    },
    /// A fragment's surface broke what the geometry view promises (`--check`).
    #[error("step {step}: fragment {fragment}: {fault}")]
    Surface {
        /// The step.
        step: u64,
        /// The fragment.
        fragment: FragmentId,
        /// What is wrong.
        fault: SurfaceFault,
    },
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// `--every` is not a multiple of the model's frame period.
    #[error(
        "--every {every}: expected a positive multiple of the model's frame period ({steps_per_frame} steps)"
    )]
    Every {
        /// The value given.
        every: u64,
        /// The model's frame period.
        steps_per_frame: u32,
    },
    /// A sample's header disagrees with its payload or with the model.
    #[error("{stream} sample of step {step}: {what}")]
    BadSample {
        /// The stream.
        stream: &'static str,
        /// The step (or split count for topology).
        step: u64,
        /// What is wrong.
        what: String,
    },
    /// An upstream stream lost its writer while the node waited on it.
    #[error(transparent)]
    UpstreamGone(#[from] UpstreamGone),
    /// The live view could not start.
    #[error(transparent)]
    LiveView(#[from] LiveViewError),
    /// The summary file could not be written.
    #[error("cannot write summary {path}: {source}")]
    Summary {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}
