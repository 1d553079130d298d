//! Seeded weight initialisation, independent of the backend's random number generator.
//!
//! burn initialises weights with the device's generator, which may be global to the process and
//! differs between backends. [`reinitialize`] redraws every weight of a module from a ChaCha8
//! stream instead, so a seed gives the same network on every backend and thread count:
//!
//! - `weight` of rank 2 (a linear map `[d_in, d_out]`): `U(-1/sqrt(d_in), 1/sqrt(d_in))`, the
//!   PyTorch and burn default;
//! - `bias`: the same bound, with the `d_in` of the weight before it;
//! - `gamma` / `beta` (layer norm): ones / zeros;
//! - `position` (learned positions): `N(0, 0.02^2)`;
//! - anything else is left as burn initialised it.

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Redraws the weights of `module` from `seed` (see the module docs for the rules).
pub fn reinitialize<M: Module>(module: M, seed: u64) -> M {
    let mut mapper =
        SeededInit { rng: ChaCha8Rng::seed_from_u64(seed), path: Vec::new(), fan_in: 1 };
    module.map(&mut mapper)
}

struct SeededInit {
    rng: ChaCha8Rng,
    path: Vec<String>,
    fan_in: usize,
}

impl ModuleMapper for SeededInit {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let name = self.path.last().map(String::as_str).unwrap_or("");
        let shape = param.lazy_shape();
        let n = shape.num_elements();
        let values: Option<Vec<f32>> = match (name, D) {
            ("weight", 2) => {
                self.fan_in = shape.dims::<D>()[0];
                Some(uniform(&mut self.rng, n, self.fan_in))
            }
            ("bias", 1) => Some(uniform(&mut self.rng, n, self.fan_in)),
            ("gamma", _) => Some(vec![1.0; n]),
            ("beta", _) => Some(vec![0.0; n]),
            ("position", _) => {
                let normal = Normal::new(0.0f32, 0.02).expect("valid normal");
                Some((0..n).map(|_| normal.sample(&mut self.rng)).collect())
            }
            _ => None,
        };
        match values {
            Some(values) => param.map(|t| {
                let device = t.device();
                let fresh = Tensor::<D>::from_data(TensorData::new(values, t.shape()), &device);
                if t.is_require_grad() { fresh.require_grad() } else { fresh }
            }),
            None => param,
        }
    }
}

fn uniform<R: Rng>(rng: &mut R, n: usize, fan_in: usize) -> Vec<f32> {
    let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}
