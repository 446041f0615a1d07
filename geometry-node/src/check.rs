//! Mesh checks: closed surfaces and enclosed volumes, per fragment.

use crate::mesh::{FragmentRange, Mesh};

/// The first edge (vertex indices) of the fragment's triangles that is not used as many times in
/// each direction, if any. `None` means the fragment's surface is closed and consistently
/// oriented, with vertices identified by topological vertex (as [`crate::affectation::Affectation`] welds
/// them). That is what a geometry-view fragment promises.
///
/// Most edges are used once each way (two triangles of opposite orientation). An edge used k > 1
/// times each way is where k sheets of the surface meet: two volumes of the fragment that touch
/// along the edge without a face between them, as where a crack reaches the exterior, or two cracks
/// meet, while the masses at the edge's ends are still united. The edge is then k edges of the
/// G-map (the α3-free faces around it pair up through the sewn volumes), but the frame's faces name
/// only vertices, so at the mesh level it is one edge. Welding by position instead would also merge
/// vertices that are distinct in topology (pinches), and see more of these.
pub fn open_edge(mesh: &Mesh, fragment: &FragmentRange) -> Option<(u32, u32)> {
    edge_fault(mesh, fragment).map(|e| (e.a, e.b))
}

/// An edge of [`open_edge`], with how many triangles use it in each direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeUses {
    /// Smaller vertex index.
    pub a: u32,
    /// Larger vertex index.
    pub b: u32,
    /// Triangles going from `a` to `b`.
    pub forward: u32,
    /// Triangles going from `b` to `a`.
    pub backward: u32,
}

/// The first edge of [`open_edge`] with its uses.
pub fn edge_fault(mesh: &Mesh, fragment: &FragmentRange) -> Option<EdgeUses> {
    let mut edges: Vec<(u32, u32, bool)> = Vec::with_capacity(fragment.triangle_count as usize * 3);
    for t in &mesh.triangles[fragment.triangles()] {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            edges.push((a.min(b), a.max(b), a < b));
        }
    }
    edges.sort_unstable();
    edges
        .chunk_by(|x, y| x.0 == y.0 && x.1 == y.1)
        .map(|run| EdgeUses {
            a: run[0].0,
            b: run[0].1,
            forward: run.iter().filter(|e| e.2).count() as u32,
            backward: run.iter().filter(|e| !e.2).count() as u32,
        })
        .find(|e| e.forward != e.backward)
}

/// What is wrong with a fragment's surface ([`surface_fault`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SurfaceFault {
    /// A triangle indexes a vertex outside the fragment's range.
    Foreign,
    /// An edge not used as many times in each direction ([`open_edge`]).
    Edge(EdgeUses),
    /// The enclosed volume is not positive (the surface faces inwards, or encloses nothing).
    Volume(f64),
}

impl core::fmt::Display for SurfaceFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Foreign => write!(f, "a triangle indexes a vertex of another fragment"),
            Self::Edge(e) => write!(
                f,
                "edge ({}, {}) is used by {} triangle(s) one way and {} the other: expected as many each way (a closed, consistently oriented surface)",
                e.a, e.b, e.forward, e.backward
            ),
            Self::Volume(v) => write!(f, "encloses {v:e} m³: expected a positive volume"),
        }
    }
}

/// Checks everything a geometry-view fragment promises: self-contained, closed and consistently
/// oriented by topological vertex ([`open_edge`]), enclosing a positive volume.
pub fn surface_fault(mesh: &Mesh, fragment: &FragmentRange) -> Option<SurfaceFault> {
    if !fragment_is_self_contained(mesh, fragment) {
        return Some(SurfaceFault::Foreign);
    }
    if let Some(e) = edge_fault(mesh, fragment) {
        return Some(SurfaceFault::Edge(e));
    }
    let v = volume(mesh, fragment);
    (v <= 0.0 || !v.is_finite()).then_some(SurfaceFault::Volume(v))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A tetrahedron's four outward triangles on vertices `base..base + 4`.
    fn tetrahedron(base: u32) -> Vec<[u32; 3]> {
        let [a, b, c, d] = [base, base + 1, base + 2, base + 3];
        vec![[a, c, b], [a, b, d], [b, c, d], [c, a, d]]
    }

    fn mesh(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> (Mesh, FragmentRange) {
        let range = FragmentRange {
            fragment: common::ids::FragmentId(0),
            vertex_start: 0,
            vertex_count: positions.len() as u32,
            triangle_start: 0,
            triangle_count: triangles.len() as u32,
        };
        let m = Mesh {
            positions,
            classes: vec![0; triangles.len()],
            triangles,
            fragments: vec![range],
            face_count: 0,
            closed_cells: false,
        };
        (m, range)
    }

    const CORNERS: [[f32; 3]; 4] = [[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.]];

    #[test]
    fn a_closed_outward_surface_passes_and_every_defect_is_named() {
        let (m, f) = mesh(CORNERS.to_vec(), tetrahedron(0));
        assert_eq!(surface_fault(&m, &f), None);
        assert!((volume(&m, &f) - 1.0 / 6.0).abs() < 1e-12);
        // A hole.
        let (m, f) = mesh(CORNERS.to_vec(), tetrahedron(0)[1..].to_vec());
        assert!(matches!(surface_fault(&m, &f), Some(SurfaceFault::Edge(_))));
        // One triangle turned over: its edges go the same way as their neighbours'.
        let mut t = tetrahedron(0);
        t[0].swap(1, 2);
        let (m, f) = mesh(CORNERS.to_vec(), t);
        assert!(matches!(
            surface_fault(&m, &f),
            Some(SurfaceFault::Edge(
                EdgeUses { forward: 2, .. } | EdgeUses { backward: 2, .. }
            ))
        ));
        // All turned over: closed and consistent, but facing inwards.
        let t: Vec<[u32; 3]> = tetrahedron(0).iter().map(|t| [t[0], t[2], t[1]]).collect();
        let (m, f) = mesh(CORNERS.to_vec(), t);
        assert!(matches!(surface_fault(&m, &f), Some(SurfaceFault::Volume(v)) if v < 0.0));
        // A triangle of another fragment's vertex.
        let mut t = tetrahedron(0);
        t[0][0] = 7;
        let (m, f) = mesh(CORNERS.to_vec(), t);
        assert_eq!(surface_fault(&m, &f), Some(SurfaceFault::Foreign));
    }

    #[test]
    fn two_volumes_meeting_along_an_edge_pass_with_that_edge_used_twice_each_way() {
        // Two tetrahedra sharing the vertices 0 and 1 (the edge between them) and nothing else.
        let mut positions = CORNERS.to_vec();
        positions.extend([[0., -1., 0.], [0., 0., -1.]]);
        let mut t = tetrahedron(0);
        // The second: vertices 0, 1, 4, 5 in the first's pattern (the same handedness: outward).
        t.extend([[0, 4, 1], [0, 1, 5], [1, 4, 5], [4, 0, 5]]);
        let (m, f) = mesh(positions, t);
        assert_eq!(surface_fault(&m, &f), None);
        assert!(volume(&m, &f) > 0.0);
    }
}
