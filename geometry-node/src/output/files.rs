//! The files of a run's output folder: meshes and pictures per frame, and the animation.

use super::options::{OutputError, OutputFigures, OutputOptions, io_err};
use crate::animation::Animation;
use crate::export;
use crate::mesh::Mesh;
use crate::render::{Renderer, encode_png};
use crate::scene::FrameInfo;
use common::summary::write_atomic;
use std::path::PathBuf;

/// The files of a run: meshes and pictures per frame, and the animation.
pub(super) struct FileOutputs {
    options: OutputOptions,
    renderer: Renderer,
    animation: Option<Animation>,
    generator: String,
    frames: u64,
    pictures: u64,
    last_step: Option<u64>,
    last_has_picture: bool,
    last_picture: Option<PathBuf>,
}

impl std::fmt::Debug for FileOutputs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FileOutputs")
            .field("options", &self.options)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl FileOutputs {
    pub(super) fn open(options: OutputOptions, generator: &str) -> Self {
        let animation = options
            .animation
            .clone()
            .map(|a| Animation::new(a, &options.dir));
        Self {
            renderer: Renderer::new(options.render),
            options,
            animation,
            generator: generator.to_owned(),
            frames: 0,
            pictures: 0,
            last_step: None,
            last_has_picture: false,
            last_picture: None,
        }
    }

    /// Frames that wrote no file ([`wants`] said so), the last of step
    /// `last_step`: counted as [`FileOutputs::frame`] counts them.
    pub(super) fn skipped(&mut self, frames: u64, last_step: u64) {
        if frames > 0 {
            self.frames += frames;
            self.last_step = Some(last_step);
            self.last_has_picture = false;
        }
    }

    /// The path of frame file `frame_<step:06>.<ext>`.
    fn frame_path(&self, step: u64, ext: &str) -> PathBuf {
        self.options.dir.join(format!("frame_{step:06}.{ext}"))
    }

    /// Writes the files of one rendered frame.
    pub(super) fn frame(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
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
        self.last_has_picture = false;
        if picture_due(&self.options, self.frames) {
            self.picture(mesh, step)?;
        }
        if let Some(a) = &mut self.animation {
            a.frame(mesh);
        }
        self.frames += 1;
        self.last_step = Some(step);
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

    /// The last frame's picture (`last` is its mesh) if it has none yet, and the animation; the
    /// figures without the MCAP's.
    pub(super) fn finish(mut self, last: Option<&Mesh>) -> Result<OutputFigures, OutputError> {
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
        Ok(figures)
    }
}

/// Whether rendered frame `index` (from 0) gets a picture of its own.
fn picture_due(options: &OutputOptions, index: u64) -> bool {
    let every = u64::from(options.png_every);
    every > 0 && index.is_multiple_of(every)
}

/// Whether rendered frame `index` (from 0) writes a file.
pub(super) fn wants(options: &OutputOptions, index: u64) -> bool {
    options.glb
        || options.ply
        || options.obj
        || options.animation.is_some()
        || picture_due(options, index)
}
