//! The audit (docs/design.md section 15): how robust a controller is,
//! measured against the worst disturbance a gradient search through the
//! differentiable closed loop finds.
//!
//! - **Worst-case cost** from starts `x0`: `sup_w J_T(x0; w)`, `J_T = int_0^T
//!   [c(x, u(x)) - gamma^2 |w|^2] dt`, beside `J` with `w = 0`, with TPI's
//!   trained disturbance, the trained value `V(x0)` and the exact `V*(x0)`
//!   where it is known. The saddle point's controller has `sup J = V*`; the
//!   excess is what a controller's imperfection costs.
//! - **Attained L2 gain** from the operating point: `g(r) = sqrt(sup int c dt
//!   / int |w|^2 dt)` over signals of energy `r^2`, beside `gamma`, and the
//!   closed loop's H-infinity norm (exact for a linear loop, of the
//!   linearisation otherwise), which `g` approaches as `T` grows.

pub mod controller;
pub mod search;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use self::controller::{Controller, jacobian};
use self::search::{Ascent, AscentSettings, Objective, Problem, RowEnd, ascend};
use super::hinf::{hinf_norm, output_weight};
use crate::approximator::Approximator;
use crate::closed_loop::{
    Disturbance, Horizon, Integrator, Law, STEP_TOLERANCE, StepCheck, StepChoice, faithful_step,
};
use crate::compute::{BackendKind, Compute, to_vec};
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::gare::dmatrix;
use crate::parallel::in_pool;
use crate::plant::{self, NonlinearExactPlant, Plant, PlantConfig, linearise};
use crate::state_set::StateSpace;

/// Where the worst-case cost is searched from.
#[derive(Debug, Clone, PartialEq)]
pub enum Starts {
    /// Draws from the experiment's initial distribution with a seed.
    Drawn {
        /// How many.
        count: usize,
        /// The generator's seed.
        seed: u64,
    },
    /// Given states.
    Given(Vec<Vec<f64>>),
}

/// How the audit's step is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepRule {
    /// `dt` as given (`--dt`).
    Given,
    /// Per controller, the step faithful to its continuous loop
    /// ([`faithful_step`]), at most `dt` and, for a controller from a run,
    /// the run's training step.
    Faithful,
}

/// Every setting of an audit.
#[derive(Debug, Clone, PartialEq)]
pub struct AuditSettings {
    /// Horizon `T` (s).
    pub horizon: f64,
    /// Step (s), the disturbance constant over each: the step itself
    /// (`StepRule::Given`) or the largest one allowed (`Faithful`).
    pub dt: f64,
    /// How the step is chosen.
    pub step: StepRule,
    /// Integrator.
    pub integrator: Integrator,
    /// Starts of the worst-case cost.
    pub starts: Starts,
    /// Signals searched per start and per amplitude (the first from `w = 0`
    /// or a constant, the rest random).
    pub restarts: usize,
    /// `|w_i| <= w_max_i`, where bounded.
    pub w_max: Option<Vec<f64>>,
    /// Amplitudes `r` of the gain search, `int |w|^2 dt = r^2`.
    pub amplitudes: Vec<f64>,
    /// Step budget and tolerance of each ascent.
    pub ascent: AscentSettings,
    /// Search the worst-case cost at `T / 2` too, for the note when the
    /// horizon changes it (the gain is always searched at `T / 2` too).
    pub horizon_check: bool,
}

/// Default horizon (s), starts, ascent steps and tolerance.
pub const DEFAULT_HORIZON: f64 = 10.0;
const DEFAULT_STARTS: usize = 64;
const DEFAULT_STEPS: usize = 30;
const DEFAULT_TOLERANCE: f64 = 1e-4;

impl AuditSettings {
    /// The defaults for `experiment` at horizon `horizon`: 64 starts drawn
    /// with seed 0; RK4 at each controller's faithful step, at most `T /
    /// 200` (and a run's training step); one restart; `w` bounded by the
    /// disturbance network's scale where it has one; amplitudes 1, 3, 10, 30
    /// and 100% of `w_max sqrt(T)` (a constant `w` at the bound), else 0.1
    /// and 1; 30 evaluations per ascent.
    pub fn defaults(experiment: &Experiment, horizon: f64) -> Self {
        let mut settings = Self {
            horizon,
            dt: horizon / 200.0,
            step: StepRule::Faithful,
            integrator: Integrator::Rk4,
            starts: Starts::Drawn {
                count: DEFAULT_STARTS,
                seed: 0,
            },
            restarts: 1,
            w_max: experiment.disturbance_bound(),
            amplitudes: Vec::new(),
            ascent: AscentSettings {
                steps: DEFAULT_STEPS,
                tolerance: DEFAULT_TOLERANCE,
            },
            horizon_check: false,
        };
        settings.amplitudes = settings.default_amplitudes();
        settings
    }

