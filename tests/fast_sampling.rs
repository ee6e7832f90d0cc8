//! The optimised sampling pass (`fast_sampling`: every step's FiLM in one product per block, the
//! time-major serving kernels, bare code lookup; model/unet.rs, model/serving_kernels.rs) gives the chunk the
//! plain pass gives for the same noise: on the bundled kitchen policy and on the cpu preset, with DDIM
//! and DDPM, with and without an inpainted prefix.
//!
//! Float32 sums in another order differ by ~1e-6. One U-Net evaluation agrees to 1e-5. A whole chunk
//! passes 10-50 evaluations, and DDIM's first step divides by sqrt(abar) (about 0.06), so chunks are
//! compared to 1e-4 rad. The bundled policy's codebook holds near-duplicate codes (dead codes are
//! re-seeded next to live ones), so a 1e-6 move of the bottleneck latent can pick the other code of a
//! tie; its chunks are compared to 1e-3 rad, still far below a step of the stream (~0.01 rad).

use playfusion::control::prefix::weights;
use playfusion::data::synthetic::SyntheticPlay;
use playfusion::model::conditioning::Observation;
use playfusion::model::config::{ModelConfig, SamplerKind};
use playfusion::model::inpainting::Inpainting;
use playfusion::model::policy::{Chunk, PlayFusionPolicy};
use playfusion::model::serving_kernels::HALF_PANELS_FROM_VALUES;
use std::path::Path;
use tch::{Device, Kind, Tensor};

fn sample(policy: &mut PlayFusionPolicy, fast: bool, obs: &Observation, sampler: SamplerKind, prefix: Option<&Inpainting>) -> Chunk {
    policy.set_fast_sampling(fast);
    let steps = policy.config.diffusion.inference_steps;
    policy.sample_inpainted(obs, sampler, steps, Some(11), prefix).expect("observation matches the policy")
}

/// One U-Net evaluation, plain and optimised, on the same random input at several diffusion steps.
/// Float32 sums in another order (another pass, another CPU's sgemm) move the bottleneck latent by
/// ~1e-6, which can flip a code where the latent sits on a tie between two codes: the quantiser takes
/// squared distances as |z|^2 - 2 z.e + |e|^2 in float32, so two codes whose distances differ by less
/// than its rounding (~1e-7 of |z|^2 + |e|^2) are a tie. Such an evaluation is compared code for code
/// instead: at every flipped position, the plain pass's latent must be as near the optimised pass's code
/// as its own, to 1e-5 of |z|^2 + |e|^2. A wrong pass moves latents well off such ties, and every
/// evaluation's noise prediction.
fn assert_same_noise_prediction(policy: &mut PlayFusionPolicy, obs: &Observation, what: &str) {
    let c = policy.config.clone();
    let b = obs.batch_size();
    let g = tch::no_grad(|| policy.conditioning.forward(obs, false).g);
    let codebook = policy.unet.vq.as_ref().map(|vq| vq.codebook.detach());
    let mut compared = 0;
    for t in [0i64, 10, 25, c.diffusion.train_steps as i64 - 1] {
        let x = Tensor::randn([b, c.horizon, c.action_dim], (Kind::Float, Device::Cpu));
        let k = Tensor::full([b], t, (Kind::Int64, Device::Cpu));
        let (plain, fast) = tch::no_grad(|| {
            let plain = policy.unet.forward_plain(&x, &k, &g);
            let film = policy.unet.film(&k, &g);
            (plain, policy.unet.denoise_serving(&x, &film))
        });
        let codes = |o: &playfusion::model::unet::UnetOutput| o.codes.as_ref().map(|c| Vec::<i64>::try_from(c).unwrap());
        let (pc, fc) = (codes(&plain), codes(&fast));
        let err = (&plain.eps - &fast.eps).abs().max().double_value(&[]);
        if pc == fc {
            assert!(err < 1e-5, "{what}, batch {b}, step {t}: noise predictions differ by {err:.2e}");
            compared += 1;
        } else {
            let (pc, fc, codebook) = (pc.unwrap(), fc.unwrap(), codebook.as_ref().unwrap());
            let latent = plain.latent.as_ref().expect("a latent with every code");
            for (i, (&p, &f)) in pc.iter().zip(&fc).enumerate().filter(|(_, (p, f))| p != f) {
                let gap = tie_gap(&latent.get(i as i64), codebook, p, f);
                assert!(gap < 1e-5, "{what}, batch {b}, step {t}: code {p} became {f} off a tie (relative gap {gap:.2e})");
            }
        }
    }
    assert!(compared >= 2, "{what}, batch {b}: only {compared} of 4 evaluations had the same codes");
}

