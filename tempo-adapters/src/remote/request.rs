//! The request frame: an observation as a str-keyed msgpack map, written by the client from an
//! [`InferRequest`] and read back by the server, plus the `tempo/*` keys of an exact replay.

use rmpv::Value;
use tempo_core::{Image, InferRequest, Observation};

use super::codec::{self, NdArray, f32_array, get, ndarray, scalar_bool, scalar_u64, str_map};
use super::config::{ImageDtype, ImageLayout, ObservationKeys};

/// The request key of the call's seed (u64): a server of ours seeds the model's noise with it.
pub const KEY_SEED: &str = "tempo/seed";
/// The request key of the episode step (`Observation::step`, int).
pub const KEY_STEP: &str = "tempo/step";
/// The request key of the number of samples wanted (int, AAC); sent when above 1.
pub const KEY_NUM_SAMPLES: &str = "tempo/num_samples";
/// The request key asking for the attention map (bool, Auto-Horizon); sent when true.
pub const KEY_ATTENTION: &str = "tempo/attention";
/// The request key asking for the observation features (bool, a monitor sharing them); sent when true.
pub const KEY_FEATURES: &str = "tempo/features";
/// The request key that starts a new episode (bool): our server calls the model's `reset` before
/// this call; sent on the first call after `reset`.
pub const KEY_RESET: &str = "tempo/reset";
/// The request key of the committed actions (f32 `[d, action_dim]`, [`InferRequest::prefix`]);
/// sent when the request has some and the server's model honours them.
pub const KEY_PREFIX: &str = "tempo/prefix";

/// How the client writes a request.
#[derive(Debug, Clone)]
pub struct RequestEncoder {
    /// The key names.
    pub keys: ObservationKeys,
    /// The frame's layout.
    pub layout: ImageLayout,
    /// The frame's element type.
    pub dtype: ImageDtype,
    /// Whether to ask for features on every call.
    pub features: bool,
    /// Whether to send a request's committed actions (the server's model honours them).
    pub prefix: bool,
    /// Values per action (the shape of `tempo/prefix`).
    pub action_dim: usize,
}

impl RequestEncoder {
    /// The msgpack bytes of `req`: state, prompt (the instruction), the frame when the observation
    /// has one, and the `tempo/*` keys (`reset`: the first call of an episode).
    pub fn encode(&self, req: &InferRequest<'_>, reset: bool) -> Vec<u8> {
        let obs = req.obs;
        let mut entries = vec![
            (self.keys.state.as_str(), f32_array(&obs.state, &[obs.state.len()])),
            (self.keys.prompt.as_str(), Value::from(obs.instruction.as_str())),
        ];
        if let Some(img) = &obs.image {
            let frame = self.frame(img);
            match &self.keys.images {
                Some(images) => {
                    entries.push((images.as_str(), str_map(vec![(self.keys.image.as_str(), frame)])))
                }
                None => entries.push((self.keys.image.as_str(), frame)),
            }
        }
        entries.push((KEY_SEED, Value::from(req.seed)));
        entries.push((KEY_STEP, Value::from(obs.step as u64)));
        if req.num_samples > 1 {
            entries.push((KEY_NUM_SAMPLES, Value::from(req.num_samples as u64)));
        }
        if req.attention {
            entries.push((KEY_ATTENTION, Value::Boolean(true)));
        }
        if self.features {
            entries.push((KEY_FEATURES, Value::Boolean(true)));
        }
        if reset {
            entries.push((KEY_RESET, Value::Boolean(true)));
        }
        if self.prefix && !req.prefix.is_empty() {
            let a = self.action_dim.max(1);
            entries.push((KEY_PREFIX, f32_array(req.prefix, &[req.prefix.len() / a, a])));
        }
        codec::to_bytes(&str_map(entries))
    }

    fn frame(&self, img: &Image) -> Value {
        let (h, w, c) = (img.height, img.width, img.channels);
        let (bytes, shape) = match self.layout {
            ImageLayout::Hwc => (img.data.clone(), [h, w, c]),
            ImageLayout::Chw => {
                let mut out = Vec::with_capacity(img.data.len());
                for ch in 0..c {
                    out.extend(img.data.iter().skip(ch).step_by(c.max(1)));
                }
                (out, [c, h, w])
            }
        };
        match self.dtype {
            ImageDtype::Uint8 => codec::u8_array(bytes, &shape),
            ImageDtype::Float32 => {
                let v: Vec<f32> = bytes.iter().map(|&b| f32::from(b) / 255.0).collect();
                f32_array(&v, &shape)
            }
        }
    }
}

/// A request as the server reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedRequest {
    /// The state.
    pub state: Vec<f32>,
    /// The prompt, when sent.
    pub prompt: Option<String>,
    /// The camera frame, when sent, as `[H, W, C]` bytes.
    pub image: Option<Image>,
    /// `tempo/seed`.
    pub seed: Option<u64>,
    /// `tempo/step`.
    pub step: Option<usize>,
    /// `tempo/num_samples` (1 when absent).
    pub num_samples: usize,
    /// `tempo/attention`.
    pub attention: bool,
    /// `tempo/features`.
    pub features: bool,
    /// `tempo/reset`.
    pub reset: bool,
    /// `tempo/prefix`, flat (empty when absent).
    pub prefix: Vec<f32>,
    /// Values per action of `tempo/prefix` (0 when absent).
    pub prefix_action_dim: usize,
}

