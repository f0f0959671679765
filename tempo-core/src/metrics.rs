//! Metrics per task, setting and scheme: SR (%), Calls and Steps, as the paper reports them, with
//! 95% intervals ([`crate::interval`]) and the compute each successful episode took.

use serde::{Deserialize, Serialize};

use crate::interval::{BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Z95, bootstrap_mean, format_ci, wilson};
use crate::report::EpisodeReport;

/// The metrics of one (scheme, task, setting) group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Scheme name.
    pub scheme: String,
    /// Task id.
    pub task: String,
    /// Setting.
    pub setting: String,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes solved.
    pub successes: usize,
    /// Success rate, percent.
    pub sr: f64,
    /// 95% Wilson score interval of `sr`, percent.
    #[serde(default)]
    pub sr_ci: [f64; 2],
    /// Mean WAM calls per successful episode (the paper's Calls); `None` without successes.
    pub calls_success: Option<f64>,
    /// 95% bootstrap percentile interval of `calls_success` (the successful episodes resampled
    /// [`BOOTSTRAP_RESAMPLES`] times from [`BOOTSTRAP_SEED`]); `None` without successes.
    #[serde(default)]
    pub calls_ci: Option<[f64; 2]>,
    /// Mean WAM calls over all episodes.
    pub calls_all: f64,
    /// Mean executed steps per successful episode (the paper's Steps); `None` without successes.
    pub steps_success: Option<f64>,
    /// Mean early discards (replan decisions) per episode.
    pub replans: f64,
    /// Mean milliseconds inside the WAM per successful episode (`model_seconds`); `None` without
    /// successes.
    #[serde(default)]
    pub model_ms_success: Option<f64>,
    /// Mean milliseconds in the scheme's decisions, monitor included, per successful episode
    /// (`decide_seconds`); `None` without successes.
    #[serde(default)]
    pub decide_ms_success: Option<f64>,
}

/// Rows in first-seen order of scheme, then task, then setting.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// One row per group.
    pub rows: Vec<Row>,
}

fn mean(sum: f64, n: usize) -> Option<f64> {
    (n > 0).then(|| sum / n as f64)
}

