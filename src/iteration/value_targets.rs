//! Value targets from the cost paid (docs/design.md, "Value targets from the
//! cost paid"): every `every` iterations the
//! current pair is rolled out from states of the state set and the value
//! check's starts for `horizon` seconds, and
//!
//!     y(x0) = int_0^T l dt + V(x_T)
//!
//! (Monte Carlo policy evaluation, with the value as the tail) is kept as
//! a regression target: the value phase adds `weight * mean|V(x0) - y| / T`
//! beside `mean|H|`. `H` fixes `dV/dx` along the flow but not the level
//! of `V` ("The vehicle's value" in docs/results.md); a long horizon runs
//! the loop to `x_e`, where the prior pins `V = 0`, so `y` is the cost to
//! go itself. With `costate > 0` the same rollouts also give the costate
//! `lambda(x0) = dy/dx0`, differentiated through the closed loop segment by
//! segment, and the value phase adds `costate * mean|dV/dx(x0) - lambda| r
//! / T` (`r` the state set's half-range per state): value-gradient learning
//! (Fairbank and Alonso), the value's slope tied to what the loop pays
//! across paths, not only along each. The targets are part of the
//! checkpoint, so a resumed run repeats the straight one.
//!
//! Like the value check, it needs only the closed loop and the
//! approximators, and sits below `experiment` and the trainer.

use burn::tensor::{Bool, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::approximator::{Approximator, Policy, Value, ValueFunction};
use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::validate::{Check, invalid, positive};
use crate::iteration::closed_loop::{
    Disturbance, Horizon, Integrator, Law, step, zero_disturbance,
};
use crate::iteration::state_set::StateSpace;
use crate::problem::plant::Plant;

/// Steps differentiated in one graph: the costate goes back segment by
/// segment, each replayed from its start, so memory holds one segment.
const SEGMENT: usize = 50;

/// `[value_targets]`: how often and how the targets are made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetsConfig {
    /// Iterations between refreshes (the first at iteration 1).
    pub every: usize,
    /// States of the state set rolled out (the first agents), beside the
    /// value check's starts.
    pub starts: usize,
    /// Seconds rolled out.
    pub horizon: f64,
    /// The level term's weight beside `mean|H|`; 0 leaves it out.
    pub weight: f64,
    /// The costate term's weight beside `mean|H|`; 0 leaves it out (and
    /// the rollouts undifferentiated).
    pub costate: f64,
    /// The rollouts' Euler step (s); default the state set's. A stiff
    /// greedy law pays a different cost at the training's step than the
    /// continuous loop does, though the blended value's study found no
    /// gain from a finer one (docs/results.md, "The blended value").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
}

impl Default for TargetsConfig {
    fn default() -> Self {
        Self {
            every: 250,
            starts: 64,
            horizon: 10.0,
            weight: 1.0,
            costate: 0.0,
            dt: None,
        }
    }
}

impl TargetsConfig {
    /// Check the settings against the state set's `agents`.
    pub fn validate(&self, agents: usize) -> Check {
        if self.every == 0 {
            return invalid("value_targets.every", "expected at least 1 iteration");
        }
        if self.starts > agents {
            return invalid(
                "value_targets.starts",
                format!(
                    "expected at most the state set's {agents} agents, got {}",
                    self.starts
                ),
            );
        }
        positive("value_targets.horizon", self.horizon)?;
        if let Some(dt) = self.dt {
            positive("value_targets.dt", dt)?;
        }
        for (field, weight) in [
            ("value_targets.weight", self.weight),
            ("value_targets.costate", self.costate),
        ] {
            if !(weight.is_finite() && weight >= 0.0) {
                return invalid(
                    field,
                    format!("expected a weight of 0 (off) or more, got {weight}"),
                );
            }
        }
        if self.weight == 0.0 && self.costate == 0.0 {
            return invalid(
                "value_targets",
                "`weight` and `costate` are both 0: nothing to learn from the targets (leave the section out)",
            );
        }
        Ok(())
    }
}

