//! The RPM in PyTorch's names and layout: the `state_dict` keys and shapes of `docs/MONITOR.md`,
//! the conversion from and to the burn module, and PyTorch's default initialisation.
//!
//! PyTorch stores `Linear` weights `[out, in]` and the fused GRU / LSTM weights `[G * d, in]` (rows
//! r, z, n or i, f, g, o); burn keeps their transposes. [`Rpm::to_torch`] and [`Rpm::from_torch`]
//! convert, and [`check_state_dict`] refuses a dictionary with a missing, unexpected or misshapen
//! key: a partial load would run with random weights.

use burn::module::Param;
use burn::nn::{Embedding, Linear};
use burn::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tempo_core::{Error, Result};

use super::cell::{Mlp, RnnCell, transposed};
use super::config::{Core, RpmConfig};
use super::model::Rpm;
use super::state_dict::{StateDict, check_state_dict, torch_shapes};

impl Rpm {
    /// A freshly initialised monitor: PyTorch's default initialisation (`Linear`, GRU and LSTM
    /// weights and biases `U(-1/sqrt(fan), 1/sqrt(fan))`, embeddings and `e0` `N(0, 1)`), drawn
    /// from a ChaCha8 stream seeded with `seed`, so the same seed gives the same weights on every
    /// device.
    pub fn new(cfg: &RpmConfig, seed: u64, device: &Device) -> Result<Rpm> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut dict = StateDict::new();
        let mut fan_in = 1;
        for (key, shape) in torch_shapes(cfg) {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = if key.ends_with("emb.weight") || key == "e0" {
                (0..n).map(|_| normal(&mut rng)).collect()
            } else {
                // A Linear's bound is 1/sqrt(in) for weight and bias (its weight comes first);
                // a recurrent layer's is 1/sqrt(hidden).
                if key.starts_with("act_gru") || key.starts_with("core") {
                    fan_in = cfg.d;
                } else if key.ends_with(".weight") {
                    fan_in = shape[1];
                }
                let k = 1.0 / (fan_in as f32).sqrt();
                (0..n).map(|_| (rng.random::<f32>() * 2.0 - 1.0) * k).collect()
            };
            dict.insert(key, crate::Tensor { shape, data });
        }
        Rpm::from_torch(cfg, &dict, device)
    }

    /// Builds the module from a PyTorch `state_dict`; fails with [`Error::ModelFile`] (naming
    /// the key) unless its keys and shapes are exactly [`torch_shapes`].
    pub fn from_torch(cfg: &RpmConfig, dict: &StateDict, device: &Device) -> Result<Rpm> {
        cfg.validate()?;
        check_state_dict(cfg, dict).map_err(|reason| Error::model_file("<state dict>", reason))?;
        let get = |key: &str| -> Result<&crate::Tensor> {
            dict.get(key).ok_or_else(|| Error::model_file("<state dict>", format!("key `{key}` missing")))
        };
        let param2 = |key: &str, transpose: bool| -> Result<Param<Tensor<2>>> {
            let t = get(key)?;
            let (rows, cols) = (t.shape[0], t.shape[1]);
            let data = if transpose { transposed(&t.data, rows, cols) } else { t.data.clone() };
            let shape = if transpose { [cols, rows] } else { [rows, cols] };
            Ok(Param::from_data(TensorData::new(data, shape), device))
        };
        let param1 = |key: &str| -> Result<Param<Tensor<1>>> {
            let t = get(key)?;
            Ok(Param::from_data(TensorData::new(t.data.clone(), [t.data.len()]), device))
        };
        let lin = |prefix: &str| -> Result<Linear> {
            Ok(Linear {
                weight: param2(&format!("{prefix}.weight"), true)?,
                bias: Some(param1(&format!("{prefix}.bias"))?),
            })
        };
        let mlp = |prefix: &str| -> Result<Mlp> {
            Ok(Mlp { fc1: lin(&format!("{prefix}.fc1"))?, fc2: lin(&format!("{prefix}.fc2"))? })
        };
        let emb = |key: &str| -> Result<Embedding> { Ok(Embedding { weight: param2(key, false)? }) };
        let rnn = |prefix: &str, suffix: &str, lstm: bool| -> Result<RnnCell> {
            let part = |name: &str| get(&format!("{prefix}.{name}{suffix}"));
            Ok(RnnCell::from_torch(
                part("weight_ih")?,
                part("weight_hh")?,
                part("bias_ih")?,
                part("bias_hh")?,
                lstm,
                device,
            ))
        };
        Ok(Rpm {
            obs: mlp("obs")?,
            act_gru: rnn("act_gru", "_l0", false)?,
            len_emb: emb("len_emb.weight")?,
            e0: param1("e0")?,
            v: mlp("v")?,
            pos_emb: emb("pos_emb.weight")?,
            core: rnn("core", "", cfg.core == Core::Lstm)?,
            task_emb: emb("task_emb.weight")?,
            head: mlp("head")?,
            n_max: cfg.n_max,
            t_max: cfg.t_max,
        })
    }

    /// The PyTorch `state_dict` of the module (names of `docs/MONITOR.md`, PyTorch's layout).
    pub fn to_torch(&self) -> Result<StateDict> {
        fn host<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
            t.try_into_vec_as::<f32>().map_err(|e| Error::backend("burn", e))
        }
        let mut dict = StateDict::new();
        let put2 = |dict: &mut StateDict, key: String, p: &Param<Tensor<2>>, transpose: bool| -> Result<()> {
            let [rows, cols] = p.val().dims();
            let data = host(p.val())?;
            let (shape, data) = if transpose {
                (vec![cols, rows], transposed(&data, rows, cols))
            } else {
                (vec![rows, cols], data)
            };
            dict.insert(key, crate::Tensor { shape, data });
            Ok(())
        };
        let put1 = |dict: &mut StateDict, key: String, p: &Param<Tensor<1>>| -> Result<()> {
            let data = host(p.val())?;
            dict.insert(key, crate::Tensor { shape: vec![data.len()], data });
            Ok(())
        };
        for (prefix, mlp) in [("obs", &self.obs), ("v", &self.v), ("head", &self.head)] {
            for (name, l) in [("fc1", &mlp.fc1), ("fc2", &mlp.fc2)] {
                put2(&mut dict, format!("{prefix}.{name}.weight"), &l.weight, true)?;
                let bias = l.bias.as_ref().expect("every Linear of the RPM has a bias");
                put1(&mut dict, format!("{prefix}.{name}.bias"), bias)?;
            }
        }
        for (prefix, suffix, cell) in [("act_gru", "_l0", &self.act_gru), ("core", "", &self.core)] {
            put2(&mut dict, format!("{prefix}.weight_ih{suffix}"), &cell.weight_ih, true)?;
            put2(&mut dict, format!("{prefix}.weight_hh{suffix}"), &cell.weight_hh, true)?;
            put1(&mut dict, format!("{prefix}.bias_ih{suffix}"), &cell.bias_ih)?;
            put1(&mut dict, format!("{prefix}.bias_hh{suffix}"), &cell.bias_hh)?;
        }
        for (key, e) in [("len_emb", &self.len_emb), ("pos_emb", &self.pos_emb), ("task_emb", &self.task_emb)]
        {
            put2(&mut dict, format!("{key}.weight"), &e.weight, false)?;
        }
        put1(&mut dict, "e0".into(), &self.e0)?;
        Ok(dict)
    }
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    tempo_core::normal::box_muller(u1, rng.random()).0 as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rpm::data::tests::{dev, host};

    #[test]
    fn parameter_counts() {
        // small(8, 2, 5): d = 32, hh = 32, n_max = 32, t_max = 64, A = 5, T = 2.
        //   obs.fc1 8*32 + 32 = 288, obs.fc2 32*32 + 32 = 1056
        //   act_gru 3*32*5 + 3*32*32 + 2*96 = 480 + 3072 + 192 = 3744
        //   len_emb 33*32 = 1056, e0 32, v.fc1 1*32 + 32 = 64, v.fc2 1056, pos_emb 64*32 = 2048
        //   core (GRUCell) 3*32*32 * 2 + 2*96 = 6336, task_emb 2*32 = 64
        //   head.fc1 96*32 + 32 = 3104, head.fc2 32 + 1 = 33
        //   total 18881
        let small = RpmConfig::small(8, 2, 5);
        assert_eq!(Rpm::new(&small, 0, &dev()).unwrap().num_params(), 18881);
        let lstm = small.with_core(Core::Lstm);
        assert_eq!(Rpm::new(&lstm, 0, &dev()).unwrap().num_params(), 18881 + 4 * 32 * 64 + 256 - 6336);
        let paper = RpmConfig::paper(128, 8, 5);
        let n = Rpm::new(&paper, 0, &dev()).unwrap().num_params();
        println!("paper(128, 8, 5) parameters: {n}");
        assert_eq!(n, paper.num_params());
        assert_eq!(n, 2_201_409);
        assert!((2_000_000..2_500_000).contains(&n), "{n}");
        assert_eq!(torch_shapes(&paper).iter().map(|(_, s)| s.iter().product::<usize>()).sum::<usize>(), n);
    }

    #[test]
    fn state_dict_is_pytorch_layout_and_round_trips() {
        let cfg = RpmConfig::small(3, 2, 2).with_d(4).with_hh(5).with_n_max(3).with_t_max(4);
        let model = Rpm::new(&cfg, 1, &dev()).unwrap();
        let dict = model.to_torch().unwrap();
        let keys: Vec<_> =
            torch_shapes(&cfg).into_iter().map(|(k, s)| (k.clone(), dict[&k].shape.clone(), s)).collect();
        assert_eq!(keys.len(), 24);
        for (k, got, want) in &keys {
            assert_eq!(got, want, "{k}");
        }
        assert_eq!(dict["obs.fc1.weight"].shape, [4, 3]); // [out, in]
        assert_eq!(dict["act_gru.weight_ih_l0"].shape, [12, 2]);
        assert_eq!(dict["head.fc1.weight"].shape, [5, 12]);
        // z_o by hand from the PyTorch tensors: relu(W1 x + b1), then W2 . + b2.
        let x = [0.3f32, -1.2, 0.5];
        let (w1, b1) = (&dict["obs.fc1.weight"].data, &dict["obs.fc1.bias"].data);
        let (w2, b2) = (&dict["obs.fc2.weight"].data, &dict["obs.fc2.bias"].data);
        let hidden: Vec<f32> =
            (0..4).map(|o| (b1[o] + (0..3).map(|i| w1[o * 3 + i] * x[i]).sum::<f32>()).max(0.0)).collect();
        let want: Vec<f32> =
            (0..4).map(|o| b2[o] + (0..4).map(|i| w2[o * 4 + i] * hidden[i]).sum::<f32>()).collect();
        let got = host(model.z_o(Tensor::from_data([x], &dev())));
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
        let again = Rpm::from_torch(&cfg, &dict, &dev()).unwrap().to_torch().unwrap();
        assert_eq!(again, dict);
    }

    #[test]
    fn the_seed_fixes_the_weights() {
        let cfg = RpmConfig::small(8, 2, 5);
        let a = Rpm::new(&cfg, 7, &dev()).unwrap().to_torch().unwrap();
        let b = Rpm::new(&cfg, 7, &dev()).unwrap().to_torch().unwrap();
        #[allow(deprecated)]
        let on_ndarray = Rpm::new(&cfg, 7, &Device::ndarray()).unwrap().to_torch().unwrap();
        let c = Rpm::new(&cfg, 8, &dev()).unwrap().to_torch().unwrap();
        assert_eq!(a, b);
        assert_eq!(a, on_ndarray);
        assert_ne!(a, c);
        // PyTorch's bounds: obs.fc1 (in 8) within 1/sqrt(8), the GRUs within 1/sqrt(d).
        assert!(a["obs.fc1.weight"].data.iter().all(|w| w.abs() <= 1.0 / 8f32.sqrt()));
        assert!(a["core.weight_hh"].data.iter().all(|w| w.abs() <= 1.0 / 32f32.sqrt()));
    }
}
