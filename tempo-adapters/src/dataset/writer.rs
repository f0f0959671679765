//! [`DatasetWriter`]: episodes in, a LeRobot v3.0 dataset folder out, atomically.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use arrow_array::{ArrayRef, Float32Array, RecordBatch};
use serde_json::{Value, json};
use tempo_core::{Error, Result};

use super::check::{ImageShape, check_episode};
use super::columns::{self, data_schema};
use super::io::{ParquetFile, file_error, to_json_bytes, write_file, write_parquet};
use super::layout::{
    ACTION_KEY, CHUNKS_SIZE, CODEBASE_VERSION, DATA_FILE_SIZE_MB, DATA_PATH, EPISODE_INDEX_KEY,
    EPISODES_PATH, FRAME_INDEX_KEY, FeatureSpec, Features, IMAGE_KEY, INDEX_KEY, INFO_PATH, Info, STATE_KEY,
    STATS_PATH, TASK_INDEX_KEY, TASKS_PATH, TIMESTAMP_KEY, VIDEO_FILE_SIZE_MB, format_template, join,
};
use super::stats::{Collect, FeatureStats};
use super::{DatasetMeta, DatasetSummary, Episode, png_codec};

/// Distinguishes temp folders of writers in one process.
static NEXT_TEMP: AtomicUsize = AtomicUsize::new(0);

/// What the episode table needs of one written episode.
#[derive(Debug, Clone)]
struct EpisodeRow {
    task: String,
    length: usize,
    chunk: u64,
    file: u64,
    from: usize,
    stats: Vec<(&'static str, FeatureStats)>,
}

/// Writes a LeRobot v3.0 dataset (the layout of LeRobot 0.4.4): `meta/info.json`,
/// `meta/stats.json`, `meta/tasks.parquet`, `meta/episodes/chunk-000/file-000.parquet` and
/// `data/chunk-XXX/file-YYY.parquet`, images embedded in the frame table as PNG.
///
/// Everything is built in a hidden sibling folder and renamed into place by [`finish`]
/// (an existing dataset is removed only after that), so a failure or a dropped writer never
/// leaves a half-written dataset and never destroys an existing one.
///
/// [`finish`]: DatasetWriter::finish
#[derive(Debug)]
pub struct DatasetWriter {
    target: PathBuf,
    temp: PathBuf,
    overwrite: bool,
    meta: DatasetMeta,
    data_file_size_mb: u64,
    image: Option<Option<ImageShape>>,
    file: Option<(ParquetFile, u64, u64)>,
    next_file: (u64, u64),
    data_files: usize,
    frames: usize,
    rows: Vec<EpisodeRow>,
    totals: Option<Collect>,
    /// A data file write failed: the writer refuses further work.
    broken: bool,
    done: bool,
}

/// Refuses `dir` if it exists, unless `overwrite` and it holds a LeRobot dataset (or nothing).
fn check_target(dir: &Path, overwrite: bool) -> Result<()> {
    let exists = std::fs::symlink_metadata(dir).is_ok();
    if !exists {
        return Ok(());
    }
    let refuse = |why: String| {
        Error::io("refusing to replace", dir, std::io::Error::new(std::io::ErrorKind::AlreadyExists, why))
    };
    if !overwrite {
        return Err(refuse("the dataset folder already exists; pass --overwrite to replace it".to_owned()));
    }
    let is_dataset = dir.join(INFO_PATH).is_file();
    let is_empty_dir = std::fs::read_dir(dir).map(|mut d| d.next().is_none()).unwrap_or(false);
    if is_dataset || is_empty_dir {
        Ok(())
    } else {
        Err(refuse(format!(
            "it is not a LeRobot dataset (no {INFO_PATH}), so even --overwrite leaves it alone; pick another folder"
        )))
    }
}

impl DatasetWriter {
    /// Starts a dataset at `dir`. An existing `dir` is refused unless `overwrite`, and even then
    /// only if it is a LeRobot dataset or empty; it is replaced by [`DatasetWriter::finish`].
    pub fn create(dir: impl AsRef<Path>, meta: DatasetMeta, overwrite: bool) -> Result<Self> {
        let target = dir.as_ref().to_path_buf();
        meta.validate()?;
        check_target(&target, overwrite)?;
        let name = target.file_name().ok_or_else(|| {
            Error::config("dataset.out", format!("`{}` has no folder name", target.display()))
        })?;
        let parent = target.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(|e| Error::io("cannot create folder", parent, e))?;
        let n = NEXT_TEMP.fetch_add(1, Ordering::Relaxed);
        let temp = parent.join(format!(".{}.tmp-{}-{n}", name.to_string_lossy(), std::process::id()));
        if temp.exists() {
            std::fs::remove_dir_all(&temp).map_err(|e| Error::io("cannot remove stale folder", &temp, e))?;
        }
        std::fs::create_dir_all(&temp).map_err(|e| Error::io("cannot create folder", &temp, e))?;
        Ok(DatasetWriter {
            target,
            temp,
            overwrite,
            meta,
            data_file_size_mb: DATA_FILE_SIZE_MB,
            image: None,
            file: None,
            next_file: (0, 0),
            data_files: 0,
            frames: 0,
            rows: Vec::new(),
            totals: None,
            broken: false,
            done: false,
        })
    }

