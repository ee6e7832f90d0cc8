//! The Rust noise schedules and DDPM / DDIM steps against Python `diffusers` (golden file written by
//! tests/golden/make_diffusers_golden.py), for several N and both schedules, to 1e-6.

use playfusion::model::config::{BetaSchedule, DiffusionConfig, SamplerKind};
use playfusion::model::diffusion::NoiseScheduler;
use serde_json::Value;
use tch::Tensor;

const TOL: f64 = 1e-6;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

fn ints(v: &Value) -> Vec<usize> {
    v.as_array().expect("array").iter().map(|x| x.as_u64().expect("integer") as usize).collect()
}

fn assert_close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= tol, "{what}[{i}]: rust {g} vs diffusers {w} (|diff| {} > {tol})", (g - w).abs());
    }
}

fn tensor(v: &[f64], shape: &[i64]) -> Tensor {
    Tensor::from_slice(&v.iter().map(|&x| x as f32).collect::<Vec<_>>()).view(shape)
}

fn to_vec(t: &Tensor) -> Vec<f64> {
    Vec::<f32>::try_from(&t.flatten(0, -1)).unwrap().into_iter().map(f64::from).collect()
}

#[test]
fn schedules_and_steps_match_diffusers() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/diffusers_schedulers.json")).expect("golden file");
    let golden: Value = serde_json::from_str(&text).unwrap();
    let shape: Vec<i64> = golden["meta"]["shape"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
    let sample = tensor(&floats(&golden["meta"]["sample"]), &shape);
    let eps = tensor(&floats(&golden["meta"]["eps"]), &shape);
    let cases = golden["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    for case in cases {
        let n = case["train_steps"].as_u64().unwrap() as usize;
        let name = case["schedule"].as_str().unwrap();
        let beta_schedule = if name == "linear" { BetaSchedule::Linear } else { BetaSchedule::SquaredcosCapV2 };
        let cfg = DiffusionConfig { beta_schedule, train_steps: n, ..Default::default() };
        let s = NoiseScheduler::new(&cfg);
        let label = format!("{name} N={n}");
        let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        assert_close(&format!("{label} betas"), &f(&s.betas), &floats(&case["betas"]), TOL);
        assert_close(&format!("{label} alphas_cumprod"), &f(&s.alphas_cumprod), &floats(&case["alphas_cumprod"]), TOL);
        assert_eq!(s.timesteps(SamplerKind::Ddpm, n), ints(&case["ddpm_timesteps"]), "{label} DDPM timesteps");
        let variance: Vec<f64> = (0..n).map(|t| s.ddpm_variance(t)).collect();
        assert_close(&format!("{label} DDPM variance"), &variance, &floats(&case["ddpm_variance"]), TOL);
        for step in case["ddpm_steps"].as_array().unwrap() {
            let t = step["t"].as_u64().unwrap() as usize;
            let noise = tensor(&floats(&step["noise"]), &shape);
            let got = to_vec(&s.ddpm_step(&eps, t, &sample, &noise));
            assert_close(&format!("{label} DDPM step t={t}"), &got, &floats(&step["prev_sample"]), 1e-5);
        }
        for ddim in case["ddim"].as_array().unwrap() {
            let k = ddim["inference_steps"].as_u64().unwrap() as usize;
            let timesteps = s.timesteps(SamplerKind::Ddim, k);
            assert_eq!(timesteps, ints(&ddim["timesteps"]), "{label} DDIM K={k} timesteps");
            for (i, step) in ddim["steps"].as_array().unwrap().iter().enumerate() {
                let t = timesteps[i];
                let got = to_vec(&s.ddim_step(&eps, t, timesteps.get(i + 1).copied(), &sample));
                assert_close(&format!("{label} DDIM K={k} step t={t}"), &got, &floats(&step["prev_sample"]), 1e-5);
            }
        }
    }
}
