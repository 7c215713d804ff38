//! `tpi sweep`: many runs of one experiment as one thing (docs/design.md,
//! "Sweeps: many runs as one"). `run` runs the points here, `plan` writes what a scheduler
//! needs, `point` runs one point (what `run` and a scheduler call),
//! `collect` gathers the finished points.

use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use crate::app::run::SummaryFile;
use crate::app::sweep::launch::{self, LocalSettings, SweepObserver};
use crate::app::sweep::plan::{DEFAULT_CPUS, Emit, Resources, emit};
use crate::app::sweep::point::{self, PointOutcome};
use crate::app::sweep::{Sweep, collect};
use crate::foundation::error::{Error, Result};
use crate::io::write_atomic;

/// Arguments of `tpi sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    #[command(subcommand)]
    command: SweepCommand,
}

#[derive(Debug, Subcommand)]
enum SweepCommand {
    /// Run every unfinished point on this machine, JOBS at a time (a second call resumes).
    Run(RunArgs),
    /// Write what a scheduler needs instead of running: a Slurm job array or a list of commands.
    Plan(PlanArgs),
    /// Run one point (what `run` and a scheduler's task call): train, evaluate, mark it finished.
    Point(PointArgs),
    /// Gather the finished points: sweep.csv, a table over seeds, figures.
    Collect(CollectArgs),
}

/// The sweep file and folder every subcommand but `collect` takes.
#[derive(Debug, Args)]
struct Target {
    /// The sweep file (TOML: `experiment`, `[set]`, `[axes]`, `[zip]`, `[after]`).
    file: PathBuf,
    /// The sweep folder (default: `checkpoints/sweep-<name>`).
    #[arg(long)]
    out: Option<PathBuf>,
}

impl Target {
    fn load(&self) -> Result<(Sweep, PathBuf)> {
        let sweep = Sweep::load(&self.file)?;
        let out = self.out.clone().unwrap_or_else(|| sweep.default_folder());
        Ok((sweep, out))
    }
}

#[derive(Debug, Args)]
struct RunArgs {
    #[command(flatten)]
    target: Target,
    /// Points run at once.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Threads per point (default: this machine's cores / JOBS, at least 1).
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Debug, Args)]
struct PlanArgs {
    #[command(flatten)]
    target: Target,
    /// `slurm`: a job-array script, task i runs point i; `list`: one command per line.
    #[arg(long, value_enum)]
    emit: Emit,
    /// Threads per point (the Slurm script's --cpus-per-task; default 2 there).
    #[arg(long)]
    threads: Option<usize>,
    /// The Slurm script's time limit per task (minutes, HH:MM:SS or D-HH:MM:SS). Default:
    /// estimated for the longest point from its iterations and networks, doubled.
    #[arg(long)]
    time: Option<String>,
    /// The Slurm script's memory per task (e.g. 4G). Default: the memory estimate of the
    /// largest point, with a margin.
    #[arg(long)]
    mem: Option<String>,
}

#[derive(Debug, Args)]
struct PointArgs {
    #[command(flatten)]
    target: Target,
    /// The point's index (0-based, in the sweep's order; `tpi sweep plan --emit list` lists them).
    index: usize,
    /// Threads of this point's training (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, Args)]
struct CollectArgs {
    /// The sweep folder.
    folder: PathBuf,
    /// A figure METRIC:AXIS (e.g. final_mean_abs_h:gamma): the metric against a numeric axis,
    /// one line per group of the other settings, the mean over seeds. Repeatable.
    #[arg(long)]
    figure: Vec<String>,
}

/// `jobs` at a time with `threads` each (default: the cores shared out),
/// running this binary.
pub(super) fn local_settings(jobs: usize, threads: Option<usize>) -> Result<LocalSettings> {
    if jobs == 0 || threads == Some(0) {
        return Err(Error::input("--jobs and --threads: expected at least 1"));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    Ok(LocalSettings {
        jobs,
        threads: threads.unwrap_or((cores / jobs).max(1)),
        tpi: std::env::current_exe().map_err(|e| Error::io(Path::new("tpi"), e))?,
    })
}

/// Run `tpi sweep`.
pub fn run(args: SweepArgs) -> Result<()> {
    match args.command {
        SweepCommand::Run(a) => run_local(a),
        SweepCommand::Plan(a) => plan(a),
        SweepCommand::Point(a) => run_point(a),
        SweepCommand::Collect(a) => collect_folder(a),
    }
}

/// The sweep folder, with a copy of the sweep file as the record of what it holds.
fn prepare(sweep: &Sweep, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let text = std::fs::read(&sweep.file).map_err(|e| Error::io(&sweep.file, e))?;
    write_atomic(&out.join("sweep.toml"), &text)
}

fn run_local(args: RunArgs) -> Result<()> {
    let (sweep, out) = args.target.load()?;
    let settings = local_settings(args.jobs, args.threads)?;
    prepare(&sweep, &out)?;
    let stop = super::stop_on_ctrl_c();
    eprintln!(
        "sweep `{}`: {} points into {}, {settings}",
        sweep.name,
        sweep.points.len(),
        out.display(),
    );
    let mut progress = Progress::new(&sweep, &out);
    let bar = progress.bar.clone();
    let report = launch::run(&sweep, &out, &settings, stop, &mut progress);
    bar.finish_and_clear();
    let report = report?;
    println!(
        "{} points finished now, {} before, {} failed",
        report.finished,
        report.skipped,
        report.failed.len()
    );
    let again = format!(
        "`tpi sweep run {}{}`",
        sweep.file.display(),
        args.target
            .out
            .as_ref()
            .map_or(String::new(), |o| format!(" --out {}", o.display()))
    );
    report.outcome(sweep.points.len(), &out, &again)?;
    println!("collect with: tpi sweep collect {}", out.display());
    Ok(())
}

/// The sweep's progress bar and a line per finished point.
pub(super) struct Progress {
    /// Points finished, of all.
    pub(super) bar: ProgressBar,
    out: PathBuf,
    running: Vec<String>,
}

impl Progress {
    /// A bar over the points of `sweep` in `out`, at those finished already.
    pub(super) fn new(sweep: &Sweep, out: &Path) -> Self {
        let bar = ProgressBar::new(sweep.points.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} points  {elapsed_precise}  {msg}")
                .expect("a valid template"),
        );
        bar.enable_steady_tick(Duration::from_millis(500));
        let finished = sweep
            .points
            .iter()
            .filter(|p| point::finished(&point::folder(out, p)))
            .count();
        bar.set_position(finished as u64);
        Self {
            bar,
            out: out.to_path_buf(),
            running: Vec::new(),
        }
    }
}

impl SweepObserver for Progress {
    fn started(&mut self, _: usize, name: &str) {
        self.running.push(name.to_string());
        self.bar
            .set_message(format!("running {}", self.running.join(", ")));
    }

