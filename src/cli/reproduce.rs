//! `tpi reproduce`: the paper's comparisons in one command (see
//! [`crate::reproduce`]), with a progress bar.

use std::path::PathBuf;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::robustness::parse_range;
use crate::error::Result;
use crate::reproduce::{Options, Which, reproduce};
use crate::trainer::{IterationReport, Observer, Trainer};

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
    /// Report folder (default `checkpoints/reproduce-<which>[-gamma<G>]-seed<seeds>`).
    #[arg(long)]
    out: Option<PathBuf>,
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
        slopes_deg: parse_range(&args.slopes_deg)?,
        audit: (args.audit_starts, args.audit_steps),
        folder,
    };
    let runs = match args.which {
        Which::Vehicle => "TPI then DGPI, ",
        Which::Aircraft => "",
    };
    eprintln!(
        "training `{name}` for seeds {} ({runs}one run after the other; finished runs are kept) in {}",
        seeds.join(","),
        options.folder.display()
    );
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:30} {pos}/{len} iterations  ETA {eta}")
            .expect("valid template"),
    );
    let report = reproduce(&options, &mut RunProgress(bar.clone()));
    bar.finish_and_clear();
    println!("report: {}", report?.display());
    Ok(())
}

/// The progress bar of the run being trained.
struct RunProgress(ProgressBar);

impl Observer for RunProgress {
    fn iteration(&mut self, trainer: &Trainer, report: &IterationReport) -> Result<()> {
        let experiment = trainer.experiment();
        if self.0.length() != Some(experiment.iterations as u64) || report.iteration == 1 {
            self.0.set_length(experiment.iterations as u64);
            self.0
                .set_message(format!("{} seed {}", experiment.name, experiment.seed));
        }
        self.0.set_position(report.iteration as u64);
        Ok(())
    }
}
