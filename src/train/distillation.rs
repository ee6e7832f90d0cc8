//! Consistency distillation (Song et al. 2023, "Consistency Models", eq. 7; Prasad et al. 2024,
//! "Consistency Policy"): a student of the teacher's architecture and conditioning, initialised from the
//! teacher, learns to map every point of the teacher's probability-flow ODE trajectories to their end in
//! one evaluation.
//!
//! The time grid is the teacher's DDIM grid of M steps, t_M > ... > t_1 (N/M apart), and t_0 the clean
//! chunk. Per training chunk x_0 (normalised):
//! 1. draw a grid index n and noise z; x_{t_{n+1}} = q(x_{t_{n+1}} | x_0) (the forward process), or at
//!    the grid's top, where sampling starts, s z itself (s the student's initial noise scale);
//! 2. one DDIM step of the teacher, the ODE solver: x^_{t_n} = DDIM(x_{t_{n+1}}, eps_teacher, t_{n+1} -> t_n);
//! 3. the target f_{theta^-}(x^_{t_n}, t_n), with theta^- = stop-gradient(theta) (Song and Dhariwal 2023
//!    find no EMA in the target best), and f(x, t_0) = x (the boundary condition);
//! 4. L = ||f_theta(x_{t_{n+1}}, t_{n+1}) - target||^2, plus `dsm_weight` times the teacher's own
//!    denoising loss ||eps_theta - z||^2 at the same point (Consistency Policy's DSM term), plus the
//!    U-Net codebook and commitment losses as in L_PlayFusion (eq. 5).
//!
//! `target: trajectory_end` replaces step 3's bootstrap with the teacher's ODE solved to the clean end.
//! `target: teacher_trajectory` replaces steps 1-3: the student's inputs are the points of the teacher's
//! DDIM trajectories from the initial noise, and each target that trajectory's end.
//! The condition g is the teacher's, frozen (vision, state, the language MLP and its codebook), and
//! the U-Net's codebook is not re-seeded: the student keeps the codes the teacher's skills go through.
//!
//! f is model/consistency.rs's: the student's output read by its `sampling.parameterisation`
//! (parameterisation.rs; by default the clean chunk its epsilon implies), unclipped in the loss, the
//! targets clipped as the sampler clips.

use crate::checkpoint::{self, CheckpointError};
use crate::model::conditioning::Observation;
use crate::model::config::ModelConfig;
use crate::model::consistency::{ConsistencySettings, ConsistencyStudent, Renoise};
use crate::model::instruction_acceptance::AcceptanceModel;
use crate::model::parameterisation::Parameterisation;
use crate::model::policy::{LossTerms, PlayFusionPolicy, ShapeError, VqStats};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

/// What the student's output at t_{n+1} is pulled toward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistillationTarget {
    /// Song et al.'s eq. 7: one teacher ODE step to t_n, then the student's own (stopped) consistency
    /// function there; the boundary condition propagates up the grid one step at a time.
    NextStep,
    /// The teacher's ODE solved from t_{n+1} to the clean end (n + 1 DDIM steps, no gradient): the
    /// fixed point eq. 7 converges to, reached without bootstrapping, at up to M teacher evaluations a
    /// batch.
    TrajectoryEnd,
    /// The teacher's own sampling trajectories: DDIM over the grid from the initial noise (s z at the
    /// top, as sampling starts), and every point of each trajectory pulled to that trajectory's end. The
    /// student learns where it is evaluated when it samples `renoise: deterministic`; each trajectory
    /// gives M training points for its M teacher evaluations (ceil(B / M) trajectories a batch).
    TeacherTrajectory,
}

