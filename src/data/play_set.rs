//! An imported dataset opened for training: its memory-mapped episodes, the split into training and
//! held-out recordings (whole recordings, never windows of one recording on both sides), the windows of
//! each side, and the check that the dataset fits the model it is to train.

use super::cache::{DatasetIndex, Episode};
use super::windows::{self, Window};
use crate::model::config::ModelConfig;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum PlaySetError {
    #[error("cannot open the imported dataset {dir}: {reason}. Run `playfusion dataset import --config ... --out {dir}` first")]
    Open { dir: PathBuf, reason: String },
    #[error("dataset {dir} does not fit the model: {what}")]
    Mismatch { dir: PathBuf, what: String },
    #[error("dataset {dir}: held-out recording `{name}` is not in the dataset (it has {have:?})")]
    UnknownRecording { dir: PathBuf, name: String, have: Vec<String> },
    #[error("dataset {dir} has no annotated windows for training (every segment is in a held-out recording, or there are none)")]
    NoTrainingWindows { dir: PathBuf },
}

pub struct PlaySet {
    pub dir: PathBuf,
    pub index: DatasetIndex,
    pub episodes: Vec<Episode>,
    pub train: Vec<Window>,
    pub held_out: Vec<Window>,
    /// Names of the held-out recordings.
    pub held_out_recordings: Vec<String>,
}

impl PlaySet {
    /// Opens `dir`, checks it against `model`, and splits it: `held_out` names recordings explicitly,
    /// otherwise `fraction` of them (at least one when there are two or more) are drawn with `seed`.
    pub fn open(dir: &Path, model: &ModelConfig, held_out: &[String], fraction: f64, seed: u64) -> Result<Self, PlaySetError> {
        let open_err = |reason: String| PlaySetError::Open { dir: dir.into(), reason };
        let index = DatasetIndex::open(dir).map_err(|e| open_err(format!("dataset.json: {e}")))?;
        check_fit(dir, &index, model)?;
        let episodes = index
            .episodes
            .iter()
            .map(|name| Episode::open(&index, dir, name).map_err(|e| open_err(format!("episode {name}: {e}"))))
            .collect::<Result<Vec<_>, _>>()?;
        let held: Vec<String> = if !held_out.is_empty() {
            for name in held_out {
                if !index.episodes.contains(name) {
                    return Err(PlaySetError::UnknownRecording { dir: dir.into(), name: name.clone(), have: index.episodes.clone() });
                }
            }
            held_out.to_vec()
        } else {
            let n = index.episodes.len();
            let k = if n >= 2 && fraction > 0.0 { ((n as f64 * fraction).round() as usize).clamp(1, n - 1) } else { 0 };
            let mut names = index.episodes.clone();
            names.shuffle(&mut rand::rngs::StdRng::seed_from_u64(seed));
            let mut held = names[..k].to_vec();
            held.sort();
            held
        };
        let (mut train, mut val) = (Vec::new(), Vec::new());
        for (i, (name, ep)) in index.episodes.iter().zip(&episodes).enumerate() {
            let w = windows::enumerate(i, ep);
            if held.contains(name) {
                val.extend(w)
            } else {
                train.extend(w)
            }
        }
        if train.is_empty() {
            return Err(PlaySetError::NoTrainingWindows { dir: dir.into() });
        }
        Ok(Self { dir: dir.into(), index, episodes, train, held_out: val, held_out_recordings: held })
    }

    /// The distinct instructions of the training windows, sorted.
    pub fn training_instructions(&self) -> Vec<String> {
        let mut v: Vec<String> = self.train.iter().map(|w| w.instruction.clone()).collect();
        v.sort();
        v.dedup();
        v
    }

    /// Every distinct instruction in the dataset (both sides of the split), sorted.
    pub fn all_instructions(&self) -> Vec<String> {
        let mut v: Vec<String> = self.train.iter().chain(&self.held_out).map(|w| w.instruction.clone()).collect();
        v.sort();
        v.dedup();
        v
    }
}

fn check_fit(dir: &Path, d: &DatasetIndex, m: &ModelConfig) -> Result<(), PlaySetError> {
    let mismatch = |what: String| Err(PlaySetError::Mismatch { dir: dir.into(), what });
    if d.state_dim as i64 != m.state_dim || d.action_dim as i64 != m.action_dim {
        return mismatch(format!(
            "state/action size {}/{} in the dataset, {}/{} in the model",
            d.state_dim, d.action_dim, m.state_dim, m.action_dim
        ));
    }
    if (d.dt_s - m.dt_s).abs() > 1e-9 {
        return mismatch(format!("dt_s {} in the dataset, {} in the model: re-import with dt_s: {}", d.dt_s, m.dt_s, m.dt_s));
    }
    if d.arm_joint_names != m.joint_names {
        return mismatch(format!("arm joints {:?} in the dataset, {:?} in the model", d.arm_joint_names, m.joint_names));
    }
    for cam in &m.cameras {
        match d.cameras.get(&cam.name) {
            None => {
                return mismatch(format!(
                    "the model's camera `{}` is not in the dataset (it has {:?})",
                    cam.name,
                    d.cameras.keys().collect::<Vec<_>>()
                ))
            }
            Some(&[h, w]) if h as i64 != cam.height || w as i64 != cam.width => {
                return mismatch(format!(
                    "camera `{}` is {h}x{w} in the dataset, {}x{} in the model: re-import at the model's size",
                    cam.name, cam.height, cam.width
                ))
            }
            _ => {}
        }
    }
    Ok(())
}
