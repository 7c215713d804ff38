//! Benchmarks of the training loop, for `tpi bench` and `cargo bench`: the
//! time of an iteration and of its phases, and the achieved rate of the
//! iteration's matrix products against one product of the layer's shape
//! timed on the same backend in the same process.

use std::time::Instant;

use burn::tensor::Tensor;
use serde::Serialize;

use crate::approximator::MlpConfig;
use crate::experiment::Experiment;
use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::error::Result;
use crate::foundation::parallel::in_pool;
use crate::iteration::optimizer::Network;
use crate::trainer::{IterationReport, Observer, Trainer};

/// Timing of paper-scale iterations.
#[derive(Debug, Clone, Serialize)]
pub struct IterationBench {
    /// Experiment name.
    pub experiment: String,
    /// Backend and precision, as in the experiment.
    pub backend: String,
    /// Float precision.
    pub precision: String,
    /// Untimed iterations first.
    pub warmup: usize,
    /// Timed iterations.
    pub iterations: usize,
    /// Median milliseconds per iteration.
    pub median_ms: f64,
    /// Fastest iteration.
    pub min_ms: f64,
    /// Slowest iteration.
    pub max_ms: f64,
    /// Median of each phase: agents' step, value phase, policy phase.
    pub phase_median_ms: [f64; 3],
    /// Matrix-product work of one iteration (model count, see `iteration_flops`), GFLOP.
    pub model_gflop: f64,
    /// `model_gflop` over the median time.
    pub achieved_gflops: f64,
    /// Shape `[m, k, n]` of the reference product.
    pub gemm_shape: [usize; 3],
    /// Best rate of the reference product on the same backend.
    pub gemm_gflops: f64,
    /// `achieved_gflops / gemm_gflops`.
    pub fraction_of_gemm: f64,
    /// Median milliseconds of one forward and backward of the plant's `F`
    /// and `l` on the rows ([`plant_ms`]).
    pub plant_ms: f64,
}

/// Timing of a whole run (for the aircraft).
#[derive(Debug, Clone, Serialize)]
pub struct RunBench {
    /// Experiment name.
    pub experiment: String,
    /// Iterations run.
    pub iterations: usize,
    /// Wall time of all of them.
    pub run_seconds: f64,
    /// Median milliseconds per iteration.
    pub median_ms: f64,
}

/// The median of per-iteration times (the upper one of an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `warmup` untimed then `iterations` timed iterations of a fresh run on
/// `compute` (the experiment's backend and precision, fused or plain).
pub fn iterations(
    experiment: &Experiment,
    compute: &Compute,
    warmup: usize,
    iterations: usize,
) -> Result<IterationBench> {
    let mut trainer = Trainer::with_compute(experiment, compute.clone())?;
    let width = widest_hidden(experiment);
    let n = experiment.rows();
    trainer.run(warmup, None, None, &mut ())?;
    let mut reports = Reports::default();
    trainer.run(warmup + iterations, None, None, &mut reports)?;
    let reports = reports.0;
    // The reference product runs in a pool like the training loop's, under
    // the same threading as the iterations.
    let gemm_gflops = in_pool(experiment.backend, || gemm_rate(compute, n, width, width));
    let plant_ms = in_pool(experiment.backend, || plant_ms(&trainer, compute, n));
    let totals: Vec<f64> = reports.iter().map(|r| r.milliseconds).collect();
    let phase = |i: usize| median(reports.iter().map(|r| r.phase_milliseconds[i]).collect());
    let median_ms = median(totals.clone());
    let model_gflop = iteration_flops(experiment) / 1e9;
    let achieved_gflops = model_gflop / (median_ms / 1e3);
    Ok(IterationBench {
        experiment: experiment.name.clone(),
        backend: format!("{:?}", experiment.backend).to_lowercase(),
        precision: format!("{:?}", experiment.precision).to_lowercase(),
        warmup,
        iterations,
        median_ms,
        min_ms: totals.iter().copied().fold(f64::INFINITY, f64::min),
        max_ms: totals.iter().copied().fold(0.0, f64::max),
        phase_median_ms: [phase(0), phase(1), phase(2)],
        model_gflop,
        achieved_gflops,
        gemm_shape: [n, width, width],
        gemm_gflops,
        fraction_of_gemm: achieved_gflops / gemm_gflops,
        plant_ms,
    })
}

/// A whole run of the experiment's iterations.
pub fn run(experiment: &Experiment) -> Result<RunBench> {
    let mut trainer = Trainer::new(experiment)?;
    let start = Instant::now();
    let mut reports = Reports::default();
    trainer.run(experiment.iterations, None, None, &mut reports)?;
    let reports = reports.0;
    Ok(RunBench {
        experiment: experiment.name.clone(),
        iterations: experiment.iterations,
        run_seconds: start.elapsed().as_secs_f64(),
        median_ms: median(reports.iter().map(|r| r.milliseconds).collect()),
    })
}

