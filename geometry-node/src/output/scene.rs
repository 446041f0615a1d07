//! The scene of a run: the scene MCAP, written to a temporary sibling and renamed when finished,
//! and the live view.

use super::options::{OutputError, OutputOptions, io_err};
use super::worker::Worker;
use crate::mesh::Mesh;
use crate::scene::{FrameInfo, Pace, SceneEncoder, SceneRecorder, frame_message, sim_time_ns};
use crate::views::View;
use crate::ws::LiveView;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The scene MCAP being written: to `tmp`, renamed to `path` when finished. Dropped unfinished
/// (an error, or a run abandoned), it removes `tmp`: a partial MCAP must not look like a file.
struct SceneFile {
    recorder: Option<SceneRecorder<BufWriter<File>>>,
    tmp: PathBuf,
    path: PathBuf,
}

impl SceneFile {
    fn error(&self, source: crate::scene::SceneError) -> OutputError {
        OutputError::SceneMcap {
            path: self.path.clone(),
            source,
        }
    }

    fn write(&mut self, time_ns: u64, scene: &[u8], frame: &[u8]) -> Result<(), OutputError> {
        match self.recorder.as_mut() {
            Some(r) => r.write(time_ns, scene, frame).map_err(|e| self.error(e)),
            None => Err(OutputError::Thread("geometry-mcap already finished".into())),
        }
    }

    /// The MCAP's summary and indexes (with `complete` in its `fracture-scene` metadata), then
    /// the rename that makes it visible: its size and path.
    fn finish(mut self, complete: bool) -> Result<(u64, PathBuf), OutputError> {
        let Some(recorder) = self.recorder.take() else {
            return Err(OutputError::Thread("geometry-mcap already finished".into()));
        };
        let done = (|| {
            let writer = recorder.finish(complete).map_err(|e| self.error(e))?;
            let file = writer.into_inner().map_err(|e| OutputError::Io {
                path: self.tmp.clone(),
                source: e.into_error(),
            })?;
            file.sync_all().map_err(io_err(&self.tmp))?;
            drop(file);
            std::fs::rename(&self.tmp, &self.path).map_err(io_err(&self.path))?;
            let bytes = std::fs::metadata(&self.path)
                .map_err(io_err(&self.path))?
                .len();
            Ok((bytes, self.path.clone()))
        })();
        if done.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        done
    }
}

impl Drop for SceneFile {
    fn drop(&mut self) {
        if self.recorder.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// What the MCAP's thread is given: a frame's two messages, or the end.
enum McapJob {
    Frame {
        time_ns: u64,
        scene: Vec<u8>,
        frame: Vec<u8>,
    },
    Finish(bool),
}

/// The scene MCAP's writes on a thread of their own (`geometry-mcap`): the scene thread encodes
/// the next frame while this one compresses and writes the last. The chunks' LZ4 and its frame
/// checksum are about 70 % of the scene's work (callgrind, crack-a replayed at every frame of the
/// geometry view: 4.9 G of 6.8 G instructions), and the replayed pipeline waits for the scene.
/// Frames are written in the order they came, so the bytes are those of one thread. Scene
/// buffers come back for reuse (at most `MCAP_QUEUE + 2` are ever in use).
struct McapThread {
    worker: Worker<McapJob, (u64, PathBuf)>,
    free: std::sync::mpsc::Receiver<Vec<u8>>,
}

/// Frames waiting for the MCAP's thread, at most (one more is being written).
const MCAP_QUEUE: usize = 1;

impl McapThread {
    fn start(file: SceneFile) -> Result<Self, OutputError> {
        let (give_back, free) = std::sync::mpsc::sync_channel(MCAP_QUEUE + 2);
        // The file stays with the thread: dropped unfinished (abandoned), it removes itself.
        let mut file = Some(file);
        let worker = Worker::start("geometry-mcap", MCAP_QUEUE, move |job| {
            let gone = || OutputError::Thread("geometry-mcap already finished".into());
            match job {
                McapJob::Frame {
                    time_ns,
                    scene,
                    frame,
                } => {
                    file.as_mut()
                        .ok_or_else(gone)?
                        .write(time_ns, &scene, &frame)?;
                    let _ = give_back.try_send(scene);
                    Ok(None)
                }
                McapJob::Finish(complete) => {
                    file.take().ok_or_else(gone)?.finish(complete).map(Some)
                }
            }
        })?;
        Ok(Self { worker, free })
    }

    /// A buffer for the next scene message (one the thread is done with, when there is one).
    fn buffer(&self) -> Vec<u8> {
        self.free.try_recv().unwrap_or_default()
    }
}

/// The scene of a run: every frame's scene messages into the MCAP and the live view.
pub(super) struct SceneOutputs {
    mcap: Option<McapThread>,
    /// The scene MCAP's path, for messages.
    path: Option<PathBuf>,
    encoder: SceneEncoder,
    live: Option<Arc<LiveView>>,
    view: View,
}

impl std::fmt::Debug for SceneOutputs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneOutputs")
            .field("mcap", &self.path)
            .finish_non_exhaustive()
    }
}

