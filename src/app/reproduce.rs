//! The paper's comparisons in one call (`tpi reproduce`). `vehicle` trains
//! TPI and DGPI with the same seed and settings, runs the tracking
//! evaluation and the robustness sweep, and writes `report.md`; `aircraft`
//! trains the F-16 example and reports the error against `theta*`. Over
//! several seeds each seed gets a folder and the report gives the per-seed
//! robustness ranges with their mean and spread.
//!
//! The trainings are a sweep (`crate::app::sweep`): the comparison is written as
//! a sweep file, `sweep.toml` in the report folder, and run through the
//! sweep's runner, `jobs` at a time; a finished run is kept, one with
//! checkpoints resumed.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use clap::ValueEnum;

use crate::app::run::{SUMMARY_FILE, SummaryFile};
use crate::app::sweep::Sweep;
use crate::app::sweep::launch::{self, LocalSettings, SweepObserver};
use crate::evaluation::audit::{AuditChoices, AuditSettings, Audits, ControllerAudit};
use crate::evaluation::robustness::{self, Ranges};
use crate::evaluation::tracking;
use crate::foundation::error::{Error, Result};
use crate::io::audit::AuditHeader;
use crate::io::controller::{ControllerSpec, audit_specs, load_for_tracking, vehicle_run};
use crate::io::{self, write_atomic};
use crate::trainer::checkpoint;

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
    /// The vehicle's audits, where not `tpi audit`'s defaults (its `dt` is
    /// every evaluation's step).
    pub audit: AuditChoices,
    /// The report folder.
    pub folder: PathBuf,
    /// How the trainings run: at once, threads each, the `tpi` binary.
    pub local: LocalSettings,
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
        ) + &self.audit.flags()
    }
}

impl AuditChoices {
    /// The command-line flags that give these choices.
    fn flags(&self) -> String {
        let mut out = String::new();
        if let Some(n) = self.starts {
            out += &format!(" --audit-starts {n}");
        }
        if let Some(n) = self.steps {
            out += &format!(" --audit-steps {n}");
        }
        if let Some(t) = self.horizon {
            out += &format!(" --audit-horizon {t}");
        }
        if let Some(dt) = self.dt {
            out += &format!(" --dt {dt}");
        }
        out
    }
}

/// The comparison's trainings as a sweep file: every seed, TPI and DGPI
/// for the vehicle (DGPI's runs named `vehicle-dgpi`), into `seed<S>/tpi`,
/// `seed<S>/dgpi` (`tpi`, `dgpi` for one seed; `aircraft` for the F-16).
fn sweep_file(options: &Options) -> String {
    let seeds: Vec<String> = options.seeds.iter().map(u64::to_string).collect();
    let seed = match options.seeds.len() {
        1 => "",
        _ => "seed{seed}/",
    };
    let mut text = format!(
        "# The trainings of `{}` (written by tpi reproduce; `tpi sweep run` runs them too).\n\
         experiment = \"{}\"\n",
        options.command(&seeds.join(",")),
        options.which.experiment()
    );
    let folders = match options.which {
        Which::Vehicle => format!("{seed}{{algorithm}}"),
        Which::Aircraft => format!("{seed}aircraft"),
    };
    let _ = writeln!(text, "folders = \"{folders}\"\n\n[set]");
    if let Some(i) = options.iterations {
        let _ = writeln!(text, "iterations = {i}");
    }
    if let Some(g) = options.gamma {
        let _ = writeln!(text, "gamma = {g:?}");
    }
    let _ = writeln!(text, "\n[axes]\nseed = [{}]", seeds.join(", "));
    if options.which == Which::Vehicle {
        text.push_str(
            "\n[zip]\nalgorithm = [\"tpi\", \"dgpi\"]\nname = [\"vehicle\", \"vehicle-dgpi\"]\n",
        );
    }
    text
}

/// The report folder with the comparison's sweep file in it, and the sweep.
pub fn prepare(options: &Options) -> Result<Sweep> {
    std::fs::create_dir_all(&options.folder).map_err(|e| Error::io(&options.folder, e))?;
    let file = options.folder.join("sweep.toml");
    write_atomic(&file, sweep_file(options).as_bytes())?;
    Sweep::load(&file)
}

