//! The FastWAM-style model (`docs/ZOO.md`): an observation encoder, a flow-matching action decoder
//! with self- and cross-attention run for `flow_steps` Euler steps, and a future-state head.

use burn::module::{Initializer, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, Linear, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::silu;
use tempo_core::Result;

use crate::burn::Net;
use crate::burn::layers::{Attention, Inputs, Mlp, layer_norm, linear, to_tensor};
use crate::card::ModelCard;

/// Convolutions of the image CNN; each has kernel 4, stride 2 and padding 1 (halves the side).
const CONV_LAYERS: usize = 4;

/// `fc(flatten(SiLU(conv4(... SiLU(conv1(image))))))` (module `enc.image`): channels `c, 2c, 2c,
/// 2c`, so `fc` reads `2c * (side / 16)^2` values, flattened channel-major as PyTorch does.
#[derive(Module, Debug)]
struct ImageEncoder {
    convs: Vec<Conv2d>,
    fc: Linear,
}

impl ImageEncoder {
    fn new(side: usize, c: usize, enc_hidden: usize, device: &Device) -> Self {
        let chans = [3, c, 2 * c, 2 * c, 2 * c];
        let convs = (0..CONV_LAYERS)
            .map(|i| {
                Conv2dConfig::new([chans[i], chans[i + 1]], [4, 4])
                    .with_stride([2, 2])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device)
            })
            .collect();
        ImageEncoder { convs, fc: linear(2 * c * (side / 16).pow(2), enc_hidden, device) }
    }

    fn forward(&self, image: Tensor<4>) -> Tensor<2> {
        let mut x = image;
        for conv in &self.convs {
            x = silu(conv.forward(x));
        }
        self.fc.forward(x.flatten(1, 3))
    }
}

/// `features = norm(fc2(SiLU(fc1(concat(state, task)) [+ image(image)])))` (module `enc`).
#[derive(Module, Debug)]
pub struct FastWamEncoder {
    fc1: Linear,
    fc2: Linear,
    norm: LayerNorm,
    image: Option<ImageEncoder>,
}

impl FastWamEncoder {
    fn new(card: &ModelCard, device: &Device) -> Result<Self> {
        let a = card.fastwam_arch()?;
        let i = card.state_dim + card.instructions.len();
        Ok(FastWamEncoder {
            fc1: linear(i, a.enc_hidden, device),
            fc2: linear(a.enc_hidden, a.d, device),
            norm: layer_norm(a.d, device),
            image: card.image_side().map(|side| ImageEncoder::new(side, a.cnn, a.enc_hidden, device)),
        })
    }

    /// The features of the observation inputs (`state`, `task` and, for an image model, `image`);
    /// returns them with the task one-hot, which the decoder's context also reads.
    fn forward(&self, inputs: &Inputs, device: &Device) -> Result<(Tensor<2>, Tensor<2>)> {
        let (state, task) = inputs.state_task(device)?;
        let mut h = self.fc1.forward(Tensor::cat(vec![state, task.clone()], 1));
        if let Some(image) = &self.image {
            h = h + image.forward(inputs.image(device)?);
        }
        Ok((self.norm.forward(self.fc2.forward(silu(h))), task))
    }
}

/// The encoder alone (`encoder.*` files, keys `enc.*`): `state`, `task` [, `image`] -> `features`.
#[derive(Module, Debug)]
pub struct Encoder {
    enc: FastWamEncoder,
}

impl Encoder {
    /// The card's encoder, with untrained weights.
    pub fn new(card: &ModelCard, device: &Device) -> Result<Self> {
        Ok(Encoder { enc: FastWamEncoder::new(card, device)? })
    }
}

impl Net for Encoder {
    fn run(&self, inputs: &Inputs, device: &Device) -> Result<Vec<crate::Tensor>> {
        Ok(vec![to_tensor(self.enc.forward(inputs, device)?.0)?])
    }
}

/// One decoder block (module `dec.layers.{l}`): pre-norm self-attention, cross-attention to the
/// context tokens, and an MLP, each residual.
#[derive(Module, Debug)]
struct DecoderLayer {
    ln1: LayerNorm,
    self_attn: Attention,
    ln2: LayerNorm,
    cross_attn: Attention,
    ln3: LayerNorm,
    mlp: Mlp,
}

impl DecoderLayer {
    /// `h [B, H, d]`, `ctx [B, ctx, d]` -> the new `h` and the self-attention probabilities
    /// `[B, heads, H, H]`.
    fn forward(&self, h: Tensor<3>, ctx: Tensor<3>) -> (Tensor<3>, Tensor<4>) {
        let x = self.ln1.forward(h.clone());
        let (a, p) = self.self_attn.forward(x.clone(), x);
        let h = h + a;
        let (c, _) = self.cross_attn.forward(self.ln2.forward(h.clone()), ctx);
        let h = h + c;
        let h = h.clone() + self.mlp.forward(self.ln3.forward(h), silu);
        (h, p)
    }
}

/// The velocity field (module `dec`).
#[derive(Module, Debug)]
struct Decoder {
    in_proj: Linear,
    pos_emb: Param<Tensor<2>>,
    time_fc1: Linear,
    time_fc2: Linear,
    layers: Vec<DecoderLayer>,
    norm: LayerNorm,
    out: Linear,
}