/// `consistency:` in a distillation's train config (`policy: consistency`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistillationSettings {
    /// The trained PlayFusion checkpoint to distil (relative to the config file).
    pub teacher: PathBuf,
    /// M, the time grid's steps: the teacher's DDIM timesteps for M steps, each ODE step one DDIM step
    /// of the teacher (train_steps must be a multiple of it).
    pub discretisation_steps: usize,
    /// `next_step` (the consistency objective as published), `trajectory_end` or `teacher_trajectory`.
    pub target: DistillationTarget,
    /// Weight of the denoising (DSM) term; 0: the consistency loss alone.
    pub dsm_weight: f64,
    /// How the student samples: chaining timesteps (on the grid), default steps, initial noise scale.
    pub sampling: ConsistencySettings,
    /// With `teacher_trajectory` and `sampling.renoise: deterministic`: also train at the points the
    /// student's own chain reaches from each trajectory's start (its evaluations under stop-gradient,
    /// jumped to each later chaining timestep), each pulled to that trajectory's end, so that the later
    /// evaluations learn to mend the earlier ones' errors.
    pub chain_points: bool,
    /// With `teacher_trajectory` and `sampling.renoise: deterministic`: weight of the unrolled chain's
    /// term. The student samples as it serves (its `sampling.steps` evaluations along the chain,
    /// deterministic re-noising) from each trajectory's start, with the gradient through every
    /// evaluation, and its chunk is pulled to the trajectory's end; 0: off.
    pub unrolled_chain_weight: f64,
}

impl Default for DistillationSettings {
    fn default() -> Self {
        Self {
            teacher: PathBuf::new(),
            discretisation_steps: 10,
            target: DistillationTarget::NextStep,
            dsm_weight: 0.0,
            sampling: ConsistencySettings::default(),
            chain_points: false,
            unrolled_chain_weight: 0.0,
        }
    }
}

impl DistillationSettings {
    /// The grid t_M > ... > t_1 for `train_steps` (the teacher's DDIM timesteps, `leading` spacing).
    pub fn grid(&self, train_steps: usize) -> Vec<usize> {
        let m = self.discretisation_steps.max(1);
        (0..m).rev().map(|i| i * (train_steps / m)).collect()
    }

    /// The first problem for a schedule of `train_steps`: (field, value, what is allowed).
    pub fn check(&self, train_steps: usize) -> Option<(String, String, String)> {
        let m = self.discretisation_steps;
        if m < 1 || m > train_steps || !train_steps.is_multiple_of(m) {
            return Some((
                "consistency.discretisation_steps".into(),
                m.to_string(),
                format!("a divisor of diffusion.train_steps {train_steps}"),
            ));
        }
        if !(self.dsm_weight >= 0.0 && self.dsm_weight.is_finite()) {
            return Some(("consistency.dsm_weight".into(), self.dsm_weight.to_string(), "at least 0".into()));
        }
        if self.chain_points && (self.target != DistillationTarget::TeacherTrajectory || self.sampling.renoise != Renoise::Deterministic) {
            return Some((
                "consistency.chain_points".into(),
                "true".into(),
                "only with target: teacher_trajectory and sampling.renoise: deterministic (the chain it trains on)".into(),
            ));
        }
        let w = self.unrolled_chain_weight;
        if !(w >= 0.0 && w.is_finite()) {
            return Some(("consistency.unrolled_chain_weight".into(), w.to_string(), "at least 0".into()));
        }
        if w > 0.0 && (self.target != DistillationTarget::TeacherTrajectory || self.sampling.renoise != Renoise::Deterministic) {
            return Some((
                "consistency.unrolled_chain_weight".into(),
                w.to_string(),
                "0 unless target: teacher_trajectory and sampling.renoise: deterministic (the trajectory ends it is pulled to)".into(),
            ));
        }
        if self.dsm_weight > 0.0 && self.target == DistillationTarget::TeacherTrajectory {
            return Some((
                "consistency.dsm_weight".into(),
                self.dsm_weight.to_string(),
                "0 with target: teacher_trajectory (its points are not noised training chunks, so there is no noise to denoise)".into(),
            ));
        }
        let grid = self.grid(train_steps);
        self.sampling.check(train_steps, Some(&grid)).map(|(f, v, a)| (format!("consistency.sampling.{f}"), v, a))
    }
}

