//! Sweeps (docs/design.md section 19): many runs of one experiment with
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

pub mod collect;
pub mod plan;
pub mod point;
pub mod runner;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::experiment::Experiment;

/// The command line's short names and the settings they stand for.
const ALIASES: [(&str, &str); 6] = [
    ("agents", "state_set.agents"),
    ("lr_value", "optimizer.lr_value"),
    ("lr_policy", "optimizer.lr_policy"),
    ("lr_disturbance", "optimizer.lr_disturbance"),
    ("dt", "state_set.dt"),
    ("value_warmup", "optimizer.value_warmup"),
];

/// Settings that are not a path in the experiment: `gamma` (the plant's,
/// whatever its kind; the prior's `P` is solved again), `symmetry = false`
/// (`--no-symmetry`) and `prior = false` (`--no-prior`).
const SPECIAL: [&str; 3] = ["gamma", "symmetry", "prior"];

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
    pub audit: Option<AuditAfter>,
}

/// The audit's settings in a sweep (the defaults of `tpi audit` where left out).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuditAfter {
    /// Starts of the worst-case cost.
    pub starts: Option<usize>,
    /// Evaluations per ascent.
    pub steps: Option<usize>,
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

/// A point's folder from its settings and the sweep's template, if any;
/// characters a file name should not have become `-`.
fn folder_name(settings: &[(String, toml::Value)], template: Option<&str>) -> String {
    let safe = |text: &str| -> String {
        text.chars()
            .map(|c| match c.is_ascii_alphanumeric() || "._+-".contains(c) {
                true => c,
                false => '-',
            })
            .collect()
    };
    match template {
        Some(t) => {
            let filled = settings.iter().fold(t.to_string(), |text, (k, v)| {
                text.replace(&format!("{{{k}}}"), &value_text(v))
            });
            filled.split('/').map(safe).collect::<Vec<_>>().join("/")
        }
        None if settings.is_empty() => "point".to_string(),
        None => {
            let parts: Vec<String> = settings
                .iter()
                .map(|(k, v)| format!("{k}-{}", value_text(v)))
                .collect();
            safe(&parts.join("_"))
        }
    }
}

/// A value as a folder name or a table cell shows it.
pub fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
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
        let axes = Axes::read(&file).map_err(bad)?;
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

/// A `folders` template names only axes, in `{braces}`, and stays inside
/// the sweep folder.
fn check_template(template: &str, axes: &Axes) -> std::result::Result<(), String> {
    let names = axes.names();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        let Some(close) = rest[open..].find('}') else {
            return Err(format!("`{template}` has a `{{` without its `}}`"));
        };
        let key = &rest[open + 1..open + close];
        if !names.iter().any(|n| n == key) {
            return Err(format!(
                "`{{{key}}}` is not an axis (axes: {})",
                names.join(", ")
            ));
        }
        rest = &rest[open + close + 1..];
    }
    if template.starts_with('/')
        || template
            .split('/')
            .any(|part| part == ".." || part.is_empty())
    {
        return Err(format!(
            "`{template}`: expected a relative path inside the sweep folder"
        ));
    }
    Ok(())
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

/// The setting a key stands for (an alias's path, or the key itself).
fn canonical(key: &str) -> String {
    ALIASES
        .iter()
        .find(|(alias, _)| *alias == key)
        .map_or(key, |(_, path)| path)
        .to_string()
}

/// An axis as read: the setting it stands for, its key as written, its values.
type Axis = (String, String, Vec<toml::Value>);

/// A sweep file's settings: fixed, crossed and zipped, each setting claimed once.
struct Axes {
    /// `[set]`: setting and value.
    fixed: Vec<(String, toml::Value)>,
    /// `[axes]`.
    crossed: Vec<Axis>,
    /// `[zip]`, all of one length.
    zipped: Vec<Axis>,
}

