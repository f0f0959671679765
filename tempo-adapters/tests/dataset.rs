//! LeRobot datasets: v3.0 round trips, a v2.1 fixture, statistics by hand, atomic writes and every
//! kind of bad input. No network, no sleeps; every test works in its own temp folder.

use std::fs;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
    StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};
use tempo_core::{Error, Image};

/// A fresh folder under the system temp dir, removed on drop.
struct TempDir(tempfile::TempDir);

impl TempDir {
    fn new(name: &str) -> Self {
        TempDir(tempfile::Builder::new().prefix(&format!("tempo-dataset-{name}-")).tempdir().unwrap())
    }

    fn path(&self) -> &Path {
        self.0.path()
    }

    /// Names in the folder, sorted.
    fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(self.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }
}

fn meta() -> DatasetMeta {
    DatasetMeta {
        fps: 10,
        robot_type: "tempobench-arm".into(),
        state_names: vec!["x".into(), "y".into(), "z".into()],
        action_names: vec!["dx".into(), "dy".into()],
        tasks: vec!["push the cube".into(), "lift the cube".into()],
    }
}

/// Deterministic noise (an LCG), so PNGs do not compress away.
fn noise(seed: u64, n: usize) -> Vec<u8> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
        .collect()
}

fn image(seed: u64) -> Image {
    Image { width: 64, height: 64, channels: 3, data: noise(seed, 64 * 64 * 3) }
}

fn episode(frames: usize, task: usize, seed: usize, images: bool) -> Episode {
    let states = (0..frames * 3).map(|i| i as f32 * 0.5 + seed as f32).collect();
    let actions = (0..frames * 2).map(|i| (seed as f32) - i as f32 * 0.25).collect();
    let ep = Episode::new(task, states, actions);
    if images { ep.with_images((0..frames).map(|f| image((seed * 1000 + f) as u64)).collect()) } else { ep }
}

fn write(dir: &Path, episodes: &[Episode]) -> dataset::DatasetSummary {
    let mut w = DatasetWriter::create(dir, meta(), false).unwrap();
    for ep in episodes {
        w.add_episode(ep).unwrap();
    }
    w.finish().unwrap()
}

fn expected_timestamps(frames: usize, fps: u32) -> Vec<f32> {
    (0..frames).map(|i| (i as f64 / f64::from(fps)) as f32).collect()
}

fn assert_same_episodes(written: &[Episode], read: &[Episode], fps: u32) {
    assert_eq!(written.len(), read.len());
    for (w, r) in written.iter().zip(read) {
        assert_eq!(r.task_index, w.task_index);
        assert_eq!(r.states, w.states);
        assert_eq!(r.actions, w.actions);
        assert_eq!(r.images, w.images);
        assert_eq!(r.timestamps.as_deref(), Some(expected_timestamps(w.states.len() / 3, fps).as_slice()));
    }
}

fn read_batches(path: &Path) -> Vec<RecordBatch> {
    let file = fs::File::open(path).unwrap();
    ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap().map(|b| b.unwrap()).collect()
}

