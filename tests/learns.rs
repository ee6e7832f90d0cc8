//! The network learns, not just runs: sampled chunks follow the instruction they are conditioned on.

mod common;

use playfusion::config::SamplerKind;
use playfusion::demo::fit;
use playfusion::model::policy::PlayFusionPolicy;
use playfusion::optimizer::OptimizerSettings;
use playfusion::synthetic::{chunk_rms, SyntheticPlay};
use tch::Device;

#[test]
fn sampled_chunks_follow_their_instruction() {
    tch::set_num_threads(2);
    let config = common::tiny_config();
    let instructions = ["open the microwave", "turn on the light", "slide the cabinet", "move the kettle"];
    let play = SyntheticPlay::new(&config, &instructions, &[1, 1, 1, 1], 7, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };
    let steps = std::env::var("PF_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(1200);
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
    for (i, task) in play.tasks.iter().enumerate() {
        let obs = play.observation(i, 16);
        let chunk = policy.sample(&obs, SamplerKind::Ddim, 10, Some(i as i64)).unwrap();
        for b in 0..16 {
            let err = chunk_rms(&chunk.actions.get(b), &task.modes[0]);
            eprintln!("task {i} sample {b}: rms {err:.4} (tasks are >= {min_between:.4} apart)");
            assert!(err < 0.25 * min_between, "instruction {:?}: sample {b} is {err:.4} rad RMS from its trajectory; tasks are {min_between:.4} apart", task.instruction);
        }
    }
}
