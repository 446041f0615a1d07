//! The three views of a frame, as in the paper's Fig. 7: the masses, the topology (sewn and unsewn
//! faces in distinct colours), and the geometry (the final surfaces).

use crate::mesh::{Affectation, AffectationError, FaceClass, FragmentRange, Mesh};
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
pub enum ModelError {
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
    pub fn from_model(masses: &[ModelMass], entity_count: usize) -> Result<Self, ModelError> {
        const NONE: MassId = MassId(u32::MAX);
        let mut table = vec![[NONE; CORNERS]; entity_count];
        for (m, mass) in masses.iter().enumerate() {
            let m = m as u32;
            let e = mass.entity.index();
            if e >= entity_count {
                return Err(ModelError::EntityOutOfRange {
                    mass: m,
                    entity: mass.entity.0,
                    entities: entity_count,
                });
            }
            let c = mass.corner as usize;
            if c >= CORNERS {
                return Err(ModelError::CornerOutOfRange {
                    mass: m,
                    corner: mass.corner,
                });
            }
            if table[e][c] != NONE {
                return Err(ModelError::DuplicateCorner {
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
                return Err(ModelError::MissingCorner {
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
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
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
#[derive(Debug)]
pub struct FrameBuilder {
    view: View,
    affectation: Affectation,
    mesh: Mesh,
    face_classes: Vec<u8>,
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
        match self.view {
            View::Geometry => Ok(self.affectation.build(faces, positions)?),
            View::Topology => {
                self.classify(faces, entities)?;
                self.topology(positions, entities);
                Ok(&self.mesh)
            }
            View::Masses => {
                // Validate the faces the same way, so every view rejects the same bad input.
                self.classify(faces, entities)?;
                self.masses(positions, entities);
                Ok(&self.mesh)
            }
        }
    }

    fn classify(
        &mut self,
        faces: &[BoundaryFace],
        entities: &EntityTable,
    ) -> Result<(), FrameError> {
        self.face_classes.clear();
        self.face_classes
            .resize(entities.len() * FACES, FaceClass::Sewn.as_u8());
        for (i, f) in faces.iter().enumerate() {
            if f.entity.index() >= entities.len() {
                return Err(FrameError::EntityOutOfRange {
                    face: i,
                    entity: f.entity.0,
                    entities: entities.len(),
                });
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
        }
        Ok(())
    }

    fn shrunk_corners(
        &self,
        positions: &[Position],
        corners: &[MassId; CORNERS],
    ) -> [[f32; 3]; CORNERS] {
        let p = corners.map(|m| positions[m.index()].to_array());
        let mut c = [0.0f32; 3];
        for q in &p {
            for a in 0..3 {
                c[a] += q[a] / CORNERS as f32;
            }
        }
        p.map(|q| [0, 1, 2].map(|a| c[a] + self.shrink * (q[a] - c[a])))
    }

    fn topology(&mut self, positions: &[Position], entities: &EntityTable) {
        self.mesh.clear();
        for e in 0..entities.len() {
            let corners = self.shrunk_corners(positions, entities.masses(e));
            let base = self.mesh.positions.len() as u32;
            self.mesh.positions.extend_from_slice(&corners);
            for (f, fc) in FACE_CORNERS.iter().enumerate() {
                let class =
                    FaceClass::from_u8(self.face_classes[e * FACES + f]).unwrap_or(FaceClass::Sewn);
                self.mesh.push_quad(fc.map(|c| base + c as u32), class);
            }
        }
        self.whole_model_group();
    }

    fn masses(&mut self, positions: &[Position], entities: &EntityTable) {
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
        self.mesh.clear();
        let r = self.marker;
        for e in 0..entities.len() {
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
        self.whole_model_group();
    }

    fn whole_model_group(&mut self) {
        if !self.mesh.triangles.is_empty() {
            self.mesh.fragments.push(FragmentRange {
                fragment: FragmentId(0),
                vertex_start: 0,
                vertex_count: self.mesh.positions.len() as u32,
                triangle_start: 0,
                triangle_count: self.mesh.triangles.len() as u32,
            });
        }
    }
}