    /// Sets the size (in MB, at least 1) at which a data file is closed and the next one begun
    /// (LeRobot's `data_files_size_in_mb`, 100 by default). Episodes never straddle two files.
    pub fn with_data_file_size_mb(mut self, mb: u64) -> Result<Self> {
        if mb == 0 {
            return Err(Error::config("dataset.data_files_size_in_mb", "must be at least 1"));
        }
        self.data_file_size_mb = mb;
        Ok(self)
    }

    /// The dataset's metadata.
    pub fn meta(&self) -> &DatasetMeta {
        &self.meta
    }

    /// Episodes added so far.
    pub fn episodes(&self) -> usize {
        self.rows.len()
    }

    fn check_usable(&self) -> Result<()> {
        if self.broken {
            return Err(Error::config(
                "dataset",
                format!(
                    "writer for {} had a failed write; drop it and record the dataset again",
                    self.target.display()
                ),
            ));
        }
        Ok(())
    }

    /// Appends one episode. It is checked first: an invalid episode is an error that leaves the
    /// writer as it was. After a failed file write the writer refuses further episodes.
    pub fn add_episode(&mut self, ep: &Episode) -> Result<()> {
        self.check_usable()?;
        let (frames, shape) = check_episode(&self.meta, self.image, self.rows.len(), ep)?;
        let index = self.rows.len();
        let (sd, ad) = (self.meta.state_dim(), self.meta.action_dim());
        let (chunk, file_index) = self.file.as_ref().map_or(self.next_file, |(_, c, f)| (*c, *f));
        let path = join(
            &self.temp,
            &format_template(DATA_PATH, &[("chunk_index", chunk), ("file_index", file_index)]),
        );

        let fps = f64::from(self.meta.fps);
        let timestamps: Vec<f32> = match &ep.timestamps {
            Some(ts) => ts.clone(),
            None => (0..frames).map(|i| (i as f64 / fps) as f32).collect(),
        };
        let from = self.frames;
        let frame_index: Vec<i64> = (0..frames as i64).collect();
        let global: Vec<i64> = (from as i64..(from + frames) as i64).collect();

        let mut collect = Collect::new(sd, ad, shape.map(|s| s.channels));
        let mut cols: Vec<ArrayRef> =
            vec![columns::f32_vectors(&ep.states, sd), columns::f32_vectors(&ep.actions, ad)];
        if let Some(images) = &ep.images {
            let mut pngs = Vec::with_capacity(frames);
            for im in images {
                pngs.push(png_codec::encode(im, &path)?);
            }
            let names = (0..frames).map(|f| format!("frame-{f:06}.png")).collect();
            cols.push(columns::image_column(&pngs, names));
        }
        cols.push(Arc::new(Float32Array::from(timestamps.clone())));
        cols.push(columns::i64_column(frame_index.clone()));
        cols.push(columns::i64_column(vec![index as i64; frames]));
        cols.push(columns::i64_column(global.clone()));
        cols.push(columns::i64_column(vec![ep.task_index as i64; frames]));
        let schema = data_schema(sd, ad, shape.is_some());
        let batch = RecordBatch::try_new(schema.clone(), cols).map_err(|e| file_error("arrow", &path, e))?;

        collect.add_episode(ep, &timestamps, index, from);

        // the data file opens lazily: its schema depends on whether the first episode has images
        let mut file = match self.file.take() {
            Some((file, _, _)) => file,
            None => {
                let file = ParquetFile::create(&path, schema)?;
                self.data_files += 1;
                file
            }
        };
        self.broken = true;
        file.write_row_group(&batch)?;
        if file.bytes_written() as u64 >= self.data_file_size_mb * 1024 * 1024 {
            file.close()?;
            self.next_file =
                if file_index + 1 >= CHUNKS_SIZE { (chunk + 1, 0) } else { (chunk, file_index + 1) };
        } else {
            self.file = Some((file, chunk, file_index));
        }

        self.broken = false;
        self.image = Some(shape);
        self.rows.push(EpisodeRow {
            task: self.meta.tasks[ep.task_index].clone(),
            length: frames,
            chunk,
            file: file_index,
            from,
            stats: collect.finish(),
        });
        match &mut self.totals {
            Some(t) => t.merge(&collect),
            None => self.totals = Some(collect),
        }
        self.frames += frames;
        Ok(())
    }

