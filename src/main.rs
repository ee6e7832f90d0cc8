//! The `playfusion` command line.

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use playfusion::config::{BetaSchedule, DiffusionConfig, ModelConfig, SamplerKind};
use playfusion::model::diffusion::NoiseScheduler;
use playfusion::train::config::TrainConfig;
use playfusion::train::run::TrainOptions;
use playfusion::{bench, checkpoint, demo, embed};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "playfusion", version, about = "PlayFusion: language-conditioned discrete diffusion policies learned from play (CoRL 2023)")]
struct Cli {
    /// Intra-op threads for libtorch (default: all cores).
    #[arg(long, global = true)]
    threads: Option<i32>,
    #[command(subcommand)]
    command: Command,
}

/// Beta schedules, spelled as diffusers and the model config spell them (`squaredcos_cap_v2`); the
/// kebab-case `squaredcos-cap-v2` is accepted too.
#[derive(Clone, Copy, ValueEnum)]
enum ScheduleArg {
    #[value(name = "squaredcos_cap_v2", alias = "squaredcos-cap-v2")]
    SquaredcosCapV2,
    Linear,
}

#[derive(Subcommand)]
enum Command {
    /// Train the network on generated play for a few hundred steps, save, reload, sample and plot.
    Demo {
        /// Model preset (YAML).
        #[arg(long, default_value = "config/model/cpu.yaml")]
        model: PathBuf,
        #[arg(long, default_value_t = 800)]
        steps: i64,
        #[arg(long, default_value_t = 32)]
        batch: i64,
        /// Where the checkpoint and the PNG go.
        #[arg(long, default_value = ".cache/demo")]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = SamplerKind::Ddim)]
        sampler: SamplerKind,
        #[arg(long, default_value_t = 0)]
        seed: i64,
    },
    /// Print a noise schedule: betas, alphas_cumprod and the sampler's timesteps.
    InspectScheduler {
        #[arg(long, value_enum, default_value_t = ScheduleArg::SquaredcosCapV2)]
        schedule: ScheduleArg,
        /// N, number of diffusion timesteps.
        #[arg(long, default_value_t = 50)]
        train_steps: usize,
        #[arg(long, value_enum, default_value_t = SamplerKind::Ddpm)]
        sampler: SamplerKind,
        /// K, DDIM steps.
        #[arg(long, default_value_t = 10)]
        inference_steps: usize,
        #[arg(long, default_value_t = 1e-4)]
        beta_start: f64,
        #[arg(long, default_value_t = 0.02)]
        beta_end: f64,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Measure training-step time and sampling latency (medians) and peak memory for a model preset.
    Bench {
        #[arg(long, default_value = "config/model/cpu.yaml")]
        model: PathBuf,
        #[arg(long, default_value_t = 64)]
        batch: i64,
        #[arg(long, default_value_t = 10)]
        train_iters: usize,
        #[arg(long, default_value_t = 7)]
        sample_iters: usize,
        #[arg(long)]
        json: bool,
    },
    /// Measure the sentence encoder: one instruction's latency and the throughput of batches.
    BenchLanguage {
        #[arg(long, default_value_t = 50)]
        iters: usize,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long)]
        model_dir: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Embed instructions with all-MiniLM-L6-v2 (384-d); with --checkpoint, also the policy's language
    /// code, the distance to it and the nearest instruction seen in training.
    Embed {
        /// One or more instructions.
        #[arg(required = true)]
        text: Vec<String>,
        /// all-MiniLM-L6-v2 folder (default: $PLAYFUSION_MINILM_DIR, then the project venv).
        #[arg(long)]
        model_dir: Option<PathBuf>,
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Run the ROS 2 policy node (stop with Ctrl-C / SIGTERM). Takes the standard ROS arguments after
    /// the options: `--ros-args -r __node:=NAME -r __ns:=/NS -r FROM:=TO -p NAME:=VALUE --params-file FILE`.
    /// Topics are relative (`joint_states`, `camera/image_raw`, `~/instruction`, ...; README "Topics").
    Serve {
        /// Node preset, a ROS 2 params file applied before any --params-file, e.g.
        /// config/node/franka_fr3.yaml. Without one the node starts from the built-in defaults.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Policy checkpoint (.safetensors).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Completion detector (`playfusion train-completion`): compound instructions ("A, then B")
        /// run one step at a time, moving on when the detector sees the step done.
        #[arg(long)]
        completion_detector: Option<PathBuf>,
        /// Stop after this many seconds (for tests and benchmarks).
        #[arg(long)]
        run_for_s: Option<f64>,
        /// Write control-loop timing statistics (JSON) here on exit.
        #[arg(long)]
        stats_json: Option<PathBuf>,
        /// ROS arguments (everything after --ros-args).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        ros_args: Vec<String>,
    },
    /// Play-data tools.
    Dataset {
        #[command(subcommand)]
        command: DatasetCommand,
    },
    /// Train PlayFusion (or the GCBC baseline) on an imported play dataset: progress bar, metrics CSV,
    /// PNG plots, checkpoints (EMA weights) every N steps plus last and best. Ctrl-C saves and stops.
    Train {
        /// Train config (YAML), e.g. config/train/cpu.yaml.
        #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
        config: Option<PathBuf>,
        /// Continue the run in this folder exactly where it stopped (its train_config.yaml and
        /// train_state.safetensors).
        #[arg(long, value_name = "RUN_DIR")]
        resume: Option<PathBuf>,
        /// Stop after this many updates in total, saving the state (as an interruption would).
        #[arg(long)]
        stop_after: Option<i64>,
        /// Total updates of the run, replacing the config's `steps`. With --resume it extends (or
        /// shortens) a run: the cosine decay is re-spread over the new total from the step reached
        /// (a warm restart), and the run's train_config.yaml records the new total.
        #[arg(long)]
        steps: Option<i64>,
        /// all-MiniLM-L6-v2 folder (default: $PLAYFUSION_MINILM_DIR, then the bootstrap's copy).
        #[arg(long)]
        model_dir: Option<PathBuf>,
        /// Print the run summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Train the completion detector beside a policy: p(done | images, joint state, instruction), from
    /// the dataset's hindsight annotations. The node (`completion_detector` parameter) uses it to run
    /// compound instructions ("A, then B") one step at a time and to report when a task looks done.
    TrainCompletion {
        /// The policy checkpoint it serves beside (its inputs, warm start and validation split).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Imported dataset folder (the policy's training data).
        #[arg(long)]
        dataset: PathBuf,
        /// Detector file to write (default: <checkpoint stem>.completion.safetensors beside it).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, default_value_t = 3000)]
        steps: i64,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long, default_value_t = 3e-4)]
        learning_rate: f64,
        #[arg(long, default_value_t = 256)]
        hidden_dim: i64,
        /// Seconds before a segment's end left unlabelled (the completion moment is fuzzy).
        #[arg(long, default_value_t = 0.5)]
        margin_s: f64,
        /// Label every N-th step of each recording.
        #[arg(long, default_value_t = 2)]
        stride: usize,
        /// Share of the not-done half of each batch drawn from hard pairs (nearly done, or just after
        /// another task finished).
        #[arg(long, default_value_t = 0.5)]
        hard_fraction: f64,
        /// Fraction of recordings held out; with the policy's seed this is the policy's split.
        #[arg(long, default_value_t = 0.05)]
        validation_fraction: f64,
        /// Hold out these recordings by name instead (e.g. the policy's validation.recordings).
        #[arg(long, num_args = 1..)]
        held_out: Vec<String>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The node's rule, used to score held-out segments: p >= threshold ...
        #[arg(long, default_value_t = 0.9)]
        threshold: f64,
        /// ... this many decisions in a row.
        #[arg(long, default_value_t = 3)]
        confirmations: usize,
        /// Continue from this detector instead of a fresh one (with --steps 0: only score it).
        #[arg(long)]
        init: Option<PathBuf>,
        #[arg(long)]
        model_dir: Option<PathBuf>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Which language and U-Net codes each instruction uses (the paper's codebook figure), as PNG and JSON.
    Codebook {
        #[arg(long)]
        checkpoint: PathBuf,
        /// Imported dataset folder whose instructions and windows to run.
        #[arg(long)]
        data: PathBuf,
        /// PNG to write; the JSON goes beside it.
        #[arg(long, default_value = "codebook.png")]
        out: PathBuf,
        /// Windows sampled per instruction.
        #[arg(long, default_value_t = 16)]
        windows: usize,
        #[arg(long)]
        model_dir: Option<PathBuf>,
    },
    /// Print what a checkpoint holds (config, horizons, joints) after fully validating it.
    InspectCheckpoint { file: PathBuf },
}

#[derive(Subcommand)]
enum DatasetCommand {
    /// Topics, types, counts, rates and time spans of rosbag2 recordings (MCAP or sqlite3), with a
    /// decode check of every image, joint-state and command message.
    Inspect {
        /// Bag folders (with metadata.yaml) or single .mcap / .db3 files.
        #[arg(required = true)]
        bags: Vec<PathBuf>,
        /// Also check a hindsight-annotations YAML against these bags (segment bag names are the bags'
        /// folder or file names).
        #[arg(long)]
        annotations: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Align, resample and cache play recordings for training (see config/dataset/).
    Import {
        /// Dataset config (YAML): bags, annotations, topics, joints, dt.
        #[arg(long)]
        config: PathBuf,
        /// Cache folder to write.
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt().with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,rustdds=warn,ros2_client=warn"))).with_writer(std::io::stderr).init();
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        tch::set_num_threads(n);
    }
    match cli.command {
        Command::Demo { model, steps, batch, out, sampler, seed } => {
            let config = ModelConfig::from_yaml_file(&model)?;
            demo::run(&demo::DemoOptions { config: &config, steps, batch, out_dir: &out, sampler, seed })?;
        }
        Command::InspectScheduler { schedule, train_steps, sampler, inference_steps, beta_start, beta_end, json } => {
            let beta_schedule = match schedule {
                ScheduleArg::SquaredcosCapV2 => BetaSchedule::SquaredcosCapV2,
                ScheduleArg::Linear => BetaSchedule::Linear,
            };
            let cfg = DiffusionConfig { beta_schedule, train_steps, beta_start, beta_end, inference_steps, ..Default::default() };
            let probe = ModelConfig { diffusion: cfg.clone(), ..Default::default() };
            probe.validate("command line")?;
            let s = NoiseScheduler::new(&cfg);
            let timesteps = s.timesteps(sampler, inference_steps);
            if json {
                let v = serde_json::json!({
                    "schedule": format!("{beta_schedule:?}"), "train_steps": train_steps, "sampler": format!("{sampler:?}"),
                    "betas": s.betas, "alphas_cumprod": s.alphas_cumprod, "timesteps": timesteps,
                });
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                println!("{:>5} {:>12} {:>14}", "t", "beta", "alpha_cumprod");
                for t in 0..train_steps {
                    println!("{t:>5} {:>12.8} {:>14.8}", s.betas[t], s.alphas_cumprod[t]);
                }
                println!("{sampler:?} timesteps ({}): {timesteps:?}", timesteps.len());
            }
        }
        Command::Bench { model, batch, train_iters, sample_iters, json } => {
            let config = ModelConfig::from_yaml_file(&model)?;
            let name = model.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
            let r = bench::run(&name, &config, batch, train_iters, sample_iters, tch::Device::Cpu);
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!("preset {} ({} parameters, {} threads)", r.preset, r.parameters, r.threads);
                println!("  train step, batch {}: median {:.1} ms over {} steps", r.train_batch, r.train_step_ms_median, r.train_step_ms.len());
                println!("  one chunk, DDPM {}: median {:.1} ms", r.ddpm_steps, r.ddpm_chunk_ms_median);
                println!("  one chunk, DDIM {}: median {:.1} ms", r.ddim_steps, r.ddim_chunk_ms_median);
                println!("  one chunk, DDIM {} with inpainting: median {:.1} ms against {:.1} ms plain, interleaved ({:.2}x)", r.ddim_steps, r.ddim_inpainted_chunk_ms_median, r.ddim_plain_interleaved_ms_median, r.inpainting_overhead_ratio);
                println!("  peak resident memory {:.0} MiB", r.peak_rss_mib);
            }
        }
        Command::BenchLanguage { iters, batch, model_dir, json } => {
            let encoder = playfusion::model::sentence_encoder::SentenceEncoder::load(model_dir.as_deref(), tch::Device::Cpu)?;
            let r = bench::run_language(&encoder, iters, batch);
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!("all-MiniLM-L6-v2 ({} threads)", r.threads);
                println!("  one instruction: median {:.2} ms over {}", r.single_ms_median, r.single_ms.len());
                println!("  batch of {}: median {:.1} ms ({:.0} sentences/s)", r.batch, r.batch_ms_median, r.batch_sentences_per_s);
                println!("  peak resident memory {:.0} MiB", r.peak_rss_mib);
            }
        }
        Command::Embed { text, model_dir, checkpoint, json } => embed::run(&text, model_dir.as_deref(), checkpoint.as_deref(), json)?,
        Command::Serve { config, checkpoint, completion_detector, run_for_s, stats_json, ros_args } => {
            let ros_args = playfusion::ros::ros_args::RosArgs::parse(&ros_args)?;
            let files: Vec<PathBuf> = config.into_iter().collect();
            let node_config = playfusion::ros::parameters::node_config(&files, &ros_args)?;
            let config_origin = files.iter().chain(&ros_args.params_files).map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
            let config_origin = if config_origin.is_empty() { "the default parameters".to_string() } else { config_origin };
            playfusion::ros::node::serve(playfusion::ros::node::ServeOptions { config: node_config, config_origin, checkpoint, completion_detector, ros_args, run_for_s, stats_json })?;
        }
        Command::Dataset { command: DatasetCommand::Inspect { bags, annotations, json } } => {
            let reports = bags.iter().map(|b| playfusion::data::inspect::inspect(b)).collect::<Result<Vec<_>, _>>()?;
            if let Some(path) = annotations {
                let durations = bags
                    .iter()
                    .zip(&reports)
                    .map(|(b, r)| (b.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default(), r.duration_s))
                    .collect();
                let a = playfusion::data::annotations::Annotations::from_yaml_file(&path)?;
                a.validate(&path, &durations)?;
                let distinct: std::collections::BTreeSet<&str> = a.segments.iter().map(|s| s.instruction.as_str()).collect();
                eprintln!("{}: {} segments, {} distinct instructions, all within their bags", path.display(), a.segments.len(), distinct.len());
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&reports)?);
            } else {
                for r in &reports {
                    println!("{} ({:.1} s)", r.path, r.duration_s);
                    for t in &r.topics {
                        println!("  {:<40} {:<34} {:>6} msgs {:>7.1} Hz  {}", t.name, t.type_name, t.count, t.rate_hz, t.detail.as_deref().unwrap_or(""));
                        if let Some(e) = &t.first_error {
                            println!("    {} undecodable, first: {e}", t.undecodable);
                        }
                    }
                }
            }
        }
        Command::Dataset { command: DatasetCommand::Import { config, out, json } } => {
            let summaries = playfusion::data::import::import_dataset(&config, &out)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&summaries)?);
            } else {
                let steps: usize = summaries.iter().map(|s| s.steps).sum();
                let hours: f64 = summaries.iter().map(|s| s.duration_s).sum::<f64>() / 3600.0;
                println!("{}: {} episodes, {steps} steps, {hours:.3} h", out.display(), summaries.len());
                for s in &summaries {
                    println!("  {}: {} steps ({:.1} s), {} segments, rates {:?}, {} unsorted / {} duplicate stamps", s.bag, s.steps, s.duration_s, s.segments, s.rates_hz, s.warnings.unsorted_stamps, s.warnings.duplicate_stamps);
                }
            }
        }
        Command::Train { config, resume, stop_after, steps, model_dir, json } => {
            let (mut config, resume) = match (config, resume) {
                (Some(path), None) => (TrainConfig::from_yaml_file(&path)?, false),
                (None, Some(dir)) => (TrainConfig::from_yaml_file(&dir.join("train_config.yaml")).with_context(|| format!("resuming {}", dir.display()))?, true),
                _ => unreachable!("clap requires exactly one of --config and --resume"),
            };
            if let Some(n) = steps {
                anyhow::ensure!(n >= 1, "--steps {n}: a run needs at least 1 step");
                config.steps = n;
            }
            let device = tch::Device::cuda_if_available();
            let s = playfusion::train::run::train(&TrainOptions { config, resume, stop_after, language_model_dir: model_dir, device })?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!("{} of {} steps in {:.0} s ({:.0} samples/s median); last checkpoint {}", s.steps_done, s.steps_total, s.wall_s, s.samples_per_s_median.unwrap_or(0.0), s.last_checkpoint.display());
                if let (Some(u), Some(l)) = (s.untrained, s.last) {
                    println!("held-out open-loop RMS: {:.4} rad untrained -> {:.4} rad now (best {:.4} at step {})", u.action_rmse_rad, l.action_rmse_rad, s.best_val_action_rmse_rad.unwrap_or(f64::NAN), s.best_step.unwrap_or(0));
                }
            }
        }
        Command::TrainCompletion { checkpoint, dataset, out, steps, batch, learning_rate, hidden_dim, margin_s, stride, hard_fraction, validation_fraction, held_out, seed, threshold, confirmations, init, model_dir, json } => {
            anyhow::ensure!((0.0..=1.0).contains(&hard_fraction), "--hard-fraction {hard_fraction}: a share in [0, 1]");
            anyhow::ensure!(steps >= 0 && batch >= 2, "--steps must be at least 0 and --batch at least 2");
            anyhow::ensure!((0.0..1.0).contains(&threshold), "--threshold {threshold}: a probability in [0, 1)");
            let out = out.unwrap_or_else(|| playfusion::train::completion::default_out(&checkpoint));
            let o = playfusion::train::completion::CompletionOptions {
                checkpoint, dataset, out: out.clone(), steps, batch_size: batch, learning_rate, hidden_dim, margin_s, stride, hard_fraction, validation_fraction, held_out, seed, threshold, confirmations, init, language_model_dir: model_dir, device: tch::Device::cuda_if_available(),
            };
            let r = playfusion::train::completion::train_completion(&o)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                let (p, s) = (&r.held_out_pairs, &r.held_out_segments);
                println!("{}: {} steps in {:.0} s", out.display(), r.steps, r.wall_s);
                println!("  held-out pairs ({}): accuracy {:.3}, precision {:.3}, recall {:.3}", p.pairs, p.accuracy, p.precision, p.recall);
                for s in std::iter::once(s).chain(&r.held_out_sweep) {
                    println!("  held-out segments ({}), p >= {} for {} decisions: on time {}, early {}, missed {}; median delay {}", s.segments, s.threshold, s.confirmations, s.on_time, s.early, s.missed, s.median_delay_s.map_or("-".into(), |d| format!("{d:.2} s")));
                }
            }
        }
        Command::Codebook { checkpoint, data, out, windows, model_dir } => {
            playfusion::codebook::run(&checkpoint, &data, &out, windows, model_dir.as_deref())?;
        }
        Command::InspectCheckpoint { file } => {
            let policy = checkpoint::load(&file, tch::Device::Cpu).with_context(|| format!("inspecting {}", file.display()))?;
            let c = &policy.config;
            println!("{}: PlayFusion policy, {} parameters", file.display(), policy.parameter_count());
            println!("  joints {:?} + gripper, dt {} s, T_o {}, horizon {}, T_a {}", c.joint_names, c.dt_s, c.obs_horizon, c.horizon, c.action_horizon);
            println!("  cameras {:?}", c.cameras.iter().map(|c| format!("{} {}x{}", c.name, c.height, c.width)).collect::<Vec<_>>());
            println!("  U-Net {:?}, VQ {} ({} codes, {:.0}% of channels); language VQ {} ({} codes)", c.unet.down_dims, c.unet.vq.enabled, c.unet.vq.codebook_size, c.unet.quantised_fraction * 100.0, c.language.vq.enabled, c.language.vq.codebook_size);
            println!("  diffusion {:?}, N {}, sampler {:?} K {}", c.diffusion.beta_schedule, c.diffusion.train_steps, c.diffusion.sampler, c.diffusion.inference_steps);
        }
    }
    Ok(())
}
