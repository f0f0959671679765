//! Offscreen 64x64 RGB images of TempoBench from the fixed `front` camera (feature `renderer`).
//!
//! MuJoCo renders headless through EGL (Mesa llvmpipe on a CPU-only machine). A renderer holds a GL
//! context and is not `Send`, so a [`Camera`] lives beside an environment, one per thread, rather
//! than inside it; [`RenderedEnv`] is an environment whose observations carry the frame, rendered
//! through a camera of the thread it runs on.

use std::cell::RefCell;
use std::collections::HashMap;
use std::collections::hash_map::Entry;

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use tempo_core::{EnvSpec, Environment, Error, Image, Observation, Result, StepOutcome};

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

thread_local! {
    /// This thread's cameras, one per task scene (a GL context cannot leave its thread).
    static CAMERAS: RefCell<HashMap<String, Camera>> = RefCell::new(HashMap::new());
}

/// A [`BenchEnv`] whose observations carry the `front` camera's 64x64 frame, for models that read
/// images.
///
/// The environment itself stays `Send`: the renderer is not, so each thread renders through a
/// camera of its own per task scene, made on first use and kept for the thread's lifetime.
pub struct RenderedEnv {
    env: BenchEnv,
    obs: Observation,
}

impl RenderedEnv {
    /// Wraps `env`; fails when this thread cannot open a renderer (no EGL driver).
    pub fn new(mut env: BenchEnv) -> Result<Self> {
        let obs = env.observation().clone();
        with_camera(&mut env, |_, _| Ok(()))?;
        Ok(RenderedEnv { env, obs })
    }

    fn capture(&mut self) -> Result<()> {
        let src = self.env.observation();
        self.obs.state.clone_from(&src.state);
        self.obs.instruction.clone_from(&src.instruction);
        self.obs.task.clone_from(&src.task);
        self.obs.step = src.step;
        self.obs.image = Some(render(&mut self.env)?);
        Ok(())
    }
}

/// The current frame of `env`, through this thread's camera for its task (made on first use).
pub fn render(env: &mut BenchEnv) -> Result<Image> {
    with_camera(env, Camera::capture)
}

/// Runs `f` with this thread's camera for `env`'s task, making it on first use.
fn with_camera<T>(env: &mut BenchEnv, f: impl FnOnce(&mut Camera, &mut BenchEnv) -> Result<T>) -> Result<T> {
    CAMERAS.with(|cameras| {
        let mut cameras = cameras.borrow_mut();
        let task = &env.spec().task;
        let key = format!("{}/{}", task.task, task.setting);
        let camera = match cameras.entry(key) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(Camera::new(env)?),
        };
        f(camera, env)
    })
}

impl Environment for RenderedEnv {
    fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }

    fn reset(&mut self, seed: u64) -> Result<()> {
        self.env.reset(seed)?;
        self.capture()
    }

    fn observation(&self) -> &Observation {
        &self.obs
    }

    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        let outcome = self.env.step(action)?;
        self.capture()?;
        Ok(outcome)
    }
}