impl Axes {
    /// Read and check the tables: lists that are not empty, zipped lists of
    /// one length, no setting set twice (an alias and its path count as one).
    fn read(file: &SweepFile) -> std::result::Result<Self, String> {
        let mut seen: Vec<(String, &str)> = Vec::new();
        let mut claim = |key: &str, table: &'static str| -> std::result::Result<String, String> {
            let canonical = canonical(key);
            if let Some((_, other)) = seen.iter().find(|(c, _)| *c == canonical) {
                return Err(format!(
                    "`{key}` in [{table}] sets `{canonical}`, which [{other}] sets too; each setting may be set once"
                ));
            }
            seen.push((canonical.clone(), table));
            Ok(canonical)
        };
        let list = |table: &str, key: &str, value: &toml::Value| match value {
            toml::Value::Array(values) if !values.is_empty() => Ok(values.clone()),
            toml::Value::Array(_) => Err(format!(
                "[{table}] `{key}` is empty; give it at least one value"
            )),
            other => Err(format!(
                "[{table}] `{key}` = {other}: expected a list of values, e.g. `{key} = [{other}]`"
            )),
        };
        let mut axes = Axes {
            fixed: Vec::new(),
            crossed: Vec::new(),
            zipped: Vec::new(),
        };
        for (key, value) in &file.set {
            axes.fixed.push((claim(key, "set")?, value.clone()));
        }
        for (key, value) in &file.axes {
            axes.crossed
                .push((claim(key, "axes")?, key.clone(), list("axes", key, value)?));
        }
        for (key, value) in &file.zip {
            axes.zipped
                .push((claim(key, "zip")?, key.clone(), list("zip", key, value)?));
        }
        if let Some((_, first, values)) = axes.zipped.first()
            && let Some((_, other, o)) =
                axes.zipped.iter().find(|(_, _, v)| v.len() != values.len())
        {
            return Err(format!(
                "[zip] `{first}` has {} values but `{other}` has {}; zipped axes need equal lengths",
                values.len(),
                o.len()
            ));
        }
        Ok(axes)
    }

    /// The axes' keys as written: the crossed ones, then the zipped ones.
    fn names(&self) -> Vec<String> {
        self.crossed
            .iter()
            .chain(&self.zipped)
            .map(|(_, k, _)| k.clone())
            .collect()
    }

    /// Every combination: the crossed axes (the last varying fastest), each
    /// with every row of the zipped ones.
    fn combinations(&self) -> Vec<Vec<(String, toml::Value)>> {
        let mut all: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
        for (_, key, values) in &self.crossed {
            all = all
                .into_iter()
                .flat_map(|prefix| {
                    values.iter().map(move |v| {
                        let mut next = prefix.clone();
                        next.push((key.clone(), v.clone()));
                        next
                    })
                })
                .collect();
        }
        let rows = self.zipped.first().map_or(0, |(_, _, v)| v.len());
        if rows == 0 {
            return all;
        }
        all.into_iter()
            .flat_map(|prefix| {
                (0..rows).map(move |i| {
                    let mut next = prefix.clone();
                    next.extend(
                        self.zipped
                            .iter()
                            .map(|(_, k, v)| (k.clone(), v[i].clone())),
                    );
                    next
                })
            })
            .collect()
    }
}

/// `[after]` fits the points: a slope range that parses, and tracking only
/// on the vehicle.
fn check_after(after: &After, points: &[Point]) -> std::result::Result<(), String> {
    if let Some(range) = &after.robustness {
        crate::evaluation::robustness::parse_range(range, "[after] `robustness`")
            .map_err(|e| e.to_string())?;
    }
    let tracking = !after.eval.is_empty() || after.robustness.is_some();
    let not_vehicle = points
        .iter()
        .find(|p| !matches!(p.experiment.plant, crate::plant::PlantConfig::Vehicle(_)));
    match (tracking, not_vehicle) {
        (true, Some(p)) => Err(format!(
            "[after] `eval` and `robustness` drive the vehicle along its lane change; point {} trains `{}`, not the vehicle",
            p.index, p.experiment.name
        )),
        _ => Ok(()),
    }
}

/// The experiment `base` with `settings` (canonical names) applied, checked.
fn apply(
    base: &Experiment,
    settings: &[(String, toml::Value)],
) -> std::result::Result<Experiment, String> {
    let mut table = toml::Table::try_from(base).map_err(|e| e.to_string())?;
    let mut special = Vec::new();
    for (key, value) in settings {
        if SPECIAL.contains(&key.as_str()) {
            special.push((key.as_str(), value));
        } else {
            set_path(&mut table, key, value.clone())?;
        }
    }
    let text = toml::to_string(&table).map_err(|e| e.to_string())?;
    let mut e = Experiment::from_toml(&text, "the experiment").map_err(|e| plain(&e))?;
    for (key, value) in special {
        match (key, value) {
            ("gamma", v) => {
                let gamma = v
                    .as_float()
                    .or_else(|| v.as_integer().map(|i| i as f64))
                    .ok_or(format!("`gamma` = {v}: expected a number"))?;
                e.plant.set_gamma(gamma);
            }
            ("symmetry", toml::Value::Boolean(keep)) => {
                if !keep {
                    e.drop_symmetry();
                }
            }
            ("prior", toml::Value::Boolean(keep)) => {
                if !keep {
                    e.drop_prior();
                }
            }
            (key, v) => {
                return Err(format!(
                    "`{key}` = {v}: expected true (the experiment's) or false (none)"
                ));
            }
        }
    }
    e.check("the experiment").map_err(|e| plain(&e))?;
    Ok(e)
}

/// An experiment error without its source's name or the line it points
/// at (lines of the generated text would point nowhere in the sweep file).
fn plain(e: &Error) -> String {
    let text = e.to_string();
    let text = text.strip_prefix("the experiment: ").unwrap_or(&text);
    match text.find(" (line ") {
        Some(i) => text[..i].to_string(),
        None => text.to_string(),
    }
}

/// Set `path` (dot-separated) in `table`, making the tables on the way.
fn set_path(
    table: &mut toml::Table,
    path: &str,
    value: toml::Value,
) -> std::result::Result<(), String> {
    let mut parts: Vec<&str> = path.split('.').collect();
    let last = parts.pop().expect("split gives at least one part");
    let mut here = table;
    for (depth, part) in parts.iter().enumerate() {
        let entry = here
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(format!(
                    "`{path}`: `{}` is a value, not a table",
                    parts[..=depth].join(".")
                ));
            }
        };
    }
    here.insert(last.to_string(), value);
    Ok(())
}
