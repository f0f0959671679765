//! The Motus-style model (`docs/ZOO.md`): an encoder gives the features, a head maps them to a
//! latent action, and a GRU decodes the latent into the action chunk. Deterministic.

use burn::module::{Initializer, Param};
use burn::nn::{Gru, GruConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};
use tempo_core::Result;

use crate::burn::Net;
use crate::burn::layers::{Inputs, Mlp, linear, to_tensor};
use crate::card::ModelCard;

/// `state`, `task` -> `actions [B, H, A]`, `features [B, feature]`, `latent [B, latent]`.
#[derive(Module, Debug)]
pub struct Motus {
    /// `features = tanh(fc2(ReLU(fc1(concat(state, task)))))`.
    enc: Mlp,
    to_latent: Linear,
    init: Linear,
    step_emb: Param<Tensor<2>>,
    /// PyTorch's `GRU(latent, gru_hidden, batch_first=True)`: burn's default `reset_after = true`
    /// is PyTorch's `n = tanh(W_in x + b_in + r * (W_hn h + b_hn))`.
    gru: Gru,
    head: Linear,
}

impl Motus {
    /// The card's model, with untrained weights.
    pub fn new(card: &ModelCard, device: &Device) -> Result<Self> {
        let a = card.motus_arch()?;
        let i = card.state_dim + card.instructions.len();
        Ok(Motus {
            enc: Mlp::new(i, a.enc_hidden, a.feature, device),
            to_latent: linear(a.feature, a.latent, device),
            init: linear(a.feature, a.gru_hidden, device),
            step_emb: Initializer::Zeros.init([card.horizon, a.latent], device),
            gru: GruConfig::new(a.latent, a.gru_hidden, true).init(device),
            head: linear(a.gru_hidden, card.action_dim, device),
        })
    }
}

impl Net for Motus {
    fn run(&self, inputs: &Inputs, device: &Device) -> Result<Vec<crate::Tensor>> {
        let (state, task) = inputs.state_task(device)?;
        let features = tanh(self.enc.forward(Tensor::cat(vec![state, task], 1), relu));
        let latent = self.to_latent.forward(features.clone());
        let h0 = tanh(self.init.forward(features.clone()));
        let steps = latent.clone().unsqueeze_dim(1) + self.step_emb.val().unsqueeze_dim(0);
        let actions = self.head.forward(self.gru.forward(steps, Some(h0)));
        Ok(vec![to_tensor(actions)?, to_tensor(features)?, to_tensor(latent)?])
    }
}