    /// 1, 3, 10, 30 and 100% of `w_max sqrt(T)` where `w` is bounded, else 0.1 and 1.
    pub fn default_amplitudes(&self) -> Vec<f64> {
        match &self.w_max {
            Some(b) => {
                let top = b.iter().copied().fold(0.0, f64::max) * self.horizon.sqrt();
                [0.01, 0.03, 0.1, 0.3, 1.0]
                    .iter()
                    .map(|f| f * top)
                    .collect()
            }
            None => vec![0.1, 1.0],
        }
    }

    /// The rollout's horizon at the step `dt` (of a controller's audit, the
    /// step it chose).
    pub fn horizon(&self) -> Horizon {
        Horizon {
            dt: self.dt,
            steps: (self.horizon / self.dt).round().max(1.0) as usize,
            integrator: self.integrator,
        }
    }

    /// The settings for `controller`: its faithful step where the rule is
    /// [`StepRule::Faithful`], with what the choice saw.
    fn for_controller(
        &self,
        target: &AuditPlant,
        controller: &Controller,
        starts: &[Vec<f64>],
    ) -> (Self, Option<StepChoice>) {
        if self.step == StepRule::Given {
            return (self.clone(), None);
        }
        let mut states = vec![target.plant.operating_point().state];
        states.extend(starts.iter().take(STEP_STATES).cloned());
        let cap = controller
            .trained_step
            .map_or(self.dt, |trained| self.dt.min(trained));
        let choice = faithful_step(
            target.plant.as_ref(),
            &controller.law,
            &states,
            self.integrator,
            cap,
            &target.compute,
        );
        // A whole number of steps over the horizon, none longer than the
        // choice; halved while the loop's costs from the starts, with `w =
        // 0` and under the linearisation's worst disturbance, move by more
        // than half the tolerance at half the step.
        let mut settings = self.clone();
        let mut dt = choice.dt;
        for _ in 0..=MAX_HALVINGS {
            let steps = (self.horizon / dt).ceil().max(1.0);
            settings.dt = self.horizon / steps;
            let horizon = settings.horizon();
            let half = Horizon {
                dt: horizon.dt / 2.0,
                steps: 2 * horizon.steps,
                ..horizon
            };
            let [at, halved] = [horizon, half].map(|h| step_figures(target, controller, starts, h));
            let check = StepCheck {
                dt: horizon.dt,
                figures: vec![
                    ("J(w=0) mean".into(), at[0], halved[0]),
                    ("J(linear worst w) mean".into(), at[1], halved[1]),
                ],
            };
            if check.change() <= STEP_TOLERANCE / 2.0 {
                break;
            }
            dt = settings.dt / 2.0;
        }
        (settings, Some(choice))
    }
}

/// Halvings of the step the audit's pre-check may make.
const MAX_HALVINGS: usize = 3;

/// The mean `J` from `starts` with `w = 0` and under the linearisation's
/// worst disturbance `L (x - x_e)` (zero where it has none), forward only.
fn step_figures(
    target: &AuditPlant,
    controller: &Controller,
    starts: &[Vec<f64>],
    horizon: Horizon,
) -> [f64; 2] {
    let p = problem(target, controller, starts.concat(), starts.len(), horizon);
    let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let zero = mean(p.rollout(&Disturbance::Zero).0);
    let worst = match controller::riccati_gain(&target.experiment) {
        Ok(parts) => {
            let q = target.plant.dims().q;
            let feedback = crate::closed_loop::LinearFeedback::new(
                parts.disturbance_gain,
                &parts.state,
                vec![0.0; q],
                target.experiment.disturbance_bound(),
                &target.compute,
            );
            mean(p.rollout(&Disturbance::Linear(&feedback)).0)
        }
        Err(_) => zero,
    };
    [zero, worst]
}

/// Starts (beside `x_e`) whose loop linearisations choose the step.
const STEP_STATES: usize = 8;

/// One start's figures.
#[derive(Debug, Clone, Serialize)]
pub struct StartAudit {
    /// `x0`.
    pub state: Vec<f64>,
    /// `J` with `w = 0`.
    pub j_zero: f64,
    /// `J` with the trained disturbance network (TPI).
    pub j_trained_disturbance: Option<f64>,
    /// `sup J` found (infinite where unbounded).
    pub j_worst: f64,
    /// `sup J` found at `T / 2`.
    pub j_worst_half_horizon: Option<f64>,
    /// The trained value `V(x0)`.
    pub v_trained: Option<f64>,
    /// The exact `V*(x0)`.
    pub v_star: Option<f64>,
    /// How the search ended: `converged`, `budget` or `unbounded`.
    pub search: &'static str,
    /// Whether the worst disturbance drove the state out of the state set.
    pub left_state_set: bool,
}

/// The gain at one amplitude.
#[derive(Debug, Clone, Serialize)]
pub struct GainAudit {
    /// `r`.
    pub amplitude: f64,
    /// `g_T(r)`, the best over the restarts (infinite where unbounded).
    pub gain: f64,
    /// `g_{T/2}(r)`.
    pub gain_half_horizon: Option<f64>,
    /// `g` extrapolated to `T -> inf` (`g^2` linear in `1/T^2`), never below `g_T`.
    pub gain_extrapolated: Option<f64>,
    /// `int |w|^2 dt` of the worst signal (below `r^2` where `w_max` binds).
    pub energy: f64,
    /// How the best restart's search ended.
    pub search: &'static str,
    /// `g < gamma`: the controller attains the level at this amplitude.
    pub attains_gamma: bool,
}

