//! The topology of a fracturing model: a [`GMap3`] of hexahedra built from the model message,
//! associated with its masses, and unsewn as Mass-unions split.

use crate::gmap::{DartId, GMap3, ValidityError};
use crate::layout::{
    ALPHA0, ALPHA1, ALPHA2, CORNER_DARTS, CORNER_FACE_DARTS, DART_CORNER, DARTS_PER_FACE,
    DARTS_PER_VOLUME, VOLUME_TEMPLATE, local_dart,
};
use common::ids::{EntityId, FragmentId, MassId, UnionId, VertexId};
use common::lattice::{CORNERS, FACE_CORNERS, FACES, MAX_UNION_MASSES};
use common::payload::{BoundaryFace, ModelHeader, ModelMass, SplitEvent, face_kind};

/// A model message that cannot be built into a topology. Messages name the masses and entities.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ModelError {
    /// The header's counts disagree with the payload.
    #[error(
        "model header says {mass_count} masses and {entity_count} entities, the payload has {found} masses; expected 8 masses per entity"
    )]
    Counts {
        /// Header mass count.
        mass_count: u32,
        /// Header entity count.
        entity_count: u32,
        /// Payload length.
        found: usize,
    },
    /// The model has more darts than 32-bit indices address.
    #[error("model of {entity_count} entities is too large: at most {max} entities")]
    TooLarge {
        /// Entities.
        entity_count: u32,
        /// Limit.
        max: u32,
    },
    /// A mass names an entity or corner outside the model.
    #[error(
        "mass {mass}: entity {entity} corner {corner} is out of range (expected entity < {entity_count}, corner < 8)"
    )]
    OutOfRange {
        /// The mass.
        mass: u32,
        /// Its entity.
        entity: u32,
        /// Its corner.
        corner: u32,
        /// Entities.
        entity_count: u32,
    },
    /// Two masses claim the same corner of an entity.
    #[error("masses {first} and {second} both claim corner {corner} of entity {entity}")]
    DuplicateCorner {
        /// Entity.
        entity: u32,
        /// Corner.
        corner: u32,
        /// First mass.
        first: u32,
        /// Second mass.
        second: u32,
    },
    /// A mass's union breaks the union-id contract (the smallest mass of the union).
    #[error(
        "mass {mass}: union {union} is not a union id (expected the smallest mass of the union, itself in that union)"
    )]
    BadUnion {
        /// The mass.
        mass: u32,
        /// Its union.
        union: u32,
    },
    /// A face whose corners do not lie in 4 distinct unions.
    #[error("entity {entity} face {face}: two of its corners are in the same union")]
    CollapsedFace {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
    },
    /// More than two faces meet on the same 4 unions.
    #[error(
        "entity {entity} face {face}: more than one other face has its 4 corner unions (non-manifold)"
    )]
    NonManifold {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
    },
    /// Two faces share their 4 unions but not as a quadrilateral of the same edges.
    #[error(
        "faces (entity {a_entity}, face {a_face}) and (entity {b_entity}, face {b_face}) share 4 unions but not the same edges"
    )]
    Mismatch {
        /// First entity.
        a_entity: u32,
        /// Its face.
        a_face: u32,
        /// Second entity.
        b_entity: u32,
        /// Its face.
        b_face: u32,
    },
}

/// A split event that cannot be applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ApplyError {
    /// Events before this one are missing: resynchronise.
    #[error("split event gap: expected sequence {expected}, got {found}")]
    Gap {
        /// The next sequence expected.
        expected: u64,
        /// The sequence received.
        found: u64,
    },
    /// The event is malformed.
    #[error("split event {sequence}: {reason}")]
    Malformed {
        /// Its sequence.
        sequence: u64,
        /// What is wrong.
        reason: String,
    },
    /// The event disagrees with the current union membership: resynchronise.
    #[error(
        "split event {sequence}: mass {mass} is in union {found}, the event says union {union}"
    )]
    Inconsistent {
        /// Its sequence.
        sequence: u64,
        /// The mass.
        mass: u32,
        /// Its current union.
        found: u32,
        /// The event's union.
        union: u32,
    },
}

/// A union-membership snapshot that cannot be resynchronised from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResyncError {
    /// Wrong number of masses.
    #[error("unions snapshot has {found} masses, the model has {expected}")]
    Length {
        /// Snapshot length.
        found: usize,
        /// Model masses.
        expected: usize,
    },
    /// A union id that breaks the contract.
    #[error("unions snapshot: mass {mass} is in union {union}, which is not a union id")]
    BadUnion {
        /// The mass.
        mass: u32,
        /// Its union.
        union: u32,
    },
    /// The snapshot is older than the state.
    #[error("unions snapshot reflects {snapshot} split events, {applied} are already applied")]
    Older {
        /// The snapshot's count.
        snapshot: u64,
        /// Events applied.
        applied: u64,
    },
}

/// A broken invariant found by [`Topology::is_valid`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidTopology {
    /// A G-map condition.
    #[error(transparent)]
    GMap(#[from] ValidityError),
    /// α0..α2 differ from the hexahedron layout.
    #[error("dart {dart}: alpha{i} differs from the hexahedron layout")]
    Layout {
        /// The dart.
        dart: u32,
        /// The involution.
        i: usize,
    },
    /// α3 links darts of different corners or of faces that are not opposite.
    #[error("dart {dart}: alpha3 links it to dart {image} at another node or face")]
    Alpha3 {
        /// The dart.
        dart: u32,
        /// Its image.
        image: u32,
    },
    /// The mass ↔ volume-corner association is broken.
    #[error("association broken at mass {mass}")]
    Association {
        /// The mass.
        mass: u32,
    },
    /// A union id breaks the contract.
    #[error("mass {mass} is in union {union}, which is not a union id")]
    Union {
        /// The mass.
        mass: u32,
        /// The union.
        union: u32,
    },
    /// A sewn face whose corners are no longer all in shared unions.
    #[error("entity {entity} face {face} is sewn but its masses parted at corner {corner}")]
    SewnApart {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
        /// Corner.
        corner: u32,
    },
    /// An unsewn face whose 4 corner unions are still shared with another entity's face.
    #[error("entity {entity} face {face} is unsewn but entity {other} still shares all 4 unions")]
    UnsewnTogether {
        /// Entity.
        entity: u32,
        /// Face.
        face: u32,
        /// The other entity.
        other: u32,
    },
    /// The bookkeeping (free faces, counts) disagrees with α3.
    #[error("bookkeeping: {0}")]
    Bookkeeping(String),
}

/// What applying one event did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Applied {
    /// The event was already applied (its sequence is below the next expected one).
    pub skipped: bool,
    /// Faces unsewn by the event.
    pub faces_unsewn: u32,
}

/// The model's topology: one hexahedron (48 darts) per entity, sewn along shared faces.
///
/// Dart layout: see [`crate::layout`]; dart `48·e + l` is local dart `l` of entity `e`.
#[derive(Debug, Clone)]
pub struct Topology {
    gmap: GMap3,
    entity_count: usize,
    /// Volume corner `8·e + c` → its mass.
    mass_at: Vec<MassId>,
    /// Mass → its volume corner `8·e + c`.
    corner_of: Vec<u32>,
    /// The union of every mass.
    unions: Vec<UnionId>,
    /// Per entity, bit f: face f is α3-free.
    free_faces: Vec<u8>,
    /// Per entity, bit f: face f was sewn at construction.
    original: Vec<u8>,
    boundary_count: usize,
    next_sequence: u64,
    last_step: u64,
    faces_unsewn: u64,
    /// Every face unsewn, in the order unsewn: its two sides (`6·e + f` each). The vertex refresh
    /// reads the entries since its last run, and [`crate::cracks`] places them all.
    unsewn: Vec<[u32; 2]>,
    /// Topological vertex of every volume corner (`8·e + c`) on an α3-free face, valid unless
    /// dirty.
    vertex: Vec<VertexId>,
    /// Entries of `unsewn` the vertices reflect: the faces after them are dirty, their corners'
    /// orbits changed.
    refreshed: usize,
    all_dirty: bool,
    /// Per face `6·e + f`, the entity it was sewn to at construction (`u32::MAX`: none). The
    /// fragments' union-find reads it instead of α3: 4 bytes a face in one 1.2 MB array for
    /// 70×70×10, where α3's darts of the face lie one cache line apart per face.
    neighbour: Vec<u32>,
    /// Per entity, its fragment (valid unless `fragments_dirty`).
    fragment: Vec<u32>,
    fragment_count: usize,
    fragments_dirty: bool,
}

