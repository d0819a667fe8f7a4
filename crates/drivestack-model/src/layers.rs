//! Small layers shared by the vision tower and the text decoder: a linear layer in `[in, out]` layout, RMSNorm,
//! LayerNorm, the two GELUs and rotate-half rotary application. All compute in the tensors' dtype (f32 here).

use burn::module::{Module, Param};
use burn::tensor::{activation, Device, Tensor, TensorData};
use rayon::prelude::*;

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
        if host_fusable(&x) && self.weight.val().dims()[0] == x.dims()[D - 1] {
            let (w, eps) = (host_values(self.weight.val()), self.eps);
            return fused_rows(x, |r| {
                let ms = r.iter().map(|&a| a as f64 * a as f64).sum::<f64>() / r.len() as f64;
                let s = (1.0 / (ms + eps).sqrt()) as f32;
                r.iter_mut().zip(&w).for_each(|(a, w)| *a = *a * s * w);
            });
        }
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
        if host_fusable(&x) && self.weight.val().dims()[0] == x.dims()[D - 1] {
            let (w, b, eps) = (host_values(self.weight.val()), host_values(self.bias.val()), self.eps);
            return fused_rows(x, |r| {
                let n = r.len() as f64;
                let mean = r.iter().map(|&a| a as f64).sum::<f64>() / n;
                let var = r.iter().map(|&a| (a as f64 - mean) * (a as f64 - mean)).sum::<f64>() / n;
                let s = 1.0 / (var + eps).sqrt();
                r.iter_mut().zip(w.iter().zip(&b)).for_each(|(a, (w, b))| *a = ((*a as f64 - mean) * s) as f32 * w + b);
            });
        }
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

/// `2√(2/π)`: `tanh(u) = 2σ(2u) − 1` turns `gelu_pytorch_tanh` into one logistic.
const TWO_SQRT_2_OVER_PI: f32 = 1.595_769_2;

/// `gelu_pytorch_tanh`: `0.5 x (1 + tanh(√(2/π)(x + 0.044715 x³)))`, computed as the identical
/// `x · σ(2√(2/π)(x + 0.044715 x³))`: one `exp` per element where burn's `gelu_approximate` takes a `powf` and a
/// `tanh` (a fifth of the small model's prefill went there). On the CPU outside autodiff it runs as one fused pass over
/// the elements, split across the thread pool ([`fused_map`]); under autodiff as burn ops, so gradients flow.
pub fn gelu_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if host_fusable(&x) {
        return fused_map(x, |v| v / (1.0 + (-TWO_SQRT_2_OVER_PI * (v + 0.044715 * v * v * v)).exp()));
    }
    let cube = x.clone() * x.clone() * x.clone();
    let z = (x.clone() + cube.mul_scalar(0.044715)).mul_scalar(TWO_SQRT_2_OVER_PI as f64);
    x * activation::sigmoid(z)
}

/// SwiGLU's gate, `silu(gate) · up` (Qwen3's MLP), fused and split across the thread pool outside autodiff.
pub fn silu_mul<const D: usize>(gate: Tensor<D>, up: Tensor<D>) -> Tensor<D> {
    if !host_fusable(&gate) || !host_fusable(&up) || gate.dims() != up.dims() {
        return activation::silu(gate) * up;
    }
    let u = host_values(up);
    on_host(gate, |g| {
        g.par_chunks_mut(FUSED_CHUNK).zip(u.par_chunks(FUSED_CHUNK)).for_each(|(g, u)| {
            g.iter_mut().zip(u).for_each(|(a, b)| *a = *a / (1.0 + (-*a).exp()) * b);
        })
    })
}

/// Whether the fused host passes apply: a CPU (burn-flex) tensor outside autodiff. On a GPU they would copy the
/// tensor to the host and back, under autodiff they would cut the graph.
fn host_fusable<const D: usize>(x: &Tensor<D>) -> bool {
    !x.is_autodiff() && x.device() == crate::cpu_device()
}

/// Elements per task of the fused element-wise passes (64 KiB of f32: large enough that a task outweighs its
/// scheduling, small enough that the small model's activations split over two threads).
const FUSED_CHUNK: usize = 16 * 1024;

/// The tensor's values as an owned f32 vector (one copy out of the backend).
fn host_values<const D: usize>(x: Tensor<D>) -> Vec<f32> {
    x.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 data after convert")
}

/// `x`'s values changed in place by `f` on the host, back as a tensor of the same shape and device (a new leaf):
/// the one round trip every fused pass makes.
fn on_host<const D: usize>(x: Tensor<D>, f: impl FnOnce(&mut [f32])) -> Tensor<D> {
    let (dims, device) = (x.dims(), x.device());
    let mut v = host_values(x);
    f(&mut v);
    Tensor::from_data(TensorData::new(v, dims), &device)
}

/// `f` applied to every row of the last axis in place, rows spread over the current thread pool (the fused
/// normalisations; see [`fused_map`]). For tensors outside autodiff only.
pub fn fused_rows<const D: usize>(x: Tensor<D>, f: impl Fn(&mut [f32]) + Sync) -> Tensor<D> {
    let d = x.dims()[D - 1].max(1);
    let rows = (FUSED_CHUNK / d).max(1);
    on_host(x, |v| v.par_chunks_mut(rows * d).for_each(|c| c.chunks_mut(d).for_each(&f)))
}

