//! The three views of a frame, as in the paper's Fig. 7: the masses, the topology (sewn and unsewn
//! faces in distinct colours), and the geometry (the final surfaces).

use crate::affectation::{Affectation, AffectationError, is_finite};
use crate::mesh::{FaceClass, FragmentRange, INTERIOR, Mesh};
use common::ids::{FragmentId, MassId};
use common::lattice::{CORNERS, FACE_CORNERS, FACES};
use common::payload::{BoundaryFace, ModelMass, Position, face_kind};

/// Which view a frame shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum View {
    /// A small marker (octahedron) per mass, each drawn slightly towards its entity's centre so
    /// the copies of a Mass-union stay visible.
    Masses,
    /// Every entity as a slightly shrunk volume: faces still sewn in blue, exterior faces grey,
    /// crack (unsewn) faces orange.
    Topology,
    /// The final surfaces: the boundary faces welded by topological vertex, grouped by fragment.
    #[default]
    Geometry,
}

impl View {
    /// Lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Masses => "masses",
            Self::Topology => "topology",
            Self::Geometry => "geometry",
        }
    }
}

/// The 8 masses of every entity, from the model message (the topology is constructed from it, not
/// from a lattice assumption).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EntityTable {
    masses: Vec<[MassId; CORNERS]>,
}

/// The model message does not describe whole hexahedra.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EntityTableError {
    /// A mass names an entity beyond the header's count.
    #[error("model: mass {mass} names entity {entity}, but the model has {entities} entities")]
    EntityOutOfRange {
        /// The mass.
        mass: u32,
        /// Its entity.
        entity: u32,
        /// Entity count.
        entities: usize,
    },
    /// A mass names a corner outside 0..8.
    #[error("model: mass {mass} names corner {corner} (expected 0..8)")]
    CornerOutOfRange {
        /// The mass.
        mass: u32,
        /// Its corner.
        corner: u32,
    },
    /// Two masses claim the same corner of an entity.
    #[error("model: masses {first} and {second} both claim corner {corner} of entity {entity}")]
    DuplicateCorner {
        /// The entity.
        entity: u32,
        /// The corner.
        corner: u32,
        /// The first mass.
        first: u32,
        /// The second mass.
        second: u32,
    },
    /// An entity lacks a corner.
    #[error("model: entity {entity} has no mass at corner {corner}")]
    MissingCorner {
        /// The entity.
        entity: u32,
        /// The corner.
        corner: u32,
    },
}

impl EntityTable {
    /// Builds the table from the model's masses (indexed by [`MassId`]) and its entity count.
    pub fn from_model(masses: &[ModelMass], entity_count: usize) -> Result<Self, EntityTableError> {
        const NONE: MassId = MassId(u32::MAX);
        let mut table = vec![[NONE; CORNERS]; entity_count];
        for (m, mass) in masses.iter().enumerate() {
            let m = m as u32;
            let e = mass.entity.index();
            if e >= entity_count {
                return Err(EntityTableError::EntityOutOfRange {
                    mass: m,
                    entity: mass.entity.0,
                    entities: entity_count,
                });
            }
            let c = mass.corner as usize;
            if c >= CORNERS {
                return Err(EntityTableError::CornerOutOfRange {
                    mass: m,
                    corner: mass.corner,
                });
            }
            if table[e][c] != NONE {
                return Err(EntityTableError::DuplicateCorner {
                    entity: mass.entity.0,
                    corner: mass.corner,
                    first: table[e][c].0,
                    second: m,
                });
            }
            table[e][c] = MassId(m);
        }
        for (e, corners) in table.iter().enumerate() {
            if let Some(c) = corners.iter().position(|&m| m == NONE) {
                return Err(EntityTableError::MissingCorner {
                    entity: e as u32,
                    corner: c as u32,
                });
            }
        }
        Ok(Self { masses: table })
    }

    /// Number of entities.
    pub fn len(&self) -> usize {
        self.masses.len()
    }

    /// Whether there is no entity.
    pub fn is_empty(&self) -> bool {
        self.masses.is_empty()
    }

    /// The masses of entity `e`, in corner order.
    pub fn masses(&self, e: usize) -> &[MassId; CORNERS] {
        &self.masses[e]
    }
}

