//! The TPI loop (paper Algorithm 1, docs/design.md section 1). One iteration:
//!
//! 0. the agents' step (`agents_step`): every agent of the state set moves
//!    with the current `u`, `w`;
//! 1. the value phase (`value_phase`): descend `mean|H|` in omega, theta
//!    and eta fixed;
//! 2. the policy phase (`policy_phase`): with the updated value, one
//!    backward of `mean(H)`: theta descends and
//!    eta ascends (through a gradient reversal on `w`). With networks, that
//!    backward stops at `u` and `w`, and each network's own backward and Adam
//!    step run on a core each (the same gradients, see
//!    [`Players`]).
//!
//! `u(x)` and `w(x)` on the new state set are computed once and shared: the
//! value phase uses them detached, the policy phase with their graph. DGPI,
//! the paper's baseline, is the same loop with no disturbance network (`w = 0`).
//! The value prior and the mirror are parts of the approximators, built from
//! the experiment (`structure.rs`); the phases do not see them.

pub mod checkpoint;
pub mod integral;
pub mod memory;
pub mod networks;
pub mod rollback;
mod runner;
mod structure;
pub mod targets;
pub mod value_check;

pub use integral::IntegralConfig;
pub use rollback::{RollbackConfig, RollbackState};
pub use runner::{Checkpoints, Observer, Outcome};
pub use structure::{Structure, calibrate, resolve as resolve_structure};
pub use targets::TargetsConfig;
pub use value_check::{ValueCheck, ValueCheckConfig};

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Gradients, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::approximator::{Approximator, Greedy, Networks, Policy, PolicyConfig, Value};
use crate::closed_loop::{GreedyLaw, Law, LinearFeedback};
use crate::compute::{Compute, scalar};
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::hamiltonian::{self, PlayerGradients, Players};
use crate::optimizer::{Averages, Network, NetworkOptimizer, finite, lr_factor};
use crate::parallel::{self, in_pool};
use crate::plant::{self, Plant};
use crate::state_set::{Resets, StateSet};
use checkpoint::{AverageState, BestState, CheckpointState};

/// What one iteration measured.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationReport {
    /// 1-based iteration number.
    pub iteration: usize,
    /// Value loss `mean|H|` on the state set, before the value step.
    pub mean_abs_h: f64,
    /// Policy loss `mean(H)`, after the value step, before the policy steps.
    pub mean_h: f64,
    /// Agents re-sampled in this iteration's step.
    pub resets: usize,
    /// Why they were, and how `H` and the value's level stand
    /// (docs/design.md section 16).
    pub diagnostics: Diagnostics,
    /// The value check, on the iterations it runs.
    pub value_check: Option<ValueCheck>,
    /// Rollbacks so far (docs/design.md section 18).
    pub rollbacks: usize,
    /// The scale of the policy and disturbance rates after the rollbacks.
    pub rate_scale: f64,
    /// Wall time of the iteration in milliseconds (with the value check,
    /// where it runs).
    pub milliseconds: f64,
    /// Of which: the agents' step, the value phase (with the shared `u(x)`,
    /// `w(x)` forward, and the policy phase's `F` and `l`, computed during
    /// the value's step), the policy phase; milliseconds.
    pub phase_milliseconds: [f64; 3],
}

/// What an iteration shows beside its losses (docs/design.md section 16).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Diagnostics {
    /// The share of agents with `H > 0` in the value phase.
    pub positive_share: f64,
    /// Mean utility `l` over the agents.
    pub mean_utility: f64,
    /// Mean of the value network's own output `s` (a prior's network).
    pub network_level: Option<f64>,
    /// `sum c q / sum V`: the prior's scaled quadratic's share of `V`.
    pub prior_share: Option<f64>,
    /// `mean|R| / (T dt)`, the integral Bellman residual (where the value
    /// has one and its window is full).
    pub integral_residual: Option<f64>,
    /// `mean|V(x0) - y|` over the value targets (where the run keeps them,
    /// docs/design.md section 20).
    pub target_residual: Option<f64>,
    /// The agents reset, and why.
    pub resets: Resets,
}