/// The closed loop's H-infinity norm at the operating point.
#[derive(Debug, Clone, Serialize)]
pub struct LoopNorm {
    /// `|G|_inf` from `w` to `z`.
    pub value: f64,
    /// Exact (a linear plant under a linear controller), or the linearisation's.
    pub exact: bool,
}

/// The worst disturbance found from one start and the states it drives.
#[derive(Debug, Clone, Serialize)]
pub struct WorstCase {
    /// Which start (an index into `starts`).
    pub start: usize,
    /// Time of each sample (s).
    pub time: Vec<f64>,
    /// `w` per step, `[steps][q]`.
    pub disturbance: Vec<Vec<f64>>,
    /// `x` per sample, `[steps + 1][n]`.
    pub states: Vec<Vec<f64>>,
}

/// One controller's audit.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerAudit {
    /// Its label.
    pub label: String,
    /// Per start.
    pub starts: Vec<StartAudit>,
    /// Per amplitude.
    pub gains: Vec<GainAudit>,
    /// `int c dt` from the operating point with `w = 0`: zero for a
    /// controller that holds it; otherwise `g(r)` grows like `1 / r` as the
    /// amplitude falls.
    pub cost_at_rest: f64,
    /// The loop's norm, where the loop is stable and linearisable.
    pub norm: Option<LoopNorm>,
    /// The start with the largest `sup J`.
    pub worst: Option<WorstCase>,
    /// The step it was audited at (s), and what chose it (`None`: given).
    pub dt: f64,
    /// What the faithful step's choice saw.
    pub step_choice: Option<StepChoice>,
    /// The figures again at half the step.
    pub step_check: StepCheck,
    /// Notes: a horizon that changes the answer, an unconverged ascent, a
    /// step too coarse.
    pub notes: Vec<String>,
    /// Rollouts with a backward made: each ascent's evaluations.
    pub evaluations: usize,
    /// Wall time of the audit (s).
    pub seconds: f64,
}

impl ControllerAudit {
    /// Mean and largest finite `sup J` over the starts, and how many are unbounded.
    pub fn worst_cost(&self) -> (f64, f64, usize) {
        let finite: Vec<f64> = self
            .starts
            .iter()
            .map(|s| s.j_worst)
            .filter(|v| v.is_finite())
            .collect();
        let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
        let max = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (mean, max, self.starts.len() - finite.len())
    }

    /// Mean and largest `(sup J - V*) / V*` where `V*` is known.
    pub fn excess(&self) -> Option<(f64, f64)> {
        let rel: Vec<f64> = self
            .starts
            .iter()
            .filter_map(|s| Some((s.j_worst - s.v_star?) / s.v_star?))
            .collect();
        (!rel.is_empty()).then(|| {
            (
                rel.iter().sum::<f64>() / rel.len() as f64,
                rel.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        })
    }
}

/// `V*(x)`, where it is known.
pub type ExactValue = Box<dyn Fn(&[f64]) -> f64>;

/// The plant an audit runs on, with what it knows exactly.
pub struct AuditPlant {
    /// The experiment.
    pub experiment: Experiment,
    /// Its plant, in the audit's compute.
    pub plant: Box<dyn Plant>,
    /// Where tensors live.
    pub compute: Compute,
}

impl AuditPlant {
    /// Build the experiment's plant in `compute`.
    pub fn new(experiment: Experiment, compute: Compute) -> Self {
        let plant = plant::build(&experiment.plant, &compute);
        Self {
            experiment,
            plant,
            compute,
        }
    }

    /// `gamma`.
    pub fn gamma(&self) -> f64 {
        self.plant.operating_point().gamma
    }

    /// The exact value at `x`, where known: `x'Px` for a linear plant, the
    /// formula for `nonlinear-exact`.
    pub fn v_star(&self) -> Option<ExactValue> {
        if let Some(linear) = self.experiment.plant.as_linear() {
            let solution = super::solve_gare(&linear).ok()?;
            let p = solution.p;
            return Some(Box::new(move |x: &[f64]| {
                let x = nalgebra::DVector::from_column_slice(x);
                (x.transpose() * &p * &x)[(0, 0)]
            }));
        }
        if let PlantConfig::NonlinearExact(config) = &self.experiment.plant {
            let exact = NonlinearExactPlant::new(config);
            return Some(Box::new(move |x: &[f64]| exact.solution([x[0], x[1]]).0));
        }
        None
    }

    /// The starts the settings name, checked against the plant.
    pub fn starts(&self, starts: &Starts) -> Result<Vec<Vec<f64>>> {
        let n = self.plant.dims().n;
        match starts {
            Starts::Drawn { count, seed } => {
                let space = StateSpace::new(&self.experiment.state_set);
                let mut rng = ChaCha8Rng::seed_from_u64(*seed);
                Ok((0..*count).map(|_| space.sample(&mut rng)).collect())
            }
            Starts::Given(states) => {
                if let Some((i, s)) = states.iter().enumerate().find(|(_, s)| s.len() != n) {
                    return Err(Error::input(format!(
                        "--starts: state {} has {} values, the plant has {n} states",
                        i + 1,
                        s.len()
                    )));
                }
                Ok(states.clone())
            }
        }
    }

