//! The topology oracle: boundary faces and fragments computed straight from the Mass-union
//! membership, without a G-map. It is the independent check of the G-map topology node (the
//! `topology-oracle` binary plays the topology stage with it) and must publish bit-identical
//! topology frames, per the contract of [`common::payload::BoundaryFace`]:
//!
//! - two entities' faces are *neighbours at rest* when their 4 corners' initial unions are the same
//!   4 unions (found from the model's unions, never from a lattice assumption, so voxel shapes work);
//!   a face without one is original exterior;
//! - a neighbour face pair is *sewn* while, at all 4 corners, the two coincident masses are in the
//!   same union; the first corner where they part unsews it for good (unions only ever split);
//! - boundary faces are the faces without a sewn neighbour: `masses` in
//!   [`common::lattice::FACE_CORNERS`] order, kind [`face_kind::EXTERIOR`] without a neighbour at
//!   rest, else [`face_kind::CRACK`]; sorted by `(entity, face)`;
//! - the topological vertex of a corner is the set of volume corners (masses) at one lattice point
//!   connected through sewn faces; its id is the smallest mass of the set (so it is *not* the union:
//!   two masses of one union whose shared face is unsewn elsewhere are two vertices);
//! - a fragment is a connected component of entities through sewn faces; its id is its smallest
//!   entity.
//!
//! Everything is recomputed per frame by union-find: O(faces), no allocation after construction.

use common::lattice::{CORNERS, FACE_CORNERS, FACES};
use common::payload::{
    BoundaryFace, CONTRACT_VERSION, FLAG_END_OF_RUN, ModelMass, SplitEvent, TopologyHeader,
    face_kind,
};
use common::{EntityId, FragmentId, MassId, UnionId, VertexId};

const NONE: u32 = u32::MAX;

/// A model the oracle cannot use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OracleError {
    /// The model's tables are inconsistent.
    #[error("model: {0}")]
    Model(String),
    /// More than two faces share the same 4 corner unions.
    #[error("model: {count} entity faces share the corner unions {unions:?} (expected at most 2)")]
    NonManifold {
        /// The unions.
        unions: [u32; 4],
        /// How many faces.
        count: usize,
    },
    /// An event beyond the next expected sequence.
    #[error("split events {expected}..{found} are missing")]
    Gap {
        /// Next expected sequence.
        expected: u64,
        /// Sequence found.
        found: u64,
    },
    /// An event that does not fit the membership.
    #[error(
        "split event {sequence}: mass {mass} is in union {found}, the event splits union {union}"
    )]
    Inconsistent {
        /// The event.
        sequence: u64,
        /// The mass.
        mass: u32,
        /// Its union.
        found: u32,
        /// The event's union.
        union: u32,
    },
    /// A snapshot that cannot be used.
    #[error("unions snapshot: {0}")]
    Snapshot(String),
}

/// The oracle's state: the model's face pairing and the current union membership.
#[derive(Debug, Clone)]
pub struct Oracle {
    entity_count: usize,
    /// Volume corner `8·e + c` → mass.
    mass_at: Vec<MassId>,
    /// Face `6·e + f` → the neighbour's face at rest, or [`NONE`].
    partner: Vec<u32>,
    /// Face `6·e + f` → the neighbour's masses, aligned with this face's corners.
    partner_masses: Vec<[MassId; 4]>,
    unions: Vec<UnionId>,
    applied: u64,
    last_step: u64,
    vertex: Vec<u32>,
    fragment: Vec<u32>,
    sewn: Vec<bool>,
    faces: Vec<BoundaryFace>,
}

fn sort4(mut k: [u32; 4]) -> [u32; 4] {
    k.sort_unstable();
    k
}

fn find(p: &mut [u32], mut x: u32) -> u32 {
    while p[x as usize] != x {
        let up = p[p[x as usize] as usize];
        p[x as usize] = up;
        x = up;
    }
    x
}

/// Links the sets of `a` and `b`, keeping the smaller root (so a root is its set's minimum).
fn link(p: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(p, a), find(p, b));
    if ra < rb {
        p[rb as usize] = ra;
    } else if rb < ra {
        p[ra as usize] = rb;
    }
}