#[test]
fn round_trip_without_images() {
    let tmp = TempDir::new("plain");
    let dir = tmp.path().join("push");
    let episodes = vec![episode(5, 0, 0, false), episode(7, 1, 1, false), episode(1, 0, 2, false)];
    let summary = write(&dir, &episodes);
    assert_eq!((summary.episodes, summary.frames, summary.tasks, summary.data_files), (3, 13, 2, 1));
    assert!(!summary.images);
    // only the dataset is left beside it: no temp folder
    assert_eq!(tmp.names(), ["push"]);
    for rel in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(dir.join(rel).is_file(), "{rel} missing");
    }

    let back = dataset::read(&dir).unwrap();
    assert_eq!(back.version, "v3.0");
    assert_eq!(back.meta, meta());
    assert_eq!(back.frames(), 13);
    assert_same_episodes(&episodes, &back.episodes, 10);
    let state = back.stats.get("observation.state").unwrap();
    assert_eq!(state.count, 13);
    assert_eq!(state.quantiles.keys().collect::<Vec<_>>(), ["q01", "q10", "q50", "q90", "q99"]);
    assert!(back.stats.get("observation.image").is_none());

    let info: serde_json::Value =
        serde_json::from_slice(&fs::read(dir.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_frames"], 13);
    assert_eq!(info["total_tasks"], 2);
    assert_eq!(info["splits"]["train"], "0:3");
    assert_eq!(info["data_path"], "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet");
    assert_eq!(info["features"]["observation.state"]["shape"], serde_json::json!([3]));
    assert_eq!(info["features"]["action"]["names"], serde_json::json!(["dx", "dy"]));
    assert_eq!(info["features"]["index"]["dtype"], "int64");
    assert!(info["features"].get("observation.image").is_none());
}

#[test]
fn round_trip_with_images() {
    let tmp = TempDir::new("images");
    let dir = tmp.path().join("lift");
    let episodes = vec![episode(4, 1, 0, true), episode(3, 0, 1, true)];
    let summary = write(&dir, &episodes);
    assert!(summary.images);
    let back = dataset::read(&dir).unwrap();
    assert_same_episodes(&episodes, &back.episodes, 10);
    let image = back.stats.get("observation.image").unwrap();
    assert_eq!((image.count, image.mean.len()), (7, 3));
    assert!(image.min.iter().chain(&image.max).all(|v| (0.0..=1.0).contains(v)));

    let info: serde_json::Value =
        serde_json::from_slice(&fs::read(dir.join("meta/info.json")).unwrap()).unwrap();
    let feature = &info["features"]["observation.image"];
    assert_eq!(feature["dtype"], "image");
    assert_eq!(feature["shape"], serde_json::json!([64, 64, 3]));
    assert_eq!(feature["names"], serde_json::json!(["height", "width", "channels"]));

    // the image column is datasets.Image(): struct<bytes: binary (PNG), path: string>
    let batches = read_batches(&dir.join("data/chunk-000/file-000.parquet"));
    let column = batches[0].column_by_name("observation.image").unwrap();
    let s = column.as_struct();
    assert_eq!(s.column_names(), ["bytes", "path"]);
    assert_eq!(&s.column(0).as_binary::<i32>().value(0)[1..4], b"PNG");
    // image statistics are stored with LeRobot's shape [3, 1, 1]
    let stats: serde_json::Value =
        serde_json::from_slice(&fs::read(dir.join("meta/stats.json")).unwrap()).unwrap();
    assert!(stats["observation.image"]["mean"][2][0][0].is_f64());
}

#[test]
fn statistics_match_a_hand_computation() {
    let tmp = TempDir::new("stats");
    let dir = tmp.path().join("tiny");
    let meta = DatasetMeta {
        fps: 10,
        robot_type: String::new(),
        state_names: vec!["a".into(), "b".into()],
        action_names: vec!["u".into()],
        tasks: vec!["only".into()],
    };
    let mut w = DatasetWriter::create(&dir, meta, false).unwrap();
    w.add_episode(&Episode::new(0, vec![1.0, 2.0, 3.0, 4.0], vec![0.5, -0.5])).unwrap();
    w.add_episode(&Episode::new(0, vec![5.0, 6.0], vec![1.5])).unwrap();
    w.finish().unwrap();

    let back = dataset::read(&dir).unwrap();
    let close = |a: &[f64], b: &[f64]| {
        assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9), "{a:?} vs {b:?}");
    };
    // state columns [1, 3, 5] and [2, 4, 6]
    let s = back.stats.get("observation.state").unwrap();
    assert_eq!(s.count, 3);
    close(&s.min, &[1.0, 2.0]);
    close(&s.max, &[5.0, 6.0]);
    close(&s.mean, &[3.0, 4.0]);
    let sd = (8.0f64 / 3.0).sqrt();
    close(&s.std, &[sd, sd]);
    // numpy.quantile([1, 3, 5], [0.01, 0.5, 0.99]) = [1.04, 3.0, 4.96]
    close(&s.quantiles["q01"], &[1.04, 2.04]);
    close(&s.quantiles["q50"], &[3.0, 4.0]);
    close(&s.quantiles["q99"], &[4.96, 5.96]);
    // action [0.5, -0.5, 1.5]
    let a = back.stats.get("action").unwrap();
    close(&a.mean, &[0.5]);
    close(&a.std, &[(2.0f64 / 3.0).sqrt()]);
    close(&a.quantiles["q10"], &[-0.5 + 0.2 * 1.0]);
    // bookkeeping features: index [0, 1, 2], frame_index [0, 1, 0], episode_index [0, 0, 1]
    close(&back.stats.get("index").unwrap().mean, &[1.0]);
    close(&back.stats.get("frame_index").unwrap().max, &[1.0]);
    close(&back.stats.get("episode_index").unwrap().mean, &[1.0 / 3.0]);
    close(&back.stats.get("timestamp").unwrap().max, &[f64::from(0.1f32)]);

    // per-episode statistics in the episode table, as stats/<feature>/<stat> list columns
    let ep = &read_batches(&dir.join("meta/episodes/chunk-000/file-000.parquet"))[0];
    let mean = ep.column_by_name("stats/observation.state/mean").unwrap().as_list::<i32>();
    close(mean.value(0).as_primitive::<Float64Type>().values(), &[2.0, 3.0]);
    close(mean.value(1).as_primitive::<Float64Type>().values(), &[5.0, 6.0]);
    let count = ep.column_by_name("stats/observation.state/count").unwrap().as_list::<i32>();
    assert_eq!(count.value(0).as_primitive::<Int64Type>().values().to_vec(), [2]);
    let col = |name: &str| ep.column_by_name(name).unwrap().as_primitive::<Int64Type>().values().to_vec();
    assert_eq!(col("length"), [2, 1]);
    assert_eq!(col("dataset_from_index"), [0, 2]);
    assert_eq!(col("dataset_to_index"), [2, 3]);
    assert_eq!(col("data/chunk_index"), [0, 0]);
    let tasks = ep.column_by_name("tasks").unwrap().as_list::<i32>();
    assert_eq!(tasks.value(1).as_string::<i32>().value(0), "only");

    // an empty robot type is written as null
    let info: serde_json::Value =
        serde_json::from_slice(&fs::read(dir.join("meta/info.json")).unwrap()).unwrap();
    assert!(info["robot_type"].is_null());
}

