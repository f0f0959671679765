//! The `tempo` command line.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use tempo_core::Config;
use tempowam::demo::{self, DemoOptions};

#[derive(Parser)]
#[command(name = "tempo", version, about = "Adaptive execution for World Action Models (TempoWAM)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Toy task + mock WAM under fixed-k and TempoWAM (oracle monitor): prints the SR / Calls / Steps table.
    Demo {
        /// Episodes per task, setting and scheme.
        #[arg(long, default_value_t = 500)]
        episodes: usize,
        /// Seed of the first episode (episode i uses seed + i under every scheme).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Core config (TOML) with the scheme constants; defaults are the paper's.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Results folder: episodes.jsonl, summary.{json,md}, config.toml, delta-*.json.
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
        /// Write nothing, only print the table.
        #[arg(long)]
        no_out: bool,
    },
    /// Compares execution schemes: backbones x runtimes x schemes x tasks x settings x trials from a
    /// TOML config; resumable; writes results.jsonl, summary.{md,json} and plots.
    Eval {
        /// Evaluation config (TOML); defaults: the toy with the mock WAM, fixed-24 / fixed-12 / tempowam.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder (an existing one resumes, if its config is the same).
        #[arg(long, default_value = "runs/eval")]
        out: PathBuf,
        /// Override the config's trials (episodes per combination).
        #[arg(long, visible_alias = "episodes")]
        trials: Option<usize>,
        /// Override the config's first seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override the config's backbones (repeat the flag): `mock`, `fastwam`, `motus` or a model folder.
        #[arg(long = "backbone")]
        backbones: Vec<String>,
        /// Override the config's runtimes (repeat): native (mock), ort, tch, burn, burn-ndarray, burn-wgpu.
        #[arg(long = "runtime")]
        runtimes: Vec<String>,
        /// Override the config's schemes (repeat): fixed, fixed:K, tempowam, aac, auto-horizon.
        #[arg(long = "scheme")]
        schemes: Vec<String>,
        /// Override the config's tasks (repeat); with a model backbone and no config: every TempoBench task.
        #[arg(long = "task")]
        tasks: Vec<String>,
        /// Override the config's settings (repeat): clean, randomized.
        #[arg(long = "setting")]
        settings: Vec<String>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Regenerates summary.md, summary.json and the plots of run folders from their results alone.
    Report {
        /// Run folders written by `tempo eval` (one or more).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Also write this markdown file (e.g. docs/RESULTS.md) with the runs' commands, wall time
        /// and figures (copied beside it into results/); several folders give one section each,
        /// headed by its seed range.
        #[arg(long)]
        publish: Option<PathBuf>,
    },
    /// Runs every task's scripted expert and reports its success rate and episode length.
    #[cfg(feature = "mujoco")]
    Experts {
        /// Setting: clean or randomized.
        #[arg(long, default_value = "clean")]
        setting: String,
        /// Only these tasks (repeat the flag); default all.
        #[arg(long = "task")]
        tasks: Vec<String>,
        /// Episodes per task.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// First seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Run the expert as a fixed-K planner: its nominal-mode plan of K actions runs open loop,
        /// then it plans again (the ceiling of an open-loop chunk planner under Fixed-K).
        #[arg(long, value_name = "K")]
        open_loop: Option<usize>,
    },
    /// Records expert demonstrations as a LeRobot v3 dataset.
    #[cfg(feature = "mujoco")]
    Demos {
        /// Dataset folder.
        #[arg(long)]
        out: PathBuf,
        /// Successful episodes per task.
        #[arg(long, default_value_t = 50)]
        episodes: usize,
        /// Setting: clean or randomized.
        #[arg(long, default_value = "clean")]
        setting: String,
        /// Only these tasks (repeat the flag); default all.
        #[arg(long = "task")]
        tasks: Vec<String>,
        /// First seed (demonstration seeds are 1000000000..2000000000).
        #[arg(long, default_value_t = 1_000_000_000)]
        seed: u64,
        /// Replace an existing dataset folder.
        #[arg(long)]
        overwrite: bool,
        /// Record a 64x64 RGB image per frame (build with `--features renderer`).
        #[arg(long)]
        images: bool,
        /// DART: add Gaussian noise of this standard deviation to the executed motion values
        /// (dx, dy, dz, dyaw); the recorded actions stay the expert's corrections.
        #[arg(long, default_value_t = 0.0)]
        perturb: f64,
        /// With --perturb: perturb only this many consecutive steps from a random start within
        /// the task's mean length, and record only what follows (recovery demonstrations).
        #[arg(long, default_value_t = 0)]
        perturb_steps: usize,
        /// DAgger: this model folder drives (fixed-k execution) and every episode of the dataset is
        /// one labelled chunk, the expert's nominal-mode actions from a state the model reached
        /// (train on it with `python/train_wam.py --chunks DIR`); --episodes counts rollouts.
        #[arg(long, value_name = "MODEL")]
        dagger: Option<PathBuf>,
        /// With --dagger: the model's runtime.
        #[arg(long, default_value = "ort")]
        dagger_runtime: String,
        /// With --dagger: actions executed per model call.
        #[arg(long, default_value_t = 24)]
        dagger_k: usize,
        /// With --dagger: a label every this many steps of a rollout.
        #[arg(long, default_value_t = 8)]
        dagger_stride: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Benchmarks (results as JSON).
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// The recurrent progress monitor: train, calibrate, diagnose.
    #[cfg(feature = "burn")]
    Monitor {
        #[command(subcommand)]
        what: MonitorWhat,
    },
    /// Structural checks of the benchmark.
    #[cfg(feature = "mujoco")]
    Diagnose {
        #[command(subcommand)]
        what: DiagnoseWhat,
    },
}

#[derive(Subcommand)]
enum DiagnoseWhat {
    /// Stage success after k open-loop expert actions, by stage and setting (JSON + PNG).
    #[cfg(feature = "mujoco")]
    OpenLoop {
        /// Task id.
        #[arg(long)]
        task: String,
        #[command(flatten)]
        common: OpenLoopArgs,
    },
    /// Stage success after the first k actions of one WAM chunk, by easy / hard stage and setting,
    /// over every task (the paper's Fig. 1 for a backbone; JSON + PNG).
    #[cfg(feature = "mujoco")]
    ChunkReliability {
        /// Backbone: `fastwam`, `motus` or a model card's folder.
        #[arg(long)]
        backbone: String,
        /// Runtime: ort, tch, burn, burn-ndarray, burn-wgpu.
        #[arg(long, default_value = "ort")]
        runtime: String,
        /// Only these tasks (repeat the flag); default all.
        #[arg(long = "task")]
        tasks: Vec<String>,
        #[command(flatten)]
        common: OpenLoopArgs,
    },
    /// AAC's motion threshold move_th in TempoBench's action units, from expert demonstrations:
    /// the median motion the expert makes in the first fraction of a chunk (JSON + table).
    #[cfg(feature = "mujoco")]
    AacFloor {
        /// LeRobot dataset (repeat the flag).
        #[arg(long = "dataset", required = true)]
        datasets: Vec<PathBuf>,
        /// Chunk size of the backbone AAC runs on.
        #[arg(long, default_value_t = 32)]
        horizon: usize,
        /// k* / H: where in the chunk the expert's motion is read.
        #[arg(long, default_value_t = 0.25)]
        fraction: f64,
        /// A window starts every this many frames.
        #[arg(long, default_value_t = 4)]
        stride: usize,
        /// Also report the floor at these thresholds (repeat the flag).
        #[arg(long)]
        compare: Vec<f32>,
        /// Eval config whose [core.aac] gives the action groups.
        #[arg(long, default_value = "configs/eval-full.toml")]
        config: PathBuf,
        /// Output JSON.
        #[arg(long, default_value = "runs/aac_floor.json")]
        out: PathBuf,
    },
}

#[cfg(feature = "burn")]
#[derive(Subcommand)]
enum MonitorWhat {
    /// Trains the RPM in burn on demonstration decision sequences; writes the monitor folder
    /// (rpm.safetensors, rpm.bpk, monitor.json) and per-epoch checkpoints (resumable).
    Train {
        /// LeRobot dataset (repeat the flag).
        #[arg(long = "dataset", required = true)]
        datasets: Vec<PathBuf>,
        /// The model whose encoder gives the features.
        #[arg(long, default_value = "zoo/fastwam-s2")]
        wam: PathBuf,
        /// Runtime of the encoder.
        #[arg(long, default_value = "burn")]
        encoder_runtime: String,
        /// Default feature source of the monitor: shared or own.
        #[arg(long, default_value = "shared")]
        source: String,
        /// Deployment chunk size (default: the model's).
        #[arg(long)]
        horizon: Option<usize>,
        /// Unconditional prefix n_p.
        #[arg(long, default_value_t = 10)]
        n_p: usize,
        /// Replan probability per decision when laying sequences over demonstrations.
        #[arg(long, default_value_t = 0.2)]
        p_replan: f64,
        /// Sequences per demonstration.
        #[arg(long, default_value_t = 2)]
        variants: usize,
        /// Network size: paper (about 2.2M parameters) or small.
        #[arg(long, default_value = "paper")]
        size: String,
        /// Core: gru or lstm (ablation).
        #[arg(long, default_value = "gru")]
        core: String,
        /// Epochs.
        #[arg(long, default_value_t = 20)]
        epochs: usize,
        /// Learning rate (Adam).
        #[arg(long, default_value_t = 1e-3)]
        lr: f64,
        /// Episodes per batch.
        #[arg(long, default_value_t = 32)]
        batch_size: usize,
        /// Teacher-forcing probability on v_{t-1} (0, 0.5, 1).
        #[arg(long, default_value_t = 0.5)]
        teacher_forcing: f64,
        /// Without the hidden-consistency regulariser.
        #[arg(long)]
        no_hcr: bool,
        /// Without the smoothness term.
        #[arg(long)]
        no_smooth: bool,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Device: burn (flex), burn-ndarray, burn-wgpu.
        #[arg(long, default_value = "burn")]
        device: String,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Monitor name (default: the folder's name).
        #[arg(long)]
        name: Option<String>,
        /// Feature cache.
        #[arg(long, default_value = "runs/cache")]
        cache: PathBuf,
    },
    /// Diagnostics of the monitor.
    Diagnose {
        #[command(subcommand)]
        what: MonitorDiagnose,
    },
    /// Fits kappa_task per task on demonstrations and writes the calibration file.
    Calibrate {
        /// Monitor folder.
        #[arg(long)]
        monitor: PathBuf,
        /// LeRobot dataset (repeat the flag).
        #[arg(long = "dataset", required = true)]
        datasets: Vec<PathBuf>,
        /// Only these tasks (repeat); default every task of the datasets.
        #[arg(long = "task")]
        tasks: Vec<String>,
        /// Deployment chunk size (default: that of the monitor's feature model).
        #[arg(long)]
        horizon: Option<usize>,
        /// Feature source (default: the monitor card's): shared or own.
        #[arg(long)]
        source: Option<String>,
        /// Runtime of the encoder.
        #[arg(long, default_value = "burn")]
        encoder_runtime: String,
        /// Output file (default: <monitor>/calibration.json).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Feature cache.
        #[arg(long, default_value = "runs/cache")]
        cache: PathBuf,
    },
}

#[cfg(feature = "burn")]
#[derive(Subcommand)]
enum MonitorDiagnose {
    /// Trains on each demonstration followed by its time-reversed copy (standard labels) and on the
    /// plain demonstrations, and reports both held-out correlations (JSON + PNG).
    Palindrome {
        /// LeRobot dataset (repeat the flag).
        #[arg(long = "dataset", required = true)]
        datasets: Vec<PathBuf>,
        /// The model whose encoder gives the features.
        #[arg(long, default_value = "zoo/fastwam-s2")]
        wam: PathBuf,
        /// Network size: small or paper.
        #[arg(long, default_value = "small")]
        size: String,
        /// Epochs of each run.
        #[arg(long, default_value_t = 10)]
        epochs: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = "runs/palindrome")]
        out: PathBuf,
        /// Feature cache.
        #[arg(long, default_value = "runs/cache")]
        cache: PathBuf,
    },
    /// Progress estimates on the held-out demonstrations against their labels u / T_ep (JSON +
    /// PNG); rollouts get theirs in `tempo report`.
    Traces {
        /// Monitor folder.
        #[arg(long, default_value = "monitors/rpm-fastwam-s2")]
        monitor: PathBuf,
        /// LeRobot dataset (repeat the flag; default: the card's training datasets, in order).
        #[arg(long = "dataset")]
        datasets: Vec<PathBuf>,
        /// Runtime of the feature encoder.
        #[arg(long, default_value = "burn")]
        encoder_runtime: String,
        /// Output folder.
        #[arg(long, default_value = "runs/traces")]
        out: PathBuf,
        /// Feature cache.
        #[arg(long, default_value = "runs/cache")]
        cache: PathBuf,
    },
}

