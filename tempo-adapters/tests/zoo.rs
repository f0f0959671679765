//! The family adapters over a scripted graph: normalisation, seeded noise, samples, attention, and
//! the errors a bad model output or a mismatched environment gives.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use tempo_adapters::zoo::{FastWam, Motus, standard_normal};
use tempo_backends::{BurnDevice, Graph, ModelCard, Runtime, Tensor};
use tempo_core::{Error, InferRequest, Observation, TaskInfo, WorldActionModel};

/// A graph that returns its noise as actions, the normalised state as features, uniform attention.
struct Echo {
    nan: bool,
    motus: bool,
}

impl Graph for Echo {
    fn runtime(&self) -> Runtime {
        Runtime::Burn(BurnDevice::Flex)
    }

    fn run(&mut self, inputs: &[Tensor]) -> tempo_core::Result<Vec<Tensor>> {
        let n = inputs[0].shape[0];
        let mut features = Vec::new();
        for i in 0..n {
            features.extend_from_slice(&inputs[0].data[i * 3..i * 3 + 3]);
            features.push(inputs[1].data[i * 2 + 1]);
        }
        if self.motus {
            let actions: Vec<f32> = (0..4 * 2).map(|i| i as f32 / 10.0).collect();
            return Ok(vec![
                Tensor { shape: vec![1, 4, 2], data: actions },
                Tensor { shape: vec![1, 4], data: features },
                Tensor { shape: vec![1, 2], data: vec![0.0; 2] },
            ]);
        }
        let mut actions = inputs[2].data.clone();
        if self.nan {
            actions[3] = f32::NAN;
        }
        Ok(vec![
            Tensor { shape: vec![n, 4, 2], data: actions },
            Tensor { shape: vec![n, 4], data: features },
            Tensor { shape: vec![n, 4, 4], data: vec![0.25; n * 16] },
            Tensor { shape: vec![n, 1, 3], data: vec![0.0; n * 3] },
        ])
    }
}

fn card(family: &str) -> ModelCard {
    let (inputs, outputs, arch) = if family == "fastwam" {
        (
            r#"["state", "task", "noise"]"#,
            r#"["actions", "features", "attention", "future_states"]"#,
            r#"{"d": 4, "heads": 2, "layers": 1, "ctx": 2, "enc_hidden": 4, "mlp_hidden": 4, "flow_steps": 2, "attention_step": 1, "future": 1}"#,
        )
    } else {
        (
            r#"["state", "task"]"#,
            r#"["actions", "features", "latent"]"#,
            r#"{"enc_hidden": 4, "feature": 4, "latent": 2, "gru_hidden": 4}"#,
        )
    };
    let json = format!(
        r#"{{"format": "tempowam-model-card/1", "name": "test-{family}", "family": "{family}",
        "horizon": 4, "default_execution": 3, "state_dim": 3, "action_dim": 2, "feature_dim": 4,
        "instructions": ["go left", "go right"], "arch": {arch},
        "normalization": {{"std_floor": 0.01, "state": {{"mean": [1, 2, 3], "std": [2, 0, 1]}},
                          "action": {{"mean": [0.5, -0.5], "std": [2, 0.001]}}}},
        "inputs": {inputs}, "outputs": {outputs},
        "files": {{"torchscript": "m.pt", "onnx": "m.onnx", "safetensors": "m.safetensors"}}}}"#
    );
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let dir: PathBuf =
        std::env::temp_dir().join(format!("tempo-zoo-test-{family}-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("card.json"), json).unwrap();
    ModelCard::load(&dir).unwrap()
}

fn obs() -> (Observation, TaskInfo) {
    (
        Observation::new(vec![3.0, 2.0, 3.0], "right", "go right"),
        TaskInfo::new("right", "go right", "clean", 20.0),
    )
}

#[test]
fn actions_are_the_seeded_noise_denormalised_and_features_the_normalised_state() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo { nan: false, motus: false })).unwrap();
    let (o, t) = obs();
    let out = m.infer(&InferRequest::new(&o, &t, 42)).unwrap();
    let mut noise = vec![0.0; 8];
    standard_normal(42, &mut noise);
    // action = a_n * max(std, 0.01) + mean, with std [2, 0.001] -> [2, 0.01], mean [0.5, -0.5]
    let want: Vec<f32> = noise
        .iter()
        .enumerate()
        .map(|(i, &z)| if i % 2 == 0 { z * 2.0 + 0.5 } else { z * 0.01 - 0.5 })
        .collect();
    for (g, w) in out.actions.as_slice().iter().zip(&want) {
        assert!((g - w).abs() < 1e-6, "{g} vs {w}");
    }
    // state [3, 2, 3], mean [1, 2, 3], std [2, 0 -> 0.01, 1]: [1, 0, 0]; then the one-hot of task 1.
    assert_eq!(out.features.as_deref(), Some(&[1.0, 0.0, 0.0, 1.0][..]));
    assert!(out.attention.is_none(), "attention only when asked for");
    assert_eq!(m.spec().horizon, 4);
    assert_eq!(m.spec().default_execution, 3);
    assert_eq!(m.spec().feature_dim, Some(4));
}

