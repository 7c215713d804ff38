//! Reading the experiment file: a built-in name or a path, `extends`
//! resolved (a base's table with this file's keys laid over it), then serde
//! and the checks, every error one line naming the file, the field and,
//! where it helps, the line.
//!
//! Built-in experiments are the files in `experiments/`, compiled into the
//! binary so `--experiment aircraft` works from any directory.

use std::path::{Path, PathBuf};

use super::Experiment;
use crate::foundation::error::{Error, Result};

/// Built-in experiments: name and file text.
pub const BUILTIN: &[(&str, &str)] = &[
    ("aircraft", include_str!("../../experiments/aircraft.toml")),
    (
        "aircraft-expression",
        include_str!("../../experiments/aircraft-expression.toml"),
    ),
    (
        "aircraft-decay",
        include_str!("../../experiments/aircraft-decay.toml"),
    ),
    ("vehicle", include_str!("../../experiments/vehicle.toml")),
    (
        "vehicle-one-plus",
        include_str!("../../experiments/vehicle-one-plus.toml"),
    ),
    (
        "vehicle-network",
        include_str!("../../experiments/vehicle-network.toml"),
    ),
    (
        "vehicle-anchored",
        include_str!("../../experiments/vehicle-anchored.toml"),
    ),
    (
        "vehicle-blend",
        include_str!("../../experiments/vehicle-blend.toml"),
    ),
    (
        "vehicle-expression",
        include_str!("../../experiments/vehicle-expression.toml"),
    ),
    (
        "vehicle-paper",
        include_str!("../../experiments/vehicle-paper.toml"),
    ),
    ("pendulum", include_str!("../../experiments/pendulum.toml")),
    (
        "nonlinear-exact",
        include_str!("../../experiments/nonlinear-exact.toml"),
    ),
    ("skewed", include_str!("../../experiments/skewed.toml")),
    (
        "floor-twin",
        include_str!("../../experiments/floor-twin.toml"),
    ),
    (
        "floor-twin-4",
        include_str!("../../experiments/floor-twin-4.toml"),
    ),
    (
        "floor-twin-5",
        include_str!("../../experiments/floor-twin-5.toml"),
    ),
];

impl Experiment {
    /// Load a built-in experiment by name, or a TOML file by path, and check it.
    pub fn load(name_or_path: &str) -> Result<Self> {
        let (source, text) = read_source(name_or_path)?;
        Self::from_toml(&text, &source)
    }

