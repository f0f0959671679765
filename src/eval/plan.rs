//! An evaluation config checked and resolved once: every backbone with its model card loaded, its
//! monitor and its schemes, and the jobs as small keys into them.

use std::ops::Range;

use tempo_core::Result;

use super::backbone::{self, Build, PlannedBackbone};
use super::config::{EvalConfig, EvalRuntime, SchemeSpec, SettingName};
use super::shard::Shard;

/// One unit of work, every trial of one combination: indices into the plan's backbones, runtimes,
/// the backbone's schemes, tasks and settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobKey {
    /// Index into [`EvalPlan::backbones`].
    pub backbone: usize,
    /// Index into the config's `runtimes`.
    pub runtime: usize,
    /// Index into the backbone's [`PlannedBackbone::schemes`].
    pub scheme: usize,
    /// Index into the config's `tasks`.
    pub task: usize,
    /// Index into the config's `settings`.
    pub setting: usize,
}

/// A validated evaluation config with its backbones resolved.
#[derive(Debug, Clone)]
pub struct EvalPlan {
    cfg: EvalConfig,
    backbones: Vec<PlannedBackbone>,
    jobs: Vec<JobKey>,
    shard: Option<Shard>,
}

impl EvalPlan {
    /// Validates `cfg`, checks its seeds, and checks every backbone on every runtime and against
    /// the tasks, loading each model card once.
    pub fn resolve(cfg: &EvalConfig) -> Result<EvalPlan> {
        cfg.validate()?;
        check_seeds(cfg)?;
        let mut backbones = Vec::with_capacity(cfg.backbones.len());
        for name in &cfg.backbones {
            backbones.push(PlannedBackbone {
                name: name.clone(),
                kind: backbone::resolve(cfg, name)?,
                // Every strength of the planner shares the `planner` monitor unless it has its own.
                monitor: cfg
                    .monitors
                    .get(name)
                    .or_else(|| backbone::is_planner(name).then(|| cfg.monitors.get("planner")).flatten())
                    .cloned(),
                schemes: cfg.schemes_of(name).to_vec(),
            });
        }
        let mut jobs = Vec::new();
        for (b, planned) in backbones.iter().enumerate() {
            for runtime in 0..cfg.runtimes.len() {
                for scheme in 0..planned.schemes.len() {
                    for setting in 0..cfg.settings.len() {
                        for task in 0..cfg.tasks.len() {
                            jobs.push(JobKey { backbone: b, runtime, scheme, task, setting });
                        }
                    }
                }
            }
        }
        Ok(EvalPlan { cfg: cfg.clone(), backbones, jobs, shard: None })
    }

    /// The plan of one shard: the jobs `shard` owns, by their position in this (whole) plan.
    pub fn sharded(mut self, shard: Shard) -> EvalPlan {
        let mut j = 0;
        self.jobs.retain(|_| {
            j += 1;
            shard.owns(j - 1)
        });
        self.shard = Some(shard);
        self
    }

    /// The shard this plan runs (`None`: the whole grid).
    pub fn shard(&self) -> Option<Shard> {
        self.shard
    }

    /// The config the plan was resolved from.
    pub fn config(&self) -> &EvalConfig {
        &self.cfg
    }

    /// The backbones, in the config's order.
    pub fn backbones(&self) -> &[PlannedBackbone] {
        &self.backbones
    }

    /// Every job, by backbone, runtime, scheme, setting and task (in the config's orders).
    pub fn jobs(&self) -> &[JobKey] {
        &self.jobs
    }

    /// The job's backbone.
    pub fn backbone(&self, key: JobKey) -> &PlannedBackbone {
        &self.backbones[key.backbone]
    }

    /// The job's runtime.
    pub fn runtime(&self, key: JobKey) -> EvalRuntime {
        self.cfg.runtimes[key.runtime]
    }

    /// The job's scheme.
    pub fn scheme(&self, key: JobKey) -> SchemeSpec {
        self.backbones[key.backbone].schemes[key.scheme]
    }

    /// The job's task.
    pub fn task(&self, key: JobKey) -> &str {
        &self.cfg.tasks[key.task]
    }

    /// The job's setting.
    pub fn setting(&self, key: JobKey) -> SettingName {
        self.cfg.settings[key.setting]
    }

    /// What the job builds ([`backbone::instance`]).
    pub fn build(&self, key: JobKey) -> Build<'_> {
        Build {
            backbone: self.backbone(key),
            runtime: self.runtime(key),
            task: self.task(key),
            setting: self.setting(key),
            with_monitor: self.scheme(key).is_tempo(),
            intra_threads: self.cfg.intra_threads,
            n_p: self.scheme(key).tempo_config(&self.cfg.core.tempo).n_p,
        }
    }
}

