//! The scene of a run: the scene MCAP, written to a temporary sibling and renamed when finished,
//! and the live view.

use super::options::{OutputError, OutputOptions, io_err};
use crate::mesh::Mesh;
use crate::scene::{FrameInfo, Pace, SceneEncoder, SceneRecorder, frame_message, sim_time_ns};
use crate::views::View;
use crate::ws::LiveView;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The scene MCAP being written: to `tmp`, renamed to `path` when finished.
struct SceneFile {
    recorder: SceneRecorder<BufWriter<File>>,
    tmp: PathBuf,
    path: PathBuf,
}

/// The scene of a run: every frame's scene messages into the MCAP and the live view.
pub(super) struct SceneOutputs {
    scene_file: Option<SceneFile>,
    encoder: SceneEncoder,
    live: Option<Arc<LiveView>>,
    view: View,
}

impl std::fmt::Debug for SceneOutputs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneOutputs")
            .field("mcap", &self.scene_file.as_ref().map(|r| &r.path))
            .finish_non_exhaustive()
    }
}

impl SceneOutputs {
    /// Opens the scene MCAP, if asked (its folder is created).
    pub(super) fn open(
        options: &OutputOptions,
        generator: &str,
        live: Option<Arc<LiveView>>,
    ) -> Result<Self, OutputError> {
        let scene_file = match &options.mcap {
            None => None,
            Some(p) => {
                let path = if p.is_absolute() {
                    p.clone()
                } else {
                    options.dir.join(p)
                };
                let parent = path
                    .parent()
                    .filter(|d| !d.as_os_str().is_empty())
                    .unwrap_or(Path::new("."))
                    .to_owned();
                std::fs::create_dir_all(&parent).map_err(io_err(&parent))?;
                let name = path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "recording.mcap".to_owned());
                let tmp = parent.join(format!(".{name}.{}.tmp", std::process::id()));
                let file = File::create(&tmp).map_err(io_err(&tmp))?;
                let recorder =
                    SceneRecorder::new(BufWriter::new(file), generator, options.mcap_compression)
                        .map_err(|source| OutputError::SceneMcap {
                        path: path.clone(),
                        source,
                    })?;
                Some(SceneFile {
                    recorder,
                    tmp,
                    path,
                })
            }
        };
        Ok(Self {
            scene_file,
            encoder: SceneEncoder::default(),
            live,
            view: options.view,
        })
    }

    /// The frame's scene messages, encoded once, into the scene MCAP and the live view.
    pub(super) fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        pace: Option<&Pace>,
        digest: &str,
    ) -> Result<(), OutputError> {
        if self.scene_file.is_none() && self.live.is_none() {
            return Ok(());
        }
        let path = self
            .scene_file
            .as_ref()
            .map_or_else(|| PathBuf::from("(live view)"), |r| r.path.clone());
        let failed = |source| OutputError::SceneMcap {
            path: path.clone(),
            source,
        };
        let view = self.view.name();
        let time_ns = sim_time_ns(info.sim_time);
        let frame = frame_message(mesh, info, view, digest, None).map_err(failed)?;
        let scene = self.encoder.encode(mesh, time_ns).map_err(failed)?;
        if let Some(r) = &mut self.scene_file {
            r.recorder.write(time_ns, scene, &frame).map_err(failed)?;
        }
        if let Some(live) = &self.live {
            let paced = match pace {
                Some(p) => frame_message(mesh, info, view, digest, Some(p)).map_err(failed)?,
                None => frame,
            };
            live.publish(time_ns, scene, &paced);
        }
        Ok(())
    }

    /// The MCAP's summary and indexes (with `complete` in its `fracture-scene` metadata), then
    /// the rename that makes it visible: its size and path, if there is one.
    pub(super) fn finish(mut self, complete: bool) -> Result<(u64, Option<PathBuf>), OutputError> {
        let Some(r) = self.scene_file.take() else {
            return Ok((0, None));
        };
        let scene_err = |source| OutputError::SceneMcap {
            path: r.path.clone(),
            source,
        };
        let writer = r.recorder.finish(complete).map_err(scene_err)?;
        let file = writer.into_inner().map_err(|e| OutputError::Io {
            path: r.tmp.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(io_err(&r.tmp))?;
        drop(file);
        std::fs::rename(&r.tmp, &r.path).map_err(io_err(&r.path))?;
        let bytes = std::fs::metadata(&r.path).map_err(io_err(&r.path))?.len();
        Ok((bytes, Some(r.path)))
    }
}

impl Drop for SceneOutputs {
    fn drop(&mut self) {
        // An unfinished scene MCAP (an error path) must not be mistaken for a valid file.
        if let Some(r) = self.scene_file.take() {
            drop(r.recorder);
            let _ = std::fs::remove_file(&r.tmp);
        }
    }
}
