//! What the node serves: the policy, its completion detector, the language model and the instruction
//! check, loaded and checked against the node's config; and, for a managed node (serve --lifecycle),
//! the same loading done at configure and undone at cleanup, with its inference thread.

use super::config::NodeConfig;
use super::inference::{self, Planner, RequestSlot};
use super::lifecycle_services::Managed;
use crate::checkpoint::{self, Served};
use crate::model::config::{ModelConfig, SamplerKind};
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::instruction_check::InstructionCheck;
use crate::model::instruction_index::InstructionIndex;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::model::unasked_tasks::LearnedTasks;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc};
use std::time::Instant;

/// Loads a completion detector and checks that it reads the policy's observations.
fn load_completion(
    path: &Path,
    model: &crate::model::config::ModelConfig,
    rule: crate::model::completion::CompletionRule,
) -> anyhow::Result<(inference::Completion, Option<Vec<Vec<String>>>)> {
    let (detector, report) = checkpoint::load_completion(path, tch::Device::Cpu)?;
    let d = &detector.config;
    if d.cameras != model.cameras
        || d.obs_horizon != model.obs_horizon
        || d.state_dim != model.state_dim
        || d.language.embedding_dim != model.language.embedding_dim
    {
        anyhow::bail!("completion detector {} reads other observations than the policy (cameras, T_o, state or embedding size differ): train it beside this checkpoint with `playfusion train-completion --checkpoint ...`", path.display());
    }
    let segments = &report["held_out_segments"];
    tracing::info!(
        "completion detector {} (threshold {}, {} confirmations); held-out segments at training: {} on time, {} early, {} missed",
        path.display(),
        rule.threshold,
        rule.confirmations,
        segments["on_time"],
        segments["early"],
        segments["missed"]
    );
    let groups: Option<Vec<Vec<String>>> =
        serde_json::from_value(report["tasks"].clone()).ok().filter(|g: &Vec<Vec<String>>| !g.is_empty());
    Ok((inference::Completion { detector, rule, tasks: None }, groups))
}

/// The inference thread's planner, owning the policy, the language model and the instruction index.
pub fn planner(l: Loaded, cfg: &NodeConfig) -> Planner {
    Planner {
        policy: l.policy,
        encoder: l.encoder,
        sampler: l.sampling.0,
        inference_steps: l.sampling.1,
        check: l.check,
        verdict: None,
        grounding: cfg.instruction_grounding,
        completion: l.completion,
        step_plan: None,
        ready_pose: cfg.ready_pose.between_steps.then(|| cfg.ready_pose.clone()),
    }
}

/// What the node serves, loaded and checked against its config (before any ROS entity exists, or at
/// a managed node's configure).
pub struct Loaded {
    pub policy: Served,
    pub model: ModelConfig,
    pub completion: Option<inference::Completion>,
    pub encoder: SentenceEncoder,
    pub check: InstructionCheck,
    /// The sampler and its steps (`serving_sampler`).
    pub sampling: (SamplerKind, usize),
}

/// How the node samples: a consistency student with its chain (the checkpoint's default steps, or
/// `inference_steps` when `sampler` is `consistency`), anything else with the configured sampler.
/// `sampler: consistency` on a diffusion teacher is an error naming the fix.
fn serving_sampler(policy: &Served, cfg: &NodeConfig, origin: &str) -> anyhow::Result<(SamplerKind, usize)> {
    let student = match policy {
        Served::PlayFusion(p) => p.consistency.as_ref(),
        Served::Baseline(_) => None,
    };
    match (student, cfg.sampler) {
        (Some(s), SamplerKind::Consistency) => {
            s.sampling.chain(cfg.inference_steps).map_err(|e| anyhow::anyhow!("{origin}: inference_steps {}: {e}", cfg.inference_steps))?;
            Ok((SamplerKind::Consistency, cfg.inference_steps))
        }
        (Some(s), configured) => {
            tracing::info!(
                "consistency student (distilled from {}): {} steps at timesteps {:?}, re-noised {}, output read as {}; sampler {:?} applies to diffusion policies (set sampler: consistency and inference_steps 1..={} to choose the steps)",
                s.teacher,
                s.sampling.steps,
                &s.sampling.chain_timesteps[..s.sampling.steps],
                s.sampling.renoise,
                s.sampling.parameterisation,
                configured,
                s.sampling.chain_timesteps.len()
            );
            Ok((SamplerKind::Consistency, s.sampling.steps))
        }
        (None, SamplerKind::Consistency) => anyhow::bail!(
            "{origin}: sampler consistency needs a consistency student (`playfusion distill`); this checkpoint holds a {} policy: set sampler to ddim or ddpm",
            policy.name()
        ),
        (None, configured) => Ok((configured, cfg.inference_steps)),
    }
}