/// The student being trained and its frozen teacher.
pub struct ConsistencyDistillation {
    pub student: PlayFusionPolicy,
    teacher: PlayFusionPolicy,
    /// t_M..t_1, then `train_steps` standing for the clean end t_0 (diffusion.rs `alpha_bar_at`).
    grid: Vec<i64>,
    dsm_weight: f64,
    target: DistillationTarget,
    /// The student's initial noise scale (its sampling's).
    noise_scale: f64,
    /// The chaining timesteps whose points the student's own chain reaches are trained at (empty: none).
    chain_points: Vec<i64>,
    /// The served chain (`sampling.steps` of the chaining timesteps) and its term's weight (0: off).
    unrolled_chain: Vec<i64>,
    unrolled_chain_weight: f64,
    /// How the student's output is read (its sampling's).
    parameterisation: Parameterisation,
    /// The teacher's calibrated instruction decision, carried into every student checkpoint (the same
    /// training instructions, so the same decision).
    acceptance: Option<AcceptanceModel>,
}

impl ConsistencyDistillation {
    /// Loads the teacher (its model config must be `model`) and a student initialised from it.
    pub fn new(settings: &DistillationSettings, model: &ModelConfig, device: Device) -> Result<Self, CheckpointError> {
        let teacher = checkpoint::load_expecting(&settings.teacher, model, device)?;
        let mut student = checkpoint::load_expecting(&settings.teacher, model, device)?;
        student.consistency = Some(ConsistencyStudent {
            sampling: settings.sampling.clone(),
            teacher: settings
                .teacher
                .file_name()
                .map_or_else(|| settings.teacher.display().to_string(), |f| f.to_string_lossy().into_owned()),
            discretisation_steps: settings.discretisation_steps,
            dsm_weight: settings.dsm_weight,
        });
        let n = model.diffusion.train_steps;
        let grid = settings.grid(n).into_iter().map(|t| t as i64).chain(std::iter::once(n as i64)).collect();
        let acceptance = checkpoint::read_acceptance(&settings.teacher)?;
        Ok(Self {
            student,
            teacher,
            grid,
            dsm_weight: settings.dsm_weight,
            target: settings.target,
            noise_scale: settings.sampling.initial_noise_scale,
            chain_points: if settings.chain_points {
                settings.sampling.chain_timesteps.iter().map(|&t| t as i64).collect()
            } else {
                Vec::new()
            },
            unrolled_chain: settings.sampling.chain_timesteps.iter().take(settings.sampling.steps).map(|&t| t as i64).collect(),
            unrolled_chain_weight: settings.unrolled_chain_weight,
            parameterisation: settings.sampling.parameterisation,
            acceptance,
        })
    }

    /// The distillation loss of one batch (module comment); `actions` [B, H, action_dim] in robot units.
    /// `train` false: held-out, no gradient and no codebook maintenance. `diffusion` reports the
    /// consistency term.
    pub fn loss(&mut self, obs: &Observation, actions: &Tensor, train: bool) -> Result<LossTerms, ShapeError> {
        self.student.check_observation(obs)?;
        let (b, c) = (obs.batch_size(), &self.student.config);
        if actions.size() != [b, c.horizon, c.action_dim] {
            return Err(ShapeError {
                what: "actions".into(),
                got: actions.size(),
                expected: format!("[{b}, {}, {}]", c.horizon, c.action_dim),
            });
        }
        let (beta_u, dev) = (c.unet.vq.beta, actions.device());
        if self.target == DistillationTarget::TeacherTrajectory {
            let g = tch::no_grad(|| self.teacher.conditioning.forward(obs, false).g);
            let (x, t, g, target, k) = tch::no_grad(|| self.along_teacher_trajectories(&g));
            let mut terms = self.student_loss(&x, &t, &g, &target, None, beta_u);
            if self.unrolled_chain_weight > 0.0 {
                // The first k rows are each trajectory's start, its condition and its end.
                let unrolled = self.unrolled_chain_loss(&x.narrow(0, 0, k), &g.narrow(0, 0, k), &target.narrow(0, 0, k));
                terms.total = &terms.total + unrolled * self.unrolled_chain_weight;
            }
            return Ok(terms);
        }
        let x0 = self.student.action_normalizer.normalize(actions);
        let grid = Tensor::from_slice(&self.grid).to_device(dev);
        let n = Tensor::randint(self.grid.len() as i64 - 1, [b], (Kind::Int64, dev));
        let t_hi = grid.index_select(0, &n);
        let noise = Tensor::randn(x0.size(), (Kind::Float, dev));
        let s = &self.student.scheduler;
        // At the grid's top the sampler starts from noise alone (leading spacing stops short of N - 1,
        // where q(x_t | x_0) still holds some of x_0): train there on what sampling feeds it.
        let top = n.eq(0).to_kind(Kind::Float).view([-1, 1, 1]);
        let start = &noise * self.noise_scale;
        let x_hi = &start * &top + s.add_noise(&x0, &noise, &t_hi) * (top.ones_like() - &top);
        // The conditioning is the teacher's, frozen: the student keeps its language and vision codes.
        let g = tch::no_grad(|| self.teacher.conditioning.forward(obs, false).g);
        let target = tch::no_grad(|| match self.target {
            DistillationTarget::NextStep => self.next_step_target(&x_hi, &n, &g),
            // (teacher_trajectory returned above: its points are not the forward process's)
            DistillationTarget::TrajectoryEnd | DistillationTarget::TeacherTrajectory => self.trajectory_end(&x_hi, &n, &g),
        });
        // No codebook maintenance (re-seeding would move the codes the teacher's skills went through).
        let _ = train;
        Ok(self.student_loss(&x_hi, &t_hi, &g, &target, Some(&noise), beta_u))
    }

