//! The files a run writes into its output folder, and the figures of its summary.
//!
//! Per rendered frame of step `s`: `frame_<s:06>.glb`, `.ply`, `.obj` (+ `.mtl`) when asked, a PNG
//! every N rendered frames, and the frame's scene in the scene MCAP. The last frame always gets
//! a PNG, so a run leaves at least one picture. Every file is written to a temporary sibling and
//! renamed (the MCAP file when it is finalized), so nothing half-written looks valid.

use crate::animation::{Animation, AnimationError, AnimationFigures, AnimationOptions};
use crate::export::{self, ExportError};
use crate::mesh::Mesh;
use crate::render::{RenderOptions, Renderer, encode_png};
use crate::scene::{
    FrameInfo, Pace, SceneEncoder, SceneError, SceneRecorder, frame_message, sim_time_ns,
};
use crate::views::View;
use crate::ws::LiveView;
use common::summary::write_atomic;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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

/// The scene MCAP being written: to `tmp`, renamed to `path` when finished.
struct SceneFile {
    recorder: SceneRecorder<BufWriter<File>>,
    tmp: PathBuf,
    path: PathBuf,
}

/// The open outputs of a run.
pub struct Outputs {
    options: OutputOptions,
    renderer: Renderer,
    scene_file: Option<SceneFile>,
    encoder: SceneEncoder,
    live: Option<Arc<LiveView>>,
    animation: Option<Animation>,
    generator: String,
    frames: u64,
    pictures: u64,
    last_step: Option<u64>,
    last_has_picture: bool,
    last_picture: Option<PathBuf>,
}