/// The disturbance player of TPI: its network and optimiser.
struct Disturbance {
    network: Policy,
    optimizer: NetworkOptimizer,
}

/// The control player: a network (or linear policy) and its optimiser, or
/// the greedy law of the value, which has neither (docs/design.md section
/// 20): its policy phase is the law's evaluation against the new value.
/// One per trainer, never moved in the loop: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
enum Control {
    /// A trained approximator.
    Network {
        network: Policy,
        optimizer: NetworkOptimizer,
    },
    /// `u = sat(u_e - R^-1 B(x)' dV/dx / 2)`.
    Greedy(Greedy),
}

/// Everything a run holds: plant, approximators and their optimisers, the
/// state set and the random generator.
pub struct Trainer {
    experiment: Experiment,
    compute: Compute,
    plant: Arc<dyn Plant>,
    value: Value,
    control: Control,
    value_optimizer: NetworkOptimizer,
    /// `None` for DGPI.
    disturbance: Option<Disturbance>,
    /// `w = 0` `[N, q]`, DGPI's disturbance (made once).
    no_disturbance: Tensor<2>,
    state_set: StateSet,
    rng: ChaCha8Rng,
    iteration: usize,
    /// The averaged networks, if the experiment asks for them.
    average: Option<Averages>,
    /// The value check's starts `[B, n]`.
    check_starts: Tensor<2>,
    /// The linearisation's worst disturbance, for the check's worst-case estimate.
    check_worst: Option<LinearFeedback>,
    /// The value check of the fresh networks, where checks run: what the
    /// run must beat.
    start_check: Option<ValueCheck>,
    /// The integral residual's window, where the value has one.
    integral: Option<integral::Window>,
    /// The value targets from the cost paid, where the run keeps them.
    targets: Option<targets::Targets>,
    /// The greedy law at the state set's states under the current value,
    /// made by the policy phase from the gradient it computes anyway: the
    /// next agents' step's control (none after a restore: made afresh, the
    /// same bits).
    next_control: Option<Tensor<2>>,
    /// The best iterate by the value check so far.
    best: Option<(Networks, BestState)>,
    /// The blow-up detector and the rollbacks so far.
    rollback: RollbackState,
}

fn save_optimizer(optimizer: &NetworkOptimizer, folder: &Path, name: &str) -> Result<()> {
    let path = folder.join(format!("{name}.optim.bpk"));
    optimizer.save(&path).map_err(|e| Error::io(&path, e))
}

fn load_optimizer(optimizer: &mut NetworkOptimizer, folder: &Path, name: &str) -> Result<()> {
    let path = folder.join(format!("{name}.optim.bpk"));
    if !path.is_file() {
        return Err(Error::input(format!(
            "{}: missing from the checkpoint",
            path.display()
        )));
    }
    optimizer
        .load(&path)
        .map_err(|e| Error::input(format!("{}: corrupt optimiser state: {e}", path.display())))
}

/// `(a(), b())`, side by side on rayon's threads when `side_by_side`.
fn both<A: Send, B: Send>(
    side_by_side: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if side_by_side {
        parallel::join(a, b)
    } else {
        (a(), b())
    }
}

/// One step of `network` from its gradients in `grads` (taken out of them);
/// the divergence check names it `which`.
fn step_network(
    optimizer: &mut NetworkOptimizer,
    network: &mut Policy,
    factor: f64,
    grads: &mut Gradients,
    which: Network,
    k: usize,
) -> Result<()> {
    let params = GradientsParams::from_module(grads, &*network);
    *network = optimizer.checked_step(factor, network.clone(), params, which, k)?;
    Ok(())
}

