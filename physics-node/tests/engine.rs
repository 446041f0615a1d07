//! Engine tests: numerics, unions, splits, stability, determinism.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // tests: panics are failures; index loops mirror the maths

use common::ids::{MassId, UnionId};
use physics_node::*;

fn quiet(size: [u32; 3]) -> PhysicsParameters {
    let mut p = PhysicsParameters::boxed(size);
    p.gravity = [0.0; 3];
    p.material.edge_damping = 0.0;
    p.material.diagonal_damping = 0.0;
    p
}

/// Zero crossings of `signal` (linear interpolation), to measure a period.
fn period(signal: &[f64], dt: f64) -> f64 {
    let mut crossings = Vec::new();
    for i in 1..signal.len() {
        let (a, b) = (signal[i - 1], signal[i]);
        if a < 0.0 && b >= 0.0 {
            crossings.push((i - 1) as f64 * dt + dt * a / (a - b));
        }
    }
    assert!(crossings.len() >= 3, "too few oscillations");
    (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64
}

#[test]
fn two_mass_spring_oscillates_at_its_analytic_frequency() {
    // The engine's own interaction force and integrator (f32, displacements from rest) on two
    // free masses. ω·Δt ≈ 0.085: well resolved (the scheme's own dispersion, 2·asin(ωΔt/2)/Δt, is
    // 0.03 % off).
    let (m, k, l0, dt) = (2.5e-4f32, 1.0f32, 0.01f32, DEFAULT_TIME_STEP as f32);
    // Displacements from rest (mass 1 rests at +l0 along x) and last-step displacements.
    let mut u = [[0.0f32; 3], [l0 * 0.01, 0.0, 0.0]];
    let mut v = [[0.0f32; 3]; 2];
    let mut ext = Vec::new();
    for _ in 0..4000 {
        let d = [u[0][0] - u[1][0] - l0, u[0][1] - u[1][1], u[0][2] - u[1][2]];
        let dd = [0, 1, 2].map(|i| v[0][i] - v[1][i]);
        let f = interaction_force(d, dd, k, 0.0, l0);
        for i in 0..3 {
            (u[0][i], v[0][i]) = verlet(u[0][i], v[0][i], f[i] / m, dt * dt);
            (u[1][i], v[1][i]) = verlet(u[1][i], v[1][i], -f[i] / m, dt * dt);
        }
        ext.push(f64::from(u[1][0] - u[0][0]));
    }
    let omega = (2.0 * f64::from(k) / f64::from(m)).sqrt(); // reduced mass m/2
    let expected = 2.0 * std::f64::consts::PI / omega;
    let measured = period(&ext, f64::from(dt));
    let err = (measured - expected).abs() / expected;
    assert!(
        err < 0.001,
        "period {measured} vs {expected} ({:.3} %)",
        100.0 * err
    );
}

#[test]
fn a_mass_on_an_entity_spring_oscillates_at_its_analytic_frequency() {
    // One entity; every mass but corner 7 fixed; no diagonal stiffness. Corner 7 moves along z on
    // the edge 3–7 (the edges 5–7 and 6–7 are transverse: no first-order stiffness).
    let mut p = quiet([1, 1, 1]);
    p.material.diagonal_stiffness = 0.0;
    p.material.edge_stiffness = 1.0;
    let e = p.edge_length;
    let fixed = |min: [f64; 3], max: [f64; 3]| Clamp {
        region: Region { min, max },
        velocity: [0.0; 3],
        ramp: 0.0,
    };
    p.clamps = vec![
        fixed([-1.0, -1.0, -1.0], [1.0, 1.0, 0.5 * e]),
        fixed([-1.0, -1.0, 0.5 * e], [0.5 * e, 0.5 * e, 1.0]),
        fixed([0.5 * e, -1.0, 0.5 * e], [1.0, 0.5 * e, 1.0]),
        fixed([-1.0, 0.5 * e, 0.5 * e], [0.5 * e, 1.0, 1.0]),
    ];
    p.initial_velocities = vec![InitialVelocity {
        centre: [e, e, e],
        radius: 1e-6,
        velocity: [0.0, 0.0, 0.01],
        smooth: false,
        spin: [0.0; 3],
    }];
    let mut w = World::new(&p).unwrap();
    let mut z = Vec::new();
    for _ in 0..4000 {
        w.step();
        z.push(w.position(7)[2] - e);
        for m in 0..7 {
            assert_eq!(w.position(m), w.rest_position(m), "mass {m} is fixed");
        }
    }
    let omega = (p.material.edge_stiffness / p.material.mass).sqrt();
    let expected = 2.0 * std::f64::consts::PI / omega;
    let measured = period(&z, w.time_step());
    let err = (measured - expected).abs() / expected;
    assert!(err < 0.01, "period {measured} vs {expected}");
}

#[test]
fn an_intact_union_of_8_moves_exactly_as_one_mass_of_the_summed_inertia() {
    let mut p = PhysicsParameters::boxed([2, 2, 2]);
    p.gravity = [0.3, -0.2, -9.81];
    p.initial_velocities = vec![InitialVelocity {
        centre: [0.01, 0.01, 0.01],
        radius: 0.001,
        velocity: [0.5, 0.25, -0.125],
        smooth: false,
        spin: [0.0; 3],
    }];
    let mut w = World::new(&p).unwrap();
    let centre = (0..w.mass_count())
        .find(|&m| w.rest_position(m) == [0.01, 0.01, 0.01])
        .unwrap();
    let members: Vec<usize> = (0..w.mass_count())
        .filter(|&m| w.union_ids()[m] == w.union_ids()[centre])
        .collect();
    assert_eq!(members.len(), 8);
    let big_m: f64 = members.iter().map(|&m| w.mass(m)).sum();
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        // One step of the union as one mass, in f64 from the world's state: the summed force of
        // its masses' interactions, the summed inertia, the textbook integrator. The engine's f32
        // step must land on it to its own rounding.
        let (x, xp) = (w.position(centre), w.previous_position(centre));
        let f = union_force(&w, &members);
        let dt = w.time_step();
        let next = [0, 1, 2].map(|i| 2.0 * x[i] - xp[i] + (f[i] / big_m + p.gravity[i]) * dt * dt);
        w.step();
        let (u, v) = w.displacements(centre);
        for &m in &members {
            assert_eq!(
                w.displacements(m),
                (u, v),
                "mass {m} holds the union's state"
            );
        }
        let got = w.position(centre);
        for i in 0..3 {
            worst = worst.max((got[i] - next[i]).abs());
        }
    }
    // The displacement reaches about 0.1 m (f32 spacing 7.5e-9 m).
    assert!(
        worst < 2e-8,
        "the union strays from one mass by {worst:e} m"
    );
}

