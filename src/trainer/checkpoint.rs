//! Checkpoint folders inside a run folder: `checkpoint-000500/` holds the
//! three networks and their optimiser states (burn records), the averaged
//! networks if the run keeps them, and `state.json` (iteration, random
//! generator, agents, the resolved experiment, the average's counts).
//!
//! A checkpoint is written into a hidden temporary folder, every file is
//! synced, and the folder is renamed into place: a crash or kill at any point
//! leaves the previous checkpoints intact and never a partial one under a
//! checkpoint's name. Only the newest `keep` are kept, and the newest healthy
//! one that a rollback would go back to (`crate::iteration::rollback`).

use std::fs;
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::approximator::integral::WindowSnapshot;
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};
use crate::iteration::optimizer::AverageState;
use crate::iteration::rollback::RollbackState;
use crate::iteration::state_set::AgentsSnapshot;
use crate::iteration::value_targets::TargetsSnapshot;

/// File of the non-network state inside a checkpoint folder.
pub const STATE_FILE: &str = "state.json";
const PREFIX: &str = "checkpoint-";

/// The non-network part of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointState {
    /// Version of tpi that wrote it.
    pub tpi_version: String,
    /// Iterations done.
    pub iteration: usize,
    /// The resolved experiment of the run.
    pub experiment: Experiment,
    /// The random generator, mid-stream.
    pub rng: ChaCha8Rng,
    /// The state set.
    pub agents: AgentsSnapshot,
    /// The iterate average's counts, if the run keeps one (its networks are
    /// `*.average.bpk`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average: Option<AverageState>,
    /// The integral residual's window, if the value has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral: Option<WindowSnapshot>,
    /// The best iterate by the value check, if one has run (its networks
    /// are `*.best.bpk`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best: Option<BestState>,
    /// The blow-up detector and the rollbacks so far.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollback: Option<RollbackState>,
    /// The value targets of the last refresh, if the run keeps them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets: Option<TargetsSnapshot>,
}

/// Which iterate is the best so far, and its cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BestState {
    /// Its iteration.
    pub iteration: usize,
    /// The value check's worst-case estimate there (its mean cost with `w
    /// = 0` where the plant's linearisation has no worst disturbance);
    /// infinite where a check's loop did not stay finite, written as `null`.
    #[serde(with = "infinite_as_null")]
    pub cost: f64,
}

/// JSON has no infinity: an infinite cost is written as `null` and read
/// back as infinite.
mod infinite_as_null {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(cost: &f64, s: S) -> Result<S::Ok, S::Error> {
        cost.is_finite().then_some(*cost).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

/// Name of the checkpoint folder of an iteration.
pub fn folder_name(iteration: usize) -> String {
    format!("{PREFIX}{iteration:06}")
}

/// Write a checkpoint atomically into `run`: `fill` writes the files into the
/// (temporary) folder it is given; then keep only the newest `keep`, and the
/// one of iteration `protect`.
pub fn write(
    run: &Path,
    iteration: usize,
    (keep, protect): (usize, Option<usize>),
    fill: impl FnOnce(&Path) -> Result<()>,
) -> Result<PathBuf> {
    let name = folder_name(iteration);
    let tmp = run.join(format!(".{name}.tmp"));
    let target = run.join(&name);
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    }
    fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    fill(&tmp)?;
    for entry in fs::read_dir(&tmp).map_err(|e| Error::io(&tmp, e))? {
        let path = entry.map_err(|e| Error::io(&tmp, e))?.path();
        sync(&path)?;
    }
    sync(&tmp)?;
    if target.exists() {
        fs::remove_dir_all(&target).map_err(|e| Error::io(&target, e))?;
    }
    fs::rename(&tmp, &target).map_err(|e| Error::io(&target, e))?;
    sync(run)?;
    prune(run, keep, protect)?;
    Ok(target)
}

fn sync(path: &Path) -> Result<()> {
    fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|e| Error::io(path, e))
}

/// Complete checkpoint folders of a run, oldest first.
pub fn list(run: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let entries = fs::read_dir(run).map_err(|e| Error::input(format!("{}: {e}", run.display())))?;
    let mut found: Vec<(usize, PathBuf)> = entries
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            let iteration = path
                .file_name()?
                .to_str()?
                .strip_prefix(PREFIX)?
                .parse()
                .ok()?;
            path.join(STATE_FILE).is_file().then_some((iteration, path))
        })
        .collect();
    found.sort();
    Ok(found)
}

fn prune(run: &Path, keep: usize, protect: Option<usize>) -> Result<()> {
    let all = list(run)?;
    for (iteration, path) in all.iter().take(all.len().saturating_sub(keep)) {
        if Some(*iteration) != protect {
            fs::remove_dir_all(path).map_err(|e| Error::io(path, e))?;
        }
    }
    Ok(())
}

/// Remove the checkpoints after iteration `iteration` (a stretch a rollback
/// abandoned), newest first, so a crash midway leaves older ones only.
pub fn remove_after(run: &Path, iteration: usize) -> Result<()> {
    for (k, path) in list(run)?.iter().rev() {
        if *k > iteration {
            fs::remove_dir_all(path).map_err(|e| Error::io(path, e))?;
        }
    }
    Ok(())
}

/// A checkpoint folder, or the newest checkpoint of a run folder.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    if !path.exists() {
        return Err(Error::input(format!(
            "{}: no such checkpoint or run folder",
            path.display()
        )));
    }
    if path.join(STATE_FILE).is_file() {
        return Ok(path.to_path_buf());
    }
    if !path.is_dir() {
        return Err(Error::input(format!(
            "{}: not a checkpoint (expected a run folder or a `{PREFIX}NNNNNN` folder)",
            path.display()
        )));
    }
    list(path)?.pop().map(|(_, p)| p).ok_or_else(|| {
        Error::input(format!(
            "{}: no checkpoint in this folder (no `{PREFIX}NNNNNN/{STATE_FILE}`)",
            path.display()
        ))
    })
}

/// The run folder of a checkpoint folder (or of a run folder's newest checkpoint).
pub fn run_folder(path: &Path) -> Result<PathBuf> {
    let checkpoint = resolve(path)?;
    Ok(checkpoint
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf))
}

/// Read the state file of a checkpoint folder.
pub fn read_state(checkpoint: &Path) -> Result<CheckpointState> {
    let path = checkpoint.join(STATE_FILE);
    let text =
        fs::read_to_string(&path).map_err(|e| Error::input(format!("{}: {e}", path.display())))?;
    let state: CheckpointState = serde_json::from_str(&text)
        .map_err(|e| Error::input(format!("{}: corrupt checkpoint state: {e}", path.display())))?;
    state
        .experiment
        .check(&format!("{} (its experiment)", path.display()))?;
    Ok(state)
}

/// Write the state file into a checkpoint folder being filled.
pub fn write_state(folder: &Path, state: &CheckpointState) -> Result<()> {
    let path = folder.join(STATE_FILE);
    let text = serde_json::to_string(state).expect("checkpoint state serialises");
    fs::write(&path, text).map_err(|e| Error::io(&path, e))
}

#[cfg(test)]
mod tests {
    use super::BestState;

    #[test]
    fn an_infinite_best_cost_is_read_back() {
        // A run whose start's check blew up keeps the start with an infinite
        // cost; its checkpoint must still read.
        for cost in [f64::INFINITY, 21.25] {
            let best = BestState { iteration: 0, cost };
            let text = serde_json::to_string(&best).unwrap();
            assert_eq!(
                serde_json::from_str::<BestState>(&text).unwrap(),
                best,
                "{text}"
            );
        }
    }
}
