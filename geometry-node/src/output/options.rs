//! What a run's outputs are ([`OutputOptions`]), what can go wrong writing them
//! ([`OutputError`]), and what they come to ([`OutputFigures`]).

use crate::animation::{AnimationError, AnimationFigures, AnimationOptions};
use crate::export::ExportError;
use crate::render::RenderOptions;
use crate::scene::{SceneCompression, SceneError};
use crate::views::View;
use std::path::{Path, PathBuf};

/// What to write, and where.
#[derive(Debug, Clone)]
pub struct OutputOptions {
    /// Output folder (created if missing).
    pub dir: PathBuf,
    /// Write `frame_<step>.glb`.
    pub glb: bool,
    /// Write `frame_<step>.ply`.
    pub ply: bool,
    /// Write `frame_<step>.obj` and `.mtl`.
    pub obj: bool,
    /// A PNG every this many rendered frames (the first rendered frame has one; 0 = only the last).
    pub png_every: u32,
    /// The scene MCAP's path, if any (relative paths are under `dir`).
    pub mcap: Option<PathBuf>,
    /// How the scene MCAP's chunks are compressed.
    pub mcap_compression: SceneCompression,
    /// The view, recorded in the MCAP frame statistics.
    pub view: View,
    /// Picture size.
    pub render: RenderOptions,
    /// The run as one animated picture, if asked.
    pub animation: Option<AnimationOptions>,
}

/// An output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A mesh exporter failed.
    #[error("cannot export {path}: {source}")]
    Export {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: ExportError,
    },
    /// The scene MCAP failed (the message's words are unchanged).
    #[error("mcap recording {path}: {source}")]
    SceneMcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: SceneError,
    },
    /// PNG encoding failed.
    #[error("cannot encode {path}: {reason}")]
    Png {
        /// The file.
        path: PathBuf,
        /// The cause.
        reason: String,
    },
    /// The animation could not be written.
    #[error(transparent)]
    Animation(#[from] AnimationError),
    /// The output thread could not start, or stopped without a word (a panic).
    #[error("the output thread {0}")]
    Thread(String),
}

/// Figures of a finished run's outputs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OutputFigures {
    /// Frames rendered.
    pub frames: u64,
    /// PNG pictures written.
    pub pictures: u64,
    /// Size of the finalized MCAP file, bytes (0 without one).
    pub mcap_bytes: u64,
    /// Path of the MCAP file, if any.
    pub mcap_path: Option<PathBuf>,
    /// Path of the last picture, if any.
    pub last_picture: Option<PathBuf>,
    /// The animation written, if any.
    pub animation: Option<AnimationFigures>,
}

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_owned(),
        source,
    }
}