/// Random streams: one for the state set, one per network's initial weights,
/// so adding a network never changes the agents' draws.
const STATE_STREAM: u64 = 0;
const VALUE_STREAM: u64 = 1;
const POLICY_STREAM: u64 = 2;
const DISTURBANCE_STREAM: u64 = 3;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl Trainer {
    /// A fresh run of a validated experiment: zero-initialised approximators,
    /// agents drawn from the initial distribution with the experiment's seed.
    /// An error if the structure settings do not fit the plant (a mirror it
    /// does not have, a prior with no Riccati solution), or if the run would
    /// not fit the memory available ([`memory`]).
    pub fn new(experiment: &Experiment) -> Result<Self> {
        Self::with_compute(
            experiment,
            Compute::new(experiment.backend, experiment.precision),
        )
    }

    /// [`new`](Self::new) on a given compute (e.g. burn-flex with the fused
    /// operations off, [`Compute::plain_ops`], to time one against the other).
    pub fn with_compute(experiment: &Experiment, compute: Compute) -> Result<Self> {
        memory::check(experiment, memory::available())?;
        let plant: Arc<dyn Plant> = Arc::from(plant::build(&experiment.plant, &compute));
        let dims = plant.dims();
        let seed = experiment.seed;
        let mut rng = stream(seed, STATE_STREAM);
        let s = &experiment.state_set;
        let state_set = StateSet::new(s, dims.n, &compute, &mut rng);
        let structure = resolve_structure(experiment, Some(state_set.space()))?;
        let check = &experiment.value_check;
        let check_starts = value_check::starts(state_set.space(), check.starts, seed, &compute);
        let o = &experiment.optimizer;
        let fresh = networks::fresh(experiment, &structure, &compute);
        let check_worst = structure.worst_case.clone().map(|(gain, state)| {
            let q = dims.q;
            LinearFeedback::new(
                gain,
                &state,
                vec![0.0; q],
                experiment.disturbance_bound(),
                &compute,
            )
        });
        let average = o.average.map(|kind| Averages::new(kind, fresh.clone()));
        let Networks {
            value,
            policy,
            disturbance,
        } = fresh;
        let disturbance = disturbance.map(|network| Disturbance {
            network,
            optimizer: NetworkOptimizer::new(o, o.lr_disturbance),
        });
        let control = match (policy, &experiment.policy) {
            (Some(network), _) => Control::Network {
                network,
                optimizer: NetworkOptimizer::new(o, o.lr_policy),
            },
            (None, PolicyConfig::Greedy(greedy)) => {
                Control::Greedy(Greedy::new(greedy, plant.as_ref(), &compute))
            }
            (None, _) => unreachable!("only the greedy law has no approximator"),
        };
        let mut trainer = Self {
            value,
            control,
            value_optimizer: NetworkOptimizer::new(o, o.lr_value),
            disturbance,
            no_disturbance: compute.zeros(s.agents, dims.q),
            experiment: experiment.clone(),
            compute,
            plant,
            state_set,
            rng,
            iteration: 0,
            average,
            check_starts,
            integral: experiment
                .value_integral()
                .map(|c| integral::Window::new(c, s.dt)),
            targets: experiment.value_targets.map(targets::Targets::new),
            next_control: None,
            best: None,
            rollback: RollbackState::default(),
            check_worst,
            start_check: None,
        };
        if experiment.value_check.every > 0 {
            let check = in_pool(experiment.backend, || trainer.value_check());
            // The start is a candidate too: the best iterate is never worse
            // than it by the estimate.
            trainer.keep_if_best(0, check.worst_estimate.unwrap_or(check.mean_cost));
            trainer.start_check = Some(check);
        }
        Ok(trainer)
    }

    /// One iteration; an error if a loss or a parameter becomes non-finite.
    /// [`Trainer::run`] runs them in a loop; a loop of its own runs inside [`in_pool`].
    pub fn iterate(&mut self) -> Result<IterationReport> {
        let start = Instant::now();
        let k = self.iteration + 1;
        let schedule = self.experiment.optimizer.schedule.as_ref();
        let [value_factor, policy_factor, disturbance_factor] =
            [Network::Value, Network::Policy, Network::Disturbance]
                .map(|network| lr_factor(schedule, network, self.iteration));
        // Lowered by each rollback (rollback.rs).
        let scale = self.rollback.rate_scale;
        let (policy_factor, disturbance_factor) =
            (scale * policy_factor, scale * disturbance_factor);

        let resets = self.agents_step();
        self.refresh_targets(k);
        let stepped = Instant::now();

        // u(x; theta^k), w(x; eta^k) on the new state set, once, with their graph.
        let x = self.state_set.states();
        let (u, w) = self.players(&x, true);
        let mut diagnostics = Diagnostics {
            resets,
            ..Diagnostics::default()
        };
        let (mean_abs_h, players, policy_terms) =
            self.value_phase(x.clone(), u, w, value_factor, k, &mut diagnostics)?;
        let valued = Instant::now();

        let mean_h = self.policy_phase(
            x,
            players,
            policy_terms,
            [policy_factor, disturbance_factor],
            k,
            &mut diagnostics,
        )?;
        self.iteration = k;
        if let Some(average) = &mut self.average {
            let policy = match &self.control {
                Control::Network { network, .. } => Some(network),
                Control::Greedy(_) => None,
            };
            average.update(
                k,
                self.experiment.iterations,
                &self.value,
                policy,
                self.disturbance.as_ref().map(|d| &d.network),
            );
        }
        let done = Instant::now();
        let check = &self.experiment.value_check;
        // At its cadence only (never "at the end"), so a run resumed from a
        // checkpoint checks at the same iterations as one run straight.
        let value_check =
            (check.every > 0 && k.is_multiple_of(check.every)).then(|| self.value_check());
        if let Some(c) = &value_check {
            self.keep_if_best(k, c.worst_estimate.unwrap_or(c.mean_cost));
        }
        let ms = |a: Instant, b: Instant| 1e3 * b.duration_since(a).as_secs_f64();
        Ok(IterationReport {
            iteration: k,
            mean_abs_h,
            mean_h,
            resets: diagnostics.resets.total(),
            diagnostics,
            value_check,
            rollbacks: self.rollback.events.len(),
            rate_scale: self.rollback.rate_scale,
            // With the value check, where it runs; the phases without.
            milliseconds: ms(start, Instant::now()),
            phase_milliseconds: [ms(start, stepped), ms(stepped, valued), ms(valued, done)],
        })
    }

    /// Roll the current pair out for new value targets, where iteration
    /// `k` is due (counted in the agents' step's time).
    fn refresh_targets(&mut self, k: usize) {
        let Some(targets) = &self.targets else {
            return;
        };
        if !targets.due(k) {
            return;
        }
        let (value, law) = (self.value.valid(), self.law().valid());
        let disturbance = self.disturbance.as_ref().map(|d| d.network.valid());
        let (agents, starts) = (self.state_set.states(), self.check_starts.clone());
        let dt = self.experiment.state_set.dt;
        let (plant, space, compute) = (self.plant.as_ref(), self.state_set.space(), &self.compute);
        if let Some(targets) = &mut self.targets {
            let starts = (&agents, &starts);
            targets.refresh(
                plant,
                &value,
                &law,
                disturbance.as_ref(),
                space,
                starts,
                dt,
                compute,
            );
        }
    }

    /// Keep the networks as the best iterate if `cost` is the lowest so far
    /// (NaN never is).
    fn keep_if_best(&mut self, k: usize, cost: f64) {
        if self.best.as_ref().is_none_or(|(_, b)| cost < b.cost) {
            let state = BestState { iteration: k, cost };
            self.best = Some((self.networks(), state));
        }
    }

    /// The value check of the current networks (docs/design.md section 16).
    pub fn value_check(&self) -> ValueCheck {
        self.value_check_at(self.experiment.state_set.dt)
    }

    /// The value check by Euler steps of `dt` (the state set's, or half of
    /// it for the end's step check).
    pub fn value_check_at(&self, dt: f64) -> ValueCheck {
        value_check::run(
            self.plant.as_ref(),
            &self.value.valid(),
            &self.law().valid(),
            self.disturbance
                .as_ref()
                .map(|d| d.network.valid())
                .as_ref(),
            self.check_worst.as_ref(),
            self.check_starts.clone(),
            self.experiment.value_check.rollout_horizon(dt),
        )
    }

    /// Step 0, the agents' step: every agent moves with the current policies
    /// (no autodiff graph); the agents reset.
    fn agents_step(&mut self) -> Resets {
        let x = self.state_set.states();
        let (u, w) = match self.next_control.take() {
            Some(u) => (u, self.disturbance_at(&x)),
            None => self.players(&x, false),
        };
        let plant = self.plant.as_ref();
        let Some(window) = &mut self.integral else {
            let xdot = plant.dynamics(x, u, w);
            return self.state_set.step(xdot, &self.compute, &mut self.rng);
        };
        let (xdot, utility) = plant.terms(x.clone(), u, w);
        let resets = self.state_set.step(xdot, &self.compute, &mut self.rng);
        let steps = self.state_set.episode_steps();
        let kept = steps.iter().map(|&k| f64::from(u8::from(k > 0))).collect();
        let kept = self.compute.tensor(kept, steps.len(), 1);
        window.record(x, self.state_set.states(), utility, kept);
        resets
    }

    /// `weight * mean|R| / (T dt)` over the agents whose episode spans the
    /// window (with omega's graph), once the window is full.
    fn integral_loss(&self) -> Option<Tensor<1>> {
        let window = self.integral.as_ref()?;
        let (first, last, cost) = window.ends()?;
        let config = window.config();
        let steps = self.state_set.episode_steps();
        let valid: Vec<f64> = steps
            .iter()
            .map(|&k| f64::from(u8::from(k >= config.window as u64)))
            .collect();
        let count = valid.iter().sum::<f64>().max(1.0);
        let valid = self.compute.tensor(valid, steps.len(), 1);
        let n = steps.len();
        let v = self.value.forward(Tensor::cat(vec![first, last], 0));
        let (v_first, v_last) = (v.clone().narrow(0, 0, n), v.narrow(0, n, n));
        let residual = v_first - v_last - cost;
        Some((residual.abs() * valid).sum() * (config.weight / (count * window.span())))
    }

    /// Step 1, the value phase: omega descends `mean|H|` with `u` and `w`
    /// held fixed. Gives `mean|H|`, the players as the policy phase takes them,
    /// and the policy phase's `F` and `l`, which do not need omega^{k+1} and
    /// are computed on the other core during the value's step.
    fn value_phase(
        &mut self,
        x: Tensor<2>,
        u: Tensor<2>,
        w: Tensor<2>,
        factor: f64,
        k: usize,
        diagnostics: &mut Diagnostics,
    ) -> Result<(f64, Players, hamiltonian::PolicyTerms)> {
        let side_by_side = self.networks_side_by_side();
        let plant = self.plant.as_ref();
        let (h, utility) = hamiltonian::with_tangent_and_utility(
            plant,
            &self.value,
            x.clone(),
            u.clone().detach(),
            w.clone().detach(),
        );
        diagnostics.positive_share = scalar(h.clone().detach().greater_elem(0.0).float().mean());
        diagnostics.mean_utility = scalar(utility.detach().mean());
        let mut value_loss = h.abs().mean();
        let mean_abs_h = finite::loss(scalar(value_loss.clone()), k, "value phase", "mean|H|")?;
        if let Some(integral) = self.integral_loss() {
            let residual = scalar(integral.clone());
            let weight = self.integral.as_ref().map_or(1.0, |w| w.config().weight);
            diagnostics.integral_residual = Some(residual / weight);
            value_loss = value_loss + integral;
        }
        if let Some(targets) = &self.targets
            && let Some(loss) = targets.loss(&self.value)
        {
            let c = targets.config();
            diagnostics.target_residual = Some(scalar(loss.clone()) * c.horizon / c.weight);
            value_loss = value_loss + loss;
        }
        let grads = GradientsParams::from_grads(value_loss.backward(), &self.value);
        let greedy = matches!(self.control, Control::Greedy(_));
        let players = match (&self.disturbance, side_by_side && !greedy) {
            (None, _) => Players::control_only(u, w),
            // A backward per network, each on a core with the network's Adam step.
            (Some(_), true) => Players::seeded(u, w),
            // Linear policies: microseconds of work, less than a second
            // backward; a greedy control: a constant, so the one backward
            // reaches the disturbance alone.
            (Some(_), false) => Players::joined(u, w),
        };
        let (optimizer, value) = (&mut self.value_optimizer, self.value.clone());
        let (u, w) = players.inputs();
        let held = k <= self.experiment.optimizer.value_warmup;
        let (value, policy_terms) = both(
            side_by_side,
            || match held {
                true => Ok(value),
                false => optimizer.checked_step(factor, value, grads, Network::Value, k),
            },
            || hamiltonian::PolicyTerms::new(plant, x, u, w),
        );
        self.value = value?;
        Ok((mean_abs_h, players, policy_terms))
    }

    /// Step 2, the policy phase with omega^{k+1}: `dV/dx` is a constant, and one
    /// backward of `mean(H)` steps theta down and eta up. Gives `mean(H)`.
    fn policy_phase(
        &mut self,
        x: Tensor<2>,
        players: Players,
        policy_terms: hamiltonian::PolicyTerms,
        factors: [f64; 2],
        k: usize,
        diagnostics: &mut Diagnostics,
    ) -> Result<f64> {
        let (value_gradient, levels) = self.value.valid().gradient_and_levels(x.clone());
        if let Control::Greedy(greedy) = &self.control {
            let u = greedy.law_of_gradient(self.plant.as_ref(), x, value_gradient.clone());
            self.next_control = Some(u);
        }
        if let Some([level, share]) = levels {
            diagnostics.network_level = Some(scalar(level));
            diagnostics.prior_share = Some(scalar(share));
        }
        let policy_loss = policy_terms.with_gradient(value_gradient).mean();
        let mean_h = finite::loss(scalar(policy_loss.clone()), k, "policy phase", "mean H")?;
        if matches!(self.control, Control::Greedy(_)) && self.disturbance.is_none() {
            // DGPI with the greedy law: nothing in the policy phase learns.
            return Ok(mean_h);
        }
        let gradients = players.gradients(policy_loss.backward());
        self.step_players(gradients, factors, k)?;
        Ok(mean_h)
    }

    /// The policy phase's steps of theta and eta, from the backward of `mean(H)`.
    fn step_players(
        &mut self,
        gradients: PlayerGradients,
        [policy_factor, disturbance_factor]: [f64; 2],
        k: usize,
    ) -> Result<()> {
        let mut step_policy = |grads: &mut Gradients| match &mut self.control {
            Control::Network { network, optimizer } => {
                step_network(optimizer, network, policy_factor, grads, Network::Policy, k)
            }
            Control::Greedy(_) => Ok(()),
        };
        let step_disturbance = |d: &mut Disturbance, grads: &mut Gradients| {
            let (optimizer, network) = (&mut d.optimizer, &mut d.network);
            let which = Network::Disturbance;
            step_network(optimizer, network, disturbance_factor, grads, which, k)
        };
        match gradients {
            PlayerGradients::Joined(mut grads) => {
                step_policy(&mut grads)?;
                if let Some(d) = &mut self.disturbance {
                    step_disturbance(d, &mut grads)?;
                }
            }
            PlayerGradients::Seeded(control, disturbance) => {
                let d = self.disturbance.as_mut().expect("seeded players are TPI's");
                let (policy, disturbance) = both(
                    true,
                    || step_policy(&mut control.backward()),
                    || step_disturbance(d, &mut disturbance.backward()),
                );
                policy?;
                disturbance?;
            }
        }
        Ok(())
    }

    /// `u(x)` and `w(x)` (`w = 0` for DGPI), with the networks' graphs where
    /// `graph`. A greedy control is the law of the current value, a constant.
    fn players(&self, x: &Tensor<2>, graph: bool) -> (Tensor<2>, Tensor<2>) {
        let run = |p: &Policy| match graph {
            true => p.forward(x.clone()),
            false => p.valid().forward(x.clone()),
        };
        let control = || match &self.control {
            Control::Network { network, .. } => run(network),
            Control::Greedy(greedy) => {
                greedy.law(self.plant.as_ref(), &self.value.valid(), x.clone())
            }
        };
        match &self.disturbance {
            Some(d) => both(self.networks_side_by_side(), control, || run(&d.network)),
            None => (control(), self.no_disturbance.clone()),
        }
    }

    /// `w(x)` alone, without a graph (`w = 0` for DGPI).
    fn disturbance_at(&self, x: &Tensor<2>) -> Tensor<2> {
        match &self.disturbance {
            Some(d) => d.network.valid().forward(x.clone()),
            None => self.no_disturbance.clone(),
        }
    }

    /// The control law as a closed loop runs it: the network, or the
    /// greedy law of the current value.
    pub fn law(&self) -> Law {
        match &self.control {
            Control::Network { network, .. } => Law::Policy(network.clone()),
            Control::Greedy(greedy) => Law::Greedy(GreedyLaw {
                value: self.value.clone(),
                greedy: greedy.clone(),
                model: self.plant.clone(),
            }),
        }
    }

    /// Whether the control and disturbance work runs side by side, each on a
    /// core while the other is busy: for networks and the greedy law (a
    /// linear policy is microseconds of work, less than the hand-off).
    fn networks_side_by_side(&self) -> bool {
        match &self.control {
            Control::Network { network, .. } => matches!(network, Policy::Mlp(_)),
            Control::Greedy(_) => true,
        }
    }

    /// Write this run's checkpoint into `folder` (the caller makes it atomic,
    /// see [`crate::trainer::checkpoint`]): the networks, their optimiser states and
    /// everything else the next iteration reads.
    pub fn write_checkpoint(&self, folder: &Path) -> Result<()> {
        self.networks().save(folder, "")?;
        save_optimizer(&self.value_optimizer, folder, "value")?;
        if let Control::Network { optimizer, .. } = &self.control {
            save_optimizer(optimizer, folder, "policy")?;
        }
        if let Some(d) = &self.disturbance {
            save_optimizer(&d.optimizer, folder, "disturbance")?;
        }
        if let Some(a) = &self.average {
            a.networks.save(folder, networks::AVERAGE_SUFFIX)?;
        }
        if let Some((best, _)) = &self.best {
            best.save(folder, networks::BEST_SUFFIX)?;
        }
        checkpoint::write_state(
            folder,
            &CheckpointState {
                tpi_version: env!("CARGO_PKG_VERSION").to_string(),
                iteration: self.iteration,
                experiment: self.experiment.clone(),
                rng: self.rng.clone(),
                agents: self.state_set.snapshot(),
                average: self.average.as_ref().map(|a| AverageState {
                    count: a.count,
                    first: a.first,
                }),
                integral: self.integral.as_ref().map(integral::Window::snapshot),
                targets: self.targets.as_ref().and_then(targets::Targets::snapshot),
                best: self.best.as_ref().map(|(_, b)| *b),
                rollback: Some(self.rollback.clone()),
            },
        )
    }

    /// Continue from a checkpoint folder and its state (read by
    /// [`checkpoint::read_state`]). `experiment` is the run's, possibly
    /// with settings changed that do not change the problem (iterations,
    /// checkpointing); the caller checks that.
    pub fn resume(folder: &Path, state: CheckpointState, experiment: &Experiment) -> Result<Self> {
        let mut trainer = Trainer::new(experiment)?;
        trainer.restore(folder, state)?;
        Ok(trainer)
    }

    /// Take everything a checkpoint holds into this trainer (a resume's
    /// fresh one, or a running one that rolls back): networks, optimiser
    /// states, average, agents, best iterate, integral window, the
    /// detector, the generator and the iteration. What the experiment alone
    /// makes (the plant, the prior's constants, the check's starts) stays.
    fn restore(&mut self, folder: &Path, state: CheckpointState) -> Result<()> {
        let loaded = self.networks().load(folder, "")?;
        self.value = loaded.value;
        if let (Control::Network { network, .. }, Some(policy)) = (&mut self.control, loaded.policy)
        {
            *network = policy;
        }
        if let (Some(d), Some(network)) = (&mut self.disturbance, loaded.disturbance) {
            d.network = network;
        }
        load_optimizer(&mut self.value_optimizer, folder, "value")?;
        if let Control::Network { optimizer, .. } = &mut self.control {
            load_optimizer(optimizer, folder, "policy")?;
        }
        if let Some(d) = &mut self.disturbance {
            load_optimizer(&mut d.optimizer, folder, "disturbance")?;
        }
        if let Some(a) = &mut self.average {
            let counts = state.average.ok_or_else(|| {
                Error::input(format!(
                    "{}: no iterate average in this checkpoint, but the experiment asks for one (optimizer.average)",
                    folder.join(checkpoint::STATE_FILE).display()
                ))
            })?;
            a.networks = a.networks.clone().load(folder, networks::AVERAGE_SUFFIX)?;
            (a.count, a.first) = (counts.count, counts.first);
        }
        self.state_set.restore(&state.agents, &self.compute).ok_or_else(|| {
            Error::input(format!(
                "{}: the agents do not match the experiment's state set (number of agents or states)",
                folder.join(checkpoint::STATE_FILE).display()
            ))
        })?;
        self.best = match state.best {
            Some(best) => Some((self.networks().load(folder, networks::BEST_SUFFIX)?, best)),
            None => None,
        };
        if let Some(window) = &mut self.integral {
            *window = integral::Window::new(window.config(), self.experiment.state_set.dt);
            if let Some(snapshot) = &state.integral {
                window.restore(snapshot, self.plant.dims().n, &self.compute);
            }
        }
        if let Some(targets) = &mut self.targets {
            *targets = targets::Targets::new(targets.config());
            if let Some(snapshot) = &state.targets {
                targets.restore(snapshot, self.plant.dims().n, &self.compute);
            }
        }
        self.next_control = None;
        self.rollback = state.rollback.unwrap_or_default();
        self.rng = state.rng;
        self.iteration = state.iteration;
        Ok(())
    }

    /// Iterations done so far.
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// The experiment being trained.
    pub fn experiment(&self) -> &Experiment {
        &self.experiment
    }

    /// The plant.
    pub fn plant(&self) -> &dyn Plant {
        self.plant.as_ref()
    }

    /// The value approximator.
    pub fn value(&self) -> &Value {
        &self.value
    }

    /// The control policy (`None` for the greedy law of the value).
    pub fn policy(&self) -> Option<&Policy> {
        match &self.control {
            Control::Network { network, .. } => Some(network),
            Control::Greedy(_) => None,
        }
    }

    /// The disturbance policy (`None` for DGPI).
    pub fn disturbance(&self) -> Option<&Policy> {
        self.disturbance.as_ref().map(|d| &d.network)
    }

    /// The three networks (copies: a tensor's clone shares its data).
    pub fn networks(&self) -> Networks {
        Networks {
            value: self.value.clone(),
            policy: self.policy().cloned(),
            disturbance: self.disturbance.as_ref().map(|d| d.network.clone()),
        }
    }

    /// The averaged networks, if the experiment asks for them.
    pub fn averages(&self) -> Option<&Averages> {
        self.average.as_ref()
    }

    /// The value check of the fresh networks, before the first iteration
    /// (where checks run).
    pub fn start_check(&self) -> Option<&ValueCheck> {
        self.start_check.as_ref()
    }

    /// The rollbacks so far (docs/design.md section 18).
    pub fn rollbacks(&self) -> &[rollback::Event] {
        &self.rollback.events
    }

    /// The state set.
    pub fn state_set(&self) -> &StateSet {
        &self.state_set
    }
}
