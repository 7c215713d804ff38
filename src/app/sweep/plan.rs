//! `tpi sweep plan`: what a scheduler needs instead of running. Each point
//! is one command, `tpi sweep point FILE i --out FOLDER`, that any runner can
//! start on any machine sharing the folder: a plain list (GNU parallel,
//! xargs, a cluster's own tool) or a Slurm job array whose task `i` runs
//! point `i`, with the wall time and the memory a cluster requires of a job
//! ([`Resources`]).

use std::path::Path;

use super::Sweep;
use crate::app::bench::iteration_flops;
use crate::foundation::error::{Error, Result};
use crate::trainer::memory;

/// What `--emit` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Emit {
    /// One command per line.
    List,
    /// A Slurm job-array script.
    Slurm,
}

/// Quote `text` for a POSIX shell.
fn quote(text: &str) -> String {
    let plain = text
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,%".contains(c));
    match plain && !text.is_empty() {
        true => text.to_string(),
        false => format!("'{}'", text.replace('\'', r"'\''")),
    }
}

/// The command that runs point `index` (a number, or the shell word that
/// gives one); `tpi` is the binary to call.
pub fn point_command(
    tpi: &Path,
    sweep: &Path,
    index: &str,
    out: &Path,
    threads: Option<usize>,
) -> String {
    let threads = threads.map_or(String::new(), |t| format!(" --threads {t}"));
    format!(
        "{} sweep point {} {index} --out {} --quiet{threads}",
        quote(&tpi.display().to_string()),
        quote(&sweep.display().to_string()),
        quote(&out.display().to_string())
    )
}

/// Threads per point of a Slurm task where `--threads` is not given.
pub const DEFAULT_CPUS: usize = 2;

/// Matrix-product rate assumed of one cluster core (FLOP/s): a quarter of
/// what this machine's cores reach on the fused layers (docs/performance.md:
/// 196 GFLOP/s on two), since a cluster's cores may be older and a task
/// that runs past its time limit is killed.
const FLOPS_PER_CPU: f64 = 25e9;
/// Per iteration besides the products (the agents' step, the plant, the
/// optimisers' bookkeeping): ten times the aircraft's whole 0.1 ms.
const ITERATION_OVERHEAD_S: f64 = 1e-3;
/// The start, the value checks and the end of a training.
const START_S: f64 = 300.0;
/// `[after]`'s evaluations: the tracking and robustness runs, an audit.
const AFTER_S: f64 = 300.0;
const AUDIT_S: f64 = 1200.0;
/// The estimate is doubled: Slurm kills a task at its limit, a resumed
/// task loses only what came after its last checkpoint.
const TIME_MARGIN: f64 = 2.0;
/// The memory estimate (docs/design.md, "The memory estimate") is a little above the
/// measured peaks; the evaluations and the process add to it.
const MEMORY_MARGIN: f64 = 1.5;
const MIN_MEMORY_MIB: f64 = 1024.0;

/// What a Slurm task asks for: its wall time (`--time`) and memory
/// (`--mem`), as Slurm writes them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resources {
    /// `D-HH:MM:SS` or `HH:MM:SS`.
    pub time: String,
    /// Mebibytes, `NNNM`.
    pub mem: String,
}

impl Resources {
    /// The estimate for the sweep's longest and largest point on `cpus`
    /// threads: the time from the stated model of an iteration (the
    /// iteration's matrix products, [`iteration_flops`], at
    /// [`FLOPS_PER_CPU`] per thread, plus an overhead), with the start and
    /// the `[after]` evaluations, doubled; the memory from
    /// [`memory::estimate`], with a margin. `time` and `mem` (`--time`,
    /// `--mem`) replace either.
    pub fn estimate(
        sweep: &Sweep,
        cpus: usize,
        time: Option<&str>,
        mem: Option<&str>,
    ) -> Result<Self> {
        let after = &sweep.after;
        let evaluations = match (
            after.eval.is_empty() && after.robustness.is_none(),
            &after.audit,
        ) {
            (true, None) => 0.0,
            (false, None) => AFTER_S,
            (_, Some(_)) => AFTER_S + AUDIT_S,
        };
        let seconds = sweep
            .points
            .iter()
            .map(|p| {
                let e = &p.experiment;
                let per_iteration =
                    iteration_flops(e) / (FLOPS_PER_CPU * cpus as f64) + ITERATION_OVERHEAD_S;
                START_S + evaluations + per_iteration * e.iterations as f64
            })
            .fold(0.0, f64::max);
        let bytes = sweep
            .points
            .iter()
            .map(|p| memory::estimate(&p.experiment).bytes)
            .fold(0.0, f64::max);
        let mib = (MEMORY_MARGIN * bytes / (1024.0 * 1024.0)).max(MIN_MEMORY_MIB);
        Ok(Self {
            time: match time {
                Some(t) => slurm_time(t)?,
                None => duration((TIME_MARGIN * seconds / 60.0).ceil() as u64 * 60),
            },
            mem: match mem {
                Some(m) => slurm_memory(m)?,
                None => format!("{}M", mib.ceil() as u64),
            },
        })
    }
}

