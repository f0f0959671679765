//! Offscreen 64x64 RGB images of TempoBench from the fixed `front` camera (feature `renderer`).
//!
//! MuJoCo renders headless through EGL (Mesa llvmpipe on a CPU-only machine). A renderer holds a GL
//! context and is not `Send`, so it lives beside an environment, one per thread, rather than
//! inside it.

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use tempo_core::{Error, Image, Result};

use super::env::BenchEnv;

/// Image side in pixels.
pub const SIZE: usize = 64;

/// Renders a [`BenchEnv`].
pub struct Camera {
    renderer: MjRenderer,
}

fn render_error(e: impl std::error::Error + Send + Sync + 'static) -> Error {
    Error::backend("mujoco renderer (EGL)", e)
}

impl Camera {
    /// A 64x64 RGB camera for `env`'s scene.
    pub fn new(env: &BenchEnv) -> Result<Self> {
        let model = env.sim.model();
        let id = model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, "front")
            .ok_or_else(|| Error::config("tempobench scene", "has no camera named `front`"))?;
        let renderer = MjRenderer::builder()
            .width(SIZE as u32)
            .height(SIZE as u32)
            .camera(MjvCamera::new_fixed(id))
            .build(model)
            .map_err(render_error)?;
        Ok(Camera { renderer })
    }

    /// The current frame.
    pub fn capture(&mut self, env: &mut BenchEnv) -> Result<Image> {
        self.renderer.sync_data(&mut env.sim.data).map_err(render_error)?;
        self.renderer.render().map_err(render_error)?;
        let rgb =
            self.renderer.rgb_flat().ok_or_else(|| Error::config("renderer", "RGB rendering is off"))?;
        Ok(Image { width: SIZE, height: SIZE, channels: 3, data: rgb.to_vec() })
    }
}