    /// The loop's H-infinity norm at the operating point under `law`.
    pub fn loop_norm(&self, law: &Law) -> Option<LoopNorm> {
        let exact_compute = Compute::exact();
        let exact_plant = plant::build(&self.experiment.plant, &exact_compute);
        let lin = linearise(exact_plant.as_ref(), &exact_compute);
        let k = jacobian(law, &lin.point.state, lin.b.ncols(), &self.compute)?;
        let a = &lin.a + &lin.b * &k;
        let m = output_weight(&dmatrix(&lin.point.q), &dmatrix(&lin.point.r), &k);
        let linear_law = match law {
            Law::Policy(crate::approximator::Policy::Linear(_)) => true,
            Law::Riccati(f) => f.saturation.is_none(),
            _ => false,
        };
        let value = hinf_norm(&a, &lin.d, &m);
        value.is_finite().then_some(LoopNorm {
            value,
            exact: linear_law && self.experiment.plant.as_linear().is_some(),
        })
    }
}

/// What [`audit_all`] gives: the plant, the starts, the controllers and
/// their audits, in order.
pub type Audits = (
    AuditPlant,
    Vec<Vec<f64>>,
    Vec<Controller>,
    Vec<ControllerAudit>,
);

/// Audit every controller `specs` names on `experiment`. `progress` sees
/// every ascent step.
pub fn audit_all(
    experiment: Experiment,
    specs: &[controller::ControllerSpec],
    settings: &AuditSettings,
    progress: &mut Progress,
) -> Result<Audits> {
    let compute = controller::compute_for(&experiment);
    let controllers = specs
        .iter()
        .map(|s| controller::load(s, &experiment, &compute))
        .collect::<Result<Vec<_>>>()?;
    let target = AuditPlant::new(experiment, compute);
    let starts = target.starts(&settings.starts)?;
    // On a pool of the machine's threads, which the fused layers split
    // their products over.
    let audits = in_pool(BackendKind::Flex, || {
        // One step for all, the finest any of them needs: a finer step is
        // also a finer disturbance signal, which finds a larger sup J (the
        // Riccati controller's: 20.1, 21.9, 24.6 at 0.025, 0.0125 and
        // 0.00625 s), so controllers compare only at a common step.
        let chosen: Vec<_> = controllers
            .iter()
            .map(|c| settings.for_controller(&target, c, &starts))
            .collect();
        let common = AuditSettings {
            dt: chosen
                .iter()
                .map(|(s, _)| s.dt)
                .fold(f64::INFINITY, f64::min),
            step: StepRule::Given,
            ..settings.clone()
        };
        controllers
            .iter()
            .zip(chosen)
            .map(|(c, (_, choice))| audit_at(&target, c, &common, choice, &starts, progress))
            .collect::<Result<Vec<_>>>()
    })?;
    Ok((target, starts, controllers, audits))
}

/// A map of a function of the state over a 2-state plant's bounds.
pub struct StateMap {
    /// What it shows.
    pub title: String,
    /// A value map (`V`), not a control's.
    pub value: bool,
    /// The grid's axes: `x1` values and `x2` values.
    pub axes: [Vec<f64>; 2],
    /// Values, `[i2][i1]`.
    pub values: Vec<Vec<f64>>,
}

/// For a 2-state plant, maps over its state bounds of each controller's
/// first control and trained value, beside the exact `u*` (`nonlinear-exact`)
/// or the Riccati controller's, and the exact `V*` where it is known.
pub fn state_maps(target: &AuditPlant, controllers: &[Controller]) -> Vec<StateMap> {
    const GRID: usize = 41;
    let set = &target.experiment.state_set;
    if set.lower.len() != 2 {
        return Vec::new();
    }
    let axis = |i: usize| -> Vec<f64> {
        (0..GRID)
            .map(|k| set.lower[i] + (set.upper[i] - set.lower[i]) * k as f64 / (GRID - 1) as f64)
            .collect()
    };
    let axes = [axis(0), axis(1)];
    let points: Vec<f64> = (0..GRID * GRID)
        .flat_map(|k| [axes[0][k % GRID], axes[1][k / GRID]])
        .collect();
    let m = target.plant.dims().m;
    let compute = &target.compute;
    let grid = |values: Vec<f64>| values.chunks(GRID).map(<[f64]>::to_vec).collect();
    let control = |law: &Law| -> Vec<f64> {
        let u = to_vec(
            law.valid()
                .control(compute.tensor(points.clone(), GRID * GRID, 2)),
        );
        u.chunks(m).map(|c| c[0]).collect()
    };
    let mut maps = Vec::new();
    let mut add = |title: String, values: Vec<f64>| {
        maps.push(StateMap {
            value: title.contains(": V"),
            title,
            axes: axes.clone(),
            values: grid(values),
        })
    };
    for c in controllers {
        add(format!("{}: u(x)", c.label), control(&c.law));
        if let Some(v) = &c.value {
            let x = compute.tensor_on(points.clone(), GRID * GRID, 2, &compute.autodiff_device());
            add(format!("{}: V(x)", c.label), to_vec(v.forward(x)));
        }
    }
    let exact = target.v_star();
    if let PlantConfig::NonlinearExact(config) = &target.experiment.plant {
        let plant = NonlinearExactPlant::new(config);
        let at = |k: usize| [points[2 * k], points[2 * k + 1]];
        add(
            "exact: u*(x)".into(),
            (0..GRID * GRID).map(|k| plant.solution(at(k)).1).collect(),
        );
    } else if let Ok(riccati) = controller::load(
        &controller::ControllerSpec::Riccati,
        &target.experiment,
        compute,
    ) {
        add("riccati: u(x)".into(), control(&riccati.law));
    }
    if let Some(v) = exact {
        add("exact: V*(x)".into(), points.chunks(2).map(&v).collect());
    }
    maps
}

/// The name of a search's end.
fn end_name(end: RowEnd) -> &'static str {
    match end {
        RowEnd::Converged => "converged",
        RowEnd::Budget => "budget",
        RowEnd::Unbounded => "unbounded",
    }
}