/// Recomputes the interaction forces on `members` from `w`'s current state in f64 (the textbook
/// formula), summed in order.
fn union_force(w: &World, members: &[usize]) -> [f64; 3] {
    use common::lattice::{BODY_DIAGONALS, EDGES};
    let p = PhysicsParameters::boxed([1, 1, 1]);
    let (k, z, e) = (
        p.material.edge_stiffness,
        p.material.edge_damping,
        p.edge_length,
    );
    let mut total = [0.0; 3];
    for &m in members {
        let ent = m / 8;
        let c = m % 8;
        let mut acc = [[0.0f64; 3]; 8];
        let pos = |c: usize| w.position(ent * 8 + c);
        let vel = |c: usize| w.velocity(ent * 8 + c);
        let pairs = EDGES
            .iter()
            .map(|p| (p, e))
            .chain(BODY_DIAGONALS.iter().map(|p| (p, e * 3f64.sqrt())));
        for (&[a, b], l0) in pairs {
            let (a, b) = (a as usize, b as usize);
            let d = [0, 1, 2].map(|i| pos(a)[i] - pos(b)[i]);
            let dv = [0, 1, 2].map(|i| vel(a)[i] - vel(b)[i]);
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let along = (dv[0] * d[0] + dv[1] * d[1] + dv[2] * d[2]) / l;
            let mag = -(k * (l - l0) + z * along) / l;
            for i in 0..3 {
                acc[a][i] += mag * d[i];
                acc[b][i] -= mag * d[i];
            }
        }
        for i in 0..3 {
            total[i] += acc[c][i];
        }
    }
    total
}