/// A view's frame could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// The geometry could not be built.
    #[error(transparent)]
    Affectation(#[from] AffectationError),
    /// A face names an entity the model does not have.
    #[error("boundary face {face}: entity {entity} is out of range (the model has {entities})")]
    EntityOutOfRange {
        /// Index of the face.
        face: usize,
        /// The entity.
        entity: u32,
        /// Entity count.
        entities: usize,
    },
    /// A face's local index is not 0..6.
    #[error("boundary face {face}: local face index {index} (expected 0..6)")]
    FaceIndex {
        /// Index of the face.
        face: usize,
        /// Its local index.
        index: u8,
    },
    /// A mass has a non-finite position (the physics diverged).
    #[error("mass {mass} has a non-finite position {position:?}")]
    NonFinite {
        /// The mass.
        mass: u32,
        /// Its position.
        position: [f32; 3],
    },
    /// The evolution sample has fewer positions than the model has masses.
    #[error("the evolution sample has {positions} positions, the model has {masses} masses")]
    ShortSample {
        /// Positions received.
        positions: usize,
        /// Masses in the model.
        masses: usize,
    },
}

/// Builds the mesh of a frame in the chosen [`View`], reusing buffers between frames.
///
/// The topology and masses views draw every entity; entities are grouped by the fragment their
/// boundary faces name, and the entities without a boundary face (fully sewn, so inside some
/// fragment) form a last group, [`INTERIOR`].
#[derive(Debug)]
pub struct FrameBuilder {
    view: View,
    affectation: Affectation,
    mesh: Mesh,
    face_classes: Vec<u8>,
    /// Per entity: its fragment, or `u32::MAX` when no boundary face names it.
    entity_fragment: Vec<u32>,
    /// Entities per group key (fragment id, interior last), then group ends.
    counts: Vec<u32>,
    /// Entities grouped by key.
    order: Vec<u32>,
    /// Fraction of its size a volume keeps in the topology and masses views.
    shrink: f32,
    /// Half-size of a mass marker, metres.
    marker: f32,
}

impl FrameBuilder {
    /// A builder for `view`; `edge_length` (metres) sizes the mass markers.
    pub fn new(view: View, edge_length: f32) -> Self {
        Self {
            view,
            affectation: Affectation::new(),
            mesh: Mesh::default(),
            face_classes: Vec::new(),
            entity_fragment: Vec::new(),
            counts: Vec::new(),
            order: Vec::new(),
            shrink: 0.8,
            marker: 0.12 * edge_length.abs().max(f32::MIN_POSITIVE),
        }
    }

    /// The view.
    pub fn view(&self) -> View {
        self.view
    }

    /// The last mesh built.
    pub fn mesh(&self) -> &Mesh {
        match self.view {
            View::Geometry => self.affectation.mesh(),
            _ => &self.mesh,
        }
    }

    /// Builds the frame mesh of `faces` (a topology frame) at `positions` (an evolution sample).
    pub fn build(
        &mut self,
        faces: &[BoundaryFace],
        positions: &[Position],
        entities: &EntityTable,
    ) -> Result<&Mesh, FrameError> {
        let masses = entities.len() * CORNERS;
        if positions.len() < masses {
            return Err(FrameError::ShortSample {
                positions: positions.len(),
                masses,
            });
        }
        if self.view == View::Geometry {
            return Ok(self.affectation.build(faces, positions)?);
        }
        self.classify(faces, entities)?;
        if let Some(m) = positions[..masses].iter().position(|p| !is_finite(p)) {
            return Err(FrameError::NonFinite {
                mass: m as u32,
                position: positions[m].to_array(),
            });
        }
        self.group(entities.len());
        self.mesh.clear();
        // Every entity a closed volume of its own: the renderer may pass over back faces.
        self.mesh.closed_cells = true;
        let order = core::mem::take(&mut self.order);
        let mut start = 0;
        while start < order.len() {
            let key = self.entity_fragment[order[start] as usize];
            let end = self.counts[(key.min(entities.len() as u32)) as usize] as usize;
            let range = FragmentRange {
                fragment: if key == u32::MAX {
                    INTERIOR
                } else {
                    FragmentId(key)
                },
                vertex_start: self.mesh.positions.len() as u32,
                vertex_count: 0,
                triangle_start: self.mesh.triangles.len() as u32,
                triangle_count: 0,
            };
            for &e in &order[start..end] {
                match self.view {
                    View::Topology => self.topology_entity(positions, entities, e as usize),
                    _ => self.masses_entity(positions, entities, e as usize),
                }
            }
            self.mesh.fragments.push(FragmentRange {
                vertex_count: self.mesh.positions.len() as u32 - range.vertex_start,
                triangle_count: self.mesh.triangles.len() as u32 - range.triangle_start,
                ..range
            });
            start = end;
        }
        self.order = order;
        Ok(&self.mesh)
    }

