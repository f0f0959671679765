//! AAC, Adaptive Action Chunking (Liang et al., CVPR 2026, arXiv 2604.04161), as its released code
//! runs it (`select_chunk_size(method="gaussian_bernoulli")`; `../shared/BASELINES.md` section 1).
//!
//! One model call draws `N` chunks (default 5, as the TempoWAM paper runs it). For every step `t`
//! of the chunk, the spread of the samples gives an entropy `E[t]`: a Gaussian differential entropy
//! of the translation dims plus one of the rotation dims (unbiased covariance, `1e-6` ridge) plus a
//! Bernoulli entropy of the binarised gripper. The running mean `Ebar[k]` of `E[..k]` is taken and the
//! execution length is where it jumps most (`h_ent = 1 + argmax_i (Ebar[i+2] - Ebar[i+1])`, first
//! maximum, at least 2 in the code variant). A motion floor `xi` (the shortest prefix of sample 0
//! whose translation + rotation + gripper-toggle magnitude exceeds `move_th`, else the whole chunk)
//! keeps it from stopping before the robot has moved: `h* = max(h_ent, xi)` actions of sample 0 run,
//! then the model is called again. Each call counts as one, however many samples it draws.

use serde::{Deserialize, Serialize};

use super::{ChunkContext, ChunkPlan, ExecutionScheme, SchemeNeeds};
use crate::chunk::{ActionChunk, ChunkOutput};
use crate::error::{Error, Result};
use crate::spec::ModelSpec;

/// Which convention of the rule: the released code (default) or the paper's equations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AacVariant {
    /// The released code: gripper-toggle weight 0.2, `h_ent >= 2`, the motion floor searched from
    /// `k = 2`.
    #[default]
    Code,
    /// The paper's equations: toggle weight 1, no clamp, the motion floor searched from `k = 1`.
    Paper,
}

/// AAC's constants and the action layout it reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AacParams {
    /// Samples per call `N` (>= 2).
    pub samples: usize,
    /// Action dims of the translation group (at most 3; LIBERO: 0, 1, 2).
    pub translation: Vec<usize>,
    /// Action dims of the rotation group: 3 axis-angle dims, 1 yaw dim, or none.
    pub rotation: Vec<usize>,
    /// The gripper dim (a list of zero or one dims, so that TOML can say "none" with `[]`),
    /// binarised as `value >= gripper_threshold`.
    pub gripper: Vec<usize>,
    /// Threshold of the gripper binarisation (the action space's midpoint).
    pub gripper_threshold: f32,
    /// Entropy weights of translation, rotation and gripper.
    pub weights: [f32; 3],
    /// Motion threshold of the floor `xi`, in action units.
    pub move_th: f32,
    /// Magnitude weights of translation, rotation and a gripper toggle in the floor (code: 1, 1, 0.2).
    pub magnitude_weights: [f32; 3],
    /// Convention.
    pub variant: AacVariant,
}

impl Default for AacParams {
    fn default() -> Self {
        AacParams {
            samples: 5,
            translation: vec![0, 1, 2],
            rotation: vec![3, 4, 5],
            gripper: vec![6],
            gripper_threshold: 0.0,
            weights: [1.0, 1.0, 1.0],
            move_th: 3.0,
            magnitude_weights: [1.0, 1.0, 0.2],
            variant: AacVariant::Code,
        }
    }
}

const RIDGE: f64 = 1e-6;
const P_CLIP: f64 = 1e-9;

impl AacParams {
    /// Checks the constants; `prefix` is the config path of this table (`aac`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let f = |name: &str| format!("{prefix}.{name}");
        if self.samples < 2 {
            return Err(Error::config(
                f("samples"),
                format!("= {}: AAC needs at least 2 samples per call", self.samples),
            ));
        }
        if self.translation.len() > 3 {
            return Err(Error::config(f("translation"), "lists more than 3 dims"));
        }
        if self.gripper.len() > 1 {
            return Err(Error::config(f("gripper"), "lists more than 1 dim"));
        }
        if !matches!(self.rotation.len(), 0 | 1 | 3) {
            return Err(Error::config(f("rotation"), "must list 3 axis-angle dims, 1 yaw dim, or none"));
        }
        let finite = self.weights.iter().chain(&self.magnitude_weights).all(|w| w.is_finite() && *w >= 0.0);
        if !finite {
            return Err(Error::config(f("weights"), "entropy and magnitude weights must be finite and >= 0"));
        }
        if !(self.move_th.is_finite() && self.move_th >= 0.0) {
            return Err(Error::config(f("move_th"), format!("= {}: must be finite and >= 0", self.move_th)));
        }
        Ok(())
    }

    /// Checks that every listed dim exists in actions of `action_dim` values.
    fn check_dims(&self, action_dim: usize) -> Result<()> {
        let dims = self.translation.iter().chain(&self.rotation).chain(&self.gripper);
        match dims.copied().find(|&d| d >= action_dim) {
            Some(d) => Err(Error::config(
                "aac",
                format!(
                    "uses action dim {d}, but actions have {action_dim} values: set translation / rotation / gripper"
                ),
            )),
            None => Ok(()),
        }
    }
}

