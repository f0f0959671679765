//! The toy task's geometry, nominal dynamics and true progress.

use serde::{Deserialize, Serialize};

use crate::environment::Stage;

/// Which toy task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToyTask {
    /// A wide gap: mostly free-space travel (a short, easy task).
    Traverse,
    /// A narrow gap: the thread stage is precision-critical (a hard task).
    Thread,
}

impl ToyTask {
    /// Task id.
    pub fn id(self) -> &'static str {
        match self {
            ToyTask::Traverse => "traverse",
            ToyTask::Thread => "thread",
        }
    }

    /// Instruction.
    pub fn instruction(self) -> &'static str {
        match self {
            ToyTask::Traverse => "move the point through the wide gap to the goal",
            ToyTask::Thread => "thread the point through the narrow gap to the goal",
        }
    }
}

/// Every knob of the toy: task geometry and setting noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToyParams {
    /// Half-width of the gap.
    pub gap_half: f32,
    /// Std-dev of the initial position.
    pub init_noise: f32,
    /// Range (+-) of the gap's vertical position.
    pub gap_jitter: f32,
    /// Std-dev of the per-step process noise.
    pub process_noise: f32,
    /// Std-dev of the observation noise on position and gap position.
    pub obs_noise: f32,
    /// Size of one push at a random step (0: none).
    pub push: f32,
    /// Per-step bias of the mock WAM's plan in free space.
    pub drift_easy: f32,
    /// Per-step bias of the mock WAM's plan near the wall.
    pub drift_hard: f32,
}

impl ToyParams {
    /// The preset of `task` in `setting` (`clean` or `randomized`; anything else is `randomized`).
    pub fn preset(task: ToyTask, setting: &str) -> Self {
        let gap_half = match task {
            ToyTask::Traverse => 0.2,
            ToyTask::Thread => 0.06,
        };
        let (drift_easy, drift_hard) = (0.001, 0.004);
        if setting == "clean" {
            ToyParams {
                gap_half,
                init_noise: 0.02,
                gap_jitter: 0.05,
                process_noise: 0.001,
                obs_noise: 0.002,
                push: 0.0,
                drift_easy,
                drift_hard,
            }
        } else {
            ToyParams {
                gap_half,
                init_noise: 0.1,
                gap_jitter: 0.2,
                process_noise: 0.004,
                obs_noise: 0.008,
                push: 0.06,
                drift_easy,
                drift_hard,
            }
        }
    }
}

/// Where things are in one episode. Distances in metres, one action moves at most [`Geometry::VMAX`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Vertical centre of the gap.
    pub gap_y: f32,
    /// Half-width of the gap.
    pub gap_half: f32,
}

/// What a nominal step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moved {
    /// New position.
    pub pos: [f32; 2],
    /// The point touched the wall.
    pub collided: bool,
}

impl Geometry {
    /// Largest displacement per step.
    pub const VMAX: f32 = 0.03;
    /// Left face of the wall.
    pub const WALL_X: f32 = 1.6;
    /// Wall thickness.
    pub const WALL_T: f32 = 0.05;
    /// Goal tolerance.
    pub const GOAL_TOL: f32 = 0.05;

    /// Entry waypoint in front of the gap.
    pub fn entry(&self) -> [f32; 2] {
        [Self::WALL_X - 0.1, self.gap_y]
    }

    /// Exit waypoint behind the gap.
    pub fn exit(&self) -> [f32; 2] {
        [Self::WALL_X + Self::WALL_T + 0.1, self.gap_y]
    }

    /// The goal.
    pub fn goal(&self) -> [f32; 2] {
        [Self::WALL_X + Self::WALL_T + 0.5, self.gap_y]
    }

    /// The waypoint an expert heads for from `p`.
    pub fn target(&self, p: [f32; 2]) -> [f32; 2] {
        if p[0] < self.entry()[0] - 1e-4 {
            self.entry()
        } else if p[0] < self.exit()[0] - 1e-4 {
            self.exit()
        } else {
            self.goal()
        }
    }

    /// Path length still to go from `p` through the waypoints.
    pub fn remaining(&self, p: [f32; 2]) -> f32 {
        let (e, x, g) = (self.entry(), self.exit(), self.goal());
        if p[0] < e[0] {
            dist(p, e) + dist(e, x) + dist(x, g)
        } else if p[0] < x[0] {
            dist(p, x) + dist(x, g)
        } else {
            dist(p, g)
        }
    }

    /// The expert's action from `p`: straight at the next waypoint, at most `VMAX`.
    pub fn expert_action(&self, p: [f32; 2]) -> [f32; 2] {
        let t = self.target(p);
        let d = [t[0] - p[0], t[1] - p[1]];
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if n <= Self::VMAX || n == 0.0 { d } else { [d[0] / n * Self::VMAX, d[1] / n * Self::VMAX] }
    }

    /// Applies `a` (clipped to `VMAX`) to `p` without noise.
    pub fn step(&self, p: [f32; 2], a: &[f32]) -> Moved {
        let (mut ax, mut ay) = (a[0], a[1]);
        let n = (ax * ax + ay * ay).sqrt();
        if n > Self::VMAX {
            ax *= Self::VMAX / n;
            ay *= Self::VMAX / n;
        }
        let pos = [p[0] + ax, p[1] + ay];
        Moved { pos, collided: self.in_wall(pos) }
    }

    /// Whether `p` is inside the wall (outside the gap).
    pub fn in_wall(&self, p: [f32; 2]) -> bool {
        p[0] >= Self::WALL_X
            && p[0] <= Self::WALL_X + Self::WALL_T
            && (p[1] - self.gap_y).abs() > self.gap_half
    }

    /// Whether `p` is at the goal.
    pub fn at_goal(&self, p: [f32; 2]) -> bool {
        dist(p, self.goal()) <= Self::GOAL_TOL
    }

    /// The stage at `p`.
    pub fn stage(&self, p: [f32; 2]) -> Stage {
        if p[0] < Self::WALL_X - 0.3 {
            Stage::easy("transport")
        } else if p[0] <= Self::WALL_X + Self::WALL_T + 0.1 {
            Stage::hard("thread")
        } else {
            Stage::easy("approach")
        }
    }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_reaches_the_goal_without_touching_the_wall() {
        let g = Geometry { gap_y: 0.1, gap_half: 0.06 };
        let mut p = [0.0, 0.0];
        let mut steps = 0;
        while !g.at_goal(p) {
            let m = g.step(p, &g.expert_action(p));
            assert!(!m.collided, "expert collided at {p:?}");
            p = m.pos;
            steps += 1;
            assert!(steps < 200);
        }
        // Waypoint by waypoint (the last step of each leg is short): ceil(|(0,0)-(1.5,0.1)| / 0.03)
        // = ceil(50.11) = 51, then ceil(0.25 / 0.03) = 9, then to within 0.05 of the goal
        // ceil(0.35 / 0.03) = 12: 72 steps.
        assert_eq!(steps, 72);
    }

    #[test]
    fn wall_and_stages() {
        let g = Geometry { gap_y: 0.0, gap_half: 0.06 };
        assert!(g.in_wall([1.62, 0.1]));
        assert!(!g.in_wall([1.62, 0.05]));
        assert!(!g.in_wall([1.5, 0.5]));
        assert!(!g.stage([0.5, 0.0]).hard);
        assert!(g.stage([1.5, 0.0]).hard);
        assert_eq!(g.stage([2.0, 0.0]).name, "approach");
        assert!((g.remaining(g.goal())).abs() < 1e-6);
    }
}