/// Most entities: 48 darts each must fit a `u32` dart index.
pub const MAX_ENTITIES: u32 = u32::MAX / DARTS_PER_VOLUME as u32;

#[inline]
fn dart_of(entity: usize, local: usize) -> usize {
    DARTS_PER_VOLUME * entity + local
}

#[inline]
fn sort4(mut k: [u32; 4]) -> [u32; 4] {
    if k[0] > k[1] {
        k.swap(0, 1);
    }
    if k[2] > k[3] {
        k.swap(2, 3);
    }
    if k[0] > k[2] {
        k.swap(0, 2);
    }
    if k[1] > k[3] {
        k.swap(1, 3);
    }
    if k[1] > k[2] {
        k.swap(1, 2);
    }
    k
}

impl Topology {
    /// Builds the topology of a model: one hexahedron per entity, α3-sewn along every face whose 4
    /// corner masses share unions, pairwise, with the 4 corner masses of another entity's face.
    pub fn from_model(header: &ModelHeader, masses: &[ModelMass]) -> Result<Self, ModelError> {
        let entity_count = header.entity_count as usize;
        if header.mass_count as usize != masses.len() || entity_count * CORNERS != masses.len() {
            return Err(ModelError::Counts {
                mass_count: header.mass_count,
                entity_count: header.entity_count,
                found: masses.len(),
            });
        }
        if header.entity_count > MAX_ENTITIES {
            return Err(ModelError::TooLarge {
                entity_count: header.entity_count,
                max: MAX_ENTITIES,
            });
        }
        let n = masses.len();
        // Association tables.
        let mut mass_at = vec![MassId(u32::MAX); n];
        let mut corner_of = vec![0u32; n];
        let mut unions = vec![UnionId(0); n];
        for (m, mm) in masses.iter().enumerate() {
            if mm.entity.index() >= entity_count || mm.corner >= CORNERS as u32 {
                return Err(ModelError::OutOfRange {
                    mass: m as u32,
                    entity: mm.entity.0,
                    corner: mm.corner,
                    entity_count: header.entity_count,
                });
            }
            let vc = mm.entity.index() * CORNERS + mm.corner as usize;
            if mass_at[vc].0 != u32::MAX {
                return Err(ModelError::DuplicateCorner {
                    entity: mm.entity.0,
                    corner: mm.corner,
                    first: mass_at[vc].0,
                    second: m as u32,
                });
            }
            mass_at[vc] = MassId(m as u32);
            corner_of[m] = vc as u32;
            unions[m] = mm.initial_union;
        }
        // n masses, n distinct corners out of n: every corner is claimed.
        check_unions(&unions).map_err(|(mass, union)| ModelError::BadUnion { mass, union })?;

        let partner = match_faces(entity_count, &mass_at, &unions)?;
        // Every volume is the same 48-dart template shifted by 48·e, and α3 links each matched
        // face to its partner: each array is written once, sequentially, into memory hinted for
        // huge pages (37.6 MB for 70×70×10: first-touch page faults would dominate otherwise).
        let darts = n * 6;
        let alpha: [Vec<u32>; 4] = core::array::from_fn(|i| {
            let mut a = common::memory::huge_page_vec(darts);
            if i < 3 {
                let column: [u32; DARTS_PER_VOLUME] = VOLUME_TEMPLATE.map(|t| t[i]);
                for e in 0..entity_count {
                    let base = (e * DARTS_PER_VOLUME) as u32;
                    a.extend(column.iter().map(|&x| x + base));
                }
            } else {
                let mut face = [0u32; DARTS_PER_FACE];
                for (i, &code) in partner.iter().enumerate() {
                    link_face(&mut face, (i * DARTS_PER_FACE) as u32, code);
                    a.extend_from_slice(&face);
                }
            }
            a
        });
        let mut free_faces = vec![0b11_1111u8; entity_count];
        let mut original = vec![0u8; entity_count];
        let mut boundary_count = entity_count * FACES;
        for (i, &p) in partner.iter().enumerate() {
            if p != NO_PARTNER {
                free_faces[i / FACES] &= !(1 << (i % FACES));
                original[i / FACES] |= 1 << (i % FACES);
                boundary_count -= 1;
            }
        }
        let neighbour = partner
            .iter()
            .map(|&p| {
                if p == NO_PARTNER {
                    u32::MAX
                } else {
                    (p >> 3) / FACES as u32
                }
            })
            .collect();
        drop(partner);
        let mut topo = Self {
            gmap: GMap3::from_arrays(alpha),
            entity_count,
            mass_at,
            corner_of,
            unions,
            free_faces,
            original,
            boundary_count,
            next_sequence: 0,
            last_step: 0,
            faces_unsewn: 0,
            unsewn: Vec::new(),
            vertex: vec![VertexId(0); n],
            refreshed: 0,
            all_dirty: true,
            neighbour,
            fragment: vec![0; entity_count],
            fragment_count: 0,
            fragments_dirty: true,
        };
        topo.refresh();
        Ok(topo)
    }

    /// The 4 corner unions of a face.
    #[inline]
    fn face_unions(&self, e: usize, f: usize) -> [u32; 4] {
        face_unions(&self.mass_at, &self.unions, e, f)
    }

    #[inline(always)]
    fn mass_of_dart_index(&self, d: usize) -> MassId {
        let e = d / DARTS_PER_VOLUME;
        self.mass_at[e * CORNERS + DART_CORNER[d % DARTS_PER_VOLUME] as usize]
    }

    #[inline(always)]
    fn union_of_dart(&self, d: usize) -> UnionId {
        self.unions[self.mass_of_dart_index(d).index()]
    }

    /// The G-map (read-only: the topology keeps its bookkeeping in step with every change).
    pub fn gmap(&self) -> &GMap3 {
        &self.gmap
    }

    /// Number of entities (volumes).
    pub fn entity_count(&self) -> usize {
        self.entity_count
    }

    /// Number of masses.
    pub fn mass_count(&self) -> usize {
        self.unions.len()
    }

    /// Number of darts (48 per entity).
    pub fn dart_count(&self) -> usize {
        self.gmap.dart_count()
    }

    /// The mass associated with a dart's volume corner. O(1).
    #[inline]
    pub fn mass_of(&self, d: DartId) -> MassId {
        self.mass_of_dart_index(d.index())
    }

    /// The 6 darts of a mass's volume corner (orbit ⟨α1, α2⟩). O(1).
    #[inline]
    pub fn volume_corner_of(&self, m: MassId) -> [DartId; 6] {
        let vc = self.corner_of[m.index()] as usize;
        let base = (vc / CORNERS) * DARTS_PER_VOLUME;
        CORNER_DARTS[vc % CORNERS].map(|l| DartId((base + l as usize) as u32))
    }

