//! "Limits" normalisation (diffusion_policy): each action and state dimension is mapped affinely from
//! its dataset [min, max] to [-1, 1]; dimensions whose range is below 1e-4 are only centred. Fitted once
//! on training data and saved in the checkpoint, so serving uses exactly the training statistics.

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// Per-dimension affine map x_n = x * scale + offset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimitsNormalizer {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub scale: Vec<f64>,
    pub offset: Vec<f64>,
}

const RANGE_EPS: f64 = 1e-4;

impl LimitsNormalizer {
    /// Identity map for `dim` dimensions (an untrained policy).
    pub fn identity(dim: usize) -> Self {
        Self { min: vec![-1.0; dim], max: vec![1.0; dim], scale: vec![1.0; dim], offset: vec![0.0; dim] }
    }

    /// Fits on data [..., D]; every leading dimension counts as a sample.
    pub fn fit(data: &Tensor) -> Self {
        let d = *data.size().last().expect("data has a feature dimension");
        let flat = data.to_kind(Kind::Double).reshape([-1, d]);
        let min = Vec::<f64>::try_from(&flat.amin(0, false)).expect("f64 min");
        let max = Vec::<f64>::try_from(&flat.amax(0, false)).expect("f64 max");
        Self::from_limits(min, max)
    }

    pub fn from_limits(min: Vec<f64>, max: Vec<f64>) -> Self {
        let (mut scale, mut offset) = (Vec::new(), Vec::new());
        for (lo, hi) in min.iter().zip(&max) {
            if hi - lo < RANGE_EPS {
                scale.push(1.0);
                offset.push(-(lo + hi) / 2.0);
            } else {
                let s = 2.0 / (hi - lo);
                scale.push(s);
                offset.push(-1.0 - s * lo);
            }
        }
        Self { min, max, scale, offset }
    }

    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    fn params(&self, like: &Tensor) -> (Tensor, Tensor) {
        let to = |v: &[f64]| Tensor::from_slice(v).to_kind(like.kind()).to_device(like.device());
        (to(&self.scale), to(&self.offset))
    }

    pub fn normalize(&self, x: &Tensor) -> Tensor {
        let (s, o) = self.params(x);
        x * s + o
    }

    pub fn unnormalize(&self, x: &Tensor) -> Tensor {
        let (s, o) = self.params(x);
        (x - o) / s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_limits_to_unit_range_and_back() {
        let data = Tensor::from_slice(&[0.0f32, 5.0, 2.0, 5.0, 4.0, 5.0]).view([3, 2]);
        let n = LimitsNormalizer::fit(&data);
        let x = n.normalize(&data);
        assert_eq!(Vec::<f32>::try_from(&x.flatten(0, -1)).unwrap(), vec![-1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let back = n.unnormalize(&x);
        assert!((back - data).abs().max().double_value(&[]) < 1e-6);
    }
}