/// `f` applied to every element in one pass, chunks spread over the current thread pool: burn-flex runs each
/// element-wise op as a serial scalar loop, so a chain of them is what kept a second thread from helping the
/// prefill. For tensors outside autodiff only (the result is a new leaf).
pub fn fused_map<const D: usize>(x: Tensor<D>, f: impl Fn(f32) -> f32 + Sync) -> Tensor<D> {
    on_host(x, |v| v.par_chunks_mut(FUSED_CHUNK).for_each(|c| c.iter_mut().for_each(|e| *e = f(*e))))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        // Spread over [-6, 6], where GELU and SiLU bend, with a few large magnitudes.
        (0..n)
            .map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % 12_001) as f32 / 1000.0 - 6.0)
            .collect()
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        HostTensor::from_tensor(t).data
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    /// Outside autodiff the activations take the fused pass, under it burn's ops: both give the formulas'
    /// values (f64 reference), on a tensor large enough to be split over several tasks.
    #[test]
    fn fused_activations_match_the_formulas_and_the_autodiff_path() {
        let (plain, ad) = (crate::cpu_device(), crate::cpu_device().autodiff());
        let (g, u) = (values(3 * 20_000, 7), values(3 * 20_000, 11));
        let t = |v: &[f32], d: &Device| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [3, 20_000]), d);
        let gelu_ref: Vec<f32> = g
            .iter()
            .map(|&x| {
                let x = x as f64;
                (0.5 * x * (1.0 + ((2.0 / std::f64::consts::PI).sqrt() * (x + 0.044715 * x * x * x)).tanh())) as f32
            })
            .collect();
        let swiglu_ref: Vec<f32> =
            g.iter().zip(&u).map(|(&a, &b)| (a as f64 / (1.0 + (-a as f64).exp()) * b as f64) as f32).collect();
        assert!(host_fusable(&t(&g, &plain)) && !host_fusable(&t(&g, &ad)));
        for d in [&plain, &ad] {
            assert!(max_diff(&host(gelu_tanh(t(&g, d))), &gelu_ref) < 2e-6);
            assert!(max_diff(&host(silu_mul(t(&g, d), t(&u, d))), &swiglu_ref) < 2e-5);
        }
        // A wrong formula would show: GELU(-1) = -0.1588, not SiLU's -0.2689.
        assert!((host(gelu_tanh(t(&[-1.0; 60_000], &plain)))[0] + 0.158_808).abs() < 1e-5);
    }

    /// The fused normalisations equal burn's composed ones (the autodiff path) row by row.
    #[test]
    fn fused_norms_match_the_composed_ones() {
        let (plain, ad) = (crate::cpu_device(), crate::cpu_device().autodiff());
        let d = 96;
        let x = values(40 * d, 3);
        let (w, b) = (values(d, 5), values(d, 9));
        let vec1 = |v: &[f32], dev: &Device| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [d]), dev);
        let x3 = |dev: &Device| Tensor::<3>::from_data(TensorData::new(x.clone(), [4, 10, d]), dev);
        let rms = |dev: &Device| RmsNorm { weight: Param::from_tensor(vec1(&w, dev)), eps: 1e-6 };
        let ln = |dev: &Device| LayerNorm {
            weight: Param::from_tensor(vec1(&w, dev)),
            bias: Param::from_tensor(vec1(&b, dev)),
            eps: 1e-6,
        };
        let (rf, ra) = (host(rms(&plain).forward(x3(&plain))), host(rms(&ad).forward(x3(&ad))));
        let (lf, la) = (host(ln(&plain).forward(x3(&plain))), host(ln(&ad).forward(x3(&ad))));
        assert!(max_diff(&rf, &ra) < 1e-4, "rms {}", max_diff(&rf, &ra));
        assert!(max_diff(&lf, &la) < 1e-4, "layer norm {}", max_diff(&lf, &la));
        // Row 0 of the RMS norm by hand.
        let ms = x[..d].iter().map(|&a| (a as f64).powi(2)).sum::<f64>() / d as f64;
        let want = x[0] as f64 / (ms + 1e-6).sqrt() * w[0] as f64;
        assert!((rf[0] as f64 - want).abs() < 1e-5, "{} vs {want}", rf[0]);
    }

    /// Under autodiff the gradient flows through GELU and is GELU-tanh's derivative (f64 by hand) at several
    /// points: 0.5 at 0, 1.083 at 1, -0.128 at -1.5 (SiLU's would be 0.928 and -0.041 there).
    #[test]
    fn gelu_keeps_its_gradient_under_autodiff() {
        let device = crate::cpu_device().autodiff();
        let xs = [0.0f32, 1.0, -1.5, 2.5];
        let x = Tensor::<1>::from_data(TensorData::new(xs.to_vec(), [4]), &device).require_grad();
        let grads = gelu_tanh(x.clone()).sum().backward();
        let g = host(x.grad(&grads).expect("a gradient"));
        let c = (2.0 / std::f64::consts::PI).sqrt();
        for (x, g) in xs.iter().map(|&x| x as f64).zip(g) {
            let th = (c * (x + 0.044715 * x * x * x)).tanh();
            let want = 0.5 * (1.0 + th) + 0.5 * x * (1.0 - th * th) * c * (1.0 + 3.0 * 0.044715 * x * x);
            assert!((g as f64 - want).abs() < 1e-5, "at {x}: {g} vs {want}");
        }
    }
}
