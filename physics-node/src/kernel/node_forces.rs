//! The forces on the masses of one lattice node, for the unions of a node that just split: the
//! node's 8 entities as the 8 lanes of one block, with the pass's arithmetic.

use super::block::block_forces;
use super::grid::{EMPTY, Grid, Ground, Material, PLANES};
use super::isa::{Isa, dispatch};
use crate::lanes::F8;
use common::lattice::{CORNER_OFFSETS, CORNERS};

/// What [`node_forces`] reads: the state, and what the ground needs.
#[derive(Debug)]
pub(crate) struct State<'a> {
    /// The bounding box and how its arrays are indexed.
    pub grid: &'a Grid,
    /// Displacement from rest `u` of every union at step n ([`Grid::state`]), metres.
    pub u: &'a [f32],
    /// Last-step displacement `v` of every union at step n, metres.
    pub v: &'a [f32],
    /// Plane of every slot's union, or `EMPTY` ([`Grid::slot_row`]).
    pub planes: &'a [u8],
    /// Per pencil: ground height minus the rest z.
    pub ground_gap: &'a [f32],
    /// The interactions' constants.
    pub material: Material,
    /// The ground contact's constants, if there is a ground plane.
    pub ground: Option<Ground>,
}

dispatch! {
    /// The force (interactions and ground) on each mass of `node`, by slot (zero for an empty
    /// slot), with the lane arithmetic of the pass: the node's 8 entities are the 8 lanes of one
    /// block. For the unions of a node that just split.
    fn node_forces(st: &State<'_>, node: [usize; 3], out: &mut [[f32; 3]; CORNERS]) => node_forces_body
}

#[inline(always)]
fn node_forces_body(_: impl Isa, st: &State<'_>, node: [usize; 3], out: &mut [[f32; 3]; CORNERS]) {
    let g = st.grid;
    let mut u = [F8::default(); CORNERS * 3];
    let mut v = [F8::default(); CORNERS * 3];
    let mut gap = [F8::default(); CORNERS];
    let at = g.pencil_of(node);
    for slot in 0..CORNERS {
        if st.planes[g.slot_row(at, slot) + node[0]] == EMPTY {
            continue;
        }
        // The entity at cell node − 1 + offset(slot), present since its slot is not empty.
        let off = CORNER_OFFSETS[slot];
        let cell = [0, 1, 2].map(|a| node[a] + usize::from(off[a]) - 1);
        for c in 0..CORNERS {
            let pencil = g.corner_pencil(cell[g.slow_axis], cell[g.mid_axis], c);
            let i = cell[0] + usize::from(CORNER_OFFSETS[c][0]);
            gap[c].0[slot] = st.ground_gap[pencil];
            let p = st.planes[g.slot_row(pencil, 7 - c) + i];
            debug_assert!(p != EMPTY && usize::from(p) < PLANES);
            for a in 0..3 {
                let s = g.state(usize::from(p), pencil, a) + i;
                u[c * 3 + a].0[slot] = st.u[s];
                v[c * 3 + a].0[slot] = st.v[s];
            }
        }
    }
    let force = block_forces(&u, &v, &st.material, st.ground.as_ref(), &gap);
    for (slot, o) in out.iter_mut().enumerate() {
        for a in 0..3 {
            o[a] = force[(7 - slot) * 3 + a].0[slot];
        }
    }
}