#[test]
fn large_datasets_roll_over_to_new_data_files() {
    let tmp = TempDir::new("rollover");
    let dir = tmp.path().join("big");
    // about 12 KB of PNG per noisy 64x64 frame: two 60-frame episodes pass 1 MB
    let episodes: Vec<Episode> = (0..3).map(|e| episode(60, e % 2, e, true)).collect();
    let mut w = DatasetWriter::create(&dir, meta(), false).unwrap().with_data_file_size_mb(1).unwrap();
    for ep in &episodes {
        w.add_episode(ep).unwrap();
    }
    let summary = w.finish().unwrap();
    assert_eq!(summary.data_files, 2);
    assert!(dir.join("data/chunk-000/file-001.parquet").is_file());
    let ep = &read_batches(&dir.join("meta/episodes/chunk-000/file-000.parquet"))[0];
    let files = ep.column_by_name("data/file_index").unwrap().as_primitive::<Int64Type>().values().to_vec();
    assert_eq!(files, [0, 0, 1]);
    let back = dataset::read(&dir).unwrap();
    assert_same_episodes(&episodes, &back.episodes, 10);
    assert!(
        DatasetWriter::create(tmp.path().join("x"), meta(), false)
            .unwrap()
            .with_data_file_size_mb(0)
            .is_err()
    );
}

// ---- v2.1 ------------------------------------------------------------------------------------

fn vectors(values: Vec<f32>, dim: i32) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    Arc::new(FixedSizeListArray::new(item, dim, Arc::new(Float32Array::from(values)), None))
}

