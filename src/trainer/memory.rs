//! The memory a run needs, estimated from the experiment before anything is
//! allocated, so that a state set too large for the machine is refused in one
//! line instead of swapping for minutes (docs/design.md, "The memory estimate").
//!
//! The estimate counts floats per row of the state set (an agent, twice with
//! a mirror): at an iteration's peak (the value phase's forward with tangent,
//! its backward, and the policies' graphs) each hidden unit of each trained
//! network keeps about 3, and the plant's signals (states, controls,
//! disturbances, their terms and the state set's bounds) about 16 each,
//! a little above the measured peaks (docs/performance.md, "Measurements
//! behind the code's choices").

use crate::experiment::Experiment;
use crate::foundation::compute::Precision;
use crate::foundation::error::{Error, Result};

/// Floats kept per row for each hidden unit of each trained network.
const PER_HIDDEN_UNIT: f64 = 3.0;
/// Floats kept per row for each state, control and disturbance.
const PER_SIGNAL: f64 = 16.0;
/// The process without its state set: code, allocator, plant, optimisers'
/// bookkeeping, well above what it measures (docs/performance.md,
/// "Measurements behind the code's choices"); the networks' weights are
/// added.
const BASE_BYTES: f64 = 64.0 * 1024.0 * 1024.0;

/// What a run is estimated to need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Bytes in all.
    pub bytes: f64,
    /// Bytes per agent.
    pub per_agent: f64,
}

/// The memory estimate of a validated experiment.
pub fn estimate(experiment: &Experiment) -> Estimate {
    let dims = experiment.plant.dims();
    let networks = experiment.mlp_networks();
    let hidden: usize = networks
        .iter()
        .map(|(_, m, _)| m.hidden.iter().sum::<usize>())
        .sum();
    let rows_per_agent = (experiment.rows() / experiment.state_set.agents) as f64;
    let float = match experiment.precision {
        Precision::F32 => 4.0,
        Precision::F64 => 8.0,
    };
    let per_row = PER_HIDDEN_UNIT * hidden as f64 + PER_SIGNAL * (dims.n + dims.m + dims.q) as f64;
    let per_agent = rows_per_agent * per_row * float;
    // Weights, Adam's two moments and a gradient: four copies of each.
    let weights: usize = networks
        .iter()
        .map(|(_, m, outputs)| {
            let mut widths = vec![dims.n];
            widths.extend(&m.hidden);
            widths.push(*outputs);
            widths.windows(2).map(|w| (w[0] + 1) * w[1]).sum::<usize>()
        })
        .sum();
    Estimate {
        bytes: BASE_BYTES
            + 4.0 * float * weights as f64
            + per_agent * experiment.state_set.agents as f64,
        per_agent,
    }
}

/// Memory this machine has available now (`MemAvailable` of
/// `/proc/meminfo`); `None` where the system does not say (then nothing is
/// refused).
pub fn available() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// An error naming `state_set.agents` (`--agents`) when the estimate exceeds
/// `available` bytes.
pub fn check(experiment: &Experiment, available: Option<f64>) -> Result<()> {
    let (Some(available), need) = (available, estimate(experiment)) else {
        return Ok(());
    };
    if need.bytes <= available {
        return Ok(());
    }
    let fit = ((available - (need.bytes - need.per_agent * experiment.state_set.agents as f64))
        / need.per_agent)
        .max(0.0);
    Err(Error::input(format!(
        "state_set.agents (--agents) = {}: the run would need about {} of memory ({} per agent: \
         activations, tangents and gradients at an iteration's peak), and {} is available; \
         about {} agents fit",
        experiment.state_set.agents,
        bytes(need.bytes),
        bytes(need.per_agent),
        bytes(available),
        fit.floor() as u64
    )))
}

/// Bytes in binary units, one decimal.
fn bytes(b: f64) -> String {
    let units = ["KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    if b < 1024.0 {
        return format!("{b} B");
    }
    let mut value = b / 1024.0;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < units.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", units[unit])
}