/// A progress callback: `(what, evaluations done, best value so far)`.
pub type Progress<'a> = dyn FnMut(&str, usize, f64) + Send + 'a;

/// Audit one controller, at its own step where the step is faithful.
pub fn audit(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    progress: &mut Progress,
) -> Result<ControllerAudit> {
    let (settings, step_choice) = settings.for_controller(target, controller, starts);
    audit_at(target, controller, &settings, step_choice, starts, progress)
}

/// Audit one controller at the step `settings` gives; `step_choice`: what
/// the faithful step's choice saw, where it made one.
fn audit_at(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    step_choice: Option<StepChoice>,
    starts: &[Vec<f64>],
    progress: &mut Progress,
) -> Result<ControllerAudit> {
    let start = std::time::Instant::now();
    let mut notes = Vec::new();
    let mut evaluations = 0;
    let mut counted = |what: &str, k: usize, best: f64| {
        evaluations += 1;
        progress(what, k, best);
    };
    let (starts_audit, worst, worst_signals) = worst_cost(
        target,
        controller,
        settings,
        starts,
        &mut notes,
        &mut counted,
    )?;
    let (gains, gain_signals) = gains(target, controller, settings, &mut notes, &mut counted)?;
    let x_e = target.plant.operating_point().state;
    let cost_at_rest = problem(target, controller, x_e, 1, settings.horizon())
        .rollout(&Disturbance::Zero)
        .0[0];
    let step_check = check_step(
        target,
        controller,
        settings,
        starts,
        (&starts_audit, &worst_signals),
        (&gains, &gain_signals),
    );
    notes.extend(step_check.note());
    Ok(ControllerAudit {
        label: controller.label.clone(),
        starts: starts_audit,
        gains,
        cost_at_rest,
        norm: target.loop_norm(&controller.law),
        worst,
        dt: settings.dt,
        step_choice,
        step_check,
        notes,
        evaluations,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Each step's value held over two half steps: `[B][steps][q]` to `[B][2 steps][q]`.
fn upsample(w: &[f64], q: usize) -> Vec<f64> {
    w.chunks(q)
        .flat_map(|s| [s, s])
        .flatten()
        .copied()
        .collect()
}

/// The figures again at half the step (forward rollouts only): `J` with `w
/// = 0` and under each start's worst signal, and each amplitude's gain
/// under its worst signal, each held over two half steps.
fn check_step(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    (audits, worst): (&[StartAudit], &[f64]),
    (gains, gain_signals): (&[GainAudit], &[f64]),
) -> StepCheck {
    let horizon = settings.horizon();
    let half = Horizon {
        dt: horizon.dt / 2.0,
        steps: 2 * horizon.steps,
        ..horizon
    };
    let q = target.plant.dims().q;
    let count = starts.len();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let p = problem(target, controller, starts.concat(), count, half);
    let zero = p.rollout(&Disturbance::Zero).0;
    let mut figures = vec![(
        "J(w=0) mean".to_string(),
        mean(&audits.iter().map(|s| s.j_zero).collect::<Vec<_>>()),
        mean(&zero),
    )];
    let finite: Vec<usize> = (0..count)
        .filter(|s| audits[*s].j_worst.is_finite())
        .collect();
    if !finite.is_empty() {
        let j_half = p.cost_under(&upsample(worst, q));
        let pick = |v: &dyn Fn(usize) -> f64| finite.iter().map(|s| v(*s)).collect::<Vec<_>>();
        let at = pick(&|s| audits[s].j_worst);
        let halved = pick(&|s| j_half[s]);
        let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        figures.push(("sup J mean".into(), mean(&at), mean(&halved)));
        figures.push(("sup J max".into(), max(&at), max(&halved)));
    }
    let finite_gains: Vec<usize> = (0..gains.len())
        .filter(|a| gains[*a].gain.is_finite())
        .collect();
    if !finite_gains.is_empty() {
        let x_e = target.plant.operating_point().state;
        let rows = gains.len();
        let x0: Vec<f64> = (0..rows).flat_map(|_| x_e.clone()).collect();
        let j_half =
            problem(target, controller, x0, rows, half).cost_under(&upsample(gain_signals, q));
        let gamma_sq = target.gamma().powi(2);
        for a in finite_gains {
            let g = &gains[a];
            let halved = ((j_half[a] + gamma_sq * g.energy) / g.energy)
                .max(0.0)
                .sqrt();
            figures.push((format!("g(r = {:.4})", g.amplitude), g.gain, halved));
        }
    }
    StepCheck {
        dt: horizon.dt,
        figures,
    }
}

/// A projection onto the bound `|w_i| <= w_max_i`.
fn clip(w_max: &Option<Vec<f64>>, signal: &mut [f64]) {
    if let Some(bound) = w_max {
        for (i, v) in signal.iter_mut().enumerate() {
            let b = bound[i % bound.len()];
            *v = v.clamp(-b, b);
        }
    }
}

/// The problem of `rows` starts `x0` over `horizon`.
fn problem<'a>(
    target: &'a AuditPlant,
    controller: &'a Controller,
    x0: Vec<f64>,
    rows: usize,
    horizon: Horizon,
) -> Problem<'a> {
    let gamma = target.gamma();
    Problem {
        plant: target.plant.as_ref(),
        law: &controller.law,
        compute: &target.compute,
        x0,
        rows,
        horizon,
        gamma_sq: gamma * gamma,
    }
}

/// Random signals `[rows][steps][q]` with entries `N(0, sigma^2)`.
fn noise(rows: usize, per_row: usize, sigma: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma).expect("a positive spread");
    (0..rows * per_row)
        .map(|_| normal.sample(&mut rng))
        .collect()
}

