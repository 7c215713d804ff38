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

use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::validate::{Check, positive, vector};

/// How the agents of the state set are started, stepped and reset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSetConfig {
    /// Number of parallel agents N.
    pub agents: usize,
    /// Explicit Euler step in seconds.
    pub dt: f64,
    /// Episode lengths are drawn uniformly from `[min, max]` steps (inclusive).
    pub episode_length: [u64; 2],
    /// An agent is reset when any state leaves `[lower, upper]`. Left out
    /// (empty): `x_e - 3` per state, from the plant (docs/plants.md).
    #[serde(default)]
    pub lower: Vec<f64>,
    /// Upper state bounds; left out: `x_e + 3`.
    #[serde(default)]
    pub upper: Vec<f64>,
    /// Distribution of initial (and re-sampled) states; left out: uniform
    /// in `x_e +- 1`.
    #[serde(default = "InitialStates::from_plant")]
    pub initial: InitialStates,
}

/// The reach of the default bounds and initial box about `x_e`, per state
/// in its own unit: where a file leaves them out, tpi knows no scale of the
/// plant's but its operating point.
const DEFAULT_BOUND: f64 = 3.0;
const DEFAULT_INITIAL: f64 = 1.0;

impl StateSetConfig {
    /// The bounds and initial box a file left out, about the operating
    /// state `x_e`.
    pub fn fill_from_plant(&mut self, x_e: &[f64]) {
        let about = |r: f64| -> Vec<f64> { x_e.iter().map(|x| x + r).collect() };
        if self.lower.is_empty() {
            self.lower = about(-DEFAULT_BOUND);
        }
        if self.upper.is_empty() {
            self.upper = about(DEFAULT_BOUND);
        }
        if let InitialStates::Uniform { low, high } = &mut self.initial
            && low.is_empty()
            && high.is_empty()
        {
            *low = about(-DEFAULT_INITIAL);
            *high = about(DEFAULT_INITIAL);
        }
    }

    /// The per-state fields and their lengths, for the check that names
    /// every one sized for another plant at once.
    pub fn sized(&self) -> Vec<(&'static str, usize)> {
        let mut fields = vec![
            ("state_set.lower", self.lower.len()),
            ("state_set.upper", self.upper.len()),
        ];
        match &self.initial {
            InitialStates::Normal { mean, std } => {
                fields.push(("state_set.initial.mean", mean.len()));
                fields.push(("state_set.initial.std", std.len()));
            }
            InitialStates::Uniform { low, high } => {
                fields.push(("state_set.initial.low", low.len()));
                fields.push(("state_set.initial.high", high.len()));
            }
        }
        fields
    }
}

impl InitialStates {
    /// What a file without `[state_set.initial]` gets: uniform, its box
    /// filled in from the plant ([`StateSetConfig::fill_from_plant`]).
    fn from_plant() -> Self {
        InitialStates::Uniform {
            low: Vec::new(),
            high: Vec::new(),
        }
    }
}

/// Distribution of initial states, drawn independently per state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InitialStates {
    /// Normal with the given means and standard deviations (redrawn if outside the bounds).
    Normal {
        /// Means.
        mean: Vec<f64>,
        /// Standard deviations.
        std: Vec<f64>,
    },
    /// Uniform in `[low, high]`.
    Uniform {
        /// Lower ends.
        low: Vec<f64>,
        /// Upper ends.
        high: Vec<f64>,
    },
}

impl StateSetConfig {
    /// Check the settings for a plant of `n` states.
    pub fn validate(&self, n: usize) -> Check {
        validate(self, n)
    }
}

fn validate(s: &StateSetConfig, n: usize) -> Check {
    if s.agents == 0 {
        return Err((
            "state_set.agents".into(),
            "expected at least 1 agent, got 0".into(),
        ));
    }
    positive("state_set.dt", s.dt)?;
    let [lo, hi] = s.episode_length;
    if lo == 0 || lo > hi {
        return Err((
            "state_set.episode_length".into(),
            format!("expected [min, max] steps with 1 <= min <= max, got [{lo}, {hi}]"),
        ));
    }
    vector("state_set.lower", &s.lower, n)?;
    vector("state_set.upper", &s.upper, n)?;
    if let Some(i) = (0..n).find(|&i| s.lower[i] >= s.upper[i]) {
        return Err((
            "state_set.upper".into(),
            format!(
                "expected upper > lower for every state, not for state {}",
                i + 1
            ),
        ));
    }
    let inside = |v: &[f64]| (0..n).all(|i| v[i] >= s.lower[i] && v[i] <= s.upper[i]);
    match &s.initial {
        InitialStates::Normal { mean, std } => {
            vector("state_set.initial.mean", mean, n)?;
            vector("state_set.initial.std", std, n)?;
            if std.iter().any(|&x| x < 0.0) {
                return Err((
                    "state_set.initial.std".into(),
                    "expected non-negative standard deviations".into(),
                ));
            }
            if !inside(mean) {
                return Err((
                    "state_set.initial.mean".into(),
                    "expected a mean inside [lower, upper]".into(),
                ));
            }
        }
        InitialStates::Uniform { low, high } => {
            vector("state_set.initial.low", low, n)?;
            vector("state_set.initial.high", high, n)?;
            if (0..n).any(|i| low[i] > high[i]) {
                return Err((
                    "state_set.initial.high".into(),
                    "expected high >= low for every state".into(),
                ));
            }
            if !inside(low) || !inside(high) {
                return Err((
                    "state_set.initial".into(),
                    "expected [low, high] inside [lower, upper]".into(),
                ));
            }
        }
    }
    Ok(())
}

