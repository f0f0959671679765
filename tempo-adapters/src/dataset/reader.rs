//! [`read`]: a LeRobot v3.0 or v2.1 dataset folder into memory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;
use tempo_core::{Error, Image, Result};

use super::columns::Columns;
use super::io::{format_error, read_json, read_jsonl, read_parquet};
use super::layout::{
    ACTION_KEY, CODEBASE_VERSION, DATA_PATH, EPISODE_INDEX_KEY, EPISODES_DIR, FRAME_INDEX_KEY, FeatureSpec,
    IMAGE_KEY, INFO_PATH, Info, LEGACY_DATA_PATH, LEGACY_EPISODES_PATH, LEGACY_EPISODES_STATS_PATH,
    LEGACY_TASKS_PATH, STATE_KEY, STATS_PATH, TASK_INDEX_KEY, TASKS_PATH, TIMESTAMP_KEY, check_version,
    format_template, join,
};
use super::stats::{Collect, FeatureStats, Stats};
use super::{Dataset, DatasetMeta, Episode};

/// One episode as the metadata lists it.
#[derive(Debug, Clone)]
struct EpisodeEntry {
    index: i64,
    length: usize,
    /// The data file holding its frames, relative to the root.
    data: String,
}

/// The frames of one episode as read from a data file.
#[derive(Debug, Default)]
struct Frames {
    frame_index: Vec<i64>,
    states: Vec<f32>,
    actions: Vec<f32>,
    timestamps: Vec<f32>,
    task_index: Vec<i64>,
    images: Vec<Image>,
    file: PathBuf,
}

/// Reads the LeRobot dataset at `dir` (codebase version v3.0 or v2.1): metadata, every episode
/// with its frames, and the statistics. Every error names the file it concerns.
pub fn read(dir: &Path) -> Result<Dataset> {
    let info = Info::read(dir)?;
    check_version(dir, &info.codebase_version)?;
    let v3 = info.codebase_version == CODEBASE_VERSION;
    let (state_dim, state_names) = vector_feature(dir, info.feature(dir, STATE_KEY)?, STATE_KEY)?;
    let (action_dim, action_names) = vector_feature(dir, info.feature(dir, ACTION_KEY)?, ACTION_KEY)?;
    let image_key = image_feature(&info);

    let tasks = if v3 { tasks_v3(dir)? } else { tasks_v21(dir)? };
    let entries = if v3 { episodes_v3(dir, &info)? } else { episodes_v21(dir, &info)? };

    // read each data file once, in the order the episodes first name them
    let mut files: Vec<&str> = Vec::new();
    for e in &entries {
        if !files.contains(&e.data.as_str()) {
            files.push(&e.data);
        }
    }
    let mut frames: BTreeMap<i64, Frames> = BTreeMap::new();
    for rel in files {
        read_frames(dir, &join(dir, rel), state_dim, action_dim, image_key, &mut frames)?;
    }

    let mut episodes = Vec::with_capacity(entries.len());
    for e in &entries {
        let f = frames.remove(&e.index).ok_or_else(|| {
            format_error(&join(dir, &e.data), format!("holds no frames of episode {}", e.index))
        })?;
        episodes.push(episode(e, f, state_dim, action_dim, tasks.len(), image_key.is_some())?);
    }

    let meta = DatasetMeta {
        fps: info.fps,
        robot_type: info.robot_type.clone().unwrap_or_default(),
        state_names,
        action_names,
        tasks,
    };
    let stats = stats(dir, v3, &episodes, &meta)?;
    Ok(Dataset { meta, version: info.codebase_version, episodes, stats })
}

/// The dimension and names of a vector feature (names missing from the file become `key_i`).
fn vector_feature(dir: &Path, spec: &FeatureSpec, key: &str) -> Result<(usize, Vec<String>)> {
    let dim = match spec.shape.as_slice() {
        [n] if *n > 0 => *n as usize,
        other => {
            return Err(format_error(
                &dir.join(INFO_PATH),
                format!("feature `{key}` has shape {other:?}; a vector feature has shape [n], n >= 1"),
            ));
        }
    };
    let names = spec
        .name_list()
        .filter(|n| n.len() == dim)
        .unwrap_or_else(|| (0..dim).map(|i| format!("{key}_{i}")).collect());
    Ok((dim, names))
}

/// `observation.image` if it is an image feature, else the first image feature of the file.
fn image_feature(info: &Info) -> Option<&str> {
    if info.features.get(IMAGE_KEY).is_some_and(|f| f.dtype == "image") {
        return Some(IMAGE_KEY);
    }
    info.features.0.iter().find(|(_, f)| f.dtype == "image").map(|(k, _)| k.as_str())
}

