//! Sharded evaluation: `tempo eval --shard I/N` runs a deterministic part of the grid, and `tempo
//! report SHARDS... --merge OUT` puts the shards' folders back together into one run folder whose
//! report equals the unsharded run's.
//!
//! A shard owns whole jobs (every trial of one backbone x runtime x scheme x task x setting cell,
//! run in seed order), never a part of one: `delta'` adapts across a cell's episodes, so splitting
//! a cell would change its episodes. Job `j` of the plan (in the config's order) belongs to shard
//! `j mod N + 1`.

use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result, ResultExt, write_atomic};

use super::config::EvalConfig;
use super::folder::results_path;
use super::run::EpisodeLine;

/// Shard `index` of `count` (1-based: `--shard 1/4` is the first of four).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    /// Which shard, 1..=count.
    pub index: usize,
    /// How many shards the grid is split into.
    pub count: usize,
}

impl Shard {
    /// Whether job `job` (its position in the plan) belongs to this shard.
    pub fn owns(&self, job: usize) -> bool {
        job % self.count == self.index - 1
    }

    fn check(self) -> Result<Shard> {
        if self.count == 0 || self.index == 0 || self.index > self.count {
            return Err(Error::config(
                "shard",
                format!("= {self}: write I/N with 1 <= I <= N (for example 1/4, the first of four shards)"),
            ));
        }
        Ok(self)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = Error;

    fn from_str(s: &str) -> Result<Shard> {
        let bad = || {
            Error::config("shard", format!("= `{s}`: write I/N, for example 1/4 (the first of four shards)"))
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        Shard { index, count }.check()
    }
}

/// The shard file of a run folder (absent in an unsharded run's).
pub fn shard_path(dir: &Path) -> PathBuf {
    dir.join("shard.json")
}

/// The shard a run folder holds, if it holds one; an unreadable file is an error.
pub fn read_shard(dir: &Path) -> Result<Option<Shard>> {
    match std::fs::read_to_string(shard_path(dir)) {
        Ok(text) => {
            let shard: Shard = serde_json::from_str(&text)
                .context_with(|| format!("{} is not a shard file", shard_path(dir).display()))?;
            shard.check().map(Some)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io("cannot read", shard_path(dir), e)),
    }
}

/// Makes `out` the folder of `shard` (or of the unsharded run), or checks that it is.
pub(super) fn claim(out: &Path, shard: Option<Shard>, fresh: bool) -> Result<()> {
    let held = read_shard(out)?;
    if fresh && held.is_none() {
        if let Some(s) = shard {
            let text = serde_json::to_string_pretty(&s).map_err(|e| Error::backend("serde_json", e))?;
            write_atomic(&shard_path(out), text.as_bytes())?;
        }
        return Ok(());
    }
    if held != shard {
        let name = |s: Option<Shard>| s.map_or("the whole grid".to_string(), |s| format!("shard {s}"));
        return Err(Error::refused(format!(
            "{} holds {} and this run is {}: resume with the same --shard, or pick another --out",
            out.display(),
            name(held),
            name(shard)
        )));
    }
    Ok(())
}

/// Where an episode's line goes in a merged folder: its job's position in the config's order (the
/// order an unsharded run's plan has), then its seed.
fn order_key(cfg: &EvalConfig, l: &EpisodeLine) -> (Vec<usize>, u64) {
    let pos = |list: Vec<String>, x: &str| list.iter().position(|y| y == x).unwrap_or(usize::MAX);
    let r = &l.report;
    (
        vec![
            pos(cfg.backbones.clone(), &l.backbone),
            pos(cfg.runtimes.iter().map(ToString::to_string).collect(), &l.runtime),
            pos(cfg.schemes_of(&l.backbone).iter().map(ToString::to_string).collect(), &r.scheme),
            pos(cfg.settings.iter().map(|s| s.name().to_string()).collect(), &r.setting),
            pos(cfg.tasks.clone(), &r.task),
        ],
        r.seed,
    )
}

/// Writes into `out` one run folder made of the shard folders `dirs` (every shard of one config,
/// each once): their config and inputs (which must agree), and their episodes in the order of the
/// unsharded plan. `out` must not hold results yet. Returns the number of episodes.
pub fn merge<P: AsRef<Path>>(dirs: &[P], out: &Path) -> Result<usize> {
    let dirs: Vec<&Path> = dirs.iter().map(AsRef::as_ref).collect();
    let Some(first) = dirs.first() else {
        return Err(Error::refused("name the shard folders to merge"));
    };
    if results_path(out).exists() {
        return Err(Error::refused(format!(
            "{} already holds results: merge into a new folder (or delete its results.jsonl)",
            out.display()
        )));
    }
    let read = |dir: &Path, name: &str| {
        std::fs::read_to_string(dir.join(name))
            .map_err(|e| Error::io("cannot read", dir.join(name), e))
            .context_with(|| format!("{} is not a run folder of `tempo eval --shard`", dir.display()))
    };
    let config = read(first, "config.toml")?;
    let inputs = std::fs::read_to_string(first.join("inputs.json")).ok();
    let mut shards = BTreeMap::new();
    for &dir in &dirs {
        if read(dir, "config.toml")? != config {
            return Err(Error::refused(format!(
                "{} holds another config than {}: merge only the shards of one config",
                dir.display(),
                first.display()
            )));
        }
        if std::fs::read_to_string(dir.join("inputs.json")).ok() != inputs {
            return Err(Error::refused(format!(
                "{} was run with other models, monitors or calibrations than {}: rerun it with the same inputs",
                dir.display(),
                first.display()
            )));
        }
        let Some(shard) = read_shard(dir)? else {
            return Err(Error::refused(format!(
                "{} is not a shard (it has no shard.json): merge the folders of `tempo eval --shard I/N`",
                dir.display()
            )));
        };
        if let Some(other) = shards.insert(shard.index, (shard, dir)) {
            return Err(Error::refused(format!(
                "{} and {} are both shard {shard}: name each shard once",
                other.1.display(),
                dir.display()
            )));
        }
    }
    let count = shards.values().next().map_or(0, |(s, _)| s.count);
    let missing: Vec<String> =
        (1..=count).filter(|i| !shards.contains_key(i)).map(|i| format!("{i}/{count}")).collect();
    if shards.values().any(|(s, _)| s.count != count) || !missing.is_empty() {
        return Err(Error::refused(format!(
            "the folders are not every shard of one split (missing: {}): name all {count} shards of one --shard I/{count} split",
            if missing.is_empty() {
                "none, but the shard counts differ".to_string()
            } else {
                missing.join(", ")
            }
        )));
    }
    let cfg: EvalConfig = toml::from_str(&config).map_err(|source| Error::ConfigParse {
        origin: first.join("config.toml").display().to_string(),
        source,
    })?;

    // Every shard's lines as written (checksums kept), each episode once.
    let mut lines = Vec::new();
    let mut seen = HashSet::new();
    for (_, dir) in shards.values() {
        for (raw, parsed) in super::run::read_result_lines(dir)? {
            let r = &parsed.report;
            let id = (
                parsed.backbone.clone(),
                parsed.runtime.clone(),
                r.scheme.clone(),
                r.task.clone(),
                r.setting.clone(),
                r.seed,
            );
            if !seen.insert(id) {
                return Err(Error::refused(format!(
                    "{} repeats an episode another shard holds ({} / {} / {} / seed {}): the shards overlap",
                    dir.display(),
                    r.scheme,
                    r.task,
                    r.setting,
                    r.seed
                )));
            }
            lines.push((order_key(&cfg, &parsed), raw));
        }
    }
    lines.sort();
    std::fs::create_dir_all(out).map_err(|e| Error::io("cannot create folder", out, e))?;
    write_atomic(&out.join("config.toml"), config.as_bytes())?;
    if let Some(inputs) = &inputs {
        write_atomic(&out.join("inputs.json"), inputs.as_bytes())?;
    }
    let text: String = lines.iter().map(|(_, l)| format!("{l}\n")).collect();
    write_atomic(&results_path(out), text.as_bytes())?;
    Ok(lines.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_one_based_and_partition_the_jobs() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(s, Shard { index: 2, count: 3 });
        assert_eq!(s.to_string(), "2/3");
        assert_eq!((0..7).filter(|&j| s.owns(j)).collect::<Vec<_>>(), vec![1, 4]);
        let all: Vec<Shard> = (1..=3).map(|i| Shard { index: i, count: 3 }).collect();
        for j in 0..10 {
            assert_eq!(all.iter().filter(|s| s.owns(j)).count(), 1, "job {j}");
        }
        for bad in ["0/2", "3/2", "1/0", "2", "a/b", "-1/2"] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("I/N"), "{bad}: {e}");
        }
    }
}
