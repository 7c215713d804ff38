//! The experiment: every setting of a run in one TOML document, read with
//! serde and then checked as a whole, so a mistake is reported once, in one
//! line, with the file and the field, before any tensor is made.
//!
//! It gathers the sections' settings, each defined beside what it
//! configures (the plant, the approximators, the state set, the optimiser,
//! the value check, the targets, the rollback); none of those imports it
//! (docs/design.md, "The layers"). Reading the file is `file.rs`.

mod file;

pub(crate) use file::toml_message;
pub use file::{BUILTIN, builtin_names};

use crate::approximator::integral::IntegralConfig;
use crate::approximator::{
    DisturbanceConfig, GreedyConfig, InputMatrix, MlpConfig, PolicyConfig, PriorConfig, Saturation,
    ValueConfig, default_newton_steps,
};
use crate::foundation::compute::{BackendKind, Precision};
use crate::foundation::error::{Error, Result};
use crate::foundation::validate::{Check, invalid};
use crate::iteration::optimizer::{Network, OptimizerConfig};
use crate::iteration::rollback::RollbackConfig;
use crate::iteration::state_set::StateSetConfig;
use crate::iteration::value_check::ValueCheckConfig;
use crate::iteration::value_targets::TargetsConfig;
use crate::problem::plant::{MirrorSigns, PlantConfig, SymmetryConfig};
use serde::{Deserialize, Serialize};

/// A whole run: plant, state set, approximators, optimiser and run settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Name used for the run folder.
    pub name: String,
    /// Seed of every random draw (initial states, episode lengths, resets, initial
    /// network weights).
    pub seed: u64,
    /// Number of iterations.
    pub iterations: usize,
    /// TPI (the paper's algorithm) or DGPI (its baseline without disturbance).
    #[serde(default)]
    pub algorithm: Algorithm,
    /// Iterations between checkpoints (one is also written at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Checkpoints kept in the run folder (the newest).
    #[serde(default = "default_keep_checkpoints")]
    pub keep_checkpoints: usize,
    /// Tensor backend.
    #[serde(default)]
    pub backend: BackendKind,
    /// Float precision.
    #[serde(default)]
    pub precision: Precision,
    /// The controlled system and its utility.
    pub plant: PlantConfig,
    /// The parallel agents that generate the state set.
    pub state_set: StateSetConfig,
    /// Value approximator `V(x; omega)`.
    pub value: ValueConfig,
    /// Control policy `u(x; theta)`.
    pub policy: PolicyConfig,
    /// Disturbance policy `w(x; eta)` (unused by DGPI).
    pub disturbance: DisturbanceConfig,
    /// Optimiser of the three approximators.
    pub optimizer: OptimizerConfig,
    /// A mirror symmetry of the plant that the networks are built to keep
    /// (default: `x -> -x, u -> -u, w -> -w` for a linear plant, none otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetry: Option<SymmetryConfig>,
    /// The value check: the policy's paid cost against `V` (docs/design.md,
    /// "What a run shows: diagnostics and the value check").
    #[serde(default)]
    pub value_check: ValueCheckConfig,
    /// The safety net: a rollback to the last healthy checkpoint on a
    /// blow-up (docs/design.md, "The safety net: rollback on a blow-up").
    #[serde(default)]
    pub rollback: RollbackConfig,
    /// Value targets from the cost paid (docs/design.md, "Value targets from
    /// the cost paid"); none by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_targets: Option<TargetsConfig>,
}

fn default_checkpoint_every() -> usize {
    500
}

fn default_keep_checkpoints() -> usize {
    3
}

/// Which game is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Ternary policy iteration: value, policy and disturbance.
    #[default]
    Tpi,
    /// The paper's baseline: no disturbance network, `w = 0` everywhere.
    Dgpi,
}