impl Decoder {
    /// `x [B, H, A]`, flow times `tau [B, 1, 1]` (one for the chunk) or `[B, H, 1]` (one per
    /// action), `ctx [B, ctx, d]` -> velocity `[B, H, A]` and the self-attention probabilities
    /// averaged over layers and heads, `[B, H, H]`.
    fn forward(&self, x: Tensor<3>, tau: Tensor<3>, ctx: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let time = self.time_fc2.forward(silu(self.time_fc1.forward(tau)));
        let mut h = self.in_proj.forward(x) + self.pos_emb.val().unsqueeze_dim(0) + time;
        let mut probs = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            let (next, p) = layer.forward(h, ctx.clone());
            h = next;
            probs.push(p);
        }
        // Every layer has the same heads: the mean over [layers x heads] is the mean of both.
        let attention = Tensor::cat(probs, 1).mean_dim(1).squeeze_dim(1);
        (self.out.forward(self.norm.forward(h)), attention)
    }
}

/// `x` with its first `d` actions set to the committed `prefix`, and the flow time of every action:
/// 1 for the committed ones (clean data, which the flow holds fixed), `tau` for the rest
/// (training-time action conditioning, `docs/ZOO.md`, "Committed prefixes").
fn inpaint(x: Tensor<3>, prefix: &Tensor<3>, d: usize, tau: f64) -> (Tensor<3>, Tensor<3>) {
    let [b, h, a] = x.dims();
    let device = x.device();
    let times = Tensor::full([b, h, 1], tau as f32, &device).slice_fill([0..b, 0..d, 0..1], 1.0);
    (x.slice_assign([0..b, 0..d, 0..a], prefix.clone()), times)
}

/// The full model: `state`, `task`, `noise` [, `prefix`] -> `actions`, `features`, `attention`,
/// `future_states`.
#[derive(Module, Debug)]
pub struct FastWam {
    enc: FastWamEncoder,
    ctx_proj: Linear,
    task_proj: Linear,
    future_head: Mlp,
    dec: Decoder,
    horizon: usize,
    action_dim: usize,
    state_dim: usize,
    ctx: usize,
    future: usize,
    flow_steps: usize,
    attention_step: usize,
}

impl FastWam {
    /// The card's model, with untrained weights.
    pub fn new(card: &ModelCard, device: &Device) -> Result<Self> {
        let a = card.fastwam_arch()?;
        let (d, h, s, t) = (a.d, card.horizon, card.state_dim, card.instructions.len());
        let layer = || DecoderLayer {
            ln1: layer_norm(d, device),
            self_attn: Attention::new(d, a.heads, device),
            ln2: layer_norm(d, device),
            cross_attn: Attention::new(d, a.heads, device),
            ln3: layer_norm(d, device),
            mlp: Mlp::new(d, a.mlp_hidden, d, device),
        };
        Ok(FastWam {
            enc: FastWamEncoder::new(card, device)?,
            ctx_proj: linear(d, (a.ctx - 1) * d, device),
            task_proj: linear(t, d, device),
            future_head: Mlp::new(d, a.enc_hidden, a.future * s, device),
            dec: Decoder {
                in_proj: linear(card.action_dim, d, device),
                pos_emb: Initializer::Zeros.init([h, d], device),
                time_fc1: linear(1, d, device),
                time_fc2: linear(d, d, device),
                layers: (0..a.layers).map(|_| layer()).collect(),
                norm: layer_norm(d, device),
                out: linear(d, card.action_dim, device),
            },
            horizon: h,
            action_dim: card.action_dim,
            state_dim: s,
            ctx: a.ctx,
            future: a.future,
            flow_steps: a.flow_steps,
            attention_step: a.attention_step,
        })
    }
}

impl Net for FastWam {
    fn run(&self, inputs: &Inputs, device: &Device) -> Result<Vec<crate::Tensor>> {
        let b = inputs.batch();
        let (features, task) = self.enc.forward(inputs, device)?;
        let noise: Tensor<3> =
            inputs.get(inputs.observations(), [b, self.horizon, self.action_dim], device)?;

        let d = features.dims()[1];
        let obs = self.ctx_proj.forward(features.clone()).reshape([b, self.ctx - 1, d]);
        let ctx = Tensor::cat(vec![obs, self.task_proj.forward(task).unsqueeze_dim(1)], 1);
        let future =
            self.future_head.forward(features.clone(), silu).reshape([b, self.future, self.state_dim]);

        let prefix = inputs.prefix(device)?;
        let k_steps = self.flow_steps as f64;
        let mut x = noise;
        let mut attention = None;
        for k in 0..self.flow_steps {
            let tau = k as f64 / k_steps;
            let times = match &prefix {
                Some((c, d)) => {
                    let (held, times) = inpaint(x, c, *d, tau);
                    x = held;
                    times
                }
                None => Tensor::full([b, 1, 1], tau as f32, device),
            };
            let (v, p) = self.dec.forward(x.clone(), times, ctx.clone());
            if k + 1 == self.attention_step {
                attention = Some(p);
            }
            x = x + v.div_scalar(k_steps);
        }
        if let Some((c, d)) = &prefix {
            x = inpaint(x, c, *d, 1.0).0;
        }
        // The card checks 1 <= attention_step <= flow_steps, so the step above ran.
        let attention = attention.expect("attention_step is within flow_steps (checked by the card)");
        Ok(vec![to_tensor(x)?, to_tensor(features)?, to_tensor(attention)?, to_tensor(future)?])
    }
}
