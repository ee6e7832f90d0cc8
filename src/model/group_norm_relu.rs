//! The vision encoder's normalisations on channels-last images (group_norm_relu.cpp): GroupNorm, then an
//! optional residual add and ReLU, as one kernel. `trainable` is an autograd node with a hand-written
//! backward (training); `serving` is the same forward with no autograd record. Both take and give
//! [N, C, H, W] tensors in channels-last memory order, which oneDNN's convolutions compute in without
//! reorders; libtorch's own GroupNorm and ReLU backward are 3x slower on that layout than on NCHW.

use super::tensor_ffi::{opt, ptr, Cv};
use tch::{nn, Tensor};

extern "C" {
    fn pf_group_norm_relu(
        x: *const Cv,
        gamma: *const Cv,
        beta: *const Cv,
        residual: *const Cv,
        groups: i64,
        eps: f64,
        relu: bool,
        trainable: bool,
    ) -> *mut Cv;
}

/// What follows a convolution: its GroupNorm, then `residual` added if given, then ReLU if `relu`.
#[derive(Clone, Copy)]
pub struct Tail<'a> {
    pub norm: &'a nn::GroupNorm,
    pub residual: Option<&'a Tensor>,
    pub relu: bool,
}

impl Tail<'_> {
    /// The affine parameters: the encoder's norms are always affine.
    fn affine(&self) -> (&Tensor, &Tensor) {
        let (Some(gamma), Some(beta)) = (&self.norm.ws, &self.norm.bs) else {
            panic!("group_norm_relu: the vision encoder's GroupNorm must be affine");
        };
        (gamma, beta)
    }

    /// libtorch's operators in any memory format: the reference the kernels are held to.
    pub fn reference(&self, x: &Tensor) -> Tensor {
        let mut h = nn::Module::forward(self.norm, x);
        if let Some(r) = self.residual {
            h += r;
        }
        if self.relu {
            h.relu_()
        } else {
            h
        }
    }

    /// The kernel as an autograd node, differentiable in x, the affine parameters and the residual.
    pub fn trainable(&self, x: &Tensor) -> Tensor {
        self.run(x, true)
    }

    /// The kernel's forward alone, for serving under `no_grad` or inference mode.
    pub fn serving(&self, x: &Tensor) -> Tensor {
        self.run(x, false)
    }

    fn run(&self, x: &Tensor, trainable: bool) -> Tensor {
        let (gamma, beta) = self.affine();
        let (residual, groups) = (opt(self.residual), self.norm.num_groups);
        // SAFETY: the pointers are live tch tensors (or null for no residual) for the duration of the
        // call; the result is a new tensor.
        let result = unsafe { pf_group_norm_relu(ptr(x), ptr(gamma), ptr(beta), residual, groups, eps(), self.relu, trainable) };
        take(result, if trainable { "group_norm_relu (training)" } else { "group_norm_relu" })
    }
}

/// The encoder's norms are built with tch's default configuration, so they share its epsilon.
fn eps() -> f64 {
    nn::GroupNormConfig::default().eps
}

