//! The response frame (actions plus the optional signals and openpi's timing maps) and the metadata
//! frame a server sends first.

use rmpv::Value;
use tempo_core::{ActionChunk, AttentionMap, CallTiming, ChunkOutput, ModelSpec};

use super::codec::{self, f32_array, get, ndarray, scalar_bool, scalar_f64, scalar_u64, str_map};

/// What a server tells about its model in the metadata frame. Every field is optional: real openpi
/// servers send an empty map.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServerMetadata {
    /// `name`.
    pub name: Option<String>,
    /// `horizon`.
    pub horizon: Option<usize>,
    /// `action_dim`.
    pub action_dim: Option<usize>,
    /// `execution_horizon`.
    pub execution_horizon: Option<usize>,
    /// `max_samples`.
    pub max_samples: Option<usize>,
    /// `attention`.
    pub attention: Option<bool>,
    /// `feature_dim`.
    pub feature_dim: Option<usize>,
    /// `inpainting`: the model honours committed actions (`tempo/prefix`); sent when it does.
    pub inpainting: Option<bool>,
}

impl ServerMetadata {
    /// The metadata of a server of ours for `spec`.
    pub fn of(spec: &ModelSpec) -> Self {
        ServerMetadata {
            name: Some(spec.name.clone()),
            horizon: Some(spec.horizon),
            action_dim: Some(spec.action_dim),
            execution_horizon: Some(spec.default_execution),
            max_samples: Some(spec.max_samples),
            attention: Some(spec.attention),
            feature_dim: spec.feature_dim,
            inpainting: spec.inpainting.then_some(true),
        }
    }

    /// The msgpack map.
    pub fn encode(&self) -> Vec<u8> {
        let int = |v: Option<usize>| v.map(|n| Value::from(n as u64));
        let entries: Vec<(&str, Option<Value>)> = vec![
            ("name", self.name.as_deref().map(Value::from)),
            ("horizon", int(self.horizon)),
            ("action_dim", int(self.action_dim)),
            ("execution_horizon", int(self.execution_horizon)),
            ("max_samples", int(self.max_samples)),
            ("attention", self.attention.map(Value::Boolean)),
            ("feature_dim", int(self.feature_dim)),
            ("inpainting", self.inpainting.map(Value::Boolean)),
        ];
        codec::to_bytes(&str_map(entries.into_iter().filter_map(|(k, v)| Some((k, v?))).collect()))
    }

    /// Reads a metadata frame: any map (unknown and mistyped keys are ignored); not a map is an error.
    pub fn decode(bytes: &[u8]) -> Result<(Self, Value), String> {
        let v = codec::from_bytes(bytes).map_err(|e| format!("the metadata frame {e}"))?;
        if !v.is_map() {
            return Err("the metadata frame is not a msgpack map: is this an openpi policy server?".into());
        }
        let int = |k: &str| {
            get(&v, k).and_then(scalar_u64).and_then(|n| usize::try_from(n).ok()).filter(|&n| n > 0)
        };
        let meta = ServerMetadata {
            name: get(&v, "name").and_then(Value::as_str).map(str::to_owned),
            horizon: int("horizon"),
            action_dim: int("action_dim"),
            execution_horizon: int("execution_horizon"),
            max_samples: int("max_samples"),
            attention: get(&v, "attention").and_then(scalar_bool),
            feature_dim: int("feature_dim"),
            inpainting: get(&v, "inpainting").and_then(scalar_bool),
        };
        Ok((meta, v))
    }
}

/// The server's side of one call's timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerTiming {
    /// Milliseconds in the model.
    pub infer_ms: f64,
    /// The previous loop on this connection, from its receive to its send (none on the first).
    pub prev_total_ms: Option<f64>,
}

