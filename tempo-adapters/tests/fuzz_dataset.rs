//! Fuzzing of the LeRobot reader: a small valid dataset with one of its files mutated (the
//! metadata JSON, the task and episode tables, the frames' parquet columns, the statistics) reads
//! back or gives a typed error, never a panic (case counts are bounded to keep the test fast).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};
use tempo_core::testing::fuzz::mutate;

/// A two-episode dataset, written once per test process.
fn valid() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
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
    })
    .path()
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

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn a_mutated_file_is_read_or_refused(seed in any::<u64>(), which in any::<prop::sample::Index>()) {
        let src = valid().join("ds");
        let all = files(&src);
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
    }
}

#[test]
fn the_dataset_the_fuzz_cases_start_from_reads() {
    let read = dataset::read(&valid().join("ds")).unwrap();
    assert_eq!(read.episodes.len(), 2);
    assert!(files(&valid().join("ds")).len() >= 4);
}