    /// The entity and corner of a mass. O(1).
    #[inline]
    pub fn corner_of(&self, m: MassId) -> (EntityId, u32) {
        let vc = self.corner_of[m.index()];
        (EntityId(vc / CORNERS as u32), vc % CORNERS as u32)
    }

    /// The mass at an entity's corner. O(1).
    #[inline]
    pub fn mass_at(&self, entity: EntityId, corner: usize) -> MassId {
        self.mass_at[entity.index() * CORNERS + corner]
    }

    /// The first dart of an entity's face (`48·e + 8·f`).
    #[inline]
    pub fn face_dart(&self, entity: EntityId, face: usize) -> DartId {
        DartId((dart_of(entity.index(), local_dart(face, 0, 0))) as u32)
    }

    /// The current union of every mass.
    pub fn unions(&self) -> &[UnionId] {
        &self.unions
    }

    /// Number of split events applied (the sequence number of the next one).
    pub fn split_events(&self) -> u64 {
        self.next_sequence
    }

    /// The date (step) of the last event applied, or of the snapshot resynchronised from.
    pub fn last_step(&self) -> u64 {
        self.last_step
    }

    /// Faces unsewn so far (each sewn pair counts once).
    pub fn faces_unsewn(&self) -> u64 {
        self.faces_unsewn
    }

    /// Every face unsewn so far, in the order unsewn: its two sides, each `6·e + f` (entity `e`,
    /// face `f`). One entry per face, so its length is [`Topology::faces_unsewn`].
    pub fn unsewn_pairs(&self) -> &[[u32; 2]] {
        &self.unsewn
    }

    /// Number of α3-free faces.
    pub fn boundary_face_count(&self) -> usize {
        self.boundary_count
    }

    /// Whether an entity's face is α3-free.
    #[inline]
    pub fn is_face_free(&self, entity: EntityId, face: usize) -> bool {
        self.free_faces[entity.index()] & (1 << face) != 0
    }

    /// Whether an entity's face was sewn at construction.
    #[inline]
    pub fn was_sewn(&self, entity: EntityId, face: usize) -> bool {
        self.original[entity.index()] & (1 << face) != 0
    }

    /// Bytes held by the topology: the G-map, the association, the unions and the caches.
    pub fn memory_bytes(&self) -> usize {
        self.gmap.memory_bytes()
            + self.mass_at.capacity() * 4
            + self.corner_of.capacity() * 4
            + self.unions.capacity() * 4
            + self.free_faces.capacity()
            + self.original.capacity()
            + self.vertex.capacity() * 4
            + self.neighbour.capacity() * 4
            + self.fragment.capacity() * 4
            + self.unsewn.capacity() * 8
    }

    /// Unsews an entity's face from its neighbour (a whole face, both sides), updating the
    /// bookkeeping. Returns whether the face was sewn.
    #[inline]
    pub fn unsew_face(&mut self, entity: EntityId, face: usize) -> bool {
        let e = entity.index();
        if self.free_faces[e] & (1 << face) != 0 {
            return false;
        }
        // Only whole faces are ever sewn (construction links face to face, unsews free whole
        // faces), so α3 maps A's 8 face darts onto B's 8: free both blocks without a walk. This is
        // `unsew::<3>` specialised to the layout; `is_valid` checks the invariant.
        let d = dart_of(e, local_dart(face, 0, 0));
        let a3 = self.gmap.alpha_array_mut(3);
        let other = a3[d] as usize;
        let bd = other - other % DARTS_PER_FACE;
        // Two 32-byte block writes (vector stores: fewer store-buffer entries per unsew).
        let free = |first: usize| -> [u32; DARTS_PER_FACE] {
            core::array::from_fn(|k| (first + k) as u32)
        };
        a3[d..d + DARTS_PER_FACE].copy_from_slice(&free(d));
        a3[bd..bd + DARTS_PER_FACE].copy_from_slice(&free(bd));
        let (b, g) = (
            other / DARTS_PER_VOLUME,
            (other % DARTS_PER_VOLUME) / DARTS_PER_FACE,
        );
        self.free_faces[e] |= 1 << face;
        self.free_faces[b] |= 1 << g;
        self.boundary_count += 2;
        self.faces_unsewn += 1;
        self.unsewn
            .push([(e * FACES + face) as u32, (b * FACES + g) as u32]);
        self.fragments_dirty = true;
        true
    }

    /// Applies one split event: the masses of parts other than 0 move to their new unions, and every
    /// sewn face between two masses that are now in different unions is unsewn. O(1) per changed
    /// mass. Events below the next expected sequence are skipped (idempotent); an event beyond it is
    /// a [`ApplyError::Gap`].
    pub fn apply(&mut self, event: &SplitEvent) -> Result<Applied, ApplyError> {
        if event.sequence < self.next_sequence {
            return Ok(Applied {
                skipped: true,
                faces_unsewn: 0,
            });
        }
        if event.sequence > self.next_sequence {
            return Err(ApplyError::Gap {
                expected: self.next_sequence,
                found: event.sequence,
            });
        }
        self.check_event(event)?;
        let masses = event.masses();
        let parts = event.parts();
        let mut unsewn = 0;
        for (i, &m) in masses.iter().enumerate() {
            self.unions[m.index()] = event.new_union_of(i);
        }
        for (i, &m) in masses.iter().enumerate() {
            if parts[i] == 0 {
                continue;
            }
            let vc = self.corner_of[m.index()] as usize;
            let (e, c) = (vc / CORNERS, vc % CORNERS);
            for &l in &CORNER_FACE_DARTS[c] {
                let f = l as usize / DARTS_PER_FACE;
                if self.free_faces[e] & (1 << f) != 0 {
                    continue;
                }
                let other = self.gmap.alpha_array(3)[dart_of(e, l as usize)] as usize;
                let n = self.mass_of_dart_index(other);
                // A sewn neighbour shares the old union, so it is one of the event's masses.
                let part_of_n = masses
                    .iter()
                    .position(|&x| x == n)
                    .map(|j| parts[j])
                    .unwrap_or(u8::MAX);
                if part_of_n != parts[i] && self.unsew_face(EntityId(e as u32), f) {
                    unsewn += 1;
                }
            }
        }
        self.next_sequence += 1;
        self.last_step = event.step;
        Ok(Applied {
            skipped: false,
            faces_unsewn: unsewn,
        })
    }

    fn check_event(&self, event: &SplitEvent) -> Result<(), ApplyError> {
        let malformed = |reason: String| ApplyError::Malformed {
            sequence: event.sequence,
            reason,
        };
        let count = event.mass_count as usize;
        if count == 0 || count > MAX_UNION_MASSES {
            return Err(malformed(format!(
                "mass_count {count} is outside 1..={MAX_UNION_MASSES}"
            )));
        }
        let masses = event.masses();
        let parts = event.parts();
        if masses[0].0 != event.union.0 {
            return Err(malformed(format!(
                "union {} is not its smallest mass {}",
                event.union, masses[0]
            )));
        }
        let mut max_part = 0u8;
        for i in 0..count {
            if masses[i].index() >= self.unions.len() {
                return Err(malformed(format!("mass {} does not exist", masses[i])));
            }
            if i > 0 && masses[i] <= masses[i - 1] {
                return Err(malformed("masses are not ascending".to_owned()));
            }
            if (i == 0 && parts[0] != 0) || parts[i] > max_part + 1 {
                return Err(malformed(
                    "parts are not numbered in order of first appearance".to_owned(),
                ));
            }
            max_part = max_part.max(parts[i]);
        }
        for (i, &m) in masses.iter().enumerate() {
            let found = self.unions[m.index()];
            // Already in its new union: the event was applied before (idempotent).
            if found != event.union && found != event.new_union_of(i) {
                return Err(ApplyError::Inconsistent {
                    sequence: event.sequence,
                    mass: m.0,
                    found: found.0,
                    union: event.union.0,
                });
            }
        }
        Ok(())
    }

