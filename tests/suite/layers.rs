//! The house's layers (docs/design.md, "The layers"): every `crate::` path
//! in `src/` names a room of its own layer or below, so the import graph
//! has no circle, and no source file (the library's, the tests', the
//! benches' and examples') passes 500 lines.

use std::path::{Path, PathBuf};

/// The rooms, bottom layer first; a room may import from the layers below
/// it and from the rooms before it in its own layer. A room is a top-level
/// module, or a child of one of the [`GROUPS`].
const LAYERS: &[&[&str]] = &[
    // Foundations: errors, checks, tensors and the host, threads, memory.
    &[
        "foundation::error",
        "foundation::json",
        "foundation::validate",
        "foundation::compute",
        "foundation::host",
        "foundation::parallel",
        "foundation::allocator",
    ],
    // The problem: the Riccati solver and the plants.
    &["problem::gare", "problem::plant"],
    // The learners, with the integral residual's window.
    &["approximator"],
    // The iteration's parts.
    &[
        "iteration::hamiltonian",
        "iteration::state_set",
        "iteration::optimizer",
        "iteration::rollback",
    ],
    // The closed loop: laws, rollouts, the step a rollout can trust.
    &["iteration::closed_loop"],
    // What a run holds against the cost the closed loop pays.
    &["iteration::value_check", "iteration::value_targets"],
    // Every section's settings, gathered.
    &["experiment"],
    &["trainer"],
    // Computation on laws and experiments: audit, tracking, exact answers.
    &["evaluation"],
    // Input and output: run folders, checkpoints and exports read into
    // controllers, metrics, reports and figures.
    &["io"],
    // Whole runs.
    &["app::bench", "app::run", "app::sweep", "app::reproduce"],
    &["cli"],
];

/// Top-level modules that only gather rooms: each child is a room of its
/// own, ranked by [`LAYERS`].
const GROUPS: &[&str] = &["foundation", "problem", "iteration", "app"];

const MAX_TOP_LEVEL: usize = 10;

const MAX_LINES: usize = 500;

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every `.rs` file below `dir`, as paths relative to `root`.
fn files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files(root, &path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path.strip_prefix(root).unwrap().to_path_buf());
        }
    }
}

/// The room a module path names: `iteration::closed_loop::X` is in
/// `iteration::closed_loop`, `trainer::driver` in `trainer`.
fn room(names: &[&str]) -> String {
    match names {
        [group, child, ..] if GROUPS.contains(group) => format!("{group}::{child}"),
        [first, ..] => first.to_string(),
        [] => String::new(),
    }
}

/// The position of a room in the flattened order, and its layer.
fn rank(room: &str) -> Option<(usize, usize)> {
    let mut position = 0;
    for (layer, rooms) in LAYERS.iter().enumerate() {
        for r in *rooms {
            if *r == room {
                return Some((position, layer));
            }
            position += 1;
        }
    }
    None
}

/// A file's code with its comments dropped.
fn code(text: &str) -> String {
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The rooms a file's code names with `crate::`, each with the path's
/// start, for the message.
fn imports(text: &str) -> Vec<(String, String)> {
    let code = code(text);
    let mut out = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        let rest = &code[at + "crate::".len()..];
        let shown: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || "_:".contains(*c))
            .collect();
        let names: Vec<&str> = shown.split("::").filter(|s| !s.is_empty()).collect();
        out.push((room(&names), format!("crate::{shown}")));
    }
    out
}

/// The room of a file below `src/`.
fn own_room(file: &Path) -> String {
    let names: Vec<String> = file
        .components()
        .map(|c| {
            c.as_os_str()
                .to_string_lossy()
                .trim_end_matches(".rs")
                .to_string()
        })
        .collect();
    room(&names.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The top-level modules `src/lib.rs` lists.
fn top_level() -> Vec<String> {
    std::fs::read_to_string(src().join("lib.rs"))
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';').to_string())
        .collect()
}

#[test]
fn the_top_level_has_at_most_ten_modules_each_in_a_layer() {
    let top = top_level();
    assert!(
        top.len() <= MAX_TOP_LEVEL,
        "src/lib.rs lists {} modules (at most {MAX_TOP_LEVEL}): {top:?}",
        top.len()
    );
    for m in &top {
        let placed = LAYERS
            .iter()
            .flat_map(|l| l.iter())
            .any(|r| r == m || r.starts_with(&format!("{m}::")));
        assert!(placed, "`{m}` is in no layer (add it to LAYERS)");
    }
}