#[test]
fn sample_zero_of_a_batch_is_the_single_sample_and_the_others_differ() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo { nan: false, motus: false })).unwrap();
    let (o, t) = obs();
    let one = m.infer(&InferRequest::new(&o, &t, 7)).unwrap();
    let five = m.infer(&InferRequest::new(&o, &t, 7).with_samples(5).with_attention(true)).unwrap();
    assert_eq!(one.actions, five.actions);
    assert_eq!(five.num_samples(), 5);
    assert!(five.samples.iter().all(|s| *s != five.actions));
    assert_eq!(five.attention.unwrap().row(0), &[0.25; 4]);
    let again = m.infer(&InferRequest::new(&o, &t, 7)).unwrap();
    assert_eq!(one.actions, again.actions, "same seed, same chunk");
    let other = m.infer(&InferRequest::new(&o, &t, 8)).unwrap();
    assert_ne!(one.actions, other.actions);
}

#[test]
fn nan_in_an_output_is_a_typed_error_naming_the_tensor() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo { nan: true, motus: false })).unwrap();
    let (o, t) = obs();
    let err = m.infer(&InferRequest::new(&o, &t, 1)).unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("output `actions` of model `test-fastwam`") && msg.contains("index 3"), "{msg}");
}

#[test]
fn an_unknown_instruction_or_a_wrong_state_size_says_what_the_model_expects() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo { nan: false, motus: false })).unwrap();
    let t = TaskInfo::new("up", "go up", "clean", 20.0);
    let o = Observation::new(vec![0.0; 3], "up", "go up");
    let msg = m.infer(&InferRequest::new(&o, &t, 1)).unwrap_err().to_string();
    assert!(msg.contains("\"go up\"") && msg.contains("go left"), "{msg}");
    let o = Observation::new(vec![0.0; 5], "right", "go right");
    let err = m.infer(&InferRequest::new(&o, &t, 1)).unwrap_err();
    assert!(matches!(err, Error::Shape { expected: 3, got: 5, .. }), "{err}");
    let msg = card("fastwam").check_env(16, 2).unwrap_err().to_string();
    assert!(msg.contains("state_dim of model card `test-fastwam`") && msg.contains("retrain"), "{msg}");
}

#[test]
fn motus_is_deterministic_and_refuses_samples() {
    let mut m = Motus::with_graph(card("motus"), Box::new(Echo { nan: false, motus: true })).unwrap();
    let (o, t) = obs();
    let out = m.infer(&InferRequest::new(&o, &t, 3)).unwrap();
    // a_n = i / 10 -> i/10 * [2, 0.01] + [0.5, -0.5]
    assert!((out.actions.as_slice()[2] - (0.2 * 2.0 + 0.5)).abs() < 1e-6);
    assert!((out.actions.as_slice()[3] - (0.3 * 0.01 - 0.5)).abs() < 1e-6);
    assert_eq!(m.spec().max_samples, 1);
    assert!(!m.spec().attention);
    let err = m.infer(&InferRequest::new(&o, &t, 3).with_samples(5)).unwrap_err();
    assert!(matches!(err, Error::Capability { .. }), "{err}");
}

#[test]
fn a_card_of_the_wrong_family_or_with_inconsistent_dims_is_refused() {
    assert!(Motus::with_graph(card("fastwam"), Box::new(Echo { nan: false, motus: true })).is_err());
    let dir = std::env::temp_dir().join(format!("tempo-zoo-test-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read_to_string(card("motus").dir().join("card.json")).unwrap();
    std::fs::write(dir.join("card.json"), good.replace(r#""mean": [1, 2, 3]"#, r#""mean": [1, 2]"#)).unwrap();
    let msg = ModelCard::load(&dir).unwrap_err().to_string();
    assert!(msg.contains("normalization.state has 2 means"), "{msg}");
}