    /// Resynchronises from a full union-membership snapshot reflecting the first `split_events`
    /// events (dated ≤ `step`): every sewn face whose masses parted at some corner is unsewn. Unions
    /// only ever split, so the sewing state is a function of the membership.
    pub fn resync(
        &mut self,
        unions: &[UnionId],
        split_events: u64,
        step: u64,
    ) -> Result<u64, ResyncError> {
        if unions.len() != self.unions.len() {
            return Err(ResyncError::Length {
                found: unions.len(),
                expected: self.unions.len(),
            });
        }
        if split_events < self.next_sequence {
            return Err(ResyncError::Older {
                snapshot: split_events,
                applied: self.next_sequence,
            });
        }
        check_unions(unions).map_err(|(mass, union)| ResyncError::BadUnion { mass, union })?;
        self.unions.copy_from_slice(unions);
        let before = self.faces_unsewn;
        for e in 0..self.entity_count {
            for f in 0..FACES {
                if self.free_faces[e] & (1 << f) != 0 {
                    continue;
                }
                let base = dart_of(e, local_dart(f, 0, 0));
                let apart = (0..DARTS_PER_FACE).step_by(2).any(|k| {
                    let x = base + k;
                    let y = self.gmap.alpha_array(3)[x] as usize;
                    self.union_of_dart(x) != self.union_of_dart(y)
                });
                if apart {
                    self.unsew_face(EntityId(e as u32), f);
                }
            }
        }
        self.next_sequence = split_events;
        self.last_step = step;
        self.all_dirty = true;
        self.fragments_dirty = true;
        Ok(self.faces_unsewn - before)
    }

    /// The volume corners of a topological vertex, from one of them: ≤ 8 corners linked through sewn
    /// faces (the vertex orbit ⟨α1, α2, α3⟩ read corner by corner).
    fn vertex_corners(&self, vc: usize, out: &mut [u32; 8]) -> usize {
        let alpha3 = self.gmap.alpha_array(3);
        out[0] = vc as u32;
        // Per queued corner, the faces not to follow: the one it was reached through leads back.
        let mut skip = [0u8; 8];
        let mut len = 1;
        let mut head = 0;
        while head < len {
            let x = out[head] as usize;
            let (e, c) = (x / CORNERS, x % CORNERS);
            let open = !self.free_faces[e] & !skip[head] & CORNER_FACE_MASK[c];
            head += 1;
            if open == 0 {
                continue;
            }
            for &l in &CORNER_FACE_DARTS[c] {
                if open & (1 << (l as usize / DARTS_PER_FACE)) == 0 {
                    continue;
                }
                let y = alpha3[dart_of(e, l as usize)] as usize;
                let yl = y % DARTS_PER_VOLUME;
                let yc = (y / DARTS_PER_VOLUME * CORNERS + DART_CORNER[yl] as usize) as u32;
                if !out[..len].contains(&yc) && len < out.len() {
                    out[len] = yc;
                    skip[len] = 1 << (yl / DARTS_PER_FACE);
                    len += 1;
                }
            }
        }
        len
    }

    fn refresh_vertex_of(&mut self, vc: usize) {
        let (e, c) = (vc / CORNERS, vc % CORNERS);
        let mask = CORNER_FACE_MASK[c];
        if self.free_faces[e] & mask == mask {
            // All 3 faces at the corner are free: the corner is a vertex on its own.
            self.vertex[vc] = VertexId(self.mass_at[vc].0);
            return;
        }
        let mut corners = [0u32; 8];
        let len = self.vertex_corners(vc, &mut corners);
        let id = corners[..len]
            .iter()
            .map(|&c| self.mass_at[c as usize].0)
            .min()
            .unwrap_or(u32::MAX);
        for &c in &corners[..len] {
            self.vertex[c as usize] = VertexId(id);
        }
    }

    /// Brings the vertex ids and fragments up to date (after unsews). Cost: O(changed corners) for
    /// vertices, O(entities) for fragments when any face was unsewn.
    pub fn refresh(&mut self) {
        self.refresh_vertices();
        if self.fragments_dirty {
            self.refresh_fragments();
        }
    }

    /// Brings the vertex ids of the boundary faces' corners up to date: O(corners of the faces
    /// unsewn since the last refresh), or O(boundary faces) after a resync or a long drain.
    pub fn refresh_vertices(&mut self) {
        const NONE: VertexId = VertexId(u32::MAX);
        // Beyond this many dirty faces, recomputing every free corner costs less.
        if (self.unsewn.len() - self.refreshed) * 2 > dirty_capacity(self.vertex.len()) {
            self.all_dirty = true;
        }
        if self.all_dirty {
            // Only the corners of α3-free faces are published: compute those (and their orbits).
            self.vertex.fill(NONE);
            for e in 0..self.entity_count {
                let mut free = self.free_faces[e];
                while free != 0 {
                    let f = free.trailing_zeros() as usize;
                    free &= free - 1;
                    for &c in &FACE_CORNERS[f] {
                        let vc = e * CORNERS + c as usize;
                        if self.vertex[vc] == NONE {
                            self.refresh_vertex_of(vc);
                        }
                    }
                }
            }
            self.all_dirty = false;
        } else {
            // Every corner whose orbit changed is in the new orbit of a corner of a dirty face:
            // clear those corners, then recompute each orbit once.
            let unsewn = core::mem::take(&mut self.unsewn);
            let corners = |i: &u32| {
                let (e, f) = (*i as usize / FACES, *i as usize % FACES);
                FACE_CORNERS[f].map(move |c| e * CORNERS + c as usize)
            };
            let dirty = || unsewn[self.refreshed..].iter().flatten().flat_map(corners);
            for vc in dirty() {
                self.vertex[vc] = NONE;
            }
            for vc in dirty() {
                if self.vertex[vc] == NONE {
                    self.refresh_vertex_of(vc);
                }
            }
            self.unsewn = unsewn;
        }
        self.refreshed = self.unsewn.len();
    }

