//! The arithmetic of switching chunks: alignment by step index, the blend's weights and the
//! monitor's trend toward the replan threshold.

use serde::{Deserialize, Serialize};

/// The index of a chunk predicted at step `s0` that the robot uses first when it arrives at step
/// `s1`: `s1 - s0` (the actions for the steps already executed are skipped). `None` when the robot
/// has passed the chunk's last step.
///
/// # Panics
/// When `s1 < s0` (a chunk cannot arrive before it was asked for).
pub fn align_index(s0: usize, s1: usize, horizon: usize) -> Option<usize> {
    assert!(s1 >= s0, "a chunk asked at step {s0} cannot arrive at step {s1}");
    let a = s1 - s0;
    (a < horizon).then_some(a)
}

/// How a new chunk's weight rises over a blend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlendShape {
    /// `x = (j + 1) / (len + 1)`: a straight ramp, whose slope jumps at both ends.
    #[default]
    Linear,
    /// `6x^5 - 15x^4 + 10x^3` of the same `x` (smootherstep): its first and second derivatives
    /// vanish at both ends, so the blend adds less to the third difference of the actions (jerk).
    Smooth,
}

impl BlendShape {
    /// The name the command line and TOML use.
    pub fn name(self) -> &'static str {
        match self {
            BlendShape::Linear => "linear",
            BlendShape::Smooth => "smooth",
        }
    }
}

impl std::str::FromStr for BlendShape {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "linear" => Ok(BlendShape::Linear),
            "smooth" => Ok(BlendShape::Smooth),
            other => Err(format!("unknown blend shape `{other}`: pick linear or smooth")),
        }
    }
}

/// The new chunk's weight in blend step `j` (0-based) of a blend over `len` actions, at
/// `x = (j + 1) / (len + 1)`, which starts past the old action and ends before the new: `x` itself
/// ([`BlendShape::Linear`]) or its smootherstep ([`BlendShape::Smooth`]).
pub fn blend_weight(j: usize, len: usize, shape: BlendShape) -> f32 {
    let x = (j + 1) as f64 / (len + 1) as f64;
    let w = match shape {
        BlendShape::Linear => x,
        BlendShape::Smooth => x * x * x * (x * (6.0 * x - 15.0) + 10.0),
    };
    w as f32
}

/// The least-squares slope of the ratio per step over `points` `(u, ratio)`; `None` with fewer
/// than two distinct steps.
pub fn ratio_slope(points: &[(usize, f32)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mu = points.iter().map(|p| p.0 as f64).sum::<f64>() / n;
    let mr = points.iter().map(|p| f64::from(p.1)).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 as f64 - mu).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 as f64 - mu) * (f64::from(p.1) - mr)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Whether the ratio trends toward the replan threshold: the last ratio of `points` plus the
/// slope over them, extrapolated to step `at` (the next decision), falls below `threshold`.
pub fn trends_below(points: &[(usize, f32)], at: usize, threshold: f32) -> bool {
    match (ratio_slope(points), points.last()) {
        (Some(slope), Some(&(u, r))) => f64::from(r) + slope * (at as f64 - u as f64) < f64::from(threshold),
        _ => false,
    }
}

/// The step at which to start a call whose answer should be there by step `due`, with a call
/// taking `latency` ticks and `margin` ticks to spare; never before `now`.
pub fn start_step(now: usize, due: usize, latency: usize, margin: usize) -> usize {
    due.saturating_sub(latency + margin).max(now)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_is_used_from_the_step_the_robot_reached() {
        // Predicted at step 10, arrived at 13: actions 0..3 were for steps already taken.
        assert_eq!(align_index(10, 13, 32), Some(3));
        assert_eq!(align_index(10, 10, 32), Some(0));
        assert_eq!(align_index(10, 41, 32), Some(31));
        assert_eq!(align_index(10, 42, 32), None);
    }

    #[test]
    fn blend_weights_ramp_linearly_inside_the_overlap() {
        let w: Vec<f32> = (0..3).map(|j| blend_weight(j, 3, BlendShape::Linear)).collect();
        assert_eq!(w, [0.25, 0.5, 0.75]);
        assert_eq!(blend_weight(0, 1, BlendShape::Linear), 0.5);
    }

    #[test]
    fn smooth_blend_weights_follow_smootherstep() {
        // x = 1/4: 6/1024 - 15/256 + 10/64 = 0.103515625; x = 1/2: 0.5; x = 3/4: 1 - 0.103515625.
        let w: Vec<f32> = (0..3).map(|j| blend_weight(j, 3, BlendShape::Smooth)).collect();
        assert_eq!(w, [0.103_515_625, 0.5, 0.896_484_4]);
        // Flatter than the linear ramp at both ends, symmetric about the middle.
        let lin = blend_weight(0, 6, BlendShape::Linear);
        assert!(blend_weight(0, 6, BlendShape::Smooth) < lin);
        let (a, b) = (blend_weight(1, 6, BlendShape::Smooth), blend_weight(4, 6, BlendShape::Smooth));
        assert!((a + b - 1.0).abs() < 1e-6);
        assert_eq!(serde_json::to_string(&BlendShape::Smooth).unwrap(), "\"smooth\"");
        assert_eq!(BlendShape::default(), BlendShape::Linear);
        assert_eq!("smooth".parse::<BlendShape>(), Ok(BlendShape::Smooth));
        assert_eq!(BlendShape::Linear.name().parse::<BlendShape>(), Ok(BlendShape::Linear));
        assert!("cubic".parse::<BlendShape>().unwrap_err().contains("pick linear or smooth"));
    }

    #[test]
    fn the_trend_extrapolates_the_slope_to_the_next_decision() {
        // Ratios 1.5 at step 10 and 1.2 at step 20: -0.03 per step; 10 steps on: 0.9 < 1.
        let falling = [(10, 1.5f32), (20, 1.2)];
        assert!((ratio_slope(&falling).unwrap() + 0.03).abs() < 1e-6);
        assert!(trends_below(&falling, 30, 1.0));
        assert!(!trends_below(&falling, 25, 1.0), "1.2 - 0.15 = 1.05 stays above");
        // 1.5 then 1.4: 1.3 at the next decision.
        assert!(!trends_below(&[(10, 1.5), (20, 1.4)], 30, 1.0));
        // Least squares over three: 2.0, 1.0, 1.5 at 0, 10, 20 -> slope -0.025.
        assert!((ratio_slope(&[(0, 2.0), (10, 1.0), (20, 1.5)]).unwrap() + 0.025).abs() < 1e-9);
        assert!(!trends_below(&[(10, 0.5)], 20, 1.0), "one point has no trend");
        assert_eq!(ratio_slope(&[(10, 1.0), (10, 2.0)]), None);
    }

    #[test]
    fn a_call_starts_its_latency_and_margin_before_it_is_due() {
        assert_eq!(start_step(20, 30, 8, 1), 21);
        assert_eq!(start_step(20, 30, 2, 0), 28);
        assert_eq!(start_step(20, 30, 12, 0), 20, "never in the past");
    }
}
