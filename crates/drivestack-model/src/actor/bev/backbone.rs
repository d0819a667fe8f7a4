//! The image backbone of the BEV encoder: a bottleneck ResNet (ResNet-50 for the paper preset, a narrow
//! one-block-per-stage ResNet for the CPU presets) with frozen batch norm folded into each convolution's bias,
//! and an FPN neck that turns the chosen stages into feature maps of one width.

use burn::module::{Module, Param};
use burn::tensor::module::{conv2d, interpolate, max_pool2d};
use burn::tensor::ops::{ConvOptions, InterpolateMode, InterpolateOptions, MaxPoolOptions, PadMode};
use burn::tensor::{activation, Tensor};
use serde::{Deserialize, Serialize};

use super::super::init::Init;

/// Backbone and neck hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackboneConfig {
    /// Bottleneck blocks per stage (`[3, 4, 6, 3]` is ResNet-50).
    pub blocks: Vec<usize>,
    /// Stem width (64 for ResNet-50).
    pub stem_width: usize,
    /// Inner width of stage 0's bottlenecks; doubles per stage (64 for ResNet-50).
    pub base_width: usize,
    /// Output width of a bottleneck relative to its inner width (4).
    pub expansion: usize,
    /// Stages whose outputs feed the FPN (0-based, increasing).
    pub out_stages: Vec<usize>,
    /// FPN output width (the BEV encoder's width).
    pub fpn_width: usize,
}

impl BackboneConfig {
    /// Output channels of stage `s`.
    pub fn stage_channels(&self, s: usize) -> usize {
        self.base_width * (1 << s) * self.expansion
    }

    /// Total stride of stage `s` (the stem and max-pool give 4; every later stage halves again).
    pub fn stage_stride(&self, s: usize) -> usize {
        4 << s
    }

    /// The `(h, w)` of stage `s`'s map for an `h × w` input (each stride-2 layer rounds up: kernel 3, pad 1).
    pub fn stage_size(&self, s: usize, h: usize, w: usize) -> (usize, usize) {
        let halve = |x: usize| x.div_ceil(2);
        let (mut h, mut w) = (halve(halve(h)), halve(halve(w)));
        for _ in 0..s {
            h = halve(h);
            w = halve(w);
        }
        (h, w)
    }

    /// Parameter count of backbone and neck (for shape arithmetic of presets that are never allocated).
    pub fn num_params(&self) -> usize {
        let conv = |i: usize, o: usize, k: usize| i * o * k * k + o;
        let mut n = conv(3, self.stem_width, 7);
        let mut inp = self.stem_width;
        for (s, &blocks) in self.blocks.iter().enumerate() {
            let mid = self.base_width << s;
            let out = mid * self.expansion;
            for b in 0..blocks {
                n += conv(inp, mid, 1) + conv(mid, mid, 3) + conv(mid, out, 1);
                if b == 0 {
                    n += conv(inp, out, 1);
                }
                inp = out;
            }
        }
        for &s in &self.out_stages {
            n += conv(self.stage_channels(s), self.fpn_width, 1) + conv(self.fpn_width, self.fpn_width, 3);
        }
        n
    }
}

/// A 2-D convolution with bias (a frozen batch norm folds into weight and bias).
#[derive(Module, Debug)]
pub struct Conv {
    /// `[out, in, k, k]`.
    pub weight: Param<Tensor<4>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
    /// Stride.
    pub stride: usize,
    /// Symmetric padding.
    pub pad: usize,
}

impl Conv {
    fn new(init: &mut Init, inp: usize, out: usize, k: usize, stride: usize, gain: f32) -> Self {
        let std = gain * (2.0 / (inp * k * k) as f32).sqrt();
        Conv { weight: init.param([out, inp, k, k], std), bias: init.constant([out], 0.0), stride, pad: k / 2 }
    }

