//! The inference thread: the one place where the node's plain data becomes tensors. It owns the policy
//! and the sentence encoder (tch tensors are not Sync), takes planning requests from a latest-wins slot
//! (a newer request replaces one not yet served, so the planner never falls behind), and returns timed
//! chunks with their codes and inference time. Each new instruction is decided once
//! (model/instruction_check.rs): a negation, an opposite of what the policy learned, or a step that is
//! not a learned task is refused instead of planned, with the reason. With a completion detector, a
//! compound instruction ("A, then B", "B after A", "A and B") is planned one step at a time: each
//! request first asks the detector whether the current step is done, and moves the plan on when its
//! rule fires; with `ready_pose.between_steps`, the arm first goes back to the ready pose
//! (control/ready_pose.rs) and the next step is planned from there, and with `ready_pose.retry_after_s`
//! a step not seen done in that long goes back there and starts over. While it runs, the detector also
//! watches every learned task, and one that no step asks for and that completes is reported
//! (model/unasked_tasks.rs).

use crate::checkpoint::Served;
use crate::control::observation::ObservationWindow;
use crate::control::prefix::Prefix;
use crate::control::ready_pose::ReadyPoseConfig;
use crate::control::trajectory::TimedChunk;
use crate::model::completion::{CompletionDetector, CompletionRule};
use crate::model::conditioning::Observation;
use crate::model::config::SamplerKind;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::inference_mode::InferenceMode;
use crate::model::inpainting::Inpainting;
use crate::model::instruction_check::{InstructionCheck, Verdict};
use crate::model::instruction_index::{InstructionGrounding, InstructionIndex, Nearest};
use crate::model::instruction_plan::StepPlan;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::model::unasked_tasks::{LearnedTasks, UnaskedWatch};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::time::Instant;
use tch::{Kind, Tensor};

pub struct Request {
    pub window: ObservationWindow,
    pub instruction: String,
    /// Counts instructions received; the same text sent again is a new version and restarts its steps.
    pub instruction_version: u64,
    /// The executing chunk's actions the new one must continue (blend: inpaint), if any.
    pub prefix: Option<Prefix>,
}

/// A planned chunk and what produced it.
pub struct Plan {
    pub chunk: TimedChunk,
    pub instruction: String,
    pub language_code: i32,
    pub unet_codes: Vec<i32>,
    pub inference_ms: f64,
    /// The nearest training instruction (None: the checkpoint lists none).
    pub nearest: Option<Nearest>,
    /// Steps sampled equal to the executing chunk, and guided toward it after those (inpainting).
    pub frozen_steps: usize,
    pub overlap_steps: usize,
    pub progress: StepProgress,
}

/// Which step of the instruction this chunk executes, and the detector's view of it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepProgress {
    /// 0-based; the instruction has `steps` steps (1 without a completion detector).
    pub step: usize,
    pub steps: usize,
    pub step_instruction: String,
    /// p(done) of this step from the completion detector; NaN without one.
    pub done_probability: f64,
    /// The detector confirmed the last step (never without a detector).
    pub done: bool,
    /// Learned tasks no step asks for that the detector saw completed while this instruction ran, in
    /// order, each named by its instruction the detector was surest of then (empty when not watched).
    pub unasked_tasks: Vec<String>,
    /// Times a step of this instruction was not seen done in `ready_pose.retry_after_s` and was tried
    /// again from the ready pose.
    pub retries: u32,
}

/// The completion detector and the rule the node applies to it (`completion` block of the node config).
pub struct Completion {
    pub detector: CompletionDetector,
    pub rule: CompletionRule,
    /// The learned tasks watched for unasked completions (None: neither the detector's task groups
    /// nor the policy's language codes are known).
    pub tasks: Option<LearnedTasks>,
}

/// An instruction the planner will not execute, and the decision that refused it.
pub struct Refusal {
    pub instruction: String,
    pub verdict: Verdict,
}