/// The targets of the last refresh: the starts, `y` and (with a costate
/// weight) `lambda`, as tensors.
#[derive(Debug, Clone)]
pub struct Targets {
    config: TargetsConfig,
    starts: Option<Tensor<2>>,
    values: Option<Tensor<2>>,
    costates: Option<Costates>,
    /// The state set's half-range per state `[1, n]`, the costate term's
    /// scale.
    ranges: Tensor<2>,
}

/// The value phase's terms from the targets.
pub struct TargetLoss {
    /// `weight * mean|V(x0) - y| / T + costate * mean|dV/dx(x0) - lambda| r / T`.
    pub loss: Tensor<1>,
    /// `mean|V(x0) - y|`, with a level weight.
    pub level: Option<Tensor<1>>,
    /// `mean|dV/dx(x0) - lambda| r` over the finite costates, with a
    /// costate weight.
    pub slope: Option<Tensor<1>>,
}

/// `lambda` per start and whether it is finite (a path whose step
/// overflowed has none), as 0/1 `[S, 1]`.
#[derive(Debug, Clone)]
struct Costates {
    lambda: Tensor<2>,
    finite: Tensor<2>,
}

/// The targets on the host, for a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetsSnapshot {
    /// The starts, row-major `[S, n]`.
    pub starts: Vec<f64>,
    /// `y` per start.
    pub values: Vec<f64>,
    /// `lambda` per start, row-major `[S, n]`, `None` on a row without a
    /// finite one; empty without a costate weight.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub costates: Vec<Option<f64>>,
}

impl Targets {
    /// None made yet, for the state set `space`.
    pub fn new(config: TargetsConfig, space: &StateSpace, compute: &Compute) -> Self {
        let ranges: Vec<f64> = space
            .lower()
            .iter()
            .zip(space.upper())
            .map(|(l, u)| (u - l) / 2.0)
            .collect();
        let n = ranges.len();
        Self {
            config,
            starts: None,
            values: None,
            costates: None,
            ranges: compute.tensor(ranges, 1, n),
        }
    }

    /// Forget the targets (a restore without any).
    pub fn clear(&mut self) {
        (self.starts, self.values, self.costates) = (None, None, None);
    }

    /// The settings.
    pub fn config(&self) -> TargetsConfig {
        self.config
    }

    /// Whether iteration `k` (1-based) refreshes the targets.
    pub fn due(&self, k: usize) -> bool {
        (k - 1).is_multiple_of(self.config.every)
    }

