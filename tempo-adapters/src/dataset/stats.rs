//! Per-feature statistics as LeRobot stores them in `meta/stats.json` and in the `stats/...` columns
//! of the episode table: per dimension `min`, `max`, `mean`, `std` (population), `count` (frames)
//! and the quantiles `q01`, `q10`, `q50`, `q90`, `q99` (LeRobot 0.4's `DEFAULT_QUANTILES`).
//!
//! LeRobot estimates quantiles from 5000-bin histograms and averages per-episode values; this module
//! computes them exactly over all frames, with numpy's default (linear) interpolation. Image
//! statistics are per channel over every pixel, scaled to [0, 1], stored with shape `[3, 1, 1]`.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Map, Value, json};
use tempo_core::Result;

use super::Episode;
use super::io::format_error;
use super::layout::{
    ACTION_KEY, EPISODE_INDEX_KEY, FRAME_INDEX_KEY, IMAGE_KEY, INDEX_KEY, STATE_KEY, TASK_INDEX_KEY,
    TIMESTAMP_KEY,
};

/// The quantiles LeRobot 0.4 stores, with their keys.
pub const QUANTILES: [(&str, f64); 5] =
    [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)];

/// Statistics of every feature of a dataset, keyed by feature name (`observation.state`, `action`,
/// `observation.image`, `timestamp`, `frame_index`, `episode_index`, `index`, `task_index`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    /// Feature name to its statistics.
    pub features: BTreeMap<String, FeatureStats>,
}

impl Stats {
    /// The statistics of `feature`, if the dataset has them.
    pub fn get(&self, feature: &str) -> Option<&FeatureStats> {
        self.features.get(feature)
    }
}

/// Statistics of one feature, one value per dimension (per channel for images).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeatureStats {
    /// Smallest value.
    pub min: Vec<f64>,
    /// Largest value.
    pub max: Vec<f64>,
    /// Mean.
    pub mean: Vec<f64>,
    /// Population standard deviation (numpy's `std`, `ddof = 0`).
    pub std: Vec<f64>,
    /// Number of frames.
    pub count: u64,
    /// Quantiles by key (`q01`, `q10`, `q50`, `q90`, `q99`); empty where the file has none (v2.1).
    pub quantiles: BTreeMap<String, Vec<f64>>,
}

/// Collects the values of a vector feature, frame by frame, and computes its statistics exactly.
#[derive(Debug, Clone)]
pub struct VectorStats {
    dim: usize,
    /// One column of values per dimension.
    columns: Vec<Vec<f64>>,
}

impl VectorStats {
    /// An empty collector for `dim`-dimensional values.
    pub fn new(dim: usize) -> Self {
        VectorStats { dim, columns: vec![Vec::new(); dim] }
    }

    /// Adds frames given row-major as `frames * dim` values.
    pub fn extend<T: Copy + Into<f64>>(&mut self, values: &[T]) {
        for row in values.chunks_exact(self.dim) {
            for (col, v) in self.columns.iter_mut().zip(row) {
                col.push((*v).into());
            }
        }
    }

    /// Adds one value per frame of a scalar feature (`dim` 1).
    pub fn extend_scalar(&mut self, values: impl IntoIterator<Item = f64>) {
        self.columns[0].extend(values);
    }

    /// Adds everything `other` collected.
    pub fn merge(&mut self, other: &VectorStats) {
        for (a, b) in self.columns.iter_mut().zip(&other.columns) {
            a.extend_from_slice(b);
        }
    }

    /// The statistics; `None` without frames.
    pub fn finish(&self) -> Option<FeatureStats> {
        let n = self.columns.first().map_or(0, Vec::len);
        if n == 0 {
            return None;
        }
        let mut s = FeatureStats { count: n as u64, ..FeatureStats::default() };
        let mut quantiles: Vec<Vec<f64>> = vec![Vec::with_capacity(self.dim); QUANTILES.len()];
        for col in &self.columns {
            let mean = col.iter().sum::<f64>() / n as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
            let mut sorted = col.clone();
            sorted.sort_by(f64::total_cmp);
            s.min.push(sorted[0]);
            s.max.push(sorted[n - 1]);
            s.mean.push(mean);
            s.std.push(var.sqrt());
            for (out, (_, q)) in quantiles.iter_mut().zip(QUANTILES) {
                out.push(tempo_core::quantile::linear(&sorted, q));
            }
        }
        s.quantiles = QUANTILES.iter().map(|(k, _)| (*k).to_owned()).zip(quantiles).collect();
        Some(s)
    }
}

