//! The run as one animated picture: `geometry-node --animation FILE` (APNG, with the `png` crate).
//!
//! Every rendered frame may become a frame of the animation, drawn by a [`Renderer::steady`]
//! camera so the picture does not jump as fragments move. The animation keeps at most
//! [`AnimationOptions::max_frames`] frames spread over the whole run: when it is full it drops
//! every other frame and from then on takes every other rendered frame, so memory stays bounded
//! (`max_frames · width · height · 3` bytes) whatever the length of the run. It is written when
//! the run ends, to a temporary sibling renamed into place.

use crate::mesh::Mesh;
use crate::render::{RenderOptions, Renderer};
use std::path::{Path, PathBuf};

/// What the animation looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct AnimationOptions {
    /// The file (relative paths are under the output folder).
    pub path: PathBuf,
    /// Frames per second of playback.
    pub fps: u16,
    /// Picture width, pixels.
    pub width: u32,
    /// Picture height, pixels.
    pub height: u32,
    /// Frames at most (≥ 2).
    pub max_frames: u32,
}

/// How long the last frame stays before the animation loops, seconds.
pub const HOLD_LAST_S: u16 = 1;

/// An animation being collected.
#[derive(Debug)]
pub struct Animation {
    options: AnimationOptions,
    renderer: Renderer,
    frames: Vec<Vec<u8>>,
    /// Take every `stride`-th rendered frame.
    stride: u64,
    seen: u64,
    /// The last rendered frame, when it was not taken (the end must show).
    last: Option<Vec<u8>>,
}

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AnimationFigures {
    /// The file.
    pub path: PathBuf,
    /// Its frames.
    pub frames: u32,
    /// Its size, bytes.
    pub bytes: u64,
}

impl Animation {
    /// A new animation; `dir` resolves a relative path.
    pub fn new(mut options: AnimationOptions, dir: &Path) -> Self {
        if options.path.is_relative() {
            options.path = dir.join(&options.path);
        }
        options.max_frames = options.max_frames.max(2);
        let renderer = Renderer::steady(RenderOptions {
            width: options.width.max(1),
            height: options.height.max(1),
            ..RenderOptions::default()
        });
        Self {
            options,
            renderer,
            frames: Vec::new(),
            stride: 1,
            seen: 0,
            last: None,
        }
    }

    /// Offers one rendered frame.
    pub fn frame(&mut self, mesh: &Mesh) {
        let take = self.seen.is_multiple_of(self.stride);
        self.seen += 1;
        // The camera sees every frame, so its framing does not depend on which are kept.
        let image = self.renderer.render(mesh).rgb;
        if !take {
            self.last = Some(image);
            return;
        }
        self.last = None;
        self.frames.push(image);
        if self.frames.len() > self.options.max_frames as usize - 1 {
            // Full (one place kept for the last frame): every other frame goes.
            let mut i = 0;
            self.frames.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.stride *= 2;
        }
    }

    /// Frames collected so far.
    pub fn frames(&self) -> usize {
        self.frames.len() + usize::from(self.last.is_some())
    }

    /// Writes the file; `None` when no frame was rendered.
    pub fn finish(mut self) -> Result<Option<AnimationFigures>, AnimationError> {
        if let Some(last) = self.last.take() {
            self.frames.push(last);
        }
        if self.frames.is_empty() {
            return Ok(None);
        }
        let path = self.options.path.clone();
        let failed = |reason: String| AnimationError {
            path: path.clone(),
            reason,
        };
        let bytes = self.encode().map_err(|e| failed(e.to_string()))?;
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| failed(e.to_string()))?;
        }
        common::summary::write_atomic(&path, &bytes).map_err(|e| failed(e.to_string()))?;
        Ok(Some(AnimationFigures {
            path,
            frames: self.frames.len() as u32,
            bytes: bytes.len() as u64,
        }))
    }

    fn encode(&self) -> Result<Vec<u8>, png::EncodingError> {
        let o = &self.options;
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, o.width.max(1), o.height.max(1));
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::High);
            enc.set_filter(png::Filter::Adaptive);
            enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
            enc.set_animated(self.frames.len() as u32, 0)?;
            let mut writer = enc.write_header()?;
            let last = self.frames.len() - 1;
            for (i, frame) in self.frames.iter().enumerate() {
                if i == last {
                    writer.set_frame_delay(HOLD_LAST_S, 1)?;
                } else {
                    writer.set_frame_delay(1, o.fps.max(1))?;
                }
                writer.write_image_data(frame)?;
            }
            writer.finish()?;
        }
        Ok(out)
    }
}

/// The animation could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write the animation {path}: {reason}")]
pub struct AnimationError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub reason: String,
}

/// Parses `WxH` (e.g. `320x240`).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("{s:?}: expected WIDTHxHEIGHT in pixels, each 16 to 4096 (e.g. 320x240)");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h) = (
        w.trim().parse::<u32>().map_err(|_| bad())?,
        h.trim().parse::<u32>().map_err(|_| bad())?,
    );
    if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::affectation::Affectation;
    use testkit::fixtures::BoxModel;

    #[test]
    fn sizes_parse_and_bad_ones_say_what_is_expected() {
        assert_eq!(parse_size("320x240"), Ok((320, 240)));
        for bad in ["320", "0x10", "x", "20x99999", "axb"] {
            assert!(
                parse_size(bad).unwrap_err().contains("WIDTHxHEIGHT"),
                "{bad}"
            );
        }
    }

    #[test]
    fn a_long_run_keeps_at_most_max_frames_spread_over_it_and_decodes_as_apng() {
        let dir = std::env::temp_dir().join(format!("animation-{}", std::process::id()));
        let b = BoxModel::new(4, 3, 2, 0.01);
        let mut positions = b.rest_positions();
        let mut a = Affectation::new();
        let options = AnimationOptions {
            path: "a.png".into(),
            fps: 20,
            width: 64,
            height: 48,
            max_frames: 8,
        };
        let mut anim = Animation::new(options, &dir);
        for i in 0..21 {
            for p in &mut positions {
                p.z += 0.001 * i as f32;
            }
            let mesh = a.build(&b.split_plane_faces(2), &positions).unwrap();
            anim.frame(mesh);
            assert!(anim.frames() <= 8, "{} frames after {i}", anim.frames());
        }
        let figures = anim.finish().unwrap().unwrap();
        assert_eq!(figures.path, dir.join("a.png"));
        // 21 frames, stride 4 after two halvings: 0, 4, …, 20 and nothing after: 6 frames.
        assert_eq!(figures.frames, 6);
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&figures.path).unwrap(),
        ));
        let mut reader = decoder.read_info().unwrap();
        let control = reader.info().animation_control.unwrap();
        assert_eq!(control.num_frames, 6);
        assert_eq!(control.num_plays, 0);
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let mut decoded = 0;
        while reader.next_frame(&mut buf).is_ok() {
            decoded += 1;
        }
        assert_eq!(decoded, 6);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
