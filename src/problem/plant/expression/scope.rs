//! The names the formulas may use: the signals, unique identifiers that
//! are no constant or function; the parameters, finite and shadowing no
//! signal; the definitions, parsed after those they use, with a cycle
//! named by its path.

use std::collections::BTreeMap;

use super::ExpressionPlantConfig;
use super::expr::{Expr, Function};
use super::parse::{Scope, names_in, parse};
use crate::foundation::validate::{Check, invalid};

/// The names the plant's formulas may use, disturbances included.
pub(super) fn scope<'a>(
    p: &'a ExpressionPlantConfig,
    definitions: &'a BTreeMap<String, Expr>,
) -> Scope<'a> {
    Scope {
        states: &p.states,
        controls: &p.controls,
        disturbances: &p.disturbances,
        parameters: &p.parameters,
        definitions,
        disturbances_allowed: true,
    }
}

/// Names are identifiers, unique, not `pi` or a function; units match them.
pub(super) fn names(p: &ExpressionPlantConfig) -> Check {
    let groups = [
        ("states", &p.states, &p.state_units),
        ("controls", &p.controls, &p.control_units),
        ("disturbances", &p.disturbances, &p.disturbance_units),
    ];
    let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
    for (group, names, units) in groups {
        let field = format!("plant.{group}");
        if names.is_empty() {
            return invalid(&field, "expected at least one name");
        }
        for name in names.iter() {
            identifier(&field, name)?;
            if let Some(other) = seen.insert(name, group) {
                return invalid(&field, format!("`{name}` is already one of the {other}"));
            }
        }
        if !units.is_empty() && units.len() != names.len() {
            let singular = group.trim_end_matches('s');
            return invalid(
                &format!("plant.{singular}_units"),
                format!(
                    "expected {} units, one per name in `{field}`, got {}",
                    names.len(),
                    units.len()
                ),
            );
        }
    }
    Ok(())
}

/// A name the formulas can use: letters, digits and `_`, not a reserved word.
fn identifier(field: &str, name: &str) -> Check {
    let mut chars = name.chars();
    let valid = chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !valid {
        return invalid(
            field,
            format!(
                "`{name}` is not a name: expected letters, digits and `_`, starting with a letter or `_`"
            ),
        );
    }
    if name == "pi" || Function::named(name).is_some() {
        let what = if name == "pi" {
            "the constant"
        } else {
            "a function"
        };
        return invalid(field, format!("`{name}` is {what}: choose another name"));
    }
    Ok(())
}

/// Parameters are finite and shadow no signal.
pub(super) fn parameters(p: &ExpressionPlantConfig) -> Check {
    for (name, value) in &p.parameters {
        let field = format!("plant.parameters.{name}");
        identifier(&field, name)?;
        for (group, names) in [
            ("state", &p.states),
            ("control", &p.controls),
            ("disturbance", &p.disturbances),
        ] {
            if names.contains(name) {
                return invalid(
                    &field,
                    format!("the parameter `{name}` shadows the {group} `{name}`: rename one"),
                );
            }
        }
        if !value.is_finite() {
            return invalid(&field, format!("expected a finite number, got {value}"));
        }
    }
    Ok(())
}

/// The definitions parsed, each after those it uses; a cycle is an error.
pub(super) fn definitions(p: &ExpressionPlantConfig) -> Check<BTreeMap<String, Expr>> {
    let field = |name: &str| format!("plant.definitions.{name}");
    let mut uses = BTreeMap::new();
    for (name, text) in &p.definitions {
        identifier(&field(name), name)?;
        let taken = [&p.states, &p.controls, &p.disturbances]
            .iter()
            .any(|names| names.contains(name))
            || p.parameters.contains_key(name);
        if taken {
            return invalid(
                &field(name),
                format!("`{name}` is already a signal or a parameter: rename the definition"),
            );
        }
        let names = names_in(text).map_err(|e| (field(name), e.describe(text)))?;
        uses.insert(name.as_str(), names);
    }
    let mut done: BTreeMap<String, Expr> = BTreeMap::new();
    for name in p.definitions.keys() {
        define(p, name, &uses, &mut Vec::new(), &mut done)?;
    }
    Ok(done)
}

/// Parse definition `name` after the ones it uses (depth first; `path` is
/// the chain being defined, to name a cycle).
fn define<'a>(
    p: &ExpressionPlantConfig,
    name: &'a str,
    uses: &BTreeMap<&'a str, Vec<String>>,
    path: &mut Vec<&'a str>,
    done: &mut BTreeMap<String, Expr>,
) -> Check {
    if done.contains_key(name) {
        return Ok(());
    }
    let field = format!("plant.definitions.{name}");
    if let Some(start) = path.iter().position(|n| *n == name) {
        let cycle: Vec<&str> = path[start..].iter().copied().chain([name]).collect();
        return invalid(
            &field,
            format!(
                "the definitions use each other in a cycle: {}",
                cycle.join(" -> ")
            ),
        );
    }
    path.push(name);
    for used in &uses[name] {
        if let Some((dependency, _)) = uses.get_key_value(used.as_str()) {
            define(p, dependency, uses, path, done)?;
        }
    }
    path.pop();
    let text = &p.definitions[name];
    let formula = parse(text, &scope(p, done)).map_err(|e| (field, e.describe(text)))?;
    done.insert(name.to_string(), formula);
    Ok(())
}
