//! Iterate averaging (docs/design.md, "Iterate averaging"): an averaged copy of every
//! network, updated after each iteration from the trained one and never fed
//! back into training, so the trained iterates stay what they were.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;

use crate::approximator::{Networks, Policy, Value};
use crate::foundation::error::Result;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File-name suffix of the averaged networks' records.
pub const AVERAGE_SUFFIX: &str = ".average";

/// Iterate averaging (docs/design.md, "Iterate averaging"): with constant rates the
/// iterate jitters around the answer; the mean of the last iterates sits
/// closer to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Average {
    /// The mean of the iterates of the last `last` iterations (from
    /// iteration `iterations - last + 1` on, or all of them).
    Tail {
        /// Iterations averaged, at least 1.
        last: usize,
    },
    /// The exponential moving average with weight `decay` on the past,
    /// bias-corrected so that it is a weighted mean of the iterates.
    Ema {
        /// Weight of the past per iteration, in (0, 1).
        decay: f64,
    },
}

impl Average {
    /// The kind's name in experiment files.
    pub fn name(&self) -> &'static str {
        match self {
            Average::Tail { .. } => "tail",
            Average::Ema { .. } => "ema",
        }
    }

    /// First (1-based) iteration whose iterate enters the average, of a run
    /// of `iterations`.
    pub fn first(&self, iterations: usize) -> usize {
        match self {
            Average::Tail { last } => iterations.saturating_sub(*last) + 1,
            Average::Ema { .. } => 1,
        }
    }

    /// Weight of the `count`-th iterate (1-based) entering the average:
    /// `average += weight * (iterate - average)`.
    pub fn weight(&self, count: u64) -> f64 {
        match self {
            Average::Tail { .. } => 1.0 / count as f64,
            Average::Ema { decay } => (1.0 - decay) / (1.0 - decay.powf(count as f64)),
        }
    }
}

/// The averaged networks and how many iterates they hold.
pub struct Averages {
    /// What kind of average.
    pub kind: Average,
    /// The averaged networks.
    pub networks: Networks,
    /// Iterates averaged so far.
    pub count: u64,
    /// First iteration averaged (`None` before the window opens).
    pub first: Option<usize>,
}

/// How far an iterate average has got (a checkpoint's `average`; its
/// networks are `*.average.bpk`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct AverageState {
    /// Iterates averaged.
    pub count: u64,
    /// First iteration averaged, once the window has opened.
    pub first: Option<usize>,
}

impl Averages {
    /// The counts, for a checkpoint's state.
    pub fn state(&self) -> AverageState {
        AverageState {
            count: self.count,
            first: self.first,
        }
    }

    /// Write the averaged networks into a checkpoint folder.
    pub fn save(&self, folder: &Path) -> Result<()> {
        self.networks.save(folder, AVERAGE_SUFFIX)
    }

    /// Take back the average a checkpoint folder holds.
    pub fn restore(&mut self, folder: &Path, state: AverageState) -> Result<()> {
        self.networks = self.networks.clone().load(folder, AVERAGE_SUFFIX)?;
        (self.count, self.first) = (state.count, state.first);
        Ok(())
    }

    /// Averages of nothing yet: copies of the networks, to be overwritten by
    /// the first iterate that enters.
    pub fn new(kind: Average, networks: Networks) -> Self {
        Self {
            kind,
            networks,
            count: 0,
            first: None,
        }
    }

    /// Take in the iterate of (1-based) iteration `k` of a run of
    /// `iterations`, if it lies in the window.
    pub fn update(
        &mut self,
        k: usize,
        iterations: usize,
        value: &Value,
        policy: Option<&Policy>,
        disturbance: Option<&Policy>,
    ) {
        if k < self.kind.first(iterations) {
            return;
        }
        self.count += 1;
        self.first.get_or_insert(k);
        let weight = self.kind.weight(self.count);
        let a = &mut self.networks;
        a.value = blend(a.value.clone(), value, weight);
        if let (Some(average), Some(current)) = (a.policy.take(), policy) {
            a.policy = Some(blend(average, current, weight));
        }
        if let (Some(average), Some(current)) = (a.disturbance.take(), disturbance) {
            a.disturbance = Some(blend(average, current, weight));
        }
    }
}

/// `average + weight (current - average)` for every parameter, off the
/// autodiff graph; `current` itself where `weight` is 1. The two modules are
/// copies of one another, so their parameters share ids.
fn blend<M: Module>(average: M, current: &M, weight: f64) -> M {
    let mut collect = Collect(HashMap::new());
    current.visit(&mut collect);
    average.map(&mut Blend {
        current: collect.0,
        weight,
    })
}

/// The parameters of a module, flattened, by id.
struct Collect(HashMap<ParamId, Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().detach();
        let numel = value.shape().num_elements();
        self.0.insert(param.id, value.reshape([numel]));
    }
}

/// Moves each parameter of the average towards its current value.
struct Blend {
    current: HashMap<ParamId, Tensor<1>>,
    weight: f64,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let current = self
            .current
            .remove(&param.id)
            .expect("the average is a copy of the network");
        let weight = self.weight;
        param.map(|average| {
            let current = current.reshape(average.shape());
            if weight == 1.0 {
                current
            } else {
                let average = average.detach();
                average.clone() + (current - average) * weight
            }
        })
    }
}