/// One v2.1 episode file as LeRobot 0.3 writes it through `datasets`.
fn write_v21_episode(path: &Path, ep: &Episode, index: i64, from: i64, pngs: Option<&[Vec<u8>]>) {
    let frames = ep.states.len() / 3;
    let mut fields = vec![
        Field::new("observation.state", vectors(vec![], 3).data_type().clone(), true),
        Field::new("action", vectors(vec![], 2).data_type().clone(), true),
    ];
    let mut cols: Vec<ArrayRef> = vec![vectors(ep.states.clone(), 3), vectors(ep.actions.clone(), 2)];
    if let Some(pngs) = pngs {
        let image_fields = Fields::from(vec![
            Field::new("bytes", DataType::Binary, true),
            Field::new("path", DataType::Utf8, true),
        ]);
        fields.push(Field::new("observation.images.top", DataType::Struct(image_fields.clone()), true));
        let bytes = BinaryArray::from_iter_values(pngs.iter().map(Vec::as_slice));
        let paths =
            StringArray::from((0..frames).map(|f| Some(format!("frame_{f:06}.png"))).collect::<Vec<_>>());
        cols.push(Arc::new(StructArray::new(image_fields, vec![Arc::new(bytes), Arc::new(paths)], None)));
    }
    fields.push(Field::new("timestamp", DataType::Float32, true));
    cols.push(Arc::new(Float32Array::from((0..frames).map(|f| f as f32 / 10.0).collect::<Vec<_>>())));
    for (name, values) in [
        ("frame_index", (0..frames as i64).collect::<Vec<_>>()),
        ("episode_index", vec![index; frames]),
        ("index", (from..from + frames as i64).collect()),
        ("task_index", vec![ep.task_index as i64; frames]),
    ] {
        fields.push(Field::new(name, DataType::Int64, true));
        cols.push(Arc::new(Int64Array::from(values)));
    }
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), cols).unwrap();
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    let mut w = ArrowWriter::try_new(fs::File::create(path).unwrap(), batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
}

fn png_bytes(im: &Image) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, im.width as u32, im.height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().unwrap();
    w.write_image_data(&im.data).unwrap();
    w.finish().unwrap();
    out
}

/// A v2.1 dataset folder, written the way LeRobot 0.3 lays it out.
fn write_v21(dir: &Path, episodes: &[Episode], images: bool) {
    let image_feature = if images {
        r#""observation.images.top": {"dtype": "image", "shape": [64, 64, 3], "names": ["height", "width", "channel"]},"#
    } else {
        ""
    };
    let info = format!(
        r#"{{
    "codebase_version": "v2.1", "robot_type": "so100", "total_episodes": {n}, "total_frames": {f},
    "total_tasks": 2, "total_videos": 0, "total_chunks": 1, "chunks_size": 1000, "fps": 10,
    "splits": {{"train": "0:{n}"}},
    "data_path": "data/chunk-{{episode_chunk:03d}}/episode_{{episode_index:06d}}.parquet",
    "video_path": "videos/chunk-{{episode_chunk:03d}}/{{video_key}}/episode_{{episode_index:06d}}.mp4",
    "features": {{
        "action": {{"dtype": "float32", "shape": [2], "names": ["dx", "dy"]}},
        "observation.state": {{"dtype": "float32", "shape": [3], "names": {{"motors": ["x", "y", "z"]}}}},
        {image_feature}
        "timestamp": {{"dtype": "float32", "shape": [1], "names": null}},
        "frame_index": {{"dtype": "int64", "shape": [1], "names": null}},
        "episode_index": {{"dtype": "int64", "shape": [1], "names": null}},
        "index": {{"dtype": "int64", "shape": [1], "names": null}},
        "task_index": {{"dtype": "int64", "shape": [1], "names": null}}
    }}
}}"#,
        n = episodes.len(),
        f = episodes.iter().map(|e| e.states.len() / 3).sum::<usize>()
    );
    fs::create_dir_all(dir.join("meta")).unwrap();
    fs::write(dir.join("meta/info.json"), info).unwrap();
    // tasks.jsonl deliberately out of order: the reader orders by task_index
    fs::write(
        dir.join("meta/tasks.jsonl"),
        "{\"task_index\": 1, \"task\": \"lift the cube\"}\n{\"task_index\": 0, \"task\": \"push the cube\"}\n",
    )
    .unwrap();
    let tasks = ["push the cube", "lift the cube"];
    let mut lines = String::new();
    let mut stats = String::new();
    let mut from = 0;
    for (i, ep) in episodes.iter().enumerate() {
        let frames = ep.states.len() / 3;
        lines += &format!(
            "{{\"episode_index\": {i}, \"tasks\": [\"{}\"], \"length\": {frames}}}\n",
            tasks[ep.task_index]
        );
        let column =
            |d: usize| ep.actions.iter().skip(d).step_by(2).map(|v| f64::from(*v)).collect::<Vec<_>>();
        let (a0, a1) = (column(0), column(1));
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        stats += &format!(
            "{{\"episode_index\": {i}, \"stats\": {{\"action\": {{\"min\": [{}, {}], \"max\": [0.0, 0.0], \"mean\": [{}, {}], \"std\": [0.0, 0.0], \"count\": [{frames}]}}}}}}\n",
            min(&a0),
            min(&a1),
            mean(&a0),
            mean(&a1)
        );
        let pngs: Option<Vec<Vec<u8>>> = ep.images.as_ref().map(|ims| ims.iter().map(png_bytes).collect());
        let path = dir.join(format!("data/chunk-000/episode_{i:06}.parquet"));
        write_v21_episode(&path, ep, i as i64, from, pngs.as_deref());
        from += frames as i64;
    }
    fs::write(dir.join("meta/episodes.jsonl"), lines).unwrap();
    fs::write(dir.join("meta/episodes_stats.jsonl"), stats).unwrap();
}

