//! The vector instructions a pass is compiled for: what this machine has ([`level`]), a type per
//! instruction set for the few operations without a portable formulation ([`Isa`]), and
//! [`dispatch!`], which compiles a pass once per instruction set and runs the one detected.

use crate::lanes::{F8, LANES};

/// The vector instructions the step uses (detected once; results are bit-identical whichever).
/// The x86 levels hold the token that proves the machine has them, so that a pass compiled for
/// them can only be entered from here.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Level {
    /// No vector extension beyond the target's baseline.
    Portable,
    /// x86_64 AVX2 (with FMA).
    #[cfg(target_arch = "x86_64")]
    Avx2(Avx2),
    /// x86_64 AVX-512F and VL (8-lane f32 vectors with AVX-512's encoding), with AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
}

/// The vector instructions of this machine. `PHYSICS_NODE_SIMD=portable|avx2` caps them, to
/// compare (results are identical).
pub(crate) fn level() -> Level {
    static LEVEL: std::sync::OnceLock<Level> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        let cap = std::env::var("PHYSICS_NODE_SIMD").unwrap_or_default();
        #[cfg(target_arch = "x86_64")]
        {
            if cap != "portable"
                && cap != "avx2"
                && let Some(token) = Avx512::detect()
            {
                return Level::Avx512(token);
            }
            if cap != "portable"
                && let Some(token) = Avx2::detect()
            {
                return Level::Avx2(token);
            }
        }
        let _ = cap;
        Level::Portable
    })
}

/// The vector instructions a pass was compiled for, as a type: the few operations that have no
/// portable formulation the compiler turns into single instructions (a transpose) go through it.
/// Every implementation moves the same bits.
pub(crate) trait Isa: Copy {
    /// Transposes 8 rows of 8 lanes: lane `l` of row `j` becomes lane `j` of row `l`.
    fn transpose8(self, r: &[F8; LANES]) -> [F8; LANES];

    /// Lane `l`: the element `idx[l]` elements after `base` where bit `l` of `mask` is set, else
    /// +0.
    ///
    /// # Safety
    /// Every element whose bit is set is inside one allocation with `base`, and readable.
    unsafe fn gather8(self, base: *const f32, idx: &[i32; LANES], mask: u8) -> F8;

    /// Writes `v` to the 8 elements at `dst`, past the caches where the instruction set can
    /// (non-temporal stores: the published positions are read by other processes, later, and
    /// a cached write would first read each line from memory). Call [`Isa::stream_fence`] before
    /// anyone else may read them.
    ///
    /// # Safety
    /// `dst` is valid for 8 writes and 32-byte aligned.
    unsafe fn stream8(self, dst: *mut f32, v: F8);

    /// Makes the streamed writes visible before the writes after it (a store fence).
    fn stream_fence(self);
}

/// Any machine: element by element.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Portable;

impl Isa for Portable {
    #[inline(always)]
    fn transpose8(self, r: &[F8; LANES]) -> [F8; LANES] {
        let mut o = [F8::default(); LANES];
        for l in 0..LANES {
            for j in 0..LANES {
                o[l].0[j] = r[j].0[l];
            }
        }
        o
    }

    #[inline(always)]
    unsafe fn stream8(self, dst: *mut f32, v: F8) {
        // SAFETY: `dst` is valid for 8 writes, and aligned for an `F8` (the caller's contract).
        unsafe { dst.cast::<F8>().write(v) }
    }

    #[inline(always)]
    fn stream_fence(self) {}

    #[inline(always)]
    unsafe fn gather8(self, base: *const f32, idx: &[i32; LANES], mask: u8) -> F8 {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            if mask & (1 << l) != 0 {
                // SAFETY: a lane whose bit is set is readable (the caller's contract).
                r[l] = unsafe { base.offset(idx[l] as isize).read() };
            }
        }
        F8(r)
    }
}

/// x86_64 with AVX2 and FMA. The field is private to this module, and the one function that builds
/// an `Avx2` ([`Avx2::detect`]) does so only on a machine that has them: holding one proves it.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// The token, if this machine has AVX2 and FMA.
    fn detect() -> Option<Self> {
        (std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
            .then_some(Avx2(()))
    }
}

