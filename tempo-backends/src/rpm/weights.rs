//! The monitor's weight files: `rpm.safetensors` in PyTorch's names and layout (what a PyTorch
//! rebuild of the network loads with `load_state_dict`), and `rpm.bpk`, the burn record.
//!
//! The safetensors file is read through the `safetensors` crate and written here (little-endian
//! `F32` tensors, keys in sorted order, contiguous data, the header padded to 8 bytes: see
//! [`write_safetensors`] for why); the layout is exactly `torch.nn`'s: `Linear.weight [out, in]`,
//! `GRU.weight_ih_l0 [3d, A]` with rows r, z, n, `GRUCell.weight_ih [3d, d]`, `LSTMCell.weight_ih [4d, d]` with rows i, f, g, o. A file that
//! misses a key, holds one the network does not have, or has a tensor of another shape or dtype
//! is refused with [`Error::ModelFile`]: a partial load would run with random weights.

use std::collections::BTreeMap;
use std::path::Path;

use burn::module::Module;
use burn::prelude::*;
use tempo_core::{Error, Result};

use super::config::RpmConfig;
use super::model::Rpm;
use super::state_dict::{StateDict, load_state_dict};

/// The `__metadata__` key naming the writer.
const META_FORMAT: &str = "tempowam";
/// Its value.
const FORMAT: &str = "rpm/1";

/// Writes `model`'s PyTorch `state_dict` to `path` (atomically), with the config in the
/// metadata (`__metadata__.config`, JSON).
pub fn save_safetensors(model: &Rpm, cfg: &RpmConfig, path: &Path) -> Result<()> {
    let dict = model.to_torch()?;
    let mut meta = BTreeMap::new();
    meta.insert("format".to_owned(), "pt".to_owned());
    meta.insert(META_FORMAT.to_owned(), FORMAT.to_owned());
    meta.insert("config".to_owned(), serde_json::to_string(cfg).map_err(|e| Error::backend("burn", e))?);
    write_safetensors(path, &dict, &meta)
}

/// Reads a PyTorch-named, PyTorch-layout safetensors file into a monitor of `cfg` on `device`.
pub fn load_safetensors(cfg: &RpmConfig, path: &Path, device: &Device) -> Result<Rpm> {
    Rpm::from_torch(cfg, &load_state_dict(cfg, path)?, device)
}

/// Writes the burn record of `model` to `path` (burn writes it atomically).
pub fn save_burn(model: &Rpm, path: &Path) -> Result<()> {
    model.clone().save_file(path).map_err(|e| Error::model_file_caused_by(path, "cannot be written", e))
}

/// Reads a burn record written by [`save_burn`] into a monitor of `cfg` on `device`.
pub fn load_burn(cfg: &RpmConfig, path: &Path, device: &Device) -> Result<Rpm> {
    if !path.is_file() {
        return Err(Error::model_file(path, "does not exist; save the monitor first (`rpm.bpk`)"));
    }
    Rpm::new(cfg, 0, device)?.try_load_file(path).map_err(|e| {
        Error::model_file_caused_by(
            path,
            "cannot be loaded as a burn record of this monitor; the file does not match the monitor config",
            e,
        )
    })
}

