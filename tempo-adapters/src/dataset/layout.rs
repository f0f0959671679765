//! Where the files of a LeRobot dataset live and what `meta/info.json` says.
//!
//! Paths and defaults follow `lerobot/datasets/utils.py` of LeRobot 0.4.4 (codebase version v3.0)
//! and its legacy constants for v2.1.

use std::path::{Path, PathBuf};

use serde::ser::{Serialize, SerializeMap, Serializer};
use serde::{Deserialize, Serialize as DeriveSerialize};
use serde_json::Value;
use tempo_core::{Error, Result};

use super::io::{format_error, read_json};

/// The codebase version this writer produces.
pub const CODEBASE_VERSION: &str = "v3.0";
/// The legacy codebase version the reader also understands.
pub const LEGACY_VERSION: &str = "v2.1";

/// `info.json`, relative to the dataset root.
pub const INFO_PATH: &str = "meta/info.json";
/// Aggregated statistics, relative to the dataset root.
pub const STATS_PATH: &str = "meta/stats.json";
/// v3 task table.
pub const TASKS_PATH: &str = "meta/tasks.parquet";
/// v3 episode table folder (`chunk-XXX/file-YYY.parquet` below it).
pub const EPISODES_DIR: &str = "meta/episodes";
/// v3 episode table file pattern.
pub const EPISODES_PATH: &str = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// v3 frame table file pattern (`data_path` of `info.json`).
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// v2.1 frame table file pattern.
pub const LEGACY_DATA_PATH: &str = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet";
/// v2.1 episode list.
pub const LEGACY_EPISODES_PATH: &str = "meta/episodes.jsonl";
/// v2.1 per-episode statistics.
pub const LEGACY_EPISODES_STATS_PATH: &str = "meta/episodes_stats.jsonl";
/// v2.1 task list.
pub const LEGACY_TASKS_PATH: &str = "meta/tasks.jsonl";

/// LeRobot's `DEFAULT_CHUNK_SIZE`: files per chunk folder.
pub const CHUNKS_SIZE: u64 = 1000;
/// LeRobot's `DEFAULT_DATA_FILE_SIZE_IN_MB`.
pub const DATA_FILE_SIZE_MB: u64 = 100;
/// LeRobot's `DEFAULT_VIDEO_FILE_SIZE_IN_MB`.
pub const VIDEO_FILE_SIZE_MB: u64 = 200;

/// Feature keys.
pub const STATE_KEY: &str = "observation.state";
/// Feature key of the action.
pub const ACTION_KEY: &str = "action";
/// Feature key of the camera image this module writes.
pub const IMAGE_KEY: &str = "observation.image";
/// Frame time in seconds within its episode.
pub const TIMESTAMP_KEY: &str = "timestamp";
/// Frame index within its episode.
pub const FRAME_INDEX_KEY: &str = "frame_index";
/// Episode index of the frame.
pub const EPISODE_INDEX_KEY: &str = "episode_index";
/// Frame index within the dataset.
pub const INDEX_KEY: &str = "index";
/// Task index of the frame.
pub const TASK_INDEX_KEY: &str = "task_index";

