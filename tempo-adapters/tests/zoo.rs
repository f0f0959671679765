//! The family adapters over a scripted graph: normalisation, seeded noise, samples, attention, and
//! the errors a bad model output or a mismatched environment gives.

use std::sync::{Arc, Mutex};

use tempo_adapters::zoo::{FastWam, Motus, standard_normal};
use tempo_backends::{BurnDevice, Graph, ModelCard, Runtime, Tensor};
use tempo_core::{Error, Image, InferRequest, Observation, TaskInfo, WorldActionModel};

/// A graph that returns its noise (the last input) as actions, the normalised state as features,
/// uniform attention; it keeps the inputs of its last call. One that inpaints returns the noise
/// (input 2) with each sample's first actions replaced by its prefix (input 3).
struct Echo {
    nan: bool,
    motus: bool,
    inpaint: bool,
    seen: Arc<Mutex<Vec<Tensor>>>,
}

impl Echo {
    fn new(nan: bool, motus: bool) -> Self {
        Echo { nan, motus, inpaint: false, seen: Arc::default() }
    }
}

impl Graph for Echo {
    fn runtime(&self) -> Runtime {
        Runtime::Burn(BurnDevice::Flex)
    }

    fn inpaints(&self) -> bool {
        self.inpaint
    }

    fn run(&mut self, inputs: &[Tensor]) -> tempo_core::Result<Vec<Tensor>> {
        *self.seen.lock().unwrap() = inputs.to_vec();
        if self.inpaint && inputs.len() == 4 {
            let (noise, prefix) = (&inputs[2], &inputs[3]);
            let mut actions = noise.data.clone();
            let d = prefix.shape[1] * 2;
            for (a, p) in actions.chunks_mut(8).zip(prefix.data.chunks(d)) {
                a[..d].copy_from_slice(p);
            }
            let echo = Echo::new(false, false).run(&inputs[..3])?;
            return Ok(
                [vec![Tensor { shape: noise.shape.clone(), data: actions }], echo[1..].to_vec()].concat()
            );
        }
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
        let mut actions = inputs[inputs.len() - 1].data.clone();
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

/// The JSON of a tiny card of `family`; a FastWAM-style card reads `image`x`image` images when
/// `image` is not 0.
fn card_json(family: &str, image: usize) -> String {
    let (inputs, outputs, arch) = if family == "fastwam" {
        (
            if image > 0 {
                r#"["state", "task", "image", "noise"]"#
            } else {
                r#"["state", "task", "noise"]"#
            },
            r#"["actions", "features", "attention", "future_states"]"#,
            format!(
                r#"{{"d": 4, "heads": 2, "layers": 1, "ctx": 2, "enc_hidden": 4, "mlp_hidden": 4, "flow_steps": 2, "attention_step": 1, "future": 1, "image": {image}, "cnn": 2}}"#
            ),
        )
    } else {
        (
            r#"["state", "task"]"#,
            r#"["actions", "features", "latent"]"#,
            r#"{"enc_hidden": 4, "feature": 4, "latent": 2, "gru_hidden": 4}"#.to_owned(),
        )
    };
    format!(
        r#"{{"format": "tempowam-model-card/1", "name": "test-{family}", "family": "{family}",
        "horizon": 4, "default_execution": 3, "state_dim": 3, "action_dim": 2, "feature_dim": 4,
        "instructions": ["go left", "go right"], "arch": {arch},
        "normalization": {{"std_floor": 0.01, "state": {{"mean": [1, 2, 3], "std": [2, 0, 1]}},
                          "action": {{"mean": [0.5, -0.5], "std": [2, 0.001]}}}},
        "inputs": {inputs}, "outputs": {outputs},
        "files": {{"torchscript": "m.pt", "onnx": "m.onnx", "safetensors": "m.safetensors"}}}}"#
    )
}

/// Loads `json` as a card from a scratch folder, which it then removes; the error if it is refused.
fn load_card(json: &str) -> tempo_core::Result<ModelCard> {
    let dir = tempfile::Builder::new().prefix("tempo-zoo-test-").tempdir().unwrap();
    std::fs::write(dir.path().join("card.json"), json).unwrap();
    ModelCard::load(dir.path())
}

fn card(family: &str) -> ModelCard {
    load_card(&card_json(family, 0)).unwrap()
}

fn obs() -> (Observation, TaskInfo) {
    (
        Observation::new(vec![3.0, 2.0, 3.0], "right", "go right"),
        TaskInfo::new("right", "go right", "clean", 20.0),
    )
}

