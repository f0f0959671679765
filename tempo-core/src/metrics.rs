//! Metrics per task, setting and scheme: SR (%), Calls and Steps, as the paper reports them.

use serde::{Deserialize, Serialize};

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
    /// Mean WAM calls per successful episode (the paper's Calls); `None` without successes.
    pub calls_success: Option<f64>,
    /// Mean WAM calls over all episodes.
    pub calls_all: f64,
    /// Mean executed steps per successful episode (the paper's Steps); `None` without successes.
    pub steps_success: Option<f64>,
    /// Mean early discards (replan decisions) per episode.
    pub replans: f64,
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
            calls_ok: f64,
            calls_all: f64,
            steps_ok: f64,
            replans: f64,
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
                a.calls_ok += r.calls as f64;
                a.steps_ok += r.steps as f64;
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
                calls_success: mean(a.calls_ok, a.ok),
                calls_all: a.calls_all / a.n as f64,
                steps_success: mean(a.steps_ok, a.ok),
                replans: a.replans / a.n as f64,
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

    /// A markdown table: one line per (task, setting), SR / Calls / Steps per scheme, with the
    /// difference to the first scheme (the baseline) in parentheses.
    pub fn to_markdown(&self) -> String {
        let schemes = self.schemes();
        let mut groups: Vec<(&str, &str)> = Vec::new();
        for r in &self.rows {
            if !groups.contains(&(r.task.as_str(), r.setting.as_str())) {
                groups.push((&r.task, &r.setting));
            }
        }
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
                let cell = |v: Option<f64>, b: Option<f64>, prec: usize| match (v, b) {
                    (None, _) => "–".to_string(),
                    (Some(v), Some(b)) if i > 0 => format!("{v:.prec$} ({:+.prec$})", v - b),
                    (Some(v), _) => format!("{v:.prec$}"),
                };
                s.push_str(&format!(
                    " {} | {} | {} |",
                    cell(Some(r.sr), base.map(|b| b.sr), 1),
                    cell(r.calls_success, base.and_then(|b| b.calls_success), 2),
                    cell(r.steps_success, base.and_then(|b| b.steps_success), 1),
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
    }

    #[test]
    fn no_success_gives_none_and_a_dash() {
        let s = Summary::from_reports(&[ep("fixed", "a", false, 3, 50), ep("tempo", "a", true, 2, 40)]);
        assert_eq!(s.row("fixed", "a", "clean").unwrap().calls_success, None);
        let md = s.to_markdown();
        assert!(md.contains("| a | clean | 0.0 | – | – | 100.0 (+100.0) | 2.00 | 40.0 |"), "{md}");
        let json: Summary = serde_json::from_str(&s.to_json()).unwrap();
        assert_eq!(json, s);
    }
}