    /// Recomputes the fragments: connected components of volumes through sewn faces, by union-find
    /// over the entities (every root is the smallest entity of its component). O(entities).
    pub fn refresh_fragments(&mut self) {
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                let up = p[p[x as usize] as usize];
                p[x as usize] = up;
                x = up;
            }
            x
        }
        let p = &mut self.fragment;
        for (e, slot) in p.iter_mut().enumerate() {
            *slot = e as u32;
        }
        for (e, (&free, neighbour)) in self
            .free_faces
            .iter()
            .zip(self.neighbour.chunks_exact(FACES))
            .enumerate()
        {
            let mut sewn = !free & 0b11_1111;
            while sewn != 0 {
                let f = sewn.trailing_zeros() as usize;
                sewn &= sewn - 1;
                // A sewn face is sewn to its construction partner (faces are only unsewn).
                let other = neighbour[f];
                if other as usize <= e {
                    continue;
                }
                let (ra, rb) = (find(p, e as u32), find(p, other));
                if ra < rb {
                    p[rb as usize] = ra;
                } else if rb < ra {
                    p[ra as usize] = rb;
                }
            }
        }
        let mut count = 0;
        for e in 0..self.entity_count {
            let r = find(p, e as u32);
            p[e] = r;
            if r as usize == e {
                count += 1;
            }
        }
        self.fragment_count = count;
        self.fragments_dirty = false;
    }

    /// Number of fragments (as of the last [`Topology::refresh`]).
    pub fn fragment_count(&self) -> usize {
        self.fragment_count
    }

    /// The fragment of every entity (as of the last [`Topology::refresh`]).
    pub fn fragments(&self) -> impl ExactSizeIterator<Item = FragmentId> + '_ {
        self.fragment.iter().map(|&f| FragmentId(f))
    }

    /// The topological vertex of a mass's corner: the smallest mass over the corners of its vertex
    /// orbit ⟨α1, α2, α3⟩. O(orbit) = O(1) (at most 8 corners); always current.
    pub fn vertex_of(&self, m: MassId) -> VertexId {
        let mut corners = [0u32; 8];
        let len = self.vertex_corners(self.corner_of[m.index()] as usize, &mut corners);
        VertexId(
            corners[..len]
                .iter()
                .map(|&c| self.mass_at[c as usize].0)
                .min()
                .unwrap_or(m.0),
        )
    }

    /// The α3-free faces sorted by `(entity, face)`, as of the last [`Topology::refresh`]. Yields
    /// exactly [`Topology::boundary_face_count`] faces.
    pub fn boundary_faces(&self) -> BoundaryFaces<'_> {
        BoundaryFaces {
            topo: self,
            entity: 0,
            pending: if self.entity_count > 0 {
                self.free_faces[0]
            } else {
                0
            },
        }
    }

    fn boundary_face(&self, e: usize, f: usize) -> BoundaryFace {
        let c = &FACE_CORNERS[f];
        let base = e * CORNERS;
        let masses = c.map(|c| self.mass_at[base + c as usize]);
        let vertices = c.map(|c| self.vertex[base + c as usize]);
        BoundaryFace {
            masses,
            vertices,
            entity: EntityId(e as u32),
            fragment: FragmentId(self.fragment[e]),
            face: f as u8,
            kind: if self.original[e] & (1 << f) != 0 {
                face_kind::CRACK
            } else {
                face_kind::EXTERIOR
            },
            reserved: [0; 2],
        }
    }

    /// Checks everything: the G-map conditions, the hexahedron layout of α0..α2, α3 linking
    /// coincident corners of whole faces, the association, the union-id contract, the sewing rule
    /// against the union membership (sewn ⇔ the 4 corner masses share unions with the other
    /// entity's), and the bookkeeping.
    pub fn is_valid(&self) -> Result<(), InvalidTopology> {
        // The G-map conditions, specialised: α0..α2 must equal the hexahedron layout, whose 48-dart
        // tables are involutions with α0∘α2 an involution (checked here, once); then only α3's
        // conditions read the map (`GMap3::is_valid` is the generic check, same result).
        for l in 0..DARTS_PER_VOLUME {
            let t = |a: &[u8; DARTS_PER_VOLUME], x: usize| a[x] as usize;
            for a in [&ALPHA0, &ALPHA1, &ALPHA2] {
                if t(a, t(a, l)) != l {
                    return Err(InvalidTopology::Layout {
                        dart: l as u32,
                        i: 0,
                    });
                }
            }
            if t(&ALPHA0, t(&ALPHA2, l)) != t(&ALPHA2, t(&ALPHA0, l)) {
                return Err(InvalidTopology::Layout {
                    dart: l as u32,
                    i: 2,
                });
            }
        }
        for i in 0..3 {
            let ai = self.gmap.alpha_array(i);
            for (e, volume) in ai.chunks_exact(DARTS_PER_VOLUME).enumerate() {
                let base = (e * DARTS_PER_VOLUME) as u32;
                let same = volume
                    .iter()
                    .zip(&VOLUME_TEMPLATE)
                    .fold(true, |ok, (&x, t)| ok & (x == t[i] + base));
                if !same {
                    let l = (0..DARTS_PER_VOLUME)
                        .find(|&l| volume[l] != VOLUME_TEMPLATE[l][i] + base)
                        .unwrap_or(0);
                    return Err(InvalidTopology::Layout {
                        dart: base + l as u32,
                        i,
                    });
                }
            }
        }
        let alpha3 = self.gmap.alpha_array(3);
        let n = alpha3.len();
        for (d, &y) in alpha3.iter().enumerate() {
            let y = y as usize;
            // α0 flips the last bit (volumes start at even darts); α1 is a table lookup.
            let (l, yl) = (d % DARTS_PER_VOLUME, y % DARTS_PER_VOLUME);
            let error = if y >= n {
                Some(ValidityError::OutOfRange {
                    i: 3,
                    dart: d as u32,
                    image: y as u32,
                })
            } else if alpha3[y] as usize != d {
                Some(ValidityError::NotInvolution {
                    i: 3,
                    dart: d as u32,
                })
            } else if alpha3[d ^ 1] as usize != y ^ 1 {
                Some(ValidityError::CompositionNotInvolution {
                    i: 0,
                    j: 3,
                    dart: d as u32,
                })
            } else if alpha3[d - l + ALPHA1[l] as usize] as usize != y - yl + ALPHA1[yl] as usize {
                Some(ValidityError::CompositionNotInvolution {
                    i: 1,
                    j: 3,
                    dart: d as u32,
                })
            } else {
                None
            };
            if let Some(e) = error {
                return Err(e.into());
            }
        }
        // With α0..α2 as in the layout, the 6 darts of `CORNER_DARTS[c]` are exactly a volume-corner
        // orbit ⟨α1, α2⟩ (unit-tested in `layout`), so the association holds iff the two tables are
        // inverse bijections.
        for (m, &vc) in self.corner_of.iter().enumerate() {
            if vc as usize >= self.mass_at.len() || self.mass_at[vc as usize].index() != m {
                return Err(InvalidTopology::Association { mass: m as u32 });
            }
        }
        check_unions(&self.unions)
            .map_err(|(mass, union)| InvalidTopology::Union { mass, union })?;
        // Unions → masses, for the "unsewn but still together" check.
        let n = self.unions.len();
        let mut start = vec![0u32; n + 1];
        for u in &self.unions {
            start[u.index() + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; n];
        for (m, u) in self.unions.iter().enumerate() {
            members[fill[u.index()] as usize] = m as u32;
            fill[u.index()] += 1;
        }
        let mut boundary = 0;
        for e in 0..self.entity_count {
            for f in 0..FACES {
                let base = dart_of(e, local_dart(f, 0, 0));
                let free = alpha3[base] as usize == base;
                if free != (self.free_faces[e] & (1 << f) != 0) {
                    return Err(InvalidTopology::Bookkeeping(format!(
                        "entity {e} face {f}: free-face bit disagrees with alpha3"
                    )));
                }
                if free {
                    boundary += 1;
                    if let Some(other) = self.face_partner_by_unions(e, f, &start, &members) {
                        return Err(InvalidTopology::UnsewnTogether {
                            entity: e as u32,
                            face: f as u32,
                            other: other as u32,
                        });
                    }
                    continue;
                }
                if self.original[e] & (1 << f) == 0 {
                    return Err(InvalidTopology::Bookkeeping(format!(
                        "entity {e} face {f} is sewn but was exterior at construction"
                    )));
                }
                let other_face = alpha3[base] as usize / DARTS_PER_FACE;
                if self.neighbour[e * FACES + f] as usize
                    != alpha3[base] as usize / DARTS_PER_VOLUME
                {
                    return Err(InvalidTopology::Bookkeeping(format!(
                        "entity {e} face {f}: sewn to entity {}, its neighbour is entity {}",
                        alpha3[base] as usize / DARTS_PER_VOLUME,
                        self.neighbour[e * FACES + f]
                    )));
                }
                for k in 0..DARTS_PER_FACE {
                    let x = base + k;
                    let y = alpha3[x] as usize;
                    if y / DARTS_PER_FACE != other_face
                        || y / DARTS_PER_VOLUME == e
                        || (k % 2 == 0 && self.union_of_dart(x) != self.union_of_dart(y))
                    {
                        let corner = DART_CORNER[x % DARTS_PER_VOLUME] as u32;
                        if y / DARTS_PER_FACE != other_face || y / DARTS_PER_VOLUME == e {
                            return Err(InvalidTopology::Alpha3 {
                                dart: x as u32,
                                image: y as u32,
                            });
                        }
                        return Err(InvalidTopology::SewnApart {
                            entity: e as u32,
                            face: f as u32,
                            corner,
                        });
                    }
                }
            }
        }
        if boundary != self.boundary_count {
            return Err(InvalidTopology::Bookkeeping(format!(
                "{boundary} free faces, the count says {}",
                self.boundary_count
            )));
        }
        Ok(())
    }

    /// Another entity's face whose 4 corner masses share unions with this face's, if any.
    fn face_partner_by_unions(
        &self,
        e: usize,
        f: usize,
        start: &[u32],
        members: &[u32],
    ) -> Option<usize> {
        let key = sort4(self.face_unions(e, f));
        let u0 = key[0] as usize;
        for &m in &members[start[u0] as usize..start[u0 + 1] as usize] {
            let vc = self.corner_of[m as usize] as usize;
            let (b, c) = (vc / CORNERS, vc % CORNERS);
            if b == e {
                continue;
            }
            for &l in &CORNER_FACE_DARTS[c] {
                let g = l as usize / DARTS_PER_FACE;
                if sort4(self.face_unions(b, g)) == key {
                    return Some(b);
                }
            }
        }
        None
    }
}