/// Checks that `(task_index, task)` pairs number the tasks 0..n, and orders them.
fn order_tasks(path: &Path, pairs: Vec<(i64, String)>) -> Result<Vec<String>> {
    let n = pairs.len();
    let mut slots: Vec<Option<String>> = vec![None; n];
    for (i, task) in pairs {
        let slot = usize::try_from(i).ok().and_then(|i| slots.get_mut(i)).ok_or_else(|| {
            format_error(path, format!("task_index {i} is outside 0..{n}; {n} tasks are numbered 0..{n}"))
        })?;
        if slot.replace(task).is_some() {
            return Err(format_error(path, format!("task_index {i} appears twice")));
        }
    }
    slots
        .into_iter()
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| format_error(path, "task indices are not 0..N"))
}

/// `meta/tasks.parquet`: `task_index` and the task string, stored by pandas as the index column
/// (`__index_level_0__`, or `task` when the index was named).
fn tasks_v3(dir: &Path) -> Result<Vec<String>> {
    let path = dir.join(TASKS_PATH);
    let mut pairs = Vec::new();
    for batch in read_parquet(&path)? {
        let c = Columns { batch: &batch, path: &path, first_row: pairs.len() };
        let indices = c.ints(TASK_INDEX_KEY)?;
        let name = ["task", "__index_level_0__"].into_iter().find(|n| c.has(n)).ok_or_else(|| {
            format_error(&path, "has no task column (`task` or pandas' index column `__index_level_0__`)")
        })?;
        pairs.extend(indices.into_iter().zip(c.strings(name)?));
    }
    order_tasks(&path, pairs)
}

/// `meta/tasks.jsonl`: `{"task_index": 0, "task": "..."}` per line.
fn tasks_v21(dir: &Path) -> Result<Vec<String>> {
    #[derive(Deserialize)]
    struct Line {
        task_index: i64,
        task: String,
    }
    let path = dir.join(LEGACY_TASKS_PATH);
    let lines: Vec<Line> = read_jsonl(&path)?;
    order_tasks(&path, lines.into_iter().map(|l| (l.task_index, l.task)).collect())
}

/// The parquet files of `dir`/`sub`/*/*.parquet, sorted as LeRobot's `load_nested_dataset` globs them.
fn nested_parquet(dir: &Path, sub: &str) -> Result<Vec<PathBuf>> {
    let root = join(dir, sub);
    let list = |d: &Path| -> Result<Vec<PathBuf>> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| Error::io("cannot read", d, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        v.sort();
        Ok(v)
    };
    let mut out = Vec::new();
    for chunk in list(&root)?.into_iter().filter(|p| p.is_dir()) {
        out.extend(list(&chunk)?.into_iter().filter(|p| p.extension().is_some_and(|e| e == "parquet")));
    }
    if out.is_empty() {
        return Err(Error::io(
            "cannot read",
            &root,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no chunk-*/file-*.parquet files"),
        ));
    }
    Ok(out)
}

/// The v3 episode table(s) under `meta/episodes/`.
fn episodes_v3(dir: &Path, info: &Info) -> Result<Vec<EpisodeEntry>> {
    let template = info.data_path.as_deref().unwrap_or(DATA_PATH);
    let mut out = Vec::new();
    for path in nested_parquet(dir, EPISODES_DIR)? {
        let mut row = 0;
        for batch in read_parquet(&path)? {
            let c = Columns { batch: &batch, path: &path, first_row: row };
            let index = c.ints(EPISODE_INDEX_KEY)?;
            let length = c.ints("length")?;
            let chunk = c.ints("data/chunk_index")?;
            let file = c.ints("data/file_index")?;
            for i in 0..batch.num_rows() {
                let (Ok(ch), Ok(fi), Ok(len)) =
                    (u64::try_from(chunk[i]), u64::try_from(file[i]), usize::try_from(length[i]))
                else {
                    return Err(format_error(
                        &path,
                        format!("row {} has a negative index or length", row + i),
                    ));
                };
                let data = format_template(template, &[("chunk_index", ch), ("file_index", fi)]);
                out.push(EpisodeEntry { index: index[i], length: len, data });
            }
            row += batch.num_rows();
        }
    }
    out.sort_by_key(|e| e.index);
    Ok(out)
}

/// `meta/episodes.jsonl` of v2.1: `{"episode_index": 0, "tasks": [...], "length": n}` per line.
fn episodes_v21(dir: &Path, info: &Info) -> Result<Vec<EpisodeEntry>> {
    #[derive(Deserialize)]
    struct Line {
        episode_index: i64,
        length: usize,
    }
    let path = dir.join(LEGACY_EPISODES_PATH);
    let template = info.data_path.as_deref().unwrap_or(LEGACY_DATA_PATH);
    let mut out = Vec::new();
    for l in read_jsonl::<Line>(&path)? {
        let index = u64::try_from(l.episode_index)
            .map_err(|_| format_error(&path, format!("episode_index {} is negative", l.episode_index)))?;
        let chunk = index / info.chunks_size.max(1);
        let data = format_template(template, &[("episode_chunk", chunk), ("episode_index", index)]);
        out.push(EpisodeEntry { index: l.episode_index, length: l.length, data });
    }
    out.sort_by_key(|e| e.index);
    Ok(out)
}