impl DecodedRequest {
    /// The observation for `task` (`instruction` = the prompt).
    pub fn observation(&self, task: &str, instruction: &str) -> Observation {
        let mut obs = Observation::new(self.state.clone(), task, instruction);
        obs.image = self.image.clone();
        obs.step = self.step.unwrap_or(0);
        obs
    }
}

/// Reads a request frame; the error says which key is wrong and how to send it.
pub fn decode_request(bytes: &[u8], keys: &ObservationKeys) -> Result<DecodedRequest, String> {
    let v = codec::from_bytes(bytes).map_err(|e| format!("the request {e}"))?;
    if !v.is_map() {
        return Err("the request is not a msgpack map: send a map of str keys".into());
    }
    let state = match get(&v, &keys.state) {
        None => {
            return Err(format!(
                "the request has no `{}` key: send the state as a float32 ndarray",
                keys.state
            ));
        }
        Some(s) => array(s, &keys.state)?,
    };
    if state.shape.len() != 1 {
        return Err(format!("`{}` has shape {:?}: send the state as a 1-d array", keys.state, state.shape));
    }
    let prompt = match get(&v, &keys.prompt) {
        None => None,
        Some(p) => Some(
            p.as_str()
                .ok_or_else(|| format!("`{}` is not a str: send the instruction", keys.prompt))?
                .to_owned(),
        ),
    };
    let frame = get(&v, &keys.image).map(|f| (keys.image.clone(), f)).or_else(|| {
        let images = get(&v, keys.images.as_deref()?)?;
        let name = keys.images.clone().unwrap_or_default();
        get(images, &keys.image).map(|f| (format!("{name}/{}", keys.image), f)).or_else(|| {
            images.as_map()?.first().map(|(k, f)| (format!("{name}/{}", k.as_str().unwrap_or("?")), f))
        })
    });
    let image = match frame {
        None => None,
        Some((name, f)) => Some(image(&array(f, &name)?, &name)?),
    };
    let int = |key: &str| -> Result<Option<u64>, String> {
        get(&v, key)
            .map(|x| scalar_u64(x).ok_or_else(|| format!("`{key}` is not a non-negative int")))
            .transpose()
    };
    let flag = |key: &str| -> Result<bool, String> {
        get(&v, key).map_or(Ok(false), |x| scalar_bool(x).ok_or_else(|| format!("`{key}` is not a bool")))
    };
    let num_samples = int(KEY_NUM_SAMPLES)?.unwrap_or(1).max(1);
    let (prefix, prefix_action_dim) = match get(&v, KEY_PREFIX) {
        None => (Vec::new(), 0),
        Some(p) => {
            let a = array(p, KEY_PREFIX)?;
            if a.shape.len() != 2 || a.shape.contains(&0) {
                return Err(format!(
                    "`{KEY_PREFIX}` has shape {:?}: send the committed actions as a 2-d [d, action_dim] array",
                    a.shape
                ));
            }
            (a.to_f32(), a.shape[1])
        }
    };
    Ok(DecodedRequest {
        state: state.to_f32(),
        prompt,
        image,
        seed: int(KEY_SEED)?,
        step: int(KEY_STEP)?.map(|s| s as usize),
        num_samples: usize::try_from(num_samples).map_err(|_| format!("`{KEY_NUM_SAMPLES}` is too large"))?,
        attention: flag(KEY_ATTENTION)?,
        features: flag(KEY_FEATURES)?,
        reset: flag(KEY_RESET)?,
        prefix,
        prefix_action_dim,
    })
}

fn array(v: &Value, key: &str) -> Result<NdArray, String> {
    match ndarray(v) {
        Ok(Some(a)) => Ok(a),
        Ok(None) => Err(format!(
            "`{key}` is not an ndarray: send it msgpack-numpy encoded (a map with bin keys __ndarray__, data, dtype, shape)"
        )),
        Err(e) => Err(format!("`{key}` {e}")),
    }
}

