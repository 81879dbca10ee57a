//! Branch-free f64 functions for the side-by-side kernels ([`super::soa`]) and the bank's weights
//! ([`exp_weight`]): each is a straight line of arithmetic, selects and bit operations (no
//! calls, no table look-ups), so the compiler can run them on several hypotheses per
//! instruction. Each kernel function also says whether its argument was in the range it handles
//! exactly; the kernels send a lane that was not to the reference filter.
//!
//! Only IEEE basic operations (no fused multiply-add), so a result is the same bits whatever
//! vector width runs it.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, FRAC_PI_8, PI};

// The model's own polynomials (sin/cos for |a| ≤ 0.8, atan), so the same bits.
use crate::model::{horner_n, sin_cos_poly_n, ATAN_POLY};

/// 1.5·2⁵²: adding and subtracting it rounds an |x| < 2⁵¹ to the nearest integer (ties to even)
/// under the default rounding mode.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

#[inline(always)]
fn round_even(x: f64) -> f64 {
    (x + ROUND_MAGIC) - ROUND_MAGIC
}

/// Largest |x| [`sin_cos`] reduces accurately (n·π/2 split in two parts, n < 2²⁰ exact).
pub const SIN_COS_MAX: f64 = 1e5;

/// (sin x, cos x) for |x| ≤ [`SIN_COS_MAX`], within a couple of ulp of the library's:
/// x = n·π/2 + r with |r| ≤ π/4 (Cody-Waite, π/2 in a 33-bit head and a tail), the model's
/// polynomials on r, then the quadrant n mod 4 by a select and sign flips.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let (s, c) = sin_cos_n([x]);
    (s[0], c[0])
}

/// [`sin_cos`] of N arguments in lockstep: each step for all of them before the next, so a
/// kernel has N independent chains side by side for the processor to overlap (the same
/// operations on each, so the same bits).
#[inline(always)]
pub fn sin_cos_n<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
    // fdlibm's π/2 head (33 bits, so n·head is exact) and tail.
    const PIO2_HI: f64 = 1.570_796_326_734_125_6;
    const PIO2_LO: f64 = 6.077_100_506_506_192e-11;
    // n = round_even(x·2/π), its two steps apart: the first, 1.5·2⁵² + n, holds n in its
    // mantissa's low bits (one unit per ulp there), so the quadrant below is read from them.
    let shifted = x.map(|x| x * (2.0 / PI) + ROUND_MAGIC);
    let mut r = [0.0; N];
    for i in 0..N {
        let n = shifted[i] - ROUND_MAGIC;
        r[i] = (x[i] - n * PIO2_HI) - n * PIO2_LO;
    }
    let (s, c) = sin_cos_poly_n(r);
    let (mut sin, mut cos) = ([0.0; N], [0.0; N]);
    for i in 0..N {
        // q = n mod 4, two's complement bits (2⁵¹, the mantissa's offset, is a multiple of 4).
        let q = shifted[i].to_bits();
        let (s1, c1) = if q & 1 == 1 {
            (c[i], s[i])
        } else {
            (s[i], c[i])
        };
        // sin is negated in quadrants 2 and 3, cos in 1 and 2: flipping the sign bit is
        // negation, bit for bit.
        let sin_sign = (q >> 1 & 1) << 63;
        let cos_sign = ((q ^ q >> 1) & 1) << 63;
        sin[i] = f64::from_bits(s1.to_bits() ^ sin_sign);
        cos[i] = f64::from_bits(c1.to_bits() ^ cos_sign);
    }
    (sin, cos)
}

/// fdlibm's ln 2 head (32 bits, so k·head is exact for |k| < 2²⁰) and tail.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;

/// Smallest and largest argument [`ln`] takes (normal, well away from overflow).
pub const LN_MIN: f64 = 1e-300;
pub const LN_MAX: f64 = 1e300;

