//! Construction: the model's face pairing at rest, from the 4 corners' initial unions of every
//! entity face (never from a lattice assumption, so voxel shapes work).

use super::error::OracleError;
use super::structure::{NONE, Oracle};
use common::MassId;
use common::lattice::{CORNERS, FACE_CORNERS, FACES};
use common::payload::ModelMass;

fn sort4(mut k: [u32; 4]) -> [u32; 4] {
    k.sort_unstable();
    k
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
}
