//! [`RecordingError`]: why a recording cannot be written or used.

use std::path::Path;

/// Why a recording cannot be written or used. The message names the file.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {problem}")]
pub struct RecordingError {
    /// The file.
    pub path: String,
    /// What is wrong, and what was expected.
    pub problem: String,
}

impl RecordingError {
    pub(crate) fn new(path: &Path, problem: impl Into<String>) -> Self {
        Self {
            path: path.display().to_string(),
            problem: problem.into(),
        }
    }
}