/// Whether [`ln`] takes x (both comparisons evaluated: no branch in a vector loop).
///
/// For x = a² + b² (each operation rounded) it implies that [`atan2`] takes (b, a) (finite,
/// not both zero), so the kernels check only this: a² ≤ x ≤ [`LN_MAX`] (rounding is
/// monotone, b² ≥ 0), so a is finite, and b likewise; x ≥ [`LN_MIN`] > 0, so they are not
/// both zero; and a NaN fails both.
#[inline(always)]
#[allow(clippy::manual_range_contains)]
pub fn ln_ok(x: f64) -> bool {
    (x >= LN_MIN) & (x <= LN_MAX)
}

/// ln x for x in [[`LN_MIN`], [`LN_MAX`]], within a couple of ulp: x = 2ᵉ·m with m in
/// [√½, √2), ln m = 2 atanh(s), s = (m − 1)/(m + 1), |s| ≤ 0.172, by a polynomial of degree 15
/// in s ([`LN_POLY`]).
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    ln_n([x])[0]
}

/// [`ln`] of N arguments in lockstep (see [`sin_cos_n`]).
#[inline(always)]
pub fn ln_n<const N: usize>(x: [f64; N]) -> [f64; N] {
    let (e, s) = ln_reduce_n(x);
    let s2 = s.map(|s| s * s);
    ln_finish_n(e, s, s2, horner_n(&LN_POLY, s2))
}

/// (atanh s / s − 1) / s² = 1/3 + s²/5 + s⁴/7 + ... as a polynomial in w = s² of degree 6:
/// its coefficients, highest power first. Not the series cut short but its Chebyshev
/// economization on [0, W], W = (3 − 2√2)² the largest s² (`scripts/economize.py ln 7`, in
/// exact fractions from the series' first 16 terms): within 1.6·10⁻¹⁶ of the series all over
/// [0, W], so below 4.6·10⁻¹⁸ (0.04 ulp) relative to the result, where the series cut after
/// nine terms (s¹⁶/19) leaves up to 2.3·10⁻¹⁷ (sixteenth round). Over 3.7 million arguments
/// from 10⁻³⁰⁰ to 10³⁰⁰ the worst error against the library's stayed 1.55 ulp and the share
/// equal to it 99.86 %, as with nine and eleven Taylor terms (eight gave a worst of 4.4 ulp).
const LN_POLY: [f64; 7] = [
    0.07308546618779027,
    0.07665832399653137,
    0.09091445502524885,
    0.11111105553063545,
    0.14285714313086528,
    0.19999999999949503,
    0.3333333333333335,
];

/// 2⁵²: at this magnitude an f64's mantissa bits are an integer.
const TWO_52: f64 = 4_503_599_627_370_496.0;

/// [`ln`]'s reduction: x = 2ᵉ·m, m in [√½, √2); (e, s = (m − 1)/(m + 1)).
#[inline(always)]
fn ln_reduce_n<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
    let (mut e, mut s) = ([0.0; N], [0.0; N]);
    for i in 0..N {
        let bits = x[i].to_bits();
        // Biased exponent as an f64 without an integer conversion: 2⁵² + e in the mantissa.
        let e_biased = f64::from_bits((bits >> 52) | 0x4330_0000_0000_0000);
        let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
        let big = m > std::f64::consts::SQRT_2;
        let m = if big { 0.5 * m } else { m };
        // 2⁵² + biased e, less 2⁵² and the bias (one less for m halved) in one subtraction:
        // integers below 2⁵³, so exact, as the three steps it replaces were.
        e[i] = e_biased
            - if big {
                TWO_52 + 1022.0
            } else {
                TWO_52 + 1023.0
            };
        s[i] = (m - 1.0) / (m + 1.0);
    }
    (e, s)
}

/// ln x = e·ln 2 + 2s(1 + s²p), p the polynomial [`LN_POLY`] at s².
#[inline(always)]
fn ln_finish_n<const N: usize>(e: [f64; N], s: [f64; N], s2: [f64; N], p: [f64; N]) -> [f64; N] {
    let mut out = [0.0; N];
    for i in 0..N {
        // 2s(1 + s²p) = 2s + 2s·s²·p: the small part added last.
        let two_s = 2.0 * s[i];
        out[i] = e[i] * LN2_HI + (two_s + (two_s * s2[i] * p[i] + e[i] * LN2_LO));
    }
    out
}