    /// Make the targets anew: `pair` rolled out from the first agents of
    /// `agents` and from `check_starts`. A path that leaves the state set
    /// (where the agents would be reset and the plant's formulas may
    /// overflow) stops there: `y = int_0^tau l dt + V(x_tau)` at its exit
    /// time `tau`, the same identity.
    pub fn refresh(
        &mut self,
        pair: &TargetPair,
        agents: &Tensor<2>,
        check_starts: &Tensor<2>,
        compute: &Compute,
    ) {
        let TargetPair {
            plant,
            value,
            law,
            disturbance,
            space,
            dt,
        } = *pair;
        let x0 = Tensor::cat(
            vec![
                agents.clone().narrow(0, 0, self.config.starts),
                check_starts.clone(),
            ],
            0,
        );
        let [rows, n] = x0.dims();
        let horizon = Horizon {
            dt,
            steps: (self.config.horizon / dt).round().max(1.0) as usize,
            integrator: Integrator::Euler,
        };
        let w = match disturbance {
            Some(d) => Disturbance::Feedback(d),
            None => Disturbance::Zero,
        };
        let zero = zero_disturbance(plant, &x0);
        let differentiate = self.config.costate > 0.0;
        let mut x = x0.clone();
        let mut here = to_vec(x0.clone());
        let mut cost = vec![0.0; rows];
        // The step at which each path stops (the horizon's count if never).
        let mut stop = vec![horizon.steps; rows];
        // Each segment's first step and its start, for the costate's replay.
        let mut segments = Vec::new();
        let mut ran = 0;
        for k in 0..horizon.steps {
            if differentiate && k % SEGMENT == 0 {
                segments.push((k, here.clone()));
            }
            let (next, dj) = step(plant, law, x, &w, k, horizon, &zero);
            let (mut next_host, dj) = (to_vec(next), to_vec(dj));
            for r in 0..rows {
                let row = &mut next_host[r * n..(r + 1) * n];
                if stop[r] > k && dj[r].is_finite() && space.contains(row) {
                    cost[r] += dj[r];
                } else {
                    // Stopped: held where it left, outside the sum.
                    stop[r] = stop[r].min(k);
                    row.copy_from_slice(&here[r * n..(r + 1) * n]);
                }
            }
            here = next_host;
            x = compute.tensor(here.clone(), rows, n);
            ran = k + 1;
            if stop.iter().all(|&s| s <= k) {
                break;
            }
        }
        let y = compute.tensor(cost, rows, 1) + value.forward(x);
        self.costates = differentiate.then(|| {
            let rollout = Replay {
                plant,
                value,
                law,
                w: &w,
                zero: &zero,
                horizon,
                stop: &stop,
                compute,
            };
            rollout.costates(&segments, ran)
        });
        self.starts = Some(x0);
        self.values = Some(y.detach());
    }

    /// The targets' terms with omega's graph, once targets exist.
    pub fn loss(&self, value: &Value) -> Option<TargetLoss> {
        let (x0, y) = (self.starts.as_ref()?, self.values.as_ref()?);
        let (weight, costate, horizon) =
            (self.config.weight, self.config.costate, self.config.horizon);
        let level = (weight > 0.0).then(|| (value.forward(x0.clone()) - y.clone()).abs().mean());
        let slope = self.costates.as_ref().map(|Costates { lambda, finite }| {
            ((value.input_gradient(x0.clone()) - lambda.clone()).abs()
                * self.ranges.clone()
                * finite.clone())
            .mean()
        });
        let loss = [(&level, weight), (&slope, costate)]
            .into_iter()
            .filter_map(|(term, w)| term.clone().map(|t| t * (w / horizon)))
            .reduce(|a, b| a + b)?;
        Some(TargetLoss { loss, level, slope })
    }

    /// The targets on the host.
    pub fn snapshot(&self) -> Option<TargetsSnapshot> {
        Some(TargetsSnapshot {
            starts: to_vec(self.starts.clone()?),
            values: to_vec(self.values.clone()?),
            costates: self.costates().unwrap_or_default(),
        })
    }

    /// The costates of the last refresh `[S, n]` row-major, `None` on a
    /// row without a finite one; `None` without a costate weight.
    pub fn costates(&self) -> Option<Vec<Option<f64>>> {
        let Costates { lambda, finite } = self.costates.as_ref()?;
        let (finite, n) = (to_vec(finite.clone()), self.ranges.dims()[1]);
        Some(
            to_vec(lambda.clone())
                .into_iter()
                .enumerate()
                .map(|(i, l)| (finite[i / n] > 0.0).then_some(l))
                .collect(),
        )
    }

    /// Take the targets of a checkpoint.
    pub fn restore(&mut self, snapshot: &TargetsSnapshot, compute: &Compute) {
        let (rows, n) = (snapshot.values.len(), self.ranges.dims()[1]);
        self.starts = Some(compute.tensor(snapshot.starts.clone(), rows, n));
        self.values = Some(compute.tensor(snapshot.values.clone(), rows, 1));
        self.costates = (!snapshot.costates.is_empty()).then(|| {
            let lambda = snapshot.costates.iter().map(|l| l.unwrap_or(f64::NAN));
            Costates::from_host(lambda.collect(), rows, n, compute)
        });
    }
}

