//! The fragments kept up to date from the faces unsewn since the last refresh, instead of a
//! union-find over every entity each frame.
//!
//! Faces are only ever unsewn, so fragments only split. The refresh takes the faces unsewn since
//! the last one in the order they were unsewn, as if unsewing them again one by one: a face not
//! yet taken still joins its sides. For each face, two breadth-first searches over the entities
//! through sewn faces start, one from each side, and take turns (the side that has seen fewer
//! entities goes next): they meet (the sides are still joined, so nothing changes), or one runs
//! out, and then what it saw is a whole new fragment, split from the one both sides were in, and
//! labelled with its smallest entity. Where the new fragment holds the old one's smallest entity
//! (the old label), the rest gets its own smallest as its label, found in one pass over the labels.
//! So a split costs about twice the smaller part, and a face whose sides stay joined costs the two
//! searches until they meet, which around a crack's faces not yet taken is a few entities.
//! (What a search whose sides met saw is not known joined for the next faces: it may have been
//! joined through one of them.) A refresh of many faces (one per 8 entities or more), or whose
//! searches see more than half the entities (a large part split off), recomputes every fragment
//! by union-find ([`Topology::refresh_fragments`]), which also runs after construction and after a
//! resynchronisation; the labels are the same either way. On crack-a replayed (`launch replay …
//! --max-speed`, 145 topology frames, 3 runs alternated with the previous limits, an eighth of the
//! entities and one face per 64), every frame but the first is searched (the worst sees 23,600
//! entities in 0.6 ms, where the union-find costs 0.5–0.7 ms), and the node's refresh takes
//! 119–128 µs a frame on average (139–199 with those limits) and 0.87–1.02 ms at worst
//! (1.13–1.28).

use super::structure::{FragmentSearch, Topology};
use common::lattice::FACES;

/// Beyond one face unsewn since the last refresh per this many entities, the fragments are
/// recomputed by union-find without a search. On the 70×70×10 block (`cargo bench -p
/// topology-node --bench gmap`, minimum of 15), 1,407 faces unsewn at random are searched in
/// 257–259 µs against the union-find's 332–369 (`fragments_searched@1`, `components@1`), and the
/// faces of a crack (clustered) cheaper still: on crack-a, 1,195 faces in 0.2 ms; 12,663 at random
/// go to the union-find (49,000 / 8 = 6,125 faces).
const FACES_PER_UNION_FIND: usize = 8;

/// The searches of one refresh may see one entity per this many of the model's before the
/// refresh falls back to the union-find (half of them): about what the union-find costs, so that
/// a refresh never costs more than about twice it. A search step (an entity seen, its six faces read) costs about twice the
/// union-find's per entity (10–25 ns against 7–14 ns: the bench, and crack-a replayed), now that
/// the neighbours are computed ([`Topology::neighbour`]). The price is the
/// largest split, which is searched to half the entities before the union-find:
/// `crack_last_row`, the row that splits the block in two, 0.65 ms where an eighth took 0.39.
const ENTITIES_PER_SEARCHED_ENTITY: usize = 2;

/// How one search ended.
enum Outcome {
    /// The two sides are still joined.
    Joined,
    /// What side `0` or `1` saw is a whole fragment, without the other side.
    Apart(usize),
    /// The refresh's budget of entities seen ran out.
    OverBudget,
}

impl FragmentSearch {
    /// Bytes held.
    pub fn memory_bytes(&self) -> usize {
        (self.mark.capacity() + self.seen.iter().map(Vec::capacity).sum::<usize>()) * 4
            + self.pending.capacity()
    }

    /// Ready for a refresh of a topology of `entities` entities.
    fn start(&mut self, entities: usize) {
        if self.mark.len() != entities {
            self.mark = vec![0; entities];
            self.pending = vec![0; entities];
            self.next = 1;
        }
        // Stamps must stay below 2³¹ (the mark doubles them): start again well before.
        if self.next > (1 << 30) {
            self.mark.fill(0);
            self.next = 1;
        }
    }
}