/// The toy's demonstration seeds (`tempo_core::testing::DEMO_SEEDS`, also in builds without the
/// `demo` feature, whose reports may read a copied toy run).
pub const TOY_DEMO_SEEDS: Range<u64> = 1_000_000..1_000_032;

/// TempoBench's demonstration seeds (`tempo_adapters::suite::DEMO_SEEDS`, also in builds without
/// the `mujoco` feature).
pub const SUITE_DEMO_SEEDS: Range<u64> = 1_000_000_000..2_000_000_000;

/// Evaluation seeds must be disjoint from every demonstration seed range (the toy's and TempoBench's),
/// so no evaluation episode repeats one the monitor or the model was trained or calibrated on.
pub fn check_seeds(cfg: &EvalConfig) -> tempo_core::Result<()> {
    let last = cfg.seed + cfg.trials as u64;
    let ranges = [("the toy's", TOY_DEMO_SEEDS), ("TempoBench's", SUITE_DEMO_SEEDS)];
    for (whose, range) in ranges {
        if cfg.seed < range.end && last > range.start {
            return Err(tempo_core::Error::config(
                "seed",
                format!(
                    "= {}: evaluation seeds {}..{last} overlap {whose} demonstration seeds {}..{}: pick another `seed`",
                    cfg.seed, cfg.seed, range.start, range.end
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::BackboneKind;

    #[test]
    fn the_demonstration_seed_ranges_are_those_of_the_toy_and_the_suite() {
        assert_eq!(TOY_DEMO_SEEDS, tempo_core::testing::DEMO_SEEDS);
        #[cfg(feature = "mujoco")]
        assert_eq!(SUITE_DEMO_SEEDS, tempo_adapters::suite::DEMO_SEEDS);
    }

    #[test]
    fn a_plan_keys_every_combination_in_the_config_order() {
        let mut cfg = EvalConfig::default();
        cfg.backbone_schemes.insert("mock".into(), vec![SchemeSpec::Fixed(Some(8)), SchemeSpec::TEMPOWAM]);
        let plan = EvalPlan::resolve(&cfg).unwrap();
        assert_eq!(plan.jobs().len(), 2 * 2 * 2);
        assert!(matches!(plan.backbones()[0].kind, BackboneKind::Mock));
        let names: Vec<String> = plan
            .jobs()
            .iter()
            .map(|&k| {
                format!("{}/{}/{}/{}", plan.runtime(k), plan.scheme(k), plan.setting(k).name(), plan.task(k))
            })
            .collect();
        assert_eq!(
            names[..3],
            [
                "native/fixed:8/clean/traverse",
                "native/fixed:8/clean/thread",
                "native/fixed:8/randomized/traverse"
            ]
        );
        assert_eq!(names[7], "native/tempowam/randomized/thread");
    }

    #[test]
    fn a_job_builds_with_its_scheme_s_n_p() {
        let mut cfg = EvalConfig::default();
        cfg.core.tempo.n_p = 6;
        cfg.schemes = ["fixed:24", "tempowam", "tempowam(n_p=8, threshold=0.8)", "tempowam(threshold=0.8)"]
            .map(|s| s.parse().unwrap())
            .to_vec();
        let plan = EvalPlan::resolve(&cfg).unwrap();
        let n_p = |scheme: usize| {
            let build = plan.build(JobKey { backbone: 0, runtime: 0, scheme, task: 0, setting: 0 });
            (build.with_monitor, build.n_p)
        };
        assert_eq!([n_p(0), n_p(1), n_p(2), n_p(3)], [(false, 6), (true, 6), (true, 8), (true, 6)]);
        assert_eq!(
            plan.scheme(JobKey { backbone: 0, runtime: 0, scheme: 2, task: 0, setting: 0 }).to_string(),
            "tempowam(n_p=8, threshold=0.8)"
        );
    }

    #[test]
    fn resolving_checks_the_config_the_seeds_and_the_backbones() {
        let err = |cfg: EvalConfig| EvalPlan::resolve(&cfg).unwrap_err().chain();
        let e = err(EvalConfig { trials: 0, ..EvalConfig::default() });
        assert!(e.contains("`trials` = 0: must be >= 1"), "{e}");
        let e = err(EvalConfig { seed: TOY_DEMO_SEEDS.start, ..EvalConfig::default() });
        assert!(e.contains("overlap the toy's demonstration seeds"), "{e}");
        let e = err(EvalConfig {
            runtimes: vec![EvalRuntime::Model(tempo_backends::Runtime::Ort)],
            ..EvalConfig::default()
        });
        assert!(
            e.contains("backbone `mock` on runtime `ort`: backbone `mock` runs on runtime `native` only"),
            "{e}"
        );
        let e = err(EvalConfig { tasks: vec!["juggle".into()], ..EvalConfig::default() });
        assert!(e.contains("its toy tasks are traverse, thread"), "{e}");
    }
}
