//! The reference a benchmark divides TempoBench's throughput by: MuJoCo's own `mj_step` on a fixed,
//! contact-free scene, called in a bare loop. Its rate moves with the machine and not with
//! TempoBench, so `reach`'s steps/s over it says whether our code got slower, on any machine.
//!
//! The scene is TempoBench's gantry arm as it was when the reference was introduced (slide joints
//! `x`, `y`, `z`, a hinge `yaw`, two coupled fingers, position actuators, the same time step and
//! integrator), written out here once and never changed with the suite's scene, with contacts
//! disabled and no objects.

use std::sync::Arc;
use std::time::Instant;

use mujoco_rs::prelude::*;
use tempo_core::{Error, Result};

/// The reference scene's MJCF (fixed; see the module documentation).
const XML: &str = r#"<mujoco model="tempobench-reference">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="pyramidal" impratio="10">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <geom name="table" type="box" pos="0 0 -0.025" size="0.5 0.5 0.025"/>
    <body name="hand" pos="0 0 0.25" gravcomp="1">
      <joint name="x" type="slide" axis="1 0 0" range="-0.35 0.35" damping="50"/>
      <joint name="y" type="slide" axis="0 1 0" range="-0.35 0.35" damping="50"/>
      <joint name="z" type="slide" axis="0 0 1" range="-0.235 0.2" damping="50"/>
      <joint name="yaw" type="hinge" axis="0 0 1" range="-1.6 1.6" damping="1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.005 0.005 0.005"/>
      <geom name="palm" type="box" size="0.012 0.06 0.008"/>
      <body name="finger_l" gravcomp="1">
        <joint name="fl" type="slide" axis="0 1 0" range="0 0.045" damping="2"/>
        <geom type="box" size="0.009 0.005 0.028" pos="0 0.005 -0.036" mass="0.05"/>
      </body>
      <body name="finger_r" gravcomp="1">
        <joint name="fr" type="slide" axis="0 -1 0" range="0 0.045" damping="2"/>
        <geom type="box" size="0.009 0.005 0.028" pos="0 -0.005 -0.036" mass="0.05"/>
      </body>
    </body>
  </worldbody>
  <equality><joint joint1="fl" joint2="fr" polycoef="0 1 0 0 0" solref="0.005 1"/></equality>
  <actuator>
    <position joint="x" kp="900" ctrlrange="-0.35 0.35"/>
    <position joint="y" kp="900" ctrlrange="-0.35 0.35"/>
    <position joint="z" kp="900" ctrlrange="-0.235 0.2"/>
    <position joint="yaw" kp="20" ctrlrange="-1.6 1.6"/>
    <position joint="fl" kp="300" ctrlrange="0 0.045" forcerange="-12 12"/>
  </actuator>
</mujoco>
"#;

/// Physics steps between two changes of the actuator targets (one TempoBench control period).
pub const STEPS_PER_CONTROL: usize = 5;

/// The reference scene, ready to step.
pub struct ReferenceScene {
    data: MjData<Arc<MjModel>>,
    tick: usize,
}

impl ReferenceScene {
    /// Compiles the scene.
    pub fn new() -> Result<Self> {
        let model = MjModel::from_xml_string(XML).map_err(|e| Error::backend("mujoco", e))?;
        Ok(ReferenceScene { data: MjData::new(Arc::new(model)), tick: 0 })
    }

    /// Runs `steps` bare `mj_step` calls, moving the actuator targets along a slow figure every
    /// [`STEPS_PER_CONTROL`] of them, and returns physics steps per second.
    pub fn mj_steps_per_s(&mut self, steps: usize) -> f64 {
        let start = Instant::now();
        for i in 0..steps {
            if i % STEPS_PER_CONTROL == 0 {
                self.tick += 1;
                let t = self.tick as f64 * 0.025;
                let ctrl =
                    [0.2 * t.sin(), 0.2 * (0.7 * t).cos(), -0.1 + 0.08 * (0.3 * t).sin(), t.sin(), 0.02];
                self.data.ctrl_mut().copy_from_slice(&ctrl);
            }
            self.data.step();
        }
        steps as f64 / start.elapsed().as_secs_f64()
    }

    /// Contacts in the scene now (always 0: contacts are disabled).
    pub fn ncon(&self) -> usize {
        self.data.ncon().max(0) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_scene_steps_without_contacts() {
        let mut r = ReferenceScene::new().unwrap();
        assert!(r.mj_steps_per_s(50) > 0.0);
        assert_eq!(r.ncon(), 0);
        assert!(r.data.qpos().iter().all(|v| v.is_finite()));
    }
}