/// How much nearer `z` is code `p` than code `f`, relative to the scale of the quantiser's rounding:
/// | |z - e_f|^2 - |z - e_p|^2 | / (|z|^2 + |e_p|^2), in double.
fn tie_gap(z: &Tensor, codebook: &Tensor, p: i64, f: i64) -> f64 {
    let sq = |t: &Tensor| t.to_kind(Kind::Double).pow_tensor_scalar(2).sum(Kind::Double).double_value(&[]);
    let d = |code: i64| sq(&(z - codebook.get(code)));
    (d(f) - d(p)).abs() / (sq(z) + sq(&codebook.get(p))).max(1e-12)
}

fn assert_same_chunks(policy: &mut PlayFusionPolicy, obs: &Observation, what: &str, tolerance_rad: f64) {
    let h = policy.config.horizon as usize;
    let first = sample(policy, false, obs, SamplerKind::Ddim, None).actions.get(0).to_kind(Kind::Double);
    let rows: Vec<Vec<f64>> = (0..h as i64).map(|k| Vec::<f64>::try_from(&first.get(k)).unwrap()).collect();
    let prefix = Inpainting::from_rows(&rows, &weights(h, h / 4, h / 4), Device::Cpu);
    for sampler in [SamplerKind::Ddim, SamplerKind::Ddpm] {
        for inpainting in [None, Some(&prefix)] {
            let plain = sample(policy, false, obs, sampler, inpainting);
            let fast = sample(policy, true, obs, sampler, inpainting);
            let err = (&plain.actions - &fast.actions).abs().max().double_value(&[]);
            let case = format!("{what}, {sampler:?}, batch {}, inpainted {}", obs.batch_size(), inpainting.is_some());
            assert!(err < tolerance_rad, "{case}: optimised and plain chunks differ by {err:.2e} rad");
            assert_eq!(plain.language_codes, fast.language_codes, "{case}: language codes");
        }
    }
}

#[test]
fn the_bundled_policy_samples_the_same_chunk_either_way() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/policies/kitchen.safetensors");
    let mut policy = playfusion::checkpoint::load(&path, Device::Cpu).expect("the bundled policy loads");
    let play = SyntheticPlay::new(&policy.config.clone(), &["open the microwave", "turn on the light"], &[1, 1], 0, Device::Cpu);
    assert_same_noise_prediction(&mut policy, &play.observation(1, 1), "kitchen policy");
    assert_same_chunks(&mut policy, &play.observation(1, 1), "kitchen policy", 1e-3);
    assert_same_chunks(&mut policy, &play.observation(0, 3), "kitchen policy", 1e-3);
}

/// A randomly initialised cpu-preset policy, its normalisers fitted on synthetic play. Its U-Net has
/// LeRobot's widths, so the serving pass holds its 256-channel convolutions in half-precision panels
/// (serving_kernels.rs `HALF_PANELS_FROM_VALUES`); those weights are rounded to half precision here, so
/// that the plain pass computes with the very values the panels hold and the two passes are compared at
/// float32's rounding. The rounding itself is held to its own bound in serving_kernels.rs's tests.
fn cpu_preset() -> (PlayFusionPolicy, SyntheticPlay) {
    let config = ModelConfig::from_yaml_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config/model/cpu.yaml")).unwrap();
    let play = SyntheticPlay::new(&config, &["open the microwave"], &[1], 0, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    policy.fit_normalizers(&play.all_actions(), &play.all_states());
    let mut rounded = 0;
    tch::no_grad(|| {
        for (_, mut w) in policy.vs.variables() {
            if w.numel() as i64 >= HALF_PANELS_FROM_VALUES {
                w.copy_(&w.to_kind(Kind::Half).to_kind(Kind::Float));
                rounded += 1;
            }
        }
    });
    assert_eq!(rounded, 8, "the cpu preset's U-Net has 8 convolutions of 327 k values");
    (policy, play)
}

#[test]
fn the_cpu_preset_samples_the_same_chunk_either_way() {
    let (mut policy, play) = cpu_preset();
    assert_same_noise_prediction(&mut policy, &play.observation(0, 1), "cpu preset");
    assert_same_chunks(&mut policy, &play.observation(0, 1), "cpu preset", 1e-4);
}

#[test]
fn draws_in_one_batch_are_the_chunks_of_the_repeated_observation() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/policies/kitchen.safetensors");
    let mut policy = playfusion::checkpoint::load(&path, Device::Cpu).expect("the bundled policy loads");
    let play = SyntheticPlay::new(&policy.config.clone(), &["open the microwave"], &[1], 0, Device::Cpu);
    let obs = play.observation(0, 1);
    let repeated = Observation {
        images: obs.images.iter().map(|t| t.repeat([3, 1, 1, 1, 1])).collect(),
        state: obs.state.repeat([3, 1, 1]),
        instruction: obs.instruction.repeat([3, 1]),
    };
    let draws = policy.sample_draws(&obs, 3, SamplerKind::Ddim, 10, Some(5)).unwrap();
    let batch = policy.sample(&repeated, SamplerKind::Ddim, 10, Some(5)).unwrap();
    assert_eq!(draws.actions.size(), vec![3, policy.config.horizon, policy.config.action_dim]);
    let err = (&draws.actions - &batch.actions).abs().max().double_value(&[]);
    // A tie between neighbouring codes can move a chunk by ~1e-3 rad (measured once: 1.15e-3 in 30 runs).
    assert!(err < 3e-3, "draws and the repeated observation's chunks differ by {err:.2e} rad");
    let spread = (draws.actions.get(0) - draws.actions.get(1)).abs().max().double_value(&[]);
    assert!(spread > 1e-3, "two draws came out the same ({spread:.2e} rad apart)");
    assert_eq!(draws.language_codes.as_ref().map(Vec::len), Some(3));
    assert!(policy.sample_draws(&repeated, 2, SamplerKind::Ddim, 10, None).is_err(), "draws need one observation");
}

