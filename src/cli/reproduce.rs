//! `tpi reproduce`: the paper's comparisons in one command. `vehicle` trains
//! TPI and DGPI with the same seed and settings (one after the other;
//! a run that has checkpoints is resumed, a finished one is kept), runs the
//! tracking evaluation and the robustness sweep, and writes `report.md`;
//! `aircraft` trains the F-16 example and reports the error against `theta*`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::{Args, Parser, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::io::{checkpoint, write_atomic};

/// Which comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// TPI against DGPI on the vehicle with road slopes (paper Figs. 3-5).
    Vehicle,
    /// TPI on the F-16 against the game Riccati answer (paper Fig. 2).
    Aircraft,
}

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
    /// Report folder (default `checkpoints/reproduce-<which>[-gamma<G>]-seed<seeds>`).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A subcommand's arguments parsed as if typed, so reproduce runs exactly what a user would.
#[derive(Debug, Parser)]
struct Sub {
    #[command(subcommand)]
    command: super::Command,
}

fn run_sub(args: &[String]) -> Result<()> {
    let sub = Sub::try_parse_from(std::iter::once("tpi".to_string()).chain(args.iter().cloned()))
        .map_err(|e| {
        Error::input(
            e.to_string()
                .lines()
                .next()
                .unwrap_or("bad arguments")
                .to_string(),
        )
    })?;
    super::dispatch(sub.command)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Train (or resume, or keep) one run in `folder`.
fn train_args(
    experiment: &str,
    folder: &Path,
    seed: u64,
    iterations: usize,
    extra: &[String],
) -> Result<Option<Vec<String>>> {
    let done = if folder.exists() {
        checkpoint::list(folder)?.last().map(|(i, _)| *i)
    } else {
        None
    };
    let mut args: Vec<String> = match done {
        Some(i) if i >= iterations => return Ok(None),
        Some(_) => vec!["train".into(), "--resume".into(), s(folder)],
        None => vec![
            "train".into(),
            "-e".into(),
            experiment.into(),
            "--out".into(),
            s(folder),
            "--seed".into(),
            seed.to_string(),
        ],
    };
    args.extend([
        "--iterations".to_string(),
        iterations.to_string(),
        "--quiet".to_string(),
    ]);
    args.extend(extra.iter().cloned());
    Ok(Some(args))
}

/// Metrics rows written so far in a run folder (for progress).
fn rows(folder: &Path) -> u64 {
    std::fs::read_to_string(folder.join("metrics.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1) as u64)
}

/// The robustness ranges (max - min over the sweep) of one seed's pair,
/// from its `robustness.csv`: TPI's and DGPI's `I_phi` (deg) and `I_y` (m),
/// their worst values (a range says nothing of a controller that fails at
/// every slope), and whether any run of the sweep stopped early.
#[derive(Debug, Clone, Copy)]
struct Ranges {
    tpi: [f64; 2],
    dgpi: [f64; 2],
    worst: [[f64; 2]; 2],
    stopped: bool,
}

fn ranges(folder: &Path) -> Result<Ranges> {
    let path = folder.join("robustness.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let column = |k: usize| -> Vec<f64> {
        rows.iter()
            .filter_map(|r| r.get(k).and_then(|v| v.parse().ok()))
            .collect()
    };
    let max = |k: usize| column(k).into_iter().fold(f64::MIN, f64::max);
    let range = |k: usize| max(k) - column(k).into_iter().fold(f64::MAX, f64::min);
    Ok(Ranges {
        tpi: [range(1), range(2)],
        dgpi: [range(3), range(4)],
        worst: [[max(1), max(2)], [max(3), max(4)]],
        stopped: rows
            .iter()
            .any(|r| r.get(5..7).is_some_and(|s| s.iter().any(|v| !v.is_empty()))),
    })
}

/// `mean +- sample standard deviation`.
fn spread(values: &[f64]) -> String {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0).max(1.0);
    format!("{mean:.4} +- {:.4}", var.sqrt())
}

/// The per-seed table and its mean and spread.
fn seeds_report(seeds: &[u64], ranges: &[Ranges]) -> String {
    let [paper_phi, paper_y] = super::robustness::PAPER_RANGES;
    let mut report = String::from(
        "## Robustness ranges per seed (max - min over the sweep)\n\n\
         | seed | TPI I_phi [deg] | DGPI I_phi [deg] | TPI I_y [m] | DGPI I_y [m] | TPI below DGPI (I_phi, I_y) | worst I_phi, I_y: TPI; DGPI |\n|---|---|---|---|---|---|---|\n",
    );
    for (seed, r) in seeds.iter().zip(ranges) {
        report.push_str(&format!(
            "| [{seed}](seed{seed}/report.md) | {:.4} | {:.4} | {:.4} | {:.4} | {}, {}{} | {:.2} deg, {:.3} m; {:.2} deg, {:.3} m |\n",
            r.tpi[0],
            r.dgpi[0],
            r.tpi[1],
            r.dgpi[1],
            if r.tpi[0] < r.dgpi[0] { "yes" } else { "no" },
            if r.tpi[1] < r.dgpi[1] { "yes" } else { "no" },
            if r.stopped {
                " (a run stopped early)"
            } else {
                ""
            },
            r.worst[0][0],
            r.worst[0][1],
            r.worst[1][0],
            r.worst[1][1],
        ));
    }
    let of = |f: fn(&Ranges) -> f64| spread(&ranges.iter().map(f).collect::<Vec<_>>());
    report.push_str(&format!(
        "| mean +- std | {} | {} | {} | {} | | |\n| paper | {} | {} | {} | {} | | |\n",
        of(|r| r.tpi[0]),
        of(|r| r.dgpi[0]),
        of(|r| r.tpi[1]),
        of(|r| r.dgpi[1]),
        paper_phi[0],
        paper_phi[1],
        paper_y[0],
        paper_y[1],
    ));
    report
}

/// Run and report.
pub fn run(args: ReproduceArgs) -> Result<()> {
    let name = match args.which {
        Which::Vehicle => "vehicle",
        Which::Aircraft => "aircraft",
    };
    let gamma = args.gamma.map_or(String::new(), |g| format!("-gamma{g}"));
    let seeds = args
        .seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let folder = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!("checkpoints/reproduce-{name}{gamma}-seed{seeds}"))
    });
    if let [seed] = args.seeds[..] {
        return run_seed(&args, name, seed, &folder);
    }
    let ranges = args
        .seeds
        .iter()
        .map(|&seed| {
            let seed_folder = folder.join(format!("seed{seed}"));
            run_seed(&args, name, seed, &seed_folder)?;
            match args.which {
                Which::Vehicle => ranges(&seed_folder).map(Some),
                Which::Aircraft => Ok(None),
            }
        })
        .collect::<Result<Vec<_>>>()?;
    let mut report = format!(
        "# tpi reproduce {name} (seeds {seeds})\n\nCommand: `tpi reproduce {name} --seeds {seeds}{}{}`; each seed's report is in its folder.\n\n",
        args.gamma
            .map_or(String::new(), |g| format!(" --gamma {g}")),
        args.iterations
            .map_or(String::new(), |i| format!(" --iterations {i}")),
    );
    if let Some(ranges) = ranges.into_iter().collect::<Option<Vec<_>>>() {
        report.push_str(&seeds_report(&args.seeds, &ranges));
    }
    write_atomic(&folder.join("report.md"), report.as_bytes())?;
    println!("report: {}", folder.join("report.md").display());
    Ok(())
}