/// The response map of a server of ours: `actions` f32 `[H, D]`, the extra `samples` f32 `[N-1, H, D]`
/// when more than one was asked, `attention` f32 `[H, H]` and `features` f32 `[F]` when asked and
/// present, `server_timing` and `policy_timing`.
pub fn encode_response(out: &ChunkOutput, attention: bool, features: bool, timing: ServerTiming) -> Vec<u8> {
    let a = &out.actions;
    let mut entries = vec![("actions", f32_array(a.as_slice(), &[a.horizon(), a.action_dim()]))];
    if !out.samples.is_empty() {
        let flat: Vec<f32> = out.samples.iter().flat_map(|s| s.as_slice().iter().copied()).collect();
        entries.push(("samples", f32_array(&flat, &[out.samples.len(), a.horizon(), a.action_dim()])));
    }
    if let Some(att) = out.attention.as_ref().filter(|_| attention) {
        entries.push(("attention", f32_array(att.as_slice(), &[att.size(), att.size()])));
    }
    if let Some(f) = out.features.as_ref().filter(|_| features) {
        entries.push(("features", f32_array(f, &[f.len()])));
    }
    let mut server = vec![("infer_ms", Value::F64(timing.infer_ms))];
    if let Some(p) = timing.prev_total_ms {
        server.push(("prev_total_ms", Value::F64(p)));
    }
    entries.push(("server_timing", str_map(server)));
    entries.push(("policy_timing", str_map(vec![("infer_ms", Value::F64(timing.infer_ms))])));
    codec::to_bytes(&str_map(entries))
}

/// What went wrong reading a response, with the decoder's error when there is one.
#[derive(Debug)]
pub struct ResponseError {
    /// What is wrong and what to do.
    pub reason: String,
    /// The chunk constructor's error (shape, non-finite values), when it refused.
    pub source: Option<Box<tempo_core::Error>>,
}

impl ResponseError {
    fn new(reason: impl Into<String>) -> Self {
        ResponseError { reason: reason.into(), source: None }
    }
}

fn floats(v: &Value, key: &str) -> Result<(Vec<f32>, Vec<usize>), ResponseError> {
    match ndarray(v) {
        Ok(Some(a)) => Ok((a.to_f32(), a.shape)),
        Ok(None) => Err(ResponseError::new(format!("`{key}` is not a msgpack-numpy ndarray"))),
        Err(e) => Err(ResponseError::new(format!("`{key}` {e}"))),
    }
}