/// The states of every row at every step, `[B][steps + 1][n]`.
fn host_states(states: Vec<burn::tensor::Tensor<2>>, rows: usize) -> Vec<Vec<Vec<f64>>> {
    let n = states[0].dims()[1];
    let all = to_vec(burn::tensor::Tensor::cat(states, 1));
    let per_row = all.len() / rows.max(1);
    (0..rows)
        .map(|r| {
            all[r * per_row..(r + 1) * per_row]
                .chunks(n)
                .map(<[f64]>::to_vec)
                .collect()
        })
        .collect()
}

/// `sup J` from every start (restart-major rows), its ascent.
fn search_cost(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    horizon: Horizon,
    progress: &mut Progress,
    what: &str,
) -> (Ascent, Vec<Vec<Vec<f64>>>) {
    let restarts = settings.restarts.max(1);
    let rows = starts.len() * restarts;
    let x0: Vec<f64> = (0..restarts).flat_map(|_| starts.concat()).collect();
    let p = problem(target, controller, x0, rows, horizon);
    let per_row = horizon.steps * p.q();
    let sigma = settings
        .w_max
        .as_ref()
        .map_or(0.1, |b| 0.1 * b.iter().copied().fold(0.0, f64::max));
    let mut w = noise(rows, per_row, sigma, 1);
    let first = problem(target, controller, starts.concat(), starts.len(), horizon);
    w[..starts.len() * per_row].copy_from_slice(&linear_worst_case(target, &first, settings));
    let ascent = ascend(
        &p,
        Objective::Cost,
        w,
        &|_, s| clip(&settings.w_max, s),
        settings.ascent,
        &mut |k, best| progress(what, k, best),
    );
    let states = host_states(p.states_under(&ascent.w), rows);
    (ascent, states)
}

/// The first restart's signals: the linearisation's worst disturbance `w* =
/// L (x - x_e)` along the closed loop it drives, within the bound (a start
/// near the answer for a controller near the linearisation's); zero where
/// the linearisation has no game Riccati solution.
fn linear_worst_case(target: &AuditPlant, p: &Problem, settings: &AuditSettings) -> Vec<f64> {
    let (b, k, q) = (p.rows, p.horizon.steps, p.q());
    let Ok(parts) = controller::riccati_gain(&target.experiment) else {
        return vec![0.0; b * k * q];
    };
    let zero = vec![0.0; q];
    let feedback = crate::closed_loop::LinearFeedback::new(
        parts.disturbance_gain,
        &parts.state,
        zero,
        None,
        &target.compute,
    );
    let states = p.rollout(&Disturbance::Linear(&feedback)).1;
    // The feedback at every step but the last, `[B, steps * q]`: the signal's layout.
    let per_step: Vec<_> = states[..k]
        .iter()
        .map(|x| feedback.forward(x.clone()))
        .collect();
    let mut w = to_vec(burn::tensor::Tensor::cat(per_step, 1));
    if w.iter().any(|v| !v.is_finite()) {
        return vec![0.0; b * k * q];
    }
    clip(&settings.w_max, &mut w);
    w
}