/// No α3 partner: the face is on the exterior.
const NO_PARTNER: u32 = u32::MAX;

/// The 4 corner unions of face `f` of entity `e`.
#[inline]
fn face_unions(mass_at: &[MassId], unions: &[UnionId], e: usize, f: usize) -> [u32; 4] {
    let c = &FACE_CORNERS[f];
    let u = |k: usize| unions[mass_at[e * CORNERS + c[k] as usize].index()].0;
    [u(0), u(1), u(2), u(3)]
}

/// Finds, for every face `6·e + f`, the other entity's face that shares its 4 corner unions, if
/// any: `NO_PARTNER`, or `(6·b + g) << 3 | p0 << 1 | forward` where `p0` is the position in the
/// partner's face of this face's corner 0 and `forward` whether the partner's corners run the same
/// way. Faces are bucketed by their smallest corner union (a counting sort), then matched within
/// each small bucket.
fn match_faces(
    entity_count: usize,
    mass_at: &[MassId],
    unions: &[UnionId],
) -> Result<Vec<u32>, ModelError> {
    let faces = entity_count * FACES;
    let n = unions.len();
    let mut keys: Vec<[u32; 4]> = Vec::with_capacity(faces);
    let mut start = vec![0u32; n + 1];
    for e in 0..entity_count {
        for f in 0..FACES {
            let k = sort4(face_unions(mass_at, unions, e, f));
            if k[0] == k[1] || k[1] == k[2] || k[2] == k[3] {
                return Err(ModelError::CollapsedFace {
                    entity: e as u32,
                    face: f as u32,
                });
            }
            start[k[0] as usize + 1] += 1;
            keys.push(k);
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; faces];
    for (i, k) in keys.iter().enumerate() {
        let slot = &mut fill[k[0] as usize];
        order[*slot as usize] = i as u32;
        *slot += 1;
    }
    drop(fill);
    let mut partner = vec![NO_PARTNER; faces];
    for b in 0..n {
        let bucket = &order[start[b] as usize..start[b + 1] as usize];
        for (x, &i) in bucket.iter().enumerate() {
            let non_manifold = ModelError::NonManifold {
                entity: i / FACES as u32,
                face: i % FACES as u32,
            };
            let mut found = None;
            for &j in &bucket[x + 1..] {
                if keys[i as usize] == keys[j as usize] {
                    if found.is_some() {
                        return Err(non_manifold);
                    }
                    found = Some(j as usize);
                }
            }
            if let Some(j) = found {
                // Faces before `i` that match it were paired with it already: a third face.
                if partner[i as usize] != NO_PARTNER {
                    return Err(non_manifold);
                }
                let i = i as usize;
                partner[i] = orient(mass_at, unions, i, j)?;
                partner[j] = orient(mass_at, unions, j, i)?;
            }
        }
    }
    Ok(partner)
}

/// The match code of face `i = 6·A + f` against face `j = 6·B + g` (see [`match_faces`]).
fn orient(mass_at: &[MassId], unions: &[UnionId], i: usize, j: usize) -> Result<u32, ModelError> {
    let (a, f) = (i / FACES, i % FACES);
    let (b, g) = (j / FACES, j % FACES);
    let mismatch = ModelError::Mismatch {
        a_entity: a as u32,
        a_face: f as u32,
        b_entity: b as u32,
        b_face: g as u32,
    };
    if a == b {
        return Err(mismatch);
    }
    let ua = face_unions(mass_at, unions, a, f);
    let ub = face_unions(mass_at, unions, b, g);
    let pos = |u: u32| ub.iter().position(|&x| x == u);
    let (Some(p0), Some(p1)) = (pos(ua[0]), pos(ua[1])) else {
        return Err(mismatch);
    };
    // B's face runs the other way round seen from A (or the same way if the model mirrors an
    // entity); anything else is a twisted match.
    let forward = p1 == (p0 + 1) % 4;
    if !(forward || p0 == (p1 + 1) % 4) || ub[(p0 + 2) % 4] != ua[2] {
        return Err(mismatch);
    }
    Ok(((j as u32) << 3) | ((p0 as u32) << 1) | u32::from(forward))
}

/// Writes α3 of one face's 8 darts (`first` = the face's first dart): to the partner's darts at the
/// same nodes and edges, or to themselves (3-free). This is what `sew::<3>` does after its walk,
/// done arithmetically from the layout.
#[inline]
fn link_face(face: &mut [u32], first: u32, code: u32) {
    if code == NO_PARTNER {
        for (k, x) in face.iter_mut().enumerate() {
            *x = first + k as u32;
        }
        return;
    }
    let j = (code >> 3) as usize;
    let (b, g) = (j / FACES, j % FACES);
    let p0 = ((code >> 1) & 3) as usize;
    let forward = code & 1 == 1;
    let position = |q: usize| {
        if forward {
            (p0 + q) % 4
        } else {
            (p0 + 4 - q) % 4
        }
    };
    for k in 0..4 {
        for end in 0..2 {
            let (q, q_other) = ((k + end) % 4, (k + 1 - end) % 4);
            let (pb, pb_other) = (position(q), position(q_other));
            let lb = if pb_other == (pb + 1) % 4 {
                local_dart(g, pb, 0)
            } else {
                local_dart(g, pb_other, 1)
            };
            face[2 * k + end] = dart_of(b, lb) as u32;
        }
    }
}

/// Iterator over the boundary faces (see [`Topology::boundary_faces`]).
#[derive(Debug, Clone)]
pub struct BoundaryFaces<'a> {
    topo: &'a Topology,
    entity: usize,
    pending: u8,
}

impl Iterator for BoundaryFaces<'_> {
    type Item = BoundaryFace;

    #[inline]
    fn next(&mut self) -> Option<BoundaryFace> {
        while self.pending == 0 {
            self.entity += 1;
            if self.entity >= self.topo.entity_count {
                return None;
            }
            self.pending = self.topo.free_faces[self.entity];
        }
        let f = self.pending.trailing_zeros() as usize;
        self.pending &= self.pending - 1;
        Some(self.topo.boundary_face(self.entity, f))
    }
}

/// Per corner, the bits of the 3 faces that hold it.
const CORNER_FACE_MASK: [u8; CORNERS] = {
    let mut t = [0u8; CORNERS];
    let mut c = 0;
    while c < CORNERS {
        let mut i = 0;
        while i < 3 {
            t[c] |= 1 << (CORNER_FACE_DARTS[c][i] as usize / DARTS_PER_FACE);
            i += 1;
        }
        c += 1;
    }
    t
};

