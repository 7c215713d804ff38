//! A point's experiment: the base serialised to a TOML table, the point's
//! settings written in (a path, or one of the settings that are not a path),
//! and read back through the same checks as a file.

use crate::experiment::Experiment;
use crate::foundation::error::Error;

/// Settings that are not a path in the experiment: `gamma` (the plant's,
/// whatever its kind; the prior's `P` is solved again), `symmetry = false`
/// (`--no-symmetry`) and `prior = false` (`--no-prior`).
const SPECIAL: [&str; 3] = ["gamma", "symmetry", "prior"];

/// The experiment `base` with `settings` (canonical names) applied, checked.
pub(super) fn apply(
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
                    e.drop_prior().map_err(|(field, what)| {
                        format!("`prior` = false: field `{field}`: {what}")
                    })?;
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
