//! A TempoBench task as a [`tempo_core::Environment`].

use std::sync::Arc;

use mujoco_rs::prelude::{MjModel, MjtEnableBit, MjtState};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tempo_core::{
    EnvSpec, Environment, Error, Observation, Result, Stage, StepOutcome, TaskInfo, check_finite,
};

use super::scene::scene_xml;
use super::setting::Setting;
use super::sim::{Sim, dist};
use super::task::{self, TASK_OBS, TaskDef, TaskLogic};

/// Values per action: `dx, dy, dz` (tool point, x 0.012 m), `dyaw` (x 0.1 rad), gripper
/// (-1 closed .. 1 open). Each value is clipped to [-1, 1].
pub const ACTION_DIM: usize = 5;
/// Values per observation state: tool point (3), hand yaw, finger opening, then the task's
/// object A position (3) and yaw, object B position (3) and yaw, goal position (3).
pub const STATE_DIM: usize = 5 + TASK_OBS;

/// Joint speed (m/s or rad/s) beyond which the simulation counts as blown up.
const MAX_SPEED: f64 = 50.0;

/// One task compiled once and shared (read-only) by every environment of every thread.
pub struct SuiteTask {
    def: &'static TaskDef,
    model: Arc<MjModel>,
}

impl SuiteTask {
    /// Compiles task `id`.
    pub fn load(id: &str) -> Result<Arc<Self>> {
        let def = task::find(id)?;
        let xml = scene_xml(def.id, &(def.objects)());
        let model = MjModel::from_xml_string(&xml).map_err(|e| Error::backend("mujoco", e))?;
        Ok(Arc::new(SuiteTask { def, model: Arc::new(model) }))
    }

    /// Task `id` with MuJoCo's sleep turned off: resting objects are simulated every step, as
    /// before the suite let them sleep (see [`super::scene`]). For measuring what sleep saves
    /// (`tempo bench env`); the suite's tasks always sleep.
    pub fn load_awake(id: &str) -> Result<Arc<Self>> {
        let task = Self::load(id)?;
        let mut model = (*task.model).clone();
        model.opt_mut().enableflags &= !(MjtEnableBit::mjENBL_SLEEP as i32);
        Ok(Arc::new(SuiteTask { def: task.def, model: Arc::new(model) }))
    }

    /// The task's description.
    pub fn def(&self) -> &'static TaskDef {
        self.def
    }
}

/// Everything needed to put an environment back into an earlier state (see [`BenchEnv::snapshot`]).
pub struct Snapshot {
    physics: Box<[f64]>,
    model: Arc<MjModel>,
    own_model: bool,
    target: [f64; 5],
    logic: Box<dyn TaskLogic>,
    rng: ChaCha8Rng,
    gain: f64,
    drift: [f64; 3],
    push_at: Option<(usize, f64)>,
    step: usize,
    done: bool,
}

/// A TempoBench environment: one MuJoCo data over the task's shared model.
pub struct BenchEnv {
    task: Arc<SuiteTask>,
    setting: Setting,
    logic: Box<dyn TaskLogic>,
    pub(crate) sim: Sim,
    spec: EnvSpec,
    obs: Observation,
    rng: ChaCha8Rng,
    gain: f64,
    drift: [f64; 3],
    push_at: Option<(usize, f64)>,
    own_model: bool,
    model: Arc<MjModel>,
    nominal: bool,
    step: usize,
    done: bool,
}

impl BenchEnv {
    /// Task `id` in `setting` (compiles the task; share it across threads with [`BenchEnv::with_task`]).
    pub fn new(id: &str, setting: Setting) -> Result<Self> {
        Self::with_task(SuiteTask::load(id)?, setting)
    }

    /// An environment over an already compiled task.
    pub fn with_task(task: Arc<SuiteTask>, setting: Setting) -> Result<Self> {
        setting.validate()?;
        let def = task.def;
        let logic = (def.bind)(&task.model)?;
        let sim = Sim::new(task.model.clone())?;
        let model = task.model.clone();
        let info = TaskInfo::new(def.id, def.instruction, setting.name.clone(), def.t_bar);
        let spec = EnvSpec::new(info, STATE_DIM, ACTION_DIM, def.max_steps);
        let obs = Observation::new(vec![0.0; STATE_DIM], def.id, def.instruction);
        let mut env = BenchEnv {
            task,
            setting,
            logic,
            sim,
            spec,
            obs,
            rng: ChaCha8Rng::seed_from_u64(0),
            gain: 1.0,
            drift: [0.0; 3],
            push_at: None,
            own_model: false,
            model,
            nominal: false,
            step: 0,
            done: false,
        };
        env.reset(0)?;
        Ok(env)
    }

