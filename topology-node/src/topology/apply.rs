//! Changing the topology: unsewing a face, applying a split event, resynchronising from a
//! union-membership snapshot.

use super::error::{ApplyError, ResyncError};
use super::indexing::dart_of;
use super::structure::Topology;
use crate::layout::{CORNER_FACE_DARTS, DARTS_PER_FACE, DARTS_PER_VOLUME, local_dart};
use common::ids::check_union_ids;
use common::ids::{EntityId, UnionId};
use common::lattice::{CORNERS, FACES, MAX_UNION_MASSES};
use common::payload::SplitEvent;

/// What applying one event did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Applied {
    /// The event was already applied (its sequence is below the next expected one).
    pub skipped: bool,
    /// Faces unsewn by the event.
    pub faces_unsewn: u32,
}

impl Topology {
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
        check_union_ids(unions).map_err(|(mass, union)| ResyncError::BadUnion {
            mass: mass.0,
            union: union.0,
        })?;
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
        self.fragments_all_dirty = true;
        Ok(self.faces_unsewn - before)
    }
}
