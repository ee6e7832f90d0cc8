//! Scores on held-out recordings: the action loss (the diffusion loss for PlayFusion, the regression
//! MSE for GCBC) and the open-loop action error, the RMS over the arm joints (rad) between the predicted
//! chunk and the recorded one, over the whole horizon H and over the executed part T_a. The same windows,
//! noise and seeds are used at every validation, so the curve measures the model, not the draw.

use super::learner::Learner;
use crate::data::batch::BatchBuilder;
use crate::data::windows::Window;
use crate::model::conditioning::Observation;
use crate::model::policy::ShapeError;
use rand::SeedableRng;
use tch::{Device, Kind, Tensor};

#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Scores {
    pub action_loss: f64,
    pub action_rmse_rad: f64,
    pub executed_rmse_rad: f64,
    /// A consistency student's gap to its teacher at its served steps (Learner::validation_loss).
    pub teacher_gap_served: Option<f64>,
}

pub struct ValidationSet {
    batches: Vec<(Observation, Tensor)>,
    pub windows: usize,
    arm_joints: i64,
    action_horizon: i64,
}

/// Seeds for the noise of the held-out loss and the sampler, fixed across validations.
const LOSS_SEED: i64 = 7_000_001;
const SAMPLE_SEED: i64 = 7_000_002;

impl ValidationSet {
    /// `count` windows spread evenly over `windows`, in batches of `batch_size`; None when there are none.
    pub fn new(builder: &BatchBuilder, windows: &[Window], count: usize, batch_size: usize, device: Device) -> Option<Self> {
        if windows.is_empty() {
            return None;
        }
        let n = count.min(windows.len());
        let picked: Vec<&Window> = (0..n).map(|i| &windows[i * windows.len() / n]).collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let batches = picked.chunks(batch_size.max(1)).map(|ws| builder.build(ws, 0, &mut rng).to_tensors(builder.model, device)).collect();
        Some(Self { batches, windows: n, arm_joints: builder.model.joint_names.len() as i64, action_horizon: builder.model.action_horizon })
    }

    pub fn score(&self, model: &mut Learner) -> Result<Scores, ShapeError> {
        let (mut loss, mut sq_all, mut sq_exec, mut n_all, mut n_exec) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut served_gap: Option<f64> = None;
        for (i, (obs, actions)) in self.batches.iter().enumerate() {
            tch::manual_seed(LOSS_SEED + i as i64);
            let b = obs.batch_size() as f64;
            let (action_loss, served) = model.validation_loss(obs, actions)?;
            loss += action_loss * b;
            if let Some(gap) = served {
                *served_gap.get_or_insert(0.0) += gap * b;
            }
            let predicted = model.predict(obs, SAMPLE_SEED + i as i64)?;
            let err = (predicted - actions).narrow(2, 0, self.arm_joints).pow_tensor_scalar(2);
            sq_all += err.sum(Kind::Double).double_value(&[]);
            n_all += err.numel() as f64;
            let exec = err.narrow(1, 0, self.action_horizon);
            sq_exec += exec.sum(Kind::Double).double_value(&[]);
            n_exec += exec.numel() as f64;
        }
        Ok(Scores {
            action_loss: loss / self.windows as f64,
            action_rmse_rad: (sq_all / n_all).sqrt(),
            executed_rmse_rad: (sq_exec / n_exec).sqrt(),
            teacher_gap_served: served_gap.map(|g| g / self.windows as f64),
        })
    }
}
