//! [`Topology::is_valid`]: every invariant of the topology checked from scratch, one named check
//! per invariant, in the order the first broken one is reported.

use super::error::InvalidTopology;
use super::indexing::{dart_of, sort4};
use super::structure::Topology;
use crate::gmap::ValidityError;
use crate::layout::{
    ALPHA0, ALPHA1, ALPHA2, CORNER_FACE_DARTS, DART_CORNER, DARTS_PER_FACE, DARTS_PER_VOLUME,
    VOLUME_TEMPLATE, local_dart,
};
use common::ids::UnionId;
use common::ids::check_union_ids;
use common::lattice::{CORNERS, FACES};

impl Topology {
    /// Checks everything: the G-map conditions, the hexahedron layout of α0..α2, α3 linking
    /// coincident corners of whole faces, the association, the union-id contract, the sewing rule
    /// against the union membership (sewn ⇔ the 4 corner masses share unions with the other
    /// entity's), and the bookkeeping.
    pub fn is_valid(&self) -> Result<(), InvalidTopology> {
        // The G-map conditions, specialised: α0..α2 must equal the hexahedron layout, whose 48-dart
        // tables are involutions with α0∘α2 an involution (checked here, once); then only α3's
        // conditions read the map (`GMap3::is_valid` is the generic check, same result).
        check_layout_tables()?;
        self.check_alpha_layout()?;
        self.check_alpha3()?;
        self.check_association()?;
        check_union_ids(&self.unions).map_err(|(mass, union)| InvalidTopology::Union {
            mass: mass.0,
            union: union.0,
        })?;
        self.check_faces()
    }

    /// α0, α1 and α2 of every volume equal the 48-dart template shifted to the volume.
    fn check_alpha_layout(&self) -> Result<(), InvalidTopology> {
        for involution in 0..3 {
            let images = self.gmap.alpha_array(involution);
            for (e, volume) in images.chunks_exact(DARTS_PER_VOLUME).enumerate() {
                let base = (e * DARTS_PER_VOLUME) as u32;
                let same = volume
                    .iter()
                    .zip(&VOLUME_TEMPLATE)
                    .fold(true, |ok, (&x, t)| ok & (x == t[involution] + base));
                if !same {
                    let l = (0..DARTS_PER_VOLUME)
                        .find(|&l| volume[l] != VOLUME_TEMPLATE[l][involution] + base)
                        .unwrap_or(0);
                    return Err(InvalidTopology::Layout {
                        dart: base + l as u32,
                        involution,
                    });
                }
            }
        }
        Ok(())
    }

    /// α3's G-map conditions: in range, an involution, and α0∘α3, α1∘α3 involutions (α0 and α1 read
    /// from the layout: α0 flips the last bit, volumes start at even darts; α1 is a table lookup).
    fn check_alpha3(&self) -> Result<(), InvalidTopology> {
        let alpha3 = self.gmap.alpha_array(3);
        let darts = alpha3.len();
        for (d, &y) in alpha3.iter().enumerate() {
            let y = y as usize;
            let (l, yl) = (d % DARTS_PER_VOLUME, y % DARTS_PER_VOLUME);
            let error = if y >= darts {
                Some(ValidityError::OutOfRange {
                    involution: 3,
                    dart: d as u32,
                    image: y as u32,
                })
            } else if alpha3[y] as usize != d {
                Some(ValidityError::NotInvolution {
                    involution: 3,
                    dart: d as u32,
                })
            } else if alpha3[d ^ 1] as usize != y ^ 1 {
                Some(ValidityError::CompositionNotInvolution {
                    first: 0,
                    second: 3,
                    dart: d as u32,
                })
            } else if alpha3[d - l + ALPHA1[l] as usize] as usize != y - yl + ALPHA1[yl] as usize {
                Some(ValidityError::CompositionNotInvolution {
                    first: 1,
                    second: 3,
                    dart: d as u32,
                })
            } else {
                None
            };
            if let Some(e) = error {
                return Err(e.into());
            }
        }
        Ok(())
    }

    /// The mass ↔ volume-corner tables are inverse bijections. With α0..α2 as in the layout, the 6
    /// darts of `CORNER_DARTS[c]` are exactly a volume-corner orbit ⟨α1, α2⟩ (unit-tested in
    /// `layout`), so this is the whole association.
    fn check_association(&self) -> Result<(), InvalidTopology> {
        for (m, &vc) in self.corner_of.iter().enumerate() {
            if vc as usize >= self.mass_at.len() || self.mass_at[vc as usize].index() != m {
                return Err(InvalidTopology::Association { mass: m as u32 });
            }
        }
        Ok(())
    }

