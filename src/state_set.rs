//! The state set `D` (paper section III-B): N agents of the same plant, stepped
//! every iteration with the current policies by explicit Euler, and re-sampled
//! when they leave the state bounds or reach the end of their episode.
//!
//! The states stay a tensor; only the per-agent "outside the bounds" flags come
//! to the host, where the episode counters and the seeded generator live (so a
//! run is reproducible and, later, resumable bit for bit).

use burn::tensor::{Bool, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};
use serde::{Deserialize, Serialize};

use crate::compute::{Compute, to_vec};
use crate::experiment::{InitialStates, StateSetConfig};
use crate::plant::Plant;

/// The agents as plain values, for checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentsSnapshot {
    /// States, row-major `[N, n]`.
    pub states: Vec<f64>,
    /// Steps taken in the current episode, per agent.
    pub steps: Vec<u64>,
    /// Length of the current episode, per agent.
    pub lengths: Vec<u64>,
}

/// N agents: states, steps taken in the current episode, episode lengths.
pub struct StateSet {
    x: Tensor<2>,
    steps: Vec<u64>,
    lengths: Vec<u64>,
    episode_length: [u64; 2],
    dt: f64,
    lower: Tensor<2>,
    upper: Tensor<2>,
    space: StateSpace,
}

impl StateSet {
    /// The agents of validated settings, started from their initial
    /// distribution (`n` states each).
    pub fn new(config: &StateSetConfig, n: usize, compute: &Compute, rng: &mut ChaCha8Rng) -> Self {
        let space = StateSpace::new(config);
        let (agents, episode_length) = (config.agents, config.episode_length);
        let states: Vec<f64> = (0..agents).flat_map(|_| space.sample(rng)).collect();
        let lengths = (0..agents)
            .map(|_| StateSpace::episode_length(rng, episode_length))
            .collect();
        let bound = |b: &[f64]| compute.tensor(b.repeat(agents), agents, n);
        Self {
            x: compute.tensor(states, agents, n),
            steps: vec![0; agents],
            lengths,
            episode_length,
            dt: config.dt,
            lower: bound(space.lower()),
            upper: bound(space.upper()),
            space,
        }
    }

    /// The current states `[N, n]` (no autodiff).
    pub fn states(&self) -> Tensor<2> {
        self.x.clone()
    }

    /// Number of agents.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// The bounds and the initial distribution.
    pub fn space(&self) -> &StateSpace {
        &self.space
    }

    /// Whether there are no agents (never, for a validated experiment).
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// One Euler step with the given controls and disturbances `[N, m]`, `[N, q]`
    /// (evaluated by the caller on the current states); returns the number of resets.
    pub fn step(
        &mut self,
        plant: &dyn Plant,
        u: Tensor<2>,
        w: Tensor<2>,
        compute: &Compute,
        rng: &mut ChaCha8Rng,
    ) -> usize {
        let xdot = plant.dynamics(self.x.clone(), u, w);
        let next = self.x.clone() + xdot * self.dt;
        // NaN compares false, so a diverged agent counts as outside and is reset.
        let inside = next
            .clone()
            .greater_equal(self.lower.clone())
            .bool_and(next.clone().lower_equal(self.upper.clone()))
            .all_dim(1);
        let inside: Vec<bool> = inside.into_data().iter::<bool>().collect();
        let n = plant.dims().n;
        let mut fresh = Vec::new();
        let mut mask = vec![false; self.len() * n];
        for (i, inside) in inside.into_iter().enumerate() {
            self.steps[i] += 1;
            if inside && self.steps[i] < self.lengths[i] {
                fresh.extend(std::iter::repeat_n(0.0, n));
                continue;
            }
            fresh.extend(self.space.sample(rng));
            mask[i * n..(i + 1) * n].fill(true);
            self.steps[i] = 0;
            self.lengths[i] = StateSpace::episode_length(rng, self.episode_length);
        }
        let resets = mask.iter().filter(|&&m| m).count() / n;
        self.x = if resets == 0 {
            next
        } else {
            let mask = Tensor::<2, Bool>::from_data(
                TensorData::new(mask, [self.len(), n]),
                compute.device(),
            );
            next.mask_where(mask, compute.tensor(fresh, self.len(), n))
        };
        resets
    }

    /// The states as host values, row-major (for tests and checks, not the hot path).
    pub fn to_host(&self) -> Vec<f64> {
        to_vec(self.x.clone())
    }

    /// Everything needed to continue exactly: states (f32 values are exact as
    /// f64), steps into the current episodes and the episodes' lengths.
    pub fn snapshot(&self) -> AgentsSnapshot {
        AgentsSnapshot {
            states: self.to_host(),
            steps: self.steps.clone(),
            lengths: self.lengths.clone(),
        }
    }

    /// Put the agents back where a snapshot left them; `None` if its sizes differ.
    pub fn restore(&mut self, snapshot: &AgentsSnapshot, compute: &Compute) -> Option<()> {
        let (agents, n) = (self.len(), self.x.dims()[1]);
        let sizes_match = snapshot.states.len() == agents * n
            && snapshot.steps.len() == agents
            && snapshot.lengths.len() == agents;
        if !sizes_match {
            return None;
        }
        self.x = compute.tensor(snapshot.states.clone(), agents, n);
        self.steps.clone_from(&snapshot.steps);
        self.lengths.clone_from(&snapshot.lengths);
        Some(())
    }
}

/// State bounds and the initial-state distribution.
#[derive(Debug, Clone)]
pub struct StateSpace {
    lower: Vec<f64>,
    upper: Vec<f64>,
    initial: InitialStates,
}

impl StateSpace {
    /// From the (validated) state-set settings.
    pub fn new(config: &StateSetConfig) -> Self {
        Self {
            lower: config.lower.clone(),
            upper: config.upper.clone(),
            initial: config.initial.clone(),
        }
    }

    /// Lower state bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// Upper state bounds.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Whether a state lies within the bounds (false for NaN).
    pub fn contains(&self, x: &[f64]) -> bool {
        x.iter()
            .zip(&self.lower)
            .zip(&self.upper)
            .all(|((v, lo), hi)| *v >= *lo && *v <= *hi)
    }

    /// Draw one initial state, redrawn until it lies inside the bounds.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        // Validation puts the mean (or the box) inside the bounds, so a redraw is rare;
        // the cap only guards against a pathological spread.
        for _ in 0..1000 {
            let x = self.draw(rng);
            if self.contains(&x) {
                return x;
            }
        }
        let x = self.draw(rng);
        x.iter()
            .zip(&self.lower)
            .zip(&self.upper)
            .map(|((v, lo), hi)| v.clamp(*lo, *hi))
            .collect()
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        match &self.initial {
            InitialStates::Normal { mean, std } => mean
                .iter()
                .zip(std)
                .map(|(&m, &s)| m + s * Normal::new(0.0, 1.0).expect("unit normal").sample(rng))
                .collect(),
            InitialStates::Uniform { low, high } => low
                .iter()
                .zip(high)
                .map(|(&lo, &hi)| {
                    if hi > lo {
                        Uniform::new(lo, hi).expect("low < high").sample(rng)
                    } else {
                        lo
                    }
                })
                .collect(),
        }
    }

    /// Uniform integer in `[lo, hi]`, for episode lengths.
    pub fn episode_length(rng: &mut ChaCha8Rng, [lo, hi]: [u64; 2]) -> u64 {
        rng.random_range(lo..=hi)
    }
}