impl std::fmt::Debug for Outputs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Outputs")
            .field("options", &self.options)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_owned(),
        source,
    }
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
                    SceneRecorder::new(BufWriter::new(file), generator).map_err(|source| {
                        OutputError::SceneMcap {
                            path: path.clone(),
                            source,
                        }
                    })?;
                Some(SceneFile {
                    recorder,
                    tmp,
                    path,
                })
            }
        };
        let animation = options
            .animation
            .clone()
            .map(|a| Animation::new(a, &options.dir));
        Ok(Self {
            renderer: Renderer::new(options.render),
            options,
            scene_file,
            encoder: SceneEncoder::default(),
            live,
            animation,
            generator: generator.to_owned(),
            frames: 0,
            pictures: 0,
            last_step: None,
            last_has_picture: false,
            last_picture: None,
        })
    }

    /// The path of frame file `frame_<step:06>.<ext>`.
    pub fn frame_path(&self, step: u64, ext: &str) -> PathBuf {
        self.options.dir.join(format!("frame_{step:06}.{ext}"))
    }

    /// Writes the outputs of one rendered frame, and sends it to the live view with `pace`.
    pub fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        pace: Option<&Pace>,
        digest: &str,
    ) -> Result<(), OutputError> {
        let FrameInfo { step, sim_time, .. } = *info;
        let comment = format!(
            "{} step {step} t={sim_time}s view {} mesh {digest}",
            self.generator,
            self.options.view.name()
        );
        if self.options.glb {
            let path = self.frame_path(step, "glb");
            let bytes =
                export::glb_bytes(mesh, &self.generator).map_err(|source| OutputError::Export {
                    path: path.clone(),
                    source,
                })?;
            write_atomic(&path, &bytes).map_err(io_err(&path))?;
        }
        if self.options.ply {
            let path = self.frame_path(step, "ply");
            let bytes =
                export::ply_bytes(mesh, &comment).map_err(|source| OutputError::Export {
                    path: path.clone(),
                    source,
                })?;
            write_atomic(&path, &bytes).map_err(io_err(&path))?;
        }
        if self.options.obj {
            let mtl = self.frame_path(step, "mtl");
            write_atomic(&mtl, export::mtl_text().as_bytes()).map_err(io_err(&mtl))?;
            let mtl_name = mtl
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let path = self.frame_path(step, "obj");
            write_atomic(
                &path,
                export::obj_text(mesh, &comment, &mtl_name).as_bytes(),
            )
            .map_err(io_err(&path))?;
        }
        let every = u64::from(self.options.png_every);
        self.last_has_picture = false;
        if every > 0 && self.frames.is_multiple_of(every) {
            self.picture(mesh, step)?;
        }
        self.scene(mesh, info, pace, digest)?;
        if let Some(a) = &mut self.animation {
            a.frame(mesh);
        }
        self.frames += 1;
        self.last_step = Some(step);
        Ok(())
    }

    /// The frame's scene messages, encoded once, into the scene MCAP and the live view.
    fn scene(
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
        let view = self.options.view.name();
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

    fn picture(&mut self, mesh: &Mesh, step: u64) -> Result<(), OutputError> {
        let path = self.frame_path(step, "png");
        let image = self.renderer.render(mesh);
        let bytes = encode_png(&image).map_err(|e| OutputError::Png {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        write_atomic(&path, &bytes).map_err(io_err(&path))?;
        self.pictures += 1;
        self.last_has_picture = true;
        self.last_picture = Some(path);
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Finishes the run's outputs: the last frame's picture (`last` is its mesh) if it has none
    /// yet, and the MCAP summary and indexes (with `complete`, whether the run reached its end, in
    /// its `fracture-scene` metadata), then the rename that makes it visible.
    pub fn finish(
        mut self,
        last: Option<&Mesh>,
        complete: bool,
    ) -> Result<OutputFigures, OutputError> {
        if let (Some(mesh), Some(step)) = (last, self.last_step)
            && !self.last_has_picture
        {
            self.picture(mesh, step)?;
        }
        let mut figures = OutputFigures {
            frames: self.frames,
            pictures: self.pictures,
            last_picture: self.last_picture.clone(),
            ..Default::default()
        };
        if let Some(a) = self.animation.take() {
            figures.animation = a.finish()?;
        }
        if let Some(r) = self.scene_file.take() {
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
            figures.mcap_bytes = std::fs::metadata(&r.path).map_err(io_err(&r.path))?.len();
            figures.mcap_path = Some(r.path);
        }
        Ok(figures)
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        // An unfinished scene MCAP (an error path) must not be mistaken for a valid file.
        if let Some(r) = self.scene_file.take() {
            drop(r.recorder);
            let _ = std::fs::remove_file(&r.tmp);
        }
    }
}

/// A frame handed to the output thread.
enum Job {
    Frame(Box<Mesh>, FrameInfo, Option<Pace>, String),
    /// Whether the run reached its end.
    Finish(bool),
}

/// [`Outputs`] on their own thread, so that pictures, meshes and the MCAP scene never hold up the
/// node's loop (offline, the acknowledgement of the next frame steps; live, the sampling). Frames
/// are queued (at most [`OUTPUT_QUEUE`] waiting, so memory stays bounded and a slow output slows
/// the loop rather than piling up) and written in order, so the files are the same bytes as
/// [`Outputs`] writes. The first error stops the thread; the next call returns it.
pub struct OutputThread {
    queue: Option<std::sync::mpsc::SyncSender<Job>>,
    thread: Option<std::thread::JoinHandle<Result<OutputFigures, OutputError>>>,
    /// Meshes the thread is done with, copied into again for later frames: a fresh copy of a
    /// frame's mesh (2–25 MB) a frame would be fresh memory, paid for in page faults.
    spare: std::sync::mpsc::Receiver<Box<Mesh>>,
}

/// Frames waiting for the output thread, at most (one more is being written).
pub const OUTPUT_QUEUE: usize = 1;

impl std::fmt::Debug for OutputThread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputThread").finish_non_exhaustive()
    }
}

impl OutputThread {
    /// Opens the outputs (errors such as an unwritable folder come back here) and starts the
    /// thread.
    pub fn open(
        options: OutputOptions,
        generator: &str,
        live: Option<Arc<LiveView>>,
    ) -> Result<Self, OutputError> {
        let mut outputs = Outputs::open(options, generator, live)?;
        let (queue, jobs) = std::sync::mpsc::sync_channel::<Job>(OUTPUT_QUEUE);
        // At most OUTPUT_QUEUE + 2 meshes are in use (queued, being written, the last one), so
        // this channel holds a few at most.
        let (give_back, spare) = std::sync::mpsc::channel::<Box<Mesh>>();
        let thread = std::thread::Builder::new()
            .name("geometry-outputs".into())
            .spawn(move || -> Result<OutputFigures, OutputError> {
                let mut last: Option<Box<Mesh>> = None;
                for job in jobs {
                    match job {
                        Job::Frame(mesh, info, pace, digest) => {
                            outputs.frame(&mesh, &info, pace.as_ref(), &digest)?;
                            if let Some(done) = last.replace(mesh) {
                                // The node may have stopped taking them back: then it is freed.
                                let _ = give_back.send(done);
                            }
                        }
                        Job::Finish(complete) => return outputs.finish(last.as_deref(), complete),
                    }
                }
                // Abandoned (an error upstream): dropping `outputs` removes the partial MCAP.
                Err(OutputError::Thread("was abandoned".into()))
            })
            .map_err(|e| OutputError::Thread(format!("cannot start: {e}")))?;
        Ok(Self {
            queue: Some(queue),
            thread: Some(thread),
            spare,
        })
    }

    /// Queues the outputs of one rendered frame (a copy of `mesh`, into a mesh the thread gave
    /// back when there is one).
    pub fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        pace: Option<&Pace>,
        digest: &str,
    ) -> Result<(), OutputError> {
        let copy = match self.spare.try_recv() {
            Ok(mut spare) => {
                (*spare).clone_from(mesh);
                spare
            }
            Err(_) => Box::new(mesh.clone()),
        };
        self.send(Job::Frame(copy, *info, pace.copied(), digest.to_owned()))
    }

    /// Writes what is queued, then finishes the outputs as [`Outputs::finish`] does with the last
    /// queued frame's mesh.
    pub fn finish(mut self, complete: bool) -> Result<OutputFigures, OutputError> {
        self.send(Job::Finish(complete))?;
        self.join()
    }

    fn send(&mut self, job: Job) -> Result<(), OutputError> {
        if self.queue.as_ref().is_some_and(|q| q.send(job).is_ok()) {
            return Ok(());
        }
        // The thread stopped: its error.
        match self.join() {
            Err(e) => Err(e),
            Ok(_) => Err(OutputError::Thread("already finished".into())),
        }
    }

    fn join(&mut self) -> Result<OutputFigures, OutputError> {
        drop(self.queue.take());
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(OutputError::Thread("panicked".into())),
            None => Err(OutputError::Thread("already finished".into())),
        }
    }
}

impl Drop for OutputThread {
    /// Unfinished (an error path): the thread ends and removes the partial MCAP before the node
    /// goes on or exits.
    fn drop(&mut self) {
        let _ = self.join();
    }
}