impl Refusal {
    /// The refused step's nearest training instruction.
    pub fn nearest(&self) -> Option<Nearest> {
        self.verdict.refused().and_then(|s| s.nearest.clone())
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}; the arm holds (send a task the policy knows)", self.verdict)
    }
}

/// What the planner returns for a request.
pub enum Outcome {
    Planned(Plan),
    Refused(Refusal),
}

/// The latest-wins request slot shared with the node.
#[derive(Default)]
pub struct RequestSlot {
    pending: Mutex<(Option<Request>, bool)>,
    ready: Condvar,
}

impl RequestSlot {
    /// Replaces any unserved request; returns true if one was replaced.
    pub fn submit(&self, r: Request) -> bool {
        let mut g = self.pending.lock().expect("slot lock");
        let replaced = g.0.replace(r).is_some();
        self.ready.notify_one();
        replaced
    }

    pub fn is_pending(&self) -> bool {
        self.pending.lock().expect("slot lock").0.is_some()
    }

    pub fn close(&self) {
        self.pending.lock().expect("slot lock").1 = true;
        self.ready.notify_all();
    }

    /// Opens a closed slot again, empty (a managed node configured after a cleanup).
    pub fn reopen(&self) {
        *self.pending.lock().expect("slot lock") = (None, false);
    }

    fn take(&self) -> Option<Request> {
        let mut g = self.pending.lock().expect("slot lock");
        loop {
            if let Some(r) = g.0.take() {
                return Some(r);
            }
            if g.1 {
                return None;
            }
            g = self.ready.wait(g).expect("slot lock");
        }
    }
}

pub struct Planner {
    /// PlayFusion, or a baseline (served the same way, for the comparison).
    pub policy: Served,
    pub encoder: SentenceEncoder,
    pub sampler: SamplerKind,
    pub inference_steps: usize,
    /// The accept/refuse decision over the checkpoint's training instructions (embedded at start-up).
    pub check: InstructionCheck,
    /// The decision on the latest instruction (by version), made once per instruction.
    pub verdict: Option<(u64, Verdict)>,
    /// The instruction's own embedding, or its nearest training instruction's, conditions the policy
    /// and the detector.
    pub grounding: InstructionGrounding,
    /// With a detector, compound instructions run one step at a time (model/instruction_plan.rs).
    pub completion: Option<Completion>,
    /// The steps of the instruction being executed (with a detector).
    pub step_plan: Option<StepPlan>,
    /// Go to this pose between the steps of a compound instruction (None: plan each step from where
    /// the arm is).
    pub ready_pose: Option<ReadyPoseConfig>,
}

impl Planner {
    /// Plans one chunk from plain observation data.
    pub fn plan(&mut self, r: &Request, cache: &mut EmbeddingCache) -> anyhow::Result<Outcome> {
        let t0 = Instant::now();
        let c = self.policy.config().clone();
        let mut obs = observation(&c, &r.window);
        let verdict = self.verdict(r, cache)?;
        if !verdict.accepted() {
            return Ok(Outcome::Refused(Refusal { instruction: r.instruction.clone(), verdict }));
        }
        let progress = self.step_progress(r, &verdict, &mut obs, cache)?;
        if let Some(chunk) = self.way_to_ready_pose(r, c.horizon as usize, c.dt_s) {
            let (frozen_steps, overlap_steps) = r.prefix.as_ref().map_or((0, 0), |p| (p.frozen_steps, 0));
            return Ok(Outcome::Planned(Plan {
                chunk,
                instruction: r.instruction.clone(),
                language_code: -1,
                unet_codes: Vec::new(),
                inference_ms: t0.elapsed().as_secs_f64() * 1e3,
                nearest: None,
                frozen_steps,
                overlap_steps,
                progress,
            }));
        }
        let embedding = cache.get_or_embed(&self.encoder, &progress.step_instruction)?;
        let nearest = self.check.index().nearest(&embedding);
        obs.instruction = condition(self.check.index(), self.grounding, &progress.step_instruction, embedding);
        let (actions, language_code, unet_codes) = match &mut self.policy {
            Served::PlayFusion(p) => {
                let inpainting = r.prefix.as_ref().map(|x| Inpainting::from_rows(&x.actions, &x.weights, p.device()));
                let s = p.sample_inpainted(&obs, self.sampler, self.inference_steps, None, inpainting.as_ref())?;
                (
                    s.actions,
                    s.language_codes.map_or(-1, |v| v[0] as i32),
                    s.unet_codes.map_or_else(Vec::new, |v| v[0].iter().map(|&x| x as i32).collect()),
                )
            }
            Served::Baseline(p) => (p.predict(&obs, None), -1, Vec::new()), // no sampler to inpaint
        };
        let (frozen_steps, overlap_steps) = match (&self.policy, &r.prefix) {
            (Served::PlayFusion(_), Some(p)) => (p.frozen_steps, p.overlap_steps),
            _ => (0, 0),
        };
        let actions = actions.get(0).to_kind(Kind::Double);
        let rows: Vec<Vec<f64>> = (0..c.horizon).map(|k| Vec::<f64>::try_from(&actions.get(k)).unwrap_or_default()).collect();
        Ok(Outcome::Planned(Plan {
            chunk: TimedChunk { t_obs_s: r.window.t_obs_s, dt_s: c.dt_s, actions: rows },
            instruction: r.instruction.clone(),
            language_code,
            unet_codes,
            inference_ms: t0.elapsed().as_secs_f64() * 1e3,
            nearest,
            frozen_steps,
            overlap_steps,
            progress,
        }))
    }

