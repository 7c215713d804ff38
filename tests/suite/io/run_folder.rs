//! A run folder holds one run: a second `tpi train --out` into it is
//! refused and leaves it byte for byte, `--force` replaces it whole, and a
//! resumed run is not written into another run's folder.

use crate::common;

use std::path::Path;

use common::{assert_input_error, ok, scratch, tpi};

use crate::common::s;
use crate::trainer::checkpoint::snapshot;

fn train(out: &Path, iterations: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "train",
        "-e",
        "pendulum",
        "--agents",
        "16",
        "--iterations",
        iterations,
        "--quiet",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    tpi(&args)
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn a_run_folder_is_never_mixed_with_another_run() {
    let dir = scratch("run-folder");
    let run = dir.join("R");
    assert!(train(&run, "30", &[]).status.success());
    let before = snapshot(&run);

    assert_input_error(
        &train(&run, "10", &[]),
        &["--out", "holds a run", "--resume", "--force"],
    );
    assert_eq!(before, snapshot(&run), "a refused run changed the folder");

    // `--force` starts afresh: the new run alone, nothing of the old one.
    assert!(train(&run, "10", &["--force"]).status.success());
    let files = names(&run);
    assert!(
        files.contains(&"checkpoint-000010".to_string()),
        "{files:?}"
    );
    assert!(
        !files.iter().any(|f| f == "checkpoint-000030"),
        "the old run's checkpoint is left: {files:?}"
    );
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 11, "header and 10 rows: {metrics}");
    let siblings = names(&dir);
    assert_eq!(siblings, ["R"], "the replaced run is left beside it");

    // A resumed run is not written into another run's folder either.
    let other = dir.join("other");
    assert!(train(&other, "10", &[]).status.success());
    let other_before = snapshot(&other);
    assert_input_error(
        &tpi(&[
            "train",
            "--resume",
            s(&run),
            "--iterations",
            "20",
            "--out",
            s(&other),
        ]),
        &["--out", "holds a run"],
    );
    assert_eq!(other_before, snapshot(&other));

    // Nor into a folder of other files, even with --force.
    let mine = dir.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "mine").unwrap();
    assert_input_error(&train(&mine, "10", &["--force"]), &["not a tpi run"]);
    assert_eq!(names(&mine), ["notes.txt"]);
    ok(&[
        "train",
        "--resume",
        s(&run),
        "--iterations",
        "12",
        "--quiet",
    ]);
}
