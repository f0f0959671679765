//! The multiply-adds one call of a zoo model takes, from its card's sizes (`docs/ZOO.md`): what a
//! call costs in arithmetic, beside what it costs in bytes of weights. Counted for batch 1; a
//! batch of `B` takes `B` times as many.
//!
//! Every matrix product `[m, k] x [k, n]` counts `m k n`; attention counts its scores (`Q K^T`)
//! and its weighted sum (`P V`); the elementwise work (norms, activations, softmax, gates) is not
//! counted, so the count is a lower bound on the arithmetic.

use tempo_core::Result;

use crate::card::{Family, ModelCard};

/// Multiply-adds of one batch-1 call of the model `card` describes.
pub fn macs_per_call(card: &ModelCard) -> Result<u64> {
    let (s, t, a, h) = (card.state_dim, card.instructions.len(), card.action_dim, card.horizon);
    let [s, t, a, h] = [s, t, a, h].map(|v| v as u64);
    Ok(match card.family {
        Family::Fastwam => {
            let arch = card.fastwam_arch()?;
            let [d, ctx, eh, mlp, layers, steps, future] = [
                arch.d,
                arch.ctx,
                arch.enc_hidden,
                arch.mlp_hidden,
                arch.layers,
                arch.flow_steps,
                arch.future,
            ]
            .map(|v| v as u64);
            let mut encoder = (s + t) * eh + eh * d;
            if arch.image > 0 {
                // Four 4x4 convolutions of stride 2 (channels 3, c, 2c, 2c, 2c), then a Linear.
                let (mut side, c) = (arch.image as u64, arch.cnn as u64);
                let chans = [3, c, 2 * c, 2 * c, 2 * c];
                for w in chans.windows(2) {
                    side /= 2;
                    encoder += side * side * w[1] * w[0] * 16;
                }
                encoder += 2 * c * side * side * eh;
            }
            let context = d * (ctx - 1) * d + t * d;
            let future_head = d * eh + eh * future * s;
            let attention =
                |queries: u64, keys: u64| queries * d * d * 2 + keys * d * d * 2 + 2 * queries * keys * d;
            let layer = attention(h, h) + attention(h, ctx) + 2 * h * d * mlp;
            let step = h * a * d + d + d * d + layers * layer + h * d * a;
            encoder + context + future_head + steps * step
        }
        Family::Motus => {
            let arch = card.motus_arch()?;
            let [eh, f, latent, g] =
                [arch.enc_hidden, arch.feature, arch.latent, arch.gru_hidden].map(|v| v as u64);
            let encoder = (s + t) * eh + eh * f;
            let gru = h * (latent * 3 * g + g * 3 * g);
            encoder + f * latent + f * g + gru + h * g * a
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped cards, counted by hand from docs/ZOO.md's equations.
    #[test]
    fn hand_counted_calls_of_the_shipped_families() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("zoo");
        let fastwam = ModelCard::load(root.join("fastwam-s2")).unwrap();
        let arch = fastwam.fastwam_arch().unwrap();
        assert_eq!(
            (arch.d, arch.ctx, arch.enc_hidden, arch.mlp_hidden, arch.layers, arch.flow_steps, arch.image),
            (128, 4, 256, 512, 2, 5, 0)
        );
        let (s, t, a, h) = (16, 11, 5, 32);
        assert_eq!(
            (fastwam.state_dim, fastwam.instructions.len(), fastwam.action_dim, fastwam.horizon),
            (s, t, a, h)
        );
        // encoder 27*256 + 256*128 = 39680; context 128*3*128 + 11*128 = 50560;
        // future head 128*256 + 256*8*16 = 65536
        let fixed = 39_680 + 50_560 + 65_536;
        // per layer: self-attention 32*128*128*4 + 2*32*32*128 = 2359296; cross-attention
        // 32*128*128*2 + 4*128*128*2 + 2*32*4*128 = 1212416; MLP 2*32*128*512 = 4194304
        let layer = 2_359_296 + 1_212_416 + 4_194_304;
        // per flow step: in_proj 32*5*128, time 128 + 128*128, two layers, out 32*128*5
        let step = 20_480 + 128 + 16_384 + 2 * layer + 20_480;
        assert_eq!(macs_per_call(&fastwam).unwrap(), (fixed + 5 * step) as u64);
        let motus = ModelCard::load(root.join("motus-s2")).unwrap();
        let m = motus.motus_arch().unwrap();
        assert_eq!((m.enc_hidden, m.feature, m.latent, m.gru_hidden, motus.horizon), (192, 96, 32, 128, 16));
        // encoder 27*192 + 192*96; to_latent 96*32; init 96*128; GRU 16*(32*384 + 128*384); head 16*128*5
        let want = 27 * 192 + 192 * 96 + 96 * 32 + 96 * 128 + 16 * (32 * 384 + 128 * 384) + 16 * 128 * 5;
        assert_eq!(macs_per_call(&motus).unwrap(), want as u64);
        // The image model (8 tasks, a 64-pixel frame, c = 16) adds its CNN: four convolutions at
        // sides 32, 16, 8, 4 (3->16->32->32->32 channels, 16 taps each) and a Linear(32*4*4, 256).
        let img = ModelCard::load(root.join("fastwam-img")).unwrap();
        let cnn = 32 * 32 * 16 * 3 * 16
            + 16 * 16 * 32 * 16 * 16
            + 8 * 8 * 32 * 32 * 16
            + 4 * 4 * 32 * 32 * 16
            + 512 * 256;
        // 8 tasks instead of 11: the encoder, the task token and nothing else change.
        let fixed8 = 24 * 256 + 256 * 128 + 128 * 3 * 128 + 8 * 128 + 65_536;
        assert_eq!(macs_per_call(&img).unwrap(), (fixed8 + cnn + 5 * step) as u64);
    }
}