/// Appends the rows of the data file at `path` to their episodes in `out`.
fn read_frames(
    root: &Path,
    path: &Path,
    state_dim: usize,
    action_dim: usize,
    image_key: Option<&str>,
    out: &mut BTreeMap<i64, Frames>,
) -> Result<()> {
    let mut row = 0;
    for batch in read_parquet(path)? {
        let c = Columns { batch: &batch, path, first_row: row };
        let episode = c.ints(EPISODE_INDEX_KEY)?;
        let frame = c.ints(FRAME_INDEX_KEY)?;
        let task = c.ints(TASK_INDEX_KEY)?;
        let time = c.floats(TIMESTAMP_KEY)?;
        let states = c.vectors(STATE_KEY, state_dim)?;
        let actions = c.vectors(ACTION_KEY, action_dim)?;
        let images = image_key.map(|k| c.images(k, root)).transpose()?;
        let mut images = images.map(Vec::into_iter);
        for i in 0..batch.num_rows() {
            let f = out
                .entry(episode[i])
                .or_insert_with(|| Frames { file: path.to_path_buf(), ..Frames::default() });
            f.frame_index.push(frame[i]);
            f.task_index.push(task[i]);
            f.timestamps.push(time[i]);
            f.states.extend_from_slice(&states[i * state_dim..(i + 1) * state_dim]);
            f.actions.extend_from_slice(&actions[i * action_dim..(i + 1) * action_dim]);
            if let Some(im) = images.as_mut().and_then(Iterator::next) {
                f.images.push(im);
            }
        }
        row += batch.num_rows();
    }
    Ok(())
}

/// Orders the frames of one episode by `frame_index` and checks them against the metadata.
fn episode(
    entry: &EpisodeEntry,
    mut f: Frames,
    state_dim: usize,
    action_dim: usize,
    tasks: usize,
    images: bool,
) -> Result<Episode> {
    let n = f.frame_index.len();
    if n != entry.length {
        return Err(format_error(
            &f.file,
            format!(
                "holds {n} frames of episode {} but the episode metadata says {}",
                entry.index, entry.length
            ),
        ));
    }
    if !f.frame_index.windows(2).all(|w| w[0] < w[1]) {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| f.frame_index[i]);
        let pick =
            |v: &[f32], d: usize| order.iter().flat_map(|&i| v[i * d..(i + 1) * d].iter().copied()).collect();
        f.states = pick(&f.states, state_dim);
        f.actions = pick(&f.actions, action_dim);
        f.timestamps = pick(&f.timestamps, 1);
        f.task_index = order.iter().map(|&i| f.task_index[i]).collect();
        if !f.images.is_empty() {
            let mut taken: Vec<Option<Image>> = f.images.into_iter().map(Some).collect();
            f.images = order.iter().filter_map(|&i| taken[i].take()).collect();
        }
    }
    let task = f.task_index.first().copied().unwrap_or(0);
    let task_index = usize::try_from(task).ok().filter(|t| *t < tasks).ok_or_else(|| {
        format_error(
            &f.file,
            format!("episode {} has task_index {task}, but there are {tasks} task(s)", entry.index),
        )
    })?;
    Ok(Episode {
        task_index,
        states: f.states,
        actions: f.actions,
        images: images.then_some(f.images),
        timestamps: Some(f.timestamps),
    })
}

/// The dataset's statistics: `meta/stats.json` for v3.0 (and v2.0-style v2.1 folders that kept
/// it), else `episodes_stats.jsonl` aggregated; computed from the frames if neither exists.
fn stats(dir: &Path, v3: bool, episodes: &[Episode], meta: &DatasetMeta) -> Result<Stats> {
    let stats_path = dir.join(STATS_PATH);
    if stats_path.is_file() {
        return Stats::from_json(&read_json::<Value>(&stats_path)?, &stats_path);
    }
    let legacy = dir.join(LEGACY_EPISODES_STATS_PATH);
    if !v3 && legacy.is_file() {
        #[derive(Deserialize)]
        struct Line {
            stats: serde_json::Map<String, Value>,
        }
        let mut per_feature: BTreeMap<String, Vec<FeatureStats>> = BTreeMap::new();
        for line in read_jsonl::<Line>(&legacy)? {
            for (k, v) in &line.stats {
                per_feature.entry(k.clone()).or_default().push(FeatureStats::from_json(v, &legacy, k)?);
            }
        }
        let features = per_feature
            .into_iter()
            .map(|(k, parts)| (k, FeatureStats::aggregate(&parts.iter().collect::<Vec<_>>())))
            .collect();
        return Ok(Stats { features });
    }
    let channels =
        episodes.first().and_then(|e| e.images.as_ref()).and_then(|i| i.first()).map(|i| i.channels);
    let mut all = Collect::new(meta.state_dim(), meta.action_dim(), channels);
    let mut from = 0;
    for (i, ep) in episodes.iter().enumerate() {
        let ts = ep.timestamps.as_deref().unwrap_or_default();
        all.add_episode(ep, ts, i, from);
        from += ts.len();
    }
    Ok(all.stats())
}
