//! Headless pictures: a z-buffered software rasterizer (pure Rust, no GPU, no display) and PNG
//! encoding.
//!
//! The camera frames the mesh's bounding box automatically, leaving out fragments with less than
//! 10 % of the largest one's vertices (stray debris must not shrink the body to a speck): a
//! three-quarter view from above (azimuth −60°, elevation 35°, +z up), perspective with a 28°
//! vertical field of view. Triangles are Gouraud-shaded (vertex normals within 35° of the face's,
//! else the face's: smooth bends, crisp edges) by a key light from above, a weak fill light, a
//! headlight and ambient, so exterior faces read light grey and crack surfaces warm orange. Faces
//! are drawn two-sided (an element the physics turned inside out does not show as a hole).
//! Triangles are drawn nearest first, and one whose nearest point lies behind everything drawn in
//! each 8 × 8-sample depth tile it overlaps is passed over without visiting its samples (the
//! topology view's shrunk entity volumes are mostly hidden; a test checks the picture is the one
//! without the test). Rendering is single-threaded f32 arithmetic in a fixed order and the PNG
//! encoder settings are pinned: identical meshes give identical bytes.

use crate::mesh::{FaceClass, Mesh, srgb_to_linear};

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
    color: Vec<[f32; 3]>,
    depth: Vec<f32>,
    projected: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    /// Triangles, nearest first: `(!bits of the nearest 1/depth, triangle)`.
    order: Vec<(u32, u32)>,
    /// Per tile of [`TILE`]² samples: the farthest 1/depth written in it (0 where a sample is
    /// still empty), and whether writes since made it stale.
    tile_far: Vec<f32>,
    tile_stale: Vec<bool>,
    /// Visit every triangle's samples, hidden or not (tests: the same picture).
    no_culling: bool,
    /// Frame the union of every box so far ([`Renderer::steady`]).
    steady: bool,
    framed: Option<(V3, V3)>,
}

/// Side of a depth tile, samples.
const TILE: usize = 8;

type V3 = [f32; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: V3) -> V3 {
    let l = dot(a, a).sqrt();
    if l > 0.0 { a.map(|c| c / l) } else { a }
}

fn linear_to_srgb(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// The smallest value with a bucket of its own in [`SrgbTable::guess`], as `f32` bits: 2⁻¹³, which
/// the curve still maps to 0 (every value below shares bucket 0).
const SRGB_LOW_BITS: u32 = 0x3900_0000;
/// Mantissa bits dropped from a value's bits to give its bucket: 2¹¹ buckets an octave, each at
/// most 0.05 % of its values wide, where the curve's steps are at least 0.88 % of theirs apart
/// (near 1; wider below), so a value is at most one step above its bucket's byte.
const SRGB_SHIFT: u32 = 12;
/// Buckets of [`SrgbTable::guess`]: the 13 octaves from 2⁻¹³ to 1.
const SRGB_BUCKETS: usize = ((0x3f80_0000 - SRGB_LOW_BITS) >> SRGB_SHIFT) as usize;

/// What [`linear_to_srgb_fast`] reads: the curve's steps, and where to start looking for a value.
struct SrgbTable {
    /// `steps[k]`: the smallest linear value that [`linear_to_srgb`] maps to `k` or more (found by
    /// bisection over the f32 bit patterns, which order as the non-negative values do).
    steps: [f32; 256],
    /// `guess[b]`: the byte of the lower bound of bucket `b` (values of `f32` bits from
    /// `SRGB_LOW_BITS + (b << SRGB_SHIFT)`); a value in the bucket has it or the next one.
    guess: Vec<u8>,
}

fn srgb_table() -> &'static SrgbTable {
    static TABLE: std::sync::OnceLock<SrgbTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut steps = [0.0f32; 256];
        for (k, step) in steps.iter_mut().enumerate().skip(1) {
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if usize::from(linear_to_srgb(f32::from_bits(mid))) >= k {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            *step = f32::from_bits(lo);
        }
        let guess = (0..SRGB_BUCKETS)
            .map(|b| {
                let low = f32::from_bits(SRGB_LOW_BITS + ((b as u32) << SRGB_SHIFT));
                let high = f32::from_bits(SRGB_LOW_BITS + ((b as u32 + 1) << SRGB_SHIFT));
                let k = steps.partition_point(|&t| t <= low).max(1) - 1;
                // What `linear_to_srgb_fast` relies on: at most one step inside the bucket.
                assert!(
                    k + 2 > 255 || steps[k + 2] >= high,
                    "bucket {b} holds two steps"
                );
                k as u8
            })
            .collect();
        SrgbTable { steps, guess }
    })
}

