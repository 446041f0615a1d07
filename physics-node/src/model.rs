//! The static structure of a model: voxel grid → entities, masses, lattice nodes, duplets, sensors.
//!
//! Nothing here moves; [`crate::World`] owns the state that does. The layout is flat arrays in
//! compressed-sparse-row form (`*_start` offsets), built once.

use common::lattice::{CORNER_OFFSETS, CORNERS};

/// A voxel mask: which cells of an `nx × ny × nz` grid hold an entity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VoxelMask {
    size: [u32; 3],
    filled: Vec<bool>,
}

impl VoxelMask {
    /// A full box of `nx × ny × nz` entities.
    pub fn full(size: [u32; 3]) -> Self {
        let n = size.iter().map(|&s| s as usize).product();
        Self {
            size,
            filled: vec![true; n],
        }
    }

    /// Any shape: `filled(i, j, k)` says whether cell `(i, j, k)` holds an entity.
    pub fn from_fn(size: [u32; 3], mut filled: impl FnMut(u32, u32, u32) -> bool) -> Self {
        let mut cells = Vec::with_capacity(size.iter().map(|&s| s as usize).product());
        for k in 0..size[2] {
            for j in 0..size[1] {
                for i in 0..size[0] {
                    cells.push(filled(i, j, k));
                }
            }
        }
        Self {
            size,
            filled: cells,
        }
    }

    /// Grid size in cells.
    pub fn size(&self) -> [u32; 3] {
        self.size
    }

    /// Whether cell `(i, j, k)` holds an entity; cells outside the grid are empty.
    pub fn get(&self, i: i64, j: i64, k: i64) -> bool {
        let [nx, ny, nz] = self.size.map(i64::from);
        if i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz {
            return false;
        }
        self.filled[(i + nx * (j + ny * k)) as usize]
    }

    /// Removes cell `(i, j, k)` (no-op outside the grid).
    pub fn clear(&mut self, i: u32, j: u32, k: u32) {
        let [nx, ny, nz] = self.size;
        if i < nx && j < ny && k < nz {
            let idx = (i + nx * (j + ny * k)) as usize;
            self.filled[idx] = false;
        }
    }

    /// Number of filled cells (entities).
    pub fn count(&self) -> usize {
        self.filled.iter().filter(|&&f| f).count()
    }
}

/// Which pairs of entities at a lattice node are tied by duplets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DupletSet {
    /// Every pair of face-adjacent entities at the node (12 at an interior node). Default.
    #[default]
    FaceAdjacent,
    /// A spanning forest of the face-adjacent pairs (7 at an interior node: the paper's minimal set),
    /// chosen greedily in the canonical pair order (axis x, y, z; then slot order).
    Minimal,
}

/// Sentinel for "no entity / no mass" in slot tables.
pub(crate) const NONE: u32 = u32::MAX;

/// The static topology of a model.
#[derive(Debug, Clone)]
pub(crate) struct Structure {
    /// Cell `(i, j, k)` of every entity, in x-fastest grid order.
    pub entity_cells: Vec<[u32; 3]>,
    /// Lattice node coordinates of every node that holds at least one mass, x-fastest.
    pub node_coords: Vec<[u32; 3]>,
    /// CSR offsets into `slot_mass` per node (len = nodes + 1).
    pub node_start: Vec<u32>,
    /// Masses of each node, ascending (= slot order around the node).
    pub slot_mass: Vec<u32>,
    /// CSR offsets into the duplet arrays per node (len = nodes + 1).
    pub node_dup_start: Vec<u32>,
    /// Per duplet: the two node-local slot indices (into the node's `slot_mass` range).
    pub dup_slots: Vec<[u8; 2]>,
    /// Per duplet: the two sensor masses (see [`crate::World`] docs).
    pub dup_sensor: Vec<[u32; 2]>,
    /// Per duplet: axis (0, 1, 2) of the shared face's normal.
    pub dup_axis: Vec<u8>,
    /// Node of each mass.
    pub mass_node: Vec<u32>,
    /// Per entity: its neighbour across the +x, +y, +z face, or NONE.
    pub entity_next: Vec<[u32; 3]>,
    /// Per face slot `(entity·3 + axis)·4 + k`: the duplet at the node of the entity's `k`-th
    /// corner (ascending) on its +axis face, or NONE (no neighbour, or not in the minimal set).
    pub face_dup: Vec<u32>,
}

