//! Mish, `x tanh(softplus(x))`, at one point: the maths of the fused kernel
//! ([`crate::fused_mish`]). burn's form is a composition of element-wise tensor ops (softplus
//! as exp and log1p behind masks, then tanh, then a product, each with its own backward pass);
//! the fused one makes one pass forward and one backward, each with a single exponential per
//! element.
//!
//! The fused form uses `tanh(ln(1 + e^x)) = n / (n + 2)` with `n = e^x (e^x + 2)`, and the
//! derivative `t + x (1 - t^2) sigmoid(x)` with `t = tanh(softplus(x))`; the exponent is capped
//! at 20, where `t` is 1 in f32. The exponential is [`exp_f32`], so that the loop over elements
//! vectorizes. It is the same function, rounded differently, so a run trained
//! with it leaves the bit-identical path of one trained with burn's.

use crate::exp::exp_f32;

/// Mish at one point, f32 (see the module docs).
pub(crate) fn mish_f32(x: f32) -> f32 {
    let e = exp_f32(x.min(20.0));
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

/// d Mish / dx at one point, f32.
pub(crate) fn mish_grad_f32(x: f32) -> f32 {
    let e = exp_f32(x.min(20.0));
    let n = e * (e + 2.0);
    let t = n / (n + 2.0);
    let sigmoid = e / (1.0 + e);
    t + x * (1.0 - t * t) * sigmoid
}

/// Mish at one point, f64 (the textbook form).
pub(crate) fn mish_f64(x: f64) -> f64 {
    x * x.exp().ln_1p().tanh()
}

/// d Mish / dx at one point, f64.
pub(crate) fn mish_grad_f64(x: f64) -> f64 {
    let t = x.exp().ln_1p().tanh();
    t + x * (1.0 - t * t) / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_f32_form_agrees_with_the_textbook_form() {
        for i in -300..=300 {
            let x = i as f32 * 0.1;
            let (a, b) = (mish_f32(x) as f64, mish_f64(x as f64));
            assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "mish at {x}: {a} vs {b}");
            let (a, b) = (mish_grad_f32(x) as f64, mish_grad_f64(x as f64));
            assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "mish' at {x}: {a} vs {b}");
        }
    }
}