    fn ended(
        &mut self,
        index: usize,
        name: &str,
        seconds: f64,
        outcome: std::result::Result<(), String>,
    ) {
        self.running.retain(|n| n != name);
        self.bar
            .set_message(format!("running {}", self.running.join(", ")));
        let line = match outcome {
            Ok(()) => {
                self.bar.inc(1);
                format!(
                    "done   point {index} {name}: {seconds:.0} s, {}",
                    summary_line(&self.out.join(name))
                )
            }
            Err(e) => format!("FAILED point {index} {name}: {e}"),
        };
        self.bar.suspend(|| eprintln!("{line}"));
    }
}

/// A finished point's final `mean|H|` and verdict, from its summary.
fn summary_line(folder: &Path) -> String {
    let Ok(s) = SummaryFile::read(folder) else {
        return String::new();
    };
    let settled = match s.verdict.settled {
        true => "settled",
        false => "not settled",
    };
    // A NaN ratio is written as null: the check's loop diverged.
    let check = match s.value_check.median_ratio {
        ratio if ratio.is_finite() => format!("median J/V {ratio:.2}"),
        _ => "the value check's loop DIVERGES (no J/V)".to_string(),
    };
    format!(
        "final mean|H| {:.4e}, {settled}, {check}",
        s.final_mean_abs_h
    )
}

fn plan(args: PlanArgs) -> Result<()> {
    let (sweep, out) = args.target.load()?;
    if args.threads == Some(0) {
        return Err(Error::input("--threads: expected at least 1"));
    }
    let cpus = args.threads.unwrap_or(DEFAULT_CPUS);
    let resources = Resources::estimate(&sweep, cpus, args.time.as_deref(), args.mem.as_deref())?;
    prepare(&sweep, &out)?;
    let tpi = std::env::current_exe().map_err(|e| Error::io(Path::new("tpi"), e))?;
    // Absolute paths: a scheduler's task starts in a folder of its own.
    let absolute = |p: &Path| std::path::absolute(p).map_err(|e| Error::io(p, e));
    let sweep = Sweep {
        file: absolute(&sweep.file)?,
        ..sweep
    };
    let out = absolute(&out)?;
    let paths = (tpi.as_path(), out.as_path());
    print!(
        "{}",
        emit(&sweep, args.emit, paths, args.threads, &resources)
    );
    Ok(())
}

fn run_point(args: PointArgs) -> Result<()> {
    let (sweep, out) = args.target.load()?;
    if let Some(threads) = args.threads {
        if threads == 0 {
            return Err(Error::input("--threads: expected at least 1"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .map_err(|e| Error::input(format!("--threads {threads}: {e}")))?;
    }
    let stop = super::stop_on_ctrl_c();
    let p = sweep.point(args.index)?;
    let iterations = p.experiment.iterations as u64;
    let bar = match args.quiet {
        true => ProgressBar::hidden(),
        false => ProgressBar::new(iterations),
    };
    let mut observer = PointProgress(bar.clone());
    let outcome = point::run(&sweep, args.index, &out, Some(stop), &mut observer);
    bar.finish_and_clear();
    match outcome? {
        PointOutcome::AlreadyDone(folder) => println!(
            "point {} already finished: {}",
            args.index,
            folder.display()
        ),
        PointOutcome::Done(folder) => {
            println!("point {} finished: {}", args.index, folder.display())
        }
    }
    Ok(())
}

/// A point's progress: its iterations.
struct PointProgress(ProgressBar);

impl crate::trainer::Observer for PointProgress {
    fn iteration(
        &mut self,
        _: &crate::trainer::Trainer,
        report: &crate::trainer::IterationReport,
    ) -> Result<()> {
        self.0.set_position(report.iteration as u64);
        Ok(())
    }

    fn rolled_back(&mut self, event: &crate::iteration::rollback::Event) -> Result<()> {
        self.0.suspend(|| eprintln!("{event}"));
        Ok(())
    }
}

fn collect_folder(args: CollectArgs) -> Result<()> {
    let (table, written) = collect::collect(&args.folder, &args.figure)?;
    print!("{table}");
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}
