//! [`Temporary`]: a file written under a temporary name beside its final path, so that a
//! recording that failed or was killed never looks valid.

use super::error::RecordingError;
use std::path::{Path, PathBuf};

/// A file being written beside its final path under a temporary name, `.{name}.{pid}.{what}`,
/// and removed when dropped unless [`Temporary::place`] renamed it into place.
#[derive(Debug)]
pub(super) struct Temporary {
    path: PathBuf,
    placed: bool,
}

impl Temporary {
    /// The temporary name for `path` (its folder created if need be).
    pub(super) fn beside(path: &Path, what: &str) -> Result<Self, RecordingError> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|e| {
            RecordingError::new(path, format!("cannot create {}: {e}", dir.display()))
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run.mcap".to_owned());
        Ok(Self {
            path: dir.join(format!(".{name}.{}.{what}", std::process::id())),
            placed: false,
        })
    }

    /// The temporary file's path.
    pub(super) fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the (finished) file to `to`.
    pub(super) fn place(&mut self, to: &Path) -> Result<(), RecordingError> {
        std::fs::rename(&self.path, to).map_err(|e| {
            RecordingError::new(
                to,
                format!("cannot rename {} into place: {e}", self.path.display()),
            )
        })?;
        self.placed = true;
        Ok(())
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        if !self.placed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}
