//! The paper's comparisons in one call (`tpi reproduce`). `vehicle` trains
//! TPI and DGPI with the same seed and settings (one after the other; a run
//! that has checkpoints is resumed, a finished one is kept), runs the
//! tracking evaluation and the robustness sweep, and writes `report.md`;
//! `aircraft` trains the F-16 example and reports the error against `theta*`.
//! Over several seeds each seed gets a folder and the report gives the
//! per-seed robustness ranges with their mean and spread.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::ValueEnum;

use crate::error::{Error, Result};
use crate::evaluation::audit::controller::ControllerSpec;
use crate::evaluation::audit::{
    AuditSettings, ControllerAudit, DEFAULT_HORIZON, Starts, audit_all,
};
use crate::evaluation::robustness::{self, Ranges};
use crate::evaluation::tracking;
use crate::experiment::{Algorithm, Experiment};
use crate::io::audit::AuditHeader;
use crate::io::{self, evaluation, write_atomic};
use crate::trainer::Observer;
use crate::trainer::checkpoint;
use crate::training::{Run, Summary};

/// Which comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// TPI against DGPI on the vehicle with road slopes (paper Figs. 3-5).
    Vehicle,
    /// TPI on the F-16 against the game Riccati answer (paper Fig. 2).
    Aircraft,
}

impl Which {
    /// The built-in experiment it trains.
    pub fn experiment(self) -> &'static str {
        match self {
            Which::Vehicle => "vehicle",
            Which::Aircraft => "aircraft",
        }
    }
}

/// What to reproduce, and where.
#[derive(Debug, Clone)]
pub struct Options {
    /// The comparison.
    pub which: Which,
    /// One pair of runs (one run for the aircraft) per seed.
    pub seeds: Vec<u64>,
    /// Gamma of every run (default: the experiment's).
    pub gamma: Option<f64>,
    /// Iterations (default: the experiment's).
    pub iterations: Option<usize>,
    /// Slopes of the robustness sweep, degrees.
    pub slopes_deg: Vec<f64>,
    /// Starts and evaluations per ascent of the vehicle's audits, where not
    /// `tpi audit`'s defaults.
    pub audit: (Option<usize>, Option<usize>),
    /// The report folder.
    pub folder: PathBuf,
}

impl Options {
    /// The command that reproduces these options, for the report.
    fn command(&self, seeds: &str) -> String {
        format!(
            "tpi reproduce {} --seeds {seeds}{}{}",
            self.which.experiment(),
            self.gamma
                .map_or(String::new(), |g| format!(" --gamma {g}")),
            self.iterations
                .map_or(String::new(), |i| format!(" --iterations {i}")),
        ) + &self
            .audit
            .0
            .map_or(String::new(), |n| format!(" --audit-starts {n}"))
            + &self
                .audit
                .1
                .map_or(String::new(), |n| format!(" --audit-steps {n}"))
    }
}

/// Run every seed and write the report; its path. `observer` sees every
/// training iteration.
pub fn reproduce(options: &Options, observer: &mut dyn Observer) -> Result<PathBuf> {
    if let [seed] = options.seeds[..] {
        run_seed(options, seed, &options.folder, observer)?;
        return Ok(options.folder.join("report.md"));
    }
    let (mut ranges, mut audits) = (Vec::new(), Vec::new());
    for &seed in &options.seeds {
        let folder = options.folder.join(format!("seed{seed}"));
        if let Some((r, a)) = run_seed(options, seed, &folder, observer)? {
            ranges.push(r);
            audits.push(a);
        }
    }
    let seeds: Vec<String> = options.seeds.iter().map(u64::to_string).collect();
    let seeds = seeds.join(",");
    let mut report = format!(
        "# tpi reproduce {} (seeds {seeds})\n\nCommand: `{}`; each seed's report is in its folder.\n\n",
        options.which.experiment(),
        options.command(&seeds)
    );
    if options.which == Which::Vehicle {
        report.push_str(&robustness::seeds_table(&options.seeds, &ranges));
        report.push_str(&io::audit::seeds_table(&options.seeds, &audits));
    }
    let path = options.folder.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok(path)
}

/// Train (or resume, or keep) the run of `algorithm` in `folder`; its summary
/// if it trained.
fn train(
    options: &Options,
    seed: u64,
    algorithm: Algorithm,
    folder: &Path,
    observer: &mut dyn Observer,
) -> Result<Option<Summary>> {
    let name = options.which.experiment();
    let mut experiment = Experiment::load(name)?;
    experiment.seed = seed;
    experiment.algorithm = algorithm;
    if let Some(i) = options.iterations {
        experiment.iterations = i;
    }
    if let Some(g) = options.gamma {
        experiment.plant.set_gamma(g);
    }
    if algorithm == Algorithm::Dgpi {
        experiment.name.push_str("-dgpi");
    }
    experiment.check(&format!("{name} for tpi reproduce"))?;
    let done = match folder.exists() {
        true => checkpoint::list(folder)?.last().map(|(i, _)| *i),
        false => None,
    };
    let run = match done {
        Some(i) if i >= experiment.iterations => return Ok(None),
        Some(_) => {
            let newest = checkpoint::resolve(folder)?;
            let saved = checkpoint::read_state(&newest)?;
            Run::resume(&newest, &saved, experiment, None, true)?
        }
        None => Run::start(experiment, name, Some(folder), true)?,
    };
    run.train(None, observer).map(Some)
}

