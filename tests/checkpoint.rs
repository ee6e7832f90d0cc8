//! Checkpoints: a round trip gives bit-identical samples for the same seed; a corrupt, foreign,
//! mismatched or incomplete file is refused with an error that names what is wrong.

mod common;

use playfusion::checkpoint::{self, CheckpointError};
use playfusion::data::synthetic::SyntheticPlay;
use playfusion::model::conditioning::Observation;
use playfusion::model::config::SamplerKind;
use playfusion::model::policy::PlayFusionPolicy;
use playfusion::optimizer::OptimizerSettings;
use playfusion::train::fit::fit;
use safetensors::tensor::{SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;
use tch::Device;

fn trained() -> (PlayFusionPolicy, SyntheticPlay) {
    let config = common::tiny_config();
    let play = SyntheticPlay::new(&config, &["open the microwave", "turn on the light"], &[1, 2], 3, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    fit(&mut policy, &play, 5, 8, &OptimizerSettings::default(), |_, _, _| {}).unwrap();
    (policy, play)
}

fn samples(policy: &mut PlayFusionPolicy, obs: &Observation, sampler: SamplerKind) -> Vec<f32> {
    let chunk = policy.sample(obs, sampler, 10, Some(42)).unwrap();
    Vec::<f32>::try_from(&chunk.actions.flatten(0, -1)).unwrap()
}

/// Rewrites a checkpoint with edited tensors and metadata.
fn rewrite(src: &Path, dst: &Path, edit: impl Fn(&mut Vec<(String, Vec<usize>, Vec<u8>)>, &mut HashMap<String, String>)) {
    let bytes = std::fs::read(src).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta = header.metadata().clone().unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> =
        st.tensors().into_iter().map(|(n, v)| (n, v.shape().to_vec(), v.data().to_vec())).collect();
    edit(&mut tensors, &mut meta);
    let views: Vec<(String, TensorView)> =
        tensors.iter().map(|(n, s, d)| (n.clone(), TensorView::new(safetensors::Dtype::F32, s.clone(), d).unwrap())).collect();
    safetensors::tensor::serialize_to_file(views, &Some(meta), dst).unwrap();
}

#[test]
fn round_trip_gives_bit_identical_samples() {
    let (mut policy, play) = trained();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.safetensors");
    checkpoint::save(&policy, &path).unwrap();
    let mut loaded = checkpoint::load(&path, Device::Cpu).unwrap();
    assert_eq!(loaded.config, policy.config);
    assert_eq!(loaded.action_normalizer, policy.action_normalizer);
    let obs = play.observation(1, 3);
    for sampler in [SamplerKind::Ddim, SamplerKind::Ddpm] {
        let a = samples(&mut policy, &obs, sampler);
        let b = samples(&mut loaded, &obs, sampler);
        assert!(a == b, "{sampler:?} samples differ after the round trip: {:?} vs {:?}", &a[..4], &b[..4]);
    }
    // Metadata a user (or another tool) can read without playfusion.
    let bytes = std::fs::read(&path).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().clone().unwrap();
    for key in [
        "model_config",
        "action_normalizer",
        "state_normalizer",
        "joint_names",
        "dt_s",
        "obs_horizon",
        "horizon",
        "action_horizon",
        "language_model",
        "format_version",
    ] {
        assert!(meta.contains_key(key), "metadata lacks {key}");
    }
    assert!(SafeTensors::deserialize(&bytes).unwrap().names().iter().any(|n| n.as_str() == "unet.down.0.res.1.conv1.conv.weight"));
}

#[test]
fn corrupt_foreign_and_mismatched_files_are_refused_with_reasons() {
    let (policy, _) = trained();
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    checkpoint::save(&policy, &good).unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let truncated = dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let e = checkpoint::load(&truncated, Device::Cpu).err().expect("truncated file refused");
    assert!(matches!(e, CheckpointError::Corrupt { .. }), "{e}");
    assert!(e.to_string().contains("truncated.safetensors") && e.to_string().contains("truncated or corrupt"), "{e}");

    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"\xff\xff\xff\xff\xff\xff\xff\x7fnot a checkpoint").unwrap();
    assert!(matches!(checkpoint::load(&garbage, Device::Cpu), Err(CheckpointError::Corrupt { .. })));

    let missing = dir.path().join("nope.safetensors");
    let e = checkpoint::load(&missing, Device::Cpu).err().unwrap();
    assert!(matches!(e, CheckpointError::Read { .. }) && e.to_string().contains("nope.safetensors"), "{e}");

    let foreign = dir.path().join("foreign.safetensors");
    rewrite(&good, &foreign, |_, m| {
        m.remove("format");
    });
    assert!(matches!(checkpoint::load(&foreign, Device::Cpu), Err(CheckpointError::NotAPolicy { .. })));

    let future = dir.path().join("future.safetensors");
    rewrite(&good, &future, |_, m| {
        m.insert("format_version".into(), "99".into());
    });
    let e = checkpoint::load(&future, Device::Cpu).err().unwrap();
    assert!(e.to_string().contains("version 99"), "{e}");

    let lacking = dir.path().join("lacking.safetensors");
    rewrite(&good, &lacking, |t, _| t.retain(|(n, _, _)| n != "unet.mid.1.film.weight"));
    let e = checkpoint::load(&lacking, Device::Cpu).err().unwrap();
    assert!(matches!(&e, CheckpointError::MissingTensor { name, .. } if name == "unet.mid.1.film.weight"), "{e}");

    let extra = dir.path().join("extra.safetensors");
    rewrite(&good, &extra, |t, _| t.push(("unet.bogus.weight".into(), vec![1], vec![0; 4])));
    let e = checkpoint::load(&extra, Device::Cpu).err().unwrap();
    assert!(e.to_string().contains("unet.bogus.weight"), "{e}");

    let reshaped = dir.path().join("reshaped.safetensors");
    rewrite(&good, &reshaped, |t, _| {
        let entry = t.iter_mut().find(|(n, _, _)| n == "unet.final.conv.bias").unwrap();
        entry.1 = vec![entry.1[0] / 2];
        entry.2.truncate(entry.2.len() / 2);
    });
    let e = checkpoint::load(&reshaped, Device::Cpu).err().unwrap();
    assert!(matches!(&e, CheckpointError::Shape { name, .. } if name == "unet.final.conv.bias"), "{e}");

    let bad_config = dir.path().join("badconfig.safetensors");
    rewrite(&good, &bad_config, |_, m| {
        let mut c: serde_json::Value = serde_json::from_str(&m["model_config"]).unwrap();
        c["horizon"] = 18.into();
        m.insert("model_config".into(), c.to_string());
    });
    let e = checkpoint::load(&bad_config, Device::Cpu).err().unwrap();
    assert!(matches!(e, CheckpointError::Config { .. }) && e.to_string().contains("horizon"), "{e}");

    let mut other = policy.config.clone();
    other.horizon = 32;
    other.unet.vq.codebook_size = 128;
    let e = checkpoint::load_expecting(&good, &other, Device::Cpu).err().unwrap();
    let msg = e.to_string();
    assert!(msg.contains("horizon: checkpoint has 16, expected 32") && msg.contains("unet.vq.codebook_size"), "{msg}");
}

#[test]
fn every_baseline_checkpoint_is_served_as_its_kind_with_identical_predictions_and_a_playfusion_one_as_playfusion() {
    use playfusion::checkpoint::Served;
    use playfusion::model::baselines::{BaselineKind, BaselineSettings};
    let (policy, play) = trained();
    let dir = tempfile::tempdir().unwrap();
    let mut settings = BaselineSettings::default();
    settings.gcbc.hidden_dim = 24;
    (settings.cbet.bins, settings.cbet.width, settings.play_lmp.hidden_dim) = (8, 32, 32);
    let obs = play.batch(4).0;
    for kind in BaselineKind::ALL {
        let mut baseline = kind.build(&policy.config, &settings, Device::Cpu);
        baseline.fit_data(&play.all_actions(), &play.all_states());
        baseline.core_mut().training_instructions = vec!["open the microwave".into()];
        let before = Vec::<f32>::try_from(&baseline.predict(&obs, Some(3)).flatten(0, -1)).unwrap();
        let file = dir.path().join(format!("{}.safetensors", kind.format()));
        checkpoint::save_baseline(baseline.as_ref(), &file).unwrap();
        match checkpoint::load_served(&file, Device::Cpu).unwrap() {
            Served::Baseline(mut p) => {
                assert_eq!(p.kind(), kind);
                let saved = p.settings();
                assert_eq!(
                    (saved.gcbc == settings.gcbc, saved.cbet == settings.cbet, saved.play_lmp == settings.play_lmp),
                    match kind {
                        BaselineKind::Gcbc => (true, false, false),
                        BaselineKind::Cbet => (false, true, false),
                        BaselineKind::PlayLmp => (false, false, true),
                    }
                );
                assert_eq!(p.core().training_instructions, ["open the microwave"]);
                let after = Vec::<f32>::try_from(&p.predict(&obs, Some(3)).flatten(0, -1)).unwrap();
                assert_eq!(after, before, "{} predicts the same chunk after a save and load", kind.name());
            }
            Served::PlayFusion(_) => panic!("a {} checkpoint loaded as PlayFusion", kind.name()),
        }
    }
    checkpoint::save(&policy, &dir.path().join("pf.safetensors")).unwrap();
    assert!(matches!(checkpoint::load_served(&dir.path().join("pf.safetensors"), Device::Cpu).unwrap(), Served::PlayFusion(_)));
}
