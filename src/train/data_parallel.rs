//! Data-parallel training over a c10d process group (`distributed/`): every rank starts from rank 0's
//! weights and optimiser state, computes the loss on its own shard of each global batch, and takes the
//! same AdamW step on gradients averaged over the ranks, so the ranks' weights stay identical. What the
//! optimiser does not see is made identical too: after each update rank 0's codebooks and codebook usage
//! are broadcast, so dead-code re-seeding follows rank 0's decisions. Every `verify_every_steps` the
//! ranks compare a fingerprint of every variable's bits with rank 0's and stop if one differs.

use super::learner::Learner;
use crate::distributed::{DistributedError, ProcessGroup, World};
use crate::optimizer::Optimizer;
use tch::{Kind, Tensor};

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistributedSettings {
    /// Seconds a rank waits for the others at the rendezvous and in each collective before it stops
    /// with an error (a peer that crashed is usually reported at once; one that hangs, after this).
    /// Keep it above a validation's duration: the other ranks wait while rank 0 validates.
    pub timeout_s: f64,
    /// Compare every variable's bits with rank 0's every this many updates (0: never).
    pub verify_every_steps: i64,
}

impl Default for DistributedSettings {
    fn default() -> Self {
        Self { timeout_s: 300.0, verify_every_steps: 500 }
    }
}

/// What a distributed run reports in its summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DistributedReport {
    pub world_size: usize,
    pub rank: usize,
    /// Updates after which every variable was checked bit-identical to rank 0's.
    pub verified_steps: i64,
}

pub struct DataParallel {
    group: ProcessGroup,
    settings: DistributedSettings,
    verified_steps: i64,
}

impl DataParallel {
    pub fn join(world: &World, settings: &DistributedSettings) -> Result<Self, DistributedError> {
        let timeout = std::time::Duration::from_secs_f64(settings.timeout_s.max(1.0));
        Ok(Self { group: ProcessGroup::join(world, timeout)?, settings: settings.clone(), verified_steps: 0 })
    }

    pub fn world(&self) -> &World {
        &self.group.world
    }

    /// This rank's windows of a global batch of `batch`: (first, count).
    pub fn shard(&self, batch: i64) -> (i64, i64) {
        let local = batch / self.world().size as i64;
        (local * self.world().rank as i64, local)
    }

    /// Every rank takes rank 0's weights (live and EMA), optimiser moments and codebook usage.
    pub fn start(&self, live: &mut Learner, shadow: &mut Learner, opt: &Optimizer) -> Result<(), DistributedError> {
        let mut tensors = sorted_variables(live);
        tensors.extend(sorted_variables(shadow));
        tensors.extend(opt.state().0.into_values());
        tensors.extend(codebook_state(live));
        self.group.broadcast(&tensors, 0, "broadcasting rank 0's weights at the start")
    }

    /// Averages the gradients over the ranks (before clipping and the AdamW step).
    pub fn average_gradients(&self, grads: &[Tensor], step: i64) -> Result<(), DistributedError> {
        self.group.all_reduce_mean(grads, &format!("the gradient all-reduce of step {}", step + 1))
    }

    /// After update `step`: rank 0's codebooks and usage everywhere, then the periodic bit check.
    pub fn after_update(&mut self, live: &mut Learner, step: i64) -> Result<(), DistributedError> {
        let state = codebook_state(live);
        if !state.is_empty() {
            self.group.broadcast(&state, 0, &format!("broadcasting rank 0's codebooks after step {}", step + 1))?;
        }
        let every = self.settings.verify_every_steps;
        if every > 0 && (step + 1) % every == 0 {
            self.verify(live, step + 1)?;
        }
        Ok(())
    }

    /// The mean over the ranks of each value (a logged loss is the global batch's).
    pub fn mean(&self, values: &[f64], what: &str) -> Result<Vec<f64>, DistributedError> {
        let t = Tensor::from_slice(values);
        self.group.all_reduce_mean(std::slice::from_ref(&t), what)?;
        Ok(Vec::<f64>::try_from(&t).expect("a 1-D f64 tensor"))
    }

    /// Whether any rank raised `flag` (SIGINT on one rank stops all of them at the same step).
    pub fn any(&self, flag: bool, step: i64) -> Result<bool, DistributedError> {
        Ok(self.mean(&[if flag { 1.0 } else { 0.0 }], &format!("the stop vote after step {}", step + 1))?[0] > 0.0)
    }

    pub fn barrier(&self, what: &str) -> Result<(), DistributedError> {
        self.group.barrier(what)
    }

    /// Fails unless every variable's bits equal rank 0's after `steps` updates.
    pub fn verify(&mut self, live: &Learner, steps: i64) -> Result<(), DistributedError> {
        let names: Vec<(String, Tensor)> = named_variables(live);
        let own: Vec<f64> = names.iter().flat_map(|(_, t)| fingerprint(t)).collect();
        let theirs = Tensor::from_slice(&own);
        self.group.broadcast(std::slice::from_ref(&theirs), 0, &format!("the weight check after step {steps}"))?;
        let theirs = Vec::<f64>::try_from(&theirs).expect("a 1-D f64 tensor");
        if let Some(i) = (0..names.len()).find(|&i| own[2 * i..2 * i + 2] != theirs[2 * i..2 * i + 2]) {
            return Err(DistributedError::Diverged {
                rank: self.world().rank,
                size: self.world().size,
                what: format!(
                    "variable `{}` differs from rank 0's after step {steps}: the ranks diverged (a rank-local random draw or a \
                     non-deterministic kernel); stop every rank and report it",
                    names[i].0
                ),
            });
        }
        self.verified_steps = steps;
        Ok(())
    }

    pub fn report(&self) -> DistributedReport {
        DistributedReport { world_size: self.world().size, rank: self.world().rank, verified_steps: self.verified_steps }
    }
}

fn named_variables(l: &Learner) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = l.vs().variables().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn sorted_variables(l: &Learner) -> Vec<Tensor> {
    named_variables(l).into_iter().map(|(_, t)| t).collect()
}

/// Each codebook and its usage (shallow: a broadcast into them changes the quantisers).
fn codebook_state(l: &mut Learner) -> Vec<Tensor> {
    l.quantisers().into_iter().flat_map(|(_, q)| [q.codebook.shallow_clone(), q.training_state().0]).collect()
}

/// FNV-1a over a tensor's f32 bits, as two exactly representable halves.
fn fingerprint(t: &Tensor) -> [f64; 2] {
    let values = Vec::<f32>::try_from(&t.detach().to_kind(Kind::Float).flatten(0, -1)).expect("a float tensor");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        h = (h ^ v.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    [(h >> 32) as f64, (h & 0xffff_ffff) as f64]
}
