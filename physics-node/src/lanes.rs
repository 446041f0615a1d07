//! Eight f32 lanes: the kernel's vector, and the arithmetic every part of the engine shares.
//!
//! [`F8`] is a plain `[f32; 8]` with element-wise operations, each one correctly rounded IEEE
//! arithmetic (add, subtract, multiply, divide, square root, fused multiply-add) and nothing else:
//! no reciprocal estimates, no reassociation. The kernel is written once against it and compiled
//! three times (portable, AVX2 + FMA, AVX-512F/VL), where the compiler turns the element loops into
//! one 256-bit instruction each; whichever is chosen, every lane does the same operations in the
//! same order, so results are bit-identical. The portable build computes `mul_add` with the C
//! library's `fmaf`, which must be correctly rounded (glibc's and musl's are).
//!
//! No closures here or in the kernel's loops: a closure does not inherit the `#[target_feature]`
//! of the function it is written in, and where the compiler does not inline it, it runs without
//! the vector instructions (and calls the C library for every `mul_add`).
//!
//! This module sits below both [`crate::kernel`] and [`crate::world`] and imports neither.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Lanes per vector: one entity block, or one group of lattice nodes, along x.
pub(crate) const LANES: usize = 8;

/// Squared interaction lengths are clamped to at least this (m²): a zero-length interaction has
/// no axis, and its force comes out finite (and negligible).
pub const MIN_SQUARED_LENGTH: f32 = 1e-30;

/// Eight f32 lanes, operated on element by element (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub(crate) struct F8(pub [f32; LANES]);

impl F8 {
    #[inline(always)]
    pub(crate) fn splat(v: f32) -> Self {
        F8([v; LANES])
    }

    /// The 8 elements of `s` from `at`.
    #[inline(always)]
    pub(crate) fn load(s: &[f32], at: usize) -> Self {
        let mut r = [0.0; LANES];
        r.copy_from_slice(&s[at..at + LANES]);
        F8(r)
    }

    /// The rows `base`, `base + stride` and `base + 2·stride` of `s`, 8 lanes each, with one bounds
    /// check.
    #[inline(always)]
    pub(crate) fn load3(s: &[f32], base: usize, stride: usize) -> [F8; 3] {
        assert!(base <= s.len() && 2 * stride + LANES <= s.len() - base);
        // SAFETY: the three rows are inside `s` (checked above).
        unsafe { Self::read3(s.as_ptr().add(base), stride) }
    }

    /// The rows at `p`, `p + stride` and `p + 2·stride`, 8 lanes each, read unaligned.
    ///
    /// # Safety
    /// The three rows are readable, and nobody writes them meanwhile.
    #[inline(always)]
    pub(crate) unsafe fn read3(p: *const f32, stride: usize) -> [F8; 3] {
        // SAFETY: the caller's contract; `F8` is a `[f32; 8]`.
        unsafe {
            [
                p.cast::<F8>().read_unaligned(),
                p.add(stride).cast::<F8>().read_unaligned(),
                p.add(2 * stride).cast::<F8>().read_unaligned(),
            ]
        }
    }

