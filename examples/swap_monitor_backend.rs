//! One trained monitor, every runtime: the same decisions on burn (flex, ndarray), libtorch and
//! ONNX Runtime, from the same weights (burn reads `rpm.safetensors`, tch and ort the step graphs
//! exported from it by `python/export_monitor.py`).
//!
//! `cargo run --release --example swap_monitor_backend -- [MONITOR_DIR] [EPISODES]`
//!
//! By default it runs the shipped monitor (`monitors/rpm-fastwam-s2`) over decision sequences laid
//! on TempoBench-like inputs drawn from a seed; each runtime carries its own recurrent state. It
//! prints `v_t` per runtime, the largest difference to burn-flex, and whether every runtime makes
//! the same continue / replan decision as burn-flex under the AEP rule.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tempo_adapters::monitor::RpmMonitor;
use tempo_backends::{BurnDevice, MonitorCard, Runtime, RuntimeOptions};
use tempo_core::{AepRate, MonitorQuery, Observation, ProgressMonitor, RateContext, RateRule, TaskInfo};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().unwrap_or_else(|| "monitors/rpm-fastwam-s2".into());
    let episodes: usize = args.next().map(|a| a.parse()).transpose()?.unwrap_or(3);
    let card = MonitorCard::load(&dir)?;
    let cfg = card.config;
    // burn-flex first: the reference the others are compared with.
    let mut runtimes = Runtime::compiled();
    runtimes.sort_by_key(|r| *r != Runtime::Burn(BurnDevice::Flex));
    let mut monitors = Vec::new();
    for &r in &runtimes {
        let source = Some(tempo_backends::FeatureSource::Shared);
        monitors.push(RpmMonitor::open(&dir, r, RuntimeOptions::default(), source)?);
    }
    println!(
        "monitor {} ({} parameters) on {}",
        card.name,
        card.parameters,
        runtimes.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", ")
    );
    let rate = AepRate::default();
    let (mut worst, mut decisions, mut agree) = (0.0f32, 0, 0);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for ep in 0..episodes {
        let instruction = card.instructions[ep % card.instructions.len()].clone();
        let task = TaskInfo::new("task", instruction.clone(), "clean", 60.0);
        let obs = Observation::new(vec![0.0; 16], "task", instruction);
        monitors.iter_mut().for_each(|m| m.reset());
        let mut v_prev: Vec<Option<f32>> = vec![None; monitors.len()];
        let mut u = 10;
        for t in 0..6 {
            let n_t = 1 + (t * 3) % card.n_p;
            let features: Vec<f32> = (0..cfg.feature_dim).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            let slice: Vec<f32> =
                (0..n_t * cfg.action_dim).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            let mut row = Vec::new();
            for (m, prev) in monitors.iter_mut().zip(&mut v_prev) {
                let q = MonitorQuery::new(&obs, &task, &slice, cfg.action_dim, n_t, *prev, t, u)
                    .with_features(Some(&features));
                let v = m.estimate(&q)?;
                // Every slice runs here, so the previous estimate described this decision's step.
                let u_ref = if prev.is_some() { u } else { 0 };
                let cx =
                    RateContext { v_prev: prev.unwrap_or(0.0), v_t: v, n_t, u, u_ref, t_bar: task.t_bar };
                let go = rate.rates(&cx).raw_ratio >= 1.0;
                row.push((v, go));
                *prev = Some(v);
            }
            let (v0, go0) = row[0];
            worst = row.iter().map(|(v, _)| (v - v0).abs()).fold(worst, f32::max);
            decisions += 1;
            agree += row.iter().all(|(_, go)| *go == go0) as usize;
            let cells: Vec<String> =
                row.iter().map(|(v, go)| format!("{v:.6}{}", if *go { "+" } else { "-" })).collect();
            println!("episode {ep} decision {t} (n_t {n_t:2}): {}", cells.join("  "));
            u += n_t;
        }
    }
    println!(
        "\nmax |v - v(burn)| = {worst:.2e}; same decision on every runtime: {agree} of {decisions} ('+' continue, '-' replan at kappa = delta' = 1)"
    );
    anyhow::ensure!(worst <= 1e-4, "runtimes disagree by {worst} (> 1e-4)");
    Ok(())
}
