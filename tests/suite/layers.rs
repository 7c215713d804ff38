//! The house's layers (docs/design.md, "The layers"): every `crate::` path
//! in `src/` names a module of its own layer or below, so the import graph
//! has no circle, and no source file (the library's, the tests', the
//! benches' and examples') passes 500 lines.

use std::path::{Path, PathBuf};

/// The modules, bottom layer first; a module may import from the layers
/// below it and from the modules before it in its own layer.
const LAYERS: &[&[&str]] = &[
    // Foundations: tensors and the host, errors, checks, threads, memory.
    &[
        "error",
        "validate",
        "compute",
        "host",
        "parallel",
        "allocator",
    ],
    // The problem: the Riccati solver and the plants.
    &["gare", "plant"],
    // The learners: the integral residual's settings and window (tensors
    // only; the value network's settings name them), the approximators.
    &["integral", "approximator"],
    // The iteration's parts.
    &["hamiltonian", "state_set", "optimizer", "rollback"],
    // The closed loop: laws, rollouts, the step a rollout can trust.
    &["closed_loop"],
    // What a run holds against the cost the closed loop pays.
    &["value_check", "value_targets"],
    // Every section's settings, gathered.
    &["experiment"],
    &["trainer"],
    // Computation on laws and experiments: audit, tracking, exact answers.
    &["evaluation"],
    // Input and output: run folders, checkpoints and exports read into
    // controllers, metrics, reports and figures.
    &["io"],
    // Whole runs.
    &["bench", "training", "sweep", "reproduce"],
    &["cli"],
];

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

/// The position of a top-level module in the flattened order, and its layer.
fn rank(module: &str) -> Option<(usize, usize)> {
    let mut position = 0;
    for (layer, modules) in LAYERS.iter().enumerate() {
        for m in *modules {
            if *m == module {
                return Some((position, layer));
            }
            position += 1;
        }
    }
    None
}

/// The top-level modules a file's code names with `crate::` (comments
/// dropped), each with the path's start, for the message.
fn imports(text: &str) -> Vec<(String, String)> {
    let code: String = text
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        let rest = &code[at + "crate::".len()..];
        // `crate::{a::X, b}`: each top-level name in the braces.
        let names = match rest.strip_prefix('{') {
            Some(inner) => {
                let inner = &inner[..inner.find('}').unwrap_or(inner.len())];
                inner.split(',').map(|p| ident(p.trim())).collect()
            }
            None => vec![ident(rest)],
        };
        let shown: String = rest.chars().take_while(|c| !"; \n(".contains(*c)).collect();
        out.extend(names.into_iter().map(|n| (n, format!("crate::{shown}"))));
    }
    out
}

#[test]
fn no_module_imports_from_a_layer_above_it() {
    let mut all = Vec::new();
    files(&src(), &src(), &mut all);
    all.sort();
    let mut wrong = Vec::new();
    for file in &all {
        let first = file.components().next().unwrap().as_os_str();
        let module = first.to_string_lossy().trim_end_matches(".rs").to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let Some((own, layer)) = rank(&module) else {
            wrong.push(format!(
                "src/{}: module `{module}` is in no layer (add it to LAYERS and docs/design.md)",
                file.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(src().join(file)).unwrap();
        for (target, path) in imports(&text) {
            if target == module {
                continue;
            }
            match rank(&target) {
                Some((other, other_layer)) if other > own => wrong.push(format!(
                    "src/{} (`{module}`, layer {layer}) imports `{path}` (`{target}`, layer {other_layer})",
                    file.display()
                )),
                Some(_) => {}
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

/// Comments name docs/design.md's sections by heading, never by number
/// (numbers change when a section moves), and every heading they name is
/// one the file has.
#[test]
fn comments_name_design_sections_by_an_existing_heading() {
    let design = std::fs::read_to_string(src().join("../docs/design.md")).unwrap();
    let headings: Vec<&str> = design
        .lines()
        .filter_map(|l| l.strip_prefix("## "))
        .map(|h| match h.split_once(". ") {
            Some((n, title)) if n.parse::<u32>().is_ok() => title,
            _ => h,
        })
        .collect();
    let mut paths = Vec::new();
    files(&src(), &src(), &mut paths);
    let mut seen = 0;
    for path in paths {
        let text = std::fs::read_to_string(src().join(&path)).unwrap();
        // Comment lines joined, their markers dropped, so a name may wrap.
        let joined: String = text
            .lines()
            .filter_map(|l| {
                let l = l.trim_start();
                ["//!", "///", "//"].iter().find_map(|m| l.strip_prefix(m))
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