fn take(result: *mut Cv, what: &str) -> Tensor {
    super::tensor_ffi::take(result, what, "group_norm_relu.cpp")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::prepacked_conv2d::channels_last;
    use tch::{Device, Kind};

    fn rel(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        let scale = b.abs().max().double_value(&[]).max(1e-6);
        (a - b).abs().max().double_value(&[]) / scale
    }

    fn leaf(t: Tensor) -> Tensor {
        t.set_requires_grad(true)
    }

    /// The kernel against libtorch's GroupNorm (+ residual) (+ ReLU), values and gradients of x, gamma,
    /// beta and the residual, for one case.
    fn check(n: i64, c: i64, hw: i64, groups: i64, residual: bool, relu: bool) {
        let opts = (Kind::Float, Device::Cpu);
        let vs = nn::VarStore::new(Device::Cpu);
        let mut norm = nn::group_norm(vs.root(), groups, c, Default::default());
        tch::no_grad(|| {
            norm.ws.as_mut().unwrap().copy_(&(Tensor::rand([c], opts) + 0.5));
            norm.bs.as_mut().unwrap().copy_(&(Tensor::randn([c], opts) * 0.3));
        });
        // Means away from zero, as a convolution's outputs have, so the statistics are exercised.
        let x = leaf(channels_last(&(Tensor::randn([n, c, hw, hw], opts) * 2.0 + 0.7)));
        let res = leaf(channels_last(&Tensor::randn([n, c, hw, hw], opts)));
        let gy = Tensor::randn([n, c, hw, hw], opts);
        let leaves = [&x, norm.ws.as_ref().unwrap(), norm.bs.as_ref().unwrap(), &res];
        let mut results = Vec::new();
        for ours in [true, false] {
            for l in leaves {
                let mut g = l.grad();
                if g.defined() {
                    let _ = g.zero_();
                }
            }
            let tail = Tail { norm: &norm, residual: residual.then_some(&res), relu };
            let y = if ours { tail.trainable(&x) } else { tail.reference(&x) };
            (&y * &gy).sum(Kind::Float).backward();
            let grads: Vec<Tensor> = leaves.iter().map(|l| if l.grad().defined() { l.grad().copy() } else { l.zeros_like() }).collect();
            results.push((y.detach(), grads));
        }
        let what = format!("N{n} C{c} {hw}x{hw} G{groups} residual {residual} relu {relu}");
        assert!(rel(&results[0].0, &results[1].0) < 1e-5, "{what}: outputs differ");
        for (name, (a, b)) in ["dx", "dgamma", "dbeta", "dresidual"].iter().zip(results[0].1.iter().zip(&results[1].1)) {
            assert!(rel(a, b) < 1e-4, "{what}: {name} differs by {:.2e}", rel(a, b));
        }
        let served = tch::no_grad(|| Tail { norm: &norm, residual: residual.then_some(&res), relu }.serving(&x));
        assert!(rel(&served, &results[1].0) < 1e-5, "{what}: the serving pass differs");
    }

    #[test]
    fn the_kernel_and_its_gradients_equal_libtorchs() {
        // The encoders' shapes (2 channels a group and 64), a residual or none, ReLU or none, one image
        // or several shared over threads, and a channel count that is not a multiple of the vector width.
        for &(n, c, hw, groups, residual, relu) in &[
            (4, 16, 12, 8, false, true),
            (3, 32, 6, 8, true, true),
            (2, 64, 3, 8, false, false),
            (1, 12, 5, 3, true, false),
            (6, 8, 7, 1, true, true),
        ] {
            check(n, c, hw, groups, residual, relu);
        }
    }

    #[test]
    fn an_nchw_input_gives_the_same_values_channels_last() {
        let vs = nn::VarStore::new(Device::Cpu);
        let norm = nn::group_norm(vs.root(), 4, 16, Default::default());
        let x = Tensor::randn([2, 16, 5, 5], (Kind::Float, Device::Cpu));
        let tail = Tail { norm: &norm, residual: None, relu: true };
        let y = tch::no_grad(|| tail.serving(&x));
        assert_eq!(y.stride()[1], 1, "the output is channels-last");
        assert!(rel(&y, &tch::no_grad(|| tail.reference(&x))) < 1e-5);
    }

    #[test]
    #[should_panic(expected = "16 channels do not split into 3 groups")]
    fn channels_that_do_not_split_into_the_groups_are_refused_with_a_message() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut norm = nn::group_norm(vs.root(), 4, 16, Default::default());
        norm.num_groups = 3;
        let x = Tensor::randn([1, 16, 4, 4], (Kind::Float, Device::Cpu));
        let _ = tch::no_grad(|| Tail { norm: &norm, residual: None, relu: true }.serving(&x));
    }

    #[test]
    #[should_panic(expected = "is not the input's shape")]
    fn a_residual_of_another_shape_is_refused_with_a_message() {
        let vs = nn::VarStore::new(Device::Cpu);
        let norm = nn::group_norm(vs.root(), 4, 16, Default::default());
        let x = Tensor::randn([1, 16, 4, 4], (Kind::Float, Device::Cpu));
        let r = Tensor::randn([1, 16, 2, 2], (Kind::Float, Device::Cpu));
        let _ = tch::no_grad(|| Tail { norm: &norm, residual: Some(&r), relu: true }.serving(&x));
    }
}
