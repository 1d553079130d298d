//! Adam in one pass per parameter on flex: burn's Adam (`burn::optim::Adam`) computes each
//! parameter's update as thirteen element-wise tensor ops (the two moments, the bias-corrected
//! step, the learning rate, the subtraction), each a pass over the parameter with a buffer of its
//! own; [`FusedAdam`] computes the same update in one pass over the elements, with the same
//! operations in the same order on each element, so the numbers are burn's bit for bit. Its state
//! is burn's [`AdamState`], so checkpoints written with either load into the other. On other
//! backends than flex, and for other element types than f32, it is burn's Adam.

use burn::backend::{Backend, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::optim::{
    Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer,
};
use burn::tensor::{DType, Device, Tensor};
use burn_flex::FlexTensor;

use crate::form::{count_pass, on_flex};

/// burn's default first-moment decay.
const BETA_1: f32 = 0.9;
/// burn's default second-moment decay.
const BETA_2: f32 = 0.999;
/// burn's default epsilon.
const EPSILON: f32 = 1e-5;

/// A module optimizer running [`FusedAdam`] with burn's betas (0.9, 0.999) and `epsilon`
/// (unset: burn's 1e-5), no weight decay and no gradient clipping: `burn::optim::AdamConfig::new()`
/// (`.with_epsilon(epsilon)`) in one pass per parameter.
///
/// ```
/// use burn::nn::{Linear, LinearConfig};
/// use burn::optim::GradientsParams;
/// use burn::tensor::{Device, Tensor};
///
/// let device = Device::flex().autodiff();
/// let layer: Linear = LinearConfig::new(3, 1).init(&device);
/// let mut optim = ssd_kernels::fused_adam(None);
/// let loss = layer.forward(Tensor::<2>::ones([4, 3], &device)).powi_scalar(2).mean();
/// let grads = GradientsParams::from_grads(loss.backward(), &layer);
/// let before = layer.weight.val().into_data();
/// let layer = optim.step(1e-3, layer, grads);
/// assert_ne!(layer.weight.val().into_data(), before);
/// ```
pub fn fused_adam(epsilon: Option<f32>) -> ModuleOptimizer {
    ModuleOptimizer::from(FusedAdam::new(epsilon.unwrap_or(EPSILON)))
}

/// Adam with burn's update rule, state and rounding, one pass per parameter on flex.
#[derive(Clone)]
pub struct FusedAdam {
    burns: Adam,
    epsilon: f32,
}

impl FusedAdam {
    /// Adam with burn's betas and this epsilon.
    pub fn new(epsilon: f32) -> Self {
        let burns = AdamConfig::new().with_epsilon(epsilon).build();
        Self { burns, epsilon }
    }

    /// The scalars of step number `time` (counted from 1) at learning rate `lr`, computed as
    /// burn's Adam computes them.
    fn scalars(&self, time: usize, lr: LearningRate) -> AdamStep {
        let time_i = time as i32;
        let bias_correction2_sqrt = (1.0 - BETA_2.powi(time_i)).sqrt();
        AdamStep {
            first: time == 1,
            beta_1: BETA_1,
            factor_1: 1.0 - BETA_1,
            beta_2: BETA_2,
            factor_2: 1.0 - BETA_2,
            combined: bias_correction2_sqrt / (1.0 - BETA_1.powi(time_i)),
            epsilon: self.epsilon * bias_correction2_sqrt,
            lr: lr as f32,
        }
    }
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let amsgrad = state.as_ref().is_some_and(|s| s.momentum.max_moment_2.is_some());
        let f32s = tensor.dtype() == DType::F32 && grad.dtype() == DType::F32;
        if !on_flex(&tensor.device()) || !f32s || amsgrad {
            return self.burns.step(lr, tensor, grad, state);
        }
        let shape = tensor.shape();
        let (time, moment_1, moment_2) = match state {
            Some(s) => (s.momentum.time + 1, s.momentum.moment_1, s.momentum.moment_2),
            // Not read on the first step.
            None => (1, grad.clone(), grad.clone()),
        };
        let step = self.scalars(time, lr);
        let (param, m, v) = <Dispatch as AdamBackend>::fused_adam_step(
            tensor.into_dispatch(),
            grad.into_dispatch(),
            moment_1.into_dispatch(),
            moment_2.into_dispatch(),
            step,
        );
        let reshape = |t| Tensor::<D>::from_dispatch(t).reshape(shape.clone());
        let momentum = AdaptiveMomentumState::new(time, reshape(m), reshape(v));
        (reshape(param), Some(AdamState::new(momentum)))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <Adam as Optimizer>::to_device(state, device)
    }
}