impl Oracle {
    /// Builds the face pairing of a model (its masses, indexed by [`MassId`]).
    pub fn from_model(masses: &[ModelMass]) -> Result<Self, OracleError> {
        let bad = |s: String| OracleError::Model(s);
        if !masses.len().is_multiple_of(CORNERS) {
            return Err(bad(format!("{} masses is not 8 per entity", masses.len())));
        }
        let entity_count = masses.len() / CORNERS;
        let mut mass_at = vec![MassId(NONE); masses.len()];
        for (m, mm) in masses.iter().enumerate() {
            if mm.entity.index() >= entity_count || mm.corner as usize >= CORNERS {
                return Err(bad(format!(
                    "mass {m} claims entity {} corner {} (the model has {entity_count} entities of 8 corners)",
                    mm.entity, mm.corner
                )));
            }
            let slot = &mut mass_at[mm.entity.index() * CORNERS + mm.corner as usize];
            if slot.0 != NONE {
                return Err(bad(format!(
                    "masses {} and {m} are both corner {} of entity {}",
                    slot.0, mm.corner, mm.entity
                )));
            }
            *slot = MassId(m as u32);
            let u = mm.initial_union.index();
            if u > m || u >= masses.len() || masses[u].initial_union != mm.initial_union {
                return Err(bad(format!(
                    "mass {m} is in union {}, which is not the smallest mass of its union",
                    mm.initial_union
                )));
            }
        }
        let face_slots = entity_count * FACES;
        let initial = |m: MassId| masses[m.index()].initial_union.0;
        let corners_of = |slot: usize| {
            let (e, f) = (slot / FACES, slot % FACES);
            FACE_CORNERS[f].map(|c| mass_at[e * CORNERS + c as usize])
        };
        let mut keys: Vec<([u32; 4], u32)> = (0..face_slots)
            .map(|s| (sort4(corners_of(s).map(initial)), s as u32))
            .collect();
        keys.sort_unstable();
        let mut partner = vec![NONE; face_slots];
        let mut partner_masses = vec![[MassId(NONE); 4]; face_slots];
        let mut i = 0;
        while i < keys.len() {
            let mut j = i + 1;
            while j < keys.len() && keys[j].0 == keys[i].0 {
                j += 1;
            }
            match j - i {
                1 => {}
                2 => {
                    let (a, b) = (keys[i].1 as usize, keys[i + 1].1 as usize);
                    let (ma, mb) = (corners_of(a), corners_of(b));
                    let align = |own: [MassId; 4], other: [MassId; 4]| {
                        own.map(|m| {
                            other
                                .into_iter()
                                .find(|&o| initial(o) == initial(m))
                                .unwrap_or(MassId(NONE))
                        })
                    };
                    partner[a] = b as u32;
                    partner[b] = a as u32;
                    partner_masses[a] = align(ma, mb);
                    partner_masses[b] = align(mb, ma);
                }
                count => {
                    return Err(OracleError::NonManifold {
                        unions: keys[i].0,
                        count,
                    });
                }
            }
            i = j;
        }
        Ok(Self {
            entity_count,
            mass_at,
            partner,
            partner_masses,
            unions: masses.iter().map(|m| m.initial_union).collect(),
            applied: 0,
            last_step: 0,
            vertex: vec![0; masses.len()],
            fragment: vec![0; entity_count],
            sewn: vec![false; face_slots],
            faces: Vec::with_capacity(face_slots),
        })
    }

    /// Split events applied.
    pub fn split_events(&self) -> u64 {
        self.applied
    }

    /// The union of every mass.
    pub fn unions(&self) -> &[UnionId] {
        &self.unions
    }

    /// Entities of the model.
    pub fn entity_count(&self) -> usize {
        self.entity_count
    }