#[test]
fn cached_frame_features_give_the_chunk_fresh_encoding_gives() {
    let (mut policy, play) = cpu_preset();
    let first = play.observation(0, 1);
    // The next observation: the newer of the two frames, then a new one.
    let mut next = first.shallow_clone();
    next.images = first.images.iter().map(|im| Tensor::cat(&[im.narrow(1, 1, 1), im.narrow(1, 0, 1).rand_like()], 1)).collect();
    let uncached = policy.sample(&next, SamplerKind::Ddim, 10, Some(3)).unwrap().actions;
    policy.conditioning.cache_frames(4);
    policy.sample(&first, SamplerKind::Ddim, 10, Some(3)).unwrap();
    let cached = policy.sample(&next, SamplerKind::Ddim, 10, Some(3)).unwrap().actions;
    let cache = &policy.conditioning.frame_caches.as_ref().unwrap()[0];
    assert_eq!((cache.hits, cache.misses), (1, 3), "the shared frame came from the cache, the new one was encoded");
    let err = (&cached - &uncached).abs().max().double_value(&[]);
    assert!(err < 1e-4, "cached and freshly encoded frames give chunks {err:.2e} rad apart");
}

#[test]
fn sampling_under_inference_mode_gives_the_chunk_no_grad_gives() {
    // The node's inference thread samples under c10::InferenceMode with the frame cache on; the cache
    // and the matrix-product weights made there are inference tensors, reused on later chunks.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/policies/kitchen.safetensors");
    let mut policy = playfusion::checkpoint::load(&path, Device::Cpu).expect("the bundled policy loads");
    let play = SyntheticPlay::new(&policy.config.clone(), &["open the microwave"], &[1], 0, Device::Cpu);
    let obs = play.observation(0, 1);
    let steps = policy.config.diffusion.inference_steps;
    let mut served = playfusion::checkpoint::load(&path, Device::Cpu).unwrap();
    served.conditioning.cache_frames(4);
    for (i, sampler) in [SamplerKind::Ddim, SamplerKind::Ddim, SamplerKind::Ddpm].into_iter().enumerate() {
        let plain = tch::no_grad(|| policy.sample(&obs, sampler, steps, Some(i as i64)).unwrap());
        let fast = {
            let _mode = playfusion::model::inference_mode::InferenceMode::enter();
            served.sample(&obs, sampler, steps, Some(i as i64)).unwrap()
        };
        let err = (&plain.actions - &fast.actions).abs().max().double_value(&[]);
        assert!(err < 1e-6, "chunk {i} ({sampler:?}): inference mode and no_grad differ by {err:.2e} rad");
        assert_eq!(plain.language_codes, fast.language_codes);
    }
    // The policy that served can still be trained: its loss has gradients.
    let (o, a) = play.batch(4);
    let loss = served.loss(&o, &a).expect("batch matches").total;
    loss.backward();
}
