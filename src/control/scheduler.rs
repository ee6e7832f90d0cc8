//! Chunk execution at control rate. Chunks arrive stamped from their observation time (trajectory.rs);
//! at every tick the scheduler builds a reference from the active chunk (blended with the previous one
//! after a switch, so there is no jump at chunk boundaries), tracks it with a critically damped law, and
//! hands the desired jerk to the limit filter (limits.rs), which is always last. A hold (stop
//! instruction, stale inputs) brakes to rest within limits; a stream starts at the measured positions, and
//! refuses to start from positions outside the limits.

use super::limits::{ArmLimits, AxisState};
use super::prefix::Prefix;
use super::trajectory::{ChunkError, TimedChunk};
use super::workspace::Violation;
use super::workspace_guard::WorkspaceGuard;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// How the stream passes from one chunk to the next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum Blend {
    /// Switch at once (the limit filter still smooths the step).
    None,
    /// Cross-fade from the old chunk's reference to the new one over `window_s`.
    Linear { window_s: f64 },
    /// ACT temporal ensembling: average every recent chunk's plan for time t with weights
    /// exp(-decay * i), i = 0 the oldest.
    Ensemble { decay: f64 },
    /// Real-time chunking: each plan is sampled to continue the executing chunk (prefix.rs: frozen
    /// until it can take over, guided over `overlap_s`), so the switch is immediate, with no cross-fade.
    Inpaint { overlap_s: f64 },
}

/// How a newly accepted chunk meets the stream: the jump a plain switch would make at the next tick,
/// against the largest step between ticks of the new chunk's own reference (rad, largest joint).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Seam {
    pub discontinuity_rad: f64,
    pub within_chunk_step_rad: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SchedulerConfig {
    pub blend: Blend,
    /// Bandwidth of the tracking law, Hz (higher follows the plan more tightly).
    pub tracking_bandwidth_hz: f64,
    /// Chunks kept for ensembling.
    pub max_chunks: usize,
}

impl Default for SchedulerConfig {
    fn default() -> Self {
        Self { blend: Blend::Linear { window_s: 0.2 }, tracking_bandwidth_hz: 4.0, max_chunks: 8 }
    }
}

/// One control-rate command.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    pub t_s: f64,
    /// Arm joint position targets, rad.
    pub joints: Vec<f64>,
    pub gripper_m: f64,
}

#[derive(Clone)]
enum Reference {
    /// Hold these positions (brake to rest there).
    Hold(Vec<f64>),
    Chunk(TimedChunk),
}

impl Reference {
    fn sample(&self, t: f64, col: usize) -> (f64, f64) {
        match self {
            Reference::Hold(p) => (p[col], 0.0),
            Reference::Chunk(c) => c.sample(t, col),
        }
    }
}

/// A stream cannot start from a measured pose outside the joint limits (clamping it would jump).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("measured joint {joint} is at {q:.4} rad, outside its limits [{min}, {max}]: no command stream is started from there (move the arm inside its limits, or check the joint names and the robot preset)")]
pub struct OutOfLimits {
    pub joint: usize,
    pub q: f64,
    pub min: f64,
    pub max: f64,
}

/// One sample of the stream the scheduler will produce: time from now (s) and per joint the position,
/// velocity and acceleration.
#[derive(Debug, Clone, PartialEq)]
pub struct Preview {
    pub t_s: f64,
    pub q: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
}

#[derive(Clone)]
pub struct ChunkScheduler {
    limits: ArmLimits,
    config: SchedulerConfig,
    dt_s: f64,
    axes: Vec<AxisState>,
    gripper_m: f64,
    /// Newest last.
    chunks: VecDeque<TimedChunk>,
    /// Reference before the latest switch and the blend's [start, end].
    previous: Option<(Reference, f64, f64)>,
    holding: bool,
    workspace: Option<WorkspaceGuard>,
    /// The latest step the workspace refused (its time and why) and how many it refused in all.
    workspace_stop: Option<(f64, Violation)>,
    pub workspace_stops: u64,
}