/// Train, evaluate and report one seed in `folder`; the vehicle's ranges and audits.
fn run_seed(
    options: &Options,
    seed: u64,
    folder: &Path,
    observer: &mut dyn Observer,
) -> Result<Option<(Ranges, Vec<ControllerAudit>)>> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let start = Instant::now();
    let (body, ranges, train_seconds) = match options.which {
        Which::Aircraft => {
            let run = folder.join("aircraft");
            let summary = train(options, seed, Algorithm::Tpi, &run, observer)?;
            let seconds = start.elapsed().as_secs_f64();
            (aircraft_report(summary, &run)?, None, seconds)
        }
        Which::Vehicle => {
            let (tpi, dgpi) = (folder.join("tpi"), folder.join("dgpi"));
            train(options, seed, Algorithm::Tpi, &tpi, observer)?;
            train(options, seed, Algorithm::Dgpi, &dgpi, observer)?;
            let seconds = start.elapsed().as_secs_f64();
            let (experiment, _, mut one) = tracking::evaluate(&tpi, &[1f64.to_radians()])?;
            let trajectory = one.pop().expect("one slope, one trajectory");
            evaluation::write_tracking(folder, &experiment.name, 1.0, &trajectory)?;
            let sweep = robustness::sweep(&tpi, &dgpi, &options.slopes_deg)?
                .with_controllers(&tpi, &[ControllerSpec::Riccati])?;
            evaluation::write_sweep(folder, &sweep)?;
            let audit = audit_seed(&tpi, &dgpi, folder, options.audit)?;
            let body = format!(
                "## Learning curves (paper Fig. 3)\n\n![TPI](tpi/learning.png)\n\n![DGPI](dgpi/learning.png)\n\n\
                 ## Tracking at 1 deg slope, TPI (paper Fig. 4)\n\n![tracking](eval-slope-1deg.png)\n\n\
                 ## Robustness (paper Fig. 5; the Riccati controller beside)\n\n![robustness](robustness.png)\n\n{}\n\
                 ## Audit against the worst disturbance (`tpi audit`)\n\n![gain](audit/audit-gain.png)\n\n{}",
                sweep.table(),
                audit.0
            );
            (body, Some((sweep.ranges(), audit.1)), seconds)
        }
    };
    let report = format!(
        "# tpi reproduce {} (seed {seed})\n\nCommand: `{}`. Wall time of this invocation: \
         {:.0} s, of which training {train_seconds:.0} s (runs already finished are kept, runs with checkpoints are resumed).\n\n{body}",
        options.which.experiment(),
        options.command(&seed.to_string()),
        start.elapsed().as_secs_f64(),
    );
    write_atomic(&folder.join("report.md"), report.as_bytes())?;
    Ok(ranges)
}

/// Audit TPI, DGPI and the Riccati controller with the defaults into
/// `folder/audit`: the tables, and the audits.
fn audit_seed(
    tpi: &Path,
    dgpi: &Path,
    folder: &Path,
    (starts, steps): (Option<usize>, Option<usize>),
) -> Result<(String, Vec<ControllerAudit>)> {
    let experiment = checkpoint::read_state(&checkpoint::resolve(tpi)?)?.experiment;
    let mut settings = AuditSettings::defaults(&experiment, DEFAULT_HORIZON);
    if let Some(count) = starts.filter(|c| *c > 0) {
        settings.starts = Starts::Drawn { count, seed: 0 };
    }
    if let Some(steps) = steps.filter(|s| *s > 0) {
        settings.ascent.steps = steps;
    }
    eprintln!(
        "auditing TPI, DGPI and the Riccati controller of {} ...",
        folder.display()
    );
    let specs = [
        ControllerSpec::Trained(tpi.to_path_buf()),
        ControllerSpec::Trained(dgpi.to_path_buf()),
        ControllerSpec::Riccati,
    ];
    let (target, starts, _, audits) = audit_all(experiment, &specs, &settings, &mut |_, _, _| {})?;
    let header = AuditHeader::new(&target, &settings, starts.len());
    io::audit::write(&folder.join("audit"), &header, &audits, &[])?;
    Ok((io::audit::table(&header, &audits), audits))
}

/// The aircraft run's gains against `theta*`: from its summary, or from
/// its `summary.json` when the run was finished already.
fn aircraft_report(summary: Option<Summary>, run: &Path) -> Result<String> {
    let comparison = match summary.and_then(|s| s.answers.into_iter().next()?.riccati) {
        Some(c) => c,
        None => {
            let path = run.join("summary.json");
            let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
            serde_json::from_str(&text)
                .map_err(|e| Error::input(format!("{}: {e}", path.display())))?
        }
    };
    Ok(format!(
        "theta = {:?}\n\ntheta* = {:?}\n\nrelative error |theta - theta*| / |theta*| = {:.4}%\n\n![learning curves](aircraft/learning.png)\n",
        comparison.theta,
        comparison.theta_star,
        100.0 * comparison.theta_rel_error
    ))
}