#[test]
fn momentum_is_conserved_exactly_across_a_split() {
    let mut p = quiet([3, 3, 3]);
    p.material.edge_damping = 0.01;
    p.initial_velocities = vec![InitialVelocity {
        centre: [0.0, 0.0, 0.0],
        radius: 0.015,
        velocity: [0.7, -0.3, 0.2],
        smooth: false,
        spin: [0.0; 3],
    }];
    let mut w = World::new(&p).unwrap();
    for _ in 0..10 {
        w.step();
    }
    let before = w.momentum();
    let positions: Vec<[f64; 3]> = (0..w.mass_count()).map(|m| w.position(m)).collect();
    let velocities: Vec<[f64; 3]> = (0..w.mass_count()).map(|m| w.velocity(m)).collect();
    let events = w.inactivate_duplets(|d| d % 2 == 0).len();
    assert!(events > 0);
    // Every part keeps the union's x[n] and x[n−1]: momentum is bit-identical at the split.
    assert_eq!(w.momentum(), before);
    for m in 0..w.mass_count() {
        assert_eq!(w.position(m), positions[m]);
        assert_eq!(w.velocity(m), velocities[m]);
    }
    // And afterwards internal forces cancel (to f32 rounding, 6e-8 relative per operation): no
    // external force acts.
    for _ in 0..100 {
        w.step();
    }
    let after = w.momentum();
    let norm = before.iter().map(|p| p * p).sum::<f64>().sqrt();
    for a in 0..3 {
        assert!(
            (after[a] - before[a]).abs() < 1e-6 * norm,
            "{after:?} vs {before:?}"
        );
    }
}

#[test]
fn split_events_follow_the_contract() {
    let p = quiet([2, 2, 2]);
    let mut w = World::new(&p).unwrap();
    let old: Vec<UnionId> = w.union_ids().to_vec();
    // Cut the 4 duplets across the x = 1 plane at every node.
    let events = w.inactivate_duplets(|_| false).to_vec();
    assert!(events.is_empty());
    let xs: Vec<usize> = (0..w.duplet_count())
        .filter(|&d| w.duplet_axis(d) == 0)
        .collect();
    let events = w.inactivate_duplets(|d| xs.contains(&d)).to_vec();
    // The 9 nodes of the plane x = 1 each split in two.
    assert_eq!(events.len(), 9);
    for (i, e) in events.iter().enumerate() {
        assert_eq!(e.sequence, i as u64);
        let masses = e.masses();
        assert!(masses.windows(2).all(|p| p[0] < p[1]), "ascending");
        assert_eq!(e.union, UnionId(masses[0].0));
        assert_eq!(e.parts()[0], 0);
        for (j, &m) in masses.iter().enumerate() {
            assert_eq!(old[m.index()], e.union);
            assert_eq!(w.union_ids()[m.index()], e.new_union_of(j));
            // New union = smallest mass of the part.
            let part = e.parts()[j];
            let smallest = masses
                .iter()
                .zip(e.parts())
                .filter(|(_, p)| **p == part)
                .map(|(m, _)| *m)
                .min()
                .unwrap();
            assert_eq!(e.new_union_of(j), UnionId(smallest.0));
        }
        // Parts by first appearance.
        let mut seen = 0u8;
        for &p in e.parts() {
            assert!(p <= seen);
            if p == seen {
                seen += 1;
            }
        }
        assert_eq!(seen, 2);
    }
    // Events' masses are exactly those whose union changed.
    let changed: Vec<MassId> = (0..w.mass_count())
        .filter(|&m| w.union_ids()[m] != old[m])
        .map(|m| MassId(m as u32))
        .collect();
    for m in changed {
        assert!(events.iter().any(|e| e.masses().contains(&m)));
    }
    assert_eq!(w.counters().split_events, 9);
}

