//! Loading PyTorch-named safetensors into the burn modules.
//!
//! The modules' field names mirror the PyTorch `state_dict` (`docs/ZOO.md`), so most keys match
//! as they are. Two conversions remain: [`PyTorchToBurnAdapter`] transposes every `Linear` weight
//! (PyTorch stores `[out, in]`, burn `[in, out]`) and reads LayerNorm `weight` / `bias` as burn's
//! `gamma` / `beta`; and PyTorch's fused GRU tensors (`weight_ih_l0`, rows r, z, n) are split here
//! into burn's `reset_gate`, `update_gate`, `new_gate`, each with an `input_transform` and a
//! `hidden_transform`. A file that leaves a parameter unset, holds a key no parameter takes, or has
//! a tensor of the wrong shape is refused: a partial load would run with random weights.

use std::collections::BTreeSet;
use std::path::Path;

use burn::prelude::*;
use burn::store::burn_pack::Tensor as PackTensor;
use burn::store::{ApplyResult, ModuleSnapshot, ModuleStore, PyTorchToBurnAdapter, SafetensorsStore, bridge};
use burn::tensor::DType;
use tempo_core::{Error, Result};

/// PyTorch's fused GRU gate rows, in order, and burn's gate modules.
const GRU_GATES: [&str; 3] = ["reset_gate", "update_gate", "new_gate"];
/// PyTorch's fused GRU tensor suffixes and where each goes in a burn gate.
const GRU_PARTS: [(&str, &str); 4] = [
    ("weight_ih_l0", "input_transform.weight"),
    ("weight_hh_l0", "hidden_transform.weight"),
    ("bias_ih_l0", "input_transform.bias"),
    ("bias_hh_l0", "hidden_transform.bias"),
];

/// Sets every parameter of `module` from the safetensors file at `path`.
pub fn load<M: ModuleSnapshot>(module: &mut M, path: &Path) -> Result<()> {
    let tensors = SafetensorsStore::from_file(path)
        .get_all_tensors()
        .map_err(|e| {
            Error::model_file_caused_by(path, "is not a readable safetensors file; re-export the model", e)
        })?
        .values()
        .cloned()
        .map(|t| prepare(t, path))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    let result = module.apply(tensors, None, Some(Box::new(PyTorchToBurnAdapter)), false);
    check(&result).map_err(|reason| Error::model_file(path, reason))
}

/// Refuses a tensor that is not f32 (burn would keep its dtype and fail at the first op); returns
/// a fused PyTorch GRU tensor as its three burn gate tensors and any other tensor as it is.
fn prepare(t: PackTensor, path: &Path) -> Result<Vec<PackTensor>> {
    if t.dtype != DType::F32 {
        return Err(Error::model_file(
            path,
            format!(
                "key `{}` is {:?}; every tensor must be f32 (docs/ZOO.md): re-export the model",
                t.name, t.dtype
            ),
        ));
    }
    let Some((prefix, part)) = GRU_PARTS.iter().find_map(|(fused, part)| {
        t.name.strip_suffix(fused).and_then(|p| p.strip_suffix('.')).map(|p| (p.to_owned(), *part))
    }) else {
        return Ok(vec![t]);
    };
    let data = bridge::to_data(&t).map_err(|e| {
        Error::model_file_caused_by(path, format!("key `{}` cannot be read; re-export the model", t.name), e)
    })?;
    let values = data.as_slice::<f32>().map_err(|e| {
        Error::model_file(
            path,
            format!("key `{}` cannot be read as f32 ({e:?}); re-export the model", t.name),
        )
    })?;
    let dims = t.shape.as_slice();
    if dims.is_empty() || !dims[0].is_multiple_of(3) {
        return Err(Error::model_file(
            path,
            format!(
                "key `{}` has shape {dims:?}: a fused GRU tensor has 3 x hidden rows; the file does not match the card's arch",
                t.name
            ),
        ));
    }
    let mut gate_dims = dims.to_vec();
    gate_dims[0] /= 3;
    let n = values.len() / 3;
    Ok(GRU_GATES
        .iter()
        .zip(values.chunks(n))
        .map(|(gate, rows)| {
            bridge::from_data(
                TensorData::new(rows.to_vec(), gate_dims.clone()),
                format!("{prefix}.{gate}.{part}"),
                None,
            )
        })
        .collect())
}

/// The PyTorch key a burn parameter path comes from (the inverse of the renames above).
fn pytorch_key(path: &str) -> String {
    for gate in GRU_GATES {
        for (fused, part) in GRU_PARTS {
            if let Some(prefix) = path.strip_suffix(&format!(".{gate}.{part}")) {
                return format!("{prefix}.{fused}");
            }
        }
    }
    match path.rsplit_once('.') {
        Some((prefix, "gamma")) => format!("{prefix}.weight"),
        Some((prefix, "beta")) => format!("{prefix}.bias"),
        _ => path.to_owned(),
    }
}