#[test]
fn reads_a_v21_dataset() {
    let tmp = TempDir::new("v21");
    let dir = tmp.path().join("old");
    let episodes = vec![episode(4, 1, 0, true), episode(6, 0, 1, true)];
    write_v21(&dir, &episodes, true);
    let back = dataset::read(&dir).unwrap();
    assert_eq!(back.version, "v2.1");
    assert_eq!(back.meta.fps, 10);
    assert_eq!(back.meta.robot_type, "so100");
    assert_eq!(back.meta.tasks, ["push the cube", "lift the cube"]);
    assert_eq!(back.meta.state_names, ["x", "y", "z"]);
    assert_eq!(back.meta.action_names, ["dx", "dy"]);
    assert_same_episodes(&episodes, &back.episodes, 10);
    // episodes_stats.jsonl aggregated as LeRobot does: min of mins, count-weighted means
    let a = back.stats.get("action").unwrap();
    assert_eq!(a.count, 10);
    let column = |d: usize| -> Vec<f64> {
        episodes.iter().flat_map(|e| e.actions.iter().skip(d).step_by(2).map(|v| f64::from(*v))).collect()
    };
    assert_eq!(a.min, [-1.5, -1.75]);
    assert_eq!(a.min, [0, 1].map(|d| column(d).into_iter().fold(f64::INFINITY, f64::min)));
    assert!((a.mean[0] - column(0).iter().sum::<f64>() / 10.0).abs() < 1e-9);
    assert!(a.quantiles.is_empty());

    // a v2.1 dataset converts to v3.0 by reading and writing it
    let out = tmp.path().join("new");
    let mut w = DatasetWriter::create(&out, back.meta.clone(), false).unwrap();
    for ep in &back.episodes {
        w.add_episode(ep).unwrap();
    }
    w.finish().unwrap();
    let again = dataset::read(&out).unwrap();
    assert_eq!(again.version, "v3.0");
    assert_eq!(again.episodes, back.episodes);
}

#[test]
fn v21_without_images_or_stats_computes_stats() {
    let tmp = TempDir::new("v21-plain");
    let dir = tmp.path().join("old");
    let episodes = vec![episode(3, 0, 0, false)];
    write_v21(&dir, &episodes, false);
    fs::remove_file(dir.join("meta/episodes_stats.jsonl")).unwrap();
    let back = dataset::read(&dir).unwrap();
    assert!(back.episodes[0].images.is_none());
    let s = back.stats.get("observation.state").unwrap();
    assert_eq!((s.count, s.min.clone()), (3, vec![0.0, 0.5, 1.0]));
    assert_eq!(s.quantiles.len(), 5);
}

// ---- folders: refusal, overwrite, atomicity ----------------------------------------------------