    /// The 8 bf16 values (the high halves of f32s) from `at`, widened exactly.
    #[inline(always)]
    pub(crate) fn load_bf16(s: &[u16], at: usize) -> Self {
        let mut b = [0u16; LANES];
        b.copy_from_slice(&s[at..at + LANES]);
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = f32::from_bits(u32::from(b[i]) << 16);
        }
        F8(r)
    }

    /// Writes the lanes to the 8 elements of `s` from `at`.
    #[inline(always)]
    pub(crate) fn store(self, s: &mut [f32], at: usize) {
        s[at..at + LANES].copy_from_slice(&self.0);
    }

    /// Adds the lanes into the 8 elements of `s` from `at`.
    #[inline(always)]
    pub(crate) fn add_to(self, s: &mut [f32], at: usize) {
        let d = &mut s[at..at + LANES];
        for i in 0..LANES {
            d[i] += self.0[i];
        }
    }

    /// The lanes moved up by one (lane `l` to `l + 1`, +0 into lane 0), and the last lane.
    #[inline(always)]
    pub(crate) fn shift_up(self) -> (Self, f32) {
        let a = self.0;
        (F8([0.0, a[0], a[1], a[2], a[3], a[4], a[5], a[6]]), a[7])
    }

    /// `self·b + c`, one rounding.
    #[inline(always)]
    pub(crate) fn mul_add(self, b: Self, c: Self) -> Self {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = self.0[i].mul_add(b.0[i], c.0[i]);
        }
        F8(r)
    }

    /// `self·b − c`, one rounding.
    #[inline(always)]
    pub(crate) fn mul_sub(self, b: Self, c: Self) -> Self {
        self.mul_add(b, -c)
    }

    #[inline(always)]
    pub(crate) fn sqrt(self) -> Self {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = self.0[i].sqrt();
        }
        F8(r)
    }

    /// `self` where it is greater than `c`, else `c` (NaN gives `c`).
    #[inline(always)]
    pub(crate) fn max_c(self, c: f32) -> Self {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = if self.0[i] > c { self.0[i] } else { c };
        }
        F8(r)
    }

    /// The smaller of each lane of `self` and `o` (`o`'s where they are equal or either is NaN).
    #[inline(always)]
    pub(crate) fn min(self, o: Self) -> Self {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = if self.0[i] < o.0[i] {
                self.0[i]
            } else {
                o.0[i]
            };
        }
        F8(r)
    }

    /// Bit `i` set where lane `i` of `self` is greater than that of `o` (false for NaN).
    #[inline(always)]
    pub(crate) fn gt_mask(self, o: Self) -> u8 {
        let mut m = 0u8;
        for i in 0..LANES {
            m |= u8::from(self.0[i] > o.0[i]) << i;
        }
        m
    }

    /// Whether some lane of `self` is greater than that of `o`.
    #[inline(always)]
    pub(crate) fn any_gt(self, o: Self) -> bool {
        let mut any = false;
        for i in 0..LANES {
            any |= self.0[i] > o.0[i];
        }
        any
    }

    /// `a` in the lanes whose bit is set in `mask`, else `b`.
    #[inline(always)]
    pub(crate) fn select_bits(mask: u8, a: Self, b: Self) -> Self {
        // Written as a bit blend with the mask spread by a shift per lane, which the compiler
        // turns into a few vector instructions (a broadcast, a variable shift, a blend); a
        // per-lane `if` on the mask's bits compiled into some thirty mask-register operations.
        let m = u32::from(mask);
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            let all = 0u32.wrapping_sub((m >> i) & 1);
            r[i] = f32::from_bits((a.0[i].to_bits() & all) | (b.0[i].to_bits() & !all));
        }
        F8(r)
    }

    /// `a` where `cond` is positive (greater than 0), else `b`.
    #[inline(always)]
    pub(crate) fn select_pos(cond: Self, a: Self, b: Self) -> Self {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = if cond.0[i] > 0.0 { a.0[i] } else { b.0[i] };
        }
        F8(r)
    }
}

macro_rules! binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F8 {
            type Output = F8;
            #[inline(always)]
            fn $f(self, o: F8) -> F8 {
                // A plain loop, not a closure: closures do not inherit the caller's target
                // features, and an un-inlined one would be compiled without them.
                let mut r = [0.0; LANES];
                for i in 0..LANES {
                    r[i] = self.0[i] $op o.0[i];
                }
                F8(r)
            }
        }
    };
}
binop!(Add, add, +);
binop!(Sub, sub, -);
binop!(Mul, mul, *);
binop!(Div, div, /);

impl Neg for F8 {
    type Output = F8;
    #[inline(always)]
    fn neg(self) -> F8 {
        let mut r = self.0;
        for v in &mut r {
            *v = -*v;
        }
        F8(r)
    }
}

/// The largest bf16 (the high half of an f32) not above `v`, as bits: a lower bound that keeps
/// 8 bits of mantissa (within 0.4 % below `v`); exact for ±∞ and zero. `v` is not NaN.
pub(crate) fn bf16_at_most(v: f32) -> u16 {
    let bits = v.to_bits();
    let high = (bits >> 16) as u16;
    // Dropping the low half rounds towards zero: down for a positive value, up for a negative one,
    // which then steps one further from zero.
    if v < 0.0 && bits & 0xFFFF != 0 {
        high + 1
    } else {
        high
    }
}

