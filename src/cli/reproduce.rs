//! `tpi reproduce`: the paper's comparisons in one command (see
//! [`crate::app::reproduce`]), with a progress bar.

use std::path::PathBuf;

use clap::Args;

use super::sweep::{Progress, local_settings};
use crate::app::reproduce::{Options, Which, prepare, reproduce};
use crate::evaluation::audit::AuditChoices;
use crate::evaluation::robustness::parse_range;
use crate::foundation::error::Result;

/// Arguments of `tpi reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// The comparison to reproduce.
    #[arg(value_enum)]
    which: Which,
    /// Seeds, comma-separated: one pair of runs (one run for the aircraft) per seed; with
    /// several, each seed gets a folder `seed<S>` and the report gives the per-seed
    /// robustness ranges with their mean and spread.
    #[arg(long, alias = "seed", value_delimiter = ',', default_value = "0")]
    seeds: Vec<u64>,
    /// Disturbance attenuation level gamma of every run (default: the experiment's; the
    /// value prior's P is solved again for it).
    #[arg(long)]
    gamma: Option<f64>,
    /// Iterations (default: the experiment's, 5000).
    #[arg(long)]
    iterations: Option<usize>,
    /// Slopes of the robustness sweep, `first:last:step` in degrees.
    #[arg(long, default_value = "-10:10:1", allow_hyphen_values = true)]
    slopes_deg: String,
    /// Starts of each vehicle audit (`tpi audit`'s default 64).
    #[arg(long)]
    audit_starts: Option<usize>,
    /// Evaluations per ascent of each vehicle audit (`tpi audit`'s default 30).
    #[arg(long)]
    audit_steps: Option<usize>,
    /// Horizon of each vehicle audit in seconds (`tpi audit`'s default 10).
    #[arg(long, value_parser = positive_seconds)]
    audit_horizon: Option<f64>,
    /// Step (s) of every vehicle evaluation: the tracking run, the slope
    /// sweep and the audit, each checked at half of it (default: each
    /// controller's faithful step, as `tpi eval` and `tpi audit` pick it).
    #[arg(long, value_parser = positive_seconds)]
    dt: Option<f64>,
    /// Report folder (default `checkpoints/reproduce-<which>[-gamma<G>]-seed<seeds>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Trainings run at once (each a `tpi sweep point` process).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Threads per training (default: this machine's cores / JOBS, at least 1).
    #[arg(long)]
    threads: Option<usize>,
}

/// Run and say where the report is.
pub fn run(args: ReproduceArgs) -> Result<()> {
    let name = args.which.experiment();
    let gamma = args.gamma.map_or(String::new(), |g| format!("-gamma{g}"));
    let seeds: Vec<String> = args.seeds.iter().map(u64::to_string).collect();
    let folder = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "checkpoints/reproduce-{name}{gamma}-seed{}",
            seeds.join(",")
        ))
    });
    let options = Options {
        which: args.which,
        seeds: args.seeds.clone(),
        gamma: args.gamma,
        iterations: args.iterations,
        slopes_deg: parse_range(&args.slopes_deg, "--slopes-deg")?,
        audit: AuditChoices {
            starts: args.audit_starts,
            steps: args.audit_steps,
            horizon: args.audit_horizon,
            dt: args.dt,
        },
        folder,
        local: local_settings(args.jobs, args.threads)?,
    };
    let runs = match args.which {
        Which::Vehicle => "TPI and DGPI, ",
        Which::Aircraft => "",
    };
    eprintln!(
        "training `{name}` for seeds {} ({runs}{}; finished runs are kept) in {}",
        seeds.join(","),
        options.local,
        options.folder.display()
    );
    let stop = super::stop_on_ctrl_c();
    let sweep = prepare(&options)?;
    let mut progress = Progress::new(&sweep, &options.folder);
    let report = reproduce(&options, &sweep, stop, &mut progress);
    progress.bar.finish_and_clear();
    println!("report: {}", report?.display());
    Ok(())
}

/// A horizon in seconds: finite and positive.
fn positive_seconds(text: &str) -> std::result::Result<f64, String> {
    match text.parse::<f64>() {
        Ok(t) if t.is_finite() && t > 0.0 => Ok(t),
        _ => Err(format!(
            "`{text}`: expected a horizon in seconds above 0, e.g. 10"
        )),
    }
}