/// Seconds as Slurm's `HH:MM:SS`, or `D-HH:MM:SS` from a day.
fn duration(seconds: u64) -> String {
    let (days, rest) = (seconds / 86_400, seconds % 86_400);
    let hms = format!(
        "{:02}:{:02}:{:02}",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    );
    match days {
        0 => hms,
        d => format!("{d}-{hms}"),
    }
}

/// `--time` as given, if it is one of Slurm's forms: minutes, `MM:SS`,
/// `HH:MM:SS`, `D-HH`, `D-HH:MM` or `D-HH:MM:SS`.
fn slurm_time(text: &str) -> Result<String> {
    let (days, clock) = match text.split_once('-') {
        Some((d, c)) => (Some(d), c),
        None => (None, text),
    };
    let numbers = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let parts: Vec<&str> = clock.split(':').collect();
    let valid = days.is_none_or(numbers) && parts.len() <= 3 && parts.iter().all(|p| numbers(p));
    match valid {
        true => Ok(text.to_string()),
        false => Err(Error::input(format!(
            "--time `{text}`: expected a Slurm time limit (minutes, HH:MM:SS or D-HH:MM:SS)"
        ))),
    }
}

/// `--mem` as given, if it is a whole number with an optional unit (`K`,
/// `M`, `G`, `T`).
fn slurm_memory(text: &str) -> Result<String> {
    let digits = text.trim_end_matches(['K', 'M', 'G', 'T']);
    let valid = !digits.is_empty()
        && digits.bytes().all(|b| b.is_ascii_digit())
        && text.len() - digits.len() <= 1;
    match valid {
        true => Ok(text.to_string()),
        false => Err(Error::input(format!(
            "--mem `{text}`: expected a whole number with an optional unit K, M, G or T (e.g. 4G)"
        ))),
    }
}

/// The plan: `list` (a command per point, one per line) or a Slurm script
/// asking for `resources`, with the paths as given (the command line makes
/// them absolute).
pub fn emit(
    sweep: &Sweep,
    emit: Emit,
    (tpi, out): (&Path, &Path),
    threads: Option<usize>,
    resources: &Resources,
) -> String {
    let n = sweep.points.len();
    match emit {
        Emit::List => (0..n)
            .map(|i| point_command(tpi, &sweep.file, &i.to_string(), out, threads) + "\n")
            .collect(),
        Emit::Slurm => {
            let cpus = threads.unwrap_or(DEFAULT_CPUS);
            let task = "\"$SLURM_ARRAY_TASK_ID\"";
            let command = point_command(tpi, &sweep.file, task, out, Some(cpus));
            let logs = out.join("slurm-%A_%a.out").display().to_string();
            format!(
                "#!/bin/bash\n\
                 # tpi sweep `{name}`: {n} points, task i runs point i (tpi sweep plan).\n\
                 # Submit with: sbatch THIS_FILE. A task that finds its point finished\n\
                 # exits at once; one that finds a checkpoint resumes it. --time and\n\
                 # --mem are tpi's estimate for the longest and largest point\n\
                 # (tpi sweep plan --time, --mem to give them).\n\
                 #SBATCH --job-name=tpi-{name}\n\
                 #SBATCH --array=0-{last}\n\
                 #SBATCH --cpus-per-task={cpus}\n\
                 #SBATCH --time={time}\n\
                 #SBATCH --mem={mem}\n\
                 #SBATCH --output={logs}\n\
                 set -euo pipefail\n\
                 {command}\n",
                name = sweep.name,
                last = n.saturating_sub(1),
                logs = quote(&logs),
                time = resources.time,
                mem = resources.mem,
            )
        }
    }
}
