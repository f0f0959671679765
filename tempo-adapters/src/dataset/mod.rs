//! LeRobot datasets: record expert demonstrations as a LeRobot **v3.0** dataset, and read v3.0 and
//! v2.1 datasets back.
//!
//! The layout is the one LeRobot 0.4.4 (`lerobot/datasets/lerobot_dataset.py`, `utils.py`,
//! `compute_stats.py` and `v30/convert_dataset_v21_to_v30.py`) writes and reads:
//!
//! ```text
//! <dir>/meta/info.json                               codebase_version "v3.0", fps, features, totals
//! <dir>/meta/stats.json                              per feature: min max mean std count q01 q10 q50 q90 q99
//! <dir>/meta/tasks.parquet                           task_index (int64), the task string as pandas index
//! <dir>/meta/episodes/chunk-000/file-000.parquet     one row per episode: episode_index, tasks, length,
//!                                                    data/chunk_index, data/file_index, dataset_from_index,
//!                                                    dataset_to_index, stats/<feature>/<stat>,
//!                                                    meta/episodes/chunk_index, meta/episodes/file_index
//! <dir>/data/chunk-000/file-000.parquet              one row per frame, one row group per episode:
//!                                                    observation.state, action (fixed-size float32 lists),
//!                                                    observation.image (struct<bytes: PNG, path>, optional),
//!                                                    timestamp (float32), frame_index, episode_index, index,
//!                                                    task_index (int64)
//! ```
//!
//! Parquet files are snappy-compressed like LeRobot's. A data file is closed once it passes
//! `data_files_size_in_mb` (100 MB by default) and the next episode starts
//! `data/chunk-000/file-001.parquet`, and so on. The v2.1 reader understands `meta/info.json`,
//! `meta/tasks.jsonl`, `meta/episodes.jsonl`, `meta/episodes_stats.jsonl` and one
//! `data/chunk-XXX/episode_YYYYYY.parquet` per episode. Video features are not decoded: a dataset
//! whose camera is stored as video reads back without images. Both versions need the
//! `observation.state` and `action` features; an image feature is optional (`observation.image`,
//! else the first feature of dtype `image`).
//!
//! Statistics are exact, computed over every frame and pixel (numpy's linear interpolation for
//! the quantiles). LeRobot instead samples images and averages per-episode histogram quantiles, so
//! its min, max, mean and std of states and actions equal these up to rounding and its quantiles
//! and image statistics are estimates of these. For this the writer keeps every state and action
//! value until [`DatasetWriter::finish`] (8 bytes per value, plus 40 bytes per frame); frames and
//! their PNG images go to disk episode by episode, and images add only a 256-bin histogram per
//! channel. [`read`] loads the whole dataset into memory.
//!
//! ```no_run
//! use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};
//!
//! let meta = DatasetMeta {
//!     fps: 20,
//!     robot_type: "tempobench-arm".into(),
//!     state_names: vec!["x".into(), "y".into()],
//!     action_names: vec!["dx".into()],
//!     tasks: vec!["push the cube".into()],
//! };
//! let mut writer = DatasetWriter::create("demos/push", meta, false)?;
//! writer.add_episode(&Episode::new(0, vec![0.0, 0.0, 0.1, 0.0], vec![0.1, 0.1]))?;
//! let summary = writer.finish()?;
//! let back = dataset::read(&summary.path)?;
//! assert_eq!(back.episodes[0].actions, [0.1, 0.1]);
//! # Ok::<(), tempo_core::Error>(())
//! ```

mod check;
mod columns;
mod io;
mod layout;
mod png_codec;
mod reader;
mod stats;
mod writer;

use std::path::PathBuf;

use tempo_core::{Error, Image, Result};

pub use layout::{CODEBASE_VERSION, LEGACY_VERSION};
pub use reader::read;
pub use stats::{FeatureStats, QUANTILES, Stats};
pub use writer::DatasetWriter;

