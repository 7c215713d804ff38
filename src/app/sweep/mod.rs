//! Sweeps (docs/design.md, "Sweeps: many runs as one"): many runs of one experiment with
//! some settings varied, as one thing. A sweep file names a base experiment
//! and its axes; every point is a training (then the evaluations the file
//! asks for) in a folder of its own, named after its settings, inside one
//! sweep folder. Points write only into their own folders, so any runner
//! (`tpi sweep run`, a Slurm job array, GNU parallel) can run them in any
//! order, and a point that finished is never run again.
//!
//! ```toml
//! experiment = "vehicle"          # a built-in name, or a path relative to this file
//! folders = "seed{seed}/{algorithm}"  # optional; default `algorithm-tpi_seed-0`
//! [set]                           # every point
//! iterations = 2000
//! [axes]                          # crossed: every combination
//! seed = [0, 1, 2]
//! algorithm = ["tpi", "dgpi"]
//! [zip]                           # zipped (equal lengths), crossed with the axes
//! gamma = [1.0, 5.0]
//! "optimizer.lr_policy" = [1e-4, 3e-4]
//! [after]                         # on each finished training
//! eval = [1.0, 5.0]               # slopes (deg), the vehicle
//! robustness = "-10:10:5"         # a slope range (deg), the vehicle
//! audit = { starts = 16, steps = 10 }
//! ```

mod axes;
pub mod collect;
pub mod launch;
pub mod plan;
pub mod point;
mod settings;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use self::axes::value_text;
use self::axes::{Axes, canonical, check_template, folder_name};
use self::settings::apply;
use crate::evaluation::audit::AuditChoices;
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};

/// What runs on each finished training.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct After {
    /// `tpi eval` at these slopes (degrees): `I_phi`, `I_y` each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub eval: Vec<f64>,
    /// The tracking over a slope range (`"from:to:step"`, degrees): the
    /// worst `I_phi`, `I_y` and whether every slope stayed on the road.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robustness: Option<String>,
    /// `tpi audit` of the point's controller.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub audit: Option<AuditChoices>,
}

/// A sweep file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    experiment: String,
    name: Option<String>,
    folders: Option<String>,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    axes: toml::Table,
    #[serde(default)]
    zip: toml::Table,
    #[serde(default)]
    after: After,
}

/// One point: its index, its settings (the axes' values) and experiment.
#[derive(Debug, Clone)]
pub struct Point {
    /// Its place in the sweep's order.
    pub index: usize,
    /// `(setting, value)` of each axis, in the sweep's axis order.
    pub settings: Vec<(String, toml::Value)>,
    /// The experiment it trains.
    pub experiment: Experiment,
    /// Its folder, relative to the sweep folder.
    name: String,
}

impl Point {
    /// Its folder, relative to the sweep folder: `setting-value` per axis
    /// joined by `_`, or the sweep's `folders` template filled in.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// A checked sweep: where it came from, its points and its evaluations.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file.
    pub file: PathBuf,
    /// Its name (the file's stem unless given).
    pub name: String,
    /// The axes' settings, crossed ones first, then the zipped ones.
    pub axes: Vec<String>,
    /// Every point, in order.
    pub points: Vec<Point>,
    /// What runs on each finished training.
    pub after: After,
}