/// A stream cannot start from a measured pose that puts a checked point outside the workspace.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the measured pose puts {0}: no command stream is started from there (move the arm inside the workspace, or widen the node config's `workspace`)")]
pub struct OutsideWorkspace(pub Violation);

impl ChunkScheduler {
    /// Starts from the measured joint positions and gripper width, at rest (no jump at start-up), or
    /// refuses when a joint is further than `tolerance_rad` outside its limits (or not finite); within
    /// the tolerance (sensor noise, a controller resting on its limit) it starts at the limit. The
    /// gripper width is clamped: it is a measured sum of finger positions with its own rate limit.
    pub fn new(
        limits: ArmLimits,
        config: SchedulerConfig,
        control_rate_hz: f64,
        measured: &[f64],
        gripper_m: f64,
        tolerance_rad: f64,
    ) -> Result<Self, OutOfLimits> {
        for (joint, (&q, l)) in measured.iter().zip(&limits.joints).enumerate() {
            if !(q >= l.position_min - tolerance_rad && q <= l.position_max + tolerance_rad) {
                return Err(OutOfLimits { joint, q, min: l.position_min, max: l.position_max });
            }
        }
        let axes = measured
            .iter()
            .zip(&limits.joints)
            .map(|(&q, l)| AxisState { q: q.clamp(l.position_min, l.position_max), v: 0.0, a: 0.0 })
            .collect();
        let gripper_m =
            if gripper_m.is_finite() { gripper_m.clamp(limits.gripper_min_m, limits.gripper_max_m) } else { limits.gripper_min_m };
        Ok(Self {
            limits,
            config,
            dt_s: 1.0 / control_rate_hz,
            axes,
            gripper_m,
            chunks: VecDeque::new(),
            previous: None,
            holding: true,
            workspace: None,
            workspace_stop: None,
            workspace_stops: 0,
        })
    }

    /// Keeps every commanded configuration inside `guard`'s workspace (workspace_guard.rs), or
    /// refuses when the starting pose is already outside it.
    pub fn with_workspace(mut self, mut guard: WorkspaceGuard) -> Result<Self, OutsideWorkspace> {
        let c = guard.clearance(&self.commanded());
        if c.clearance_m < 0.0 {
            return Err(OutsideWorkspace(c));
        }
        self.workspace = Some(guard);
        Ok(self)
    }

    /// The latest step the workspace refused: its time and the boundary.
    pub fn workspace_stop(&self) -> Option<&(f64, Violation)> {
        self.workspace_stop.as_ref()
    }

    /// Forward-kinematics evaluations of the workspace guard so far.
    pub fn workspace_evaluations(&self) -> u64 {
        self.workspace.as_ref().map_or(0, |g| g.evaluations)
    }

    /// The commanded arm positions (the last tick's output, or the start pose).
    pub fn commanded(&self) -> Vec<f64> {
        self.axes.iter().map(|s| s.q).collect()
    }

    /// The stream this scheduler will command over the next `horizon_s` if no new chunk or hold arrives,
    /// sampled every `every_s` from now (the first sample is the current commanded state): the limit
    /// filter's own output, so it keeps every limit. While holding it ends once at rest.
    pub fn preview(&self, now: f64, horizon_s: f64, every_s: f64) -> Vec<Preview> {
        let mut sim = self.clone();
        let every = ((every_s / self.dt_s).round() as usize).max(1);
        let ticks = (horizon_s / self.dt_s).ceil() as usize;
        let sample = |s: &ChunkScheduler, k: usize| Preview {
            t_s: k as f64 * s.dt_s,
            q: s.axes.iter().map(|a| a.q).collect(),
            v: s.axes.iter().map(|a| a.v).collect(),
            a: s.axes.iter().map(|a| a.a).collect(),
        };
        let mut out = vec![sample(&sim, 0)];
        for k in 1..=ticks {
            sim.tick(now + (k - 1) as f64 * self.dt_s);
            let resting = sim.holding && sim.at_rest();
            if k % every == 0 || k == ticks || resting {
                out.push(sample(&sim, k));
            }
            if resting {
                break;
            }
        }
        out
    }