    /// Parse and check experiment text; `source` names it in errors.
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        if text.trim().is_empty() {
            return Err(Error::input(format!(
                "{source}: the file is empty; expected an experiment (start from one of {})",
                builtin_names()
                    .iter()
                    .map(|n| format!("experiments/{n}.toml"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| Error::input(format!("{source}: {}", toml_message(&e, text))))?;
        let experiment = match table.get("extends") {
            None => Self::deserialize(text, source)?,
            Some(_) => {
                let merged = toml::to_string(&resolve_extends(table, source, 0)?)
                    .expect("a TOML table serialises");
                // Lines of the merged text would point nowhere in the files.
                Self::deserialize(&merged, source).map_err(|e| {
                    let text = e.to_string();
                    match text.find(" (line ") {
                        Some(i) => Error::input(text[..i].to_string()),
                        None => e,
                    }
                })?
            }
        };
        let mut experiment = experiment;
        experiment.fill_from_plant();
        experiment.check(source)?;
        Ok(experiment)
    }

    /// Load only what `[plant]` says, checked alone (`tpi gare`, which
    /// needs nothing else).
    pub fn load_plant(name_or_path: &str) -> Result<crate::problem::plant::PlantConfig> {
        let (source, text) = read_source(name_or_path)?;
        #[derive(serde::Deserialize)]
        struct PlantOnly {
            plant: crate::problem::plant::PlantConfig,
        }
        let table: toml::Table = toml::from_str(&text)
            .map_err(|e| Error::input(format!("{source}: {}", toml_message(&e, &text))))?;
        let table = match table.get("extends") {
            None => table,
            Some(_) => resolve_extends(table, &source, 0)?,
        };
        let plant = table
            .get("plant")
            .cloned()
            .ok_or_else(|| Error::input(format!("{source}: no `[plant]` table")))?;
        let only: PlantOnly = toml::Table::from_iter([("plant".to_string(), plant)])
            .try_into()
            .map_err(|e: toml::de::Error| {
                Error::input(format!("{source}: field `plant`: {}", e.message()))
            })?;
        only.plant
            .validate()
            .map_err(|(field, what)| Error::input(format!("{source}: field `{field}`: {what}")))?;
        Ok(only.plant)
    }

    /// Deserialize experiment text, naming the field (and the line) of an error.
    fn deserialize(text: &str, source: &str) -> Result<Self> {
        let deserializer = toml::de::Deserializer::parse(text)
            .map_err(|e| Error::input(format!("{source}: {}", toml_message(&e, text))))?;
        serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let path = full_path(e.path().to_string(), e.inner(), text);
            let message = toml_message(e.inner(), text);
            if path.is_empty() || path == "." {
                Error::input(format!("{source}: {message}"))
            } else {
                Error::input(format!("{source}: field `{path}`: {message}"))
            }
        })
    }
}

/// Names of the built-in experiments, for messages.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(name, _)| *name).collect()
}

/// An experiment table with its `extends` resolved: the base experiment's
/// table (a built-in name, or a path relative to the extending file) with
/// this one's keys laid over it, tables merged key by key.
fn resolve_extends(mut table: toml::Table, source: &str, depth: usize) -> Result<toml::Table> {
    let Some(base) = table.remove("extends") else {
        return Ok(table);
    };
    let bad = |what: String| Error::input(format!("{source}: field `extends`: {what}"));
    let name = base
        .as_str()
        .ok_or_else(|| bad("expected the name or path of an experiment".into()))?;
    if depth >= 8 {
        return Err(bad(format!(
            "`{name}`: more than 8 levels of `extends` (a cycle?)"
        )));
    }
    let relative = Path::new(source)
        .parent()
        .filter(|_| name.ends_with(".toml") && Path::new(source).is_file())
        .map(|dir| dir.join(name).display().to_string());
    let (base_source, base_text) =
        read_source(relative.as_deref().unwrap_or(name)).map_err(|e| bad(e.to_string()))?;
    let base: toml::Table = toml::from_str(&base_text)
        .map_err(|e| Error::input(format!("{base_source}: {}", toml_message(&e, &base_text))))?;
    let mut merged = resolve_extends(base, &base_source, depth + 1)?;
    merge(&mut merged, table);
    Ok(merged)
}

/// Lay `over`'s keys over `base`'s, merging tables key by key.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            // A table of another kind (`[policy] kind = "greedy"` over an
            // MLP's) replaces the base's: their fields have nothing in common.
            (Some(toml::Value::Table(b)), toml::Value::Table(o))
                if o.get("kind").is_none_or(|k| b.get("kind") == Some(k)) =>
            {
                merge(b, o)
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// Resolve `--experiment`: a path if it looks like one, else a built-in name.
fn read_source(name_or_path: &str) -> Result<(String, String)> {
    let looks_like_path = name_or_path.ends_with(".toml") || name_or_path.contains(['/', '\\']);
    if looks_like_path {
        let path = PathBuf::from(name_or_path);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::input(format!(
                "cannot read experiment file {}: {e}",
                path.display()
            ))
        })?;
        return Ok((path.display().to_string(), text));
    }
    BUILTIN
        .iter()
        .find(|(name, _)| *name == name_or_path)
        .map(|(name, text)| (format!("experiments/{name}.toml"), text.to_string()))
        .ok_or_else(|| {
            Error::input(format!(
                "unknown experiment `{name_or_path}`: expected one of {} or a path to a .toml file",
                builtin_names().join(", ")
            ))
        })
}

/// A toml error as one line: the message and, where known, the line it points at.
pub(crate) fn toml_message(e: &toml::de::Error, text: &str) -> String {
    let message = e.message().trim().replace('\n', "; ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("{message} (line {line})")
        }
        None => message,
    }
}

/// The field path of an error. Inside a table with a `kind` tag serde only
/// knows the table and toml points at the table's header, so the key is
/// found as the line of that table holding the value the message quotes.
fn full_path(path: String, e: &toml::de::Error, text: &str) -> String {
    let key = e.span().and_then(|span| {
        let start = text[..span.start.min(text.len())]
            .rfind('\n')
            .map_or(0, |i| i + 1);
        let table = &text[start..];
        let end = table
            .get(1..)
            .and_then(|rest| rest.find("\n["))
            .map_or(table.len(), |i| i + 1);
        let table = &table[..end];
        // A missing field has no line of its own to find.
        if e.message().starts_with("missing field") {
            return None;
        }
        let quoted = e.message().split('`').nth(1)?;
        let line = table
            .lines()
            .find(|l| l.split_once('=').is_some_and(|(_, v)| v.contains(quoted)))?;
        Some(line.split_once('=')?.0.trim().to_string())
    });
    match key {
        Some(key) if !path.is_empty() && path != "." && !path.ends_with(&key) => {
            format!("{path}.{key}")
        }
        _ => path,
    }
}
