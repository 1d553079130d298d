//! An exponential moving average of a network's weights (Diffuser's and the SSD authors' EMA:
//! decay 0.995, updated every 10 steps, a plain copy before the start step).

use std::collections::VecDeque;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// When and how strongly the average follows the trained weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmaConfig {
    /// `ema = decay * ema + (1 - decay) * online` (paper code: 0.995).
    pub decay: f64,
    /// Update every this many training steps (paper code: 10).
    pub every: usize,
    /// Before this step the average is a plain copy of the online weights (paper code: 1000).
    pub start_step: usize,
}

impl Default for EmaConfig {
    fn default() -> Self {
        EmaConfig { decay: 0.995, every: 10, start_step: 1000 }
    }
}

/// The averaged copy of a module, kept on the device without autodiff.
#[derive(Debug, Clone)]
pub struct Ema<M: Module> {
    config: EmaConfig,
    model: M,
}

impl<M: Module> Ema<M> {
    /// Starts the average at the online weights.
    pub fn new(config: EmaConfig, online: &M) -> Self {
        Ema { config, model: online.valid() }
    }

    /// Resumes from a saved average.
    pub fn from_model(config: EmaConfig, model: M) -> Self {
        Ema { config, model: model.valid() }
    }

    /// Call after optimiser step `step` (counted from 1). Every `every` steps, copies the online
    /// weights (before `start_step`) or blends them in. Returns whether it changed the average.
    pub fn update(&mut self, step: usize, online: &M) -> bool {
        if self.config.every == 0 || !step.is_multiple_of(self.config.every) {
            return false;
        }
        if step < self.config.start_step {
            self.model = online.valid();
        } else {
            let mut collector = Collector::default();
            online.visit(&mut collector);
            let mut blender = Blender { online: collector.params, decay: self.config.decay };
            self.model = self.model.clone().map(&mut blender);
        }
        true
    }

    /// The averaged module.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The options.
    pub fn config(&self) -> &EmaConfig {
        &self.config
    }
}

/// The online parameters in visiting order. The average and the online module have the same
/// structure, so pairing by order works even when the ids differ (an average loaded from a
/// checkpoint has ids of its own).
#[derive(Default)]
struct Collector {
    params: VecDeque<Tensor<1>>,
}

impl ModuleVisitor for Collector {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().inner();
        let n = value.shape().num_elements();
        self.params.push_back(value.reshape([n]));
    }
}

struct Blender {
    online: VecDeque<Tensor<1>>,
    decay: f64,
}

impl ModuleMapper for Blender {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let online = self.online.pop_front().expect("average and online have the same structure");
        let decay = self.decay;
        param.map(|ema| {
            let online = online.reshape(ema.shape());
            ema.mul_scalar(decay) + online.mul_scalar(1.0 - decay)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::Device;

    fn weight(linear: &Linear) -> Vec<f32> {
        linear.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    fn shifted(linear: &Linear, by: f32) -> Linear {
        let mut l = linear.clone();
        l.weight = l.weight.map(|w| w.add_scalar(by));
        l
    }

    #[test]
    fn the_average_copies_then_blends() {
        let device = Device::flex();
        let online = LinearConfig::new(2, 3).init(&device);
        let config = EmaConfig { decay: 0.75, every: 2, start_step: 4 };
        let mut ema = Ema::new(config, &online);
        let w0 = weight(&online);

        // Step 1: not an update step. Step 2 (< start): a plain copy.
        let online = shifted(&online, 1.0);
        assert!(!ema.update(1, &online));
        assert_eq!(weight(ema.model()), w0);
        assert!(ema.update(2, &online));
        assert_eq!(weight(ema.model()), weight(&online));

        // Step 4: ema = 0.75 ema + 0.25 online, with online 4 above the average.
        let online = shifted(&online, 4.0);
        assert!(ema.update(4, &online));
        for (e, o) in weight(ema.model()).iter().zip(weight(&online)) {
            assert!((e - (o - 3.0)).abs() < 1e-5, "{e} vs {o}");
        }
    }
}
