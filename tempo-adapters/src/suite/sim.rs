//! One simulation: MuJoCo data over a shared model, the arm's actuation and state readers.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use tempo_core::{Error, Result};

use super::scene::{LIMITS, SUBSTEPS};

/// Largest tool-point displacement per action and unit of `dx, dy, dz` (m).
pub const POS_STEP: f64 = 0.012;
/// Largest yaw change per action (rad).
pub const YAW_STEP: f64 = 0.1;

/// The arm's home target: centred, 0.15 m above the table top, gripper open.
const HOME: [f64; 5] = [0.0, 0.0, -0.06, 0.0, 0.045];

/// MuJoCo data plus the handles the suite needs.
pub struct Sim {
    pub(crate) data: MjData<Arc<MjModel>>,
    tcp: usize,
    arm_q: [usize; 5],
    /// qpos address of the right finger, coupled to the left one by an equality.
    finger_r: usize,
    /// Actuator targets: `x, y, z, yaw, finger opening`.
    pub(crate) target: [f64; 5],
}

fn missing(what: &str, name: &str) -> Error {
    Error::config(
        "tempobench scene",
        format!("has no {what} named `{name}` (the task's MJCF is inconsistent)"),
    )
}

impl Sim {
    /// Data for `model`, at the home pose.
    pub fn new(model: Arc<MjModel>) -> Result<Self> {
        super::warnings::install();
        let tcp = model.name_to_id(MjtObjBase::mjOBJ_SITE, "tcp").ok_or_else(|| missing("site", "tcp"))?;
        let mut arm_q = [0; 5];
        for (slot, name) in arm_q.iter_mut().zip(["x", "y", "z", "yaw", "fl"]) {
            *slot = joint_qpos(&model, name)?;
        }
        let finger_r = joint_qpos(&model, "fr")?;
        let data = MjData::new(model);
        let mut sim = Sim { data, tcp, arm_q, finger_r, target: HOME };
        sim.reset();
        Ok(sim)
    }

    /// Back to the initial state with the arm at home.
    pub fn reset(&mut self) {
        self.data.reset();
        self.target = HOME;
        for (i, &adr) in self.arm_q.iter().enumerate() {
            self.data.qpos_mut()[adr] = HOME[i];
        }
        self.data.qpos_mut()[self.finger_r] = HOME[4];
        self.data.ctrl_mut().copy_from_slice(&HOME);
        self.data.forward();
    }

    /// Puts back a full physics state (`mjSTATE_INTEGRATION`) with every body awake, as a fresh
    /// episode starts: MuJoCo's sleep is no part of that state, so the data is reset first, and
    /// the state restored is the same whatever slept before.
    pub fn set_state(&mut self, state: &[f64]) -> Result<()> {
        self.data.reset();
        self.data
            .set_state(state, MjtState::mjSTATE_INTEGRATION as u32)
            .map_err(|e| Error::backend("mujoco", e))?;
        self.data.forward();
        Ok(())
    }

    /// Wakes every sleeping body (after `qpos` was edited: MuJoCo does not wake a body its edit
    /// moved), keeping the physics state and the actuator targets.
    pub fn wake_all(&mut self) -> Result<()> {
        let state = self.data.state(MjtState::mjSTATE_INTEGRATION as u32);
        self.set_state(&state)
    }

    /// Swaps in another model of the same layout (a randomised copy).
    pub fn swap_model(&mut self, model: Arc<MjModel>) {
        self.data.swap_model(model);
    }

    /// The model in use.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Applies one action (`dx, dy, dz, dyaw` in [-1, 1] scaled by `gain`, gripper in [-1 closed, 1
    /// open]) to the actuator targets, adds the actuators' `drift` (m per step), and advances the
    /// physics by one control period.
    pub fn act(&mut self, a: &[f32; 5], gain: f64, drift: [f64; 3]) {
        let c = |v: f32| (v as f64).clamp(-1.0, 1.0);
        for ((t, v), d) in self.target[..3].iter_mut().zip(a).zip(drift) {
            *t += c(*v) * POS_STEP * gain + d;
        }
        self.target[3] += c(a[3]) * YAW_STEP * gain;
        self.target[4] = 0.5 * (c(a[4]) + 1.0) * LIMITS[4].1;
        for (t, (lo, hi)) in self.target.iter_mut().zip(LIMITS) {
            *t = t.clamp(lo, hi);
        }
        self.data.ctrl_mut().copy_from_slice(&self.target);
        for _ in 0..SUBSTEPS {
            self.data.step();
        }
    }

    /// Tool point (between the fingertips).
    pub fn tcp(&self) -> [f64; 3] {
        self.data.site_xpos()[self.tcp]
    }

    /// Where the tool point is commanded to be.
    pub fn tcp_target(&self) -> [f64; 3] {
        let home_tcp = super::scene::HAND_Z0 - super::scene::TCP_OFFSET;
        [self.target[0], self.target[1], home_tcp + self.target[2]]
    }

    /// Hand yaw (rad).
    pub fn yaw(&self) -> f64 {
        self.data.qpos()[self.arm_q[3]]
    }

    /// Finger opening (m, 0 = closed).
    pub fn opening(&self) -> f64 {
        self.data.qpos()[self.arm_q[4]]
    }

    /// Position of body `id`.
    pub fn body_pos(&self, id: usize) -> [f64; 3] {
        self.data.xpos()[id]
    }

    /// Yaw of body `id` about the vertical.
    pub fn body_yaw(&self, id: usize) -> f64 {
        let [w, x, y, z] = self.data.xquat()[id];
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// Places a free body (its joint's qpos address `adr`) at `pos` with `yaw`, at rest.
    pub fn place_free(&mut self, adr: usize, pos: [f64; 3], yaw: f64) {
        let q = self.data.qpos_mut();
        q[adr..adr + 3].copy_from_slice(&pos);
        q[adr + 3..adr + 7].copy_from_slice(&[(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]);
    }

    /// Recomputes positions after `qpos` was edited.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// `qpos[adr]`.
    pub fn q(&self, adr: usize) -> f64 {
        self.data.qpos()[adr]
    }
}

/// The qpos address of joint `name`.
pub fn joint_qpos(model: &MjModel, name: &str) -> Result<usize> {
    let id = model.name_to_id(MjtObjBase::mjOBJ_JOINT, name).ok_or_else(|| missing("joint", name))?;
    Ok(model.jnt_qposadr()[id] as usize)
}

/// The id of body `name`.
pub fn body_id(model: &MjModel, name: &str) -> Result<usize> {
    model.name_to_id(MjtObjBase::mjOBJ_BODY, name).ok_or_else(|| missing("body", name))
}

/// The id of site `name`.
pub fn site_id(model: &MjModel, name: &str) -> Result<usize> {
    model.name_to_id(MjtObjBase::mjOBJ_SITE, name).ok_or_else(|| missing("site", name))
}

/// Distance between two points.
pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Horizontal distance between two points.
pub fn dist_xy(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