/// Refuses a load that left a parameter unset, ignored a key or hit a shape mismatch.
fn check(result: &ApplyResult) -> std::result::Result<(), String> {
    const HINT: &str =
        "the file does not match the card's arch: re-export the model, or fix `arch` in card.json";
    if let Some(e) = result.errors.first() {
        return Err(format!("cannot be loaded: {e} ({} error(s) in all); {HINT}", result.errors.len()));
    }
    let keys =
        |paths: &mut dyn Iterator<Item = &String>| paths.map(|p| pytorch_key(p)).collect::<BTreeSet<_>>();
    for (what, set) in [
        ("missing", keys(&mut result.missing.iter().map(|(p, _)| p))),
        ("unexpected", keys(&mut result.unused.iter())),
    ] {
        if let Some(first) = set.first() {
            let more = if set.len() > 1 { format!(" (and {} more)", set.len() - 1) } else { String::new() };
            return Err(format!("key `{first}` {what}{more}; {HINT}"));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::nn::{Gru, GruConfig, Linear};

    use crate::burn::layers::{linear, to_tensor};

    /// Writes `(name, shape, values)` triples as a little-endian f32 safetensors file.
    pub(crate) fn write_safetensors(path: &Path, tensors: &[(&str, Vec<usize>, Vec<f32>)]) {
        use safetensors::tensor::TensorView;
        let bytes: Vec<Vec<u8>> = tensors
            .iter()
            .map(|(_, _, values)| values.iter().flat_map(|v| v.to_le_bytes()).collect())
            .collect();
        let views: Vec<(&str, TensorView<'_>)> = tensors
            .iter()
            .zip(&bytes)
            .map(|((name, shape, _), b)| {
                (*name, TensorView::new(safetensors::Dtype::F32, shape.clone(), b).unwrap())
            })
            .collect();
        std::fs::write(path, safetensors::serialize(views.iter().map(|(k, v)| (*k, v)), None).unwrap())
            .unwrap();
    }

    #[derive(Module, Debug)]
    struct Net {
        fc: Linear,
        gru: Gru,
    }

    fn net(device: &Device) -> Net {
        Net { fc: linear(3, 2, device), gru: GruConfig::new(3, 2, true).init(device) }
    }

    fn ramp(n: usize, offset: f32) -> Vec<f32> {
        (0..n).map(|i| offset + i as f32).collect()
    }

    /// A PyTorch state_dict of [`Net`]: `fc` Linear(3, 2), `gru` GRU(3, 2).
    fn state_dict() -> Vec<(&'static str, Vec<usize>, Vec<f32>)> {
        vec![
            ("fc.weight", vec![2, 3], ramp(6, 0.0)),
            ("fc.bias", vec![2], ramp(2, 10.0)),
            ("gru.weight_ih_l0", vec![6, 3], ramp(18, 100.0)),
            ("gru.weight_hh_l0", vec![6, 2], ramp(12, 200.0)),
            ("gru.bias_ih_l0", vec![6], ramp(6, 300.0)),
            ("gru.bias_hh_l0", vec![6], ramp(6, 400.0)),
        ]
    }

    fn load_dict(name: &str, dict: &[(&str, Vec<usize>, Vec<f32>)]) -> Result<Net> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(format!("{name}.safetensors"));
        write_safetensors(&path, dict);
        let mut net = net(&Device::flex());
        load(&mut net, &path).map(|()| net)
    }

    fn values(p: &burn::module::Param<Tensor<2>>) -> crate::Tensor {
        to_tensor(p.val()).unwrap()
    }

    #[test]
    fn linear_weights_are_transposed_and_gru_gates_split_r_z_n() {
        let net = load_dict("ok", &state_dict()).unwrap();
        // PyTorch fc.weight [[0, 1, 2], [3, 4, 5]] is burn's [in, out] = its transpose.
        assert_eq!(values(&net.fc.weight).data, [0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
        // weight_ih_l0 rows 0..2 are r, 2..4 z, 4..6 n; each [2, 3] block arrives transposed.
        let gates = [&net.gru.reset_gate, &net.gru.update_gate, &net.gru.new_gate];
        for (g, gate) in gates.iter().enumerate() {
            let w = values(&gate.input_transform.weight);
            assert_eq!(w.shape, [3, 2]);
            let first_row = 100.0 + (g * 6) as f32;
            assert_eq!(
                w.data,
                [
                    first_row,
                    first_row + 3.0,
                    first_row + 1.0,
                    first_row + 4.0,
                    first_row + 2.0,
                    first_row + 5.0
                ]
            );
            let b = to_tensor(gate.hidden_transform.bias.as_ref().unwrap().val()).unwrap();
            assert_eq!(b.data, [400.0 + (2 * g) as f32, 401.0 + (2 * g) as f32]);
        }
    }

    #[test]
    fn partial_loads_are_refused_with_the_pytorch_key() {
        let mut dict = state_dict();
        dict.retain(|(n, _, _)| *n != "gru.bias_hh_l0");
        let e = load_dict("missing", &dict).unwrap_err().to_string();
        assert!(e.contains("key `gru.bias_hh_l0` missing"), "{e}");
        assert!(e.contains("does not match the card's arch"), "{e}");

        let mut dict = state_dict();
        dict.push(("extra.weight", vec![1], vec![0.0]));
        let e = load_dict("unused", &dict).unwrap_err().to_string();
        assert!(e.contains("key `extra.weight` unexpected"), "{e}");

        let mut dict = state_dict();
        dict[0] = ("fc.weight", vec![3, 2], ramp(6, 0.0));
        let e = load_dict("shape", &dict).unwrap_err().to_string();
        assert!(e.contains("fc.weight") && e.contains("does not match the card's arch"), "{e}");
    }

    #[test]
    fn an_unreadable_file_is_a_model_file_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("garbage.safetensors");
        std::fs::write(&path, b"not safetensors").unwrap();
        let e = load(&mut net(&Device::flex()), &path).unwrap_err();
        assert!(matches!(e, Error::ModelFile { .. }), "{e}");
    }

    #[test]
    fn pytorch_keys_name_the_file_tensors() {
        assert_eq!(pytorch_key("gru.update_gate.hidden_transform.bias"), "gru.bias_hh_l0");
        assert_eq!(pytorch_key("enc.norm.gamma"), "enc.norm.weight");
        assert_eq!(pytorch_key("enc.fc1.weight"), "enc.fc1.weight");
    }
}
