//! tanh at one point: the maths of the fused kernel ([`crate::fused_tanh`]). burn's form on flex
//! calls the C library's scalar `tanhf` per element (itself an `expm1f`), which keeps the loop
//! over elements scalar; in GoFAR's discriminator, 3 tanh layers of 256 units, those calls were
//! 39% of a training run's samples.
//!
//! The fused form is Cephes' `tanhf`, branch-free so that the loop vectorizes: for `|x| > 0.625`
//! `1 - 2 / (e^(2|x|) + 1)` with the sign of `x` (the exponential is [`exp_f32`], saturating at
//! 1 from `|x|` ~ 9 on), below it the odd polynomial `x + x^3 P(x^2)`. Its backward is
//! `1 - tanh(x)^2`. The same function within 2e-7 of libm's, rounded differently, so a run
//! trained with it leaves the bit-identical path of one trained with burn's.

use crate::exp::exp_f32;

/// tanh at one point, f32 (see the module docs).
#[inline(always)]
pub(crate) fn tanh_f32(x: f32) -> f32 {
    const P: [f32; 5] =
        [-0.005_704_988_7, 0.020_639_088, -0.053_739_715, 0.133_314_42, -0.333_332_8];
    let a = x.abs();
    let e = exp_f32(2.0 * a);
    let far = (1.0 - 2.0 / (e + 1.0)).copysign(x);
    let s = x * x;
    let near = ((((P[0] * s + P[1]) * s + P[2]) * s + P[3]) * s + P[4]) * s * x + x;
    if a > 0.625 { far } else { near }
}

/// d tanh / dx at one point, f32.
pub(crate) fn tanh_grad_f32(x: f32) -> f32 {
    let t = tanh_f32(x);
    1.0 - t * t
}

/// tanh at one point, f64 (the standard library's).
pub(crate) fn tanh_f64(x: f64) -> f64 {
    x.tanh()
}

/// d tanh / dx at one point, f64.
pub(crate) fn tanh_grad_f64(x: f64) -> f64 {
    1.0 - x.tanh().powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_f32_form_agrees_with_the_textbook_form() {
        for i in -2000..=2000 {
            let x = i as f32 * 0.01;
            let (a, b) = (tanh_f32(x) as f64, tanh_f64(x as f64));
            assert!((a - b).abs() <= 2e-7 * b.abs().max(1e-30) + 1e-9, "tanh at {x}: {a} vs {b}");
            let (a, b) = (tanh_grad_f32(x) as f64, tanh_grad_f64(x as f64));
            assert!((a - b).abs() < 1e-6, "tanh' at {x}: {a} vs {b}");
        }
        assert_eq!(tanh_f32(0.0), 0.0);
        assert_eq!(tanh_f32(100.0), 1.0);
        assert_eq!(tanh_f32(-100.0), -1.0);
    }
}
