//! `tpi train`'s overrides reach the run (`--gamma`, `--no-symmetry`,
//! `--backend`), a run resumes from any checkpoint it kept, not only the
//! newest, to the numbers of the straight run, and a DGPI run refuses to
//! export the disturbance network it does not have.

use crate::common::s;
use crate::common::{assert_input_error, ok, scratch, tpi};
use tpi::experiment::Experiment;
use tpi::problem::plant::{self, SymmetryConfig};

/// The rows of `metrics.csv` after its header.
fn rows(run: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines().skip(1).map(str::to_string).collect()
}

/// The named column of a `metrics.csv` row, as a number.
fn column(run: &std::path::Path, name: &str, row: usize) -> f64 {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let i = header.iter().position(|h| *h == name).unwrap();
    text.lines()
        .nth(row + 1)
        .unwrap()
        .split(',')
        .nth(i)
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn the_overrides_reach_the_run() {
    let dir = scratch("train-overrides");
    let run = dir.join("gamma");
    ok(&[
        "train",
        "-e",
        "pendulum",
        "--iterations",
        "2",
        "--gamma",
        "3",
        "--no-symmetry",
        "--quiet",
        "--out",
        s(&run),
    ]);
    let resolved = Experiment::load(s(&run.join("experiment.toml"))).unwrap();
    let built = plant::build(&resolved.plant, &crate::common::f64_compute());
    assert_eq!(built.operating_point().gamma, 3.0);
    let mirrored = |e: &Experiment| matches!(e.symmetry, Some(SymmetryConfig::Mirror { .. }));
    assert!(!mirrored(&resolved), "{:?}", resolved.symmetry);
    assert!(mirrored(&Experiment::load("pendulum").unwrap()));
    // Both backends run the same iteration: the same f32 numbers to within
    // their kernels' rounding. The pendulum's mirror flips every state: a
    // tanh value with zero biases would be moved by rounding alone, and the
    // backends would part by the third iteration (docs/design.md, "The
    // default value").
    let (flex, ndarray) = (
        crate::common::pendulum_on(&dir, "flex"),
        crate::common::pendulum_on(&dir, "ndarray"),
    );
    for (run, backend) in [(&flex, "flex"), (&ndarray, "ndarray")] {
        let resolved = Experiment::load(s(&run.join("experiment.toml"))).unwrap();
        assert_eq!(format!("{:?}", resolved.backend).to_lowercase(), backend);
    }
    for row in 0..3 {
        let (a, b) = (
            column(&flex, "mean_abs_h", row),
            column(&ndarray, "mean_abs_h", row),
        );
        assert!(
            (a - b).abs() <= 1e-5 * a.abs(),
            "iteration {}: {a} against {b}",
            row + 1
        );
    }
}

#[test]
fn a_run_resumes_from_an_older_checkpoint_to_the_straight_runs_numbers() {
    let dir = scratch("resume-older");
    let straight = dir.join("straight");
    ok(&[
        "train",
        "-e",
        "pendulum",
        "--iterations",
        "30",
        "--checkpoint-every",
        "10",
        "--keep-checkpoints",
        "5",
        "--quiet",
        "--out",
        s(&straight),
    ]);
    let older = straight.join("checkpoint-000010");
    assert!(older.is_dir() && straight.join("checkpoint-000030").is_dir());
    let resumed = dir.join("resumed");
    ok(&[
        "train",
        "--resume",
        s(&older),
        "--iterations",
        "30",
        "--quiet",
        "--out",
        s(&resumed),
    ]);
    // Iterations 11-30, every column but the time, to the last digit.
    let strip = |rows: Vec<String>| -> Vec<String> {
        rows.into_iter()
            .map(|r| {
                let mut c: Vec<&str> = r.split(',').collect();
                c.remove(4); // iteration_ms
                c.join(",")
            })
            .collect()
    };
    let (straight, resumed) = (strip(rows(&straight)), strip(rows(&resumed)));
    assert_eq!(straight[10..], resumed[resumed.len() - 20..]);
}

#[test]
fn a_dgpi_run_refuses_to_export_a_disturbance_in_one_line() {
    let dir = scratch("dgpi-export");
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        "pendulum",
        "--algorithm",
        "dgpi",
        "--iterations",
        "3",
        "--quiet",
        "--out",
        s(&run),
    ]);
    let out = dir.join("w.onnx");
    let refused = tpi(&[
        "export",
        "--checkpoint",
        s(&run),
        "--what",
        "disturbance",
        "--out",
        s(&out),
    ]);
    assert_input_error(&refused, &["DGPI run has no disturbance network"]);
    assert!(!out.exists());
}
