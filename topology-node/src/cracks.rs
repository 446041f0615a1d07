//! Where the cracks are: every face unsewn so far, placed on the model at rest.
//!
//! A crack face is a face that was sewn at construction and is α3-free now. [`CrackMap`] places
//! each one at its rest position (midway between its two entities' rest centres), and keeps, as
//! the faces come, their number, their extent along x, y and z, and a map of the xy plane in
//! square tiles (how many crack faces each tile's column of the block holds). It reads only the
//! faces unsewn since its last update ([`Topology::unsewn_pairs`]), so following a run costs
//! O(new faces) a frame. The topology node's summary gives the map at the end, and the figures of
//! the frames it published (`timeline`, every frame up to [`Timeline::MAX`], then at a coarser
//! grain): what the paper's Fig. 6 shows in pictures, in numbers.

use crate::topology::Topology;
use common::lattice::{CORNERS, FACES};
use common::payload::{ModelHeader, ModelMass};

/// Tiles along the longer side of the map (fewer for a model narrower than that many cells).
const TILES_ALONG: usize = 14;

/// The crack faces of a run, placed at rest.
#[derive(Debug, Clone, Default)]
pub struct CrackMap {
    /// Rest centre of every entity, metres.
    centre: Vec<[f64; 3]>,
    /// Physics step, seconds (to give a frame's time).
    time_step: f64,
    /// Corner of the map (the entities' lower bound at rest in x and y), metres.
    origin: [f64; 2],
    /// Side of a tile, metres.
    tile: f64,
    /// Tiles along x and y.
    tiles: [usize; 2],
    /// Crack faces per tile, row by row (y), `tiles[0]` a row.
    counts: Vec<u32>,
    /// Faces of [`Topology::unsewn_pairs`] counted so far.
    seen: usize,
    /// Lower corner of the crack faces' rest centres (none yet: +∞).
    lowest: [f64; 3],
    /// Upper corner of the crack faces' rest centres (none yet: −∞).
    highest: [f64; 3],
}

/// The figures of one topology frame (an entry of the summary's `timeline`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameFigures {
    /// The step of the last split the frame reflects.
    pub step: u64,
    /// Fragments (connected sets of entities).
    pub fragments: usize,
    /// Crack faces (faces unsewn so far).
    pub crack_faces: usize,
    /// Extent of the crack faces at rest, metres (`None` before the first).
    pub extent: Option<[[f64; 2]; 3]>,
}

/// The figures of the frames of a run, bounded: the frames offered at multiples of a stride (1 at
/// first), and the newest one. When more than [`Timeline::MAX`] are kept, the stride doubles and
/// the kept frames off it go, so a long run's timeline spans the whole run at a coarser grain.
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    /// (index of the frame among those offered, its figures), on the stride.
    kept: Vec<(u64, FrameFigures)>,
    /// The newest frame, when it is off the stride.
    newest: Option<FrameFigures>,
    /// Frames offered so far.
    offered: u64,
    /// 0 before the first frame; then a power of two.
    stride: u64,
}

impl Timeline {
    /// Most frames kept on the stride.
    pub const MAX: usize = 4096;

    /// Offers one frame's figures.
    pub fn push(&mut self, figures: FrameFigures) {
        let i = self.offered;
        self.offered += 1;
        self.stride = self.stride.max(1);
        self.newest = Some(figures);
        if i.is_multiple_of(self.stride) {
            self.kept.push((i, figures));
            if self.kept.len() > Self::MAX {
                self.stride *= 2;
                let stride = self.stride;
                self.kept.retain(|(j, _)| j.is_multiple_of(stride));
            }
        }
        if self.kept.last().is_some_and(|&(j, _)| j == i) {
            self.newest = None;
        }
    }

    /// The frames kept, oldest first (at most [`Timeline::MAX`] + 1; the newest is the last).
    pub fn entries(&self) -> impl Iterator<Item = &FrameFigures> {
        self.kept.iter().map(|(_, f)| f).chain(self.newest.as_ref())
    }
}