/// Where the policy comes from: the checkpoint, its completion detector, and the config's origin for messages.
#[derive(Debug, Clone)]
pub struct Source {
    pub checkpoint: PathBuf,
    pub completion_detector: Option<PathBuf>,
    pub config_origin: String,
}

/// Everything that can fail before ROS: the checkpoint, its fit to this config, the language model,
/// the completion detector and the training instructions' embeddings.
pub fn load_policy(opts: &Source, cfg: &NodeConfig) -> anyhow::Result<Loaded> {
    let mut policy = checkpoint::load_served(&opts.checkpoint, tch::Device::Cpu)?;
    let model = policy.config().clone();
    // Plans on consecutive frames share T_o - 1 of them: encode each frame once.
    policy.cache_frames(2 * model.obs_horizon as usize);
    check_fit(&model, cfg, &opts.config_origin)?;
    let sampling = serving_sampler(&policy, cfg, &opts.config_origin)?;
    let completion = opts.completion_detector.as_deref().map(|path| load_completion(path, &model, cfg.completion)).transpose()?;
    let encoder = SentenceEncoder::load(cfg.language_model_dir.as_deref(), tch::Device::Cpu)?;
    // Before any tensor work: more libtorch threads than free cores makes OpenMP spin against the
    // other processes (the start-up embedding below took 6.2 s with 2 threads beside a trainer and the
    // kitchen sim on 2 cores).
    tch::set_num_threads(cfg.inference_threads);
    let t_index = Instant::now();
    let index = InstructionIndex::build(
        &encoder,
        &mut EmbeddingCache::new(policy.training_instructions().len().max(1)),
        policy.training_instructions(),
    )?;
    tracing::info!(
        "{} training instructions embedded in {:.0} ms (min_instruction_similarity {})",
        index.len(),
        t_index.elapsed().as_secs_f64() * 1e3,
        cfg.min_instruction_similarity
    );
    if index.is_empty() && cfg.min_instruction_similarity > -1.0 {
        tracing::warn!("the checkpoint lists no training instructions: min_instruction_similarity cannot be applied and no nearest instruction is reported");
    }
    let completion = completion.map(|(c, groups)| inference::Completion { tasks: learned_tasks(&policy, &index, groups), ..c });
    let acceptance = checkpoint::read_acceptance(&opts.checkpoint)?;
    match &acceptance {
        Some(a) => tracing::info!(
            "instructions are decided by the checkpoint's calibration ({}, held-out ROC area {:.3}); min_instruction_similarity is not used",
            a.calibration_set,
            a.auc
        ),
        None => tracing::warn!(
            "the checkpoint carries no calibrated instruction decision: steps are refused below min_instruction_similarity {} only (run `playfusion calibrate-instructions`)",
            cfg.min_instruction_similarity
        ),
    }
    let mut cache = EmbeddingCache::new(256);
    let check =
        InstructionCheck::new(index, acceptance, cfg.min_instruction_similarity, &mut |t: &str| Ok(cache.get_or_embed(&encoder, t)?))?;
    Ok(Loaded { policy, model, completion, encoder, check, sampling })
}

