//! `tpi sweep plan`: what a scheduler needs instead of running. Each point
//! is one command, `tpi sweep point FILE i --out FOLDER`, that any runner can
//! start on any machine sharing the folder: a plain list (GNU parallel,
//! xargs, a cluster's own tool) or a Slurm job array whose task `i` runs
//! point `i`.

use std::path::Path;

use super::Sweep;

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

/// The plan: `list` (a command per point, one per line) or a Slurm script,
/// with the paths as given (the command line makes them absolute).
pub fn emit(sweep: &Sweep, emit: Emit, tpi: &Path, out: &Path, threads: Option<usize>) -> String {
    let n = sweep.points.len();
    match emit {
        Emit::List => (0..n)
            .map(|i| point_command(tpi, &sweep.file, &i.to_string(), out, threads) + "\n")
            .collect(),
        Emit::Slurm => {
            let cpus = threads.unwrap_or(2);
            let task = "\"$SLURM_ARRAY_TASK_ID\"";
            let command = point_command(tpi, &sweep.file, task, out, Some(cpus));
            let logs = out.join("slurm-%A_%a.out").display().to_string();
            format!(
                "#!/bin/bash\n\
                 # tpi sweep `{name}`: {n} points, task i runs point i (tpi sweep plan).\n\
                 # Submit with: sbatch THIS_FILE. A task that finds its point finished\n\
                 # exits at once; one that finds a checkpoint resumes it.\n\
                 #SBATCH --job-name=tpi-{name}\n\
                 #SBATCH --array=0-{last}\n\
                 #SBATCH --cpus-per-task={cpus}\n\
                 #SBATCH --output={logs}\n\
                 set -euo pipefail\n\
                 {command}\n",
                name = sweep.name,
                last = n.saturating_sub(1),
                logs = quote(&logs),
            )
        }
    }
}
