//! Linear light to 8-bit sRGB: the curve, and a table-driven version of it that gives the same
//! bytes without a `powf` per sample.

/// Linear `0..=1` (clamped) to an sRGB byte, by the curve.
pub(super) fn linear_to_srgb(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// The smallest value with a bucket of its own in [`SrgbTable::guess`], as `f32` bits: 2⁻¹³, which
/// the curve still maps to 0 (every value below shares bucket 0).
const SRGB_LOW_BITS: u32 = 0x3900_0000;
/// Mantissa bits dropped from a value's bits to give its bucket: 2¹¹ buckets an octave, each at
/// most 0.05 % of its values wide, where the curve's steps are at least 0.88 % of theirs apart
/// (near 1; wider below), so a value is at most one step above its bucket's byte.
const SRGB_SHIFT: u32 = 12;
/// Buckets of [`SrgbTable::guess`]: the 13 octaves from 2⁻¹³ to 1.
const SRGB_BUCKETS: usize = ((0x3f80_0000 - SRGB_LOW_BITS) >> SRGB_SHIFT) as usize;

/// What [`linear_to_srgb_fast`] reads: the curve's steps, and where to start looking for a value.
pub(super) struct SrgbTable {
    /// `steps[k]`: the smallest linear value that [`linear_to_srgb`] maps to `k` or more (found by
    /// bisection over the f32 bit patterns, which order as the non-negative values do).
    pub(super) steps: [f32; 256],
    /// `guess[b]`: the byte of the lower bound of bucket `b` (values of `f32` bits from
    /// `SRGB_LOW_BITS + (b << SRGB_SHIFT)`); a value in the bucket has it or the next one.
    guess: Vec<u8>,
}

pub(super) fn srgb_table() -> &'static SrgbTable {
    static TABLE: std::sync::OnceLock<SrgbTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut steps = [0.0f32; 256];
        for (k, step) in steps.iter_mut().enumerate().skip(1) {
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if usize::from(linear_to_srgb(f32::from_bits(mid))) >= k {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            *step = f32::from_bits(lo);
        }
        let guess = (0..SRGB_BUCKETS)
            .map(|b| {
                let low = f32::from_bits(SRGB_LOW_BITS + ((b as u32) << SRGB_SHIFT));
                let high = f32::from_bits(SRGB_LOW_BITS + ((b as u32 + 1) << SRGB_SHIFT));
                let k = steps.partition_point(|&t| t <= low).max(1) - 1;
                // What `linear_to_srgb_fast` relies on: at most one step inside the bucket.
                assert!(
                    k + 2 > 255 || steps[k + 2] >= high,
                    "bucket {b} holds two steps"
                );
                k as u8
            })
            .collect();
        SrgbTable { steps, guess }
    })
}

/// [`linear_to_srgb`] without a `powf` per call: the last step at or below `c` (the same byte,
/// since the curve only rises; a test compares the two, at every step and on a dense sweep). It
/// takes the byte of `c`'s bucket and adds one where `c` reaches the next step.
#[inline(always)]
pub(super) fn linear_to_srgb_fast(c: f32, table: &SrgbTable) -> u8 {
    let steps = &table.steps;
    // Zero, negative and NaN give 0, as the curve's clamp does.
    if c.is_nan() || c <= 0.0 {
        return 0;
    }
    if c >= steps[255] {
        return 255;
    }
    // 0 < c < 1 here, so its bits order as its value does.
    let bucket = (c.to_bits().saturating_sub(SRGB_LOW_BITS) >> SRGB_SHIFT) as usize;
    let k = usize::from(table.guess[bucket.min(SRGB_BUCKETS - 1)]);
    // The bucket's lower bound is at or below c (below 2⁻¹³, where bucket 0's byte 0 is every
    // value's), and no two steps share a bucket (`srgb_table` checks it): c is at most one step
    // above the guess.
    (k + usize::from(steps[k + 1] <= c)) as u8
}
