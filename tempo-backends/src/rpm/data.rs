//! The monitor's training data: the decisions of a demonstration episode ([`EpisodeSeq`]) and a
//! batch of episodes laid out for the sequence forward ([`SeqBatch`]).

use tempo_core::{Error, Result};

use super::config::RpmConfig;

/// One decision of a demonstration episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Observation features `[F]`.
    pub features: Vec<f32>,
    /// The candidate slice, `n_t * A` values in env units, row-major.
    pub slice: Vec<f32>,
    /// Actions in the slice, `1..=n_max`.
    pub n_t: usize,
    /// Decision index within the episode (`pos_emb` takes `min(t, t_max - 1)`).
    pub t: usize,
    /// `y = (u + n_t) / T_ep`, the progress after the slice.
    pub label: f32,
}

impl Decision {
    /// This decision as one call of the step graph: task index `task`, previous estimate `v_prev`
    /// (`None` at the first decision), carried `state`.
    pub fn step_input(&self, task: usize, v_prev: Option<f32>, state: Vec<f32>) -> crate::StepInput {
        crate::StepInput {
            features: self.features.clone(),
            slice: self.slice.clone(),
            n_t: self.n_t,
            v_prev,
            t: self.t,
            task,
            state,
        }
    }
}

/// The decisions of one episode, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSeq {
    /// Task index, `0..T`.
    pub task: usize,
    /// The decisions.
    pub decisions: Vec<Decision>,
}

/// Episodes laid out for [`Rpm::forward_sequence`].
///
/// Episodes are sorted by length (longest first, ties in batch order); decision rows are
/// decision-major: row `offsets[l] + j` is decision `l` of sorted episode `j`, for
/// `j < ks[l]`, the number of episodes longer than `l`. Padding is never computed: the core runs
/// `ks[l]` rows at decision `l`, and the action GRU runs each slice exactly `n_t` steps.
#[derive(Debug, Clone)]
pub struct SeqBatch {
    pub(crate) feature_dim: usize,
    pub(crate) action_dim: usize,
    /// Total decisions `N`.
    pub(crate) n: usize,
    /// Sorted position -> index in the batch.
    pub(crate) order: Vec<usize>,
    /// Decisions of each sorted episode.
    pub(crate) lens: Vec<usize>,
    pub(crate) ks: Vec<usize>,
    pub(crate) offsets: Vec<usize>,
    /// `[N, F]`.
    pub(crate) features: Vec<f32>,
    /// `[N]`.
    pub(crate) labels: Vec<f32>,
    /// `[N]`, `min(t, t_max - 1)`.
    pub(crate) pos: Vec<i64>,
    /// `[N]`, `n_t`.
    pub(crate) len_idx: Vec<i64>,
    /// `[B]` task of each sorted episode.
    pub(crate) tasks: Vec<i64>,
    /// Packed action GRU: rows active at step `s` and their inputs `[act_ks[s], A]`.
    pub(crate) act_ks: Vec<usize>,
    pub(crate) act_x: Vec<Vec<f32>>,
    /// `[N]`: decision row -> packed row.
    pub(crate) act_rows: Vec<i64>,
}