    /// True when every joint's commanded velocity and acceleration are (numerically) zero.
    pub fn at_rest(&self) -> bool {
        self.axes.iter().all(|s| s.v.abs() <= 1e-6 && s.a.abs() <= 1e-3)
    }

    pub fn joints(&self) -> usize {
        self.axes.len()
    }

    pub fn is_holding(&self) -> bool {
        self.holding
    }

    /// The active chunk (newest accepted), if any.
    pub fn active(&self) -> Option<&TimedChunk> {
        self.chunks.back()
    }

    /// What the stream follows right now, to blend out of: the newest chunk, or the commanded positions.
    fn current_reference(&self) -> Reference {
        match self.chunks.back() {
            Some(c) if !self.holding => Reference::Chunk(c.clone()),
            _ => Reference::Hold(self.axes.iter().map(|s| s.q).chain([self.gripper_m]).collect()),
        }
    }

    /// Changes how the next chunks are blended in (a parameter set while running).
    pub fn set_blend(&mut self, blend: Blend) {
        self.config.blend = blend;
    }

    /// Accepts a new chunk at time `now` and blends into it. Rejects malformed chunks, and chunks whose
    /// whole plan lies in the past (steering toward an old plan's last waypoint is not a plan).
    pub fn accept(&mut self, chunk: TimedChunk, now: f64) -> Result<(), ChunkError> {
        chunk.validate(self.axes.len() + 1)?;
        if chunk.end_s() < now {
            return Err(ChunkError::Expired { t_obs_s: chunk.t_obs_s, end_s: chunk.end_s(), now_s: now });
        }
        let window = match self.config.blend {
            Blend::Linear { window_s } => window_s.max(0.0),
            _ => 0.0,
        };
        self.previous = Some((self.current_reference(), now, now + window));
        if self.holding {
            // Coming out of a hold: only the newest plan counts.
            self.chunks.clear();
        }
        self.chunks.push_back(chunk);
        while self.chunks.len() > self.config.max_chunks.max(1) {
            self.chunks.pop_front();
        }
        self.holding = false;
        Ok(())
    }

    /// The prefix a chunk planned from `t_obs_s` must continue under `blend: inpaint`: None in other
    /// modes, while holding, or before any chunk. `takes_over_s` is when the new chunk is expected.
    pub fn prefix_for(&self, t_obs_s: f64, horizon: usize, dt_s: f64, takes_over_s: f64) -> Option<Prefix> {
        let Blend::Inpaint { overlap_s } = self.config.blend else { return None };
        let executing = self.chunks.back().filter(|_| !self.holding)?;
        Some(Prefix::continuing(executing, t_obs_s, horizon, dt_s, takes_over_s, overlap_s))
    }

    /// The seam `chunk` would make if it were accepted at `now` (call before `accept`).
    pub fn seam(&self, chunk: &TimedChunk, now: f64) -> Seam {
        let t = now + self.dt_s;
        let old = self.current_reference();
        let joints = 0..self.axes.len();
        let discontinuity_rad = joints.clone().map(|j| (chunk.sample(t, j).0 - old.sample(t, j).0).abs()).fold(0.0, f64::max);
        let ticks = ((chunk.end_s() - t) / self.dt_s).ceil().max(0.0) as usize;
        let within_chunk_step_rad = (0..ticks)
            .flat_map(|k| {
                let tk = t + k as f64 * self.dt_s;
                joints.clone().map(move |j| (chunk.sample(tk + self.dt_s, j).0 - chunk.sample(tk, j).0).abs())
            })
            .fold(0.0, f64::max);
        Seam { discontinuity_rad, within_chunk_step_rad }
    }