    /// Applies events in sequence order: those already applied are skipped, a later one is a
    /// [`OracleError::Gap`] (nothing of it applied).
    pub fn apply(&mut self, events: &[SplitEvent]) -> Result<(), OracleError> {
        for e in events {
            if e.sequence < self.applied {
                continue;
            }
            if e.sequence > self.applied {
                return Err(OracleError::Gap {
                    expected: self.applied,
                    found: e.sequence,
                });
            }
            for (i, m) in e.masses().iter().enumerate() {
                let found = self.unions.get(m.index()).copied().unwrap_or(UnionId(NONE));
                if found != e.union && found != e.new_union_of(i) {
                    return Err(OracleError::Inconsistent {
                        sequence: e.sequence,
                        mass: m.0,
                        found: found.0,
                        union: e.union.0,
                    });
                }
            }
            for (i, m) in e.masses().iter().enumerate() {
                self.unions[m.index()] = e.new_union_of(i);
            }
            self.applied += 1;
            self.last_step = e.step;
        }
        Ok(())
    }

    /// Resynchronises from a full membership snapshot reflecting `split_events` events, taken after
    /// `step`.
    pub fn resync(
        &mut self,
        unions: &[UnionId],
        split_events: u64,
        step: u64,
    ) -> Result<(), OracleError> {
        if unions.len() != self.unions.len() {
            return Err(OracleError::Snapshot(format!(
                "{} masses, the model has {}",
                unions.len(),
                self.unions.len()
            )));
        }
        if split_events < self.applied {
            return Err(OracleError::Snapshot(format!(
                "reflects {split_events} events, {} are already applied",
                self.applied
            )));
        }
        self.unions.copy_from_slice(unions);
        self.applied = split_events;
        self.last_step = step;
        Ok(())
    }

    /// The topology frame of the current membership: header and faces sorted by `(entity, face)`.
    pub fn frame(&mut self, end_of_run: bool) -> (TopologyHeader, &[BoundaryFace]) {
        for (i, v) in self.vertex.iter_mut().enumerate() {
            *v = i as u32;
        }
        for (i, f) in self.fragment.iter_mut().enumerate() {
            *f = i as u32;
        }
        for s in 0..self.partner.len() {
            let p = self.partner[s];
            if p == NONE {
                self.sewn[s] = false;
                continue;
            }
            let (e, f) = (s / FACES, s % FACES);
            let own = FACE_CORNERS[f].map(|c| self.mass_at[e * CORNERS + c as usize]);
            let other = self.partner_masses[s];
            let sewn = (0..4).all(|i| self.unions[own[i].index()] == self.unions[other[i].index()]);
            self.sewn[s] = sewn;
            if sewn && (p as usize) > s {
                for i in 0..4 {
                    link(&mut self.vertex, own[i].0, other[i].0);
                }
                link(&mut self.fragment, e as u32, p / FACES as u32);
            }
        }
        let mut fragments = 0u32;
        for e in 0..self.entity_count {
            if find(&mut self.fragment, e as u32) == e as u32 {
                fragments += 1;
            }
        }
        self.faces.clear();
        for s in 0..self.partner.len() {
            if self.sewn[s] {
                continue;
            }
            let (e, f) = (s / FACES, s % FACES);
            let masses = FACE_CORNERS[f].map(|c| self.mass_at[e * CORNERS + c as usize]);
            let vertices = masses.map(|m| VertexId(find(&mut self.vertex, m.0)));
            let fragment = FragmentId(find(&mut self.fragment, e as u32));
            self.faces.push(BoundaryFace {
                masses,
                vertices,
                entity: EntityId(e as u32),
                fragment,
                face: f as u8,
                kind: if self.partner[s] == NONE {
                    face_kind::EXTERIOR
                } else {
                    face_kind::CRACK
                },
                reserved: [0; 2],
            });
        }
        let header = TopologyHeader {
            contract_version: CONTRACT_VERSION,
            face_count: self.faces.len() as u32,
            split_events: self.applied,
            step: self.last_step,
            fragment_count: fragments,
            flags: if end_of_run { FLAG_END_OF_RUN } else { 0 },
        };
        (header, &self.faces)
    }
}

