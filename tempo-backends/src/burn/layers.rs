//! Pieces both families share: multi-head attention that also returns its probabilities, a
//! two-layer MLP, and the conversion between [`crate::Tensor`] and burn tensors (graph inputs,
//! checked against the card as they are read, and outputs).

use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use tempo_core::{Error, Result};

use crate::card::ModelCard;
use crate::graph::Part;

/// LayerNorm epsilon of both families (`docs/ZOO.md`, PyTorch's default).
const LN_EPS: f64 = 1e-5;

/// `Linear(i, o)`: `y = x W^T + b`.
pub fn linear(i: usize, o: usize, device: &Device) -> Linear {
    LinearConfig::new(i, o).init(device)
}

/// `LayerNorm(d)` with weight, bias and eps `1e-5`.
pub fn layer_norm(d: usize, device: &Device) -> LayerNorm {
    LayerNormConfig::new(d).with_epsilon(LN_EPS).init(device)
}

/// `fc2(act(fc1(x)))`.
#[derive(Module, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// `Linear(i, hidden)` then `Linear(hidden, o)`.
    pub fn new(i: usize, hidden: usize, o: usize, device: &Device) -> Self {
        Mlp { fc1: linear(i, hidden, device), fc2: linear(hidden, o, device) }
    }

    /// `fc2(act(fc1(x)))`.
    pub fn forward<const D: usize>(&self, x: Tensor<D>, act: fn(Tensor<D>) -> Tensor<D>) -> Tensor<D> {
        self.fc2.forward(act(self.fc1.forward(x)))
    }
}

/// Multi-head attention with its own `q`, `k`, `v`, `o: Linear(d, d)`; no mask.
#[derive(Module, Debug)]
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    /// Attention of width `d` over `heads` heads (`d` divisible by `heads`, checked by the card).
    pub fn new(d: usize, heads: usize, device: &Device) -> Self {
        Attention {
            q: linear(d, d, device),
            k: linear(d, d, device),
            v: linear(d, d, device),
            o: linear(d, d, device),
            heads,
        }
    }

    /// `q_in [B, Lq, d]`, `kv_in [B, Lk, d]` -> output `[B, Lq, d]` and probabilities
    /// `softmax(Q K^T / sqrt(head_dim))` over the key axis, `[B, heads, Lq, Lk]`.
    pub fn forward(&self, q_in: Tensor<3>, kv_in: Tensor<3>) -> (Tensor<3>, Tensor<4>) {
        let [b, lq, d] = q_in.dims();
        let head_dim = d / self.heads;
        let split = |x: Tensor<3>| {
            let [b, l, _] = x.dims();
            x.reshape([b, l, self.heads, head_dim]).swap_dims(1, 2)
        };
        let q = split(self.q.forward(q_in));
        let k = split(self.k.forward(kv_in.clone()));
        let v = split(self.v.forward(kv_in));
        let scale = 1.0 / (head_dim as f64).sqrt();
        let p = softmax(q.matmul(k.swap_dims(2, 3)).mul_scalar(scale), 3);
        let out = p.clone().matmul(v).swap_dims(1, 2).reshape([b, lq, d]);
        (self.o.forward(out), p)
    }
}

/// A graph's inputs in the card's order, checked by name and shape as they are read.
#[derive(Debug)]
pub struct Inputs<'a> {
    inputs: &'a [crate::Tensor],
    names: &'a [String],
    batch: usize,
    state_dim: usize,
    tasks: usize,
    image: Option<usize>,
    horizon: usize,
    action_dim: usize,
}

impl<'a> Inputs<'a> {
    /// The inputs of `part` of `card`; fails unless there is one per name the card lists (and,
    /// where the part [`inpaints`](super::inpaints), an optional `prefix` after them) and the
    /// batch (the first input's leading dimension) is at least 1.
    pub fn new(inputs: &'a [crate::Tensor], card: &'a ModelCard, part: Part) -> Result<Self> {
        let (names, _, _) = card.part(part)?;
        let optional = usize::from(super::inpaints(card, part));
        if !(names.len()..=names.len() + optional).contains(&inputs.len()) {
            return Err(Error::Shape {
                what: format!("number of graph inputs (want {names:?})"),
                expected: names.len(),
                got: inputs.len(),
                hint: "pass the inputs the model card lists, in its order",
            });
        }
        let batch = inputs[0].shape.first().copied().unwrap_or(0);
        if batch == 0 {
            return Err(Error::Shape {
                what: format!("batch size of input `{}` of shape {:?}", names[0], inputs[0].shape),
                expected: 1,
                got: 0,
                hint: "a forward pass needs at least one sample",
            });
        }
        Ok(Inputs {
            inputs,
            names,
            batch,
            state_dim: card.state_dim,
            tasks: card.instructions.len(),
            image: card.image_side(),
            horizon: card.horizon,
            action_dim: card.action_dim,
        })
    }

