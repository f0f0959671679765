//! The burn runtime: both zoo families rebuilt as burn modules (`docs/ZOO.md`) and loaded from
//! their PyTorch-named safetensors weights.
//!
//! Graphs run in inference mode (the device has no autodiff) on burn's `flex` CPU backend by
//! default, `ndarray` on request, and `wgpu` with feature `burn-wgpu`. Both CPU backends are built
//! without rayon, so a graph runs on the calling thread whatever [`RuntimeOptions::threads`] says.

mod fastwam;
mod layers;
mod motus;
mod weights;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use burn::prelude::*;
use burn::store::ModuleSnapshot;
use tempo_core::{Error, Result};

use crate::card::{CARD_FILE, Family, ModelCard};
use crate::graph::{Graph, Part, Tensor as HostTensor};
use crate::runtime::{BurnDevice, Runtime, RuntimeOptions};
use layers::Inputs;

/// A family's network: reads its checked inputs and returns its outputs in the card's order.
trait Net: Send {
    fn run(&self, inputs: &Inputs, device: &Device) -> Result<Vec<HostTensor>>;
}

/// Loads `part` of `card` from the safetensors file at `path` onto `device`.
pub fn open(
    card: &ModelCard,
    part: Part,
    device: BurnDevice,
    path: &Path,
    opts: RuntimeOptions,
) -> Result<Box<dyn Graph>> {
    let _ = opts; // single-threaded backends, see the module docs
    let runtime = Runtime::Burn(device);
    let device = burn_device(device)?;
    fn loaded<M: ModuleSnapshot + Net + 'static>(mut net: M, path: &Path) -> Result<Box<dyn Net>> {
        weights::load(&mut net, path)?;
        Ok(Box::new(net))
    }
    let net = match (card.family, part) {
        (Family::Fastwam, Part::Model) => loaded(fastwam::FastWam::new(card, &device)?, path)?,
        (Family::Fastwam, Part::Encoder) => loaded(fastwam::Encoder::new(card, &device)?, path)?,
        (Family::Motus, Part::Model) => loaded(motus::Motus::new(card, &device)?, path)?,
        (Family::Motus, Part::Encoder) => {
            return Err(Error::model_file(
                card.dir().join(CARD_FILE),
                "lists an encoder for a motus model; only the fastwam family exports one (docs/ZOO.md)",
            ));
        }
    };
    Ok(Box::new(BurnGraph { card: card.clone(), part, net, device, runtime }))
}

/// Whether `part` of `card` takes an optional committed prefix ([`Graph::inpaints`]): the
/// FastWAM-style model, whose flow steps run here.
pub(crate) fn inpaints(card: &ModelCard, part: Part) -> bool {
    card.family == Family::Fastwam && part == Part::Model
}

/// The burn device a [`BurnDevice`] names (no autodiff). On wgpu a first one-value transfer runs
/// here, so that a machine without a wgpu driver gets an error that says what to install instead of
/// a panic at the first forward pass.
#[allow(deprecated)] // `Device::ndarray`: burn-ndarray is deprecated upstream but still selectable
pub(crate) fn burn_device(device: BurnDevice) -> Result<Device> {
    match device {
        BurnDevice::Flex => Ok(Device::flex()),
        BurnDevice::Ndarray => Ok(Device::ndarray()),
        #[cfg(feature = "burn-wgpu")]
        BurnDevice::Wgpu => {
            let dev = Device::wgpu(DeviceKind::DefaultDevice);
            match catch_unwind(AssertUnwindSafe(|| Tensor::<1>::zeros([1], &dev).into_data())) {
                Ok(_) => Ok(dev),
                Err(panic) => Err(Error::backend(
                    "burn-wgpu",
                    format!(
                        "no usable wgpu adapter ({}): install a Vulkan driver (without a GPU, Debian's libvulkan1 and mesa-vulkan-drivers, as scripts/setup.sh does) or pick runtime burn",
                        panic_message(&*panic)
                    ),
                )),
            }
        }
        #[cfg(not(feature = "burn-wgpu"))]
        BurnDevice::Wgpu => Err(Error::FeatureDisabled { backend: "burn-wgpu", feature: "burn-wgpu" }),
    }
}

/// The message of a caught panic.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> &str {
    panic
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| panic.downcast_ref::<&str>().copied())
        .unwrap_or("a panic without a message")
}