/// The best restart of start `s` among `starts` rows per restart.
fn best_restart(values: &[f64], count: usize, s: usize) -> usize {
    (0..values.len() / count.max(1))
        .map(|r| r * count + s)
        .max_by(|a, b| values[*a].total_cmp(&values[*b]))
        .expect("one restart at least")
}

/// The first sample where a rollout of `rows` rows is not finite: `(row, step)`.
fn first_failure(states: &[Vec<Vec<f64>>]) -> Option<(usize, usize)> {
    let steps = states.first()?.len();
    (0..steps).find_map(|k| {
        states
            .iter()
            .position(|row| row[k].iter().any(|v| !v.is_finite()))
            .map(|r| (r, k))
    })
}

/// The worst-case cost from every start, and the worst start's trajectory; `notes`
/// gets what the search could not settle.
/// Also gives each start's worst signal (its best restart's), `[starts][steps][q]`.
pub fn worst_cost(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    notes: &mut Vec<String>,
    progress: &mut Progress,
) -> Result<(Vec<StartAudit>, Option<WorstCase>, Vec<f64>)> {
    let horizon = settings.horizon();
    let count = starts.len();
    let n = target.plant.dims().n;
    let p = problem(target, controller, starts.concat(), count, horizon);
    let zero = p.rollout(&Disturbance::Zero);
    if zero.0.iter().any(|v| !v.is_finite()) {
        let states = host_states(zero.1, count);
        let (row, step) = first_failure(&states).unwrap_or((0, horizon.steps));
        return Err(Error::input(format!(
            "`{}` under {}: the closed loop is not finite from start {} (x0 = {:?}) at t = {:.3} s with w = 0: the plant's formulas overflow there",
            target.experiment.name,
            controller.label,
            row + 1,
            starts[row],
            step as f64 * horizon.dt
        )));
    }
    let trained = controller
        .disturbance
        .as_ref()
        .map(|d| p.rollout(&Disturbance::Feedback(d)).0);
    let values = controller.value.as_ref().map(|v| {
        let x =
            target
                .compute
                .tensor_on(starts.concat(), count, n, &target.compute.autodiff_device());
        to_vec(v.forward(x))
    });
    let (ascent, states) = search_cost(
        target,
        controller,
        settings,
        starts,
        horizon,
        progress,
        &format!("{}: sup J", controller.label),
    );
    let half = settings.horizon_check.then(|| {
        let half = Horizon {
            steps: (horizon.steps / 2).max(1),
            ..horizon
        };
        search_cost(
            target,
            controller,
            settings,
            starts,
            half,
            progress,
            &format!("{}: sup J at T/2", controller.label),
        )
        .0
    });
    let v_star = target.v_star();
    let space = StateSpace::new(&target.experiment.state_set);
    let mut audits = Vec::with_capacity(count);
    let (mut budget, mut horizon_sensitive) = (0, 0);
    for s in 0..count {
        let best = best_restart(&ascent.value, count, s);
        let end = ascent.end[best];
        let j_worst = match end {
            RowEnd::Unbounded => f64::INFINITY,
            _ => ascent.j[best],
        };
        let j_half = half.as_ref().map(|h| h.j[best_restart(&h.value, count, s)]);
        if let Some(jh) = j_half
            && j_worst.is_finite()
            && (j_worst - jh).abs() > 0.01 * j_worst.abs()
        {
            horizon_sensitive += 1;
        }
        budget += usize::from(end == RowEnd::Budget);
        audits.push(StartAudit {
            state: starts[s].clone(),
            j_zero: zero.0[s],
            j_trained_disturbance: trained.as_ref().map(|t| t[s]),
            j_worst,
            j_worst_half_horizon: j_half,
            v_trained: values.as_ref().map(|v| v[s]),
            v_star: v_star.as_ref().map(|f| f(&starts[s])),
            search: end_name(end),
            left_state_set: !states[best].iter().all(|x| space.contains(x)),
        });
    }
    if budget > 0 {
        notes.push(format!(
            "sup J: the ascent had not converged in {} evaluations at {budget} of {count} starts (raise --steps)",
            settings.ascent.steps
        ));
    }
    if horizon_sensitive > 0 {
        notes.push(format!(
            "sup J: at {horizon_sensitive} of {count} starts the value at T = {} s differs from T/2's by more than 1%: a longer --horizon may change it",
            horizon.time()
        ));
    }
    let q = target.plant.dims().q;
    let per_row = horizon.steps * q;
    let signals: Vec<f64> = (0..count)
        .flat_map(|s| {
            let best = best_restart(&ascent.value, count, s);
            ascent.w[best * per_row..(best + 1) * per_row].to_vec()
        })
        .collect();
    let worst = (0..count)
        .filter(|s| audits[*s].j_worst.is_finite())
        .max_by(|a, b| audits[*a].j_worst.total_cmp(&audits[*b].j_worst))
        .map(|s| {
            let best = best_restart(&ascent.value, count, s);
            WorstCase {
                start: s,
                time: (0..=horizon.steps).map(|k| k as f64 * horizon.dt).collect(),
                disturbance: ascent.w[best * per_row..(best + 1) * per_row]
                    .chunks(q)
                    .map(<[f64]>::to_vec)
                    .collect(),
                states: states[best].clone(),
            }
        });
    Ok((audits, worst, signals))
}