/// Faces queued for a vertex-id refresh before a refresh of every boundary corner is cheaper.
fn dirty_capacity(masses: usize) -> usize {
    (masses / 8).max(64)
}

/// Checks the union-id contract: every mass's union is a mass id ≤ its own, in its own union.
fn check_unions(unions: &[UnionId]) -> Result<(), (u32, u32)> {
    for (m, u) in unions.iter().enumerate() {
        if u.index() > m || unions[u.index()] != *u {
            return Err((m as u32, u.0));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{UnionTracker, box_model, voxel_model};
    use crate::gmap::Orbit;

    fn build(model: &crate::fixtures::Model) -> Topology {
        Topology::from_model(&model.header, &model.masses).unwrap()
    }

    #[test]
    fn a_box_has_the_cells_of_its_lattice() {
        for (nx, ny, nz) in [(1, 1, 1), (2, 1, 1), (3, 2, 2), (4, 3, 2)] {
            let topo = build(&box_model(nx, ny, nz));
            topo.is_valid().unwrap();
            let mut g = topo.gmap().clone();
            let (x, y, z) = (nx as usize, ny as usize, nz as usize);
            let v = (x + 1) * (y + 1) * (z + 1);
            let e = x * (y + 1) * (z + 1) + (x + 1) * y * (z + 1) + (x + 1) * (y + 1) * z;
            let f = (x + 1) * y * z + x * (y + 1) * z + x * y * (z + 1);
            assert_eq!(g.count_orbits(Orbit::VERTEX), Ok(v), "{nx}x{ny}x{nz}");
            assert_eq!(g.count_orbits(Orbit::EDGE), Ok(e));
            assert_eq!(g.count_orbits(Orbit::CELL_FACE), Ok(f));
            assert_eq!(g.count_orbits(Orbit::VOLUME), Ok(x * y * z));
            assert_eq!(g.count_orbits(Orbit::CONNECTED_COMPONENT), Ok(1));
            let exterior = 2 * (x * y + y * z + x * z);
            assert_eq!(topo.boundary_face_count(), exterior);
            assert_eq!(topo.boundary_faces().count(), exterior);
            assert_eq!(topo.fragment_count(), 1);
        }
    }

    #[test]
    fn association_is_constant_time_both_ways() {
        let model = box_model(3, 2, 2);
        let topo = build(&model);
        for (m, mm) in model.masses.iter().enumerate() {
            let m = MassId(m as u32);
            assert_eq!(topo.corner_of(m), (mm.entity, mm.corner));
            assert_eq!(topo.mass_at(mm.entity, mm.corner as usize), m);
            let darts = topo.volume_corner_of(m);
            let mut orbit = topo.gmap().volume_corner(darts[0]);
            orbit.sort_unstable();
            assert_eq!(orbit, darts);
            for d in darts {
                assert_eq!(topo.mass_of(d), m);
            }
        }
    }

    #[test]
    fn fully_split_gives_six_faces_and_one_fragment_per_entity() {
        let model = box_model(3, 3, 2);
        let mut topo = build(&model);
        let mut tracker = UnionTracker::new(&model.masses);
        for ev in tracker.split_all(5) {
            topo.apply(&ev).unwrap();
        }
        topo.refresh();
        topo.is_valid().unwrap();
        assert_eq!(topo.boundary_face_count(), 18 * 6);
        assert_eq!(topo.fragment_count(), 18);
        assert_eq!(topo.faces_unsewn(), 2 * 3 * 2 + 3 * 2 * 2 + 3 * 3);
        for face in topo.boundary_faces() {
            assert_eq!(face.fragment.0, face.entity.0);
            let interior = topo.was_sewn(face.entity, face.face as usize);
            let kind = if interior {
                face_kind::CRACK
            } else {
                face_kind::EXTERIOR
            };
            assert_eq!(face.kind, kind);
            // Every corner is its own vertex now.
            assert_eq!(face.vertices.map(|v| v.0), face.masses.map(|m| m.0));
        }
        assert_eq!(topo.last_step(), 5);
    }

    #[test]
    fn a_face_stays_sewn_until_its_first_corner_parts() {
        // Two entities side by side along x: the shared face has 4 nodes.
        let model = box_model(2, 1, 1);
        let mut topo = build(&model);
        let mut tracker = UnionTracker::new(&model.masses);
        let shared: Vec<UnionId> = FACE_CORNERS[1]
            .iter()
            .map(|&c| tracker.unions()[c as usize])
            .collect();
        // Splitting one node into two parts unsews the face at once.
        let ev = tracker.split(shared[2], 1, |i| i as u32).unwrap();
        let applied = topo.apply(&ev).unwrap();
        assert_eq!(applied.faces_unsewn, 1);
        topo.refresh();
        topo.is_valid().unwrap();
        assert_eq!((topo.boundary_face_count(), topo.fragment_count()), (12, 2));
        // Re-applying is a no-op; a later sequence is a gap.
        assert!(topo.apply(&ev).unwrap().skipped);
        let mut later = ev;
        later.sequence = 5;
        assert_eq!(
            topo.apply(&later),
            Err(ApplyError::Gap {
                expected: 1,
                found: 5
            })
        );
    }

    #[test]
    fn vertex_ids_are_the_smallest_mass_of_the_vertex_orbit() {
        let model = box_model(3, 2, 2);
        let mut topo = build(&model);
        let mut tracker = UnionTracker::new(&model.masses);
        let targets = tracker.splittable();
        for (n, u) in targets.into_iter().enumerate().filter(|(n, _)| n % 3 == 0) {
            if let Some(ev) = tracker.split(u, n as u64, |i| (i % 2) as u32) {
                topo.apply(&ev).unwrap();
            }
        }
        topo.refresh();
        topo.is_valid().unwrap();
        for m in 0..topo.mass_count() as u32 {
            let d = topo.volume_corner_of(MassId(m))[0];
            let expected = topo
                .gmap()
                .vertex(d)
                .iter()
                .map(|&x| topo.mass_of(x).0)
                .min()
                .unwrap();
            assert_eq!(topo.vertex_of(MassId(m)).0, expected, "mass {m}");
        }
    }

    #[test]
    fn voxel_shapes_sew_only_where_cells_touch() {
        // An L of three cells plus one cell touching only along an edge.
        let cells = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]];
        let topo = build(&voxel_model(&cells, 0.5));
        topo.is_valid().unwrap();
        assert_eq!(topo.boundary_face_count(), 4 * 6 - 2 * 2);
        assert_eq!(topo.fragment_count(), 2);
        assert!(!topo.is_face_free(EntityId(0), 1));
        assert!(!topo.is_face_free(EntityId(0), 3));
        assert!(topo.is_face_free(EntityId(3), 0));
    }

    #[test]
    fn resync_reaches_the_state_of_incremental_application() {
        let model = box_model(4, 3, 2);
        let mut incremental = build(&model);
        let mut late = build(&model);
        let mut tracker = UnionTracker::new(&model.masses);
        for (n, u) in tracker.splittable().into_iter().enumerate() {
            if n % 2 == 0
                && let Some(ev) = tracker.split(u, n as u64, |i| (i / 2) as u32)
            {
                incremental.apply(&ev).unwrap();
            }
        }
        let events = tracker.split_events();
        late.resync(tracker.unions(), events, 99).unwrap();
        incremental.refresh();
        late.refresh();
        late.is_valid().unwrap();
        assert_eq!(late.split_events(), events);
        let a: Vec<BoundaryFace> = incremental.boundary_faces().collect();
        let b: Vec<BoundaryFace> = late.boundary_faces().collect();
        assert_eq!(a, b);
        assert_eq!(
            late.resync(tracker.unions(), 0, 0),
            Err(ResyncError::Older {
                snapshot: 0,
                applied: events
            })
        );
        assert!(matches!(
            late.resync(&tracker.unions()[1..], events, 0),
            Err(ResyncError::Length { .. })
        ));
    }

    #[test]
    fn bad_models_are_refused_with_the_ids_involved() {
        let model = box_model(2, 1, 1);
        let mut bad = model.masses.clone();
        bad[3].corner = 2;
        assert_eq!(
            Topology::from_model(&model.header, &bad).unwrap_err(),
            ModelError::DuplicateCorner {
                entity: 0,
                corner: 2,
                first: 2,
                second: 3
            }
        );
        let mut bad = model.masses.clone();
        bad[9].initial_union = UnionId(10);
        assert!(matches!(
            Topology::from_model(&model.header, &bad),
            Err(ModelError::BadUnion { mass: 9, union: 10 })
        ));
        let mut bad = model.masses.clone();
        bad[5].entity = EntityId(7);
        assert!(matches!(
            Topology::from_model(&model.header, &bad),
            Err(ModelError::OutOfRange { mass: 5, .. })
        ));
        let mut header = model.header;
        header.entity_count = 3;
        assert!(matches!(
            Topology::from_model(&header, &model.masses),
            Err(ModelError::Counts { .. })
        ));
        // All corners of entity 0 in one union: its faces collapse.
        let mut bad = model.masses.clone();
        for m in bad.iter_mut().take(8) {
            m.initial_union = UnionId(0);
        }
        for m in bad.iter_mut().skip(8) {
            if m.initial_union.0 < 8 {
                m.initial_union = UnionId(0);
            }
        }
        assert!(matches!(
            Topology::from_model(&model.header, &bad),
            Err(ModelError::CollapsedFace { entity: 0, .. })
        ));
    }

    #[test]
    fn malformed_and_inconsistent_events_are_refused_before_any_change() {
        let model = box_model(2, 1, 1);
        let mut topo = build(&model);
        let mut tracker = UnionTracker::new(&model.masses);
        let u = tracker.unions()[1];
        let ev = tracker.split(u, 1, |i| i as u32).unwrap();
        let mut bad = ev;
        bad.parts[0] = 1;
        assert!(matches!(
            topo.apply(&bad),
            Err(ApplyError::Malformed { .. })
        ));
        let mut bad = ev;
        bad.union = UnionId(0);
        assert!(matches!(
            topo.apply(&bad),
            Err(ApplyError::Malformed { .. })
        ));
        let mut bad = ev;
        bad.masses[1] = MassId(1_000);
        assert!(matches!(
            topo.apply(&bad),
            Err(ApplyError::Malformed { .. })
        ));
        // Masses of another union.
        let mut bad = ev;
        bad.masses[0] = MassId(0);
        bad.union = UnionId(0);
        assert!(matches!(
            topo.apply(&bad),
            Err(ApplyError::Inconsistent { .. })
        ));
        topo.is_valid().unwrap();
        assert_eq!(topo.split_events(), 0);
        topo.apply(&ev).unwrap();
        assert_eq!(topo.split_events(), 1);
    }

    #[test]
    fn is_valid_catches_a_face_sewn_across_parted_unions() {
        let model = box_model(2, 1, 1);
        let mut topo = build(&model);
        // Change the membership behind the map's back.
        let m = topo.mass_at(EntityId(1), 0);
        topo.unions[m.index()] = UnionId(m.0);
        assert!(matches!(
            topo.is_valid(),
            Err(InvalidTopology::SewnApart { .. }) | Err(InvalidTopology::Union { .. })
        ));
    }

    #[test]
    fn construction_links_exactly_what_sew3_links() {
        // Rebuild the 3×2×2 box's α3 with the G-map vocabulary: free every face, then `sew::<3>`
        // each originally sewn pair from one dart pair; the arrays must be identical.
        let model = box_model(3, 2, 2);
        let topo = build(&model);
        let mut g = topo.gmap().clone();
        for d in 0..g.dart_count() as u32 {
            let d = DartId(d);
            if !g.is_free::<3>(d) {
                g.unsew::<3>(d).unwrap();
            }
        }
        for e in 0..topo.entity_count() {
            for f in 0..FACES {
                let d = topo.face_dart(EntityId(e as u32), f);
                let other = topo.gmap().alpha::<3>(d);
                if other != d && g.is_free::<3>(d) {
                    assert!(g.is_sewable::<3>(d, other));
                    g.sew::<3>(d, other).unwrap();
                }
            }
        }
        assert_eq!(g.alpha_array(3), topo.gmap().alpha_array(3));
        assert!(g.is_valid().is_ok());
    }

    #[test]
    fn is_valid_catches_broken_involutions_like_the_generic_check() {
        let model = box_model(2, 1, 1);
        let mut topo = build(&model);
        assert!(topo.gmap().is_valid().is_ok());
        // One α3 link between two exterior faces: α0∘α3 breaks.
        let (a, b) = (
            topo.face_dart(EntityId(0), 2),
            topo.face_dart(EntityId(1), 2),
        );
        topo.gmap.link_alpha::<3>(a, b);
        let generic = topo.gmap().is_valid().unwrap_err();
        assert_eq!(topo.is_valid(), Err(InvalidTopology::GMap(generic)));
        topo.gmap.unlink_alpha::<3>(a);
        topo.is_valid().unwrap();
        // An α1 that differs from the layout.
        let d = DartId(5);
        let (x, y) = (topo.gmap().alpha::<1>(d), topo.gmap().alpha::<1>(DartId(9)));
        topo.gmap.link_alpha::<1>(d, DartId(9));
        topo.gmap.link_alpha::<1>(x, y);
        assert!(matches!(
            topo.is_valid(),
            Err(InvalidTopology::Layout { i: 1, .. })
        ));
    }

    fn digest(faces: impl Iterator<Item = BoundaryFace>) -> String {
        let mut h = blake3::Hasher::new();
        for f in faces {
            for m in f.masses {
                h.update(&m.0.to_le_bytes());
            }
            for v in f.vertices {
                h.update(&v.0.to_le_bytes());
            }
            h.update(&f.entity.0.to_le_bytes());
            h.update(&f.fragment.0.to_le_bytes());
            h.update(&[f.face, f.kind]);
        }
        h.finalize().to_hex()[..16].to_owned()
    }

    #[test]
    fn boundary_faces_are_pinned_by_a_golden_digest() {
        let model = box_model(4, 3, 2);
        let mut topo = build(&model);
        let mut tracker = UnionTracker::new(&model.masses);
        let mut s = 0x2545_f491_4f6c_dd1d_u64;
        let mut rng = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for step in 0..40 {
            let us = tracker.splittable();
            if us.is_empty() {
                break;
            }
            let u = us[(rng() % us.len() as u64) as usize];
            let bits = rng();
            if let Some(ev) = tracker.split(u, step, |i| ((bits >> i) & 1) as u32) {
                topo.apply(&ev).unwrap();
            }
        }
        topo.refresh();
        topo.is_valid().unwrap();
        let faces: Vec<BoundaryFace> = topo.boundary_faces().collect();
        assert_eq!(faces.len(), topo.boundary_face_count());
        assert!(
            faces
                .windows(2)
                .all(|w| (w[0].entity, w[0].face) < (w[1].entity, w[1].face))
        );
        assert_eq!(
            (
                faces.len(),
                topo.fragment_count(),
                digest(faces.into_iter())
            ),
            (130, 18, "85c15645db55ea85".to_owned())
        );
    }
}
