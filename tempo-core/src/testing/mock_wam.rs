//! A mock WAM whose chunks degrade with depth.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::geometry::Geometry;
use super::normal;
use super::toy_env::ToyEnv;
use crate::chunk::{ActionChunk, ChunkOutput};
use crate::environment::Environment;
use crate::error::{Error, Result};
use crate::model::{InferRequest, WorldActionModel};
use crate::spec::ModelSpec;

/// Plans `H = 32` actions open loop from the observed state (the expert's policy rolled forward on
/// its own prediction of where the point will be), then adds a bias drawn once per call and
/// sample: `drift_easy` per step in free space, `drift_hard` per step near the wall. Errors
/// therefore grow with depth into the chunk, faster in the hard stage. Its default execution is 24
/// of 32, as FastWAM's on RoboTwin. Seeded by the request; returns up to 8 samples and the observed
/// state as features.
#[derive(Debug, Clone)]
pub struct MockWam {
    spec: ModelSpec,
    gap_half: f32,
    drift_easy: f32,
    drift_hard: f32,
}

impl MockWam {
    /// A mock matched to `env`'s geometry and drift knobs.
    pub fn for_env(env: &ToyEnv) -> Self {
        let p = env.params();
        MockWam {
            spec: ModelSpec::new("mock-wam", env.spec().action_dim, 32, 24)
                .with_max_samples(8)
                .with_feature_dim(5),
            gap_half: p.gap_half,
            drift_easy: p.drift_easy,
            drift_hard: p.drift_hard,
        }
    }

    /// Changes the chunk horizon `H` (the default execution becomes 3/4 of it).
    pub fn with_horizon(mut self, horizon: usize) -> Self {
        self.spec.horizon = horizon;
        self.spec.default_execution = (horizon * 3 / 4).max(1);
        self
    }

    fn plan(&self, geometry: &Geometry, start: [f32; 2], rng: &mut ChaCha8Rng, out: &mut Vec<f32>) {
        let angle = rng.random_range(0.0..std::f32::consts::TAU);
        let dir = [angle.cos(), angle.sin()];
        let mut p = start;
        for _ in 0..self.spec.horizon {
            let a = geometry.expert_action(p);
            let m = if geometry.stage(p).hard { self.drift_hard } else { self.drift_easy };
            let jitter = 0.1 * m;
            out.push(a[0] + m * dir[0] + jitter * normal(rng));
            out.push(a[1] + m * dir[1] + jitter * normal(rng));
            p = geometry.step(p, &a).pos;
        }
    }
}

impl WorldActionModel for MockWam {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let s = &req.obs.state;
        if s.len() != 5 {
            return Err(Error::Shape {
                what: "mock WAM observation state".into(),
                expected: 5,
                got: s.len(),
                hint: "the mock reads the toy's [x, y, gap_y, goal_x, goal_y]",
            });
        }
        if req.num_samples == 0 || req.num_samples > self.spec.max_samples {
            return Err(Error::config("num_samples", format!("= {}: the mock gives 1..=8", req.num_samples)));
        }
        let geometry = Geometry { gap_y: s[2], gap_half: self.gap_half };
        let start = [s[0], s[1]];
        let mut rng = ChaCha8Rng::seed_from_u64(req.seed);
        let (h, d) = (self.spec.horizon, self.spec.action_dim);
        let mut chunks = Vec::with_capacity(req.num_samples);
        for _ in 0..req.num_samples {
            let mut data = Vec::with_capacity(h * d);
            self.plan(&geometry, start, &mut rng, &mut data);
            chunks.push(ActionChunk::new(data, h, d)?);
        }
        let actions = chunks.remove(0);
        Ok(ChunkOutput::new(actions).with_samples(chunks).with_features(s.clone()))
    }
}
