//! What a model needs in memory, to refuse one the machine cannot hold before building it.

/// Memory of the physics node per cell of the model's bounding box, bytes, with a margin: the
/// 70×70×10 block (49,000 cells) peaks at 109 MB of resident memory, about 2.1 kB a cell over the
/// process's own 7 MB (`/usr/bin/time -f %M physics-node --scenario scenarios/line-load.toml
/// --steps 50`); the small models cost more per cell (the tear: 3 kB).
pub const BYTES_PER_CELL: u64 = 3_000;

/// What a model of `size` cells needs in memory, bytes, about: [`BYTES_PER_CELL`] per cell of its
/// bounding box (the engine's arrays follow the box, carved or not), and 32 MB for the process.
pub fn memory_estimate(size: [u32; 3]) -> u64 {
    let cells: u64 = size.iter().map(|&s| u64::from(s)).product();
    cells * BYTES_PER_CELL + (32 << 20)
}