/// x86_64 with AVX-512F and VL, AVX2 and FMA. As [`Avx2`]: only [`Avx512::detect`] builds one.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) struct Avx512(());

#[cfg(target_arch = "x86_64")]
impl Avx512 {
    /// The token, if this machine has AVX-512F and VL, AVX2 and FMA.
    fn detect() -> Option<Self> {
        (std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        .then_some(Avx512(()))
    }

    /// The AVX2 token this one implies (the pass compiled for AVX-512 uses AVX2's transpose).
    #[inline(always)]
    pub(crate) fn avx2(self) -> Avx2 {
        Avx2(())
    }
}

#[cfg(target_arch = "x86_64")]
impl Isa for Avx2 {
    #[inline(always)]
    fn transpose8(self, r: &[F8; LANES]) -> [F8; LANES] {
        use std::arch::x86_64::*;
        // SAFETY: `self` exists, so the machine has AVX2 (only `Avx2::detect` builds one); the loads
        // and stores are of whole `F8`s.
        unsafe {
            let v: [__m256; LANES] = [
                _mm256_loadu_ps(r[0].0.as_ptr()),
                _mm256_loadu_ps(r[1].0.as_ptr()),
                _mm256_loadu_ps(r[2].0.as_ptr()),
                _mm256_loadu_ps(r[3].0.as_ptr()),
                _mm256_loadu_ps(r[4].0.as_ptr()),
                _mm256_loadu_ps(r[5].0.as_ptr()),
                _mm256_loadu_ps(r[6].0.as_ptr()),
                _mm256_loadu_ps(r[7].0.as_ptr()),
            ];
            let t = [
                _mm256_unpacklo_ps(v[0], v[1]),
                _mm256_unpackhi_ps(v[0], v[1]),
                _mm256_unpacklo_ps(v[2], v[3]),
                _mm256_unpackhi_ps(v[2], v[3]),
                _mm256_unpacklo_ps(v[4], v[5]),
                _mm256_unpackhi_ps(v[4], v[5]),
                _mm256_unpacklo_ps(v[6], v[7]),
                _mm256_unpackhi_ps(v[6], v[7]),
            ];
            let q = [
                _mm256_shuffle_ps::<0x44>(t[0], t[2]),
                _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
                _mm256_shuffle_ps::<0x44>(t[1], t[3]),
                _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
                _mm256_shuffle_ps::<0x44>(t[4], t[6]),
                _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
                _mm256_shuffle_ps::<0x44>(t[5], t[7]),
                _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
            ];
            let o = [
                _mm256_permute2f128_ps::<0x20>(q[0], q[4]),
                _mm256_permute2f128_ps::<0x20>(q[1], q[5]),
                _mm256_permute2f128_ps::<0x20>(q[2], q[6]),
                _mm256_permute2f128_ps::<0x20>(q[3], q[7]),
                _mm256_permute2f128_ps::<0x31>(q[0], q[4]),
                _mm256_permute2f128_ps::<0x31>(q[1], q[5]),
                _mm256_permute2f128_ps::<0x31>(q[2], q[6]),
                _mm256_permute2f128_ps::<0x31>(q[3], q[7]),
            ];
            let mut out = [F8::default(); LANES];
            for l in 0..LANES {
                _mm256_storeu_ps(out[l].0.as_mut_ptr(), o[l]);
            }
            out
        }
    }

    #[inline(always)]
    unsafe fn gather8(self, base: *const f32, idx: &[i32; LANES], mask: u8) -> F8 {
        use std::arch::x86_64::*;
        // SAFETY: `self` exists, so the machine has AVX2; the lanes gathered are readable (the
        // caller's contract), the others are not touched (the mask's sign bits are clear there).
        unsafe {
            let bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            let on = _mm256_cmpeq_epi32(
                _mm256_and_si256(_mm256_set1_epi32(i32::from(mask)), bits),
                bits,
            );
            let v = _mm256_mask_i32gather_ps::<4>(
                _mm256_setzero_ps(),
                base,
                _mm256_loadu_si256(idx.as_ptr().cast()),
                _mm256_castsi256_ps(on),
            );
            let mut out = F8::default();
            _mm256_storeu_ps(out.0.as_mut_ptr(), v);
            out
        }
    }