/// The scalars of one Adam step, as burn's Adam rounds them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamStep {
    /// The first step: the moments start from the gradient alone.
    pub first: bool,
    /// `beta_1`.
    pub beta_1: f32,
    /// `1 - beta_1`.
    pub factor_1: f32,
    /// `beta_2`.
    pub beta_2: f32,
    /// `1 - beta_2`.
    pub factor_2: f32,
    /// `sqrt(1 - beta_2^t) / (1 - beta_1^t)`.
    pub combined: f32,
    /// `epsilon * sqrt(1 - beta_2^t)`.
    pub epsilon: f32,
    /// The learning rate.
    pub lr: f32,
}

impl AdamStep {
    /// One element's update: `(param, m, v)` after the step, each operation rounded as burn's
    /// tensor ops round it (no fused multiply-adds).
    #[inline(always)]
    fn element(&self, p: f32, g: f32, m: f32, v: f32) -> (f32, f32, f32) {
        let m = m * self.beta_1 + g * self.factor_1;
        let v = v * self.beta_2 + (g * g) * self.factor_2;
        (self.update(p, m, v), m, v)
    }

    /// The first step's: the moments are the gradient's share alone.
    #[inline(always)]
    fn first_element(&self, p: f32, g: f32) -> (f32, f32, f32) {
        let (m, v) = (g * self.factor_1, (g * g) * self.factor_2);
        (self.update(p, m, v), m, v)
    }

    #[inline(always)]
    fn update(&self, p: f32, m: f32, v: f32) -> f32 {
        p - ((m * self.combined) / (v.sqrt() + self.epsilon)) * self.lr
    }
}

