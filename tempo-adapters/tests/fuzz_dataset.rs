//! Fuzzing of the LeRobot reader: a small valid dataset with one of its files mutated (the
//! metadata JSON, the task and episode tables, the frames' parquet columns, the statistics) reads
//! back or gives a typed error, never a panic (case counts are bounded to keep the test fast).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::TestRunner;
use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};
use tempo_core::testing::fuzz::mutate;

/// A two-episode dataset in a folder of its own (removed with the guard).
fn valid() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let meta = DatasetMeta {
        fps: 10,
        robot_type: "fuzz".into(),
        state_names: vec!["x".into(), "y".into()],
        action_names: vec!["a".into()],
        tasks: vec!["reach".into(), "push".into()],
    };
    let mut w = DatasetWriter::create(dir.path().join("ds"), meta, false).unwrap();
    w.add_episode(&Episode::new(0, vec![0.0, 0.5, 0.25, 0.75, 0.5, 1.0], vec![0.1, 0.2, 0.3])).unwrap();
    w.add_episode(&Episode::new(1, vec![1.0, 0.5, 0.25, 0.0], vec![-0.1, 0.4])).unwrap();
    w.finish().unwrap();
    dir
}

/// Every file of the dataset, relative to its folder.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { stack.push(p) } else { out.push(p.strip_prefix(dir).unwrap().to_path_buf()) }
        }
    }
    out.sort();
    out
}

fn copy(from: &Path, to: &Path) {
    for f in files(from) {
        std::fs::create_dir_all(to.join(&f).parent().unwrap()).unwrap();
        std::fs::copy(from.join(&f), to.join(&f)).unwrap();
    }
}

#[test]
fn a_mutated_file_is_read_or_refused() {
    let valid = valid();
    let src = valid.path().join("ds");
    let all = files(&src);
    let mut runner = TestRunner::new(ProptestConfig::with_cases(64));
    runner
        .run(&(any::<u64>(), any::<prop::sample::Index>()), |(seed, which)| {
            let target = &all[which.index(all.len())];
            let tmp = tempfile::tempdir().unwrap();
            let ds = tmp.path().join("ds");
            copy(&src, &ds);
            let bytes = std::fs::read(src.join(target)).unwrap();
            std::fs::write(ds.join(target), mutate(&bytes, seed)).unwrap();
            if let Ok(read) = dataset::read(&ds) {
                for ep in &read.episodes {
                    prop_assert!(ep.task_index < read.meta.tasks.len());
                    prop_assert_eq!(ep.states.len() % read.meta.state_dim().max(1), 0);
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn the_dataset_the_fuzz_cases_start_from_reads() {
    let valid = valid();
    let read = dataset::read(&valid.path().join("ds")).unwrap();
    assert_eq!(read.episodes.len(), 2);
    assert!(files(&valid.path().join("ds")).len() >= 4);
}
