//! Gradient ascent on the disturbance signal through the rollout
//! (docs/design.md, "The audit: the controller against its worst disturbance").
//! Rows of the batch (starts, amplitudes, restarts) are independent problems:
//! each keeps its own step size, grown after an accepted step and cut after a
//! rejected one, so no row waits for another's scale. The step is taken along
//! the L2 gradient (the gradient per step divided by `dt`), with size `alpha /
//! (2 gamma^2)` at first: the Newton step of the `-gamma^2 |w|^2` term alone,
//! so a step means the same at any `dt`.

use burn::tensor::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::parallel::map_tasks;
use crate::iteration::closed_loop::{Disturbance, Horizon, Law, rollout, step, zero_disturbance};
use crate::problem::plant::Plant;

/// What a search maximises per row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// `J = int [c - gamma^2 |w|^2] dt`, `w` within its bound.
    Cost,
    /// `int c dt` with `int |w|^2 dt = r^2` (the gain's numerator).
    Gain,
}

/// The closed loop, its batch of starts and the horizon: what is searched.
pub struct Problem<'a> {
    /// The plant.
    pub plant: &'a dyn Plant,
    /// The controller.
    pub law: &'a Law,
    /// Where tensors live.
    pub compute: &'a Compute,
    /// Starts, `[B, n]` row-major.
    pub x0: Vec<f64>,
    /// Rows `B`.
    pub rows: usize,
    /// The horizon.
    pub horizon: Horizon,
    /// `gamma^2`.
    pub gamma_sq: f64,
}

/// One evaluation of a batch of signals: per row `J`, `int c dt`,
/// `int |w|^2 dt`, and the gradient of the objective (the signal's layout).
pub struct Evaluation {
    /// `J` per row.
    pub j: Vec<f64>,
    /// `int c dt` per row.
    pub cost: Vec<f64>,
    /// `int |w|^2 dt` per row.
    pub energy: Vec<f64>,
    /// `d objective / d w`, row-major `[B][steps][q]`.
    pub gradient: Vec<f64>,
}