/// The corners of an entity on its +axis face, ascending: `FACE_PLUS[axis][k]`.
pub(crate) const FACE_PLUS: [[usize; 4]; 3] = [[1, 3, 5, 7], [2, 3, 6, 7], [4, 5, 6, 7]];

impl Structure {
    pub(crate) fn build(mask: &VoxelMask, duplets: DupletSet) -> Self {
        let [nx, ny, nz] = mask.size;
        // Entity id of every cell (NONE when empty), x-fastest.
        let mut cell_entity = vec![NONE; mask.filled.len()];
        let mut entity_cells = Vec::with_capacity(mask.count());
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let idx = (i + nx * (j + ny * k)) as usize;
                    if mask.filled[idx] {
                        cell_entity[idx] = entity_cells.len() as u32;
                        entity_cells.push([i, j, k]);
                    }
                }
            }
        }
        let entity_at = |i: i64, j: i64, k: i64| -> u32 {
            if mask.get(i, j, k) {
                cell_entity[(i + nx as i64 * (j + ny as i64 * k)) as usize]
            } else {
                NONE
            }
        };
        let masses = entity_cells.len() * CORNERS;
        let mut node_coords = Vec::new();
        let mut node_start = vec![0u32];
        let mut slot_mass = Vec::with_capacity(masses);
        let mut node_dup_start = vec![0u32];
        let mut dup_slots = Vec::new();
        let mut dup_sensor = Vec::new();
        let mut dup_axis = Vec::new();
        let mut mass_node = vec![NONE; masses];
        let mut face_dup = vec![NONE; entity_cells.len() * 12];
        for kk in 0..=nz as i64 {
            for jj in 0..=ny as i64 {
                for ii in 0..=nx as i64 {
                    // The 8 cells around node (ii, jj, kk): slot s = dx + 2dy + 4dz, cell
                    // (ii-1+dx, jj-1+dy, kk-1+dz); that entity touches the node with corner 7 - s.
                    let mut ent = [NONE; 8];
                    for (s, e) in ent.iter_mut().enumerate() {
                        let [dx, dy, dz] = CORNER_OFFSETS[s].map(i64::from);
                        *e = entity_at(ii - 1 + dx, jj - 1 + dy, kk - 1 + dz);
                    }
                    if ent.iter().all(|&e| e == NONE) {
                        continue;
                    }
                    let node = node_coords.len() as u32;
                    node_coords.push([ii as u32, jj as u32, kk as u32]);
                    // Local index of each present slot (ascending slot = ascending entity = ascending mass).
                    let mut local = [NONE; 8];
                    for s in 0..8 {
                        if ent[s] != NONE {
                            local[s] = (slot_mass.len() as u32) - node_start[node as usize];
                            let m = ent[s] * 8 + (7 - s as u32);
                            slot_mass.push(m);
                            mass_node[m as usize] = node;
                        }
                    }
                    node_start.push(slot_mass.len() as u32);
                    // Candidate duplets in canonical order: axis, then slot with the axis bit clear.
                    let mut forest = [0u8, 1, 2, 3, 4, 5, 6, 7];
                    fn find(f: &mut [u8; 8], mut a: u8) -> u8 {
                        while f[a as usize] != a {
                            f[a as usize] = f[f[a as usize] as usize];
                            a = f[a as usize];
                        }
                        a
                    }
                    for axis in 0..3usize {
                        let bit = 1usize << axis;
                        for s in 0..8usize {
                            if s & bit != 0 {
                                continue;
                            }
                            let t = s | bit;
                            if ent[s] == NONE || ent[t] == NONE {
                                continue;
                            }
                            if duplets == DupletSet::Minimal {
                                let (ra, rb) =
                                    (find(&mut forest, s as u8), find(&mut forest, t as u8));
                                if ra == rb {
                                    continue;
                                }
                                forest[ra as usize] = rb;
                            }
                            // A (slot s) is on the negative side of the shared face; its corner at
                            // the node has the axis bit set, so its sensor mass is that corner with
                            // the bit cleared: one lattice step away from the node, across A, along
                            // the face normal. B's is symmetric, one step along +axis.
                            let ca = 7 - s as u32;
                            let cb = 7 - t as u32;
                            let p = ent[s] * 8 + (ca ^ bit as u32);
                            let q = ent[t] * 8 + (cb ^ bit as u32);
                            let k = FACE_PLUS[axis]
                                .iter()
                                .position(|&c| c == ca as usize)
                                .unwrap_or(0);
                            face_dup[(ent[s] as usize * 3 + axis) * 4 + k] = dup_slots.len() as u32;
                            dup_slots.push([local[s] as u8, local[t] as u8]);
                            dup_sensor.push([p, q]);
                            dup_axis.push(axis as u8);
                        }
                    }
                    node_dup_start.push(dup_slots.len() as u32);
                }
            }
        }
        let entity_next = entity_cells
            .iter()
            .map(|&[i, j, k]| {
                let [i, j, k] = [i, j, k].map(i64::from);
                [
                    entity_at(i + 1, j, k),
                    entity_at(i, j + 1, k),
                    entity_at(i, j, k + 1),
                ]
            })
            .collect();
        Self {
            face_dup,
            entity_next,
            entity_cells,
            node_coords,
            node_start,
            slot_mass,
            node_dup_start,
            dup_slots,
            dup_sensor,
            dup_axis,
            mass_node,
        }
    }

    pub(crate) fn node_count(&self) -> usize {
        self.node_coords.len()
    }
}