/// Train, evaluate and report one seed in `folder`.
fn run_seed(args: &ReproduceArgs, name: &str, seed: u64, folder: &Path) -> Result<()> {
    let experiment = Experiment::load(name)?;
    let iterations = args.iterations.unwrap_or(experiment.iterations);
    let folder = folder.to_path_buf();
    std::fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    let start = Instant::now();
    let runs: Vec<(PathBuf, Vec<String>)> = match args.which {
        Which::Vehicle => vec![
            (folder.join("tpi"), vec!["--algorithm".into(), "tpi".into()]),
            (
                folder.join("dgpi"),
                vec!["--algorithm".into(), "dgpi".into()],
            ),
        ],
        Which::Aircraft => vec![(folder.join("aircraft"), vec![])],
    };
    let gamma = args.gamma.map(|g| g.to_string());
    let runs: Vec<(PathBuf, Vec<String>)> = runs
        .into_iter()
        .map(|(dir, mut extra)| {
            if let Some(g) = &gamma {
                extra.extend(["--gamma".to_string(), g.clone()]);
            }
            (dir, extra)
        })
        .collect();
    let jobs: Vec<(PathBuf, Vec<String>)> = runs
        .iter()
        .map(|(dir, extra)| {
            Ok(train_args(name, dir, seed, iterations, extra)?.map(|a| (dir.clone(), a)))
        })
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    if !jobs.is_empty() {
        eprintln!(
            "training {} run(s) of `{name}`, one after the other, in {}",
            jobs.len(),
            folder.display()
        );
        let total = (jobs.len() * iterations) as u64;
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} iterations (all runs)  ETA {eta}")
                .expect("valid template"),
        );
        // One run at a time, each on every core (its training loop's pool
        // takes them all); a thread keeps the bar moving from the runs' metrics.
        let done = AtomicBool::new(false);
        let outcomes: Vec<Result<()>> = std::thread::scope(|scope| {
            scope.spawn(|| {
                while !done.load(Ordering::Relaxed) {
                    bar.set_position(
                        jobs.iter()
                            .map(|(dir, _)| rows(dir))
                            .sum::<u64>()
                            .min(total),
                    );
                    std::thread::sleep(Duration::from_millis(500));
                }
            });
            let outcomes = jobs.iter().map(|(_, a)| run_sub(a)).collect();
            done.store(true, Ordering::Relaxed);
            outcomes
        });
        bar.finish_and_clear();
        outcomes.into_iter().collect::<Result<Vec<()>>>()?;
    }
    let train_seconds = start.elapsed().as_secs_f64();
    let mut report = String::new();
    match args.which {
        Which::Aircraft => {
            let summary = std::fs::read_to_string(folder.join("aircraft/summary.json"))
                .map_err(|e| Error::io(&folder, e))?;
            let v: serde_json::Value =
                serde_json::from_str(&summary).map_err(|e| Error::io(&folder, e))?;
            report.push_str(&format!(
                "theta = {}\n\ntheta* = {}\n\nrelative error |theta - theta*| / |theta*| = {:.4}%\n\n![learning curves](aircraft/learning.png)\n",
                v["theta"], v["theta_star"], 100.0 * v["theta_rel_error"].as_f64().unwrap_or(f64::NAN)
            ));
        }
        Which::Vehicle => {
            let (tpi, dgpi) = (folder.join("tpi"), folder.join("dgpi"));
            run_sub(&[
                "eval".into(),
                "--checkpoint".into(),
                s(&tpi),
                "--slope-deg".into(),
                "1".into(),
                "--out".into(),
                s(&folder),
            ])?;
            run_sub(&[
                "robustness".into(),
                "--tpi".into(),
                s(&tpi),
                "--dgpi".into(),
                s(&dgpi),
                "--slopes-deg".into(),
                args.slopes_deg.clone(),
                "--out".into(),
                s(&folder),
            ])?;
            let table = std::fs::read_to_string(folder.join("robustness.md"))
                .map_err(|e| Error::io(&folder, e))?;
            report.push_str(&format!(
                "## Learning curves (paper Fig. 3)\n\n![TPI](tpi/learning.png)\n\n![DGPI](dgpi/learning.png)\n\n\
                 ## Tracking at 1 deg slope, TPI (paper Fig. 4)\n\n![tracking](eval-slope-1deg.png)\n\n\
                 ## Robustness (paper Fig. 5)\n\n![robustness](robustness.png)\n\n{table}"
            ));
        }
    }
    let report = format!(
        "# tpi reproduce {name} (seed {seed})\n\nCommand: `tpi reproduce {name} --seeds {seed}{gamma}{extra}`. Wall time of this invocation: \
         {:.0} s, of which training {train_seconds:.0} s (runs already finished are kept, runs with checkpoints are resumed).\n\n{report}",
        start.elapsed().as_secs_f64(),
        gamma = args
            .gamma
            .map_or(String::new(), |g| format!(" --gamma {g}")),
        extra = args
            .iterations
            .map_or(String::new(), |i| format!(" --iterations {i}")),
    );
    write_atomic(&folder.join("report.md"), report.as_bytes())?;
    println!("report: {}", folder.join("report.md").display());
    Ok(())
}