    /// The decision on `r.instruction`, made on its first request and kept for its version.
    fn verdict(&mut self, r: &Request, cache: &mut EmbeddingCache) -> anyhow::Result<Verdict> {
        if let Some((v, verdict)) = &self.verdict {
            if *v == r.instruction_version && verdict.instruction == r.instruction {
                return Ok(verdict.clone());
            }
        }
        let t0 = Instant::now();
        let encoder = &self.encoder;
        let verdict = self.check.decide(&r.instruction, &mut |t: &str| Ok(cache.get_or_embed(encoder, t)?))?;
        tracing::info!("{verdict} (decided in {:.0} ms)", t0.elapsed().as_secs_f64() * 1e3);
        self.verdict = Some((r.instruction_version, verdict.clone()));
        Ok(verdict)
    }

    /// While the plan is returning to the ready pose between two steps, the next chunk of the way there;
    /// None once the measured arm has been within tolerance of it for `settle_s`, or after `timeout_s`
    /// of trying (the step is then planned by the policy from where the arm is).
    fn way_to_ready_pose(&mut self, r: &Request, horizon: usize, dt_s: f64) -> Option<TimedChunk> {
        let (pose, plan) = (self.ready_pose.as_ref()?, self.step_plan.as_mut()?);
        let measured = r.window.states.last()?;
        let since = plan.returning_since_s?;
        let t = r.window.t_obs_s;
        let at_pose = if pose.reached(measured) { Some(*plan.at_pose_since_s.get_or_insert(t)) } else { None };
        plan.at_pose_since_s = at_pose;
        let reached = at_pose.is_some_and(|a| t - a >= pose.settle_s);
        // The timeout is for an arm that does not get there; one settling at the pose finishes its hold.
        if reached || (at_pose.is_none() && t - since > pose.timeout_s) {
            (plan.returning_since_s, plan.at_pose_since_s) = (None, None);
            let how = if reached { "at the ready pose" } else { "the ready pose not reached in time" };
            tracing::info!("{how} ({:.1} s): planning step {} of {}, {:?}", t - since, plan.current + 1, plan.steps.len(), plan.step());
            return None;
        }
        let prefix = r.prefix.as_ref().map(|p| (p.actions.as_slice(), p.frozen_steps));
        Some(pose.chunk(measured, prefix, r.window.t_obs_s, horizon, dt_s))
    }