    /// `[B, in, H, W] -> [B, out, H', W']`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, inp, k, _] = self.weight.dims();
        if inp <= SPACE_TO_DEPTH_MAX_INPUTS && k > 1 && self.stride > 1 {
            return self.forward_space_to_depth(x);
        }
        let opts = ConvOptions::new([self.stride; 2], [self.pad; 2], [1, 1], 1);
        conv2d(x, self.weight.val(), Some(self.bias.val()), opts)
    }

    /// The same strided convolution over a space-to-depth view: the input's `s × s` pixel blocks become
    /// channels and the `k × k` kernel a `⌈k/s⌉ × ⌈k/s⌉` stride-1 one (zero taps beyond `k`). The CPU
    /// backend's convolution handles a 3-channel strided input slowly (the `small` preset's 7×7 stride-2 stem
    /// over 4 cameras took ~20 ms, about 2 GFLOP/s); with `3·s²` channels and unit stride it takes its fast
    /// path. Same weights, same values.
    fn forward_space_to_depth(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, inp, h, w] = x.dims();
        let [out, _, k, _] = self.weight.dims();
        let (s, p) = (self.stride, self.pad);
        let kq = k.div_ceil(s);
        let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        // Extent the blocks cover: every tap of every output pixel, rounded up to whole blocks.
        let (eh, ew) = (s * (ho - 1 + kq), s * (wo - 1 + kq));
        // One pad: `p` before, and after as much as the extent needs (it may need less than `p`: then cut).
        let after = |have: usize, want: usize| want.saturating_sub(have + p);
        let x = x.pad([(p, after(h, eh)), (p, after(w, ew))], PadMode::Constant(0.0));
        let x = x.narrow(2, 0, eh).narrow(3, 0, ew);
        let x = x.reshape([b, inp, eh / s, s, ew / s, s]).permute([0, 1, 3, 5, 2, 4]).reshape([
            b,
            inp * s * s,
            eh / s,
            ew / s,
        ]);
        let wgt = self.weight.val().pad([(0, kq * s - k), (0, kq * s - k)], PadMode::Constant(0.0));
        let wgt = wgt.reshape([out, inp, kq, s, kq, s]).permute([0, 1, 3, 5, 2, 4]).reshape([out, inp * s * s, kq, kq]);
        conv2d(x, wgt, Some(self.bias.val()), ConvOptions::new([1, 1], [0, 0], [1, 1], 1))
    }
}

/// Convolutions with at most this many input channels (the stem) and a stride above 1 run as [`Conv::forward_space_to_depth`].
const SPACE_TO_DEPTH_MAX_INPUTS: usize = 4;

/// A ResNet bottleneck: 1×1 reduce, 3×3 (strided), 1×1 expand, plus the (projected) shortcut.
#[derive(Module, Debug)]
pub struct Bottleneck {
    /// 1×1 reduce.
    pub conv1: Conv,
    /// 3×3, carries the stage's stride.
    pub conv2: Conv,
    /// 1×1 expand.
    pub conv3: Conv,
    /// 1×1 strided projection of the shortcut (first block of a stage).
    pub downsample: Option<Conv>,
}

impl Bottleneck {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = activation::relu(self.conv1.forward(x.clone()));
        let y = activation::relu(self.conv2.forward(y));
        let y = self.conv3.forward(y);
        let short = match &self.downsample {
            Some(d) => d.forward(x),
            None => x,
        };
        activation::relu(y + short)
    }
}

/// Backbone plus FPN.
#[derive(Module, Debug)]
pub struct Backbone {
    /// 7×7 stride-2 stem.
    pub stem: Conv,
    /// Stages of bottlenecks.
    pub stages: Vec<Vec<Bottleneck>>,
    /// FPN 1×1 laterals, one per output stage.
    pub lateral: Vec<Conv>,
    /// FPN 3×3 output convolutions.
    pub output: Vec<Conv>,
    /// The configuration.
    #[module(skip)]
    pub config: BackboneConfig,
}