impl Problem<'_> {
    /// `q`, the disturbances per step.
    pub fn q(&self) -> usize {
        self.plant.dims().q
    }

    /// The same problem on `rows` of this batch only (its rows are
    /// independent problems).
    pub fn on_rows(&self, rows: &[usize]) -> Problem<'_> {
        let n = self.plant.dims().n;
        Problem {
            x0: rows
                .iter()
                .flat_map(|r| self.x0[r * n..(r + 1) * n].iter().copied())
                .collect(),
            rows: rows.len(),
            ..*self
        }
    }

    /// The starts as a tensor on the autodiff device.
    fn starts(&self) -> Tensor<2> {
        let n = self.plant.dims().n;
        self.compute.tensor_on(
            self.x0.clone(),
            self.rows,
            n,
            &self.compute.autodiff_device(),
        )
    }

    /// Roll out the signals `w` (row-major `[B][steps][q]`) and differentiate
    /// `objective`; a batch of more than [`ROWS_PER_TASK`] rows in tasks of
    /// at most that many, side by side on the pool's threads.
    pub fn evaluate(&self, w: &[f64], objective: Objective) -> Evaluation {
        if self.rows <= ROWS_PER_TASK {
            return self.evaluate_batch(w, objective);
        }
        let per_row = self.horizon.steps * self.q();
        // As few tasks as hold the rows, as even as can be (40 rows: 20
        // and 20, not 32 and 8).
        let count = self.rows.div_ceil(ROWS_PER_TASK);
        let tasks: Vec<Vec<usize>> = (0..count)
            .map(|t| (t * self.rows / count..(t + 1) * self.rows / count).collect())
            .collect();
        let parts = map_tasks(tasks, |_, rows| {
            let span = rows[0] * per_row..(rows[0] + rows.len()) * per_row;
            self.on_rows(&rows).evaluate_batch(&w[span], objective)
        });
        let mut all = Evaluation {
            j: Vec::with_capacity(self.rows),
            cost: Vec::with_capacity(self.rows),
            energy: Vec::with_capacity(self.rows),
            gradient: Vec::with_capacity(w.len()),
        };
        for part in parts {
            all.j.extend(part.j);
            all.cost.extend(part.cost);
            all.energy.extend(part.energy);
            all.gradient.extend(part.gradient);
        }
        all
    }

    /// [`Problem::evaluate`] on the whole batch at once.
    fn evaluate_batch(&self, w: &[f64], objective: Objective) -> Evaluation {
        let (b, k, q) = (self.rows, self.horizon.steps, self.q());
        let time_major = transpose_steps(w, b, k, q);
        let device = self.compute.autodiff_device();
        let signal = |first: usize, len: usize| {
            let values = time_major[first * b * q..(first + len) * b * q].to_vec();
            self.compute.tensor_on(values, len * b, q, &device)
        };
        let slices = |signal: &Tensor<2>, len: usize| -> Vec<Tensor<2>> {
            (0..len)
                .map(|i| signal.clone().narrow(0, i * b, b))
                .collect()
        };
        let x0 = self.starts();
        let zero_w = zero_disturbance(self.plant, &x0);
        // One segment with its graph from `start`, its backward seeded with
        // the costate at its end: its signal's gradient, the costate at its
        // start and its `J` `[B, 1]`.
        let differentiate =
            |first: usize, len: usize, start: Tensor<2>, costate: Option<Tensor<2>>| {
                let leaf = signal(first, len).require_grad();
                let steps = slices(&leaf, len);
                let w = Disturbance::Signal(&steps);
                let (mut end, mut j) = (start.clone(), None::<Tensor<2>>);
                for i in 0..len {
                    let (next, dj) = step(self.plant, self.law, end, &w, i, self.horizon, &zero_w);
                    j = Some(accumulate(j, dj));
                    end = next;
                }
                let j = j.expect("a segment has a step");
                let mut target = j.clone().sum();
                if let Some(lambda) = costate {
                    target = target + (end * lambda).sum();
                }
                let grads = target.backward();
                let gradient = leaf
                    .grad(&grads)
                    .unwrap_or_else(|| self.compute.zeros(len * b, q));
                (gradient, start.grad(&grads), j)
            };
        let (parts, j) = if k <= WHOLE {
            let (gradient, _, j) = differentiate(0, k, x0, None);
            (vec![gradient], to_vec(j))
        } else {
            // A rollout without a graph (see `rollout`: a third cheaper)
            // gives `J` and each segment's start; then segment by segment
            // from the last, each is run again with its graph, seeded with
            // the costate the later segment's backward gave.
            let (j, states) = self.rollout(&Disturbance::Signal(&self.plain_signal(w)));
            let mut costate: Option<Tensor<2>> = None;
            let mut parts = Vec::with_capacity(k.div_ceil(SEGMENT));
            for first in (0..k).step_by(SEGMENT).rev() {
                let start = states[first].clone().autodiff().require_grad();
                let len = SEGMENT.min(k - first);
                let (gradient, at_start, _) = differentiate(first, len, start, costate.take());
                parts.push(gradient);
                costate = at_start;
            }
            parts.reverse();
            (parts, j)
        };
        let mut gradient = transpose_steps_back(&to_vec(Tensor::cat(parts, 0)), b, k, q);
        let dt = self.horizon.dt;
        let per_row = k * q;
        let energy: Vec<f64> = (0..b)
            .map(|row| {
                dt * w[row * per_row..(row + 1) * per_row]
                    .iter()
                    .map(|v| v * v)
                    .sum::<f64>()
            })
            .collect();
        // int c dt = J + gamma^2 int |w|^2 dt, whose gradient adds 2 gamma^2 w dt.
        let cost: Vec<f64> = j
            .iter()
            .zip(&energy)
            .map(|(j, e)| j + self.gamma_sq * e)
            .collect();
        if objective == Objective::Gain {
            for (g, v) in gradient.iter_mut().zip(w) {
                *g += 2.0 * self.gamma_sq * v * dt;
            }
        }
        Evaluation {
            j,
            cost,
            energy,
            gradient,
        }
    }

    /// The states the signals `w` (row-major `[B][steps][q]`) drive, no gradient.
    pub fn states_under(&self, w: &[f64]) -> Vec<Tensor<2>> {
        self.rollout(&Disturbance::Signal(&self.plain_signal(w))).1
    }

    /// `J` per row under the signals `w` (row-major `[B][steps][q]`), no gradient.
    pub fn cost_under(&self, w: &[f64]) -> Vec<f64> {
        self.rollout(&Disturbance::Signal(&self.plain_signal(w))).0
    }

    /// The signals `w` (row-major `[B][steps][q]`) as one `[B, q]` tensor
    /// per step, on the plain device.
    fn plain_signal(&self, w: &[f64]) -> Vec<Tensor<2>> {
        let (b, k, q) = (self.rows, self.horizon.steps, self.q());
        let all = self.compute.tensor(transpose_steps(w, b, k, q), k * b, q);
        (0..k).map(|i| all.clone().narrow(0, i * b, b)).collect()
    }

    /// The rollout under `w` (on the plain device: a trained disturbance
    /// as its `valid()` copy), no gradient: `J` per row and the states
    /// passed, on the plain device: without the autodiff backend's
    /// bookkeeping a rollout costs a third less
    /// (docs/performance.md, "Measurements behind the code's choices").
    pub fn rollout(&self, w: &Disturbance) -> (Vec<f64>, Vec<Tensor<2>>) {
        let x0 = self
            .compute
            .tensor(self.x0.clone(), self.rows, self.plant.dims().n);
        let totals = rollout(self.plant, &self.law.valid(), x0, w, self.horizon);
        (to_vec(totals.j), totals.states)
    }
}