    /// The setting.
    pub fn setting(&self) -> &Setting {
        &self.setting
    }

    /// The scripted expert's action for the current state.
    pub fn expert_action(&mut self) -> [f32; 5] {
        self.logic.expert(&self.sim)
    }

    /// The stage now.
    pub fn stage(&self) -> Stage {
        self.logic.stage(&self.sim)
    }

    /// Whether the episode has ended (solved, failed or at its step limit); stepping it is refused.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Whether the task is solved now.
    pub fn success(&self) -> bool {
        self.logic.success(&self.sim)
    }

    /// The full physics state (qpos and qvel), for determinism checks and diagnostics.
    pub fn physics_state(&self) -> Vec<f64> {
        let d = &self.sim.data;
        d.qpos().iter().chain(d.qvel()).copied().collect()
    }

    /// The complete state: physics, actuator targets, the expert's memory, the noise stream.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            physics: self.sim.data.state(MjtState::mjSTATE_INTEGRATION as u32),
            model: self.model.clone(),
            own_model: self.own_model,
            target: self.sim.target,
            logic: self.logic.clone_box(),
            rng: self.rng.clone(),
            gain: self.gain,
            drift: self.drift,
            push_at: self.push_at,
            step: self.step,
            done: self.done,
        }
    }

    /// Puts the environment back into `snap` (taken from an environment of the same task).
    pub fn restore(&mut self, snap: &Snapshot) -> Result<()> {
        if !Arc::ptr_eq(&self.model, &snap.model) {
            self.model = snap.model.clone();
            self.sim.swap_model(self.model.clone());
        }
        self.own_model = snap.own_model;
        self.sim.set_state(&snap.physics)?;
        self.sim.target = snap.target;
        self.logic = snap.logic.clone_box();
        self.rng = snap.rng.clone();
        self.gain = snap.gain;
        self.drift = snap.drift;
        self.push_at = snap.push_at;
        self.step = snap.step;
        self.done = snap.done;
        self.observe();
        Ok(())
    }

    /// In nominal mode actions are executed as commanded: no action noise, unit gain, no actuator
    /// drift, no push (the world an open-loop planner assumes). Physics parameters stay as drawn.
    pub fn set_nominal(&mut self, nominal: bool) {
        self.nominal = nominal;
    }

    fn randomize(&mut self) {
        let s = &self.setting;
        let draw = |rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)| {
            if lo == hi { lo } else { rng.random_range(lo..=hi) }
        };
        self.gain = draw(&mut self.rng, s.gain);
        // Actuator drift: a constant creep of the position targets in a random direction, which
        // closed-loop control corrects and open-loop execution accumulates.
        let speed = s.drift * draw(&mut self.rng, (0.5, 1.0));
        let (theta, phi) =
            (self.rng.random_range(0.0..std::f64::consts::TAU), self.rng.random_range(-0.5f64..0.5));
        self.drift = [speed * theta.cos() * phi.cos(), speed * theta.sin() * phi.cos(), speed * phi.sin()];
        let shared = &self.task.model;
        let perturbed = s.mass != (1.0, 1.0)
            || s.friction != (1.0, 1.0)
            || s.size != (1.0, 1.0)
            || s.camera_jitter > 0.0
            || s.colour_jitter > 0.0;
        if !perturbed {
            if self.own_model {
                self.sim.swap_model(shared.clone());
                self.model = shared.clone();
                self.own_model = false;
            }
            return;
        }
        let mut m = (**shared).clone();
        for &body in self.logic.objects() {
            let (mass, friction, size) =
                (draw(&mut self.rng, s.mass), draw(&mut self.rng, s.friction), draw(&mut self.rng, s.size));
            m.body_mass_mut()[body] *= mass * size.powi(3);
            for v in &mut m.body_inertia_mut()[body] {
                *v *= mass * size.powi(5);
            }
            let first = m.body_geomadr()[body] as usize;
            let n = m.body_geomnum()[body] as usize;
            for g in first..first + n {
                m.geom_friction_mut()[g][0] *= friction;
                for v in &mut m.geom_size_mut()[g] {
                    *v *= size;
                }
                m.geom_rbound_mut()[g] *= size;
                for v in &mut m.geom_aabb_mut()[g][3..] {
                    *v *= size;
                }
            }
        }
        // Appearance (only images see it): camera position and object colours.
        let j = s.camera_jitter;
        if j > 0.0 {
            for p in m.cam_pos_mut().iter_mut().flat_map(|c| c.iter_mut()) {
                *p += self.rng.random_range(-j..=j);
            }
        }
        let c = s.colour_jitter;
        if c > 0.0 {
            for &body in self.logic.objects() {
                let first = m.body_geomadr()[body] as usize;
                for g in first..first + m.body_geomnum()[body] as usize {
                    for v in &mut m.geom_rgba_mut()[g][..3] {
                        *v = (*v + self.rng.random_range(-c..=c)).clamp(0.0, 1.0);
                    }
                }
            }
        }
        self.model = Arc::new(m);
        self.sim.swap_model(self.model.clone());
        self.own_model = true;
    }

    fn observe(&mut self) {
        let s = &mut self.obs.state;
        let t = self.sim.tcp();
        for (o, v) in s[..3].iter_mut().zip(t) {
            *o = v as f32;
        }
        s[3] = self.sim.yaw() as f32;
        s[4] = self.sim.opening() as f32;
        self.logic.observe(&self.sim, &mut s[5..]);
        self.obs.step = self.step;
    }

    fn push(&mut self, distance: f64) -> Result<()> {
        let Some(adr) = self.logic.pushable() else { return Ok(()) };
        let pos = [self.sim.q(adr), self.sim.q(adr + 1), self.sim.q(adr + 2)];
        if dist(pos, self.sim.tcp()) < 0.06 || pos[2] > 0.04 {
            return Ok(()); // held, about to be, lifted or stacked: a push would be a teleport
        }
        let angle = self.rng.random_range(0.0..std::f64::consts::TAU);
        let q = self.sim.data.qpos_mut();
        q[adr] = (pos[0] + distance * angle.cos()).clamp(-0.3, 0.3);
        q[adr + 1] = (pos[1] + distance * angle.sin()).clamp(-0.3, 0.3);
        // The shoved object may sleep, and a sleeping body moved by a `qpos` edit neither wakes nor
        // meets what it was moved into: wake everything, as the shove would.
        self.sim.wake_all()
    }

    fn fail(&mut self) {
        self.done = true;
    }
}