    /// The step of `r.instruction` to execute now. With a detector: the current step's p(done) on this
    /// observation decides whether the plan moves on (and the new step is what gets planned).
    fn step_progress(
        &mut self,
        r: &Request,
        verdict: &Verdict,
        obs: &mut Observation,
        cache: &mut EmbeddingCache,
    ) -> anyhow::Result<StepProgress> {
        let Some(completion) = self.completion.as_mut() else {
            return Ok(StepProgress {
                step: 0,
                steps: 1,
                step_instruction: r.instruction.clone(),
                done_probability: f64::NAN,
                done: false,
                unasked_tasks: Vec::new(),
                retries: 0,
            });
        };
        let index = self.check.index();
        let plan = match self.step_plan.as_mut() {
            Some(p) if p.version == r.instruction_version && p.instruction == r.instruction => p,
            _ => {
                let mut plan = StepPlan::with_steps(&r.instruction, r.instruction_version, completion.rule, verdict.step_texts());
                plan.unasked = match &completion.tasks {
                    Some(tasks) => Some(unasked_watch(&self.policy, tasks, &plan.steps, completion.rule, index, cache, &self.encoder)?),
                    None => None,
                };
                self.step_plan.insert(plan)
            }
        };
        obs.instruction = condition(index, self.grounding, plan.step(), cache.get_or_embed(&self.encoder, plan.step())?);
        let mut p = first_or_nan(&completion.detector.probability(obs));
        if plan.observe(p) {
            plan.returning_since_s = self.ready_pose.as_ref().map(|_| r.window.t_obs_s);
            let then = if plan.returning_since_s.is_some() { ", after the ready pose" } else { "" };
            tracing::info!("step {} of {} looks done (p {p:.2}): now {:?}{then}", plan.current, plan.steps.len(), plan.step());
            obs.instruction = condition(index, self.grounding, plan.step(), cache.get_or_embed(&self.encoder, plan.step())?);
            p = first_or_nan(&completion.detector.probability(obs));
        }
        if let Some(pose) = self.ready_pose.as_ref() {
            if plan.retry_if_stuck(r.window.t_obs_s, pose.retry_after_s, pose.max_retries) {
                plan.returning_since_s = Some(r.window.t_obs_s);
                tracing::info!(
                    "step {} of {} not seen done in {:.0} s (p {p:.2}): back to the ready pose to try {:?} again ({} of {})",
                    plan.current + 1,
                    plan.steps.len(),
                    pose.retry_after_s,
                    plan.step(),
                    plan.step_retries,
                    pose.max_retries
                );
            }
        }
        if let (Some(watch), Some(tasks)) = (plan.unasked.as_mut(), completion.tasks.as_ref()) {
            let p_rows = completion.detector.probabilities_for(obs, tasks.embeddings());
            let per_task = tasks.per_task(&p_rows);
            tracing::debug!("p(done) of each learned task: {:?}", per_task.iter().map(|p| (p * 100.0).round() / 100.0).collect::<Vec<_>>());
            for i in watch.observe(&per_task, r.window.t_obs_s) {
                let name = tasks.surest(i, &p_rows).to_string();
                tracing::info!("a task no step asked for looks done: {name:?} (p {:.2})", per_task[i]);
                plan.unasked_names.push(name);
            }
        }
        Ok(StepProgress {
            step: plan.current,
            steps: plan.steps.len(),
            step_instruction: plan.step().to_string(),
            done_probability: p,
            done: plan.done,
            unasked_tasks: plan.unasked_names.clone(),
            retries: plan.retries,
        })
    }
}

/// The watch for `steps` over `tasks`. A step asks for the task of its nearest training instruction
/// and for every task sharing a language code with the step's own embedding or that instruction's
/// (LearnedTasks::asked_by): when the VQ snaps a paraphrase to another code, the step asks for both,
/// so a task done as asked is not counted as unasked.
fn unasked_watch(
    policy: &Served,
    tasks: &LearnedTasks,
    steps: &[String],
    rule: CompletionRule,
    index: &InstructionIndex,
    cache: &mut EmbeddingCache,
    encoder: &SentenceEncoder,
) -> anyhow::Result<UnaskedWatch> {
    let mut asked = Vec::new();
    for step in steps {
        let own = cache.get_or_embed(encoder, step)?;
        let grounded = index.ground(step, &own);
        let rows: Vec<Tensor> =
            std::iter::once(&own).chain(grounded.as_ref().map(|g| &g.embedding)).map(|z| Tensor::from_slice(z)).collect();
        let codes = policy.language_codes(&Tensor::stack(&rows, 0)).unwrap_or_default();
        asked.extend(tasks.asked_by(grounded.as_ref().map(|g| g.nearest.instruction.as_str()), &codes));
    }
    Ok(UnaskedWatch::new(tasks.len(), &asked, rule))
}

