//! Reading a [`World`]: counts, positions, velocities, unions, duplets, fragments, and the model
//! as the streams publish it.

use super::state::{PhysicsCounters, PlainParts, World, slot_of};
use crate::kernel::GUARD;
use crate::model::NONE;
use crate::params::dot;
use common::ids::{EntityId, MassId, UnionId};
use common::lattice::CORNERS;
use common::payload::{CONTRACT_VERSION, ModelHeader, ModelMass, Position};

impl World {
    /// What [`crate::yardstick::PlainLoop`] copies besides the public state, or `None` with a ground
    /// plane or clamps (which it does not model).
    pub(crate) fn plain_parts(&self) -> Option<PlainParts<'_>> {
        if self.ground.is_some() || !self.clamps.is_empty() {
            return None;
        }
        Some(PlainParts {
            structure: &self.structure,
            springs: self.springs,
            gravity: self.gravity,
            trip2: (0..self.dup_trip2.len())
                .map(|d| {
                    if self.dup_active[d] {
                        self.dup_trip2[d]
                    } else {
                        f64::INFINITY
                    }
                })
                .collect(),
        })
    }

    /// Index of mass `m`'s union's x state (y at `+row`, z at `+2·row`), and its node's pencil and
    /// x index.
    #[inline]
    fn state_of(&self, m: usize) -> (usize, usize, usize) {
        let key = self.node_key[self.structure.mass_node[m] as usize] as usize;
        let (pencil, x) = self.grid.key_node(key);
        let pl = self.planes[self.grid.slot_row(pencil, slot_of(m as u32)) + x];
        (self.grid.state(usize::from(pl), pencil, 0) + x, pencil, x)
    }

    /// `u` (displacement from rest) and `v` (last step's displacement) of mass `m`'s union.
    fn uv(&self, m: usize) -> ([f32; 3], [f32; 3]) {
        let (s, _, _) = self.state_of(m);
        let r = self.grid.row_len;
        (
            [self.u[s], self.u[s + r], self.u[s + 2 * r]],
            [self.v[s], self.v[s + r], self.v[s + 2 * r]],
        )
    }

    // ---- read access ----

    /// Counters.
    pub fn counters(&self) -> PhysicsCounters {
        self.counters
    }

    /// Number of masses.
    pub fn mass_count(&self) -> usize {
        self.masses
    }

    /// Number of entities.
    pub fn entity_count(&self) -> usize {
        self.structure.entity_cells.len()
    }

    /// Number of lattice nodes holding masses.
    pub fn node_count(&self) -> usize {
        self.structure.node_count()
    }

    /// Number of duplets.
    pub fn duplet_count(&self) -> usize {
        self.structure.dup_slots.len()
    }

    /// Physics step, seconds.
    pub fn time_step(&self) -> f64 {
        self.time_step
    }

    /// Frame period, steps.
    pub fn steps_per_frame(&self) -> u32 {
        self.steps_per_frame
    }

    /// Simulated time of the current state, seconds.
    pub fn time(&self) -> f64 {
        self.counters.step as f64 * self.time_step
    }

    /// Position of mass `m` at the current step (its rest position plus its union's
    /// displacement), metres.
    pub fn position(&self, m: usize) -> [f64; 3] {
        let (u, _) = self.uv(m);
        let r = self.rest[m];
        [0, 1, 2].map(|a| r[a] + f64::from(u[a]))
    }

    /// Position of mass `m` at the previous step (`x[n] − v`), metres.
    pub fn previous_position(&self, m: usize) -> [f64; 3] {
        let (u, v) = self.uv(m);
        let r = self.rest[m];
        [0, 1, 2].map(|a| r[a] + (f64::from(u[a]) - f64::from(v[a])))
    }

    /// Position of mass `m` at the current step as published (f32: the rest coordinate in f32
    /// plus the displacement, as the kernel writes it).
    #[inline]
    pub fn position_f32(&self, m: usize) -> Position {
        let (s, pencil, x) = self.state_of(m);
        let r = self.grid.row_len;
        let rest = self.rest_pencil[pencil];
        Position::new(
            self.rest_x[GUARD + x] + self.u[s],
            rest[1] + self.u[s + r],
            rest[2] + self.u[s + 2 * r],
        )
    }

    /// The state of mass `m`'s union as the kernel holds it: displacement from rest and
    /// displacement over the last step (f32), metres.
    pub fn displacements(&self, m: usize) -> ([f32; 3], [f32; 3]) {
        self.uv(m)
    }

    /// Writes every mass's position (f32) into `out` (`out.len()` must be the mass count).
    pub fn write_positions(&self, out: &mut [Position]) {
        for (m, o) in out.iter_mut().enumerate().take(self.masses) {
            *o = self.position_f32(m);
        }
    }

    /// Velocity of mass `m` (backward difference over the last step), m/s.
    pub fn velocity(&self, m: usize) -> [f64; 3] {
        let (_, v) = self.uv(m);
        v.map(|c| f64::from(c) / self.time_step)
    }

    /// Inertia of mass `m`, kg.
    pub fn mass(&self, m: usize) -> f64 {
        self.mass[m]
    }

    /// Rest position of mass `m`.
    pub fn rest_position(&self, m: usize) -> [f64; 3] {
        self.rest[m]
    }

    /// The lattice node (index into the node table) that mass `m` sits at.
    pub fn node_of(&self, m: usize) -> usize {
        self.structure.mass_node[m] as usize
    }

    /// Lattice cell `(i, j, k)` of entity `e`.
    pub fn entity_cell(&self, e: usize) -> [u32; 3] {
        self.structure.entity_cells[e]
    }

    /// The union of every mass (its smallest mass id), indexed by mass.
    pub fn union_ids(&self) -> &[UnionId] {
        &self.union_of
    }

    /// Whether the face between entity `e` and its neighbour across `+axis` is still "sewn": at all 4
    /// of its corners the two entities' masses share a union (the topology node's rule). `None` when
    /// there is no neighbour.
    pub fn face_sewn(&self, e: usize, axis: usize) -> Option<bool> {
        let b = self.structure.entity_next[e][axis];
        if b == NONE {
            return None;
        }
        let bit = 1usize << axis;
        Some((0..CORNERS).filter(|c| c & bit != 0).all(|c| {
            self.union_of[e * CORNERS + c] == self.union_of[b as usize * CORNERS + (c ^ bit)]
        }))
    }

    /// The fragments: connected components of entities through sewn faces. Returns the fragment
    /// (its smallest entity id) of every entity. O(entities): for statistics, not per step.
    pub fn fragments(&self) -> Vec<u32> {
        let n = self.entity_count();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(p: &mut [u32], mut a: u32) -> u32 {
            while p[a as usize] != a {
                p[a as usize] = p[p[a as usize] as usize];
                a = p[a as usize];
            }
            a
        }
        for e in 0..n {
            for axis in 0..3 {
                if self.face_sewn(e, axis) == Some(true) {
                    let b = self.structure.entity_next[e][axis];
                    let (ra, rb) = (find(&mut parent, e as u32), find(&mut parent, b));
                    if ra != rb {
                        parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
            }
        }
        (0..n as u32).map(|e| find(&mut parent, e)).collect()
    }

    /// Total momentum `Σ m·v`, kg·m/s.
    pub fn momentum(&self) -> [f64; 3] {
        let mut p = [0.0; 3];
        for m in 0..self.masses {
            let v = self.velocity(m);
            for a in 0..3 {
                p[a] += self.mass[m] * v[a];
            }
        }
        p
    }

    /// Kinetic energy `Σ ½·m·|v|²` (equal to the unions' energy, since a union's masses share one
    /// velocity), joules. O(masses): call it at a low rate.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for m in 0..self.masses {
            let v = self.velocity(m);
            e += 0.5 * self.mass[m] * dot(v, v);
        }
        e
    }

    /// Whether duplet `d` is still active.
    pub fn duplet_active(&self, d: usize) -> bool {
        self.dup_active[d]
    }

    /// Rest position of the node of duplet `d` (where the duplet ties its union).
    pub fn duplet_position(&self, d: usize) -> [f64; 3] {
        let n = self
            .structure
            .node_dup_start
            .partition_point(|&start| start as usize <= d)
            - 1;
        self.node_rest[n]
    }

    /// The elongation threshold ε of duplet `d` (see [`crate::params::ThresholdField`]).
    pub fn duplet_strain(&self, d: usize) -> f64 {
        f64::from(self.dup_strain[d])
    }

    /// The two sensor masses of duplet `d`.
    pub fn duplet_sensor(&self, d: usize) -> [MassId; 2] {
        self.structure.dup_sensor[d].map(MassId)
    }

    /// Axis (0 = x, 1 = y, 2 = z) of the shared face normal of duplet `d`.
    pub fn duplet_axis(&self, d: usize) -> usize {
        usize::from(self.structure.dup_axis[d])
    }

    /// The model message's payload: every mass's rest position, entity, corner and initial union.
    /// Call before the first step (the initial unions are the current ones).
    pub fn model_masses(&self) -> Vec<ModelMass> {
        (0..self.masses)
            .map(|m| {
                let r = self.rest[m];
                ModelMass {
                    rest: Position::new(r[0] as f32, r[1] as f32, r[2] as f32),
                    entity: EntityId((m / CORNERS) as u32),
                    corner: (m % CORNERS) as u32,
                    initial_union: self.union_of[m],
                }
            })
            .collect()
    }

    /// The model message's header. `scenario_digest` names the scenario file's bytes (BLAKE3).
    pub fn model_header(&self, scenario_digest: [u8; 32]) -> ModelHeader {
        ModelHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: self.masses as u32,
            entity_count: self.entity_count() as u32,
            union_count: self.counters.unions as u32,
            time_step: self.time_step,
            steps_per_frame: self.steps_per_frame,
            edge_length: self.edge_length as f32,
            seed: self.seed,
            scenario_digest,
            flags: 0,
            reserved: 0,
        }
    }
}