impl CrackMap {
    /// The map of a model as the model stream gives it (masses in id order).
    pub fn new(header: &ModelHeader, masses: &[ModelMass]) -> Self {
        let entities = header.entity_count as usize;
        let mut sum = vec![[0.0f64; 3]; entities];
        for m in masses {
            if let Some(c) = sum.get_mut(m.entity.index()) {
                for (a, s) in c.iter_mut().enumerate() {
                    *s += f64::from([m.rest.x, m.rest.y, m.rest.z][a]);
                }
            }
        }
        let centre: Vec<[f64; 3]> = sum
            .into_iter()
            .map(|c| c.map(|v| v / CORNERS as f64))
            .collect();
        let edge = f64::from(header.edge_length);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for c in &centre {
            for a in 0..2 {
                lo[a] = lo[a].min(c[a] - edge / 2.0);
                hi[a] = hi[a].max(c[a] + edge / 2.0);
            }
        }
        let (origin, tile, tiles) = if centre.is_empty() || edge <= 0.0 {
            ([0.0; 2], 1.0, [1, 1])
        } else {
            let cells = [0, 1].map(|a| ((hi[a] - lo[a]) / edge).round().max(1.0) as usize);
            let per_tile = cells[0].max(cells[1]).div_ceil(TILES_ALONG).max(1);
            let tile = per_tile as f64 * edge;
            (lo, tile, cells.map(|c| c.div_ceil(per_tile)))
        };
        Self {
            centre,
            time_step: header.time_step,
            origin,
            tile,
            tiles,
            counts: vec![0; tiles[0] * tiles[1]],
            seen: 0,
            lowest: [f64::INFINITY; 3],
            highest: [f64::NEG_INFINITY; 3],
        }
    }

    /// Counts the faces `topo` unsewed since the last update.
    pub fn update(&mut self, topo: &Topology) {
        let pairs = topo.unsewn_pairs();
        for &[a, b] in pairs.get(self.seen..).unwrap_or_default() {
            // Each side is 6·entity + face.
            let (a, b) = (a as usize / FACES, b as usize / FACES);
            let (Some(ca), Some(cb)) = (self.centre.get(a), self.centre.get(b)) else {
                continue;
            };
            let p: [f64; 3] = [0, 1, 2].map(|k| 0.5 * (ca[k] + cb[k]));
            for ((lo, hi), v) in self.lowest.iter_mut().zip(&mut self.highest).zip(p) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
            let t = [0, 1].map(|k| {
                let i = ((p[k] - self.origin[k]) / self.tile).floor();
                (i.max(0.0) as usize).min(self.tiles[k] - 1)
            });
            self.counts[t[1] * self.tiles[0] + t[0]] += 1;
        }
        self.seen = pairs.len();
    }

    /// Crack faces counted.
    pub fn faces(&self) -> usize {
        self.seen
    }

    /// Extent of the crack faces at rest (`[min, max]` along x, y, z), metres.
    pub fn extent(&self) -> Option<[[f64; 2]; 3]> {
        (self.lowest[0] <= self.highest[0])
            .then(|| [0, 1, 2].map(|k| [self.lowest[k], self.highest[k]]))
    }

    /// Crack faces in tile (`i` along x, `j` along y).
    pub fn tile_count(&self, i: usize, j: usize) -> u32 {
        self.counts[j * self.tiles[0] + i]
    }

    /// Tiles along x and y.
    pub fn tiles(&self) -> [usize; 2] {
        self.tiles
    }

    /// The figures of the frame `topo` is at now (after [`CrackMap::update`]).
    pub fn figures(&self, topo: &Topology) -> FrameFigures {
        FrameFigures {
            step: topo.last_step(),
            fragments: topo.fragment_count(),
            crack_faces: self.faces(),
            extent: self.extent(),
        }
    }

    /// One frame's figures as JSON (`time_s` from the model's step).
    pub fn figures_json(&self, f: &FrameFigures) -> serde_json::Value {
        serde_json::json!({
            "step": f.step,
            "time_s": f.step as f64 * self.time_step,
            "fragments": f.fragments,
            "crack_faces": f.crack_faces,
            "extent_m": extent_json(f.extent),
        })
    }

