//! The monitor's weights as PyTorch names them: the `state_dict` keys and shapes of
//! `docs/MONITOR.md`, and `rpm.safetensors` read into them, checked key by key. The burn module
//! and the fused step both load through here.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensorError, SafeTensors};
use tempo_core::{Error, Result};

use super::config::RpmConfig;

/// A PyTorch `state_dict`: key -> tensor in PyTorch's layout.
pub type StateDict = BTreeMap<String, crate::Tensor>;

/// Every key of the PyTorch `state_dict` with its PyTorch shape, in `docs/MONITOR.md`'s order.
pub fn torch_shapes(cfg: &RpmConfig) -> Vec<(String, Vec<usize>)> {
    let (f, d, hh, a) = (cfg.feature_dim, cfg.d, cfg.hh, cfg.action_dim);
    let g = cfg.core.gates();
    let mut out: Vec<(String, Vec<usize>)> = Vec::new();
    let lin = |out: &mut Vec<(String, Vec<usize>)>, name: &str, i: usize, o: usize| {
        out.push((format!("{name}.weight"), vec![o, i]));
        out.push((format!("{name}.bias"), vec![o]));
    };
    lin(&mut out, "obs.fc1", f, d);
    lin(&mut out, "obs.fc2", d, d);
    for (name, shape) in [
        ("weight_ih_l0", vec![3 * d, a]),
        ("weight_hh_l0", vec![3 * d, d]),
        ("bias_ih_l0", vec![3 * d]),
        ("bias_hh_l0", vec![3 * d]),
    ] {
        out.push((format!("act_gru.{name}"), shape));
    }
    out.push(("len_emb.weight".into(), vec![cfg.n_max + 1, d]));
    out.push(("e0".into(), vec![d]));
    lin(&mut out, "v.fc1", 1, d);
    lin(&mut out, "v.fc2", d, d);
    out.push(("pos_emb.weight".into(), vec![cfg.t_max, d]));
    for (name, shape) in [
        ("weight_ih", vec![g * d, d]),
        ("weight_hh", vec![g * d, d]),
        ("bias_ih", vec![g * d]),
        ("bias_hh", vec![g * d]),
    ] {
        out.push((format!("core.{name}"), shape));
    }
    out.push(("task_emb.weight".into(), vec![cfg.tasks, d]));
    lin(&mut out, "head.fc1", 3 * d, hh);
    lin(&mut out, "head.fc2", hh, 1);
    out
}

/// Fails (with the reason) unless `dict` holds exactly the keys and PyTorch shapes of `cfg`.
pub fn check_state_dict(cfg: &RpmConfig, dict: &StateDict) -> std::result::Result<(), String> {
    let want: BTreeMap<String, Vec<usize>> = torch_shapes(cfg).into_iter().collect();
    let hint = format!(
        "the file does not match the monitor config {}: re-export the monitor, or fix `config` in monitor.json",
        serde_json::to_string(cfg).unwrap_or_default()
    );
    let listed = |keys: Vec<&String>, what: &str| -> Option<String> {
        let first = keys.first()?;
        let more = if keys.len() > 1 { format!(" (and {} more)", keys.len() - 1) } else { String::new() };
        Some(format!("key `{first}` {what}{more}; {hint}"))
    };
    if let Some(e) = listed(want.keys().filter(|k| !dict.contains_key(*k)).collect(), "missing") {
        return Err(e);
    }
    if let Some(e) = listed(dict.keys().filter(|k| !want.contains_key(*k)).collect(), "unexpected") {
        return Err(e);
    }
    for (key, shape) in &want {
        let got = &dict[key].shape;
        if got != shape {
            return Err(format!("key `{key}` has shape {got:?} where the monitor needs {shape:?}; {hint}"));
        }
    }
    Ok(())
}

/// Reads an `F32` safetensors file (through the `safetensors` crate): its tensors and its
/// `__metadata__`.
pub fn read_safetensors(path: &Path) -> Result<(StateDict, BTreeMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    let bad = |e: SafeTensorError| {
        Error::model_file_caused_by(path, "is not a valid safetensors file; re-export the monitor", e)
    };
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(bad)?;
    let meta = header.metadata().iter().flatten().map(|(k, v)| (k.clone(), v.clone())).collect();
    let mut dict = StateDict::new();
    for (name, view) in SafeTensors::deserialize(&bytes).map_err(bad)?.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(Error::model_file(
                path,
                format!(
                    "key `{name}` is {:?}; every tensor must be F32 (save the state dict with .float())",
                    view.dtype()
                ),
            ));
        }
        let values =
            view.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        dict.insert(name, crate::Tensor { shape: view.shape().to_vec(), data: values });
    }
    Ok((dict, meta))
}

/// Reads `path` and checks it holds exactly the keys and shapes of `cfg` ([`Error::ModelFile`]
/// naming the first key that differs otherwise).
pub fn load_state_dict(cfg: &RpmConfig, path: &Path) -> Result<StateDict> {
    let (dict, _meta) = read_safetensors(path)?;
    check_state_dict(cfg, &dict).map_err(|reason| Error::model_file(path, reason))?;
    Ok(dict)
}