/// [`linear_to_srgb`] without a `powf` per call: the last step at or below `c` (the same byte,
/// since the curve only rises; a test compares the two, at every step and on a dense sweep). It
/// takes the byte of `c`'s bucket and adds one where `c` reaches the next step.
#[inline(always)]
fn linear_to_srgb_fast(c: f32, table: &SrgbTable) -> u8 {
    let steps = &table.steps;
    // Zero, negative and NaN give 0, as the curve's clamp does.
    if c.is_nan() || c <= 0.0 {
        return 0;
    }
    if c >= steps[255] {
        return 255;
    }
    // 0 < c < 1 here, so its bits order as its value does.
    let bucket = (c.to_bits().saturating_sub(SRGB_LOW_BITS) >> SRGB_SHIFT) as usize;
    let k = usize::from(table.guess[bucket.min(SRGB_BUCKETS - 1)]);
    // The bucket's lower bound is at or below c (below 2⁻¹³, where bucket 0's byte 0 is every
    // value's), and no two steps share a bucket (`srgb_table` checks it): c is at most one step
    // above the guess.
    (k + usize::from(steps[k + 1] <= c)) as u8
}

/// Camera looking at a mesh's bounding box.
#[derive(Debug, Clone, Copy)]
struct Camera {
    eye: V3,
    right: V3,
    up: V3,
    forward: V3,
    focal: f32,
    cx: f32,
    cy: f32,
}

impl Camera {
    fn framing(lo: V3, hi: V3, width: f32, height: f32) -> Self {
        let centre = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let radius = (0.5 * dot(sub(hi, lo), sub(hi, lo)).sqrt()).max(1e-6);
        let (az, el) = ((-60.0f32).to_radians(), 35.0f32.to_radians());
        let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let vfov = 28.0f32.to_radians();
        let hfov = 2.0 * ((vfov / 2.0).tan() * width / height).atan();
        let fov = vfov.min(hfov);
        let distance = 1.05 * radius / (fov / 2.0).sin();
        let eye = [0, 1, 2].map(|a| centre[a] + distance * dir[a]);
        let forward = normalize(sub(centre, eye));
        let right = normalize(cross(forward, [0.0, 0.0, 1.0]));
        let up = cross(right, forward);
        Self {
            eye,
            right,
            up,
            forward,
            focal: (height / 2.0) / (vfov / 2.0).tan(),
            cx: width / 2.0,
            cy: height / 2.0,
        }
    }