#[test]
fn every_cut_pattern_of_the_interior_node_splits_the_world_right() {
    let p = quiet([2, 2, 2]);
    let base = World::new(&p).unwrap();
    let centre = (0..base.mass_count())
        .find(|&m| base.rest_position(m) == [0.01, 0.01, 0.01])
        .unwrap();
    let node = base.node_of(centre);
    let dups: Vec<usize> = (0..base.duplet_count())
        .filter(|&d| base.duplet_position(d) == [0.01, 0.01, 0.01])
        .collect();
    assert_eq!(dups.len(), 12);
    let members: Vec<usize> = (0..base.mass_count())
        .filter(|&m| base.node_of(m) == node)
        .collect();
    for pattern in 0u32..(1 << 12) {
        let mut w = World::new(&p).unwrap();
        let events = w
            .inactivate_duplets(|d| {
                dups.iter()
                    .position(|&x| x == d)
                    .is_some_and(|i| pattern & (1 << i) == 0)
            })
            .to_vec();
        // Reference: entities e, f are connected iff a chain of uncut face-adjacent pairs links them.
        // Face-adjacent entities in a 2×2×2 block differ in exactly one cell coordinate.
        let mut comp: Vec<usize> = (0..8).collect();
        loop {
            let mut changed = false;
            for (i, &d) in dups.iter().enumerate() {
                if pattern & (1 << i) == 0 {
                    continue;
                }
                let [a, b] = w.duplet_sensor(d).map(|m| m.index() / 8);
                let c = comp[a].min(comp[b]);
                changed |= comp[a] != c || comp[b] != c;
                comp[a] = c;
                comp[b] = c;
            }
            if !changed {
                break;
            }
        }
        for &m in &members {
            for &n in &members {
                let same = w.union_ids()[m] == w.union_ids()[n];
                assert_eq!(same, comp[m / 8] == comp[n / 8], "pattern {pattern:012b}");
            }
        }
        let parts = {
            let mut c = comp.clone();
            c.sort_unstable();
            c.dedup();
            c.len()
        };
        assert_eq!(
            events.len(),
            usize::from(parts > 1),
            "pattern {pattern:012b}"
        );
        assert_eq!(
            w.counters().unions as usize,
            base.counters().unions as usize + parts - 1
        );
    }
}

#[test]
fn unstable_parameters_are_refused_naming_the_bound_and_margin() {
    let mut p = PhysicsParameters::boxed([2, 2, 2]);
    p.material.edge_stiffness = 2000.0;
    let e = World::new(&p).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("k·Δt² + 2·z·Δt < 4·m"), "{msg}");
    assert!(msg.contains("over by"), "{msg}");
    let BuildError::Unstable { lhs, rhs, .. } = e else {
        panic!("{e:?}")
    };
    assert!(lhs > rhs);
    // Damping alone can break it too.
    let mut p = PhysicsParameters::boxed([2, 2, 2]);
    p.material.edge_damping = 0.2;
    assert!(matches!(World::new(&p), Err(BuildError::Unstable { .. })));
    // Just under the bound is accepted.
    let mut p = PhysicsParameters::boxed([1, 1, 1]);
    p.material.edge_damping = 0.0;
    p.material.diagonal_damping = 0.0;
    let dt2 = p.time_step * p.time_step;
    let k = 0.999 * 4.0 * p.material.mass / dt2 / 4.0;
    p.material.edge_stiffness = k;
    p.material.diagonal_stiffness = k;
    assert!(World::new(&p).is_ok());
    assert!(stability(&p).ratio() < 1.0);
}

#[test]
fn counters_track_unions_and_duplets() {
    let p = PhysicsParameters::boxed([3, 2, 2]);
    let mut w = World::new(&p).unwrap();
    let c = w.counters();
    assert_eq!(c.active_duplets as usize, w.duplet_count());
    assert_eq!(c.unions as usize, w.node_count());
    w.inactivate_duplets(|_| true);
    let c = w.counters();
    assert_eq!(c.active_duplets, 0);
    assert_eq!(c.unions as usize, w.mass_count());
    assert_eq!(
        c.split_events as usize,
        w.node_count() - corner_like_nodes(&w)
    );
}

/// Nodes with a single mass never split.
fn corner_like_nodes(w: &World) -> usize {
    let mut count = vec![0usize; w.node_count()];
    for m in 0..w.mass_count() {
        count[w.node_of(m)] += 1;
    }
    count.iter().filter(|&&c| c == 1).count()
}

#[test]
fn minimal_duplets_tie_the_same_unions() {
    let mut p = PhysicsParameters::boxed([3, 3, 3]);
    let full = World::new(&p).unwrap();
    p.duplets = DupletSet::Minimal;
    let min = World::new(&p).unwrap();
    assert_eq!(full.union_ids(), min.union_ids());
    assert!(min.duplet_count() < full.duplet_count());
}

