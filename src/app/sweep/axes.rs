//! A sweep file's settings: `[set]`, `[axes]` crossed, `[zip]` zipped, each
//! setting claimed once (an alias and its path count as one), their
//! combinations in order, and the folder each point gets.

/// The command line's short names and the settings they stand for.
const ALIASES: [(&str, &str); 6] = [
    ("agents", "state_set.agents"),
    ("lr_value", "optimizer.lr_value"),
    ("lr_policy", "optimizer.lr_policy"),
    ("lr_disturbance", "optimizer.lr_disturbance"),
    ("dt", "state_set.dt"),
    ("value_warmup", "optimizer.value_warmup"),
];

/// The setting a key stands for (an alias's path, or the key itself).
pub(super) fn canonical(key: &str) -> String {
    ALIASES
        .iter()
        .find(|(alias, _)| *alias == key)
        .map_or(key, |(_, path)| path)
        .to_string()
}

/// An axis as read: the setting it stands for, its key as written, its values.
type Axis = (String, String, Vec<toml::Value>);

/// A sweep file's settings: fixed, crossed and zipped, each setting claimed once.
pub(super) struct Axes {
    /// `[set]`: setting and value.
    pub(super) fixed: Vec<(String, toml::Value)>,
    /// `[axes]`.
    crossed: Vec<Axis>,
    /// `[zip]`, all of one length.
    zipped: Vec<Axis>,
}

impl Axes {
    /// Read and check the tables: lists that are not empty, zipped lists of
    /// one length, no setting set twice (an alias and its path count as one).
    pub(super) fn read([set, axes, zip]: [&toml::Table; 3]) -> std::result::Result<Self, String> {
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
        let mut read = Axes {
            fixed: Vec::new(),
            crossed: Vec::new(),
            zipped: Vec::new(),
        };
        for (key, value) in set {
            read.fixed.push((claim(key, "set")?, value.clone()));
        }
        for (key, value) in axes {
            read.crossed
                .push((claim(key, "axes")?, key.clone(), list("axes", key, value)?));
        }
        for (key, value) in zip {
            read.zipped
                .push((claim(key, "zip")?, key.clone(), list("zip", key, value)?));
        }
        if let Some((_, first, values)) = read.zipped.first()
            && let Some((_, other, o)) =
                read.zipped.iter().find(|(_, _, v)| v.len() != values.len())
        {
            return Err(format!(
                "[zip] `{first}` has {} values but `{other}` has {}; zipped axes need equal lengths",
                values.len(),
                o.len()
            ));
        }
        Ok(read)
    }

    /// The axes' keys as written: the crossed ones, then the zipped ones.
    pub(super) fn names(&self) -> Vec<String> {
        self.crossed
            .iter()
            .chain(&self.zipped)
            .map(|(_, k, _)| k.clone())
            .collect()
    }

    /// Every combination: the crossed axes (the last varying fastest), each
    /// with every row of the zipped ones.
    pub(super) fn combinations(&self) -> Vec<Vec<(String, toml::Value)>> {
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

/// A `folders` template names only axes, in `{braces}`, and stays inside
/// the sweep folder.
pub(super) fn check_template(template: &str, axes: &Axes) -> std::result::Result<(), String> {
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

/// A point's folder from its settings and the sweep's template, if any;
/// characters a file name should not have become `-`.
pub(super) fn folder_name(settings: &[(String, toml::Value)], template: Option<&str>) -> String {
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
