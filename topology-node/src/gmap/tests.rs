//! Unit tests of the G-map: sewing, unsewing, orbit walks, marks and the validity conditions.

use super::walk::Walk2;
use super::{DartId, GMap3, GMapError, MAX_MARKS, Orbit, ValidityError};

/// Two squares (8 darts each) as faces of a 2-cell complex, α2 free.
fn two_squares() -> GMap3 {
    let mut g = GMap3::new(16);
    for s in 0..2u32 {
        let b = 8 * s;
        for k in 0..4 {
            g.link_alpha::<0>(DartId(b + 2 * k), DartId(b + 2 * k + 1));
            g.link_alpha::<1>(DartId(b + 2 * k + 1), DartId(b + (2 * k + 2) % 8));
        }
    }
    g
}

#[test]
fn faces_are_cycles_of_eight() {
    let g = two_squares();
    assert!(g.is_valid().is_ok());
    assert_eq!(g.face(DartId(3)).len(), 8);
    assert_eq!(g.volume_corner(DartId(1)).len(), 2);
}

#[test]
fn sew3_links_whole_faces_and_unsew3_frees_them() {
    let mut g = two_squares();
    assert!(g.is_sewable::<3>(DartId(0), DartId(9)));
    assert!(!g.is_sewable::<3>(DartId(0), DartId(3)), "same face");
    g.sew::<3>(DartId(0), DartId(9)).unwrap();
    assert!(g.is_valid().is_ok());
    for d in 0..8 {
        assert!(!g.is_free::<3>(DartId(d)));
    }
    assert_eq!(g.alpha::<3>(DartId(1)), DartId(8));
    assert!(!g.is_sewable::<3>(DartId(0), DartId(9)), "already sewn");
    assert_eq!(
        g.sew::<3>(DartId(2), DartId(10)),
        Err(GMapError::NotSewable {
            dimension: 3,
            first: 2,
            second: 10
        })
    );
    g.unsew::<3>(DartId(5)).unwrap();
    assert!(g.is_valid().is_ok());
    for d in 0..16 {
        assert!(g.is_free::<3>(DartId(d)));
    }
    assert_eq!(
        g.unsew::<3>(DartId(5)),
        Err(GMapError::AlreadyFree {
            dimension: 3,
            dart: 5
        })
    );
}

#[test]
fn a_partial_link_is_invalid() {
    let mut g = two_squares();
    g.link_alpha::<3>(DartId(0), DartId(9));
    assert_eq!(
        g.is_valid(),
        Err(ValidityError::CompositionNotInvolution {
            first: 0,
            second: 3,
            dart: 0
        })
    );
    g.unlink_alpha::<3>(DartId(9));
    assert!(g.is_valid().is_ok());
}

#[test]
fn open_paths_are_walked_both_ways() {
    // A path of 4 darts: 0 -α0- 1 -α1- 2 -α0- 3, start in the middle.
    let mut g = GMap3::new(4);
    g.link_alpha::<0>(DartId(0), DartId(1));
    g.link_alpha::<1>(DartId(1), DartId(2));
    g.link_alpha::<0>(DartId(2), DartId(3));
    let mut h = GMap3::new(8);
    for (a, b) in [(0, 1), (2, 3), (4, 5), (6, 7)] {
        h.link_alpha::<0>(DartId(a), DartId(b));
    }
    h.link_alpha::<1>(DartId(1), DartId(2));
    h.link_alpha::<1>(DartId(5), DartId(6));
    assert!(h.is_sewable::<3>(DartId(1), DartId(5)));
    assert!(!h.is_sewable::<3>(DartId(1), DartId(4)), "different shape");
    h.sew::<3>(DartId(1), DartId(5)).unwrap();
    assert_eq!(
        (0..4)
            .map(|d| h.alpha::<3>(DartId(d)).0)
            .collect::<Vec<_>>(),
        [4, 5, 6, 7]
    );
    assert!(h.is_valid().is_ok());
    let mut w = Walk2::new(1, 0, 1);
    let mut seen = Vec::new();
    while let Some(x) = w.next(&g.alpha) {
        seen.push(x);
    }
    assert_eq!(seen, [1, 0, 2, 3]);
}

#[test]
fn marks_are_reserved_and_freed() {
    let mut g = two_squares();
    let m = g.reserve_mark().unwrap();
    g.mark(DartId(3), m);
    assert!(g.is_marked(DartId(3), m));
    g.unmark(DartId(3), m);
    assert!(!g.is_marked(DartId(3), m));
    g.mark(DartId(4), m);
    g.free_mark(m);
    let again = g.reserve_mark().unwrap();
    assert!(!g.is_marked(DartId(4), again));
    let mut all = vec![again];
    while let Ok(m) = g.reserve_mark() {
        all.push(m);
    }
    assert_eq!(all.len(), MAX_MARKS);
    assert_eq!(g.count_orbits(Orbit::FACE), Err(GMapError::NoFreeMark));
    g.free_mark(all[0]);
    assert_eq!(g.count_orbits(Orbit::FACE), Ok(2));
    assert_eq!(g.count_orbits(Orbit::VOLUME_CORNER), Ok(8));
}

#[test]
fn large_orbits_switch_to_a_bit_set() {
    let mut g = GMap3::new(200);
    for d in (0..200).step_by(2) {
        g.link_alpha::<0>(DartId(d), DartId(d + 1));
    }
    for d in (1..199).step_by(2) {
        g.link_alpha::<1>(DartId(d), DartId(d + 1));
    }
    let o = g.connected_component(DartId(77));
    assert_eq!(o.len(), 200);
    let mut s: Vec<u32> = o.iter().map(|d| d.0).collect();
    s.sort_unstable();
    s.dedup();
    assert_eq!(s.len(), 200);
}