    /// Screen x, screen y (down), and 1/depth (0 behind the camera).
    fn project(&self, p: V3) -> V3 {
        let q = sub(p, self.eye);
        let z = dot(q, self.forward);
        if z.is_nan() || z <= 1e-9 || !p.iter().all(|c| c.is_finite()) {
            return [0.0, 0.0, 0.0];
        }
        let inv = 1.0 / z;
        [
            self.cx + dot(q, self.right) * inv * self.focal,
            self.cy - dot(q, self.up) * inv * self.focal,
            inv,
        ]
    }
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
        self.color.clear();
        self.depth.clear();
        self.depth.resize(w * h, 0.0);
        let top = [236, 239, 244].map(srgb_to_linear);
        let bottom = [196, 202, 212].map(srgb_to_linear);
        for y in 0..h {
            let t = y as f32 / h as f32;
            let c = [0, 1, 2].map(|a| top[a] + t * (bottom[a] - top[a]));
            self.color.extend(std::iter::repeat_n(c, w));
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
            self.projected.clear();
            self.projected
                .extend(mesh.positions.iter().map(|&p| cam.project(p)));
            self.draw(mesh, &cam, w, h);
        }
        // Box-filter the samples down to pixels, in linear light.
        let srgb = srgb_table();
        let mut rgb = Vec::with_capacity((o.width * o.height * 3) as usize);
        let inv = 1.0 / (ss * ss) as f32;
        let ss = ss as usize;
        for py in 0..o.height.max(1) as usize {
            for px in 0..o.width.max(1) as usize {
                let mut acc = [0.0f32; 3];
                for sy in 0..ss {
                    let row = (py * ss + sy) * w;
                    for sx in 0..ss {
                        let c = self.color[row + px * ss + sx];
                        for a in 0..3 {
                            acc[a] += c[a];
                        }
                    }
                }
                // Not `acc.map(..)`: that is a call per pixel that the compiler does not inline.
                for c in acc {
                    rgb.push(linear_to_srgb_fast(c * inv, srgb));
                }
            }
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
                if p.iter().all(|c| c.is_finite()) {
                    any = true;
                    for a in 0..3 {
                        lo[a] = lo[a].min(p[a]);
                        hi[a] = hi[a].max(p[a]);
                    }
                }
            }
        }
        if any { Some((lo, hi)) } else { mesh.bounds() }
    }

    fn draw(&mut self, mesh: &Mesh, cam: &Camera, w: usize, h: usize) {
        let key = normalize([-0.35, -0.55, 0.85]);
        let fill = normalize([0.7, 0.3, 0.25]);
        let base: [V3; 4] = FaceClass::ALL.map(FaceClass::linear);
        // Area-weighted vertex normals: a corner is shaded with its vertex's normal when that is
        // within SMOOTH of the face's (a gently bent surface reads smooth, without the stripes of
        // slightly twisted quads), and with the face's normal otherwise (box edges stay crisp).
        const SMOOTH: f32 = 0.82; // cos 35°
        self.normals.clear();
        self.normals.resize(mesh.positions.len(), [0.0; 3]);
        for tri in &mesh.triangles {
            let [a, b, c] = tri.map(|i| mesh.positions[i as usize]);
            let n = cross(sub(b, a), sub(c, a));
            for &i in tri {
                let v = &mut self.normals[i as usize];
                for k in 0..3 {
                    v[k] += n[k];
                }
            }
        }
        for v in &mut self.normals {
            *v = normalize(*v);
        }
        let shade = |n: V3| {
            // Ambient, a key light from above, a weak fill, and a headlight so that faces seen
            // edge-on to the key (crack walls) still read.
            0.22 + 0.50 * dot(n, key).max(0.0)
                + 0.12 * dot(n, fill).max(0.0)
                + 0.30 * (-dot(n, cam.forward)).max(0.0)
        };
        // Nearest first, so that a triangle behind what is already drawn is known hidden from
        // the depth tiles it overlaps, without visiting its samples.
        self.order.clear();
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let z = tri.map(|i| self.projected[i as usize][2]);
            if z.contains(&0.0) {
                continue;
            }
            let near = z[0].max(z[1]).max(z[2]);
            self.order.push((!near.to_bits(), t as u32));
        }
        // Pushed in triangle order, so a stable sort by depth alone gives the order of
        // `(depth, triangle)`.
        radsort::sort_by_key(&mut self.order, |&(near, _)| near);
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
        self.tile_far.clear();
        self.tile_far.resize(tiles_x * tiles_y, 0.0);
        self.tile_stale.clear();
        self.tile_stale.resize(tiles_x * tiles_y, false);
        for k in 0..self.order.len() {
            // The triangles come in depth order, so their corners are scattered over memory:
            // fetch a later triangle's corners, and the one after its corner indices, ahead.
            if let Some(&(_, ahead)) = self.order.get(k + 2 * PREFETCH) {
                prefetch(mesh.triangles.get(ahead as usize));
            }
            if let Some(&(_, ahead)) = self.order.get(k + PREFETCH)
                && let Some(tri) = mesh.triangles.get(ahead as usize)
            {
                for &v in tri {
                    prefetch(self.projected.get(v as usize));
                }
            }
            let (near, t) = self.order[k];
            let near = f32::from_bits(!near);
            let t = t as usize;
            let tri = &mesh.triangles[t];
            let [p0, p1, p2] = tri.map(|i| self.projected[i as usize]);
            let area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0]);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = floor_non_negative(p0[0].min(p1[0]).min(p2[0]));
            let x1 = ceil_isize(p0[0].max(p1[0]).max(p2[0])).min(w as isize - 1);
            let y0 = floor_non_negative(p0[1].min(p1[1]).min(p2[1]));
            let y1 = ceil_isize(p0[1].max(p1[1]).max(p2[1])).min(h as isize - 1);
            if x1 < 0 || y1 < 0 || x0 > x1 as usize || y0 > y1 as usize {
                continue;
            }
            let (x1, y1) = (x1 as usize, y1 as usize);
            // Hidden when every tile it overlaps is nearer everywhere than its nearest point
            // (with a margin over the rounding of the interpolated depth, so no sample it would
            // have won is lost: the picture is the one without the test).
            let (tx0, tx1, ty0, ty1) = (x0 / TILE, x1 / TILE, y0 / TILE, y1 / TILE);
            let mut hidden = true;
            'tiles: for ty in ty0..=ty1 {
                for tx in tx0..=tx1 {
                    let ti = ty * tiles_x + tx;
                    if self.tile_stale[ti] {
                        self.tile_far[ti] = tile_far(&self.depth, w, h, tx, ty);
                        self.tile_stale[ti] = false;
                    }
                    if self.tile_far[ti] <= near * (1.0 + 1e-5) {
                        hidden = false;
                        break 'tiles;
                    }
                }
            }
            if hidden && !self.no_culling {
                continue;
            }
            let [a, b, c] = tri.map(|i| mesh.positions[i as usize]);
            let mut n = cross(sub(b, a), sub(c, a));
            // Two-sided: on a closed outward surface the depth test hides back faces anyway, but
            // an element the physics turned inside out must not show as a hole.
            let flip = dot(n, sub(a, cam.eye)) > 0.0;
            if flip {
                n = n.map(|c| -c);
            }
            let n = normalize(n);
            let class = mesh.classes[t] as usize;
            let albedo = base[class.min(3)];
            let [l0, l1, l2] = tri.map(|i| {
                let v = self.normals[i as usize];
                let v = if flip { v.map(|c| -c) } else { v };
                shade(if dot(v, n) >= SMOOTH { v } else { n })
            });
            let inv_area = 1.0 / area;
            let mut wrote = false;
            for y in y0..=y1 {
                let py = y as f32 + 0.5;
                for x in x0..=x1 {
                    let px = x as f32 + 0.5;
                    let w0 = ((p2[0] - p1[0]) * (py - p1[1]) - (p2[1] - p1[1]) * (px - p1[0]))
                        * inv_area;
                    let w1 = ((p0[0] - p2[0]) * (py - p2[1]) - (p0[1] - p2[1]) * (px - p2[0]))
                        * inv_area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    let z = w0 * p0[2] + w1 * p1[2] + w2 * p2[2];
                    let i = y * w + x;
                    if z > self.depth[i] {
                        self.depth[i] = z;
                        wrote = true;
                        let light = w0 * l0 + w1 * l1 + w2 * l2;
                        self.color[i] = albedo.map(|c| c * light);
                    }
                }
            }
            if wrote {
                for ty in ty0..=ty1 {
                    self.tile_stale[ty * tiles_x + tx0..=ty * tiles_x + tx1].fill(true);
                }
            }
        }
    }
}