/// The agents reset by one step, and why.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Resets {
    /// Agents that left the state bounds.
    pub exits: usize,
    /// Agents at the end of their episode, inside the bounds.
    pub episode_ends: usize,
    /// Exits per bound crossed: state `j`'s lower bound at `2j`, its upper
    /// at `2j + 1` (an agent past two bounds counts at both).
    pub exits_by_bound: Vec<usize>,
}

impl Resets {
    /// Agents re-sampled.
    pub fn total(&self) -> usize {
        self.exits + self.episode_ends
    }
}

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

    /// One Euler step along `xdot` `[N, n]` (the plant's, evaluated by the
    /// caller at the current states); says which agents were reset and why.
    pub fn step(&mut self, xdot: Tensor<2>, compute: &Compute, rng: &mut ChaCha8Rng) -> Resets {
        let next = self.x.clone() + xdot * self.dt;
        // NaN compares false, so a diverged agent counts as outside (past
        // both of its bounds) and is reset.
        let above_lower = next.clone().greater_equal(self.lower.clone());
        let below_upper = next.clone().lower_equal(self.upper.clone());
        let flags = |t: Tensor<2, Bool>| -> Vec<bool> { t.into_data().iter::<bool>().collect() };
        let inside = flags(above_lower.clone().bool_and(below_upper.clone()).all_dim(1));
        let n = self.x.dims()[1];
        let mut resets = Resets {
            exits_by_bound: vec![0; 2 * n],
            ..Resets::default()
        };
        // Which bounds were crossed, per state: copied only when an agent left.
        let crossed = inside
            .contains(&false)
            .then(|| (flags(above_lower), flags(below_upper)));
        let mut fresh = Vec::new();
        let mut mask = vec![false; self.len() * n];
        for (i, inside) in inside.into_iter().enumerate() {
            let row = i * n..(i + 1) * n;
            self.steps[i] += 1;
            if inside && self.steps[i] < self.lengths[i] {
                fresh.extend(std::iter::repeat_n(0.0, n));
                continue;
            }
            match (&crossed, inside) {
                (Some((above_lower, below_upper)), false) => {
                    resets.exits += 1;
                    for (j, k) in row.clone().enumerate() {
                        resets.exits_by_bound[2 * j] += usize::from(!above_lower[k]);
                        resets.exits_by_bound[2 * j + 1] += usize::from(!below_upper[k]);
                    }
                }
                _ => resets.episode_ends += 1,
            }
            fresh.extend(self.space.sample(rng));
            mask[row].fill(true);
            self.steps[i] = 0;
            self.lengths[i] = StateSpace::episode_length(rng, self.episode_length);
        }
        self.x = if resets.total() == 0 {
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

    /// Steps taken in each agent's current episode (0 just after a reset).
    pub fn episode_steps(&self) -> &[u64] {
        &self.steps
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

    /// The box the initial states mostly lie in: a uniform distribution's,
    /// or mean +- 2 std of a normal one, inside the bounds.
    pub fn initial_box(&self) -> (Vec<f64>, Vec<f64>) {
        let clamp = |v: Vec<f64>| -> Vec<f64> {
            v.iter()
                .zip(&self.lower)
                .zip(&self.upper)
                .map(|((v, lo), hi)| v.clamp(*lo, *hi))
                .collect()
        };
        match &self.initial {
            InitialStates::Uniform { low, high } => (low.clone(), high.clone()),
            InitialStates::Normal { mean, std } => {
                let at = |sign: f64| {
                    mean.iter()
                        .zip(std)
                        .map(|(m, s)| m + sign * 2.0 * s)
                        .collect()
                };
                (clamp(at(-1.0)), clamp(at(1.0)))
            }
        }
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