impl Summary {
    /// Groups reports by (scheme, task, setting).
    pub fn from_reports<'a>(reports: impl IntoIterator<Item = &'a EpisodeReport>) -> Self {
        #[derive(Default)]
        struct Acc {
            n: usize,
            ok: usize,
            calls_ok: Vec<f64>,
            calls_all: f64,
            steps_ok: f64,
            replans: f64,
            model_ok: f64,
            decide_ok: f64,
        }
        let mut keys: Vec<(String, String, String)> = Vec::new();
        let mut accs: Vec<Acc> = Vec::new();
        for r in reports {
            let idx =
                match keys.iter().position(|(s, t, e)| *s == r.scheme && *t == r.task && *e == r.setting) {
                    Some(i) => i,
                    None => {
                        keys.push((r.scheme.clone(), r.task.clone(), r.setting.clone()));
                        accs.push(Acc::default());
                        keys.len() - 1
                    }
                };
            let a = &mut accs[idx];
            a.n += 1;
            a.calls_all += r.calls as f64;
            a.replans += r.replans() as f64;
            if r.success {
                a.ok += 1;
                a.calls_ok.push(r.calls as f64);
                a.steps_ok += r.steps as f64;
                a.model_ok += r.model_seconds * 1000.0;
                a.decide_ok += r.decide_seconds * 1000.0;
            }
        }
        let rows = keys
            .into_iter()
            .zip(accs)
            .map(|((scheme, task, setting), a)| Row {
                scheme,
                task,
                setting,
                episodes: a.n,
                successes: a.ok,
                sr: 100.0 * a.ok as f64 / a.n as f64,
                sr_ci: wilson(a.ok, a.n, Z95).map(|p| 100.0 * p),
                calls_success: mean(a.calls_ok.iter().sum(), a.ok),
                calls_ci: bootstrap_mean(&a.calls_ok, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
                calls_all: a.calls_all / a.n as f64,
                steps_success: mean(a.steps_ok, a.ok),
                replans: a.replans / a.n as f64,
                model_ms_success: mean(a.model_ok, a.ok),
                decide_ms_success: mean(a.decide_ok, a.ok),
            })
            .collect();
        Summary { rows }
    }

    /// Scheme names in first-seen order.
    pub fn schemes(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for r in &self.rows {
            if !out.contains(&r.scheme.as_str()) {
                out.push(&r.scheme);
            }
        }
        out
    }

    /// The row of one group.
    pub fn row(&self, scheme: &str, task: &str, setting: &str) -> Option<&Row> {
        self.rows.iter().find(|r| r.scheme == scheme && r.task == task && r.setting == setting)
    }

    /// (task, setting) pairs in first-seen order.
    fn task_settings(&self) -> Vec<(&str, &str)> {
        let mut groups: Vec<(&str, &str)> = Vec::new();
        for r in &self.rows {
            if !groups.contains(&(r.task.as_str(), r.setting.as_str())) {
                groups.push((&r.task, &r.setting));
            }
        }
        groups
    }

    /// A markdown table: one line per (task, setting), SR / Calls / Steps per scheme; SR and Calls
    /// with their 95% intervals in brackets, and every figure with the difference to the first
    /// scheme (the baseline) in parentheses.
    pub fn to_markdown(&self) -> String {
        let schemes = self.schemes();
        let groups = self.task_settings();
        let mut s = String::from("| task | setting |");
        for name in &schemes {
            s.push_str(&format!(" {name} SR | Calls | Steps |"));
        }
        s.push_str("\n|---|---|");
        s.push_str(&"---:|---:|---:|".repeat(schemes.len()));
        s.push('\n');
        for (task, setting) in groups {
            s.push_str(&format!("| {task} | {setting} |"));
            let base = schemes.first().and_then(|b| self.row(b, task, setting));
            for (i, name) in schemes.iter().enumerate() {
                let Some(r) = self.row(name, task, setting) else {
                    s.push_str(" – | – | – |");
                    continue;
                };
                let cell = |v: Option<f64>, ci: Option<[f64; 2]>, b: Option<f64>, prec: usize| {
                    let Some(v) = v else { return "–".to_string() };
                    let mut c = format!("{v:.prec$}");
                    if let Some(ci) = ci {
                        c.push_str(&format_ci(ci, prec));
                    }
                    if let (Some(b), true) = (b, i > 0) {
                        c.push_str(&format!(" ({:+.prec$})", v - b));
                    }
                    c
                };
                s.push_str(&format!(
                    " {} | {} | {} |",
                    cell(Some(r.sr), Some(r.sr_ci), base.map(|b| b.sr), 1),
                    cell(r.calls_success, r.calls_ci, base.and_then(|b| b.calls_success), 2),
                    cell(r.steps_success, None, base.and_then(|b| b.steps_success), 1),
                ));
            }
            s.push('\n');
        }
        s
    }

    /// A markdown table of compute: one line per (task, setting), per scheme the milliseconds
    /// inside the WAM and in the scheme's decisions (monitor included) per successful episode.
    pub fn compute_markdown(&self) -> String {
        let schemes = self.schemes();
        let mut s = String::from("| task | setting |");
        for name in &schemes {
            s.push_str(&format!(" {name} WAM ms | decide ms |"));
        }
        s.push_str("\n|---|---|");
        s.push_str(&"---:|---:|".repeat(schemes.len()));
        s.push('\n');
        for (task, setting) in self.task_settings() {
            s.push_str(&format!("| {task} | {setting} |"));
            for name in &schemes {
                let r = self.row(name, task, setting);
                s.push_str(&format!(
                    " {} | {} |",
                    format_opt(r.and_then(|r| r.model_ms_success), 2),
                    format_opt(r.and_then(|r| r.decide_ms_success), 2)
                ));
            }
            s.push('\n');
        }
        s
    }

    /// The summary as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a summary serialises")
    }
}

/// A figure with `prec` decimals, or `–` when there is none.
fn format_opt(v: Option<f64>, prec: usize) -> String {
    v.map_or("–".to_string(), |v| format!("{v:.prec$}"))
}

/// Pearson correlation of `a` and `b` (paired, same length); NaN when either side is constant or
/// empty.
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

