//! What a task is: its objects, initial-state distribution, success predicate, stage labels and
//! scripted expert. Each task lives in its own file under `tasks/`.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Error, Result, Stage};

use super::setting::Setting;
use super::sim::Sim;
use super::tasks;

/// Values a task writes into the observation after the arm's: object A position (3) and yaw,
/// object B position (3) and yaw, goal position (3). Unused slots stay 0.
pub const TASK_OBS: usize = 11;

/// A task's static description.
pub struct TaskDef {
    /// Task id.
    pub id: &'static str,
    /// Instruction.
    pub instruction: &'static str,
    /// Multi-stage (long) task.
    pub long: bool,
    /// Episode step limit.
    pub max_steps: usize,
    /// `T_bar`: mean length of the scripted expert's successful episodes in `clean` (env steps),
    /// measured on the first 100 demonstration seeds by
    /// `tempo experts --setting clean --seed 1000000000 --episodes 100` and checked by the tests.
    pub t_bar: f32,
    /// The task's MJCF bodies.
    pub objects: fn() -> String,
    /// Binds the task's logic to a compiled model.
    pub bind: fn(&MjModel) -> Result<Box<dyn TaskLogic>>,
}

/// Copies a task's logic, expert state included (for snapshots); implemented for every `Clone` task.
pub trait CloneLogic {
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn TaskLogic>;
}

impl<T: TaskLogic + Clone + 'static> CloneLogic for T {
    fn clone_box(&self) -> Box<dyn TaskLogic> {
        Box::new(self.clone())
    }
}

/// A task bound to a model: everything that reads or writes the simulation.
pub trait TaskLogic: Send + CloneLogic {
    /// Bodies whose mass, friction and size the randomised setting perturbs.
    fn objects(&self) -> &[usize];
    /// Places objects and goal for a new episode; resets the expert.
    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, setting: &Setting);
    /// Object and goal values of the observation ([`TASK_OBS`] of them).
    fn observe(&self, sim: &Sim, out: &mut [f32]);
    /// The success predicate.
    fn success(&self, sim: &Sim) -> bool;
    /// An unrecoverable failure (an object fell off the table).
    fn failed(&self, _sim: &Sim) -> bool {
        false
    }
    /// The stage the scene is in.
    fn stage(&self, sim: &Sim) -> Stage;
    /// The scripted expert's next action (closed loop, privileged state).
    fn expert(&mut self, sim: &Sim) -> [f32; 5];
    /// The free joint (qpos address) of the object the mid-episode push moves, if any.
    fn pushable(&self) -> Option<usize>;
}

/// Seeds reserved for expert demonstrations (and `T_bar`); evaluation seeds lie below them.
pub const DEMO_SEEDS: std::ops::Range<u64> = 1_000_000_000..2_000_000_000;

/// Every task of the suite, short ones first.
pub fn all() -> &'static [TaskDef] {
    tasks::ALL
}

/// The tasks whose instruction is one of `instructions` (a model's), in suite order: the default
/// task list of a command that runs a model, which cannot run a task it was not trained on.
pub fn known_by(instructions: &[String]) -> Vec<&'static TaskDef> {
    all().iter().filter(|t| instructions.iter().any(|i| i == t.instruction)).collect()
}

/// The task called `id`.
pub fn find(id: &str) -> Result<&'static TaskDef> {
    all().iter().find(|t| t.id == id).ok_or_else(|| {
        let names: Vec<_> = all().iter().map(|t| t.id).collect();
        Error::config("task", format!("`{id}` is unknown; valid tasks: {}", names.join(", ")))
    })
}
