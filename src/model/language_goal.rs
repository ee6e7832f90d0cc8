//! Language goal network phi_l and its vector quantiser (paper section 3.3, "discrete language
//! conditioning"): the 384-d sentence embedding z_l goes through an MLP and is snapped to the nearest
//! code of the language codebook e_l; the quantised goal becomes part of the condition g.

use super::vq::{Quantised, VectorQuantiser};
use crate::model::config::LanguageConfig;
use tch::{nn, nn::Module, Tensor};

pub struct LanguageGoal {
    mlp: nn::Sequential,
    /// None when the language VQ is disabled (ablation).
    pub vq: Option<VectorQuantiser>,
}

/// The goal vector that conditions the U-Net, and the quantisation that produced it.
pub struct Goal {
    pub goal: Tensor,
    pub quantised: Option<Quantised>,
}

impl LanguageGoal {
    pub fn new(p: nn::Path, config: &LanguageConfig) -> Self {
        let mlp = nn::seq()
            .add(nn::linear(&p / "mlp" / 0, config.embedding_dim, config.hidden_dim, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&p / "mlp" / 1, config.hidden_dim, config.goal_dim, Default::default()));
        let vq = config.vq.enabled.then(|| VectorQuantiser::new(&p / "vq", &config.vq, config.goal_dim));
        Self { mlp, vq }
    }

    /// phi_l(z_l) before quantisation [B, goal_dim].
    pub fn project(&self, z_l: &Tensor) -> Tensor {
        self.mlp.forward(z_l)
    }

    /// The language code each z_l [B, embedding_dim] is snapped to and the L2 distance to it
    /// (None without the language VQ).
    pub fn code_of(&self, z_l: &Tensor) -> Option<Vec<(i64, f64)>> {
        let vq = self.vq.as_ref()?;
        tch::no_grad(|| {
            let phi = self.project(z_l);
            let idx = vq.nearest(&phi);
            let d = (&phi - vq.codebook.index_select(0, &idx)).norm_scalaropt_dim(2, [1], false);
            let idx = Vec::<i64>::try_from(&idx).ok()?;
            let d = Vec::<f64>::try_from(&d.to_kind(tch::Kind::Double)).ok()?;
            Some(idx.into_iter().zip(d).collect())
        })
    }

    /// z_l [B, embedding_dim] -> quantised phi_l(z_l) [B, goal_dim].
    pub fn forward(&mut self, z_l: &Tensor, train: bool) -> Goal {
        let phi = self.mlp.forward(z_l);
        match self.vq.as_mut() {
            Some(vq) => {
                let q = vq.forward(&phi, train);
                Goal { goal: q.z_q.shallow_clone(), quantised: Some(q) }
            }
            None => Goal { goal: phi, quantised: None },
        }
    }
}