#[test]
fn thresholds_are_jittered_and_modulated() {
    let mut p = PhysicsParameters::boxed([10, 1, 4]);
    p.thresholds = ThresholdField {
        strain: 0.1,
        jitter: 0.5,
        seed: 9,
        weak: vec![WeakRegion {
            shape: WeakShape::Plane {
                point: [0.05, 0.0, 0.0],
                normal: [1.0, 0.0, 0.0],
            },
            width: 0.02,
            factor: 0.2,
        }],
    };
    let w = World::new(&p).unwrap();
    let mut on_line = Vec::new();
    let mut far = Vec::new();
    for d in 0..w.duplet_count() {
        let x = w.duplet_position(d)[0];
        let s = w.duplet_strain(d);
        assert!(s > 0.0);
        if (x - 0.05).abs() < 1e-9 {
            on_line.push(s);
        } else if (x - 0.05).abs() >= 0.02 {
            far.push(s);
            assert!((0.05 - 1e-6..=0.15 + 1e-6).contains(&s), "{s}");
        }
    }
    let max_on = on_line.iter().copied().fold(0.0, f64::max);
    assert!(max_on <= 0.2 * 0.15 + 1e-6, "{max_on}");
    far.sort_by(f64::total_cmp);
    assert!(
        far[far.len() - 1] - far[0] > 0.05,
        "jitter spreads thresholds"
    );
    // Same seed, same thresholds; another seed, others.
    let again = World::new(&p).unwrap();
    assert!((0..w.duplet_count()).all(|d| w.duplet_strain(d) == again.duplet_strain(d)));
    p.thresholds.seed = 10;
    let other = World::new(&p).unwrap();
    assert!((0..w.duplet_count()).any(|d| w.duplet_strain(d) != other.duplet_strain(d)));
}

#[test]
fn masks_build_any_shape() {
    let mut p = PhysicsParameters::boxed([4, 4, 1]);
    p.mask = VoxelMask::from_fn([4, 4, 1], |i, j, _| (i + j) % 2 == 0 || i == 0);
    let w = World::new(&p).unwrap();
    assert_eq!(w.entity_count(), p.mask.count());
    // Model message: 8 masses per entity, corner order, initial unions by the contract.
    let masses = w.model_masses();
    assert_eq!(masses.len(), w.entity_count() * 8);
    for (m, mm) in masses.iter().enumerate() {
        assert_eq!(mm.entity.index(), m / 8);
        assert_eq!(mm.corner as usize, m % 8);
        assert!(mm.initial_union.index() <= m);
        assert_eq!(
            masses[mm.initial_union.index()].initial_union,
            mm.initial_union
        );
    }
    let h = w.model_header([7; 32]);
    assert_eq!(h.mass_count as usize, masses.len());
    assert_eq!(h.union_count as u64, w.counters().unions);
    // Diagonal-only contact (a checkerboard) shares nodes but no face: separate unions.
    let mut q = PhysicsParameters::boxed([2, 2, 1]);
    q.mask = VoxelMask::from_fn([2, 2, 1], |i, j, _| i == j);
    let w = World::new(&q).unwrap();
    let u = w.union_ids();
    let centre: Vec<usize> = (0..16)
        .filter(|&m| w.rest_position(m)[0] == 0.01 && w.rest_position(m)[1] == 0.01)
        .collect();
    assert_eq!(centre.len(), 4);
    assert_ne!(u[centre[0]], u[centre[2]]);
    assert!(matches!(
        World::new(&PhysicsParameters {
            mask: VoxelMask::from_fn([2, 2, 2], |_, _, _| false),
            ..PhysicsParameters::boxed([2, 2, 2])
        }),
        Err(BuildError::Empty)
    ));
}

#[test]
fn the_ground_holds_a_falling_block() {
    let mut p = PhysicsParameters::boxed([2, 2, 2]);
    p.origin = [0.0, 0.0, 0.02];
    p.ground = Some(GroundParameters {
        height: 0.0,
        stiffness: 100.0,
        damping: 0.02,
        friction: 0.01,
    });
    p.thresholds.strain = 10.0;
    let mut w = World::new(&p).unwrap();
    for _ in 0..3000 {
        w.step();
    }
    let zmin = (0..w.mass_count())
        .map(|m| w.position(m)[2])
        .fold(f64::MAX, f64::min);
    assert!(
        zmin < 0.0 && zmin > -0.005,
        "resting on the ground, zmin = {zmin}"
    );
    let ke = w.kinetic_energy();
    assert!(ke < 1e-7, "at rest, kinetic energy {ke}");
}

