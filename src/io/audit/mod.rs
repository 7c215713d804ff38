//! An audit's files: `audit.json` (everything), `audit.csv` (a row per start
//! and per amplitude of each controller), `audit.md` (the tables),
//! `audit-gain.png` (the gain against the amplitude, every controller, with
//! gamma and the loop norms) and `audit-worst-<controller>.png` (the worst
//! disturbance found and the states it drives).
//!
//! The tables are `tables.rs`, the figures `figures.rs`.

mod figures;
mod header;
mod tables;

pub use header::{AuditHeader, SettingsEntry};
pub use tables::{csv, seeds_table, table};

use std::path::{Path, PathBuf};

use serde::Serialize;

use self::figures::{gain_figure, maps_figure, worst_figure};
use super::write_atomic;
use crate::evaluation::audit::{ControllerAudit, StateMap};
use crate::foundation::error::{Error, Result};
use crate::foundation::json::sorted;
use crate::io::figures::slug;

/// What [`write`] wrote, and the figures it could not draw (the results
/// are written first, so a figure's failure loses nothing).
pub struct Written {
    /// The paths written.
    pub files: Vec<PathBuf>,
    /// One line per figure not drawn, saying why.
    pub failed: Vec<String>,
}

/// `audit.json` (and `tpi audit --json`): what the audit covered and each
/// controller's results.
#[derive(Serialize)]
struct AuditDocument<'a> {
    experiment: &'a str,
    gamma: f64,
    settings: &'a SettingsEntry,
    controllers: &'a [ControllerAudit],
}

/// Write every file into `folder` (made if missing).
pub fn write(
    folder: &Path,
    header: &AuditHeader,
    audits: &[ControllerAudit],
    maps: &[StateMap],
) -> Result<Written> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let mut written = Vec::new();
    let document = sorted(&AuditDocument {
        experiment: &header.experiment,
        gamma: header.gamma,
        settings: &header.settings,
        controllers: audits,
    });
    let text = serde_json::to_string_pretty(&document).expect("an audit serialises");
    for (name, contents) in [
        ("audit.json", text),
        ("audit.csv", csv(audits)),
        ("audit.md", table(header, audits)),
    ] {
        let path = folder.join(name);
        write_atomic(&path, contents.as_bytes())?;
        written.push(path);
    }
    let mut failed = Vec::new();
    let mut figure = |path: PathBuf, drawn: Result<()>| match drawn {
        Ok(()) => written.push(path),
        Err(e) => failed.push(format!("{}: not drawn: {e}", path.display())),
    };
    if audits
        .iter()
        .any(|a| a.gains.iter().any(|g| g.gain.is_finite()))
    {
        let path = folder.join("audit-gain.png");
        figure(path.clone(), gain_figure(&path, header, audits));
    }
    if !maps.is_empty() {
        let path = folder.join("audit-maps.png");
        figure(path.clone(), maps_figure(&path, header, maps));
    }
    for a in audits {
        if a.worst.is_some() {
            let path = folder.join(format!("audit-worst-{}.png", slug(&a.label)));
            figure(path.clone(), worst_figure(&path, header, a));
        }
    }
    Ok(Written {
        files: written,
        failed,
    })
}
