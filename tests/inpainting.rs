//! Inpainting in the sampler (real-time chunking, model/inpainting.rs): weight-1 steps come out equal
//! to the known prefix, weight-0 sampling is the plain sampler's, and a prefix of the wrong shape is
//! refused. That a trained policy continues the prefix's mode is in tests/multimodality.rs.

mod common;

use playfusion::control::prefix::weights;
use playfusion::data::synthetic::SyntheticPlay;
use playfusion::model::config::SamplerKind;
use playfusion::model::inpainting::Inpainting;
use playfusion::model::policy::PlayFusionPolicy;
use tch::{Device, Kind, Tensor};

fn rows(t: &Tensor) -> Vec<Vec<f64>> {
    let t = t.to_kind(Kind::Double);
    (0..t.size()[0]).map(|k| Vec::<f64>::try_from(&t.get(k)).unwrap()).collect()
}

#[test]
fn frozen_steps_equal_the_prefix_and_free_sampling_is_unchanged() {
    let config = common::tiny_config();
    let play = SyntheticPlay::new(&config, &["a"], &[1], 0, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    policy.fit_normalizers(&play.all_actions(), &play.all_states());
    let obs = play.observation(0, 3);
    let h = config.horizon as usize;
    let prefix = rows(&play.tasks[0].modes[0]);
    for sampler in [SamplerKind::Ddim, SamplerKind::Ddpm] {
        let plain = policy.sample(&obs, sampler, 5, Some(7)).unwrap().actions;
        let free = Inpainting::from_rows(&prefix, &vec![0.0; h], Device::Cpu);
        let unchanged = policy.sample_inpainted(&obs, sampler, 5, Some(7), Some(&free)).unwrap().actions;
        assert!(f64::try_from((&unchanged - &plain).abs().max()).unwrap() < 1e-6, "{sampler:?}: weight 0 leaves the sampler as it is");

        let frozen = 4;
        let w = weights(h, frozen, 2);
        let inpainted =
            policy.sample_inpainted(&obs, sampler, 5, Some(7), Some(&Inpainting::from_rows(&prefix, &w, Device::Cpu))).unwrap().actions;
        for b in 0..3 {
            let got = rows(&inpainted.get(b));
            for k in 0..h {
                let err = got[k].iter().zip(&prefix[k]).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
                if k < frozen {
                    assert!(err < 1e-4, "{sampler:?}: frozen step {k} is the prefix (off by {err})");
                } else if k >= frozen + 2 {
                    assert!(err > 1e-3, "{sampler:?}: free step {k} is sampled, not copied");
                }
            }
        }
    }
}

#[test]
fn a_prefix_of_the_wrong_shape_is_refused() {
    let config = common::tiny_config();
    let play = SyntheticPlay::new(&config, &["a"], &[1], 0, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    let short = Inpainting::from_rows(&vec![vec![0.0; config.action_dim as usize]; 3], &[1.0; 3], Device::Cpu);
    let e = policy.sample_inpainted(&play.observation(0, 2), SamplerKind::Ddim, 2, Some(0), Some(&short)).err().expect("refused");
    assert!(e.to_string().contains("inpainting prefix"), "{e}");
}