#[test]
fn step_publishing_writes_every_mass_position_of_the_step() {
    use common::payload::Position;
    use std::mem::MaybeUninit;
    // A holed shape (ghost cells inside the box) that cracks, on 1 and 2 threads.
    let mut p = PhysicsParameters::boxed([13, 6, 3]);
    p.mask = VoxelMask::from_fn([13, 6, 3], |i, j, k| (i * 7 + j * 3 + k) % 11 != 0);
    p.thresholds.strain = 0.002;
    p.initial_velocities = vec![InitialVelocity {
        centre: [0.06, 0.03, 0.0],
        radius: 0.03,
        velocity: [0.0, 0.0, 2.0],
        smooth: false,
        spin: [0.0; 3],
    }];
    // Into a 32-byte aligned buffer (as a loaned sample is: its positions are streamed past the
    // caches) and into one 4 bytes off (written as plain stores).
    for (threads, misaligned) in [(1, false), (2, false), (2, true)] {
        let mut w = World::new(&p).unwrap();
        w.set_threads(threads);
        let n = w.mass_count();
        let mut buf = vec![MaybeUninit::<Position>::uninit(); n + 9];
        let first = (0..8)
            .find(|&i| (buf[i..].as_ptr() as usize).is_multiple_of(32))
            .unwrap();
        let out = &mut buf[first + usize::from(misaligned)..][..n];
        assert_eq!((out.as_ptr() as usize).is_multiple_of(32), !misaligned);
        let mut events = 0;
        for _ in 0..60 {
            let expected: Vec<Position> = (0..n).map(|m| w.position_f32(m)).collect();
            events += w.step_publishing(out).len();
            for (m, o) in out.iter().enumerate() {
                // SAFETY: `step_publishing` writes every element (checked here).
                let got = unsafe { o.assume_init() };
                assert_eq!(got, expected[m], "mass {m}, {threads} threads");
            }
        }
        assert!(events > 0, "the test must cover splits");
    }
}

/// A box of `size` entities struck at one end, with thresholds low enough that it cracks within
/// a hundred steps.
fn struck_block(size: [u32; 3]) -> PhysicsParameters {
    let mut p = PhysicsParameters::boxed(size);
    p.thresholds.strain = 0.02;
    p.initial_velocities = vec![InitialVelocity {
        centre: [0.0, 0.03, 0.0],
        radius: 0.04,
        velocity: [1.5, 0.0, -0.5],
        smooth: false,
        spin: [0.0; 3],
    }];
    p
}

#[test]
fn rows_read_as_vectors_give_the_bits_of_lanes_read_alone() {
    // Intact (every node one union), fully split (single masses), every other duplet cut (mixed
    // groups), and a struck block that cracks during the run (all three shapes, changing).
    let struck = struck_block([17, 6, 3]);
    // A plane crack between the 8th and 9th entity columns: its nodes hold two unions.
    type Cut = fn(&World, usize) -> bool;
    let cases: [(&str, Cut); 5] = [
        ("intact", |_, _| false),
        ("fully split", |_, _| true),
        ("half split", |_, d| d % 2 == 0),
        ("plane crack", |w, d| {
            w.duplet_axis(d) == 0 && (w.duplet_position(d)[0] / 0.01 - 8.0).abs() < 0.25
        }),
        ("cracking", |_, _| false),
    ];
    for (name, cut) in cases {
        let mut p = struck.clone();
        if name != "cracking" {
            p.thresholds.strain = 1e6;
        }
        let run = |shortcuts: bool| {
            let mut w = World::new(&p).unwrap();
            let cuts: Vec<bool> = (0..w.duplet_count()).map(|d| cut(&w, d)).collect();
            let events = w.inactivate_duplets(|d| cuts[d]).len();
            if name == "plane crack" {
                // 7 × 4 nodes on the plane, each split in two.
                assert_eq!(events, 28, "{name}");
            }
            w.set_union_shortcuts(shortcuts);
            for _ in 0..120 {
                w.step();
            }
            let state: Vec<[f32; 3]> = (0..w.mass_count())
                .flat_map(|m| {
                    let (u, v) = w.displacements(m);
                    [u, v]
                })
                .collect();
            (state, w.counters().split_events, w.read_paths())
        };
        let (short, splits, paths) = run(true);
        let (general, general_splits, general_paths) = run(false);
        assert_eq!(splits, general_splits, "{name}");
        // [rows read as one vector, lane by lane]: the same reads, each way.
        assert_eq!(general_paths[0], 0, "{name}");
        assert_eq!(paths[0] + paths[1], general_paths[1], "{name}");
        assert!(paths[0] > 0, "{name}: some rows are one vector: {paths:?}");
        if name == "intact" {
            assert!(
                paths[0] > paths[1],
                "{name}: most rows are one vector: {paths:?}"
            );
        }
        if name == "cracking" {
            assert!(splits > 0, "the struck block must crack during the run");
        }
        let differing = (0..short.len())
            .filter(|&i| (0..3).any(|a| short[i][a].to_bits() != general[i][a].to_bits()))
            .count();
        assert_eq!(differing, 0, "{name}: {differing} coordinates differ");
    }
}