/// Writes `tensors` as an `F32` safetensors file with `metadata`, atomically (temp file + rename).
///
/// The file is laid out here rather than by `safetensors::serialize`, on purpose: monitor cards and
/// calibration files name a monitor by the SHA-256 of its `rpm.safetensors`, and the crate's bytes
/// differ from the ones every committed monitor was written with. It writes `__metadata__` from a
/// `HashMap`, so the order of its keys (and the file's hash) changes from run to run, and it orders
/// each entry's fields `dtype`, `shape`, `data_offsets` where these files have `data_offsets`,
/// `dtype`, `shape`. Both layouts are valid safetensors and read alike ([`read_safetensors`](crate::rpm::read_safetensors) reads
/// them through the crate); this writer keeps the bytes of a retrained monitor reproducible.
pub fn write_safetensors(
    path: &Path,
    tensors: &StateDict,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let mut header = serde_json::Map::new();
    if !metadata.is_empty() {
        header.insert(
            "__metadata__".into(),
            serde_json::to_value(metadata).map_err(|e| Error::backend("burn", e))?,
        );
    }
    let mut offset = 0;
    for (name, t) in tensors {
        let end = offset + 4 * t.data.len();
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": t.shape, "data_offsets": [offset, end]}),
        );
        offset = end;
    }
    let mut head = serde_json::to_vec(&header).map_err(|e| Error::backend("burn", e))?;
    head.resize(head.len().div_ceil(8) * 8, b' ');
    let mut bytes = Vec::with_capacity(8 + head.len() + offset);
    bytes.extend((head.len() as u64).to_le_bytes());
    bytes.extend(head);
    for t in tensors.values() {
        bytes.extend(t.data.iter().flat_map(|v| v.to_le_bytes()));
    }
    tempo_core::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rpm::data::tests::episodes;
    use crate::rpm::read_safetensors;
    use crate::rpm::{BURN_FILE, Core, SAFETENSORS_FILE, TrainedRpm, predict_batch};
    use crate::runtime::BurnDevice;

    #[test]
    fn save_then_load_gives_identical_outputs() {
        for core in [Core::Gru, Core::Lstm] {
            let cfg = RpmConfig::small(5, 2, 3).with_n_max(4).with_core(core);
            let model = TrainedRpm::init(&cfg, 11, BurnDevice::Flex).unwrap();
            let tmp = tempfile::tempdir().unwrap();
            let dir = tmp.path().to_path_buf();
            let files = model.save(&dir).unwrap();
            assert_eq!(files, [dir.join(SAFETENSORS_FILE), dir.join(BURN_FILE)]);
            let eps = episodes(&cfg, &[4, 2, 5]);
            let want = predict_batch(&model, &eps).unwrap();
            for path in [dir.clone(), dir.join(SAFETENSORS_FILE), dir.join(BURN_FILE)] {
                let loaded = TrainedRpm::load(&cfg, &path, BurnDevice::Flex).unwrap();
                assert_eq!(predict_batch(&loaded, &eps).unwrap(), want, "{}", path.display());
                assert_eq!(loaded.model().to_torch().unwrap(), model.model().to_torch().unwrap());
            }
            // ndarray reads the same file.
            let loaded = TrainedRpm::load(&cfg, &dir, BurnDevice::Ndarray).unwrap();
            let got = predict_batch(&loaded, &eps).unwrap();
            for (g, w) in got.iter().flatten().zip(want.iter().flatten()) {
                assert!((g - w).abs() <= 1e-5);
            }
        }
    }

    #[test]
    fn the_file_is_plain_pytorch_safetensors() {
        let cfg = RpmConfig::small(5, 2, 3).with_n_max(4);
        let model = TrainedRpm::init(&cfg, 2, BurnDevice::Flex).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        model.save(&dir).unwrap();
        let bytes = std::fs::read(dir.join(SAFETENSORS_FILE)).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        assert_eq!(header["obs.fc1.weight"]["shape"], serde_json::json!([32, 5]));
        assert_eq!(header["obs.fc1.weight"]["dtype"], "F32");
        assert_eq!(header["act_gru.weight_hh_l0"]["shape"], serde_json::json!([96, 32]));
        assert_eq!(header["core.weight_ih"]["shape"], serde_json::json!([96, 32]));
        assert_eq!(header["head.fc2.weight"]["shape"], serde_json::json!([1, 32]));
        assert_eq!(header["e0"]["shape"], serde_json::json!([32]));
        assert_eq!(header["__metadata__"]["format"], "pt");
        let cfg_back: RpmConfig =
            serde_json::from_str(header["__metadata__"]["config"].as_str().unwrap()).unwrap();
        assert_eq!(cfg_back, cfg);
        // Data is contiguous, in key order, and covers the buffer.
        let mut spans: Vec<(u64, u64)> = header
            .as_object()
            .unwrap()
            .iter()
            .filter(|(k, _)| *k != "__metadata__")
            .map(|(_, v)| (v["data_offsets"][0].as_u64().unwrap(), v["data_offsets"][1].as_u64().unwrap()))
            .collect();
        spans.sort();
        assert_eq!(spans[0].0, 0);
        assert!(spans.windows(2).all(|w| w[0].1 == w[1].0));
        assert_eq!(spans.last().unwrap().1 as usize, bytes.len() - 8 - n);
        // A PyTorch Linear weight is [out, in]: row o of obs.fc1.weight is burn's column o.
        let (dict, _) = read_safetensors(&dir.join(SAFETENSORS_FILE)).unwrap();
        let burn_w = model.model().obs.fc1.weight.val().try_into_vec_as::<f32>().unwrap(); // [5, 32]
        assert_eq!(dict["obs.fc1.weight"].data[3 * 5 + 2], burn_w[2 * 32 + 3]);
    }

    /// PyTorch parity: `python/make_monitor_fixtures.py` writes PyTorch-initialised weights and
    /// the reference `Rpm.episode` estimates; the step graph and `predict` must match them.
    #[test]
    fn pytorch_fixtures_match_the_step_graph_and_predict() {
        #[derive(serde::Deserialize)]
        struct Ep {
            task: usize,
            decisions: Vec<Dec>,
            v: Vec<f32>,
        }
        #[derive(serde::Deserialize)]
        struct Dec {
            features: Vec<f32>,
            slice: Vec<f32>,
            n_t: usize,
            t: usize,
            label: f32,
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        for name in ["rpm", "rpm-lstm"] {
            let dir = root.join(name);
            let card: serde_json::Value =
                serde_json::from_slice(&std::fs::read(dir.join("monitor.json")).unwrap()).unwrap();
            let cfg: RpmConfig = serde_json::from_value(card["config"].clone()).unwrap();
            let io: serde_json::Value =
                serde_json::from_slice(&std::fs::read(dir.join("io.json")).unwrap()).unwrap();
            let eps: Vec<Ep> = serde_json::from_value(io["episodes"].clone()).unwrap();
            let model = TrainedRpm::load(&cfg, &dir, BurnDevice::Flex).unwrap();
            assert_eq!(card["parameters"].as_u64().unwrap() as usize, model.num_params());
            let mut step = crate::rpm::BurnRpmStep::open(&cfg, &dir, BurnDevice::Ndarray).unwrap();
            let mut worst = 0.0f32;
            for ep in &eps {
                let seq = crate::rpm::EpisodeSeq {
                    task: ep.task,
                    decisions: ep
                        .decisions
                        .iter()
                        .map(|d| crate::rpm::Decision {
                            features: d.features.clone(),
                            slice: d.slice.clone(),
                            n_t: d.n_t,
                            t: d.t,
                            label: d.label,
                        })
                        .collect(),
                };
                let got = crate::rpm::predict(&model, &seq).unwrap();
                let (mut state, mut v_prev) = (step.initial_state(), 0.0);
                for (l, (d, want)) in seq.decisions.iter().zip(&ep.v).enumerate() {
                    let inputs = d.step_input(ep.task, (l > 0).then_some(v_prev), state.data).tensors(&cfg);
                    let out = crate::Graph::run(&mut step, &inputs).unwrap();
                    v_prev = out[0].data[0];
                    state = out[1].clone();
                    worst = worst.max((v_prev - want).abs()).max((got[l] - want).abs());
                }
            }
            eprintln!("{name}: max |burn - pytorch| = {worst:e}");
            assert!(worst <= 1e-5, "{name}: {worst:e}");
        }
    }

    /// The committed monitors, loaded and saved again, give their files byte for byte: the
    /// SHA-256 that monitor cards and calibration files name a monitor by depends on its weights
    /// and config alone.
    #[test]
    fn committed_monitors_save_byte_for_byte() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for name in ["rpm-fastwam-s2", "rpm-fastwam-s"] {
            let dir = root.join("monitors").join(name);
            let card = crate::MonitorCard::load(&dir).unwrap();
            let want = std::fs::read(dir.join(SAFETENSORS_FILE)).unwrap();
            assert_eq!(crate::files::hex_sha256(&want), card.hash(), "{name}");
            let tmp = tempfile::tempdir().unwrap();
            let out = tmp.path().to_path_buf();
            let model = TrainedRpm::load(&card.config, &dir, BurnDevice::Flex).unwrap();
            model.save(&out).unwrap();
            let got = std::fs::read(out.join(SAFETENSORS_FILE)).unwrap();
            assert!(got == want, "{name}: saving the loaded monitor changed rpm.safetensors");
            // The same bytes through the reader and writer alone, metadata included.
            let (dict, meta) = read_safetensors(&dir.join(SAFETENSORS_FILE)).unwrap();
            assert_eq!(meta["tempowam"], FORMAT);
            write_safetensors(&out.join("again.safetensors"), &dict, &meta).unwrap();
            assert!(std::fs::read(out.join("again.safetensors")).unwrap() == want, "{name}");
            // Why the writer is kept: the crate lays out the same tensors with other bytes.
            // Same tensors, same header length, other bytes (the fields of each entry in another
            // order): written through it, a retrained monitor would hash differently.
            let raw: Vec<(&String, &Vec<usize>, Vec<u8>)> = dict
                .iter()
                .map(|(k, t)| (k, &t.shape, t.data.iter().flat_map(|v| v.to_le_bytes()).collect()))
                .collect();
            let views: Vec<(&str, safetensors::tensor::TensorView<'_>)> = raw
                .iter()
                .map(|(k, shape, b)| {
                    (
                        k.as_str(),
                        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.to_vec(), b)
                            .unwrap(),
                    )
                })
                .collect();
            let by_crate = safetensors::serialize(
                views.iter().map(|(k, v)| (*k, v)),
                Some(meta.clone().into_iter().collect()),
            )
            .unwrap();
            assert_eq!(by_crate.len(), want.len());
            assert!(by_crate != want, "{name}: the crate now writes these bytes; write_safetensors can go");
        }
    }

    #[test]
    fn files_that_do_not_fit_are_refused() {
        let cfg = RpmConfig::small(5, 2, 3).with_n_max(4);
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        let model = TrainedRpm::init(&cfg, 2, BurnDevice::Flex).unwrap();
        let dict = model.model().to_torch().unwrap();
        let path = dir.join(SAFETENSORS_FILE);
        let dev = Device::flex();
        let write_and_load = |dict: &StateDict| {
            write_safetensors(&path, dict, &BTreeMap::new()).unwrap();
            load_safetensors(&cfg, &path, &dev).map(|_| ()).unwrap_err()
        };
        let mut missing = dict.clone();
        missing.remove("core.bias_hh");
        missing.remove("e0");
        let e = write_and_load(&missing);
        assert!(matches!(e, Error::ModelFile { .. }));
        assert!(
            e.to_string().contains("key `core.bias_hh` missing (and 1 more); the file does not match"),
            "{e}"
        );
        let mut extra = dict.clone();
        extra.insert("core.weight_ih_l0".into(), crate::Tensor { shape: vec![1], data: vec![0.0] });
        let e = write_and_load(&extra).to_string();
        assert!(e.contains("key `core.weight_ih_l0` unexpected"), "{e}");
        let e = load_safetensors(
            &cfg.with_core(Core::Lstm),
            &{
                write_safetensors(&path, &dict, &BTreeMap::new()).unwrap();
                path.clone()
            },
            &dev,
        )
        .map(|_| ())
        .unwrap_err()
        .to_string();
        assert!(e.contains("key `core.bias_hh` has shape [96] where the monitor needs [128]"), "{e}");
        std::fs::write(&path, b"\x10\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
        let e = load_safetensors(&cfg, &path, &dev).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("is not a valid safetensors file"), "{e}");
        let e = load_burn(&cfg, &dir.join("nothing.bpk"), &dev).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
        model.save(&dir).unwrap();
        let e = load_burn(&cfg.with_hh(16), &dir.join(BURN_FILE), &dev).map(|_| ()).unwrap_err();
        assert!(matches!(e, Error::ModelFile { .. }), "{e}");
    }
}