impl Sweep {
    /// Read and check a sweep file whole: every point's experiment is built
    /// and checked before anything runs.
    pub fn load(path: &Path) -> Result<Self> {
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::input(format!("cannot read sweep file {source}: {e}")))?;
        let file: SweepFile = toml::from_str(&text).map_err(|e| {
            Error::input(format!(
                "{source}: {}",
                crate::experiment::toml_message(&e, &text)
            ))
        })?;
        let bad = |what: String| Error::input(format!("{source}: {what}"));
        let base = resolve_base(&file.experiment, path);
        let base = Experiment::load(&base).map_err(|e| bad(format!("field `experiment`: {e}")))?;
        let axes = Axes::read([&file.set, &file.axes, &file.zip]).map_err(bad)?;
        if let Some(template) = &file.folders {
            check_template(template, &axes)
                .map_err(|what| bad(format!("field `folders`: {what}")))?;
        }
        let mut points = Vec::new();
        for (index, settings) in axes.combinations().into_iter().enumerate() {
            let all: Vec<(String, toml::Value)> = axes
                .fixed
                .iter()
                .map(|(c, v)| (c.clone(), v.clone()))
                .chain(settings.iter().map(|(k, v)| (canonical(k), v.clone())))
                .collect();
            let experiment = apply(&base, &all).map_err(|what| {
                let shown: Vec<String> =
                    settings.iter().map(|(k, v)| format!("{k} = {v}")).collect();
                bad(format!("point {index} ({}): {what}", shown.join(", ")))
            })?;
            let name = folder_name(&settings, file.folders.as_deref());
            points.push(Point {
                index,
                settings,
                experiment,
                name,
            });
        }
        check_after(&file.after, &points).map_err(bad)?;
        let name = file.name.clone().unwrap_or_else(|| {
            path.file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("sweep")
                .to_string()
        });
        let sweep = Self {
            file: path.to_path_buf(),
            name,
            axes: axes.names(),
            points,
            after: file.after,
        };
        sweep.check_names()?;
        Ok(sweep)
    }

    /// The default sweep folder: `checkpoints/sweep-<name>`.
    pub fn default_folder(&self) -> PathBuf {
        Path::new(crate::io::CHECKPOINTS).join(format!("sweep-{}", self.name))
    }

    /// Point `index`, or an error naming how many there are.
    pub fn point(&self, index: usize) -> Result<&Point> {
        self.points.get(index).ok_or_else(|| {
            Error::input(format!(
                "{}: no point {index}; the sweep has {} (0..{})",
                self.file.display(),
                self.points.len(),
                self.points.len().saturating_sub(1)
            ))
        })
    }

    /// Two points in one folder would overwrite each other.
    fn check_names(&self) -> Result<()> {
        let mut names: Vec<(&str, usize)> =
            self.points.iter().map(|p| (p.name(), p.index)).collect();
        names.sort();
        match names.windows(2).find(|w| w[0].0 == w[1].0) {
            Some(w) => Err(Error::input(format!(
                "{}: points {} and {} would share the folder `{}` (an axis repeats a value)",
                self.file.display(),
                w[0].1,
                w[1].1,
                w[0].0
            ))),
            None => Ok(()),
        }
    }
}

/// The base experiment's name, or its path relative to the sweep file.
fn resolve_base(experiment: &str, sweep: &Path) -> String {
    let looks_like_path = experiment.ends_with(".toml") || experiment.contains(['/', '\\']);
    match (looks_like_path, sweep.parent()) {
        (true, Some(dir)) if Path::new(experiment).is_relative() => {
            dir.join(experiment).display().to_string()
        }
        _ => experiment.to_string(),
    }
}

/// `[after]` fits the points: a slope range that parses, an audit horizon
/// above 0, and tracking only on the vehicle.
fn check_after(after: &After, points: &[Point]) -> std::result::Result<(), String> {
    if let Some(t) = after.audit.and_then(|a| a.horizon)
        && !(t.is_finite() && t > 0.0)
    {
        return Err(format!(
            "[after] `audit.horizon` = {t}: expected a horizon in seconds above 0, e.g. 10"
        ));
    }
    if let Some(range) = &after.robustness {
        crate::evaluation::robustness::parse_range(range, "[after] `robustness`")
            .map_err(|e| e.to_string())?;
    }
    let tracking = !after.eval.is_empty() || after.robustness.is_some();
    let not_vehicle = points.iter().find(|p| {
        !matches!(
            p.experiment.plant,
            crate::problem::plant::PlantConfig::Vehicle(_)
        )
    });
    match (tracking, not_vehicle) {
        (true, Some(p)) => Err(format!(
            "[after] `eval` and `robustness` drive the vehicle along its lane change; point {} trains `{}`, not the vehicle",
            p.index, p.experiment.name
        )),
        _ => Ok(()),
    }
}