/// Connected components of a node's masses through its active duplets.
///
/// `slots` masses (at most 8) are linked by the `pairs` (node-local slot indices) for which `active`
/// holds. Returns the component label of each slot, numbered by first appearance in slot order, so
/// label 0 holds slot 0 (the node's smallest mass), and the number of components.
pub fn node_components(
    slots: usize,
    pairs: &[[u8; 2]],
    mut active: impl FnMut(usize) -> bool,
) -> ([u8; 8], usize) {
    let mut parent = [0u8, 1, 2, 3, 4, 5, 6, 7];
    fn find(p: &mut [u8; 8], mut a: u8) -> u8 {
        while p[a as usize] != a {
            p[a as usize] = p[p[a as usize] as usize];
            a = p[a as usize];
        }
        a
    }
    for (d, &[a, b]) in pairs.iter().enumerate() {
        if active(d) {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                // Keep the smaller slot as root: cosmetic, labels are renumbered below.
                let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                parent[hi as usize] = lo;
            }
        }
    }
    let mut labels = [0u8; 8];
    let mut root_label = [u8::MAX; 8];
    let mut count = 0u8;
    for s in 0..slots.min(8) {
        let r = find(&mut parent, s as u8) as usize;
        if root_label[r] == u8::MAX {
            root_label[r] = count;
            count += 1;
        }
        labels[s] = root_label[r];
    }
    (labels, count as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interior_node_has_8_masses_and_12_or_7_duplets() {
        let mask = VoxelMask::full([2, 2, 2]);
        let s = Structure::build(&mask, DupletSet::FaceAdjacent);
        assert_eq!(s.node_count(), 27);
        let centre = s.node_coords.iter().position(|&c| c == [1, 1, 1]).unwrap();
        let r = s.node_start[centre] as usize..s.node_start[centre + 1] as usize;
        assert_eq!(r.len(), 8);
        let d = s.node_dup_start[centre + 1] - s.node_dup_start[centre];
        assert_eq!(d, 12);
        // Masses ascending, and each is the corner of its entity that touches the node.
        let masses = &s.slot_mass[r];
        assert!(masses.windows(2).all(|w| w[0] < w[1]));
        for (e, &m) in masses.iter().enumerate() {
            assert_eq!(m, e as u32 * 8 + 7 - e as u32);
        }
        let s = Structure::build(&mask, DupletSet::Minimal);
        let d = s.node_dup_start[centre + 1] - s.node_dup_start[centre];
        assert_eq!(d, 7);
    }

    #[test]
    fn sensor_masses_are_one_step_across_each_entity_along_the_normal() {
        let mask = VoxelMask::full([3, 3, 3]);
        let s = Structure::build(&mask, DupletSet::FaceAdjacent);
        let edge = 1.0f64;
        let pos = |m: u32| {
            let e = (m / 8) as usize;
            let c = CORNER_OFFSETS[(m % 8) as usize];
            let cell = s.entity_cells[e];
            [0, 1, 2].map(|a| (cell[a] + c[a] as u32) as f64 * edge)
        };
        for n in 0..s.node_count() {
            let node = s.node_coords[n].map(|v| v as f64);
            for d in s.node_dup_start[n] as usize..s.node_dup_start[n + 1] as usize {
                let axis = s.dup_axis[d] as usize;
                let [p, q] = s.dup_sensor[d].map(pos);
                for a in 0..3 {
                    let (ep, eq) = if a == axis { (-1.0, 1.0) } else { (0.0, 0.0) };
                    assert_eq!(p[a] - node[a], ep);
                    assert_eq!(q[a] - node[a], eq);
                }
                // The sensor masses are not in the duplet's union (they sit at other nodes).
                assert_ne!(s.mass_node[s.dup_sensor[d][0] as usize], n as u32);
                assert_ne!(s.mass_node[s.dup_sensor[d][1] as usize], n as u32);
            }
        }
    }

    #[test]
    fn face_slots_name_the_duplets_of_each_shared_face() {
        let mask = VoxelMask::from_fn([3, 3, 2], |i, j, k| (i + j + k) % 5 != 0);
        for set in [DupletSet::FaceAdjacent, DupletSet::Minimal] {
            let s = Structure::build(&mask, set);
            let mut seen = vec![false; s.dup_slots.len()];
            for e in 0..s.entity_cells.len() {
                for axis in 0..3 {
                    for k in 0..4 {
                        let d = s.face_dup[(e * 3 + axis) * 4 + k];
                        if d == NONE {
                            continue;
                        }
                        let d = d as usize;
                        assert!(!seen[d]);
                        seen[d] = true;
                        let c = FACE_PLUS[axis][k];
                        let b = s.entity_next[e][axis] as usize;
                        assert_eq!(s.dup_axis[d] as usize, axis);
                        assert_eq!(
                            s.dup_sensor[d],
                            [(e * 8 + (c ^ (1 << axis))) as u32, (b * 8 + c) as u32]
                        );
                    }
                }
            }
            assert!(seen.iter().all(|&x| x), "every duplet has a face slot");
        }
    }

    #[test]
    fn masks_skip_empty_voxels_in_x_fastest_order() {
        let mask = VoxelMask::from_fn([3, 2, 1], |i, j, _| !(i == 1 && j == 0));
        let s = Structure::build(&mask, DupletSet::FaceAdjacent);
        assert_eq!(
            s.entity_cells,
            vec![[0, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]]
        );
        assert!(s.mass_node.iter().all(|&n| n != NONE));
    }

    /// Reference: components by repeated relaxation, labels by first appearance.
    fn brute_components(slots: usize, pairs: &[[u8; 2]], active: &[bool]) -> Vec<u8> {
        let mut comp: Vec<usize> = (0..slots).collect();
        loop {
            let mut changed = false;
            for (d, &[a, b]) in pairs.iter().enumerate() {
                if active[d] {
                    let m = comp[a as usize].min(comp[b as usize]);
                    for x in [a as usize, b as usize] {
                        if comp[x] != m {
                            comp[x] = m;
                            changed = true;
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let mut seen: Vec<usize> = Vec::new();
        comp.iter()
            .map(|c| match seen.iter().position(|s| s == c) {
                Some(p) => p as u8,
                None => {
                    seen.push(*c);
                    (seen.len() - 1) as u8
                }
            })
            .collect()
    }

    #[test]
    fn every_cut_pattern_of_an_interior_node_gives_the_right_components() {
        let mask = VoxelMask::full([2, 2, 2]);
        let s = Structure::build(&mask, DupletSet::FaceAdjacent);
        let n = s.node_coords.iter().position(|&c| c == [1, 1, 1]).unwrap();
        let pairs = &s.dup_slots[s.node_dup_start[n] as usize..s.node_dup_start[n + 1] as usize];
        assert_eq!(pairs.len(), 12);
        for pattern in 0u32..(1 << 12) {
            let active: Vec<bool> = (0..12).map(|d| pattern & (1 << d) != 0).collect();
            let (labels, count) = node_components(8, pairs, |d| active[d]);
            let expected = brute_components(8, pairs, &active);
            assert_eq!(&labels[..8], &expected[..], "pattern {pattern:012b}");
            assert_eq!(count, *expected.iter().max().unwrap() as usize + 1);
        }
    }
}