impl Backbone {
    /// Fresh weights (He-normal; residual branches' last convolution scaled down so deep stacks stay O(1)).
    pub fn new(c: &BackboneConfig, init: &mut Init) -> Self {
        let stem = Conv::new(init, 3, c.stem_width, 7, 2, 1.0);
        let mut inp = c.stem_width;
        let mut stages = Vec::new();
        for (s, &blocks) in c.blocks.iter().enumerate() {
            let mid = c.base_width << s;
            let out = mid * c.expansion;
            let mut stage = Vec::new();
            for b in 0..blocks {
                let stride = if b == 0 && s > 0 { 2 } else { 1 };
                stage.push(Bottleneck {
                    conv1: Conv::new(init, inp, mid, 1, 1, 1.0),
                    conv2: Conv::new(init, mid, mid, 3, stride, 1.0),
                    conv3: Conv::new(init, mid, out, 1, 1, 0.5),
                    downsample: (b == 0).then(|| Conv::new(init, inp, out, 1, stride, 0.5)),
                });
                inp = out;
            }
            stages.push(stage);
        }
        let lateral =
            c.out_stages.iter().map(|&s| Conv::new(init, c.stage_channels(s), c.fpn_width, 1, 1, 0.5)).collect();
        let output = c.out_stages.iter().map(|_| Conv::new(init, c.fpn_width, c.fpn_width, 3, 1, 0.5)).collect();
        Backbone { stem, stages, lateral, output, config: c.clone() }
    }

    /// Images `[N, 3, H, W]` to one FPN map `[N, fpn_width, H_l, W_l]` per output stage (finest first).
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<4>> {
        let x = activation::relu(self.stem.forward(x));
        let mut x = max_pool2d(x, MaxPoolOptions::new([3, 3]).with_stride([2, 2]).with_padding([1, 1]));
        let mut taps = Vec::new();
        for (s, stage) in self.stages.iter().enumerate() {
            for block in stage {
                x = block.forward(x);
            }
            if self.config.out_stages.contains(&s) {
                taps.push(x.clone());
            }
        }
        // Top-down pathway: coarsest lateral first, each finer level adds the nearest-upsampled coarser one.
        let mut merged: Vec<Tensor<4>> = Vec::with_capacity(taps.len());
        let mut above: Option<Tensor<4>> = None;
        for (k, tap) in taps.into_iter().enumerate().rev() {
            let mut p = self.lateral[k].forward(tap);
            if let Some(a) = above {
                let [_, _, h, w] = p.dims();
                let up = interpolate(a, InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([h, w]));
                p = p + up;
            }
            above = Some(p.clone());
            merged.push(p);
        }
        merged.reverse();
        merged.into_iter().zip(&self.output).map(|(p, conv)| conv.forward(p)).collect()
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::{Distribution, Tensor};

    use super::super::super::init::Init;
    use super::Conv;

    /// The space-to-depth stem is the backend's convolution, value for value (stride 2, kernels 7 / 3 / 5, odd and
    /// even sizes, 2–3 channels: every case takes the space-to-depth path).
    #[test]
    fn the_space_to_depth_convolution_is_the_convolution() {
        let dev = crate::cpu_device();
        for (inp, k, stride, (h, w)) in [(3, 7, 2, (21usize, 34usize)), (3, 3, 2, (9, 8)), (2, 5, 2, (10, 11))] {
            let mut init = Init::new(5, &dev);
            let conv = Conv::new(&mut init, inp, 6, k, stride, 1.0);
            let conv = Conv {
                bias: burn::module::Param::from_tensor(Tensor::random([6], Distribution::Default, &dev)),
                ..conv
            };
            let x = Tensor::<4>::random([2, inp, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let got = conv.forward(x.clone());
            let opts = ConvOptions::new([stride; 2], [k / 2; 2], [1, 1], 1);
            let want = conv2d(x, conv.weight.val(), Some(conv.bias.val()), opts);
            assert_eq!(got.dims(), want.dims());
            let diff = (got - want).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-4, "inp {inp} k {k} stride {stride}: max |diff| {diff}");
        }
    }
}
