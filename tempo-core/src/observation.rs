//! What an environment shows the model at one step.

use serde::{Deserialize, Serialize};

/// An RGB (or grey) image, row-major `height x width x channels`, one byte per value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Values per pixel (3 for RGB).
    pub channels: usize,
    /// `height * width * channels` bytes.
    pub data: Vec<u8>,
}

/// One observation: low-dimensional state, an optional image, the instruction and the step index.
///
/// Environments own one `Observation` and update it in place, so stepping allocates nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Low-dimensional state (proprioception, object poses), in environment units.
    pub state: Vec<f32>,
    /// Camera image, when the environment renders.
    pub image: Option<Image>,
    /// Natural-language instruction of the task.
    pub instruction: String,
    /// Task id (the key of per-task calibration).
    pub task: String,
    /// Actions executed so far in the episode (`u`).
    pub step: usize,
}

impl Observation {
    /// An observation with a state and no image.
    pub fn new(state: Vec<f32>, task: impl Into<String>, instruction: impl Into<String>) -> Self {
        Observation { state, image: None, instruction: instruction.into(), task: task.into(), step: 0 }
    }
}