#[test]
fn an_existing_dataset_is_refused_without_overwrite() {
    let tmp = TempDir::new("exists");
    let dir = tmp.path().join("d");
    write(&dir, &[episode(2, 0, 0, false)]);
    let err = DatasetWriter::create(&dir, meta(), false).unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("pass --overwrite") && msg.contains(&*dir.to_string_lossy()), "{msg}");
    assert_eq!(dataset::read(&dir).unwrap().episodes.len(), 1);
}

#[test]
fn overwrite_replaces_only_after_the_new_dataset_is_complete() {
    let tmp = TempDir::new("overwrite");
    let dir = tmp.path().join("d");
    write(&dir, &[episode(2, 0, 0, false)]);

    // a writer that fails part-way (bad episode, then dropped) leaves the old dataset as it was
    let mut w = DatasetWriter::create(&dir, meta(), true).unwrap();
    w.add_episode(&episode(3, 1, 5, false)).unwrap();
    assert!(w.add_episode(&episode(3, 9, 5, false)).is_err());
    drop(w);
    assert_eq!(dataset::read(&dir).unwrap().episodes.len(), 1);
    assert_eq!(tmp.names(), ["d"]);

    // finishing with nothing written is an error and changes nothing
    let err = DatasetWriter::create(&dir, meta(), true).unwrap().finish().unwrap_err();
    assert!(err.to_string().contains("no episodes"), "{err}");
    assert_eq!(dataset::read(&dir).unwrap().episodes.len(), 1);

    // a finished writer replaces it
    let mut w = DatasetWriter::create(&dir, meta(), true).unwrap();
    let new = vec![episode(3, 1, 7, false), episode(2, 0, 8, false)];
    for ep in &new {
        w.add_episode(ep).unwrap();
    }
    w.finish().unwrap();
    assert_same_episodes(&new, &dataset::read(&dir).unwrap().episodes, 10);
    assert_eq!(tmp.names(), ["d"]);
}

#[test]
fn overwrite_never_deletes_a_folder_that_is_not_a_dataset() {
    let tmp = TempDir::new("not-dataset");
    let dir = tmp.path().join("home");
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join("thesis.tex"), "precious").unwrap();
    let err = DatasetWriter::create(&dir, meta(), true).unwrap_err();
    assert!(err.to_string().contains("not a LeRobot dataset"), "{err}");
    assert_eq!(fs::read_to_string(dir.join("thesis.tex")).unwrap(), "precious");
    // an empty folder is fine
    let empty = tmp.path().join("empty");
    fs::create_dir_all(&empty).unwrap();
    let mut w = DatasetWriter::create(&empty, meta(), true).unwrap();
    w.add_episode(&episode(1, 0, 0, false)).unwrap();
    w.finish().unwrap();
}

#[test]
fn a_dropped_writer_leaves_nothing_behind() {
    let tmp = TempDir::new("dropped");
    let dir = tmp.path().join("d");
    let mut w = DatasetWriter::create(&dir, meta(), false).unwrap();
    w.add_episode(&episode(2, 0, 0, true)).unwrap();
    drop(w);
    assert!(tmp.names().is_empty(), "{:?}", tmp.names());
}

// ---- bad input ------------------------------------------------------------------------------

#[test]
fn bad_metadata_is_a_config_error() {
    let tmp = TempDir::new("bad-meta");
    let cases: Vec<(DatasetMeta, &str)> = vec![
        (DatasetMeta { fps: 0, ..meta() }, "dataset.fps"),
        (DatasetMeta { state_names: vec![], ..meta() }, "dataset.state_names"),
        (DatasetMeta { action_names: vec![], ..meta() }, "dataset.action_names"),
        (DatasetMeta { tasks: vec![], ..meta() }, "dataset.tasks"),
        (DatasetMeta { tasks: vec!["a".into(), "a".into()], ..meta() }, "dataset.tasks"),
    ];
    for (m, field) in cases {
        let err = DatasetWriter::create(tmp.path().join("d"), m, false).unwrap_err();
        assert!(matches!(&err, Error::Config { field: f, .. } if f == field), "{err:?}");
    }
    assert!(tmp.names().is_empty());
}

