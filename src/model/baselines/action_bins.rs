//! C-BeT's action bins: k-means over single-step normalised actions (Behavior Transformers section 3.2),
//! seeded by k-means++ and refined by Lloyd iterations. The centres are a non-trained variable of the
//! policy (`bins.centers`), so they are saved in its checkpoint and the training state.

use tch::{nn, Kind, Tensor};

pub struct ActionBins {
    /// [k, action_dim], normalised action units.
    pub centers: Tensor,
}

impl ActionBins {
    /// Zeroed centres of `k` bins of `dim` (filled by `fit` or a checkpoint).
    pub fn new(p: nn::Path, k: i64, dim: i64) -> Self {
        Self { centers: p.zeros_no_train("centers", &[k, dim]) }
    }

    pub fn k(&self) -> i64 {
        self.centers.size()[0]
    }

    /// Fits the centres to `x` [N, dim] (normalised actions): k-means++ seeding from a generator seeded
    /// with `seed`, then `iterations` Lloyd steps; an empty bin takes the point farthest from its centre.
    pub fn fit(&mut self, x: &Tensor, iterations: i64, seed: u64) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let x = x.to_kind(Kind::Float).to_device(self.centers.device());
        let (n, k) = (x.size()[0], self.k());
        tch::no_grad(|| {
            let mut chosen = vec![rng.random_range(0..n)];
            let mut d2 = squared_distances(&x, &x.get(chosen[0]).unsqueeze(0)).squeeze_dim(1);
            while (chosen.len() as i64) < k {
                let w = Vec::<f64>::try_from(&d2.to_kind(Kind::Double)).unwrap_or_default();
                let total: f64 = w.iter().sum();
                let next = if total > 0.0 { pick_weighted(&w, rng.random::<f64>() * total) } else { rng.random_range(0..n) };
                chosen.push(next);
                d2 = d2.minimum(&squared_distances(&x, &x.get(next).unsqueeze(0)).squeeze_dim(1));
            }
            let mut centers = x.index_select(0, &Tensor::from_slice(&chosen).to_device(x.device()));
            for _ in 0..iterations {
                let d = squared_distances(&x, &centers);
                let assign = d.argmin(1, false);
                let one_hot = assign.one_hot(k).to_kind(Kind::Float); // [N, k]
                let counts = one_hot.sum_dim_intlist(0, false, Kind::Float);
                let sums = one_hot.transpose(0, 1).matmul(&x);
                let fresh = &sums / counts.clamp_min(1.0).unsqueeze(1);
                let empty = counts.eq(0.0).unsqueeze(1);
                let far = x.get(d.min_dim(1, false).0.argmax(0, false).int64_value(&[])).unsqueeze(0).expand_as(&fresh);
                centers = fresh.where_self(&empty.logical_not(), &far);
            }
            self.centers.copy_(&centers);
        });
    }

    /// Index of the nearest centre for each row of `x` [..., dim].
    pub fn assign(&self, x: &Tensor) -> Tensor {
        let dim = *x.size().last().expect("actions have a feature dimension");
        let lead: Vec<i64> = x.size()[..x.dim() - 1].to_vec();
        squared_distances(&x.reshape([-1, dim]), &self.centers).argmin(1, false).view(lead.as_slice())
    }
}

/// ||a_i - b_j||^2 for a [N, D] and b [M, D]: [N, M].
fn squared_distances(a: &Tensor, b: &Tensor) -> Tensor {
    let cross = a.matmul(&b.transpose(0, 1));
    (a.square().sum_dim_intlist(1, true, Kind::Float) - cross * 2.0 + b.square().sum_dim_intlist(1, false, Kind::Float).unsqueeze(0))
        .clamp_min(0.0)
}

fn pick_weighted(w: &[f64], mut r: f64) -> i64 {
    for (i, wi) in w.iter().enumerate() {
        r -= wi;
        if r <= 0.0 {
            return i as i64;
        }
    }
    w.len() as i64 - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_well_separated_clusters() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let mut bins = ActionBins::new(vs.root() / "bins", 3, 2);
        let truth = Tensor::from_slice(&[0.0f32, 0.0, 5.0, 5.0, -5.0, 5.0]).view([3, 2]);
        tch::manual_seed(0);
        let x = (truth.repeat([200, 1]) + Tensor::randn([600, 2], (Kind::Float, tch::Device::Cpu)) * 0.1).view([600, 2]);
        bins.fit(&x, 10, 1);
        let found = bins.assign(&truth);
        let mut ids = Vec::<i64>::try_from(&found).unwrap();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), 3, "each true cluster has its own bin: {found:?}");
        let err = (bins.centers.index_select(0, &found) - &truth).abs().max().double_value(&[]);
        assert!(err < 0.05, "centres within 0.05 of the truth: {err}");
    }
}