impl Environment for BenchEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<()> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.randomize();
        self.sim.reset();
        self.logic.reset(&mut self.sim, &mut self.rng, &self.setting);
        self.push_at = self.setting.push.map(|p| {
            (self.rng.random_range(p.steps.0..=p.steps.1), self.rng.random_range(p.distance.0..=p.distance.1))
        });
        self.step = 0;
        self.done = false;
        self.observe();
        Ok(())
    }

    fn observation(&self) -> &Observation {
        &self.obs
    }

    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        if self.done {
            return Err(Error::config("episode", "stepped after it ended: call reset first"));
        }
        if action.len() != ACTION_DIM {
            self.fail();
            return Err(Error::Shape {
                what: format!("TempoBench action for task `{}`", self.task.def.id),
                expected: ACTION_DIM,
                got: action.len(),
                hint: "actions are [dx, dy, dz, dyaw, gripper]; the episode ended as a failure",
            });
        }
        if let Err(e) = check_finite("TempoBench action", action) {
            self.fail();
            return Err(e);
        }
        let mut a = [0f32; ACTION_DIM];
        a.copy_from_slice(action);
        if self.setting.action_noise > 0.0 && !self.nominal {
            for v in &mut a[..4] {
                *v += (self.setting.action_noise * crate::suite::normal(&mut self.rng)) as f32;
            }
        }
        let (gain, drift) = if self.nominal { (1.0, [0.0; 3]) } else { (self.gain, self.drift) };
        self.sim.act(&a, gain, drift);
        self.step += 1;
        if let Some((at, d)) = self.push_at
            && at == self.step
            && !self.nominal
        {
            self.push(d)?;
        }
        let success = self.logic.success(&self.sim);
        // A contact blow-up (an object crushed into a fixture) ends the episode as a failure.
        let unstable = self.sim.data.qvel().iter().any(|v| !v.is_finite() || v.abs() > MAX_SPEED);
        let failed = unstable || self.logic.failed(&self.sim);
        self.done = success || failed;
        self.observe();
        Ok(StepOutcome {
            reward: if success { 1.0 } else { 0.0 },
            done: self.done,
            success,
            stage: self.logic.stage(&self.sim),
        })
    }
}