/// Train every seed (the `sweep` [`prepare`] made), evaluate each, and
/// write the report; its path. `stop` is Ctrl-C's flag; `observer` sees
/// the trainings.
pub fn reproduce(
    options: &Options,
    sweep: &Sweep,
    stop: &AtomicBool,
    observer: &mut dyn SweepObserver,
) -> Result<PathBuf> {
    let start = Instant::now();
    launch::run(sweep, &options.folder, &options.local, stop, observer)?.outcome(
        sweep.points.len(),
        &options.folder,
        "the same command",
    )?;
    let training = start.elapsed().as_secs_f64();
    if let [seed] = options.seeds[..] {
        run_seed(options, seed, &options.folder, training)?;
        return Ok(options.folder.join("report.md"));
    }
    let (mut ranges, mut audits) = (Vec::new(), Vec::new());
    for &seed in &options.seeds {
        let folder = options.folder.join(format!("seed{seed}"));
        if let Some((r, a)) = run_seed(options, seed, &folder, training)? {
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

/// Evaluate and report one trained seed in `folder`; the vehicle's ranges
/// and audits. `training` is the wall time of the trainings of this call.
fn run_seed(
    options: &Options,
    seed: u64,
    folder: &Path,
    training: f64,
) -> Result<Option<(Ranges, Vec<ControllerAudit>)>> {
    let start = Instant::now();
    let (body, ranges) = match options.which {
        Which::Aircraft => (aircraft_report(&folder.join("aircraft"))?, None),
        Which::Vehicle => {
            let (tpi, dgpi) = (folder.join("tpi"), folder.join("dgpi"));
            let (tpi_run, _, tpi_law) = vehicle_run(&tpi)?;
            let slope = [1f64.to_radians()];
            let dt = options.audit.dt;
            let (mut one, _) = tracking::evaluate(&tpi_law, &tpi_run, &slope, dt)?;
            let trajectory = one.pop().expect("one slope, one trajectory");
            io::tracking::write_tracking(folder, &tpi_run.name, 1.0, &trajectory)?;
            let (dgpi_run, _, dgpi_law) = vehicle_run(&dgpi)?;
            let riccati = load_for_tracking(&ControllerSpec::Riccati, &tpi_run)?;
            let sweep = robustness::sweep(
                (&tpi_run, &tpi_law),
                (&dgpi_run, &dgpi_law),
                &options.slopes_deg,
                dt,
            )?
            .with_controllers(&tpi_run, &[riccati])?;
            io::tracking::write_sweep(folder, &sweep)?;
            let audit = audit_seed(&tpi, &dgpi, folder, options.audit)?;
            let body = format!(
                "## Learning curves (paper Fig. 3)\n\n![TPI](tpi/learning.png)\n\n![DGPI](dgpi/learning.png)\n\n\
                 ## Tracking at 1 deg slope, TPI (paper Fig. 4)\n\n![tracking](eval-slope-1deg.png)\n\n\
                 ## Robustness (paper Fig. 5; the Riccati controller beside)\n\n![robustness](robustness.png)\n\n{}\n\
                 ## Audit against the worst disturbance (`tpi audit`)\n\n![gain](audit/audit-gain.png)\n\n{}",
                sweep.table(),
                audit.0
            );
            (body, Some((sweep.ranges(), audit.1)))
        }
    };
    let report = format!(
        "# tpi reproduce {} (seed {seed})\n\nCommand: `{}`. Wall time of the trainings of this invocation \
         (every seed, {} at a time; runs already finished are kept, runs with checkpoints are resumed): \
         {training:.0} s; of this seed's evaluations: {:.0} s.\n\n{body}",
        options.which.experiment(),
        options.command(&seed.to_string()),
        options.local.jobs,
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
    choices: AuditChoices,
) -> Result<(String, Vec<ControllerAudit>)> {
    let experiment = checkpoint::read_state(&checkpoint::resolve(tpi)?)?.experiment;
    let settings = AuditSettings::chosen(&experiment, &choices);
    eprintln!(
        "auditing TPI, DGPI and the Riccati controller of {} ...",
        folder.display()
    );
    let specs = [
        ControllerSpec::Trained(tpi.to_path_buf()),
        ControllerSpec::Trained(dgpi.to_path_buf()),
        ControllerSpec::Riccati,
    ];
    let Audits {
        target,
        starts,
        audits,
        ..
    } = audit_specs(&specs, experiment, &settings, &mut |_, _, _| {})?;
    let header = AuditHeader::new(&target, &settings, starts.len());
    let written = io::audit::write(&folder.join("audit"), &header, &audits, &[])?;
    for failure in &written.failed {
        eprintln!("warning: {failure}");
    }
    Ok((io::audit::table(&header, &audits), audits))
}

/// The aircraft run's gains against `theta*`, from its `summary.json`.
fn aircraft_report(run: &Path) -> Result<String> {
    let summary = SummaryFile::read(run)?;
    let comparison = summary.riccati.ok_or_else(|| {
        Error::input(format!(
            "{}: the aircraft run's summary has no gains against theta*",
            run.join(SUMMARY_FILE).display()
        ))
    })?;
    Ok(format!(
        "theta = {:?}\n\ntheta* = {:?}\n\nrelative error |theta - theta*| / |theta*| = {:.4}%\n\n![learning curves](aircraft/learning.png)\n",
        comparison.theta,
        comparison.theta_star,
        100.0 * comparison.theta_rel_error
    ))
}
