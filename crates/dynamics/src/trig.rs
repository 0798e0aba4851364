//! sin and cos for eq. (6)–(8), in plain IEEE-754 arithmetic: Cody–Waite reduction by π/2 in three
//! parts and fdlibm's minimax kernels (`e_rem_pio2.c`, `k_sin.c`, `k_cos.c`), within 1 ulp of the
//! correctly rounded result for |x| ≤ [`REDUCTION_LIMIT`].
//!
//! [`crate::model::deriv`] evaluates its three angles with [`sin_cos`], and the batched plant
//! ([`crate::batch`]) with the same code over SIMD lanes ([`sin_cos_lanes`]), so every row of a
//! batch step is bit for bit the scalar step while the batch stays vectorized. The functions are
//! pure arithmetic (Rust never contracts `a * b + c` into a fused multiply-add, and a SIMD lane
//! rounds exactly like the scalar instruction), so the plant's trajectories no longer depend on
//! the platform's libm: a log replays bit for bit on any x86-64 or AArch64 machine. Arguments
//! beyond [`REDUCTION_LIMIT`] (10⁶ rad, never a physical attitude) and non-finite ones use the
//! libm call.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops over the lanes of several arrays at once are what vectorizes"
)]
#![allow(
    clippy::inline_always,
    reason = "the lane kernel must inline into the batch's AVX2 entry point to be compiled for AVX2"
)]

/// |x| [rad] up to which the reduction by π/2 is done here (the quotient then has at most 20
/// bits, so n·(π/2)₁ is exact); larger or non-finite arguments go to libm.
pub const REDUCTION_LIMIT: f64 = 1.0e6;

/// Below this |x| (2⁻²⁷), sin x = x and cos x = 1 to within half an ulp (fdlibm's cut-off); the
/// argument is returned as is, which keeps the sign of a zero.
const TINY: f64 = 7.450_580_596_923_828e-9;

/// `(sin x, cos x)`, the same operations as one lane of [`sin_cos_lanes`].
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let (mut s, mut c) = ([0.0], [0.0]);
    sin_cos_lanes(&[x], &mut s, &mut c);
    (s[0], c[0])
}

