//! Divergence checks: a non-finite loss, or a parameter made non-finite by a
//! step (which is how a non-finite gradient shows), stops the run with the
//! iteration, the phase and the network.

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

use crate::foundation::compute::scalar;
use crate::foundation::error::{Error, Result};

/// The loss itself, or a divergence error.
pub fn loss(value: f64, iteration: usize, phase: &str, name: &str) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::Diverged(format!(
            "iteration {iteration}, {phase}: the loss {name} is {value}; try smaller learning rates"
        )))
    }
}

/// Check every parameter of `module` with one host read (the sum of all sums
/// is finite exactly when every entry is). The sums are taken without
/// autodiff: the checks of the policy and the disturbance run side by side,
/// and autodiff's graph is behind one lock, which the two would contend for
/// (docs/performance.md, "Measurements behind the code's choices").
pub fn parameters<M: Module>(
    module: &M,
    iteration: usize,
    phase: &str,
    network: &str,
) -> Result<()> {
    let mut sums = Sums(Vec::new());
    module.valid().visit(&mut sums);
    let total = scalar(Tensor::cat(sums.0, 0).sum());
    if total.is_finite() {
        Ok(())
    } else {
        Err(Error::Diverged(format!(
            "iteration {iteration}, {phase}: a parameter of the {network} network became {total} (a non-finite gradient); try smaller learning rates"
        )))
    }
}

struct Sums(Vec<Tensor<1>>);

impl ModuleVisitor for Sums {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push(param.val().sum());
    }
}