/// `v.floor().max(0.0) as usize`, without a call to `floorf` (x86_64's baseline has no rounding
/// instruction): for `v ≥ 0` the conversion truncates, which is the floor; below, both are 0.
#[inline(always)]
fn floor_non_negative(v: f32) -> usize {
    v.max(0.0) as usize
}

/// `v.ceil() as isize`, without a call to `ceilf`: the truncation, plus one where it is below `v`
/// (exact: an `f32` of magnitude 2²³ or more is an integer, and converts back unchanged; beyond
/// `isize`, both saturate).
#[inline(always)]
fn ceil_isize(v: f32) -> isize {
    let t = v as isize;
    if (t as f32) < v {
        t.saturating_add(1)
    } else {
        t
    }
}

/// How many triangles ahead [`Renderer::draw`] fetches corners.
const PREFETCH: usize = 16;

/// Hints the cache to load `*x` (nothing for `None`, or off x86_64).
#[inline(always)]
fn prefetch<T>(x: Option<&T>) {
    #[cfg(target_arch = "x86_64")]
    if let Some(x) = x {
        // SAFETY: a prefetch is only a hint, of the address of a live value; SSE is part of
        // x86_64.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                (x as *const T).cast::<i8>(),
            )
        };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// The farthest 1/depth of tile `(tx, ty)` (0 while a sample of it is empty).