impl Topology {
    /// Brings the fragments up to date from the faces unsewn since they were last computed (see
    /// the module docs); by union-find over every entity after construction or a
    /// resynchronisation, for many faces at once, or when the searches would see more than half
    /// the entities.
    pub fn refresh_fragments_incrementally(&mut self) {
        if self.fragments_all_dirty {
            self.refresh_fragments();
            return;
        }
        let n = self.entity_count;
        let dirty = self.fragments_refreshed..self.unsewn.len();
        if dirty.len() * FACES_PER_UNION_FIND > n && self.search.budget.is_none() {
            // So many faces at once that their searches would cost more than the union-find.
            self.refresh_fragments();
            return;
        }
        let mut search = core::mem::take(&mut self.search);
        search.start(n);
        for &[fa, fb] in &self.unsewn[dirty.clone()] {
            for side in [fa, fb] {
                search.pending[side as usize / FACES] |= 1 << (side as usize % FACES);
            }
        }
        let mut budget = search.budget.unwrap_or(n / ENTITIES_PER_SEARCHED_ENTITY);
        let mut complete = true;
        for i in dirty.clone() {
            let [fa, fb] = self.unsewn[i];
            let (a, b) = (fa as usize / FACES, fb as usize / FACES);
            // Taken: from now on the face parts its sides.
            search.pending[a] &= !(1 << (fa as usize % FACES));
            search.pending[b] &= !(1 << (fb as usize % FACES));
            if !complete {
                continue;
            }
            match self.search_sides(&mut search, a, b, &mut budget) {
                Outcome::Joined => {}
                Outcome::Apart(side) => {
                    if self.split_off(&mut search, side, a) {
                        // The pass over every label costs about as much as this many searched.
                        match budget.checked_sub(n / 64) {
                            Some(left) => budget = left,
                            None => complete = false,
                        }
                    }
                }
                Outcome::OverBudget => complete = false,
            }
        }
        if complete {
            search.counts[0] += 1;
        }
        self.search = search;
        if complete {
            self.fragments_refreshed = self.unsewn.len();
        } else {
            self.refresh_fragments();
        }
    }

    /// Sets the most entities the searches of one refresh may see before it recomputes every
    /// fragment by union-find, and searches whatever the number of faces (default: half the
    /// entities, and the union-find straight away for many faces). `usize::MAX`: never, as
    /// the tests use it to exercise the searches alone.
    pub fn set_fragment_search_budget(&mut self, entities: usize) {
        self.search.budget = Some(entities);
    }

    /// Fragment refreshes so far: by the searches, and by the union-find over every entity.
    pub fn fragment_refreshes(&self) -> [u64; 2] {
        self.search.counts
    }

    /// The two searches from the sides `a` and `b` of an unsewn face (see the module docs).
    fn search_sides(
        &self,
        s: &mut FragmentSearch,
        a: usize,
        b: usize,
        budget: &mut usize,
    ) -> Outcome {
        let id = s.next;
        s.next += 1;
        let mut head = [0usize; 2];
        for (side, start) in [(0, a), (1, b)] {
            s.seen[side].clear();
            s.seen[side].push(start as u32);
            s.mark[start] = 2 * id + side as u32;
        }
        loop {
            // The side that has seen fewer entities goes on: a split costs about twice the
            // smaller part.
            let side = usize::from(s.seen[1].len() < s.seen[0].len());
            let Some(&x) = s.seen[side].get(head[side]) else {
                return Outcome::Apart(side);
            };
            head[side] += 1;
            let x = x as usize;
            // Sewn, or unsewn by a face this refresh has not taken yet.
            let mut sewn = (!self.free_faces[x] | s.pending[x]) & 0b11_1111;
            while sewn != 0 {
                let f = sewn.trailing_zeros() as usize;
                sewn &= sewn - 1;
                // A sewn face is sewn to its construction partner (faces are only unsewn); so is
                // a pending one.
                let y = self.neighbour(x, f) as usize;
                let m = s.mark[y];
                if m == 2 * id + side as u32 {
                    continue;
                }
                if m == 2 * id + 1 - side as u32 {
                    return Outcome::Joined;
                }
                s.mark[y] = 2 * id + side as u32;
                s.seen[side].push(y as u32);
                if *budget == 0 {
                    return Outcome::OverBudget;
                }
                *budget -= 1;
            }
        }
    }

    /// What side `side` of the last search saw is a fragment of its own, split from the fragment of
    /// entity `a`: labels it, and the rest too if it held the old label (then returns `true`: that
    /// took a pass over every label).
    fn split_off(&mut self, s: &mut FragmentSearch, side: usize, a: usize) -> bool {
        let old = self.fragment[a];
        let part = &s.seen[side];
        let smallest = part.iter().copied().min().unwrap_or(old);
        self.fragment_count += 1;
        if smallest != old {
            for &e in part {
                self.fragment[e as usize] = smallest;
            }
            return false;
        }
        // The part keeps the old label (its smallest entity is the old fragment's): the rest of
        // the old fragment is every other entity labelled `old`, and its smallest is the first.
        let stamp = s.mark[part[0] as usize];
        let mut label = None;
        for e in 0..self.entity_count {
            if self.fragment[e] == old && s.mark[e] != stamp {
                let l = *label.get_or_insert(e as u32);
                self.fragment[e] = l;
            }
        }
        true
    }
}