/// `ln det(C + ridge I)` of a `d x d` (d <= 3) symmetric matrix, by Cholesky; the log of the absolute
/// determinant if the matrix is not positive definite.
fn log_det(c: &[[f64; 3]; 3], d: usize) -> f64 {
    let mut l = [[0.0f64; 3]; 3];
    let mut ok = true;
    'outer: for i in 0..d {
        for j in 0..=i {
            let s =
                c[i][j] + if i == j { RIDGE } else { 0.0 } - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 {
                    ok = false;
                    break 'outer;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    if ok {
        return (0..d).map(|i| 2.0 * l[i][i].ln()).sum();
    }
    let m = |i: usize, j: usize| c[i][j] + if i == j { RIDGE } else { 0.0 };
    let det = match d {
        1 => m(0, 0),
        2 => m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0),
        _ => {
            m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1))
                - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0))
                + m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0))
        }
    };
    det.abs().max(f64::MIN_POSITIVE).ln()
}

/// Gaussian differential entropy of `dims` at step `t` across `samples` (0 for no dims or N <= 1).
fn gaussian_entropy(samples: &[&ActionChunk], t: usize, dims: &[usize]) -> f64 {
    let (n, d) = (samples.len(), dims.len());
    if d == 0 || n <= 1 {
        return 0.0;
    }
    let mut mean = [0.0f64; 3];
    for s in samples {
        for (m, &k) in mean.iter_mut().zip(dims) {
            *m += s.action(t)[k] as f64 / n as f64;
        }
    }
    let mut c = [[0.0f64; 3]; 3];
    for s in samples {
        let a = s.action(t);
        for i in 0..d {
            for j in 0..d {
                c[i][j] += (a[dims[i]] as f64 - mean[i]) * (a[dims[j]] as f64 - mean[j]) / (n - 1) as f64;
            }
        }
    }
    let two_pi_e = 2.0 * std::f64::consts::PI * std::f64::consts::E;
    0.5 * (d as f64 * two_pi_e.ln() + log_det(&c, d))
}

/// Per-step entropies `E[t]` of a set of samples (sample 0 first).
pub fn step_entropies(samples: &[&ActionChunk], p: &AacParams) -> Vec<f32> {
    let horizon = samples.first().map_or(0, |s| s.horizon());
    (0..horizon)
        .map(|t| {
            let pos = gaussian_entropy(samples, t, &p.translation);
            let rot = gaussian_entropy(samples, t, &p.rotation);
            let grip = match p.gripper.first() {
                Some(&g) if !samples.is_empty() => {
                    let on = samples.iter().filter(|s| s.action(t)[g] >= p.gripper_threshold).count();
                    let q = (on as f64 / samples.len() as f64).clamp(P_CLIP, 1.0 - P_CLIP);
                    -q * q.ln() - (1.0 - q) * (1.0 - q).ln()
                }
                _ => 0.0,
            };
            let w = p.weights.map(f64::from);
            (w[0] * pos + w[1] * rot + w[2] * grip) as f32
        })
        .collect()
}

/// The entropy elbow: `1 + argmax_i (Ebar[i+2] - Ebar[i+1])` over the running means `Ebar[k]` of
/// `E[..k]` (first maximum), at least 2 in the code variant, in `1..=T`.
pub fn entropy_horizon(e: &[f32], variant: AacVariant) -> usize {
    let t = e.len();
    if t < 2 {
        return t.max(1);
    }
    let mut ebar = Vec::with_capacity(t);
    let mut sum = 0.0f64;
    for (k, v) in e.iter().enumerate() {
        sum += *v as f64;
        ebar.push(sum / (k + 1) as f64);
    }
    let (mut best, mut best_i) = (f64::NEG_INFINITY, 0);
    for i in 0..t - 1 {
        let diff = ebar[i + 1] - ebar[i];
        if diff > best {
            (best, best_i) = (diff, i);
        }
    }
    let h = 1 + best_i;
    match variant {
        AacVariant::Code => h.max(2).min(t),
        AacVariant::Paper => h,
    }
}

