//! Helpers of the dataset tests: temp folders, synthetic episodes, a v2.1 dataset writer.

#![allow(dead_code)] // each test file uses its own part of the helpers

use std::fs;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
    StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};
use tempo_core::Image;

/// A fresh folder under the system temp dir, removed on drop.
pub struct TempDir(tempfile::TempDir);

impl TempDir {
    pub fn new(name: &str) -> Self {
        TempDir(tempfile::Builder::new().prefix(&format!("tempo-dataset-{name}-")).tempdir().unwrap())
    }

    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// Names in the folder, sorted.
    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(self.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }
}

pub fn meta() -> DatasetMeta {
    DatasetMeta {
        fps: 10,
        robot_type: "tempobench-arm".into(),
        state_names: vec!["x".into(), "y".into(), "z".into()],
        action_names: vec!["dx".into(), "dy".into()],
        tasks: vec!["push the cube".into(), "lift the cube".into()],
    }
}

/// Deterministic noise (an LCG), so PNGs do not compress away.
pub fn noise(seed: u64, n: usize) -> Vec<u8> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
        .collect()
}

pub fn image(seed: u64) -> Image {
    Image { width: 64, height: 64, channels: 3, data: noise(seed, 64 * 64 * 3) }
}

pub fn episode(frames: usize, task: usize, seed: usize, images: bool) -> Episode {
    let states = (0..frames * 3).map(|i| i as f32 * 0.5 + seed as f32).collect();
    let actions = (0..frames * 2).map(|i| (seed as f32) - i as f32 * 0.25).collect();
    let ep = Episode::new(task, states, actions);
    if images { ep.with_images((0..frames).map(|f| image((seed * 1000 + f) as u64)).collect()) } else { ep }
}

pub fn write(dir: &Path, episodes: &[Episode]) -> dataset::DatasetSummary {
    let mut w = DatasetWriter::create(dir, meta(), false).unwrap();
    for ep in episodes {
        w.add_episode(ep).unwrap();
    }
    w.finish().unwrap()
}

pub fn expected_timestamps(frames: usize, fps: u32) -> Vec<f32> {
    (0..frames).map(|i| (i as f64 / f64::from(fps)) as f32).collect()
}

pub fn assert_same_episodes(written: &[Episode], read: &[Episode], fps: u32) {
    assert_eq!(written.len(), read.len());
    for (w, r) in written.iter().zip(read) {
        assert_eq!(r.task_index, w.task_index);
        assert_eq!(r.states, w.states);
        assert_eq!(r.actions, w.actions);
        assert_eq!(r.images, w.images);
        assert_eq!(r.timestamps.as_deref(), Some(expected_timestamps(w.states.len() / 3, fps).as_slice()));
    }
}

pub fn read_batches(path: &Path) -> Vec<RecordBatch> {
    let file = fs::File::open(path).unwrap();
    ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap().map(|b| b.unwrap()).collect()
}

// ---- v2.1 ------------------------------------------------------------------------------------

pub fn vectors(values: Vec<f32>, dim: i32) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    Arc::new(FixedSizeListArray::new(item, dim, Arc::new(Float32Array::from(values)), None))
}

/// One v2.1 episode file as LeRobot 0.3 writes it through `datasets`.
pub fn write_v21_episode(path: &Path, ep: &Episode, index: i64, from: i64, pngs: Option<&[Vec<u8>]>) {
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

pub fn png_bytes(im: &Image) -> Vec<u8> {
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
pub fn write_v21(dir: &Path, episodes: &[Episode], images: bool) {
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

pub fn copy_dir(from: &Path, to: &Path) {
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