/// The instruction tensor [1, 384] that conditions the policy and the detector: `embedding` itself, or
/// with nearest-instruction grounding the embedding of `text`'s nearest training instruction (itself
/// when the checkpoint lists none).
fn condition(index: &InstructionIndex, grounding: InstructionGrounding, text: &str, embedding: Vec<f32>) -> Tensor {
    let grounded = match grounding {
        InstructionGrounding::Embedding => None,
        InstructionGrounding::NearestTrainingInstruction => index.ground(text, &embedding),
    };
    Tensor::from_slice(&grounded.map_or(embedding, |g| g.embedding)).unsqueeze(0)
}

/// The single element's p(done), NaN (never done) if the detector returned none.
fn first_or_nan(p: &[f64]) -> f64 {
    p.first().copied().unwrap_or(f64::NAN)
}

/// The observation tensors of a window; the instruction embedding is zero until the step is known.
fn observation(c: &crate::model::config::ModelConfig, window: &ObservationWindow) -> Observation {
    let to = window.states.len() as i64;
    let images = c
        .cameras
        .iter()
        .zip(&window.images)
        .map(|(cam, frames)| {
            let flat: Vec<u8> = frames.concat();
            Tensor::from_slice(&flat).view([1, to, cam.height, cam.width, 3]).permute([0, 1, 4, 2, 3]).to_kind(Kind::Float) / 255.0
        })
        .collect();
    let state: Vec<f32> = window.states.iter().flatten().map(|&x| x as f32).collect();
    let instruction = Tensor::zeros([1, c.language.embedding_dim], (Kind::Float, tch::Device::Cpu));
    Observation { images, state: Tensor::from_slice(&state).view([1, to, c.state_dim]), instruction }
}

/// Fault injection for the node's exit tests (tests/harness/test_node_exits.py):
/// `PLAYFUSION_FAILPOINT=inference_panic_after=N` makes the inference thread panic after serving N
/// requests, as a libtorch error escaping the sampler would. Unset in normal use.
fn failpoint_panic_after() -> Option<usize> {
    let spec = std::env::var("PLAYFUSION_FAILPOINT").ok()?;
    let n = spec.strip_prefix("inference_panic_after=").and_then(|n| n.parse().ok());
    if n.is_none() {
        tracing::warn!("PLAYFUSION_FAILPOINT={spec:?} is not inference_panic_after=N: ignored");
    }
    n
}

/// Runs the planner on its own thread until the slot closes; plans (or errors) go to `out`.
pub fn spawn(mut planner: Planner, slot: Arc<RequestSlot>, out: mpsc::Sender<anyhow::Result<Outcome>>) -> std::thread::JoinHandle<()> {
    let panic_after = failpoint_panic_after();
    std::thread::Builder::new()
        .name("playfusion-inference".into())
        .spawn(move || {
            // Serving only: no autograd bookkeeping on this thread (1.05-1.2x per chunk, docs/benchmarks.md).
            let _inference_mode = InferenceMode::enter();
            let mut cache = EmbeddingCache::new(4096);
            let mut served = 0;
            while let Some(r) = slot.take() {
                if panic_after == Some(served) {
                    panic!("PLAYFUSION_FAILPOINT: the inference thread panics after {served} requests");
                }
                if out.send(planner.plan(&r, &mut cache)).is_err() {
                    break;
                }
                served += 1;
            }
        })
        .expect("spawn inference thread")
}