impl SeqBatch {
    /// Lays out `episodes`; fails with [`Error::Shape`] when one does not fit `cfg`
    /// (`features.len() != F`, `slice.len() != n_t * A`, `n_t` outside `1..=n_max`, a task
    /// `>= T`, or no decisions).
    pub fn new(cfg: &RpmConfig, episodes: &[&EpisodeSeq]) -> Result<SeqBatch> {
        if episodes.is_empty() {
            return Err(Error::Shape {
                what: "episodes in a batch".into(),
                expected: 1,
                got: 0,
                hint: "pass at least one episode",
            });
        }
        for (i, ep) in episodes.iter().enumerate() {
            check_episode(cfg, ep, i)?;
        }
        let mut order: Vec<usize> = (0..episodes.len()).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(episodes[i].decisions.len()));
        let lens: Vec<usize> = order.iter().map(|&i| episodes[i].decisions.len()).collect();
        let max_len = lens[0];
        let ks: Vec<usize> = (0..max_len).map(|l| lens.iter().filter(|&&n| n > l).count()).collect();
        let offsets: Vec<usize> =
            ks.iter().scan(0, |acc, &k| Some(std::mem::replace(acc, *acc + k))).collect();
        let n: usize = lens.iter().sum();
        let (f, a) = (cfg.feature_dim, cfg.action_dim);
        let mut batch = SeqBatch {
            feature_dim: f,
            action_dim: a,
            n,
            order: order.clone(),
            lens,
            ks: ks.clone(),
            offsets,
            features: Vec::with_capacity(n * f),
            labels: Vec::with_capacity(n),
            pos: Vec::with_capacity(n),
            len_idx: Vec::with_capacity(n),
            tasks: order.iter().map(|&i| episodes[i].task as i64).collect(),
            act_ks: Vec::new(),
            act_x: Vec::new(),
            act_rows: vec![0; n],
        };
        let mut decisions = Vec::with_capacity(n);
        for (l, &k) in ks.iter().enumerate() {
            for &i in &order[..k] {
                let dec = &episodes[i].decisions[l];
                batch.features.extend_from_slice(&dec.features);
                batch.labels.push(dec.label);
                batch.pos.push(dec.t.min(cfg.t_max - 1) as i64);
                batch.len_idx.push(dec.n_t as i64);
                decisions.push(dec);
            }
        }
        let mut packed: Vec<usize> = (0..n).collect();
        packed.sort_by_key(|&r| std::cmp::Reverse(decisions[r].n_t));
        for (p, &r) in packed.iter().enumerate() {
            batch.act_rows[r] = p as i64;
        }
        let longest = decisions[packed[0]].n_t;
        for s in 0..longest {
            let k = packed.iter().take_while(|&&r| decisions[r].n_t > s).count();
            batch.act_ks.push(k);
            batch.act_x.push(
                packed[..k]
                    .iter()
                    .flat_map(|&r| decisions[r].slice[s * a..(s + 1) * a].iter().copied())
                    .collect(),
            );
        }
        Ok(batch)
    }

    /// Total decisions `N`.
    pub fn decisions(&self) -> usize {
        self.n
    }

    /// The row of decision `l` of batch episode `i`.
    ///
    /// # Panics
    ///
    /// When the batch has no episode `i` or it has no decision `l`.
    pub fn row(&self, i: usize, l: usize) -> usize {
        let j = self.order.iter().position(|&o| o == i).expect("episode index within the batch");
        assert!(l < self.lens[j], "decision {l} of an episode with {} decisions", self.lens[j]);
        self.offsets[l] + j
    }

    /// Per-episode values (one per row) regrouped by batch episode, in decision order.
    pub fn per_episode<T: Copy>(&self, rows: &[T]) -> Vec<Vec<T>> {
        let mut out = vec![Vec::new(); self.order.len()];
        for (j, &i) in self.order.iter().enumerate() {
            out[i] = (0..self.lens[j]).map(|l| rows[self.offsets[l] + j]).collect();
        }
        out
    }
}

