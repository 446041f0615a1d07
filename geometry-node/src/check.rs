//! Mesh checks: closed surfaces and enclosed volumes, per fragment.

use crate::mesh::{FragmentRange, Mesh};

/// Whether every edge of the fragment's triangles is used by an even number of its triangles and,
/// for a consistently oriented surface, as often in each direction. Returns the first offending
/// edge (vertex indices) if not.
pub fn open_edge(mesh: &Mesh, fragment: &FragmentRange) -> Option<(u32, u32)> {
    let mut edges: Vec<(u32, u32, i32)> = Vec::with_capacity(fragment.triangle_count as usize * 3);
    for t in &mesh.triangles[fragment.triangles()] {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a < b {
                edges.push((a, b, 1));
            } else {
                edges.push((b, a, -1));
            }
        }
    }
    edges.sort_unstable();
    let mut i = 0;
    while i < edges.len() {
        let (a, b) = (edges[i].0, edges[i].1);
        let mut uses = 0;
        let mut balance = 0;
        while i < edges.len() && edges[i].0 == a && edges[i].1 == b {
            uses += 1;
            balance += edges[i].2;
            i += 1;
        }
        if uses % 2 != 0 || balance != 0 {
            return Some((a, b));
        }
    }
    None
}

/// The signed volume the fragment's triangles enclose (positive when they face outwards), cubic
/// metres, accumulated in f64.
pub fn volume(mesh: &Mesh, fragment: &FragmentRange) -> f64 {
    let p = |i: u32| mesh.positions[i as usize].map(f64::from);
    let mut v = 0.0;
    for t in &mesh.triangles[fragment.triangles()] {
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let cross = [
            b[1] * c[2] - b[2] * c[1],
            b[2] * c[0] - b[0] * c[2],
            b[0] * c[1] - b[1] * c[0],
        ];
        v += a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2];
    }
    v / 6.0
}

/// Whether no triangle of a fragment indexes a vertex outside the fragment's range.
pub fn fragment_is_self_contained(mesh: &Mesh, fragment: &FragmentRange) -> bool {
    let r = fragment.vertices();
    mesh.triangles[fragment.triangles()]
        .iter()
        .all(|t| t.iter().all(|&i| r.contains(&(i as usize))))
}
