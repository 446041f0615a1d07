//! Changing the membership: split events in sequence order, and resynchronisation from a
//! snapshot.

use super::error::OracleError;
use super::structure::{NONE, Oracle};
use common::UnionId;
use common::payload::SplitEvent;

impl Oracle {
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
}