    /// Brakes to rest and holds (stop instruction, stale inputs). New chunks resume motion.
    pub fn hold(&mut self) {
        if !self.holding {
            self.holding = true;
            self.previous = None;
        }
    }

    /// True when the executed part (T_a actions) of the active chunk ends within `lead_s`: start the next
    /// inference now so its chunk arrives before the arm runs out of plan.
    pub fn replan_due(&self, now: f64, action_horizon: usize, lead_s: f64) -> bool {
        match self.chunks.back() {
            None => true,
            Some(c) => now + lead_s >= c.t_obs_s + action_horizon as f64 * c.dt_s,
        }
    }

    /// Reference (position, velocity) of column `col` from the chunks, before the switch blend.
    fn blended(&self, t: f64, col: usize) -> (f64, f64) {
        let newest = self.chunks.back().expect("called with a chunk");
        match self.config.blend {
            Blend::Ensemble { decay } => {
                let (mut p, mut v, mut w) = (0.0, 0.0, 0.0);
                for (i, c) in self.chunks.iter().enumerate().filter(|(_, c)| c.covers(t)) {
                    let wi = (-decay * i as f64).exp();
                    let (pi, vi) = c.sample(t, col);
                    p += wi * pi;
                    v += wi * vi;
                    w += wi;
                }
                if w > 0.0 {
                    (p / w, v / w)
                } else {
                    newest.sample(t, col)
                }
            }
            _ => newest.sample(t, col),
        }
    }

    fn reference(&self, t: f64, col: usize) -> (f64, f64) {
        if self.holding || self.chunks.is_empty() {
            return (if col < self.axes.len() { self.axes[col].q } else { self.gripper_m }, 0.0);
        }
        let (p, v) = self.blended(t, col);
        match &self.previous {
            Some((old, start, end)) if t < *end && end > start => {
                let w = ((t - start) / (end - start)).clamp(0.0, 1.0);
                let (po, vo) = old.sample(t, col);
                ((1.0 - w) * po + w * p, (1.0 - w) * vo + w * v)
            }
            _ => (p, v),
        }
    }

    /// The command for the tick at time `t` (call once per control period, on absolute deadlines).
    pub fn tick(&mut self, t: f64) -> Command {
        let dt = self.dt_s;
        let omega = std::f64::consts::TAU * self.config.tracking_bandwidth_hz;
        let t_next = t + dt;
        let mut next = Vec::with_capacity(self.axes.len());
        for i in 0..self.axes.len() {
            let l = self.limits.joints[i];
            let s = self.axes[i];
            let j_des = if self.holding {
                l.brake(s, dt)
            } else {
                let (p, v) = self.reference(t_next, i);
                let a_t = (omega * omega * (p - s.q) + 2.0 * omega * (v - s.v)).clamp(-l.acceleration, l.acceleration);
                (a_t - s.a) / dt
            };
            next.push(l.filter(s, j_des, dt).0);
        }
        if let Some(guard) = self.workspace.as_mut() {
            if let Err(v) = guard.braking_path_inside(&next, &self.limits, dt) {
                // Brake from where the arm is: that path was checked when this state was accepted.
                next = self.axes.iter().zip(&self.limits.joints).map(|(s, l)| l.braking_step(*s, dt)).collect();
                self.workspace_stop = Some((t_next, v));
                self.workspace_stops += 1;
            }
        }
        self.axes = next;
        let (g, _) = self.reference(t_next, self.axes.len());
        let g = g.clamp(self.limits.gripper_min_m, self.limits.gripper_max_m);
        let step = self.limits.gripper_speed_m_s * dt;
        self.gripper_m += (g - self.gripper_m).clamp(-step, step);
        Command { t_s: t_next, joints: self.axes.iter().map(|s| s.q).collect(), gripper_m: self.gripper_m }
    }
}
