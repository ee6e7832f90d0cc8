//! Visual features of the frames the last plans saw, so that serving encodes each camera frame once.
//!
//! The condition g holds phi_v of T_o frames (paper section 3.1). A plan made on every new frame shares
//! T_o - 1 of them with the plan before, and at 96x96 with a ResNet-18 the encoder is about half of a
//! chunk's time. Frames are recognised by content (a 64-bit hash of the pixels), not by stamp, so the
//! cache cannot hand out the features of another image; the encoder's weights are part of the key
//! (their version counters move with every in-place update), so a changed encoder never reuses them.

use std::collections::VecDeque;
use tch::Tensor;

pub struct FrameCache {
    capacity: usize,
    entries: VecDeque<(u64, Tensor)>,
    weights: i64,
    buffer: Vec<f32>,
    pub hits: u64,
    pub misses: u64,
}

impl FrameCache {
    /// Keeps the features of the last `capacity` distinct frames.
    pub fn new(capacity: usize) -> Self {
        Self { capacity: capacity.max(1), entries: VecDeque::new(), weights: i64::MIN, buffer: Vec::new(), hits: 0, misses: 0 }
    }

    /// Features [N, F] of `images` [N, 3, H, W]; `encode` runs once, on the frames not cached.
    /// `weights` identifies the encoder's current weights (any change empties the cache).
    pub fn features(&mut self, images: &Tensor, weights: i64, encode: impl FnOnce(&Tensor) -> Tensor) -> Tensor {
        if weights != self.weights {
            self.entries.clear();
            self.weights = weights;
        }
        let n = images.size()[0];
        let keys: Vec<u64> = (0..n).map(|i| self.key(&images.get(i))).collect();
        let known: Vec<Option<Tensor>> =
            keys.iter().map(|k| self.entries.iter().find(|(e, _)| e == k).map(|(_, f)| f.shallow_clone())).collect();
        let missing: Vec<i64> = (0..n).filter(|&i| known[i as usize].is_none()).collect();
        self.hits += (n as usize - missing.len()) as u64;
        self.misses += missing.len() as u64;
        let mut fresh = if missing.is_empty() {
            Vec::new()
        } else {
            let picked = images.index_select(0, &Tensor::from_slice(&missing).to_device(images.device()));
            let out = encode(&picked);
            (0..missing.len() as i64).map(|j| out.get(j)).collect()
        }
        .into_iter();
        let rows: Vec<Tensor> = keys
            .iter()
            .zip(known)
            .map(|(&k, cached)| {
                cached.unwrap_or_else(|| {
                    let f = fresh.next().expect("one encoding per missing frame");
                    self.insert(k, f.shallow_clone());
                    f
                })
            })
            .collect();
        Tensor::stack(&rows, 0)
    }

    fn insert(&mut self, key: u64, features: Tensor) {
        if self.entries.iter().any(|(e, _)| *e == key) {
            return;
        }
        self.entries.push_back((key, features));
        while self.entries.len() > self.capacity {
            self.entries.pop_front();
        }
    }

    /// FNV-1a-style hash of the frame's float bits, with its shape.
    fn key(&mut self, image: &Tensor) -> u64 {
        let image = image.contiguous();
        let numel = image.numel();
        self.buffer.resize(numel, 0.0);
        image.copy_data(&mut self.buffer, numel);
        let mut h = 0xcbf2_9ce4_8422_2325u64 ^ numel as u64;
        for x in &self.buffer {
            h = (h ^ x.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn a_frame_is_encoded_once_and_a_new_frame_or_new_weights_again() {
        let mut cache = FrameCache::new(4);
        let encode = |x: &Tensor| x.sum_dim_intlist([1, 2, 3].as_slice(), false, Kind::Float).unsqueeze(1);
        let a = Tensor::rand([1, 3, 8, 8], (Kind::Float, Device::Cpu));
        let b = Tensor::rand([1, 3, 8, 8], (Kind::Float, Device::Cpu));
        let first = cache.features(&Tensor::cat(&[&a, &b], 0), 1, encode);
        assert_eq!((cache.hits, cache.misses), (0, 2));
        let c = Tensor::rand([1, 3, 8, 8], (Kind::Float, Device::Cpu));
        let second = cache.features(&Tensor::cat(&[&b, &c], 0), 1, encode);
        assert_eq!((cache.hits, cache.misses), (1, 3), "b comes from the cache, c is encoded");
        assert!(second.get(0).equal(&first.get(1)));
        assert!((second.get(1) - encode(&c).get(0)).abs().max().double_value(&[]) < 1e-5);
        let _ = cache.features(&Tensor::cat(&[&b, &c], 0), 2, encode);
        assert_eq!((cache.hits, cache.misses), (1, 5), "new weights: nothing reused");
    }
}
