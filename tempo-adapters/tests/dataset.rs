//! LeRobot datasets: v3.0 round trips with and without images, statistics by hand, data files that
//! roll over, and a v2.1 dataset read. No network, no sleeps; every test works in its own temp folder.

use std::fs;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type};
use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};

mod dataset_support;

use dataset_support::*;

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
