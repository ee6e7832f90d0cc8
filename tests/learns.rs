//! The network learns, not just runs: sampled chunks follow the instruction they are conditioned on.

mod common;

use playfusion::data::synthetic::{chunk_rms, SyntheticPlay};
use playfusion::model::config::SamplerKind;
use playfusion::model::policy::PlayFusionPolicy;
use playfusion::optimizer::OptimizerSettings;
use playfusion::train::fit::fit;
use tch::Device;

#[test]
fn sampled_chunks_follow_their_instruction() {
    common::keep_freed_memory();
    tch::set_num_threads(2);
    // SyntheticPlay seeds libtorch too, so a run is deterministic; PF_SEED picks other data and init.
    // Measured: seed 7 passes at 1600 steps (at 1200, 14 of 16 samples were close: one short); seed 9
    // fails, its language VQ putting two instructions on one code (docs/known-limits.md).
    let config = common::tiny_config();
    let instructions = ["open the microwave", "turn on the light", "slide the cabinet", "move the kettle"];
    let play = SyntheticPlay::new(
        &config,
        &instructions,
        &[1, 1, 1, 1],
        std::env::var("PF_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(7),
        Device::Cpu,
    );
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };
    let steps = std::env::var("PF_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(1600);
    fit(&mut policy, &play, steps, 64, &settings, |s, t, _| {
        if s % 100 == 0 {
            eprintln!("step {s} loss {:.4} diffusion {:.4}", t.total.double_value(&[]), t.diffusion);
        }
    })
    .unwrap();
    // Distances between the tasks' own trajectories: what "following the wrong instruction" costs.
    let mut min_between = f64::MAX;
    for i in 0..4 {
        for j in 0..i {
            min_between = min_between.min(chunk_rms(&play.tasks[i].modes[0], &play.tasks[j].modes[0]));
        }
    }
    // Every sample is nearest to its own instruction's trajectory, and at least 15 of 16 lie within a
    // quarter of the distance between tasks (a diffusion sampler may produce a rare outlier).
    for (i, task) in play.tasks.iter().enumerate() {
        let obs = play.observation(i, 16);
        let chunk = policy.sample(&obs, SamplerKind::Ddim, 10, Some(i as i64)).unwrap();
        let mut close = 0;
        for b in 0..16 {
            let s = chunk.actions.get(b);
            let errs: Vec<f64> = play.tasks.iter().map(|t| chunk_rms(&s, &t.modes[0])).collect();
            let nearest = (0..errs.len()).min_by(|&x, &y| errs[x].total_cmp(&errs[y])).unwrap();
            eprintln!("task {i} sample {b}: rms {:.4} to its own task (tasks are >= {min_between:.4} apart)", errs[i]);
            assert_eq!(
                nearest, i,
                "instruction {:?}: sample {b} is nearer task {nearest} ({:.4} vs {:.4})",
                task.instruction, errs[nearest], errs[i]
            );
            if errs[i] < 0.25 * min_between {
                close += 1;
            }
        }
        assert!(
            close >= 15,
            "instruction {:?}: only {close}/16 samples within {:.4} rad RMS of its trajectory",
            task.instruction,
            0.25 * min_between
        );
    }
}
