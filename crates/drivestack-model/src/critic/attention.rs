//! The refinement head's blocks (paper §3.5: "self- and cross-attention"): pre-norm self-attention over the pose
//! tokens, cross-attention from the poses to the projected environment tokens `E_h`, and a GELU MLP, each with
//! a residual connection.

use burn::module::Module;
use burn::tensor::{activation, Tensor};

use crate::actor::init::Init;
use crate::layers::{Dense, LayerNorm};

/// Multi-head scaled dot-product attention without masks (every pose sees every pose and every environment
/// token).
#[derive(Module, Debug)]
pub struct Attention {
    /// Query projection.
    pub q: Dense,
    /// Key projection.
    pub k: Dense,
    /// Value projection.
    pub v: Dense,
    /// Output projection.
    pub o: Dense,
    /// Heads.
    pub heads: usize,
}

impl Attention {
    /// Fresh seeded weights of width `d` with `heads` heads (`heads` divides `d`).
    pub fn new(init: &mut Init, d: usize, heads: usize) -> Attention {
        Attention {
            q: init.dense(d, d, true),
            k: init.dense(d, d, true),
            v: init.dense(d, d, true),
            o: init.dense(d, d, true),
            heads,
        }
    }

    /// Queries `x` `[B, Lq, d]` attend to `ctx` `[B, Lk, d]`.
    pub fn forward(&self, x: Tensor<3>, ctx: Tensor<3>) -> Tensor<3> {
        let [b, lq, d] = x.dims();
        let lk = ctx.dims()[1];
        let (h, hd) = (self.heads, d / self.heads);
        let q = self.q.forward(x).reshape([b, lq, h, hd]).swap_dims(1, 2);
        let k = self.k.forward(ctx.clone()).reshape([b, lk, h, hd]).swap_dims(1, 2);
        let v = self.v.forward(ctx).reshape([b, lk, h, hd]).swap_dims(1, 2);
        let scores = q.matmul(k.swap_dims(2, 3)).mul_scalar((hd as f64).powf(-0.5));
        let a = activation::softmax(scores, 3).matmul(v).swap_dims(1, 2).reshape([b, lq, d]);
        self.o.forward(a)
    }
}

/// One block of the refinement head.
#[derive(Module, Debug)]
pub struct RefineBlock {
    /// Norm before self-attention.
    pub norm_self: LayerNorm,
    /// Self-attention over the poses.
    pub self_attn: Attention,
    /// Norm before cross-attention.
    pub norm_cross: LayerNorm,
    /// Cross-attention to `E_h`.
    pub cross_attn: Attention,
    /// Norm before the MLP.
    pub norm_mlp: LayerNorm,
    /// MLP, d → 4d.
    pub fc1: Dense,
    /// MLP, 4d → d.
    pub fc2: Dense,
}

impl RefineBlock {
    /// Fresh seeded weights of width `d`.
    pub fn new(init: &mut Init, d: usize, heads: usize) -> RefineBlock {
        RefineBlock {
            norm_self: init.layer_norm(d, 1e-5),
            self_attn: Attention::new(init, d, heads),
            norm_cross: init.layer_norm(d, 1e-5),
            cross_attn: Attention::new(init, d, heads),
            norm_mlp: init.layer_norm(d, 1e-5),
            fc1: init.dense(d, 4 * d, true),
            fc2: init.dense(4 * d, d, true),
        }
    }

    /// Pose tokens `x` `[B, poses, d]` through the block, reading `env_h` `[B, N, d]`.
    pub fn forward(&self, x: Tensor<3>, env_h: Tensor<3>) -> Tensor<3> {
        let n = self.norm_self.forward(x.clone());
        let x = x + self.self_attn.forward(n.clone(), n);
        let x = x.clone() + self.cross_attn.forward(self.norm_cross.forward(x), env_h);
        let m = self.fc2.forward(activation::gelu(self.fc1.forward(self.norm_mlp.forward(x.clone()))));
        x + m
    }
}