/// Collects per-channel histograms of 8-bit images; statistics are exact and scaled to [0, 1].
#[derive(Debug, Clone)]
pub struct ImageStats {
    histograms: Vec<[u64; 256]>,
    frames: u64,
}

impl ImageStats {
    /// An empty collector for images with `channels` channels.
    pub fn new(channels: usize) -> Self {
        ImageStats { histograms: vec![[0; 256]; channels], frames: 0 }
    }

    /// Adds one interleaved (`h x w x c`) image.
    pub fn add(&mut self, data: &[u8]) {
        let c = self.histograms.len();
        for px in data.chunks_exact(c) {
            for (hist, v) in self.histograms.iter_mut().zip(px) {
                hist[usize::from(*v)] += 1;
            }
        }
        self.frames += 1;
    }

    /// Adds everything `other` collected.
    pub fn merge(&mut self, other: &ImageStats) {
        for (a, b) in self.histograms.iter_mut().zip(&other.histograms) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self.frames += other.frames;
    }

    /// The statistics; `None` without images.
    pub fn finish(&self) -> Option<FeatureStats> {
        if self.frames == 0 {
            return None;
        }
        let mut s = FeatureStats { count: self.frames, ..FeatureStats::default() };
        let mut quantiles: Vec<Vec<f64>> = vec![Vec::new(); QUANTILES.len()];
        for hist in &self.histograms {
            let n: u64 = hist.iter().sum();
            let (sum, sum_sq) = hist.iter().enumerate().fold((0u128, 0u128), |(s, q), (v, &k)| {
                let (v, k) = (v as u128, u128::from(k));
                (s + v * k, q + v * v * k)
            });
            let nn = u128::from(n);
            // exact: var * n^2 = n * sum_sq - sum^2
            let var = (nn * sum_sq - sum * sum) as f64 / (nn * nn) as f64;
            let value_at = |rank: u64| -> f64 {
                let mut seen = 0;
                for (v, &k) in hist.iter().enumerate() {
                    seen += k;
                    if seen > rank {
                        return v as f64;
                    }
                }
                255.0
            };
            s.min.push(value_at(0) / 255.0);
            s.max.push(value_at(n - 1) / 255.0);
            s.mean.push(sum as f64 / n as f64 / 255.0);
            s.std.push(var.sqrt() / 255.0);
            for (out, (_, q)) in quantiles.iter_mut().zip(QUANTILES) {
                let h = (n - 1) as f64 * q;
                let lo = h.floor() as u64;
                let hi = (lo + 1).min(n - 1);
                let (a, b) = (value_at(lo), value_at(hi));
                out.push((a + (h - lo as f64) * (b - a)) / 255.0);
            }
        }
        s.quantiles = QUANTILES.iter().map(|(k, _)| (*k).to_owned()).zip(quantiles).collect();
        Some(s)
    }
}

impl FeatureStats {
    /// The named statistics in file order: `min`, `max`, `mean`, `std`, then the quantiles (`count`
    /// is separate because it is an integer).
    pub fn vectors(&self) -> impl Iterator<Item = (&str, &[f64])> {
        [("min", &self.min), ("max", &self.max), ("mean", &self.mean), ("std", &self.std)]
            .into_iter()
            .map(|(k, v)| (k, v.as_slice()))
            .chain(self.quantiles.iter().map(|(k, v)| (k.as_str(), v.as_slice())))
    }

    /// JSON as in `stats.json`; image features nest every value as `[[v]]` (shape `[c, 1, 1]`).
    pub fn to_json(&self, image: bool) -> Value {
        let wrap =
            |v: &[f64]| -> Value { if image { v.iter().map(|x| json!([[x]])).collect() } else { json!(v) } };
        let mut map = Map::new();
        for (k, v) in self.vectors() {
            map.insert(k.to_owned(), wrap(v));
        }
        map.insert("count".to_owned(), json!([self.count]));
        Value::Object(map)
    }

    /// Parses one feature's entry of `stats.json` (or of `episodes_stats.jsonl`); nested arrays
    /// are flattened. `path` names the file in errors.
    pub fn from_json(value: &Value, path: &Path, feature: &str) -> Result<Self> {
        let bad = |what: &str| format_error(path, format!("stats of `{feature}`: {what}"));
        let map = value.as_object().ok_or_else(|| bad("not an object"))?;
        let mut s = FeatureStats::default();
        for (key, v) in map {
            let mut flat = Vec::new();
            flatten(v, &mut flat)
                .ok_or_else(|| bad(&format!("`{key}` is not a (nested) list of numbers")))?;
            match key.as_str() {
                "min" => s.min = flat,
                "max" => s.max = flat,
                "mean" => s.mean = flat,
                "std" => s.std = flat,
                "count" => s.count = flat.first().copied().unwrap_or(0.0).max(0.0) as u64,
                q if q.len() > 1 && q.starts_with('q') && q[1..].bytes().all(|b| b.is_ascii_digit()) => {
                    s.quantiles.insert(q.to_owned(), flat);
                }
                _ => {}
            }
        }
        Ok(s)
    }