    /// The map as JSON: the faces, their extent, and the tiles row by row from the lowest y.
    pub fn to_json(&self) -> serde_json::Value {
        let rows: Vec<&[u32]> = self.counts.chunks(self.tiles[0].max(1)).collect();
        serde_json::json!({
            "faces": self.faces(),
            "extent_m": extent_json(self.extent()),
            "map": {
                "origin_m": self.origin.map(|c| (c * 1e4).round() / 1e4),
                "tile_m": (self.tile * 1e4).round() / 1e4,
                "tiles": self.tiles,
                "rows": rows,
            },
        })
    }
}

fn extent_json(e: Option<[[f64; 2]; 3]>) -> serde_json::Value {
    // To 0.1 mm: the rest positions come from f32, and a tenth of a millimetre is 1 % of an entity.
    let r = |v: [f64; 2]| v.map(|c| (c * 1e4).round() / 1e4);
    match e {
        Some([x, y, z]) => serde_json::json!({ "x": r(x), "y": r(y), "z": r(z) }),
        None => serde_json::Value::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use testkit::fixtures;

    #[test]
    fn the_timeline_stays_bounded_and_keeps_the_newest_frame() {
        let frame = |step| FrameFigures {
            step,
            fragments: 1,
            crack_faces: 0,
            extent: None,
        };
        let mut t = Timeline::default();
        for s in 0..10 {
            t.push(frame(s));
        }
        let steps = |t: &Timeline| t.entries().map(|f| f.step).collect::<Vec<_>>();
        assert_eq!(steps(&t), (0..10).collect::<Vec<_>>());
        let n = 3 * Timeline::MAX as u64 + 5;
        for s in 10..n {
            t.push(frame(s));
        }
        let kept = steps(&t);
        assert!(kept.len() <= Timeline::MAX + 1, "{}", kept.len());
        assert!(kept.len() > Timeline::MAX / 2, "{}", kept.len());
        assert_eq!(kept.first(), Some(&0));
        assert_eq!(kept.last(), Some(&(n - 1)), "the newest frame is kept");
        // Evenly spaced but for the newest.
        let stride = kept[1] - kept[0];
        assert!(kept.windows(2).rev().skip(1).all(|w| w[1] - w[0] == stride));
    }

    #[test]
    fn a_cut_across_x_is_placed_where_it_is() {
        // 20 × 4 × 2 entities; every face between cells x = 12 and 13 unsewn.
        let model = fixtures::box_model(20, 4, 2);
        let mut topo = Topology::from_model(&model.header, &model.masses).unwrap();
        let mut map = CrackMap::new(&model.header, &model.masses);
        map.update(&topo);
        assert_eq!((map.faces(), map.extent()), (0, None));
        assert_eq!(map.tiles(), [10, 2]);
        let mut unions = fixtures::UnionTracker::new(&model.masses);
        for u in unions.splittable() {
            // Mass i of the union goes to part 1 when its entity lies at x ≥ 13 cells.
            let members = unions.members(u).to_vec();
            let east =
                |i: usize| u32::from(model.masses[members[i].index()].entity.index() % 20 >= 13);
            if let Some(event) = unions.split(u, 1, east) {
                topo.apply(&event).unwrap();
            }
        }
        map.update(&topo);
        assert_eq!(map.faces(), 4 * 2);
        // In edge lengths: the cut at x = 13, the faces' centres at y = 0.5..3.5 and z = 0.5..1.5.
        let e = f64::from(model.header.edge_length);
        let close = |v: [f64; 2], want: [f64; 2]| {
            (v[0] / e - want[0]).abs() < 1e-6 && (v[1] / e - want[1]).abs() < 1e-6
        };
        let [x, y, z] = map.extent().unwrap();
        assert!(close(x, [13.0, 13.0]), "{x:?}");
        assert!(close(y, [0.5, 3.5]), "{y:?}");
        assert!(close(z, [0.5, 1.5]), "{z:?}");
        // x = 13 lies in tile 6 of 2 edges; rows y = 0..2 and 2..4 hold 2 × 2 faces each.
        for j in 0..2 {
            for i in 0..10 {
                assert_eq!(
                    map.tile_count(i, j),
                    if i == 6 { 4 } else { 0 },
                    "tile {i},{j}"
                );
            }
        }
        // A second update adds nothing.
        map.update(&topo);
        assert_eq!(map.faces(), 8);
        let json = map.to_json();
        assert_eq!(json["map"]["rows"][1][6], 4);
        assert_eq!(json["faces"], 8);
    }
}