    /// ||f_theta(x, t) - target||^2, plus the DSM term against `noise` when there is one and it is
    /// weighted, plus the U-Net codebook terms.
    fn student_loss(&mut self, x: &Tensor, t: &Tensor, g: &Tensor, target: &Tensor, noise: Option<&Tensor>, beta_u: f64) -> LossTerms {
        let out = self.student.unet.forward(x, t, g, false);
        let abar = self.student.scheduler.alpha_bar_at(t, x);
        let (f, eps) = self.parameterisation.read(&self.student.scheduler, x, &out.eps, &abar, false);
        let consistency = f.mse_loss(target, tch::Reduction::Mean);
        let mut total = consistency.shallow_clone();
        if let Some(z) = noise.filter(|_| self.dsm_weight > 0.0) {
            total = &total + eps.mse_loss(z, tch::Reduction::Mean) * self.dsm_weight;
        }
        if let Some(q) = &out.quantised {
            total = &total + (&q.codebook_loss + &q.commitment_loss) * beta_u;
        }
        LossTerms {
            diffusion: consistency.double_value(&[]),
            unet_vq: out.quantised.as_ref().map(VqStats::of),
            language_vq: None,
            total,
            diffusion_loss: consistency,
        }
    }

    /// The teacher's DDIM trajectories over the grid for the first ceil(B / M) conditions of `g`, from
    /// the initial noise: every point of them (x, t), its condition, its trajectory's end, and the
    /// number of trajectories k (the first k rows are their starts).
    fn along_teacher_trajectories(&mut self, g: &Tensor) -> (Tensor, Tensor, Tensor, Tensor, i64) {
        let c = &self.teacher.config;
        let m = self.grid.len() as i64 - 1; // the grid's points; the last entry is the clean end
        let k = ((g.size()[0] + m - 1) / m).max(1);
        let g_k = g.narrow(0, 0, k);
        let dev = g.device();
        let s = &self.teacher.scheduler;
        let mut x = Tensor::randn([k, c.horizon, c.action_dim], (Kind::Float, dev)) * self.noise_scale;
        let (mut points, mut times) = (Vec::new(), Vec::new());
        for i in 0..m as usize {
            let (t, t_next) = (self.grid[i], self.grid[i + 1]);
            let tk = Tensor::full([k], t, (Kind::Int64, dev));
            let eps = self.teacher.unet.forward(&x, &tk, &g_k, false).eps;
            let next =
                s.ddim_step_at(&eps, &x, &s.alpha_bar_at(&tk, &x), &s.alpha_bar_at(&Tensor::full([k], t_next, (Kind::Int64, dev)), &x));
            points.push(x);
            times.push(tk);
            x = next;
        }
        let start = points[0].shallow_clone();
        let chained = self.along_own_chain(&start, &g_k);
        let rows = m + chained.len() as i64;
        for (x_c, t_c) in chained {
            points.push(x_c);
            times.push(t_c);
        }
        let tiles: Vec<i64> = std::iter::once(rows).chain(std::iter::repeat_n(1, g_k.dim() - 1)).collect();
        (Tensor::cat(&points, 0), Tensor::cat(&times, 0), g_k.repeat(tiles.as_slice()), x.repeat([rows, 1, 1]), k)
    }