    fn classify(
        &mut self,
        faces: &[BoundaryFace],
        entities: &EntityTable,
    ) -> Result<(), FrameError> {
        self.face_classes.clear();
        self.face_classes
            .resize(entities.len() * FACES, FaceClass::Sewn.as_u8());
        self.entity_fragment.clear();
        self.entity_fragment.resize(entities.len(), u32::MAX);
        for (i, f) in faces.iter().enumerate() {
            if f.entity.index() >= entities.len() {
                return Err(FrameError::EntityOutOfRange {
                    face: i,
                    entity: f.entity.0,
                    entities: entities.len(),
                });
            }
            if f.fragment.index() >= entities.len() {
                return Err(AffectationError::FragmentOutOfRange {
                    face: i,
                    fragment: f.fragment,
                    limit: entities.len(),
                }
                .into());
            }
            if f.face as usize >= FACES {
                return Err(FrameError::FaceIndex {
                    face: i,
                    index: f.face,
                });
            }
            let class = match f.kind {
                face_kind::EXTERIOR => FaceClass::Exterior,
                face_kind::CRACK => FaceClass::Crack,
                kind => {
                    return Err(AffectationError::UnknownKind { face: i, kind }.into());
                }
            };
            self.face_classes[f.entity.index() * FACES + f.face as usize] = class.as_u8();
            self.entity_fragment[f.entity.index()] = f.fragment.0;
        }
        Ok(())
    }

    /// Counting sort of the entities by group key (fragment id; interior = `n`, last).
    fn group(&mut self, n: usize) {
        let key = |f: u32| (f as usize).min(n);
        self.counts.clear();
        self.counts.resize(n + 2, 0);
        for &f in &self.entity_fragment {
            self.counts[key(f) + 1] += 1;
        }
        for i in 1..self.counts.len() {
            self.counts[i] += self.counts[i - 1];
        }
        self.order.clear();
        self.order.resize(n, 0);
        for (e, &f) in self.entity_fragment.iter().enumerate() {
            let slot = &mut self.counts[key(f)];
            self.order[*slot as usize] = e as u32;
            *slot += 1;
        }
    }

    #[inline]
    fn shrunk_corners(
        &self,
        positions: &[Position],
        corners: &[MassId; CORNERS],
    ) -> [[f32; 3]; CORNERS] {
        // Plain loops rather than `array::map`, which the compiler may leave as calls (the views'
        // hot loop; the same operations in the same order).
        let mut p = [[0.0f32; 3]; CORNERS];
        for (q, m) in p.iter_mut().zip(corners) {
            let x = &positions[m.index()];
            *q = [x.x, x.y, x.z];
        }
        let mut c = [0.0f32; 3];
        for q in &p {
            for a in 0..3 {
                c[a] += q[a] / CORNERS as f32;
            }
        }
        for q in &mut p {
            for a in 0..3 {
                q[a] = c[a] + self.shrink * (q[a] - c[a]);
            }
        }
        p
    }

    fn topology_entity(&mut self, positions: &[Position], entities: &EntityTable, e: usize) {
        let corners = self.shrunk_corners(positions, entities.masses(e));
        let base = self.mesh.positions.len() as u32;
        self.mesh.positions.extend_from_slice(&corners);
        for (f, fc) in FACE_CORNERS.iter().enumerate() {
            let class =
                FaceClass::from_u8(self.face_classes[e * FACES + f]).unwrap_or(FaceClass::Sewn);
            self.mesh.push_quad(fc.map(|c| base + c as u32), class);
        }
    }

    fn masses_entity(&mut self, positions: &[Position], entities: &EntityTable, e: usize) {
        // Octahedron: +x −x +y −y +z −z, faces counter-clockwise seen from outside.
        const TRIS: [[u32; 3]; 8] = [
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        let r = self.marker;
        let corners = self.shrunk_corners(positions, entities.masses(e));
        for [x, y, z] in corners {
            let base = self.mesh.positions.len() as u32;
            self.mesh.positions.extend_from_slice(&[
                [x + r, y, z],
                [x - r, y, z],
                [x, y + r, z],
                [x, y - r, z],
                [x, y, z + r],
                [x, y, z - r],
            ]);
            for t in TRIS {
                self.mesh.triangles.push(t.map(|i| base + i));
                self.mesh.classes.push(FaceClass::Mass.as_u8());
            }
            self.mesh.face_count += 1;
        }
    }
}