// fdlibm's π/2 in three 33-bit parts (e_rem_pio2.c): n·P1 and n·P2 are exact for |n| < 2²⁰.
const PIO2_1: f64 = 1.570_796_326_734_125_6;
const PIO2_2: f64 = 6.077_100_506_303_966e-11;
const PIO2_2T: f64 = 2.022_266_248_795_950_6e-21;
// fdlibm's minimax coefficients on [−π/4, π/4] (k_sin.c, k_cos.c), written with the shortest
// decimals that round to fdlibm's bit patterns (checked by `fdlibm_constants_are_bit_exact`).
const S1: f64 = -0.166_666_666_666_666_32;
const S2: f64 = 0.008_333_333_333_322_49;
const S3: f64 = -0.000_198_412_698_298_579_5;
const S4: f64 = 2.755_731_370_707_006_8e-6;
const S5: f64 = -2.505_076_025_340_686_3e-8;
const S6: f64 = 1.589_690_995_211_55e-10;
const C1: f64 = 0.041_666_666_666_666_6;
const C2: f64 = -0.001_388_888_888_887_411;
const C3: f64 = 2.480_158_728_947_673e-5;
const C4: f64 = -2.755_731_435_139_066_3e-7;
const C5: f64 = 2.087_572_321_298_175e-9;
const C6: f64 = -1.135_964_755_778_819_5e-11;
/// 1.5·2⁵²: adding it rounds a float of magnitude < 2⁵¹ to an integer in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// sin and cos of every lane: y = x − n·π/2 with n = round(2x/π)
/// (Cody–Waite, head and tail), the fdlibm kernels on y (< 1 ulp), and the quadrant n mod 4 applied by swapping and
/// sign flips. Lanes with |x| > [`REDUCTION_LIMIT`] (or not finite) use libm.
#[inline(always)]
pub(crate) fn sin_cos_lanes<const L: usize>(x: &[f64; L], s: &mut [f64; L], c: &mut [f64; L]) {
    let mut far = false;
    for i in 0..L {
        let xi = x[i];
        let near = xi.abs() <= REDUCTION_LIMIT;
        far |= !near;
        let t = xi * std::f64::consts::FRAC_2_PI + ROUND_MAGIC;
        let q = t.to_bits();
        let n = t - ROUND_MAGIC;
        // y = hi + lo = x − n·π/2 to about 2⁻¹⁰⁶ relative (e_rem_pio2.c's medium case):
        // x − n·P1 is exact, and the rounding error of each later subtraction is kept in lo.
        let r0 = xi - n * PIO2_1;
        let w0 = n * PIO2_2;
        let y0 = r0 - w0;
        let lo0 = ((r0 - y0) - w0) - n * PIO2_2T;
        let hi = y0 + lo0;
        let lo = lo0 - (hi - y0);
        // k_sin.c and k_cos.c with the tail lo.
        let z = hi * hi;
        let w = z * z;
        let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
        let v = z * hi;
        let sin_y = hi - ((z * (0.5 * lo - v * r) - lo) - v * S1);
        let rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
        let hz = 0.5 * z;
        let one_minus = 1.0 - hz;
        let cos_y = one_minus + (((1.0 - one_minus) - hz) + (z * rc - hi * lo));
        // Quadrant q = n mod 4: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
        let odd = q & 1 == 1;
        let (a, b) = if odd { (cos_y, sin_y) } else { (sin_y, cos_y) };
        let sin_sign = (q & 2) << 62;
        let cos_sign = (q.wrapping_add(1) & 2) << 62;
        let tiny = xi.abs() < TINY;
        s[i] = if tiny {
            xi
        } else {
            f64::from_bits(a.to_bits() ^ sin_sign)
        };
        c[i] = if tiny {
            1.0
        } else {
            f64::from_bits(b.to_bits() ^ cos_sign)
        };
    }
    if far {
        for i in 0..L {
            let near = x[i].abs() <= REDUCTION_LIMIT;
            if !near {
                (s[i], c[i]) = x[i].sin_cos();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::Rng;

    fn ulps(a: f64, b: f64) -> u64 {
        if a.is_sign_negative() == b.is_sign_negative() {
            a.to_bits().abs_diff(b.to_bits())
        } else {
            a.to_bits().wrapping_add(b.to_bits()) & !(1 << 63)
        }
    }

    #[test]
    fn fdlibm_constants_are_bit_exact() {
        let bits = [
            (PIO2_1, 0x3FF9_21FB_5440_0000_u64),
            (PIO2_2, 0x3DD0_B461_1A60_0000),
            (PIO2_2T, 0x3BA3_198A_2E03_7073),
            (S1, 0xBFC5_5555_5555_5549),
            (S2, 0x3F81_1111_1110_F8A6),
            (S3, 0xBF2A_01A0_19C1_61D5),
            (S4, 0x3EC7_1DE3_57B1_FE7D),
            (S5, 0xBE5A_E5E6_8A2B_9CEB),
            (S6, 0x3DE5_D93A_5ACF_D57C),
            (C1, 0x3FA5_5555_5555_554C),
            (C2, 0xBF56_C16C_16C1_5177),
            (C3, 0x3EFA_01A0_19CB_1590),
            (C4, 0xBE92_7E4F_809C_52AD),
            (C5, 0x3E21_EE9E_BDB4_B1C4),
            (C6, 0xBDA8_FAE9_BE88_38D4),
        ];
        for (i, (v, b)) in bits.iter().enumerate() {
            assert_eq!(v.to_bits(), *b, "constant {i}");
        }
    }

    #[test]
    fn sin_cos_is_within_one_ulp_of_libm() {
        let mut rng = Rng::new(11);
        let mut worst = 0;
        let mut xs: Vec<f64> = Vec::new();
        for scale in [1e-3, 0.8, 3.0, 40.0, 1e4, 9e5] {
            xs.extend((0..20_000).map(|_| rng.uniform_range(-scale, scale)));
        }
        // Next to multiples of π/2, where the reduction cancels most digits.
        for k in -2000..2000 {
            let m = f64::from(k) * std::f64::consts::FRAC_PI_2;
            xs.extend([m, m.next_up(), m.next_down()]);
        }
        // Beyond the reduction limit libm is used: exact there.
        xs.extend([2e6, -3.5e7, 1e300, f64::MAX]);
        for chunk in xs.chunks(4) {
            let mut x = [0.0; 4];
            x[..chunk.len()].copy_from_slice(chunk);
            let (mut s, mut c) = ([0.0; 4], [0.0; 4]);
            sin_cos_lanes(&x, &mut s, &mut c);
            for i in 0..4 {
                let (ls, lc) = x[i].sin_cos();
                if x[i].abs() > REDUCTION_LIMIT {
                    assert_eq!(
                        (s[i].to_bits(), c[i].to_bits()),
                        (ls.to_bits(), lc.to_bits())
                    );
                }
                // Below 1e-300 ulps are meaningless (and sin(±0) may lose its sign).
                if ls.abs() > 1e-300 {
                    worst = worst.max(ulps(s[i], ls));
                    assert!(
                        ulps(s[i], ls) <= 1,
                        "sin({:e}) = {:e}, libm {:e}",
                        x[i],
                        s[i],
                        ls
                    );
                }
                if lc.abs() > 1e-300 {
                    worst = worst.max(ulps(c[i], lc));
                    assert!(
                        ulps(c[i], lc) <= 1,
                        "cos({:e}) = {:e}, libm {:e}",
                        x[i],
                        c[i],
                        lc
                    );
                }
            }
        }
        assert!(worst <= 1);
    }

    #[test]
    fn tiny_arguments_and_signed_zeros_are_kept() {
        for x in [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-9, -7e-9] {
            let (s, c) = sin_cos(x);
            assert_eq!(s.to_bits(), x.to_bits(), "sin({x:e})");
            assert_eq!(c, 1.0, "cos({x:e})");
        }
        // Just above the cut-off the kernel runs and still agrees with libm.
        let x = 2.0 * TINY;
        assert_eq!(sin_cos(x).0.to_bits(), x.sin().to_bits());
        assert_eq!(TINY, 2f64.powi(-27));
    }

    #[test]
    fn one_lane_is_the_scalar_function() {
        let mut rng = Rng::new(5);
        let x: [f64; 8] = std::array::from_fn(|_| rng.uniform_range(-50.0, 50.0));
        let (mut s, mut c) = ([0.0; 8], [0.0; 8]);
        sin_cos_lanes(&x, &mut s, &mut c);
        for i in 0..8 {
            let (si, ci) = sin_cos(x[i]);
            assert_eq!(
                (s[i].to_bits(), c[i].to_bits()),
                (si.to_bits(), ci.to_bits())
            );
        }
    }
}