    /// Every face: its free-face bit agrees with α3; a free face has no other entity's face on the
    /// same 4 unions; a sewn face obeys [`Topology::check_sewn_face`]; and the boundary count is
    /// the number of free faces.
    fn check_faces(&self) -> Result<(), InvalidTopology> {
        let alpha3 = self.gmap.alpha_array(3);
        let members = UnionMembers::new(&self.unions);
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
                    if let Some(other) = self.face_partner_by_unions(e, f, &members) {
                        return Err(InvalidTopology::UnsewnTogether {
                            entity: e as u32,
                            face: f as u32,
                            other: other as u32,
                        });
                    }
                } else {
                    self.check_sewn_face(e, f)?;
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

    /// A sewn face: sewn at construction, to its recorded neighbour, α3 mapping its 8 darts onto one
    /// face of another entity, and its corner masses still in the unions of the masses they face.
    fn check_sewn_face(&self, e: usize, f: usize) -> Result<(), InvalidTopology> {
        let alpha3 = self.gmap.alpha_array(3);
        let base = dart_of(e, local_dart(f, 0, 0));
        if self.original[e] & (1 << f) == 0 {
            return Err(InvalidTopology::Bookkeeping(format!(
                "entity {e} face {f} is sewn but was exterior at construction"
            )));
        }
        let other_face = alpha3[base] as usize / DARTS_PER_FACE;
        if self.neighbour(e, f) as usize != alpha3[base] as usize / DARTS_PER_VOLUME {
            return Err(InvalidTopology::Bookkeeping(format!(
                "entity {e} face {f}: sewn to entity {}, its neighbour is entity {}",
                alpha3[base] as usize / DARTS_PER_VOLUME,
                self.neighbour(e, f)
            )));
        }
        for k in 0..DARTS_PER_FACE {
            let x = base + k;
            let y = alpha3[x] as usize;
            if y / DARTS_PER_FACE != other_face || y / DARTS_PER_VOLUME == e {
                return Err(InvalidTopology::Alpha3 {
                    dart: x as u32,
                    image: y as u32,
                });
            }
            if k % 2 == 0 && self.union_of_dart(x) != self.union_of_dart(y) {
                return Err(InvalidTopology::SewnApart {
                    entity: e as u32,
                    face: f as u32,
                    corner: DART_CORNER[x % DARTS_PER_VOLUME] as u32,
                });
            }
        }
        Ok(())
    }

    /// Another entity's face whose 4 corner masses share unions with this face's, if any.
    fn face_partner_by_unions(&self, e: usize, f: usize, members: &UnionMembers) -> Option<usize> {
        let key = sort4(self.face_unions(e, f));
        for &m in members.of(key[0]) {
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

/// The hexahedron layout's α0, α1, α2 tables are involutions, and α0∘α2 is one.
fn check_layout_tables() -> Result<(), InvalidTopology> {
    let image = |table: &[u8; DARTS_PER_VOLUME], x: usize| table[x] as usize;
    for l in 0..DARTS_PER_VOLUME {
        for table in [&ALPHA0, &ALPHA1, &ALPHA2] {
            if image(table, image(table, l)) != l {
                return Err(InvalidTopology::Layout {
                    dart: l as u32,
                    involution: 0,
                });
            }
        }
        if image(&ALPHA0, image(&ALPHA2, l)) != image(&ALPHA2, image(&ALPHA0, l)) {
            return Err(InvalidTopology::Layout {
                dart: l as u32,
                involution: 2,
            });
        }
    }
    Ok(())
}

/// The masses of every union, grouped by union (a counting sort of the membership).
struct UnionMembers {
    /// Union `u`'s masses are `members[start[u]..start[u + 1]]`.
    start: Vec<u32>,
    /// The masses, grouped by union, ascending within each.
    members: Vec<u32>,
}

impl UnionMembers {
    fn new(unions: &[UnionId]) -> Self {
        let masses = unions.len();
        let mut start = vec![0u32; masses + 1];
        for u in unions {
            start[u.index() + 1] += 1;
        }
        for i in 0..masses {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; masses];
        for (m, u) in unions.iter().enumerate() {
            members[fill[u.index()] as usize] = m as u32;
            fill[u.index()] += 1;
        }
        Self { start, members }
    }

    /// The masses of union `union`.
    fn of(&self, union: u32) -> &[u32] {
        let u = union as usize;
        &self.members[self.start[u] as usize..self.start[u + 1] as usize]
    }
}
