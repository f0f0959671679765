//! Evaluation settings: every knob of initial-pose noise and domain randomisation, seeded.

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

/// A uniform range `[lo, hi]` a factor is drawn from.
pub type Range = (f64, f64);

/// The mid-episode disturbance: the task's main object is shoved sideways once, at a random step,
/// when the gripper is not holding it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Push {
    /// Steps in which the push may happen (uniform).
    pub steps: (usize, usize),
    /// Distance the object is moved (m, uniform).
    pub distance: Range,
}

/// One setting (`clean` or `randomized`, as RoboTwin has, or your own).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setting {
    /// Name reported beside results.
    pub name: String,
    /// Multiplies each task's object placement ranges (1 = the task's full range).
    pub pose_range: f64,
    /// Object yaw range (+- rad).
    pub yaw_range: f64,
    /// Object mass factor.
    pub mass: Range,
    /// Object friction factor.
    pub friction: Range,
    /// Object size factor (box and cylinder objects).
    pub size: Range,
    /// Actuator gain factor (scales the commanded displacement per action).
    pub gain: Range,
    /// Std-dev of Gaussian noise added to every action (action units).
    pub action_noise: f64,
    /// Speed (m per step) of the actuators' drift: the position targets creep in a random direction
    /// drawn per episode, at 0.5 to 1 times this speed.
    pub drift: f64,
    /// The mid-episode push, if any.
    pub push: Option<Push>,
    /// Camera position jitter (+- m) for rendered images.
    pub camera_jitter: f64,
    /// Colour jitter (+- per channel, 0..1) of objects for rendered images.
    pub colour_jitter: f32,
}

impl Setting {
    /// Small initial-pose noise and a little action noise (the execution noise of a real arm),
    /// nothing else.
    pub fn clean() -> Self {
        Setting {
            name: "clean".into(),
            pose_range: 0.35,
            yaw_range: 0.1,
            mass: (1.0, 1.0),
            friction: (1.0, 1.0),
            size: (1.0, 1.0),
            gain: (1.0, 1.0),
            action_noise: 0.02,
            drift: 0.0004,
            push: None,
            camera_jitter: 0.0,
            colour_jitter: 0.0,
        }
    }

    /// Wider initial poses, object mass / friction / size, actuator gain and action noise, camera and
    /// colour jitter for images, and one push on the object mid-episode.
    pub fn randomized() -> Self {
        Setting {
            name: "randomized".into(),
            pose_range: 1.0,
            yaw_range: 0.5,
            mass: (0.6, 1.6),
            friction: (0.7, 1.3),
            size: (0.9, 1.1),
            gain: (0.85, 1.15),
            action_noise: 0.05,
            drift: 0.001,
            push: Some(Push { steps: (8, 40), distance: (0.02, 0.04) }),
            camera_jitter: 0.02,
            colour_jitter: 0.15,
        }
    }

    /// The names [`Setting::named`] knows.
    pub const NAMES: [&'static str; 2] = ["clean", "randomized"];

    /// The built-in setting called `name`.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "clean" => Ok(Self::clean()),
            "randomized" => Ok(Self::randomized()),
            _ => Err(Error::config(
                "setting",
                format!("`{name}` is unknown; valid settings: {}", Self::NAMES.join(", ")),
            )),
        }
    }

    /// Checks every range.
    pub fn validate(&self) -> Result<()> {
        let range = |field: &str, (lo, hi): Range| {
            if lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi {
                Ok(())
            } else {
                Err(Error::config(format!("setting.{field}"), format!("= ({lo}, {hi}): need 0 < lo <= hi")))
            }
        };
        range("mass", self.mass)?;
        range("friction", self.friction)?;
        range("size", self.size)?;
        range("gain", self.gain)?;
        let nonneg = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::config(format!("setting.{field}"), format!("= {v}: must be >= 0")))
            }
        };
        nonneg("pose_range", self.pose_range)?;
        nonneg("yaw_range", self.yaw_range)?;
        nonneg("action_noise", self.action_noise)?;
        nonneg("drift", self.drift)?;
        nonneg("camera_jitter", self.camera_jitter)?;
        if let Some(p) = &self.push
            && (p.steps.0 > p.steps.1 || p.distance.0 > p.distance.1 || p.distance.0 < 0.0)
        {
            return Err(Error::config(
                "setting.push",
                "needs steps.0 <= steps.1 and 0 <= distance.0 <= distance.1",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_validation() {
        assert_eq!(Setting::named("clean").unwrap(), Setting::clean());
        let err = Setting::named("hard").unwrap_err().to_string();
        assert!(err.contains("clean, randomized"), "{err}");
        assert!(Setting::randomized().validate().is_ok());
        let bad = Setting { mass: (2.0, 1.0), ..Setting::clean() };
        assert!(bad.validate().unwrap_err().to_string().contains("setting.mass"));
    }
}
