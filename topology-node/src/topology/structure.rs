//! The [`Topology`] itself: its G-map, the mass ↔ volume-corner association, the union membership,
//! the bookkeeping of which faces are free, the caches of the derived state; and the read-only
//! queries on them. The operations that change it live beside: [`super::build`],
//! [`super::apply`], [`super::derived`].

use super::indexing::{self, dart_of};
use crate::gmap::{DartId, GMap3};
use crate::layout::{CORNER_DARTS, DART_CORNER, DARTS_PER_VOLUME, local_dart};
use common::ids::{EntityId, MassId, UnionId, VertexId};
use common::lattice::CORNERS;

/// The model's topology: one hexahedron (48 darts) per entity, sewn along shared faces.
///
/// Dart layout: see [`crate::layout`]; dart `48·e + l` is local dart `l` of entity `e`.
#[derive(Debug, Clone)]
pub struct Topology {
    /// The map: 48 darts per entity (α0..α2 the layout's, α3 the sewing).
    pub(super) gmap: GMap3,
    /// Entities (volumes) of the model.
    pub(super) entity_count: usize,
    /// Volume corner `8·e + c` → its mass.
    pub(super) mass_at: Vec<MassId>,
    /// Mass → its volume corner `8·e + c`.
    pub(super) corner_of: Vec<u32>,
    /// The union of every mass.
    pub(super) unions: Vec<UnionId>,
    /// Per entity, bit f: face f is α3-free.
    pub(super) free_faces: Vec<u8>,
    /// Per entity, bit f: face f was sewn at construction.
    pub(super) original: Vec<u8>,
    /// α3-free faces.
    pub(super) boundary_count: usize,
    /// Split events applied: the sequence number of the next one.
    pub(super) next_sequence: u64,
    /// The step of the last event applied, or of the snapshot resynchronised from.
    pub(super) last_step: u64,
    /// Faces unsewn so far (each sewn pair once).
    pub(super) faces_unsewn: u64,
    /// Every face unsewn, in the order unsewn: its two sides (`6·e + f` each). The vertex refresh
    /// reads the entries since its last run, and [`crate::cracks`] places them all.
    pub(super) unsewn: Vec<[u32; 2]>,
    /// Topological vertex of every volume corner (`8·e + c`) on an α3-free face, valid unless
    /// dirty.
    pub(super) vertex: Vec<VertexId>,
    /// Entries of `unsewn` the vertices reflect: the faces after them are dirty, their corners'
    /// orbits changed.
    pub(super) refreshed: usize,
    /// Every vertex id is stale (after construction, a resync or a long drain).
    pub(super) all_dirty: bool,
    /// Per entity, the entity each of its +x, +y and +z faces was sewn to at construction
    /// (`u32::MAX`: none). The fragments' union-find reads it instead of α3 (each sewn face once,
    /// from its + side): 12 bytes an entity in one 0.6 MB array for 70×70×10, where α3's darts of
    /// a face lie one cache line apart per face.
    pub(super) plus: Vec<[u32; 3]>,
    /// The same for the −x, −y and −z faces (the vertex orbits walk both sides).
    pub(super) minus: Vec<[u32; 3]>,
    /// Where every construction partner lies at one offset per axis from its entity (a box
    /// numbered along its lattice, as the physics builds it): those offsets, so that
    /// [`Topology::neighbour`] computes a neighbour instead of loading it from `plus` / `minus`,
    /// whose 1.2 MB (70×70×10) the vertex orbits and the fragment searches read out of order.
    pub(super) strides: Option<[u32; 3]>,
    /// Mass `8·e + c` sits at corner `c` of entity `e` (as the physics numbers them): then
    /// [`Topology::corner_mass`] reads no `mass_at`.
    pub(super) masses_by_corner: bool,
    /// Per entity, its fragment (as of the last fragment refresh).
    pub(super) fragment: Vec<u32>,
    /// Fragments (as of the last fragment refresh).
    pub(super) fragment_count: usize,
    /// Every fragment must be recomputed (after construction or a resynchronisation).
    pub(super) fragments_all_dirty: bool,
    /// Entries of `unsewn` the fragments reflect.
    pub(super) fragments_refreshed: usize,
    /// The incremental fragments' scratch.
    pub(super) search: FragmentSearch,
}

/// Most entities: 48 darts each must fit a `u32` dart index.
pub const MAX_ENTITIES: u32 = u32::MAX / DARTS_PER_VOLUME as u32;

impl Topology {
    /// The entity face `f` of entity `e` was sewn to at construction. Only for a face that had a
    /// partner then: for one without, the tables give `u32::MAX` and the offsets a meaningless id.
    #[inline]
    pub(super) fn neighbour(&self, e: usize, f: usize) -> u32 {
        if let Some(s) = self.strides {
            // Only asked of faces that have a partner, which lies at the axis's offset.
            let e = e as u32;
            return if f & 1 == 1 {
                e.wrapping_add(s[f / 2])
            } else {
                e.wrapping_sub(s[f / 2])
            };
        }
        let side = if f & 1 == 1 { &self.plus } else { &self.minus };
        side[e][f / 2]
    }

    /// The mass at volume corner `vc` (`8·e + c`).
    #[inline(always)]
    pub(super) fn corner_mass(&self, vc: usize) -> u32 {
        if self.masses_by_corner {
            vc as u32
        } else {
            self.mass_at[vc].0
        }
    }

    /// The 4 corner unions of a face.
    #[inline]
    pub(super) fn face_unions(&self, e: usize, f: usize) -> [u32; 4] {
        indexing::face_unions(&self.mass_at, &self.unions, e, f)
    }

    #[inline(always)]
    pub(super) fn mass_of_dart_index(&self, d: usize) -> MassId {
        let e = d / DARTS_PER_VOLUME;
        MassId(self.corner_mass(e * CORNERS + DART_CORNER[d % DARTS_PER_VOLUME] as usize))
    }

    #[inline(always)]
    pub(super) fn union_of_dart(&self, d: usize) -> UnionId {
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
        MassId(self.corner_mass(entity.index() * CORNERS + corner))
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
            + (self.plus.capacity() + self.minus.capacity()) * 12
            + self.fragment.capacity() * 4
            + self.search.memory_bytes()
            + self.unsewn.capacity() * 8
    }
}

/// The scratch of the incremental fragments' searches ([`super::fragments`]), kept between
/// refreshes (no allocation once grown).
#[derive(Debug, Clone, Default)]
pub struct FragmentSearch {
    /// Per entity, the last search that saw it and from which side: `2·search + side`.
    pub(super) mark: Vec<u32>,
    /// The next search.
    pub(super) next: u32,
    /// The most entities the searches of one refresh may see before it falls back to the
    /// union-find (`None`: half the entities).
    pub(super) budget: Option<usize>,
    /// Refreshes done by the searches, and by the union-find.
    pub(super) counts: [u64; 2],
    /// Per side, the entities seen in the order seen (the queue: a head index walks it).
    pub(super) seen: [Vec<u32>; 2],
    /// Per entity, its faces unsewn since the last refresh and not yet taken by this one (bits in
    /// face order; all clear between refreshes).
    pub(super) pending: Vec<u8>,
}
