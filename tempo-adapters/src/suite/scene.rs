//! The MJCF scene: a table, a Cartesian arm with a parallel gripper, a camera, and a task's objects.
//!
//! The arm is a gantry: slide joints `x`, `y`, `z` and a hinge `yaw` carry the hand, whose two
//! fingers slide symmetrically (an equality couples them). Every joint has a position actuator; the
//! environment moves the actuators' targets by the action each step. Gravity is compensated on the
//! arm's bodies, as on a torque-controlled arm with gravity compensation.
//!
//! Objects at rest sleep (MuJoCo's `sleep` flag): a body whose island stays below MuJoCo's
//! `sleep_tolerance` (1e-3) for `mjMINAWAKE` (10) physics steps is frozen, its contacts and
//! constraint rows dropped, until an awake body touches it (the fingers reaching for it, a cube set
//! on it) or [`super::sim::Sim::wake_all`] runs. The arm, being actuated, never sleeps. A resting
//! cube then costs nothing instead of four contacts solved every step; what changes is that it
//! stays exactly still instead of creeping by micrometres (docs/TEMPOBENCH.md).

/// Physics time step (s).
pub const TIMESTEP: f64 = 0.005;
/// Physics steps per action: control at `1 / (TIMESTEP * SUBSTEPS)` = 40 Hz.
pub const SUBSTEPS: usize = 5;
/// Control period (s): one action every `TIMESTEP * SUBSTEPS`.
pub const CONTROL_DT: f64 = TIMESTEP * SUBSTEPS as f64;
/// Height of the hand body above the table at `z = 0` (the tool point hangs 0.045 below it).
pub const HAND_Z0: f64 = 0.25;
/// Tool point offset below the hand body.
pub const TCP_OFFSET: f64 = 0.045;
/// Joint limits of the arm: `x`, `y`, `z` (slides, m), `yaw` (rad), finger opening (m).
pub const LIMITS: [(f64, f64); 5] = [(-0.35, 0.35), (-0.35, 0.35), (-0.235, 0.2), (-1.6, 1.6), (0.0, 0.045)];

/// The scene of `task` with `objects` (MJCF bodies placed in the world body).
pub fn scene_xml(task: &str, objects: &str) -> String {
    format!(
        r#"<mujoco model="tempobench-{task}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="pyramidal" impratio="10"><flag sleep="enable"/></option>
  <visual><quality shadowsize="0" offsamples="0"/><global offwidth="64" offheight="64"/></visual>
  <default>
    <geom friction="1 0.01 0.001" condim="3"/>
    <default class="obj"><geom density="600" rgba="0.8 0.25 0.2 1"/></default>
    <default class="fixture"><geom rgba="0.5 0.55 0.6 1"/></default>
  </default>
  <worldbody>
    <light pos="0 -0.3 1.2" dir="0 0.25 -1"/>
    <geom name="table" type="box" pos="0 0 -0.025" size="0.5 0.5 0.025" rgba="0.75 0.68 0.58 1"/>
    <camera name="front" pos="0 -0.7 0.55" xyaxes="1 0 0 0 0.6 0.8"/>
    <body name="hand" pos="0 0 {HAND_Z0}" gravcomp="1">
      <joint name="x" type="slide" axis="1 0 0" range="{x0} {x1}" damping="50"/>
      <joint name="y" type="slide" axis="0 1 0" range="{y0} {y1}" damping="50"/>
      <joint name="z" type="slide" axis="0 0 1" range="{z0} {z1}" damping="50"/>
      <joint name="yaw" type="hinge" axis="0 0 1" range="{w0} {w1}" damping="1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.005 0.005 0.005"/>
      <geom name="palm" type="box" size="0.012 0.06 0.008" rgba="0.25 0.25 0.28 1"/>
      <site name="tcp" pos="0 0 -{TCP_OFFSET}" size="0.004" rgba="0 1 0 1"/>
      <body name="finger_l" gravcomp="1">
        <joint name="fl" type="slide" axis="0 1 0" range="{g0} {g1}" damping="2"/>
        <geom name="finger_l" type="box" size="0.009 0.005 0.028" pos="0 0.005 -0.036" mass="0.05" condim="4" friction="1.5 0.02 0.001" rgba="0.3 0.3 0.35 1"/>
      </body>
      <body name="finger_r" gravcomp="1">
        <joint name="fr" type="slide" axis="0 -1 0" range="{g0} {g1}" damping="2"/>
        <geom name="finger_r" type="box" size="0.009 0.005 0.028" pos="0 -0.005 -0.036" mass="0.05" condim="4" friction="1.5 0.02 0.001" rgba="0.3 0.3 0.35 1"/>
      </body>
    </body>
{objects}
  </worldbody>
  <contact><exclude body1="finger_l" body2="finger_r"/></contact>
  <equality><joint joint1="fl" joint2="fr" polycoef="0 1 0 0 0" solref="0.005 1"/></equality>
  <actuator>
    <position name="ax" joint="x" kp="900" ctrlrange="{x0} {x1}"/>
    <position name="ay" joint="y" kp="900" ctrlrange="{y0} {y1}"/>
    <position name="az" joint="z" kp="900" ctrlrange="{z0} {z1}"/>
    <position name="ayaw" joint="yaw" kp="20" ctrlrange="{w0} {w1}"/>
    <position name="agrip" joint="fl" kp="300" ctrlrange="{g0} {g1}" forcerange="-12 12"/>
  </actuator>
</mujoco>
"#,
        x0 = LIMITS[0].0,
        x1 = LIMITS[0].1,
        y0 = LIMITS[1].0,
        y1 = LIMITS[1].1,
        z0 = LIMITS[2].0,
        z1 = LIMITS[2].1,
        w0 = LIMITS[3].0,
        w1 = LIMITS[3].1,
        g0 = LIMITS[4].0,
        g1 = LIMITS[4].1,
    )
}
