//! The rasterizer: Gouraud-shaded, two-sided, z-buffered triangles drawn nearest first into the
//! sample buffers, passing over the triangles hidden behind what each depth tile already holds.

use super::camera::Camera;
use super::vector::{V3, cross, dot, normalize, sub};
use crate::mesh::{FaceClass, Mesh};

/// The sample buffers and the per-picture scratch of the rasterizer, kept between pictures.
#[derive(Debug, Default)]
pub(super) struct Raster {
    /// Colour of every sample, linear RGB, rows top to bottom.
    pub(super) color: Vec<[f32; 3]>,
    /// 1/depth of every sample (0: empty).
    pub(super) depth: Vec<f32>,
    /// Every vertex projected: screen x, screen y, 1/depth (0 behind the camera).
    pub(super) projected: Vec<[f32; 3]>,
    /// Area-weighted vertex normals.
    normals: Vec<[f32; 3]>,
    /// Triangles, nearest first: `(!bits of the nearest 1/depth, triangle)`.
    order: Vec<(u32, u32)>,
    /// Per tile of [`TILE`]² samples: the farthest 1/depth written in it (0 where a sample is
    /// still empty), and whether writes since made it stale.
    tile_far: Vec<f32>,
    tile_stale: Vec<bool>,
    /// Visit every triangle's samples, hidden or not (tests: the same picture).
    pub(super) no_culling: bool,
}

/// Side of a depth tile, samples.
const TILE: usize = 8;

/// Samples of a row whose coverage is computed at once.
const LANES: usize = 4;

impl Raster {
    /// Draws the triangles of `mesh` (its vertices in [`Raster::projected`]) into the `w x h`
    /// samples.
    pub(super) fn draw(&mut self, mesh: &Mesh, cam: &Camera, w: usize, h: usize) {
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
            // On closed cells a triangle seen from behind (the ones drawn flipped below) is
            // never the first surface along a ray: pass over it before it is sorted.
            if mesh.closed_cells {
                let [a, b, c] = tri.map(|i| mesh.positions[i as usize]);
                if dot(cross(sub(b, a), sub(c, a)), sub(a, cam.eye)) > 0.0 {
                    continue;
                }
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
                // LANES samples of the row at a time: each sample's arithmetic exactly as one
                // by one (so the same picture), in plain loops over arrays that the compiler
                // turns into vector instructions; the depth test and writes per covered sample.
                let mut x = x0;
                while x <= x1 {
                    let mut w0 = [0.0f32; LANES];
                    let mut w1 = [0.0f32; LANES];
                    let mut w2 = [0.0f32; LANES];
                    let mut z = [0.0f32; LANES];
                    let mut inside = [false; LANES];
                    // Exact: whole numbers and halves far below 2²⁴.
                    let px0 = x as f32 + 0.5;
                    for l in 0..LANES {
                        let px = px0 + l as f32;
                        w0[l] = ((p2[0] - p1[0]) * (py - p1[1]) - (p2[1] - p1[1]) * (px - p1[0]))
                            * inv_area;
                        w1[l] = ((p0[0] - p2[0]) * (py - p2[1]) - (p0[1] - p2[1]) * (px - p2[0]))
                            * inv_area;
                        w2[l] = 1.0 - w0[l] - w1[l];
                        z[l] = w0[l] * p0[2] + w1[l] * p1[2] + w2[l] * p2[2];
                        inside[l] = w0[l] >= 0.0 && w1[l] >= 0.0 && w2[l] >= 0.0;
                    }
                    let lanes = (x1 + 1 - x).min(LANES);
                    for l in 0..lanes {
                        let i = y * w + x + l;
                        if !inside[l] || z[l] <= self.depth[i] {
                            continue;
                        }
                        self.depth[i] = z[l];
                        wrote = true;
                        let light = w0[l] * l0 + w1[l] * l1 + w2[l] * l2;
                        self.color[i] = albedo.map(|c| c * light);
                    }
                    x += LANES;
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
pub(super) fn floor_non_negative(v: f32) -> usize {
    v.max(0.0) as usize
}

/// `v.ceil() as isize`, without a call to `ceilf`: the truncation, plus one where it is below `v`
/// (exact: an `f32` of magnitude 2²³ or more is an integer, and converts back unchanged; beyond
/// `isize`, both saturate).
#[inline(always)]
pub(super) fn ceil_isize(v: f32) -> isize {
    let t = v as isize;
    if (t as f32) < v {
        t.saturating_add(1)
    } else {
        t
    }
}

/// How many triangles ahead [`Raster::draw`] fetches corners.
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
    // A smallest per column, then the smallest of those: a vector minimum per row instead of a
    // chain of 64 dependent ones. The same value in any order, since no depth is NaN (0, or a
    // nearer positive 1/depth written over it).
    let (x0, x1) = (tx * TILE, ((tx + 1) * TILE).min(w));
    let mut columns = [f32::INFINITY; TILE];
    for y in ty * TILE..((ty + 1) * TILE).min(h) {
        for (c, &d) in columns.iter_mut().zip(&depth[y * w + x0..y * w + x1]) {
            *c = if d < *c { d } else { *c };
        }
    }
    columns
        .iter()
        .fold(f32::INFINITY, |f, &c| if c < f { c } else { f })
}