/// Adam's step as a backend operation.
#[backend_extension(Flex)]
pub trait AdamBackend: Backend {
    /// `(param, moment_1, moment_2)` after one step with gradient `grad`, flattened.
    fn fused_adam_step(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        step: AdamStep,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// `x` flattened over a buffer of its own elements only (copied where it is a view).
fn whole(x: FlexTensor) -> FlexTensor {
    let n = x.layout().num_elements();
    x.to_contiguous().reshape([n].into())
}

impl AdamBackend for Flex {
    fn fused_adam_step(
        param: FlexTensor,
        grad: FlexTensor,
        moment_1: FlexTensor,
        moment_2: FlexTensor,
        step: AdamStep,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        count_pass();
        let grad = whole(grad);
        let g = grad.storage::<f32>();
        let mut param = whole(param);
        let (mut m, mut v) = match step.first {
            // Fresh moments: the inputs were placeholders.
            true => (FlexTensor::zeros(grad.layout().shape().clone(), DType::F32), {
                FlexTensor::zeros(grad.layout().shape().clone(), DType::F32)
            }),
            false => (whole(moment_1), whole(moment_2)),
        };
        // The parameter's buffer is copied here if the caller's module still shares it.
        let (ps, ms, vs) =
            (param.storage_mut::<f32>(), m.storage_mut::<f32>(), v.storage_mut::<f32>());
        let n = g.len();
        let (ps, ms, vs) = (&mut ps[..n], &mut ms[..n], &mut vs[..n]);
        // One indexed loop per case over slices of one length, so that each vectorizes.
        if step.first {
            for i in 0..n {
                (ps[i], ms[i], vs[i]) = step.first_element(ps[i], g[i]);
            }
        } else {
            for i in 0..n {
                (ps[i], ms[i], vs[i]) = step.element(ps[i], g[i], ms[i], vs[i]);
            }
        }
        (param, m, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::GradientsParams;

    fn values(linear: &Linear) -> Vec<u32> {
        let w = linear.weight.val().into_data().try_to_vec::<f32>().unwrap();
        let b = linear.bias.as_ref().unwrap().val().into_data().try_to_vec::<f32>().unwrap();
        w.into_iter().chain(b).map(f32::to_bits).collect()
    }

    /// `steps` Adam steps of a linear layer on a fixed regression, by `optim`.
    fn train(optim: ModuleOptimizer, start: &Linear, steps: usize, lr: f64) -> Linear {
        train_on(start.clone(), &mut { optim }, 0..steps, lr)
    }

    /// Adam steps `steps` (their inputs scale with the step's number) of `linear` by `optim`.
    fn train_on(
        mut linear: Linear,
        optim: &mut ModuleOptimizer,
        steps: std::ops::Range<usize>,
        lr: f64,
    ) -> Linear {
        let device = Device::flex().autodiff();
        for i in steps {
            let x = Tensor::<2>::from_floats(
                [[0.3, -1.2, 0.8, 0.05, -0.4, 1.7, -0.9], [1.1, 0.2, -0.6, 0.9, 0.0, -1.3, 0.4]],
                &device,
            )
            .mul_scalar(1.0 + i as f32 * 0.1);
            let loss = linear.forward(x).powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &linear);
            linear = optim.step(lr, linear, grads);
        }
        linear
    }

    #[test]
    fn fused_adam_is_burns_adam_bit_for_bit() {
        let start: Linear = LinearConfig::new(7, 5).init(&Device::flex().autodiff());
        for epsilon in [None, Some(1e-8)] {
            let burns = match epsilon {
                Some(e) => AdamConfig::new().with_epsilon(e).init(),
                None => AdamConfig::new().init(),
            };
            let before = crate::form::FUSED_PASSES.load(std::sync::atomic::Ordering::SeqCst);
            let ours = train(fused_adam(epsilon), &start, 30, 2e-3);
            let after = crate::form::FUSED_PASSES.load(std::sync::atomic::Ordering::SeqCst);
            assert!(after - before >= 60, "the fused step ran for weight and bias each step");
            let theirs = train(burns, &start, 30, 2e-3);
            assert_eq!(values(&ours), values(&theirs), "epsilon {epsilon:?}");
            assert_ne!(values(&ours), values(&start), "training moved the weights");
        }
    }

    #[test]
    fn a_checkpoint_of_burns_adam_resumes_with_the_fused_one() {
        let device = Device::flex().autodiff();
        let start: Linear = LinearConfig::new(7, 5).init(&device);
        let mut burns = AdamConfig::new().init();
        let half = train_on(start.clone(), &mut burns, 0..10, 2e-3);
        let path =
            std::env::temp_dir().join(format!("ssd-kernels-adam-{}.bpk", std::process::id()));
        burns.save(&path).unwrap();
        let mut ours = fused_adam(None).load(&path).unwrap();
        let resumed = train_on(half.clone(), &mut ours, 10..20, 2e-3);
        std::fs::remove_file(&path).unwrap();
        let through = train_on(half, &mut burns, 10..20, 2e-3);
        assert_eq!(values(&resumed), values(&through));
        assert_ne!(values(&resumed), values(&start));
    }

    #[test]
    fn its_state_is_burns_and_resumes_either_way() {
        let device = Device::flex();
        let p = Tensor::<1>::from_floats([0.5, -0.25, 1.0], &device);
        let g = Tensor::<1>::from_floats([0.1, 0.2, -0.3], &device);
        let (ours, burns) = (FusedAdam::new(EPSILON), AdamConfig::new().build());
        let (p1, s1) = burns.step(1e-2, p.clone(), g.clone(), None);
        let (q1, t1) = ours.step(1e-2, p, g.clone(), None);
        // Each continues from the other's state.
        let (p2, _) = burns.step(1e-2, p1.clone(), g.clone(), t1);
        let (q2, _) = ours.step(1e-2, q1.clone(), g, s1);
        let bits = |t: Tensor<1>| -> Vec<u32> {
            t.into_data().try_to_vec::<f32>().unwrap().into_iter().map(f32::to_bits).collect()
        };
        assert_eq!(bits(p1), bits(q1));
        assert_eq!(bits(p2), bits(q2));
    }

    #[test]
    fn other_backends_use_burns_adam() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let p = Tensor::<1>::from_floats([0.5, -0.25], &device);
        let g = Tensor::<1>::from_floats([0.1, 0.2], &device);
        let (q, state) = FusedAdam::new(EPSILON).step(1e-2, p.clone(), g.clone(), None);
        let (r, _) = AdamConfig::new().build().step(1e-2, p.clone(), g, None);
        assert!(state.is_some());
        let q = q.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(q, r.into_data().try_to_vec::<f32>().unwrap());
        assert_ne!(q, p.into_data().try_to_vec::<f32>().unwrap());
    }
}
