//! A cabinet with a drawer that slides out towards the robot (`open_drawer`, `drawer_stow`).

use mujoco_rs::prelude::MjModel;
use tempo_core::{Result, Stage};

use crate::suite::sim::{Sim, body_id, dist, joint_qpos, site_id};

/// Gripper command that opens the fingers 0.018 m: wide enough for the handle, narrow enough to
/// clear the drawer front.
pub const PARTIAL: f32 = 2.0 * (0.018 / 0.045) - 1.0;

/// The drawer of a cabinet (a mocap body, the scene's first) and its handle.
#[derive(Debug, Clone, Copy)]
pub struct Cabinet {
    /// Body id of the drawer.
    pub drawer: usize,
    joint: usize,
    handle: usize,
}

impl Cabinet {
    /// The MJCF of the cabinet at `xy`, with a lid over all but the front 4 cm of the drawer where
    /// `lid` is set.
    pub fn xml(xy: [f64; 2], lid: bool) -> String {
        let lid = if lid {
            "\n      <geom class=\"fixture\" type=\"box\" size=\"0.11 0.085 0.005\" pos=\"0 0.025 0.105\"/>"
        } else {
            ""
        };
        format!(
            r#"    <body name="cabinet" mocap="true" pos="{} {} 0">
      <geom class="fixture" type="box" size="0.1 0.01 0.05" pos="0 0.1 0.05"/>
      <geom class="fixture" type="box" size="0.01 0.1 0.05" pos="-0.1 0 0.05"/>
      <geom class="fixture" type="box" size="0.01 0.1 0.05" pos="0.1 0 0.05"/>{lid}
      <body name="drawer" pos="0 0 0.005">
        <joint name="drawer" type="slide" axis="0 -1 0" range="0 0.16" damping="8"/>
        <geom type="box" size="0.085 0.09 0.004" pos="0 0 0.004" rgba="0.6 0.45 0.3 1" mass="0.3"/>
        <geom type="box" size="0.088 0.004 0.035" pos="0 -0.094 0.035" rgba="0.6 0.45 0.3 1" mass="0.1"/>
        <geom type="box" size="0.005 0.016 0.004" pos="-0.035 -0.112 0.045" rgba="0.3 0.3 0.3 1" mass="0.01"/>
        <geom type="box" size="0.005 0.016 0.004" pos="0.035 -0.112 0.045" rgba="0.3 0.3 0.3 1" mass="0.01"/>
        <geom name="handle" type="capsule" size="0.006 0.035" pos="0 -0.13 0.045" euler="0 1.5708 0" rgba="0.2 0.2 0.2 1" mass="0.02"/>
        <site name="handle" pos="0 -0.13 0.045" size="0.004"/>
      </body>
    </body>"#,
            xy[0], xy[1]
        )
    }

    /// Binds the drawer, its joint and its handle.
    pub fn bind(model: &MjModel) -> Result<Self> {
        Ok(Cabinet {
            drawer: body_id(model, "drawer")?,
            joint: joint_qpos(model, "drawer")?,
            handle: site_id(model, "handle")?,
        })
    }

    /// How far the drawer is open (m).
    pub fn opening(&self, sim: &Sim) -> f64 {
        sim.q(self.joint)
    }

    /// The handle's position.
    pub fn handle(&self, sim: &Sim) -> [f64; 3] {
        sim.data.site_xpos()[self.handle]
    }

    /// Whether the closed fingers hold the handle.
    pub fn holds_handle(&self, sim: &Sim) -> bool {
        dist(sim.tcp(), self.handle(sim)) < 0.02 && sim.opening() < 0.012
    }

    /// Stages of working the handle: `work` (hard) while it is held, `grasp` (hard) near it,
    /// `transport` (easy) otherwise.
    pub fn handle_stage(&self, sim: &Sim, work: &'static str) -> Stage {
        if self.holds_handle(sim) {
            Stage::hard(work)
        } else if dist(sim.tcp(), self.handle(sim)) < 0.05 {
            Stage::hard("grasp")
        } else {
            Stage::easy("transport")
        }
    }
}