/// A loaded network with the card it checks its inputs against.
struct BurnGraph {
    card: ModelCard,
    part: Part,
    net: Box<dyn Net>,
    device: Device,
    runtime: Runtime,
}

impl Graph for BurnGraph {
    fn runtime(&self) -> Runtime {
        self.runtime
    }

    fn inpaints(&self) -> bool {
        inpaints(&self.card, self.part)
    }

    fn run(&mut self, inputs: &[HostTensor]) -> Result<Vec<HostTensor>> {
        let inputs = Inputs::new(inputs, &self.card, self.part)?;
        // Shapes are checked above; a panic left is the backend's own (a lost GPU, say).
        catch_unwind(AssertUnwindSafe(|| self.net.run(&inputs, &self.device))).unwrap_or_else(|panic| {
            Err(Error::backend("burn", format!("the forward pass panicked: {}", panic_message(&*panic))))
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::store::{BurnToPyTorchAdapter, SafetensorsStore};

    /// A small, unvalidated FastWAM-style card (horizon 3, 2 tasks, d 8).
    pub(crate) fn test_card() -> ModelCard {
        card(
            "fastwam",
            serde_json::json!({"d": 8, "heads": 2, "layers": 2, "ctx": 3, "enc_hidden": 16, "mlp_hidden": 12,
                               "flow_steps": 3, "attention_step": 2, "future": 2}),
        )
    }

    fn card(family: &str, arch: serde_json::Value) -> ModelCard {
        let files = serde_json::json!({"torchscript": "model.pt", "onnx": "model.onnx", "safetensors": "model.safetensors"});
        let (inputs, outputs) = match family {
            "fastwam" => {
                (vec!["state", "task", "noise"], vec!["actions", "features", "attention", "future_states"])
            }
            _ => (vec!["state", "task"], vec!["actions", "features", "latent"]),
        };
        let stats = |n: usize| serde_json::json!({"mean": vec![0.0; n], "std": vec![1.0; n]});
        serde_json::from_value(serde_json::json!({
            "format": crate::card::CARD_FORMAT, "name": "test", "family": family, "horizon": 3, "default_execution": 2,
            "state_dim": 16, "action_dim": 5, "feature_dim": arch.get("d").or(arch.get("feature")).unwrap(),
            "instructions": ["a", "b"], "arch": arch,
            "normalization": {"std_floor": 0.01, "state": stats(16), "action": stats(5)},
            "inputs": inputs, "outputs": outputs, "files": files,
            "encoder": {"inputs": ["state", "task"], "outputs": ["features"], "files": files},
        }))
        .unwrap()
    }

    fn motus_card() -> ModelCard {
        card("motus", serde_json::json!({"enc_hidden": 12, "feature": 6, "latent": 4, "gru_hidden": 7}))
    }

    fn host(shape: Vec<usize>, seed: f32) -> HostTensor {
        let n = shape.iter().product();
        HostTensor::new(shape, (0..n).map(|i| (seed + i as f32 * 0.731).sin()).collect()).unwrap()
    }

    fn inputs(card: &ModelCard, part: Part, batch: usize) -> Vec<HostTensor> {
        let mut ins =
            vec![host(vec![batch, card.state_dim], 0.1), host(vec![batch, card.instructions.len()], 0.2)];
        if card.family == Family::Fastwam && part == Part::Model {
            ins.push(host(vec![batch, card.horizon, card.action_dim], 0.3));
        }
        ins
    }

    /// Saves `net`'s (random) weights under PyTorch names, opens them with [`open`], and checks
    /// that the loaded graph computes what `net` computes.
    fn round_trip<M: ModuleSnapshot + Net>(
        net: M,
        card: &ModelCard,
        part: Part,
        name: &str,
    ) -> Vec<HostTensor> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(format!("{name}.safetensors"));
        net.save_into(
            &mut SafetensorsStore::from_file(&path).with_to_adapter(BurnToPyTorchAdapter).overwrite(true),
        )
        .unwrap();
        let mut graph = open(card, part, BurnDevice::Flex, &path, RuntimeOptions::default()).unwrap();
        // The graph holds its weights: the file can go.
        std::fs::remove_file(&path).unwrap();
        let ins = inputs(card, part, 2);
        let want = net.run(&Inputs::new(&ins, card, part).unwrap(), &Device::flex()).unwrap();
        let got = graph.run(&ins).unwrap();
        assert_eq!(got, want);
        got
    }

    #[test]
    fn fastwam_round_trips_and_keeps_the_contract() {
        let card = test_card();
        let out =
            round_trip(fastwam::FastWam::new(&card, &Device::flex()).unwrap(), &card, Part::Model, "fastwam");
        let shapes: Vec<_> = out.iter().map(|t| t.shape.clone()).collect();
        assert_eq!(shapes, [vec![2, 3, 5], vec![2, 8], vec![2, 3, 3], vec![2, 2, 16]]);
        for row in out[2].data.chunks(3) {
            assert!(
                (row.iter().sum::<f32>() - 1.0).abs() < 1e-5,
                "attention rows are distributions: {row:?}"
            );
        }
        let enc = round_trip(
            fastwam::Encoder::new(&card, &Device::flex()).unwrap(),
            &card,
            Part::Encoder,
            "encoder",
        );
        assert_eq!(enc[0].shape, [2, 8]);
    }

    #[test]
    fn a_committed_prefix_starts_every_sample_and_shapes_the_rest() {
        let card = test_card();
        let device = Device::flex();
        let net = fastwam::FastWam::new(&card, &device).unwrap();
        let ins = inputs(&card, Part::Model, 2);
        let run = |extra: Option<HostTensor>| {
            let mut all = ins.clone();
            all.extend(extra);
            net.run(&Inputs::new(&all, &card, Part::Model)?, &device)
        };
        let plain = run(None).unwrap();
        // One committed action of 5 values per sample (horizon 3).
        let prefix = host(vec![2, 1, 5], 0.9);
        let out = run(Some(prefix.clone())).unwrap();
        for b in 0..2 {
            let got = &out[0].data[b * 15..b * 15 + 5];
            assert_eq!(got, &prefix.data[b * 5..b * 5 + 5], "sample {b} ends exactly on its prefix");
        }
        // The velocity field saw the prefix: the actions after it moved.
        let moved =
            (0..2).any(|b| out[0].data[b * 15 + 5..b * 15 + 15] != plain[0].data[b * 15 + 5..b * 15 + 15]);
        assert!(moved, "the rest of the chunk does not depend on the prefix");
        assert_eq!(out[1], plain[1], "the features do not depend on it");
        assert!(inpaints(&card, Part::Model) && !inpaints(&card, Part::Encoder));
        for bad in [vec![2, 3, 5], vec![2, 0, 5], vec![1, 1, 5], vec![2, 1, 4]] {
            let n = bad.iter().product();
            let err = run(Some(HostTensor::new(bad.clone(), vec![0.0; n]).unwrap())).unwrap_err();
            assert!(matches!(err, Error::Shape { .. }), "{bad:?}: {err}");
            assert!(err.to_string().contains("input `prefix`"), "{err}");
        }
        let mut too_many = ins.clone();
        too_many.extend([prefix.clone(), prefix]);
        assert!(matches!(Inputs::new(&too_many, &card, Part::Model), Err(Error::Shape { .. })));
    }

    #[test]
    fn motus_round_trips_and_keeps_the_contract() {
        let card = motus_card();
        let out = round_trip(motus::Motus::new(&card, &Device::flex()).unwrap(), &card, Part::Model, "motus");
        let shapes: Vec<_> = out.iter().map(|t| t.shape.clone()).collect();
        assert_eq!(shapes, [vec![2, 3, 5], vec![2, 6], vec![2, 4]]);
    }

    #[test]
    fn module_keys_are_the_pytorch_state_dict_names() {
        let card = test_card();
        let net = fastwam::FastWam::new(&card, &Device::flex()).unwrap();
        let keys: Vec<String> = net
            .collect(None, Some(Box::new(BurnToPyTorchAdapter)), false)
            .into_iter()
            .map(|t| t.name)
            .collect();
        for key in [
            "enc.norm.weight",
            "dec.pos_emb",
            "dec.layers.1.cross_attn.o.bias",
            "dec.layers.0.mlp.fc2.weight",
            "future_head.fc1.weight",
        ] {
            assert!(keys.iter().any(|k| k == key), "{key} not in {keys:?}");
        }
        // enc 6, ctx_proj + task_proj 4, future_head 4, dec in_proj + pos_emb + time 7, 2 layers x 26, dec norm + out 4.
        assert_eq!(keys.len(), 6 + 4 + 4 + 7 + 2 * 26 + 4);
    }

    #[test]
    fn bad_inputs_and_devices_are_errors_not_panics() {
        let card = test_card();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.safetensors");
        let net = fastwam::Encoder::new(&card, &Device::flex()).unwrap();
        net.save_into(
            &mut SafetensorsStore::from_file(&path).with_to_adapter(BurnToPyTorchAdapter).overwrite(true),
        )
        .unwrap();
        let mut graph =
            open(&card, Part::Encoder, BurnDevice::Ndarray, &path, RuntimeOptions::default()).unwrap();
        assert_eq!(graph.runtime(), Runtime::Burn(BurnDevice::Ndarray));
        let mut ins = inputs(&card, Part::Encoder, 1);
        ins[0] = host(vec![1, 15], 0.0);
        let e = graph.run(&ins).unwrap_err();
        assert!(matches!(&e, Error::Shape { what, .. } if what.contains("input `state`")), "{e}");
        // The full model's weights hold more keys than the encoder: refused.
        let e = open(&card, Part::Model, BurnDevice::Flex, &path, RuntimeOptions::default()).err().unwrap();
        assert!(
            e.to_string().contains("key `ctx_proj.bias` missing (and 70 more); the file does not match"),
            "{e}"
        );
        if !cfg!(feature = "burn-wgpu") {
            let e =
                open(&card, Part::Encoder, BurnDevice::Wgpu, &path, RuntimeOptions::default()).err().unwrap();
            assert!(
                matches!(e, Error::FeatureDisabled { backend: "burn-wgpu", feature: "burn-wgpu" }),
                "{e}"
            );
        }
    }

    /// Max abs difference per output of `part` of the fixture in `dir` against PyTorch's
    /// `io.json`, on `device`.
    pub(crate) fn fixture_diffs(dir: &Path, part: Part, device: BurnDevice) -> Vec<(String, f32)> {
        let card = ModelCard::load(dir).unwrap();
        let io: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("io.json")).unwrap()).unwrap();
        let block = &io[match part {
            Part::Model => "model",
            Part::Encoder => "encoder",
        }];
        let tensor = |v: &serde_json::Value| serde_json::from_value::<JsonTensor>(v.clone()).unwrap().into();
        let (input_names, output_names, _) = card.part(part).unwrap();
        let ins: Vec<HostTensor> = input_names.iter().map(|n| tensor(&block["inputs"][n])).collect();
        let mut graph =
            crate::open_graph(&card, part, Runtime::Burn(device), RuntimeOptions::default()).unwrap();
        let got = graph.run(&ins).unwrap();
        output_names
            .iter()
            .zip(got)
            .map(|(name, got)| {
                let want: HostTensor = tensor(&block["outputs"][name]);
                assert_eq!(got.shape, want.shape, "{name}");
                (
                    name.clone(),
                    got.data.iter().zip(&want.data).map(|(g, w)| (g - w).abs()).fold(0.0, f32::max),
                )
            })
            .collect()
    }

    #[derive(serde::Deserialize)]
    struct JsonTensor {
        shape: Vec<usize>,
        data: Vec<f32>,
    }

    impl From<JsonTensor> for HostTensor {
        fn from(t: JsonTensor) -> Self {
            HostTensor::new(t.shape, t.data).unwrap()
        }
    }

    #[test]
    fn fixtures_match_pytorch_on_flex_and_ndarray() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        for (family, part) in [("fastwam", Part::Model), ("fastwam", Part::Encoder), ("motus", Part::Model)] {
            for device in [BurnDevice::Flex, BurnDevice::Ndarray] {
                for (name, diff) in fixture_diffs(&root.join(family), part, device) {
                    eprintln!("{family} {part:?} {device:?} {name}: max |diff| {diff:e}");
                    assert!(
                        diff <= 1e-4,
                        "{family} {part:?} on {device:?}: `{name}` differs from PyTorch by {diff:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn graphs_are_send() {
        fn send<T: Send>() {}
        send::<BurnGraph>();
    }
}