/// The policy's learned tasks, for the detector to watch for completions no step asks for: the
/// detector's task groups when its report has them (train/completion_tasks.rs), else the single-step
/// training instructions grouped by language code. None: neither is known.
fn learned_tasks(policy: &Served, index: &InstructionIndex, groups: Option<Vec<Vec<String>>>) -> Option<LearnedTasks> {
    let singles: Vec<usize> = (0..index.len()).filter(|&i| index.steps()[i] == 1).collect();
    let rows: Vec<tch::Tensor> = singles.iter().map(|&i| tch::Tensor::from_slice(&index.embeddings()[i])).collect();
    let codes = (!rows.is_empty()).then(|| policy.language_codes(&tch::Tensor::stack(&rows, 0))).flatten();
    let known: std::collections::HashMap<&str, (Vec<f32>, Option<i64>)> = singles
        .iter()
        .enumerate()
        .map(|(k, &i)| (index.texts()[i].as_str(), (index.embeddings()[i].clone(), codes.as_ref().map(|c| c[k]))))
        .collect();
    let tasks = match (groups, &codes) {
        (Some(groups), _) => {
            // Instructions the policy does not list are left out: the index has no embedding for them.
            let members =
                |g: Vec<String>| g.into_iter().filter_map(|t| known.get(t.as_str()).map(|(e, c)| (t.clone(), e.clone(), *c))).collect();
            let tasks = LearnedTasks::new(groups.into_iter().map(members).collect());
            tracing::info!(
                "the completion detector watches {} tasks (its own grouping of the training instructions) for completions no step asks for",
                tasks.len()
            );
            tasks
        }
        (None, Some(codes)) => {
            let tasks = LearnedTasks::by_code(
                singles.iter().zip(codes).map(|(&i, &c)| (index.texts()[i].clone(), index.embeddings()[i].clone(), c)).collect(),
            );
            tracing::info!(
                "the completion detector watches {} tasks (language codes; its report has no task groups, so one task with several codes is several) for completions no step asks for",
                tasks.len()
            );
            tasks
        }
        (None, None) => {
            tracing::warn!(
                "tasks completed unasked are not watched: the detector's report has no task groups and {} has no language codes",
                policy.name()
            );
            return None;
        }
    };
    (!tasks.is_empty()).then_some(tasks)
}

/// The checkpoint's joints and state against the node's `arm_joint_names`.
fn check_fit(model: &ModelConfig, cfg: &NodeConfig, origin: &str) -> anyhow::Result<()> {
    if model.action_dim as usize != cfg.arm_joint_names.len() + 1 {
        anyhow::bail!(
            "{}: the checkpoint drives {} arm joints, arm_joint_names lists {}",
            origin,
            model.action_dim - 1,
            cfg.arm_joint_names.len()
        );
    }
    if model.state_dim as usize != cfg.arm_joint_names.len() + 1 {
        anyhow::bail!(
            "{}: the checkpoint expects a state of {} values, the node builds {} (arm_joint_names plus the gripper width)",
            origin,
            model.state_dim,
            cfg.arm_joint_names.len() + 1
        );
    }
    if !model.joint_names.is_empty() && model.joint_names != cfg.arm_joint_names {
        anyhow::bail!(
            "{}: the checkpoint was trained on joints {:?}, arm_joint_names lists {:?}: they must name the same joints in the same order (edit arm_joint_names)",
            origin,
            model.joint_names,
            cfg.arm_joint_names
        );
    }
    Ok(())
}

/// A managed node's policy: loaded at configure, with its inference thread; unloaded at cleanup.
pub struct ManagedPolicy {
    pub source: Source,
    pub cfg: NodeConfig,
    pub slot: Arc<RequestSlot>,
    pub plans: mpsc::Sender<anyhow::Result<inference::Outcome>>,
    pub worker: Option<std::thread::JoinHandle<()>>,
}

impl Managed for ManagedPolicy {
    fn configure(&mut self) -> anyhow::Result<()> {
        let loaded = load_policy(&self.source, &self.cfg)?;
        self.worker = Some(inference::spawn(planner(loaded, &self.cfg), self.slot.clone(), self.plans.clone()));
        Ok(())
    }

    fn cleanup(&mut self) {
        let Some(worker) = self.worker.take() else { return };
        self.slot.close();
        if worker.join().is_err() {
            tracing::warn!("the inference thread panicked (see its message above)");
        }
        self.slot.reopen();
        tracing::info!("policy unloaded");
    }

    fn failed(&mut self) -> Option<String> {
        self.worker.as_ref().is_some_and(|w| w.is_finished()).then(|| {
            self.worker = None;
            "the inference thread stopped (see its error above): the stream brakes to rest and the node exits non-zero; restart it"
                .to_string()
        })
    }
}