/// The signals a gain search starts from, for restart `k` of `restarts`: a
/// constant, one period of a sine over the horizon, then noise.
fn gain_start(k: usize, steps: usize, q: usize, dt: f64, seed: u64) -> Vec<f64> {
    let period = steps as f64 * dt;
    match k {
        0 => vec![1.0; steps * q],
        1 => (0..steps * q)
            .map(|i| (2.0 * std::f64::consts::PI * (i / q) as f64 * dt / period).sin() + 0.5)
            .collect(),
        _ => noise(1, steps * q, 1.0, seed + k as u64),
    }
}

/// `g_T(r)` per amplitude at `horizon` (the best restart): `(gain, energy,
/// end, signal)`.
fn search_gain(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    horizon: Horizon,
    progress: &mut Progress,
    what: &str,
) -> Vec<(f64, f64, RowEnd, Vec<f64>)> {
    let amplitudes = &settings.amplitudes;
    let restarts = settings.restarts.max(3);
    let rows = amplitudes.len() * restarts;
    let x_e = target.plant.operating_point().state;
    let x0: Vec<f64> = (0..rows).flat_map(|_| x_e.clone()).collect();
    let p = problem(target, controller, x0, rows, horizon);
    let q = p.q();
    let dt = horizon.dt;
    let w: Vec<f64> = (0..rows)
        .flat_map(|row| gain_start(row % restarts, horizon.steps, q, dt, 7))
        .collect();
    let project = |row: usize, s: &mut [f64]| {
        let r = amplitudes[row / restarts];
        let norm = (dt * s.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if norm > 0.0 {
            s.iter_mut().for_each(|v| *v *= r / norm);
        }
        clip(&settings.w_max, s);
    };
    let ascent = ascend(
        &p,
        Objective::Gain,
        w,
        &project,
        settings.ascent,
        &mut |k, best| progress(what, k, best),
    );
    let per_row = horizon.steps * q;
    (0..amplitudes.len())
        .map(|a| {
            (0..restarts)
                .map(|k| {
                    let row = a * restarts + k;
                    let gain = match ascent.end[row] {
                        RowEnd::Unbounded => f64::INFINITY,
                        _ => (ascent.value[row] / ascent.energy[row]).max(0.0).sqrt(),
                    };
                    (gain, ascent.energy[row], ascent.end[row], row)
                })
                .max_by(|x, y| x.0.total_cmp(&y.0))
                .map(|(gain, energy, end, row)| {
                    let signal = ascent.w[row * per_row..(row + 1) * per_row].to_vec();
                    (gain, energy, end, signal)
                })
                .expect("three restarts")
        })
        .collect()
}

/// The attained gain at every amplitude, at `T` and `T / 2`, extrapolated,
/// and each amplitude's worst signal at `T`, `[amplitudes][steps][q]`.
pub fn gains(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    notes: &mut Vec<String>,
    progress: &mut Progress,
) -> Result<(Vec<GainAudit>, Vec<f64>)> {
    if settings.amplitudes.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let horizon = settings.horizon();
    let gamma = target.gamma();
    let full = search_gain(
        target,
        controller,
        settings,
        horizon,
        progress,
        &format!("{}: gain", controller.label),
    );
    let half = (horizon.steps >= 2).then(|| {
        let half = Horizon {
            steps: horizon.steps / 2,
            ..horizon
        };
        search_gain(
            target,
            controller,
            settings,
            half,
            progress,
            &format!("{}: gain at T/2", controller.label),
        )
    });
    let mut out = Vec::new();
    let mut signals = Vec::new();
    for (a, (gain, energy, end, signal)) in full.into_iter().enumerate() {
        signals.extend(signal);
        let gain_half = half.as_ref().map(|h| h[a].0);
        let extrapolated = gain_half.map(|gh| {
            let g2 = (4.0 * gain * gain - gh * gh) / 3.0;
            g2.max(gain * gain).sqrt()
        });
        if let Some(gh) = gain_half
            && gain.is_finite()
            && (gain - gh).abs() > 0.01 * gain
        {
            notes.push(format!(
                    "gain at r = {:.4}: {gain:.4} at T = {} s against {gh:.4} at T/2 (more than 1%): the extrapolation in T is the better estimate",
                    settings.amplitudes[a],
                    horizon.time()
                ));
        }
        if end == RowEnd::Budget {
            notes.push(format!(
                "gain at r = {:.4}: the ascent had not converged in {} evaluations (raise --steps)",
                settings.amplitudes[a], settings.ascent.steps
            ));
        }
        let best = extrapolated.unwrap_or(gain);
        out.push(GainAudit {
            amplitude: settings.amplitudes[a],
            gain,
            gain_half_horizon: gain_half,
            gain_extrapolated: extrapolated,
            energy,
            search: end_name(end),
            attains_gamma: best < gamma,
        });
    }
    Ok((out, signals))
}