/// How far the engine's f32 state (displacements from rest, f32 interactions) may stray from the
/// plain loop's f64 in 150 steps of a struck block (1.5 m/s, the masses moving up to 0.1 m):
/// measured 3e-7 m, against a 1 cm edge. The physics differing fails it: the plain loop's damping
/// halved, by 1.4e-5 m at the first step; its stiffness 0.01 % higher, by step 17.
const PLAIN_TOLERANCE: f32 = 1e-6;

#[test]
fn the_plain_loop_does_the_engines_work() {
    // The benchmark's yardstick (physics_node::plain) must do the same work as the engine, or
    // the engine's speed relative to it means nothing: same positions (to the engine's f32
    // rounding, PLAIN_TOLERANCE) and the same splits, on a struck block that cracks during the run, from
    // an intact, a half-split and a fully split start.
    let p = struck_block([9, 6, 3]);
    type Cut = fn(usize) -> bool;
    let starts: [(&str, Cut); 3] = [
        ("intact", |_| false),
        ("half split", |d| d % 2 == 0),
        ("fully split", |_| true),
    ];
    for (name, cut) in starts {
        let mut w = World::new(&p).unwrap();
        w.inactivate_duplets(cut);
        let mut plain = yardstick::PlainLoop::new(&w).unwrap();
        let unions_at_start = w.counters().unions;
        let mut out_w = vec![std::mem::MaybeUninit::uninit(); w.mass_count()];
        let mut out_p = vec![common::payload::Position::default(); w.mass_count()];
        let mut worst_published: f32 = 0.0;
        for step in 0..150 {
            w.step_publishing(&mut out_w);
            plain.step_publishing(&mut out_p);
            // SAFETY: step_publishing writes every element.
            let published: Vec<_> = out_w.iter().map(|o| unsafe { o.assume_init() }).collect();
            for (m, (a, b)) in published.iter().zip(&out_p).enumerate() {
                let d = (a.x - b.x)
                    .abs()
                    .max((a.y - b.y).abs())
                    .max((a.z - b.z).abs());
                worst_published = worst_published.max(d);
                assert!(
                    d <= PLAIN_TOLERANCE,
                    "{name}: step {step}, mass {m}: {a:?} vs {b:?}"
                );
            }
        }
        let mut worst: f64 = 0.0;
        for m in 0..w.mass_count() {
            let (a, b) = (w.position(m), plain.position(m));
            for i in 0..3 {
                worst = worst.max((a[i] - b[i]).abs());
            }
        }
        eprintln!("{name}: published within {worst_published:e} m, final state within {worst:e} m");
        assert!(
            f64::from(PLAIN_TOLERANCE) > worst,
            "{name}: positions differ by {worst:e} m"
        );
        let unions: Vec<u32> = w.union_ids().iter().map(|u| u.0).collect();
        assert_eq!(unions, plain.union_ids(), "{name}: the same unions");
        assert_eq!(plain.steps(), w.counters().step);
        if name != "fully split" {
            assert!(
                w.counters().unions > unions_at_start,
                "{name}: the block cracks"
            );
        }
    }
    // A ground plane or clamps: not modelled, refused.
    let mut grounded = p.clone();
    grounded.ground = Some(GroundParameters {
        height: -1.0,
        stiffness: 10.0,
        damping: 0.0,
        friction: 0.0,
    });
    assert!(yardstick::PlainLoop::new(&World::new(&grounded).unwrap()).is_none());
    let mut clamped = p.clone();
    clamped.clamps = vec![Clamp {
        region: Region {
            min: [-1.0; 3],
            max: [0.001, 1.0, 1.0],
        },
        velocity: [0.0; 3],
        ramp: 0.0,
    }];
    assert!(yardstick::PlainLoop::new(&World::new(&clamped).unwrap()).is_none());
}
