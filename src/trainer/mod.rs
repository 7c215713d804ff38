//! The TPI loop (paper Algorithm 1, docs/design.md, "The iteration"). One iteration:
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
//!    [`Players`](crate::iteration::hamiltonian::Players)).
//!
//! `u(x)` and `w(x)` on the new state set are computed once and shared: the
//! value phase uses them detached, the policy phase with their graph. DGPI,
//! the paper's baseline, is the same loop with no disturbance network (`w = 0`).
//! The value prior and the mirror are parts of the approximators, built from
//! the experiment (`structure.rs`); the phases do not see them.
//!
//! Its rooms: the trainer and the loop's iteration (here), the players,
//! each with its network, optimiser and step (`players.rs`), the phases
//! (`phases.rs`), the value check with the best iterate and the targets'
//! refresh (`monitor.rs`), the checkpoint written and restored
//! (`restore.rs`), the loop with its checkpoints and rollbacks
//! (`driver.rs`), the structure built from the experiment (`structure.rs`),
//! the networks (`networks.rs`), the memory estimate (`memory.rs`).

pub mod checkpoint;
mod driver;
pub mod memory;
mod monitor;
pub mod networks;
mod phases;
mod players;
mod restore;
mod structure;

pub use driver::{Checkpoints, Observer, Outcome};
pub use structure::{Structure, calibrate, resolve as resolve_structure};

use std::sync::Arc;
use std::time::Instant;

use burn::tensor::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::approximator::integral;
use crate::approximator::{Greedy, Networks, Policy, PolicyConfig, Value};
use crate::experiment::Experiment;
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::foundation::parallel::in_pool;
use crate::iteration::closed_loop::{GreedyLaw, Law, LinearFeedback};
use crate::iteration::optimizer::{Averages, Network, lr_factor};
use crate::iteration::rollback::{self, RollbackState};
use crate::iteration::state_set::{Resets, StateSet};
use crate::iteration::value_check::{self, ValueCheck};
use crate::iteration::value_targets::Targets;
use crate::problem::plant::{self, Plant};
use monitor::Monitor;
use players::{Control, Player};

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
    /// (docs/design.md, "What a run shows: diagnostics and the value check").
    pub diagnostics: Diagnostics,
    /// The value check, on the iterations it runs.
    pub value_check: Option<ValueCheck>,
    /// Rollbacks so far (docs/design.md, "The safety net: rollback on a blow-up").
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

/// What an iteration shows beside its losses (docs/design.md, "What a run
/// shows: diagnostics and the value check").
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Diagnostics {
    /// The share of agents with `H > 0` in the value phase.
    pub positive_share: f64,
    /// Mean utility `l` over the agents.
    pub mean_utility: f64,
    /// Mean of the value network's own output `s` (a prior's network);
    /// on the blended value, `sum (m - c q) / sum c q`.
    pub network_level: Option<f64>,
    /// `sum c q / sum V`: the prior's scaled quadratic's share of `V`.
    pub prior_share: Option<f64>,
    /// The share of agents where the prior's form is at its floor
    /// (`V = c q` for `one-plus`): the network's output below
    /// [`AT_FLOOR`](crate::approximator::AT_FLOOR).
    pub floor_share: Option<f64>,
    /// `mean|R| / (T dt)`, the integral Bellman residual (where the value
    /// has one and its window is full).
    pub integral_residual: Option<f64>,
    /// `mean|V(x0) - y|` over the value targets (where the run keeps them,
    /// docs/design.md, "Value targets from the cost paid").
    pub target_residual: Option<f64>,
    /// `mean|dV/dx(x0) - lambda| r` over the costate targets (where the
    /// run keeps them).
    pub costate_residual: Option<f64>,
    /// The agents reset, and why.
    pub resets: Resets,
}