/// The topology stage's run loop with the oracle (the `topology-oracle` binary): the protocol of
/// ARCHITECTURE.md. The `splits` reader is created before the model is read; one frame tagged 0
/// right after construction; then, once a batch flagged [`FLAG_FRAME`](common::payload::FLAG_FRAME)
/// is applied and something changed since the last frame, one frame tagged with the events applied
/// (at most one per frame step); a gap is repaired from the newest `unions` snapshot
/// (the batches from the gap on wait until a snapshot covers them); the frame after the end-of-run
/// batch carries [`FLAG_END_OF_RUN`] and ends the loop.
pub mod node {
    use super::{Oracle, OracleError};
    use common::UnionId;
    use common::payload::face_kind;
    use common::payload::{
        FLAG_END_OF_RUN, FLAG_FRAME, SplitBatchHeader, SplitEvent, UnionsHeader,
    };
    use common::run::{RunError, RunId};
    use common::stream::{
        ModelStream, SplitStream, Stream, StreamError, TopologyStream, UPSTREAM_GRACE,
        UnionsStream, WriterWatch,
    };
    use std::collections::VecDeque;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    const POLL: Duration = Duration::from_millis(20);

    /// Why the node stopped with an error.
    #[derive(Debug, thiserror::Error)]
    pub enum NodeError {
        /// The run's iceoryx2 node could not be created.
        #[error(transparent)]
        Run(#[from] RunError),
        /// A stream failed.
        #[error(transparent)]
        Stream(#[from] StreamError),
        /// The model or an event is unusable.
        #[error(transparent)]
        Oracle(#[from] OracleError),
        /// The producer went away without ending the run.
        #[error(
            "stream {0}: no writer for {UPSTREAM_GRACE:?} before the end of the run; did the physics exit?"
        )]
        UpstreamGone(String),
    }

    /// What the node did (its `--summary` JSON).
    #[derive(Debug, Clone, PartialEq)]
    pub struct NodeSummary {
        /// Events applied.
        pub split_events_applied: u64,
        /// Frames published.
        pub frames: u64,
        /// Resynchronisations from a snapshot.
        pub resyncs: u64,
        /// Boundary faces of the last frame.
        pub boundary_faces: u64,
        /// Fragments of the last frame.
        pub fragments: u64,
        /// Face pairs unsewn (crack faces / 2) in the last frame.
        pub faces_unsewn: u64,
        /// BLAKE3 (hex) of the last frame's faces (the raw 44-byte faces, little-endian).
        pub faces_digest: String,
        /// The end of the run was applied.
        pub end_of_run: bool,
    }

    impl NodeSummary {
        /// The summary as JSON (field names as the G-map node's where they apply).
        pub fn to_json(&self) -> serde_json::Value {
            serde_json::json!({
                "node": "topology-oracle",
                "split_events_applied": self.split_events_applied,
                "frames": self.frames,
                "resyncs": self.resyncs,
                "boundary_faces": self.boundary_faces,
                "fragments": self.fragments,
                "faces_unsewn": self.faces_unsewn,
                "faces_digest": self.faces_digest,
                "cpu_seconds": common::summary::cpu_seconds(),
                "end_of_run": self.end_of_run,
            })
        }
    }

    /// BLAKE3 (hex) of faces as laid out in the contract: 4 masses, 4 vertices, entity, fragment
    /// (u32 LE each), face, kind, 2 reserved bytes.
    pub fn faces_digest(faces: &[common::payload::BoundaryFace]) -> String {
        let mut h = blake3::Hasher::new();
        for f in faces {
            for v in f
                .masses
                .iter()
                .map(|m| m.0)
                .chain(f.vertices.iter().map(|v| v.0))
            {
                h.update(&v.to_le_bytes());
            }
            h.update(&f.entity.0.to_le_bytes());
            h.update(&f.fragment.0.to_le_bytes());
            h.update(&[f.face, f.kind, f.reserved[0], f.reserved[1]]);
        }
        h.finalize().to_hex().to_string()
    }

