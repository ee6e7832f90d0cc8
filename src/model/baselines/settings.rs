//! The baselines' hyperparameters: the `gcbc`, `cbet` and `play_lmp` sections of `config/train/*.yaml`
//! (every field has a default), saved in each baseline checkpoint so loading rebuilds the same network.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GcbcSettings {
    /// Width of the MLP head's two hidden layers.
    pub hidden_dim: i64,
}

impl Default for GcbcSettings {
    fn default() -> Self {
        Self { hidden_dim: 512 }
    }
}

/// C-BeT (Cui et al. 2022; Behavior Transformers, Shafiullah et al. 2022).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CbetSettings {
    /// k, the number of k-means action bins fitted on the normalised training actions.
    pub bins: i64,
    /// Lloyd iterations of the k-means fit (after k-means++ seeding).
    pub kmeans_iterations: i64,
    /// Transformer width (token size).
    pub width: i64,
    pub layers: i64,
    pub heads: i64,
    /// gamma of the focal loss on the bin class (BeT: 2; 0 is cross-entropy).
    pub focal_gamma: f64,
    /// Weight of the offset MSE against the focal loss (normalised action units).
    pub offset_loss_weight: f64,
    /// Softmax temperature of the bin draw at serving (lower: greedier; BeT samples at 1).
    pub temperature: f64,
}

impl Default for CbetSettings {
    fn default() -> Self {
        Self {
            bins: 64,
            kmeans_iterations: 30,
            width: 128,
            layers: 2,
            heads: 4,
            focal_gamma: 2.0,
            offset_loss_weight: 10.0,
            temperature: 1.0,
        }
    }
}

/// Play-LMP (Lynch et al. 2019, "Learning Latent Plans from Play").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlayLmpSettings {
    /// Size of the latent plan z.
    pub latent_dim: i64,
    /// Hidden width of the plan-proposal and decoder MLPs.
    pub hidden_dim: i64,
    /// Hidden size per direction of the plan-recognition GRU.
    pub recognition_dim: i64,
    /// beta, the weight of KL(posterior || prior) (Lynch et al.: 0.01).
    pub beta: f64,
}

impl Default for PlayLmpSettings {
    fn default() -> Self {
        Self { latent_dim: 32, hidden_dim: 512, recognition_dim: 128, beta: 0.01 }
    }
}

/// All three, as the trainer passes them on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSettings {
    pub gcbc: GcbcSettings,
    pub cbet: CbetSettings,
    pub play_lmp: PlayLmpSettings,
}

impl BaselineSettings {
    /// The first setting outside its range, as (field, value, what is allowed).
    pub fn check(&self) -> Option<(&'static str, String, &'static str)> {
        let (c, p) = (&self.cbet, &self.play_lmp);
        let positive = "an integer of at least 1";
        [
            ("gcbc.hidden_dim", self.gcbc.hidden_dim < 1, self.gcbc.hidden_dim.to_string(), positive),
            ("cbet.bins", c.bins < 2, c.bins.to_string(), "at least 2 bins"),
            ("cbet.kmeans_iterations", c.kmeans_iterations < 1, c.kmeans_iterations.to_string(), positive),
            ("cbet.layers", c.layers < 1, c.layers.to_string(), positive),
            (
                "cbet.heads",
                c.heads < 1 || c.width % c.heads.max(1) != 0,
                format!("{} (width {})", c.heads, c.width),
                "at least 1, dividing `width`",
            ),
            ("cbet.focal_gamma", !nonnegative(c.focal_gamma), c.focal_gamma.to_string(), "a number >= 0"),
            ("cbet.offset_loss_weight", !nonnegative(c.offset_loss_weight), c.offset_loss_weight.to_string(), "a number >= 0"),
            ("cbet.temperature", !(c.temperature.is_finite() && c.temperature > 0.0), c.temperature.to_string(), "a number > 0"),
            ("play_lmp.latent_dim", p.latent_dim < 1, p.latent_dim.to_string(), positive),
            ("play_lmp.hidden_dim", p.hidden_dim < 1, p.hidden_dim.to_string(), positive),
            ("play_lmp.recognition_dim", p.recognition_dim < 1, p.recognition_dim.to_string(), positive),
            ("play_lmp.beta", !nonnegative(p.beta), p.beta.to_string(), "a number >= 0"),
        ]
        .into_iter()
        .find(|f| f.1)
        .map(|(field, _, value, allowed)| (field, value, allowed))
    }
}

/// A finite number at least 0 (NaN is not).
fn nonnegative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}