/// Hamilton product `a * b` of quaternions `(x, y, z, w)`.
fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// The quaternion of rotation vector `r`.
fn quat_from_rotvec(r: [f64; 3]) -> [f64; 4] {
    let angle = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if angle < 1e-12 {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let s = (angle / 2.0).sin() / angle;
    [r[0] * s, r[1] * s, r[2] * s, (angle / 2.0).cos()]
}

/// The floor's motion magnitude `m_k` of every prefix `chunk[..k]`, `k = 1..=H` (entry `k - 1`):
/// translation norm of the summed deltas + composed rotation angle + weighted gripper toggle.
pub fn motion_magnitudes(chunk: &ActionChunk, p: &AacParams) -> Vec<f64> {
    let [wt, wr, wg] = p.magnitude_weights.map(f64::from);
    let toggle_w = match p.variant {
        AacVariant::Code => wg,
        AacVariant::Paper => 1.0,
    };
    let (mut trans, mut q) = ([0.0f64; 3], [0.0, 0.0, 0.0, 1.0]);
    let mut toggled = false;
    (1..=chunk.horizon())
        .map(|k| {
            let a = chunk.action(k - 1);
            for (s, &d) in trans.iter_mut().zip(&p.translation) {
                *s += a[d] as f64;
            }
            let r = match p.rotation.as_slice() {
                [x, y, z] => [a[*x] as f64, a[*y] as f64, a[*z] as f64],
                [yaw] => [0.0, 0.0, a[*yaw] as f64],
                _ => [0.0; 3],
            };
            q = quat_mul(quat_from_rotvec(r), q);
            if let Some(&g) = p.gripper.first()
                && k >= 2
            {
                let on = |v: f32| v >= p.gripper_threshold;
                toggled |= on(chunk.action(k - 2)[g]) != on(a[g]);
            }
            let norm = (trans[0] * trans[0] + trans[1] * trans[1] + trans[2] * trans[2]).sqrt();
            let angle = 2.0 * q[3].clamp(-1.0, 1.0).acos();
            wt * norm + wr * angle + toggle_w * if toggled { 1.0 } else { 0.0 }
        })
        .collect()
}

/// The motion floor `xi`: the first `k` (from 2 in the code variant, 1 in the paper's) whose
/// prefix moves more than `move_th` ([`motion_magnitudes`]), or the whole chunk.
pub fn motion_floor(chunk: &ActionChunk, p: &AacParams) -> usize {
    let first_k = match p.variant {
        AacVariant::Code => 2,
        AacVariant::Paper => 1,
    };
    let m = motion_magnitudes(chunk, p);
    (first_k..=m.len()).find(|&k| m[k - 1] > p.move_th as f64).unwrap_or(m.len())
}

/// AAC's execution length for one output: `max(h_ent, xi)` in `1..=H` (`2..=H` in the code variant
/// when the chunk has 2 actions or more).
pub fn aac_horizon(output: &ChunkOutput, p: &AacParams) -> Result<usize> {
    if output.num_samples() < p.samples {
        return Err(Error::Capability {
            scheme: "aac".into(),
            model: "the model in use".into(),
            need: format!("{} samples per call (an output had {})", p.samples, output.num_samples()),
        });
    }
    let samples: Vec<&ActionChunk> =
        std::iter::once(&output.actions).chain(&output.samples).take(p.samples).collect();
    let h_ent = entropy_horizon(&step_entropies(&samples, p), p.variant);
    let xi = motion_floor(&output.actions, p);
    Ok(h_ent.max(xi).clamp(1, output.actions.horizon()))
}

/// AAC as an [`ExecutionScheme`].
#[derive(Debug, Clone)]
pub struct AacScheme {
    params: AacParams,
}

impl AacScheme {
    /// AAC with `params`.
    pub fn new(params: AacParams) -> Self {
        AacScheme { params }
    }

    /// Its constants.
    pub fn params(&self) -> &AacParams {
        &self.params
    }
}

impl Default for AacScheme {
    fn default() -> Self {
        Self::new(AacParams::default())
    }
}

impl ExecutionScheme for AacScheme {
    fn name(&self) -> &str {
        "aac"
    }

    fn needs(&self) -> SchemeNeeds {
        SchemeNeeds::samples(self.params.samples)
    }

    fn check(&self, spec: &ModelSpec) -> Result<()> {
        self.params.validate("aac")?;
        self.params.check_dims(spec.action_dim)?;
        self.needs().check(self.name(), spec)
    }

    fn plan_chunk(&mut self, cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        Ok(ChunkPlan::prefix(aac_horizon(cx.output, &self.params)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(rows: &[&[f32]]) -> ActionChunk {
        let d = rows[0].len();
        ActionChunk::new(rows.iter().flat_map(|r| r.iter().copied()).collect(), rows.len(), d).unwrap()
    }

    #[test]
    fn worked_example_of_the_elbow() {
        // BASELINES.md: E = [-10,-10,-10,-2,-2,-2] -> Ebar = [-10,-10,-10,-8,-6.8,-6],
        // diffs [0,0,2,1.2,0.8] -> h_ent = 3.
        let e = [-10.0, -10.0, -10.0, -2.0, -2.0, -2.0];
        assert_eq!(entropy_horizon(&e, AacVariant::Code), 3);
        assert_eq!(entropy_horizon(&e, AacVariant::Paper), 3);
        // Flat entropy: all diffs 0, the first maximum is i = 0 -> 1, clamped to 2 in the code.
        assert_eq!(entropy_horizon(&[1.0; 6], AacVariant::Code), 2);
        assert_eq!(entropy_horizon(&[1.0; 6], AacVariant::Paper), 1);
        assert_eq!(entropy_horizon(&[0.5], AacVariant::Code), 1);
    }

    #[test]
    fn gaussian_entropy_by_hand() {
        // Two samples differing by 2 on one dim: unbiased variance = 2, entropy
        // 0.5 * (ln(2 pi e) + ln(2 + 1e-6)).
        let a = chunk(&[&[1.0]]);
        let b = chunk(&[&[3.0]]);
        let h = gaussian_entropy(&[&a, &b], 0, &[0]);
        let want = 0.5 * ((2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + (2.0f64 + 1e-6).ln());
        assert!((h - want).abs() < 1e-9, "{h} vs {want}");
        // Identical samples: the ridge dominates, 3 * ln(1e-6) in the log-det.
        let z = chunk(&[&[0.0, 0.0, 0.0]]);
        let h = gaussian_entropy(&[&z, &z], 0, &[0, 1, 2]);
        let want =
            0.5 * (3.0 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + 3.0 * (1e-6f64).ln());
        assert!((h - want).abs() < 1e-6, "{h} vs {want}");
        // One sample: 0.
        assert_eq!(gaussian_entropy(&[&z], 0, &[0, 1, 2]), 0.0);
    }

    #[test]
    fn log_det_matches_the_closed_form() {
        let c = [[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 3.0]];
        // det = (2 * 1 - 0.25) * 3 = 5.25 (ridge negligible at 1e-9 tolerance? no: include it).
        let want = ((2.0 + RIDGE) * (1.0 + RIDGE) - 0.25) * (3.0 + RIDGE);
        assert!((log_det(&c, 3) - want.ln()).abs() < 1e-12);
        // Not positive definite: log |det| instead of a panic.
        let c = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(log_det(&c, 3).is_finite());
    }

    #[test]
    fn bernoulli_gripper_entropy() {
        let p = AacParams { translation: vec![], rotation: vec![], gripper: vec![0], ..AacParams::default() };
        let open = chunk(&[&[1.0]]);
        let closed = chunk(&[&[-1.0]]);
        // Half the samples open: ln 2.
        let e = step_entropies(&[&open, &closed, &open, &closed], &p);
        assert!((e[0] - std::f32::consts::LN_2).abs() < 1e-6);
        // All agree: clipped at 1e-9, nearly 0.
        let e = step_entropies(&[&open, &open], &p);
        assert!(e[0] < 1e-6);
    }

    #[test]
    fn motion_floor_by_hand() {
        let p = AacParams {
            translation: vec![0, 1, 2],
            rotation: vec![3],
            gripper: vec![4],
            move_th: 3.0,
            ..AacParams::default()
        };
        // Translation 1 per step along x: |sum| at k = 2, 3, 4 is 2, 3, 4 -> first > 3 at k = 4.
        let rows: Vec<[f32; 5]> = (0..6).map(|_| [1.0, 0.0, 0.0, 0.0, 1.0]).collect();
        let c = chunk(&rows.iter().map(|r| &r[..]).collect::<Vec<_>>());
        assert_eq!(motion_floor(&c, &p), 4);
        // Yaw 1 rad per step, no translation: angle of the composed rotation at k = 3 is 3, at 4 is 4.
        let rows: Vec<[f32; 5]> = (0..6).map(|_| [0.0, 0.0, 0.0, 1.0, 1.0]).collect();
        let c = chunk(&rows.iter().map(|r| &r[..]).collect::<Vec<_>>());
        assert_eq!(motion_floor(&c, &p), 4);
        // Standing still: the whole chunk.
        let rows: Vec<[f32; 5]> = (0..6).map(|_| [0.0; 5]).collect();
        let c = chunk(&rows.iter().map(|r| &r[..]).collect::<Vec<_>>());
        assert_eq!(motion_floor(&c, &p), 6);
        // A gripper toggle adds 0.2 (code) or 1 (paper): with translation 0.9 per step the code needs
        // k = 4 (3.6 + 0.2 > 3; at k = 3: 2.7 + 0.2 = 2.9), the paper k = 3 (2.7 + 1 > 3).
        let rows: Vec<[f32; 5]> =
            (0..6).map(|i| [0.9, 0.0, 0.0, 0.0, if i == 0 { 1.0 } else { -1.0 }]).collect();
        let c = chunk(&rows.iter().map(|r| &r[..]).collect::<Vec<_>>());
        assert_eq!(motion_floor(&c, &p), 4);
        assert_eq!(motion_floor(&c, &AacParams { variant: AacVariant::Paper, ..p.clone() }), 3);
        // The magnitudes themselves: 0.9 k, plus 0.2 once the gripper has toggled (from k = 2).
        let m = motion_magnitudes(&c, &p);
        let want = [0.9, 2.0, 2.9, 3.8, 4.7, 5.6];
        assert!(m.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "{m:?}");
    }

    #[test]
    fn horizon_is_the_larger_of_elbow_and_floor() {
        let p = AacParams {
            translation: vec![0],
            rotation: vec![],
            gripper: vec![],
            move_th: 100.0,
            ..AacParams::default()
        };
        // Samples agree for 3 steps, then spread: the elbow is at 3. Sample 0 moves 0.1 per step, so
        // with move_th = 100 the floor never triggers (-> H) and with move_th = 0 it is 2.
        let mk = |spread: f32| {
            let rows: Vec<[f32; 1]> = (0..8).map(|t| [0.1 + if t < 3 { 0.0 } else { spread }]).collect();
            chunk(&rows.iter().map(|r| &r[..]).collect::<Vec<_>>())
        };
        let out = ChunkOutput::new(mk(0.0)).with_samples(vec![mk(1.0), mk(-1.0), mk(2.0), mk(-2.0)]);
        assert_eq!(aac_horizon(&out, &p).unwrap(), 8, "floor = H when nothing moves enough");
        let p = AacParams { move_th: 0.0, ..p };
        assert_eq!(aac_horizon(&out, &p).unwrap(), 3, "elbow where the samples start to disagree");
        // Too few samples is a capability error.
        let lone = ChunkOutput::new(mk(0.0));
        assert!(matches!(aac_horizon(&lone, &p), Err(Error::Capability { .. })));
    }

    #[test]
    fn validate_and_check_name_the_field() {
        assert!(AacParams::default().validate("aac").is_ok());
        let err = AacParams { samples: 1, ..AacParams::default() }.validate("aac").unwrap_err();
        assert!(err.to_string().contains("aac.samples"), "{err}");
        let err = AacParams { rotation: vec![3, 4], ..AacParams::default() }.validate("aac").unwrap_err();
        assert!(err.to_string().contains("aac.rotation"), "{err}");
        let s = AacScheme::default();
        let err = s.check(&ModelSpec::new("m", 5, 32, 24).with_max_samples(8)).unwrap_err();
        assert!(err.to_string().contains("action dim 5"), "{err}");
        assert!(s.check(&ModelSpec::new("m", 7, 32, 24)).is_err(), "one sample is not enough");
        assert!(s.check(&ModelSpec::new("m", 7, 32, 24).with_max_samples(5)).is_ok());
    }
}