/// Everything a run holds: plant, approximators and their optimisers, the
/// state set and the random generator.
pub struct Trainer {
    experiment: Experiment,
    compute: Compute,
    plant: Arc<dyn Plant>,
    value: Player<Value>,
    control: Control,
    /// `None` for DGPI.
    disturbance: Option<Player<Policy>>,
    /// `w = 0` `[N, q]`, DGPI's disturbance (made once).
    no_disturbance: Tensor<2>,
    state_set: StateSet,
    rng: ChaCha8Rng,
    iteration: usize,
    /// The averaged networks, if the experiment asks for them.
    average: Option<Averages>,
    /// The value check, its starts and the best iterate.
    monitor: Monitor,
    /// The integral residual's window, where the value has one.
    integral: Option<integral::Window>,
    /// The value targets from the cost paid, where the run keeps them.
    targets: Option<Targets>,
    /// The greedy law at the state set's states under the current value,
    /// made by the policy phase from the gradient it computes anyway: the
    /// next agents' step's control (none after a restore: made afresh, the
    /// same bits).
    next_control: Option<Tensor<2>>,
    /// The blow-up detector and the rollbacks so far.
    rollback: RollbackState,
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
        let disturbance = disturbance.map(|network| Player::new(network, o, Network::Disturbance));
        let control = match (policy, &experiment.policy) {
            (Some(network), _) => Control::Network(Player::new(network, o, Network::Policy)),
            (None, PolicyConfig::Greedy(greedy)) => {
                Control::Greedy(Greedy::new(greedy, plant.as_ref(), &compute).map_err(|e| {
                    Error::input(format!("field `policy.saturation`: \"tanh\": {e}"))
                })?)
            }
            (None, _) => unreachable!("only the greedy law has no approximator"),
        };
        let targets = experiment
            .value_targets
            .map(|c| Targets::new(c, state_set.space(), &compute));
        let mut trainer = Self {
            value: Player::new(value, o, Network::Value),
            control,
            disturbance,
            no_disturbance: compute.zeros(s.agents, dims.q),
            experiment: experiment.clone(),
            compute,
            plant,
            state_set,
            rng,
            iteration: 0,
            average,
            monitor: Monitor::new(check_starts, check_worst),
            integral: experiment
                .value_integral()
                .map(|c| integral::Window::new(c, s.dt)),
            targets,
            next_control: None,
            rollback: RollbackState::default(),
        };
        if experiment.value_check.every > 0 {
            let check = in_pool(experiment.backend, || trainer.value_check());
            // The start is a candidate too: the best iterate is never worse
            // than it by the estimate.
            trainer.keep_if_best(0, check.worst_estimate.unwrap_or(check.mean_cost));
            trainer.monitor.start = Some(check);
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
        // Lowered by each rollback (`crate::iteration::rollback`).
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
        let value_phase = self.value_phase(x.clone(), u, w, value_factor, k, &mut diagnostics)?;
        let mean_abs_h = value_phase.mean_abs_h;
        let valued = Instant::now();

        let policy_phase = self.policy_phase(
            x,
            value_phase,
            [policy_factor, disturbance_factor],
            k,
            &mut diagnostics,
        )?;
        let mean_h = policy_phase.mean_h;
        self.next_control = policy_phase.next_control;
        self.iteration = k;
        if let Some(average) = &mut self.average {
            average.update(
                k,
                self.experiment.iterations,
                &self.value.network,
                self.control.network(),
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

    /// The control law as a closed loop runs it: the network, or the
    /// greedy law of the current value.
    pub fn law(&self) -> Law {
        match &self.control {
            Control::Network(player) => Law::Policy(player.network.clone()),
            Control::Greedy(greedy) => Law::Greedy(GreedyLaw {
                value: self.value.network.clone(),
                greedy: greedy.clone(),
                model: self.plant.clone(),
            }),
        }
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
        &self.value.network
    }

    /// The control policy (`None` for the greedy law of the value).
    pub fn policy(&self) -> Option<&Policy> {
        self.control.network()
    }

    /// The disturbance policy (`None` for DGPI).
    pub fn disturbance(&self) -> Option<&Policy> {
        self.disturbance.as_ref().map(|d| &d.network)
    }

    /// The three networks (copies: a tensor's clone shares its data).
    pub fn networks(&self) -> Networks {
        Networks {
            value: self.value.network.clone(),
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
        self.monitor.start.as_ref()
    }

    /// The rollbacks so far (docs/design.md, "The safety net: rollback on a blow-up").
    pub fn rollbacks(&self) -> &[rollback::Event] {
        &self.rollback.events
    }

    /// The state set.
    pub fn state_set(&self) -> &StateSet {
        &self.state_set
    }
}
