//! The forces of one block of 8 entities (SIMD lanes): their 16 interactions and the ground
//! contact on their 8 masses each, in the arithmetic every pass shares.

use super::grid::{Ground, Material};
use crate::lanes::{F8, pair_force};
use common::lattice::{BODY_DIAGONALS, CORNER_OFFSETS, CORNERS, EDGES};

/// Corner × coordinate rows of one entity block.
pub(crate) type Rows = [F8; CORNERS * 3];

/// The forces of a block's entities' 16 interactions (and the ground) on their 8 masses each, from
/// displacements `u`, last-step displacements `v`, and per corner the ground gap.
#[inline(always)]
pub(crate) fn block_forces(
    u: &Rows,
    v: &Rows,
    m: &Material,
    ground: Option<&Ground>,
    gap: &[F8; CORNERS],
) -> Rows {
    let mut acc = [F8::default(); CORNERS * 3];
    // Unrolled, so that every row index and rest vector is a constant.
    macro_rules! pairs {
        ($table:ident, $k:ident, $z:ident, $l0:ident; $($i:literal)*) => {
            $({
                let (a, b) = ($table[$i][0] as usize, $table[$i][1] as usize);
                let (oa, ob) = (CORNER_OFFSETS[a], CORNER_OFFSETS[b]);
                let mut d = [F8::default(); 3];
                let mut dd = [F8::default(); 3];
                for x in 0..3 {
                    d[x] = u[a * 3 + x] - u[b * 3 + x];
                    // The rest vector x_a − x_b: ± one edge along the axes where the corners differ.
                    if oa[x] != ob[x] {
                        let r = if oa[x] > ob[x] { m.edge_length } else { -m.edge_length };
                        d[x] = d[x] + F8::splat(r);
                    }
                    dd[x] = v[a * 3 + x] - v[b * 3 + x];
                }
                let f = pair_force(d, dd, F8::splat(m.$k), F8::splat(m.$z), F8::splat(m.$l0));
                for x in 0..3 {
                    acc[a * 3 + x] = acc[a * 3 + x] + f[x];
                    acc[b * 3 + x] = acc[b * 3 + x] - f[x];
                }
            })*
        };
    }
    const _: () = assert!(EDGES.len() == 12 && BODY_DIAGONALS.len() == 4);
    pairs!(EDGES, edge_stiffness, edge_damping_dt, edge_rest; 0 1 2 3 4 5 6 7 8 9 10 11);
    pairs!(BODY_DIAGONALS, diagonal_stiffness, diagonal_damping_dt, diagonal_rest; 0 1 2 3);
    if let Some(gr) = ground {
        // Unrolled too: written as a loop over the corners, it was vectorised across them (with
        // gathers and scatters of every third row, in the AVX-512 build), and a step with a
        // ground took 2.06 times as long intact, 1.35 fully split (measured in one process,
        // 70×70×10, 2 threads).
        macro_rules! contact {
            ($($c:literal)*) => {
                $({
                    let r = $c * 3;
                    let pen = gap[$c] - u[r + 2];
                    let fz = acc[r + 2]
                        + (F8::splat(gr.stiffness) * pen - F8::splat(gr.damping_dt) * v[r + 2]);
                    let fx = acc[r] - F8::splat(gr.friction_dt) * v[r];
                    let fy = acc[r + 1] - F8::splat(gr.friction_dt) * v[r + 1];
                    acc[r + 2] = F8::select_pos(pen, fz, acc[r + 2]);
                    acc[r] = F8::select_pos(pen, fx, acc[r]);
                    acc[r + 1] = F8::select_pos(pen, fy, acc[r + 1]);
                })*
            };
        }
        const _: () = assert!(CORNERS == 8);
        contact!(0 1 2 3 4 5 6 7);
    }
    acc
}