/// Fails with [`Error::Shape`] when episode `index` does not fit `cfg`.
pub(crate) fn check_episode(cfg: &RpmConfig, ep: &EpisodeSeq, index: usize) -> Result<()> {
    let shape = |what: String, expected: usize, got: usize, hint: &'static str| Error::Shape {
        what,
        expected,
        got,
        hint,
    };
    if ep.decisions.is_empty() {
        return Err(shape(
            format!("decisions of episode {index}"),
            1,
            0,
            "an episode needs at least one decision",
        ));
    }
    if ep.task >= cfg.tasks {
        return Err(shape(
            format!("task index of episode {index} (want < tasks = {})", cfg.tasks),
            cfg.tasks,
            ep.task,
            "task indices count from 0; raise `tasks` in the monitor config or fix the index",
        ));
    }
    for (l, dec) in ep.decisions.iter().enumerate() {
        if dec.features.len() != cfg.feature_dim {
            return Err(shape(
                format!("features of episode {index}, decision {l}"),
                cfg.feature_dim,
                dec.features.len(),
                "the features must have the monitor's feature_dim",
            ));
        }
        if !(1..=cfg.n_max).contains(&dec.n_t) {
            return Err(shape(
                format!("n_t of episode {index}, decision {l} (want 1..={})", cfg.n_max),
                cfg.n_max,
                dec.n_t,
                "a candidate slice holds 1 to n_max actions",
            ));
        }
        if dec.slice.len() != dec.n_t * cfg.action_dim {
            return Err(shape(
                format!("slice of episode {index}, decision {l} (n_t = {}, A = {})", dec.n_t, cfg.action_dim),
                dec.n_t * cfg.action_dim,
                dec.slice.len(),
                "a slice holds n_t * action_dim values, row-major",
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use burn::prelude::{Device, Tensor};

    use super::*;

    /// The CPU device the unit tests run on.
    pub(crate) fn dev() -> Device {
        Device::flex()
    }

    /// A tensor's values, on the host.
    pub(crate) fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.try_into_vec_as::<f32>().unwrap()
    }

    /// Episodes of lengths `lens` with varying slice lengths, tasks and features.
    pub(crate) fn episodes(cfg: &RpmConfig, lens: &[usize]) -> Vec<EpisodeSeq> {
        lens.iter()
            .enumerate()
            .map(|(e, &len)| EpisodeSeq {
                task: e % cfg.tasks,
                decisions: (0..len)
                    .map(|l| {
                        let n_t = 1 + (e * 7 + l * 3) % cfg.n_max;
                        let wave = |i: usize, s: f32| ((e * 31 + l * 17 + i) as f32 * s).sin();
                        Decision {
                            features: (0..cfg.feature_dim).map(|i| wave(i, 0.37)).collect(),
                            slice: (0..n_t * cfg.action_dim).map(|i| wave(i, 0.71)).collect(),
                            n_t,
                            t: l,
                            label: (l + 1) as f32 / (len + 1) as f32,
                        }
                    })
                    .collect(),
            })
            .collect()
    }

    #[test]
    fn batches_sort_episodes_and_pack_slices() {
        let cfg = RpmConfig::small(2, 2, 1).with_n_max(4);
        let eps = episodes(&cfg, &[2, 3, 1]);
        let refs: Vec<&EpisodeSeq> = eps.iter().collect();
        let b = SeqBatch::new(&cfg, &refs).unwrap();
        // Sorted by length: episode 1 (3), 0 (2), 2 (1); decision-major rows.
        assert_eq!(b.order, [1, 0, 2]);
        assert_eq!(b.ks, [3, 2, 1]);
        assert_eq!(b.offsets, [0, 3, 5]);
        assert_eq!(b.decisions(), 6);
        assert_eq!(b.row(0, 1), 4);
        assert_eq!(b.row(1, 2), 5);
        let ids: Vec<Vec<usize>> = b.per_episode(&(0..6).collect::<Vec<usize>>());
        assert_eq!(ids, [vec![1, 4], vec![0, 3, 5], vec![2]]);
        // The packed GRU runs, at step s, the rows with n_t > s.
        let n_ts: Vec<usize> = (0..6).map(|r| b.len_idx[r] as usize).collect();
        assert_eq!(b.act_ks.len(), *n_ts.iter().max().unwrap());
        for (s, &k) in b.act_ks.iter().enumerate() {
            assert_eq!(k, n_ts.iter().filter(|&&n| n > s).count());
        }
        let e = SeqBatch::new(&cfg, &[]).unwrap_err();
        assert!(matches!(e, Error::Shape { .. }), "{e}");
        let mut bad = eps[0].clone();
        bad.decisions[1].n_t = 5;
        let e = SeqBatch::new(&cfg, &[&bad]).unwrap_err().to_string();
        assert!(e.contains("n_t of episode 0, decision 1 (want 1..=4)"), "{e}");
    }
}