    /// The points the student's deterministic chain reaches from `start` (at the first chaining
    /// timestep) at each later chaining timestep: (x, t) per timestep (`chain_points`; none when off).
    fn along_own_chain(&mut self, start: &Tensor, g: &Tensor) -> Vec<(Tensor, Tensor)> {
        let (k, dev) = (start.size()[0], start.device());
        let s = &self.student.scheduler;
        let mut out = Vec::new();
        let mut x = start.shallow_clone();
        for w in self.chain_points.windows(2) {
            let (from, to) = (Tensor::full([k], w[0], (Kind::Int64, dev)), Tensor::full([k], w[1], (Kind::Int64, dev)));
            let (o, abar_from) = (self.student.unet.forward(&x, &from, g, false).eps, s.alpha_bar_at(&from, &x));
            let eps = self.parameterisation.read(s, &x, &o, &abar_from, false).1;
            x = s.ddim_step_at(&eps, &x, &abar_from, &s.alpha_bar_at(&to, &x));
            out.push((x.shallow_clone(), to));
        }
        out
    }

    /// ||chunk - end||^2 for the student's served chain from `start` (condition `g`), the gradient
    /// through every evaluation: as model/consistency.rs samples with `renoise: deterministic`, each
    /// later evaluation at the clipped chunk re-noised by the last epsilon.
    fn unrolled_chain_loss(&mut self, start: &Tensor, g: &Tensor, end: &Tensor) -> Tensor {
        let (k, dev) = (start.size()[0], start.device());
        let s = &self.student.scheduler;
        let mut x = start.shallow_clone();
        let mut chunk = x.zeros_like();
        for (i, &t) in self.unrolled_chain.iter().enumerate() {
            let tk = Tensor::full([k], t, (Kind::Int64, dev));
            let out = self.student.unet.forward(&x, &tk, g, false).eps;
            let abar = s.alpha_bar_at(&tk, &x);
            let (c, eps) = self.parameterisation.read(s, &x, &out, &abar, false);
            chunk = c;
            if let Some(&next) = self.unrolled_chain.get(i + 1) {
                let clipped = s.clipped(chunk.shallow_clone());
                x = s.add_noise(&clipped, &eps, &Tensor::full([k], next, (Kind::Int64, dev)));
            }
        }
        chunk.mse_loss(end, tch::Reduction::Mean)
    }

    /// Eq. 7's target for chunks `x_hi` at grid indices `n` (condition `g`): one teacher DDIM step to
    /// t_n, then the student's consistency function there, or the chunk itself where t_n is the clean end.
    fn next_step_target(&mut self, x_hi: &Tensor, n: &Tensor, g: &Tensor) -> Tensor {
        let grid = Tensor::from_slice(&self.grid).to_device(x_hi.device());
        let (t_hi, t_lo) = (grid.index_select(0, n), grid.index_select(0, &(n + 1)));
        let s = &self.teacher.scheduler;
        let eps = self.teacher.unet.forward(x_hi, &t_hi, g, false).eps;
        let x_lo = s.ddim_step_at(&eps, x_hi, &s.alpha_bar_at(&t_hi, x_hi), &s.alpha_bar_at(&t_lo, x_hi));
        let end = s.train_steps as i64;
        let at_end = t_lo.eq(end).to_kind(Kind::Float).view([-1, 1, 1]);
        let k_lo = t_lo.clamp_max(end - 1);
        let out_lo = self.student.unet.forward(&x_lo, &k_lo, g, false).eps;
        let f_lo = self.parameterisation.read(&self.student.scheduler, &x_lo, &out_lo, &s.alpha_bar_at(&k_lo, x_hi), true).0;
        &x_lo * &at_end + f_lo * (at_end.ones_like() - &at_end)
    }

