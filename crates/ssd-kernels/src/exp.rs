//! `e^x` in f32 from adds, multiplies and integer bit operations only, so that a loop over
//! elements that calls it vectorizes (a call to libm's `expf` keeps such a loop scalar: in
//! PickAndPlace's quick training the fused activations spent a third of their time in it).
//!
//! Cody and Waite's range reduction `x = n ln 2 + r`, `|r| <= ln 2 / 2`, with `ln 2` split in
//! two parts so that `r` is exact; `e^r` by Cephes' degree-7 polynomial for `expf`; `2^n` built
//! in the exponent bits. `n` is rounded to nearest by adding and subtracting `1.5 * 2^23`,
//! which leaves it in the sum's low mantissa bits too. The argument is clamped to
//! `[-87, 88]`, where `2^n` stays a normal number: below, the result is `e^-87` (~1.6e-38)
//! instead of a smaller one or 0. The relative error is below 2e-7 (a unit test).

/// `1.5 * 2^23`: added to `x log2 e`, it rounds to an integer kept in the low mantissa bits.
const ROUND: f32 = 12_582_912.0;
const LOG2_E: f32 = std::f32::consts::LOG2_E;
/// `ln 2 = LN2_HI + LN2_LO`, the first part 355 / 512 (9 bits), so that `n * LN2_HI` is exact.
const LN2_HI: f32 = 355.0 / 512.0;
const LN2_LO: f32 = -2.121_944_4e-4;
/// Cephes' `expf` polynomial: `e^r = 1 + r + r^2 (P0 + P1 r + ... + P5 r^5)`.
const P: [f32; 6] =
    [0.5, 1.666_666_5e-1, 4.166_579_6e-2, 8.333_452e-3, 1.399_82e-3, 1.987_569_1e-4];

/// `e^x` (see the module docs).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2_E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let poly = P[0] + r * (P[1] + r * (P[2] + r * (P[3] + r * (P[4] + r * P[5]))));
    let er = 1.0 + r + r * r * poly;
    // The rounded n sits in t's low mantissa bits (offset by ROUND's own pattern).
    let n_bits = t.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
    let scale = f32::from_bits(((n_bits + 127) << 23) as u32);
    er * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_agrees_with_the_exponential_to_two_parts_in_ten_million() {
        let mut worst = 0f64;
        for i in -86_999..=87_999 {
            let x = i as f32 * 1e-3;
            let exact = (x as f64).exp();
            let error = ((exp_f32(x) as f64 - exact) / exact).abs();
            worst = worst.max(error);
            assert!(error < 2e-7, "e^{x}: {} against {exact}", exp_f32(x));
        }
        assert!(worst > 0.0, "a comparison that compares nothing");
        assert_eq!(exp_f32(0.0), 1.0);
    }

    #[test]
    fn it_saturates_outside_the_normal_range_instead_of_wrapping() {
        let floor = exp_f32(-87.0);
        assert!(floor > 0.0 && floor < 2e-38);
        assert_eq!(exp_f32(-1e4), floor);
        assert_eq!(exp_f32(f32::NEG_INFINITY), floor);
        assert!(exp_f32(1e4).is_finite() && exp_f32(1e4) == exp_f32(88.0));
        assert!(exp_f32(88.0) > 1.6e38);
    }
}