/// Up to this many steps a rollout is differentiated as one graph. burn's
/// backward grows faster than linearly in the graph's size, so a longer
/// rollout is differentiated in segments of [`SEGMENT`] steps, each run a
/// second time with its graph and seeded with the costate `dJ/dx` at its
/// end: one graph of 25 steps lives at a time, for the price of a second
/// forward, which a network's cost makes the dearer part below this length
/// (docs/performance.md, "Measurements behind the code's choices").
const WHOLE: usize = 400;
/// Steps per separately differentiated segment of a long rollout.
const SEGMENT: usize = 25;
/// Most rows per task of an evaluation. Rows are independent problems, so
/// a batch splits into tasks that run side by side. The split depends on
/// the rows alone, not on the thread count, because a product's last bits
/// depend on its rows: so the figures are the same at any thread count.
/// Smaller tasks pay burn's per-operation overhead more often: the
/// vehicle's default greedy audit took 6 min 11 s in tasks of at most 32
/// and 7 min 36 s in tasks of at most 16, paired at two threads
/// (docs/performance.md).
pub const ROWS_PER_TASK: usize = 32;

/// `total + term`, or the term alone for the first.
fn accumulate(total: Option<Tensor<2>>, term: Tensor<2>) -> Tensor<2> {
    match total {
        Some(t) => t + term,
        None => term,
    }
}

/// `[B][steps][q]` to `[steps][B][q]`.
fn transpose_steps(w: &[f64], b: usize, k: usize, q: usize) -> Vec<f64> {
    (0..k)
        .flat_map(|step| (0..b).flat_map(move |row| (0..q).map(move |j| (row * k + step) * q + j)))
        .map(|i| w[i])
        .collect()
}

/// `[steps][B][q]` back to `[B][steps][q]`.
fn transpose_steps_back(w: &[f64], b: usize, k: usize, q: usize) -> Vec<f64> {
    (0..b)
        .flat_map(|row| (0..k).flat_map(move |step| (0..q).map(move |j| (step * b + row) * q + j)))
        .map(|i| w[i])
        .collect()
}

/// Step control and stopping of an ascent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AscentSettings {
    /// Most evaluations (forward and backward) per search.
    pub steps: usize,
    /// A row has converged when an accepted step gains less than this,
    /// relative to its value, twice in a row.
    pub tolerance: f64,
}

/// Where a row's ascent ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowEnd {
    /// Its gains fell below the tolerance.
    Converged,
    /// The step budget ran out while it still gained.
    Budget,
    /// The objective grew without bound (or the states overflowed).
    Unbounded,
}

/// A finished search.
pub struct Ascent {
    /// The best signal per row, `[B][steps][q]`.
    pub w: Vec<f64>,
    /// Its evaluation's objective per row.
    pub value: Vec<f64>,
    /// `J` of the best signal per row.
    pub j: Vec<f64>,
    /// `int |w|^2 dt` of the best signal per row.
    pub energy: Vec<f64>,
    /// How each row ended.
    pub end: Vec<RowEnd>,
    /// Evaluations made.
    pub evaluations: usize,
}

/// Above this the objective counts as unbounded.
const UNBOUNDED: f64 = 1e12;

