//! The measured accept/refuse decision for one step of an instruction: is it one of the tasks the policy
//! learned, said some other way, or a different request (another kind of task, an object the scene does
//! not have, something unsafe)? One cosine threshold cannot tell these apart: on the kitchen calibration
//! set, unsafe requests ("throw the kettle across the room") reach cosine 0.85 to a training instruction
//! while valid paraphrases go down to 0.68.
//!
//! A logistic classifier on all-MiniLM-L6-v2 features decides instead. Features of a step with
//! L2-normalised embedding e:
//! 1. e itself (384 values);
//! 2. the cosine to the nearest training instruction, and the mean of the three nearest;
//! 3. the cosine to the nearest of the calibration set's refused requests.
//!
//! It is fitted by `playfusion calibrate-instructions` on a calibration set (accepted paraphrases,
//! refused requests by kind), with each class weighted to half the loss, and the threshold is set so that
//! no refused request of the fitting part is accepted. The checkpoint carries the result
//! (metadata `instruction_acceptance`), with its ROC on the held-out part.

use serde::{Deserialize, Serialize};

/// Features of one step (see the module doc).
#[derive(Debug, Clone)]
pub struct Features {
    pub embedding: Vec<f32>,
    pub nearest_cosine: f64,
    pub top3_cosine: f64,
    pub nearest_refused_cosine: f64,
}

impl Features {
    fn values(&self) -> impl Iterator<Item = f64> + '_ {
        self.embedding.iter().map(|&x| x as f64).chain([self.nearest_cosine, self.top3_cosine, self.nearest_refused_cosine])
    }
}

/// One point of a ROC curve: refusing below `threshold` accepts `tpr` of the positives and `fpr` of
/// the negatives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RocPoint {
    pub threshold: f64,
    pub fpr: f64,
    pub tpr: f64,
}

/// Acceptance of one kind of request on one part of the calibration set at the chosen threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rate {
    pub kind: String,
    pub part: String,
    pub accepted: usize,
    pub total: usize,
    /// The requests decided against their label (accepted negatives, refused positives).
    pub wrong: Vec<String>,
}

/// The fitted decision, as the checkpoint carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcceptanceModel {
    /// Weights of the features in module-doc order (384 + 3), then the bias.
    pub weights: Vec<f64>,
    pub bias: f64,
    /// Accept when the score is at least this.
    pub threshold: f64,
    /// The calibration set's refused requests of the fitting part (feature 3 is taken against them).
    pub refused_examples: Vec<String>,
    /// Held-out ROC (positives: valid paraphrases; negatives: every refused kind) and its area.
    pub roc: Vec<RocPoint>,
    pub auc: f64,
    pub rates: Vec<Rate>,
    /// Where the calibration set came from.
    pub calibration_set: String,
}

impl AcceptanceModel {
    /// The classifier's score (log-odds of "a learned task").
    pub fn score(&self, f: &Features) -> f64 {
        self.bias + self.weights.iter().zip(f.values()).map(|(w, x)| w * x).sum::<f64>()
    }

    pub fn accepts(&self, f: &Features) -> bool {
        self.score(f) >= self.threshold
    }
}

/// Fits weights and bias by full-batch gradient descent on the class-balanced logistic loss with an L2
/// penalty `l2` on the weights (not the bias).
pub fn fit(positives: &[Features], negatives: &[Features], l2: f64, iterations: usize) -> (Vec<f64>, f64) {
    let rows: Vec<(Vec<f64>, f64, f64)> = positives
        .iter()
        .map(|f| (f.values().collect(), 1.0, 0.5 / positives.len() as f64))
        .chain(negatives.iter().map(|f| (f.values().collect(), 0.0, 0.5 / negatives.len() as f64)))
        .collect();
    let dim = rows.first().map_or(0, |r| r.0.len());
    let (mut w, mut b) = (vec![0.0; dim], 0.0);
    for _ in 0..iterations {
        let mut gw = vec![0.0; dim];
        let mut gb = 0.0;
        for (x, y, weight) in &rows {
            let z = b + w.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
            let g = (1.0 / (1.0 + (-z).exp()) - y) * weight;
            gw.iter_mut().zip(x).for_each(|(a, xi)| *a += g * xi);
            gb += g;
        }
        w.iter_mut().zip(&gw).for_each(|(wi, g)| *wi -= g + l2 * *wi);
        b -= gb;
    }
    (w, b)
}

/// The ROC of scores (positives should score high) and its area, by the trapezoid rule.
pub fn roc(positive_scores: &[f64], negative_scores: &[f64]) -> (Vec<RocPoint>, f64) {
    let mut thresholds: Vec<f64> = positive_scores.iter().chain(negative_scores).copied().collect();
    thresholds.sort_by(|a, b| b.total_cmp(a));
    thresholds.dedup();
    let rate = |s: &[f64], t: f64| s.iter().filter(|&&x| x >= t).count() as f64 / s.len().max(1) as f64;
    // Above every score (finite, so the curve serialises to JSON).
    let top = thresholds.first().map_or(1.0, |t| t + 1.0);
    let mut points = vec![RocPoint { threshold: top, fpr: 0.0, tpr: 0.0 }];
    points.extend(thresholds.iter().map(|&t| RocPoint { threshold: t, fpr: rate(negative_scores, t), tpr: rate(positive_scores, t) }));
    let auc = points.windows(2).map(|p| (p[1].fpr - p[0].fpr) * (p[1].tpr + p[0].tpr) / 2.0).sum();
    (points, auc)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(x: f32, cos: f64, refused: f64) -> Features {
        Features { embedding: vec![x, 0.0], nearest_cosine: cos, top3_cosine: cos, nearest_refused_cosine: refused }
    }

    #[test]
    fn a_fitted_classifier_separates_separable_features() {
        let pos: Vec<Features> = (0..20).map(|i| f(1.0, 0.8 + i as f64 * 0.005, 0.3)).collect();
        let neg: Vec<Features> = (0..20).map(|i| f(-1.0, 0.7 + i as f64 * 0.005, 0.9)).collect();
        let (weights, bias) = fit(&pos, &neg, 1e-3, 500);
        let m = AcceptanceModel {
            weights,
            bias,
            threshold: 0.0,
            refused_examples: vec![],
            roc: vec![],
            auc: 0.0,
            rates: vec![],
            calibration_set: String::new(),
        };
        assert!(pos.iter().all(|x| m.accepts(x)));
        assert!(neg.iter().all(|x| !m.accepts(x)));
    }

    #[test]
    fn roc_area_is_one_when_separated_and_a_half_when_not() {
        assert!((roc(&[3.0, 4.0], &[1.0, 2.0]).1 - 1.0).abs() < 1e-12);
        assert!((roc(&[1.0, 2.0], &[1.0, 2.0]).1 - 0.5).abs() < 1e-12);
        let (points, _) = roc(&[2.0], &[1.0]);
        assert_eq!(points.last().map(|p| (p.fpr, p.tpr)), Some((1.0, 1.0)));
    }
}
