//! [`Membership`]: the union of every mass as a recording's messages go, and the *per-union form*
//! of an evolution sample that it allows.
//!
//! Every mass of a Mass-union has the union's position (the physics keeps one state per union), so
//! an evolution sample holds, for the paper's block, 392,000 positions of which only 55,000 to
//! 66,000 differ: one per union. A recording stores such a sample in per-union form: the header,
//! then one position per union in ascending union id (a union's id is its smallest mass). Which
//! union a mass is in follows from the recording itself (the model's initial unions, or a resumed
//! recording's snapshot, then every split event in order, all of which come before the sample), so
//! nothing else is stored. A sample where some mass is not bit for bit at its union's position (a
//! producer that keeps one state per mass) is stored per mass, as it was sent. The payload's length
//! tells the two apart: one position per mass, or one per union (the same thing once every mass is
//! its own union).

use common::ids::check_union_ids;
use common::payload::{Position, SplitEvent};
use common::{MassId, UnionId};

/// The union of every mass and the number of unions.
#[derive(Debug, Clone, Default)]
pub(crate) struct Membership {
    /// The union of each mass (its smallest mass id, at or below the mass).
    union_of: Vec<UnionId>,
    /// Masses that are their union's id.
    unions: usize,
}

/// Whether two positions have the same bits (so `-0.0` and `0.0` differ, and a NaN equals itself).
fn same_bits(a: Position, b: Position) -> bool {
    a.x.to_bits() == b.x.to_bits()
        && a.y.to_bits() == b.y.to_bits()
        && a.z.to_bits() == b.z.to_bits()
}

impl Membership {
    /// The membership `union_of` says, if every union is named by its smallest mass, which is in
    /// it; else the first mass where that fails.
    pub(crate) fn new(union_of: Vec<UnionId>) -> Result<Self, (MassId, UnionId)> {
        check_union_ids(&union_of)?;
        let unions = union_of
            .iter()
            .enumerate()
            .filter(|&(m, u)| u.index() == m)
            .count();
        Ok(Self { union_of, unions })
    }

    /// Masses.
    pub(crate) fn masses(&self) -> usize {
        self.union_of.len()
    }

    /// Unions.
    pub(crate) fn unions(&self) -> usize {
        self.unions
    }

    /// The union of every mass.
    pub(crate) fn union_of(&self) -> &[UnionId] {
        &self.union_of
    }

    /// Applies a split event that fits the membership (its masses in range, ascending from its
    /// union's id, all in that union: the recording's checks say so before they apply it). Each
    /// part of the split is named by its smallest mass, so the unions grow by the parts less one.
    pub(crate) fn apply(&mut self, e: &SplitEvent) {
        let parts = e.parts();
        let mut seen = 0u16;
        for (i, m) in e.masses().iter().enumerate() {
            self.union_of[m.index()] = e.new_union_of(i);
            seen |= 1 << (parts[i] & 15);
        }
        self.unions += (seen.count_ones() as usize).saturating_sub(1);
    }

    /// Whether `e` fits the membership as [`Membership::apply`] needs: every mass in range and in
    /// the event's union, ascending from it. (A writer checks what it is handed; a reader's checks
    /// say more.)
    pub(crate) fn fits(&self, e: &SplitEvent) -> bool {
        let ms = e.masses();
        !ms.is_empty()
            && ms[0].0 == e.union.0
            && ms.windows(2).all(|w| w[0] < w[1])
            && ms
                .iter()
                .all(|m| self.union_of.get(m.index()) == Some(&e.union))
            && e.parts().iter().all(|&p| p < 8)
    }

    /// Writes the per-union form of `positions` (one per mass) to `out`: each union's position,
    /// in ascending union id. `false`, with `out` unspecified, if some mass is not bit for bit at
    /// its union's position, or `positions` is not one per mass.
    pub(crate) fn compact(&self, positions: &[Position], out: &mut Vec<Position>) -> bool {
        out.clear();
        if positions.len() != self.union_of.len() {
            return false;
        }
        out.reserve(self.unions);
        for (m, (&p, u)) in positions.iter().zip(&self.union_of).enumerate() {
            let u = u.index();
            if u == m {
                out.push(p);
            } else if !same_bits(p, positions[u]) {
                return false;
            }
        }
        true
    }

    /// Whether the evolution sample of step `step`, `len` positions for `mass_count` masses, is
    /// stored per union (`true`) or per mass (`false`); neither is an error, whose message says
    /// what was expected (the file changed since it was opened, as its checks passed then).
    pub(crate) fn is_per_union(
        &self,
        step: u64,
        mass_count: usize,
        len: usize,
    ) -> Result<bool, String> {
        if len == mass_count {
            return Ok(false);
        }
        if len != self.unions || mass_count != self.masses() {
            return Err(format!(
                "the sample of step {step} has {len} positions, expected {} masses or {} unions (the file changed since it was opened?)",
                self.masses(),
                self.unions
            ));
        }
        Ok(true)
    }

