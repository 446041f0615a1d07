//! Pass 3 of the step: every union in use moves with its summed force (see the
//! [module docs](super)).

use super::{Grid, Isa, LANES, Shared, dispatch};
use crate::lanes::F8;
use crate::model::NONE;
use std::ops::Range;

/// What pass 3 reads, and where it writes.
#[derive(Debug)]
pub(crate) struct Integrate<'a> {
    pub g: &'a Grid,
    /// `u` and `v` ([`Grid::state`]), advanced in place: each part owns its node slabs' rows.
    pub u: Shared<f32>,
    pub v: Shared<f32>,
    pub f_lo: &'a [f32],
    pub f_hi: &'a [f32],
    /// `1/M` of each plane's union per node ([`Grid::inv_row`]), 0 where the plane is not in use.
    pub inv_mass: &'a [f32],
    /// Per node group (`pencil · groups + group`): the planes in use there.
    pub group_planes: &'a [u8],
    /// Per node ([`Grid::node_row`]): its clamp, or NONE.
    pub clamp: &'a [u32],
    /// Per pencil: some node of it is clamped.
    pub pencil_clamped: &'a [bool],
    /// Per clamp: the displacement from rest at step n+1.
    pub clamp_disp: &'a [[f32; 3]],
    pub gravity: [f32; 3],
    pub dt2: f32,
}

dispatch! {
    /// Pass 3 over node slabs `slabs`.
    fn run(p: &Integrate<'_>, slabs: Range<usize>) => run_body
}

#[inline(always)]
fn run_body(_: impl Isa, p: &Integrate<'_>, slabs: Range<usize>) {
    let g = p.g;
    let dt2 = F8::splat(p.dt2);
    let zero = F8::default();
    let gravity = p.gravity.map(F8::splat);
    for ns in slabs {
        for km in 0..g.nmid {
            let pencil = ns * g.nmid + km;
            let clamped = p.pencil_clamped[pencil];
            for grp in 0..g.groups {
                let i0 = grp * LANES;
                let mut planes = p.group_planes[pencil * g.groups + grp];
                while planes != 0 {
                    let pl = planes.trailing_zeros() as usize;
                    planes &= planes - 1;
                    let s0 = g.state(pl, pencil, 0) + i0;
                    let len = 2 * g.row + LANES;
                    // SAFETY: the rows of node slab `ns`, which only this part integrates, and
                    // which nobody reads during pass 3.
                    let (u, v) = unsafe { (p.u.slice(s0..s0 + len), p.v.slice(s0..s0 + len)) };
                    let inv = F8::load(p.inv_mass, g.inv_row(pl, pencil) + i0);
                    let mut un = [F8::default(); 3];
                    let mut vn = [F8::default(); 3];
                    for a in 0..3 {
                        let s = a * g.row;
                        let f = F8::load(p.f_lo, s0 + s) + F8::load(p.f_hi, s0 + s);
                        let acc = F8::select_pos(inv, f.mul_add(inv, gravity[a]), zero);
                        vn[a] = acc.mul_add(dt2, F8::load(v, s));
                        un[a] = F8::load(u, s) + vn[a];
                    }
                    if clamped {
                        let node = g.node_row(pencil) + i0;
                        for l in 0..LANES {
                            let c = p.clamp[node + l];
                            if c == NONE || inv.0[l] <= 0.0 {
                                continue;
                            }
                            let d = p.clamp_disp[c as usize];
                            for a in 0..3 {
                                let s = a * g.row + l;
                                vn[a].0[l] = d[a] - u[s];
                                un[a].0[l] = d[a];
                            }
                        }
                    }
                    for a in 0..3 {
                        let s = a * g.row;
                        un[a].store(u, s);
                        vn[a].store(v, s);
                    }
                }
            }
        }
    }
}