/// Whether [`atan2`] takes (y, x): finite and not both zero. The kernels do not call it:
/// [`ln_ok`] of x² + y², which they check anyway, implies it (the tests check that).
#[cfg(test)]
fn atan2_ok(y: f64, x: f64) -> bool {
    let finite = (y.abs() <= f64::MAX) & (x.abs() <= f64::MAX);
    finite & !((x == 0.0) & (y == 0.0))
}

/// atan2(y, x) for finite (y, x), not both zero: the model's own atan2 (the same reduction and
/// polynomial, so the same bits) with its branches as selects.
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    atan2_n([y], [x])[0]
}

/// [`atan2`] of N argument pairs in lockstep (see [`sin_cos_n`]).
#[inline(always)]
pub fn atan2_n<const N: usize>(y: [f64; N], x: [f64; N]) -> [f64; N] {
    let r = atan2_reduce_n(y, x);
    let p = horner_n(&ATAN_POLY, r.u.map(|u| u * u));
    atan2_finish_n(y, x, r, p)
}

/// [`atan2`]'s reduction to atan(num/den) with num ≤ den, then to base + atan(u),
/// |u| ≤ tan(π/16).
struct Atan2Reduced<const N: usize> {
    base: [f64; N],
    u: [f64; N],
    swap: [bool; N],
}

#[inline(always)]
fn atan2_reduce_n<const N: usize>(y: [f64; N], x: [f64; N]) -> Atan2Reduced<N> {
    const TAN_PI_16: f64 = 0.198_912_367_379_658;
    const TAN_3PI_16: f64 = 0.668_178_637_919_298_9;
    const TAN_PI_8: f64 = 0.414_213_562_373_095_03;
    let mut r = Atan2Reduced {
        base: [0.0; N],
        u: [0.0; N],
        swap: [false; N],
    };
    for i in 0..N {
        let (ax, ay) = (x[i].abs(), y[i].abs());
        let swap = ay > ax;
        let num = if swap { ax } else { ay };
        let den = if swap { ay } else { ax };
        let r1 = num <= TAN_PI_16 * den;
        let r2 = num <= TAN_3PI_16 * den;
        r.base[i] = if r1 {
            0.0
        } else if r2 {
            FRAC_PI_8
        } else {
            FRAC_PI_4
        };
        let unum = if r1 {
            num
        } else if r2 {
            num - TAN_PI_8 * den
        } else {
            num - den
        };
        let uden = if r1 {
            den
        } else if r2 {
            den + TAN_PI_8 * num
        } else {
            den + num
        };
        r.u[i] = unum / uden;
        r.swap[i] = swap;
    }
    r
}

/// atan2 from its reduction and the polynomial [`ATAN_POLY`] at u²: base + atan(u) = base − u·p,
/// then the octant back by selects.
#[inline(always)]
fn atan2_finish_n<const N: usize>(
    y: [f64; N],
    x: [f64; N],
    r: Atan2Reduced<N>,
    p: [f64; N],
) -> [f64; N] {
    let mut out = [0.0; N];
    for i in 0..N {
        let a = r.base[i] - r.u[i] * p[i];
        let a = if r.swap[i] { FRAC_PI_2 - a } else { a };
        let a = if x[i] < 0.0 { PI - a } else { a };
        out[i] = if y[i] < 0.0 { -a } else { a };
    }
    out
}

/// A phase difference wrapped into (−π/2, π/2], as `model::wrap_phase_residual` (the same bits
/// but for an exact tie x/π = k + ½, k ≠ 0, −1, where this rounds to even).
#[inline(always)]
pub fn wrap_phase_residual(x: f64) -> f64 {
    let half = 0.5 * PI;
    // An x already in (−π/2, π/2] comes back as it is, with no select for it: (π/2)·(1/π) is
    // exactly ½ in f64 and rounding is monotone, so x·(1/π) lies in [−½, ½], which rounds
    // (ties to even) to 0; then r = x − π·0 = x, bit for bit (−0 too), and neither correction
    // applies.
    let mut r = x - PI * round_even(x * (1.0 / PI));
    r = if r <= -half { r + PI } else { r };
    if r > half {
        r - PI
    } else {
        r
    }
}

/// Largest |x| [`wrap_phase_residual`] takes (the rounding trick needs |x/π| < 2⁵¹).
pub const WRAP_MAX: f64 = 1e12;