    /// The teacher's ODE from each chunk's t_{n+1} to the clean end: DDIM along the rest of the grid,
    /// one batched teacher evaluation per grid step, chunks that reached the end held.
    fn trajectory_end(&mut self, x_hi: &Tensor, n: &Tensor, g_teacher: &Tensor) -> Tensor {
        let dev = x_hi.device();
        let grid = Tensor::from_slice(&self.grid).to_device(dev);
        let last = self.grid.len() as i64 - 1; // the clean end's index
        let s = &self.teacher.scheduler;
        let mut x = x_hi.shallow_clone();
        let mut at = n.shallow_clone();
        let first = n.min().int64_value(&[]);
        for _ in first..last {
            let moving = at.lt(last);
            let (t, t_next) = (grid.index_select(0, &at.clamp_max(last - 1)), grid.index_select(0, &(&at + 1).clamp_max(last)));
            let eps = self.teacher.unet.forward(&x, &t, g_teacher, false).eps;
            let stepped = s.ddim_step_at(&eps, &x, &s.alpha_bar_at(&t, &x), &s.alpha_bar_at(&t_next, &x));
            let m = moving.to_kind(Kind::Float).view([-1, 1, 1]);
            x = &stepped * &m + &x * (m.ones_like() - &m);
            at = (&at + moving.to_kind(Kind::Int64)).clamp_max(last);
        }
        x
    }

    /// Held-out scores: for each of `steps`, the mean squared gap (normalised units) between the
    /// student's chunk in that many evaluations and the teacher's own sample (its configured sampler,
    /// drawn once) from the same initial noise, the end of the ODE trajectory the student was distilled
    /// to reach (0 for a perfect student).
    pub fn teacher_gaps(&mut self, obs: &Observation, seed: i64, steps: &[usize]) -> Result<Vec<f64>, ShapeError> {
        let d = &self.teacher.config.diffusion;
        let (sampler, teacher_steps) = (d.sampler, d.inference_steps);
        let reference = self.student.action_normalizer.normalize(&self.teacher.sample(obs, sampler, teacher_steps, Some(seed))?.actions);
        steps
            .iter()
            .map(|&k| {
                let chunk = self.student.sample(obs, crate::model::config::SamplerKind::Consistency, k, Some(seed))?.actions;
                Ok(self.student.action_normalizer.normalize(&chunk).mse_loss(&reference, tch::Reduction::Mean).double_value(&[]))
            })
            .collect()
    }

    /// The steps the student is served at (its checkpoint's `consistency.sampling.steps`).
    pub fn served_steps(&self) -> usize {
        self.student.consistency.as_ref().map_or(1, |c| c.sampling.steps)
    }

    /// Writes the student, with the teacher's instruction calibration when it has one.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        checkpoint::save(&self.student, path)?;
        match &self.acceptance {
            Some(a) => checkpoint::write_acceptance(path, a, path),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_points_need_the_trajectory_target_and_a_deterministic_chain() {
        let mut s = DistillationSettings { chain_points: true, ..Default::default() };
        s.sampling.renoise = Renoise::Deterministic;
        assert_eq!(s.check(50).map(|e| e.0), Some("consistency.chain_points".to_string()), "next_step has no chain to train on");
        s.target = DistillationTarget::TeacherTrajectory;
        assert_eq!(s.check(50), None);
        let dsm = DistillationSettings { dsm_weight: 0.5, ..s.clone() };
        assert_eq!(dsm.check(50).map(|e| e.0), Some("consistency.dsm_weight".to_string()), "no DSM term on teacher trajectories");
        let unrolled = DistillationSettings { unrolled_chain_weight: 1.0, ..s.clone() };
        assert_eq!(unrolled.check(50), None);
        let next_step = DistillationSettings { target: DistillationTarget::NextStep, chain_points: false, ..unrolled.clone() };
        assert_eq!(
            next_step.check(50).map(|e| e.0),
            Some("consistency.unrolled_chain_weight".to_string()),
            "no trajectory ends to pull to"
        );
        let negative = DistillationSettings { unrolled_chain_weight: -1.0, ..s.clone() };
        assert_eq!(negative.check(50).map(|e| e.0), Some("consistency.unrolled_chain_weight".to_string()));
        s.sampling.renoise = Renoise::Fresh;
        let e = s.check(50).expect("fresh noise is not the chain it trains on");
        assert!(e.2.contains("renoise: deterministic"), "{e:?}");
        assert_eq!(
            DistillationSettings { discretisation_steps: 7, ..Default::default() }.check(50).map(|e| e.0),
            Some("consistency.discretisation_steps".to_string())
        );
    }
}