impl Experiment {
    /// Check every field (again, after command-line overrides); `source` names it in errors.
    pub fn check(&self, source: &str) -> Result<()> {
        self.validate()
            .map_err(|(field, what)| match field.as_str() {
                // A check of several fields names them in its message.
                "" => Error::input(format!("{source}: {what}")),
                _ => Error::input(format!("{source}: field `{field}`: {what}")),
            })
    }

    /// The first setting that defines the problem (what a checkpoint's networks,
    /// agents and random streams mean) and differs from `other`'s, as its dotted
    /// path and the two values, or `None`.
    pub fn problem_difference(&self, other: &Experiment) -> Option<Difference> {
        use serde_json::to_value as json;
        let sections = |e: &Experiment| {
            [
                ("plant", json(&e.plant)),
                ("state_set", json(&e.state_set)),
                ("value", json(&e.value)),
                ("policy", json(&e.policy)),
                ("disturbance", json(&e.disturbance)),
                ("algorithm", json(e.algorithm)),
                ("precision", json(e.precision)),
                ("symmetry", json(&e.symmetry)),
                ("optimizer.average", json(e.optimizer.average)),
                ("seed", json(e.seed)),
            ]
            .map(|(name, value)| (name, value.expect("an experiment serialises")))
        };
        sections(self)
            .iter()
            .zip(sections(other).iter())
            .find_map(|((name, a), (_, b))| first_difference(a, b, name))
    }

    /// Every per-state, per-control and per-disturbance field of another
    /// length than the plant's, named in one error (a file copied from
    /// another plant has them all wrong at once).
    fn check_sizes(&self, dims: crate::problem::plant::Dims) -> Check {
        let (n, m, q) = (dims.n, dims.m, dims.q);
        let mut fields: Vec<(String, usize, usize)> = self
            .state_set
            .sized()
            .into_iter()
            .map(|(f, len)| (f.to_string(), len, n))
            .collect();
        if let Some(crate::problem::plant::SymmetryConfig::Mirror {
            states,
            controls,
            disturbances,
        }) = &self.symmetry
        {
            fields.push(("symmetry.states".into(), states.len(), n));
            fields.push(("symmetry.controls".into(), controls.len(), m));
            fields.push(("symmetry.disturbances".into(), disturbances.len(), q));
        }
        for (role, config, outputs) in [
            ("policy", &self.policy, m),
            ("disturbance", &self.disturbance.as_policy(), q),
        ] {
            match config {
                PolicyConfig::Mlp(mlp) => {
                    if let Some(scale) = &mlp.layers.scale {
                        fields.push((format!("{role}.scale"), scale.len(), outputs));
                    }
                }
                PolicyConfig::Greedy(greedy) => {
                    if let Some(bound) = &greedy.bound {
                        fields.push((format!("{role}.bound"), bound.len(), outputs));
                    }
                }
                PolicyConfig::Linear => {}
            }
        }
        let wrong: Vec<String> = fields
            .iter()
            .filter(|(_, len, expected)| len != expected)
            .map(|(field, len, expected)| format!("`{field}` ({len} values, expected {expected})"))
            .collect();
        let count = |k: usize, what: &str| match k {
            1 => format!("1 {what}"),
            k => format!("{k} {what}s"),
        };
        let shape = format!(
            "{}, {}, {}",
            count(n, "state"),
            count(m, "control"),
            count(q, "disturbance")
        );
        match wrong.len() {
            0 => Ok(()),
            1 => {
                let (field, len, expected) = fields
                    .iter()
                    .find(|(_, len, expected)| len != expected)
                    .expect("one wrong");
                invalid(
                    field,
                    format!("expected {expected} values (the plant has {shape}), got {len}"),
                )
            }
            _ => invalid(
                "",
                format!(
                    "{} fields are sized for another plant (this one has {shape}): {}; give each one value per state, control or disturbance, or leave out `lower`, `upper` and `[state_set.initial]` to take them from the plant",
                    wrong.len(),
                    wrong.join(", ")
                ),
            ),
        }
    }

