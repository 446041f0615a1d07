//! Headless pictures: a z-buffered software rasterizer (pure Rust, no GPU, no display) and PNG
//! encoding.
//!
//! The camera frames the mesh's bounding box automatically, leaving out fragments with less than
//! 10 % of the largest one's vertices (stray debris must not shrink the body to a speck): a
//! three-quarter view from above (azimuth −60°, elevation 35°, +z up), perspective with a 28°
//! vertical field of view. Triangles are Gouraud-shaded (vertex normals within 35° of the face's,
//! else the face's: smooth bends, crisp edges) by a key light from above, a weak fill light, a
//! headlight and ambient, so exterior faces read light grey and crack surfaces warm orange. Faces
//! are drawn two-sided (an element the physics turned inside out does not show as a hole), except
//! on a mesh of closed cells ([`Mesh::closed_cells`]: the topology and masses views' volumes),
//! where back faces are passed over before sorting, since a ray always meets a closed surface
//! from the front first (on crack-a's 13 topology-view pictures, the geometry node's instructions
//! fell from 11.6 G to 8.5 G; 1–2 pixels of 480,000 a picture change, silhouette samples where a
//! back face's rounded depth beat the front face's).
//! Triangles are drawn nearest first, and one whose nearest point lies behind everything drawn in
//! each 8 × 8-sample depth tile it overlaps is passed over without visiting its samples (the
//! topology view's shrunk entity volumes are mostly hidden; a test checks the picture is the one
//! without the test). Rendering is single-threaded f32 arithmetic in a fixed order and the PNG
//! encoder settings are pinned: identical meshes give identical bytes.
//!
//! Modules: `vector` (the arithmetic of `[f32; 3]`), `camera`, `raster` (the triangles into the
//! samples), `srgb` (linear light to bytes); this module keeps the picture's steps in order
//! (background, framing, drawing, the box filter) and the PNG encoding.

mod camera;
mod raster;
mod srgb;
#[cfg(test)]
mod tests;
mod vector;

use crate::mesh::{Mesh, srgb_to_linear};
use camera::Camera;
use raster::Raster;
use srgb::{linear_to_srgb_fast, srgb_table};
use vector::V3;

/// Picture size and anti-aliasing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderOptions {
    /// Width, pixels (default 800).
    pub width: u32,
    /// Height, pixels (default 600).
    pub height: u32,
    /// Samples per pixel along each axis (default 2: 4 samples a pixel).
    pub supersample: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            width: 800,
            height: 600,
            supersample: 2,
        }
    }
}

/// An 8-bit sRGB picture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Rows top to bottom, 3 bytes a pixel.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The pixel at `(x, y)`.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// The renderer, with its buffers kept between pictures.
#[derive(Debug, Default)]
pub struct Renderer {
    options: RenderOptions,
    /// The sample buffers.
    raster: Raster,
    /// Frame the union of every box so far ([`Renderer::steady`]).
    steady: bool,
    framed: Option<(V3, V3)>,
}

impl Renderer {
    /// A renderer producing pictures of `options`' size.
    pub fn new(options: RenderOptions) -> Self {
        Self {
            options,
            ..Self::default()
        }
    }

    /// The options.
    pub fn options(&self) -> RenderOptions {
        self.options
    }

    /// A renderer whose camera never moves in: it frames the union of every frame's box so far, so
    /// the frames of one run make a steady animation (it zooms out only when a fragment leaves
    /// the picture).
    pub fn steady(options: RenderOptions) -> Self {
        Self {
            options,
            steady: true,
            ..Self::default()
        }
    }

