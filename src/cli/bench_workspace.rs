//! `playfusion bench-workspace`: what the workspace costs the command path at 1 kHz. Medians of (a)
//! forward kinematics and the checks of one configuration, (b) a control tick with the workspace and
//! (c) the same tick without it, on the same plan in the same run (a sweep of the ready pose's arm
//! through the kitchen preset's workspace, toward its table plane and back).

use crate::control::kinematics::Chain;
use crate::control::limits::ArmLimits;
use crate::control::scheduler::{ChunkScheduler, SchedulerConfig};
use crate::control::trajectory::TimedChunk;
use crate::control::workspace::{Workspace, WorkspaceConfig};
use crate::control::workspace_guard::WorkspaceGuard;
use crate::util::stats::median;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Control ticks timed per run (at 1 kHz of plan time).
    #[arg(long, default_value_t = 20_000)]
    ticks: usize,
    #[arg(long)]
    json: bool,
}

#[derive(Debug, serde::Serialize)]
pub struct WorkspaceBenchReport {
    pub fk_and_checks_us_median: f64,
    pub tick_with_workspace_us_median: f64,
    pub tick_without_workspace_us_median: f64,
    pub tick_with_workspace_us_p99: f64,
    /// Forward-kinematics evaluations per tick with the workspace (the braking path's checks).
    pub evaluations_per_tick: f64,
    pub workspace_stops: u64,
    pub ticks: usize,
}

const READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

fn config() -> WorkspaceConfig {
    WorkspaceConfig { enabled: true, keep_out_planes: vec![0.0, 0.0, 1.0, 0.35], ..WorkspaceConfig::default() }
}

/// Per-tick microseconds of a 1 kHz stream that sweeps the shoulder forward (toward the plane) and back.
fn ticks(guard: Option<WorkspaceGuard>, n: usize) -> (Vec<f64>, u64, u64) {
    let s = ChunkScheduler::new(ArmLimits::panda(), SchedulerConfig::default(), 1000.0, &READY, 0.04, 0.0)
        .expect("the ready pose is in limits");
    let mut s = match guard {
        Some(g) => s.with_workspace(g).expect("the ready pose is inside"),
        None => s,
    };
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let now = k as f64 / 1000.0;
        if k % 2000 == 0 {
            let sign = if (k / 2000) % 2 == 0 { 1.0 } else { -1.0 };
            let actions = (0..16)
                .map(|i| {
                    let mut q: Vec<f64> = READY.to_vec();
                    q[1] += sign * 0.5 * i as f64 / 15.0 + if sign < 0.0 { 0.5 } else { 0.0 };
                    q[0] += 0.3 * (k as f64 / 7000.0).sin();
                    q.push(0.04);
                    q
                })
                .collect();
            let _ = s.accept(TimedChunk { t_obs_s: now, dt_s: 0.1, actions }, now);
        }
        let t = Instant::now();
        std::hint::black_box(s.tick(now));
        out.push(t.elapsed().as_secs_f64() * 1e6);
    }
    (out, s.workspace_evaluations(), s.workspace_stops)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let chain = Chain::panda();
    let ws = Workspace::new(&config(), &chain).map_err(anyhow::Error::msg)?;
    let mut us = Vec::with_capacity(100_000);
    let mut q = READY;
    for k in 0..100_000 {
        q[0] = (k as f64 * 1e-3).sin();
        let t = Instant::now();
        std::hint::black_box(ws.clearance(&chain.frames(&q)));
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let (mut with, evaluations, stops) = ticks(Some(WorkspaceGuard::new(chain.clone(), ws)), a.ticks);
    let (without, _, _) = ticks(None, a.ticks);
    with.sort_by(f64::total_cmp);
    let r = WorkspaceBenchReport {
        fk_and_checks_us_median: median(&us),
        tick_with_workspace_us_median: median(&with),
        tick_without_workspace_us_median: median(&without),
        tick_with_workspace_us_p99: with[(with.len() as f64 * 0.99) as usize],
        evaluations_per_tick: evaluations as f64 / a.ticks as f64,
        workspace_stops: stops,
        ticks: a.ticks,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!("workspace at 1 kHz ({} ticks; the sweep met the plane {} times)", r.ticks, r.workspace_stops);
    println!("  forward kinematics + checks of one configuration: median {:.2} us", r.fk_and_checks_us_median);
    println!(
        "  control tick: median {:.2} us with the workspace ({:.1} evaluations a tick, p99 {:.1} us), {:.2} us without",
        r.tick_with_workspace_us_median, r.evaluations_per_tick, r.tick_with_workspace_us_p99, r.tick_without_workspace_us_median
    );
    Ok(())
}
