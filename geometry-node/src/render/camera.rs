//! The camera: a three-quarter view from above framing a bounding box, and the projection of a
//! point to the screen.

use super::vector::{V3, cross, dot, normalize, sub};

/// Camera looking at a mesh's bounding box.
#[derive(Debug, Clone, Copy)]
pub(super) struct Camera {
    /// Where the camera is.
    pub(super) eye: V3,
    /// Screen x, in world coordinates.
    right: V3,
    /// Screen up, in world coordinates.
    up: V3,
    /// The viewing direction.
    pub(super) forward: V3,
    /// Focal length, samples.
    focal: f32,
    /// Screen centre x, samples.
    centre_x: f32,
    /// Screen centre y, samples.
    centre_y: f32,
}

impl Camera {
    /// The camera that frames the box `lo..hi` in a picture of `width x height` samples.
    pub(super) fn framing(lo: V3, hi: V3, width: f32, height: f32) -> Self {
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
            centre_x: width / 2.0,
            centre_y: height / 2.0,
        }
    }

    /// Screen x, screen y (down), and 1/depth (0 behind the camera). `p` is finite, as every
    /// mesh position is ([`crate::mesh::Mesh::positions`]).
    pub(super) fn project(&self, p: V3) -> V3 {
        let q = sub(p, self.eye);
        let z = dot(q, self.forward);
        if z.is_nan() || z <= 1e-9 {
            return [0.0, 0.0, 0.0];
        }
        let inv = 1.0 / z;
        [
            self.centre_x + dot(q, self.right) * inv * self.focal,
            self.centre_y - dot(q, self.up) * inv * self.focal,
            inv,
        ]
    }
}
