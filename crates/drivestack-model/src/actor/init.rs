//! Seeded initialisation of the actor's fresh parts (the BEV branch, the BEV projectors, the ego embedding): one
//! ChaCha8 stream, consumed in construction order, so the same seed gives the same weights.

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::normal;
use crate::layers::{Dense, LayerNorm};

/// A seeded source of parameters on one device.
pub struct Init {
    rng: ChaCha8Rng,
    device: Device,
}

impl Init {
    /// A stream seeded with `seed`, creating tensors on `device`.
    pub fn new(seed: u64, device: &Device) -> Self {
        Init { rng: ChaCha8Rng::seed_from_u64(seed), device: device.clone() }
    }

    /// The device parameters are created on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// `N(0, std²)` values of `shape`.
    pub fn gaussian<const D: usize>(&mut self, shape: [usize; D], std: f32) -> Tensor<D> {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|_| std * normal(&mut self.rng)).collect();
        Tensor::from_data(TensorData::new(data, shape), &self.device)
    }

    /// A `N(0, std²)` parameter.
    pub fn param<const D: usize>(&mut self, shape: [usize; D], std: f32) -> Param<Tensor<D>> {
        Param::from_tensor(self.gaussian(shape, std))
    }

    /// A constant parameter.
    pub fn constant<const D: usize>(&self, shape: [usize; D], value: f32) -> Param<Tensor<D>> {
        Param::from_tensor(Tensor::full(shape, value, &self.device))
    }

    /// A linear layer with `N(0, gain²/in)` weights and a zero bias.
    pub fn dense_scaled(&mut self, inp: usize, out: usize, bias: bool, gain: f32) -> Dense {
        let weight = self.param([inp, out], gain / (inp as f32).sqrt());
        Dense { weight, bias: bias.then(|| self.constant([out], 0.0)) }
    }

    /// A linear layer with `N(0, 1/in)` weights and a zero bias.
    pub fn dense(&mut self, inp: usize, out: usize, bias: bool) -> Dense {
        self.dense_scaled(inp, out, bias, 1.0)
    }

    /// LayerNorm with unit scale and zero shift.
    pub fn layer_norm(&self, d: usize, eps: f64) -> LayerNorm {
        LayerNorm { weight: self.constant([d], 1.0), bias: self.constant([d], 0.0), eps }
    }
}