/// The reports of every iteration of a run.
#[derive(Default)]
struct Reports(Vec<IterationReport>);

impl Observer for Reports {
    fn iteration(&mut self, _: &Trainer, report: &IterationReport) -> Result<()> {
        self.0.push(report.clone());
        Ok(())
    }
}

/// Whether an experiment trains a network (what the GFLOP/s accounting
/// covers): its value, its policy, or TPI's disturbance (the blended value
/// beside a disturbance network counts).
pub fn has_networks(experiment: &Experiment) -> bool {
    !networks(experiment).is_empty()
}

/// The MLPs an iteration trains, each with its outputs and its passes per
/// iteration ([`iteration_flops`]).
fn networks(experiment: &Experiment) -> Vec<(&MlpConfig, usize, f64)> {
    experiment
        .mlp_networks()
        .into_iter()
        .map(|(network, m, outputs)| {
            let passes = match network {
                Network::Value => 8.0,
                Network::Policy | Network::Disturbance => 4.0,
            };
            (m, outputs, passes)
        })
        .collect()
}

fn widest_hidden(experiment: &Experiment) -> usize {
    networks(experiment)
        .iter()
        .flat_map(|(m, _, _)| m.hidden.iter().copied())
        .max()
        .unwrap_or(1)
}

/// FLOPs of one pass of an MLP over the batch: `sum 2 N w_i w_{i+1}`.
fn pass_flops(mlp: &MlpConfig, inputs: usize, outputs: usize, batch: usize) -> f64 {
    let mut widths = vec![inputs];
    widths.extend(&mlp.hidden);
    widths.push(outputs);
    widths
        .windows(2)
        .map(|w| 2.0 * (batch * w[0] * w[1]) as f64)
        .sum()
}

/// Matrix-product FLOPs of one iteration, counted in passes over each network:
/// policy and disturbance 4 each (the agents' step, the shared forward, and
/// its backward of two products per layer); the value 8 (the forward with
/// tangent, two products per layer, its backward, four, and the input gradient
/// for the policy phase, two). A mirror doubles the rows. Element-wise work
/// is not counted.
pub fn iteration_flops(experiment: &Experiment) -> f64 {
    let (n, inputs) = (experiment.rows(), experiment.plant.dims().n);
    networks(experiment)
        .iter()
        .map(|(m, outputs, passes)| passes * pass_flops(m, inputs, *outputs, n))
        .sum()
}

/// Milliseconds of one forward and backward of the plant's `F` and `l` on
/// `rows` states of the trainer's state set, as the policy phase runs them
/// (the agents' step and the value phase run one more forward each): the
/// median of 20 after 3 warm-ups.
pub fn plant_ms(trainer: &Trainer, compute: &Compute, rows: usize) -> f64 {
    let dims = trainer.plant().dims();
    let states = trainer.state_set().states();
    let copies = rows.div_ceil(states.dims()[0]).max(1);
    let x = Tensor::cat(vec![states; copies], 0).narrow(0, 0, rows);
    let small = |cols: usize| compute.tensor(vec![0.01; rows * cols], rows, cols);
    let (u, w) = (small(dims.m), small(dims.q));
    let mut times = Vec::new();
    for rep in 0..23 {
        let start = Instant::now();
        let (u, w) = (
            u.clone().autodiff().require_grad(),
            w.clone().autodiff().require_grad(),
        );
        let (f, l) = trainer.plant().terms(x.clone(), u.clone(), w);
        let grads = (f.sum() + l.sum()).backward();
        let _ = u.grad(&grads).map(|g| to_vec(g.slice([0..1, 0..1])));
        if rep >= 3 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    median(times)
}

/// GFLOP/s of an `[m, k] x [k, n]` product: the best of 40 after 3 warm-ups
/// (what the backend's product can do here; a median swings with the load of
/// a shared machine more than the iteration's does).
pub fn gemm_rate(compute: &Compute, m: usize, k: usize, n: usize) -> f64 {
    let a: Tensor<2> = compute.tensor((0..m * k).map(|i| (i % 7) as f64 * 0.1).collect(), m, k);
    let b: Tensor<2> = compute.tensor((0..k * n).map(|i| (i % 5) as f64 * 0.1).collect(), k, n);
    let mut times = Vec::new();
    for rep in 0..43 {
        let start = Instant::now();
        let c = a.clone().matmul(b.clone());
        // Read one value back so the product is really computed.
        let _ = to_vec(c.slice([0..1, 0..1]));
        if rep >= 3 {
            times.push(start.elapsed().as_secs_f64());
        }
    }
    let best = times.into_iter().fold(f64::INFINITY, f64::min);
    2.0 * (m * k * n) as f64 / best / 1e9
}
