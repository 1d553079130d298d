//! The exact GELU, `x Phi(x) = x (1 + erf(x / sqrt 2)) / 2`, at one point: the maths of the
//! fused kernel ([`crate::fused_gelu`]). burn's form evaluates the flex backend's scalar `erf`
//! forward, and in its backward `erf` and an exponential again.
//!
//! The fused form evaluates the normal tail `1 - Phi(|x|) = P(t) e^(-x^2 / 2) / 2` with
//! Abramowitz and Stegun's rational approximation 7.1.26 (`t = 1 / (1 + p |x| / sqrt 2)`, a
//! polynomial of degree 5 in `t`, absolute error below 1.5e-7 in `erf`), branch-free, so that
//! the loop over elements vectorizes, the one exponential included ([`exp_f32`]). Its backward
//! `Phi(x) + x phi(x)` reuses that exponential for the density `phi`. It is the same function
//! within 1e-6 of burn's, rounded differently, so a run trained with it leaves the bit-identical
//! path of one trained with burn's.

use crate::exp::exp_f32;

/// `(Phi(x), phi(x))`, the standard normal's distribution function and density at `x`.
#[inline(always)]
fn phi_f32(x: f32) -> (f32, f32) {
    const P: f32 = 0.327_591_1;
    const A: [f32; 5] = [0.254_829_6, -0.284_496_72, 1.421_413_8, -1.453_152, 1.061_405_4];
    const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;
    let z = x.abs() * std::f32::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + P * z);
    let poly = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4]))));
    let e = exp_f32(-0.5 * x * x); // e^(-z^2)
    let tail = 0.5 * poly * e; // 1 - Phi(|x|)
    let cdf = if x >= 0.0 { 1.0 - tail } else { tail };
    (cdf, e * FRAC_1_SQRT_2PI)
}

/// GELU at one point, f32.
pub(crate) fn gelu_f32(x: f32) -> f32 {
    x * phi_f32(x).0
}

/// d GELU / dx at one point, f32.
pub(crate) fn gelu_grad_f32(x: f32) -> f32 {
    let (cdf, pdf) = phi_f32(x);
    cdf + x * pdf
}

/// `erf` in f64 (its Maclaurin series for `|x| < 2.5`, the continued fraction of `erfc`
/// beyond), for the rare f64 tensor; accurate to ~1e-12.
fn erf_f64(x: f64) -> f64 {
    let z = x.abs();
    let value = if z < 2.5 {
        // Maclaurin series: erf z = 2 / sqrt(pi) sum (-1)^n z^(2n+1) / (n! (2n + 1)).
        let (mut term, mut sum, mut n) = (z, z, 0.0);
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -z * z / n;
            sum += term / (2.0 * n + 1.0);
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else {
        // Lentz's continued fraction of erfc z = e^(-z^2) / sqrt(pi) / (z + 1/2 / (z + 1 / ...)).
        let mut fraction = z;
        for k in (1..60).rev() {
            fraction = z + (k as f64 / 2.0) / fraction;
        }
        1.0 - (-z * z).exp() / (std::f64::consts::PI.sqrt() * fraction)
    };
    value.copysign(x)
}

/// GELU at one point, f64.
pub(crate) fn gelu_f64(x: f64) -> f64 {
    0.5 * x * (1.0 + erf_f64(x * std::f64::consts::FRAC_1_SQRT_2))
}

/// d GELU / dx at one point, f64.
pub(crate) fn gelu_grad_f64(x: f64) -> f64 {
    let cdf = 0.5 * (1.0 + erf_f64(x * std::f64::consts::FRAC_1_SQRT_2));
    cdf + x * (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_f32_and_f64_forms_agree_with_known_values() {
        // Phi(1) = 0.841344746, Phi(-2) = 0.022750132; GELU'(0) = 1/2.
        assert!((gelu_f32(1.0) - 0.841_344_8).abs() < 2e-7);
        assert!((gelu_f32(-2.0) + 2.0 * 0.022_750_132).abs() < 4e-7);
        assert!((gelu_f64(1.0) - 0.841_344_746_068_543).abs() < 1e-12);
        assert!((gelu_f64(-3.0) + 3.0 * 0.001_349_898_031_630_1).abs() < 1e-12);
        assert!((gelu_grad_f32(0.0) - 0.5).abs() < 2e-7);
        assert!((gelu_grad_f64(0.0) - 0.5).abs() < 1e-15);
        for i in -80..=80 {
            let x = i as f32 * 0.1;
            let (a, b) = (gelu_f32(x) as f64, gelu_f64(x as f64));
            assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "gelu at {x}: {a} vs {b}");
            let (a, b) = (gelu_grad_f32(x) as f64, gelu_grad_f64(x as f64));
            assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "gelu' at {x}: {a} vs {b}");
        }
    }
}
