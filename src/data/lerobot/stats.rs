//! `meta/stats.json` statistics as LeRobot defines them: per feature `min`, `max`, `mean`, `std`
//! (population), `count` and the quantiles `q01`, `q10`, `q50`, `q90`, `q99`; vectors per entry, camera
//! features per channel on pixels scaled to [0, 1] and shaped [3, 1, 1]. Quantiles here are exact
//! (linear interpolation between order statistics, numpy's default); LeRobot's own are estimated from
//! 5000-bin histograms, so the two agree to within a bin.

use serde_json::{json, Value};

pub const QUANTILES: [(&str, f64); 5] = [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)];

/// Statistics of a vector feature from its rows.
pub fn vector_stats(rows: &[Vec<f64>]) -> Value {
    let dim = rows.first().map_or(0, Vec::len);
    let mut per_dim: Vec<Vec<f64>> = (0..dim).map(|d| rows.iter().map(|r| r[d]).collect()).collect();
    let mut out = serde_json::Map::new();
    let stat =
        |f: &dyn Fn(&mut Vec<f64>) -> f64, per_dim: &mut Vec<Vec<f64>>| -> Value { json!(per_dim.iter_mut().map(f).collect::<Vec<_>>()) };
    out.insert("min".into(), stat(&|v| v.iter().copied().fold(f64::INFINITY, f64::min), &mut per_dim));
    out.insert("max".into(), stat(&|v| v.iter().copied().fold(f64::NEG_INFINITY, f64::max), &mut per_dim));
    out.insert("mean".into(), stat(&|v| mean(v), &mut per_dim));
    out.insert("std".into(), stat(&|v| std(v), &mut per_dim));
    out.insert("count".into(), json!([rows.len()]));
    for v in per_dim.iter_mut() {
        v.sort_by(f64::total_cmp);
    }
    for (key, q) in QUANTILES {
        out.insert(key.into(), stat(&|v| quantile_sorted(v, q), &mut per_dim));
    }
    Value::Object(out)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn std(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let pos = q * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    if i + 1 < v.len() {
        v[i] + frac * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

/// Per-channel pixel histograms of a camera, filled frame by frame (RGB bytes).
pub struct ImageStats {
    hist: [[u64; 256]; 3],
    frames: usize,
}

impl Default for ImageStats {
    fn default() -> Self {
        Self { hist: [[0; 256]; 3], frames: 0 }
    }
}

impl ImageStats {
    pub fn add(&mut self, rgb: &[u8]) {
        for px in rgb.chunks_exact(3) {
            for (hist, &v) in self.hist.iter_mut().zip(px) {
                hist[v as usize] += 1;
            }
        }
        self.frames += 1;
    }

    fn channel(&self, c: usize, f: impl Fn(&[u64; 256], u64) -> f64) -> Value {
        let n: u64 = self.hist[c].iter().sum();
        json!([[f(&self.hist[c], n.max(1))]])
    }

    pub fn to_json(&self) -> Value {
        let per = |f: &dyn Fn(&[u64; 256], u64) -> f64| json!((0..3).map(|c| self.channel(c, f)).collect::<Vec<_>>());
        let first = |h: &[u64; 256]| h.iter().position(|&x| x > 0).unwrap_or(0) as f64 / 255.0;
        let last = |h: &[u64; 256]| h.iter().rposition(|&x| x > 0).unwrap_or(0) as f64 / 255.0;
        let mean = |h: &[u64; 256], n: u64| h.iter().enumerate().map(|(v, &k)| v as f64 * k as f64).sum::<f64>() / n as f64 / 255.0;
        let var = |h: &[u64; 256], n: u64| {
            let m = mean(h, n);
            h.iter().enumerate().map(|(v, &k)| (v as f64 / 255.0 - m).powi(2) * k as f64).sum::<f64>() / n as f64
        };
        let mut out = serde_json::Map::new();
        out.insert("min".into(), per(&|h, _| first(h)));
        out.insert("max".into(), per(&|h, _| last(h)));
        out.insert("mean".into(), per(&|h, n| mean(h, n)));
        out.insert("std".into(), per(&|h, n| var(h, n).sqrt()));
        out.insert("count".into(), json!([self.frames]));
        for (key, q) in QUANTILES {
            out.insert(key.into(), per(&|h, n| hist_quantile(h, n, q)));
        }
        Value::Object(out)
    }
}

/// The q-quantile of the values a histogram of 0..=255 counts, scaled to [0, 1], interpolated as
/// numpy's default does between the order statistics around position q (n - 1).
fn hist_quantile(h: &[u64; 256], n: u64, q: f64) -> f64 {
    let pos = q * (n - 1) as f64;
    let value_at = |rank: u64| -> f64 {
        let mut seen = 0;
        for (v, &k) in h.iter().enumerate() {
            seen += k;
            if seen > rank {
                return v as f64;
            }
        }
        255.0
    };
    let (lo, hi) = (value_at(pos.floor() as u64), value_at((pos.ceil() as u64).min(n - 1)));
    (lo + (pos - pos.floor()) * (hi - lo)) / 255.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_stats_match_numpy() {
        // numpy: np.quantile([1, 2, 3, 4, 10], [0.01, 0.1, 0.5, 0.9, 0.99]) = [1.04, 1.4, 3.0, 7.6, 9.76]
        let rows: Vec<Vec<f64>> = [1.0, 2.0, 3.0, 4.0, 10.0].iter().map(|&x| vec![x]).collect();
        let s = vector_stats(&rows);
        let close = |k: &str, want: f64| assert!((s[k][0].as_f64().unwrap() - want).abs() < 1e-9, "{k}: {}", s[k]);
        close("mean", 4.0);
        close("std", 10.0f64.sqrt()); // deviations 3, 2, 1, 0, 6
        close("q01", 1.04);
        close("q10", 1.4);
        close("q50", 3.0);
        close("q90", 7.6);
        close("q99", 9.76);
        assert_eq!(s["count"], json!([5]));
    }

    #[test]
    fn image_stats_are_per_channel_in_unit_range() {
        let mut s = ImageStats::default();
        s.add(&[0, 255, 51, 255, 255, 51]);
        let j = s.to_json();
        assert_eq!(j["min"], json!([[[0.0]], [[1.0]], [[0.2]]]));
        assert_eq!(j["mean"][0], json!([[0.5]]));
        assert_eq!(j["std"][1], json!([[0.0]]));
        assert_eq!(j["q50"][0], json!([[0.5]]));
        assert_eq!(j["count"], json!([1]));
    }
}