impl SceneOutputs {
    /// Opens the scene MCAP, if asked (its folder is created), and starts its thread.
    pub(super) fn open(
        options: &OutputOptions,
        generator: &str,
        live: Option<Arc<LiveView>>,
    ) -> Result<Self, OutputError> {
        let mut mcap_path = None;
        let mcap = match &options.mcap {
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
                    SceneRecorder::new(BufWriter::new(file), generator, options.mcap_compression);
                let recorder = match recorder {
                    Ok(r) => r,
                    Err(source) => {
                        let _ = std::fs::remove_file(&tmp);
                        return Err(OutputError::SceneMcap { path, source });
                    }
                };
                mcap_path = Some(path.clone());
                Some(McapThread::start(SceneFile {
                    recorder: Some(recorder),
                    tmp,
                    path,
                })?)
            }
        };
        Ok(Self {
            mcap,
            path: mcap_path,
            encoder: SceneEncoder::default(),
            live,
            view: options.view,
        })
    }

    /// The frame's scene messages, encoded once, into the scene MCAP (queued for its thread)
    /// and the live view.
    pub(super) fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        pace: Option<&Pace>,
        digest: &str,
    ) -> Result<(), OutputError> {
        if self.mcap.is_none() && self.live.is_none() {
            return Ok(());
        }
        let path = self
            .path
            .clone()
            .unwrap_or_else(|| PathBuf::from("(live view)"));
        let failed = |source| OutputError::SceneMcap {
            path: path.clone(),
            source,
        };
        let view = self.view.name();
        let time_ns = sim_time_ns(info.sim_time);
        let frame = frame_message(mesh, info, view, digest, None).map_err(failed)?;
        let scene = self.encoder.encode(mesh, time_ns).map_err(failed)?;
        if let Some(live) = &self.live {
            let paced = match pace {
                Some(p) => frame_message(mesh, info, view, digest, Some(p)).map_err(failed)?,
                None => frame.clone(),
            };
            live.publish(time_ns, scene, &paced);
        }
        if let Some(m) = &mut self.mcap {
            let mut bytes = m.buffer();
            bytes.clear();
            bytes.extend_from_slice(scene);
            m.worker.send(McapJob::Frame {
                time_ns,
                scene: bytes,
                frame,
            })?;
        }
        Ok(())
    }

    /// Writes what is queued, then the MCAP's summary and indexes (with `complete` in its
    /// `fracture-scene` metadata) and the rename that makes it visible: its size and path, if
    /// there is one.
    pub(super) fn finish(mut self, complete: bool) -> Result<(u64, Option<PathBuf>), OutputError> {
        let Some(mut m) = self.mcap.take() else {
            return Ok((0, None));
        };
        m.worker.send(McapJob::Finish(complete))?;
        let (bytes, path) = m.worker.join()?;
        Ok((bytes, Some(path)))
    }
}