    /// Writes to `out`, for every mass, the rank of its union in ascending union id: the index of
    /// the mass's position in a sample's per-union form. It changes only when a union splits.
    pub(crate) fn ranks(&self, out: &mut Vec<u32>) {
        out.clear();
        out.reserve(self.union_of.len());
        let mut k = 0u32;
        for (m, u) in self.union_of.iter().enumerate() {
            let u = u.index();
            // A union's id is at or below each of its masses, so its rank is already out.
            let r = if u == m {
                k += 1;
                k - 1
            } else {
                out[u]
            };
            out.push(r);
        }
    }

    /// One position per mass from the per-union form: `union(k)` is the position of the `k`-th
    /// union in ascending id (`k <` [`Membership::unions`]).
    pub(crate) fn expand(&self, union: impl Fn(usize) -> Position, out: &mut Vec<Position>) {
        out.clear();
        out.reserve(self.union_of.len());
        let mut k = 0;
        for (m, u) in self.union_of.iter().enumerate() {
            let u = u.index();
            // A union's id is at or below each of its masses, so its position is already out.
            let p = if u == m {
                k += 1;
                union(k - 1)
            } else {
                out[u]
            };
            out.push(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mass_ranks_as_its_union_in_the_per_union_form() {
        let u = Membership::new(vec![
            UnionId(0),
            UnionId(1),
            UnionId(0),
            UnionId(3),
            UnionId(1),
        ])
        .unwrap();
        let mut ranks = vec![9; 2];
        u.ranks(&mut ranks);
        assert_eq!(ranks, [0, 1, 0, 2, 1]);
        let x = [0.0, 1.0, 2.0].map(|v| Position {
            x: v,
            y: -v,
            z: 0.5,
        });
        let mut all = Vec::new();
        u.expand(|k| x[k], &mut all);
        let by_rank: Vec<_> = ranks.iter().map(|&k| x[k as usize]).collect();
        assert_eq!(all, by_rank);
    }

    /// Two unions of four masses: {0, 1, 2} and {3}.
    fn four() -> Membership {
        Membership::new(vec![UnionId(0), UnionId(0), UnionId(0), UnionId(3)]).unwrap()
    }

    fn split(union: u32, masses: &[u32], parts: &[u8]) -> SplitEvent {
        let mut e = SplitEvent {
            union: UnionId(union),
            mass_count: masses.len() as u32,
            ..Default::default()
        };
        for (i, (&m, &p)) in masses.iter().zip(parts).enumerate() {
            e.masses[i] = MassId(m);
            e.parts[i] = p;
        }
        e
    }

    #[test]
    fn unions_are_counted_and_named_by_their_smallest_mass() {
        let mut m = four();
        assert_eq!((m.masses(), m.unions()), (4, 2));
        assert_eq!(
            Membership::new(vec![UnionId(1), UnionId(1)]).unwrap_err(),
            (MassId(0), UnionId(1))
        );
        assert_eq!(
            Membership::new(vec![UnionId(0), UnionId(0), UnionId(1)]).unwrap_err(),
            (MassId(2), UnionId(1))
        );
        let e = split(0, &[0, 1, 2], &[0, 1, 1]);
        assert!(m.fits(&e));
        m.apply(&e);
        assert_eq!(
            m.union_of(),
            [UnionId(0), UnionId(1), UnionId(1), UnionId(3)]
        );
        assert_eq!(m.unions(), 3);
        // Mass 1 is no longer in union 0.
        assert!(!m.fits(&split(0, &[0, 1], &[0, 1])));
        assert!(!m.fits(&split(1, &[1, 9], &[0, 1])));
        assert!(!m.fits(&split(1, &[2, 1], &[0, 1])));
    }

    #[test]
    fn the_per_union_form_round_trips_bit_for_bit() {
        let m = four();
        let a = Position::new(1.0, -0.0, f32::MIN_POSITIVE);
        let b = Position::new(2.0, 3.0, 4.0);
        let per_mass = vec![a, a, a, b];
        let mut per_union = Vec::new();
        assert!(m.compact(&per_mass, &mut per_union));
        assert_eq!(per_union, [a, b]);
        let mut back = Vec::new();
        m.expand(|k| per_union[k], &mut back);
        assert_eq!(back, per_mass);
        // A mass away from its union's position, -0.0 against 0.0 included, keeps the
        // per-mass form; so does a sample of another length.
        let c = Position::new(1.0, 0.0, f32::MIN_POSITIVE);
        assert!(!m.compact(&[a, a, c, b], &mut per_union));
        assert!(!m.compact(&[a, a, a], &mut per_union));
    }
}
