//! Timing of the control loop, kept by the node and written on exit (`serve --stats-json FILE`): the
//! intervals between published commands (jitter), observation-to-command latency of every accepted
//! chunk, inference times, CPU time and peak memory.

use crate::control::scheduler::Seam;
use crate::util::memory::peak_rss_mib;
use crate::util::stats::{median, percentile};
use std::time::Instant;

const KEEP: usize = 200_000;

#[derive(Default)]
pub struct LoopStats {
    last_publish: Option<Instant>,
    intervals_ms: Vec<f64>,
    obs_to_command_ms: Vec<f64>,
    inference_ms: Vec<f64>,
    tick_ms: Vec<f64>,
    /// Worst observed lateness of a wake-up past its deadline, and worst wait for the shared state.
    pub late_ms_max: f64,
    pub lock_ms_max: f64,
    pub publish_ms_max: f64,
    pub iteration_ms_max: f64,
    pub sleep_overshoot_ms_max: f64,
    pub chunk_publish_ms_max: f64,
    started: Option<Instant>,
    /// Per accepted chunk after the first: its seam (scheduler::Seam) and frozen steps.
    seams: Vec<(Seam, usize)>,
}

/// User + system CPU seconds of this process.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit_once(')').map_or("", |(_, rest)| rest).split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

impl LoopStats {
    pub fn published(&mut self) {
        let now = Instant::now();
        self.started.get_or_insert(now);
        if let Some(prev) = self.last_publish.replace(now) {
            if self.intervals_ms.len() < KEEP {
                self.intervals_ms.push(now.duration_since(prev).as_secs_f64() * 1e3);
            }
        }
    }

    /// Time the scheduler and limit filter took for one tick.
    pub fn tick(&mut self, ms: f64) {
        if self.tick_ms.len() < KEEP {
            self.tick_ms.push(ms);
        }
    }

    pub fn chunk(&mut self, obs_to_command_ms: f64, inference_ms: f64) {
        if self.inference_ms.len() < KEEP {
            self.obs_to_command_ms.push(obs_to_command_ms);
            self.inference_ms.push(inference_ms);
        }
    }

    /// A chunk's seam with the stream it joined (the control loop skips a stream's first chunk).
    pub fn seam(&mut self, seam: Seam, frozen_steps: usize) {
        if self.seams.len() < KEEP {
            self.seams.push((seam, frozen_steps));
        }
    }

    pub fn summary(&self, control_rate_hz: f64) -> serde_json::Value {
        let seam: Vec<f64> = self.seams.iter().map(|(s, _)| s.discontinuity_rad).collect();
        let within: Vec<f64> = self.seams.iter().map(|(s, _)| s.within_chunk_step_rad).collect();
        let frozen: Vec<f64> = self.seams.iter().map(|&(_, d)| d as f64).collect();
        let i = &self.intervals_ms;
        let wall = self.started.map_or(0.0, |s| s.elapsed().as_secs_f64());
        serde_json::json!({
            "control_rate_hz": control_rate_hz,
            "commands": i.len() + usize::from(!i.is_empty()),
            "interval_ms_p50": percentile(i, 0.5),
            "interval_ms_p99": percentile(i, 0.99),
            "interval_ms_max": i.iter().copied().fold(f64::NAN, f64::max),
            "gaps_over_two_periods": i.iter().filter(|&&x| x > 2e3 / control_rate_hz).count(),
            "late_ms_max": self.late_ms_max,
            "lock_ms_max": self.lock_ms_max,
            "publish_ms_max": self.publish_ms_max,
            "iteration_ms_max": self.iteration_ms_max,
            "sleep_overshoot_ms_max": self.sleep_overshoot_ms_max,
            "chunk_publish_ms_max": self.chunk_publish_ms_max,
            "tick_ms_p99": percentile(&self.tick_ms, 0.99),
            "tick_ms_max": self.tick_ms.iter().copied().fold(f64::NAN, f64::max),
            "chunks": self.inference_ms.len(),
            "inference_ms_median": median(&self.inference_ms),
            "obs_to_command_ms_median": median(&self.obs_to_command_ms),
            "seam_discontinuity_rad_median": median(&seam),
            "seam_discontinuity_rad_max": seam.iter().copied().fold(f64::NAN, f64::max),
            "within_chunk_step_rad_max": within.iter().copied().fold(f64::NAN, f64::max),
            "frozen_steps_median": median(&frozen),
            "cpu_seconds": cpu_seconds(),
            "streaming_seconds": wall,
            "peak_rss_mib": peak_rss_mib(),
        })
    }
}
