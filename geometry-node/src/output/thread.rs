//! [`OutputThread`]: the outputs of a run on two threads of their own (the scene's MCAP writes
//! on a third, [`super::scene`]'s).

use super::options::{OutputError, OutputFigures, OutputOptions};
use super::outputs::Outputs;
use super::worker::Worker;
use crate::mesh::Mesh;
use crate::scene::{FrameInfo, Pace};
use crate::ws::LiveView;
use std::path::PathBuf;
use std::sync::Arc;

/// A frame handed to an output thread: its mesh (shared by both), what the frame is, and for the
/// scene, its pace.
enum Job {
    /// For the files, the frames before it that wrote no file, which were not sent.
    Frame(Arc<Mesh>, FrameInfo, Option<Pace>, Arc<str>, Skipped),
    /// Whether the run reached its end; for the files, the frames not sent since the last one
    /// that was.
    Finish(bool, Skipped),
}

/// Frames the files thread was not sent, because they wrote no file: how many, and the last
/// one's mesh and step (the files' last picture is of the run's last frame).
#[derive(Default)]
struct Skipped {
    frames: u64,
    last: Option<(Arc<Mesh>, u64)>,
}

/// [`Outputs`] on two threads of their own, so that they never hold up the node's loop (offline,
/// the acknowledgement of the next frame steps; live, the sampling), nor each other: the files
/// (meshes, pictures, animation) on one, the scene (its encoding, the MCAP's compression, the
/// live view) on the other. Frames are queued (at most [`OUTPUT_QUEUE`] waiting for each, so
/// memory stays bounded and a slow output slows the loop rather than piling up; a frame that
/// writes no file, as most do when pictures are every N frames, is only counted for the files)
/// and each thread writes them in order, so the files are the same bytes as [`Outputs`] writes. The first error
/// stops its thread; the next call returns it. The scene MCAP is finished only once the files
/// are, so that a run whose pictures failed leaves no finished scene either.
pub struct OutputThread {
    files: Worker<Job, OutputFigures>,
    scene: Worker<Job, (u64, Option<PathBuf>)>,
    /// The meshes handed to the threads, copied into again once both are done with one: a fresh
    /// copy of a frame's mesh (2–25 MB) a frame would be fresh memory, paid for in page faults.
    /// At most `2 · (OUTPUT_QUEUE + 1) + 3` are ever in use (queued, being written, the files'
    /// last one, the last one not sent to the files), so it stays that small.
    meshes: Vec<Arc<Mesh>>,
    /// What the files write, to tell which frames they need.
    files_options: OutputOptions,
    /// Frames queued so far.
    frames: u64,
    /// Frames the files were not sent since the last one they were.
    skipped: Skipped,
}

/// Frames waiting for each output thread, at most (one more is being written).
pub const OUTPUT_QUEUE: usize = 1;

impl std::fmt::Debug for OutputThread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputThread").finish_non_exhaustive()
    }
}

impl OutputThread {
    /// Opens the outputs (errors such as an unwritable folder come back here) and starts the
    /// threads.
    pub fn open(
        options: OutputOptions,
        generator: &str,
        live: Option<Arc<LiveView>>,
    ) -> Result<Self, OutputError> {
        let files_options = options.clone();
        let Outputs { files, scene } = Outputs::open(options, generator, live)?;
        // Each thread owns its half until its `Finish`, which ends it.
        let (mut files, mut scene) = (Some(files), Some(scene));
        let gone = || OutputError::Thread("already finished".into());
        let mut last: Option<Arc<Mesh>> = None;
        let files = Worker::start("geometry-files", OUTPUT_QUEUE, move |job| match job {
            Job::Frame(mesh, info, _, digest, skipped) => {
                let files = files.as_mut().ok_or_else(gone)?;
                if let Some((_, step)) = skipped.last {
                    files.skipped(skipped.frames, step);
                }
                files.frame(&mesh, &info, &digest)?;
                last = Some(mesh);
                Ok(None)
            }
            Job::Finish(_, skipped) => {
                let mut files = files.take().ok_or_else(gone)?;
                if let Some((mesh, step)) = skipped.last {
                    files.skipped(skipped.frames, step);
                    last = Some(mesh);
                }
                files.finish(last.as_deref()).map(Some)
            }
        })?;
        let scene = Worker::start("geometry-scene", OUTPUT_QUEUE, move |job| match job {
            Job::Frame(mesh, info, pace, digest, _) => {
                let scene = scene.as_mut().ok_or_else(gone)?;
                scene.frame(&mesh, &info, pace.as_ref(), &digest)?;
                Ok(None)
            }
            Job::Finish(complete, _) => scene.take().ok_or_else(gone)?.finish(complete).map(Some),
        })?;
        Ok(Self {
            files,
            scene,
            meshes: Vec::new(),
            files_options,
            frames: 0,
            skipped: Skipped::default(),
        })
    }

    /// Queues the outputs of one rendered frame (a copy of `mesh`, into a mesh both threads are
    /// done with when there is one).
    pub fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        pace: Option<&Pace>,
        digest: &str,
    ) -> Result<(), OutputError> {
        let mut copy = None;
        for m in &mut self.meshes {
            if let Some(spare) = Arc::get_mut(m) {
                spare.clone_from(mesh);
                copy = Some(Arc::clone(m));
                break;
            }
        }
        let copy = match copy {
            Some(m) => m,
            None => {
                let m = Arc::new(mesh.clone());
                self.meshes.push(Arc::clone(&m));
                m
            }
        };
        let digest: Arc<str> = digest.into();
        // A frame that writes no file is not queued for the files (only counted, and its mesh
        // kept for the last picture), so a picture being drawn holds up only the frames that
        // have files to write, not the node's loop.
        if super::files::wants(&self.files_options, self.frames) {
            self.files.send(Job::Frame(
                Arc::clone(&copy),
                *info,
                None,
                Arc::clone(&digest),
                std::mem::take(&mut self.skipped),
            ))?;
        } else {
            self.skipped.frames += 1;
            self.skipped.last = Some((Arc::clone(&copy), info.step));
        }
        self.frames += 1;
        self.scene.send(Job::Frame(
            copy,
            *info,
            pace.copied(),
            digest,
            Skipped::default(),
        ))
    }

    /// Writes what is queued, then finishes the outputs as [`Outputs::finish`] does with the last
    /// queued frame's mesh.
    pub fn finish(mut self, complete: bool) -> Result<OutputFigures, OutputError> {
        self.files
            .send(Job::Finish(complete, std::mem::take(&mut self.skipped)))?;
        let mut figures = self.files.join()?;
        self.scene.send(Job::Finish(complete, Skipped::default()))?;
        (figures.mcap_bytes, figures.mcap_path) = self.scene.join()?;
        Ok(figures)
    }
}

impl Drop for OutputThread {
    /// Unfinished (an error path): the threads end, and the scene's removes the partial MCAP,
    /// before the node goes on or exits.
    fn drop(&mut self) {
        let _ = self.files.join();
        let _ = self.scene.join();
    }
}