#[test]
fn actions_are_the_seeded_noise_denormalised_and_features_the_normalised_state() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo::new(false, false))).unwrap();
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
fn noise_scale_multiplies_the_flow_noise_and_is_validated() {
    let scaled = |scale: &str| {
        card_json("fastwam", 0).replacen(
            r#""horizon": 4"#,
            &format!(r#""noise_scale": {scale}, "horizon": 4"#),
            1,
        )
    };
    let mut m =
        FastWam::with_graph(load_card(&scaled("0.25")).unwrap(), Box::new(Echo::new(false, false))).unwrap();
    let (o, t) = obs();
    let out = m.infer(&InferRequest::new(&o, &t, 42)).unwrap();
    let mut noise = vec![0.0; 8];
    standard_normal(42, &mut noise);
    // The Echo graph returns its noise input: 0.25 z, denormalised as in the test above.
    for (i, (g, &z)) in out.actions.as_slice().iter().zip(&noise).enumerate() {
        let w = if i % 2 == 0 { 0.25 * z * 2.0 + 0.5 } else { 0.25 * z * 0.01 - 0.5 };
        assert!((g - w).abs() < 1e-6, "{g} vs {w}");
    }
    // Zero is deterministic: the mean action whatever the seed.
    let mut m =
        FastWam::with_graph(load_card(&scaled("0")).unwrap(), Box::new(Echo::new(false, false))).unwrap();
    let a = m.infer(&InferRequest::new(&o, &t, 1)).unwrap();
    assert_eq!(a.actions.as_slice(), &[0.5, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5, -0.5]);
    for bad in ["-0.5", "1e39"] {
        let err = load_card(&scaled(bad)).unwrap_err().to_string();
        assert!(err.contains("noise_scale"), "{bad}: {err}");
    }
    let motus = card_json("motus", 0).replacen(r#""horizon": 4"#, r#""noise_scale": 0.5, "horizon": 4"#, 1);
    let err = load_card(&motus).unwrap_err().to_string();
    assert!(err.contains("noise_scale") && err.contains("fastwam"), "{err}");
}

#[test]
fn sample_zero_of_a_batch_is_the_single_sample_and_the_others_differ() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo::new(false, false))).unwrap();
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
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo::new(true, false))).unwrap();
    let (o, t) = obs();
    let err = m.infer(&InferRequest::new(&o, &t, 1)).unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("output `actions` of model `test-fastwam`") && msg.contains("index 3"), "{msg}");
}

