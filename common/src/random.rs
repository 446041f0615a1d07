//! splitmix64 (Steele, Lea and Flood, 2014): the one small, portable, well-mixed hash and
//! generator of the workspace. The physics draws its sensor-threshold jitter from it (so its
//! output is part of the goldens), and the tests draw their scripted runs and fixture content.

/// The splitmix64 output of state `z`: one increment by the golden gamma, then the finaliser.
#[inline]
pub fn splitmix64(z: u64) -> u64 {
    finalise(z.wrapping_add(GAMMA))
}

/// splitmix64's finaliser (a bijection of `u64` with full avalanche).
#[inline]
pub fn finalise(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// splitmix64's increment, ⌊2⁶⁴/φ⌋ (odd).
pub const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// The splitmix64 generator: a stream of well-mixed `u64` from a seed.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator whose first output is `splitmix64(seed)`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next output.
    #[allow(clippy::should_implement_trait)] // an infinite stream: `Iterator` would only add `Option`
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GAMMA);
        finalise(self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_outputs() {
        // The reference implementation's first outputs for seed 0 (Vigna's splitmix64.c).
        let mut g = SplitMix64::new(0);
        assert_eq!(g.next(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(g.next(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(GAMMA), 0x6E78_9E6A_A1B9_65F4);
    }
}