/// One demonstration: a frame per environment step, each with a state, an action and optionally an
/// RGB image, all under one task.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Index into [`DatasetMeta::tasks`].
    pub task_index: usize,
    /// `frames * state_dim` values, one row per frame.
    pub states: Vec<f32>,
    /// `frames * action_dim` values, one row per frame.
    pub actions: Vec<f32>,
    /// One RGB image per frame, all of one size, or `None` (every episode of a dataset has images
    /// or none has).
    pub images: Option<Vec<Image>>,
    /// Seconds since the episode's first frame, one per frame. The writer uses `frame_index / fps`
    /// when `None`; the reader always fills it.
    pub timestamps: Option<Vec<f32>>,
}

impl Episode {
    /// An episode without images, timed at `fps`.
    pub fn new(task_index: usize, states: Vec<f32>, actions: Vec<f32>) -> Self {
        Episode { task_index, states, actions, images: None, timestamps: None }
    }

    /// The same episode with one image per frame.
    pub fn with_images(mut self, images: Vec<Image>) -> Self {
        self.images = Some(images);
        self
    }
}

/// What a dataset records besides its episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetMeta {
    /// Frames per second (the control rate of the recorded environment).
    pub fps: u32,
    /// Robot name written to `info.json` (`null` when empty).
    pub robot_type: String,
    /// One name per state dimension; their number is the state dimension.
    pub state_names: Vec<String>,
    /// One name per action dimension; their number is the action dimension.
    pub action_names: Vec<String>,
    /// Natural-language tasks; the position of a task is its `task_index`.
    pub tasks: Vec<String>,
}

impl DatasetMeta {
    /// Dimension of `observation.state`.
    pub fn state_dim(&self) -> usize {
        self.state_names.len()
    }

    /// Dimension of `action`.
    pub fn action_dim(&self) -> usize {
        self.action_names.len()
    }

    /// Checks what LeRobot needs: a positive fps, at least one state and action dimension, and at
    /// least one task, all distinct.
    pub fn validate(&self) -> Result<()> {
        if self.fps == 0 {
            return Err(Error::config("dataset.fps", "must be at least 1"));
        }
        if self.state_names.is_empty() {
            return Err(Error::config(
                "dataset.state_names",
                "needs one name per state dimension (none given)",
            ));
        }
        if self.action_names.is_empty() {
            return Err(Error::config(
                "dataset.action_names",
                "needs one name per action dimension (none given)",
            ));
        }
        if self.tasks.is_empty() {
            return Err(Error::config("dataset.tasks", "needs at least one task"));
        }
        for (i, t) in self.tasks.iter().enumerate() {
            if let Some(j) = self.tasks[..i].iter().position(|u| u == t) {
                return Err(Error::config(
                    "dataset.tasks",
                    format!("lists `{t}` twice (indices {j} and {i}); LeRobot looks tasks up by their text"),
                ));
            }
        }
        Ok(())
    }
}

/// What [`DatasetWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// The dataset folder.
    pub path: PathBuf,
    /// Episodes written.
    pub episodes: usize,
    /// Frames written over all episodes.
    pub frames: usize,
    /// Tasks in `meta/tasks.parquet`.
    pub tasks: usize,
    /// Parquet files under `data/`.
    pub data_files: usize,
    /// Whether the frames carry images.
    pub images: bool,
}

/// A dataset read back by [`read`].
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// fps, robot type, dimension names and tasks. Names missing from `info.json` become
    /// `<feature>_<i>`.
    pub meta: DatasetMeta,
    /// `codebase_version` of `info.json` (`v3.0` or `v2.1`).
    pub version: String,
    /// Episodes in `episode_index` order, with timestamps and, where the dataset has an image
    /// feature, images.
    pub episodes: Vec<Episode>,
    /// `meta/stats.json` (v3.0); for v2.1 the per-episode statistics of `episodes_stats.jsonl`
    /// aggregated as LeRobot does. Computed from the frames when the file is missing.
    pub stats: Stats,
}

impl Dataset {
    /// Frames over all episodes.
    pub fn frames(&self) -> usize {
        self.episodes.iter().map(|e| e.states.len() / self.meta.state_dim().max(1)).sum()
    }
}
