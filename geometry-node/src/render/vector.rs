//! The three-component vector arithmetic of the camera and the rasterizer, on `[f32; 3]` (f32
//! operations in a fixed order: the pictures' bytes depend on it).

/// A point or a direction.
pub(super) type V3 = [f32; 3];

/// `a - b`.
pub(super) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// The dot product.
pub(super) fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// The cross product.
pub(super) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// `a` scaled to length 1 (unchanged if it is zero).
pub(super) fn normalize(a: V3) -> V3 {
    let l = dot(a, a).sqrt();
    if l > 0.0 { a.map(|c| c / l) } else { a }
}