fn tile_far(depth: &[f32], w: usize, h: usize, tx: usize, ty: usize) -> f32 {
    let mut far = f32::INFINITY;
    for y in ty * TILE..((ty + 1) * TILE).min(h) {
        let row = &depth[y * w + tx * TILE..y * w + ((tx + 1) * TILE).min(w)];
        far = row.iter().fold(far, |f, &d| f.min(d));
    }
    far
}

/// Encodes a picture as PNG with pinned settings (8-bit RGB, default compression, adaptive
/// filtering), so equal pictures give equal bytes.
pub fn encode_png(image: &Image) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, image.width, image.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Balanced);
        enc.set_filter(png::Filter::Adaptive);
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&image.rgb)?;
        writer.finish()?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::BoxModel;
    use crate::views::{EntityTable, FrameBuilder, View};

    #[test]
    fn the_srgb_steps_give_the_bytes_of_the_curve() {
        let table = srgb_table();
        let steps = &table.steps;
        let mut c = 0.0f32;
        // Every value near every step, and a dense sweep of [0, 1].
        for &t in steps.iter() {
            for x in [
                t,
                f32::from_bits(t.to_bits().saturating_sub(1)),
                f32::from_bits(t.to_bits() + 1),
            ] {
                assert_eq!(linear_to_srgb_fast(x, table), linear_to_srgb(x), "{x}");
            }
        }
        while c <= 1.0 {
            assert_eq!(linear_to_srgb_fast(c, table), linear_to_srgb(c), "{c}");
            c += 1.0 / 3_000_017.0;
        }
        for x in [-1.0, 2.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(linear_to_srgb_fast(x, table), linear_to_srgb(x), "{x}");
        }
    }

    #[test]
    fn the_bounds_round_as_floor_and_ceil() {
        let mut values = vec![
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1.5,
            -1.5,
            799.999,
            8_388_607.5,
            8_388_608.0,
            1e12,
            -1e12,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let mut x = -3000.0f32;
        while x < 3000.0 {
            values.push(x);
            x += 0.173;
        }
        for v in values {
            assert_eq!(floor_non_negative(v), v.floor().max(0.0) as usize, "{v}");
            assert_eq!(ceil_isize(v), v.ceil() as isize, "{v}");
        }
    }

    #[test]
    fn skipping_hidden_triangles_leaves_the_picture_unchanged() {
        // The topology view of a fully split block: most of its triangles are hidden.
        let block = BoxModel::new(8, 6, 4, 0.01);
        let entities =
            EntityTable::from_model(&block.model_masses(), block.entity_count()).unwrap();
        let mut b = FrameBuilder::new(View::Topology, block.edge);
        let mesh = b
            .build(
                &block.fully_split_faces(),
                &block.rest_positions(),
                &entities,
            )
            .unwrap()
            .clone();
        let options = RenderOptions {
            width: 320,
            height: 240,
            supersample: 2,
        };
        let culled = Renderer::new(options).render(&mesh);
        let mut all = Renderer::new(options);
        all.no_culling = true;
        assert!(culled == all.render(&mesh), "culling changed the picture");
        // Not a blank picture: the block covers part of it (the background is one colour a
        // row, and the framing leaves the first column to it).
        let covered = (0..culled.height)
            .flat_map(|y| (0..culled.width).map(move |x| (x, y)))
            .filter(|&(x, y)| culled.pixel(x, y) != culled.pixel(0, y))
            .count();
        assert!(covered > 10_000, "{covered}");
    }
}
