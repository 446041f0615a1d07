//! [`RecordError`]: why recording failed.

use crate::recording::RecordingError;
use common::run::RunError;
use common::stream::StreamError;
use std::time::Duration;

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The run's iceoryx2 node could not be created.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The file could not be written.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// An input file (scenario, launch file) cannot be read.
    // The cause is the source: `launch: error:` prints the chain, once.
    #[error("cannot read {path}")]
    Input {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Split events are missing: the recording would not be lossless.
    #[error(
        "split events {expected}..{found} never reached the recorder (it joined too late?): the recording would not be lossless"
    )]
    Gap {
        /// The next sequence the recorder expected.
        expected: u64,
        /// The sequence it got.
        found: u64,
    },
    /// An evolution sample counts events that did not arrive in time.
    #[error(
        "evolution step {step} counts {needed} split events, only {received} arrived within {timeout:?}"
    )]
    MissingSplits {
        /// The step.
        step: u64,
        /// Events it counts.
        needed: u64,
        /// Events received.
        received: u64,
        /// The bound.
        timeout: Duration,
    },
    /// A sample disagrees with the model.
    #[error("{stream} sample: {what}")]
    BadSample {
        /// The stream.
        stream: &'static str,
        /// What is wrong.
        what: String,
    },
}
