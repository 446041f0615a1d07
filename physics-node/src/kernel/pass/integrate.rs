//! The integration of a node slab: every union in use moves with its summed force to step n + 1.

use super::rows::{Pass, plane_runs, planes_in_use, prefetch};
use crate::kernel::grid::GUARD;
use crate::lanes::{F8, LANES};
use crate::model::NONE;

/// Moves every union of node slab `ns` in use: `a = F/M + g`, `v += a·Δt²`, `u += v`, from step n
/// to step n + 1, in place; or, for an edge slab (`edge`: a part's edge buffers and their ring
/// slot), in those buffers, from a copy of the slab's rows in use. Clamped nodes go to the clamp's
/// position. By pencil, then plane in use along it, then node group using it.
#[inline(always)]
pub(super) fn integrate(
    f: &Pass<'_>,
    ns: usize,
    lo: &[f32],
    hi: &[f32],
    mut edge: Option<(&mut [f32], &mut [f32], usize)>,
) {
    let g = f.grid;
    let dt2 = F8::splat(f.time_step_squared);
    let zero = F8::default();
    let gravity = [
        F8::splat(f.gravity[0]),
        F8::splat(f.gravity[1]),
        F8::splat(f.gravity[2]),
    ];
    let r = ns % 2;
    // A plane's 3 rows along a pencil, from node 0 of the first to the last group of the third.
    let len = 2 * g.row_len + g.groups * LANES;
    for km in 0..g.mid_nodes {
        let pencil = ns * g.mid_nodes + km;
        // The next pencil's unions' inverse masses, which are stored by group, then plane: where
        // a pencil moves several planes, no stream a hardware prefetcher follows. (Its state rows
        // are in cache: its entity slab and the sensors after it have just read them.)
        if km + 1 < g.mid_nodes {
            for grp in 0..g.groups {
                let mut planes = f.group_planes[(pencil + 1) * g.groups + grp];
                while planes != 0 {
                    let pl = planes.trailing_zeros() as usize;
                    planes &= planes - 1;
                    prefetch(f.inv_mass, g.inv_at(pl, pencil + 1, grp * LANES), LANES);
                }
            }
        }
        // An edge slab's step-n rows into the part's buffer, where they are moved: the runs
        // this pencil's planes in use are read and written at (copied back after the pass).
        if let Some((eu, ev, slot)) = &mut edge {
            for (pl, grp) in planes_in_use(g, f.pencil_planes, f.group_planes, pencil) {
                let (s, e) = (
                    g.state(pl, pencil, 0) - GUARD,
                    g.ring(*slot, pl, km, 0) - GUARD,
                );
                plane_runs(g, grp, |at, n| {
                    // SAFETY: rows of an edge slab, which nobody writes during the pass.
                    unsafe {
                        f.u.read_into(s + at, &mut eu[e + at..e + at + n]);
                        f.v.read_into(s + at, &mut ev[e + at..e + at + n]);
                    }
                });
            }
        }
        let clamped = f.pencil_clamped[pencil];
        let groups = &f.group_planes[pencil * g.groups..(pencil + 1) * g.groups];
        let mut planes = f.pencil_planes[pencil];
        while planes != 0 {
            let pl = planes.trailing_zeros() as usize;
            planes &= planes - 1;
            let s0 = g.state(pl, pencil, 0);
            let fr = g.ring(r, pl, km, 0);
            let (lo_rows, hi_rows) = (&lo[fr..fr + len], &hi[fr..fr + len]);
            let (u_rows, v_rows): (&mut [f32], &mut [f32]) = match &mut edge {
                // SAFETY: rows of an interior node slab of this part, whose last read at step n
                // is over (see `Part`), and which no other part reads or writes.
                None => unsafe { (f.u.slice(s0..s0 + len), f.v.slice(s0..s0 + len)) },
                Some((eu, ev, slot)) => {
                    let at = g.ring(*slot, pl, km, 0);
                    (&mut eu[at..at + len], &mut ev[at..at + len])
                }
            };
            for (grp, &used) in groups.iter().enumerate() {
                if used & (1 << pl) == 0 {
                    continue;
                }
                let i0 = grp * LANES;
                let inv = F8::load(f.inv_mass, g.inv_at(pl, pencil, i0));
                let u = F8::load3(u_rows, i0, g.row_len);
                let v = F8::load3(v_rows, i0, g.row_len);
                let flo = F8::load3(lo_rows, i0, g.row_len);
                let fhi = F8::load3(hi_rows, i0, g.row_len);
                let mut un = [F8::default(); 3];
                let mut vn = [F8::default(); 3];
                for a in 0..3 {
                    let force = flo[a] + fhi[a];
                    let acc = F8::select_pos(inv, force.mul_add(inv, gravity[a]), zero);
                    vn[a] = acc.mul_add(dt2, v[a]);
                    un[a] = u[a] + vn[a];
                }
                if clamped {
                    let node = g.node_row(pencil) + i0;
                    for l in 0..LANES {
                        let c = f.node_clamp[node + l];
                        if c == NONE || inv.0[l] <= 0.0 {
                            continue;
                        }
                        let d = f.clamp_disp[c as usize];
                        for a in 0..3 {
                            vn[a].0[l] = d[a] - u[a].0[l];
                            un[a].0[l] = d[a];
                        }
                    }
                }
                for a in 0..3 {
                    un[a].store(u_rows, i0 + a * g.row_len);
                    vn[a].store(v_rows, i0 + a * g.row_len);
                }
            }
        }
    }
}