/// Maximise `objective` from the signals `w`, each row projected by
/// `project(row, signal)` after every step; `observe(step, best)` sees the
/// largest cost so far (of [`Objective::Gain`], the largest gain). Rows whose
/// evaluation is not finite are stopped and marked unbounded.
pub fn ascend(
    problem: &Problem,
    objective: Objective,
    mut w: Vec<f64>,
    project: &dyn Fn(usize, &mut [f64]),
    settings: AscentSettings,
    observe: &mut dyn FnMut(usize, f64),
) -> Ascent {
    let b = problem.rows;
    let per_row = problem.horizon.steps * problem.q();
    for row in 0..b {
        project(row, &mut w[row * per_row..(row + 1) * per_row]);
    }
    let pick = |e: &Evaluation, row: usize| match objective {
        Objective::Cost => e.j[row],
        Objective::Gain => e.cost[row],
    };
    let first = problem.evaluate(&w, objective);
    let mut value: Vec<f64> = (0..b).map(|r| pick(&first, r)).collect();
    let mut j = first.j.clone();
    let mut energy = first.energy.clone();
    let mut gradient = first.gradient;
    let alpha0 = 1.0 / (2.0 * problem.gamma_sq) / problem.horizon.dt;
    let mut alpha = vec![alpha0; b];
    let mut quiet = vec![0usize; b];
    // A start signal whose rollout overflowed is a dead restart: never the best.
    let mut end: Vec<Option<RowEnd>> = vec![None; b];
    for row in 0..b {
        if !value[row].is_finite() {
            (value[row], end[row]) = (f64::NEG_INFINITY, Some(RowEnd::Converged));
        } else if value[row] > UNBOUNDED {
            (value[row], end[row]) = (f64::INFINITY, Some(RowEnd::Unbounded));
        }
    }
    let mut evaluations = 1;
    // What a person watches: the largest cost, or the largest gain
    // `sqrt(int c dt / int |w|^2 dt)` (not the largest `int c dt`, which
    // is the largest amplitude's).
    let best = |value: &[f64], energy: &[f64]| {
        value
            .iter()
            .zip(energy)
            .map(|(v, e)| match objective {
                Objective::Cost => *v,
                Objective::Gain => (v / e).max(0.0).sqrt(),
            })
            .filter(|v| v.is_finite())
            .fold(f64::NEG_INFINITY, f64::max)
    };
    observe(evaluations, best(&value, &energy));
    while evaluations < settings.steps && end.iter().any(Option::is_none) {
        // Only the rows still searching are rolled out: rows are independent
        // problems, and an ended row's search is over.
        let open: Vec<usize> = (0..b).filter(|r| end[*r].is_none()).collect();
        let mut candidate: Vec<f64> = Vec::with_capacity(open.len() * per_row);
        for &row in &open {
            let span = row * per_row..(row + 1) * per_row;
            let first = candidate.len();
            candidate.extend(
                w[span.clone()]
                    .iter()
                    .zip(&gradient[span])
                    .map(|(w, g)| w + alpha[row] * g),
            );
            project(row, &mut candidate[first..]);
        }
        let e = problem.on_rows(&open).evaluate(&candidate, objective);
        evaluations += 1;
        for (i, &row) in open.iter().enumerate() {
            let v = pick(&e, i);
            if v > UNBOUNDED && v.is_finite() {
                end[row] = Some(RowEnd::Unbounded);
                value[row] = f64::INFINITY;
                continue;
            }
            // A candidate whose rollout overflowed (NaN, inf) is rejected like a worse one.
            if v >= value[row] {
                let gain = v - value[row];
                let span = row * per_row..(row + 1) * per_row;
                let own = i * per_row..(i + 1) * per_row;
                w[span.clone()].copy_from_slice(&candidate[own.clone()]);
                gradient[span].copy_from_slice(&e.gradient[own]);
                (value[row], j[row], energy[row]) = (v, e.j[i], e.energy[i]);
                alpha[row] *= 2.0;
                let small = gain <= settings.tolerance * v.abs().max(f64::MIN_POSITIVE);
                quiet[row] = if small { quiet[row] + 1 } else { 0 };
            } else {
                alpha[row] /= 4.0;
                if alpha[row] < alpha0 * 1e-9 {
                    quiet[row] = 2;
                }
            }
            if quiet[row] >= 2 {
                end[row] = Some(RowEnd::Converged);
            }
        }
        observe(evaluations, best(&value, &energy));
    }
    Ascent {
        w,
        value,
        j,
        energy,
        end: end
            .into_iter()
            .map(|e| e.unwrap_or(RowEnd::Budget))
            .collect(),
        evaluations,
    }
}

/// A projection onto the bound `|w_i| <= w_max_i`.
pub(super) fn clip(w_max: &Option<Vec<f64>>, signal: &mut [f64]) {
    if let Some(bound) = w_max {
        for (i, v) in signal.iter_mut().enumerate() {
            let b = bound[i % bound.len()];
            *v = v.clamp(-b, b);
        }
    }
}

/// Random signals `[rows][steps][q]` with entries `N(0, sigma^2)`.
pub(super) fn noise(rows: usize, per_row: usize, sigma: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma).expect("a positive spread");
    (0..rows * per_row)
        .map(|_| normal.sample(&mut rng))
        .collect()
}