    /// Writes the metadata and renames the dataset into place; an existing dataset at the target
    /// is removed only after the new one is in place.
    pub fn finish(mut self) -> Result<DatasetSummary> {
        self.check_usable()?;
        if self.rows.is_empty() {
            return Err(Error::config("dataset", "has no episodes; add at least one before finishing"));
        }
        if let Some((file, _, _)) = self.file.take() {
            file.close()?;
        }
        let images = matches!(self.image, Some(Some(_)));
        let stats = self.totals.as_ref().map(Collect::stats).unwrap_or_default();
        self.write_tasks()?;
        self.write_episodes()?;
        let image_keys: &[&str] = if images { &[IMAGE_KEY] } else { &[] };
        let stats_path = self.temp.join(STATS_PATH);
        write_file(&stats_path, &to_json_bytes(&stats.to_json(image_keys), &stats_path)?)?;
        let info_path = self.temp.join(INFO_PATH);
        write_file(&info_path, &to_json_bytes(&self.info(), &info_path)?)?;
        self.install()?;
        self.done = true;
        Ok(DatasetSummary {
            path: self.target.clone(),
            episodes: self.rows.len(),
            frames: self.frames,
            tasks: self.meta.tasks.len(),
            data_files: self.data_files,
            images,
        })
    }

    fn info(&self) -> Info {
        let m = &self.meta;
        let names = |n: &[String]| json!(n);
        let mut features = vec![
            (
                STATE_KEY.to_owned(),
                FeatureSpec::new("float32", vec![m.state_dim() as u64], names(&m.state_names)),
            ),
            (
                ACTION_KEY.to_owned(),
                FeatureSpec::new("float32", vec![m.action_dim() as u64], names(&m.action_names)),
            ),
        ];
        if let Some(Some(s)) = self.image {
            features.push((
                IMAGE_KEY.to_owned(),
                FeatureSpec::new(
                    "image",
                    vec![s.height as u64, s.width as u64, s.channels as u64],
                    json!(["height", "width", "channels"]),
                ),
            ));
        }
        features.push((TIMESTAMP_KEY.to_owned(), FeatureSpec::new("float32", vec![1], Value::Null)));
        for key in [FRAME_INDEX_KEY, EPISODE_INDEX_KEY, INDEX_KEY, TASK_INDEX_KEY] {
            features.push((key.to_owned(), FeatureSpec::new("int64", vec![1], Value::Null)));
        }
        let mut splits = serde_json::Map::new();
        splits.insert("train".to_owned(), json!(format!("0:{}", self.rows.len())));
        Info {
            codebase_version: CODEBASE_VERSION.to_owned(),
            robot_type: (!m.robot_type.is_empty()).then(|| m.robot_type.clone()),
            total_episodes: self.rows.len() as u64,
            total_frames: self.frames as u64,
            total_tasks: m.tasks.len() as u64,
            chunks_size: CHUNKS_SIZE,
            data_files_size_in_mb: Some(self.data_file_size_mb),
            video_files_size_in_mb: Some(VIDEO_FILE_SIZE_MB),
            fps: m.fps,
            splits,
            data_path: Some(DATA_PATH.to_owned()),
            video_path: None,
            features: Features(features),
        }
    }