    /// `--no-prior` (a sweep's `prior = false`): an MLP value without its
    /// Riccati prior. Any other value has no prior to drop (the blend is
    /// built on `P`), so it is refused rather than run unchanged.
    pub fn drop_prior(&mut self) -> Check {
        let kind = match &mut self.value {
            ValueConfig::Mlp(mlp) => {
                mlp.prior = Some(PriorConfig::None);
                return Ok(());
            }
            ValueConfig::Quadratic => "quadratic",
            ValueConfig::Blend(_) => "blend",
        };
        invalid(
            "value.kind",
            format!(
                "`{kind}` has no prior to drop (only an MLP value has one): leave out `--no-prior` (a sweep's `prior = false`)"
            ),
        )
    }

    /// The state set's bounds and initial box that the file left out, from
    /// the plant's operating point (where the plant itself is valid: its
    /// errors come first).
    pub fn fill_from_plant(&mut self) {
        if self.plant.validate().is_err() {
            return;
        }
        let plant = crate::problem::plant::build(
            &self.plant,
            &crate::foundation::compute::Compute::exact(),
        );
        self.state_set
            .fill_from_plant(&plant.operating_point().state);
    }

    /// `--no-symmetry` (a sweep's `symmetry = false`): networks without the
    /// plant's mirror.
    pub fn drop_symmetry(&mut self) {
        self.symmetry = Some(SymmetryConfig::None);
    }

    /// The experiment as TOML (the resolved copy written into each run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("an experiment always serialises")
    }

    /// The layers of each network the run trains, with its outputs.
    pub fn mlp_networks(&self) -> Vec<(Network, &MlpConfig, usize)> {
        let dims = self.plant.dims();
        let mut networks = Vec::new();
        if let ValueConfig::Mlp(m) = &self.value {
            networks.push((Network::Value, &m.layers, 1));
        }
        if let Some(m) = self.policy.mlp() {
            networks.push((Network::Policy, &m.layers, dims.m));
        }
        if let (Some(m), Algorithm::Tpi) = (self.disturbance.mlp(), self.algorithm) {
            networks.push((Network::Disturbance, &m.layers, dims.q));
        }
        networks
    }

    /// The value's integral Bellman residual, if the value has one.
    pub fn value_integral(&self) -> Option<IntegralConfig> {
        match &self.value {
            ValueConfig::Mlp(mlp) => mlp.integral,
            ValueConfig::Quadratic | ValueConfig::Blend(_) => None,
        }
    }

    /// The mirror as the run uses it: the file's, else `x -> -x`, `u -> -u`,
    /// `w -> -w` for a linear plant (whose utility is quadratic).
    pub fn mirror(&self) -> Option<MirrorSigns> {
        match (&self.symmetry, &self.plant) {
            (
                Some(SymmetryConfig::Mirror {
                    states,
                    controls,
                    disturbances,
                }),
                _,
            ) => Some(MirrorSigns {
                states: states.clone(),
                controls: controls.clone(),
                disturbances: disturbances.clone(),
            }),
            (None, plant) if plant.as_linear().is_some() => {
                let d = self.plant.dims();
                Some(MirrorSigns {
                    states: vec![-1.0; d.n],
                    controls: vec![-1.0; d.m],
                    disturbances: vec![-1.0; d.q],
                })
            }
            _ => None,
        }
    }

    /// The mirror the networks keep: [`mirror`](Self::mirror) where any
    /// approximator is a network or the blended value (which keeps `M`
    /// even); linear ones and the quadratic value ignore it.
    pub fn network_mirror(&self) -> Option<MirrorSigns> {
        let has_networks = matches!(self.value, ValueConfig::Mlp(_) | ValueConfig::Blend(_))
            || self.policy.mlp().is_some()
            || self.disturbance.mlp().is_some();
        self.mirror().filter(|_| has_networks)
    }

    /// The control's bound: the policy network's `tanh` scale, or the greedy
    /// law's bound; none for a linear policy.
    pub fn policy_bound(&self) -> Option<Vec<f64>> {
        self.policy.bound(self.plant.dims().m)
    }

    /// The greedy law's settings: the policy's own (`kind = "greedy"`), else
    /// bounded as the policy network is, by a hard clip (`-c greedy:RUN`
    /// of a run with a network policy).
    pub fn greedy_config(&self) -> GreedyConfig {
        match &self.policy {
            PolicyConfig::Greedy(g) => g.clone(),
            _ => GreedyConfig {
                bound: self.policy_bound(),
                saturation: Saturation::Clip,
                input: InputMatrix::State,
                newton_steps: default_newton_steps(),
            },
        }
    }

    /// The disturbance's bound `|w| <= s`, where its network's head is a
    /// scaled `tanh`.
    pub fn disturbance_bound(&self) -> Option<Vec<f64>> {
        self.disturbance.as_policy().bound(self.plant.dims().q)
    }

    /// Rows of every network pass: the agents, twice with a mirror.
    pub fn rows(&self) -> usize {
        let agents = self.state_set.agents;
        match self.network_mirror() {
            Some(_) => 2 * agents,
            None => agents,
        }
    }

    /// Check every field and their consistency; on failure, the field and what is expected.
    fn validate(&self) -> Check {
        if self.name.trim().is_empty() {
            return invalid("name", "expected a non-empty name");
        }
        for (field, value, what) in [
            (
                "iterations",
                self.iterations,
                "expected at least 1 iteration",
            ),
            (
                "checkpoint_every",
                self.checkpoint_every,
                "expected at least 1 iteration",
            ),
            (
                "keep_checkpoints",
                self.keep_checkpoints,
                "expected at least 1",
            ),
        ] {
            if value == 0 {
                return invalid(field, what);
            }
        }
        let dims = self.plant.validate()?;
        self.check_sizes(dims)?;
        self.state_set.validate(dims.n)?;
        self.value.validate(dims.n)?;
        self.policy.validate("policy", dims.m, "one per control")?;
        self.disturbance
            .as_policy()
            .validate("disturbance", dims.q, "one per disturbance")?;
        if let Some(symmetry) = &self.symmetry {
            symmetry.validate(dims)?;
        }
        self.value_check.validate()?;
        if let Some(targets) = &self.value_targets {
            targets.validate(self.state_set.agents)?;
        }
        self.rollback.validate()?;
        self.optimizer.validate()
    }
}