    /// Renders `mesh`, framed automatically.
    pub fn render(&mut self, mesh: &Mesh) -> Image {
        let o = self.options;
        let ss = o.supersample.max(1);
        let (w, h) = (
            (o.width.max(1) * ss) as usize,
            (o.height.max(1) * ss) as usize,
        );
        self.raster.color.clear();
        self.raster.depth.clear();
        self.raster.depth.resize(w * h, 0.0);
        let top = [236, 239, 244].map(srgb_to_linear);
        let bottom = [196, 202, 212].map(srgb_to_linear);
        for y in 0..h {
            let t = y as f32 / h as f32;
            let c = [0, 1, 2].map(|a| top[a] + t * (bottom[a] - top[a]));
            self.raster.color.extend(std::iter::repeat_n(c, w));
        }
        let framing = self.framing_bounds(mesh).map(|(lo, hi)| {
            if !self.steady {
                return (lo, hi);
            }
            let (lo, hi) = match self.framed {
                None => (lo, hi),
                Some((l, h)) => (
                    [0, 1, 2].map(|a| l[a].min(lo[a])),
                    [0, 1, 2].map(|a| h[a].max(hi[a])),
                ),
            };
            self.framed = Some((lo, hi));
            (lo, hi)
        });
        if let Some((lo, hi)) = framing {
            let cam = Camera::framing(lo, hi, w as f32, h as f32);
            self.raster.projected.clear();
            self.raster
                .projected
                .extend(mesh.positions.iter().map(|&p| cam.project(p)));
            self.raster.draw(mesh, &cam, w, h);
        }
        // Box-filter the samples down to pixels, in linear light.
        let (ow, oh) = (o.width.max(1) as usize, o.height.max(1) as usize);
        let mut rgb = vec![0; ow * oh * 3];
        match ss {
            2 => box_filter::<2>(&self.raster.color, w, 2, &mut rgb),
            _ => box_filter::<0>(&self.raster.color, w, ss as usize, &mut rgb),
        }
        Image {
            width: o.width.max(1),
            height: o.height.max(1),
            rgb,
        }
    }

    /// The box the camera frames: the bounds of the fragments that have at least 10 % of the
    /// largest fragment's vertices, so a few small pieces flung far away do not shrink the body
    /// to a speck (they may leave the picture). A fully split block (all fragments alike) is
    /// framed whole.
    fn framing_bounds(&mut self, mesh: &Mesh) -> Option<(V3, V3)> {
        let largest = mesh.fragments.iter().map(|f| f.vertex_count).max()?;
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut any = false;
        for f in &mesh.fragments {
            if u64::from(f.vertex_count) * 10 < u64::from(largest) {
                continue;
            }
            for p in &mesh.positions[f.vertices()] {
                any = true;
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
        if any { Some((lo, hi)) } else { mesh.bounds() }
    }
}

/// Box-filters the `w`-sample rows of `color` (linear light) down to the 8-bit sRGB pixels of
/// `rgb`, `ss × ss` samples a pixel, each pixel's samples summed row by row, left to right. `SS`
/// is `ss` known at compile time (0: not known), so that the usual 2 × 2 unrolls: this loop was
/// about 115 M instructions of an 800 × 600 picture as index arithmetic over the whole buffer.
fn box_filter<const SS: usize>(color: &[[f32; 3]], w: usize, ss: usize, rgb: &mut [u8]) {
    let ss = if SS == 0 { ss } else { SS };
    let srgb = srgb_table();
    let inv = 1.0 / (ss * ss) as f32;
    let ow = w / ss;
    for (out_row, samples) in rgb.chunks_exact_mut(3 * ow).zip(color.chunks_exact(ss * w)) {
        for (px, out) in out_row.chunks_exact_mut(3).enumerate() {
            let mut acc = [0.0f32; 3];
            for row in samples.chunks_exact(w) {
                for c in &row[px * ss..px * ss + ss] {
                    for a in 0..3 {
                        acc[a] += c[a];
                    }
                }
            }
            for (byte, c) in out.iter_mut().zip(acc) {
                *byte = linear_to_srgb_fast(c * inv, srgb);
            }
        }
    }
}

/// Encodes a picture as PNG with pinned settings (8-bit RGB, the `png` crate's fast deflate,
/// adaptive filtering), so equal pictures give equal bytes. The fast deflate against its balanced
/// one, on crack-a's pictures (800 × 600): 1.1 against 9.8 ms for 59 against 53 KB at the last
/// frame, 0.55 against 4.9 ms for 19 against 9 KB intact.
pub fn encode_png(image: &Image) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, image.width, image.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        enc.set_filter(png::Filter::Adaptive);
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&image.rgb)?;
        writer.finish()?;
    }
    Ok(out)
}
