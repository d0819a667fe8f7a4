//! Small layers shared by the vision tower and the text decoder: a linear layer in `[in, out]` layout, RMSNorm,
//! LayerNorm, the two GELUs and rotate-half rotary application. All compute in the tensors' dtype (f32 here).

use burn::module::{Module, Param};
use burn::tensor::{activation, Device, Tensor, TensorData};

use crate::error::Result;
use crate::weights::{transpose, HostTensor, WeightMap};

/// A linear layer. The weight is kept as `[in, out]` (PyTorch stores `[out, in]`; loading and saving transpose).
#[derive(Module, Debug)]
pub struct Dense {
    /// `[in, out]`.
    pub weight: Param<Tensor<2>>,
    /// `[out]`, if the layer has a bias.
    pub bias: Option<Param<Tensor<1>>>,
}

impl Dense {
    /// Loads `{prefix}.weight` (`[out, in]`) and, when `bias`, `{prefix}.bias`.
    pub fn load(w: &WeightMap, prefix: &str, inp: usize, out: usize, bias: bool, device: &Device) -> Result<Self> {
        let weight = Param::from_tensor(w.matrix_t(&format!("{prefix}.weight"), out, inp, device)?);
        let bias =
            if bias { Some(Param::from_tensor(w.tensor(&format!("{prefix}.bias"), [out], device)?)) } else { None };
        Ok(Dense { weight, bias })
    }

    /// `x @ W + b` over the last axis.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        burn::tensor::module::linear(x, self.weight.val(), self.bias.as_ref().map(|b| b.val()))
    }

    /// Appends this layer's tensors in PyTorch layout.
    pub fn export(&self, prefix: &str, out: &mut Vec<(String, HostTensor)>) {
        let w = HostTensor::from_tensor(self.weight.val());
        let (inp, o) = (w.shape[0], w.shape[1]);
        out.push((format!("{prefix}.weight"), HostTensor::new(vec![o, inp], transpose(&w.data, inp, o))));
        if let Some(b) = &self.bias {
            out.push((format!("{prefix}.bias"), HostTensor::from_tensor(b.val())));
        }
    }
}

/// Root-mean-square norm over the last axis: `w * (x * rsqrt(mean(x²) + eps))`.
#[derive(Module, Debug)]
pub struct RmsNorm {
    /// Scale, `[d]`.
    pub weight: Param<Tensor<1>>,
    /// Epsilon.
    pub eps: f64,
}

impl RmsNorm {
    /// Loads `{prefix}.weight`.
    pub fn load(w: &WeightMap, prefix: &str, d: usize, eps: f64, device: &Device) -> Result<Self> {
        Ok(RmsNorm { weight: Param::from_tensor(w.tensor(&format!("{prefix}.weight"), [d], device)?), eps })
    }

    /// Normalises over the last axis.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let ms = x.clone().square().mean_dim(D - 1);
        let normed = x * ms.add_scalar(self.eps).sqrt().recip();
        normed * self.weight.val().unsqueeze::<D>()
    }

    /// Appends this layer's tensor.
    pub fn export(&self, prefix: &str, out: &mut Vec<(String, HostTensor)>) {
        out.push((format!("{prefix}.weight"), HostTensor::from_tensor(self.weight.val())));
    }
}

/// LayerNorm over the last axis with weight and bias (biased variance, as PyTorch).
#[derive(Module, Debug)]
pub struct LayerNorm {
    /// Scale, `[d]`.
    pub weight: Param<Tensor<1>>,
    /// Shift, `[d]`.
    pub bias: Param<Tensor<1>>,
    /// Epsilon.
    pub eps: f64,
}

impl LayerNorm {
    /// Loads `{prefix}.weight` and `{prefix}.bias`.
    pub fn load(w: &WeightMap, prefix: &str, d: usize, eps: f64, device: &Device) -> Result<Self> {
        Ok(LayerNorm {
            weight: Param::from_tensor(w.tensor(&format!("{prefix}.weight"), [d], device)?),
            bias: Param::from_tensor(w.tensor(&format!("{prefix}.bias"), [d], device)?),
            eps,
        })
    }

    /// Normalises over the last axis.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let mean = x.clone().mean_dim(D - 1);
        let xc = x - mean;
        let var = xc.clone().square().mean_dim(D - 1);
        let y = xc * var.add_scalar(self.eps).sqrt().recip();
        y * self.weight.val().unsqueeze::<D>() + self.bias.val().unsqueeze::<D>()
    }

    /// Appends this layer's tensors.
    pub fn export(&self, prefix: &str, out: &mut Vec<(String, HostTensor)>) {
        out.push((format!("{prefix}.weight"), HostTensor::from_tensor(self.weight.val())));
        out.push((format!("{prefix}.bias"), HostTensor::from_tensor(self.bias.val())));
    }
}

/// `gelu_pytorch_tanh`: `0.5 x (1 + tanh(√(2/π)(x + 0.044715 x³)))`.
pub fn gelu_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    activation::gelu_approximate(x)
}

/// Exact GELU `0.5 x (1 + erf(x/√2))` (PyTorch `nn.GELU()`).
pub fn gelu_erf<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    activation::gelu(x)
}

/// `rotate_half(x) = [-x[d/2:], x[:d/2]]` over the last axis.
pub fn rotate_half<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let d = x.dims()[D - 1];
    let x1 = x.clone().narrow(D - 1, 0, d / 2);
    let x2 = x.narrow(D - 1, d / 2, d - d / 2);
    Tensor::cat(vec![x2.neg(), x1], D - 1)
}

/// `x * cos + rotate_half(x) * sin` (NeoX convention); `cos`/`sin` broadcast against `x`.
pub fn apply_rotary<const D: usize>(x: Tensor<D>, cos: Tensor<D>, sin: Tensor<D>) -> Tensor<D> {
    x.clone() * cos + rotate_half(x) * sin
}

/// A float tensor from host values.
pub fn tensor_from<const D: usize>(data: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data, shape), device)
}
