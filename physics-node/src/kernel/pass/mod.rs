//! The step's pass: per slab, interaction and ground forces into the unions' force rows, the
//! published positions, the sensors, and the integration (see the [kernel docs](super)).

mod entity_slab;
mod integrate;
mod rows;
mod sensors;

use super::isa::{Isa, dispatch};
use entity_slab::entity_slab;
use integrate::integrate;
use rows::zero_ring;
pub(crate) use rows::{Part, Pass};
use sensors::sensors;

dispatch! {
    /// The pass over `part`'s slabs (see [`Part`]).
    fn run(f: &Pass<'_>, part: &mut Part) => run_body
}

#[inline(always)]
fn run_body(isa: impl Isa, f: &Pass<'_>, part: &mut Part) {
    part.trips.clear();
    let Part {
        node_slabs,
        edges,
        ring_lo: lo,
        ring_hi: hi,
        edge_u,
        edge_v,
        trips,
        paths: part_paths,
    } = part;
    // The read paths are counted in a local, which can stay in registers, and added to the
    // part's at the end: the part's own counters sit behind a pointer that the pass's raw writes
    // might alias, and counted there they cost 2–3 % of the intact step (measured in one
    // process).
    let mut counted = [0u64; 2];
    let paths = &mut counted;
    let (a, b) = (node_slabs.start, node_slabs.end);
    if a == b {
        return;
    }
    let interior = a + usize::from(edges[0])..b - usize::from(edges[1]);
    let cells = f.grid.cells[f.grid.slow_axis];
    if a == 0 {
        // Node slab 0 has no entity slab below it.
        zero_ring(f, hi, 0, 0);
        sensors(isa, f, 0, interior.clone(), trips, paths);
    }
    // Per slab: its entity slab, then the sensors of the node slab above it, then its node slab
    // moved in place: the last reads of node slab `j` at step n are its entity slab's and those
    // sensors'.
    for j in a.saturating_sub(1)..b {
        if j < cells {
            entity_slab(isa, f, j, j >= a, lo, hi, paths);
        } else {
            // The last node slab has no entity slab above it.
            zero_ring(f, lo, j % 2, j);
        }
        if (a..b).contains(&(j + 1)) {
            sensors(isa, f, j + 1, interior.clone(), trips, paths);
        }
        if j >= a {
            let edge = Part::edge_slot(a..b, *edges, j)
                .map(|slot| (&mut edge_u[..], &mut edge_v[..], slot));
            integrate(f, j, lo, hi, edge);
        }
    }
    part_paths[0] += counted[0];
    part_paths[1] += counted[1];
    // The published positions were streamed: visible before the part reports that it is done.
    isa.stream_fence();
}

const _: () = assert!(super::grid::DUP_SLOTS <= 16);
