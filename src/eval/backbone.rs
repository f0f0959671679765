//! What a backbone name builds: the environment, the model and the monitor TempoWAM uses with it.

use anyhow::bail;
use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{BoxModel, Environment, ProgressMonitor};

/// One worker's environment, model and monitor.
pub struct Instance {
    /// The environment.
    pub env: Box<dyn Environment>,
    /// The model.
    pub model: BoxModel,
    /// The progress monitor TempoWAM uses.
    pub monitor: Box<dyn ProgressMonitor>,
}

/// The backbones this build knows.
pub const BACKBONES: [&str; 1] = ["mock"];

/// Builds `backbone` on `runtime` for `task` in `setting`.
pub fn instance(backbone: &str, runtime: &str, task: &str, setting: &str) -> anyhow::Result<Instance> {
    match backbone {
        "mock" => {
            if runtime != "native" {
                bail!("backbone `mock` runs on runtime `native` only (got `{runtime}`)");
            }
            let task = match task {
                "traverse" => ToyTask::Traverse,
                "thread" => ToyTask::Thread,
                _ => bail!("backbone `mock` has no task `{task}`: its toy tasks are traverse, thread"),
            };
            if !["clean", "randomized"].contains(&setting) {
                bail!("unknown setting `{setting}`: valid settings are clean, randomized");
            }
            let env = ToyEnv::new(task, setting);
            let model: BoxModel = Box::new(MockWam::for_env(&env));
            let monitor: Box<dyn ProgressMonitor> = Box::new(env.oracle());
            Ok(Instance { env: Box::new(env), model, monitor })
        }
        _ => bail!(
            "unknown backbone `{backbone}`: this build knows {} (the FastWAM-style and Motus-style backbones arrive with the WAM zoo)",
            BACKBONES.join(", ")
        ),
    }
}