#[test]
fn an_unknown_instruction_or_a_wrong_state_size_says_what_the_model_expects() {
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(Echo::new(false, false))).unwrap();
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
    let mut m = Motus::with_graph(card("motus"), Box::new(Echo::new(false, true))).unwrap();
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
    assert!(Motus::with_graph(card("fastwam"), Box::new(Echo::new(false, true))).is_err());
    let bad = card_json("motus", 0).replace(r#""mean": [1, 2, 3]"#, r#""mean": [1, 2]"#);
    let msg = load_card(&bad).unwrap_err().to_string();
    assert!(msg.contains("normalization.state has 2 means"), "{msg}");
    // An image side the CNN cannot halve four times, and inputs that leave out the image.
    let msg = load_card(&card_json("fastwam", 24)).unwrap_err().to_string();
    assert!(msg.contains("arch.image 24") && msg.contains("multiple of 16"), "{msg}");
    let no_image = card_json("fastwam", 16).replace(r#""image", "noise""#, r#""noise""#);
    let msg = load_card(&no_image).unwrap_err().to_string();
    assert!(msg.contains(r#"has inputs ["state", "task", "image", "noise"]"#), "{msg}");
    // A prefix as long as the horizon leaves nothing to generate.
    let long = card_json("fastwam", 0).replace(r#""cnn": 2}"#, r#""cnn": 2, "prefix_conditioning": 4}"#);
    let msg = load_card(&long).unwrap_err().to_string();
    assert!(msg.contains("arch.prefix_conditioning 4 must be below the horizon 4"), "{msg}");
    let ok = card_json("fastwam", 0).replace(r#""cnn": 2}"#, r#""cnn": 2, "prefix_conditioning": 3}"#);
    assert_eq!(load_card(&ok).unwrap().fastwam_arch().unwrap().prefix_conditioning, 3);
}

#[test]
fn an_image_model_gets_the_frame_channel_major_in_zero_to_one() {
    let card = load_card(&card_json("fastwam", 16)).unwrap();
    assert_eq!(card.image_side(), Some(16));
    let echo = Echo::new(false, false);
    let seen = echo.seen.clone();
    let mut m = FastWam::with_graph(card, Box::new(echo)).unwrap();
    let (mut o, t) = obs();
    // Pixel p has RGB (p mod 256, 255, 0) except pixel 1, which is (0, 51, 255).
    let mut data: Vec<u8> = (0..256).flat_map(|p| [p as u8, 255, 0]).collect();
    data[3..6].copy_from_slice(&[0, 51, 255]);
    o.image = Some(Image { width: 16, height: 16, channels: 3, data });
    m.infer(&InferRequest::new(&o, &t, 1).with_samples(2)).unwrap();
    let inputs = seen.lock().unwrap().clone();
    assert_eq!(inputs.len(), 4, "state, task, image, noise");
    let image = &inputs[2];
    assert_eq!(image.shape, [2, 3, 16, 16]);
    let plane = 256;
    // [sample, channel, row, col]: channel c of pixel p is at c * 256 + p.
    assert_eq!(image.data[255], 255.0 / 255.0, "red of pixel 255");
    assert_eq!(image.data[2], 2.0 / 255.0, "red of pixel 2");
    assert_eq!(image.data[1], 0.0, "red of pixel 1");
    assert_eq!(image.data[plane + 1], 51.0 / 255.0, "green of pixel 1");
    assert_eq!(image.data[plane], 1.0, "green of pixel 0");
    assert_eq!(image.data[2 * plane + 1], 1.0, "blue of pixel 1");
    assert_eq!(image.data[..3 * plane], image.data[3 * plane..], "every sample sees the same frame");
    assert_eq!(inputs[3].shape, [2, 4, 2], "the noise comes last");

    // No image, or one of another size: errors that say what the model reads.
    o.image = None;
    let msg = m.infer(&InferRequest::new(&o, &t, 1)).unwrap_err().to_string();
    assert!(msg.contains("has no image") && msg.contains("16x16 RGB") && msg.contains("renderer"), "{msg}");
    o.image = Some(Image { width: 8, height: 8, channels: 3, data: vec![0; 192] });
    let err = m.infer(&InferRequest::new(&o, &t, 1)).unwrap_err();
    assert!(matches!(err, Error::Shape { expected: 768, got: 192, .. }), "{err}");
    assert!(err.to_string().contains("8x8x3") && err.to_string().contains("want 16x16x3"), "{err}");
}

#[test]
fn a_committed_prefix_is_normalised_for_a_graph_that_inpaints_and_refused_by_one_that_does_not() {
    let (o, t) = obs();
    // action_n = (action - mean) / max(std, 0.01), with mean [0.5, -0.5] and std [2, 0.001 -> 0.01].
    let prefix = [2.5, -0.49, 0.5, -0.52];
    let want_n = [1.0, 1.0, 0.0, -2.0];
    let echo = Echo { inpaint: true, ..Echo::new(false, false) };
    let seen = Arc::clone(&echo.seen);
    let mut m = FastWam::with_graph(card("fastwam"), Box::new(echo)).unwrap();
    assert!(m.spec().inpainting);
    let out = m.infer(&InferRequest::new(&o, &t, 42).with_samples(2).with_prefix(&prefix)).unwrap();
    let fed = seen.lock().unwrap()[3].clone();
    assert_eq!(fed.shape, [2, 2, 2], "one prefix per sample");
    for (g, w) in fed.data.iter().zip(want_n.iter().chain(&want_n)) {
        assert!((g - w).abs() < 1e-4, "{g} vs {w}");
    }
    for chunk in std::iter::once(&out.actions).chain(&out.samples) {
        for (g, w) in chunk.steps(0, 2).iter().zip(&prefix) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
    }
    // Bad prefixes are typed errors; a graph that runs its flow inside cannot take one.
    let bad = m.infer(&InferRequest::new(&o, &t, 42).with_prefix(&[0.0; 3])).unwrap_err();
    assert!(matches!(bad, Error::Shape { .. }), "{bad}");
    let nan = m.infer(&InferRequest::new(&o, &t, 42).with_prefix(&[0.0, f32::NAN])).unwrap_err();
    assert!(matches!(nan, Error::NonFinite { .. }), "{nan}");
    let mut plain = FastWam::with_graph(card("fastwam"), Box::new(Echo::new(false, false))).unwrap();
    assert!(!plain.spec().inpainting);
    let err = plain.infer(&InferRequest::new(&o, &t, 42).with_prefix(&prefix)).unwrap_err();
    assert!(err.to_string().contains("cannot start its chunk with committed actions"), "{err}");
    assert!(plain.infer(&InferRequest::new(&o, &t, 42)).is_ok());
}