#[test]
fn bad_episodes_are_typed_errors_and_leave_the_writer_usable() {
    let tmp = TempDir::new("bad-episodes");
    let dir = tmp.path().join("d");
    let mut w = DatasetWriter::create(&dir, meta(), false).unwrap();
    let shape = |e: &Error| matches!(e, Error::Shape { .. });

    let err = w.add_episode(&Episode::new(0, vec![0.0; 4], vec![0.0; 2])).unwrap_err();
    assert!(shape(&err) && err.to_string().contains("states"), "{err}");
    let err = w.add_episode(&Episode::new(0, vec![], vec![])).unwrap_err();
    assert!(shape(&err), "{err}");
    let err = w.add_episode(&Episode::new(0, vec![0.0; 6], vec![0.0; 2])).unwrap_err();
    assert!(shape(&err) && err.to_string().contains("actions"), "{err}");
    let err = w.add_episode(&Episode::new(2, vec![0.0; 3], vec![0.0; 2])).unwrap_err();
    assert!(matches!(&err, Error::Config { field, .. } if field == "episode.task_index"), "{err:?}");
    let err = w.add_episode(&Episode::new(0, vec![0.0, f32::NAN, 0.0], vec![0.0; 2])).unwrap_err();
    assert!(matches!(err, Error::NonFinite { index: 1, .. }), "{err:?}");
    let err = w.add_episode(&Episode::new(0, vec![0.0; 3], vec![f32::INFINITY, 0.0])).unwrap_err();
    assert!(matches!(err, Error::NonFinite { index: 0, .. }), "{err:?}");
    let mut ep = Episode::new(0, vec![0.0; 6], vec![0.0; 4]);
    ep.timestamps = Some(vec![0.0]);
    assert!(shape(&w.add_episode(&ep).unwrap_err()));
    ep.timestamps = Some(vec![0.0, f32::NAN]);
    assert!(matches!(w.add_episode(&ep).unwrap_err(), Error::NonFinite { .. }));

    // images: one per frame, RGB, consistent sizes, the right number of bytes
    let two = || Episode::new(0, vec![0.0; 6], vec![0.0; 4]);
    assert!(shape(&w.add_episode(&two().with_images(vec![image(0)])).unwrap_err()));
    let grey = Image { width: 64, height: 64, channels: 1, data: vec![0; 64 * 64] };
    assert!(shape(&w.add_episode(&two().with_images(vec![grey.clone(), grey])).unwrap_err()));
    let small = Image { width: 32, height: 32, channels: 3, data: vec![0; 32 * 32 * 3] };
    assert!(shape(&w.add_episode(&two().with_images(vec![image(0), small.clone()])).unwrap_err()));
    let short = Image { width: 64, height: 64, channels: 3, data: vec![0; 10] };
    assert!(shape(&w.add_episode(&two().with_images(vec![image(0), short])).unwrap_err()));

    // none of that was written; a first episode with images fixes the image size
    assert_eq!(w.episodes(), 0);
    w.add_episode(&two().with_images(vec![image(1), image(2)])).unwrap();
    let err = w.add_episode(&two()).unwrap_err();
    assert!(matches!(&err, Error::Config { field, .. } if field == "episode.images"), "{err:?}");
    let err = w.add_episode(&two().with_images(vec![small.clone(), small])).unwrap_err();
    assert!(matches!(&err, Error::Config { field, .. } if field == "episode.images"), "{err:?}");
    w.add_episode(&episode(2, 1, 3, true)).unwrap();
    assert_eq!(w.finish().unwrap().episodes, 2);
    assert_eq!(dataset::read(&dir).unwrap().episodes.len(), 2);
}