    /// Runs the topology stage of `run` until the end of the run or `stop`.
    pub fn run(run: &RunId, stop: &AtomicBool) -> Result<NodeSummary, NodeError> {
        let node = run.node("topology")?;
        // The splits reader first: events sent from now on are held for us.
        let splits = Stream::<SplitStream>::open(&node, run)?;
        let split_reader = splits.reader()?;
        let model = Stream::<ModelStream>::open(&node, run)?;
        let model_reader = model.reader()?;
        let unions = Stream::<UnionsStream>::open(&node, run)?;
        let unions_reader = unions.reader()?;
        let topology = Stream::<TopologyStream>::open(&node, run)?;
        tracing::info!(run = %run, "topology oracle ready");
        let mut summary = NodeSummary {
            split_events_applied: 0,
            frames: 0,
            resyncs: 0,
            boundary_faces: 0,
            fragments: 0,
            faces_unsewn: 0,
            faces_digest: String::new(),
            end_of_run: false,
        };
        let mut oracle = loop {
            if let Some(sample) = model_reader.receive()? {
                break Oracle::from_model(sample.payload())?;
            }
            if stop.load(Ordering::Relaxed) {
                return Ok(summary);
            }
            model_reader.wait(POLL)?;
        };
        let writer = topology.writer(oracle.entity_count() * common::lattice::FACES)?;
        let publish = |o: &mut Oracle, end: bool, s: &mut NodeSummary| -> Result<(), NodeError> {
            let (h, faces) = o.frame(end);
            writer.send_slice(h, faces)?;
            writer.notify()?;
            s.frames += 1;
            s.boundary_faces = u64::from(h.face_count);
            s.fragments = u64::from(h.fragment_count);
            s.split_events_applied = h.split_events;
            let cracks = faces.iter().filter(|f| f.kind == face_kind::CRACK).count() as u64;
            s.faces_unsewn = cracks / 2;
            if end {
                s.faces_digest = faces_digest(faces);
            }
            Ok(())
        };
        publish(&mut oracle, false, &mut summary)?;
        let mut backlog: VecDeque<(SplitBatchHeader, Vec<SplitEvent>)> = VecDeque::new();
        let mut snapshot: Option<(UnionsHeader, Vec<UnionId>)> = None;
        let mut ended = false;
        let mut upstream = WriterWatch::new(UPSTREAM_GRACE);
        // Changed since the last frame; a frame step's batches are all applied.
        let (mut changed, mut frame_due) = (false, false);
        loop {
            while let Some(sample) = split_reader.receive()? {
                backlog.push_back((*sample.user_header(), sample.payload().to_vec()));
            }
            if let Some(s) = unions_reader.latest()? {
                snapshot = Some((*s.user_header(), s.payload().to_vec()));
            }
            while let Some((h, events)) = backlog.front() {
                let (h, end) = (*h, h.flags & FLAG_END_OF_RUN != 0);
                let first = events.first().map_or(h.first_sequence, |e| e.sequence);
                if first > oracle.split_events() {
                    // A gap: resynchronise once a snapshot covers the missing events.
                    match &snapshot {
                        Some((sh, u)) if sh.split_events >= first => {
                            if sh.split_events >= oracle.split_events() {
                                oracle.resync(u, sh.split_events, sh.step)?;
                                summary.resyncs += 1;
                                changed = true;
                                tracing::warn!(
                                    expected = first,
                                    resynced_to = sh.split_events,
                                    "split events missed; resynchronised from the unions snapshot"
                                );
                            }
                        }
                        _ => break,
                    }
                }
                let before = oracle.split_events();
                oracle.apply(events)?;
                changed |= oracle.split_events() != before;
                frame_due |= h.flags & FLAG_FRAME != 0;
                backlog.pop_front();
                if end {
                    ended = true;
                    break;
                }
            }
            if ended {
                publish(&mut oracle, true, &mut summary)?;
                summary.end_of_run = true;
                break;
            }
            // One frame per frame step at most, and none when nothing changed.
            if changed && frame_due {
                publish(&mut oracle, false, &mut summary)?;
                (changed, frame_due) = (false, false);
            }
            if stop.load(Ordering::Relaxed) {
                break;
            }
            // A geometry node that joins while we idle (the physics waiting on step 0, say) gets
            // the latest frame from history only when we update our connections.
            writer.update_connections()?;
            // (Only once the physics has been seen: it may start after us.)
            if upstream.gone(&splits) && upstream.seen_a_writer() && !split_reader.has_samples() {
                return Err(NodeError::UpstreamGone(splits.service_name().to_owned()));
            }
            split_reader.wait(POLL)?;
        }
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::payload::Position;

    /// A box of `nx × ny × nz` entities, x-fastest, `MassId = 8·entity + corner`, unions = smallest
    /// mass at each lattice node (as the physics publishes it).
    fn box_model(nx: u32, ny: u32, nz: u32) -> Vec<ModelMass> {
        let cells: Vec<[u32; 3]> = (0..nz)
            .flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| [i, j, k])))
            .collect();
        voxels(&cells)
    }

    fn voxels(cells: &[[u32; 3]]) -> Vec<ModelMass> {
        let point = |cell: [u32; 3], c: usize| {
            let o = common::lattice::CORNER_OFFSETS[c];
            [
                cell[0] + o[0] as u32,
                cell[1] + o[1] as u32,
                cell[2] + o[2] as u32,
            ]
        };
        let mut smallest = std::collections::BTreeMap::new();
        for (e, &cell) in cells.iter().enumerate() {
            for c in 0..CORNERS {
                let s = smallest.entry(point(cell, c)).or_insert(u32::MAX);
                *s = (*s).min((CORNERS * e + c) as u32);
            }
        }
        let mut out = Vec::new();
        for (e, &cell) in cells.iter().enumerate() {
            for c in 0..CORNERS {
                let p = point(cell, c);
                out.push(ModelMass {
                    rest: Position::new(p[0] as f32, p[1] as f32, p[2] as f32),
                    entity: EntityId(e as u32),
                    corner: c as u32,
                    initial_union: UnionId(smallest[&p]),
                });
            }
        }
        out
    }

    /// Splits `union` so that mass `m` goes to part `group(m)` (parts by first appearance).
    fn split(o: &Oracle, union: u32, seq: u64, group: impl Fn(u32) -> u32) -> SplitEvent {
        let masses: Vec<u32> = (0..o.unions.len() as u32)
            .filter(|&m| o.unions[m as usize].0 == union)
            .collect();
        let mut e = SplitEvent {
            sequence: seq,
            step: 7,
            union: UnionId(union),
            mass_count: masses.len() as u32,
            ..Default::default()
        };
        let mut seen = Vec::new();
        for (i, &m) in masses.iter().enumerate() {
            let g = group(m);
            let p = seen.iter().position(|&x| x == g).unwrap_or_else(|| {
                seen.push(g);
                seen.len() - 1
            });
            e.masses[i] = MassId(m);
            e.parts[i] = p as u8;
        }
        e
    }

    #[test]
    fn an_intact_box_has_its_exterior_faces_and_one_fragment() {
        for (nx, ny, nz) in [(1, 1, 1), (2, 1, 1), (3, 2, 2)] {
            let mut o = Oracle::from_model(&box_model(nx, ny, nz)).unwrap();
            let unions = o.unions.clone();
            let (h, faces) = o.frame(false);
            let exterior = 2 * (nx * ny + ny * nz + nx * nz);
            assert_eq!(h.face_count, exterior);
            assert_eq!(faces.len() as u32, exterior);
            assert_eq!(h.fragment_count, 1);
            assert!(faces.iter().all(|f| f.kind == face_kind::EXTERIOR));
            assert!(
                faces
                    .windows(2)
                    .all(|w| (w[0].entity, w[0].face) < (w[1].entity, w[1].face))
            );
            // One vertex per lattice node: the vertex id is the node's union.
            for f in faces {
                for i in 0..4 {
                    assert_eq!(f.vertices[i].0, unions[f.masses[i].index()].0);
                }
            }
        }
    }

    #[test]
    fn one_parted_corner_unsews_the_whole_face_and_separates_its_vertices() {
        // Two entities along x share face +x of entity 0 / −x of entity 1.
        let model = box_model(2, 1, 1);
        let mut o = Oracle::from_model(&model).unwrap();
        // Part the node at corner 1 of entity 0 (mass 1) from entity 1's corner 0 (mass 8).
        let e = split(&o, 1, 0, |m| u32::from(m >= 8));
        o.apply(&[e]).unwrap();
        let (h, faces) = o.frame(false);
        assert_eq!(
            (h.face_count, h.fragment_count, h.split_events, h.step),
            (12, 2, 1, 7)
        );
        let cracks: Vec<_> = faces
            .iter()
            .filter(|f| f.kind == face_kind::CRACK)
            .collect();
        assert_eq!(cracks.len(), 2);
        assert_eq!((cracks[0].entity, cracks[0].face), (EntityId(0), 1));
        assert_eq!((cracks[1].entity, cracks[1].face), (EntityId(1), 0));
        // At the other three corners the masses still share a union, but the face is unsewn:
        // entity 1's corners are vertices of their own (its own smallest masses).
        for f in faces.iter().filter(|f| f.entity == EntityId(1)) {
            for i in 0..4 {
                assert_eq!(f.vertices[i], VertexId(f.masses[i].0));
            }
        }
        assert_eq!(cracks[1].fragment, FragmentId(1));
    }

    #[test]
    fn a_ring_stays_one_fragment_when_one_face_opens() {
        // 2×2×1: unsewing the face between entities 0 and 1 leaves them connected through 2 and 3.
        let model = box_model(2, 2, 1);
        let mut o = Oracle::from_model(&model).unwrap();
        let e = split(&o, 1, 0, |m| u32::from(m / 8 == 1 || m / 8 == 3));
        o.apply(&[e]).unwrap();
        let (h, faces) = o.frame(false);
        assert_eq!(h.fragment_count, 1);
        assert!(faces.iter().all(|f| f.fragment == FragmentId(0)));
        assert_eq!(
            faces.iter().filter(|f| f.kind == face_kind::CRACK).count(),
            2
        );
    }

    #[test]
    fn fully_split_every_entity_is_a_fragment_of_six_faces() {
        let model = box_model(3, 2, 2);
        let mut o = Oracle::from_model(&model).unwrap();
        let mut seq = 0;
        let unions: std::collections::BTreeSet<u32> = o.unions.iter().map(|u| u.0).collect();
        for u in unions {
            let e = split(&o, u, seq, |m| m);
            if e.mass_count > 1 {
                o.apply(&[e]).unwrap();
                seq += 1;
            }
        }
        let (h, faces) = o.frame(true);
        assert_eq!(h.fragment_count, 12);
        assert_eq!(h.face_count, 72);
        assert_eq!(h.flags, FLAG_END_OF_RUN);
        for f in faces {
            assert_eq!(f.fragment.0, f.entity.0);
            assert_eq!(f.vertices.map(|v| v.0), f.masses.map(|m| m.0));
        }
    }

    #[test]
    fn voxel_shapes_pair_faces_by_unions_not_by_lattice() {
        // An L of three cells plus one touching only along an edge: no face pairing across it.
        let model = voxels(&[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]]);
        let mut o = Oracle::from_model(&model).unwrap();
        let (h, _) = o.frame(false);
        // L: 3 cells, 2 shared faces → 18 − 4 = 14 faces; the edge-touching cell: 6 more.
        assert_eq!(h.face_count, 20);
        assert_eq!(h.fragment_count, 2);
    }

    #[test]
    fn gaps_and_inconsistent_events_are_refused() {
        let model = box_model(2, 1, 1);
        let mut o = Oracle::from_model(&model).unwrap();
        let e = split(&o, 1, 3, |m| u32::from(m >= 8));
        assert_eq!(
            o.apply(&[e]),
            Err(OracleError::Gap {
                expected: 0,
                found: 3
            })
        );
        let mut e = split(&o, 1, 0, |m| u32::from(m >= 8));
        e.union = UnionId(2);
        assert!(matches!(
            o.apply(&[e]),
            Err(OracleError::Inconsistent { .. })
        ));
        // Resync reaches the same state as applying.
        let e = split(&o, 1, 0, |m| u32::from(m >= 8));
        let mut a = o.clone();
        a.apply(&[e]).unwrap();
        let unions = a.unions().to_vec();
        o.resync(&unions, 1, 7).unwrap();
        assert_eq!(o.frame(false).1, a.frame(false).1);
        assert!(o.resync(&unions, 0, 0).is_err());
    }
}