#[cfg(feature = "burn")]
fn parse_source(s: &str) -> anyhow::Result<tempo_backends::FeatureSource> {
    Ok(match s {
        "shared" => tempo_backends::FeatureSource::Shared,
        "own" => tempo_backends::FeatureSource::Own,
        other => anyhow::bail!("feature source {other:?}: use shared or own"),
    })
}

/// What both open-loop diagnostics take.
#[derive(clap::Args)]
struct OpenLoopArgs {
    /// Reference expert episodes per task and setting.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Open-loop lengths.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,24,32")]
    k: Vec<usize>,
    /// Steps between start states along each reference episode.
    #[arg(long, default_value_t = 4)]
    stride: usize,
    /// Extra steps a recovery may take before the stage counts as failed.
    #[arg(long, default_value_t = 10)]
    slack: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Output folder.
    #[arg(long, default_value = "runs/diagnose")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Evaluation throughput on 1 and 2 workers for fixed and TempoWAM, and the share of wall time
    /// spent in model, environment, scheme + monitor and executor.
    Eval {
        /// Episodes per scheme and worker count.
        #[arg(long, default_value_t = 400)]
        episodes: usize,
        /// Write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Per-call latency p50 / p99 of every zoo model on every runtime compiled in, batch 1 and 5,
    /// one intra-op thread, side by side in one run.
    Model {
        /// Model folders (repeat the flag); default the shipped zoo.
        #[arg(long = "model")]
        models: Vec<PathBuf>,
        /// Runtimes (repeat); default every runtime compiled in.
        #[arg(long = "runtime")]
        runtimes: Vec<String>,
        /// Timed calls per (model, runtime, batch).
        #[arg(long, default_value_t = 300)]
        calls: usize,
        /// Write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Per-decision latency of the trained monitor on every runtime, shared features and own
    /// encoding, against one WAM call and the weight-streaming floor of this machine.
    Monitor {
        /// Monitor folder.
        #[arg(long, default_value = "monitors/rpm-fastwam-s2")]
        monitor: PathBuf,
        /// The FastWAM-style model it is compared with.
        #[arg(long, default_value = "zoo/fastwam-s2")]
        wam: PathBuf,
        /// Decisions timed per cell.
        #[arg(long, default_value_t = 500)]
        decisions: usize,
        /// Write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// TempoBench environment steps per second, per task, on 1 and 2 threads.
    #[cfg(feature = "mujoco")]
    Env {
        /// Setting: clean or randomized.
        #[arg(long, default_value = "clean")]
        setting: String,
        /// Steps timed per task and thread.
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// Write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn default_threads(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

fn tty() -> bool {
    std::io::IsTerminal::is_terminal(&std::io::stderr())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Demo { episodes, seed, threads, config, out, no_out } => {
            let config = match &config {
                Some(p) => Config::load(p)?,
                None => Config::default(),
            };
            let threads = default_threads(threads);
            let opts = DemoOptions {
                episodes,
                seed,
                threads,
                out: (!no_out).then_some(out),
                config,
                progress: tty(),
            };
            let result = demo::run(&opts).context("tempo demo failed")?;
            println!(
                "tempo demo: toy task, mock WAM, oracle monitor; {episodes} episodes per row and scheme, seeds {seed}..{}, {:.1} s on {threads} threads\n",
                seed + episodes as u64,
                result.wall_seconds
            );
            println!("{}", result.summary.to_markdown());
            println!(
                "SR in %; Calls = WAM calls per successful episode; Steps = steps per successful episode; (+/-) = difference to the first scheme."
            );
            if let Some(dir) = &opts.out {
                println!("results written to {}", dir.display());
            }
            Ok(())
        }
        Command::Eval {
            config,
            out,
            trials,
            seed,
            backbones,
            runtimes,
            schemes,
            tasks,
            settings,
            threads,
        } => {
            let mut cfg = match &config {
                Some(p) => tempowam::eval::EvalConfig::load(p)?,
                None => tempowam::eval::EvalConfig::default(),
            };
            if let Some(t) = trials {
                cfg.trials = t;
            }
            if let Some(s) = seed {
                cfg.seed = s;
            }
            let model_backbone = backbones.iter().any(|b| b != "mock");
            for (list, over) in [
                (&mut cfg.backbones, backbones),
                (&mut cfg.runtimes, runtimes),
                (&mut cfg.schemes, schemes),
                (&mut cfg.tasks, tasks),
                (&mut cfg.settings, settings),
            ] {
                if !over.is_empty() {
                    *list = over;
                }
            }
            if config.is_none() && model_backbone {
                tempowam::eval::default_model_lists(&mut cfg);
            }
            cfg.validate()?;
            let threads = default_threads(threads);
            let stats = tempowam::eval::run(&cfg, &out, threads, tty()).context("tempo eval failed")?;
            let md = tempowam::eval::write_report(&out)?;
            println!(
                "tempo eval: {} episodes run, {} found done (resumed), {:.1} s on {threads} threads; seeds {}..{}\n",
                stats.ran,
                stats.resumed,
                stats.wall_seconds,
                cfg.seed,
                cfg.seed + cfg.trials as u64
            );
            println!("{}", md.split_once("```\n\n").map_or(md.as_str(), |(_, rest)| rest));
            println!("written to {}", out.display());
            Ok(())
        }
        Command::Report { dirs, publish } => {
            if let Some(target) = &publish {
                let md = tempowam::eval::publish(&dirs, target).context("tempo report failed")?;
                println!("{}", md.split_once("```\n\n").map_or(md.as_str(), |(_, rest)| rest));
                return Ok(());
            }
            for dir in &dirs {
                let md = tempowam::eval::write_report(dir)
                    .with_context(|| format!("tempo report failed on {}", dir.display()))?;
                println!("{}", md.split_once("```\n\n").map_or(md.as_str(), |(_, rest)| rest));
            }
            Ok(())
        }
        #[cfg(feature = "mujoco")]
        Command::Experts { setting, tasks, episodes, seed, threads, json, open_loop } => {
            let threads = default_threads(threads);
            let o = tempowam::experts::ExpertOptions {
                setting,
                tasks,
                episodes,
                seed,
                threads,
                json,
                open_loop,
                progress: tty(),
            };
            let r = tempowam::experts::run(&o).context("tempo experts failed")?;
            println!(
                "tempo experts{}: setting {}, {} episodes per task, seeds {}..{}, {:.1} s on {threads} threads\n",
                r.open_loop
                    .map_or(String::new(), |k| format!(" (nominal plans of {k} actions run open loop)")),
                r.setting,
                r.episodes,
                r.seed,
                r.seed + r.episodes as u64,
                r.wall_seconds
            );
            println!("{}", r.to_markdown());
            Ok(())
        }
        #[cfg(feature = "mujoco")]
        Command::Demos {
            out,
            episodes,
            setting,
            tasks,
            seed,
            overwrite,
            images,
            perturb,
            perturb_steps,
            dagger,
            dagger_runtime,
            dagger_k,
            dagger_stride,
            threads,
        } => {
            let o = tempowam::demos::DemoOptions {
                out,
                episodes,
                setting,
                tasks,
                seed,
                overwrite,
                images,
                perturb: tempo_adapters::suite::Perturbation { sigma: perturb, burst: perturb_steps },
                dagger: dagger.map(|model| tempowam::dagger::DaggerOptions {
                    model,
                    runtime: dagger_runtime,
                    k: dagger_k,
                    stride: dagger_stride,
                }),
                threads: default_threads(threads),
                progress: tty(),
            };
            let s = tempowam::demos::run(&o).context("tempo demos failed")?;
            println!(
                "tempo demos: LeRobot v3 dataset at {} ({} frames, setting {}, seeds from {})\n",
                o.out.display(),
                s.frames,
                o.setting,
                o.seed
            );
            if o.dagger.is_some() {
                println!("| task | labelled chunks | failed model rollouts |\n|---|---:|---:|");
            } else {
                println!("| task | episodes | failed expert episodes skipped |\n|---|---:|---:|");
            }
            for (task, kept, failed) in &s.per_task {
                println!("| {task} | {kept} | {failed} |");
            }
            Ok(())
        }
        #[cfg(feature = "burn")]
        Command::Monitor {
            what:
                MonitorWhat::Train {
                    datasets,
                    wam,
                    encoder_runtime,
                    source,
                    horizon,
                    n_p,
                    p_replan,
                    variants,
                    size,
                    core,
                    epochs,
                    lr,
                    batch_size,
                    teacher_forcing,
                    no_hcr,
                    no_smooth,
                    seed,
                    device,
                    out,
                    name,
                    cache,
                },
        } => {
            use tempo_backends::rpm::{Core, TrainOptions};
            let device = match device.parse()? {
                tempo_backends::Runtime::Burn(d) => d,
                other => {
                    anyhow::bail!("--device {other}: training runs on burn (burn, burn-ndarray, burn-wgpu)")
                }
            };
            let core = match core.as_str() {
                "gru" => Core::Gru,
                "lstm" => Core::Lstm,
                other => anyhow::bail!("--core {other:?}: use gru or lstm"),
            };
            let defaults = TrainOptions::default();
            let options = TrainOptions {
                epochs,
                lr,
                batch_size,
                teacher_forcing,
                smooth: if no_smooth { 0.0 } else { defaults.smooth },
                hcr: if no_hcr { 0.0 } else { defaults.hcr },
                seed,
                device,
                ..defaults
            };
            let name = name.unwrap_or_else(|| {
                out.file_name().map_or("rpm".into(), |n| n.to_string_lossy().into_owned())
            });
            let args = tempowam::monitor::TrainArgs {
                datasets,
                wam,
                encoder_runtime,
                source: parse_source(&source)?,
                horizon,
                n_p,
                p_replan,
                variants,
                size,
                core,
                options,
                out,
                name,
                cache,
                palindrome: false,
                progress: tty(),
            };
            let s = tempowam::monitor::train::run(&args).context("tempo monitor train failed")?;
            println!(
                "tempo monitor train: {} ({} parameters), {} training / {} held-out sequences, {} epochs in {:.1} s\n",
                s.card.name,
                s.card.parameters,
                s.sequences.0,
                s.sequences.1,
                s.epochs.len(),
                s.seconds
            );
            println!(
                "| epoch | train loss | held-out loss | held-out corr | s |\n|---:|---:|---:|---:|---:|"
            );
            for e in &s.epochs {
                println!(
                    "| {} | {:.4} | {:.4} | {:.3} | {:.1} |",
                    e.epoch, e.train_loss, e.heldout_loss, e.heldout_corr, e.seconds
                );
            }
            println!("\nwritten to {}", s.card.dir().display());
            Ok(())
        }
        #[cfg(feature = "burn")]
        Command::Monitor {
            what:
                MonitorWhat::Diagnose {
                    what: MonitorDiagnose::Palindrome { datasets, wam, size, epochs, seed, out, cache },
                },
        } => {
            let options = tempo_backends::rpm::TrainOptions { epochs, seed, ..Default::default() };
            let args = tempowam::monitor::TrainArgs {
                datasets,
                wam,
                encoder_runtime: "burn".into(),
                source: tempo_backends::FeatureSource::Own,
                horizon: None,
                n_p: 10,
                p_replan: 0.2,
                variants: 1,
                size,
                core: tempo_backends::rpm::Core::Gru,
                options,
                out: out.clone(),
                name: "palindrome".into(),
                cache,
                palindrome: false,
                progress: tty(),
            };
            let r = tempowam::monitor::palindrome::run(&args)
                .context("tempo monitor diagnose palindrome failed")?;
            println!(
                "tempo monitor diagnose palindrome: {epochs} epochs each, seed {seed}, own-encoding features\n"
            );
            println!(
                "| epoch | held-out corr (demonstrations) | held-out corr (palindromes) |\n|---:|---:|---:|"
            );
            for (a, b) in r.normal.iter().zip(&r.palindrome) {
                println!("| {} | {:.3} | {:.3} |", a.epoch, a.heldout_corr, b.heldout_corr);
            }
            println!("\nwritten to {}", out.display());
            Ok(())
        }
        #[cfg(feature = "burn")]
        Command::Monitor {
            what:
                MonitorWhat::Diagnose {
                    what: MonitorDiagnose::Traces { monitor, datasets, encoder_runtime, out, cache },
                },
        } => {
            let r =
                tempowam::monitor::traces::run(&monitor, &datasets, &encoder_runtime, &out, &cache, tty())
                    .context("tempo monitor diagnose traces failed")?;
            println!("tempo monitor diagnose traces: {} on its held-out demonstrations\n", r.monitor);
            println!(
                "| task | demonstrations | corr(v_t, u / T_ep) | mean abs error |\n|---|---:|---:|---:|"
            );
            for (id, t) in &r.tasks {
                println!("| {id} | {} | {:.3} | {:.3} |", t.traces.len(), t.corr, t.mean_abs_error);
            }
            println!(
                "| all | {} | {:.3} | |",
                r.tasks.values().map(|t| t.traces.len()).sum::<usize>(),
                r.corr
            );
            println!("\nwritten to {}", out.display());
            Ok(())
        }
        #[cfg(feature = "burn")]
        Command::Monitor {
            what:
                MonitorWhat::Calibrate { monitor, datasets, tasks, horizon, source, encoder_runtime, out, cache },
        } => {
            let args = tempowam::monitor::CalibrateArgs {
                monitor,
                datasets,
                tasks,
                horizon,
                source: source.as_deref().map(parse_source).transpose()?,
                encoder_runtime,
                out,
                cache,
                progress: tty(),
            };
            let (cal, path) =
                tempowam::monitor::calibrate::run(&args).context("tempo monitor calibrate failed")?;
            println!(
                "tempo monitor calibrate: monitor {}, chunk size {}, n_p {}, {:?} features\n",
                cal.monitor, cal.horizon, cal.n_p, cal.source
            );
            println!(
                "| task | T_bar | demonstrations | kappa_task | kappa_ep range |\n|---|---:|---:|---:|---|"
            );
            for (task, c) in &cal.tasks {
                println!(
                    "| {task} | {:.1} | {} | {:.3} | {:.3} .. {:.3} |",
                    c.t_bar, c.episodes, c.kappa, c.kappa_ep_range.0, c.kappa_ep_range.1
                );
            }
            println!("\nwritten to {}", path.display());
            Ok(())
        }
        #[cfg(feature = "mujoco")]
        Command::Diagnose { what } => {
            use tempowam::diagnose::{OpenLoopOptions, Planner};
            let (name, tasks, planner, c) = match what {
                DiagnoseWhat::OpenLoop { task, common } => ("open-loop", vec![task], Planner::Expert, common),
                DiagnoseWhat::ChunkReliability { backbone, runtime, tasks, common } => {
                    let dir = tempowam::eval::model_dir(&tempowam::eval::EvalConfig::default(), &backbone)
                        .context(
                            "the mock has no TempoBench chunks: pick fastwam, motus or a model folder",
                        )?;
                    let tasks = if tasks.is_empty() {
                        let card = tempo_backends::ModelCard::load(&dir)?;
                        tempo_adapters::suite::known_by(&card.instructions)
                            .iter()
                            .map(|t| t.id.to_string())
                            .collect()
                    } else {
                        tasks
                    };
                    ("chunk-reliability", tasks, Planner::Model { backbone, dir, runtime }, common)
                }
                DiagnoseWhat::AacFloor { datasets, horizon, fraction, stride, compare, config, out } => {
                    let cfg = tempowam::eval::EvalConfig::load(&config)?;
                    let params = cfg.core.aac.clone();
                    let args = tempowam::aac_floor::FloorArgs {
                        datasets,
                        horizon,
                        fraction,
                        stride,
                        compare,
                        params,
                    };
                    let r =
                        tempowam::aac_floor::run(&args, &out).context("tempo diagnose aac-floor failed")?;
                    println!("tempo diagnose aac-floor: action groups from {}\n", config.display());
                    println!("{}", r.to_markdown());
                    println!("written to {}", out.display());
                    return Ok(());
                }
            };
            let o = OpenLoopOptions {
                tasks,
                planner,
                episodes: c.episodes,
                seed: c.seed,
                ks: c.k,
                stride: c.stride,
                slack: c.slack,
                threads: default_threads(c.threads),
                out: c.out,
                progress: tty(),
            };
            let r = tempowam::diagnose::run(&o).with_context(|| format!("tempo diagnose {name} failed"))?;
            println!(
                "tempo diagnose {name}: {}, {} reference episodes per task and setting (seeds {}..{}), start every {} steps, slack {}\n",
                o.tasks.join(", "),
                o.episodes,
                o.seed,
                o.seed + o.episodes as u64,
                o.stride,
                o.slack
            );
            println!("{}", r.to_markdown());
            println!("stage success in %; written to {}", o.out.display());
            Ok(())
        }
        Command::Bench { what: BenchWhat::Model { models, runtimes, calls, json } } => {
            let models = if models.is_empty() {
                tempowam::eval::EvalConfig::default().models.into_values().collect()
            } else {
                models
            };
            let runtimes = if runtimes.is_empty() {
                tempowam::bench_model::compiled_runtimes()
            } else {
                runtimes.iter().map(|r| r.parse()).collect::<Result<Vec<_>, _>>()?
            };
            let b = tempowam::bench_model::run(&models, &runtimes, calls, json.as_deref())
                .context("tempo bench model failed")?;
            println!(
                "tempo bench model: {calls} calls per cell, {} intra-op thread, interleaved in 10 rounds\n",
                b.threads
            );
            println!("{}", b.to_markdown());
            Ok(())
        }
        Command::Bench { what: BenchWhat::Monitor { monitor, wam, decisions, json } } => {
            let b = tempowam::bench_monitor::run(&monitor, &wam, decisions, json.as_deref())
                .context("tempo bench monitor failed")?;
            println!("tempo bench monitor: one intra-op thread, batch 1\n\n{}", b.to_markdown());
            Ok(())
        }
        Command::Bench { what: BenchWhat::Eval { episodes, json } } => {
            let b =
                tempowam::bench_eval::run(episodes, json.as_deref()).context("tempo bench eval failed")?;
            println!(
                "tempo bench eval: backbone {}, {} episodes per scheme over {}\n",
                b.backbone,
                b.episodes,
                b.tasks.join(", ")
            );
            println!("{}", b.to_markdown());
            Ok(())
        }
        #[cfg(feature = "mujoco")]
        Command::Bench { what: BenchWhat::Env { setting, steps, json } } => {
            let b =
                tempowam::bench_env::run(&setting, steps, json.as_ref()).context("tempo bench env failed")?;
            println!(
                "tempo bench env: setting {}, {} steps per task and thread (expert actions replayed)\n",
                b.setting, b.steps
            );
            println!("{}", b.to_markdown());
            Ok(())
        }
    }
}
