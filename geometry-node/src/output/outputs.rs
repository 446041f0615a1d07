//! [`Outputs`]: a run's files and its scene, written in the calling thread.

use super::files::FileOutputs;
use super::options::{OutputError, OutputFigures, OutputOptions, io_err};
use super::scene::SceneOutputs;
use crate::mesh::Mesh;
use crate::scene::{FrameInfo, Pace};
use crate::ws::LiveView;
use std::sync::Arc;

/// The open outputs of a run: its files (meshes, pictures, the animation) and its scene (the
/// MCAP and the live view), which [`OutputThread`](super::OutputThread) writes on two threads (and
/// the scene MCAP's compression and writes on a third).
#[derive(Debug)]
pub struct Outputs {
    pub(super) files: FileOutputs,
    pub(super) scene: SceneOutputs,
}

impl Outputs {
    /// Creates the folder and opens the scene MCAP. `generator` names the writer in every file
    /// (pin it: it is part of the bytes). Frames also go to the `live` view, if any.
    pub fn open(
        options: OutputOptions,
        generator: &str,
        live: Option<Arc<LiveView>>,
    ) -> Result<Self, OutputError> {
        std::fs::create_dir_all(&options.dir).map_err(io_err(&options.dir))?;
        let scene = SceneOutputs::open(&options, generator, live)?;
        Ok(Self {
            files: FileOutputs::open(options, generator),
            scene,
        })
    }

    /// Writes the outputs of one rendered frame, and sends it to the live view with `pace`.
    pub fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        pace: Option<&Pace>,
        digest: &str,
    ) -> Result<(), OutputError> {
        self.files.frame(mesh, info, digest)?;
        self.scene.frame(mesh, info, pace, digest)
    }

    /// Finishes the run's outputs: the last frame's picture (`last` is its mesh) if it has none
    /// yet, and the MCAP summary and indexes (with `complete`, whether the run reached its end, in
    /// its `fracture-scene` metadata), then the rename that makes it visible.
    pub fn finish(self, last: Option<&Mesh>, complete: bool) -> Result<OutputFigures, OutputError> {
        let mut figures = self.files.finish(last)?;
        (figures.mcap_bytes, figures.mcap_path) = self.scene.finish(complete)?;
        Ok(figures)
    }
}