    /// Combines per-episode statistics as LeRobot's `aggregate_feature_stats` does: min of mins,
    /// max of maxes, count-weighted mean, pooled variance, count-weighted quantiles.
    pub fn aggregate(parts: &[&FeatureStats]) -> FeatureStats {
        let total: u64 = parts.iter().map(|p| p.count).sum();
        let Some(first) = parts.first() else { return FeatureStats::default() };
        if total == 0 {
            return (*first).clone();
        }
        let dim = first.mean.len();
        let t = total as f64;
        let weighted = |get: &dyn Fn(&FeatureStats) -> &Vec<f64>| -> Vec<f64> {
            (0..dim)
                .map(|i| {
                    parts.iter().map(|p| get(p).get(i).copied().unwrap_or(0.0) * p.count as f64).sum::<f64>()
                        / t
                })
                .collect()
        };
        let mean = weighted(&|p| &p.mean);
        let std = (0..dim)
            .map(|i| {
                let var = parts
                    .iter()
                    .map(|p| {
                        let d = p.mean.get(i).copied().unwrap_or(0.0) - mean[i];
                        let s = p.std.get(i).copied().unwrap_or(0.0);
                        (s * s + d * d) * p.count as f64
                    })
                    .sum::<f64>()
                    / t;
                var.sqrt()
            })
            .collect();
        let fold = |get: &dyn Fn(&FeatureStats) -> &Vec<f64>, pick: fn(f64, f64) -> f64| -> Vec<f64> {
            (0..dim)
                .map(|i| parts.iter().filter_map(|p| get(p).get(i).copied()).reduce(pick).unwrap_or(0.0))
                .collect()
        };
        let quantiles = first
            .quantiles
            .keys()
            .filter(|k| parts.iter().all(|p| p.quantiles.contains_key(*k)))
            .map(|k| (k.clone(), weighted(&|p| &p.quantiles[k])))
            .collect();
        FeatureStats {
            min: fold(&|p| &p.min, f64::min),
            max: fold(&|p| &p.max, f64::max),
            mean,
            std,
            count: total,
            quantiles,
        }
    }
}

/// The scalar features every LeRobot frame has, in the order of [`Collect`]'s collectors.
const SCALARS: [&str; 5] = [TIMESTAMP_KEY, FRAME_INDEX_KEY, EPISODE_INDEX_KEY, INDEX_KEY, TASK_INDEX_KEY];

/// Collectors for every feature of a dataset (or of one episode).
#[derive(Debug, Clone)]
pub struct Collect {
    state: VectorStats,
    action: VectorStats,
    image: Option<ImageStats>,
    scalars: [VectorStats; 5],
}

impl Collect {
    /// Collectors for `state_dim` and `action_dim` vectors and, with `image_channels`, images.
    pub fn new(state_dim: usize, action_dim: usize, image_channels: Option<usize>) -> Self {
        Collect {
            state: VectorStats::new(state_dim),
            action: VectorStats::new(action_dim),
            image: image_channels.map(ImageStats::new),
            scalars: std::array::from_fn(|_| VectorStats::new(1)),
        }
    }

    /// Adds the frames of episode `index`, whose first frame has dataset index `from`.
    pub fn add_episode(&mut self, ep: &Episode, timestamps: &[f32], index: usize, from: usize) {
        let frames = timestamps.len();
        self.state.extend(&ep.states);
        self.action.extend(&ep.actions);
        if let (Some(stats), Some(images)) = (&mut self.image, &ep.images) {
            for im in images {
                stats.add(&im.data);
            }
        }
        self.scalars[0].extend_scalar(timestamps.iter().map(|t| f64::from(*t)));
        self.scalars[1].extend_scalar((0..frames).map(|f| f as f64));
        self.scalars[2].extend_scalar(std::iter::repeat_n(index as f64, frames));
        self.scalars[3].extend_scalar((from..from + frames).map(|f| f as f64));
        self.scalars[4].extend_scalar(std::iter::repeat_n(ep.task_index as f64, frames));
    }

    /// Adds everything `other` collected.
    pub fn merge(&mut self, other: &Collect) {
        self.state.merge(&other.state);
        self.action.merge(&other.action);
        if let (Some(a), Some(b)) = (&mut self.image, &other.image) {
            a.merge(b);
        }
        for (a, b) in self.scalars.iter_mut().zip(&other.scalars) {
            a.merge(b);
        }
    }