impl Costates {
    /// From row-major `[rows, n]` values, a row with a non-finite entry
    /// marked as having none.
    fn from_host(mut lambda: Vec<f64>, rows: usize, n: usize, compute: &Compute) -> Self {
        let finite: Vec<f64> = lambda
            .chunks(n)
            .map(|row| f64::from(u8::from(row.iter().all(|v| v.is_finite()))))
            .collect();
        for v in &mut lambda {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        Self {
            lambda: compute.tensor(lambda, rows, n),
            finite: compute.tensor(finite, rows, 1),
        }
    }
}

/// What a refresh rolls out: `law` and `disturbance` (inner-backend
/// modules; `None`: `w = 0`) by Euler steps of `dt` inside `space`, `V` of
/// `value` as the tail.
#[derive(Clone, Copy)]
pub struct TargetPair<'a> {
    /// The plant.
    pub plant: &'a dyn Plant,
    /// The value whose tail ends each path.
    pub value: &'a Value,
    /// The control law.
    pub law: &'a Law,
    /// The disturbance policy, if any.
    pub disturbance: Option<&'a Policy>,
    /// The state set a path stops at.
    pub space: &'a StateSpace,
    /// The Euler step (s).
    pub dt: f64,
}

/// The refresh's rollout replayed with a graph, for `dy/dx0`.
struct Replay<'a> {
    plant: &'a dyn Plant,
    value: &'a Value,
    law: &'a Law,
    w: &'a Disturbance<'a>,
    zero: &'a Tensor<2>,
    horizon: Horizon,
    stop: &'a [usize],
    compute: &'a Compute,
}

impl Replay<'_> {
    /// `lambda = dy/dx0` by the adjoint through `segments` (each one's
    /// first step and start, row-major) of a rollout of `ran` steps: from
    /// the last segment back, each is replayed from its start with a graph
    /// and its backward seeded with the costate at its end (`dV/dx` of the
    /// tail at the last). The paths stop where the forward pass stopped
    /// them, so the replay is the same function; the exit time is held
    /// fixed (its own dependence on `x0` is left out).
    fn costates(&self, segments: &[(usize, Vec<f64>)], ran: usize) -> Costates {
        let rows = self.stop.len();
        let n = segments[0].1.len() / rows;
        let device = self.compute.autodiff_device();
        let mut costate: Option<Tensor<2>> = None;
        for (i, (first, start)) in segments.iter().enumerate().rev() {
            let end = segments.get(i + 1).map_or(ran, |(next, _)| *next);
            let start = self
                .compute
                .tensor_on(start.clone(), rows, n, &device)
                .require_grad();
            let mut x = start.clone();
            let mut j = Tensor::zeros([rows, 1], (&device, self.compute.dtype()));
            for k in *first..end {
                let (next, dj) = step(
                    self.plant,
                    self.law,
                    x.clone(),
                    self.w,
                    k,
                    self.horizon,
                    self.zero,
                );
                let stopped: Vec<bool> = self.stop.iter().map(|&s| s <= k).collect();
                if !stopped.contains(&true) {
                    (j, x) = (j + dj, next);
                    continue;
                }
                let held = |cols: usize| {
                    let flags: Vec<bool> = stopped
                        .iter()
                        .flat_map(|&s| std::iter::repeat_n(s, cols))
                        .collect();
                    Tensor::<2, Bool>::from_data(TensorData::new(flags, [rows, cols]), &device)
                };
                j = j + dj.mask_fill(held(1), 0.0);
                x = next.mask_where(held(n), x);
            }
            let tail = match costate.take() {
                Some(lambda) => (x * lambda).sum(),
                None => self.value.forward(x).sum(),
            };
            let grads = (j.sum() + tail).backward();
            costate = Some(
                start
                    .grad(&grads)
                    .unwrap_or_else(|| self.compute.zeros(rows, n)),
            );
        }
        let lambda = to_vec(costate.expect("a rollout has a step"));
        Costates::from_host(lambda, rows, n, self.compute)
    }
}