/// A setting that differs between two experiments.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// Its dotted path, e.g. `plant.gamma`.
    pub field: String,
    /// The first experiment's value, as JSON.
    pub was: String,
    /// The second's.
    pub now: String,
}

/// The first field where `a` and `b` differ (`plant.gamma`,
/// `state_set.agents`), `None` where they are equal.
fn first_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: &str,
) -> Option<Difference> {
    use serde_json::Value as Json;
    let join = |key: &str| match path {
        "" => key.to_string(),
        _ => format!("{path}.{key}"),
    };
    match (a, b) {
        (Json::Object(a), Json::Object(b)) => {
            let keys = a.keys().chain(b.keys().filter(|k| !a.contains_key(*k)));
            keys.into_iter().find_map(|k| match (a.get(k), b.get(k)) {
                (Some(x), Some(y)) => first_difference(x, y, &join(k)),
                (x, y) => Some(Difference {
                    field: join(k),
                    was: shown(x),
                    now: shown(y),
                }),
            })
        }
        _ => (a != b).then(|| Difference {
            field: match path {
                "" => "experiment".to_string(),
                _ => path.to_string(),
            },
            was: shown(Some(a)),
            now: shown(Some(b)),
        }),
    }
}

/// A value for a message: its JSON, cut at 60 characters.
fn shown(value: Option<&serde_json::Value>) -> String {
    let text = value.map_or_else(|| "absent".to_string(), |v| v.to_string());
    match text.char_indices().nth(60) {
        Some((cut, _)) => format!("{}...", &text[..cut]),
        None => text,
    }
}