/// Reads a response for a model of `spec`: `action_key` must hold exactly `[horizon, action_dim]`
/// finite values; `samples`, `attention` and `features` are read when present; unknown keys are
/// ignored. Nothing of a malformed response is returned. The output's timing holds the server's
/// values (its round trip is the caller's to fill in).
pub fn decode_response(
    bytes: &[u8],
    action_key: &str,
    spec: &ModelSpec,
) -> Result<ChunkOutput, ResponseError> {
    let v = codec::from_bytes(bytes).map_err(|e| ResponseError::new(format!("the response {e}")))?;
    if !v.is_map() {
        return Err(ResponseError::new("the response is not a msgpack map"));
    }
    let Some(actions) = get(&v, action_key) else {
        let keys: Vec<&str> = v.as_map().into_iter().flatten().filter_map(|(k, _)| k.as_str()).collect();
        return Err(ResponseError::new(format!(
            "the response has no `{action_key}` (keys: {keys:?}); set `action_key` to the key the policy returns"
        )));
    };
    let (h, d) = (spec.horizon, spec.action_dim);
    let (data, shape) = floats(actions, action_key)?;
    if shape != [h, d] {
        return Err(ResponseError::new(format!(
            "`{action_key}` has shape {shape:?}, expected [{h}, {d}]; set `horizon` and `action_dim` in the remote config to what the server's policy returns"
        )));
    }
    let chunk = |data: Vec<f32>, what: &str| {
        ActionChunk::new(data, h, d).map_err(|e| ResponseError {
            reason: format!("`{what}` is not a valid chunk; no action of it is used"),
            source: Some(Box::new(e)),
        })
    };
    let mut output = ChunkOutput::new(chunk(data, action_key)?);
    if let Some(s) = get(&v, "samples") {
        let (data, shape) = floats(s, "samples")?;
        match shape[..] {
            [n, sh, sd] if sh == h && sd == d => {
                let samples = data
                    .chunks_exact(h * d)
                    .map(|c| chunk(c.to_vec(), "samples"))
                    .collect::<Result<Vec<_>, _>>()?;
                debug_assert_eq!(samples.len(), n);
                output = output.with_samples(samples);
            }
            _ => {
                return Err(ResponseError::new(format!(
                    "`samples` has shape {shape:?}, expected [N, {h}, {d}]"
                )));
            }
        }
    }
    if let Some(a) = get(&v, "attention") {
        let (data, shape) = floats(a, "attention")?;
        if shape != [h, h] {
            return Err(ResponseError::new(format!("`attention` has shape {shape:?}, expected [{h}, {h}]")));
        }
        let map = AttentionMap::new(data, h).map_err(|e| ResponseError {
            reason: "`attention` is not a valid map".into(),
            source: Some(Box::new(e)),
        })?;
        output = output.with_attention(map);
    }
    if let Some(f) = get(&v, "features") {
        let (data, shape) = floats(f, "features")?;
        if shape.len() != 1 || data.iter().any(|x| !x.is_finite()) {
            return Err(ResponseError::new(format!("`features` of shape {shape:?} must be 1-d and finite")));
        }
        output = output.with_features(data);
    }
    let ms = |map: &str, key: &str| get(&v, map).and_then(|m| get(m, key)).and_then(scalar_f64);
    let timing = CallTiming::default()
        .with_server(ms("server_timing", "infer_ms"), ms("server_timing", "prev_total_ms"))
        .with_policy(ms("policy_timing", "infer_ms"));
    Ok(output.with_timing(timing))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> ModelSpec {
        ModelSpec::new("m", 2, 3, 2).with_max_samples(2).with_attention().with_feature_dim(1)
    }

    fn output() -> ChunkOutput {
        let c = |v: f32| ActionChunk::new(vec![v; 6], 3, 2).unwrap();
        ChunkOutput::new(c(0.25))
            .with_samples(vec![c(0.5)])
            .with_attention(AttentionMap::new(vec![1.0 / 3.0; 9], 3).unwrap())
            .with_features(vec![7.0])
    }

    #[test]
    fn a_response_round_trips_with_its_signals_and_timing() {
        let bytes =
            encode_response(&output(), true, true, ServerTiming { infer_ms: 4.5, prev_total_ms: Some(9.0) });
        let got = decode_response(&bytes, "actions", &spec()).unwrap();
        let want = output()
            .with_timing(CallTiming::default().with_server(Some(4.5), Some(9.0)).with_policy(Some(4.5)));
        assert_eq!(got, want);
        let bare =
            encode_response(&output(), false, false, ServerTiming { infer_ms: 1.0, prev_total_ms: None });
        let got = decode_response(&bare, "actions", &spec()).unwrap();
        assert!(got.attention.is_none() && got.features.is_none() && got.samples.len() == 1);
        assert_eq!(got.timing.unwrap().server_prev_total_ms, None);
    }

    #[test]
    fn malformed_responses_are_refused_whole() {
        let resp =
            |actions: Value| codec::to_bytes(&str_map(vec![("actions", actions), ("extra", Value::Nil)]));
        let e = decode_response(&codec::to_bytes(&str_map(vec![("act", Value::Nil)])), "actions", &spec())
            .unwrap_err();
        assert!(e.reason.contains("no `actions` (keys: [\"act\"])"), "{}", e.reason);
        let e = decode_response(&resp(f32_array(&[0.0; 4], &[2, 2])), "actions", &spec()).unwrap_err();
        assert!(e.reason.contains("shape [2, 2], expected [3, 2]"), "{}", e.reason);
        let mut nan = vec![0.0; 6];
        nan[4] = f32::NAN;
        let e = decode_response(&resp(f32_array(&nan, &[3, 2])), "actions", &spec()).unwrap_err();
        assert!(matches!(e.source.as_deref(), Some(tempo_core::Error::NonFinite { index: 4, .. })), "{e:?}");
        let f8 =
            codec::ndarray_value("<f8", &[3, 2], [0.5f64; 6].iter().flat_map(|v| v.to_le_bytes()).collect());
        assert_eq!(decode_response(&resp(f8), "actions", &spec()).unwrap().actions.as_slice(), &[0.5; 6]);
    }

    #[test]
    fn metadata_reads_what_it_knows_and_accepts_the_empty_map() {
        let (m, _) = ServerMetadata::decode(&[0x80]).unwrap();
        assert_eq!(m, ServerMetadata::default());
        let ours = ServerMetadata::of(&spec());
        assert_eq!(ServerMetadata::decode(&ours.encode()).unwrap().0, ours);
        assert!(ServerMetadata::decode(&[0x01]).unwrap_err().contains("not a msgpack map"));
    }
}
