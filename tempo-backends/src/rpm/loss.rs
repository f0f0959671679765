//! The training loss (`docs/MONITOR.md`, "Training objective").
//!
//! The loss of a batch is the mean over its episodes of
//! `BCE(v, y) + smooth * mean |(v_t - v_{t-1}) - (y_t - y_{t-1})| + hcr * mean (v_t^masked - v_t)^2`:
//! BCE is computed from the logits (`max(x, 0) - x y + log(1 + exp(-|x|))`), the smoothness term
//! runs over the consecutive decisions of each episode, and the HCR pass (features zeroed) is
//! compared with the detached unmasked estimate.

use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid};

use super::data::SeqBatch;
use super::model::{Rpm, SeqControl, SeqOutput};
use super::options::TrainOptions;

/// The batch's loss (mean over its episodes), `[1]`.
pub(super) fn objective(
    model: &Rpm,
    batch: &SeqBatch,
    control: &SeqControl,
    opts: &TrainOptions,
    device: &Device,
) -> Tensor<1> {
    batch_loss(model.forward_sequence(batch, control), batch, opts, device)
}

/// The loss of a batch's logits (`docs/MONITOR.md`), `[1]`.
pub(super) fn batch_loss(
    out: SeqOutput,
    batch: &SeqBatch,
    opts: &TrainOptions,
    device: &Device,
) -> Tensor<1> {
    let n = batch.n;
    let episodes = batch.lens.len() as f32;
    let host = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v.clone(), [v.len()]), device);
    // Row r of sorted episode j weighs 1 / (len_j * B): a mean per episode, then over episodes.
    let mut w = vec![0.0; n];
    for (&k, &off) in batch.ks.iter().zip(&batch.offsets) {
        for j in 0..k {
            w[off + j] = 1.0 / (batch.lens[j] as f32 * episodes);
        }
    }
    let w = host(w);
    let x = out.logits;
    let y = host(batch.labels.clone());
    let bce = relu(x.clone()) - x.clone() * y + x.clone().abs().neg().exp().log1p();
    let mut loss = (bce * w.clone()).sum();
    let v = sigmoid(x);
    if opts.smooth > 0.0 && batch.ks.len() > 1 {
        let (mut cur, mut prev, mut dy, mut wp) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for l in 1..batch.ks.len() {
            for j in 0..batch.ks[l] {
                let (c, p) = (batch.offsets[l] + j, batch.offsets[l - 1] + j);
                cur.push(c as i64);
                prev.push(p as i64);
                dy.push(batch.labels[c] - batch.labels[p]);
                wp.push(1.0 / ((batch.lens[j] - 1) as f32 * episodes));
            }
        }
        let int = |v: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), device);
        let dv = v.clone().select(0, int(cur)) - v.clone().select(0, int(prev));
        let smooth = ((dv - host(dy)).abs() * host(wp)).sum();
        loss = loss + smooth.mul_scalar(opts.smooth);
    }
    if let Some(masked) = out.masked_logits {
        let gap = sigmoid(masked) - v.detach();
        loss = loss + (gap.clone() * gap * w).sum().mul_scalar(opts.hcr);
    }
    loss
}

/// `BCE + smooth * smooth_term` of one episode from its logits `x` and labels `y`.
pub(super) fn episode_loss(x: &[f64], y: &[f64], smooth: f64) -> f64 {
    let n = x.len() as f64;
    let bce: f64 =
        x.iter().zip(y).map(|(&x, &y)| x.max(0.0) - x * y + (-x.abs()).exp().ln_1p()).sum::<f64>() / n;
    if x.len() < 2 {
        return bce;
    }
    let v: Vec<f64> = x.iter().map(|&x| 1.0 / (1.0 + (-x).exp())).collect();
    let pairs = (1..v.len()).map(|t| ((v[t] - v[t - 1]) - (y[t] - y[t - 1])).abs()).sum::<f64>() / (n - 1.0);
    bce + smooth * pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rpm::{Decision, EpisodeSeq, RpmConfig};

    #[test]
    fn the_loss_by_hand() {
        // Logits 0 give v = 0.5 and BCE = ln 2 whatever the label.
        // Episode A, labels [0.5, 1]: BCE ln 2, smooth |(0.5 - 0.5) - (1 - 0.5)| = 0.5.
        // Episode B, label [0.25]: BCE ln 2, no pair.
        // HCR with masked logits ln 3 (v = 0.75): 0.25^2 at every decision.
        let cfg = RpmConfig::small(1, 1, 1).with_n_max(2);
        let dec = |label: f32| Decision { features: vec![0.0], slice: vec![0.0], n_t: 1, t: 0, label };
        let a = EpisodeSeq { task: 0, decisions: vec![dec(0.5), dec(1.0)] };
        let b = EpisodeSeq { task: 0, decisions: vec![dec(0.25)] };
        let batch = SeqBatch::new(&cfg, &[&a, &b]).unwrap();
        let device = Device::flex();
        let out = |masked: Option<f32>| SeqOutput {
            logits: Tensor::zeros([3], &device),
            masked_logits: masked.map(|x| Tensor::full([3], x, &device)),
        };
        let opts = TrainOptions::default();
        let ln2 = std::f64::consts::LN_2;
        let want = ln2 + 0.5 * 0.1 * 0.5;
        let got = batch_loss(out(None), &batch, &opts, &device).into_scalar::<f32>() as f64;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        let got = batch_loss(out(Some(3f32.ln())), &batch, &opts, &device).into_scalar::<f32>() as f64;
        assert!((got - (want + 0.05 * 0.0625)).abs() < 1e-6, "{got}");
        // The held-out loss is the same formula, per episode on the host.
        let host = (episode_loss(&[0.0, 0.0], &[0.5, 1.0], 0.1) + episode_loss(&[0.0], &[0.25], 0.1)) / 2.0;
        assert!((host - want).abs() < 1e-12);
        // Stable for large logits: BCE(x = 100, y = 1) = 0 and BCE(x = -100, y = 1) = 100.
        assert!(episode_loss(&[100.0], &[1.0], 0.0).abs() < 1e-12);
        assert!((episode_loss(&[-100.0], &[1.0], 0.0) - 100.0).abs() < 1e-9);
    }
}