/// Below this [`exp_weight`] gives 0: e^x turns subnormal at −708.4 (and is 0 below −745),
/// far under anything a weight relative to the leader's can tell.
pub const EXP_MIN: f64 = -708.0;

/// e^x for x ≤ 0, within an ulp or so; 0 below [`EXP_MIN`]; NaN stays NaN. For the bank's
/// weights relative to the leader's (so e^0 = 1 exactly): x = k·ln 2 + r with |r| ≤ ln2/2
/// (Cody-Waite, ln 2 in a 32-bit head and a tail), e^r = 1 + r + r²·q(r) by its Taylor series
/// to r¹³ (remainder below 0.35¹⁴/14! < 1e-17), times 2ᵏ made from k's bits. A straight line
/// of arithmetic and bit operations, so that a loop over many weights vectorises, where the
/// library's `exp` is a call per weight; q by Estrin's scheme (pairs of terms, then pairs of
/// pairs), whose chain of dependent operations is a third of Horner's, so that a loop's
/// iterations are not held up one behind the other (benches/PERFORMANCE.md, fourteenth round).
#[inline(always)]
pub fn exp_weight(x: f64) -> f64 {
    let kd = round_even(x * std::f64::consts::LOG2_E);
    let r = (x - kd * LN2_HI) - kd * LN2_LO;
    let c = EXP_POLY;
    let r2 = r * r;
    let r4 = r2 * r2;
    let (p01, p23, p45) = (c[0] + c[1] * r, c[2] + c[3] * r, c[4] + c[5] * r);
    let (p67, p89, p1011) = (c[6] + c[7] * r, c[8] + c[9] * r, c[10] + c[11] * r);
    let (p0_3, p4_7, p8_11) = (p01 + p23 * r2, p45 + p67 * r2, p89 + p1011 * r2);
    let q = p0_3 + r4 * (p4_7 + r4 * p8_11);
    let er = 1.0 + (r + r2 * q);
    // 2ᵏ: k + 1023 in the exponent field. kd + 1.5·2⁵² holds k in its low mantissa bits (two's
    // complement), and the shift drops the rest; k ≥ −1022 over [EXP_MIN, 0], so 2ᵏ is normal
    // and the product exact.
    let scale = f64::from_bits((kd + ROUND_MAGIC).to_bits().wrapping_add(1023) << 52);
    if x < EXP_MIN {
        0.0
    } else {
        er * scale
    }
}