#[test]
fn truncated_or_corrupt_files_name_the_file() {
    let tmp = TempDir::new("corrupt");
    let source = tmp.path().join("good");
    write(&source, &[episode(3, 0, 0, true), episode(2, 1, 1, true)]);
    for rel in
        ["data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet", "meta/tasks.parquet"]
    {
        for (how, damage) in [("truncated", 0u8), ("garbage", 1)] {
            let dir = tmp.path().join(format!("{how}-{}", rel.replace('/', "_")));
            copy_dir(&source, &dir);
            let file = dir.join(rel);
            let bytes = fs::read(&file).unwrap();
            if damage == 0 {
                fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
            } else {
                fs::write(&file, b"this is not a parquet file at all, it is text").unwrap();
            }
            let err = dataset::read(&dir).unwrap_err();
            assert!(matches!(err, Error::Backend { backend: "parquet", .. }), "{rel} {how}: {err:?}");
            assert!(err.to_string().contains(&*file.to_string_lossy()), "{rel} {how}: {err}");
            assert!(std::error::Error::source(&err).is_some());
        }
    }

    // a corrupt PNG inside a valid parquet file names the file and the row
    let dir = tmp.path().join("bad-png");
    copy_dir(&source, &dir);
    let data = dir.join("data/chunk-000/file-000.parquet");
    let batches = read_batches(&data);
    let b = &batches[0];
    let idx = b.schema().index_of("observation.image").unwrap();
    let s = b.column(idx).as_struct();
    let mut pngs: Vec<Vec<u8>> =
        (0..s.len()).map(|i| s.column(0).as_binary::<i32>().value(i).to_vec()).collect();
    pngs[1].truncate(20);
    let bytes = BinaryArray::from_iter_values(pngs.iter().map(Vec::as_slice));
    let fields = Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ]);
    let image_col: ArrayRef =
        Arc::new(StructArray::new(fields, vec![Arc::new(bytes), s.column(1).clone()], None));
    let mut cols = b.columns().to_vec();
    cols[idx] = image_col;
    let mut w = ArrowWriter::try_new(fs::File::create(&data).unwrap(), b.schema(), None).unwrap();
    w.write(&RecordBatch::try_new(b.schema(), cols).unwrap()).unwrap();
    for other in &batches[1..] {
        w.write(other).unwrap();
    }
    w.close().unwrap();
    let err = dataset::read(&dir).unwrap_err().to_string();
    assert!(err.contains(&*data.to_string_lossy()) && err.contains("row 1"), "{err}");
}

#[test]
fn missing_or_inconsistent_metadata_names_the_file() {
    let tmp = TempDir::new("meta-errors");
    let source = tmp.path().join("good");
    write(&source, &[episode(3, 0, 0, false)]);

    let case = |name: &str, edit: &dyn Fn(&Path)| -> String {
        let dir = tmp.path().join(name);
        copy_dir(&source, &dir);
        edit(&dir);
        dataset::read(&dir).unwrap_err().to_string()
    };
    let info = |dir: &Path, from: &str, to: &str| {
        let p = dir.join("meta/info.json");
        let s = fs::read_to_string(&p).unwrap();
        assert!(s.contains(from), "{from}");
        fs::write(&p, s.replacen(from, to, 1)).unwrap();
    };

    let err = case("no-info", &|d| fs::remove_file(d.join("meta/info.json")).unwrap());
    assert!(err.contains("cannot read") && err.contains("info.json"), "{err}");
    let err = case("bad-json", &|d| fs::write(d.join("meta/info.json"), "{").unwrap());
    assert!(err.contains("info.json"), "{err}");
    let err = case("old-version", &|d| info(d, "\"v3.0\"", "\"v1.6\""));
    assert!(err.contains("v1.6") && err.contains("info.json"), "{err}");
    let err = case("fps", &|d| info(d, "\"fps\": 10", "\"fps\": 0"));
    assert!(err.contains("fps") && err.contains("info.json"), "{err}");
    let err =
        case("state-dim", &|d| info(d, "\"shape\": [\n                3\n            ]", "\"shape\": [4]"));
    assert!(err.contains("observation.state") && err.contains("file-000.parquet"), "{err}");
    let err = case("no-action", &|d| info(d, "\"action\"", "\"other\""));
    assert!(err.contains("`action`") && err.contains("info.json"), "{err}");
    let err = case("no-data", &|d| fs::remove_file(d.join("data/chunk-000/file-000.parquet")).unwrap());
    assert!(err.contains("cannot read") && err.contains("file-000.parquet"), "{err}");
    let err = case("no-episodes", &|d| fs::remove_dir_all(d.join("meta/episodes")).unwrap());
    assert!(err.contains("meta/episodes"), "{err}");
}

fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for entry in fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            fs::copy(entry.path(), target).unwrap();
        }
    }
}