/// The spring-damper force on mass `a` of an interaction between `a` and `b` (the force on `b` is
/// its opposite), directed along the axis, in exactly the kernel's f32 operations.
///
/// `d = x_a − x_b`, `dd = v_a − v_b` with `v = x[n] − x[n−1]` (relative velocity · Δt), `k`
/// stiffness N/m, `z_dt = z/Δt` with `z` in N·s/m, `l0` rest length.
/// `F_a = −(k(|d| − l0) + z·(v_rel·u))·u`, `u = d/|d|`, computed as `F_a = m·d` with
/// `m = (k(l0 − |d|) − z_dt·(dd·d)/|d|)/|d|`, `1/|d| = 1/√q` (a correctly rounded square root,
/// then a division), and the dot products and the bracket as fused multiply-adds.
#[inline(always)]
pub fn interaction_force(d: [f32; 3], dd: [f32; 3], k: f32, z_dt: f32, l0: f32) -> [f32; 3] {
    let one = |v: f32| F8::splat(v);
    let f = pair_force(
        [one(d[0]), one(d[1]), one(d[2])],
        [one(dd[0]), one(dd[1]), one(dd[2])],
        one(k),
        one(z_dt),
        one(l0),
    );
    [f[0].0[0], f[1].0[0], f[2].0[0]]
}

/// [`interaction_force`] on 8 lanes: the kernel's one definition of it.
#[inline(always)]
pub(crate) fn pair_force(d: [F8; 3], dd: [F8; 3], k: F8, z_dt: F8, l0: F8) -> [F8; 3] {
    let l2 = d[2].mul_add(d[2], d[1].mul_add(d[1], d[0] * d[0]));
    let q = l2.max_c(MIN_SQUARED_LENGTH);
    let inv = F8::splat(1.0) / q.sqrt();
    let l = q * inv;
    let dot = dd[2].mul_add(d[2], dd[1].mul_add(d[1], dd[0] * d[0]));
    let c = k.mul_sub(l0 - l, z_dt * inv * dot);
    let m = c * inv;
    [d[0] * m, d[1] * m, d[2] * m]
}

/// One central-difference step in velocity form, as the kernel does it: `v[n+1] = v[n] + a·Δt²`
/// (one fused multiply-add), `u[n+1] = u[n] + v[n+1]`, with `v = x[n] − x[n−1]`. Mathematically
/// `x[n+1] = 2x[n] − x[n−1] + a·Δt²`.
#[inline(always)]
pub fn verlet(u: f32, v: f32, a: f32, dt2: f32) -> (f32, f32) {
    let v1 = a.mul_add(dt2, v);
    (u + v1, v1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bf16 lower bound is at most its value (within 2^-7 of it relative, for a normal one),
    /// and widens exactly.
    #[test]
    fn bf16_bounds_from_below() {
        let mut values = vec![
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e-30,
            -1e-30,
        ];
        let mut x = 0x1234_5678u32;
        for _ in 0..10_000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            let v = f32::from_bits(x);
            if !v.is_nan() {
                values.push(v);
            }
        }
        for v in values {
            let b = bf16_at_most(v);
            let w = F8::load_bf16(&[b; LANES], 0).0[0];
            assert!(w <= v, "{v:e} -> {w:e}");
            if v.is_normal() && w.is_finite() {
                assert!(((v - w) / v).abs() <= 1.0 / 128.0, "{v:e} -> {w:e}");
            }
            if v.is_infinite() || v == 0.0 {
                assert_eq!(w, v);
            }
        }
    }

    /// The bit blend picks, for every mask, lane by lane what a per-lane `if` would, bit for bit
    /// (the negative zero and a NaN included).
    #[test]
    fn select_bits_is_a_choice_per_lane() {
        let a = F8([1.0, -0.0, f32::NAN, -3.5, f32::INFINITY, 6.0, -7.25, 8.0]);
        let b = F8([
            -1.0,
            0.0,
            2.0,
            f32::NEG_INFINITY,
            5.0,
            -6.0,
            f32::MIN_POSITIVE,
            -0.0,
        ]);
        for mask in 0..=255u8 {
            let r = F8::select_bits(mask, a, b);
            for l in 0..LANES {
                let want = if mask & (1 << l) != 0 { a.0[l] } else { b.0[l] };
                assert_eq!(
                    r.0[l].to_bits(),
                    want.to_bits(),
                    "mask {mask:#010b} lane {l}"
                );
            }
        }
    }
}
