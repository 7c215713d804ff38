//! `tpi sweep run`: the points, `jobs` at a time on this machine, each a
//! child process (`tpi sweep point`, exactly what a scheduler runs) with
//! `threads` threads of its own. A finished point is skipped, an
//! interrupted one resumed from its checkpoint. On Ctrl-C no new point
//! starts; the running ones (which see the same signal, or get it passed
//! on) save a checkpoint and stop.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::Sweep;
use super::point;
use crate::foundation::error::{Error, Result};

/// How a local sweep runs.
#[derive(Debug, Clone)]
pub struct LocalSettings {
    /// Points at once.
    pub jobs: usize,
    /// Threads per point.
    pub threads: usize,
    /// The `tpi` binary the points run with.
    pub tpi: PathBuf,
}

impl std::fmt::Display for LocalSettings {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        let s = if self.threads == 1 { "" } else { "s" };
        write!(
            f,
            "{} at a time, {} thread{s} each",
            self.jobs, self.threads
        )
    }
}

/// What the caller shows as points finish.
pub trait SweepObserver {
    /// A point started (`index`, its name).
    fn started(&mut self, index: usize, name: &str);
    /// A point ended: its index, name, seconds, and `Err` with the last line
    /// of its log where it failed.
    fn ended(
        &mut self,
        index: usize,
        name: &str,
        seconds: f64,
        outcome: std::result::Result<(), String>,
    );
}

/// What a local sweep did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// Points finished before this call.
    pub skipped: usize,
    /// Points finished by it.
    pub finished: usize,
    /// Points that failed: index and the last line of the log.
    pub failed: Vec<(usize, String)>,
    /// Whether a stop was asked for before every point ran.
    pub interrupted: bool,
}

impl Report {
    /// `Ok` when every point ran; else the error for a stop (`again` says
    /// how to continue) or for the failed points (the first one's last log
    /// line), both naming the sweep folder `out`.
    pub fn outcome(&self, points: usize, out: &Path, again: &str) -> Result<()> {
        if self.interrupted {
            return Err(Error::Interrupted(format!(
                "interrupted; the running points saved checkpoints; continue with {again} ({})",
                out.display()
            )));
        }
        match self.failed.first() {
            Some((i, line)) => Err(Error::Diverged(format!(
                "{} of {points} points failed (point {i}: {line}); logs in {}",
                self.failed.len(),
                out.join("logs").display()
            ))),
            None => Ok(()),
        }
    }
}

/// A point running in a child process.
struct Running {
    index: usize,
    name: String,
    child: Child,
    log: PathBuf,
    start: Instant,
}

/// The log of a point's process, beside the point folders.
fn log_path(out: &Path, name: &str) -> PathBuf {
    out.join("logs")
        .join(format!("{}.log", name.replace('/', "_")))
}

/// Run every unfinished point of `sweep` into `out`.
pub fn run(
    sweep: &Sweep,
    out: &Path,
    settings: &LocalSettings,
    stop: &AtomicBool,
    observer: &mut dyn SweepObserver,
) -> Result<Report> {
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    let mut report = Report::default();
    let mut waiting: Vec<usize> = Vec::new();
    for p in &sweep.points {
        match point::finished(&point::folder(out, p)) {
            true => report.skipped += 1,
            false => waiting.push(p.index),
        }
    }
    waiting.reverse();
    let mut running: Vec<Running> = Vec::new();
    let mut forwarded = false;
    loop {
        let stopping = stop.load(Ordering::SeqCst);
        if stopping && !forwarded {
            // A terminal's Ctrl-C reaches the children too; a signal sent to
            // this process alone is passed on.
            for r in &running {
                interrupt(&r.child);
            }
            forwarded = true;
        }
        while !stopping && running.len() < settings.jobs {
            let Some(index) = waiting.pop() else { break };
            let name = sweep.points[index].name();
            running.push(spawn(sweep, index, name, out, settings)?);
            observer.started(index, name);
        }
        if running.is_empty() {
            break;
        }
        let mut still = Vec::with_capacity(running.len());
        for mut r in running {
            match r.child.try_wait().map_err(|e| Error::io(&r.log, e))? {
                None => still.push(r),
                Some(status) => {
                    let seconds = r.start.elapsed().as_secs_f64();
                    let done = point::finished(&point::folder(out, &sweep.points[r.index]));
                    if status.success() && done {
                        report.finished += 1;
                        observer.ended(r.index, &r.name, seconds, Ok(()));
                    } else if status.code() == Some(130) || stop.load(Ordering::SeqCst) {
                        report.interrupted = true;
                    } else {
                        let line = last_line(&r.log);
                        observer.ended(r.index, &r.name, seconds, Err(line.clone()));
                        report.failed.push((r.index, line));
                    }
                }
            }
        }
        running = still;
        std::thread::sleep(Duration::from_millis(50));
    }
    report.interrupted |= stop.load(Ordering::SeqCst) && !waiting.is_empty();
    Ok(report)
}

/// Start point `index` as a child process logging to its log file.
fn spawn(
    sweep: &Sweep,
    index: usize,
    name: &str,
    out: &Path,
    s: &LocalSettings,
) -> Result<Running> {
    let log = log_path(out, name);
    let file = File::create(&log).map_err(|e| Error::io(&log, e))?;
    let err = file.try_clone().map_err(|e| Error::io(&log, e))?;
    let child = Command::new(&s.tpi)
        .args(["sweep", "point"])
        .arg(&sweep.file)
        .arg(index.to_string())
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--threads", &s.threads.to_string()])
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err)
        .spawn()
        .map_err(|e| Error::io(&s.tpi, format!("cannot start a point: {e}")))?;
    Ok(Running {
        index,
        name: name.to_string(),
        child,
        log,
        start: Instant::now(),
    })
}

/// Ask a child to stop as Ctrl-C would (it saves a checkpoint).
fn interrupt(child: &Child) {
    // SAFETY: sends a signal to a process this one started and has not reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
}

/// The last non-empty line of a log (a failed point's error).
fn last_line(log: &Path) -> String {
    std::fs::read_to_string(log)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_else(|| format!("no output; see {}", log.display()))
}