#[test]
fn no_module_imports_from_a_layer_above_it() {
    let mut all = Vec::new();
    files(&src(), &src(), &mut all);
    all.sort();
    let mut wrong = Vec::new();
    for file in &all {
        let own = own_room(file);
        let gathers = GROUPS.iter().any(|g| own == format!("{g}::mod"));
        if own == "lib" || own == "main" || gathers {
            continue;
        }
        let Some((position, layer)) = rank(&own) else {
            wrong.push(format!(
                "src/{}: room `{own}` is in no layer (add it to LAYERS and docs/design.md)",
                file.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(src().join(file)).unwrap();
        // A room at a group's root reaches its siblings only through
        // `crate::`, where this test sees it.
        let at_group_root =
            file.components().count() == 2 && GROUPS.iter().any(|g| file.starts_with(g));
        // A file's own test module, after `#[cfg(test)]`, names the file.
        let code = code(&text);
        let own_code = code.split("#[cfg(test)]").next().unwrap_or("");
        let sibling = own_code.contains("super::");
        if at_group_root && sibling {
            wrong.push(format!(
                "src/{}: `super::` names a sibling room; write `crate::{own}`'s neighbour as a `crate::` path",
                file.display()
            ));
        }
        for (target, path) in imports(&text) {
            if target == own {
                continue;
            }
            match rank(&target) {
                Some((other, other_layer)) if other > position => wrong.push(format!(
                    "src/{} (`{own}`, layer {layer}) imports `{path}` (`{target}`, layer {other_layer})",
                    file.display()
                )),
                Some(_) => {}
                None if GROUPS.contains(&target.as_str()) => {}
                None => wrong.push(format!(
                    "src/{}: `{path}` names `{target}`, which is in no layer",
                    file.display()
                )),
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports against the layers:\n{}",
        wrong.join("\n")
    );
}

/// The stem of a room's name: one word ending dropped, so `trainer`,
/// `training` and `train` share `train`, `eval` and `evaluation` `eval`.
fn stem(name: &str) -> &str {
    for ending in ["uation", "ation", "ion", "ing", "er", "es", "s"] {
        if let Some(stem) = name.strip_suffix(ending)
            && stem.len() >= 3
        {
            return stem;
        }
    }
    name
}

/// Two rooms whose names differ only by an ending (`trainer` and
/// `training`, `evaluation` and `eval`) are easy to confuse; the same name
/// in two layers is one idea on each (`evaluation::audit` computes what
/// `io::audit` writes). `cli/` names its files by the command they run.
#[test]
fn no_two_rooms_differ_only_by_an_ending() {
    let mut all = Vec::new();
    files(&src(), &src(), &mut all);
    let mut names: Vec<String> = all
        .iter()
        .filter(|f| !f.starts_with("cli"))
        .flat_map(|f| {
            f.components()
                .map(|c| {
                    c.as_os_str()
                        .to_string_lossy()
                        .trim_end_matches(".rs")
                        .to_string()
                })
                .collect::<Vec<_>>()
        })
        .filter(|n| !["mod", "lib", "main"].contains(&n.as_str()))
        .collect();
    names.sort();
    names.dedup();
    let mut clashes = Vec::new();
    for (i, a) in names.iter().enumerate() {
        for b in &names[i + 1..] {
            if stem(a) == stem(b) || stem(a) == b || stem(b) == a {
                clashes.push(format!("{a} / {b}"));
            }
        }
    }
    assert!(
        clashes.is_empty(),
        "rooms whose names differ only by an ending:\n{}",
        clashes.join("\n")
    );
}

/// The suite's folders are the library's top-level modules, so a test is
/// found where its module is; only the binary's root, the shared helpers
/// and this file sit beside them.
#[test]
fn the_tests_mirror_the_top_level_modules() {
    let suite = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/suite");
    let top = top_level();
    let mut folders = Vec::new();
    for entry in std::fs::read_dir(&suite).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if path.is_dir() {
            assert!(
                top.contains(&name),
                "tests/suite/{name}/ is no top-level module of src/lib.rs ({top:?})"
            );
            assert!(
                path.join("mod.rs").is_file(),
                "tests/suite/{name}/ has no mod.rs"
            );
            folders.push(name);
        } else {
            assert!(
                ["main.rs", "common.rs", "layers.rs"].contains(&name.as_str()),
                "tests/suite/{name} belongs in the folder of the module it tests"
            );
        }
    }
    assert!(folders.len() >= 5, "only {folders:?}: the search is broken");
}

#[test]
fn no_file_passes_500_lines() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut all = Vec::new();
    for dir in ["src", "tests", "benches", "examples"] {
        files(root, &root.join(dir), &mut all);
    }
    let long: Vec<String> = all
        .iter()
        .filter_map(|f| {
            let lines = std::fs::read_to_string(root.join(f))
                .unwrap()
                .lines()
                .count();
            (lines > MAX_LINES).then(|| format!("{}: {lines} lines", f.display()))
        })
        .collect();
    assert!(
        long.is_empty(),
        "files over {MAX_LINES} lines:\n{}",
        long.join("\n")
    );
}

/// Comments (in the code, the tests and the experiment files) name
/// docs/design.md's sections by heading, never by number (numbers change
/// when a section moves), and every heading they name is one the file has.
#[test]
fn comments_name_design_sections_by_an_existing_heading() {
    let design = std::fs::read_to_string(src().join("../docs/design.md")).unwrap();
    let headings: Vec<&str> = design
        .lines()
        .filter_map(|l| l.strip_prefix("## "))
        .collect();
    // The code, its tests and the experiment files' comments.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut paths = Vec::new();
    files(root, &src(), &mut paths);
    files(root, &root.join("tests"), &mut paths);
    for dir in ["experiments", "experiments/sweeps"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                paths.push(path.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut seen = 0;
    for path in paths {
        let text = std::fs::read_to_string(root.join(&path)).unwrap();
        let toml = path.extension().is_some_and(|e| e == "toml");
        // Comment lines joined, their markers dropped, so a name may wrap.
        let joined: String = text
            .lines()
            .filter_map(|l| match toml {
                true => l.split_once('#').map(|(_, c)| c),
                false => {
                    let l = l.trim_start();
                    ["//!", "///", "//"].iter().find_map(|m| l.strip_prefix(m))
                }
            })
            .map(|l| format!("{} ", l.trim()))
            .collect();
        for word in ["section ", "sections "] {
            for (at, _) in joined.match_indices(word) {
                let next = joined[at + word.len()..].chars().next();
                assert!(
                    !next.is_some_and(|c| c.is_ascii_digit()),
                    "{}: a design section named by number: {}",
                    path.display(),
                    &joined[at.saturating_sub(30)..(at + 20).min(joined.len())]
                );
            }
        }
        let mut rest = joined.as_str();
        while let Some(at) = rest.find("design.md, \"") {
            rest = &rest[at + "design.md, \"".len()..];
            let mut names = vec![];
            let (name, after) = rest.split_once('"').expect("a closing quote");
            names.push(name);
            if let Some(second) = after.strip_prefix(" and \"") {
                names.push(second.split_once('"').expect("a closing quote").0);
            }
            for name in names {
                seen += 1;
                assert!(
                    headings.contains(&name),
                    "{}: docs/design.md has no section \"{name}\"",
                    path.display()
                );
            }
        }
    }
    assert!(
        seen > 50,
        "only {seen} references found: the search is broken"
    );
}

/// Whether a file's code handles `serde_json`'s dynamic values (`Value`,
/// `Map`, `json!`), where `.get("key")` reads JSON by its key.
fn handles_json_values(code: &str) -> bool {
    let grouped = code.split("serde_json::{").skip(1).any(|group| {
        let names = group.split('}').next().unwrap_or("");
        names.contains("Value") || names.contains("Map")
    });
    grouped
        || ["serde_json::Value", "serde_json::Map", "json!"]
            .iter()
            .any(|marker| code.contains(marker))
}

/// The byte offsets in `code` where a string literal indexes a value and
/// the index is read (`x["key"]`, `x()?["key"]`), not written to
/// (`x["key"] = ...`, which builds a document).
fn literal_index_reads(code: &str) -> Vec<usize> {
    let bytes = code.as_bytes();
    let mut out = Vec::new();
    for (at, _) in code.match_indices("[\"") {
        let indexes = at > 0 && {
            let before = bytes[at - 1];
            before.is_ascii_alphanumeric() || b"_)]?".contains(&before)
        };
        let mut end = at + 2;
        while end < bytes.len() && bytes[end] != b'"' {
            end += if bytes[end] == b'\\' { 2 } else { 1 };
        }
        let closed = bytes.get(end + 1) == Some(&b']');
        let after = code.get(end + 2..).unwrap_or("").trim_start();
        let written = after.starts_with('=') && !after.starts_with("==");
        if indexes && closed && !written {
            out.push(at);
        }
    }
    out
}

/// A JSON file tpi writes is read back into the type that wrote it
/// (`summary.json` into `app::run::SummaryFile`, an export's document into
/// `io::export::ExportDocument`, an ONNX model's `law` into
/// `io::onnx::LawDescription`), never by a chain of string keys. No string
/// literal indexes a value anywhere in `src/` (only dynamic documents take
/// one), and no `.get("key")` appears in a file that handles
/// `serde_json`'s dynamic values; a `.get` with a literal elsewhere is on a
/// typed map (an ONNX model's metadata_props, the TOML tables of `extends`
/// in experiment/file.rs, read before the file has its type).
#[test]
fn no_json_is_read_by_string_keys() {
    let mut paths = Vec::new();
    files(&src(), &src(), &mut paths);
    paths.sort();
    let mut wrong = Vec::new();
    for path in paths {
        let code = code(&std::fs::read_to_string(src().join(&path)).unwrap());
        let mut reads = literal_index_reads(&code);
        if handles_json_values(&code) {
            reads.extend(code.match_indices(".get(\"").map(|(at, _)| at));
        }
        reads.sort();
        for at in reads {
            let line = code[..at].matches('\n').count() + 1;
            let text = code.lines().nth(line - 1).unwrap_or("").trim();
            wrong.push(format!("src/{}:{line}: {text}", path.display()));
        }
    }
    assert!(
        wrong.is_empty(),
        "JSON read by string keys (read it into the serde type that writes it):\n{}",
        wrong.join("\n")
    );
}
