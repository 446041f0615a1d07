//! Test and bench models, built exactly as the physics node publishes them, and a reference union
//! tracker that produces valid split events.
//!
//! Voxel models: entities in the given cell order (x-fastest for boxes), `MassId = 8·entity +
//! corner`, the union of a mass = the smallest mass id at its lattice node, rest position = the
//! lattice point times the edge length.

use common::ids::{EntityId, MassId, UnionId};
use common::lattice::{CORNER_OFFSETS, CORNERS, MAX_UNION_MASSES};
use common::payload::{CONTRACT_VERSION, ModelHeader, ModelMass, Position, SplitEvent};

/// A model message: header and masses.
#[derive(Debug, Clone)]
pub struct Model {
    /// The header.
    pub header: ModelHeader,
    /// The masses, indexed by [`MassId`].
    pub masses: Vec<ModelMass>,
}

/// A box of `nx × ny × nz` entities, x-fastest (`entity = i + nx·(j + ny·k)`).
pub fn box_model(nx: u32, ny: u32, nz: u32) -> Model {
    let mut cells = Vec::with_capacity((nx * ny * nz) as usize);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                cells.push([i, j, k]);
            }
        }
    }
    voxel_model(&cells, 1.0)
}

/// A model of one entity per cell, in the given order. Cells must be distinct.
pub fn voxel_model(cells: &[[u32; 3]], edge_length: f32) -> Model {
    let mut hi = [0u32; 3];
    for c in cells {
        for a in 0..3 {
            hi[a] = hi[a].max(c[a] + 2);
        }
    }
    let node_index = |p: [u32; 3]| (p[0] + hi[0] * (p[1] + hi[1] * p[2])) as usize;
    let nodes = (hi[0] as usize) * (hi[1] as usize) * (hi[2] as usize);
    let mut smallest = vec![u32::MAX; if cells.is_empty() { 0 } else { nodes }];
    let point = |cell: [u32; 3], corner: usize| {
        let o = CORNER_OFFSETS[corner];
        [
            cell[0] + o[0] as u32,
            cell[1] + o[1] as u32,
            cell[2] + o[2] as u32,
        ]
    };
    for (e, &cell) in cells.iter().enumerate() {
        for c in 0..CORNERS {
            let slot = &mut smallest[node_index(point(cell, c))];
            *slot = (*slot).min((CORNERS * e + c) as u32);
        }
    }
    let mut masses = Vec::with_capacity(cells.len() * CORNERS);
    for (e, &cell) in cells.iter().enumerate() {
        for c in 0..CORNERS {
            let p = point(cell, c);
            masses.push(ModelMass {
                rest: Position::new(
                    p[0] as f32 * edge_length,
                    p[1] as f32 * edge_length,
                    p[2] as f32 * edge_length,
                ),
                entity: EntityId(e as u32),
                corner: c as u32,
                initial_union: UnionId(smallest[node_index(p)]),
            });
        }
    }
    let mut union_count = 0;
    for (m, mm) in masses.iter().enumerate() {
        if mm.initial_union.index() == m {
            union_count += 1;
        }
    }
    Model {
        header: ModelHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: masses.len() as u32,
            entity_count: cells.len() as u32,
            union_count,
            time_step: 1.0 / 1050.0,
            steps_per_frame: 21,
            edge_length,
            ..Default::default()
        },
        masses,
    }
}

/// The reference Mass-union membership, independent of the G-map: splits unions into parts and
/// emits the matching [`SplitEvent`]s with consecutive sequence numbers.
#[derive(Debug, Clone)]
pub struct UnionTracker {
    unions: Vec<UnionId>,
    members: Vec<Vec<MassId>>,
    next_sequence: u64,
}

impl UnionTracker {
    /// The initial membership of a model.
    pub fn new(masses: &[ModelMass]) -> Self {
        let mut members = vec![Vec::new(); masses.len()];
        for (m, mm) in masses.iter().enumerate() {
            members[mm.initial_union.index()].push(MassId(m as u32));
        }
        Self {
            unions: masses.iter().map(|m| m.initial_union).collect(),
            members,
            next_sequence: 0,
        }
    }

    /// The union of every mass.
    pub fn unions(&self) -> &[UnionId] {
        &self.unions
    }

    /// The masses of a union, ascending (empty if `u` is not a union).
    pub fn members(&self, u: UnionId) -> &[MassId] {
        &self.members[u.index()]
    }

    /// Events emitted so far.
    pub fn split_events(&self) -> u64 {
        self.next_sequence
    }

    /// Unions with more than one mass, ascending.
    pub fn splittable(&self) -> Vec<UnionId> {
        (0..self.members.len())
            .filter(|&u| self.members[u].len() > 1)
            .map(|u| UnionId(u as u32))
            .collect()
    }

    /// Splits union `u`: mass `i` of the union (ascending) goes to the group `group(i)`. Returns the
    /// event, or `None` if the grouping leaves the union whole.
    pub fn split(
        &mut self,
        u: UnionId,
        step: u64,
        group: impl Fn(usize) -> u32,
    ) -> Option<SplitEvent> {
        let old = self.members[u.index()].clone();
        if old.len() < 2 || old.len() > MAX_UNION_MASSES {
            return None;
        }
        let mut ev = SplitEvent {
            sequence: self.next_sequence,
            step,
            union: u,
            mass_count: old.len() as u32,
            ..Default::default()
        };
        let mut seen: Vec<u32> = Vec::new();
        for (i, &m) in old.iter().enumerate() {
            let g = group(i);
            let part = match seen.iter().position(|&x| x == g) {
                Some(p) => p,
                None => {
                    seen.push(g);
                    seen.len() - 1
                }
            };
            ev.masses[i] = m;
            ev.parts[i] = part as u8;
        }
        if seen.len() < 2 {
            return None;
        }
        self.members[u.index()].clear();
        for (i, &m) in old.iter().enumerate() {
            let nu = ev.new_union_of(i);
            self.unions[m.index()] = nu;
            self.members[nu.index()].push(m);
        }
        self.next_sequence += 1;
        Some(ev)
    }

    /// Splits every union into single masses, ascending; returns the events.
    pub fn split_all(&mut self, step: u64) -> Vec<SplitEvent> {
        self.splittable()
            .into_iter()
            .filter_map(|u| self.split(u, step, |i| i as u32))
            .collect()
    }
}