    /// Statistics in LeRobot's feature order (features without frames are left out).
    pub fn finish(&self) -> Vec<(&'static str, FeatureStats)> {
        let mut out = Vec::new();
        out.extend(self.state.finish().map(|s| (STATE_KEY, s)));
        out.extend(self.action.finish().map(|s| (ACTION_KEY, s)));
        out.extend(self.image.as_ref().and_then(ImageStats::finish).map(|s| (IMAGE_KEY, s)));
        for (key, c) in SCALARS.iter().zip(&self.scalars) {
            out.extend(c.finish().map(|s| (*key, s)));
        }
        out
    }

    /// [`Collect::finish`] as [`Stats`].
    pub fn stats(&self) -> Stats {
        Stats { features: self.finish().into_iter().map(|(k, s)| (k.to_owned(), s)).collect() }
    }
}

fn flatten(v: &Value, out: &mut Vec<f64>) -> Option<()> {
    match v {
        Value::Number(n) => out.push(n.as_f64()?),
        Value::Array(items) => {
            for item in items {
                flatten(item, out)?;
            }
        }
        _ => return None,
    }
    Some(())
}

impl Stats {
    /// `stats.json`: feature name to [`FeatureStats::to_json`]; `image_keys` are nested `[c, 1, 1]`.
    pub fn to_json(&self, image_keys: &[&str]) -> Value {
        Value::Object(
            self.features
                .iter()
                .map(|(k, s)| (k.clone(), s.to_json(image_keys.contains(&k.as_str()))))
                .collect(),
        )
    }

    /// Parses `stats.json` (`path` names the file in errors).
    pub fn from_json(value: &Value, path: &Path) -> Result<Self> {
        let map = value.as_object().ok_or_else(|| format_error(path, "is not a JSON object"))?;
        let mut features = BTreeMap::new();
        for (k, v) in map {
            features.insert(k.clone(), FeatureStats::from_json(v, path, k)?);
        }
        Ok(Stats { features })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_stats_match_the_pixel_values() {
        let mut s = ImageStats::new(3);
        // two 1x2 images: channel 0 holds 0, 255, 0, 255; channel 1 is 51 throughout; channel 2 is 0..=3
        s.add(&[0, 51, 0, 255, 51, 1]);
        s.add(&[0, 51, 2, 255, 51, 3]);
        let f = s.finish().unwrap();
        assert_eq!(f.count, 2);
        assert_eq!(f.min, [0.0, 0.2, 0.0]);
        assert_eq!(f.max, [1.0, 0.2, 3.0 / 255.0]);
        assert!((f.mean[0] - 0.5).abs() < 1e-12 && (f.std[0] - 0.5).abs() < 1e-12);
        assert!(f.std[1].abs() < 1e-12);
        // numpy.quantile([0,1,2,3], 0.5) = 1.5
        assert!((f.quantiles["q50"][2] - 1.5 / 255.0).abs() < 1e-12);
    }

    #[test]
    fn aggregation_equals_pooled_statistics() {
        let (mut a, mut b, mut all) = (VectorStats::new(1), VectorStats::new(1), VectorStats::new(1));
        a.extend(&[1.0f32, 2.0, 3.0]);
        b.extend(&[10.0f32, 20.0]);
        all.merge(&a);
        all.merge(&b);
        let (a, b, all) = (a.finish().unwrap(), b.finish().unwrap(), all.finish().unwrap());
        let agg = FeatureStats::aggregate(&[&a, &b]);
        assert_eq!(agg.count, 5);
        assert_eq!((agg.min.clone(), agg.max.clone()), (vec![1.0], vec![20.0]));
        assert!((agg.mean[0] - all.mean[0]).abs() < 1e-12);
        assert!((agg.std[0] - all.std[0]).abs() < 1e-9);
    }

    #[test]
    fn json_round_trips_and_nests_images() {
        let mut s = ImageStats::new(3);
        s.add(&[10, 20, 30]);
        let f = s.finish().unwrap();
        let j = f.to_json(true);
        assert_eq!(j["min"][1], json!([[20.0 / 255.0]]));
        assert_eq!(j["count"], json!([1]));
        let back = FeatureStats::from_json(&j, Path::new("stats.json"), "observation.image").unwrap();
        assert_eq!(back, f);
        let err = FeatureStats::from_json(&json!({"min": "x"}), Path::new("meta/stats.json"), "action")
            .unwrap_err();
        assert!(err.to_string().contains("meta/stats.json"), "{err}");
    }
}