    #[inline(always)]
    unsafe fn stream8(self, dst: *mut f32, v: F8) {
        use std::arch::x86_64::*;
        // SAFETY: `self` exists, so the machine has AVX2; `dst` is valid for 8 writes and
        // 32-byte aligned (the caller's contract).
        unsafe { _mm256_stream_ps(dst, _mm256_loadu_ps(v.0.as_ptr())) }
    }

    #[inline(always)]
    fn stream_fence(self) {
        // SAFETY: SFENCE is part of x86_64 (SSE); it only orders stores.
        unsafe { std::arch::x86_64::_mm_sfence() }
    }
}

/// Defines `$name(args…)`, which runs `$body(isa, args…)` compiled for the detected vector
/// instructions ([`level`]): the same source and IEEE operations, so the same bits. The functions
/// compiled for AVX2 and AVX-512 take the token of their instructions, so they can only be called
/// with one that [`level`] found.
macro_rules! dispatch {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) => $body:path) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                use $crate::kernel::isa::{Avx2, Avx512, Level};
                #[target_feature(enable = "avx2,fma")]
                fn avx2(isa: Avx2, $($arg: $ty),*) {
                    $body(isa, $($arg),*)
                }
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                fn avx512(isa: Avx512, $($arg: $ty),*) {
                    $body(isa.avx2(), $($arg),*)
                }
                match $crate::kernel::isa::level() {
                    // SAFETY: `token` exists, so AVX-512F/VL, AVX2 and FMA were detected at run
                    // time (`Avx512::detect`).
                    Level::Avx512(token) => return unsafe { avx512(token, $($arg),*) },
                    // SAFETY: `token` exists, so AVX2 and FMA were detected (`Avx2::detect`).
                    Level::Avx2(token) => return unsafe { avx2(token, $($arg),*) },
                    Level::Portable => {}
                }
            }
            $body($crate::kernel::isa::Portable, $($arg),*)
        }
    };
}
pub(crate) use dispatch;

#[cfg(test)]
mod tests {
    use super::*;

    /// Every instruction set gathers the same bits: each set lane its own element (any order,
    /// repeats, negative zero and NaN included), +0 in the others, for every mask.
    #[test]
    fn gathers_take_each_lane_from_its_index_and_zero_elsewhere() {
        let data: Vec<f32> = (0..64)
            .map(|i| match i {
                5 => -0.0,
                9 => f32::NAN,
                _ => i as f32 * 1.5 - 20.0,
            })
            .collect();
        let idx = [9, 0, 63, 5, 5, 17, 32, 1];
        for mask in 0..=255u8 {
            // SAFETY: every index is inside `data`.
            let portable = unsafe { Portable.gather8(data.as_ptr(), &idx, mask) };
            for l in 0..LANES {
                let want = if mask & (1 << l) != 0 {
                    data[idx[l] as usize]
                } else {
                    0.0
                };
                assert_eq!(
                    portable.0[l].to_bits(),
                    want.to_bits(),
                    "mask {mask:#010b} lane {l}"
                );
            }
            #[cfg(target_arch = "x86_64")]
            if let Some(avx2) = Avx2::detect() {
                // SAFETY: as above.
                let v = unsafe { avx2_gather(avx2, &data, &idx, mask) };
                assert_eq!(
                    v.0.map(f32::to_bits),
                    portable.0.map(f32::to_bits),
                    "{mask:#010b}"
                );
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_gather(isa: Avx2, data: &[f32], idx: &[i32; LANES], mask: u8) -> F8 {
        // SAFETY: the caller's indices are inside `data`.
        unsafe { isa.gather8(data.as_ptr(), idx, mask) }
    }
}