#[cfg(test)]
mod tests {
    #[test]
    fn pearson_by_hand() {
        // a - mean = (-1, 0, 1), b - mean = (-7/3, -1/3, 8/3): sab = 5, saa = 2, sbb = 38/3,
        // r = 5 / sqrt(76/3) = 0.99339926779878...
        assert!((super::pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 7.0]) - 0.9933992677987828).abs() < 1e-12);
        assert!((super::pearson(&[1.0, 2.0], &[3.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!(super::pearson(&[1.0, 1.0], &[1.0, 2.0]).is_nan());
        assert!(super::pearson(&[], &[]).is_nan());
    }

    use super::*;
    use crate::report::StopReason;

    fn ep(scheme: &str, task: &str, success: bool, calls: usize, steps: usize) -> EpisodeReport {
        EpisodeReport {
            scheme: scheme.into(),
            task: task.into(),
            setting: "clean".into(),
            success,
            stop: if success { StopReason::Success } else { StopReason::StepLimit },
            calls,
            steps,
            ..EpisodeReport::default()
        }
    }

    #[test]
    fn sr_calls_and_steps_by_hand() {
        let reports =
            [ep("fixed", "a", true, 4, 90), ep("fixed", "a", false, 10, 200), ep("fixed", "a", true, 6, 110)];
        let s = Summary::from_reports(&reports);
        let r = s.row("fixed", "a", "clean").unwrap();
        assert_eq!((r.episodes, r.successes), (3, 2));
        assert!((r.sr - 66.666_666).abs() < 1e-3);
        assert_eq!(r.calls_success, Some(5.0));
        assert!((r.calls_all - 20.0 / 3.0).abs() < 1e-9);
        assert_eq!(r.steps_success, Some(100.0));
        // Wilson 2/3 by hand: p = 2/3, d = 1 + z²/3, centre = (p + z²/6)/d = 0.57308...,
        // half = z/d sqrt(2/27 + z²/36) = 0.36542...
        assert!(
            (r.sr_ci[0] - 20.765_960).abs() < 1e-3 && (r.sr_ci[1] - 93.850_806).abs() < 1e-3,
            "{:?}",
            r.sr_ci
        );
        // Calls of the two successes {4, 6}: resample means 4, 5, 6 with probabilities 1/4, 1/2, 1/4.
        assert_eq!(r.calls_ci, Some([4.0, 6.0]));
    }

    #[test]
    fn compute_per_successful_episode() {
        let mut a = ep("aac", "a", true, 4, 90);
        (a.model_seconds, a.decide_seconds) = (0.020, 0.001);
        let mut b = ep("aac", "a", true, 6, 110);
        (b.model_seconds, b.decide_seconds) = (0.040, 0.003);
        // A failure's compute is not averaged in.
        let mut c = ep("aac", "a", false, 10, 200);
        (c.model_seconds, c.decide_seconds) = (1.0, 1.0);
        let s = Summary::from_reports(&[a, b, c]);
        let r = s.row("aac", "a", "clean").unwrap();
        assert!((r.model_ms_success.unwrap() - 30.0).abs() < 1e-9);
        assert!((r.decide_ms_success.unwrap() - 2.0).abs() < 1e-9);
        let md = s.compute_markdown();
        assert!(md.starts_with("| task | setting | aac WAM ms | decide ms |\n|---|---|---:|---:|\n"), "{md}");
        assert!(md.contains("| a | clean | 30.00 | 2.00 |"), "{md}");
        let none = Summary::from_reports(&[ep("aac", "a", false, 3, 50)]);
        assert_eq!(none.row("aac", "a", "clean").unwrap().model_ms_success, None);
        assert!(none.compute_markdown().contains("| a | clean | – | – |"));
    }

    #[test]
    fn no_success_gives_none_and_a_dash() {
        let s = Summary::from_reports(&[ep("fixed", "a", false, 3, 50), ep("tempo", "a", true, 2, 40)]);
        assert_eq!(s.row("fixed", "a", "clean").unwrap().calls_success, None);
        let md = s.to_markdown();
        // 0/1: Wilson [0, z²/(1+z²)] = [0, 79.35]; 1/1 mirrors it. One success: Calls [2, 2].
        assert!(
            md.contains("| a | clean | 0.0 [0.0, 79.3] | – | – | 100.0 [20.7, 100.0] (+100.0) | 2.00 [2.00, 2.00] | 40.0 |"),
            "{md}"
        );
        let json: Summary = serde_json::from_str(&s.to_json()).unwrap();
        assert_eq!(json, s);
    }
}