/// A `[3, H, W]` or `[H, W, 3]` frame (uint8 or float in 0..=1) as an `[H, W, C]` image.
fn image(a: &NdArray, key: &str) -> Result<Image, String> {
    let bytes = if a.dtype == codec::Dtype::U8 {
        a.data.clone()
    } else {
        a.to_f32().iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect()
    };
    match a.shape[..] {
        [h, w, c @ (1 | 3 | 4)] => Ok(Image { width: w, height: h, channels: c, data: bytes }),
        [c @ (1 | 3 | 4), h, w] => {
            let mut data = vec![0u8; bytes.len()];
            for (ch, plane) in bytes.chunks_exact((h * w).max(1)).enumerate() {
                for (px, &b) in plane.iter().enumerate() {
                    data[px * c + ch] = b;
                }
            }
            Ok(Image { width: w, height: h, channels: c, data })
        }
        _ => Err(format!("`{key}` has shape {:?}: send the frame as [H, W, 3] or [3, H, W]", a.shape)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_core::TaskInfo;

    fn encoder(layout: ImageLayout, images: Option<&str>) -> RequestEncoder {
        let keys = ObservationKeys { images: images.map(Into::into), ..ObservationKeys::default() };
        RequestEncoder { keys, layout, dtype: ImageDtype::Uint8, features: true, prefix: true, action_dim: 2 }
    }

    #[test]
    fn a_request_round_trips_in_either_layout_and_nesting() {
        let mut obs = Observation::new(vec![0.5, -1.0], "reach", "reach the cube");
        obs.step = 12;
        // 1 x 2 pixels, RGB.
        obs.image = Some(Image { width: 2, height: 1, channels: 3, data: vec![1, 2, 3, 4, 5, 6] });
        let task = TaskInfo::new("reach", "reach the cube", "clean", 40.0);
        let req = InferRequest::new(&obs, &task, 99).with_samples(3).with_attention(true);
        for (layout, images) in
            [(ImageLayout::Hwc, None), (ImageLayout::Chw, None), (ImageLayout::Hwc, Some("images"))]
        {
            let enc = encoder(layout, images);
            let got = decode_request(&enc.encode(&req, true), &enc.keys).unwrap();
            assert_eq!(got.state, vec![0.5, -1.0]);
            assert_eq!(got.prompt.as_deref(), Some("reach the cube"));
            assert_eq!(got.image, obs.image, "{layout:?} {images:?}");
            assert_eq!((got.seed, got.step, got.num_samples), (Some(99), Some(12), 3));
            assert!(got.attention && got.features && got.reset);
            assert_eq!(got.observation("reach", "reach the cube"), obs);
            assert!(got.prefix.is_empty(), "no committed actions, no key");
        }
    }

    #[test]
    fn committed_actions_travel_as_a_d_by_action_dim_array_when_the_server_honours_them() {
        let obs = Observation::new(vec![0.5], "reach", "reach the cube");
        let task = TaskInfo::new("reach", "reach the cube", "clean", 40.0);
        let prefix = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let req = InferRequest::new(&obs, &task, 1).with_prefix(&prefix);
        let enc = encoder(ImageLayout::Hwc, None);
        let got = decode_request(&enc.encode(&req, false), &enc.keys).unwrap();
        assert_eq!((got.prefix.as_slice(), got.prefix_action_dim), (&prefix[..], 2));
        let quiet = RequestEncoder { prefix: false, ..enc.clone() };
        assert!(decode_request(&quiet.encode(&req, false), &enc.keys).unwrap().prefix.is_empty());
        let flat = codec::to_bytes(&str_map(vec![
            ("state", f32_array(&[1.0], &[1])),
            (KEY_PREFIX, f32_array(&prefix, &[6])),
        ]));
        let e = decode_request(&flat, &enc.keys).unwrap_err();
        assert!(e.contains("`tempo/prefix` has shape [6]") && e.contains("[d, action_dim]"), "{e}");
    }

    #[test]
    fn the_state_entry_is_laid_out_as_openpi_writes_it() {
        let obs = Observation::new(vec![1.0, 2.0], "t", "go");
        let task = TaskInfo::new("t", "go", "clean", 10.0);
        let enc = RequestEncoder {
            keys: ObservationKeys::default(),
            layout: ImageLayout::Hwc,
            dtype: ImageDtype::Uint8,
            features: false,
            prefix: true,
            action_dim: 2,
        };
        let bytes = enc.encode(&InferRequest::new(&obs, &task, 5), false);
        let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        // A fixmap of 4 str keys: state (OPENPI.md's example entry, byte for byte), prompt, tempo/seed, tempo/step.
        let state = "a5737461746584c40b5f5f6e6461727261795f5fc3c40464617461c4080000803f00000040c4056474797065a33c6634c40573686170659102";
        assert_eq!(
            hex,
            format!("84{state}a670726f6d7074a2676faa74656d706f2f7365656405aa74656d706f2f7374657000")
        );
    }

    #[test]
    fn bad_requests_say_which_key_and_what_to_send() {
        let keys = ObservationKeys::default();
        let no_state = codec::to_bytes(&str_map(vec![("prompt", Value::from("x"))]));
        assert!(decode_request(&no_state, &keys).unwrap_err().contains("no `state` key"));
        let str_state = codec::to_bytes(&str_map(vec![("state", Value::from("x"))]));
        assert!(decode_request(&str_state, &keys).unwrap_err().contains("msgpack-numpy"));
        let bad_img = codec::to_bytes(&str_map(vec![
            ("state", f32_array(&[1.0], &[1])),
            ("image", codec::u8_array(vec![0; 10], &[2, 5])),
        ]));
        assert!(decode_request(&bad_img, &keys).unwrap_err().contains("[H, W, 3] or [3, H, W]"));
        assert!(decode_request(&[0x92, 0x01], &keys).unwrap_err().contains("not msgpack"));
    }
}
