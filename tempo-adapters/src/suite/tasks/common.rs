//! Pieces several tasks share: cubes, bins and the stage labels of carrying tasks.

use mujoco_rs::prelude::MjModel;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use crate::suite::expert::holding;
use crate::suite::sim::{Sim, body_id, dist_xy, joint_qpos};

/// A uniform draw in `[-r, r]`.
pub fn uniform(rng: &mut ChaCha8Rng, r: f64) -> f64 {
    if r == 0.0 { 0.0 } else { rng.random_range(-r..=r) }
}

/// A free cube (half-size 0.02 before randomisation).
#[derive(Debug, Clone, Copy)]
pub struct Cube {
    /// Body id.
    pub body: usize,
    /// Free joint qpos address.
    pub qpos: usize,
    geom: usize,
}

impl Cube {
    /// The MJCF of a cube called `name` at `xy`.
    pub fn xml(name: &str, xy: [f64; 2], rgba: &str) -> String {
        format!(
            r#"    <body name="{name}" pos="{} {} 0.02"><freejoint name="{name}"/><geom name="{name}" class="obj" type="box" size="0.02 0.02 0.02" rgba="{rgba}"/></body>"#,
            xy[0], xy[1]
        )
    }

    /// Binds the cube called `name`.
    pub fn bind(model: &MjModel, name: &str) -> Result<Self> {
        let body = body_id(model, name)?;
        Ok(Cube { body, qpos: joint_qpos(model, name)?, geom: model.body_geomadr()[body] as usize })
    }

    /// Half-size (after randomisation).
    pub fn half(&self, sim: &Sim) -> f64 {
        sim.model().geom_size()[self.geom][2]
    }

    /// Centre.
    pub fn pos(&self, sim: &Sim) -> [f64; 3] {
        sim.body_pos(self.body)
    }

    /// Yaw.
    pub fn yaw(&self, sim: &Sim) -> f64 {
        sim.body_yaw(self.body)
    }

    /// Puts it on the table at `xy` with `yaw`.
    pub fn place(&self, sim: &mut Sim, xy: [f64; 2], yaw: f64) {
        let half = self.half(sim);
        sim.place_free(self.qpos, [xy[0], xy[1], half], yaw);
    }

    /// Whether it is between the closed fingers.
    pub fn held(&self, sim: &Sim) -> bool {
        holding(sim, self.pos(sim), self.half(sim))
    }

    /// Whether it fell off the table.
    pub fn fell(&self, sim: &Sim) -> bool {
        self.pos(sim)[2] < -0.05
    }

    /// Position and yaw into `out[..4]`.
    pub fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let p = self.pos(sim);
        out[..3].copy_from_slice(&p.map(|v| v as f32));
        out[3] = self.yaw(sim) as f32;
    }
}

/// Stages of carrying `cube` to `goal`: `grasp` and `place` are hard, `transport` and `carry` easy.
pub fn carry_stage(sim: &Sim, cube: &Cube, goal: [f64; 3]) -> Stage {
    let c = cube.pos(sim);
    let t = sim.tcp();
    if cube.held(sim) {
        if dist_xy(c, goal) < 0.05 { Stage::hard("place") } else { Stage::easy("carry") }
    } else if dist_xy(t, c) < 0.05 && t[2] < c[2] + 0.06 && dist_xy(c, goal) >= 0.05 {
        Stage::hard("grasp")
    } else if dist_xy(c, goal) < 0.05 && dist_xy(t, c) < 0.06 {
        Stage::hard("place")
    } else {
        Stage::easy("transport")
    }
}

/// The MJCF of an open bin (a mocap body called `bin`, the scene's first) at `xy`, of inner
/// half-width `inner` and wall height `wall`.
pub fn bin_xml(xy: [f64; 2], inner: f64, wall: f64) -> String {
    format!(
        r#"    <body name="bin" mocap="true" pos="{} {} 0">
      <geom class="fixture" type="box" size="{o} 0.005 {h}" pos="0 {w} {h}"/>
      <geom class="fixture" type="box" size="{o} 0.005 {h}" pos="0 -{w} {h}"/>
      <geom class="fixture" type="box" size="0.005 {i} {h}" pos="{w} 0 {h}"/>
      <geom class="fixture" type="box" size="0.005 {i} {h}" pos="-{w} 0 {h}"/>
    </body>"#,
        xy[0],
        xy[1],
        o = inner + 0.01,
        h = wall / 2.0,
        w = inner + 0.005,
        i = inner,
    )
}

/// Whether `cube` lies released in the bin of [`bin_xml`] centred at `bin`.
pub fn in_bin(sim: &Sim, cube: &Cube, bin: [f64; 3], inner: f64, wall: f64) -> bool {
    let p = cube.pos(sim);
    let m = inner - 0.5 * cube.half(sim);
    (p[0] - bin[0]).abs() < m && (p[1] - bin[1]).abs() < m && p[2] < wall && !cube.held(sim)
}