    /// The optional input after the card's, `prefix [B, d, action_dim]` with `1 <= d < horizon`
    /// (`None` when it was not passed).
    pub fn prefix(&self, device: &Device) -> Result<Option<(Tensor<3>, usize)>> {
        let Some(t) = self.inputs.get(self.names.len()) else { return Ok(None) };
        let d = t.shape.get(1).copied().unwrap_or(0);
        let want = [self.batch, d, self.action_dim];
        if t.shape != want || t.data.len() != want.iter().product::<usize>() || d == 0 || d >= self.horizon {
            return Err(Error::Shape {
                what: format!(
                    "input `prefix` of shape {:?} (want [{}, d, {}], 1 <= d < {})",
                    t.shape, self.batch, self.action_dim, self.horizon
                ),
                expected: want.iter().product(),
                got: t.data.len(),
                hint: "commit between 1 and horizon - 1 whole actions per sample, or pass no prefix",
            });
        }
        Ok(Some((Tensor::from_data(TensorData::new(t.data.clone(), want), device), d)))
    }

    /// The batch size `B`.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The first two inputs, `state [B, state_dim]` and `task [B, instructions]`, of every part.
    pub fn state_task(&self, device: &Device) -> Result<(Tensor<2>, Tensor<2>)> {
        Ok((
            self.get(0, [self.batch, self.state_dim], device)?,
            self.get(1, [self.batch, self.tasks], device)?,
        ))
    }

    /// How many observation inputs come first (`state`, `task` and, for an image model, `image`):
    /// the index of the next input.
    pub fn observations(&self) -> usize {
        if self.image.is_some() { 3 } else { 2 }
    }

    /// The third input of an image model, `image [B, 3, side, side]`.
    pub fn image(&self, device: &Device) -> Result<Tensor<4>> {
        let side = self.image.ok_or_else(|| {
            Error::config("model card", "describes a state-only model: it has no `image` input")
        })?;
        self.get(2, [self.batch, 3, side, side], device)
    }

    /// Input `i` on `device`; [`Error::Shape`] naming it unless its shape is `want`.
    pub fn get<const D: usize>(&self, i: usize, want: [usize; D], device: &Device) -> Result<Tensor<D>> {
        let t = &self.inputs[i];
        if t.shape != want || t.data.len() != want.iter().product::<usize>() {
            return Err(Error::Shape {
                what: format!("input `{}` of shape {:?} (want {want:?})", self.names[i], t.shape),
                expected: want.iter().product(),
                got: t.data.len(),
                hint: "feed the shapes the model card implies: state [B, state_dim], task [B, instructions], image [B, 3, side, side] (image models), noise [B, horizon, action_dim]",
            });
        }
        Ok(Tensor::from_data(TensorData::new(t.data.clone(), want), device))
    }
}

/// A burn tensor back as a row-major [`crate::Tensor`].
pub fn to_tensor<const D: usize>(t: Tensor<D>) -> Result<crate::Tensor> {
    let shape = t.dims().to_vec();
    let data = t.try_into_vec_as::<f32>().map_err(|e| Error::backend("burn", e))?;
    crate::Tensor::new(shape, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::burn::tests::test_card;

    #[test]
    fn attention_probabilities_sum_to_one_over_keys() {
        let device = Device::flex();
        let attn = Attention::new(8, 2, &device);
        let q = Tensor::<3>::ones([3, 4, 8], &device);
        let kv = Tensor::<3>::from_data(
            TensorData::new((0..3 * 5 * 8).map(|i| (i as f32 * 0.37).sin()).collect(), [3, 5, 8]),
            &device,
        );
        let (out, p) = attn.forward(q, kv);
        assert_eq!(out.dims(), [3, 4, 8]);
        assert_eq!(p.dims(), [3, 2, 4, 5]);
        let sums = to_tensor(p.sum_dim(3)).unwrap();
        assert!(sums.data.iter().all(|s| (s - 1.0).abs() < 1e-6), "{sums:?}");
    }

    #[test]
    fn inputs_are_checked_by_name() {
        let device = Device::flex();
        let card = test_card();
        let state = crate::Tensor::new(vec![2, 16], vec![0.0; 32]).unwrap();
        let task = crate::Tensor::new(vec![1, 2], vec![0.0; 2]).unwrap();
        let noise = crate::Tensor::new(vec![2, 3, 5], vec![0.0; 30]).unwrap();
        let ins = [state, task, noise];
        let inputs = Inputs::new(&ins, &card, Part::Model).unwrap();
        assert_eq!(inputs.batch(), 2);
        let e = inputs.state_task(&device).unwrap_err().to_string();
        assert!(e.contains("input `task` of shape [1, 2] (want [2, 2])"), "{e}");
        assert_eq!(inputs.get(2, [2, 3, 5], &device).unwrap().dims(), [2, 3, 5]);
        let e = Inputs::new(&ins[..2], &card, Part::Model).unwrap_err().to_string();
        assert!(e.contains("number of graph inputs"), "{e}");
    }

    #[test]
    fn round_trip_keeps_shape_and_values() {
        let device = Device::flex();
        let t = crate::Tensor::new(vec![1, 2, 3], (0..6).map(|i| i as f32).collect()).unwrap();
        let card = test_card();
        let ins = [t.clone(), t.clone(), t.clone()];
        let b: Tensor<3> = Inputs::new(&ins, &card, Part::Model).unwrap().get(0, [1, 2, 3], &device).unwrap();
        assert_eq!(to_tensor(b).unwrap(), t);
    }
}