/// (e^r − 1 − r)/r² = 1/2! + r/3! + ... + r¹¹/13!, lowest power first.
const EXP_POLY: [f64; 12] = [
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> f64 {
        ((a - b) / b.abs().max(f64::MIN_POSITIVE)).abs() / f64::EPSILON
    }

    #[test]
    fn exp_weight_is_within_an_ulp_of_the_library() {
        let mut worst: f64 = 0.0;
        for k in 0..=2_000_000 {
            let x = -(k as f64) * 3.54e-4;
            let (a, b) = (exp_weight(x), x.exp());
            if x >= EXP_MIN {
                worst = worst.max(ulps(a, b));
            } else {
                assert_eq!(a, 0.0, "{x}");
            }
        }
        assert!(worst <= 1.0, "worst {worst} ulp");
        assert_eq!(exp_weight(0.0), 1.0);
        assert_eq!(exp_weight(-0.0), 1.0);
        assert!(ulps(exp_weight(EXP_MIN), EXP_MIN.exp()) <= 1.0);
        assert_eq!(exp_weight(-1e3), 0.0);
        assert_eq!(exp_weight(f64::NEG_INFINITY), 0.0);
        assert!(exp_weight(f64::NAN).is_nan());
        // Near 0 and at the reduction's edges (|r| ≈ ln2/2).
        for k in -200..=0 {
            for x in [k as f64 * 1e-9, (k as f64 + 0.5) * std::f64::consts::LN_2] {
                assert!(ulps(exp_weight(x), x.exp()) <= 1.0, "{x}");
            }
        }
    }

    #[test]
    fn ln_is_within_two_ulp_of_the_library() {
        // 3.7 million arguments (the figures in LN_POLY's doc: `cargo test --lib
        // ln_is_within -- --nocapture` prints them).
        let (mut worst, mut equal, mut n): (f64, u64, u64) = (0.0, 0, 0);
        let mut x = 1e-300;
        while x < 1e300 {
            for k in 0..2000 {
                let y = x * (1.0 + k as f64 * 0.000_371);
                let (a, b) = (ln(y), y.ln());
                // Near 1 the result is small: compare absolutely there.
                let err = if b.abs() < 1e-3 {
                    (a - b).abs() / f64::EPSILON / 1e-3
                } else {
                    ulps(a, b)
                };
                worst = worst.max(err);
                equal += u64::from(a == b);
                n += 1;
            }
            x *= 2.1;
        }
        let share = equal as f64 / n as f64;
        eprintln!(
            "ln: {n} arguments, worst {worst:.3} ulp, {:.2} % equal to the library's",
            100.0 * share
        );
        assert!(share >= 0.995, "{share}");
        for k in 0..20_000 {
            let y = 0.5 + k as f64 * 1e-4;
            let (a, b) = (ln(y), y.ln());
            assert!(
                (a - b).abs() <= 2.0 * f64::EPSILON * b.abs().max(1e-3),
                "{y}: {a} {b}"
            );
        }
        assert!(worst <= 2.0, "worst {worst} ulp");
    }

    #[test]
    fn sin_cos_is_within_a_few_ulp_of_the_library_over_the_range_used() {
        // 2 million arguments up to 100 (the figures in the model's `sin_cos_poly_n`: `cargo
        // test --lib sin_cos_is_within -- --nocapture` prints them).
        let (mut worst, mut equal, n): (f64, u64, u64) = (0.0, 0, 2_000_000);
        for k in 0..n {
            let x = 100.0 * (k as f64 + 0.5) / n as f64;
            let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
            worst = worst.max(ulps(s, s0)).max(ulps(c, c0));
            equal += u64::from(s == s0) + u64::from(c == c0);
        }
        let share = equal as f64 / (2 * n) as f64;
        eprintln!(
            "sin_cos: {n} arguments, worst {worst:.3} ulp, {:.2} % equal to the library's",
            100.0 * share
        );
        assert!(worst <= 2.0 && share >= 0.8, "{worst} {share}");
        for k in -200_000..200_000 {
            let x = k as f64 * 0.000_713_1;
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!((s - s0).abs() <= 4.0 * f64::EPSILON, "sin {x}: {s} {s0}");
            assert!((c - c0).abs() <= 4.0 * f64::EPSILON, "cos {x}: {c} {c0}");
        }
        // Signs by quadrant at exact multiples of π/2 neighbours.
        for q in 0..8 {
            let x = q as f64 * FRAC_PI_2 + 0.3;
            let (s, c) = sin_cos(x);
            assert!(
                (s - x.sin()).abs() < 1e-15 && (c - x.cos()).abs() < 1e-15,
                "{q}"
            );
        }
    }

    #[test]
    fn atan2_and_wrap_match_the_models_bits() {
        use crate::model::{atan2 as reference_atan2, wrap_phase_residual as reference_wrap};
        for i in -60..=60 {
            for j in -60..=60 {
                let (y, x) = (i as f64 * 0.173, j as f64 * 0.219);
                if atan2_ok(y, x) {
                    let a = atan2(y, x);
                    assert_eq!(a.to_bits(), reference_atan2(y, x).to_bits(), "{y} {x}");
                    assert!((a - y.atan2(x)).abs() <= 4.0 * f64::EPSILON, "{y} {x}");
                }
            }
        }
        // 2 million directions all round (the figures in ATAN_POLY's doc: `cargo test --lib
        // atan2_and_wrap -- --nocapture` prints them).
        let (mut worst, mut equal, n): (f64, u64, u64) = (0.0, 0, 2_000_000);
        for k in 0..n {
            let theta = -PI + 2.0 * PI * (k as f64 + 0.5) / n as f64;
            let (y, x) = (3.7 * theta.sin(), 3.7 * theta.cos());
            let (a, b) = (atan2(y, x), y.atan2(x));
            worst = worst.max(ulps(a, b));
            equal += u64::from(a == b);
        }
        let share = equal as f64 / n as f64;
        eprintln!(
            "atan2: {n} directions, worst {worst:.3} ulp, {:.2} % equal to the library's",
            100.0 * share
        );
        assert!(worst <= 2.0 && share >= 0.88, "{worst} {share}");
        // At and beside the reductions' edges, num/den = tan(π/16), tan(3π/16) and 1, in
        // every octant.
        for ratio in [0.198_912_367_379_658, 0.668_178_637_919_298_9, 1.0] {
            for k in -20..=20 {
                let t = ratio * (1.0 + k as f64 * f64::EPSILON);
                for (y, x) in [
                    (t, 1.0),
                    (1.0, t),
                    (-t, 1.0),
                    (t, -1.0),
                    (-1.0, -t),
                    (3.7 * t, 3.7),
                ] {
                    assert_eq!(
                        atan2(y, x).to_bits(),
                        reference_atan2(y, x).to_bits(),
                        "{y} {x}"
                    );
                }
            }
        }
        assert!(!atan2_ok(0.0, 0.0) && !atan2_ok(f64::NAN, 1.0) && !atan2_ok(1.0, f64::INFINITY));
        for k in -100_000..100_000 {
            let x = k as f64 * 1.37e-4 * 7.0;
            assert_eq!(wrap_phase_residual(x), reference_wrap(x), "{x}");
        }
    }

    /// The kernels check `ln_ok(x² + y²)` alone: it must imply `atan2_ok(y, x)`. Every edge
    /// that could break it (zeros, subnormals, the squares' overflow, infinities, NaN), each
    /// against every other.
    #[test]
    fn ln_ok_of_the_squares_implies_atan2_ok() {
        let edges = [
            0.0,
            f64::MIN_POSITIVE * f64::EPSILON,
            f64::MIN_POSITIVE,
            1e-150,
            LN_MIN.sqrt(),
            1.0,
            LN_MAX.sqrt(),
            1e155,
            f64::MAX,
            f64::INFINITY,
            f64::NAN,
        ];
        let mut admitted = 0;
        for a in edges.iter().flat_map(|&a| [a, -a]) {
            for b in edges.iter().flat_map(|&b| [b, -b]) {
                if ln_ok(a * a + b * b) {
                    admitted += 1;
                    assert!(atan2_ok(b, a), "({b}, {a})");
                }
            }
        }
        // Not vacuous: some pairs pass, and some fail only because ln_ok fails.
        assert!(admitted > 0 && admitted < 22 * 22, "{admitted}");
    }

    proptest::proptest! {
        #[test]
        fn ln_ok_of_the_squares_implies_atan2_ok_anywhere(
            a in proptest::num::f64::ANY,
            b in proptest::num::f64::ANY,
        ) {
            if ln_ok(a * a + b * b) {
                proptest::prop_assert!(atan2_ok(b, a));
            }
        }
    }

    /// [`sin_cos`] reads the quadrant from the bits of 1.5·2⁵² + n. The same (sin, cos) bits as
    /// the arithmetic it replaced, n − 4⌊n/4⌋ and negations, over the whole range, both signs.
    #[test]
    fn sin_cos_quadrant_from_bits_equals_the_arithmetic_one() {
        fn by_arithmetic(x: f64) -> (f64, f64) {
            const PIO2_HI: f64 = 1.570_796_326_734_125_6;
            const PIO2_LO: f64 = 6.077_100_506_506_192e-11;
            let n = round_even(x * (2.0 / PI));
            let r = (x - n * PIO2_HI) - n * PIO2_LO;
            let (s, c) = sin_cos_poly_n([r]);
            let (s, c) = (s[0], c[0]);
            let q = n - 4.0 * round_even(n * 0.25 - 0.375);
            let odd = (q == 1.0) | (q == 3.0);
            let (s1, c1) = if odd { (c, s) } else { (s, c) };
            let sin = if q >= 2.0 { -s1 } else { s1 };
            let cos = if (q == 1.0) | (q == 2.0) { -c1 } else { c1 };
            (sin, cos)
        }
        let mut x = 1e-3;
        let mut quadrants = [0; 4];
        while x <= SIN_COS_MAX {
            for k in 0..40 {
                for y in [
                    x * (1.0 + k as f64 * 0.0517),
                    -x * (1.0 + k as f64 * 0.0517),
                ] {
                    let (a, b) = (sin_cos(y), by_arithmetic(y));
                    assert_eq!(
                        (a.0.to_bits(), a.1.to_bits()),
                        (b.0.to_bits(), b.1.to_bits()),
                        "{y}"
                    );
                    quadrants[(round_even(y * (2.0 / PI)) as i64).rem_euclid(4) as usize] += 1;
                }
            }
            x *= 1.21;
        }
        // At the quadrants' edges, k·π/2 and halfway, where n changes.
        for k in -200_i32..=200 {
            for f in [0.0, 0.5] {
                let y = (k as f64 + f) * std::f64::consts::FRAC_PI_2;
                for y in [
                    y,
                    f64::from_bits(y.to_bits() + 1),
                    f64::from_bits(y.to_bits().max(1) - 1),
                ] {
                    let (a, b) = (sin_cos(y), by_arithmetic(y));
                    assert_eq!(
                        (a.0.to_bits(), a.1.to_bits()),
                        (b.0.to_bits(), b.1.to_bits()),
                        "{y}"
                    );
                }
            }
        }
        assert!(quadrants.iter().all(|&n| n > 100), "{quadrants:?}");
    }

    /// [`wrap_phase_residual`] has no select for an x already inside (−π/2, π/2]: such an x
    /// must come back bit for bit, the edges, ±0 and subnormals included; and every x the same
    /// bits as with that select.
    #[test]
    fn wrap_returns_an_inside_phase_as_it_is() {
        fn with_select(x: f64) -> f64 {
            let half = 0.5 * PI;
            let inside = (x > -half) & (x <= half);
            let mut r = x - PI * round_even(x * (1.0 / PI));
            r = if r <= -half { r + PI } else { r };
            r = if r > half { r - PI } else { r };
            if inside {
                x
            } else {
                r
            }
        }
        let half = 0.5 * PI;
        let below = |x: f64| f64::from_bits(x.to_bits() - 1);
        let mut inside = vec![0.0, -0.0, 5e-324, -5e-324, half, below(half), -below(half)];
        for k in 1..=2_000 {
            let x = half * k as f64 / 2_001.0;
            inside.extend([x, -x]);
        }
        for x in inside {
            assert!(x > -half && x <= half);
            assert_eq!(wrap_phase_residual(x).to_bits(), x.to_bits(), "{x}");
        }
        let mut x = 1e-3;
        while x <= WRAP_MAX {
            for k in 0..40 {
                for y in [
                    x * (1.0 + k as f64 * 0.0517),
                    -x * (1.0 + k as f64 * 0.0517),
                ] {
                    assert_eq!(
                        wrap_phase_residual(y).to_bits(),
                        with_select(y).to_bits(),
                        "{y}"
                    );
                }
            }
            x *= 1.13;
        }
        // The odd multiples of π/2 and their neighbours, where r lands on the corrections.
        for k in (-1_000_i32..=1_000).filter(|&k| k != 0) {
            let y = k as f64 * half;
            for y in [
                y,
                below(y.abs()).copysign(y),
                f64::from_bits(y.to_bits() + 1),
            ] {
                assert_eq!(
                    wrap_phase_residual(y).to_bits(),
                    with_select(y).to_bits(),
                    "{y}"
                );
            }
        }
    }

    /// [`ln`]'s reduction: the exponent exact at every binade, on both sides of √2.
    #[test]
    fn ln_reduction_gives_the_exact_exponent() {
        for k in -990_i32..=990 {
            for (m, e_of_m, s_of_m) in [
                (1.0, 0.0, 0.0),
                (1.25, 0.0, 0.25 / 2.25),
                (1.5, 1.0, -0.25 / 1.75),
            ] {
                let x = m * 2f64.powi(k);
                let (e, s) = ln_reduce_n([x]);
                assert_eq!(e[0], k as f64 + e_of_m, "{x}");
                assert_eq!(s[0], s_of_m, "{x}");
            }
        }
    }
}