/// Replaces `{name}` and `{name:0Nd}` fields of a LeRobot path template, as Python's `str.format`
/// does for the integer fields LeRobot uses.
pub fn format_template(template: &str, fields: &[(&str, u64)]) -> String {
    let mut out = String::with_capacity(template.len() + 8);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let Some(close) = rest[open..].find('}').map(|c| open + c) else {
            out.push_str(&rest[open..]);
            return out;
        };
        let spec = &rest[open + 1..close];
        let (name, fmt) = spec.split_once(':').unwrap_or((spec, ""));
        match fields.iter().find(|(n, _)| *n == name) {
            Some((_, value)) => {
                let width = fmt.trim_start_matches('0').trim_end_matches('d').parse::<usize>().unwrap_or(0);
                out.push_str(&format!("{value:0width$}"));
            }
            None => out.push_str(&rest[open..=close]),
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    out
}

/// One entry of `info.json`'s `features`.
#[derive(Debug, Clone, PartialEq, DeriveSerialize, Deserialize)]
pub struct FeatureSpec {
    /// `float32`, `int64`, `image`, `video`, `string`, ...
    pub dtype: String,
    /// Shape of one frame's value (`[1]` for scalars, `[h, w, c]` for images).
    pub shape: Vec<u64>,
    /// Names of the dimensions: a list of strings, a dict of lists (older datasets) or null.
    #[serde(default)]
    pub names: Value,
    /// Frame rate, which LeRobot's v2.1 to v3.0 conversion adds to every non-video feature.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<u32>,
}

impl FeatureSpec {
    /// A feature without `fps`.
    pub fn new(dtype: &str, shape: Vec<u64>, names: Value) -> Self {
        FeatureSpec { dtype: dtype.to_owned(), shape, names, fps: None }
    }

    /// The dimension names, whichever way the file spells them; `None` when they are absent.
    pub fn name_list(&self) -> Option<Vec<String>> {
        fn strings(v: &Value) -> Option<Vec<String>> {
            v.as_array()?.iter().map(|s| s.as_str().map(str::to_owned)).collect()
        }
        match &self.names {
            Value::Array(_) => strings(&self.names),
            // v2.0 datasets: {"motors": ["a", "b"]}
            Value::Object(map) if map.len() == 1 => map.values().next().and_then(strings),
            _ => None,
        }
    }
}

/// `features` in file order (serde_json's map sorts keys; LeRobot keeps insertion order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features(pub Vec<(String, FeatureSpec)>);

impl Features {
    /// The feature called `key`.
    pub fn get(&self, key: &str) -> Option<&FeatureSpec> {
        self.0.iter().find(|(k, _)| k == key).map(|(_, f)| f)
    }
}

impl Serialize for Features {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Features {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let map = serde_json::Map::<String, Value>::deserialize(d)?;
        let mut out = Vec::with_capacity(map.len());
        for (k, v) in map {
            let spec = FeatureSpec::deserialize(v).map_err(serde::de::Error::custom)?;
            out.push((k, spec));
        }
        Ok(Features(out))
    }
}

/// `meta/info.json` (v3.0 fields; v2.1 files have `total_chunks`/`total_videos` instead of the
/// file sizes, which the reader ignores).
#[derive(Debug, Clone, PartialEq, DeriveSerialize, Deserialize)]
pub struct Info {
    /// `v3.0` or `v2.1`.
    pub codebase_version: String,
    /// Robot name, or null.
    #[serde(default)]
    pub robot_type: Option<String>,
    /// Number of episodes.
    #[serde(default)]
    pub total_episodes: u64,
    /// Number of frames over all episodes.
    #[serde(default)]
    pub total_frames: u64,
    /// Number of distinct tasks.
    #[serde(default)]
    pub total_tasks: u64,
    /// Files per chunk folder.
    #[serde(default = "default_chunks_size")]
    pub chunks_size: u64,
    /// Size at which a data file is closed and the next one started (v3 only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_files_size_in_mb: Option<u64>,
    /// Size at which a video file is closed and the next one started (v3 only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video_files_size_in_mb: Option<u64>,
    /// Frames per second (an integer; a float with no fraction, as some files spell it, is accepted).
    #[serde(deserialize_with = "integer_fps")]
    pub fps: u32,
    /// `{"train": "0:N"}`.
    #[serde(default)]
    pub splits: serde_json::Map<String, Value>,
    /// Frame table path template.
    #[serde(default)]
    pub data_path: Option<String>,
    /// Video path template, null without videos.
    #[serde(default)]
    pub video_path: Option<String>,
    /// Every column of the frame table (and every video stream).
    pub features: Features,
}

fn integer_fps<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<u32, D::Error> {
    let v = f64::deserialize(d)?;
    if v.is_finite() && v >= 1.0 && v.fract() == 0.0 && v <= f64::from(u32::MAX) {
        Ok(v as u32)
    } else {
        Err(serde::de::Error::custom(format!("`fps` is {v}; it must be a positive integer")))
    }
}

fn default_chunks_size() -> u64 {
    CHUNKS_SIZE
}

impl Info {
    /// Reads and parses `root/meta/info.json`.
    pub fn read(root: &Path) -> Result<Info> {
        let path = root.join(INFO_PATH);
        read_json(&path)
    }

    /// The feature called `key`, or an error naming the file.
    pub fn feature(&self, root: &Path, key: &str) -> Result<&FeatureSpec> {
        self.features.get(key).ok_or_else(|| {
            format_error(&root.join(INFO_PATH), format!("has no feature `{key}` in `features`"))
        })
    }
}

/// `root/rel`, with `rel` given in LeRobot's forward-slash form.
pub fn join(root: &Path, rel: &str) -> PathBuf {
    rel.split('/').fold(root.to_path_buf(), |p, part| p.join(part))
}

/// Checks that `version` is one this module reads.
pub fn check_version(root: &Path, version: &str) -> Result<()> {
    match version {
        CODEBASE_VERSION | LEGACY_VERSION => Ok(()),
        other => Err(Error::config(
            "dataset.codebase_version",
            format!(
                "is `{other}` in {}; this reader supports {CODEBASE_VERSION} and {LEGACY_VERSION} (convert \
                 older datasets with LeRobot first)",
                root.join(INFO_PATH).display()
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_format_like_python() {
        assert_eq!(
            format_template(DATA_PATH, &[("chunk_index", 0), ("file_index", 12)]),
            "data/chunk-000/file-012.parquet"
        );
        assert_eq!(
            format_template(LEGACY_DATA_PATH, &[("episode_chunk", 1), ("episode_index", 1234)]),
            "data/chunk-001/episode_001234.parquet"
        );
        assert_eq!(format_template("a/{x}/{missing}", &[("x", 7)]), "a/7/{missing}");
    }

    #[test]
    fn names_come_in_several_spellings() {
        let list = FeatureSpec::new("float32", vec![2], serde_json::json!(["a", "b"]));
        assert_eq!(list.name_list().unwrap(), ["a", "b"]);
        let dict = FeatureSpec::new("float32", vec![2], serde_json::json!({"motors": ["a", "b"]}));
        assert_eq!(dict.name_list().unwrap(), ["a", "b"]);
        assert!(FeatureSpec::new("float32", vec![2], Value::Null).name_list().is_none());
    }
}
