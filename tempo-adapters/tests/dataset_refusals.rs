//! LeRobot datasets refused or damaged: existing folders, atomic overwrites, dropped writers and every
//! kind of bad input (metadata, episodes, truncated or corrupt files). No network, no sleeps.

use std::fs;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::{Array, ArrayRef, BinaryArray, RecordBatch, StructArray};
use arrow_schema::{DataType, Field, Fields};
use parquet::arrow::ArrowWriter;
use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};
use tempo_core::{Error, Image};

mod dataset_support;

use dataset_support::*;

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