    /// `meta/tasks.parquet` as pandas writes LeRobot's `DataFrame({"task_index": ...}, index=tasks)`:
    /// the task strings are the index column `__index_level_0__`, which the `pandas` metadata
    /// restores as the index.
    fn write_tasks(&self) -> Result<()> {
        let path = self.temp.join(TASKS_PATH);
        let indices = columns::i64_column((0..self.meta.tasks.len() as i64).collect());
        let strings: ArrayRef = Arc::new(arrow_array::StringArray::from(self.meta.tasks.clone()));
        let pandas = json!({
            "index_columns": ["__index_level_0__"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object",
                                "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                 "metadata": null},
                {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
                 "metadata": null}
            ],
            "creator": {"library": "tempowam", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.2.3"
        });
        let batch = columns::batch(
            vec![("task_index".into(), indices), ("__index_level_0__".into(), strings)],
            vec![("pandas".to_owned(), pandas.to_string())],
            &path,
        )?;
        write_parquet(&path, &batch)
    }

    /// `meta/episodes/chunk-000/file-000.parquet`: one row per episode, with LeRobot's columns and
    /// the per-episode statistics as `stats/<feature>/<stat>`.
    fn write_episodes(&self) -> Result<()> {
        let rel = format_template(EPISODES_PATH, &[("chunk_index", 0), ("file_index", 0)]);
        let path = join(&self.temp, &rel);
        let rows = &self.rows;
        let ints = |f: &dyn Fn(&EpisodeRow) -> i64| columns::i64_column(rows.iter().map(f).collect());
        let mut cols: Vec<(String, ArrayRef)> = vec![
            ("episode_index".into(), columns::i64_column((0..rows.len() as i64).collect())),
            (
                "tasks".into(),
                columns::string_lists(&rows.iter().map(|r| vec![r.task.clone()]).collect::<Vec<_>>()),
            ),
            ("length".into(), ints(&|r| r.length as i64)),
            ("data/chunk_index".into(), ints(&|r| r.chunk as i64)),
            ("data/file_index".into(), ints(&|r| r.file as i64)),
            ("dataset_from_index".into(), ints(&|r| r.from as i64)),
            ("dataset_to_index".into(), ints(&|r| (r.from + r.length) as i64)),
        ];
        for (f, (key, first)) in rows[0].stats.iter().enumerate() {
            let image = *key == IMAGE_KEY;
            for (s, (stat, values)) in first.vectors().enumerate() {
                let dim = values.len();
                let all: Vec<f64> = rows
                    .iter()
                    .flat_map(|r| r.stats[f].1.vectors().nth(s).map(|(_, v)| v.to_vec()).unwrap_or_default())
                    .collect();
                let col = if image { columns::f64_lists_chw(all, dim) } else { columns::f64_lists(all, dim) };
                cols.push((format!("stats/{key}/{stat}"), col));
                if stat == "std" {
                    // LeRobot's column order: min, max, mean, std, count, quantiles
                    let counts = rows.iter().map(|r| r.stats[f].1.count as i64).collect();
                    cols.push((format!("stats/{key}/count"), columns::i64_singletons(counts)));
                }
            }
        }
        cols.push(("meta/episodes/chunk_index".into(), ints(&|_| 0)));
        cols.push(("meta/episodes/file_index".into(), ints(&|_| 0)));
        let batch = columns::batch(cols, Vec::new(), &path)?;
        write_parquet(&path, &batch)
    }

    /// Renames the temp folder to the target, replacing an old dataset only once the new one is in.
    fn install(&self) -> Result<()> {
        check_target(&self.target, self.overwrite)?;
        let old = std::fs::symlink_metadata(&self.target).is_ok().then(|| {
            let mut name = self.temp.file_name().unwrap_or_default().to_os_string();
            name.push(".old");
            self.temp.with_file_name(name)
        });
        if let Some(old) = &old {
            std::fs::rename(&self.target, old)
                .map_err(|e| Error::io("cannot move aside", &self.target, e))?;
        }
        if let Err(e) = std::fs::rename(&self.temp, &self.target) {
            if let Some(old) = &old {
                let _ = std::fs::rename(old, &self.target);
            }
            return Err(Error::io("cannot move the new dataset to", &self.target, e));
        }
        if let Some(old) = &old {
            // the new dataset is in place; a leftover old copy is only clutter
            let _ = std::fs::remove_dir_all(old);
        }
        Ok(())
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        if !self.done {
            self.file = None;
            let _ = std::fs::remove_dir_all(&self.temp);
        }
    }
}
